"""Catching a swing-up at the top: the upright LQR on its own from a state, and the bridge +
time-varying LQR design that hands a passive-joint plan over to it.

The planner's goal bounds where the COM is, not how fast it moves, so a plan can end where the
upright LQR (:mod:`tspfl_drake.control.balance`) cannot hold it. :func:`simulate_balance` tells
whether it can from a given state; :func:`bridged_tvlqr` re-optimizes the plan's tail into the
upright equilibrium at rest (:func:`~tspfl_drake.planning.bridge.bridge_to_upright`) and designs
the time-varying LQR along plan + tail, so the LQR takes over exactly where the tail ends.

:func:`catch_plan` is the catch for any verified plan: the whole plan polished into the upright
equilibrium at rest (:func:`~tspfl_drake.planning.polish.polish_plan`) and the time-varying LQR
along the collocation; if the polish does not verify, the bridge of the plan's tail; the
:class:`Catch` says which, why, and what each step cost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from tspfl_drake.control.balance import BalanceController, UprightLqr, upright_lqr
from tspfl_drake.control.tvlqr import PlanTvlqr, design_tvlqr
from tspfl_drake.errors import TvlqrDesignError
from tspfl_drake.planning.bridge import BridgeInfeasibleError, UprightBridge, bridge_to_upright
from tspfl_drake.planning.plan import Plan
from tspfl_drake.planning.polish import PolishResult, polish_plan, polish_reference, polish_tvlqr
from tspfl_drake.planning.polish_check import verify_pieces
from tspfl_drake.planning.reference import PlanReference, plan_reference
from tspfl_drake.planning.resim import plan_goal
from tspfl_drake.robots.loading import add_pendulum


def bridged_tvlqr(model, plan, reference=None, *, weights: dict | None = None, **bridge):
    """:func:`~tspfl_drake.planning.bridge.bridge_to_upright`, then
    :func:`~tspfl_drake.control.tvlqr.design_tvlqr` along the bridged nominal. Returns
    ``(bridge, design)``; execute with ``build_plan_tracking(plan=bridge.plan, mode="tvlqr",
    tvlqr=design, balance=True)``."""
    br = bridge_to_upright(model, plan, reference, **bridge)
    return br, design_tvlqr(model, br.x, br.u, **(weights or {}))


#: The polish's joint margin (rad) for a second attempt when its plan left a joint limit
#: between knots in Drake's replay (:func:`catch_plan`).
RETRY_JOINT_MARGIN = 0.15
#: The torque fraction of the effort limits a catch's second polish keeps to when the first
#: one's plan had a torque over the limit (by SNOPT's feasibility tolerance).
RETRY_TORQUE_FRACTION = 0.98

#: How a :class:`Catch` was made.
CATCH_METHODS = ("polish", "bridge", "none")


@dataclass
class Catch:
    """The catch of one plan (:func:`catch_plan`).

    Attributes:
      method: ``"polish"`` (the whole plan re-optimized into upright), ``"bridge"`` (its tail
        re-optimized) or ``"none"`` (neither worked: ``reason`` says why).
      plan: the plan to execute (the polished or bridged plan; the input plan for ``"none"``).
      tvlqr: the time-varying LQR along it (None for ``"none"``).
      reference: the reference to track it with (the collocation's states for a polish, the
        bridged plan's replay for a bridge).
      reason: why the polish was not used (empty when it was), or that its plan was used
        although it costs more than the search plan's (a feasible plan into upright at rest
        is what a catch needs), or why it was polished a second time.
      polish: the polish's result (its status, figures and stages).
      bridge: the bridge, if one was made.
      polish_s, bridge_s, design_s: wall seconds of each step (0 when not run).
    """

    method: str
    plan: Plan
    tvlqr: PlanTvlqr | None
    reference: PlanReference | None
    reason: str
    polish: PolishResult | None = None
    bridge: UprightBridge | None = None
    polish_s: float = 0.0
    bridge_s: float = 0.0
    design_s: float = 0.0

    @property
    def caught(self) -> bool:
        return self.method != "none"

    @property
    def wall_s(self) -> float:
        """Polish, bridge and design together."""
        return self.polish_s + self.bridge_s + self.design_s

    def tracking(self) -> dict:
        """Keyword arguments of ``build_plan_tracking`` (or ``evaluate``) that execute the catch:
        the plan, tvlqr mode, the design, the reference and the upright LQR at the end.

        Raises:
          ValueError: the catch failed (``method == "none"``).
        """
        if not self.caught:
            raise ValueError(f"no catch to execute: {self.reason}")
        return dict(
            plan=self.plan, mode="tvlqr", tvlqr=self.tvlqr, reference=self.reference, balance=True
        )

    def summary(self) -> dict:
        """JSON-ready figures: method, reason, the seconds of each step, the executed plan's
        duration and the polish's status."""
        return dict(
            method=self.method,
            reason=self.reason,
            polish_status=self.polish.status if self.polish else None,
            duration_s=self.plan.duration,
            polish_s=self.polish_s,
            bridge_s=self.bridge_s,
            design_s=self.design_s,
            wall_s=self.wall_s,
        )


