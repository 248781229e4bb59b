"""Sweeps on Dask (tspfl_drake.sweeps, `tspfl sweep`) and parallel restarts: the rows a sweep
writes, on a local cluster, an external scheduler and worker, and in this process; a task that
kills its worker; --resume after an interrupt and a torn line; a scheduler that does not answer;
the sweep file's checks; the report; restarts in parallel give the serial plan bit for bit."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from functools import partial

import numpy as np
import pytest

from tspfl_drake import cli, sweeps
from tspfl_drake.errors import SweepError
from tspfl_drake.planning import PlannerConfig, plan_swingup_with_restarts
from tspfl_drake.robots import make_pendulum_plant, paper_pendulum
from tspfl_drake.sweeps import GridAxis, Sweep, SweepPlanner, run_sweep
from tspfl_drake.sweeps.results_file import format_line, open_rows, read_rows
from tspfl_drake.sweeps.runner import sweep_client
from tspfl_drake.sweeps.task import (
    COLUMNS,
    base_row,
    format_value,
    run_task,
    task_key,
    worker_name,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _tiny_sweep(name="tiny", seeds=(1, 2)) -> Sweep:
    """AAAAA over ``seeds`` at depth limits 5 (no plan, at once) and 30 (plans in a second)."""
    return Sweep(
        name=name,
        patterns=["AAAAA"],
        seeds=list(seeds),
        planner=SweepPlanner.from_preset("tuned"),
        grid=[GridAxis(parameter="depth_limit", values=[5.0, 30.0])],
    )


def _cheap_sweep(seeds=(0, 1, 2, 3), **planner) -> Sweep:
    return Sweep(
        name="cheap",
        patterns=["AAAAA"],
        seeds=list(seeds),
        planner=SweepPlanner.from_preset("tuned", **planner),
    )


# Tasks that plan nothing: the runner's bookkeeping alone. Module level, so that the workers
# import them (the local cluster's processes are spawned with this process's sys.path).


def quick_task(task):
    row = base_row(task)
    row.update(status="done", success=task["seed"] % 2 == 0, wall_s=0.01, worker=worker_name())
    return row


def killing_task(task):
    if task["seed"] == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.2)
    return quick_task(task)


CALLS = []


def recording_task(task, interrupt_at=None):
    CALLS.append(task["seed"])
    if task["seed"] == interrupt_at:
        raise KeyboardInterrupt  # Ctrl-C while this task runs
    return quick_task(task)


def _keys(rows):
    return sorted(task_key(r) for r in rows)


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------


def test_two_worker_local_cluster_sweep_writes_one_row_per_task(tmp_path):
    """The default engine: a local cluster of 2 processes runs 4 real tasks; every task gets
    exactly one row, and a row is the one the same task gives in this process (the results do
    not depend on where or in which order tasks ran). The workers run without Dask's
    diagnostics (no statistical profiler taking the GIL every 10 ms, a slow system monitor):
    the runner's settings reach the workers' own processes."""
    sweep = _tiny_sweep()
    with sweep_client(workers=2) as client:
        settings = list(client.run(worker_settings).values())
        assert os.getpid() not in client.run(os.getpid).values()  # workers, not this process
        run = run_sweep(sweep, tmp_path / "sweep", client=client, progress=False, report=False)
    assert settings == 2 * [
        {
            "distributed.worker.profile.enabled": False,
            "distributed.admin.system-monitor.interval": "5s",
        }
    ]
    rows = read_rows(run.results)
    tasks = sweeps.expand(sweep)
    assert run.workers == 2 and run.written == 4 and run.skipped == 0
    assert _keys(rows) == sorted(task_key(t) for t in tasks)
    assert all(r["status"] == "done" and r["error"] == "" for r in rows)
    by_key = {task_key(r): r for r in rows}
    for t in (t for t in tasks if t["seed"] == 1):  # one without a plan, one with
        here = run_task(t)
        there = by_key[task_key(t)]
        for column in ("found", "verified", "success", "nodes_simulated", "depth", "duration_s"):
            assert there[column] == format_value(here.get(column)), column
    shallow = [r for r in rows if "depth_limit=5" in r["params"]]
    assert [r["found"] for r in shallow] == ["False", "False"]
    assert sum(r["success"] == "True" for r in rows) == run.successes
    assert json.loads((run.out / "sweep.json").read_text())["grid"] == ["depth_limit"]


def worker_settings():
    import dask

    keys = ("distributed.worker.profile.enabled", "distributed.admin.system-monitor.interval")
    return {k: dask.config.get(k) for k in keys}


@pytest.mark.slow  # a worker process is killed and restarted: ~30 s
def test_a_task_that_kills_its_worker_is_recorded_and_the_sweep_goes_on(tmp_path):
    """os.kill inside a task: that task's row says killed, with the signal; every other task
    has its row, none charged with the death (4 tasks on 2 workers: Dask would hand each
    worker two at once, but the runner keeps one per worker); the nanny replaced the worker (a
    new process, the cluster back at 2)."""
    sweep = _cheap_sweep(seeds=range(4))
    with sweep_client(workers=2) as client:
        before = set(client.run(os.getpid).values())
        run = run_sweep(sweep, tmp_path, client=client, task=killing_task, progress=False)
        client.wait_for_workers(2, timeout=60)
        after = set(client.run(os.getpid).values())
    rows = {int(r["seed"]): r for r in read_rows(run.results)}
    assert sorted(rows) == list(range(4)) and run.written == 4
    killed = rows[1]
    assert killed["status"] == "killed" and killed["success"] == "False"
    assert "killed by signal 9 (SIGKILL)" in killed["error"]
    assert "KilledWorker after 1 worker died" in killed["error"]
    assert all(rows[s]["status"] == "done" for s in (0, 2, 3))
    dead = int(killed["worker"].rsplit(":", 1)[1])
    assert dead in before and dead not in after and len(after) == 2
    assert run.status == {"done": 3, "killed": 1}


def test_resume_after_an_interrupt_and_a_torn_line_runs_only_the_missing_tasks(tmp_path):
    """Ctrl-C during the third task leaves the two finished rows; a line cut short after them
    (a write lost with the machine) is dropped; --resume runs exactly the tasks without a row
    and keeps the earlier rows byte for byte."""
    sweep = _cheap_sweep()
    results = tmp_path / "results.csv"
    CALLS.clear()
    with pytest.raises(KeyboardInterrupt):
        run_sweep(
            sweep,
            tmp_path,
            workers=0,
            task=partial(recording_task, interrupt_at=2),
            progress=False,
        )
    first = results.read_bytes()
    assert [r["seed"] for r in read_rows(results)] == ["0", "1"]
    with open(results, "ab") as f:
        f.write(format_line(quick_task(sweeps.expand(sweep)[3]))[:25])  # no newline
    with pytest.raises(SweepError, match="--resume"):
        run_sweep(sweep, tmp_path, workers=0, task=quick_task, progress=False)
    CALLS.clear()
    run = run_sweep(sweep, tmp_path, workers=0, task=recording_task, resume=True, progress=False)
    assert CALLS == [2, 3] and run.skipped == 2 and run.written == 2
    assert [p.name for p in run.report] == ["report.md", "success.png", "wall_times.png"]
    assert "| AAAAA | tuned | 4 | 2/4 |" in (tmp_path / "report.md").read_text()
    data = results.read_bytes()
    assert data.startswith(first) and data.count(b"\n") == 5  # header + 4 rows, whole lines
    assert sorted(r["seed"] for r in read_rows(results)) == ["0", "1", "2", "3"]
    other = _cheap_sweep(depth_limit=40)
    with pytest.raises(SweepError, match="another sweep"):
        run_sweep(other, tmp_path, workers=0, task=quick_task, resume=True, progress=False)
    assert results.read_bytes() == data


@pytest.mark.parametrize("server", ["refused", "silent"])
def test_a_scheduler_that_does_not_answer_is_a_clear_error(tmp_path, server):
    """Nothing listening, or a server that accepts and never speaks: a SweepError naming the
    address within the connect timeout, and nothing written."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    if server == "silent":
        sock.listen(1)
    else:
        sock.close()
    try:
        with pytest.raises(SweepError, match=f"no Dask scheduler answered at {address} within 1 s"):
            run_sweep(_cheap_sweep(), tmp_path / "out", scheduler=address, connect_timeout=1.0)
    finally:
        sock.close()
    assert not (tmp_path / "out").exists()


