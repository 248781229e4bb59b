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
``rows``, ``general``, ``law``, ``groups``), never pydrake or the package's ``__init__``, so
they start compiling within a second. The largest kernel, the TS-PFL map (``com_task``), is
split between them: one helper compiles its TS-PFL solve (:data:`PARTS`) while the other
compiles a node's terms (kinematics, mass matrix, forces and task Jacobian) and the rollout;
the first then compiles the map itself, which loads the terms from the cache once they are
there. Kernels that share callees compile in the same helper or wait for them, so the
swing-up's kernels compile each function once (a test checks it through
:attr:`CompileReport.functions`; with every kernel, the controllers' laws may compile the solve
again beside the map). A compiled function gives the same results whichever process compiled
it: the machine code depends only on the source and the CPU.

If a helper cannot start or fails, the kernel compiles in the caller on first use, as it does
without a warm-up; :attr:`CompileReport.error` says why.
"""

from __future__ import annotations

import contextlib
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
SWINGUP_KERNELS = ("com_task", "integrate", "energy", "groups", "lead")
#: A helper that has not finished after this long is stopped (the caller then compiles).
TIMEOUT_S = 900.0

_F, _I = np.float64, np.int64


def _rows(*arrays):
    """Arguments of a row worker asked for no rows (lo = hi = 0): typed as a real call."""
    return (0, 0, *arrays)


def _chain():
    """prm, sc of a two-joint chain (the values do not matter, the types do)."""
    return np.zeros((11, 2)), np.zeros(9)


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
    if name == "groups":  # rows, spread, label, first
        return (z((0, 2), dtype=_I), True, z(0, dtype=_I), z(0, dtype=np.bool_))
    if name == "lead":  # order, label, groups, lead
        return (z(0, dtype=_I), z(0, dtype=_I), 0, z(0, dtype=np.bool_))
    if name in ("controller", "controller_general"):  # a NaN state returns at once
        return (np.full(4, np.nan), z(2), z(1), z(40), z(12, dtype=_I), z(12), 1)
    raise KeyError(name)


#: Kernel name -> (module, function, which helper compiles it).
KERNELS = {
    "com_task": ("rows", "_pfl_rows", 1),
    "com_task_integrate": ("rows", "_pfl_integrate_rows", 1),
    "controller": ("law", "_law_revolute", 0),
    "terms": ("rows", "_terms_rows", 0),
    "integrate": ("rows", "_integrate_rows", 0),
    "energy": ("rows", "_com_state_rows", 0),
    "forward": ("rows", "_forward_dynamics_rows", 1),
    "controller_general": ("law", "_law_general", 1),
    "groups": ("groups", "_group_rows", 0),
    "lead": ("groups", "_lead_in_order", 1),
}

#: Callees compiled on their own, for the signature their kernels call them with, before the
#: kernel: part name -> (module, function). A kernel's compilation includes its callees', so a
#: kernel that takes longer than the rest together (``com_task``: its node terms, with the
#: kinematics, mass matrix and forces, and its TS-PFL solve) would otherwise keep one helper
#: busy while the other idles; compiled as parts, its callees spread over both helpers, and the
#: kernel loads them from the cache.
PARTS = {
    "kinematics": ("blocks", "_kinematics"),
    "pfl_solve": ("blocks", "_pfl_solve"),
    "null_space_term": ("rows", "_null_space_term"),
    "pfl_terms": ("blocks", "_pfl_terms"),
    "vdot_block": ("blocked", "_vdot_block"),
}

#: Kernel -> its parts and the helper of each (the kernel's own helper or the other), callees
#: before their callers. A kernel or part that calls a part compiled in another helper waits
#: for that part to reach the cache (or for that helper to end) and compiles after everything
#: in its helper that does not wait. With two helpers, one compiles the kinematics, the
#: rollout and the energy, the other the TS-PFL solve, the node terms and the map: about 9 s
#: each here.
#: The map lists the kinematics too (its terms call them): so it waits for them as its terms
#: do, and the stable sort of :func:`_plan` keeps it after its terms among the waiting names.
_PFL_MAP_PARTS = (("kinematics", 0), ("pfl_solve", 1), ("null_space_term", 1), ("pfl_terms", 1))
KERNEL_PARTS = {
    "com_task": _PFL_MAP_PARTS,
    "com_task_integrate": _PFL_MAP_PARTS,
    "energy": (("kinematics", 0),),
    "integrate": (("vdot_block", 0),),
}
#: Part -> the parts it calls (it waits for them like a kernel when another helper has them):
#: the node terms call the kinematics, which the energy's helper compiles first.
PART_NEEDS = {"pfl_terms": ("kinematics",)}


def _part_args(name: str) -> tuple:
    """Values with the types a part is called with inside its kernel (scratch arrays from
    ``np.empty``, rows of C-ordered batches: float64 or int64, C order, writable). Only their
    types are used: a part is compiled for them, never run on them."""
    z = np.zeros
    f1, f2, i1 = z(2), z((2, 2)), np.zeros(2, dtype=_I)
    if name == "pfl_solve":  # M, h, jt, jv0, jv1, pidx, aidx, b2p, sig_th, A11 .. bu
        return (f2, f1, f2, 0.0, 0.0, i1, i1, f2, 0.0, f2, f2, f2, f2, f2, f1, f2, f1)
    if name == "kinematics":  # q, v, prm, sc, w
        return (f1, f1, f2, f1, f2)
    if name == "pfl_terms":  # q, v, prm, sc, w, M, h, pc, Jc, jt
        return (f1, f1, f2, f1, f2, f2, f1, f1, f2, f2)
    if name == "null_space_term":  # r, M, X, jb, K, pidx, aidx, b2p, dq, bu
        return (f1, f2, f2, f2, f2, i1, i1, f2, f1, f1)
    if name == "vdot_block":  # m, qs, vs, tau, prm, sc, out, W
        return (1, f2, f2, f2, f2, f1, f2, z((2, 2, 2)))
    raise KeyError(name)


def _dispatcher(name: str):
    module, function = PARTS[name] if name in PARTS else KERNELS[name][:2]
    return getattr(importlib.import_module(f"tspfl_drake.dynamics.{module}"), function)


def _signature(name: str) -> tuple:
    """The argument types a kernel (from its example arguments) or a part is compiled for."""
    disp = _dispatcher(name)
    args = _part_args(name) if name in PARTS else _example_args(name)
    return tuple(disp.typeof_pyval(a) for a in args)


def _in_cache(name: str) -> bool:
    """Whether numba's cache holds the kernel or part for the signature it is called with,
    looked up in the cache's index (numba's own key) without loading it. False when in doubt:
    the lookup uses numba internals, and an unneeded compile only costs time (no helper waits
    on it: a kernel waits for a part only on the caller's word that it is done)."""
    try:
        disp = _dispatcher(name)
        cache = disp._cache
        key = cache._index_key(_signature(name), disp.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001
        return False


def _plan(missing: tuple[str, ...], workers: int) -> list[list[str]]:
    """What each helper compiles, in order: each kernel in its helper after its own parts, the
    parts another helper waits for first in theirs, and a kernel that waits for one last in
    its own (after everything that does not wait). Parts already in the cache are left out."""
    plans: list[list[str]] = [[] for _ in range(workers)]
    placed: set[str] = set()
    for name in missing:
        for part, slot in KERNEL_PARTS.get(name, ()):
            if part not in placed and not _in_cache(part):
                plans[slot % workers].append(part)
                placed.add(part)
        plans[KERNELS[name][2] % workers].append(name)
    plans = [p for p in plans if p]
    waits = _awaited(plans)
    awaited = {part for w in waits for parts in w.values() for part in parts}
    # A stable sort: awaited parts to the front, waiting kernels to the back.
    return [sorted(p, key=lambda n, w=w: (n in w) - (n in awaited)) for p, w in zip(plans, waits)]


class _Relay:
    """What a helper hears from the caller on its stdin: the names other helpers have finished,
    one per line, and ``gone`` when one of them has ended (end of input: the caller has
    ended, or it started fewer helpers than planned). Kept across waits, so a second kernel
    waiting for the same part, or for a helper already gone, does not wait again."""

    def __init__(self, stream):
        self._stream = stream
        self.seen: set[str] = set()
        self.gone = False

    def wait_for(self, parts) -> None:
        """Waits until every name of ``parts`` has been seen, or another helper has ended (a
        part it did not finish then compiles with the kernel, as without parts)."""
        while not self.gone and not set(parts) <= self.seen:
            line = self._stream.readline()
            name = line.strip()
            if not line or name == "gone":
                self.gone = True
            elif name:
                self.seen.add(name)


def _awaited(plans: list[list[str]]) -> list[dict[str, list[str]]]:
    """Per helper: each of its kernels and parts -> the parts it calls that another helper
    compiles."""
    out = []
    for k, names in enumerate(plans):
        elsewhere = {n for j, p in enumerate(plans) if j != k for n in p}
        waits = {}
        for name in names:
            needs = [p for p, _ in KERNEL_PARTS.get(name, ())] + list(PART_NEEDS.get(name, ()))
            parts = [p for p in needs if p in elsewhere]
            if parts:
                waits[name] = parts
        out.append(waits)
    return out


def _helper(names: list[str], waits: dict | None = None, relay=None) -> None:
    """A helper process's work: compile each kernel or part of ``names``, one JSON line per
    name on stdout (with its seconds, waiting for parts included, and the package's functions
    numba compiled for it, so that a test can check that none is compiled twice).
    ``waits``: kernel -> the parts another helper compiles, waited for on ``relay`` (default:
    stdin) before the kernel compiles."""
    from numba.core import event

    class Compiled(event.Listener):
        def __init__(self):
            self.names: list[str] = []

        def on_start(self, ev):
            func = ev.data["dispatcher"].py_func
            if func.__module__.startswith("tspfl_drake"):
                self.names.append(func.__name__)

        def on_end(self, ev):
            pass

    waits = waits or {}
    heard = _Relay(sys.stdin if relay is None else relay)
    for name in names:
        t0 = time.perf_counter()
        if name in waits:
            heard.wait_for(waits[name])
        compiled = Compiled()
        with event.install_listener("numba:compile", compiled):
            if name in PARTS:
                _dispatcher(name).compile(_signature(name))
            else:
                _dispatcher(name)(*_example_args(name))
        line = dict(kernel=name, seconds=time.perf_counter() - t0, functions=compiled.names)
        print(json.dumps(line), flush=True)


#: A helper starts without the package's __init__ (which imports pydrake): the two packages are
#: stubbed with the paths under ``sys.argv[1]``, so module names, files and numba's cache are
#: the caller's (tests/test_kernel_cache.py boots a copy of the kernel the same way).
STUB_PACKAGES = """
import json, sys, types
root = sys.argv[1]
for name in ("tspfl_drake", "tspfl_drake.dynamics"):
    m = types.ModuleType(name)
    m.__path__ = [root + "/" + name.replace(".", "/")]
    sys.modules[name] = m
"""
_BOOT = (
    STUB_PACKAGES
    + """from tspfl_drake.dynamics.warmup import _helper
_helper(json.loads(sys.argv[2]), json.loads(sys.argv[3]))
"""
)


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
      functions: the package's functions numba compiled in the helpers, each time it did
        (kernels, parts and their callees; a name twice was compiled twice).
    """

    kernels: tuple[str, ...]
    compiled: tuple[str, ...]
    seconds: float
    waited: float
    error: str | None = None
    functions: tuple[str, ...] = ()


class CompileJob:
    """Helper processes compiling kernels into numba's cache (see :func:`start_compiling`).

    A thread per helper reads its lines as they come and passes each finished name on to the
    other helpers (on their stdin), so that a kernel waiting for a part another helper
    compiles starts as soon as the part is in the cache, and stops waiting if that helper
    ends without it."""

    def __init__(self, kernels: tuple[str, ...], missing: tuple[str, ...], workers: int):
        self.kernels, self.missing = kernels, missing
        self._t0 = time.perf_counter()
        self._lock = threading.Lock()
        self._report: CompileReport | None = None
        self._error: str | None = None
        self.plan = _plan(missing, workers) if missing else []
        root = str(Path(__file__).parent.parent.parent)
        self._procs = []  # (process, its stderr: a file, so that a chatty helper cannot block)
        self._lines: list[list[str]] = []
        self._readers: list[threading.Thread] = []
        waits = _awaited(self.plan)
        try:
            for names, wait in zip(self.plan, waits, strict=True):
                argv = [sys.executable, "-c", _BOOT, root, json.dumps(names), json.dumps(wait)]
                err = tempfile.TemporaryFile(mode="w+")
                proc = subprocess.Popen(
                    argv,
                    stdout=subprocess.PIPE,
                    stderr=err,
                    stdin=subprocess.PIPE,
                    text=True,
                    env=dict(os.environ),
                )
                self._procs.append((proc, err))
        except OSError as e:
            self._error = f"could not start a compile helper: {e}"
        if len(self._procs) < len(self.plan):  # nobody will finish what the others wait for
            for proc, _ in self._procs:
                with contextlib.suppress(OSError, ValueError):
                    proc.stdin.close()
        for k in range(len(self._procs)):
            self._lines.append([])
            reader = threading.Thread(target=self._read, args=(k,), daemon=True)
            reader.start()
            self._readers.append(reader)

    def _read(self, k: int) -> None:
        """Collects helper k's lines and relays each finished name, then ``gone``, to the
        other helpers."""
        proc = self._procs[k][0]
        try:
            for line in proc.stdout:
                self._lines[k].append(line)
                try:
                    name = json.loads(line)["kernel"]
                except (ValueError, KeyError, TypeError):
                    continue
                self._relay(k, f"{name}\n")
        finally:
            self._relay(k, "gone\n")

    def _relay(self, k: int, text: str) -> None:
        for j, (proc, _) in enumerate(self._procs):
            if j == k or proc.stdin is None or proc.stdin.closed:
                continue
            try:
                proc.stdin.write(text)
                proc.stdin.flush()
            except (OSError, ValueError):  # that helper has ended
                pass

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
        compiled, functions = [], []
        for k, (p, err_file) in enumerate(self._procs):
            try:
                p.wait(timeout=max(1.0, TIMEOUT_S - self._elapsed()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                errors.append(f"a compile helper took more than {TIMEOUT_S:.0f} s")
            self._readers[k].join()
            err_file.seek(0)
            err = err_file.read()
            err_file.close()
            for line in self._lines[k]:
                try:
                    done = json.loads(line)
                    name = done["kernel"]
                    functions.extend(done["functions"])
                except (ValueError, KeyError, TypeError):
                    continue
                if name in KERNELS:
                    compiled.append(name)
            if p.returncode != 0:
                errors.append(f"a compile helper failed ({p.returncode}): {err.strip()[-500:]}")
        for p, _ in self._procs:
            with contextlib.suppress(OSError, ValueError):
                p.stdin.close()
        now = time.perf_counter()
        return CompileReport(
            kernels=self.kernels,
            compiled=tuple(compiled),
            seconds=now - self._t0 if self.missing else 0.0,
            waited=now - t_wait if self.missing else 0.0,
            error="; ".join(errors) or None,
            functions=tuple(functions),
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
