"""Drake's verdict on a plan: the replay of its torques in Drake's own Simulator.

The re-simulation, not the planner's rollout, is the judge of feasibility: it replays ``u`` on
the (continuous) MultibodyPlant with an error-controlled integrator and checks the torque
limits, the joint limits (sampled, a continuous plant does not enforce them) and the goal.
:func:`verify` replays *stabilized* by default: at every knot the torque gets the correction
of the plan's own discrete TVLQR (:mod:`tspfl_drake.planning.gains`), and the plan passes only
if those corrections stay below :data:`CORRECTION_MAX` of the effort limit. That separates
"the plan is a trajectory of the plant" (corrections of the integration error's size) from
"a chaotic chain amplifies the integration error" (which decides the open-loop replay of a
PAPAP plan, ``feedback=False``).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import PlanModelMismatchError
from tspfl_drake.planning.gains import GainDesignError, NoKnotsError, design_plan_gains
from tspfl_drake.planning.plan import Plan
from tspfl_drake.robots.actuation import joint_pattern, require_plant
from tspfl_drake.robots.chain import chain_pivot, read_planar_chain


@dataclass
class Resimulation:
    """Drake's verdict on a plan (the replay of ``u`` on the MultibodyPlant, open loop or
    stabilized by the plan's gains)."""

    passed: bool
    max_abs_torque: float
    torque_within_limits: bool
    max_joint_excursion: float  # max |q_i| over relative joints (rad)
    joint_limits_ok: bool
    final_com_angle_error: float  # wrapped, rad (of the pendulum's COM about its base joint)
    final_com_distance: float  # m
    # The goal: angle and distance, and a cart's position within the goal's cart_box.
    goal_reached: bool
    max_state_deviation: float  # max |q_resim - q_plan| at the knots (rad)
    t: np.ndarray
    x: np.ndarray
    # Stabilized replay (verify's default): the largest correction the gains asked for (N m,
    # before the clip to the limits) and whether it stayed within the bound; 0 and True for
    # the open-loop replay.
    feedback: bool = False
    max_correction: float = 0.0
    correction_ok: bool = True

    def summary(self) -> dict:
        return {
            k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
            for k, v in self.__dict__.items()
            if k not in ("t", "x")
        }

    def failure_reason(self) -> str:
        """What failed, in words ("" if it passed)."""
        why = []
        if not self.torque_within_limits:
            why.append(f"torque {self.max_abs_torque:.3g} N m beyond the limit")
        if not self.joint_limits_ok:
            why.append(f"joint excursion {self.max_joint_excursion:.3g} rad beyond the limit")
        if not self.correction_ok:
            why.append(
                f"feedback correction {self.max_correction:.3g} N m beyond the bound (the plan "
                "is not a trajectory of this plant)"
            )
        if not self.goal_reached:
            why.append(
                f"goal missed (COM angle error {self.final_com_angle_error:.3g} rad, distance "
                f"{self.final_com_distance:.3g} m)"
            )
        return "; ".join(why) or ("" if self.passed else "Drake's re-simulation failed")


def plan_goal(plan: Plan) -> tuple[float, float]:
    """The goal a plan records (``meta["problem"]["goal"]``: ``angle_tol``,
    ``distance_fraction``), else the reference problem's (0.1 rad, 0.9)."""
    problem = plan.meta.get("problem") if isinstance(plan.meta, dict) else None
    goal = problem.get("goal", {}) if isinstance(problem, dict) else {}
    goal = goal if isinstance(goal, dict) else {}
    return float(goal.get("angle_tol", 0.1)), float(goal.get("distance_fraction", 0.9))


