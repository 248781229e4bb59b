"""LittleDog's bound, as far as the template takes it: a rocking gait on flat ground that pivots
on the back feet, then on the front feet, with no flight phase (:func:`run_bound`).

Each half-stride is the step-up's rear-up on flat ground, on one pair of feet:

1. **weight shift** on four feet, quasi-static, until the COM is just inside the pivot feet
   (the first one is the rear-up's, from the nominal stance; later ones start from the
   measured 3-D pose, :func:`stance_shift`). All legs are stiff while they carry the body;
2. **lift**: Algorithms 1 + 2 in the sagittal template carry the free feet ``reach`` ahead of
   where they stood, to hover over the ground (:class:`FlatStrideProblem`, Theorem 2's null
   space places the foot), then the joints come to rest and the set-down servo reaches the
   feet down (:class:`~tspfl_drake.rear_up.set_down.FrontFootSetDown`). The free legs are the
   compliant ones from the lift on.

On the front feet the motion is planned in the mirrored template: LittleDog is symmetric front
to back in the plane (the front-pivot chain at (-q, -v, -u) moves as the back-pivot one at
(q, v, u), mirrored; ``tests/test_littledog.py``), so the template plans it as a rear-up and
:func:`~tspfl_drake.rear_up.execution.joint_map` with ``pivot="front"`` maps it onto the robot.
Every part is one run of Drake's Simulator on the 3-D robot, started from the state the
previous run ended in, on one clock.

A bound also has a flight phase between the two stances; the template has no floating base,
so this gait keeps a pair of feet on the ground at every instant (report ``flight_phase``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from tspfl_drake.errors import ModelParameterError, NoPathFoundError
from tspfl_drake.planning.search import plan
from tspfl_drake.rear_up.body_shift import landed_pose, set_down_pose
from tspfl_drake.rear_up.execution import (
    DesiredMotion,
    build_execution,
    lifting_end,
    servo_log,
    stop_pose,
)
from tspfl_drake.rear_up.problem import RearUpPlan, RearUpProblem
from tspfl_drake.rear_up.run import jsonable, save_run
from tspfl_drake.rear_up.set_down import SetDownSettings
from tspfl_drake.rear_up.step import StepUpProblem
from tspfl_drake.rear_up.step_config import StepGoal, StepUpConfig
from tspfl_drake.rear_up.step_plan import StepUpMotion
from tspfl_drake.rear_up.step_run import step_up_desired
from tspfl_drake.rear_up.stride_shift import chain_state, stance_shift
from tspfl_drake.rear_up.template import body_outline, make_sagittal_plant
from tspfl_drake.rear_up.terrain import Terrain
from tspfl_drake.rear_up.weight_shift import weight_shift_trajectory
from tspfl_drake.robots.littledog import LEGS, LITTLEDOG_MODEL_NAME, make_littledog_plant
from tspfl_drake.robots.littledog_poses import set_littledog_from_sagittal
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters


@dataclass
class BoundConfig(StepUpConfig):
    """The rocking bound's settings: the step-up's parts (its ``step`` and ``body_shift`` are
    not used), ``strides`` (each a half on the back feet and one on the front feet), ``reach``
    (m: how far ahead of where they stood each lift carries the free feet; the spans it leaves
    must still let a four-foot shift bring the COM over the other feet, which limits it to
    about 0.02-0.03 m), ``shift_speed`` (m/s: the later weight shifts' pace in x and z, with
    0.2 rad/s of pitch; they move the body about a body length; above about 0.15 m/s the pitch
    rate and ``weight_shift.duration`` set the pace instead) and ``com_inset`` (m: how far
    inside the new pivot feet, towards the other pair, the later weight shifts put the COM; the
    window is ``weight_shift.com_x`` wide from there). ``restarts``: seeds tried after a half's
    own (``planner.seed`` + 10 k for half k)."""

    strides: int = 3
    reach: float = 0.02
    # 0.066 m/s until 2026-12-25: at 0.12 the 3 strides take 16 s instead of 23-24 s, with
    # the same seeds walking (docs/littledog.md, "Bounding").
    shift_speed: float = 0.12
    # A COM 2 mm inside the front feet left the robot balanced on them after the back feet
    # were set down, and 1 of 10 seeds tipped over forward at the next shift; from 6 mm in, the
    # robot rocks back onto the set-down feet (docs/littledog.md, "Bounding").
    com_inset: float = 0.006
    # The foot ends within 1 cm of its target, at most 3 cm above the ground: on flat ground a
    # plan that only pitches the body up already hovers the foot inside the step-up's window.
    step_goal: StepGoal = field(default_factory=lambda: StepGoal(hover_max=0.03, x_tolerance=0.01))

    def validate(self) -> BoundConfig:
        super().validate()
        strides = self.strides
        if isinstance(strides, bool) or not isinstance(strides, numbers.Integral):
            raise ModelParameterError(f"BoundConfig.strides must be a whole number: {strides!r}")
        if not 1 <= strides <= 50:
            raise ModelParameterError(f"BoundConfig.strides must be 1..50: {int(strides)}")
        for name, lo, hi in (
            ("reach", 0.0, 0.06),
            ("shift_speed", 0.0, 1.0),
            ("com_inset", 0.0, 0.03),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ModelParameterError(f"BoundConfig.{name} must be a number: {value!r}")
            if not (math.isfinite(value) and lo < value <= hi):
                raise ModelParameterError(
                    f"BoundConfig.{name} must be in ({lo}, {hi}]: {float(value)}"
                )
        if self.restarts > 9:  # half k's seeds start at planner.seed + 10 k
            raise ModelParameterError(
                f"BoundConfig.restarts must be at most 9 (half k starts at seed + 10 k): "
                f"{self.restarts}"
            )
        return self


class FlatStrideProblem(StepUpProblem):
    """A lift on flat ground: from ``q_start`` at rest until the free foot hovers
    ``reach`` (m, template x; negative: towards the pivot) from where it stood."""

    def __init__(self, plant, config: BoundConfig, q_start: np.ndarray, reach: float):
        # The step-up's goal and foot task without its step: the rear-up's problem on flat
        # ground (StepUpProblem's own __init__ would add the step's terrain).
        RearUpProblem.__init__(self, plant, config, q_start, terrain=Terrain.flat())
        p, _ = self.foot_state(self.q0[None], np.zeros((1, len(self.q0))))
        self.target_x = float(p[0, 0] + reach)


@dataclass
class HalfStride:
    """One half-stride: its pivot, the plan (its ``weight_shift`` holds phase 1), the template
    poses after it and its phase times (from the half's own start)."""

    pivot: str
    plan: RearUpPlan
    motion: StepUpMotion
    target_x: float

    @property
    def t_final(self) -> float:
        return self.motion.t_final


def plan_half(config: BoundConfig, q_start, pivot: str, seed: int, *, first: bool) -> HalfStride:
    """Plans one half-stride from the template pose ``q_start`` at rest (``first``: from the
    nominal stance with the rear-up's weight shift).

    Raises:
      NoPathFoundError: no seed of ``seed`` .. ``seed + restarts`` found a lift.
      ModelParameterError: no weight shift from ``q_start`` keeps the margins.
    """
    plant = make_sagittal_plant()
    shift = weight_shift_trajectory(config) if first else stance_shift(q_start, config)
    reach = config.reach if pivot == "back" else -config.reach  # mirrored: towards the pivot
    problem = FlatStrideProblem(plant, config, shift.q[-1], reach)
    t0 = time.perf_counter()
    failures = []
    for s in range(seed, seed + config.restarts + 1):
        search = dataclasses.replace(config.planner, seed=s)
        try:
            result = plan(plant, problem, search, rollout=problem.rollout(plant, search))
        except NoPathFoundError as e:
            failures.append(str(e))
            continue
        t = np.concatenate([[0.0], np.cumsum(result.durations)])
        stats = {**result.stats, "seed": s, "failed_seeds": len(failures)}
        p = RearUpPlan(t, result.x, result.u, result.v, stats, time.perf_counter() - t0, shift)
        q_stop = stop_pose(p.x[-1], config.execution.stop_time)
        try:  # the joints' rest pose with the foot reaching the ground, if it can from there
            q_stop = set_down_pose(problem, q_stop)
        except ModelParameterError:
            pass  # the body is pitched too far for the leg: it tips onto the foot instead
        q_land = landed_pose(problem, q_stop)
        t1 = shift.end_time
        t2 = t1 + p.duration
        t3 = t2 + config.execution.stop_time + config.drop.settle
        # The lift is the step-up's "rear_up" phase (step_up_desired reads it by that name).
        phases = {"weight_shift": (0.0, t1), "rear_up": (t1, t2), "landing": (t2, t3)}
        motion = StepUpMotion(q_stop, q_land, None, phases)
        return HalfStride(pivot, p, motion, problem.target_x)
    raise NoPathFoundError(
        f"no {pivot}-pivot lift found with seeds {seed}..{seed + config.restarts}: {failures[-1]}"
    )


def _shifted(desired, t0: float):
    """``desired`` with its trajectories and times moved ``t0`` s later."""

    def at(joint_names):
        m = desired(joint_names)
        m.q_traj.shiftRight(t0)
        m.u_traj.shiftRight(t0)
        return DesiredMotion(
            m.q_traj, m.t_motion + t0, m.u_traj, m.t_final + t0, t_stance_end=m.t_stance_end + t0
        )

    return at


def _simulate(ex, x0, t0: float, t_end: float, on_simulator=None):
    sim = Simulator(ex.diagram)
    sim.get_mutable_context().SetTime(t0)
    ctx = ex.plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    ex.plant.SetPositionsAndVelocities(ctx, x0)
    sim.Initialize()
    if on_simulator is not None:
        on_simulator(sim)
    sim.AdvanceTo(t_end)
    log = ex.logger.FindLog(sim.get_context())
    servo = servo_log(ex, sim.get_context())
    ratio = np.abs(servo.demanded()) / servo.effort_limit
    return np.array(log.sample_times()), np.array(log.data()).T, servo.t, ratio


def _stiff(config: BoundConfig) -> BoundConfig:
    """``config`` with every leg's servo stiff and no stance damping (the weight shift)."""
    e = config.execution
    return dataclasses.replace(
        config,
        execution=dataclasses.replace(
            e, front_pd_kp=e.pd_kp, front_pd_kd=e.pd_kd, front_stance_damping=0.0
        ),
    )


def bound_lift_execution(half: HalfStride, config: BoundConfig, t0: float = 0.0, *, meshcat=None):
    """The 3-D execution diagram of ``half``'s lift and landing starting at time ``t0`` (the
    free legs compliant, the set-down servo on the free feet from the lift's end)."""
    set_down = SetDownSettings(
        t_start=t0 + half.motion.phases["rear_up"][1],
        surface_z=lambda x: 0.0,
        reach=config.drop.reach,
        clearance=config.drop.clearance,
    )
    return build_execution(
        _shifted(step_up_desired(half.plan, half.motion, config, half.pivot), t0),
        config,
        meshcat=meshcat,
        set_down=set_down if config.drop.servo else None,
        pivot=half.pivot,
        name="bound_lift",
    )


def run_half(
    half: HalfStride,
    config: BoundConfig,
    x0,
    t0: float,
    *,
    meshcat=None,
    sim_hook=None,
    until: float = math.inf,
):
    """Executes ``half`` on the 3-D robot from the full state ``x0`` at time ``t0`` (until
    ``until`` at the latest): the weight shift with every leg stiff, then the lift and landing
    with the free legs compliant. Returns ``(t, x, t_servo, demand_ratio, plant)`` (demand per
    plant step and actuator)."""
    desired = _shifted(step_up_desired(half.plan, half.motion, config, half.pivot), t0)
    t1 = t0 + half.motion.phases["weight_shift"][1]
    shift = build_execution(
        desired, _stiff(config), meshcat=meshcat, pivot=half.pivot, name="bound_shift"
    )
    a = _simulate(shift, x0, t0, min(t1, until), sim_hook)
    if until <= t1:
        return a[0], a[1], a[2], a[3], shift.plant
    lift = bound_lift_execution(half, config, t0, meshcat=meshcat)
    b = _simulate(lift, a[1][-1], t1, min(t0 + half.t_final, until), sim_hook)
    t = np.concatenate([a[0], b[0][1:]])
    x = np.vstack([a[1], b[1][1:]])
    return t, x, np.concatenate([a[2], b[2]]), np.vstack([a[3], b[3]]), lift.plant


@dataclass
class BoundResult:
    """The gait's halves, the 3-D log (``t``, ``x``, ``position_names``) and the report."""

    halves: list[HalfStride]
    t: np.ndarray
    x: np.ndarray
    position_names: list[str]
    report: dict

    def save(self, out_dir) -> tuple[Path, Path]:
        """Writes ``out_dir/log.npz`` (t, x, position_names) and ``out_dir/report.json``,
        each atomically."""
        return save_run(out_dir, self.t, self.x, self.position_names, self.report)


def run_bound(
    config: BoundConfig | None = None,
    *,
    meshcat=None,
    on_simulator=None,
    until: float | None = None,
) -> BoundResult:
    """Plans and executes ``config.strides`` strides of the rocking bound (module docstring),
    each half planned from where the 3-D robot is, and reports them (:func:`bound_report`);
    ``until``: stop the 3-D run at this time (s) instead (a smoke run).

    Raises:
      NoPathFoundError: a half found no lift (nothing is returned; the message names it).
      ModelParameterError: a weight shift from where the robot stood keeps no margin.
    """
    config = (config or BoundConfig()).validate()
    if until is not None and not (
        isinstance(until, numbers.Real) and math.isfinite(until) and until > 0
    ):
        raise ValueError(f"until must be a positive number of seconds or None, got {until!r}")
    halves, logs, demand = [], [], []
    x, plant, t0 = None, None, 0.0
    stop = math.inf if until is None else float(until)
    for k in range(2 * config.strides):
        if t0 >= stop:
            break
        pivot = "back" if k % 2 == 0 else "front"
        q = None if x is None else chain_state(plant, x, pivot)[0]
        try:
            half = plan_half(config, q, pivot, config.planner.seed + 10 * k, first=x is None)
        except (NoPathFoundError, ModelParameterError) as err:
            raise type(err)(f"half-stride {k} (on the {pivot} feet): {err}") from None
        if x is None:  # the nominal stance, back feet at the origin
            x = _initial_state(config, half)
        t, xs, ts, ratio, plant = run_half(
            half, config, x, t0, meshcat=meshcat, sim_hook=on_simulator, until=stop
        )
        halves.append(half)
        logs.append((t, xs) if not logs else (t[1:], xs[1:]))
        demand.append((t0, ts, ratio))
        x, t0 = xs[-1], float(t[-1])
        if _fallen(config, *_pose_log(plant, xs[::10])[1:]).any():
            break  # the report says when; nothing is planned on a robot lying down
    t = np.concatenate([a for a, _ in logs])
    X = np.vstack([b for _, b in logs])
    report = bound_report(plant, config, halves, t, X, demand)
    return BoundResult(halves, t, X, list(plant.GetPositionNames()), jsonable(report))


def _initial_state(config: BoundConfig, half: HalfStride) -> np.ndarray:
    plant = make_littledog_plant(config.execution.time_step).plant
    ctx = plant.CreateDefaultContext()
    set_littledog_from_sagittal(plant, ctx, half.plan.weight_shift.q[0])
    return plant.GetPositionsAndVelocities(ctx)


def body_length() -> float:
    """LittleDog's body length (m): the x extent of its body mesh's outline."""
    outline = body_outline()
    return float(outline[:, 0].max() - outline[:, 0].min())


#: A foot counts as off the ground when its sphere's bottom is this high (m): a standing foot
#: rests about 0.5 mm up in Drake's compliant contact.
AIRBORNE = 0.002


def _pose_log(plant, X):
    """Per sample of ``X``: the feet centres (T, 4, 3), body position (T, 3) and roll-pitch-yaw."""
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    feet = [plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS]
    body = plant.GetBodyByName("body", inst)
    nq = plant.num_positions()
    P, rpy, B = [], [], []
    for x in X:
        plant.SetPositions(ctx, x[:nq])
        P.append([f.CalcPoseInWorld(ctx).translation() for f in feet])
        X_WB = body.EvalPoseInWorld(ctx)
        rpy.append(RollPitchYaw(X_WB.rotation()).vector())
        B.append(X_WB.translation())
    return np.array(P), np.array(B), np.array(rpy)


def _fallen(config: BoundConfig, B, rpy) -> np.ndarray:
    """Per sample, whether the fall criteria (``config.fall``) hold."""
    f = config.fall
    return (B[:, 2] < f.height) | (np.abs(rpy[:, 0]) > f.roll) | (np.abs(rpy[:, 1]) > f.pitch)


def _advance(P, feet, airborne):
    """The feet's mean forward advance (m) in all, and in the steps they were off the ground."""
    dx = np.diff(P[:, feet, 0], axis=0)
    up = airborne[1:, feet] & airborne[:-1, feet]
    return float(dx.sum(axis=0).mean()), float(np.where(up, dx, 0.0).sum(axis=0).mean())


def bound_report(plant, config: BoundConfig, halves, t, X, demand) -> dict:
    """Metrics of the gait.

    Per half: its pivot, plan, the servos' largest demand per phase, how high the lifting and
    the pivot feet rose (sphere bottom above the ground), how far the lifting feet advanced in
    all and while off the ground (the rest they slid or rolled), how far the pivot feet moved
    (rolling and sliding), each foot's x after it, and whether it ran to its end.

    In all: ``strides`` (pairs of halves completed before the run ended or fell);
    ``distance_m`` (the four feet's mean advance over those strides), of which
    ``stepped_m`` off the ground, and the speed over their duration, in m/s and body lengths
    per second (None if no stride was completed); ``fell`` and ``fell_at_s``
    (``config.fall``); the largest demand; ``flight_phase`` (false: a pair of feet is always
    down)."""
    P, B, rpy = _pose_log(plant, X)
    r = sagittal_parameters().foot_radius
    airborne = P[:, :, 2] - r > AIRBORNE
    down = _fallen(config, B, rpy)
    fell = bool(down.any())
    t_fall = float(t[np.argmax(down)]) if fell else math.inf
    ends = {e: [LEGS.index(f"{e}_{s}") for s in ("left", "right")] for e in ("back", "front")}
    rows = []
    for half, (t0, ts, ratio) in zip(halves, demand, strict=True):
        span = (t >= t0 - 1e-9) & (t <= t0 + half.t_final + 1e-9)
        free = lifting_end(half.pivot)
        phases = {}
        for name, (a, b) in half.motion.phases.items():
            name = "lift" if name == "rear_up" else name
            m = (ts > t0 + a + 1e-9) & (ts <= t0 + b + 1e-9)
            phases[name] = float(ratio[m].max()) if m.any() else None
        end = float(t[span][-1])
        moved, stepped = _advance(P[span], ends[free], airborne[span])
        rows.append(
            dict(
                pivot=half.pivot,
                start_s=float(t0),
                end_s=end,
                completed=bool(end >= t0 + half.t_final - config.execution.log_period - 1e-9),
                seed=int(half.plan.stats["seed"]),
                failed_seeds=int(half.plan.stats["failed_seeds"]),
                plan_wall_s=float(half.plan.wall_s),
                plan_duration_s=float(half.plan.duration),
                max_demand_ratio=phases,
                lifted_feet_max_height=float(P[span][:, ends[free], 2].max() - r),
                pivot_feet_max_height=float(P[span][:, ends[half.pivot], 2].max() - r),
                lifted_feet_advance_m=moved,
                lifted_feet_airborne_advance_m=stepped,
                pivot_feet_advance_m=_advance(P[span], ends[half.pivot], airborne[span])[0],
                feet_x_after={leg: float(P[span][-1, i, 0]) for i, leg in enumerate(LEGS)},
            )
        )
    # Strides done: whole pairs of halves completed before any fall.
    done = 0
    while done < len(rows) and rows[done]["completed"] and rows[done]["end_s"] < t_fall:
        done += 1
    strides = done // 2
    length = body_length()
    distance = stepped = duration = speed = None
    if strides:
        last = int(np.searchsorted(t, rows[2 * strides - 1]["end_s"] - 1e-9))
        moved = P[last, :, 0] - P[0, :, 0]
        distance = float(moved.mean())
        stepped = _advance(P[: last + 1], list(range(len(LEGS))), airborne[: last + 1])[1]
        duration = float(t[last] - t[0])
        speed = distance / duration
    all_ratios = np.concatenate([d[2].max(axis=1) for d in demand])
    return dict(
        strides=strides,
        halves=rows,
        flight_phase=False,
        fell=fell,
        fell_at_s=t_fall if fell else None,
        duration_s=float(t[-1] - t[0]),
        strides_duration_s=duration,
        feet_distance_m=(
            {leg: float(d) for leg, d in zip(LEGS, moved, strict=True)} if strides else None
        ),
        distance_m=distance,
        stepped_m=stepped,
        speed_m_per_s=speed,
        body_length_m=length,
        speed_body_lengths_per_s=None if speed is None else speed / length,
        max_demand_ratio=float(all_ratios.max()),
        min_body_height=float(B[:, 2].min()),
        max_abs_yaw=float(np.abs(rpy[:, 2]).max()),
        config=dict(
            strides=config.strides,
            reach=config.reach,
            shift_speed=config.shift_speed,
            com_inset=config.com_inset,
        ),
        seed=int(config.planner.seed),
        planning_wall_s=float(sum(h.plan.wall_s for h in halves)),
        note="no flight phase: a rocking gait, one pair of feet always down",
    )
