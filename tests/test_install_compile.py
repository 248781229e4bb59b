"""The install compiles the swing-up kernels ahead of time (setup.py's build_py step), so that
the first run loads them; a compile that cannot run never fails the install."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tspfl_drake.dynamics import cache, warmup

REPO = Path(__file__).resolve().parent.parent
DYNAMICS = Path(cache.__file__).parent


def _setup_module():
    spec = importlib.util.spec_from_file_location("tspfl_setup", REPO / "setup.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # not __main__: defines, does not run setup()
    return module


def _copy_package(tmp_path: Path) -> Path:
    """A copy of the kernel's modules under a new root (the build directory of a wheel)."""
    root = tmp_path / "build"
    copy = root / "tspfl_drake" / "dynamics"
    copy.mkdir(parents=True)
    for f in DYNAMICS.glob("*.py"):
        shutil.copy2(f, copy / f.name)
    return root


_IN_CACHE = (
    warmup.STUB_PACKAGES
    + """
from tspfl_drake.dynamics import warmup
print(json.dumps({k: warmup._in_cache(k) for k in warmup.SWINGUP_KERNELS}))
"""
)


@pytest.mark.slow  # compiles the swing-up kernels from an empty cache (about 7 s on 2 cores)
def test_the_install_step_compiles_the_kernels_beside_the_built_files(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)  # numba's cache beside the sources
    root = _copy_package(tmp_path)
    said = _setup_module().compile_kernels_into(root)
    assert said.startswith("compiled "), said
    for k in warmup.SWINGUP_KERNELS:
        assert k in said
    pycache = root / "tspfl_drake" / "dynamics" / "__pycache__"
    assert sorted(p.name.split("-")[0] for p in pycache.glob("rows.*.nbi")) == [
        "rows._com_state_rows",
        "rows._integrate_rows",
        "rows._null_space_term",
        "rows._pfl_rows",
    ]
    # A later process (the first run) finds every kernel in that cache: nothing to compile.
    done = subprocess.run(
        [sys.executable, "-c", _IN_CACHE, str(root)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.splitlines()[-1]) == dict.fromkeys(warmup.SWINGUP_KERNELS, True)
    # The install step again (a reinstall) finds them and compiles nothing.
    assert _setup_module().compile_kernels_into(root) == "already in numba's cache"


def test_a_compile_that_cannot_run_says_why_and_does_not_fail_the_install(tmp_path):
    setup = _setup_module()
    root = _copy_package(tmp_path)
    blocks = root / "tspfl_drake" / "dynamics" / "blocks.py"
    blocks.write_text(blocks.read_text() + "\nraise ImportError('a broken kernel module')\n")
    said = setup.compile_kernels_into(root)
    assert said == "not compiled (ImportError: a broken kernel module); the first run compiles"
    (root / "tspfl_drake" / "dynamics" / "warmup.py").write_text("x = 1\n")
    said = setup.compile_kernels_into(root)
    assert said.startswith("not compiled (LookupError: no STUB_PACKAGES in "), said
    assert not list(root.rglob("*.nbi"))