def check_plant_matches(plant, plan: Plan) -> None:
    """Raises :class:`PlanModelMismatchError` if ``plant`` is not the model ``plan`` records:
    other effort limits than its pendulum's torque limit or its model file's recorded limits
    (judging or tracking an 8 N m plan on a 2 N m plant would only report saturation), or
    another joint pattern (which joints are actuated)."""
    require_plant(plant, "judging a plan")
    if not isinstance(plan, Plan):
        raise TypeError(f"a Plan is needed (Plan.load(path)), got {type(plan).__name__}")
    pattern = joint_pattern(plant)
    if pattern != plan.pattern or plan.u.shape[1] != plant.num_actuators():
        raise PlanModelMismatchError(
            f"the plan is for a {plan.pattern} chain ({plan.u.shape[1]} actuators), the plant "
            f"is {pattern} ({plant.num_actuators()} actuators): build it with plan.make_plant()"
        )
    problem = plan.meta.get("problem")
    if not isinstance(problem, dict):
        return
    have = np.asarray(plant.GetEffortUpperLimits(), dtype=float)
    if "model" in problem:
        want = np.asarray(problem.get("effort_limits", []), dtype=float)
        if want.shape != have.shape or not np.allclose(have, want, rtol=1e-12, atol=0.0):
            raise PlanModelMismatchError(
                f"the plan was made for {problem['model'].get('file')} with effort limits "
                f"{want.tolist()}, but the plant's are {have.tolist()}: build the plant with "
                "plan.make_plant()"
            )
        return
    want = plan.pendulum_spec().torque_limit
    if have.size and not np.allclose(have, want, rtol=1e-12, atol=0.0):
        raise PlanModelMismatchError(
            f"the {plan.pattern} plan was made for a {want:g} N m pendulum, but the plant's "
            f"effort limits are {np.unique(have).tolist()} N m: build the plant from "
            "plan.pendulum_spec()"
        )


def pendulum_polar(plant, context, chain=None) -> tuple[float, float]:
    """(angle from upright, distance) of the pendulum's COM about its base joint, from Drake's
    body poses: the pendulum is the chain from its first revolute joint on (the whole chain of
    a pendulum hanging from the world, the pole of a cart-pole), as the swing-up's goal
    measures it. The angle is atan2(x, z) of the COM relative to the joint (0 upright, ±π
    hanging)."""
    chain = read_planar_chain(plant) if chain is None else chain
    hinge = int(np.flatnonzero(chain.revolute)[0])
    joint = plant.GetJointByName(chain.joint_names[hinge])
    origin = joint.frame_on_child().CalcPoseInWorld(context).translation()
    total, moment = 0.0, np.zeros(3)
    for names in chain.segment_bodies[hinge:]:
        for name in names:
            body = plant.GetBodyByName(name)
            m = body.get_mass(context)
            p_BS = body.CalcCenterOfMassInBodyFrame(context)
            moment += m * (plant.EvalBodyPoseInWorld(context, body) @ p_BS)
            total += m
    d = moment / total - origin
    return float(math.atan2(d[0], d[2])), float(math.hypot(d[0], d[2]))


def replay(plant, plan: Plan, accuracy: float = 1e-12, samples_per_step: int = 10, gains=None):
    """The replay behind :func:`resimulate`, without its judgement: ``(t, x, joint limits
    kept, max |q_replay − q_plan| at the knots, the final context)``, and with ``gains`` the
    corrections the gains asked for (pieces × actuators, before the clip) as a sixth item.

    A Simulator of its own (error-controlled RK5 at ``accuracy``) from ``plan.x[0]``; ``u[i]``
    held over each interval (open loop), or with ``gains``
    (:class:`~tspfl_drake.planning.gains.PlanGains`) ``u[i] + gains.correction(i, x(t_i))``
    clipped to the effort limits; the state sampled ``samples_per_step`` times per interval.
    Safe to run in several threads at once on one plant (each replay has its own Simulator
    and Context)."""
    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(ctx, plan.x[0])
    # Error-controlled 5th-order Runge-Kutta: at a tight target accuracy (default 1e-12) a
    # higher-order method reaches the same error as RK3 in far fewer steps.
    ResetIntegratorFromFlags(sim, "runge_kutta5", 0.01)
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.Initialize()
    port = plant.get_actuation_input_port()
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    ts, xs = [plan.t_u[0]], [plan.x[0].copy()]
    joint_ok = True
    knots = {round(float(tk), 9): k for k, tk in enumerate(plan.t)}
    dev = 0.0
    nq = plant.num_positions()
    limit = effort_limits(plant)
    asked = []
    for i in range(len(plan.u)):
        u = plan.u[i]
        if gains is not None:
            du = gains.correction(i, xs[-1])
            asked.append(du)  # before the clip to the limits
            u = np.clip(u + du, -limit, limit)
        port.FixValue(ctx, u)
        for tt in np.linspace(plan.t_u[i], plan.t_u[i + 1], samples_per_step + 1)[1:]:
            sim.AdvanceTo(float(tt))
            x = plant.GetPositionsAndVelocities(ctx)
            q = x[:nq]
            joint_ok &= bool(np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9))
            ts.append(float(tt))
            xs.append(x.copy())
        k = knots.get(round(float(plan.t_u[i + 1]), 9))
        if k is not None:
            dev = max(dev, float(np.max(np.abs(xs[-1][:nq] - plan.x[k][:nq]))))
    out = np.array(ts), np.array(xs), bool(joint_ok), dev, ctx
    return out if gains is None else (*out, np.array(asked).reshape(plan.u.shape))


