"""Theorem 2 on the sagittal plant: the plan's template commands under Drake's TaskSpacePFL,
with and without the front-foot task in the null space (same COM path, other foot path)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from tspfl_drake.control.pfl import TaskSpacePFL
from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.rear_up.config import RearUpConfig
from tspfl_drake.rear_up.problem import RearUpPlan, RearUpProblem
from tspfl_drake.rear_up.template import make_sagittal_plant


class _NullSpaceReference(LeafSystem):
    """``state`` -> ``q2dd_ref``: :meth:`RearUpProblem.null_space_reference` as a system."""

    def __init__(self, problem: RearUpProblem, nq: int):
        super().__init__()
        self._problem, self._nq = problem, nq
        self._state = self.DeclareVectorInputPort("state", 2 * nq)
        self.DeclareVectorOutputPort(
            "q2dd_ref", len(problem.kernel.actuated_indices), self._calc_ref
        )

    def _calc_ref(self, context, output):
        x = self._state.Eval(context)
        q, v = x[None, : self._nq], x[None, self._nq :]
        output.SetFromVector(self._problem.null_space_reference(q, v)[0])


def null_space_comparison(
    rear_up_plan: RearUpPlan,
    config: RearUpConfig | None = None,
    *,
    samples: int = 5,
    accuracy: float = 1e-10,
) -> dict[str, dict[str, np.ndarray]]:
    """The plan's template commands under TaskSpacePFL in Drake, with and without the null space.

    Runs :class:`~tspfl_drake.control.pfl.TaskSpacePFL` (COM angle + length task) on the
    sagittal plant (effort limits off, so the plant applies the demanded torque) from the plan's
    start, with ``v_desired`` = the plan's command on each interval, once with α = 0 and once
    with the front-foot task on ``q2dd_ref``. Theorem 2: ÿ = v in both, so the COM paths agree,
    while the internal motion -- the front foot -- differs.

    Args:
      samples: output samples per plan interval.
      accuracy: the Simulator's target accuracy; the two COM paths agree to about what it
        leaves of integration error (both runs integrate different internal motions).

    Returns:
      ``{"minimum_norm": ..., "null_space": ...}``, each with ``t`` (s), ``com`` (COM x, z in
      m), ``y`` (COM angle, distance), ``foot`` (front foot centre x, z in m), ``sigma_min``.
    """
    config = config or RearUpConfig()
    out = {}
    for label, use in (("minimum_norm", False), ("null_space", True)):
        plant = make_sagittal_plant(unlimited=True)
        problem = RearUpProblem(plant, config)
        builder = DiagramBuilder()
        builder.AddSystem(plant)
        pfl = builder.AddSystem(
            TaskSpacePFL(
                plant,
                ComAngleLength(plant),
                alpha=1.0 if use else 0.0,
                sigma_threshold=config.planner.sigma_threshold,
            )
        )
        builder.Connect(plant.get_state_output_port(), pfl.GetInputPort("state"))
        builder.Connect(pfl.GetOutputPort("actuation"), plant.get_actuation_input_port())
        if use:
            ref = builder.AddSystem(_NullSpaceReference(problem, plant.num_positions()))
            builder.Connect(plant.get_state_output_port(), ref.get_input_port())
            builder.Connect(ref.get_output_port(), pfl.GetInputPort("q2dd_ref"))
        diagram = builder.Build()
        sim = Simulator(diagram)
        root = sim.get_mutable_context()
        ctx = plant.GetMyMutableContextFromRoot(root)
        pctx = pfl.GetMyMutableContextFromRoot(root)
        plant.SetPositionsAndVelocities(ctx, rear_up_plan.x[0])
        sim.get_mutable_integrator().set_target_accuracy(accuracy)
        port = pfl.GetInputPort("v_desired")
        foot = plant.GetFrameByName("front_foot_center")
        rec = dict(t=[], com=[], y=[], foot=[], sigma_min=[])

        def sample(tt, rec=rec, plant=plant, ctx=ctx, pfl=pfl, pctx=pctx, foot=foot):
            rec["t"].append(tt)
            rec["com"].append(plant.CalcCenterOfMassPositionInWorld(ctx)[[0, 2]])
            rec["y"].append(pfl.GetOutputPort("y").Eval(pctx).copy())
            rec["foot"].append(foot.CalcPoseInWorld(ctx).translation()[[0, 2]])
            rec["sigma_min"].append(float(pfl.GetOutputPort("sigma_min").Eval(pctx)[0]))

        port.FixValue(pctx, rear_up_plan.v[0])
        sim.Initialize()
        sample(0.0)
        for k, vk in enumerate(rear_up_plan.v):
            port.FixValue(pctx, vk)
            t_a, t_b = rear_up_plan.t[k], rear_up_plan.t[k + 1]
            for tt in np.linspace(t_a, t_b, samples + 1)[1:]:
                sim.AdvanceTo(float(tt))
                sample(float(tt))
        out[label] = {k: np.array(val) for k, val in rec.items()}
    return out
