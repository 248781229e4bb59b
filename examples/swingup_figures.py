"""The paper's Figs. 4, 6 and 7: COM trajectories of the four swing-ups and snapshot strips.

Plans each pattern with the task-space planner (the preset recommended for it: ``tuned`` for
AAAAA and PAAAA, ``diverse`` for PAPAA, ``papap`` for PAPAP; restarting with the next seed on
failure), verifies every plan in Drake's Simulator at accuracies 1e-8, 1e-10 and 1e-12 (as
``tspfl swingup`` does), and draws

* ``com_trajectories.png``: COM angle (wrapped to the upright) and distance over time for
  AAAAA, PAAAA, PAPAA, PAPAP (Fig. 4);
* ``snapshots_PAAAA.png`` and ``snapshots_PAPAA.png`` (Figs. 6 and 7) from Drake's
  re-simulation;
* ``snapshots_10link.png``: the same for the 10-link P + 9A chain at equal authority
  (8 N m, ``long`` preset), the invariance claim's longest case;

and writes ``summary.json`` (seed, duration and Drake's verdict per pattern).

    python examples/swingup_figures.py --out out/figures [--restarts 11] [--preset tuned]
    python examples/swingup_figures.py --out /tmp/figures --quick    # PAAAA only, no 10 links

``--quick`` plans PAAAA alone (at most 2 restarts) and skips the 10-link chain: a smoke run.
The default 11 restarts reach PAPAP's first verified plan (``papap`` preset): seeds 0-10 find
none that passes at all three accuracies, seed 11 does (a 7.05 s plan).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.execution.figures import plot_com, snapshot_strip
from tspfl_drake.files import write_json
from tspfl_drake.planning import (
    PlannerConfig,
    plan_from_search,
    plan_swingup,
    swingup_meta,
    verify,
)
from tspfl_drake.robots import make_pendulum_plant, paper_pendulum

PATTERNS = ("AAAAA", "PAAAA", "PAPAA", "PAPAP")
#: The preset each pattern is planned with (README, "Presets").
PRESET_FOR = {"AAAAA": "tuned", "PAAAA": "tuned", "PAPAA": "diverse", "PAPAP": "papap"}
#: Patterns that get a snapshot strip (the paper's Figs. 6 and 7).
SNAPSHOTS = ("PAAAA", "PAPAA")
#: The longest chain of the invariance claim, at equal authority.
TEN_LINKS = "P" + "A" * 9


def plan_verified(
    pattern: str, restarts: int, seed: int = 0, preset: str | None = None, torque_limit=None
):
    """(plant, plan, resimulation, seed) of the first seed whose plan Drake verifies."""
    spec = paper_pendulum(pattern, torque_limit)
    plant = make_pendulum_plant(spec)
    preset = preset or PRESET_FOR[pattern]
    for s in range(seed, seed + restarts + 1):
        cfg = PlannerConfig.preset(preset, pattern=pattern, seed=s)
        try:
            res = plan_swingup(plant, cfg)
        except NoPathFoundError as e:
            print(f"{pattern} seed {s}: {e}")
            continue
        plan = plan_from_search(plant, res, meta=swingup_meta(cfg, res, spec))
        verdict = verify(plant, plan)  # as tspfl swingup: at accuracies 1e-8, 1e-10, 1e-12
        print(f"{pattern} seed {s}: depth {len(plan.u)}, verified={verdict.passed}")
        if verdict.passed:
            return plant, plan, verdict.strictest, s
    return plant, None, None, None


def swingup_figures(
    out: Path,
    *,
    patterns=PATTERNS,
    restarts: int = 11,
    preset: str | None = None,
    ten_links: bool = True,
) -> dict:
    """Plans, verifies and draws every pattern (and the 10-link chain); writes the figures and
    ``summary.json`` to ``out`` and returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    curves, summary = [], {}
    for pattern in patterns:
        plant, plan, rs, seed = plan_verified(pattern, restarts, preset=preset)
        if plan is None:
            summary[pattern] = "no verified plan"
            continue
        y = plan.y.copy()
        y[:, 0] = (y[:, 0] + np.pi) % (2 * np.pi) - np.pi  # wrapped: 0 = upright
        y[:, 0] = np.unwrap(y[:, 0])
        y[:, 0] -= 2 * np.pi * np.round(y[-1, 0] / (2 * np.pi))  # end at 0
        used = preset or PRESET_FOR[pattern]
        curves.append((f"{pattern} ({used}, seed {seed})", plan.t, y))
        summary[pattern] = dict(seed=seed, duration_s=plan.duration, **rs.summary())
        if pattern in SNAPSHOTS:
            snapshot_strip(
                plant,
                rs.t,
                rs.x,
                out / f"snapshots_{pattern}.png",
                count=10,
                title=f"{pattern} swing-up (Drake re-simulation)",
            )
    if ten_links:
        plant, plan, rs, seed = plan_verified(
            TEN_LINKS, restarts, seed=1, preset="long", torque_limit=8
        )
        if plan is not None:
            summary[TEN_LINKS] = dict(seed=seed, duration_s=plan.duration, **rs.summary())
            snapshot_strip(
                plant,
                rs.t,
                rs.x,
                out / "snapshots_10link.png",
                count=10,
                title=f"P + 9A at 8 N m, 'long' preset, seed {seed} (Drake re-simulation)",
            )
    if curves:
        plot_com(
            curves,
            out / "com_trajectories.png",
            title="COM trajectories of the swing-ups (Fig. 4)",
        )
    write_json(out / "summary.json", summary)
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/figures"))
    ap.add_argument("--restarts", type=int, default=11)
    ap.add_argument("--preset", default=None, help="one preset for every pattern")
    ap.add_argument(
        "--quick", action="store_true", help="PAAAA only, at most 2 restarts, no 10-link chain"
    )
    args = ap.parse_args(argv)
    if args.quick:
        summary = swingup_figures(
            args.out,
            patterns=("PAAAA",),
            restarts=min(args.restarts, 2),
            preset=args.preset,
            ten_links=False,
        )
    else:
        summary = swingup_figures(args.out, restarts=args.restarts, preset=args.preset)
    print(json.dumps(summary, indent=2, default=float))


if __name__ == "__main__":
    main()
