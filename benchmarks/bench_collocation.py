"""The kernel in the optimizer's and the designer's hot loops, against Drake's own, in the same
process (prints figures; nothing asserted). Writes ``bench_collocation/kernel`` of
``docs/results.md``.

    python benchmarks/bench_collocation.py          # the saved PAAAA, PAPAA, PAPAP plans
    python benchmarks/bench_collocation.py --plans swingup_PAPAP --no-results

Per saved plan (``tests/data/NAME.plan.npz``):

1. The polish (``polish_plan``, its defaults) with the collocation's dynamics constraints on
   Drake's plant in AutoDiffXd (``dynamics="drake"``) and on the kernel (``"kernel"``, the
   default): wall seconds, every stage's SNOPT seconds, the status and the polished cost J.
2. On the kernel's polished plan, the time-varying LQR designed by Drake's continuous Riccati
   integration (``method="riccati"``) and by the sampled recursion (``"sampled"``, 10 and
   5 ms): design seconds, the median over the horizon of max |K_sampled − K_riccati| / max
   |K_riccati|, and whether each holds the plan upright for 10 s after its end at x1 and x1.05
   link mass (TVLQR, then the upright LQR).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import results

from tspfl_drake.execution import evaluate
from tspfl_drake.planning import polish_plan, polish_reference, polish_tvlqr
from tspfl_drake.planning.plan import Plan

SECTION = "bench_collocation/kernel"
DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
DESIGNS = (("riccati", {"method": "riccati"}), ("sampled 10 ms", {"method": "sampled"}),
           ("sampled 5 ms", {"method": "sampled", "period": 0.005}))  # fmt: skip


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--plans", nargs="+", default=["swingup_PAAAA", "swingup_PAPAA", "swingup_PAPAP"]
    )
    ap.add_argument("--hold", type=float, default=10.0, help="simulated s after the plan")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    polish_rows, design_rows = [], []
    for name in args.plans:
        plan = Plan.load(DATA / f"{name}.plan.npz")
        model = plan.make_plant()
        polished = {}
        for dynamics in ("drake", "kernel"):
            t0 = time.perf_counter()
            r = polish_plan(model, plan, dynamics=dynamics, open_loop=False)
            wall = time.perf_counter() - t0
            polished[dynamics] = (r, wall)
            stages = " + ".join(f"{s['seconds']:.1f}" for s in r.report()["stages"])
            cost = r.candidate.cost if r.candidate is not None else float("nan")
            polish_rows.append([name, dynamics, r.status, f"{cost:.4f}", stages, f"{wall:.1f}"])
            print("  ".join(polish_rows[-1]), flush=True)
        drake_wall, kernel_wall = polished["drake"][1], polished["kernel"][1]
        polish_rows.append([name, "kernel / drake", "", "", "", f"{kernel_wall / drake_wall:.2f}"])
        pol = polished["kernel"][0]
        if not pol.polished:
            continue
        ref = polish_reference(model, pol)
        exact, base = None, None
        for label, kw in DESIGNS:
            d = polish_tvlqr(model, pol, **kw)
            t = np.linspace(d.t0, d.tf - 0.05, 400)
            K = np.array([d.gain(float(ti)) for ti in t])
            if exact is None:
                exact, base, distance = K, d.wall_s, "-"
            else:
                rel = np.abs(K - exact).max(axis=(1, 2)) / np.abs(exact).max(axis=(1, 2))
                distance = f"{np.median(rel):.3f}"
            held = []
            for scale in (1.0, 1.05):
                run = evaluate(pol.plan, "tvlqr", tvlqr=d, reference=ref, balance=True,
                               extra_time=args.hold, mass_scale=scale)  # fmt: skip
                held.append(
                    f"x{scale:g}: {'yes' if run['final_hold_s'] >= args.hold - 1e-9 else 'no'}"
                )
            design_rows.append([name, label, f"{d.wall_s:.3f}", f"{d.wall_s / base:.4f}",
                                distance, " ".join(held)])  # fmt: skip
            print("  ".join(design_rows[-1]), flush=True)
    body = (
        "The polish with the collocation's dynamics constraints on Drake's plant (AutoDiffXd) and "
        "on the kernel (the default), then the TVLQR along the kernel's polished plan designed "
        "by Drake's continuous Riccati integration and by the sampled recursion; held = 10 s "
        "within 0.1 rad of upright after the plan (TVLQR, then the upright LQR).\n\n"
        + results.table(
            ["plan", "dynamics", "status", "J", "SNOPT stages s", "polish wall s"], polish_rows
        )
        + "\n\n"
        + results.table(
            ["plan", "design", "wall s", "/ riccati", "median K distance", "held"], design_rows
        )
    )
    print(body)
    if page is not None:
        results.write_section(page, SECTION, "The kernel in the optimizer and the designer", body)


if __name__ == "__main__":
    main()