def catch_plan(
    model,
    plan: Plan,
    *,
    polish: dict | None = None,
    bridge: dict | None = None,
    weights: dict | None = None,
) -> Catch:
    """A catch for ``plan``: polish it whole into the upright equilibrium at rest and design
    the time-varying LQR along the collocation; if the polish does not verify because its plan
    leaves a joint limit between the knots (status ``not_verified``, or a ``not_better`` plan
    that fails the catch's own check so), polish again with the knots
    :data:`RETRY_JOINT_MARGIN` inside the limits, and if a torque was over its limit, with
    the torques within :data:`RETRY_TORQUE_FRACTION` of them (unless ``polish`` sets
    ``joint_margin`` or ``torque_fraction``; :attr:`Catch.polish` is then the second polish);
    if the polish does
    not verify (or its design fails), bridge the plan's tail instead and design along plan +
    tail. A polished plan that costs more than the search plan (``not_better``) is still used
    if it verifies: it ends upright at rest, the search plan does not.

    Args:
      model: the (continuous, finalized) plant of ``plan``.
      polish: keyword arguments of :func:`~tspfl_drake.planning.polish.polish_plan`.
      bridge: keyword arguments of :func:`~tspfl_drake.planning.bridge.bridge_to_upright`.
      weights: keyword arguments of :func:`~tspfl_drake.control.tvlqr.design_tvlqr`; its
        ``method`` is ``"sampled"`` unless given (the design takes 0.1-0.2 s, not the
        continuous design's 7-17 s on a PAPAP collocation).
    Returns:
      a :class:`Catch`; ``method == "none"`` (with the reasons) if neither step worked.
    Raises:
      PlanModelMismatchError: ``model`` is not the plan's plant; ValueError: a bad option.
    """
    weights = {"method": "sampled", **(weights or {})}
    polish = dict(polish or {})
    pol = polish_plan(model, plan, **polish)
    usable, note, check, polish_s = _usable_polish(model, plan, pol)
    reasons = []
    room = _more_room(check, polish) if usable is None else {}
    if room:
        # The collocation keeps only its knots inside the joint limits, and its torques within
        # the limits to SNOPT's tolerance; Drake's replay left a joint limit between knots, or
        # a torque was over by that tolerance. Again with more room (PAPAP seed 3's plan: 0.05
        # rad failed so, 0.15 held), whether the polish verified it (not_verified) or the
        # catch did (not_better).
        reasons.append(f"polish with the default {' and '.join(room)} not verified: {check.why()}")
        pol = polish_plan(model, plan, **dict(polish, **room))
        usable, note, check, again_s = _usable_polish(model, plan, pol)
        polish_s += again_s
    if usable is None and pol.status == "not_better":
        reasons.append(f"polish not_better and not verified: {check.why()}")
    if usable is None:
        usable = pol
    if usable.polished:
        t0 = time.perf_counter()
        try:
            design = polish_tvlqr(model, usable, **weights)
        except TvlqrDesignError as e:
            reasons.append(f"TVLQR along the polished plan: {e}")
        else:
            return Catch(
                "polish",
                usable.plan,
                design,
                polish_reference(model, usable),
                "; ".join(r for r in (*reasons, note) if r),
                polish=pol,
                polish_s=polish_s,
                design_s=time.perf_counter() - t0,
            )
    elif pol.status != "not_better":
        reasons.append(f"polish {pol.status}: {pol.reason}")
    t0 = time.perf_counter()
    try:
        br = bridge_to_upright(model, plan, plan_reference(model, plan), **(bridge or {}))
    except BridgeInfeasibleError as e:
        reasons.append(f"bridge: {e}")
        return Catch("none", plan, None, None, "; ".join(reasons), polish=pol, polish_s=polish_s,
                     bridge_s=time.perf_counter() - t0)  # fmt: skip
    bridge_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        design = design_tvlqr(model, br.x, br.u, **weights)
    except TvlqrDesignError as e:
        reasons.append(f"TVLQR along the bridge: {e}")
        return Catch("none", plan, None, None, "; ".join(reasons), polish=pol, bridge=br,
                     polish_s=polish_s, bridge_s=bridge_s,
                     design_s=time.perf_counter() - t0)  # fmt: skip
    return Catch(
        "bridge",
        br.plan,
        design,
        plan_reference(model, br.plan),
        "; ".join(reasons),
        polish=pol,
        bridge=br,
        polish_s=polish_s,
        bridge_s=bridge_s,
        design_s=time.perf_counter() - t0,
    )


def _more_room(check, polish: dict) -> dict:
    """The polish options to try again with when ``check`` failed on a joint limit
    (:data:`RETRY_JOINT_MARGIN`) or a torque limit (:data:`RETRY_TORQUE_FRACTION`), leaving
    alone what the caller set; empty if neither applies."""
    if check is None:
        return {}
    room = {}
    if not check.joint_limits_ok and "joint_margin" not in polish:
        room["joint_margin"] = RETRY_JOINT_MARGIN
    if not check.torque_within_limits and "torque_fraction" not in polish:
        room["torque_fraction"] = RETRY_TORQUE_FRACTION
    return room


def _usable_polish(model, plan: Plan, pol: PolishResult):
    """``(usable, note, check, seconds)``: ``pol`` if it polished; a ``not_better`` polish's
    plan if it verifies (dearer than the search plan in the polish's cost, but it may still
    end upright at rest where the search plan does not: for a catch, feasibility is what
    counts), with a note saying so; else None. ``check``: the verification that decided,
    ``seconds``: the polish's and that verification's."""
    if pol.polished:
        return pol, "", pol.check, pol.wall_s
    if pol.status != "not_better":
        return None, "", pol.check, pol.wall_s
    t0 = time.perf_counter()
    check = verify_pieces(model, pol.candidate_plan, **_goal_of(plan))
    seconds = pol.wall_s + time.perf_counter() - t0
    if not check.passed:
        return None, "", check, seconds
    note = f"the polish's plan was used although {pol.reason.split(':')[0]}"
    return (
        replace(pol, plan=pol.candidate_plan, status="polished", check=check),
        note,
        check,
        seconds,
    )


def _goal_of(plan: Plan) -> dict:
    """The goal test of the plan's problem (its meta), as verify_pieces' keywords."""
    angle_tol, fraction = plan_goal(plan)
    return dict(goal_angle_tol=angle_tol, goal_distance_fraction=fraction)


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
