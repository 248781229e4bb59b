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

    python benchmarks/bench_tvlqr.py                          # all nominals, 10-15 min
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


def run_case(name: str, schemes: list[str], plain: bool, repeats: int = 1) -> list[dict]:
    """Designs along one nominal with the baseline, each of ``schemes`` and, if ``plain``, the
    default integrator on the plain Riccati form, ``repeats`` rounds (each round in another
    order: the host's speed drifts); prints and returns one row per design, its wall time the
    median over the rounds."""
    model, x0, u0 = CASES[name][1]()
    variants = [(BASELINE, "square_root")] + [(s, "square_root") for s in schemes if s != BASELINE]
    if plain:
        variants.append((RICCATI_SCHEMES[0], "plain"))
    walls = {v: [] for v in variants}
    outcome = {}
    for r in range(repeats):
        k = r % len(variants)
        for scheme, form in variants[k:] + variants[:k]:
            start = time.perf_counter()
            try:
                design = design_tvlqr(model, x0, u0, riccati_scheme=scheme, riccati_form=form)
            except (TvlqrDesignError, RuntimeError) as e:  # RuntimeError: Drake's own, unwrapped
                design = f"{type(e).__name__}: {e}"
            walls[(scheme, form)].append(time.perf_counter() - start)
            outcome.setdefault((scheme, form), design)
    K = {}
    for v, design in outcome.items():
        if not isinstance(design, str):
            t = np.linspace(design.t0, design.tf, 400)
            K[v] = np.array([design.result.K.value(float(ti)) for ti in t])
    base = (BASELINE, "square_root")
    wall0 = float(np.median(walls[base])) if base in K else None
    rows = []
    for scheme, form in variants:
        design = outcome[(scheme, form)]
        wall = float(np.median(walls[(scheme, form)]))
        failed = isinstance(design, str)
        row = dict(
            case=name,
            scheme=scheme,
            form=form,
            wall_s=wall,
            walls=walls[(scheme, form)],
            ratio=None if wall0 is None else wall / wall0,
            nominal_pieces=int(x0.get_number_of_segments()),
            duration_s=float(x0.end_time() - x0.start_time()),
            error=design if failed else "",
            pieces=None if failed else int(design.result.S.get_number_of_segments()),
            gain_difference=None,
        )
        if not failed and base in K:
            K0 = K[base]
            row["gain_difference"] = float(
                np.max(np.abs(K[(scheme, form)] - K0)) / np.max(np.abs(K0))
            )
        rows.append(row)
        spread = " ".join(f"{w:.2f}" for w in row["walls"])
        if failed:
            print(f"{name:20s} {scheme:18s} {form:11s} failed after {spread} s: {design}")
            continue
        print(
            f"{name:20s} {scheme:18s} {form:11s} {wall:7.2f} s ({spread})  "
            f"x{_fmt(row['ratio'], '.2f')} of {BASELINE}  {row['pieces']:5d} pieces (nominal "
            f"{row['nominal_pieces']}, {row['duration_s']:.2f} s)  gains within "
            f"{_fmt(row['gain_difference'], '.2g')}",
            flush=True,
        )
    return rows


def _fmt(value, spec: str) -> str:
    """``value`` formatted, or "-" for None (no baseline to compare with)."""
    return "-" if value is None else format(value, spec)


def markdown(rows: list[dict], repeats: int = 1) -> str:
    return "\n".join(
        [
            f"`design_tvlqr` along each nominal with each Riccati integrator on the square-root "
            f"form, and the default integrator on the plain form (accuracy 1e-2, max step "
            f"0.1 s), one process, {repeats} round(s) per nominal in rotating order, wall s = "
            f"their median; ratio = wall time / {BASELINE}'s on the same nominal "
            f"(square-root form); gains = max |K - K_{BASELINE}| / max |K_{BASELINE}| over 400 "
            f"instants ('-' where the baseline failed); a failed design's wall time is the "
            f"time to its failure.",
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
                        f"{r['wall_s']:.2f}" + (" (failed)" if r["error"] else ""),
                        _fmt(r["ratio"], ".2f"),
                        _fmt(r["pieces"], "d"),
                        _fmt(r["gain_difference"], ".1e"),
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
    ap.add_argument(
        "--repeats", type=int, default=1, help="rounds per nominal; wall time = their median"
    )
    ap.add_argument("--tag", default="", help="write the section bench_tvlqr/design/TAG")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    page = results.page_from_args(ap, args)
    rows = [
        row
        for case in args.cases
        for row in run_case(case, args.schemes, not args.no_plain, args.repeats)
    ]
    results.write_section(
        page,
        "bench_tvlqr/design" + (f"/{args.tag}" if args.tag else ""),
        "TVLQR design time per Riccati integrator and form"
        + (f" ({args.tag})" if args.tag else ""),
        markdown(rows, args.repeats),
    )


if __name__ == "__main__":
    main()
