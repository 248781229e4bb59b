"""Closed-loop execution under model error and pushes: open loop, task-space PD, time-varying
LQR and replanning, each followed by the upright LQR (prints figures; nothing asserted).
Writes ``bench_replan/table`` of ``docs/results.md``.

    python benchmarks/bench_replan.py                           # PAAAA, plan seed 0
    python benchmarks/bench_replan.py --patterns PAAAA PAPAA --seeds 0 1 --modes task replan

Per pattern and seed the plan is the ``catch`` preset's for one passive joint (it ends inside
the upright LQR's region of attraction; the next seeds if it finds nothing) and otherwise the
default strategy's from that seed (``tspfl swingup PATTERN``: verified by Drake). Cases: link
masses (and inertias) x0.9 and x1.1 on the simulated plant only; measurement noise (σ_q 1e-3
rad, σ_v 1e-2 rad/s at 200 Hz); a push of +0.5 rad/s on every joint velocity at 40 % of the
plan; with ``--estimator`` also the noise read through the extended Kalman filter
(``EstimatorSettings()``, docs/execution.md). Each run lasts the plan plus ``--hold`` seconds;
"held" means the run ends with at least 10 s inside 0.1 rad of upright (``final_hold_s``),
which a replanned run may reach later than the plan's end. The replanning columns give its
searches and their wall seconds (simulated time stands still while it plans).

Modes on the search plan: ``open_loop``, ``task``, ``tvlqr`` (the TVLQR along the search plan,
which does not end at rest) and ``replan`` (task tracking, replanning by the search). Modes on
the caught plan (``catch_plan``: the plan polished, else its tail bridged, into the upright
equilibrium at rest; made once per plan): ``caught`` (its TVLQR, then the upright LQR) and
``replan_tvlqr`` (``ReplanSettings(tracking="tvlqr", tube_angle=0.1)``: the same TVLQR,
re-optimizing from the measured state when the robot leaves the tube).
"""

from __future__ import annotations

import argparse
import statistics
import time

import results

from tspfl_drake.control.estimation import EstimatorSettings
from tspfl_drake.control.tvlqr import plan_tvlqr
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution import ReplanSettings, StateNoise, catch_plan, evaluate
from tspfl_drake.planning import PlannerConfig, plan_from_search, plan_reference, plan_swingup
from tspfl_drake.planning.restarts import drake_accept, plan_swingup_portfolio
from tspfl_drake.planning.strategy import default_portfolio, default_preset
from tspfl_drake.planning.swingup import swingup_meta
from tspfl_drake.robots import make_pendulum_plant
from tspfl_drake.robots.pendulum import paper_pendulum

SECTION = "bench_replan/table"
MODES = ("open_loop", "task", "tvlqr", "replan", "caught", "replan_tvlqr")
#: replan_tvlqr's settings: a COM tube of 0.1 rad (not the task tracking's 0.3), so that it
#: re-optimizes before a disturbed robot near the top is beyond recovery.
TVLQR_REPLAN = ReplanSettings(tracking="tvlqr", tube_angle=0.1)
#: Modes that execute the caught plan (catch_plan: polished, else bridged, into upright at rest).
CAUGHT = ("caught", "replan_tvlqr")
HELD_S = 10.0


def make_plan(pattern: str, seed: int, tries: int = 8):
    """The plan of ``seed`` (the next seeds if it finds nothing): the ``catch`` preset's for one
    passive joint, else the default strategy's (``tspfl swingup PATTERN``: its portfolio from
    ``seed``, the first plan Drake verifies), so that every seed has a plan of its own."""
    plant = make_pendulum_plant(pattern)
    if pattern.count("P") != 1:
        accept, judged = drake_accept(plant, spec=paper_pendulum(pattern))
        res, cfg, _ = plan_swingup_portfolio(
            plant, default_portfolio(pattern, seed, attempts=tries), accept=accept
        )
        if res is None or not judged[cfg.seed][1].passed:
            raise SystemExit(f"no verified {pattern} plan from seeds {seed}..{seed + tries - 1}")
        return judged[cfg.seed][0], default_preset(pattern), cfg.seed
    for s in range(seed, seed + tries):
        cfg = PlannerConfig.preset("catch", pattern=pattern, seed=s)
        try:
            res = plan_swingup(plant, cfg)
        except NoPathFoundError:
            continue
        return plan_from_search(plant, res, meta=swingup_meta(cfg, res)), "catch", s
    raise SystemExit(f"no {pattern} plan from seeds {seed}..{seed + tries - 1}")


