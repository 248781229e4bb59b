"""The sweep engine's cost: a sweep of 40 tasks on a local Dask cluster of 2 workers against the
same tasks run one after another in this process, and Dask's overhead per task.

    python benchmarks/bench_sweep.py                                    # 2 patterns x 20 seeds
    python benchmarks/bench_sweep.py --patterns AAAAA --seeds 4 --noop 50    # quick check

Measured (nothing is asserted on time):
  serial, 1 thread      every task in this process with the kernel on one thread: exactly what
                        a sweep worker runs, so the speed-up is the engine's alone;
  serial, kernel threads the same with the kernel's own threads on every core (what
                        ``bench_planner.py --section seeds`` does without ``--workers``);
  sweep                 ``run_sweep`` on the local cluster: start-up (cluster up, workers
                        connected and warm), the tasks (first submitted to last row written)
                        and the whole command (start-up, tasks, shut-down);
  processes             the same tasks on as many plain ``multiprocessing`` processes (spawned,
                        warm, one task at a time each), without Dask: what the machine itself
                        allows, so that Dask's share of a shortfall is visible;
  rounds                serial, processes and sweep run ``--rounds`` times in turn; each
                        round's speed-up is its own serial time over its own sweep, and the
                        table gives the median and the range (a shared 2-core host moves single
                        runs by 10-20 %, both ways);
  overhead per task     (workers x the sweep's task phase - the tasks' own wall times) / tasks:
                        what a task costs beyond its own run (scheduling, moving the task and
                        its row, the row's fsync, a worker idle at the end); and, on the warm
                        cluster, ``--noop`` empty tasks: wall time per task and per worker.

The table goes to the ``bench_sweep/speedup`` section of ``docs/results.md`` (see
``benchmarks/results.py``), with the sweep's own report table. The speed-up needs an idle
machine: on a shared one the workers compete with whatever else runs.
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import tempfile
import time
from pathlib import Path

import numba
import results

from tspfl_drake.planning import PRESETS
from tspfl_drake.sweeps import (
    Sweep,
    SweepPlanner,
    expand,
    read_rows,
    run_sweep,
    run_task,
    summarize,
    summary_markdown,
    sweep_client,
)
from tspfl_drake.sweeps.task import warm_worker


def serial(tasks: list[dict], threads: int) -> tuple[float, list[dict]]:
    """Wall time of every task run here in turn, and their rows."""
    t0 = time.perf_counter()
    rows = [run_task(t, threads=threads) for t in tasks]
    return time.perf_counter() - t0, rows


def _pool_task(task: dict) -> float:
    return float(run_task(task, threads=1)["wall_s"])


def processes(tasks: list[dict], workers: int) -> tuple[float, list[float]]:
    """Wall time of the tasks on ``workers`` plain spawned processes, warm before the clock
    starts, each taking the next task as it finishes one (as the sweep does), and the tasks'
    own wall times."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers, initializer=warm_worker) as pool:
        pool.map(abs, range(workers))  # every process up and warm
        t0 = time.perf_counter()
        walls = list(pool.imap_unordered(_pool_task, tasks, chunksize=1))
        return time.perf_counter() - t0, walls


