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
from tspfl_drake.robots.pendulum import paper_pendulum

SECTION = "bench_growth"


def growth_of(plant, res, cfg) -> tuple[float, float]:
    """G of a search result and the wall seconds it took (the kernel warm)."""
    kernel = PlanarChainKernel.from_plant(plant)
    path_growth(kernel, res.x[:2], res.u[:1], res.durations[:1], cfg.dt)  # compiled, cached
    t0 = time.perf_counter()
    g = path_growth(kernel, res.x, res.u, res.durations, cfg.dt)
    return g, time.perf_counter() - t0


def papap_rows(cases) -> list[list[str]]:
    """One row per (goal fraction, seed) of ``cases``."""
    plant = robots.make_pendulum_plant("PAPAP")
    r_max = 0.5  # the straight 5-link chain's COM distance (m)
    rows = []
    for frac, seed in cases:
        cfg = PlannerConfig.preset(
            "papap", pattern="PAPAP", seed=seed, goal_distance_fraction=frac, growth_max=0.0
        )
        t0 = time.perf_counter()
        try:
            res = plan_swingup(plant, cfg)
        except NoPathFoundError:
            rows.append([f"{frac}", f"{seed}", "none"] + ["-"] * 7)
            print(frac, seed, "no plan", flush=True)
            continue
        wall = time.perf_counter() - t0
        plan = plan_from_search(plant, res, meta=swingup_meta(cfg, res))
        ver = verify(plant, plan, goal_distance_fraction=frac, feedback=False)  # open loop
        g, g_wall = growth_of(plant, res, cfg)
        runs = [ver.runs[a] for a in (1e-8, 1e-10, 1e-12)]
        cell = [
            f"{'pass' if r.passed else 'FAIL'} {r.final_com_angle_error:.3f}/"
            f"{r.final_com_distance / r_max:.2f}/{r.max_state_deviation:.3f}"
            for r in runs
        ]
        row = [f"{frac}", f"{seed}", f"{plan.duration:.2f}", f"{wall:.1f}", f"{g:.1e}"]
        row.append(f"{1e3 * g_wall:.0f}")
        rows.append(row + ["yes" if ver.passed else "no"] + cell)
        print(*row, ver.passed, flush=True)
    return rows


def other_rows(seeds, long_seeds) -> list[list[str]]:
    rows = []
    for pattern, limit in (("AAAAA", 2.0), ("PAAAA", 2.0), ("PAPAA", 2.0), ("PAAAAAAAAA", 8.0)):
        plant = robots.make_pendulum_plant(paper_pendulum(pattern, limit))
        gs = []
        for seed in seeds if len(pattern) == 5 else long_seeds:
            cfg = PlannerConfig.preset(default_preset(pattern), pattern=pattern, seed=seed)
            try:
                res = plan_swingup(plant, replace(cfg, growth_max=0.0))
            except NoPathFoundError:
                continue
            gs.append(growth_of(plant, res, cfg)[0])
        tried = len(seeds if len(pattern) == 5 else long_seeds)
        rows.append(
            [pattern, f"{limit:g}", default_preset(pattern), f"{len(gs)}/{tried}"]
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
    ap.add_argument(
        "--extra",
        default="0.9:11",
        help="more FRACTION:SEED cases (seed 11: the default strategy's PAPAP plan of seeds 4-9)",
    )
    ap.add_argument("--long-seeds", default="0,1", help="seeds of the 10-link chain")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    seeds = [int(s) for s in args.seeds.split(",")]
    fractions = [float(f) for f in args.fractions.split(",")]
    cases = [(f, s) for f in fractions for s in seeds]
    for item in filter(None, args.extra.split(",")):
        frac, seed = item.split(":")
        cases.append((float(frac), int(seed)))
    papap = papap_rows(cases)
    other = other_rows(seeds, [int(s) for s in args.long_seeds.split(",")])
    body = (
        "PAPAP, the `papap` preset with the growth budget off, seeds "
        f"{args.seeds} (and {args.extra}): each plan's growth G of a start-state error "
        "(planning/growth.py: the largest singular value of the transition matrix), the wall "
        "milliseconds G took, and Drake's re-simulation at each accuracy (pass/FAIL, final COM "
        "angle rad / COM distance as a fraction of the straight chain's / largest deviation "
        "from the plan's knots, rad), judged against the goal fraction the plan was made "
        "for.\n\n"
        + table(
            [
                "goal fraction",
                "seed",
                "plan s",
                "search s",
                "G",
                "G ms",
                "verified",
                "1e-8",
                "1e-10",
                "1e-12",
            ],
            papap,
        )
        + "\n\nThe other patterns' default presets, budget off, the same seeds (10 links at "
        f"equal authority: seeds {args.long_seeds}): the range of G.\n\n"
        + table(["pattern", "torque limit N m", "preset", "plans", "min G", "max G"], other)
        + "\n"
    )
    results.write_section(
        page, SECTION, "A plan's growth of a state error and Drake's verdict", body
    )


if __name__ == "__main__":
    main()
