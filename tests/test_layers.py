"""The architecture: the import-linter contract in pyproject.toml holds, and it can fail."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(cwd))
    return subprocess.run(
        [str(LINT), "--config", str(cwd / "pyproject.toml")],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_layer_contract_is_kept():
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "Layers import only downward KEPT" in out.stdout
    assert "No import cycles between sibling modules KEPT" in out.stdout


def test_an_upward_import_or_a_cycle_breaks_the_contract(tmp_path):
    """A copy of the package with robots importing the CLI (upward: a new cycle through every
    layer) and two planning modules importing each other: both contracts report it."""
    shutil.copytree(ROOT / "tspfl_drake", tmp_path / "tspfl_drake")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    with open(tmp_path / "tspfl_drake" / "robots" / "actuation.py", "a") as f:
        f.write("\nfrom tspfl_drake import cli  # noqa: E402, F401\n")
    with open(tmp_path / "tspfl_drake" / "planning" / "problem.py", "a") as f:
        f.write("\nfrom tspfl_drake.planning import search  # noqa: E402, F401\n")
    out = _lint(tmp_path)
    assert out.returncode != 0
    assert "Layers import only downward BROKEN" in out.stdout
    assert "tspfl_drake.robots.actuation -> tspfl_drake.cli" in out.stdout
    assert "No import cycles between sibling modules BROKEN" in out.stdout
    assert ".problem -> .search" in out.stdout or ".search -> .problem" in out.stdout
