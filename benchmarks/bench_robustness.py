"""Robustness table (issue #5): open-loop replay vs task-space vs joint-space tracking vs
time-varying LQR along the plan.

For a PAAAA and a PAPAA plan (tuned preset, first seed from --seed that plans), the simulated
plant's link masses (and inertias) are scaled by 0.90, 0.95, 1.05, 1.10 while every controller
keeps the nominal model; separately, Gaussian noise is added to the measured state
(σ_q = 1e-3 rad, σ_v = 1e-2 rad/s, held at 200 Hz; a 12-bit encoder's quantization is
2π/4096 = 1.5e-3 rad, σ = 0.44e-3 rad, and rates differentiated from it and filtered are good
to about 1e-2 rad/s). Figures at the plan's end: COM angle error (rad), max |τ| demanded (the
plant applies at most the 2 N m limit), max relative-joint excursion (rad).

    python benchmarks/bench_robustness.py [--patterns PAAAA PAPAA] [--noise-seeds 3]
"""

from __future__ import annotations

import argparse
import time

from tspfl_drake import models
from tspfl_drake.diagrams import StateNoise, plan_reference
from tspfl_drake.plan import plan_from_search
from tspfl_drake.planner import PlannerConfig, plan_swingup
from tspfl_drake.robustness import evaluate
from tspfl_drake.tvlqr import plan_tvlqr

MODES = ("open_loop", "task", "joint", "tvlqr")
SCALES = (1.0, 0.90, 0.95, 1.05, 1.10)


def first_plan(pattern, seed, tries=10):
    plant = models.make_pendulum_plant(pattern)
    for s in range(seed, seed + tries):
        try:
            res = plan_swingup(plant, PlannerConfig.preset("tuned", pattern=pattern, seed=s))
        except Exception:  # noqa: BLE001 - try the next seed
            continue
        return plan_from_search(plant, res, meta=dict(seed=s)), s
    raise SystemExit(f"no {pattern} plan with seeds {seed}..{seed + tries - 1}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--patterns", nargs="+", default=["PAAAA", "PAPAA"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-seeds", type=int, default=3)
    args = ap.parse_args()
    print("pattern  case         mode       end_err  max|tau|dem  excursion  wall_s")
    for pattern in args.patterns:
        plan, s = first_plan(pattern, args.seed)
        model = models.make_pendulum_plant(pattern)
        ref = plan_reference(model, plan)
        design = plan_tvlqr(model, ref)
        print(
            f"# {pattern}: plan seed {s}, {plan.duration:.2f} s; TVLQR design "
            f"{design.wall_s:.1f} s (once, reused below)"
        )
        cases = [(f"mass x{k:.2f}", dict(mass_scale=k)) for k in SCALES]
        cases += [
            (f"noise #{i}", dict(noise=StateNoise(), seed=i)) for i in range(args.noise_seeds)
        ]
        for label, kw in cases:
            for mode in MODES:
                t0 = time.perf_counter()
                extra = dict(tvlqr=design) if mode == "tvlqr" else {}
                r = evaluate(plan, mode, reference=ref, **kw, **extra)
                print(
                    f"{pattern:7s}  {label:11s}  {mode:9s}  {r['com_angle_error_at_plan_end']:7.3f}"
                    f"  {r['max_abs_torque_demanded']:11.2f}  {r['max_joint_excursion']:9.2f}"
                    f"  {time.perf_counter() - t0:6.1f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
