"""What the first run costs: ``tspfl swingup`` (the main job's planner and verification) in a
fresh process with an empty numba cache (the kernel compiles), then again with the cache
warm; and the install step's compile ahead of time (setup.py) with the first run after it
(prints figures; nothing asserted on time). Writes the ``bench_first_run/main_job`` section of
``docs/results.md``.

    python benchmarks/bench_first_run.py [--repeats 3] [--baseline DIR]

``--baseline DIR`` runs the same command from another checkout (``git worktree add DIR
COMMIT``) in turn with this one, each repeat both, and reports both and their ratios: this
host's speed moves by tens of percent between minutes, so only runs made side by side compare.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import results

SECTION = "bench_first_run/main_job"
TSPFL = Path(sys.executable).with_name("tspfl")
HERE = Path(__file__).resolve().parent.parent


def run_once(cache: Path | None, out: Path, source: Path) -> tuple[float, dict]:
    """Wall seconds of one ``tspfl swingup PAAAA`` of the package in ``source`` with numba's
    cache in ``cache`` (None: beside the package's sources), and its report."""
    env = results.checkout_env(source)
    env.pop("NUMBA_CACHE_DIR", None)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    argv = [str(TSPFL), "swingup", "PAAAA", "--restarts", "4", "--no-progress", "--out", str(out)]
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"tspfl failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall, json.loads((out / "report.json").read_text())


def install_compile(source: Path, tmp: Path) -> tuple[float, float]:
    """The install step of ``source``'s setup.py on a copy of its package (a wheel's build
    directory, nothing cached), then ``tspfl`` from that copy: wall seconds of both; NaN for a
    checkout without the step."""
    if not (source / "setup.py").is_file():
        return math.nan, math.nan
    spec = importlib.util.spec_from_file_location("setup_under_test", source / "setup.py")
    setup = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(setup)
    if not hasattr(setup, "compile_kernels_into"):
        return math.nan, math.nan
    root = tmp / "installed"
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(source / "tspfl_drake", root / "tspfl_drake", ignore=ignore)
    t0 = time.perf_counter()
    said = setup.compile_kernels_into(root)
    ahead = time.perf_counter() - t0
    if not said.startswith("compiled"):
        raise SystemExit(f"the install step's compile did not run: {said}")
    after, rep = run_once(None, tmp / "after", root)
    if rep["compile_s"] != 0.0:
        raise SystemExit(f"the first run after the install step compiled {rep['kernels_compiled']}")
    return ahead, after


def cold_and_warm(source: Path) -> tuple[float, ...]:
    """One cold run (empty cache), then one warm run: their wall seconds and the warm search's;
    then the install step's compile and the first run after it (see :func:`install_compile`)."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cold, _ = run_once(tmp / "numba", tmp / "cold", source)
        warm, rep = run_once(tmp / "numba", tmp / "warm", source)
        ahead, after = install_compile(source, tmp)
    return cold, warm, rep["planner_wall_s"], ahead, after


def rows_of(runs: list[tuple[float, ...]]) -> list[float]:
    cold, warm, search, ahead, after = (statistics.median(r[k] for r in runs) for k in range(5))
    return [cold, warm, search, cold - warm, ahead, after]


LABELS = [
    "first run (empty numba cache)",
    "later runs (cache warm)",
    "of which the search (warm)",
    "compilation (first minus later)",
    "the install step's compile ahead of time (setup.py)",
    "first run after the install step",
]


def _fmt(x: float) -> str:
    return "(none)" if math.isnan(x) else f"{x:.1f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="cold and warm runs each")
    ap.add_argument("--baseline", type=Path, help="another checkout, run in turn with this one")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    mine, base = [], []
    for _ in range(args.repeats):
        if args.baseline is not None:
            base.append(cold_and_warm(args.baseline.resolve()))
            print("baseline: cold {:.1f} s, warm {:.1f} s, search {:.2f} s".format(*base[-1][:3]))
        mine.append(cold_and_warm(HERE))
        print(
            "cold {:.1f} s, warm {:.1f} s, search {:.2f} s, install compile {:.1f} s, "
            "first run after it {:.1f} s".format(*mine[-1])
        )
    now = rows_of(mine)
    text = (
        f"`tspfl swingup PAAAA --restarts 4` in a fresh process, median of {args.repeats}; "
        "wall seconds including Python start-up, Drake's verification and the outputs."
    )
    if base:
        before = rows_of(base)
        rows = [
            [label, _fmt(b), _fmt(m), "" if math.isnan(b) else f"{m / b:.2f}"]
            for label, b, m in zip(LABELS, before, now, strict=True)
        ]
        text += (
            f" Baseline: the checkout `{args.baseline.name}` at "
            f"`{results.checkout_commit(args.baseline)}`, run in turn with this one "
            "(each repeat both)."
        )
        table = results.table(["run", "baseline, s", "this commit, s", "ratio"], rows)
    else:
        rows = [[label, _fmt(m)] for label, m in zip(LABELS, now, strict=True)]
        table = results.table(["run", "wall s"], rows)
    body = text + "\n\n" + table
    print(body)
    results.write_section(page, SECTION, "First run: compiling the kernel", body)


if __name__ == "__main__":
    main()
