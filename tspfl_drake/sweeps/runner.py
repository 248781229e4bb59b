"""Running a sweep on Dask: a local cluster (one worker process per core) or any scheduler, with
the rows streamed to ``DIR/results.csv`` under a progress bar.

Processes, not threads: the planner's kernel and pydrake hold the GIL, so each worker has one
thread and runs one task at a time. The runner keeps as many tasks in flight as the cluster has
threads and submits the next as each finishes: every worker holds one task, so a worker that
dies takes only its own task with it (Dask charges a death to every task a worker holds), and
no task waits behind a busy worker while another idles.

Faults:
  - a task that kills its worker (a native crash, an out-of-memory kill, ``os.kill``) comes back
    as Dask's ``KilledWorker``; the local cluster allows no retry (``allowed-failures`` 0), so
    the task is recorded once, as ``killed``, with the nanny's word on how the process ended,
    and the nanny starts a new worker while the sweep goes on. On an external scheduler its own
    ``allowed-failures`` holds (Dask's default retries a task on 3 more workers first);
  - ``resume`` skips the tasks results.csv already holds (any status), so an interrupted sweep
    continues where it stopped; rows are appended whole (:mod:`.results_file`);
  - a scheduler that does not answer is reported (:class:`~tspfl_drake.errors.SweepError`,
    naming the address) within ``connect_timeout`` s, before anything is written: Dask's own
    ``Client(timeout=...)`` waits forever for a server that accepts the connection and stays
    silent, so the address is probed first with a bounded handshake.

``workers=0`` runs the tasks one after another in this process, without Dask (debugging).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import dask
from distributed import Client, KilledWorker, LocalCluster, as_completed
from distributed.comm import connect
from tqdm import tqdm

from tspfl_drake.errors import SweepError
from tspfl_drake.files import (
    check_output_dir,
    output_dir,
    require_replaceable,
    software,
    write_json,
)
from tspfl_drake.sweeps import report as sweep_report
from tspfl_drake.sweeps import schema
from tspfl_drake.sweeps.results_file import open_rows, read_rows
from tspfl_drake.sweeps.task import base_row, describe, run_task, task_key, warm_worker, worker_name

#: Settings of the local cluster: no retry of a task that killed its worker (see the module
#: docstring), and none of Dask's periodic diagnostics that compete with the tasks for the GIL
#: and the two cores: a worker's statistical profiler takes the GIL every 10 ms to sample the
#: task's stack, the system and memory monitors poll psutil every 0.5 s and 0.1 s (here 5 s and
#: 1 s), and each event loop checks its own latency every 20 ms. The runner keeps one task per
#: worker thread in flight, so work stealing has nothing to balance. The tasks' own time with
#: and without them is in docs/results.md (``bench_sweep/speedup``).
LOCAL_CLUSTER_CONFIG = {
    "distributed.scheduler.allowed-failures": 0,
    "distributed.scheduler.work-stealing": False,
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.tick.interval": "1s",
}

#: Seconds within which a scheduler must answer the probe and the connection.
CONNECT_TIMEOUT = 5.0


@dataclass
class SweepRun:
    """What one :func:`run_sweep` call did."""

    out: Path
    results: Path
    tasks: int  # in the sweep
    skipped: int  # already in results.csv
    written: int  # rows this run appended
    status: dict = field(default_factory=dict)  # of the rows written: done / error / killed
    successes: int = 0  # of the rows written
    lost: int = 0  # tasks the scheduler dropped without an outcome (no row; --resume reruns)
    workers: int = 0  # processes that ran tasks (0: this process)
    startup_s: float = 0.0  # cluster up, workers connected and warm
    run_s: float = 0.0  # first task submitted to the last row written
    report: list = field(default_factory=list)  # the report's files


# ---------------------------------------------------------------------------------------------
# Connecting
# ---------------------------------------------------------------------------------------------


async def _identity(address: str, timeout: float) -> dict:
    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity"})
        return await comm.read()
    finally:
        comm.abort()


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> dict:
    """The scheduler's identity, asked over a fresh connection within ``timeout`` s in all.

    Raises:
      SweepError: the address is malformed, nothing answers in time, or what answers is not a
        Dask scheduler; the message names the address.
    """
    # The connection gets most of the time, so a refused one reports Dask's own message; the
    # rest bounds the handshake, which Dask leaves unbounded.
    coro = asyncio.wait_for(_identity(address, 0.8 * timeout), timeout)
    try:
        with ThreadPoolExecutor(1) as pool:  # a loop of its own, also inside a running one
            reply = pool.submit(asyncio.run, coro).result()
    except ValueError as e:
        raise SweepError(f"--scheduler {address!r} is not a Dask address: {e}") from None
    except OSError as e:  # TimeoutError is one
        detail = str(e) or "it accepted the connection but never answered Dask's handshake"
        raise SweepError(
            f"no Dask scheduler answered at {address} within {timeout:g} s ({detail}); start "
            f"one with `dask scheduler`, or leave out --scheduler for a local cluster"
        ) from None
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        raise SweepError(f"{address} answered as a Dask {kind or 'server'}, not a scheduler")
    return reply


@contextlib.contextmanager
def sweep_client(
    scheduler: str | None = None,
    workers: int | None = None,
    *,
    connect_timeout: float = CONNECT_TIMEOUT,
    worker_timeout: float = 60.0,
):
    """A ``distributed.Client``: on the scheduler at ``scheduler``, else on a new local cluster
    of ``workers`` processes (default: one per core) with one thread each; closed (and the
    local cluster shut down) on leaving.

    Raises:
      SweepError: the scheduler does not answer, has no worker within ``worker_timeout`` s, or
        its workers cannot import tspfl_drake.
    """
    if scheduler is not None:
        probe_scheduler(scheduler, connect_timeout)
        try:
            client = Client(scheduler, timeout=connect_timeout, set_as_default=False)
        except OSError as e:
            raise SweepError(
                f"could not connect to the Dask scheduler at {scheduler}: {e}"
            ) from None
        try:
            _check_workers(client, scheduler, worker_timeout)
            yield client
        finally:
            client.close()
        return
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            # The scheduler always serves HTTP (health and metrics; the dashboard if bokeh is
            # installed): a free loopback port, not the fixed 8787 another cluster may hold.
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.CRITICAL,  # the rows say what happened; the nannies' logs stay
        )
    try:
        client = Client(cluster, set_as_default=False)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _check_workers(client: Client, address: str, timeout: float) -> None:
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise SweepError(
            f"the Dask scheduler at {address} has no worker after {timeout:g} s: start some "
            f"with `dask worker {address} --nthreads 1`"
        ) from None
    try:
        client.run(worker_name)
    except Exception as e:  # noqa: BLE001 - whatever the worker says, the advice is the same
        raise SweepError(
            f"the workers of {address} cannot run tspfl_drake ({describe(e)}): install the "
            "package, the same version, on every worker"
        ) from None


def _warm(client: Client) -> None:
    """:func:`warm_worker` once on every worker, as ordinary tasks (the event loop stays free)."""
    futures = [
        client.submit(warm_worker, workers=[w], allow_other_workers=False, pure=False)
        for w in client.scheduler_info()["workers"]
    ]
    client.gather(futures)


# ---------------------------------------------------------------------------------------------
# A worker that died
# ---------------------------------------------------------------------------------------------


def death_reason(client: Client, pid: int | None, tries: int = 10) -> str | None:
    """What the nannies logged about the worker process ``pid`` (its exit status or signal,
    a memory-limit kill), or None if none did; asked again briefly, as the nanny may log just
    after the scheduler noticed."""
    if pid is None:
        return None
    needles = (f"Worker process {pid} ", f"(pid={pid})")
    for attempt in range(tries):
        try:
            logs = client.get_worker_logs(nanny=True)
        except Exception:  # noqa: BLE001 - no nanny to ask: no reason
            logs = {}
        found = []
        for lines in logs.values():
            for _, line in lines:
                text = line.rsplit(" - ", 1)[-1].strip()
                if any(n in text for n in needles) and text not in found:
                    found.append(_with_signal_name(text))
        if found:
            return "; ".join(found)
        if attempt + 1 < tries:
            time.sleep(0.5)
    return None


def _with_signal_name(text: str) -> str:
    head, sep, tail = text.partition("killed by signal ")
    if sep and tail.strip().isdigit():
        try:
            return f"{text} ({signal.Signals(int(tail)).name})"
        except ValueError:
            return text
    return text


def killed_row(client: Client, task: dict, error: KilledWorker) -> dict:
    """The row of a task whose worker died running it."""
    ws = error.last_worker
    pid = getattr(ws, "pid", None)
    reason = death_reason(client, pid) or (
        "no nanny logged why: a native crash, an out-of-memory kill or a lost machine"
    )
    tries = getattr(error, "allowed_failures", 0) + 1
    row = base_row(task)
    row.update(
        status="killed",
        success=False,
        worker=f"{getattr(ws, 'host', '?')}:{pid}",
        error=(
            f"its worker process died while running it ({reason}); Dask recorded KilledWorker "
            f"after {tries} worker{'s' if tries > 1 else ''} died on it"
        ),
    )
    return row


# ---------------------------------------------------------------------------------------------
# The sweep
# ---------------------------------------------------------------------------------------------


def default_out(sweep: schema.Sweep) -> Path:
    return Path("out") / f"sweep_{sweep.name or 'sweep'}"


def run_sweep(
    sweep: schema.Sweep,
    out=None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
    stream=None,
    task=run_task,
    warm: bool | None = None,
    client: Client | None = None,
    connect_timeout: float = CONNECT_TIMEOUT,
    worker_timeout: float = 60.0,
    report: bool = True,
) -> SweepRun:
    """Runs the sweep's tasks, appending each row to ``out/results.csv`` as it finishes, then
    writes the report (:func:`tspfl_drake.sweeps.report.write_report`).

    Args:
      sweep: the sweep (:func:`tspfl_drake.sweeps.schema.load`); checked here too.
      out: the results folder (default ``out/sweep_<name>``); it also gets ``sweep.json``, what
        its rows mean.
      scheduler: a Dask scheduler address (``tcp://HOST:PORT``) whose workers have the
        package installed; default a local cluster.
      workers: processes of the local cluster (default one per core); 0 runs the tasks in this
        process without Dask.
      resume: continue ``out/results.csv``, skipping the tasks it holds.
      task: the function each task dict is handed to, returning its row (module level, so the
        workers import it); default :func:`~tspfl_drake.sweeps.task.run_task`.
      warm: load pydrake and the kernel on every worker before the first task (default: when
        ``task`` is ``run_task``), so the first wall times are the tasks' own.
      client: an existing client to run on (``scheduler`` and ``workers`` must then be None).
    Raises:
      SweepError: a bad sweep, ``results.csv`` exists without ``resume`` or belongs to another
        sweep, or the scheduler cannot be used; nothing is written then.
    """
    stream = sys.stdout if stream is None else stream
    if scheduler is not None and workers is not None:
        raise SweepError(
            "--workers sizes a local cluster; with --scheduler the tasks run on that cluster's "
            "workers: give one or the other"
        )
    if client is not None and (scheduler is not None or workers is not None):
        raise SweepError("run_sweep(client=...) runs on that client: no scheduler or workers")
    if workers is not None and (not isinstance(workers, int) or workers < 0):
        raise SweepError(f"--workers must be a non-negative integer, got {workers!r}")
    schema.check(sweep)
    tasks = schema.expand(sweep)
    out = check_output_dir(default_out(sweep) if out is None else out)
    results = out / "results.csv"
    require_replaceable(results)
    done = set()
    if results.exists():
        if not resume:
            open_rows(results, resume=False)  # raises the SweepError that says what to do
        _check_definition(out, sweep)
        done = {task_key(r) for r in read_rows(results)}
    pending = [t for t in tasks if task_key(t) not in done]
    run = SweepRun(
        out=out, results=results, tasks=len(tasks), skipped=len(tasks) - len(pending), written=0
    )
    if pending:
        warm = task is run_task if warm is None else warm
        with contextlib.ExitStack() as stack:
            t0 = time.perf_counter()
            if workers != 0 and client is None:
                client = stack.enter_context(
                    sweep_client(
                        scheduler,
                        workers,
                        connect_timeout=connect_timeout,
                        worker_timeout=worker_timeout,
                    )
                )
            _execute(
                sweep,
                pending,
                run,
                client=client,
                task=task,
                warm=warm,
                resume=resume,
                progress=progress,
                started=t0,
            )
    else:
        print(f"{results} holds all {len(tasks)} tasks of the sweep: nothing to run", file=stream)
    if report and results.exists():
        run.report = sweep_report.write_report(out)
    if pending:
        counts = ", ".join(f"{n} {s}" for s, n in sorted(run.status.items()))
        print(
            f"{run.written} rows written to {results} ({run.skipped} were there): "
            f"{run.successes} succeeded; status {counts or '-'}; {run.workers} worker(s), "
            f"{run.run_s:.1f} s",
            file=stream,
        )
        if run.lost:
            print(
                f"{run.lost} tasks got no outcome from the scheduler: --resume runs them",
                file=stream,
            )
    return run


def _check_definition(out: Path, sweep: schema.Sweep) -> None:
    """Raises :class:`SweepError` if ``out/sweep.json`` records other planner or execution
    settings than ``sweep``'s (its rows would mean something else)."""
    path = out / "sweep.json"
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SweepError(f"{path} is not readable JSON ({e}); use another --out") from None
    new = json.loads(json.dumps(schema.definition(sweep)))
    for key in ("planner", "grid", "execution"):
        if old.get(key) != new[key]:
            raise SweepError(
                f"{out} holds rows of another sweep: its {key} settings differ from this "
                f"sweep's ({path}); use another --out"
            )


def _execute(sweep, pending, run, *, client, task, warm, resume, progress, started) -> None:
    """Runs ``pending`` on ``client`` (None: in this process) and appends their rows."""
    with contextlib.ExitStack() as stack:
        if warm and client is not None:
            _warm(client)
        elif warm:
            warm_worker()
        run.workers = 0 if client is None else len(client.scheduler_info()["workers"])
        run.startup_s = time.perf_counter() - started
        output_dir(run.out)
        write_json(run.out / "sweep.json", dict(schema.definition(sweep), software=software()))
        _, writer = open_rows(run.results, resume=resume)
        stack.enter_context(writer)
        bar = stack.enter_context(
            tqdm(
                total=run.tasks,
                initial=run.skipped,
                desc=f"sweep {sweep.name}".strip(),
                unit="task",
                disable=not progress,
                file=sys.stderr,
            )
        )
        status = Counter()
        t1 = time.perf_counter()

        def record(row):
            row.setdefault("status", "done")
            writer.append(row)
            run.written += 1
            status[row["status"]] += 1
            run.successes += int(row.get("success") is True)
            bar.update(1)
            bar.set_postfix(ok=run.successes, failed=run.written - run.successes)

        try:
            if client is None:
                for t in pending:
                    record(task(t))
            else:
                _stream(client, task, pending, record, run)
        finally:
            run.status = dict(status)
            run.run_s = time.perf_counter() - t1


def _stream(client: Client, task, pending: list[dict], record, run: SweepRun) -> None:
    """Runs the tasks with as many in flight as the cluster has threads, and records each row as
    its task finishes, in whatever order."""
    todo = iter(pending)
    by_key: dict = {}
    finished = as_completed(loop=client.loop)

    def top_up() -> None:
        threads = sum(w["nthreads"] for w in client.scheduler_info()["workers"].values())
        while len(by_key) < max(1, threads):
            t = next(todo, None)
            if t is None:
                return
            future = client.submit(task, t, pure=False)
            by_key[future.key] = t
            finished.add(future)

    top_up()
    for future in finished:
        t = by_key.pop(future.key)
        if future.status == "finished":
            row = future.result()
        elif future.status == "error":
            error = future.exception()
            if isinstance(error, KilledWorker):
                row = killed_row(client, t, error)
            else:
                row = base_row(t)
                row.update(status="error", success=False, error=describe(error))
        else:  # cancelled or lost with the scheduler: no outcome, --resume reruns it
            run.lost += 1
            row = None
        if row is not None:
            record(row)
        top_up()