def test_the_cli_reports_a_silent_scheduler_and_bad_options(tmp_path, capsys):
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    sweep_file = os.path.join(ROOT, "diagrams", "sweeps", "seeds_PAAAA.yaml")
    try:
        assert cli.main(["sweep", sweep_file, "--scheduler", address, "--out", str(tmp_path)]) == 2
    finally:
        sock.close()
    err = capsys.readouterr().err
    assert f"tspfl: error: no Dask scheduler answered at {address} within 5 s" in err
    assert "never answered Dask's handshake" in err
    assert cli.main(["sweep"]) == 2
    assert "give a sweep file" in capsys.readouterr().err
    both = ["sweep", sweep_file, "--scheduler", address, "--workers", "2"]
    assert cli.main(both) == 2
    assert "give one or the other" in capsys.readouterr().err
    assert cli.main(["sweep", "--report", str(tmp_path)]) == 2
    assert "holds no results.csv" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_sweep_on_a_scheduler_and_a_worker_in_their_own_processes(tmp_path):
    """`dask scheduler` and `dask worker` started as separate processes on 127.0.0.1: the
    sweep runs there, and every row names that worker process."""
    scheduler_file = tmp_path / "scheduler.json"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "distributed.cli.dask_worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=env,
            )
        )
        sweep = _tiny_sweep(name="remote")
        run = run_sweep(sweep, tmp_path / "out", scheduler=address, progress=False)
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(timeout=30)
    rows = read_rows(run.results)
    assert _keys(rows) == sorted(task_key(t) for t in sweeps.expand(sweep))
    assert {r["worker"].rsplit(":", 1)[1] for r in rows} == {str(procs[1].pid)}
    assert all(r["status"] == "done" for r in rows)


