"""Search then polish: the search plan as DirectCollocation's initial guess, against cold
DirectCollocation from a straight-line guess, in the same run (prints; writes a results section).

For each pattern and seed 0..N-1:

1. The search (``--search default``): the default strategy, as ``tspfl swingup PATTERN`` runs it:
   the pattern's preset at seeds s, s+1, ... (``default_portfolio``) until a plan passes
   Drake's (stabilized) replay at the three accuracies of ``verify``; the time is that of all the
   attempts made. An attempt is the same search whichever benchmark seed reaches it, so each
   runs once and is charged to every seed that reaches it. ``--search preset``: the first
   attempt alone (one seed, no restarts). A seed without a verified plan counts as a failure
   of the search (its time is reported).
2. The polish (:func:`tspfl_drake.planning.polish.polish_plan`, its defaults and
   ``--time-weight``): cost ∫ u'u dt + w T, the plan's torque and joint limits, into the
   upright equilibrium at rest; verified interval by interval (``verify_pieces``: the open-loop
   replay of a plan ending at the unstable upright equilibrium diverges, see
   ``tspfl_drake/planning/polish_check.py``). Time = search + polish (its verification
   included).
3. The catch (:func:`tspfl_drake.execution.catch_plan`): the polished plan, or, if the polish
   does not verify, the bridge of the search plan's tail into upright; then the time-varying
   LQR design along it. Its time = polish (+ bridge) + design.
4. Closed loop (``--mass-scales``): the caught plan tracked by the time-varying LQR, then the
   upright LQR, for ``--hold`` s after the plan; "held" means the COM stayed within 0.1 rad of
   upright for the whole hold (links ``scale`` times heavier in the simulated plant, the
   controllers keep the nominal model).

Cold DC, once per pattern (deterministic): the same problem (``solve_collocation``, the same
limits, cost and final state) from a straight-line guess from the start to upright, zero
torque, ``--dc-samples`` knots, duration in ``--dc-duration``; in a child process killed after
``--dc-timeout`` s (SNOPT cannot be interrupted from Python); verified the same way as the
polished plans. Its effort is on the same footing as the polished plans'.

Run: ``python benchmarks/bench_polish.py`` (the issue's targets: ``--seeds 10``; many
minutes). Quick check: ``--patterns PAAAA --seeds 1 --hold 2 --mass-scales 1.0 --no-results``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import results
from bench_direct_collocation import run_in_child
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution import catch_plan, evaluate
from tspfl_drake.planning import (
    PlanCost,
    plan_from_search,
    plan_swingup,
    swingup_meta,
    verify,
    verify_pieces,
)
from tspfl_drake.planning.bridge import collocation_plan, upright_bounds
from tspfl_drake.planning.polish import solve_collocation
from tspfl_drake.planning.strategy import default_portfolio
from tspfl_drake.robots import make_pendulum_plant
from tspfl_drake.robots.pendulum import paper_pendulum

SECTION = "bench_polish/comparison"


#: The default strategy's attempts already run: (pattern, preset seed) -> (search s, plan or
#: None, verified). Seed s of the default strategy tries preset seeds s, s+1, ...: an attempt
#: is the same search whichever benchmark seed reaches it, so it runs once and its own wall
#: time is charged to every benchmark seed that reaches it.
_ATTEMPTS: dict = {}
#: (pattern, the plan's attempt seed) -> its row: seeds that reach the same verified attempt
#: share its catch and closed-loop runs (deterministic), computed once.
_CAUGHT: dict = {}


def _attempt(plant, spec, cfg) -> tuple[float, object, bool]:
    key = (cfg.pattern, cfg.seed)
    if key not in _ATTEMPTS:
        t0 = time.perf_counter()
        try:
            result = plan_swingup(plant, cfg)
        except NoPathFoundError:
            _ATTEMPTS[key] = (time.perf_counter() - t0, None, False)
        else:
            plan = plan_from_search(plant, result, meta=swingup_meta(cfg, result, spec))
            ok = verify(
                plant,
                plan,
                goal_angle_tol=cfg.goal_angle_tol,
                goal_distance_fraction=cfg.goal_distance_fraction,
            ).passed
            _ATTEMPTS[key] = (time.perf_counter() - t0, plan, bool(ok))
    return _ATTEMPTS[key]


def search(plant, spec, pattern: str, seed: int, how: str) -> tuple[float, object, int]:
    """The search of one benchmark seed: ``(seconds to a verified plan or to giving up, the
    verified plan or None, attempts made)``. ``how``: ``default``, the default strategy
    (:func:`~tspfl_drake.planning.strategy.default_portfolio`, first verified attempt in
    order, exactly as ``tspfl swingup PATTERN``), or ``preset``, its first attempt only."""
    configs = default_portfolio(pattern, seed=seed)
    if how == "preset":
        configs = configs[:1]
    total = 0.0
    for k, cfg in enumerate(configs, 1):
        wall, plan, ok = _attempt(plant, spec, cfg)
        total += wall
        if ok:
            return total, plan, k
    return total, None, len(configs)


def search_then_polish(pattern: str, seed: int, args) -> dict:
    """One seed: search (verified), catch (polish, else bridge; then the TVLQR design), track
    closed loop."""
    spec = paper_pendulum(pattern)
    plant = make_pendulum_plant(spec)
    search_s, plan, attempts = search(plant, spec, pattern, seed, args.search)
    row = dict(seed=seed, search_s=search_s, searched=plan is not None, attempts=attempts)
    if plan is None:
        return row
    key = (pattern, plan.meta["planner"]["seed"])
    if key in _CAUGHT:  # the same plan as an earlier seed's: the same (deterministic) catch
        return dict(_CAUGHT[key], seed=seed, search_s=search_s, attempts=attempts,
                    total_s=search_s + _CAUGHT[key]["polish_s"])  # fmt: skip
    catch = catch_plan(plant, plan, polish=dict(time_weight=args.time_weight))
    pol = catch.polish
    row.update(
        search=pol.search.summary(),
        status=pol.status,
        reason=pol.reason,
        polish_s=pol.wall_s,
        total_s=search_s + pol.wall_s,
        verified=pol.verified,
        polished=pol.candidate.summary() if pol.polished else None,
        catch=catch.summary(),
        held={},
    )
    if catch.caught:
        for scale in args.mass_scales:
            s = evaluate(mass_scale=scale, extra_time=args.hold, **catch.tracking())
            row["held"][scale] = s["upright_hold_s"] >= args.hold - 0.02
    _CAUGHT[key] = row
    return row


def cold_dc(setting: dict) -> dict:
    """Cold DirectCollocation on the polish's problem from a straight-line guess, verified as
    the polished plans are."""
    pattern, N = setting["pattern"], setting["samples"]
    plant = make_pendulum_plant(pattern)
    nx = 2 * plant.num_positions()
    t0 = time.perf_counter()
    x0 = np.zeros(nx)  # hanging at rest
    lo, hi = upright_bounds(plant, np.r_[math.pi, np.zeros(nx - 1)])
    T_lo, T_hi = setting["duration"]
    T_guess = 0.5 * (T_lo + T_hi)
    sol = solve_collocation(
        plant,
        x0,
        (lo, hi),
        PiecewisePolynomial.FirstOrderHold([0.0, T_guess], np.column_stack([x0, lo])),
        PiecewisePolynomial.FirstOrderHold([0.0, T_guess], np.zeros((plant.num_actuators(), 2))),
        samples=N,
        duration=(T_lo, T_hi),
        time_weight=setting["time_weight"],
        major_iterations_limit=setting["major_iterations_limit"],
    )
    out = dict(setting, solve_s=sol.seconds, status=sol.status, success=sol.success)
    if sol.success:
        plan = collocation_plan(plant, sol.h, sol.X, sol.u, 10, dict(method="cold DC"))
        check = verify_pieces(plant, plan, open_loop=False)
        out.update(
            verified=check.passed, why=check.why(), cost=PlanCost.of(plan, setting["time_weight"])
        )
        out["cost"] = out["cost"].summary()
    out["wall_s"] = time.perf_counter() - t0
    return out


def run_cold_dc(setting: dict, budget_s: float) -> dict:
    """``cold_dc`` in a child process killed after ``budget_s`` (bench_direct_collocation's
    :func:`run_in_child`)."""
    return run_in_child(cold_dc, setting, budget_s)


def _f(x, fmt="{:.3f}") -> str:
    return "-" if x is None else fmt.format(x)


def pattern_rows(pattern: str, rows: list[dict], dc: dict, scales) -> list[tuple]:
    out = []
    for r in rows:
        p = r.get("polished")
        s = r.get("search")
        out.append(
            (
                pattern,
                f"search+polish, seed {r['seed']}",
                f"{_f(s and s['effort'])} → {_f(p and p['effort'])}",
                f"{_f(s and s['duration_s'], '{:.2f}')} → {_f(p and p['duration_s'], '{:.2f}')}",
                _f(p and p["max_abs_torque"]),
                f"{r['search_s']:.1f} + {_f(r.get('polish_s'), '{:.1f}')}",
                "no search plan" if not r["searched"] else r["status"],
                _catch_cell(r.get("catch")),
                " ".join(f"x{k:g}: {'yes' if v else 'no'}" for k, v in r.get("held", {}).items())
                or "-",
            )
        )
    if dc.get("timed_out"):
        status = f"timeout after {dc['wall_s']:.0f} s"
    elif "error" in dc:
        status = dc["error"][:40]
    elif not dc["success"]:
        status = f"SNOPT {dc['status']}"
    else:
        status = "verified" if dc["verified"] else f"not verified: {dc['why']}"
    c = dc.get("cost")
    out.append(
        (
            pattern,
            f"cold DC, N={dc['samples']}",
            _f(c and c["effort"]),
            _f(c and c["duration_s"], "{:.2f}"),
            _f(c and c["max_abs_torque"]),
            f"{dc['wall_s']:.1f}",
            status,
            "-",
            "-",
        )
    )
    return out


def _catch_cell(c) -> str:
    if c is None:
        return "-"
    if c["method"] == "none":
        return "none"
    parts = f"{c['polish_s']:.1f}" + (f" + {c['bridge_s']:.1f}" if c["bridge_s"] else "")
    return f"{c['method']}: {parts} + {c['design_s']:.1f} = {c['wall_s']:.1f}"


def summary_lines(pattern: str, rows: list[dict], dc: dict) -> list[str]:
    searched = [r for r in rows if r["searched"]]
    ok = [r for r in searched if r.get("status") == "polished"]
    line = (
        f"{pattern}: {len(ok)}/{len(searched)} search plans polished and verified "
        f"({len(rows) - len(searched)} of {len(rows)} seeds gave no verified search plan)"
    )
    dc_ok = dc.get("success") and dc.get("verified")
    if ok:
        best = min(r["polished"]["effort"] for r in ok)
        med_total = float(np.median([r["total_s"] for r in ok]))
        line += f"; best polished effort {best:.3f}, median search+polish {med_total:.1f} s"
        if dc_ok:
            line += (
                f"; cold DC effort {dc['cost']['effort']:.3f} in {dc['wall_s']:.1f} s "
                f"(polished best / cold DC = {best / dc['cost']['effort']:.2f}, "
                f"time ratio {med_total / dc['wall_s']:.2f})"
            )
    if not dc_ok:
        line += "; cold DC gave no verified plan"
    caught = [r for r in searched if r["catch"]["method"] != "none"]
    held = [r for r in caught if r["held"] and all(r["held"].values())]
    scales = ", ".join(f"x{k:g}" for k in (searched[0]["held"] if searched else {}))
    catch = (
        f"{pattern} catch: {len(caught)}/{len(searched)} verified plans caught "
        f"({sum(r['catch']['method'] == 'polish' for r in caught)} by the polish, "
        f"{sum(r['catch']['method'] == 'bridge' for r in caught)} by the bridge), "
        f"{len(held)}/{len(searched)} held upright for the whole hold at {scales or '-'}"
    )
    if caught:
        walls = [r["catch"]["wall_s"] for r in caught]
        catch += f"; catch wall (polish/bridge + TVLQR design) median {np.median(walls):.1f} s, "
        catch += f"max {max(walls):.1f} s"
    return [line, catch]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--patterns", nargs="+", default=["PAAAA", "PAPAA", "PAPAP"])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per pattern")
    ap.add_argument(
        "--search",
        choices=("default", "preset"),
        default="default",
        help="default: the default strategy (restarts until a verified plan, as `tspfl "
        "swingup`); preset: its first attempt only",
    )
    ap.add_argument("--time-weight", type=float, default=1.0)
    ap.add_argument("--tag", default="", help="write the section bench_polish/comparison/TAG")
    ap.add_argument("--mass-scales", type=float, nargs="*", default=[1.0, 1.05])
    ap.add_argument("--hold", type=float, default=10.0, help="s held upright after the plan")
    ap.add_argument("--dc-samples", type=int, default=31)
    ap.add_argument("--dc-duration", type=float, nargs=2, default=[2.0, 10.0])
    ap.add_argument("--dc-timeout", type=float, default=300.0, help="s per cold DC solve")
    ap.add_argument("--dc-major-iterations-limit", type=int, default=3000)
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be at least 1")
    page = results.page_from_args(ap, args)
    head = (
        "pattern",
        "method",
        "effort ∫u² (search → polished)",
        "duration s",
        "max abs u (N m)",
        "wall s (search + polish)",
        "outcome",
        "catch: method, s (polish + bridge + design)",
        "held upright (TVLQR + LQR)",
    )
    table, lines = [], []
    for pattern in args.patterns:
        setting = dict(
            pattern=pattern,
            samples=args.dc_samples,
            duration=tuple(args.dc_duration),
            time_weight=args.time_weight,
            major_iterations_limit=args.dc_major_iterations_limit,
        )
        print(f"{pattern}: cold DirectCollocation N={args.dc_samples} ...", flush=True)
        dc = run_cold_dc(setting, args.dc_timeout)
        print(f"  {dc.get('status', 'timeout')} in {dc['wall_s']:.1f} s", flush=True)
        rows = []
        for seed in range(args.seeds):
            r = search_then_polish(pattern, seed, args)
            rows.append(r)
            p = r.get("polished")
            print(
                f"  seed {seed}: search {r['search_s']:.1f} s "
                + (
                    f"-> {r['status']} in {r['polish_s']:.1f} s"
                    + (
                        f", effort {r['search']['effort']:.3f} -> {p['effort']:.3f}, "
                        f"duration {r['search']['duration_s']:.2f} -> {p['duration_s']:.2f} s, "
                        f"catch {r['catch']['method']} {r['catch']['wall_s']:.1f} s, "
                        f"held {r['held']}"
                        if p
                        else f" ({r['reason']}); catch {r['catch']['method']}, held {r['held']}"
                    )
                    if r["searched"]
                    else "(no verified search plan)"
                ),
                flush=True,
            )
        table += pattern_rows(pattern, rows, dc, args.mass_scales)
        lines += summary_lines(pattern, rows, dc)
    print()
    print(results.table(head, table))
    print()
    for line in lines:
        print(line)
    results.write_section(
        page,
        f"{SECTION}/{args.tag}" if args.tag else SECTION,
        "Search then polish (DirectCollocation from the search plan) vs cold DirectCollocation"
        + (f" ({args.tag})" if args.tag else ""),
        "\n".join(
            [
                f"Cost ∫ u'u dt + {args.time_weight:g} T for both; every plan verified interval "
                "by interval (polish_check.verify_pieces). Search: "
                + (
                    "the default strategy (seed s tries the pattern's preset at seeds s, s+1, "
                    "... until Drake verifies a plan at 1e-8, 1e-10 and 1e-12; search s is the "
                    "time to that plan)"
                    if args.search == "default"
                    else "the default preset, one seed, no restarts"
                )
                + ". Catch (tspfl_drake.execution.catch_plan): the polish, or the bridge of the "
                "tail if the polish does not verify, then the TVLQR design. Held: TVLQR + "
                f"upright LQR for {args.hold:g} s after the plan, nominal and heavier links "
                "(the controllers keep the nominal model).",
                "",
                results.table(head, table),
                "",
                *[f"- {line}" for line in lines],
            ]
        ),
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
