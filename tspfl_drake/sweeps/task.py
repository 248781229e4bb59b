"""One sweep task: a plain function of plain data that plans a swing-up, has Drake judge it and,
with an execution block, runs it closed loop; it returns one results row as a plain dict.

The task builds its own plant in the process that runs it (a Dask worker, or this process with
``--workers 0``): nothing from pydrake crosses a process boundary, only the task's dict and the
row. Whatever the task raises becomes a row with status ``error`` naming the exception and where
it was raised, so one bad task never stops a sweep. A search that finds nothing is a result, not
an error: status ``done``, ``found`` false, the search's closest approach in the row.

The row's verdicts nest: ``found`` (the planner returned a plan), ``verified`` (Drake's
re-simulation, stabilized by the plan's gains, passed at every accuracy of
``VERIFY_ACCURACIES``, as ``tspfl swingup`` requires: torque and joint limits, the plan's
goal; :func:`~tspfl_drake.planning.resim.verify`), ``success`` (verified and, with an
execution block, caught: the COM stays within 0.1 rad of upright for the whole hold, or, with
``catch: none``, is within the goal's angle tolerance at the plan's end).
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from pathlib import Path

import numba
import numpy as np

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution.catch import bridged_tvlqr
from tspfl_drake.execution.plan_tracking import StateNoise
from tspfl_drake.execution.robustness import evaluate
from tspfl_drake.planning import (
    BridgeInfeasibleError,
    PlannerConfig,
    plan_from_search,
    plan_reference,
    plan_swingup,
    swingup_meta,
    verify,
)
from tspfl_drake.robots.loading import make_pendulum_plant
from tspfl_drake.robots.pendulum import paper_pendulum

#: What identifies a configuration: the rows that share these are one line of the report.
CONFIG_COLUMNS = ("pattern", "planner", "params", "torque_limit", "mode", "mass_scale")

#: What identifies a task: a results file holds at most one row per key (``--resume``).
KEY_COLUMNS = (*CONFIG_COLUMNS, "seed")

#: The columns of results.csv, in order.
COLUMNS = (
    *KEY_COLUMNS,
    "status",  # done, error (the task raised) or killed (its worker died)
    "success",
    "found",
    "verified",
    "nodes_simulated",
    "depth",
    "wall_s",  # the whole task in its worker: plant, search, re-simulation, execution
    "plan_wall_s",  # the search alone
    "duration_s",  # the plan's motion
    "max_abs_torque",  # the plan's largest torque, N m
    "com_angle_error",  # Drake's final COM angle error of a plan; the closest a failed search got
    "upright_fraction",  # a failed search: its best COM distance fraction inside the angle window
    "held_s",  # execution: time the COM stayed within 0.1 rad of upright after the plan
    "note",  # what the verdict rests on, in words
    "worker",  # host:pid that ran the task
    "error",  # status error or killed: what happened
)

#: The log sample period of the closed-loop runs, s: a hold is complete within two samples.
_HOLD_SLACK = 0.02


def task_key(row: dict) -> tuple[str, ...]:
    """A task's or row's identity as the strings results.csv holds."""
    return tuple(format_value(row.get(c)) for c in KEY_COLUMNS)


def format_value(value) -> str:
    """A cell of results.csv: floats exactly (``repr``), None as empty, one line of text."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return " ".join(str(value).split())


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def base_row(task: dict) -> dict:
    """A row with the task's key columns and nothing measured."""
    return {c: task.get(c) for c in KEY_COLUMNS}


