"""Catch and balance at the top (issue #5): LQR from each plan's actual end state.

For every pattern: the controllability rank of Drake's linearization at the upright straight
pose, the LQR's slowest closed-loop pole, and, for plans of seeds 0..S-1 (tuned preset), how
long the COM stays within 0.1 rad of upright over 10 s of LQR (2 N m clamp) from the plan's end
state as Drake's open-loop re-simulation reaches it; plus the COM rate and the largest relative
joint angle there (why a catch fails).

    python benchmarks/bench_balance.py [--seeds 5] [--preset catch]

``--preset catch`` ends every plan inside the LQR's estimated region of attraction
(``PlannerConfig.goal_lqr_cost_max``).
"""

from __future__ import annotations

import argparse

import numpy as np

from tspfl_drake import balance, models
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.plan import plan_from_search, resimulate
from tspfl_drake.planner import PlannerConfig, plan_swingup
from tspfl_drake.task_space import ComAngleLength


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--patterns", nargs="+", default=["AAAAA", "PAAAA", "PAPAA", "PAPAP"])
    ap.add_argument("--preset", default="tuned", help="planner preset (tuned, catch, paper)")
    args = ap.parse_args()
    for pattern in args.patterns:
        plant = models.make_pendulum_plant(pattern)
        lqr = balance.upright_lqr(plant)
        print(
            f"{pattern}: controllability rank {lqr.controllability_rank}/"
            f"{2 * plant.num_positions()}, slowest LQR pole "
            f"{np.max(lqr.closed_loop_poles.real):.2f}"
        )
        holds = []
        for seed in range(args.seeds):
            try:
                res = plan_swingup(
                    plant, PlannerConfig.preset(args.preset, pattern=pattern, seed=seed)
                )
            except NoPathFoundError:
                print(f"  seed {seed}: no plan")
                continue
            plan = plan_from_search(plant, res, meta=dict(seed=seed))
            xe = resimulate(plant, plan).x[-1]
            ctx = plant.CreateDefaultContext()
            plant.SetPositionsAndVelocities(ctx, xe)
            _, J, _ = ComAngleLength(plant).Eval(plant, ctx)
            rate = float((J @ xe[plant.num_positions() :])[0])
            t, x, u = balance.simulate_balance(pattern, xe, 10.0, lqr=lqr)
            err = balance.com_angle_error(plant, x)
            h = balance.hold_time(t, err)
            holds.append((h, err[-1] < 1e-3))
            print(
                f"  seed {seed}: end COM error {err[0]:.3f} rad, COM rate {rate:+.2f} rad/s, "
                f"max |q_rel| {np.max(np.abs(xe[1 : plant.num_positions()])):.2f} rad -> "
                f"held {h:.2f} s of 10, final error {err[-1]:.3g} rad, max |u| "
                f"{np.max(np.abs(u)):.2f} N m"
            )
        if holds:
            print(
                f"  {pattern}: held within 0.1 rad for 10 s: {sum(h >= 9.99 for h, _ in holds)}"
                f"/{len(holds)} plans; upright at 10 s (error < 1e-3): "
                f"{sum(ok for _, ok in holds)}/{len(holds)}"
            )


if __name__ == "__main__":
    main()
