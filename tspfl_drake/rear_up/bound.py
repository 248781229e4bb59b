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
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from tspfl_drake.errors import ModelParameterError, NoPathFoundError
from tspfl_drake.files import atomic_write, save_npz
from tspfl_drake.planning.search import plan
from tspfl_drake.rear_up.body_shift import landed_pose, set_down_pose
from tspfl_drake.rear_up.execution import (
    DesiredMotion,
    _servo_log,
    build_execution,
    stop_pose,
)
from tspfl_drake.rear_up.problem import RearUpPlan, RearUpProblem
from tspfl_drake.rear_up.run import jsonable
from tspfl_drake.rear_up.set_down import SetDownSettings
from tspfl_drake.rear_up.step import StepUpProblem
from tspfl_drake.rear_up.step_config import StepGoal, StepUpConfig
from tspfl_drake.rear_up.step_plan import StepUpMotion
from tspfl_drake.rear_up.step_run import _desired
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
    about 0.02-0.03 m) and ``shift_speed`` (m/s: the later weight shifts' pace in x and z, with
    0.2 rad/s of pitch; they move the body about a body length). ``restarts``: seeds tried
    after a half's own (``planner.seed`` + 10 k for half k)."""

    strides: int = 3
    reach: float = 0.02
    shift_speed: float = 0.066
    # The foot ends within 1 cm of its target, at most 3 cm above the ground: on flat ground a
    # plan that only pitches the body up already hovers the foot inside the step-up's window.
    step_goal: StepGoal = field(default_factory=lambda: StepGoal(hover_max=0.03, x_tolerance=0.01))

    def validate(self) -> BoundConfig:
        super().validate()
        if not (isinstance(self.strides, int) and 1 <= self.strides <= 50):
            raise ModelParameterError(f"BoundConfig.strides must be 1..50: {self.strides!r}")
        for name, lo, hi in (("reach", 0.0, 0.06), ("shift_speed", 0.0, 1.0)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and lo < value <= hi):
                raise ModelParameterError(f"BoundConfig.{name} must be in ({lo}, {hi}]: {value!r}")
        return self


class FlatStrideProblem(StepUpProblem):
    """A lift on flat ground: from ``q_start`` at rest until the free foot hovers
    ``reach`` (m, template x; negative: towards the pivot) from where it stood."""

    def __init__(self, plant, config: BoundConfig, q_start: np.ndarray, reach: float):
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
        phases = {"weight_shift": (0.0, t1), "lift": (t1, t2), "landing": (t2, t3)}
        # step_run's desired path names the lift "rear_up".
        motion = StepUpMotion(q_stop, q_land, None, {**phases, "rear_up": (t1, t2)})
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
    servo = _servo_log(ex, sim.get_context())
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
        t_start=t0 + half.motion.phases["lift"][1],
        surface_z=lambda x: 0.0,
        reach=config.drop.reach,
        clearance=config.drop.clearance,
    )
    return build_execution(
        _shifted(_desired(half.plan, half.motion, config, half.pivot), t0),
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
    desired = _shifted(_desired(half.plan, half.motion, config, half.pivot), t0)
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
        """Writes ``out_dir/log.npz`` and ``out_dir/report.json``, each atomically."""
        out = Path(out_dir)
        log = save_npz(
            out / "log.npz",
            t=self.t,
            x=self.x,
            position_names=np.array(self.position_names, dtype=str),
        )
        text = json.dumps(self.report, indent=2, sort_keys=True) + "\n"
        return log, atomic_write(out / "report.json", text)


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


def bound_report(plant, config: BoundConfig, halves, t, X, demand) -> dict:
    """Metrics of the gait: per half its pivot, plan and servo demand per phase, the lifting
    and the pivot feet's highest point (sphere bottom above the ground) and the feet's x after
    it; strides (the pairs of halves completed before the run ended or fell), the distance the
    feet and the body travelled, the speed in m/s and body lengths per second; fell
    (``config.fall``), and ``flight_phase`` (false: a pair of feet is always down)."""
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    body = plant.GetBodyByName("body", inst)
    r = sagittal_parameters().foot_radius
    nq = plant.num_positions()
    P, rpy, B = [], [], []
    for x in X:
        plant.SetPositions(ctx, x[:nq])
        P.append([feet[leg].CalcPoseInWorld(ctx).translation() for leg in LEGS])
        X_WB = body.EvalPoseInWorld(ctx)
        rpy.append(RollPitchYaw(X_WB.rotation()).vector())
        B.append(X_WB.translation())
    P, rpy, B = np.array(P), np.array(rpy), np.array(B)
    fall = config.fall
    down = (
        (B[:, 2] < fall.height) | (np.abs(rpy[:, 0]) > fall.roll) | (np.abs(rpy[:, 1]) > fall.pitch)
    )
    fell = bool(down.any())
    t_fall = float(t[np.argmax(down)]) if fell else math.inf
    ends = {"back": [LEGS.index(f"back_{s}") for s in ("left", "right")]}
    ends["front"] = [LEGS.index(f"front_{s}") for s in ("left", "right")]
    rows = []
    for half, (t0, ts, ratio) in zip(halves, demand, strict=True):
        span = (t >= t0 - 1e-9) & (t <= t0 + half.t_final + 1e-9)
        free = "front" if half.pivot == "back" else "back"
        phases = {}
        for name in ("weight_shift", "lift", "landing"):
            a, b = half.motion.phases[name]
            m = (ts > t0 + a + 1e-9) & (ts <= t0 + b + 1e-9)
            phases[name] = float(ratio[m].max()) if m.any() else None
        rows.append(
            dict(
                pivot=half.pivot,
                start_s=float(t0),
                end_s=float(t0 + half.t_final),
                seed=int(half.plan.stats["seed"]),
                failed_seeds=int(half.plan.stats["failed_seeds"]),
                plan_wall_s=float(half.plan.wall_s),
                plan_duration_s=float(half.plan.duration),
                max_demand_ratio=phases,
                lifted_feet_max_height=float(P[span][:, ends[free], 2].max() - r),
                pivot_feet_max_height=float(P[span][:, ends[half.pivot], 2].max() - r),
                feet_x_after={leg: float(P[span][-1, i, 0]) for i, leg in enumerate(LEGS)},
            )
        )
    moved = P[-1, :, 0] - P[0, :, 0]
    duration = float(t[-1] - t[0])
    length = body_length()
    distance = float(moved.mean())
    all_ratios = np.concatenate([d[2].max(axis=1) for d in demand])
    # Strides done: whole pairs of halves that ended before the run did and before any fall.
    end = min(float(t[-1]) + config.execution.log_period, t_fall)
    done = sum(1 for row in rows if row["end_s"] <= end + 1e-9)
    return dict(
        strides=done // 2,
        halves=rows,
        flight_phase=False,
        fell=fell,
        duration_s=duration,
        feet_distance_m={leg: float(d) for leg, d in zip(LEGS, moved, strict=True)},
        distance_m=distance,
        body_distance_m=float(B[-1, 0] - B[0, 0]),
        speed_m_per_s=distance / duration,
        body_length_m=length,
        speed_body_lengths_per_s=distance / duration / length,
        max_demand_ratio=float(all_ratios.max()),
        min_body_height=float(B[:, 2].min()),
        max_abs_yaw=float(np.abs(rpy[:, 2]).max()),
        config=dict(strides=config.strides, reach=config.reach, shift_speed=config.shift_speed),
        seed=int(config.planner.seed),
        planning_wall_s=float(sum(h.plan.wall_s for h in halves)),
        note="no flight phase: a rocking gait, one pair of feet always down",
    )
