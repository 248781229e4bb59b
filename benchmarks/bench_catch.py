"""Catching swing-ups at the top: the plan's tail re-optimized into the upright equilibrium
(DirectCollocation + SNOPT, :mod:`tspfl_drake.planning.bridge`), tracked by the time-varying LQR,
then held by the upright LQR. Prints, per seed with a plan: the bridge's lead and cost, the
Riccati design time, and how long the COM stays within 0.1 rad of upright over ``--hold`` s after
the tail ends, at nominal masses and with every link 5 % heavier (the controllers keep the
nominal model). Each seed runs in a forked child process, so a crash in native code costs that
seed only. The table goes to the ``bench_catch/bridge/<pattern>-<preset>`` section of
``docs/results.md`` (see ``benchmarks/results.py``).

    python benchmarks/bench_catch.py [--pattern PAPAA] [--preset diverse] [--seeds 10]
    python benchmarks/bench_catch.py --pattern PAAAAAAAAA --preset long --torque-limit 8
    python benchmarks/bench_catch.py --pattern PAPAP --preset papap --seeds 20 \
        --leads 7 14 21 28 35 --max-tail 9 --samples 61 --torque-fraction 1
    python benchmarks/bench_catch.py --pattern PAPAP --preset papap --seed-list 9 14 ...
    python benchmarks/bench_catch.py --seed-list 0 --hold 1            # quick check
"""

from __future__ import annotations

import argparse
import multiprocessing
import time

import results

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution import bridged_tvlqr, evaluate
from tspfl_drake.planning import (
    PRESETS,
    BridgeInfeasibleError,
    PlannerConfig,
    plan_from_search,
    plan_reference,
    plan_swingup,
    swingup_meta,
)
from tspfl_drake.robots import make_pendulum_plant, paper_pendulum

#: Link mass scales of the simulated plant: nominal and 5 % heavier.
SCALES = (1.0, 1.05)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pattern", default="PAPAA")
    ap.add_argument("--preset", default="diverse", choices=sorted(PRESETS))
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1")
    ap.add_argument(
        "--seed-list", type=int, nargs="+", default=None, help="these seeds instead of --seeds"
    )
    ap.add_argument("--hold", type=float, default=10.0)
    ap.add_argument("--torque-limit", type=float, default=None, help="N m (default: 2)")
    ap.add_argument("--leads", type=int, nargs="+", default=[7, 14, 21], help="bridge leads")
    ap.add_argument("--max-tail", type=float, default=5.0, help="longest bridge tail, s")
    ap.add_argument("--samples", type=int, default=31, help="collocation knots on the tail")
    ap.add_argument("--torque-fraction", type=float, default=0.9)
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    spec = paper_pendulum(args.pattern, args.torque_limit)
    model = make_pendulum_plant(spec)
    print(
        f"{args.pattern} ({spec.torque_limit:g} N m), preset {args.preset}: seed, plan s, "
        "bridge lead / tail s / max|u| / "
        f"solve s, design s, held s (nominal, mass x1.05)"
    )
    caught = {scale: 0 for scale in SCALES}
    plans = 0
    rows = []
    # Each seed runs in a forked child: a crash in native code (Drake's square-root Riccati
    # can segfault on a long PAPAP bridge, see the README's Known limits) loses that seed, not
    # the run.
    ctx = multiprocessing.get_context("fork")
    for seed in args.seed_list if args.seed_list is not None else range(args.seeds):
        receive, send = ctx.Pipe(duplex=False)
        child = ctx.Process(target=one_seed, args=(args, spec, model, seed, send))
        child.start()
        send.close()
        messages = []
        while True:
            try:
                messages.append(receive.recv())
            except EOFError:
                break
        child.join()
        planned = any(m[0] == "plan" for m in messages)
        plans += int(planned)
        done = [m for m in messages if m[0] == "done"]
        row = next((m[1] for m in messages if m[0] == "row"), None)
        if done:
            for scale, ok in done[0][1].items():
                caught[scale] += int(ok)
        elif child.exitcode != 0:
            crash = (
                f"crashed (exit {child.exitcode}"
                + (f", signal {-child.exitcode}" if child.exitcode < 0 else "")
                + f") after {'planning' if planned else 'starting'}: native code (Drake/SNOPT)"
            )
            print(f"{seed:3d}  {crash}", flush=True)
            row = dict(seed=seed, outcome=crash, plan_s=row and row.get("plan_s"))
        rows.append(row or dict(seed=seed, outcome="no result"))
    print(
        f"held {args.hold:g} s: {caught[1.0]}/{plans} plans at nominal masses, "
        f"{caught[1.05]}/{plans} with 5 % heavier links"
    )
    results.write_section(
        page,
        f"bench_catch/bridge/{args.pattern}-{args.preset}",
        f"Bridge + time-varying LQR catches: {args.pattern} "
        f"({spec.torque_limit:g} N m), preset `{args.preset}`",
        markdown(args, spec, rows, caught, plans),
    )


