"""Polishing a swing-up: the whole search plan as DirectCollocation's initial guess.

The search finds a feasible swing-up quickly, but a poor one: it rides the torque limit and
takes its time. Drake's ``DirectCollocation`` + SNOPT finds far better motions when it
converges, but from a straight-line guess it is slow, and with passive joints it can fail.
:func:`polish_plan` combines them: the search plan's knot states and held torques, followed by
a line of ``tail_s`` seconds into the upright equilibrium at rest, are the collocation's initial
guess, under the same torque and joint limits as the search (:func:`~tspfl_drake.planning.
bridge.collocation`), from the plan's start to the upright pose at rest
(:func:`~tspfl_drake.planning.bridge.upright_bounds`, carts included), with the cost

    J = ∫ u'u dt + time_weight · T.

The solve runs in stages of increasing knot density (``knot_spacing``; by default 0.45 s then
0.1 s after a 0.5 s tail, or 0.3 s then 0.1 s after a 2 s tail for a plan as chaotic as PAPAP's,
:func:`polish_defaults`): the first stages minimize J on coarse knots, where SNOPT converges in
few, cheap iterations because the search has already found the swing; the last stage, on the
fine knots, by default only restores feasibility near that optimum (``finish="feasible"``),
which takes a handful of iterations where a full re-optimization takes hundreds
(``finish="optimal"`` does it anyway).

**Verification.** A collocation solution is a trajectory of the plant only up to the
collocation's discretization error, and the upright equilibrium it ends at is unstable, so its
open-loop replay from the start diverges on a chaotic chain: the replay that judges a search
plan (:func:`~tspfl_drake.planning.resim.verify`) would reject every polished one for an error
that feedback corrects. A polished plan is verified knot interval by knot interval instead
(:func:`~tspfl_drake.planning.polish_check.verify_pieces`, whose module says exactly what that
does and does not show); the open-loop replay from the start is reported for information.
Execute a polished plan with feedback: ``mode="tvlqr"`` along the collocation
(:func:`polish_tvlqr`, :func:`polish_reference`).

**Never worse.** The result keeps the search plan, and says why, when SNOPT fails in any stage,
when the polished plan's J is not below the search plan's (both computed the same way from the
plans' held torques and durations), or when it does not verify.
"""

from __future__ import annotations

import inspect
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.solvers import SnoptSolver, SolverOptions
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.control.tvlqr import PlanTvlqr, design_tvlqr
from tspfl_drake.planning.bridge import (
    COLLOCATION_DYNAMICS,
    collocation,
    collocation_plan,
    upright_bounds,
)
from tspfl_drake.planning.growth import plan_growth
from tspfl_drake.planning.plan import FORMAT_VERSION, Plan
from tspfl_drake.planning.polish_check import PieceCheck, verify_pieces
from tspfl_drake.planning.reference import PlanReference
from tspfl_drake.planning.resim import check_plant_matches, plan_goal
from tspfl_drake.planning.strategy import OPEN_LOOP_GROWTH_MAX
from tspfl_drake.values import is_int_like, is_real_number

#: The polish's knot intervals (s), coarse to fine, and the guess's line into the upright pose
#: at rest (s), for a plan that can be executed open loop (path growth G at most
#: ``OPEN_LOOP_GROWTH_MAX``: AAAAA's, PAAAA's and most PAPAA plans).
SPACING, TAIL_S = (0.45, 0.1), 0.5
#: ... and for a chaotic plan (G above it: PAPAP's, and the odd PAPAA plan). A 0.5 s line
#: leaves the collocation too little time to bring three passive joints to rest, and 0.45 s
#: knots cannot stay near a swing that amplifies errors 1e9-fold: SNOPT then ends in a longer,
#: dearer swing. On plans that are not chaotic these settings find lower costs too, but take
#: about twice as long, which the polish's time target cannot afford (docs/planner.md,
#: "Polishing a plan").
CHAOTIC_SPACING, CHAOTIC_TAIL_S = (0.3, 0.1), 2.0

#: The values of :attr:`PolishResult.status`.
STATUSES = ("polished", "solver_failed", "not_better", "not_verified")


