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
use. A failed compile never fails the install: it prints why, and the first run compiles as it
would have. ``TSPFL_NO_INSTALL_COMPILE=1`` skips the step.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

_WARMUP = Path("tspfl_drake", "dynamics", "warmup.py")
_COMPILE = """
from tspfl_drake.dynamics.warmup import compile_kernels
r = compile_kernels()
print(json.dumps(dict(compiled=r.compiled, seconds=r.seconds, error=r.error)))
"""
_TIMEOUT_S = 900


def _stub_packages(warmup: Path) -> str:
    """warmup.STUB_PACKAGES, read from the source (importing warmup needs the stubs)."""
    for node in ast.parse(warmup.read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "STUB_PACKAGES":
            return ast.literal_eval(node.value)
    raise LookupError(f"no STUB_PACKAGES in {warmup}")


def compile_kernels_into(root: Path, env: dict | None = None) -> str:
    """Compiles the swing-up kernels of the package under ``root`` into numba's cache (beside
    the sources, or ``NUMBA_CACHE_DIR`` of ``env``, default this process's environment);
    returns a line saying what happened (never raises)."""
    try:
        code = _stub_packages(root / _WARMUP) + _COMPILE
        done = subprocess.run(
            [sys.executable, "-c", code, str(root)],
            capture_output=True,
            text=True,
            timeout=_TIMEOUT_S,
            env=env,
        )
    except (OSError, LookupError, SyntaxError, ValueError, subprocess.TimeoutExpired) as e:
        return f"not compiled ({type(e).__name__}: {e}); the first run compiles"
    if done.returncode != 0:
        why = (done.stderr.strip().splitlines() or ["no message"])[-1]
        return f"not compiled ({why}); the first run compiles"
    report = json.loads(done.stdout.strip().splitlines()[-1])
    if report["error"]:  # a helper's failure: its last line says what it was
        return f"not compiled ({report['error'].strip().splitlines()[-1]}); the first run compiles"
    if not report["compiled"]:
        return "already in numba's cache"
    return f"compiled {', '.join(report['compiled'])} in {report['seconds']:.1f} s"


class BuildPyCompilingKernels(build_py):
    """build_py, then the kernels compiled beside the built (or, editable, the source) files."""

    def run(self):
        super().run()
        if os.environ.get("TSPFL_NO_INSTALL_COMPILE"):
            return
        editable = getattr(self, "editable_mode", False)
        root = Path(__file__).resolve().parent if editable else Path(self.build_lib)
        if not (root / _WARMUP).is_file():
            return
        print(f"tspfl_drake: numba kernels {compile_kernels_into(root.resolve())}", flush=True)


if __name__ == "__main__":  # setuptools runs this file as __main__; tests import it
    setup(cmdclass={"build_py": BuildPyCompilingKernels})
