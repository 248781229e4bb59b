"""Time-varying LQR design time per Riccati integrator and per form of the Riccati equation.

``design_tvlqr``'s ``riccati_scheme`` and ``riccati_form``.

Drake's square-root finite-horizon LQR integrates the Riccati equation backward with dense
output and then multiplies the dense output's polynomial pieces (S = P Pᵀ); on these nominals
that product, not the integration, takes most of the design's time, so the integrator that
takes the fewest steps makes the fastest design. For each nominal and each integrator of
``tspfl_drake.control.tvlqr.RICCATI_SCHEMES``, in one process: the design's wall time, its
ratio to RK3's (the integrator used before RK5 became the default) on the same nominal, the
number of pieces of the dense output, and the largest difference of the gains K(t) from RK3's,
relative to RK3's largest gain, over 400 instants. Then the same with the plain Riccati form
(S itself integrated, no product of pieces afterwards; ``--no-plain`` skips it), which fails
where S grows too fast (its row says after how long).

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
from tspfl_drake.control.tvlqr import RICCATI_FORMS, RICCATI_SCHEMES, design_tvlqr
from tspfl_drake.errors import TvlqrDesignError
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


def run_case(name: str, schemes: list[str], plain: bool) -> list[dict]:
    """Designs along one nominal with the baseline, each of ``schemes`` and, if ``plain``, the
    default integrator on the plain Riccati form; prints and returns one row per design."""
    model, x0, u0 = CASES[name][1]()
    variants = [(BASELINE, "square_root")] + [(s, "square_root") for s in schemes if s != BASELINE]
    if plain:
        variants.append((RICCATI_SCHEMES[0], "plain"))
    rows, K0, wall0 = [], None, None
    for scheme, form in variants:
        start = time.perf_counter()
        try:
            design = design_tvlqr(model, x0, u0, riccati_scheme=scheme, riccati_form=form)
        except TvlqrDesignError as e:
            design, error = None, str(e)
        wall = time.perf_counter() - start
        row = dict(
            case=name,
            scheme=scheme,
            form=form,
            wall_s=wall,
            ratio=wall / wall0 if wall0 else 1.0,
            nominal_pieces=int(x0.get_number_of_segments()),
            duration_s=float(x0.end_time() - x0.start_time()),
        )
        if design is None:
            row.update(pieces=None, gain_difference=None, failed=error)
            print(f"{name:20s} {scheme:18s} {form:11s} failed after {wall:.2f} s: {error}")
            rows.append(row)
            continue
        t = np.linspace(design.t0, design.tf, 400)
        K = np.array([design.result.K.value(float(ti)) for ti in t])
        if K0 is None:
            K0, wall0 = K, wall
        row.update(
            pieces=int(design.result.S.get_number_of_segments()),
            gain_difference=float(np.max(np.abs(K - K0)) / np.max(np.abs(K0))),
            failed="",
        )
        rows.append(row)
        print(
            f"{name:20s} {scheme:18s} {form:11s} {wall:7.2f} s  x{row['ratio']:.2f} of "
            f"{BASELINE}  {row['pieces']:5d} pieces (nominal {row['nominal_pieces']}, "
            f"{row['duration_s']:.2f} s)  gains within {row['gain_difference']:.2g}",
            flush=True,
        )
    return rows


def markdown(rows: list[dict]) -> str:
    return "\n".join(
        [
            f"`design_tvlqr` along each nominal with each Riccati integrator on the square-root "
            f"form, and the default integrator on the plain form (accuracy 1e-2, max step "
            f"0.1 s), one process; ratio = wall time / {BASELINE}'s on the same nominal "
            f"(square-root form); gains = max |K - K_{BASELINE}| / max |K_{BASELINE}| over 400 "
            f"instants; a failed design's wall time is the time to its failure.",
            "",
            results.table(
                (
                    "nominal",
                    "length s",
                    "nominal pieces",
                    "integrator",
                    "Riccati form",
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
                        r["form"] + (" (default)" if r["form"] == RICCATI_FORMS[0] else ""),
                        f"{r['wall_s']:.2f}" + (" (failed)" if r["failed"] else ""),
                        f"{r['ratio']:.2f}",
                        "-" if r["failed"] else r["pieces"],
                        "-" if r["failed"] else f"{r['gain_difference']:.1e}",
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
    ap.add_argument("--no-plain", action="store_true", help="skip the plain Riccati form's design")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows = [row for case in args.cases for row in run_case(case, args.schemes, not args.no_plain)]
    results.write_section(
        page, "bench_tvlqr/design", "TVLQR design time per Riccati integrator", markdown(rows)
    )


if __name__ == "__main__":
    main()