@dataclass
class PlanCost:
    """A plan's figures in the polish's cost: duration T (s), effort ∫ u'u dt (N² m² s, exact
    for held torques), max |u| (N m) and J = effort + time_weight · T."""

    duration_s: float
    effort: float
    max_abs_torque: float
    cost: float

    @classmethod
    def of(cls, plan: Plan, time_weight: float) -> PlanCost:
        effort = float(np.sum(np.diff(plan.t_u)[:, None] * plan.u**2))
        return cls(
            duration_s=plan.duration,
            effort=effort,
            max_abs_torque=float(np.max(np.abs(plan.u))) if plan.u.size else 0.0,
            cost=effort + time_weight * plan.duration,
        )

    def summary(self) -> dict:
        return dict(self.__dict__)


@dataclass
class PolishResult:
    """What :func:`polish_plan` did.

    Attributes:
      plan: the polished plan if ``status == "polished"``, else the search plan, unchanged.
      status: one of :data:`STATUSES`; ``reason`` says why the search plan was kept.
      search: the search plan's figures; ``candidate``: the optimizer's plan's (None if SNOPT
        gave none).
      candidate_plan: the optimizer's plan whatever the verdict (None if SNOPT gave none).
      check: the piecewise verification of the candidate (None if not reached).
      snopt_status: SNOPT's result of the last stage run (``SolutionResult`` name).
      stages: per stage: knots, whether it minimized J, SNOPT status and info, seconds.
      knot_spacing, tail_s: the stages' knot intervals and the guess's tail used (s; given,
        or :func:`polish_defaults`').
      path_growth: the plan's path growth G that :func:`polish_defaults` measured (None: not
        measurable).
      x, u: the collocation's state (cubic) and input (first-order hold) trajectories, the
        nominal for a time-varying LQR (None if SNOPT gave no solution; they are the
        candidate's whatever the verdict).
      wall_s, cpu_s: the whole call, wall-clock and process time.
    """

    plan: Plan
    status: str
    reason: str
    search: PlanCost
    time_weight: float
    candidate: PlanCost | None = None
    candidate_plan: Plan | None = None
    check: PieceCheck | None = None
    snopt_status: str = ""
    stages: list[dict] = field(default_factory=list)
    knot_spacing: tuple[float, ...] = ()
    tail_s: float | None = None
    path_growth: float | None = None
    x: PiecewisePolynomial | None = None
    u: PiecewisePolynomial | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0

    @property
    def polished(self) -> bool:
        return self.status == "polished"

    @property
    def verified(self) -> bool:
        return self.check is not None and self.check.passed

    def report(self) -> dict:
        """The JSON-ready ``polish`` block of a run's report: the candidate's duration_s,
        effort, max_abs_torque and cost (None without a solution), status, reason, verified,
        snopt_status, wall_s, cpu_s, time_weight, the search plan's figures, the stages and
        the knot spacing, tail and path growth, and the verification."""
        cand = (
            self.candidate.summary()
            if self.candidate
            else dict.fromkeys(("duration_s", "effort", "max_abs_torque", "cost"))
        )
        return dict(
            **cand,
            status=self.status,
            kept="polished" if self.polished else "search",
            reason=self.reason,
            verified=self.verified,
            snopt_status=self.snopt_status,
            wall_s=self.wall_s,
            cpu_s=self.cpu_s,
            time_weight=self.time_weight,
            search=self.search.summary(),
            stages=[dict(s) for s in self.stages],
            knot_spacing=list(self.knot_spacing),
            tail_s=self.tail_s,
            path_growth=self.path_growth,
            verification=self.check.summary() if self.check else None,
        )


