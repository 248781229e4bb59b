"""The rear-up pipeline: plan in the template, execute on the 3-D robot, re-simulate on the
sagittal plant, report both (:func:`run_rear_up`)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tspfl_drake.files import atomic_write, save_npz
from tspfl_drake.rear_up.config import RearUpConfig
from tspfl_drake.rear_up.execution import LittleDogLog, simulate_littledog, simulate_sagittal
from tspfl_drake.rear_up.problem import RearUpPlan, RearUpProblem, plan_rear_up
from tspfl_drake.rear_up.report import littledog_report, sagittal_report
from tspfl_drake.rear_up.rolling import simulate_rolling
from tspfl_drake.rear_up.template import make_sagittal_plant


@dataclass
class RearUpResult:
    """Everything :func:`run_rear_up` produced.

    Attributes:
      plan: the sagittal plan.
      t, x, position_names: the 3-D log (``x[i]``: the plant's full state at ``t[i]``,
        positions then velocities in the plant's order; ``position_names`` its position names).
      report: ``{"plan": ..., "littledog": ..., "sagittal": ..., "gap": ...}`` (JSON-ready).
      log: the full :class:`LittleDogLog` (the servos' command, state and Drake's actuation at
        every plant step in ``log.servo``).
      sagittal: the sagittal re-simulation (``t``, ``x``, ``u``).
    """

    plan: RearUpPlan
    t: np.ndarray
    x: np.ndarray
    position_names: list[str]
    report: dict
    log: LittleDogLog
    sagittal: dict

    def save(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Writes ``out_dir/log.npz`` (t, x, position_names) and ``out_dir/report.json``, each
        atomically (a temporary file in ``out_dir``, then ``os.replace``)."""
        return save_run(out_dir, self.t, self.x, self.position_names, self.report)


def save_run(out_dir, t, x, position_names, report) -> tuple[Path, Path]:
    """Writes a LittleDog run's ``out_dir/log.npz`` (t, x, position_names) and
    ``out_dir/report.json``, each atomically; returns both paths."""
    out = Path(out_dir)
    log_path = save_npz(
        out / "log.npz", t=t, x=x, position_names=np.array(position_names, dtype=str)
    )
    text = json.dumps(report, indent=2, sort_keys=True) + "\n"
    return log_path, atomic_write(out / "report.json", text)


def jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else str(float(obj))
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    return obj


def run_rear_up(
    config: RearUpConfig | None = None,
    *,
    meshcat=None,
    rear_up_plan: RearUpPlan | None = None,
    on_simulator=None,
    until: float | None = None,
) -> RearUpResult:
    """Plans the rear-up, executes it on the 3-D LittleDog, re-simulates it on the sagittal
    plant and reports both (see :mod:`tspfl_drake.rear_up`).

    Args:
      config: settings; defaults to :class:`RearUpConfig`.
      meshcat: optional Meshcat for the 3-D run (never started here).
      rear_up_plan: reuse a plan instead of planning.
      on_simulator: called with the 3-D run's Simulator before it advances.
      until: end the 3-D run at this time (s) if that is before the motion's end.
    Raises:
      NoPathFoundError: the planner found no rear-up (nothing is executed then).
    """
    config = (config or RearUpConfig()).validate()
    rear_up_plan = rear_up_plan or plan_rear_up(config)
    log = simulate_littledog(
        rear_up_plan, config, meshcat=meshcat, on_simulator=on_simulator, until=until
    )
    # The template's own re-simulation: rolling back feet if the plan was made with them.
    resim = (
        simulate_rolling(rear_up_plan)
        if config.goal.rolling_feet
        else simulate_sagittal(rear_up_plan)
    )
    ws = rear_up_plan.weight_shift
    t1 = ws.end_time if ws is not None else 0.0
    dog = littledog_report(log, config, t1 + rear_up_plan.duration, t1)
    sag = sagittal_report(rear_up_plan, config, resim)
    stats = rear_up_plan.stats
    plan_report = dict(
        wall_s=rear_up_plan.wall_s,
        nodes_simulated=stats["nodes_simulated"],
        depth=len(rear_up_plan.u),
        duration=rear_up_plan.duration,
        weight_shift_duration=ws.duration if ws is not None else 0.0,
        weight_shift_settle=ws.settle if ws is not None else 0.0,
        weight_shift_body_end=ws.body[-1] if ws is not None else None,
        com_x_at_plan_start=float(
            RearUpProblem(make_sagittal_plant(), config, rear_up_plan.x[0, :5]).goal_parts(
                rear_up_plan.x[:1, :5]
            )["com_x"][0]
        ),
        seed=config.planner.seed,
        max_torque=float(np.max(np.abs(rear_up_plan.u))),
        rejected_torque=stats["rejected_torque"],
        rejected_joint_limit=stats["rejected_joint_limit"],
        rejected_constraint=stats.get("rejected_constraint", 0),
    )
    keys = ("front_foot_height_at_plan_end", "body_pitch_at_plan_end", "max_body_pitch")
    gap = {f"{k} (3-D minus sagittal)": dog[k] - sag[k] for k in keys}
    gap["max_back_foot_slip (3-D; the sagittal pivot rolls or is pinned)"] = dog[
        "max_back_foot_slip"
    ]
    cfg = asdict(config)
    report = jsonable(dict(plan=plan_report, littledog=dog, sagittal=sag, gap=gap, config=cfg))
    return RearUpResult(
        plan=rear_up_plan,
        t=log.t,
        x=log.x,
        position_names=log.position_names,
        report=report,
        log=log,
        sagittal=resim,
    )
