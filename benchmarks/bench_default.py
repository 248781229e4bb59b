"""The default strategy (``tspfl swingup PATTERN``, no preset) over seeds: verified swing-ups,
time to a verified plan and nodes simulated, beside the chosen preset's single attempt (prints
figures; nothing is asserted on time). Writes ``bench_default/seeds`` of ``docs/results.md``.

    python benchmarks/bench_default.py                    # seeds 0-9, every case below
    python benchmarks/bench_default.py --seeds 3 --cases AAAAA PAAAA
    python benchmarks/bench_default.py --baseline DIR   # and another checkout, in turn

``--baseline DIR`` (a ``git worktree add DIR COMMIT``) runs each case from that checkout and
then from this one, each in a fresh process, and adds the baseline's median and the ratio:
this host's speed moves by tens of percent between days, so only runs made side by side
compare.

For seed s the default strategy (:func:`tspfl_drake.planning.strategy.default_portfolio`)
tries the chain's preset with seeds s, s+1, ... (at most DEFAULT_ATTEMPTS) until Drake's
re-simulation passes a plan at integrator accuracies 1e-8, 1e-10 and 1e-12
(:func:`tspfl_drake.planning.resim.verify`), exactly as ``tspfl swingup`` does, serially on
one process. "first attempt" is the preset alone at seed s (Algorithm 1 + 2 with that
preset's improvements): the same run's first config, so its figures cost nothing extra.
Chains of 7 and 10 links get equal authority, 2 (n/5)^2 N m.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import results

from tspfl_drake.planning import plan_from_search, swingup_meta, verify
from tspfl_drake.planning.restarts import plan_swingup_portfolio
from tspfl_drake.planning.strategy import DEFAULT_ATTEMPTS, default_portfolio, default_preset
from tspfl_drake.robots import make_pendulum_plant
from tspfl_drake.robots.pendulum import paper_pendulum

SECTION = "bench_default/seeds"
HERE = Path(__file__).resolve().parent.parent
#: Pattern -> torque limit (N m): the paper's four 5-link chains at 2 N m, P + (n-1)A at equal
#: authority for n = 7 and 10.
CASES = {
    "AAAAA": 2.0,
    "PAAAA": 2.0,
    "PAPAA": 2.0,
    "PAPAP": 2.0,
    "PAAAAAA": 2 * (7 / 5) ** 2,
    "PAAAAAAAAA": 2 * (10 / 5) ** 2,
}


def _med(a):
    return statistics.median(a) if a else float("nan")


def run_case(pattern: str, torque_limit: float, seeds: range) -> dict:
    spec = paper_pendulum(pattern, torque_limit)
    plant = make_pendulum_plant(spec)
    out = dict(verified=0, wall=[], nodes=[], attempts=[], first_ok=0, first_nodes=[],
               first_wall=[], misses=[])  # fmt: skip
    for s in seeds:
        accepted, first = set(), {}

        def accept(c, result, s=s, accepted=accepted, first=first):
            plan = plan_from_search(plant, result, meta=swingup_meta(c, result, spec))
            ok = verify(
                plant,
                plan,
                goal_angle_tol=c.goal_angle_tol,
                goal_distance_fraction=c.goal_distance_fraction,
            ).passed
            if c.seed == s:
                first.update(ok=ok, nodes=result.stats["nodes_simulated"])
            if ok:
                accepted.add(c.seed)
            return ok

        t0 = time.perf_counter()
        result, cfg, failures = plan_swingup_portfolio(
            plant, default_portfolio(pattern, seed=s), accept=accept
        )
        wall = time.perf_counter() - t0
        nodes = sum(f["nodes_simulated"] or 0 for f in failures)
        if result is not None and cfg.seed in accepted:  # else it is among the failures
            nodes += result.stats["nodes_simulated"]
        first_nodes = first.get("nodes")
        if first_nodes is None:  # the first attempt found nothing: its failure record
            first_nodes = next(f["nodes_simulated"] for f in failures if f["seed"] == s)
        out["first_nodes"].append(first_nodes)
        out["first_ok"] += int(first.get("ok", False))
        if result is not None and cfg.seed in accepted:
            out["verified"] += 1
            out["wall"].append(wall)
            out["nodes"].append(nodes)
            out["attempts"].append(len(failures) + 1)
        else:
            out["misses"].append(s)
        print(
            f"  {pattern} seed {s}: "
            + (
                f"verified with seed {cfg.seed} after {len(failures) + 1} attempt(s)"
                if result is not None and cfg.seed in accepted
                else f"no verified plan in {DEFAULT_ATTEMPTS} attempts"
            )
            + f", {nodes} nodes, {wall:.2f} s",
            flush=True,
        )
    return out


def _warm_up() -> None:
    make_pendulum_plant("PAAAA")
    try:  # compile the kernel before the first timed run
        plan_swingup_portfolio(
            make_pendulum_plant("PAAAA"), default_portfolio("PAAAA", attempts=1, depth_limit=2)
        )
    except Exception:  # noqa: BLE001 - a warm-up only
        pass


def _in_process(source: Path, pattern: str, seeds: int) -> dict:
    """run_case of ``pattern`` in a fresh process with the package of checkout ``source``."""
    argv = [sys.executable, __file__, "--worker", pattern, "--seeds", str(seeds)]
    done = subprocess.run(
        argv, env=results.checkout_env(source), capture_output=True, text=True, check=False
    )
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"the case {pattern} failed in {source}: {done.stderr[-2000:]}")
    return json.loads(lines[-1][len("RESULT ") :])


def _fastest(runs: list[dict]) -> dict:
    """One case's repeated runs (the same searches) with each seed's fastest wall time."""
    first = runs[0]
    for r in runs[1:]:
        if (r["nodes"], r["misses"], r["first_nodes"]) != (
            first["nodes"],
            first["misses"],
            first["first_nodes"],
        ):
            raise SystemExit("the repeats searched differently: the searches are not repeatable")
    return dict(first, wall=[min(w) for w in zip(*(r["wall"] for r in runs))])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument(
        "--tag",
        default="",
        help="write the section bench_default/seeds/TAG (e.g. one per group of cases run "
        "with different --seeds)",
    )
    ap.add_argument("--baseline", type=Path, help="another checkout, run in turn with this one")
    ap.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="with --baseline: run both this many times in turn; each seed's fastest wall time "
        "counts (the searches are deterministic, the host's load is not)",
    )
    ap.add_argument("--worker", choices=list(CASES), help=argparse.SUPPRESS)
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    n = args.seeds
    if args.repeats != 1 and args.baseline is None:
        ap.error("--repeats needs --baseline (a run without one is not repeated)")
    if args.worker:  # one case in this process, for --baseline
        _warm_up()
        r = run_case(args.worker, CASES[args.worker], range(n))
        print("RESULT " + json.dumps(r), flush=True)
        return
    page = results.page_from_args(ap, args)
    rows = []
    if args.baseline is None:
        _warm_up()
    for pattern in args.cases:
        tl = CASES[pattern]
        if args.baseline is None:
            r = run_case(pattern, tl, range(n))
        else:
            runs = [
                (_in_process(args.baseline.resolve(), pattern, n), _in_process(HERE, pattern, n))
                for _ in range(max(1, args.repeats))
            ]
            b, r = (_fastest([run[k] for run in runs]) for k in (0, 1))
        rows.append(
            [
                pattern,
                f"{tl:g}",
                default_preset(pattern),
                f"{r['verified']}/{n}",
                f"{_med(r['wall']):.2f}",
                f"{_med(r['nodes']):.0f}",
                f"{_med(r['attempts']):.0f}",
                f"{r['first_ok']}/{n}",
                f"{_med(r['first_nodes']):.0f}",
                " ".join(map(str, r["misses"])) or "-",
            ]
        )
        if args.baseline is not None:
            same = b["nodes"] == r["nodes"] and b["misses"] == r["misses"]
            rows[-1] += [
                f"{b['verified']}/{n}",
                f"{_med(b['wall']):.2f}",
                f"{_med(r['wall']) / _med(b['wall']):.2f}",
                "yes" if same else "no",
            ]
        print(rows[-1], flush=True)
    head = [
        "pattern",
        "torque limit N m",
        "preset chosen",
        "verified",
        "median wall s to a verified plan",
        "median nodes (all attempts)",
        "median attempts",
        "first attempt verified",
        "first attempt median nodes",
        "seeds without a verified plan",
    ]
    text = (
        f"Default strategy, seeds 0-{n - 1}, at most {DEFAULT_ATTEMPTS} attempts each, serial, "
        "one process; verified = Drake's re-simulation passes at accuracies 1e-8, 1e-10 and "
        "1e-12. Wall time includes the verifications."
    )
    if args.baseline is not None:
        head += ["baseline verified", "baseline median wall s", "ratio", "same searches"]
        text += (
            f" Baseline: the checkout `{args.baseline.name}` at "
            f"`{results.checkout_commit(args.baseline)}`, "
            f"each case run from it and then from this one, each in a fresh process, "
            f"{max(1, args.repeats)} time(s) in turn (each seed's fastest wall time); same "
            "searches: every seed's nodes and misses equal."
        )
    body = text + "\n\n" + results.table(head, rows)
    print(body)
    if page is not None:
        name = f"{SECTION}/{args.tag}" if args.tag else SECTION
        title = "The default strategy over seeds" + (f" ({args.tag})" if args.tag else "")
        results.write_section(page, name, title, body)


if __name__ == "__main__":
    main()