def polish_plan(
    model,
    plan: Plan,
    *,
    time_weight: float = 1.0,
    knot_spacing: tuple[float, ...] | None = None,
    finish: str = "feasible",
    duration: tuple[float, float] | None = None,
    torque_fraction: float = 1.0,
    joint_margin: float = 0.05,
    tail_s: float | None = None,
    zoh: int = 10,
    defect_tol: float = 0.05,
    major_iterations_limit: int = 1000,
    optimality_tolerance: float | None = None,
    open_loop: bool = True,
    time_limit_s: float | None = None,
    dynamics: str = "kernel",
) -> PolishResult:
    """Re-optimizes the whole of ``plan`` with DirectCollocation + SNOPT (see the module
    docstring) and returns the polished plan, or the search plan with the reason.

    Args:
      model: the (continuous, finalized) plant of ``plan`` (``plan.make_plant()``).
      plan: a swing-up plan from its start to the goal (the search's).
      time_weight: weight of the duration T in J = ∫ u'u dt + time_weight · T (1/s · N² m²).
      knot_spacing: one entry per stage, the knot interval (s) over the guess's duration
        (the plan's plus ``tail_s``); each stage starts from the previous stage's solution.
        None: chosen from the plan (:func:`polish_defaults`).
      finish: ``"feasible"``: the last of several stages only restores feasibility on its
        knots; ``"optimal"``: it minimizes J as well (slower).
      duration: bounds on T (s); default (0.5, 2) times the plan's duration.
      torque_fraction: the torques stay within this fraction of the effort limits.
      joint_margin: the knots keep this much (rad) inside the joint limits (nothing is
        constrained between knots).
      tail_s: the guess's line from the plan's end into the upright pose takes this long (s);
        None: chosen from the plan (:func:`polish_defaults`).
      zoh: torque pieces per knot interval in the polished Plan.
      defect_tol: the piecewise verification's tolerance on each interval's end (rad).
      major_iterations_limit: SNOPT's "Major iterations limit" per stage (a solve that hits
        it counts as a failure: the search plan is kept).
      optimality_tolerance: SNOPT's "Major optimality tolerance" (None: SNOPT's default).
      open_loop: also replay the polished plan open loop from its start (information).
      time_limit_s: wall seconds the SNOPT stages may take together (None: no limit); a
        stage still running then is stopped mid-solve (``solve_collocation``) and the search
        plan is kept (``solver_failed``, SNOPT status ``kTimeLimit``).
      dynamics: how the collocation's dynamics constraints are evaluated
        (:func:`~tspfl_drake.planning.bridge.collocation`): ``"kernel"`` or ``"drake"``.
    Raises:
      PlanModelMismatchError: ``model``'s effort limits are not the plan's.
      ValueError: an argument out of range (named in the message).
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    if dynamics not in COLLOCATION_DYNAMICS:
        raise ValueError(
            f"dynamics must be one of {', '.join(COLLOCATION_DYNAMICS)}, got {dynamics!r}"
        )
    chosen_spacing, chosen_tail, growth = polish_defaults(model, plan)  # checks the plant first
    knot_spacing = chosen_spacing if knot_spacing is None else knot_spacing
    tail_s = chosen_tail if tail_s is None else tail_s
    spacing = _check_arguments(
        time_weight,
        knot_spacing,
        finish,
        duration,
        torque_fraction,
        joint_margin,
        tail_s,
        zoh,
        defect_tol,
        major_iterations_limit,
        optimality_tolerance,
        time_limit_s,
    )
    T = plan.duration
    lo_T, hi_T = (0.5 * T, 2.0 * T) if duration is None else (float(d) for d in duration)
    problem = plan.meta.get("problem") if isinstance(plan.meta.get("problem"), dict) else {}
    goal = problem.get("goal") or {}
    goal_tol = plan_goal(plan)
    up_lo, up_hi = upright_bounds(model, plan.x[-1], float(goal.get("cart_box", math.inf)))
    search = PlanCost.of(plan, time_weight)

    def result(status, reason, *, kept=plan, **kw) -> PolishResult:
        return PolishResult(
            plan=kept,
            status=status,
            reason=reason,
            search=search,
            time_weight=float(time_weight),
            knot_spacing=spacing,
            tail_s=float(tail_s),
            path_growth=growth,
            wall_s=time.perf_counter() - wall0,
            cpu_s=time.process_time() - cpu0,
            **kw,
        )

    def left() -> float | None:  # of time_limit_s, for the next stage
        return None if time_limit_s is None else time_limit_s - (time.perf_counter() - wall0)

    x_guess, u_guess = search_guess(plan, np.clip(plan.x[-1], up_lo, up_hi), tail_s)
    stages, solution = [], None
    T_guess = T + tail_s
    for i, step in enumerate(spacing):
        optimize = i < len(spacing) - 1 or len(spacing) == 1 or finish == "optimal"
        knots = max(5, int(math.ceil(T_guess / step)) + 1)
        solution = solve_collocation(
            model,
            plan.x[0],
            (up_lo, up_hi),
            x_guess,
            u_guess,
            samples=knots,
            duration=(lo_T, hi_T),
            time_weight=time_weight if optimize else None,
            torque_fraction=torque_fraction,
            joint_margin=joint_margin,
            major_iterations_limit=major_iterations_limit,
            optimality_tolerance=optimality_tolerance,
            time_limit_s=left(),
            dynamics=dynamics,
        )
        stages.append(solution.record(optimize))
        if solution.timed_out:
            return result(
                "solver_failed",
                f"the polish ran over its time limit of {time_limit_s:g} s on stage {i + 1} of "
                f"{len(spacing)} ({knots} knots): the search plan is kept",
                snopt_status=solution.status,
                stages=stages,
            )
        if not solution.success:
            return result(
                "solver_failed",
                f"SNOPT ended with {solution.status} (info {solution.info}) on stage {i + 1} of "
                f"{len(spacing)} ({knots} knots, {'minimizing J' if optimize else 'feasibility'})"
                ": the search plan is kept",
                snopt_status=solution.status,
                stages=stages,
            )
        x_guess, u_guess = solution.x, solution.u
        T_guess = solution.duration
    meta = dict(plan.meta)
    meta["format_version"] = FORMAT_VERSION
    meta["polish"] = dict(
        method="DirectCollocation+SNOPT from the search plan",
        time_weight=float(time_weight),
        knots=[s["knots"] for s in stages],
        knot_spacing=list(spacing),
        tail_s=float(tail_s),
        path_growth=growth,
        finish=finish,
        zoh=int(zoh),
        search=search.summary(),
        note="v is 0 (no task command); execute with mode='tvlqr' along the collocation",
    )
    candidate_plan = collocation_plan(model, solution.h, solution.X, solution.u, int(zoh), meta)
    candidate = PlanCost.of(candidate_plan, time_weight)
    candidate_plan.meta["polish"]["cost"] = candidate.summary()
    common = dict(
        candidate=candidate,
        candidate_plan=candidate_plan,
        snopt_status=solution.status,
        stages=stages,
        x=solution.x,
        u=solution.u,
    )
    if not candidate.cost < search.cost:
        return result(
            "not_better",
            f"the polished plan's J = {candidate.cost:.4g} is not below the search plan's "
            f"{search.cost:.4g} (effort + {time_weight:g} T): the search plan is kept",
            **common,
        )
    check = verify_pieces(
        model,
        candidate_plan,
        defect_tol=defect_tol,
        goal_angle_tol=goal_tol[0],
        goal_distance_fraction=goal_tol[1],
        open_loop=open_loop,
    )
    candidate_plan.meta["polish"]["verification"] = check.summary()
    if not check.passed:
        return result(
            "not_verified",
            f"the polished plan does not verify: {check.why()}; the search plan is kept",
            check=check,
            **common,
        )
    return result("polished", "", kept=candidate_plan, check=check, **common)


#: :attr:`CollocationSolution.status` of a solve stopped at its ``time_limit_s``.
TIME_LIMIT = "kTimeLimit"


@dataclass
class CollocationSolution:
    """One SNOPT solve of :func:`solve_collocation`."""

    success: bool
    status: str
    info: int
    h: np.ndarray | None  # knot times (None: stopped at the time limit, no solution)
    X: np.ndarray | None  # knot states (K, 2n)
    x: PiecewisePolynomial | None  # cubic state trajectory
    u: PiecewisePolynomial | None  # first-order-hold inputs
    cost: float
    seconds: float
    knots: int = 0

    @property
    def timed_out(self) -> bool:
        """Stopped at :func:`solve_collocation`'s ``time_limit_s`` (no solution)."""
        return self.status == TIME_LIMIT

    @property
    def duration(self) -> float | None:
        return None if self.h is None else float(self.h[-1] - self.h[0])

    def record(self, optimized: bool) -> dict:
        return dict(
            knots=int(self.knots),
            minimized=bool(optimized),
            status=self.status,
            info=int(self.info),
            duration_s=self.duration,
            seconds=self.seconds,
        )