# ---------------------------------------------------------------------------------------------
# Parallel restarts
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow  # two spawned processes each load Drake and plan (~15 s)
def test_parallel_restarts_give_the_serial_plan_bit_for_bit():
    """Seeds 0-2 on 2 processes, seeds 0 and 1 rejected by the judge: seed 2 wins in both,
    with the same arrays bit for bit and the same failures, whichever process finished first."""
    spec = paper_pendulum("AAAAA")
    plant = make_pendulum_plant(spec)
    cfg = PlannerConfig.preset("tuned", pattern="AAAAA", seed=0, depth_limit=30)

    def accept(c, result):
        return c.seed >= 2

    serial = plan_swingup_with_restarts(plant, cfg, 2, accept=accept)
    parallel = plan_swingup_with_restarts(
        plant, cfg, 2, accept=accept, jobs=2, make_plant=partial(make_pendulum_plant, spec)
    )
    assert serial[1].seed == parallel[1].seed == 2
    for name in ("x", "u", "v", "durations"):
        assert np.array_equal(getattr(serial[0], name), getattr(parallel[0], name)), name
    assert serial[0].stats["nodes_simulated"] == parallel[0].stats["nodes_simulated"]
    assert [f["seed"] for f in serial[2]] == [f["seed"] for f in parallel[2]] == [0, 1]
    with pytest.raises(ValueError, match="make_plant"):
        plan_swingup_with_restarts(plant, cfg, 1, jobs=2)
    with pytest.raises(ValueError, match="jobs"):
        plan_swingup_with_restarts(plant, cfg, 1, jobs=0)


