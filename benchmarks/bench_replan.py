"""Closed-loop execution under model error and pushes: open loop, task-space PD, time-varying
LQR and replanning, each followed by the upright LQR (prints figures; nothing asserted).
Writes ``bench_replan/table`` of ``docs/results.md``.

    python benchmarks/bench_replan.py                           # PAAAA, plan seed 0
    python benchmarks/bench_replan.py --patterns PAAAA PAPAA --seeds 0 1 --modes task replan

Per pattern and seed the plan is the ``catch`` preset's for one passive joint (it ends inside
the upright LQR's region of attraction) and the default strategy's preset otherwise, planned
from that seed (the next seeds if it finds nothing). Cases: link masses (and inertias) x0.9 and
x1.1 on the simulated plant only; measurement noise (σ_q 1e-3 rad, σ_v 1e-2 rad/s at 200 Hz);
a push of +0.5 rad/s on every joint velocity at 40 % of the plan. Each run lasts the plan plus
``--hold`` seconds; "held" means the run ends with at least 10 s inside 0.1 rad of upright
(``final_hold_s``), which a replanned run may reach later than the plan's end. The replanning
columns give its searches and their wall seconds (simulated time stands still while it plans).
"""

from __future__ import annotations

import argparse
import statistics
import time

import results

from tspfl_drake.control.tvlqr import plan_tvlqr
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution import StateNoise, evaluate
from tspfl_drake.planning import PlannerConfig, plan_from_search, plan_reference, plan_swingup
from tspfl_drake.planning.strategy import default_preset
from tspfl_drake.planning.swingup import swingup_meta
from tspfl_drake.robots import make_pendulum_plant

SECTION = "bench_replan/table"
MODES = ("open_loop", "task", "tvlqr", "replan")
HELD_S = 10.0


def make_plan(pattern: str, seed: int, tries: int = 8):
    preset = "catch" if pattern.count("P") == 1 else default_preset(pattern)
    plant = make_pendulum_plant(pattern)
    for s in range(seed, seed + tries):
        cfg = PlannerConfig.preset(preset, pattern=pattern, seed=s)
        try:
            res = plan_swingup(plant, cfg)
        except NoPathFoundError:
            continue
        return plan_from_search(plant, res, meta=swingup_meta(cfg, res)), preset, s
    raise SystemExit(f"no {pattern} plan from seeds {seed}..{seed + tries - 1}")


def cases(duration: float):
    return [
        ("mass x0.9", dict(mass_scale=0.9)),
        ("mass x1.1", dict(mass_scale=1.1)),
        ("noise", dict(noise=StateNoise(), seed=0)),
        ("push 0.5 rad/s at 40 %", dict(pushes=[(0.4 * duration, 0.5)])),
    ]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patterns", nargs="+", default=["PAAAA"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--hold", type=float, default=15.0, help="simulated s after the plan")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows, held = [], {m: [0, 0] for m in args.modes}
    for pattern in args.patterns:
        for seed in args.seeds:
            plan, preset, s = make_plan(pattern, seed)
            model = make_pendulum_plant(plan.model_source())
            ref = plan_reference(model, plan)
            design = plan_tvlqr(model, ref) if "tvlqr" in args.modes else None
            print(f"# {pattern} {preset} seed {s}: {plan.duration:.2f} s", flush=True)
            for label, kw in cases(plan.duration):
                for mode in args.modes:
                    extra = dict(tvlqr=design) if mode == "tvlqr" else {}
                    t0 = time.perf_counter()
                    r = evaluate(
                        plan, mode, reference=ref, balance=True, extra_time=args.hold, **kw,
                        **extra,
                    )  # fmt: skip
                    wall = time.perf_counter() - t0
                    ok = r["final_hold_s"] >= HELD_S - 1e-9
                    held[mode][0] += int(ok)
                    held[mode][1] += 1
                    walls = r.get("replan_wall_s", [])
                    row = [
                        pattern,
                        str(s),
                        label,
                        mode,
                        "yes" if ok else "no",
                        f"{r['final_hold_s']:.1f}",
                        f"{r['final_com_angle_error']:.3f}",
                        "-" if mode != "replan" else f"{r['replans']}/{len(walls)}",
                        "-" if not walls else f"{statistics.median(walls):.2f}/{max(walls):.2f}",
                        f"{wall:.1f}",
                    ]
                    rows.append(row)
                    print("  ".join(row), flush=True)
    head = [
        "pattern",
        "seed",
        "case",
        "mode",
        f"held {HELD_S:g} s",
        "final hold s",
        "final COM angle error rad",
        "replans ok/all",
        "replan wall s median/max",
        "run wall s",
    ]
    summary = ", ".join(f"{m} {a}/{b}" for m, (a, b) in held.items())
    body = (
        f"Runs of plan + {args.hold:g} s; held = ends with at least {HELD_S:g} s within 0.1 rad "
        f"of upright. Held per mode: {summary}.\n\n" + results.table(head, rows)
    )
    print(body)
    if page is not None:
        results.write_section(page, SECTION, "Execution under model error and pushes", body)


if __name__ == "__main__":
    main()
