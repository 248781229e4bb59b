"""Robustness table: open-loop replay vs task-space vs joint-space tracking vs time-varying LQR
along the plan (Drake's continuous design) vs the plan's own sampled gains.

For a PAAAA and a PAPAA plan (``--patterns``; tuned preset, first seed from ``--seed`` that
plans; for three passive joints, which the tuned preset cannot plan, the default strategy's
first config), the simulated plant's link masses (and inertias) are scaled by each of ``--scales``
(default 1.00, 0.90, 0.95, 1.05, 1.10) while every controller keeps the nominal model;
separately, Gaussian noise is added to the measured state (σ_q = 1e-3 rad, σ_v = 1e-2 rad/s,
held at 200 Hz; a 12-bit encoder's quantization is 2π/4096 = 1.5e-3 rad, σ = 0.44e-3 rad, and
rates differentiated from it and filtered are good to about 1e-2 rad/s), ``--noise-seeds``
draws of it. Figures at the plan's end: COM angle error (rad), max |τ| demanded (the plant
applies at most the 2 N m limit), max relative-joint excursion (rad). The table goes to the
``bench_robustness/table`` section of ``docs/results.md`` (see ``benchmarks/results.py``).

    python benchmarks/bench_robustness.py [--patterns PAAAA PAPAA] [--noise-seeds 3]
    python benchmarks/bench_robustness.py --patterns PAAAA --scales 1.05 --noise-seeds 0  # quick
    python benchmarks/bench_robustness.py --modes gains --gains-final-weights 100 1000  # weights
"""

from __future__ import annotations

import argparse
import math
import time

import results

from tspfl_drake.control.tvlqr import plan_tvlqr
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution import StateNoise, evaluate
from tspfl_drake.execution.plan_tracking import GAINS_WEIGHTS
from tspfl_drake.planning import (
    PlannerConfig,
    default_portfolio,
    plan_from_search,
    plan_reference,
    plan_swingup,
    swingup_meta,
)
from tspfl_drake.robots import make_pendulum_plant

SECTION = "bench_robustness/table"
MODES = ("open_loop", "task", "joint", "tvlqr", "gains")
#: The gains mode's final_weight by default (build_plan_tracking's GAINS_WEIGHTS).
DEFAULT_FINAL_WEIGHT = GAINS_WEIGHTS[2]
SCALES = (1.0, 0.90, 0.95, 1.05, 1.10)


def first_plan(pattern, seed, tries=10):
    """The plan of the first seed from ``seed`` that plans (tuned preset), and that seed."""
    plant = make_pendulum_plant(pattern)
    for s in range(seed, seed + tries):
        if pattern.count("P") >= 3:
            cfg = default_portfolio(pattern, s, attempts=1)[0]
        else:
            cfg = PlannerConfig.preset("tuned", pattern=pattern, seed=s)
        try:
            res = plan_swingup(plant, cfg)
        except NoPathFoundError:  # try the next seed
            continue
        return plan_from_search(plant, res, meta=swingup_meta(cfg, res)), s
    raise SystemExit(f"no {pattern} plan with seeds {seed}..{seed + tries - 1}")


def runs_of(modes, final_weights) -> list[tuple[str, str, dict]]:
    """(label, mode, options) per column: ``gains`` once per final weight (``gains Qf=W``
    unless there is only the default one)."""
    out = []
    for mode in modes:
        if mode == "gains" and list(final_weights) != [DEFAULT_FINAL_WEIGHT]:
            for w in final_weights:
                weights = (*GAINS_WEIGHTS[:2], w)
                out.append((f"gains Qf={w:g}", mode, dict(gains_weights=weights)))
        else:
            out.append((mode, mode, {}))
    return out


