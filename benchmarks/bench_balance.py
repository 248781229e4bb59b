"""Catch and balance at the top: LQR from each plan's actual end state.

For every pattern: the controllability rank of Drake's linearization at the upright straight
pose, the LQR's slowest closed-loop pole, and, for plans of seeds 0..S-1 (``--preset``, default
tuned), how long the COM stays within 0.1 rad of upright over ``--duration`` s of LQR (2 N m
clamp) from the plan's end state as Drake's open-loop re-simulation reaches it; plus the COM
rate and the largest relative joint angle there (why a catch fails).

    python benchmarks/bench_balance.py [--seeds 5] [--preset tuned catch]
    python benchmarks/bench_balance.py --patterns PAAAA --seeds 1 --duration 2   # quick check

``--preset catch`` ends every plan inside the LQR's estimated region of attraction
(``PlannerConfig.goal_lqr_cost_max``). Each preset's tables go to the
``bench_balance/lqr/<preset>`` section of ``docs/results.md`` (see ``benchmarks/results.py``).
"""

from __future__ import annotations

import argparse

import numpy as np
import results

from tspfl_drake.control.balance import com_angle_error, hold_time, upright_lqr
from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution.catch import simulate_balance
from tspfl_drake.planning import PRESETS, PlannerConfig, plan_from_search, plan_swingup, resimulate
from tspfl_drake.robots import make_pendulum_plant

PATTERNS = ("AAAAA", "PAAAA", "PAPAA", "PAPAP")
#: A run counts as held for the whole duration if it stays within the window this close to it
#: (the log's last sample may fall just short of the end).
HOLD_SLACK = 0.01


def run_pattern(pattern: str, preset: str, seeds: int, duration: float) -> dict:
    """The LQR design and, per seed, the catch from the plan's re-simulated end state; prints
    them and returns the figures (``seeds`` rows are None where no plan was found)."""
    plant = make_pendulum_plant(pattern)
    lqr = upright_lqr(plant)
    out = dict(
        rank=lqr.controllability_rank,
        states=2 * plant.num_positions(),
        slowest_pole=float(np.max(lqr.closed_loop_poles.real)),
        seeds={},
    )
    print(
        f"{pattern}: controllability rank {out['rank']}/{out['states']}, slowest LQR pole "
        f"{out['slowest_pole']:.2f}"
    )
    for seed in range(seeds):
        try:
            res = plan_swingup(plant, PlannerConfig.preset(preset, pattern=pattern, seed=seed))
        except NoPathFoundError:
            print(f"  seed {seed}: no plan")
            out["seeds"][seed] = None
            continue
        plan = plan_from_search(plant, res, meta=dict(seed=seed))
        xe = resimulate(plant, plan).x[-1]
        ctx = plant.CreateDefaultContext()
        plant.SetPositionsAndVelocities(ctx, xe)
        _, J, _ = ComAngleLength(plant).Eval(plant, ctx)
        rate = float((J @ xe[plant.num_positions() :])[0])
        t, x, u = simulate_balance(pattern, xe, duration, lqr=lqr)
        err = com_angle_error(plant, x)
        r = out["seeds"][seed] = dict(
            start_error=float(err[0]),
            rate=rate,
            max_q_rel=float(np.max(np.abs(xe[1 : plant.num_positions()]))),
            held=hold_time(t, err),
            final_error=float(err[-1]),
            max_u=float(np.max(np.abs(u))),
        )
        print(
            f"  seed {seed}: end COM error {r['start_error']:.3f} rad, COM rate "
            f"{rate:+.2f} rad/s, max |q_rel| {r['max_q_rel']:.2f} rad -> held {r['held']:.2f} s "
            f"of {duration:g}, final error {r['final_error']:.3g} rad, max |u| "
            f"{r['max_u']:.2f} N m"
        )
    plans = [r for r in out["seeds"].values() if r is not None]
    out["held_all"] = sum(r["held"] >= duration - HOLD_SLACK for r in plans)
    out["upright_at_end"] = sum(r["final_error"] < 1e-3 for r in plans)
    if plans:
        print(
            f"  {pattern}: held within 0.1 rad for {duration:g} s: {out['held_all']}/{len(plans)}"
            f" plans; upright at {duration:g} s (error < 1e-3): "
            f"{out['upright_at_end']}/{len(plans)}"
        )
    return out


def markdown(rows: dict, duration: float) -> str:
    """The section's two tables: per pattern, and per seed."""
    d = f"{duration:g}"
    summary = []
    seeds = []
    for pattern, r in rows.items():
        plans = sum(s is not None for s in r["seeds"].values())
        summary.append(
            (
                pattern,
                f"{r['rank']}/{r['states']}",
                f"{r['slowest_pole']:.2f}",
                f"{plans}/{len(r['seeds'])}",
                f"{r['held_all']}/{plans}",
                f"{r['upright_at_end']}/{plans}",
            )
        )
        for seed, s in r["seeds"].items():
            if s is None:
                seeds.append((pattern, seed, "no plan", "-", "-", "-", "-", "-"))
                continue
            seeds.append(
                (
                    pattern,
                    seed,
                    f"{s['start_error']:.3f}",
                    f"{s['rate']:+.2f}",
                    f"{s['max_q_rel']:.2f}",
                    f"{s['held']:.2f}",
                    f"{s['final_error']:.3g}",
                    f"{s['max_u']:.2f}",
                )
            )
    return "\n".join(
        [
            f"Upright LQR (torque clamped to the 2 N m limit) for {d} s from each plan's end "
            "state as Drake's open-loop re-simulation reaches it; held = time until the COM "
            "first leaves 0.1 rad of upright.",
            "",
            results.table(
                (
                    "pattern",
                    "controllability rank",
                    "slowest LQR pole",
                    "plans",
                    f"held {d} s",
                    f"upright at {d} s (error < 1e-3)",
                ),
                summary,
            ),
            "",
            results.table(
                (
                    "pattern",
                    "seed",
                    "end COM error (rad)",
                    "COM rate (rad/s)",
                    "max abs q_rel (rad)",
                    "held s",
                    "final error (rad)",
                    "max abs u (N m)",
                ),
                seeds,
            ),
        ]
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--patterns", nargs="+", default=list(PATTERNS))
    ap.add_argument(
        "--preset",
        nargs="+",
        default=["tuned"],
        choices=sorted(PRESETS),
        help="planner preset(s), each its own results section",
    )
    ap.add_argument("--duration", type=float, default=10.0, help="LQR run from each end, s")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    for preset in args.preset:
        print(f"== preset {preset} ==")
        rows = {p: run_pattern(p, preset, args.seeds, args.duration) for p in args.patterns}
        results.write_section(
            page,
            f"bench_balance/lqr/{preset}",
            f"Upright LQR from each plan's end state: preset `{preset}`, seeds 0-{args.seeds - 1}",
            markdown(rows, args.duration),
        )


if __name__ == "__main__":
    main()
