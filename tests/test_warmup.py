"""The first run: the dynamics kernel compiles in helper processes while the caller loads Drake,
into numba's on-disk cache, and later runs load it from there (tspfl_drake.dynamics.warmup,
tspfl_drake.launch)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tspfl_drake import launch
from tspfl_drake.dynamics import warmup

# Runs in a fresh interpreter: numba reads NUMBA_CACHE_DIR when it is imported.
_PROBE = """
import json, sys
from tspfl_drake.dynamics import warmup
kernels = tuple(sys.argv[1:])
messages = []
first = warmup.start_compiling(kernels)
report = first.wait(notify=messages.append)
again = warmup.start_compiling(kernels)
print(json.dumps(dict(missing=first.missing, compiled=report.compiled, error=report.error,
                      messages=messages, seconds=report.seconds, missing_again=again.missing)))
"""


def _probe(cache: Path, *kernels: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, *kernels], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_a_kernel_compiles_in_a_helper_into_the_cache_and_loads_from_it_later(tmp_path):
    out = _probe(tmp_path / "numba", "energy")
    assert out["missing"] == ["energy"]  # an empty cache: the helper compiles it
    assert out["compiled"] == ["energy"] and out["error"] is None
    assert out["missing_again"] == []  # now the cache holds it: no helper starts
    assert any(tmp_path.joinpath("numba").rglob("*.nbi")), "numba wrote no cache index"
    # A new process finds it too, and starts nothing.
    again = _probe(tmp_path / "numba", "energy")
    assert again["missing"] == [] and again["compiled"] == [] and again["messages"] == []
    assert again["seconds"] == 0.0


def test_unknown_kernel_names_are_refused():
    with pytest.raises(ValueError, match="unknown kernels \\['rollout'\\]"):
        warmup.start_compiling(("energy", "rollout"))


@pytest.mark.parametrize(
    "argv, command",
    [([], None), (["--help"], None), (["swingup", "PAPAP"], "swingup"), (["run", "x"], "run")],
)
def test_the_launcher_reads_the_command(argv, command):
    assert launch._command(argv) == command


@pytest.mark.slow
def test_first_cli_run_says_it_compiles_and_reports_the_compile_time(tmp_path):
    """``tspfl swingup`` with an empty numba cache says it compiles and splits wall_s into
    compile_s and search_s; the second run compiles nothing."""
    tspfl = Path(sys.executable).with_name("tspfl")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    reports = []
    for run in ("cold", "warm"):
        out = tmp_path / run
        argv = [str(tspfl), "swingup", "AAAAA", "--preset", "tuned", "--no-progress"]
        done = subprocess.run(
            [*argv, "--out", str(out)], env=env, capture_output=True, text=True, check=False
        )
        assert done.returncode == 0, done.stderr[-2000:]
        rep = json.loads((out / "report.json").read_text())
        assert rep["wall_s"] >= rep["compile_s"] + rep["search_s"] - 1e-9
        reports.append((done.stdout, rep))
    (cold_out, cold), (warm_out, warm) = reports
    assert warmup.COMPILE_MESSAGE in cold_out and cold["kernels_compiled"]
    assert cold["compile_s"] > 0
    assert warmup.COMPILE_MESSAGE not in warm_out
    assert warm["compile_s"] == 0 and warm["kernels_compiled"] == []
