"""The install compiles the swing-up kernels ahead of time (setup.py's build_py step), so that
the first run loads them; a compile that cannot run never fails the install."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from setuptools import Distribution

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


def _in_cache(root: Path) -> dict:
    """Whether a new process finds each swing-up kernel in the cache of the package at root."""
    done = subprocess.run(
        [sys.executable, "-c", _IN_CACHE, str(root)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


@pytest.mark.slow  # compiles the swing-up kernels from an empty cache (about 6 s on 2 cores)
def test_the_install_step_compiles_the_kernels_beside_the_built_files(tmp_path, monkeypatch):
    # A NUMBA_CACHE_DIR of the installing shell is not where a wheel's files go: ignored.
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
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
    assert not (tmp_path / "elsewhere").exists()
    # A later process (the first run) finds every kernel in that cache: nothing to compile.
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert _in_cache(root) == dict.fromkeys(warmup.SWINGUP_KERNELS, True)
    # The install step again (a reinstall) finds them and compiles nothing.
    assert _setup_module().compile_kernels_into(root) == "already in numba's cache"


def _build_py(setup, build_lib: Path, editable: bool):
    cmd = setup.BuildPyCompilingKernels(Distribution(dict(name="tspfl_drake_test")))
    cmd.initialize_options()
    cmd.build_lib = str(build_lib)
    cmd.editable_mode = editable
    cmd.finalize_options()
    return cmd


def test_the_build_step_compiles_beside_a_wheels_files_or_the_editable_sources(
    tmp_path, monkeypatch
):
    setup = _setup_module()
    roots = []
    monkeypatch.setattr(setup, "compile_kernels_into", lambda root: roots.append(root) or "stub")
    monkeypatch.delenv("TSPFL_NO_INSTALL_COMPILE", raising=False)
    build_lib = _copy_package(tmp_path)
    pycache = build_lib / "tspfl_drake" / "dynamics" / "__pycache__"
    pycache.mkdir()
    old = [pycache / "rows._pfl_rows-1.py311.nbi", pycache / "rows._pfl_rows-1.py311.1.nbc"]
    for f in old:
        f.write_text("an older build's entry")
    kept = pycache / "rows.cpython-311.pyc"
    kept.write_text("bytecode")
    _build_py(setup, build_lib, editable=False).run()
    assert roots == [build_lib.resolve()]
    assert not any(f.exists() for f in old) and kept.exists()  # the wheel ships this build's
    _build_py(setup, build_lib, editable=True).run()
    assert roots[-1] == REPO  # editable: the source tree the package is imported from
    monkeypatch.setenv("TSPFL_NO_INSTALL_COMPILE", "1")
    _build_py(setup, build_lib, editable=False).run()
    assert len(roots) == 2
    monkeypatch.setenv("TSPFL_NO_INSTALL_COMPILE", "0")
    _build_py(setup, build_lib, editable=False).run()
    assert len(roots) == 3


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


@pytest.mark.slow  # builds a wheel of the project (its kernels compiled, about 10 s)
def test_a_wheel_carries_the_compiled_kernels_and_its_install_finds_them(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("TSPFL_NO_INSTALL_COMPILE", raising=False)
    files = subprocess.run(
        ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    src = tmp_path / "src"
    for name in files:
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, src / name)
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-build-isolation", "--no-deps"]
        + [str(src), "-w", str(tmp_path / "wheel")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    (wheel,) = (tmp_path / "wheel").glob("tspfl_drake-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        z.extractall(tmp_path / "site")
    for kernel in ("_pfl_rows", "_integrate_rows", "_com_state_rows"):
        assert any(n.startswith(f"tspfl_drake/dynamics/__pycache__/rows.{kernel}-") for n in names)
    # Installed elsewhere (the wheel's files, not the build directory), the kernels are found.
    assert _in_cache(tmp_path / "site") == dict.fromkeys(warmup.SWINGUP_KERNELS, True)