def solve_collocation(
    model,
    x_start,
    final_bounds,
    x_guess: PiecewisePolynomial,
    u_guess: PiecewisePolynomial,
    *,
    samples: int,
    duration: tuple[float, float],
    time_weight: float | None,
    torque_fraction: float = 1.0,
    joint_margin: float = 0.05,
    major_iterations_limit: int = 1000,
    optimality_tolerance: float | None = None,
    time_limit_s: float | None = None,
    dynamics: str = "kernel",
) -> CollocationSolution:
    """DirectCollocation (:func:`~tspfl_drake.planning.bridge.collocation`) from ``x_start``
    to a final state within ``final_bounds`` (lower, upper), from the guess, solved with SNOPT.
    The cost is ∫ u'u dt + ``time_weight`` · T, or none (a feasibility problem) if
    ``time_weight`` is None. Shared by the polish and the cold-start benchmark, so both solve
    the same problem. ``dynamics`` is :func:`~tspfl_drake.planning.bridge.collocation`'s (the
    kernel's dynamics constraints by default).

    ``time_limit_s`` (wall seconds from the call, None: none) stops SNOPT mid-solve: a
    callback on every evaluation of the costs and constraints raises once the time is up, and
    Drake ends the solve there; the solution then has ``success=False``, status
    ``"kTimeLimit"`` and no trajectories. The callback does not change the iterates: a solve
    that ends within the limit is the one without it, to the bit."""
    start = time.perf_counter()
    dc = collocation(
        model,
        samples=samples,
        duration=duration,
        torque_fraction=torque_fraction,
        joint_margin=joint_margin,
        dynamics=dynamics,
    )
    prog = dc.prog()
    x_start = np.asarray(x_start, dtype=float)
    prog.AddBoundingBoxConstraint(x_start, x_start, dc.initial_state())
    prog.AddBoundingBoxConstraint(final_bounds[0], final_bounds[1], dc.final_state())
    if time_weight is not None:
        dc.AddRunningCost(sum(ui * ui for ui in dc.input()))
        if time_weight > 0:
            dc.AddFinalCost(dc.time()[0] * float(time_weight))
    dc.SetInitialTrajectory(u_guess, x_guess)
    solver = SnoptSolver()
    options = SolverOptions()
    options.SetOption(solver.solver_id(), "Major iterations limit", int(major_iterations_limit))
    options.SetOption(solver.solver_id(), "Iterations limit", 1_000_000)
    if optimality_tolerance is not None:
        options.SetOption(
            solver.solver_id(), "Major optimality tolerance", float(optimality_tolerance)
        )
    stop = _Deadline(start, time_limit_s)
    if time_limit_s is not None:
        prog.AddVisualizationCallback(stop, prog.decision_variables())
    try:
        result = solver.Solve(prog, None, options)
    except RuntimeError:
        if not stop.fired:
            raise
        return CollocationSolution(
            success=False,
            status=TIME_LIMIT,
            info=-1,
            h=None,
            X=None,
            x=None,
            u=None,
            cost=math.inf,
            seconds=time.perf_counter() - start,
            knots=samples,
        )
    return CollocationSolution(
        success=bool(result.is_success()),
        status=result.get_solution_result().name,
        info=int(result.get_solver_details().info),
        h=dc.GetSampleTimes(result),
        X=dc.GetStateSamples(result).T,
        x=dc.ReconstructStateTrajectory(result),
        u=dc.ReconstructInputTrajectory(result),
        cost=float(result.get_optimal_cost()),
        seconds=time.perf_counter() - start,
        knots=samples,
    )


