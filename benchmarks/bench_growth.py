"""A plan's growth of a state error against Drake's verdict (prints figures; asserts nothing).

``SearchConfig.growth_max`` rejects goal paths that amplify a state error more than a budget
(``tspfl_drake.planning.growth``). This measures what the budget rests on: PAPAP plans found
with the budget off (the ``papap`` preset, ``growth_max = 0``), each with its growth G and
Drake's re-simulation at 1e-8, 1e-10 and 1e-12 (the final COM angle and distance fraction, and
the largest deviation from the plan's knots). The COM-distance goal is relaxed to 0.8 and 0.85
besides the problem's 0.9, which gives shorter plans and a range of G. Then, for the other
patterns' default presets, the G of their plans (all far below the budget).

The tables go to ``bench_growth`` in ``docs/results.md``.

Run: ``python benchmarks/bench_growth.py`` (``--seeds 0,1 --fractions 0.9`` for a quick check).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import results

from tspfl_drake import robots
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import PlannerConfig, plan_from_search, swingup_meta, verify
from tspfl_drake.planning.growth import path_growth
from tspfl_drake.planning.strategy import default_preset
from tspfl_drake.planning.swingup import plan_swingup

SECTION = "bench_growth"


def growth_of(plant, res, cfg) -> float:
    kernel = PlanarChainKernel.from_plant(plant)
    return path_growth(kernel, res.x, res.u, res.durations, cfg.dt)


def papap_rows(seeds, fractions) -> list[list[str]]:
    plant = robots.make_pendulum_plant("PAPAP")
    r_max = 0.5  # the straight 5-link chain's COM distance (m)
    rows = []
    for frac in fractions:
        for seed in seeds:
            cfg = PlannerConfig.preset(
                "papap", pattern="PAPAP", seed=seed, goal_distance_fraction=frac, growth_max=0.0
            )
            t0 = time.perf_counter()
            try:
                res = plan_swingup(plant, cfg)
            except NoPathFoundError:
                rows.append([f"{frac}", f"{seed}", "none", "-", "-", "-", "-", "-", "-"])
                print(frac, seed, "no plan", flush=True)
                continue
            wall = time.perf_counter() - t0
            plan = plan_from_search(plant, res, meta=swingup_meta(cfg, res))
            ver = verify(plant, plan, goal_distance_fraction=frac)
            g = growth_of(plant, res, cfg)
            runs = [ver.runs[a] for a in (1e-8, 1e-10, 1e-12)]
            cell = [
                f"{'pass' if r.passed else 'FAIL'} {r.final_com_angle_error:.3f}/"
                f"{r.final_com_distance / r_max:.2f}/{r.max_state_deviation:.3f}"
                for r in runs
            ]
            row = [f"{frac}", f"{seed}", f"{plan.duration:.2f}", f"{wall:.1f}", f"{g:.1e}"]
            rows.append(row + ["yes" if ver.passed else "no"] + cell)
            print(*row, ver.passed, flush=True)
    return rows


def other_rows(seeds) -> list[list[str]]:
    rows = []
    for pattern in ("AAAAA", "PAAAA", "PAPAA"):
        plant = robots.make_pendulum_plant(pattern)
        gs = []
        for seed in seeds:
            cfg = PlannerConfig.preset(default_preset(pattern), pattern=pattern, seed=seed)
            try:
                res = plan_swingup(plant, replace(cfg, growth_max=0.0))
            except NoPathFoundError:
                continue
            gs.append(growth_of(plant, res, cfg))
        rows.append(
            [pattern, default_preset(pattern), f"{len(gs)}/{len(seeds)}"]
            + ([f"{min(gs):.1e}", f"{max(gs):.1e}"] if gs else ["-", "-"])
        )
        print(*rows[-1], flush=True)
    return rows


def table(head, rows) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4,5", help="planner seeds")
    ap.add_argument("--fractions", default="0.8,0.85,0.9", help="COM-distance goal fractions")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    seeds = [int(s) for s in args.seeds.split(",")]
    fractions = [float(f) for f in args.fractions.split(",")]
    papap = papap_rows(seeds, fractions)
    other = other_rows(seeds)
    body = (
        "PAPAP, the `papap` preset with the growth budget off, seeds "
        f"{args.seeds}: each plan's growth G of a state error (planning/growth.py, 8 "
        "directions) and Drake's re-simulation at each accuracy (pass/FAIL, final COM angle "
        "rad / COM distance as a fraction of the straight chain's / largest deviation from "
        "the knots, rad), judged against the goal fraction the plan was made for.\n\n"
        + table(
            [
                "goal fraction",
                "seed",
                "plan s",
                "search s",
                "G",
                "verified",
                "1e-8",
                "1e-10",
                "1e-12",
            ],
            papap,
        )
        + "\n\nThe other patterns' default presets, the same seeds, budget off: the range of G."
        "\n\n" + table(["pattern", "preset", "plans", "min G", "max G"], other) + "\n"
    )
    results.write_section(
        page, SECTION, "A plan's growth of a state error and Drake's verdict", body
    )


if __name__ == "__main__":
    main()