def describe(error: BaseException) -> str:
    """``Type: message (at file:line)``, the innermost frame of the traceback."""
    frames = traceback.extract_tb(error.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    return f"{type(error).__name__}: {error}{where}"


def run_task(task: dict, threads: int = 1) -> dict:
    """Runs one task of :func:`tspfl_drake.sweeps.schema.expand`; returns its row (the
    :data:`COLUMNS` as plain values). Never raises for what the task does: an exception becomes
    a row with status ``error``.

    ``threads``: the planner kernel's threads while the task runs (restored after). One in a
    sweep: its processes are its parallelism, and the kernel's own threads (numba ``prange``)
    would compete with the other workers for the same cores. The kernel's results do not depend
    on its thread count."""
    t0 = time.perf_counter()
    row = base_row(task)
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    try:
        row.update(_run(task))
        row["status"] = "done"
    except Exception as e:  # noqa: BLE001 - one task's failure is that task's row
        row.update(status="error", success=False, error=describe(e))
    finally:
        numba.set_num_threads(before)
    row["wall_s"] = time.perf_counter() - t0
    row["worker"] = worker_name()
    return row


def _run(task: dict) -> dict:
    spec = paper_pendulum(task["pattern"], task["torque_limit"])
    plant = make_pendulum_plant(spec)
    cfg = PlannerConfig(**task["config"], pattern=task["pattern"], seed=task["seed"]).validate()
    t0 = time.perf_counter()
    try:
        result = plan_swingup(plant, cfg)
    except NoPathFoundError as e:
        st = e.stats
        return dict(
            success=False,
            found=False,
            verified=False,
            nodes_simulated=st.get("nodes_simulated"),
            depth=st.get("depth_reached"),
            plan_wall_s=time.perf_counter() - t0,
            com_angle_error=st.get("min_angle_error"),
            upright_fraction=st.get("upright_distance_fraction"),
            note=f"no plan: {e}",
        )
    plan_wall = time.perf_counter() - t0
    plan = plan_from_search(plant, result, meta=swingup_meta(cfg, result, spec))
    # Drake's verdict as `tspfl swingup` gives it: the replay at every accuracy of
    # VERIFY_ACCURACIES, with the goal the plan records.
    verdict = verify(plant, plan, workers=1)
    row = dict(
        found=True,
        verified=bool(verdict.passed),
        success=bool(verdict.passed),
        nodes_simulated=int(result.stats["nodes_simulated"]),
        depth=len(plan.u),
        plan_wall_s=plan_wall,
        duration_s=plan.duration,
        max_abs_torque=float(np.max(np.abs(plan.u))),
        com_angle_error=float(verdict.deciding.final_com_angle_error),
        note="verified" if verdict.passed else f"not verified: {verdict.failure_reason()}",
    )
    if verdict.passed and task.get("execution"):
        row.update(_execute(plant, plan, cfg, task["execution"], task["seed"]))
    return row


def _execute(plant, plan, cfg, ex: dict, seed: int) -> dict:
    """The closed-loop run of a verified plan (the execution block's settings)."""
    noise = None
    if ex["noise_q_std"] > 0 or ex["noise_v_std"] > 0:
        noise = StateNoise(q_std=ex["noise_q_std"], v_std=ex["noise_v_std"])
    common = dict(mass_scale=ex["mass_scale"], noise=noise, seed=seed)
    if ex["catch"] == "bridge":
        bs = ex["bridge"]
        try:
            br, design = bridged_tvlqr(
                plant,
                plan,
                plan_reference(plant, plan),
                lead_steps=tuple(bs["lead_steps"]),
                duration=tuple(bs["duration"]),
                samples=bs["samples"],
                torque_fraction=bs["torque_fraction"],
            )
        except BridgeInfeasibleError as e:
            return dict(success=False, note=f"verified; bridge infeasible: {e}")
        run = evaluate(
            br.plan, "tvlqr", tvlqr=design, balance=True, extra_time=ex["hold"], **common
        )
    elif ex["catch"] == "lqr":
        run = evaluate(plan, ex["mode"], balance=True, extra_time=ex["hold"], **common)
    else:
        run = evaluate(plan, ex["mode"], extra_time=max(ex["hold"], 0.01), **common)
    held = float(run["upright_hold_s"])
    if ex["catch"] == "none":
        err = float(run["com_angle_error_at_plan_end"])
        ok = err <= cfg.goal_angle_tol
        note = f"verified; {ex['mode']} tracking ends {err:.3g} rad from upright"
    else:
        ok = held >= ex["hold"] - _HOLD_SLACK
        note = f"verified; {'held' if ok else 'fell after'} {held:.2f} s of {ex['hold']:g} s"
    return dict(success=bool(ok), held_s=held, note=note)


def warm_worker() -> str:
    """Loads pydrake and the planner's compiled kernel in this process (a tiny search), so the
    first task's wall time is the task's alone; returns :func:`worker_name`."""
    try:
        plan_swingup(make_pendulum_plant("PAAAA"), PlannerConfig(depth_limit=2))
    except NoPathFoundError:
        pass
    return worker_name()