class _Deadline:
    """SNOPT's evaluation callback that stops the solve after ``limit`` s from ``start`` (by
    raising; Drake turns it into a RuntimeError out of Solve); ``fired`` tells the caller the
    error was this one."""

    class Stop(Exception):
        pass

    def __init__(self, start: float, limit: float | None):
        self.deadline = math.inf if limit is None else start + float(limit)
        self.fired = False

    def __call__(self, _x) -> None:
        if time.perf_counter() > self.deadline:
            self.fired = True
            raise self.Stop("the collocation's time limit is up")


def polish_reference(model, result: PolishResult, *, per_knot: int = 10) -> PlanReference:
    """The polished plan as a reference to track: the collocation's own state trajectory
    (:attr:`PolishResult.x`), sampled ``per_knot`` times per knot interval, with its COM angle
    and distance. Unlike :func:`~tspfl_drake.planning.reference.plan_reference` it does not
    replay the plan open loop (which diverges at the unstable upright end, see
    :mod:`~tspfl_drake.planning.polish_check`). Pass it as ``build_plan_tracking(...,
    reference=...)``.

    Raises:
      ValueError: ``result`` holds no polished plan.
    """
    if not result.polished or result.x is None:
        raise ValueError(f"result holds no polished plan (status {result.status!r})")
    h = result.plan.t
    t = np.unique(
        np.concatenate([np.linspace(h[i], h[i + 1], per_knot + 1) for i in range(len(h) - 1)])
    )
    X = np.array([result.x.value(float(tk)).ravel() for tk in t])
    n = model.num_positions()
    task, ctx = ComAngleLength(model), model.CreateDefaultContext()
    ys, yds = [], []
    for x in X:
        model.SetPositionsAndVelocities(ctx, x)
        y, J, _ = task.Eval(model, ctx)
        ys.append(y)
        yds.append(J @ x[n:])
    return PlanReference(t=t, x=X, y=np.array(ys), ydot=np.array(yds), plan=result.plan)


