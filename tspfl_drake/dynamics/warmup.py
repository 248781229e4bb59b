"""Compiling the dynamics kernel ahead of its first use, in helper processes.

numba compiles each kernel function the first time it is called and caches the machine code on
disk (``cache=True``: in ``__pycache__`` beside the sources, or under ``NUMBA_CACHE_DIR``), so
only the first run on a machine (or after the kernel's source changes) pays the compilation;
later runs load the code in a fraction of a second. :func:`start_compiling` takes that first
compilation off the caller's path: it starts helper processes (one per core, at most two) that
compile the named kernels into the cache and returns a :class:`CompileJob` at once, while the
caller goes on loading Drake and building its plant. The kernel's first call, or
:meth:`CompileJob.wait`, then waits for the helpers and loads the kernels from the cache.

The helpers import only numba and the compiled modules (:mod:`~tspfl_drake.dynamics.blocks`,
``rows``, ``general``, ``law``), never pydrake or the package's ``__init__``, so they start
compiling within a second. Each compiles the kernels that share compiled callees (the TS-PFL
map with the controller's law; the rollout with the energies), so no function is compiled
twice. A compiled function gives the same results whichever process compiled it: the machine
code depends only on the source and the CPU.

If a helper cannot start or fails, the kernel compiles in the caller on first use, as it does
without a warm-up; :attr:`CompileReport.error` says why.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tspfl_drake.dynamics import threads

#: What a program prints while its user waits for the first compilation.
COMPILE_MESSAGE = "compiling the dynamics kernel, first run only"
#: The kernels the swing-up planner calls (``tspfl`` and ``tspfl swingup``).
SWINGUP_KERNELS = ("com_task", "integrate", "energy")
#: A helper that has not finished after this long is stopped (the caller then compiles).
TIMEOUT_S = 900.0

_F, _I = np.float64, np.int64


def _rows(*arrays):
    """Arguments of a row worker asked for no rows (lo = hi = 0): typed as a real call."""
    return (0, 0, *arrays)


def _chain():
    """prm, sc of a two-joint chain (the values do not matter, the types do)."""
    return np.zeros((11, 2)), np.zeros(7)


def _example_args(name: str) -> tuple:
    """Arguments with the exact types the kernel's wrappers pass (float64 and int64, C order,
    writable), so that the helper compiles the signature the caller will ask for."""
    z = np.zeros
    prm, sc = _chain()
    q, ids, ok = z((1, 2)), np.array([0], dtype=_I), z(1, dtype=np.bool_)
    if name == "com_task":
        return _rows(q, q.copy(), z((1, 2)), z((1, 1)), False, prm, sc, ids, ids.copy(),
                     z((1, 1)), 0.01, z((1, 1, 1)), z(1))  # fmt: skip
    if name == "com_task_integrate":
        return _rows(q, q.copy(), z((1, 2)), 0.1, 1, prm, sc, ids, ids.copy(), z((1, 1)), 0.01,
                     z(1), z(2), z(2), z((1, 2)), z((1, 2)), ok, z(1))  # fmt: skip
    if name == "integrate":
        return _rows(q, q.copy(), z((1, 1)), 0.1, 1, prm, sc, z((2, 1)), z(1), z(2), z(2),
                     z((1, 2)), z((1, 2)), ok)  # fmt: skip
    if name == "energy":
        return _rows(q, q.copy(), prm, sc, z((1, 5)))
    if name == "terms":
        return _rows(q, q.copy(), prm, sc, z((1, 2, 2)), z((1, 2)), z((1, 2)), z((1, 4)),
                     z((1, 2, 2)))  # fmt: skip
    if name == "forward":
        return _rows(q, q.copy(), z((1, 1)), prm, sc, z((2, 1)), z(1), z((1, 2)))
    if name in ("controller", "controller_general"):  # a NaN state returns at once
        return (np.full(4, np.nan), z(2), z(1), z(40), z(12, dtype=_I), z(12), 1)
    raise KeyError(name)


#: Kernel name -> (module, function, which helper compiles it).
KERNELS = {
    "com_task": ("rows", "_pfl_rows", 0),
    "com_task_integrate": ("rows", "_pfl_integrate_rows", 0),
    "controller": ("law", "_law_revolute", 0),
    "terms": ("rows", "_terms_rows", 0),
    "integrate": ("rows", "_integrate_rows", 1),
    "energy": ("rows", "_com_state_rows", 1),
    "forward": ("rows", "_forward_dynamics_rows", 1),
    "controller_general": ("law", "_law_general", 1),
}


def _dispatcher(name: str):
    module, function, _ = KERNELS[name]
    return getattr(importlib.import_module(f"tspfl_drake.dynamics.{module}"), function)


def _in_cache(name: str) -> bool:
    """Whether numba's cache holds the kernel for the signature its wrapper calls, looked up
    in the cache's index (numba's own key) without loading it. False when in doubt: the
    lookup uses numba internals, and an unneeded compile only costs time."""
    disp, args = _dispatcher(name), _example_args(name)
    try:
        sig = tuple(disp.typeof_pyval(a) for a in args)
        cache = disp._cache
        key = cache._index_key(sig, disp.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001
        return False


def _helper(names: list[str]) -> None:
    """A helper process's work: compile each kernel, one JSON line per kernel on stdout."""
    for name in names:
        t0 = time.perf_counter()
        _dispatcher(name)(*_example_args(name))
        print(json.dumps({"kernel": name, "seconds": time.perf_counter() - t0}), flush=True)