def one_seed(args, spec, model, seed, send) -> None:
    """Plans, bridges and tests one seed; prints its row and sends ``("plan", duration)`` once
    a plan exists, ``("row", figures)`` with the seed's table row and ``("done", {scale:
    held})`` at the end through ``send``."""
    cfg = PlannerConfig.preset(args.preset, pattern=args.pattern, seed=seed)
    try:
        res = plan_swingup(model, cfg)
        plan = plan_from_search(model, res, meta=swingup_meta(cfg, res, spec))
    except NoPathFoundError:
        print(f"{seed:3d}  no plan", flush=True)
        send.send(("row", dict(seed=seed, outcome="no plan")))
        return
    send.send(("plan", plan.duration))
    t0 = time.perf_counter()
    try:
        br, design = bridged_tvlqr(
            model,
            plan,
            plan_reference(model, plan),
            lead_steps=tuple(args.leads),
            duration=(1.5, args.max_tail),
            samples=args.samples,
            torque_fraction=args.torque_fraction,
        )
    except BridgeInfeasibleError as e:
        print(f"{seed:3d}  {plan.duration:5.2f}  bridge infeasible: {e}", flush=True)
        send.send(("row", dict(seed=seed, plan_s=plan.duration, outcome="bridge infeasible")))
        return
    held = {}
    for scale in SCALES:
        held[scale] = evaluate(
            br.plan,
            "tvlqr",
            mass_scale=scale,
            tvlqr=design,
            balance=True,
            extra_time=args.hold,
        )["upright_hold_s"]
    wall = time.perf_counter() - t0
    print(
        f"{seed:3d}  {plan.duration:5.2f}  {br.lead_steps:2d} / {br.t_end - br.t_start:4.2f} / "
        f"{br.max_abs_torque:4.2f} / {br.solve_s:5.1f}  {design.wall_s:5.1f}  "
        f"{held[1.0]:5.2f}  {held[1.05]:5.2f}   ({wall:.0f} s)",
        flush=True,
    )
    send.send(
        (
            "row",
            dict(
                seed=seed,
                plan_s=plan.duration,
                outcome="bridged",
                lead=br.lead_steps,
                tail_s=br.t_end - br.t_start,
                max_u=br.max_abs_torque,
                solve_s=br.solve_s,
                design_s=design.wall_s,
                held=held,
                wall_s=wall,
            ),
        )
    )
    send.send(("done", {scale: h >= args.hold - 0.02 for scale, h in held.items()}))


def markdown(args, spec, rows: list[dict], caught: dict, plans: int) -> str:
    """The section's table and tally."""

    def f(x, fmt):
        return "-" if x is None else fmt.format(x)

    table_rows = []
    for r in rows:
        held = r.get("held") or {}
        table_rows.append(
            (
                r["seed"],
                f(r.get("plan_s"), "{:.2f}"),
                r["outcome"],
                f(r.get("lead"), "{:d}"),
                f(r.get("tail_s"), "{:.2f}"),
                f(r.get("max_u"), "{:.2f}"),
                f(r.get("solve_s"), "{:.1f}"),
                f(r.get("design_s"), "{:.1f}"),
                f(held.get(1.0), "{:.2f}"),
                f(held.get(1.05), "{:.2f}"),
                f(r.get("wall_s"), "{:.0f}"),
            )
        )
    leads = ", ".join(map(str, args.leads))
    return "\n".join(
        [
            f"Bridge leads {leads} intervals, tail at most {args.max_tail:g} s on "
            f"{args.samples} knots, torque within {args.torque_fraction:g} of the "
            f"{spec.torque_limit:g} N m limit; held = time the COM stays within 0.1 rad of "
            f"upright over {args.hold:g} s after the tail (nominal masses, links 5 % heavier).",
            "",
            results.table(
                (
                    "seed",
                    "plan s",
                    "outcome",
                    "lead",
                    "tail s",
                    "max abs u (N m)",
                    "SNOPT s",
                    "Riccati design s",
                    "held s, nominal",
                    "held s, mass x1.05",
                    "bridge + tests wall s",
                ),
                table_rows,
            ),
            "",
            f"Held {args.hold:g} s: {caught[1.0]}/{plans} plans at nominal masses, "
            f"{caught[1.05]}/{plans} with 5 % heavier links.",
        ]
    )


if __name__ == "__main__":
    main()
