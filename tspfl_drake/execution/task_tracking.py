"""Task-space tracking of a given task trajectory (no plan): TrajectorySource(y_d, ẏ_d, ÿ_d)
→ :class:`~tspfl_drake.control.pd.TaskSpacePD` → :class:`~tspfl_drake.control.pfl.TaskSpacePFL`
→ plant, with logs and an optional Meshcat (the Acrobot of Fig. 2).

Library code never starts Meshcat: pass one in (``meshcat=Meshcat()``) to visualize.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource, VectorLogSink
from pydrake.trajectories import Trajectory

from tspfl_drake.control.pd import PosturePD, TaskSpacePD
from tspfl_drake.control.pfl import TaskSpacePFL
from tspfl_drake.control.task_space import TaskSpace
from tspfl_drake.robots.loading import add_pendulum
from tspfl_drake.robots.pendulum import PendulumSpec


@dataclass
class TrackingSystems:
    """Handles into a built tracking diagram."""

    diagram: Diagram
    plant: MultibodyPlant
    controller: TaskSpacePFL
    pd: TaskSpacePD
    task: TaskSpace
    state_log: VectorLogSink
    actuation_log: VectorLogSink
    y_log: VectorLogSink
    effort_ratio_log: VectorLogSink
    visualizer: object | None = None


def add_visualizer(builder, scene_graph, meshcat: Meshcat | None):
    """Adds a MeshcatVisualizer if ``meshcat`` is given; returns it (or None)."""
    if meshcat is None:
        return None
    params = MeshcatVisualizerParams(role=Role.kIllustration)
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)


def build_task_tracking(
    *,
    spec: PendulumSpec | str,
    task_factory: Callable[[MultibodyPlant], TaskSpace],
    y_desired: Trajectory,
    kp,
    kd,
    wrap_angles=(),
    controller_options: dict | None = None,
    posture: tuple | None = None,
    meshcat: Meshcat | None = None,
    publish_period: float = 0.01,
) -> TrackingSystems:
    """TrajectorySource(y_d, ẏ_d, ÿ_d) → TaskSpacePD → TaskSpacePFL → plant, with logs.

    Args:
      spec: the pendulum (pattern string or PendulumSpec).
      task_factory: builds the task space from the finalized plant.
      y_desired: desired task trajectory (p rows); must be twice differentiable.
      kp, kd: PD gains (see :class:`TaskSpacePD`).
      wrap_angles: task outputs whose error is wrapped to [-π, π).
      controller_options: keyword options of :class:`TaskSpacePFL`.
      posture: optional ``(q2_nominal, kp, kd)``: a :class:`PosturePD` secondary task wired to
        the controller's ``q2dd_ref`` (Theorem 2's null space).
      meshcat: if given, a MeshcatVisualizer is added.
      publish_period: logging period, in s.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_pendulum(plant, spec)
    plant.Finalize()
    task = task_factory(plant)
    ctrl = builder.AddNamedSystem("tspfl", TaskSpacePFL(plant, task, **(controller_options or {})))
    pd = builder.AddNamedSystem(
        "task_pd", TaskSpacePD(task.p, kp=kp, kd=kd, wrap_angles=wrap_angles)
    )
    source = builder.AddNamedSystem(
        "y_desired", TrajectorySource(y_desired, output_derivative_order=2)
    )
    builder.Connect(plant.get_state_output_port(), ctrl.GetInputPort("state"))
    builder.Connect(ctrl.GetOutputPort("actuation"), plant.get_actuation_input_port())
    builder.Connect(ctrl.GetOutputPort("y"), pd.GetInputPort("y"))
    builder.Connect(ctrl.GetOutputPort("ydot"), pd.GetInputPort("ydot"))
    builder.Connect(source.get_output_port(), pd.GetInputPort("desired"))
    builder.Connect(pd.GetOutputPort("v_desired"), ctrl.GetInputPort("v_desired"))
    if posture is not None:
        q2n, pkp, pkd = posture
        post = builder.AddNamedSystem("posture", PosturePD(plant, q2n, kp=pkp, kd=pkd))
        builder.Connect(plant.get_state_output_port(), post.GetInputPort("state"))
        builder.Connect(post.GetOutputPort("q2dd_ref"), ctrl.GetInputPort("q2dd_ref"))
    logs = dict(
        state_log=LogVectorOutput(plant.get_state_output_port(), builder, publish_period),
        actuation_log=LogVectorOutput(ctrl.GetOutputPort("actuation"), builder, publish_period),
        y_log=LogVectorOutput(ctrl.GetOutputPort("y"), builder, publish_period),
        effort_ratio_log=LogVectorOutput(
            ctrl.GetOutputPort("effort_ratio"), builder, publish_period
        ),
    )
    vis = add_visualizer(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("task_space_tracking")
    return TrackingSystems(
        diagram=diagram, plant=plant, controller=ctrl, pd=pd, task=task, visualizer=vis, **logs
    )