@pytest.mark.slow
def test_swingup_with_jobs_writes_the_serial_plan(tmp_path):
    """`tspfl swingup --restarts 2 --jobs 2` and the serial run write the same plan.npz arrays."""
    base = ["swingup", "AAAAA", "--seed", "5", "--restarts", "2", "--no-progress"]
    assert cli.main(base + ["--out", str(tmp_path / "serial")]) in (0, 1)
    assert cli.main(base + ["--jobs", "2", "--out", str(tmp_path / "parallel")]) in (0, 1)
    a = np.load(tmp_path / "serial" / "plan.npz")
    b = np.load(tmp_path / "parallel" / "plan.npz")
    for name in ("t_u", "u", "t", "x", "y", "v"):
        assert np.array_equal(a[name], b[name]), name
    ra = json.loads((tmp_path / "serial" / "report.json").read_text())
    rb = json.loads((tmp_path / "parallel" / "report.json").read_text())
    assert ra["seed"] == rb["seed"] and ra["seeds_tried"] == rb["seeds_tried"]


def test_swingup_jobs_must_be_positive(capsys, tmp_path):
    assert cli.main(["swingup", "AAAAA", "--jobs", "0", "--out", str(tmp_path)]) == 2
    assert "--jobs must be a positive integer" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# The sweep file
# ---------------------------------------------------------------------------------------------


def test_the_example_sweep_file_loads_into_its_tasks():
    sweep = sweeps.load(os.path.join(ROOT, "diagrams", "sweeps", "seeds_PAAAA.yaml"))
    tasks = sweeps.expand(sweep)
    assert [t["seed"] for t in tasks] == list(range(20))
    tuned = PlannerConfig.preset("tuned")
    assert all(t["config"]["refine_substeps"] == tuned.refine_substeps for t in tasks)
    assert {(t["pattern"], t["planner"], t["mode"], t["torque_limit"]) for t in tasks} == {
        ("PAAAA", "tuned", "plan", 2.0)
    }


def test_a_sweep_file_with_every_dimension_expands_to_their_product(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        "patterns: [PAAAA, AAAAA]\nseeds: [3, 4]\nplanner: {preset: diverse, depth_limit: 40}\n"
        "grid:\n  - {parameter: branching, values: [2, 4]}\ntorque_limits: [2, 3.5]\n"
        "execution: {mode: tvlqr, catch: bridge, hold: 1, mass_scales: [1, 1.05]}\n"
    )
    tasks = sweeps.expand(sweeps.load(path))
    assert len(tasks) == 2 * 2 * 2 * 2 * 2
    t = tasks[0]
    assert t["config"]["depth_limit"] == 40 and t["config"]["branching"] == 2
    assert isinstance(t["config"]["branching"], int)
    assert (
        t["config"]["diversity_resolution"] == PlannerConfig.preset("diverse").diversity_resolution
    )
    assert t["execution"]["mass_scale"] == 1.0 and t["execution"]["catch"] == "bridge"
    assert len({task_key(t) for t in tasks}) == len(tasks)