def polish_tvlqr(model, result: PolishResult, **weights) -> PlanTvlqr:
    """The time-varying LQR along the collocation's trajectories (:attr:`PolishResult.x`,
    :attr:`PolishResult.u`), which end at the upright equilibrium where the upright LQR takes
    over: execute with ``build_plan_tracking(plan=result.plan, mode="tvlqr", tvlqr=...,
    reference=polish_reference(model, result), balance=True)``. ``weights``: the keyword
    arguments of :func:`~tspfl_drake.control.tvlqr.design_tvlqr`; its ``method`` is
    ``"sampled"`` unless given (the discrete design on the kernel: 0.1-0.2 s where the
    continuous Riccati integration takes 7-17 s on PAPAP's 14-19 s collocations).

    Raises:
      ValueError: ``result`` holds no polished plan.
    """
    if not result.polished or result.x is None or result.u is None:
        raise ValueError(f"result holds no polished plan (status {result.status!r})")
    return design_tvlqr(model, result.x, result.u, **{"method": "sampled", **weights})


def polish_defaults(model, plan: Plan) -> tuple[tuple[float, ...], float, float | None]:
    """The polish's knot intervals and tail for ``plan``, and the path growth G that chose them:
    :data:`CHAOTIC_SPACING` and :data:`CHAOTIC_TAIL_S` if G
    (:func:`~tspfl_drake.planning.growth.plan_growth`, at the planner's ``dt``) exceeds
    ``OPEN_LOOP_GROWTH_MAX``, else :data:`SPACING` and :data:`TAIL_S` (also when G cannot be
    measured: a plan without planner settings, a plant that is no planar chain, or a path along
    a joint limit, where G is infinite). A polished plan's knots are collocation points, so its
    G is the one its polish recorded (``meta["polish"]["path_growth"]``).

    Raises:
      PlanModelMismatchError: ``model`` is not the plan's plant.
    """
    check_plant_matches(model, plan)
    planner = plan.meta.get("planner") if isinstance(plan.meta.get("planner"), dict) else {}
    polish = plan.meta.get("polish") if isinstance(plan.meta.get("polish"), dict) else {}
    known, dt = polish.get("path_growth"), planner.get("dt")
    if is_real_number(known):
        growth = float(known)
    elif is_real_number(dt) and dt > 0:
        growth = plan_growth(model, plan, float(dt))
    else:
        growth = None
    if growth is not None and not math.isfinite(growth):
        growth = None
    if growth is not None and growth > OPEN_LOOP_GROWTH_MAX:
        return CHAOTIC_SPACING, CHAOTIC_TAIL_S, growth
    return SPACING, TAIL_S, growth