def resimulate(
    plant,
    plan: Plan,
    *,
    accuracy: float = 1e-12,
    samples_per_step: int = 10,
    goal_angle_tol: float | None = None,
    goal_distance_fraction: float | None = None,
    gains=None,
) -> Resimulation:
    """Replays the plan's torques in Drake's Simulator and judges it: open loop, or with
    ``gains`` (:class:`~tspfl_drake.planning.gains.PlanGains`) stabilized, where the plan
    passes only if no correction exceeds :data:`CORRECTION_MAX` of the effort limit.

    The plant must be continuous. ``u[i]`` is fixed on the actuation port over each interval and
    the Simulator (error-controlled, ``accuracy``) advances to the next break, so the
    piecewise-constant input is exact. Joint limits are checked at ``samples_per_step`` points
    per interval (a continuous MultibodyPlant does not enforce them), torques against the
    actuators' effort limits, the goal on the final state: the goal the plan records
    (:func:`plan_goal`) unless ``goal_angle_tol`` / ``goal_distance_fraction`` say otherwise.

    Raises:
      PlanModelMismatchError: the plan records its pendulum (``meta["problem"]``) and the
        plant's effort limits are not that pendulum's.
    """
    check_plant_matches(plant, plan)
    recorded = plan_goal(plan)
    goal_angle_tol = recorded[0] if goal_angle_tol is None else float(goal_angle_tol)
    if goal_distance_fraction is None:
        goal_distance_fraction = recorded[1]
    ts, X, joint_ok, dev, ctx, *asked = replay(plant, plan, accuracy, samples_per_step, gains)
    nq, hi = plant.num_positions(), plant.GetPositionUpperLimits()
    c0 = plant.CreateDefaultContext()
    chain = read_planar_chain(plant)
    problem = plan.meta.get("problem")
    if isinstance(problem, dict) and "model" in problem:
        # A user's chain: its pendulum's COM about the first revolute joint, the cart in its box.
        angle, r = pendulum_polar(plant, ctx, chain)
        ang = abs(angle)
        r_max = pendulum_polar(plant, c0, chain)[1]  # the straight pendulum's
        box = problem.get("goal", {}).get("cart_box", math.inf)
        cart = np.flatnonzero(~chain.revolute)
        in_box = bool(np.all(np.abs(X[-1, cart]) <= box)) if cart.size else True
    else:
        y = ComAngleLength(plant).EvalY(plant, ctx)
        ang, r = float(abs((y[0] + math.pi) % (2 * math.pi) - math.pi)), float(y[1])
        # The straight chain's COM distance from its pivot (the same hanging and upright).
        r_max = float(
            np.linalg.norm(plant.CalcCenterOfMassPositionInWorld(c0) - chain_pivot(plant))
        )
        in_box = True
    goal = ang <= goal_angle_tol and r >= goal_distance_fraction * r_max and in_box
    # The plan's torques (the applied ones are clipped into the limits, so at most these).
    max_tau = float(np.max(np.abs(plan.u))) if plan.u.size else 0.0
    torque_ok = torques_within_limits(plant, plan.u)
    correction, correction_ok = 0.0, True
    if asked and plan.u.size:
        du = np.abs(asked[0])
        correction = float(np.max(du))
        correction_ok = bool(np.all(du <= correction_bound(plant)))
    limited = np.isfinite(hi)  # relative joints (the base joint is unlimited)
    exc = float(np.max(np.abs(X[:, :nq][:, limited]))) if limited.any() else 0.0
    return Resimulation(
        passed=bool(goal and torque_ok and joint_ok and correction_ok),
        max_abs_torque=max_tau,
        torque_within_limits=torque_ok,
        max_joint_excursion=exc,
        joint_limits_ok=joint_ok,
        final_com_angle_error=ang,
        final_com_distance=r,
        goal_reached=bool(goal),
        max_state_deviation=dev,
        t=ts,
        x=X,
        feedback=gains is not None,
        max_correction=correction,
        correction_ok=correction_ok,
    )


