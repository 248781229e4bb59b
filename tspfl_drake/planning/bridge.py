"""Finishing a swing-up at rest: re-optimize the plan's tail into the upright equilibrium.

The planner stops at the first node inside the goal region (COM within 0.1 rad of upright, at
least 0.9 of the straight chain's distance), still moving and bent. With passive joints the
upright LQR's region of attraction under the 2 N m limit is far smaller than that goal region,
so the LQR cannot be relied on to catch such an end (``benchmarks/bench_balance.py`` tries it
from every plan's end state). :func:`bridge_to_upright` keeps the plan up to
``lead_steps`` intervals before its end and replaces the rest by Drake's
``DirectCollocation`` (solved with SNOPT) from the plan's state there to the straight upright
pose at rest, within a margin of the torque limits and the joint limits. The plan's own tail,
then a straight line to upright, is the initial guess: the task-space search has already found
the hard part (the swing), the optimizer only has to finish it. Leads are tried in turn until
one solves.

The result is a nominal state and input trajectory (the plan's dense re-simulation, then the
collocation's) that a time-varying LQR (:func:`tspfl_drake.control.tvlqr.design_tvlqr`) tracks
and that ends exactly where the upright LQR takes over;
:func:`tspfl_drake.execution.catch.bridged_tvlqr` does both steps. The bridged motion as a
:class:`~tspfl_drake.planning.plan.Plan` (torques held on sub-intervals of the collocation's
knot intervals) is there for saving and plotting; open loop it would not stay up (the upright
equilibrium is unstable), so execute it with ``mode="tvlqr"``.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.planning import DirectCollocation
from pydrake.solvers import SnoptSolver
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.errors import NotPlanarChainError, TspflError
from tspfl_drake.planning.collocation_kernel import use_kernel_dynamics
from tspfl_drake.planning.plan import FORMAT_VERSION, Plan, task_outputs
from tspfl_drake.planning.reference import plan_reference
from tspfl_drake.planning.resim import check_plant_matches
from tspfl_drake.robots.actuation import joint_pattern
from tspfl_drake.robots.chain import read_planar_chain


class BridgeInfeasibleError(TspflError, RuntimeError):
    """No lead gave a collocation solution from the plan into the upright equilibrium."""

    def __init__(self, message: str, attempts: list[dict]):
        super().__init__(message)
        self.attempts = attempts


@dataclass
class UprightBridge:
    """A plan whose tail is re-optimized to end at the upright equilibrium at rest.

    Attributes:
      x, u: the nominal state and input trajectories over [0, t_end] (continuous in x).
      t_start: where the collocated tail begins (a knot of the plan).
      t_end: where it reaches upright at rest (the time to hand over to the upright LQR).
      lead_steps: how many plan intervals before the plan's end the tail begins.
      plan: the bridged motion as a Plan (metadata: the original plan's plus ``bridge``).
      max_abs_torque: the largest torque of the collocated tail.
      attempts: every lead tried (lead_steps, success, solver status, seconds).
      solve_s: total time spent in the optimizer.
    """

    x: PiecewisePolynomial
    u: PiecewisePolynomial
    t_start: float
    t_end: float
    lead_steps: int
    plan: Plan
    max_abs_torque: float
    attempts: list[dict] = field(default_factory=list)
    solve_s: float = 0.0


def _nearest_upright(base_angle: float) -> float:
    """The upright base angle π + 2πk nearest to ``base_angle``."""
    return base_angle + (math.pi - base_angle + math.pi) % (2 * math.pi) - math.pi


def upright_bounds(model, x_end: np.ndarray, cart_box: float = math.inf):
    """Bounds (lower, upper) on the upright equilibrium at rest nearest to ``x_end``: the
    pendulum's base joint (the first revolute joint) at the nearest π + 2πk, the other revolute
    joints at the nearest 2πk where they have no limits (else 0), a cart's slider anywhere
    within ±``cart_box`` of its zero, every velocity 0."""
    chain = read_planar_chain(model)
    n = chain.n
    x_up = np.zeros(2 * n)
    hinge = int(np.flatnonzero(chain.revolute)[0])
    for k in np.flatnonzero(chain.revolute):
        if k == hinge:
            x_up[k] = _nearest_upright(float(x_end[k]))
        elif not np.isfinite(chain.position_upper[k]):
            x_up[k] = 2 * math.pi * round(float(x_end[k]) / (2 * math.pi))
    lower, upper = x_up.copy(), x_up.copy()
    cart = np.flatnonzero(~chain.revolute)
    lower[cart] = np.maximum(-cart_box, chain.position_lower[cart])
    upper[cart] = np.minimum(cart_box, chain.position_upper[cart])
    return lower, upper


#: How :func:`collocation` evaluates its dynamics constraints.
COLLOCATION_DYNAMICS = ("kernel", "drake")


def collocation(
    model,
    *,
    samples: int,
    duration,
    torque_fraction: float = 1.0,
    joint_margin: float = 0.05,
    dynamics: str = "kernel",
):
    """Drake's ``DirectCollocation`` on ``model`` with equal steps, the duration bounds, the
    torques within ``torque_fraction`` of the effort limits and the limited joints within their
    limits less ``joint_margin`` at every knot (between knots nothing is constrained, hence the
    margin). Boundary conditions and costs are the caller's.

    ``dynamics="kernel"`` (the default) evaluates the dynamics constraints on the batched kernel
    (:func:`~tspfl_drake.planning.collocation_kernel.use_kernel_dynamics`: the same constraints,
    values equal to Drake's to 1e-12 and gradients to 1e-8, relative; 2-3x faster solves),
    or on the plant in AutoDiffXd as Drake does where the kernel cannot read the plant;
    ``"drake"`` keeps Drake's own."""
    if dynamics not in COLLOCATION_DYNAMICS:
        raise ValueError(
            f"dynamics must be one of {', '.join(COLLOCATION_DYNAMICS)}, got {dynamics!r}"
        )
    lo_T, hi_T = duration
    dc = DirectCollocation(
        model,
        model.CreateDefaultContext(),
        num_time_samples=samples,
        minimum_time_step=lo_T / (samples - 1),
        maximum_time_step=hi_T / (samples - 1),
        input_port_index=model.get_actuation_input_port().get_index(),
    )
    prog = dc.prog()
    dc.AddEqualTimeIntervalsConstraints()
    dc.AddDurationBounds(lo_T, hi_T)
    effort = np.array(
        [model.get_joint_actuator(a).effort_limit() for a in model.GetJointActuatorIndices()]
    )
    lo, hi = model.GetPositionLowerLimits(), model.GetPositionUpperLimits()
    limited = np.isfinite(hi)
    n = model.num_positions()
    for i in range(samples):
        prog.AddBoundingBoxConstraint(
            -torque_fraction * effort, torque_fraction * effort, dc.input(i)
        )
        prog.AddBoundingBoxConstraint(
            lo[limited] + joint_margin, hi[limited] - joint_margin, dc.state(i)[:n][limited]
        )
    if dynamics == "kernel":
        with contextlib.suppress(NotPlanarChainError):
            use_kernel_dynamics(dc, model)
    return dc


def bridge_to_upright(
    model,
    plan: Plan,
    reference=None,
    *,
    lead_steps=(7, 14, 21),
    duration: tuple[float, float] = (1.5, 5.0),
    samples: int = 31,
    torque_fraction: float = 0.9,
    joint_margin: float = 0.05,
    zoh: int = 4,
) -> UprightBridge:
    """Re-optimizes the end of ``plan`` into the upright equilibrium (see the module docstring).

    Args:
      model: the (continuous, finalized) pendulum plant of ``plan``.
      reference: the plan's :func:`~tspfl_drake.planning.reference.plan_reference` (computed
        if None).
      lead_steps: plan intervals before the end at which the tail may start, tried in order.
      duration: bounds on the tail's length, s.
      samples: collocation knots on the tail.
      torque_fraction: the tail's torques stay within this fraction of the effort limits, so
        that feedback along it has room.
      joint_margin: the tail's knots keep this much (rad) inside the joint limits.
      zoh: torque pieces per knot interval in the returned Plan.
    Raises:
      BridgeInfeasibleError: if no lead gives a solution (``.attempts`` says what was tried).
      PlanModelMismatchError: ``model``'s effort limits are not the plan's torque limit.
      ValueError: for out-of-range arguments.
    """
    lo_T, hi_T = (float(d) for d in duration)
    if not (0 < lo_T <= hi_T) or samples < 3 or not (0 < torque_fraction <= 1) or zoh < 1:
        raise ValueError(
            f"bridge_to_upright: need 0 < duration[0] <= duration[1], samples >= 3, "
            f"0 < torque_fraction <= 1, zoh >= 1; got {duration}, {samples}, "
            f"{torque_fraction}, {zoh}"
        )
    check_plant_matches(model, plan)  # also when a reference is given (no re-simulation)
    goal = (plan.meta.get("problem") or {}).get("goal") or {}
    cart_box = float(goal.get("cart_box", math.inf))
    reference = reference if reference is not None else plan_reference(model, plan)
    M = len(plan.u)
    nu = model.num_actuators()
    attempts, solver = [], SnoptSolver()
    for lead in lead_steps:
        k = M - int(lead)
        if k < 1:
            attempts.append(dict(lead_steps=int(lead), success=False, status="plan too short"))
            continue
        tb = float(plan.t_u[k])
        tail = reference.t >= tb - 1e-9
        tt, XX = reference.t[tail] - tb, reference.x[tail]
        xb = XX[0]
        up_lo, up_hi = upright_bounds(model, XX[-1], cart_box)
        x_up = np.clip(XX[-1], up_lo, up_hi)  # the guess's end: the cart stays (in its box)
        t_guess = float(np.clip(tt[-1] + 1.0, lo_T, hi_T))
        start = time.perf_counter()
        dc = collocation(
            model,
            samples=samples,
            duration=(lo_T, hi_T),
            torque_fraction=torque_fraction,
            joint_margin=joint_margin,
        )
        prog = dc.prog()
        prog.AddBoundingBoxConstraint(xb, xb, dc.initial_state())
        prog.AddBoundingBoxConstraint(up_lo, up_hi, dc.final_state())
        u = dc.input()
        dc.AddRunningCost(sum(ui * ui for ui in u))
        # Initial guess: the plan's own tail (states and held torques), then a line to upright.
        ts = np.r_[tt, max(t_guess, tt[-1] + 0.5)]
        guess_u = np.vstack([plan.u[k:], np.zeros((2, nu))])
        dc.SetInitialTrajectory(
            PiecewisePolynomial.ZeroOrderHold(np.r_[plan.t_u[k:] - tb, ts[-1]], guess_u.T),
            PiecewisePolynomial.FirstOrderHold(ts, np.vstack([XX, x_up]).T),
        )
        result = solver.Solve(prog)
        took = time.perf_counter() - start
        attempts.append(
            dict(
                lead_steps=int(lead),
                success=bool(result.is_success()),
                status=result.get_solution_result().name,
                seconds=took,
            )
        )
        if not result.is_success():
            continue
        xs, us = dc.ReconstructStateTrajectory(result), dc.ReconstructInputTrajectory(result)
        xs.shiftRight(tb)
        us.shiftRight(tb)
        x_nom = reference.state_trajectory(model, until=tb)
        x_nom.ConcatenateInTime(xs)
        u_nom = PiecewisePolynomial.ZeroOrderHold(
            plan.t_u[: k + 1], np.vstack([plan.u[:k], plan.u[k - 1 : k]]).T
        )
        u_nom.ConcatenateInTime(us)
        h = dc.GetSampleTimes(result) + tb
        bridged = _bridged_plan(model, plan, k, h, dc.GetStateSamples(result).T, us, zoh, lead)
        return UprightBridge(
            x=x_nom,
            u=u_nom,
            t_start=tb,
            t_end=float(h[-1]),
            lead_steps=int(lead),
            plan=bridged,
            max_abs_torque=float(np.max(np.abs(dc.GetInputSamples(result)))),
            attempts=attempts,
            solve_s=sum(a.get("seconds", 0.0) for a in attempts),
        )
    raise BridgeInfeasibleError(
        f"no collocated tail from the {plan.pattern} plan into the upright equilibrium: "
        + ", ".join(f"lead {a['lead_steps']}: {a['status']}" for a in attempts),
        attempts,
    )


def collocation_plan(model, h, X, utraj, zoh: int, meta: dict) -> Plan:
    """A Plan from a collocation solution (knot times ``h``, knot states ``X``, input
    trajectory ``utraj``): the input sampled at the midpoints of ``zoh`` equal sub-intervals
    of every knot interval and held there; no task commands (``v`` = 0). ``y`` is the task of
    ``meta["problem"]`` (:func:`~tspfl_drake.planning.plan.task_outputs`)."""
    t_u = np.concatenate(
        [np.linspace(h[i], h[i + 1], zoh + 1)[:-1] for i in range(len(h) - 1)] + [h[-1:]]
    )
    mid = 0.5 * (t_u[:-1] + t_u[1:])
    u = np.array([utraj.value(float(t)).ravel() for t in mid])
    y = task_outputs(model, X, meta)
    return Plan(
        pattern=joint_pattern(model),
        t_u=t_u,
        u=u,
        t=np.array(h, dtype=float),
        x=np.array(X, dtype=float),
        y=y,
        v=np.zeros((len(u), y.shape[1])),
        # Marks the knots as collocation points (planning.gains.knot_states: no gains along
        # them; a held piece does not reach the next knot exactly).
        meta={
            **meta,
            "format_version": FORMAT_VERSION,
            "collocation": dict(knots=len(h), zoh=int(zoh)),
        },
    ).validate("collocation plan")


def _bridged_plan(model, plan, k, h, X, us, zoh, lead) -> Plan:
    """The plan's first k intervals, then the collocated tail (:func:`collocation_plan`)."""
    tail = collocation_plan(model, h, X, us, zoh, {"problem": plan.meta.get("problem")})
    meta = dict(plan.meta)
    meta.update(
        format_version=FORMAT_VERSION,
        bridge=dict(
            method="DirectCollocation+SNOPT",
            lead_steps=int(lead),
            t_start=float(h[0]),
            knots=len(h),
            zoh=zoh,
            note="v is 0 on the collocated tail (no task command there)",
        ),
    )
    return Plan(
        pattern=plan.pattern,
        t_u=np.r_[plan.t_u[:k], tail.t_u],
        u=np.vstack([plan.u[:k], tail.u]),
        t=np.r_[plan.t[:k], tail.t],
        x=np.vstack([plan.x[:k], tail.x]),
        y=np.vstack([plan.y[:k], tail.y]),
        v=np.vstack([plan.v[:k], tail.v]),
        meta=meta,
    ).validate("bridged plan")
