"""Time-varying LQR design time per Riccati integrator (``design_tvlqr(riccati_scheme=...)``).

Drake's square-root finite-horizon LQR integrates the Riccati equation backward with dense
output and then multiplies the dense output's polynomial pieces (S = P Pᵀ); on these nominals
that product, not the integration, takes most of the design's time, so the integrator that
takes the fewest steps makes the fastest design. For each nominal and each integrator of
``tspfl_drake.control.tvlqr.RICCATI_SCHEMES``, in one process: the design's wall time, its
ratio to RK3's (the integrator used before RK5 became the default) on the same nominal, the
number of pieces of the dense output, and the largest difference of the gains K(t) from RK3's,
relative to RK3's largest gain, over 400 instants.

    python benchmarks/bench_tvlqr.py                          # all nominals, ~5 min on 2 cores
    python benchmarks/bench_tvlqr.py --cases papaa_bridge paaaa_polish --no-results

The nominals are the repository's saved plans (tests/data): the PAPAA plan's catch bridge
(``bridge_to_upright``) and its whole reference (``plan_tvlqr``), the PAAAA plan's polish
(``polish_plan``), the 10-link plan's reference, and PAPAP seed 12's bridge (the nominal on
which Drake's design once crashed; docs/drake_bug_tvlqr.md). The section is
``bench_tvlqr/design`` of docs/results.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np
import results

from tspfl_drake import robots
from tspfl_drake.control.tvlqr import RICCATI_SCHEMES, design_tvlqr
from tspfl_drake.planning import Plan, bridge_to_upright, plan_reference, polish_plan

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
BASELINE = "runge_kutta3"


def _saved(name: str):
    plan = Plan.load(DATA / f"{name}.plan.npz")
    return robots.make_pendulum_plant(plan.pendulum_spec()), plan


def _papaa_bridge():
    plant, plan = _saved("swingup_PAPAA_tvlqr")
    br = bridge_to_upright(plant, plan, plan_reference(plant, plan))
    return plant, br.x, br.u


def _reference(name: str):
    plant, plan = _saved(name)
    ref = plan_reference(plant, plan)
    return plant, ref.state_trajectory(plant), ref.u_trajectory()


def _paaaa_polish():
    plant, plan = _saved("swingup_PAAAA")
    pol = polish_plan(plant, plan)
    if pol.x is None:
        raise RuntimeError(f"the PAAAA polish gave no solution: {pol.reason}")
    return plant, pol.x, pol.u


def _papap_seed12_bridge():
    spec = importlib.util.spec_from_file_location("seed12", DATA / "make_papap_seed12_bridge.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    nominal = module.load_nominal()
    return Plan.load(module.PLAN).make_plant(), nominal["x"], nominal["u"]


#: name -> (what it is, a function returning (model, x0, u0)).
CASES = {
    "papaa_bridge": ("PAPAA plan's catch bridge", _papaa_bridge),
    "papaa_plan": ("PAPAA plan's reference", lambda: _reference("swingup_PAPAA_tvlqr")),
    "paaaa_polish": ("PAAAA plan's polish", _paaaa_polish),
    "10link_plan": ("10-link plan's reference", lambda: _reference("swingup_10link_tvlqr")),
    "papap_seed12_bridge": ("PAPAP seed 12's bridge", _papap_seed12_bridge),
}


def run_case(name: str, schemes: list[str]) -> list[dict]:
    """Designs along one nominal with the baseline and each of ``schemes``; prints and
    returns one row per integrator."""
    model, x0, u0 = CASES[name][1]()
    rows, K0, wall0 = [], None, None
    for scheme in [BASELINE] + [s for s in schemes if s != BASELINE]:
        start = time.perf_counter()
        design = design_tvlqr(model, x0, u0, riccati_scheme=scheme)
        wall = time.perf_counter() - start
        t = np.linspace(design.t0, design.tf, 400)
        K = np.array([design.result.K.value(float(ti)) for ti in t])
        if K0 is None:
            K0, wall0 = K, wall
        row = dict(
            case=name,
            scheme=scheme,
            wall_s=wall,
            ratio=wall / wall0,
            pieces=int(design.result.S.get_number_of_segments()),
            nominal_pieces=int(x0.get_number_of_segments()),
            duration_s=float(design.tf - design.t0),
            gain_difference=float(np.max(np.abs(K - K0)) / np.max(np.abs(K0))),
        )
        rows.append(row)
        print(
            f"{name:20s} {scheme:18s} {wall:7.2f} s  x{row['ratio']:.2f} of {BASELINE}  "
            f"{row['pieces']:5d} pieces (nominal {row['nominal_pieces']}, "
            f"{row['duration_s']:.2f} s)  gains within {row['gain_difference']:.2g}",
            flush=True,
        )
    return rows


def markdown(rows: list[dict]) -> str:
    return "\n".join(
        [
            f"`design_tvlqr` along each nominal with each Riccati integrator (accuracy 1e-2, "
            f"max step 0.1 s), one process; ratio = wall time / {BASELINE}'s on the same "
            f"nominal; gains = max |K - K_{BASELINE}| / max |K_{BASELINE}| over 400 instants.",
            "",
            results.table(
                (
                    "nominal",
                    "length s",
                    "nominal pieces",
                    "integrator",
                    "wall s",
                    f"ratio to {BASELINE}",
                    "dense-output pieces",
                    "gains differ by",
                ),
                [
                    (
                        CASES[r["case"]][0],
                        f"{r['duration_s']:.2f}",
                        r["nominal_pieces"],
                        r["scheme"] + (" (default)" if r["scheme"] == RICCATI_SCHEMES[0] else ""),
                        f"{r['wall_s']:.2f}",
                        f"{r['ratio']:.2f}",
                        r["pieces"],
                        f"{r['gain_difference']:.1e}",
                    )
                    for r in rows
                ],
            ),
        ]
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument(
        "--schemes", nargs="+", default=list(RICCATI_SCHEMES), choices=list(RICCATI_SCHEMES)
    )
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows = [row for case in args.cases for row in run_case(case, args.schemes)]
    results.write_section(
        page, "bench_tvlqr/design", "TVLQR design time per Riccati integrator", markdown(rows)
    )


if __name__ == "__main__":
    main()