@pytest.mark.parametrize(
    "text, culprit",
    [
        ("patterns: [PAAAA]\nseeds: [0]\nplanner: {}\nbogus: 1\n", "unknown field 'bogus'"),
        ("patterns: [PAAAA]\nseeds: [0]\n", "field 'planner' is required"),
        ("patterns: [PAAAA]\nseeds: [0, 0]\nplanner: {}\n", "field 'seeds' has duplicates"),
        ("patterns: [PAAAA]\nseeds: [-1]\nplanner: {}\n", "field 'seeds[0]'"),
        ("patterns: [PXAAA]\nseeds: [0]\nplanner: {}\n", "field 'patterns[0]'"),
        ("patterns: [PPPP]\nseeds: [0]\nplanner: {}\n", "no actuated joint"),
        ("patterns: [PAAAA]\nseeds: [0]\nplanner: {seed: 3}\n", "'planner.seed' is set by"),
        ("patterns: [PAAAA]\nseeds: [0]\nplanner: {preset: fast}\n", "'planner.preset'"),
        ("patterns: [PAAAA]\nseeds: [0]\nplanner: {alpha: 2}\n", "alpha"),
        (
            "patterns: [PAAAA]\nseeds: [0]\nplanner: {}\n"
            "grid: [{parameter: colour, values: [1]}]\n",
            "'grid[0].parameter'",
        ),
        (
            "patterns: [PAAAA]\nseeds: [0]\nplanner: {}\ngrid: [{parameter: branching, "
            "values: [2.5]}]\n",
            "branching is an integer field",
        ),
        ("patterns: [PAAAA]\nseeds: [0]\nplanner: {}\ntorque_limits: [0]\n", "torque_limits[0]"),
        (
            "patterns: [PAAAA]\nseeds: [0]\nplanner: {}\nexecution: {catch: bridge}\n",
            "bridge needs mode: tvlqr",
        ),
        (
            "patterns: [PAAAA]\nseeds: [0]\nplanner: {}\nexecution: {mass_scales: [-1]}\n",
            "execution.mass_scales[0]",
        ),
    ],
)
def test_a_bad_sweep_file_names_its_field(tmp_path, text, culprit):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SweepError, match=str(path)) as e:
        sweeps.load(path)
    assert culprit in str(e.value)


# ---------------------------------------------------------------------------------------------
# results.csv and the report
# ---------------------------------------------------------------------------------------------


def test_a_row_is_one_line_whatever_its_text(tmp_path):
    row = quick_task(sweeps.expand(_cheap_sweep())[0])
    row["error"] = 'ValueError: "a, b"\nsecond line\r\n'
    line = format_line(row)
    assert line.count(b"\n") == 1 and line.endswith(b"\n")
    rows, writer = open_rows(tmp_path / "results.csv", resume=False)
    with writer:
        writer.append(row)
    assert read_rows(tmp_path / "results.csv")[0]["error"] == 'ValueError: "a, b" second line'
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(SweepError, match="not a results file"):
        read_rows(tmp_path / "other.csv")


def test_wilson_interval_matches_the_closed_form():
    assert sweeps.wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-5)
    assert sweeps.wilson_interval(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-5)
    assert sweeps.wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-5)
    assert sweeps.wilson_interval(0, 0) == (0.0, 1.0)


def _synthetic_results(path, walls_by_scale):
    """A results.csv of one configuration per mass scale, its successes every other seed."""
    _, writer = open_rows(path, resume=False)
    with writer:
        for scale, walls in walls_by_scale.items():
            for seed, wall in enumerate(walls):
                row = dict(
                    pattern="PAAAA",
                    planner="tuned",
                    params="",
                    torque_limit=2.0,
                    mode="task",
                    mass_scale=scale,
                    seed=seed,
                    status="done",
                    success=seed % 2 == 0,
                    found=True,
                    verified=True,
                    wall_s=wall,
                )
                writer.append(row)


