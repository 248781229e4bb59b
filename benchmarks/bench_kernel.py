"""Throughput of the numba PlanarChainKernel in the planner's hot loop (prints; no asserts).

One planner expansion: B nodes x A task actions (``--nodes``, default 242, times a ``--grid`` x
``--grid`` grid of COM-angle / COM-distance accelerations, default 11 x 11) children of the
5-link PAAAA pendulum, dt = 0.15 s.

  (a) ``pfl_com_task``: the TS-PFL torques of all children (one affine map per node);
  (b) ``integrate``: RK4 rollouts of all children with their torque held, substeps 5/10/15;
  (c) ``pfl_com_task_integrate``: rollouts with the torque re-evaluated at every RK4 stage;
  a reference rollout through the MultibodyPlant itself (EvalTimeDerivatives on a plant
  context + the same RK4) on a small batch, scaled, for the speed-up ratio; and the per-call
  cost for 3, 5, 7 and 10 links (``--links``), of the kernel and of that reference (their
  longest / shortest ratios are the dynamics' share of bench_planner's invariance ratio).

The tables go to the ``bench_kernel/rollout`` section of ``docs/results.md`` (see
``benchmarks/results.py``).

Run: ``python benchmarks/bench_kernel.py`` (``--threads N`` to pin numba's thread count;
``--nodes 20 --grid 5 --links 3 5`` for a quick check; ``--baseline DIR`` also runs another
checkout, first, each in a fresh process, and adds a table of both and their ratios: the
host's speed moves by tens of percent between days, so only runs made side by side compare).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
import results

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.robots import make_pendulum_plant, paper_pendulum

SECTION = "bench_kernel/rollout"
DT = 0.15
SIGMA_TH = 0.05


def best_time(fn, repeats: int = 3) -> float:
    """Best wall time of ``repeats`` calls, in s (after one warm-up call)."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def expansion(kernel: PlanarChainKernel, nodes: int, grid: int, seed: int = 0):
    """Node states and the action grid of one expansion."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-0.6, 0.6, (nodes, kernel.n))
    q[:, 0] = rng.uniform(-np.pi, np.pi, nodes)
    v = rng.uniform(-1.0, 1.0, (nodes, kernel.n))
    g = np.linspace(-4.0, 4.0, grid)
    V = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    return q, v, V


def plant_rk4(plant, q, v, u, dt: float, substeps: int):
    """The reference: the same RK4 with MultibodyPlant's EvalTimeDerivatives."""
    ctx = plant.CreateDefaultContext()
    port = plant.get_actuation_input_port()
    n = plant.num_positions()
    h = dt / substeps
    out = np.empty((q.shape[0], 2 * n))

    def f(x):
        plant.SetPositionsAndVelocities(ctx, x)
        return plant.EvalTimeDerivatives(ctx).CopyToVector()

    for b in range(q.shape[0]):
        port.FixValue(ctx, u[b])
        x = np.concatenate([q[b], v[b]])
        for _ in range(substeps):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[b] = x
    return out


