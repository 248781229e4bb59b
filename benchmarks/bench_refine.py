"""Refining a depth's goal hits in chunks against one by one (prints figures; asserts nothing).

When the tree reaches the goal, each goal hit is re-integrated accurately
(``SearchConfig.refine_substeps``) and, under the default strategy, checked for its growth of a
start-state error; the first that passes is the plan. The tree used to refine the hits one by
one, a Python loop of one kernel call per interval per hit. ``paths.first_robust`` refines them
in chunks of 1, 2, 4, ... with one call per interval per chunk, and gives the same plan, states
and counts (tests/test_search.py). This measures the difference in one process, each search run
both ways in turn:

- a user's chain where the search's rollout is too coarse (a 3-link PAA of 1 kg, 0.5 m links
  and 5 N m, written here as a URDF; the ``model`` preset): whole depths of goal hits fail the
  refinement;
- the default strategy's first attempt on the paper's four 5-link patterns (the path a plan takes
  when the first hit passes: the chunks must cost nothing there).

The table goes to ``bench_refine`` in ``docs/results.md``.

Run: ``python benchmarks/bench_refine.py`` (``--seeds 2`` for a quick check).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import results

from tspfl_drake import robots
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import paths, search
from tspfl_drake.planning.strategy import default_portfolio
from tspfl_drake.planning.swingup import plan_swingup
from tspfl_drake.robots import ModelFile, joint_pattern, load_model

SECTION = "bench_refine"


def _link(i: int) -> str:
    return (
        f'<link name="l{i}"><inertial><origin xyz="0 0 -0.25"/><mass value="1.0"/>'
        '<inertia ixx="0.0208333" ixy="0" ixz="0" iyy="0.0208333" iyz="0" izz="0.001"/>'
        "</inertial></link>"
    )


def _joint(i: int, parent: str, z: float) -> str:
    return (
        f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
        f'<origin xyz="0 0 {z}"/><axis xyz="0 1 0"/>'
        '<limit lower="-100" upper="100" effort="5.0" velocity="100"/>'
        '<dynamics damping="0.01"/></joint>'
    )


def user_chain(folder: Path) -> Path:
    """A 3-link PAA chain like a user's first try: heavy links, no joint limits to speak of."""
    body = '<link name="base"/><joint name="weld" type="fixed"><parent link="world"/>'
    body += '<child link="base"/></joint>'
    for i, parent, z in ((1, "base", 0.0), (2, "l1", -0.5), (3, "l2", -0.5)):
        body += _link(i) + _joint(i, parent, z)
    for j in ("j2", "j3"):
        body += (
            f'<transmission type="SimpleTransmission" name="{j}_t"><actuator name="{j}_m"/>'
            f'<joint name="{j}"/><mechanicalReduction>1</mechanicalReduction></transmission>'
        )
    path = folder / "user_paa.urdf"
    path.write_text(f'<?xml version="1.0"?><robot name="user_paa">{body}</robot>')
    return path


def one_by_one(kernel, problem, founds, config, stats):
    """The tree's former loop: each goal hit refined (and growth-checked) on its own."""
    for found in founds:
        kept = paths.first_robust(kernel, problem, [found], config, stats)
        if kept is not None:
            return kept
    return None


def timed(plant, cfg, judge):
    """(wall s, outcome, refine_rejected, the plan's torques or None) of one search."""
    search.first_robust = judge
    t0 = time.perf_counter()
    try:
        res = plan_swingup(plant, cfg)
        out, stats, u = "plan", res.stats, res.u
    except NoPathFoundError as e:
        out, stats, u = "none", e.stats, None
    finally:
        search.first_robust = paths.first_robust
    return time.perf_counter() - t0, out, int(stats.get("refine_rejected", 0)), u


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per case")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        model = ModelFile(str(user_chain(Path(tmp))))
        cases = [("user PAA (model file)", load_model(model), True)]
        cases += [(p, robots.make_pendulum_plant(p), False) for p in ("AAAAA", "PAAAA", "PAPAA")]
        for name, plant, model_file in cases:
            pattern = joint_pattern(plant)
            # Warm (the kernel's compiled code, Drake's caches), not timed.
            timed(
                plant,
                default_portfolio(pattern, 0, attempts=1, model_file=model_file)[0],
                paths.first_robust,
            )
            for seed in range(args.seeds):
                cfg = default_portfolio(pattern, seed, attempts=1, model_file=model_file)[0]
                old = timed(plant, cfg, one_by_one)
                new = timed(plant, cfg, paths.first_robust)
                same = old[1:3] == new[1:3] and (
                    old[3] is None if new[3] is None else np.array_equal(old[3], new[3])
                )
                row = [name, str(seed), new[1], str(new[2]), f"{old[0]:.2f}", f"{new[0]:.2f}"]
                rows.append(row + [f"{new[0] / old[0]:.2f}", "yes" if same else "NO"])
                print(*rows[-1], flush=True)
    head = [
        "case",
        "seed",
        "outcome",
        "goal hits refined out",
        "one by one s",
        "chunks s",
        "ratio",
        "same search",
    ]
    body = (
        "The default strategy's first attempt per seed (the user chain: the `model` preset), "
        "searched twice in one process, in turn: with the tree's goal hits refined one by one "
        "and in chunks (`paths.first_robust`). Wall seconds of the whole search; same search = "
        "the same outcome, refinement rejections and plan torques bit for bit.\n\n"
        + results.table(head, rows)
        + "\n"
    )
    results.write_section(page, SECTION, "Goal hits refined in chunks against one by one", body)


if __name__ == "__main__":
    main()