def cases(duration: float, estimator: bool = False):
    out = [
        ("mass x0.9", dict(mass_scale=0.9)),
        ("mass x1.1", dict(mass_scale=1.1)),
        ("noise", dict(noise=StateNoise(), seed=0)),
        ("push 0.5 rad/s at 40 %", dict(pushes=[(0.4 * duration, 0.5)])),
    ]
    if estimator:  # the same noise, the controllers reading the filter's estimate
        out.append(("noise, EKF", dict(noise=StateNoise(), seed=0, estimator=EstimatorSettings())))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patterns", nargs="+", default=["PAAAA"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--hold", type=float, default=15.0, help="simulated s after the plan")
    ap.add_argument(
        "--tag", default="", help="write the section bench_replan/table/TAG (one per study)"
    )
    ap.add_argument(
        "--estimator",
        action="store_true",
        help="add the case 'noise, EKF': the noise read through the extended Kalman filter",
    )
    ap.add_argument("--cases", nargs="+", default=None, help="run only the cases with these labels")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows, held, catches = [], {m: [0, 0] for m in args.modes}, []
    for pattern in args.patterns:
        for seed in args.seeds:
            plan, preset, s = make_plan(pattern, seed)
            model = make_pendulum_plant(plan.model_source())
            ref = plan_reference(model, plan)
            design = plan_tvlqr(model, ref) if "tvlqr" in args.modes else None
            print(f"# {pattern} {preset} seed {s}: {plan.duration:.2f} s", flush=True)
            catch = None
            if set(args.modes) & set(CAUGHT):
                catch = catch_plan(model, plan)
                print(f"# catch: {catch.summary()}", flush=True)
                catches.append((pattern, s, catch))
            for label, kw in cases(plan.duration, args.estimator):
                if args.cases and label not in args.cases:
                    continue
                for mode in args.modes:
                    t0 = time.perf_counter()
                    if mode in CAUGHT and not catch.caught:
                        r = dict(final_hold_s=0.0, final_com_angle_error=float("nan"))
                    elif mode == "caught":
                        r = evaluate(extra_time=args.hold, **catch.tracking(), **kw)
                    elif mode == "replan_tvlqr":
                        r = evaluate(
                            catch.plan, "replan", reference=catch.reference, tvlqr=catch.tvlqr,
                            replan=TVLQR_REPLAN, extra_time=args.hold, **kw,
                        )  # fmt: skip
                    else:
                        extra = dict(tvlqr=design) if mode == "tvlqr" else {}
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
                        "-" if "replans" not in r else f"{r['replans']}/{len(walls)}",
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
    caught = "".join(
        f"\n- {p} seed {sd}: catch by {c.method} in {c.wall_s:.1f} s"
        + (f" ({c.reason})" if c.reason else "")
        for p, sd, c in catches
    )
    body = (
        f"Runs of plan + {args.hold:g} s; held = ends with at least {HELD_S:g} s within 0.1 rad "
        f"of upright. Modes: open_loop, task, tvlqr (along the search plan) and replan (task "
        "tracking, replanning by the search) run the search plan; caught (its TVLQR) and "
        "replan_tvlqr (TVLQR tracking, re-optimization from the measured state) run the "
        "caught plan (catch_plan: polished, else bridged, into upright at rest)."
        f" Held per mode: {summary}.\n{caught}\n\n" + results.table(head, rows)
    )
    print(body)
    if page is not None:
        name = f"{SECTION}/{args.tag}" if args.tag else SECTION
        title = "Execution under model error and pushes" + (f" ({args.tag})" if args.tag else "")
        results.write_section(page, name, title, body)


if __name__ == "__main__":
    main()
