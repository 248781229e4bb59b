"""The rolling back feet's kernel path (prints figures; nothing asserted on time).

A rolling first joint used to send every kernel call of the sagittal LittleDog to the general
path (the mass matrix and its Cholesky factor); its dynamics now run the O(n) recursions with
the rolling joint's terms (``blocks._rolling_mass``, ``_rolling_force``, the motion subspace
(1, r, 0) in ``blocks._vdot``), TS-PFL included. In one process, each measured against the
other:

  (a) RK4 rollouts of a planner-sized batch (``--batch`` states, 5 substeps of a 0.05 s step):
      best-of-5 wall time on each path and the largest difference of their end states;
  (b) the rolling plans themselves, rear-up and step-up, seeds ``--seeds``: the search's wall
      time with the kernel forced onto the general path and on the recursions, in
      alternating order, and whether both searches return the same plan.

The tables go to ``bench_littledog/rear_up/rolling_kernel`` in ``docs/results.md``.

Run: ``python benchmarks/bench_rolling.py`` (``--seeds 0 --batch 512`` for a quick check).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import time

import numpy as np
import results

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.rear_up import RearUpConfig, StepConfig, StepUpConfig, plan_rear_up, plan_step_up
from tspfl_drake.rear_up.rolling import RollingTemplate

SECTION = "bench_littledog/rear_up/rolling_kernel"


@contextlib.contextmanager
def general_path(on: bool):
    """Every rolling kernel built inside runs the general path (``on``)."""
    original = PlanarChainKernel.from_plant

    def from_plant(*args, **kwargs):
        kernel = original(*args, **kwargs)
        if kernel.params.rolling_radius != 0.0:
            kernel.general = True
        return kernel

    if on:
        PlanarChainKernel.from_plant = staticmethod(from_plant)
    try:
        yield
    finally:
        PlanarChainKernel.from_plant = original


def best_time(fn, repeats: int = 5) -> float:
    fn()  # compiled and warm
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def rollout_rows(batch: int) -> list[list[str]]:
    template = RollingTemplate()
    fast = PlanarChainKernel.from_plant(
        template.pinned, rolling_radius=template.radius, rolling_reference=0.3
    )
    slow = PlanarChainKernel.from_plant(
        template.pinned, rolling_radius=template.radius, rolling_reference=0.3
    )
    slow.general = True
    rng = np.random.default_rng(0)
    lo = np.maximum(template.pinned.GetPositionLowerLimits(), -2.0)
    hi = np.minimum(template.pinned.GetPositionUpperLimits(), 2.0)
    q = lo + (hi - lo) * rng.uniform(0.2, 0.8, (batch, 5))
    v = rng.uniform(-1.0, 1.0, (batch, 5))
    u = rng.uniform(-1.0, 1.0, (batch, fast.num_actuators))
    t_fast = best_time(lambda: fast.integrate(q, v, u, 0.05, 5))
    t_slow = best_time(lambda: slow.integrate(q, v, u, 0.05, 5))
    qa, va, oka = fast.integrate(q, v, u, 0.05, 5)
    qb, vb, okb = slow.integrate(q, v, u, 0.05, 5)
    both = oka & okb
    diff = max(np.abs(qa - qb)[both].max(), np.abs(va - vb)[both].max()) if both.any() else 0.0
    return [
        [
            str(batch),
            f"{t_slow * 1e3:.1f}",
            f"{t_fast * 1e3:.1f}",
            f"{t_slow / t_fast:.2f}",
            f"{diff:.1e}",
            "yes" if np.array_equal(oka, okb) else "no",
        ]
    ]


def rear_up_config(seed: int) -> RearUpConfig:
    config = RearUpConfig()
    config.goal.rolling_feet = True
    config.planner.seed = seed
    return config


def step_config(seed: int) -> StepUpConfig:
    base = StepUpConfig()
    config = dataclasses.replace(
        base,
        step=StepConfig(height=0.08, x_edge=0.24),
        planner=dataclasses.replace(base.planner, seed=seed),
    )
    config.goal.rolling_feet = True
    config.restarts = 0
    return config


def plan_rows(seeds: list[int]) -> list[list[str]]:
    rows = []
    cases = [("rear-up, flat", plan_rear_up, rear_up_config)]
    cases.append(("step-up, 0.08 m", plan_step_up, step_config))
    for label, planner, make in cases:
        for seed in seeds:
            walls, plans = {}, {}
            order = (True, False) if seed % 2 == 0 else (False, True)
            for forced in order:
                with general_path(forced):
                    plan = planner(make(seed))
                walls[forced], plans[forced] = plan.wall_s, plan
            a, b = plans[True], plans[False]
            same = a.v.shape == b.v.shape and np.array_equal(a.v, b.v)
            dx = float(np.abs(a.x - b.x).max()) if same else float("nan")
            rows.append(
                [
                    label,
                    str(seed),
                    f"{walls[True]:.2f}",
                    f"{walls[False]:.2f}",
                    f"{walls[True] / walls[False]:.2f}",
                    f"{len(plans[False].u)}",
                    "yes" if same else "no",
                    f"{dx:.1e}" if same else "-",
                ]
            )
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2", help="planner seeds of the rolling plans")
    ap.add_argument("--batch", type=int, default=4096, help="states per rollout batch")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    seeds = [int(s) for s in args.seeds.split(",")]
    body = (
        "(a) RK4 rollouts of the rolling sagittal chain (5 substeps of 0.05 s, random states "
        "inside the joint limits), best of 5: the general path (M and its Cholesky factor) "
        "against the O(n) recursions with the rolling joint's terms; the largest difference of "
        "the end states that stayed within the limits on both.\n\n"
        + results.table(
            [
                "batch",
                "general path, ms",
                "recursions, ms",
                "ratio",
                "largest difference",
                "same rows within limits",
            ],
            rollout_rows(args.batch),
        )
        + "\n\n(b) Rolling plans (`goal.rolling_feet`, no restarts), each searched twice in one "
        "process, alternating which goes first: the search's wall time with the kernel on "
        "the general path and on the recursions, whether both return the same plan (the same "
        "task commands, step by step) and then the largest difference of their states.\n\n"
        + results.table(
            [
                "plan",
                "seed",
                "general path, s",
                "recursions, s",
                "ratio",
                "steps",
                "same commands",
                "largest state difference",
            ],
            plan_rows(seeds),
        )
    )
    print(body)
    results.write_section(page, SECTION, "LittleDog's rolling kernel path", body)


if __name__ == "__main__":
    main()
