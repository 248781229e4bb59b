"""Build hook: the install compiles the swing-up's numba kernels ahead of time.

pyproject.toml holds the package's metadata; this file only adds one step to ``build_py``. After
the package's files are in place (the source tree for ``pip install -e``, the build directory
for a wheel), it compiles the kernels the main job calls into numba's cache beside them, with
the build environment's numba (``[build-system] requires``), so that the first ``tspfl`` run
loads them instead of compiling for seconds.

The kernel's modules are imported without the package's ``__init__`` (which loads pydrake, not
in the build environment), exactly as the compile helpers import them
(``tspfl_drake.dynamics.warmup.STUB_PACKAGES``). The cache entries carry the kernel sources'
digest (``tspfl_drake/dynamics/cache.py``) and numba's own key (its version, the CPU), so an
entry that does not fit the installed numba or this machine is simply compiled again on first
use. The cache always goes beside the package's files (``NUMBA_CACHE_DIR`` is not passed on):
a program run with ``NUMBA_CACHE_DIR`` set looks only there and compiles on first use, as does
a ``strict`` editable install (its modules are imported from a copy). A failed compile never
fails the install: it prints why, and the first run compiles as it would have.
``TSPFL_NO_INSTALL_COMPILE=1`` skips the step.
"""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

_WARMUP = Path("tspfl_drake", "dynamics", "warmup.py")
_PYCACHE = Path("tspfl_drake", "dynamics", "__pycache__")
#: The install's budget for the compile (about 6 s on 2 cores): the helpers' own limit, and
#: a minute more for this process's.
_HELPER_TIMEOUT_S = 300
_TIMEOUT_S = _HELPER_TIMEOUT_S + 60
_COMPILE = f"""
import json
from tspfl_drake.dynamics import warmup
warmup.TIMEOUT_S = {_HELPER_TIMEOUT_S}
r = warmup.compile_kernels()
missing = [k for k in warmup.SWINGUP_KERNELS if not warmup._in_cache(k)]
print(json.dumps(dict(compiled=r.compiled, seconds=r.seconds, error=r.error, missing=missing)))
"""


def _stub_packages(warmup: Path) -> str:
    """warmup.STUB_PACKAGES, read from the source (importing warmup needs the stubs)."""
    for node in ast.parse(warmup.read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "STUB_PACKAGES":
            return ast.literal_eval(node.value)
    raise LookupError(f"no STUB_PACKAGES in {warmup}")


def _last_line(text: str) -> str:
    return (text.strip().splitlines() or ["no message"])[-1]


def _run(code: str, root: Path, env: dict) -> subprocess.CompletedProcess:
    """``code`` in a new process group, killed whole (the compile helpers too) on timeout."""
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(root)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def compile_kernels_into(root: Path, env: dict | None = None) -> str:
    """Compiles the swing-up kernels of the package under ``root`` into numba's cache beside
    its sources (``root/tspfl_drake/dynamics/__pycache__``; ``env``: the environment, default
    this process's, without ``NUMBA_CACHE_DIR``); returns a line saying what happened (never
    raises)."""
    env = dict(os.environ if env is None else env)
    env.pop("NUMBA_CACHE_DIR", None)
    try:
        done = _run(_stub_packages(root / _WARMUP) + _COMPILE, root, env)
        if done.returncode != 0:
            return f"not compiled ({_last_line(done.stderr)}); the first run compiles"
        report = json.loads(done.stdout.strip().splitlines()[-1])
        if report["error"]:  # a helper's failure: its last line says what it was
            return f"not compiled ({_last_line(report['error'])}); the first run compiles"
    except Exception as e:  # noqa: BLE001 -- whatever it is, the install goes on
        return f"not compiled ({type(e).__name__}: {e}); the first run compiles"
    if report["missing"]:  # numba's own index lookup, in the cache beside the sources
        where = "not in the cache beside the sources"
        return f"not compiled ({', '.join(report['missing'])}: {where}); the first run compiles"
    if not report["compiled"]:
        return "already in numba's cache"
    return f"compiled {', '.join(report['compiled'])} in {report['seconds']:.1f} s"


def _clear_numba_cache(root: Path) -> None:
    """Removes numba's files (and any a killed compile left) from a build directory's cache, so
    that a wheel ships only this build's entries."""
    for pattern in ("*.nbi", "*.nbc", "*.tmp*"):
        for f in (root / _PYCACHE).glob(pattern):
            f.unlink()


class BuildPyCompilingKernels(build_py):
    """build_py, then the kernels compiled beside the built (or, editable, the source) files."""

    def run(self):
        super().run()
        if os.environ.get("TSPFL_NO_INSTALL_COMPILE", "") not in ("", "0"):
            return
        editable = getattr(self, "editable_mode", False)
        root = Path(__file__).resolve().parent if editable else Path(self.build_lib).resolve()
        if not (root / _WARMUP).is_file():
            return
        if not editable:
            _clear_numba_cache(root)
        print(f"tspfl_drake: numba kernels {compile_kernels_into(root)}", flush=True)


if __name__ == "__main__":  # setuptools runs this file as __main__; tests import it
    setup(cmdclass={"build_py": BuildPyCompilingKernels})
