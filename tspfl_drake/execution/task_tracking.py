"""Task-space tracking of a given task trajectory (no plan): TrajectorySource(y_d, ẏ_d, ÿ_d)
→ :class:`~tspfl_drake.control.pd.TaskSpacePD` → :class:`~tspfl_drake.control.pfl.TaskSpacePFL`
→ plant, with logs and an optional Meshcat (the Acrobot of Fig. 2).

Library code never starts Meshcat: pass one in (``meshcat=Meshcat()``) to visualize.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource, VectorLogSink
from pydrake.trajectories import Trajectory

from tspfl_drake.control.pd import PosturePD, TaskSpacePD
from tspfl_drake.control.pfl import TaskSpacePFL
from tspfl_drake.control.task_space import TaskSpace
from tspfl_drake.robots.loading import add_pendulum
from tspfl_drake.robots.pendulum import PendulumSpec


class SinusoidSetpoint(LeafSystem):
    """y_d(t) = offset + amplitude · sin(frequency · t) on every task output, with its exact
    first and second derivatives: the ``desired`` input [y_d; ẏ_d; ÿ_d] (3p) of
    :class:`~tspfl_drake.control.pd.TaskSpacePD`, evaluated at any time without samples (a
    sampled trajectory would need memory in proportion to the run's duration).

    .. pydrake_system::

        name: SinusoidSetpoint
        output_ports:
        - desired

    Args:
      p: task dimension.
      offset, amplitude: in the task output's unit (rad for an angle).
      frequency: in rad/s.
    """

    def __init__(self, p: int, *, offset: float, amplitude: float = 0.0, frequency: float = 0.0):
        super().__init__()
        self._p = int(p)
        self._c, self._a, self._w = float(offset), float(amplitude), float(frequency)
        self.DeclareVectorOutputPort("desired", 3 * self._p, self._calc)

    def value(self, t) -> np.ndarray:
        """y_d at the times ``t`` (any shape), for the first output."""
        return self._c + self._a * np.sin(self._w * np.asarray(t, dtype=float))

    def _calc(self, context, output):
        t = context.get_time()
        s, c = np.sin(self._w * t), np.cos(self._w * t)
        y = self._c + self._a * s
        yd = self._a * self._w * c
        ydd = -self._a * self._w * self._w * s
        output.SetFromVector(np.repeat([y, yd, ydd], self._p))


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
    y_desired: Trajectory | LeafSystem,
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
      y_desired: desired task trajectory (p rows; twice differentiable), or a source system
        whose one output is [y_d; ẏ_d; ÿ_d] (3p), e.g. :class:`SinusoidSetpoint`.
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
    if isinstance(y_desired, Trajectory):
        y_desired = TrajectorySource(y_desired, output_derivative_order=2)
    source = builder.AddNamedSystem("y_desired", y_desired)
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