def search_guess(plan: Plan, x_end, tail_s: float):
    """The initial guess from a plan: its knot states (first-order hold) and held torques,
    then a line of ``tail_s`` seconds with zero torque into ``x_end``."""
    T = float(plan.t_u[-1])
    nu = plan.u.shape[1]
    x = PiecewisePolynomial.FirstOrderHold(np.r_[plan.t, T + tail_s], np.vstack([plan.x, x_end]).T)
    u = PiecewisePolynomial.ZeroOrderHold(
        np.r_[plan.t_u, T + tail_s], np.vstack([plan.u, np.zeros((2, nu))]).T
    )
    return x, u


def _check_arguments(
    time_weight,
    knot_spacing,
    finish,
    duration,
    torque_fraction,
    joint_margin,
    tail_s,
    zoh,
    defect_tol,
    major_iterations_limit,
    optimality_tolerance=None,
    time_limit_s=None,
) -> tuple[float, ...]:
    """Raises ValueError naming the first bad argument of :func:`polish_plan`; returns the
    knot spacings as floats."""

    def positive(x) -> bool:
        return is_real_number(x) and math.isfinite(x) and x > 0

    if not (is_real_number(time_weight) and math.isfinite(time_weight) and time_weight >= 0):
        raise ValueError(f"time_weight must be a finite number >= 0, got {time_weight!r}")
    try:
        spacing = tuple(knot_spacing)
    except TypeError:
        spacing = ()
    if not spacing or not all(positive(s) for s in spacing):
        raise ValueError(
            f"knot_spacing must be a non-empty sequence of positive seconds, got {knot_spacing!r}"
        )
    if finish not in ("feasible", "optimal"):
        raise ValueError(f"finish must be 'feasible' or 'optimal', got {finish!r}")
    if duration is not None:
        try:
            lo, hi = duration
        except (TypeError, ValueError):
            lo = hi = None
        if not (positive(lo) and positive(hi) and lo <= hi):
            raise ValueError(f"duration must be (min, max) with 0 < min <= max, got {duration!r}")
    if not (positive(torque_fraction) and torque_fraction <= 1):
        raise ValueError(f"torque_fraction must be in (0, 1], got {torque_fraction!r}")
    if not (is_real_number(joint_margin) and math.isfinite(joint_margin) and joint_margin >= 0):
        raise ValueError(f"joint_margin must be a finite number >= 0, got {joint_margin!r}")
    if not positive(tail_s):
        raise ValueError(f"tail_s must be a positive number of seconds, got {tail_s!r}")
    if not (is_int_like(zoh) and zoh >= 1):
        raise ValueError(f"zoh must be an integer >= 1, got {zoh!r}")
    if not positive(defect_tol):
        raise ValueError(f"defect_tol must be a positive number (rad), got {defect_tol!r}")
    if not (is_int_like(major_iterations_limit) and major_iterations_limit >= 1):
        raise ValueError(
            f"major_iterations_limit must be an integer >= 1, got {major_iterations_limit!r}"
        )
    if optimality_tolerance is not None and not positive(optimality_tolerance):
        raise ValueError(
            f"optimality_tolerance must be a positive number or None, got {optimality_tolerance!r}"
        )
    if time_limit_s is not None and not positive(time_limit_s):
        raise ValueError(f"time_limit_s must be a positive number or None, got {time_limit_s!r}")
    return tuple(float(s) for s in spacing)


def check_polish_options(options: dict | None) -> dict:
    """``options``, keyword arguments of :func:`polish_plan`, checked before any work (e.g.
    before a search): returns them as a dict; raises ValueError naming an unknown keyword or
    the first bad value."""
    options = dict(options or {})
    params = inspect.signature(polish_plan).parameters
    known = [name for name, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"unknown polish option(s) {unknown}; known: {known}")
    values = {name: options.get(name, params[name].default) for name in known}
    if not isinstance(values["open_loop"], bool):
        raise ValueError(f"open_loop must be true or false, got {values['open_loop']!r}")
    values.pop("open_loop")
    if values.pop("dynamics") not in COLLOCATION_DYNAMICS:
        raise ValueError(
            f"dynamics must be one of {', '.join(COLLOCATION_DYNAMICS)}, "
            f"got {options['dynamics']!r}"
        )
    if values["knot_spacing"] is None:  # chosen from the plan (polish_defaults)
        values["knot_spacing"] = SPACING
    if values["tail_s"] is None:
        values["tail_s"] = TAIL_S
    _check_arguments(**values)
    return options