def swept(sweep: Sweep, workers: int, noop: int) -> dict:
    """The sweep on a new local cluster of ``workers`` processes, then ``noop`` empty tasks on
    the same (warm) cluster."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_sweep-") as tmp:
        with sweep_client(workers=workers) as client:
            up = time.perf_counter() - t0
            run = run_sweep(sweep, tmp, client=client, progress=False, report=False)
            rows = read_rows(run.results)
            t1 = time.perf_counter()
            client.gather(client.map(abs, range(noop), pure=False))
            noop_s = time.perf_counter() - t1
        total = time.perf_counter() - t0 - noop_s
    return dict(
        cluster_s=up,
        warm_s=run.startup_s,
        tasks_s=run.run_s,
        total_s=total,
        noop_s=noop_s,
        rows=rows,
        workers=run.workers,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="local worker processes")
    ap.add_argument("--patterns", nargs="+", default=["AAAAA", "PAAAA"])
    ap.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 per pattern")
    ap.add_argument("--preset", default="tuned", choices=sorted(PRESETS))
    ap.add_argument("--noop", type=int, default=200, help="empty tasks for Dask's own cost")
    ap.add_argument("--rounds", type=int, default=3, help="serial / processes / sweep rounds")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    sweep = Sweep(
        name="bench_sweep",
        patterns=list(args.patterns),
        seeds=list(range(args.seeds)),
        planner=SweepPlanner.from_preset(args.preset),
    )
    tasks = expand(sweep)
    n = len(tasks)
    print(f"{n} tasks ({' '.join(args.patterns)} x seeds 0-{args.seeds - 1}, {args.preset})")
    warm_worker()  # the kernel compiled/loaded here before anything is timed
    all_threads = numba.config.NUMBA_NUM_THREADS
    many_s, _ = serial(tasks, threads=all_threads)
    print(f"serial, {all_threads} kernel threads: {many_s:7.2f} s")
    rounds = []
    for k in range(max(1, args.rounds)):
        one_s, one_rows = serial(tasks, threads=1)
        pool_s, pool_walls = processes(tasks, args.workers)
        sw = swept(sweep, args.workers, args.noop)
        rounds.append(
            dict(one_s=one_s, one_rows=one_rows, pool_s=pool_s, pool_walls=pool_walls, sw=sw)
        )
        print(
            f"round {k + 1}: serial 1 thread {one_s:6.2f} s, {args.workers} processes "
            f"{pool_s:6.2f} s ({one_s / pool_s:.2f}x), sweep tasks {sw['tasks_s']:6.2f} s "
            f"({one_s / sw['tasks_s']:.2f}x)"
        )
    speedups = [r["one_s"] / r["sw"]["tasks_s"] for r in rounds]
    pool_speedups = [r["one_s"] / r["pool_s"] for r in rounds]
    whole_speedups = [r["one_s"] / r["sw"]["total_s"] for r in rounds]
    mid = sorted(range(len(rounds)), key=lambda i: speedups[i])[len(rounds) // 2]
    one_s, one_rows, sw = rounds[mid]["one_s"], rounds[mid]["one_rows"], rounds[mid]["sw"]
    task_sum = sum(float(r["wall_s"]) for r in sw["rows"])
    overhead = (sw["workers"] * sw["tasks_s"] - task_sum) / n
    print(
        f"sweep on {sw['workers']} workers (median round): cluster up {sw['cluster_s']:.2f} s, "
        f"warm {sw['warm_s']:.2f} s, tasks {sw['tasks_s']:.2f} s, whole {sw['total_s']:.2f} s"
    )

    def spread(values, unit="x"):
        return f"{statistics.median(values):.2f}{unit} ({min(values):.2f}-{max(values):.2f})"

    print(
        f"speed-up over serial 1 thread, median (range) of {len(rounds)} rounds: sweep "
        f"{spread(speedups)} on the tasks, {spread(whole_speedups)} with start-up and "
        f"shut-down; plain processes {spread(pool_speedups)}; over serial {all_threads} kernel "
        f"threads: {many_s / sw['tasks_s']:.2f}x on the tasks"
    )
    serial_task = statistics.median(float(r["wall_s"]) for r in one_rows)
    sweep_task = statistics.median(float(r["wall_s"]) for r in sw["rows"])
    # The tasks' own time in a sweep worker against a plain process: what Dask's worker costs
    # the task itself (its other threads, the GIL), apart from scheduling and the tail.
    task_ratios = [
        sum(float(r["wall_s"]) for r in rd["sw"]["rows"]) / sum(rd["pool_walls"]) for rd in rounds
    ]
    print(
        f"tasks' own wall, sweep worker / plain process: {spread(task_ratios, '')} (median, range)"
    )
    print(
        f"median task wall: {serial_task:.3f} s serially, {sweep_task:.3f} s in the sweep; "
        f"overhead per task {1e3 * overhead:.1f} ms; {args.noop} empty tasks "
        f"{1e3 * sw['noop_s'] / max(1, args.noop):.2f} ms each "
        f"({1e3 * sw['noop_s'] * sw['workers'] / max(1, args.noop):.2f} ms per worker)"
    )
    body = "\n".join(
        [
            f"{n} tasks ({', '.join(args.patterns)} x seeds 0-{args.seeds - 1}, preset "
            f"`{args.preset}`, plan + Drake re-simulation). Serial = the same tasks in one "
            "process; the speed-up compares the sweep's task phase (first task submitted to "
            "last row written) with the serial run at one kernel thread, the sweep workers' "
            "own setting. Plain processes = the same tasks on as many spawned "
            "`multiprocessing` processes without Dask (the machine's own ceiling). Serial, "
            f"processes and sweep ran {len(rounds)} times in turn; speed-ups are the median "
            "(range) of the rounds, each against its own serial run, and the other rows are "
            "the median round's. Overhead per task = (workers x task phase - the tasks' own "
            "wall times) / tasks.",
            "",
            results.table(
                ("measure", "value"),
                [
                    ("serial, 1 kernel thread, s", f"{one_s:.2f}"),
                    (f"serial, {all_threads} kernel threads, s", f"{many_s:.2f}"),
                    ("sweep workers", sw["workers"]),
                    ("sweep: cluster up, s", f"{sw['cluster_s']:.2f}"),
                    ("sweep: workers warm, s", f"{sw['warm_s']:.2f}"),
                    ("sweep: task phase, s", f"{sw['tasks_s']:.2f}"),
                    ("sweep: whole, with shut-down, s", f"{sw['total_s']:.2f}"),
                    ("speed-up on the tasks (vs 1 thread)", spread(speedups)),
                    ("speed-up with start-up (vs 1 thread)", spread(whole_speedups)),
                    (f"plain processes: speed-up on {args.workers}", spread(pool_speedups)),
                    (f"speed-up vs {all_threads} kernel threads", f"{many_s / sw['tasks_s']:.2f}x"),
                    (
                        "median task wall, serial / sweep, s",
                        f"{serial_task:.3f} / {sweep_task:.3f}",
                    ),
                    (
                        "tasks' own wall, sweep worker / plain process",
                        spread(task_ratios, ""),
                    ),
                    ("overhead per task, ms", f"{1e3 * overhead:.1f}"),
                    (
                        f"empty task ({args.noop}), ms per task / per worker",
                        f"{1e3 * sw['noop_s'] / max(1, args.noop):.2f} / "
                        f"{1e3 * sw['noop_s'] * sw['workers'] / max(1, args.noop):.2f}",
                    ),
                ],
            ),
            "",
            "The sweep's report:",
            "",
            summary_markdown(summarize(sw["rows"])),
        ]
    )
    results.write_section(
        page,
        "bench_sweep/speedup",
        f"Sweeps: {n} tasks on {sw['workers']} Dask workers against serial",
        body,
    )
    return Path(page) if page else None


if __name__ == "__main__":
    main()