# A helper starts without the package's __init__ (which imports pydrake): the two packages are
# stubbed with their real paths, so module names, files and numba's cache are the caller's.
_BOOT = """
import json, sys, types
root = sys.argv[1]
for name in ("tspfl_drake", "tspfl_drake.dynamics"):
    m = types.ModuleType(name)
    m.__path__ = [root + "/" + name.replace(".", "/")]
    sys.modules[name] = m
from tspfl_drake.dynamics.warmup import _helper
_helper(json.loads(sys.argv[2]))
"""


@dataclass(frozen=True)
class CompileReport:
    """What a :class:`CompileJob` did.

    Attributes:
      kernels: the kernels asked for.
      compiled: those the cache did not hold, which were compiled (empty on later runs).
      seconds: wall seconds from the start to the end of the last helper.
      waited: wall seconds the caller spent in :meth:`CompileJob.wait` (or in the kernel's first
        call): the part of the compilation the caller could not do something else during.
      error: why a helper failed (the kernel then compiles in the caller), else None.
    """

    kernels: tuple[str, ...]
    compiled: tuple[str, ...]
    seconds: float
    waited: float
    error: str | None = None


class CompileJob:
    """Helper processes compiling kernels into numba's cache (see :func:`start_compiling`)."""

    def __init__(self, kernels: tuple[str, ...], missing: tuple[str, ...], workers: int):
        self.kernels, self.missing = kernels, missing
        self._t0 = time.perf_counter()
        self._lock = threading.Lock()
        self._report: CompileReport | None = None
        self._error: str | None = None
        groups: dict[int, list[str]] = {}
        for name in missing:
            groups.setdefault(KERNELS[name][2] % workers, []).append(name)
        root = str(Path(__file__).parent.parent.parent)
        self._procs = []  # (process, its stderr: a file, so that a chatty helper cannot block)
        try:
            for names in groups.values():
                argv = [sys.executable, "-c", _BOOT, root, json.dumps(names)]
                err = tempfile.TemporaryFile(mode="w+")
                proc = subprocess.Popen(
                    argv,
                    stdout=subprocess.PIPE,
                    stderr=err,
                    stdin=subprocess.DEVNULL,
                    text=True,
                    env=dict(os.environ),
                )
                self._procs.append((proc, err))
        except OSError as e:
            self._error = f"could not start a compile helper: {e}"

    def done(self) -> bool:
        """Whether every helper has finished."""
        return all(p.poll() is not None for p, _ in self._procs)

    def wait(self, notify=None) -> CompileReport:
        """Waits for the helpers; calls ``notify(COMPILE_MESSAGE)`` first if they are still
        compiling (never on a run that found the kernels in the cache). Returns the report (the
        same one on every later call)."""
        with self._lock:
            if self._report is None:
                self._report = self._collect(notify)
                if threads.pending is self:
                    threads.pending = None
            return self._report

    def _collect(self, notify) -> CompileReport:
        t_wait = time.perf_counter()
        errors = [] if self._error is None else [self._error]
        if notify is not None and self._procs and not self.done():
            notify(COMPILE_MESSAGE)
        compiled = []
        for p, err_file in self._procs:
            try:
                out, _ = p.communicate(timeout=max(1.0, TIMEOUT_S - self._elapsed()))
            except subprocess.TimeoutExpired:
                p.kill()
                out, _ = p.communicate()
                errors.append(f"a compile helper took more than {TIMEOUT_S:.0f} s")
            err_file.seek(0)
            err = err_file.read()
            err_file.close()
            for line in out.splitlines():
                try:
                    compiled.append(json.loads(line)["kernel"])
                except (ValueError, KeyError, TypeError):
                    continue
            if p.returncode != 0:
                errors.append(f"a compile helper failed ({p.returncode}): {err.strip()[-500:]}")
        now = time.perf_counter()
        return CompileReport(
            kernels=self.kernels,
            compiled=tuple(compiled),
            seconds=now - self._t0 if self.missing else 0.0,
            waited=now - t_wait if self.missing else 0.0,
            error="; ".join(errors) or None,
        )

    def _elapsed(self) -> float:
        return time.perf_counter() - self._t0


_last: CompileJob | None = None


def start_compiling(kernels=SWINGUP_KERNELS, *, workers: int | None = None) -> CompileJob:
    """Starts compiling those of ``kernels`` (names of :data:`KERNELS`) that numba's cache does
    not hold, in helper processes, and returns at once; the kernel's first call in this process
    waits for them. On a later run (everything in the cache) no helper starts.

    Args:
      kernels: what to compile; the default is what the swing-up planner calls.
      workers: helper processes (default: one per core, at most two).
    """
    global _last
    unknown = [k for k in kernels if k not in KERNELS]
    if unknown:
        raise ValueError(f"unknown kernels {unknown}; the kernels are {sorted(KERNELS)}")
    n = workers if workers is not None else min(2, os.cpu_count() or 1)
    missing = tuple(k for k in kernels if not _in_cache(k))
    job = CompileJob(tuple(kernels), missing, max(1, int(n)))
    if missing:
        threads.pending = job
    _last = job
    return job


def compile_kernels(kernels=SWINGUP_KERNELS, *, notify=None) -> CompileReport:
    """:func:`start_compiling` and :meth:`CompileJob.wait`: returns when the kernels are in the
    cache, calling ``notify(COMPILE_MESSAGE)`` first if they must be compiled."""
    return start_compiling(kernels).wait(notify)


def compile_status() -> CompileReport | None:
    """The report of the last compile job of this process, if it has finished (None if no job
    was started or it is still running)."""
    job = _last
    if job is None or job._report is None:
        return None
    return job._report
