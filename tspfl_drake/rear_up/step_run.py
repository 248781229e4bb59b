"""The step-up pipeline: plan in the template, execute on the 3-D robot in front of the step,
report (:func:`run_step_up`).

Phases, each a segment of the servos' desired joint path:

1. **weight shift** on four feet (as the rear-up's);
2. **rear-up** over the step, the template plan of :mod:`tspfl_drake.rear_up.step` (its
   torques as feedforward): the front feet end hovering over the top past the edge;
3. **landing**: the joints come to rest (``execution.stop_time``) and are held for
   ``drop.settle``; the robot tips the last centimetres onto its front feet, which rest on
   the step from then on;
4. **body shift** (``body_shift``): with the four feet where the template put them, the body
   moves forward and up over the edge, quasi-statically; then the pose is held.

The robot ends with its front feet on the step and its back feet on the ground in front of it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.rear_up.execution import (
    DesiredMotion,
    LittleDogExecution,
    LittleDogLog,
    build_execution,
    joint_map,
    plan_feedforward,
    plan_knots,
    run_execution,
)
from tspfl_drake.rear_up.problem import RearUpPlan
from tspfl_drake.rear_up.run import jsonable, save_run
from tspfl_drake.rear_up.set_down import SetDownSettings
from tspfl_drake.rear_up.step import landing_x
from tspfl_drake.rear_up.step_config import StepUpConfig
from tspfl_drake.rear_up.step_plan import StepUpMotion, planned_step_up, step_up_motion
from tspfl_drake.rear_up.step_report import step_report
from tspfl_drake.rear_up.weight_shift import WeightShift, weight_shift_trajectory


def step_up_desired(
    step_plan: RearUpPlan, motion: StepUpMotion, config: StepUpConfig, pivot="back"
):
    """The servos' desired motion of a planned lift and its landing (``desired(joint names)``
    for :func:`~tspfl_drake.rear_up.execution.build_execution`): the weight shift and the plan's
    knots, the stop at ``motion.q_stop``, and, with a body shift, the landed pose and the
    shift; ``pivot``: the feet the lift pivots on (``"front"``: planned in the mirrored
    template). ``motion.phases`` needs ``"rear_up"`` (the lift) and ``"landing"``."""

    def desired(joint_names):
        mapped = joint_map(joint_names, pivot)
        t, Q, V = plan_knots(step_plan, joint_names, pivot)
        rest = [0.0] * len(joint_names)
        if "rear_up" not in motion.phases:  # a run that ends during the weight shift
            q_traj = PiecewisePolynomial.CubicHermite(np.array(t), np.array(Q).T, np.array(V).T)
            t_final = float(t[-1]) + max(config.execution.hold, config.execution.time_step)
            u_traj = plan_feedforward(step_plan, joint_names, config, t_final, pivot)
            return DesiredMotion(q_traj, float(t[-1]), u_traj, t_final, t_stance_end=t_final)
        t2 = motion.phases["rear_up"][1]
        t.append(t2 + config.execution.stop_time)
        Q.append(mapped(motion.q_stop))
        V.append(rest)
        t3 = motion.phases["landing"][1]
        if motion.shift is not None:  # its first sample is the landed pose (the same joints)
            t.append(t3)
            Q.append(mapped(motion.q_land))
            V.append(rest)
            t += list(t3 + motion.shift.t[1:])
            Q += [mapped(q) for q in motion.shift.q[1:]]
            V += [mapped(v) for v in motion.shift.v[1:]]
        t_final = max(motion.t_final, t[-1])
        q_traj = PiecewisePolynomial.CubicHermite(np.array(t), np.array(Q).T, np.array(V).T)
        u_traj = plan_feedforward(step_plan, joint_names, config, t_final, pivot)
        t1 = motion.phases["weight_shift"][1]  # the rear-up's start
        return DesiredMotion(q_traj, float(t[-1]), u_traj, t_final, t_stance_end=t1)

    return desired


def weight_shift_only(shift: WeightShift) -> RearUpPlan:
    """A stand-in plan that holds the weight shift's last pose: for a run that ends before
    the rear-up (``stats["weight_shift_only"]``)."""
    x = np.concatenate([shift.q[-1], np.zeros_like(shift.q[-1])])[None]
    return RearUpPlan(
        t=np.zeros(1),
        x=x,
        u=np.zeros((0, 4)),
        v=np.zeros((0, 2)),
        stats=dict(nodes_simulated=0, weight_shift_only=True),
        wall_s=0.0,
        weight_shift=shift,
    )


@dataclass
class StepUpResult:
    """Everything :func:`run_step_up` produced: the plan and the template poses after it, the
    3-D log (``t``, ``x``: full plant state per sample, ``position_names``), the report and the
    run's plant."""

    plan: RearUpPlan
    motion: StepUpMotion
    t: np.ndarray
    x: np.ndarray
    position_names: list[str]
    report: dict
    log: LittleDogLog
    plant: MultibodyPlant  # the 3-D plant of the run (its actuators hold the servo gains)

    def save(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Writes ``out_dir/log.npz`` (t, x, position_names) and ``out_dir/report.json``, each
        atomically."""
        return save_run(out_dir, self.t, self.x, self.position_names, self.report)


def build_step_up_execution(
    step_plan: RearUpPlan, config: StepUpConfig, *, meshcat=None, motion: StepUpMotion | None = None
) -> tuple[LittleDogExecution, StepUpMotion]:
    """The 3-D execution diagram of a planned step-up (the step in the scene, the set-down
    servo if ``drop.servo``) and the template motion it follows (``motion``: the plan's
    :func:`~tspfl_drake.rear_up.step_plan.step_up_motion` under ``config``, if already
    derived)."""
    config.validate()
    if motion is None and step_plan.stats.get("weight_shift_only"):
        ws = step_plan.weight_shift
        q = ws.q[-1]
        motion = StepUpMotion(q, q, None, {"weight_shift": (0.0, ws.end_time)})
    elif motion is None:
        motion = step_up_motion(step_plan, config)
    s = config.step
    t_set_down = motion.phases["rear_up"][1] if "rear_up" in motion.phases else math.inf
    set_down = SetDownSettings(
        t_start=t_set_down,
        surface_z=lambda x: s.height if s.x_edge <= x <= s.x_edge + s.depth else 0.0,
        reach=config.drop.reach,
        clearance=config.drop.clearance,
    )
    ex = build_execution(
        step_up_desired(step_plan, motion, config),
        config,
        meshcat=meshcat,
        step=config.step,
        set_down=set_down if config.drop.servo else None,
        name="littledog_step_up",
    )
    return ex, motion


def run_step_up(
    config: StepUpConfig | None = None,
    *,
    meshcat=None,
    step_plan: RearUpPlan | None = None,
    on_simulator=None,
    until: float | None = None,
) -> StepUpResult:
    """Plans the step-up, executes it on the 3-D LittleDog in front of the step and reports it
    (see the module docstring).

    Args:
      config: settings; defaults to :class:`~tspfl_drake.rear_up.step_config.StepUpConfig`.
      meshcat: optional Meshcat for the 3-D run (never started here); the step is drawn too.
      step_plan: reuse a plan of :func:`~tspfl_drake.rear_up.step.plan_step_up`.
      on_simulator: called with the Simulator before it advances.
      until: stop the 3-D run at this time (s) instead of at the motion's end.
    Raises:
      ModelParameterError: the step overlaps the robot's stance, or no landing / body shift
        exists for it.
      NoPathFoundError: the planner found no step-up (nothing is executed then).
    """
    config = (config or StepUpConfig()).validate()
    if step_plan is None:
        shift = weight_shift_trajectory(config)
        # A run that ends before the rear-up starts needs no plan (a smoke run).
        ends_early = until is not None and until < shift.end_time
        step_plan, motion = (
            (weight_shift_only(shift), None) if ends_early else planned_step_up(config)
        )
    else:
        motion = None
    ex, motion = build_step_up_execution(step_plan, config, meshcat=meshcat, motion=motion)
    ws = step_plan.weight_shift
    log = run_execution(ex, ws.q[0], ws.v[0], on_simulator=on_simulator, until=until)
    dog = step_report(log, config, motion.phases)
    stats = step_plan.stats
    plan_report = dict(
        wall_s=step_plan.wall_s,
        nodes_simulated=stats["nodes_simulated"],
        depth=len(step_plan.u),
        duration=step_plan.duration,
        landing_x=landing_x(config),
        seed=stats.get("seed", config.planner.seed),
        failed_seeds=int(stats.get("failed_seeds", 0)),
        max_torque=float(np.max(np.abs(step_plan.u), initial=0.0)),
        weight_shift_only=bool(stats.get("weight_shift_only", False)),
    )
    report = jsonable(dict(plan=plan_report, littledog=dog, config=asdict(config)))
    return StepUpResult(
        plan=step_plan,
        motion=motion,
        t=log.t,
        x=log.x,
        position_names=log.position_names,
        report=report,
        log=log,
        plant=ex.plant,
    )