def run_pattern(
    pattern: str,
    seed: int,
    scales,
    noise_seeds: int,
    modes=MODES,
    final_weights=(DEFAULT_FINAL_WEIGHT,),
) -> dict:
    """Every case x mode on one plan; prints a row each and returns the figures."""
    plan, s = first_plan(pattern, seed)
    model = make_pendulum_plant(pattern)
    ref = plan_reference(model, plan)
    design = plan_tvlqr(model, ref) if "tvlqr" in modes else None
    design_s = design.wall_s if design is not None else float("nan")
    print(
        f"# {pattern}: plan seed {s}, {plan.duration:.2f} s"
        + (f"; TVLQR design {design_s:.1f} s (once, reused below)" if design else "")
    )
    out = dict(seed=s, duration=plan.duration, design_s=design_s, rows=[])
    cases = [(f"mass x{k:.2f}", dict(mass_scale=k)) for k in scales]
    cases += [(f"noise #{i}", dict(noise=StateNoise(), seed=i)) for i in range(noise_seeds)]
    for label, kw in cases:
        for name, mode, options in runs_of(modes, final_weights):
            t0 = time.perf_counter()
            extra = dict(tvlqr=design) if mode == "tvlqr" else options
            r = evaluate(plan, mode, reference=ref, **kw, **extra)
            row = dict(
                case=label,
                mode=name,
                end_err=r["com_angle_error_at_plan_end"],
                max_tau=r["max_abs_torque_demanded"],
                excursion=r["max_joint_excursion"],
                wall_s=time.perf_counter() - t0,
            )
            out["rows"].append(row)
            print(
                f"{pattern:7s}  {label:11s}  {name:14s}  {row['end_err']:7.3f}"
                f"  {row['max_tau']:11.2f}  {row['excursion']:9.2f}  {row['wall_s']:6.1f}",
                flush=True,
            )
    return out


def markdown(runs: dict) -> str:
    """The section's plan list and table."""
    plans = "; ".join(
        f"{p}: seed {r['seed']}, {r['duration']:.2f} s"
        + (f", TVLQR design {r['design_s']:.1f} s" if r["design_s"] == r["design_s"] else "")
        for p, r in runs.items()
    )
    return "\n".join(
        [
            "Tuned-preset plans, PAPAP the default strategy's (" + plans + "). Link masses and "
            "inertias scaled on the simulated plant only; noise σ_q = 1e-3 rad, σ_v = 1e-2 "
            "rad/s held at 200 Hz. "
            "Figures at the plan's end; max |τ| is the torque demanded (the plant applies at "
            "most the 2 N m limit).",
            "",
            results.table(
                (
                    "pattern",
                    "case",
                    "mode",
                    "COM angle error (rad)",
                    "max abs torque demanded (N m)",
                    "max joint excursion (rad)",
                    "wall s",
                ),
                [
                    (
                        p,
                        row["case"],
                        row["mode"],
                        f"{row['end_err']:.3f}",
                        f"{row['max_tau']:.2f}",
                        f"{row['excursion']:.2f}",
                        f"{row['wall_s']:.1f}",
                    )
                    for p, r in runs.items()
                    for row in r["rows"]
                ],
            ),
        ]
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patterns", nargs="+", default=["PAAAA", "PAPAA"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scales", type=float, nargs="+", default=list(SCALES), help="mass scales")
    ap.add_argument("--noise-seeds", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument(
        "--gains-final-weights",
        type=float,
        nargs="+",
        default=[DEFAULT_FINAL_WEIGHT],
        help="final_weight of the gains mode's design, one column each",
    )
    ap.add_argument("--tag", default="", help="write the section bench_robustness/table/TAG")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    args.modes = list(dict.fromkeys(args.modes))
    if not all(w > 0 and math.isfinite(w) for w in args.gains_final_weights):
        ap.error(f"--gains-final-weights must be positive, got {args.gains_final_weights}")
    if args.gains_final_weights != [DEFAULT_FINAL_WEIGHT] and "gains" not in args.modes:
        ap.error("--gains-final-weights needs the gains mode in --modes")
    page = results.page_from_args(ap, args)
    print("pattern  case         mode       end_err  max|tau|dem  excursion  wall_s")
    runs = {
        p: run_pattern(
            p, args.seed, args.scales, args.noise_seeds, args.modes, args.gains_final_weights
        )
        for p in args.patterns
    }
    results.write_section(
        page,
        f"{SECTION}/{args.tag}" if args.tag else SECTION,
        "Robustness: execution modes under mass error and sensor noise"
        + (f" ({args.tag})" if args.tag else ""),
        markdown(runs),
    )


if __name__ == "__main__":
    main()
