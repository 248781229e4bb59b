"""The first run: the dynamics kernel compiles in helper processes while the caller loads Drake,
into numba's on-disk cache, and later runs load it from there (tspfl_drake.dynamics.warmup,
tspfl_drake.launch)."""

import io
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


def test_the_com_task_is_split_over_two_helpers_with_its_parts_first(monkeypatch):
    """With two helpers, the TS-PFL map's solve compiles first in the map's helper and the
    kinematics first in the other; what waits for the other helper's parts compiles last in
    its helper, and nothing is planned twice; with one helper, every part still precedes
    its kernel."""
    monkeypatch.setattr(warmup, "_in_cache", lambda name: False)  # an empty cache
    two = warmup._plan(warmup.SWINGUP_KERNELS, 2)
    k = next(i for i, p in enumerate(two) if "com_task" in p)
    mine, other = two[k], two[1 - k]
    waits = warmup._awaited(two)[k]
    assert mine[0] == "pfl_solve" and set(mine[-len(waits) :]) == set(waits)
    assert set(waits) == {"pfl_terms", "com_task"}  # both call the kinematics
    awaited = {part for parts in waits.values() for part in parts}
    assert awaited == {"kinematics"} and other[0] == "kinematics"
    names = [n for p in two for n in p]
    assert sorted(names) == sorted(set(names))
    parts = {p for n in warmup.SWINGUP_KERNELS for p, _ in warmup.KERNEL_PARTS.get(n, ())}
    assert set(names) == set(warmup.SWINGUP_KERNELS) | parts
    (one,) = warmup._plan(warmup.SWINGUP_KERNELS, 1)
    for kernel in warmup.SWINGUP_KERNELS:
        for part, _ in warmup.KERNEL_PARTS.get(kernel, ()):
            assert one.index(part) < one.index(kernel)
    # A part the cache holds is not compiled again, and the map then waits for nothing.
    monkeypatch.setattr(warmup, "_in_cache", lambda name: name == "pfl_solve")
    for plan in warmup._plan(warmup.SWINGUP_KERNELS, 2):
        assert "pfl_solve" not in plan


@pytest.mark.parametrize(
    "relayed, unread",
    [
        ("kinematics\nintegrate\n", "integrate\n"),  # the part arrives
        ("integrate\ngone\nenergy\n", "energy\n"),  # the other helper has ended
        ("integrate\n", ""),  # end of input: the caller has ended
    ],
    ids=["part", "gone", "eof"],
)
def test_a_kernel_waits_for_its_part_from_the_other_helper_until_it_arrives_or_ends(
    monkeypatch, relayed, unread
):
    """The map waits for the kinematics another helper compiles until the caller relays it is
    done, or that the other helper has ended, or its input closes (the caller has ended): it
    reads no further than that, and a later wait for a helper already gone does not block."""
    monkeypatch.setattr(warmup, "_in_cache", lambda name: False)  # an empty cache
    plans = warmup._plan(warmup.SWINGUP_KERNELS, 2)
    k = next(i for i, p in enumerate(plans) if "com_task" in p)
    waits = warmup._awaited(plans)
    assert waits[k]["com_task"] == ["kinematics"] and waits[1 - k] == {}
    assert warmup._awaited([plans[0] + plans[1]]) == [{}]  # one helper waits for nothing
    relay = warmup._Relay(io.StringIO(relayed))
    relay.wait_for(waits[k]["com_task"])
    assert relay._stream.read() == unread
    relay._stream = io.StringIO("")  # nothing more will come
    gone = relayed != "kinematics\nintegrate\n"
    assert relay.gone == gone and ("kinematics" in relay.seen) != gone
    # Later waits return without reading: for a part already seen (reading the empty input
    # would mark the other helper gone), or with the other helper gone.
    relay.wait_for(["null_space_term", "pfl_terms"] if gone else ["kinematics"])
    assert relay.gone == gone


@pytest.mark.slow  # two cold compiles of the swing-up kernels: ~40 s on 2 cores
@pytest.mark.parametrize("workers", [2, 1])
def test_a_split_compilation_compiles_every_function_once_and_the_caller_loads_it(
    tmp_path, workers
):
    """From an empty cache, the helpers compile each of the package's functions once (the
    parts' signatures are the ones their kernels call them with, else the kernel would compile
    them again), and a new process then finds every kernel in the cache."""
    code = (
        "import json, sys\n"
        "from tspfl_drake.dynamics import warmup\n"
        f"r = warmup.start_compiling(workers={workers}).wait()\n"
        "print(json.dumps(dict(functions=r.functions, compiled=r.compiled, error=r.error)))\n"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    out = json.loads(done.stdout.splitlines()[-1])
    assert out["error"] is None and sorted(out["compiled"]) == sorted(warmup.SWINGUP_KERNELS)
    functions = out["functions"]
    assert functions.count("_pfl_solve") == 1 and functions.count("_pfl_terms") == 1
    # The small helpers are inlined into their callers, not compiled on their own.
    assert not {"_mass_matrix", "_chol_multi", "_damped_pinv"} & set(functions)
    assert len(functions) == len(set(functions)), functions
    again = _probe(tmp_path / "numba", *warmup.SWINGUP_KERNELS)
    assert again["missing"] == [] and again["compiled"] == []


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