def test_the_report_summarizes_each_configuration(tmp_path, capsys):
    _synthetic_results(tmp_path / "results.csv", {1.0: [1, 2, 3, 4, 10], 1.05: [5, 5]})
    summary = sweeps.summarize(read_rows(tmp_path / "results.csv"))
    assert [s["mass_scale"] for s in summary] == ["1.0", "1.05"]
    first = summary[0]
    assert (first["tasks"], first["successes"]) == (5, 3)
    assert (first["low"], first["high"]) == pytest.approx(sweeps.wilson_interval(3, 5))
    assert first["median_wall_s"] == 3.0 and first["p90_wall_s"] == pytest.approx(7.6)
    assert cli.main(["sweep", "--report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| PAAAA | tuned | 1.0 | 5 | 3/5 | 0.60 [0.23, 0.88] |" in out
    for name in ("success.png", "wall_times.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "mass_scale" in (tmp_path / "report.md").read_text()


def test_columns_hold_what_the_issue_asks_for():
    for column in (
        "pattern",
        "seed",
        "planner",
        "success",
        "verified",
        "nodes_simulated",
        "wall_s",
        "duration_s",
        "max_abs_torque",
        "error",
    ):
        assert column in COLUMNS


def test_an_execution_block_runs_the_verified_plan_closed_loop():
    """AAAAA seed 1 (verified) tracked in task space and caught by the LQR for 1 s: success is
    whether the COM stayed up the whole hold, and the row says for how long."""
    sweep = _cheap_sweep(seeds=[1])
    sweep.execution = sweeps.SweepExecution(mode="task", catch="lqr", hold=1.0)
    (task,) = sweeps.expand(sweep)
    row = run_task(task)
    assert row["status"] == "done" and row["verified"] is True, row
    assert row["success"] == (row["held_s"] >= 1.0 - 0.02)
    assert row["note"].startswith("verified; ")


def test_bench_planner_reads_its_seeds_table_from_a_sweep():
    """bench_planner.py --workers: the seeds section's figures come from results.csv rows as
    the serial loop computes them (plans' nodes, search wall, depth x dt; failures as
    seed:closest angle/r fraction, a dead task as seed:status)."""
    import importlib.util

    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        spec = importlib.util.spec_from_file_location(
            "bench_planner", os.path.join(ROOT, "benchmarks", "bench_planner.py")
        )
        bench = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(bench)
    finally:
        sys.path.remove(os.path.join(ROOT, "benchmarks"))

    def row(seed, **cells):
        base = {c: "" for c in COLUMNS}
        base.update(pattern="PAAAA", seed=str(seed), status="done", found="False")
        base.update(cells)
        return base

    rows = [
        row(2, nodes_simulated="30", depth="22", plan_wall_s="0.4", found="True", verified="False"),
        row(0, nodes_simulated="10", depth="20", plan_wall_s="0.2", found="True", verified="True"),
        row(1, depth="65", com_angle_error="0.5", upright_fraction="0.75", nodes_simulated="9"),
        row(3, status="killed"),
    ]
    table = bench.seeds_rows(rows, ["PAAAA"], dt=0.15)
    assert table["PAAAA"]["failures"] == ["1:0.50/r0.75", "3:killed"]
    md = bench.seeds_markdown(table, 4)
    assert "| PAAAA | 2/4 | 1/4 | 20 | 0.30 | 3.15 | 1:0.50/r0.75 3:killed |" in md


def test_a_task_that_raises_is_a_row_naming_the_exception():
    (task,) = sweeps.expand(_cheap_sweep(seeds=[0]))
    task["config"]["n_values"] = 1  # out of range: PlannerConfig.validate raises in the worker
    row = run_task(task)
    assert row["status"] == "error" and row["success"] is False
    assert row["error"].startswith("ValueError: PlannerConfig.n_values is out of range: 1 (must")
    assert task_key(row) == task_key(task)


def test_a_task_verifies_as_the_cli_does_at_three_accuracies(monkeypatch):
    """A sweep task's "verified" is Drake's verdict at every accuracy of VERIFY_ACCURACIES, as
    `tspfl swingup` gives it, and its note names the accuracy a plan failed at."""
    from tspfl_drake.planning import VERIFY_ACCURACIES, resim
    from tspfl_drake.sweeps import task as task_module

    seen = []

    def spy(plant, plan, **kw):
        v = resim.verify(plant, plan, **kw)
        seen.append(v)
        return v

    monkeypatch.setattr(task_module, "verify", spy)
    (task,) = sweeps.expand(_cheap_sweep(seeds=[1]))
    row = run_task(task)
    assert row["verified"] is True and sorted(seen[0].runs) == sorted(VERIFY_ACCURACIES)
    strict = lambda plant, plan, **kw: resim.verify(plant, plan, goal_angle_tol=1e-9)  # noqa: E731
    monkeypatch.setattr(task_module, "verify", strict)
    row = run_task(task)
    assert row["verified"] is False and row["success"] is False
    assert row["note"].startswith("not verified: at accuracy 1e-12: goal missed")
