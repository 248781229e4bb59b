"""Catching a swing-up at the top: the upright LQR on its own from a state, and the bridge +
time-varying LQR design that hands a passive-joint plan over to it.

The planner's goal bounds where the COM is, not how fast it moves, so a plan can end where the
upright LQR (:mod:`tspfl_drake.control.balance`) cannot hold it. :func:`simulate_balance` tells
whether it can from a given state; :func:`bridged_tvlqr` re-optimizes the plan's tail into the
upright equilibrium at rest (:func:`~tspfl_drake.planning.bridge.bridge_to_upright`) and designs
the time-varying LQR along plan + tail, so the LQR takes over exactly where the tail ends.
"""

from __future__ import annotations

from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from tspfl_drake.control.balance import BalanceController, UprightLqr, upright_lqr
from tspfl_drake.control.tvlqr import design_tvlqr
from tspfl_drake.planning.bridge import bridge_to_upright
from tspfl_drake.robots.loading import add_pendulum


def bridged_tvlqr(model, plan, reference=None, *, weights: dict | None = None, **bridge):
    """:func:`~tspfl_drake.planning.bridge.bridge_to_upright`, then
    :func:`~tspfl_drake.control.tvlqr.design_tvlqr` along the bridged nominal. Returns
    ``(bridge, design)``; execute with ``build_plan_tracking(plan=bridge.plan, mode="tvlqr",
    tvlqr=design, balance=True)``."""
    br = bridge_to_upright(model, plan, reference, **bridge)
    return br, design_tvlqr(model, br.x, br.u, **(weights or {}))


def simulate_balance(spec, x0, duration: float, *, lqr: UprightLqr | None = None, **weights):
    """Plant + :class:`BalanceController` alone, from ``x0`` for ``duration`` s.

    Returns ``(t, x, u)`` logged every 10 ms (u is the clamped torque). Used to judge the catch
    from a plan's actual end state.
    """
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_pendulum(plant, spec)
    plant.Finalize()
    lqr = lqr or upright_lqr(plant, **weights)
    ctrl = builder.AddNamedSystem("balance_lqr", BalanceController(lqr))
    builder.Connect(plant.get_state_output_port(), ctrl.get_input_port())
    builder.Connect(ctrl.get_output_port(), plant.get_actuation_input_port())
    xlog = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
    ulog = LogVectorOutput(ctrl.get_output_port(), builder, 0.01)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), x0)
    sim.get_mutable_integrator().set_target_accuracy(1e-8)
    sim.AdvanceTo(float(duration))
    xl = xlog.FindLog(ctx)
    return xl.sample_times().copy(), xl.data().T.copy(), ulog.FindLog(ctx).data().T.copy()