def run(
    nodes: int = 242, grid: int = 11, reference_children: int = 20, links=(3, 5, 7, 10)
) -> dict:
    """Prints the benchmark; returns its figures (``expansion``, ``reference``, ``per_link``)."""
    print(
        f"numba {numba.__version__}, threading layer {numba.config.THREADING_LAYER!r}, "
        f"{numba.get_num_threads()} thread(s)"
    )
    out = dict(threads=numba.get_num_threads(), expansion=[], reference=[], per_link={})
    t0 = time.perf_counter()
    plant = make_pendulum_plant("PAAAA")
    kernel = PlanarChainKernel.from_plant(plant)
    q, v, V = expansion(kernel, nodes, grid)
    z = np.zeros((1, kernel.n))
    kernel.pfl_com_task(z, z, V[:1], SIGMA_TH)
    kernel.integrate(z, z, np.zeros((1, kernel.num_actuators)), DT, 1)
    kernel.pfl_com_task_integrate(z, z, V[:1], DT, 1, SIGMA_TH)
    print(f"kernel ready (compile or cache load) in {time.perf_counter() - t0:.2f} s")

    children = nodes * V.shape[0]
    out.update(nodes=nodes, actions=V.shape[0], children=children)
    print(
        f"\nPAAAA expansion: {nodes} nodes x {V.shape[0]} actions = {children} children, "
        f"dt = {DT} s"
    )
    t = best_time(lambda: kernel.pfl_com_task(q, v, V, SIGMA_TH))
    out["expansion"].append(("(a) pfl_com_task, all torques", "-", t, children / t, None))
    print(
        f"(a) pfl_com_task, all torques:      {t * 1e3:8.2f} ms  {children / t:12,.0f} children/s"
    )
    tau, _ = kernel.pfl_com_task(q, v, V, SIGMA_TH)
    qc = np.repeat(q, V.shape[0], axis=0)
    vc = np.repeat(v, V.shape[0], axis=0)
    uc = tau.reshape(children, kernel.num_actuators)
    Vc = np.tile(V, (nodes, 1))
    rates = {}
    for substeps in (5, 10, 15):
        t = best_time(lambda s=substeps: kernel.integrate(qc, vc, uc, DT, s))
        rates[substeps] = children / t
        ok = kernel.integrate(qc, vc, uc, DT, substeps)[2]
        out["expansion"].append(("(b) integrate", substeps, t, children / t, ok.mean()))
        print(
            f"(b) integrate, substeps {substeps:2d}:         {t * 1e3:8.2f} ms  "
            f"{children / t:12,.0f} children/s  ({ok.mean():.0%} within limits)"
        )
    for substeps in (5, 10, 15):
        t = best_time(lambda s=substeps: kernel.pfl_com_task_integrate(qc, vc, Vc, DT, s, SIGMA_TH))
        out["expansion"].append(("(c) pfl_com_task_integrate", substeps, t, children / t, None))
        print(
            f"(c) pfl_com_task_integrate, subst. {substeps:2d}: {t * 1e3:6.2f} ms  "
            f"{children / t:12,.0f} children/s"
        )

    m = min(reference_children, children)
    for substeps in (5, 10):
        t = best_time(lambda s=substeps: plant_rk4(plant, qc[:m], vc[:m], uc[:m], DT, s), 1)
        ref = m / t
        x_ref = plant_rk4(plant, qc[:m], vc[:m], uc[:m], DT, substeps)
        qk, vk, _ = kernel.integrate(qc[:m], vc[:m], uc[:m], DT, substeps)
        err = np.abs(np.hstack([qk, vk]) - x_ref).max()
        out["reference"].append((substeps, m, ref, rates[substeps] / ref, err))
        print(
            f"reference MultibodyPlant RK4, substeps {substeps:2d} ({m} children, scaled): "
            f"{ref:10,.1f} children/s -> kernel is {rates[substeps] / ref:,.0f}x faster "
            f"(max state difference {err:.1e})"
        )

    print(
        "\nper-call cost by chain length, one thread (pattern P + A..., paper link parameters;"
        " 10 RK4 substeps):"
    )
    print(
        "  links | forward_dynamics | integrate        | pfl_com_task    | pfl_com_task_integr. |"
        " MultibodyPlant RK4"
    )
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for n in links:
            plant_n = make_pendulum_plant(paper_pendulum("P" + "A" * (n - 1)))
            k = PlanarChainKernel.from_plant(plant_n)
            qn, vn, Vn = expansion(k, nodes, grid, seed=n)
            rng = np.random.default_rng(n)
            rows = 4096
            qb = np.repeat(qn, rows // nodes + 1, axis=0)[:rows]
            vb = np.repeat(vn, rows // nodes + 1, axis=0)[:rows]
            ub = rng.uniform(-1, 1, (rows, k.num_actuators))
            Vb = np.tile(Vn, (rows // len(Vn) + 1, 1))[:rows]
            t_fd = best_time(lambda k=k, qb=qb, vb=vb, ub=ub: k.forward_dynamics(qb, vb, ub))
            t_int = best_time(lambda k=k, qb=qb, vb=vb, ub=ub: k.integrate(qb, vb, ub, DT, 10))
            t_pfl = best_time(lambda k=k, qn=qn, vn=vn, Vn=Vn: k.pfl_com_task(qn, vn, Vn, SIGMA_TH))
            t_pi = best_time(
                lambda k=k, qb=qb, vb=vb, Vb=Vb: k.pfl_com_task_integrate(
                    qb, vb, Vb, DT, 10, SIGMA_TH
                )
            )
            mr = 3 * reference_children
            t_ref = best_time(
                lambda p=plant_n, qb=qb[:mr], vb=vb[:mr], ub=ub[:mr]: plant_rk4(
                    p, qb, vb, ub, DT, 10
                )
            )
            r = out["per_link"][n] = dict(
                fd_ns=t_fd / rows * 1e9,
                integrate_us=t_int / rows * 1e6,
                pfl_us=t_pfl / nodes * 1e6,
                pfl_integrate_us=t_pi / rows * 1e6,
                plant_us=t_ref / mr * 1e6,
            )
            print(
                f"  {n:5d} | {r['fd_ns']:8.0f} ns/state | "
                f"{r['integrate_us']:6.2f} us/child | {r['pfl_us']:6.2f} us/node  | "
                f"{r['pfl_integrate_us']:6.2f} us/child      | {r['plant_us']:8.1f} us/child"
            )
    finally:
        numba.set_num_threads(threads)
    ratio = link_ratio(out["per_link"])
    if ratio is not None:
        lo, hi, kr, pr, fast_lo, fast_hi = ratio
        print(
            f"  rollout cost per child, {hi} links / {lo} links: kernel {kr:.2f}x, MultibodyPlant "
            f"{pr:.2f}x (kernel {fast_lo:,.0f}x / {fast_hi:,.0f}x faster). Exact dynamics are "
            "O(n) per child, so with the search's children per depth held equal this kernel ratio "
            "is the floor of bench_planner's invariance ratio; the plant's per-call overhead hides "
            "the O(n) term."
        )
    return out


def link_ratio(per_link: dict):
    """``(shortest, longest, kernel ratio, plant ratio, kernel speed-up at shortest, at
    longest)`` of the rollout cost per child, or None with fewer than two lengths."""
    if len(per_link) < 2:
        return None
    lo, hi = min(per_link), max(per_link)
    a, b = per_link[lo], per_link[hi]
    return (
        lo,
        hi,
        b["integrate_us"] / a["integrate_us"],
        b["plant_us"] / a["plant_us"],
        a["plant_us"] / a["integrate_us"],
        b["plant_us"] / b["integrate_us"],
    )


def markdown(out: dict) -> str:
    """The results page's tables of :func:`run`'s figures."""
    per_link = results.table(
        (
            "links",
            "forward_dynamics (ns/state)",
            "integrate (us/child)",
            "pfl_com_task (us/node)",
            "pfl_com_task_integrate (us/child)",
            "MultibodyPlant RK4 (us/child)",
            "plant / kernel",
        ),
        [
            (
                n,
                f"{r['fd_ns']:.0f}",
                f"{r['integrate_us']:.2f}",
                f"{r['pfl_us']:.2f}",
                f"{r['pfl_integrate_us']:.2f}",
                f"{r['plant_us']:.1f}",
                f"{r['plant_us'] / r['integrate_us']:.0f}x",
            )
            for n, r in out["per_link"].items()
        ],
    )
    parts = [
        "Per-call cost by chain length (pattern P + A..., paper link parameters, 10 RK4 "
        "substeps of dt = 0.15 s, one numba thread):",
        "",
        per_link,
    ]
    ratio = link_ratio(out["per_link"])
    if ratio is not None:
        lo, hi, kr, pr, _, _ = ratio
        parts += [
            "",
            f"Rollout cost per child, {hi} links / {lo} links: kernel {kr:.2f}x, "
            f"MultibodyPlant {pr:.2f}x.",
        ]
    expansion_rows = [
        (
            call,
            substeps,
            f"{t * 1e3:.2f}",
            f"{rate:,.0f}",
            "-" if ok is None else f"{ok:.0%}",
        )
        for call, substeps, t, rate, ok in out["expansion"]
    ]
    reference_rows = [
        (
            f"MultibodyPlant RK4 ({m} children, scaled)",
            substeps,
            "-",
            f"{ref:,.1f}",
            f"kernel {speedup:,.0f}x faster, max state difference {err:.1e}",
        )
        for substeps, m, ref, speedup, err in out["reference"]
    ]
    parts += [
        "",
        f"One PAAAA expansion: {out['nodes']} nodes x {out['actions']} actions = "
        f"{out['children']:,} children, dt = {DT} s, {out['threads']} numba thread(s):",
        "",
        results.table(
            ("call", "substeps", "ms", "children/s", "within limits / note"),
            expansion_rows + reference_rows,
        ),
    ]
    return "\n".join(parts)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None, help="numba threads (default all)")
    parser.add_argument("--nodes", type=int, default=242)
    parser.add_argument("--grid", type=int, default=11, help="actions per axis (11 -> 121)")
    parser.add_argument(
        "--links", type=int, nargs="+", default=[3, 5, 7, 10], help="chain lengths to time"
    )
    parser.add_argument("--baseline", type=Path, help="another checkout, run before this one")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    results.add_arguments(parser)
    args = parser.parse_args(argv)
    if args.threads:
        numba.set_num_threads(args.threads)
    if args.worker:  # one run in this process, for --baseline
        out = run(nodes=args.nodes, grid=args.grid, links=tuple(args.links))
        print("RESULT " + json.dumps(out), flush=True)
        return
    page = results.page_from_args(parser, args)
    if args.baseline is None:
        out = run(nodes=args.nodes, grid=args.grid, links=tuple(args.links))
        text = markdown(out)
    else:
        rest = [a for a in (argv if argv is not None else sys.argv[1:])]
        base = _in_process(args.baseline.resolve(), rest)
        out = _in_process(Path(__file__).resolve().parent.parent, rest)
        text = markdown(out) + "\n\n" + comparison(base, out, args.baseline)
    print(text)
    results.write_section(
        page, SECTION, "Kernel rollouts: cost per child, kernel vs MultibodyPlant", text
    )


def _in_process(source: Path, argv: list[str]) -> dict:
    """:func:`run`'s figures from a fresh process with the package of checkout ``source``."""
    keep, skip = [], False
    for a in argv:  # this run's options, without --baseline and the results page's
        if skip:
            skip = False
            continue
        if a in ("--baseline", "--results"):
            skip = True
            continue
        if a.startswith(("--baseline=", "--results=")) or a == "--no-results":
            continue
        keep.append(a)
    done = subprocess.run(
        [sys.executable, __file__, "--worker", *keep],
        env=results.checkout_env(source),
        capture_output=True,
        text=True,
    )
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"bench_kernel failed in {source}: {done.stderr[-2000:]}")
    out = json.loads(lines[-1][len("RESULT ") :])
    out["per_link"] = {int(n): r for n, r in out["per_link"].items()}
    return out


def comparison(base: dict, out: dict, baseline: Path) -> str:
    """A table of the baseline's figures beside this checkout's, with their ratios."""
    rows = []
    for (call, sub, t_b, _, _), (_, _, t, _, _) in zip(base["expansion"], out["expansion"]):
        rows.append((f"{call}, {sub} substeps (ms per expansion)", f"{t_b * 1e3:.2f}",
                     f"{t * 1e3:.2f}", f"{t / t_b:.2f}"))  # fmt: skip
    for n in out["per_link"]:
        if n in base["per_link"]:
            b, r = base["per_link"][n]["integrate_us"], out["per_link"][n]["integrate_us"]
            rows.append((f"integrate, {n} links (us/child, one thread)", f"{b:.2f}", f"{r:.2f}",
                         f"{r / b:.2f}"))  # fmt: skip
    return (
        f"Against the checkout `{baseline.name}` at `{results.checkout_commit(baseline)}`, "
        "run first, "
        "each in a fresh process:\n\n"
        + results.table(("figure", "baseline", "this commit", "ratio"), rows)
    )


if __name__ == "__main__":
    main()
