"""What the first run costs: ``tspfl swingup`` (the main job's planner and verification) in a
fresh process with an empty numba cache (the kernel compiles), then again with the cache
warm (prints figures; nothing asserted on time). Writes the ``bench_first_run/main_job``
section of ``docs/results.md``.

    python benchmarks/bench_first_run.py [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import results

SECTION = "bench_first_run/main_job"
TSPFL = Path(sys.executable).with_name("tspfl")


def run_once(cache: Path, out: Path) -> tuple[float, dict]:
    """Wall seconds of one ``tspfl swingup PAAAA`` with numba's cache in ``cache``, and its
    report."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    argv = [str(TSPFL), "swingup", "PAAAA", "--restarts", "4", "--no-progress", "--out", str(out)]
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"tspfl failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall, json.loads((out / "report.json").read_text())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="cold and warm runs each")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    cold, warm, search = [], [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            wall, _ = run_once(tmp / "numba", tmp / "cold")
            cold.append(wall)
            wall, rep = run_once(tmp / "numba", tmp / "warm")
            warm.append(wall)
            search.append(rep["planner_wall_s"])
        print(f"cold {cold[-1]:.1f} s, warm {warm[-1]:.1f} s, search {search[-1]:.2f} s")
    rows = [
        ["first run (empty numba cache)", f"{statistics.median(cold):.1f}"],
        ["later runs (cache warm)", f"{statistics.median(warm):.1f}"],
        ["of which the search (warm)", f"{statistics.median(search):.2f}"],
        [
            "compilation (first minus later)",
            f"{statistics.median(cold) - statistics.median(warm):.1f}",
        ],
    ]
    body = (
        f"`tspfl swingup PAAAA --restarts 4` in a fresh process, median of {args.repeats}; "
        "wall seconds including Python start-up, Drake's verification and the outputs.\n\n"
        + results.table(["run", "wall s"], rows)
    )
    print(body)
    results.write_section(page, SECTION, "First run: compiling the kernel", body)


if __name__ == "__main__":
    main()