def effort_limits(plant) -> np.ndarray:
    """The actuators' effort limits (N m or N), in actuation-port order (Drake's
    ``GetEffortUpperLimits``, indexed by actuator)."""
    return np.asarray(plant.GetEffortUpperLimits(), float)


def torques_within_limits(plant, u: np.ndarray) -> bool:
    """Every held torque of ``u`` (pieces × actuators) within the actuators' effort limits."""
    return bool(np.all(np.abs(u) <= effort_limits(plant)))


#: The largest feedback correction a plan may need in the stabilized replay, as a fraction of
#: each actuator's effort limit, and at least that many N m (:func:`correction_bound`): 2e-4
#: N m at 2 N m. Plans of the planner need 1e-10 .. 1e-5 N m (integration error, which does
#: not shrink with the limit, hence the floor); a 5e-3 N m torque error or a 1 % mass error
#: needs far more. A defect below the bound on an interval is not told from rounding.
CORRECTION_MAX = 1e-4


def correction_bound(plant) -> np.ndarray:
    """Per actuator: :data:`CORRECTION_MAX` times its effort limit, at least
    :data:`CORRECTION_MAX` N m (an unlimited actuator: that floor)."""
    limit = effort_limits(plant)
    return CORRECTION_MAX * np.where(np.isfinite(limit), np.maximum(limit, 1.0), 1.0)


#: Integrator accuracies a verified plan must pass at (error-controlled RK5): a chaotic plan
#: whose end depends on integration error passes at one and fails at another.
VERIFY_ACCURACIES = (1e-8, 1e-10, 1e-12)


@dataclass
class Verification:
    """Drake's verdict on a plan at several integrator accuracies (:func:`verify`)."""

    passed: bool
    runs: dict  # accuracy -> Resimulation
    # Stabilized by the plan's own gains (else open loop, and feedback_note says why when
    # feedback was asked for), and the gains' design time.
    feedback: bool = False
    feedback_note: str = ""
    gains_design_s: float = 0.0
    # Why the gains could not be designed when that fails the plan (it leaves the joint limits
    # in the planner's own model), else "".
    design_failure: str = ""

    @property
    def strictest(self) -> Resimulation:
        """The run at the tightest accuracy."""
        return self.runs[min(self.runs)]

    @property
    def deciding_accuracy(self) -> float:
        """The accuracy whose run decided the verdict: the tightest if every run passed, else
        the tightest of those that failed."""
        failed = [a for a, r in self.runs.items() if not r.passed]
        return min(failed) if failed else min(self.runs)

    @property
    def deciding(self) -> Resimulation:
        """The run at :attr:`deciding_accuracy` (for a failed plan, a run that failed)."""
        return self.runs[self.deciding_accuracy]

    def failure_reason(self) -> str:
        """Why the plan failed, with the accuracies it failed at ("" if it passed)."""
        failed = sorted(a for a, r in self.runs.items() if not r.passed)
        why = [self.design_failure] if self.design_failure else []
        why += [f"at accuracy {a:g}: {self.runs[a].failure_reason()}" for a in failed]
        return "; ".join(why)

    def summary(self) -> dict:
        """The deciding run's summary (:attr:`deciding`, its ``accuracy``) with ``passed`` over
        all accuracies, and every run's summary under ``by_accuracy`` (keys like
        ``"1e-08"``)."""
        out = self.deciding.summary()
        out["passed"] = bool(self.passed)
        out["accuracy"] = self.deciding_accuracy
        out["feedback"] = bool(self.feedback)
        # The largest correction of any accuracy's run (the loosest accuracy's, as a rule).
        out["largest_correction"] = max(r.max_correction for r in self.runs.values())
        if self.feedback_note:
            out["feedback_note"] = self.feedback_note
        if self.design_failure:
            out["design_failure"] = self.design_failure
        out["by_accuracy"] = {f"{a:.0e}": r.summary() for a, r in sorted(self.runs.items())}
        return out


def plan_gains(plant, plan: Plan):
    """``(gains, note, failure)``: the plan's gains on ``plant``'s kernel
    (:func:`~tspfl_drake.planning.gains.design_plan_gains`), or None with a note when the plan
    cannot carry them (a collocation plan: replay it open loop), and with a failure
    too when the kernel leaves the joint limits along the plan (it is no trajectory within
    them).

    Raises:
      PlanModelMismatchError: as :func:`resimulate`.
    """
    check_plant_matches(plant, plan)
    try:
        return design_plan_gains(PlanarChainKernel.from_plant(plant), plan), "", ""
    except NoKnotsError as e:
        return None, f"replayed open loop: {e}", ""
    except GainDesignError as e:
        return None, f"replayed open loop: {e}", str(e)


def verify(
    plant,
    plan: Plan,
    *,
    accuracies=VERIFY_ACCURACIES,
    workers: int | None = None,
    feedback: bool = True,
    **options,
) -> Verification:
    """:func:`resimulate` at every accuracy of ``accuracies``; the plan passes only if it passes
    at all of them (``options``: the goal tolerances and sampling of :func:`resimulate`).

    With ``feedback`` (the default) every replay is stabilized by the plan's discrete TVLQR
    (:func:`~tspfl_drake.planning.gains.design_plan_gains` on the plant's planar-chain kernel,
    designed once) and a correction beyond :data:`CORRECTION_MAX` fails the plan: the verdict
    is whether the plan is a trajectory of the plant within its limits, which integration error
    cannot decide. A DirectCollocation plan (torque pieces between its knots, or marked as a
    collocation: :func:`~tspfl_drake.planning.gains.knot_states`) cannot carry the gains and
    is replayed open loop, as with ``feedback=False``; the verification's ``feedback_note``
    says so.

    The replays are independent and run in ``workers`` threads (default: one per accuracy, at
    most one per core; Drake's Simulator releases the GIL while it integrates), the tightest
    accuracy, the longest, first. Each replay has its own Simulator, so the verdict and every
    number in it are those of the serial run (``workers=1``).

    Raises:
      ValueError: no accuracies, or one that is not a positive number below 1, or ``workers``
        not a positive integer.
      PlanModelMismatchError: as :func:`resimulate`.
    """
    accuracies = tuple(accuracies)
    if not accuracies or not all(isinstance(a, float | int) and 0 < a < 1 for a in accuracies):
        raise ValueError(f"accuracies must be numbers in (0, 1), got {accuracies!r}")
    order = sorted({float(a) for a in accuracies})
    gains, note, broken = plan_gains(plant, plan) if feedback else (None, "", "")
    done = in_threads(
        lambda a: resimulate(plant, plan, accuracy=a, gains=gains, **options), order, workers
    )
    runs = dict(zip(order, done))
    return Verification(
        passed=all(r.passed for r in runs.values()) and not broken,
        runs=runs,
        feedback=gains is not None,
        feedback_note=note,
        gains_design_s=gains.design_s if gains is not None else 0.0,
        design_failure=broken,
    )


def in_threads(fn, items, workers: int | None = None) -> list:
    """``[fn(item) for item in items]``, run in ``workers`` threads (default: one per item, at
    most one per core), results in the order of ``items``, the first exception raised. For
    replays in Drake's Simulator, which releases the GIL while it integrates."""
    items = list(items)
    if workers is None:
        workers = max(1, min(len(items), os.cpu_count() or 1))
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if workers == 1 or len(items) <= 1:
        return [fn(item) for item in items]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(fn, items))
