"""Planner benchmarks (print figures; nothing is asserted on time).

    python benchmarks/bench_planner.py                 # every section
    python benchmarks/bench_planner.py --section seeds --patterns PAAAA --seeds 10

Sections:
  seeds       per preset (``--preset``, one or more) and pattern over seeds S0..S0+S-1
              (``--first-seed``, ``--seeds``): success rate, nodes simulated, wall s, duration,
              Drake re-simulation verdict (``paper`` is the exact paper, ``diverse`` adds
              diversity pruning)
  jointspace  Sec. VI-B: the same search with actions in full joint space (N values per
              actuated joint, collocated PFL y = q2) under the task-space run's node budget
  invariance  patterns P + (n-1)A for n in ``--links`` (default 3, 5, 7, 10) over
              ``--invariance-seeds`` seeds: cost per depth, nodes, Drake-verified success, with
              the torque limit scaled to equal authority 2 (n/5)^2 N m, a fixed 2 N m and none
              (tuned preset), and scaled with the "long" preset; cost per depth is split into
              children per depth x wall time per child

Each section's tables go to ``docs/results.md`` (see ``benchmarks/results.py``): the sections
``bench_planner/seeds/<preset>``, ``bench_planner/jointspace`` and
``bench_planner/invariance``. Quick check: ``--section seeds --patterns AAAAA --seeds 2``,
``--section invariance --links 3 5 --invariance-seeds 1``.

``--workers N`` runs the seeds section through ``tspfl sweep`` (:mod:`tspfl_drake.sweeps`) on a
local cluster of N processes, one thread each, and prints and writes the same table; without it
the seeds run serially in this process, as they always have, so timings stay comparable with
the earlier rows (a sweep's task runs its kernel on one thread; serially the kernel uses every
core).

``--csv FILE`` appends the seeds section's rows (UTC time, commit, Drake version, preset, pattern,
seed window, successes, verified, median nodes and wall s) to FILE, rewritten atomically, and
prints each row's wall time against the newest earlier row of the same preset, pattern and
seed window: a timing history over commits (printed, never asserted).
Child rollouts/s of the kernel vs the MultibodyPlant reference: benchmarks/bench_kernel.py.
DirectCollocation + SNOPT on the same swing-up: benchmarks/bench_direct_collocation.py.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import io
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import results

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.files import atomic_write
from tspfl_drake.planning import (
    PRESETS,
    KernelRollout,
    PlannerConfig,
    plan_from_search,
    plan_swingup,
    verify,
)
from tspfl_drake.robots import PendulumSpec, make_pendulum_plant
from tspfl_drake.sweeps import Sweep, SweepPlanner, read_rows, run_sweep

PATTERNS = ("AAAAA", "PAAAA", "PAPAA", "PAPAP")


def _verified(plant, plan, cfg) -> bool:
    """Drake's verdict as ``tspfl swingup`` gives it: the replay passes at every accuracy of
    VERIFY_ACCURACIES, with the config's goal."""
    return verify(
        plant,
        plan,
        goal_angle_tol=cfg.goal_angle_tol,
        goal_distance_fraction=cfg.goal_distance_fraction,
    ).passed


def _med(a):
    return statistics.median(a) if a else float("nan")


def run_seeds(patterns, seeds, preset, verify=True, first=0, workers=None):
    """Plans every pattern over the seed window; prints a row per pattern and returns
    ``{pattern: dict(success, verified, nodes, wall, duration, failures)}``. With ``workers``,
    through a sweep on that many local processes (:func:`sweep_seeds`)."""
    if workers:
        return sweep_seeds(patterns, seeds, preset, first, workers)
    print(f"\n== seeds: preset '{preset}', seeds {first}..{first + seeds - 1} ==")
    print(
        f"{'pattern':8} {'success':>8} {'verified':>9} {'med nodes':>10} {'med wall s':>10} "
        f"{'med dur s':>9}  failures (seed: closest wrapped COM angle/best r fraction in it)"
    )
    rows = {}
    for pattern in patterns:
        plant = make_pendulum_plant(pattern)
        ok, verified, nodes, wall, dur, fails = 0, 0, [], [], [], []
        for seed in range(first, first + seeds):
            cfg = PlannerConfig.preset(preset, pattern=pattern, seed=seed)
            t0 = time.perf_counter()
            try:
                res = plan_swingup(plant, cfg)
            except NoPathFoundError as e:
                st = e.stats
                fails.append(
                    f"{seed}:{st['min_angle_error']:.2f}"
                    + (f"/r{st['upright_distance_fraction']:.2f}" if st["depth_reached"] else "")
                )
                continue
            wall.append(time.perf_counter() - t0)
            ok += 1
            nodes.append(res.stats["nodes_simulated"])
            dur.append(len(res.u) * cfg.dt)
            if verify:
                # Verified as `tspfl swingup` verifies: at every accuracy of VERIFY_ACCURACIES.
                plan = plan_from_search(plant, res, meta={})
                verified += int(_verified(plant, plan, cfg))
        print(
            f"{pattern:8} {ok:>5}/{seeds:<2} {verified:>6}/{seeds:<2} {_med(nodes):>10.0f} "
            f"{_med(wall):>10.2f} {_med(dur):>9.2f}  {' '.join(fails)}"
        )
        rows[pattern] = dict(
            success=ok, verified=verified, nodes=nodes, wall=wall, duration=dur, failures=fails
        )
    return rows


def sweep_seeds(patterns, seeds, preset, first, workers) -> dict:
    """:func:`run_seeds` as a sweep on ``workers`` local processes: the same rows, from the
    sweep's results.csv (``plan_wall_s``, the search alone, is the serial run's wall)."""
    print(
        f"\n== seeds: preset '{preset}', seeds {first}..{first + seeds - 1}, "
        f"{workers} sweep workers =="
    )
    print(
        f"{'pattern':8} {'success':>8} {'verified':>9} {'med nodes':>10} {'med wall s':>10} "
        f"{'med dur s':>9}  failures (seed: closest wrapped COM angle/best r fraction in it)"
    )
    sweep = Sweep(
        name=f"bench_planner_{preset}",
        patterns=list(patterns),
        seeds=list(range(first, first + seeds)),
        planner=SweepPlanner.from_preset(preset),
    )
    with tempfile.TemporaryDirectory(prefix="bench_planner-") as tmp:
        run = run_sweep(sweep, tmp, workers=workers, progress=False, report=False)
        sweep_rows = read_rows(run.results)
    rows = seeds_rows(sweep_rows, patterns, PlannerConfig.preset(preset).dt)
    for pattern, r in rows.items():
        print(
            f"{pattern:8} {r['success']:>5}/{seeds:<2} {r['verified']:>6}/{seeds:<2} "
            f"{_med(r['nodes']):>10.0f} {_med(r['wall']):>10.2f} {_med(r['duration']):>9.2f}  "
            f"{' '.join(r['failures'])}"
        )
    return rows


def seeds_rows(sweep_rows: list[dict], patterns, dt: float) -> dict:
    """The seeds section's rows (:func:`run_seeds`'s dict) from a sweep's results.csv rows; a
    task whose worker died or that raised is a failure ``seed:status``."""
    rows = {}
    for pattern in patterns:
        mine = sorted(
            (r for r in sweep_rows if r["pattern"] == pattern), key=lambda r: int(r["seed"])
        )
        found = [r for r in mine if r["found"] == "True"]
        fails = []
        for r in mine:
            if r["status"] != "done":
                fails.append(f"{r['seed']}:{r['status']}")
            elif r["found"] != "True":
                reached = r["depth"] not in ("", "0")
                fails.append(
                    f"{r['seed']}:{float(r['com_angle_error']):.2f}"
                    + (
                        f"/r{float(r['upright_fraction']):.2f}"
                        if reached and r["upright_fraction"]
                        else ""
                    )
                )
        rows[pattern] = dict(
            success=len(found),
            verified=sum(r["verified"] == "True" for r in found),
            nodes=[int(r["nodes_simulated"]) for r in found],
            wall=[float(r["plan_wall_s"]) for r in found],
            duration=[int(r["depth"]) * dt for r in found],
            failures=fails,
        )
    return rows


def seeds_markdown(rows: dict, seeds: int, verify: bool = True) -> str:
    """The seeds section's table (one preset)."""

    def med(a, fmt):
        return fmt.format(_med(a)) if a else "-"

    return "\n".join(
        [
            "found = the search returned a plan; wall s and nodes are medians over the plans "
            "found; verified = the plan passes "
            "Drake's re-simulation, stabilized by the plan's gains (torque and joint limits, "
            "corrections, goal) at accuracies "
            "1e-8, 1e-10 and 1e-12, as `tspfl swingup` checks it. A failure lists "
            "seed:closest wrapped COM angle (rad)/best COM distance fraction.",
            "",
            results.table(
                (
                    "pattern",
                    "found",
                    "verified",
                    "median nodes",
                    "median wall s",
                    "median duration s",
                    "failures",
                ),
                [
                    (
                        pattern,
                        f"{r['success']}/{seeds}",
                        f"{r['verified']}/{seeds}" if verify else "-",
                        med(r["nodes"], "{:.0f}"),
                        med(r["wall"], "{:.2f}"),
                        med(r["duration"], "{:.2f}"),
                        " ".join(r["failures"]) or "-",
                    )
                    for pattern, r in rows.items()
                ],
            ),
        ]
    )


class JointSpaceRollout(KernelRollout):
    """Actions are actuated joint accelerations q̈2 (collocated PFL, Sec. III-A):
    τ = −M21 M11⁻¹ (M12 q̈2 + h1) + M22 q̈2 + h2, batched with numpy on the kernel's M and h."""

    def torques(self, q, v, V):
        k = self.kernel
        M = k.mass_matrix(q)
        h = k.bias(q, v) - k.gravity(q)
        a, p = k.actuated_indices, k.passive_indices
        M11 = M[:, p][:, :, p]
        M12 = M[:, p][:, :, a]
        M21 = M[:, a][:, :, p]
        M22 = M[:, a][:, :, a]
        if len(p):
            X = np.linalg.solve(M11, np.concatenate([M12, h[:, p, None]], axis=2))
            A = M22 - M21 @ X[:, :, :-1]
            c = h[:, a] - (M21 @ X[:, :, -1:])[:, :, 0]
        else:
            A, c = M22, h[:, a]
        tau2 = np.einsum("bij,kj->bki", A, V) + c[:, None, :]
        B2 = k.params.actuation_matrix[a]
        u = tau2 @ np.linalg.inv(B2).T
        return u, np.ones(len(q))


def run_jointspace(pattern="PAAAA", seed=0, accel_max=20.0) -> dict:
    """The task-space search, then the joint-space one under its node budget; prints both and
    returns their figures."""
    print(f"\n== jointspace: {pattern}, seed {seed} ==")
    plant = make_pendulum_plant(pattern)
    cfg = PlannerConfig.preset("tuned", pattern=pattern, seed=seed)
    t0 = time.perf_counter()
    res = plan_swingup(plant, cfg)
    budget = res.stats["nodes_simulated"]
    out = dict(
        pattern=pattern,
        seed=seed,
        accel_max=accel_max,
        goal_angle_tol=cfg.goal_angle_tol,
        task=dict(
            actions=cfg.n_values**2,
            leaves=cfg.leaves,
            reached=True,
            depth=len(res.u),
            nodes=budget,
            wall_s=time.perf_counter() - t0,
            min_angle_error=None,
        ),
    )
    print(
        f"task space (p=2, {cfg.n_values**2} actions, B={cfg.leaves}): goal reached at depth "
        f"{len(res.u)} after {budget} nodes, {out['task']['wall_s']:.2f} s"
    )
    l_ = plant.num_actuators()
    grid = np.linspace(-accel_max, accel_max, cfg.n_values)
    actions = np.stack(np.meshgrid(*[grid] * l_, indexing="ij"), -1).reshape(-1, l_)
    jcfg = replace(cfg, leaf_limit=cfg.branching * len(actions), max_nodes=budget)
    ro = JointSpaceRollout(plant, dt=cfg.dt, substeps=cfg.substeps)
    t0 = time.perf_counter()
    joint = dict(actions=len(actions), leaves=jcfg.leaves)
    try:
        jres = plan_swingup(plant, jcfg, rollout=ro, actions=actions)
        joint.update(
            reached=True,
            depth=len(jres.u),
            nodes=jres.stats["nodes_simulated"],
            wall_s=time.perf_counter() - t0,
            min_angle_error=None,
            rejected_torque=jres.stats.get("rejected_torque"),
            rejected_joint_limit=jres.stats.get("rejected_joint_limit"),
        )
        print("joint space: reached the goal (unexpected)")
    except NoPathFoundError as e:
        st = e.stats
        joint.update(
            reached=False,
            depth=st["depth_reached"],
            nodes=st["nodes_simulated"],
            wall_s=time.perf_counter() - t0,
            min_angle_error=st["min_angle_error"],
            rejected_torque=st["rejected_torque"],
            rejected_joint_limit=st["rejected_joint_limit"],
        )
        print(
            f"joint space ({len(actions)} actions, B={jcfg.leaves}): stopped at depth "
            f"{st['depth_reached']} after {st['nodes_simulated']} nodes "
            f"({joint['wall_s']:.2f} s); closest wrapped COM angle "
            f"{st['min_angle_error']:.3f} rad (task space: < {cfg.goal_angle_tol}); "
            f"rejections: torque {st['rejected_torque']}, joint limit "
            f"{st['rejected_joint_limit']}"
        )
    out["joint"] = joint
    out["full_joint"] = cfg.depth_limit * cfg.branching * cfg.n_values ** (2 * l_)
    out["full_task"] = cfg.depth_limit * cfg.branching * cfg.n_values**4
    print(
        f"paper's estimate D·K·N^(2l) at full depth: {out['full_joint']:.3g} joint-space nodes "
        f"vs D·K·N^(2p) = {out['full_task']:.3g}"
    )
    return out


def jointspace_markdown(out: dict) -> str:
    """The jointspace section's table."""

    def row(label, r):
        angle = r["min_angle_error"]
        return (
            label,
            r["actions"],
            r["leaves"],
            "goal reached" if r["reached"] else "no goal",
            r["depth"],
            r["nodes"],
            f"{r['wall_s']:.2f}",
            "-" if angle is None else f"{angle:.3f}",
        )

    return "\n".join(
        [
            f"{out['pattern']}, seed {out['seed']}, tuned preset; the joint-space search "
            f"(actuated joint accelerations within ±{out['accel_max']:g} rad/s², collocated "
            "PFL) gets the task-space search's node budget. The goal's COM angle tolerance is "
            f"{out['goal_angle_tol']} rad.",
            "",
            results.table(
                (
                    "search",
                    "actions",
                    "leaves B",
                    "outcome",
                    "depth",
                    "nodes",
                    "wall s",
                    "closest wrapped COM angle (rad)",
                ),
                [row("task space (p = 2)", out["task"]), row("joint space", out["joint"])],
            ),
            "",
            f"Joint-space rejections: torque {out['joint']['rejected_torque']}, joint limit "
            f"{out['joint']['rejected_joint_limit']}. The paper's estimate at full depth: "
            f"D·K·N^(2l) = {out['full_joint']:.3g} joint-space nodes vs D·K·N^(2p) = "
            f"{out['full_task']:.3g}.",
        ]
    )


#: Torque limits of the invariance study: equal authority, the paper's, and none.
INVARIANCE_TORQUES = {
    "scaled": lambda n: 2.0 * (n / 5.0) ** 2,
    "2 N m": lambda n: 2.0,
    "none": lambda n: 1e4,  # no torque rejections: every tree is as wide as the search allows
}


#: The kernel's entry points; everything the planner asks of the dynamics goes through them.
KERNEL_CALLS = (
    "mass_matrix",
    "bias",
    "gravity",
    "com",
    "com_jacobian",
    "com_bias",
    "energy_and_com",
    "forward_dynamics",
    "integrate",
    "pfl_com_task",
    "pfl_com_task_integrate",
)


def timed_rollout(plant, cfg):
    """A KernelRollout whose kernel adds the wall time of every (outermost) call to
    ``rollout.dynamics_s``: the split of the planner's time into dynamics and search."""
    rollout = KernelRollout(
        plant, dt=cfg.dt, substeps=cfg.substeps, sigma_threshold=cfg.sigma_threshold
    )
    rollout.dynamics_s = 0.0
    active = [0]

    def timed(fn):
        def call(*args, **kwargs):
            if active[0]:
                return fn(*args, **kwargs)
            active[0] += 1
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                rollout.dynamics_s += time.perf_counter() - t0
                active[0] -= 1

        return call

    for name in KERNEL_CALLS:
        setattr(rollout.kernel, name, timed(getattr(rollout.kernel, name)))
    return rollout


def run_invariance(ns=(3, 5, 7, 10), seeds=3, cases=None) -> dict:
    """Cost per depth = children simulated per depth (the search's cost, which the paper says
    is invariant to the number of links) x wall time per simulated child (the dynamics' cost,
    O(n) per evaluation with the articulated-body kernel). Torque limits: scaled to equal
    authority 2 (n/5)^2 N m, a fixed 2 N m, and none (1e4 N m), where no child is rejected on
    torque and the trees of every n are as wide as the search allows. Cases are (preset,
    torque) pairs: "tuned" under all three limits, and "long" (the preset for long chains)
    under the scaled one. Every plan found is re-simulated in Drake ("verified"). "search
    ms/depth" is the wall time per depth outside the dynamics kernel (expansion bookkeeping,
    the metric's arithmetic, de-duplication, diversity cells, pruning): the search itself.

    Returns ``{(preset, torque label, n): figures}`` (medians over the seeds)."""
    cases = cases or [("tuned", t) for t in INVARIANCE_TORQUES] + [("long", "scaled")]
    print("\n== invariance: P + (n-1)A ==")
    print(
        f"{'n':>3} {'preset':>7} {'torque':>7} {'ms/depth':>9} {'search ms/depth':>15} "
        f"{'children/depth':>14} {'us/child':>9} {'verified':>8} {'med nodes':>10} "
        f"{'med depth':>9}"
    )
    rows = {}
    for preset, label in cases:
        for n in ns:
            pattern = "P" + "A" * (n - 1)
            plant = make_pendulum_plant(
                PendulumSpec(pattern=pattern, torque_limit=INVARIANCE_TORQUES[label](n))
            )
            times, search, per_depth, per_child, nodes, depths, ok = [], [], [], [], [], [], 0
            for seed in range(seeds):
                cfg = PlannerConfig.preset(preset, pattern=pattern, seed=seed)
                rollout = timed_rollout(plant, cfg)
                t0 = time.perf_counter()
                try:
                    res = plan_swingup(plant, cfg, rollout=rollout)
                    st, d = res.stats, len(res.u)
                except NoPathFoundError as e:
                    res, st, d = None, e.stats, e.stats["depth_reached"]
                wall = time.perf_counter() - t0
                if res is not None:
                    ok += int(_verified(plant, plan_from_search(plant, res, meta={}), cfg))
                times.append(wall / max(1, d))
                search.append((wall - rollout.dynamics_s) / max(1, d))
                per_depth.append(st["nodes_simulated"] / max(1, d))
                per_child.append(wall / max(1, st["nodes_simulated"]))
                nodes.append(st["nodes_simulated"])
                depths.append(d)
            r = rows[(preset, label, n)] = dict(
                ms=1e3 * statistics.median(times),
                search_ms=1e3 * statistics.median(search),
                children=statistics.median(per_depth),
                us=1e6 * statistics.median(per_child),
                verified=ok,
                seeds=seeds,
                nodes=statistics.median(nodes),
                depth=statistics.median(depths),
            )
            print(
                f"{n:>3} {preset:>7} {label:>7} {r['ms']:>9.1f} {r['search_ms']:>15.1f} "
                f"{r['children']:>14.0f} "
                f"{r['us']:>9.2f} {ok:>5}/{seeds:<2} {r['nodes']:>10.0f} "
                f"{r['depth']:>9.0f}"
            )
    for line in invariance_ratios(rows, ns, cases):
        print(line)
    return rows


def _cases(rows: dict) -> list[tuple[str, str]]:
    return list(dict.fromkeys((preset, label) for preset, label, _ in rows))


def invariance_ratios(rows: dict, ns, cases=None) -> list[str]:
    """One line per case: longest / shortest chain's cost per depth and its factors."""
    lines = []
    lo_n, hi_n = min(ns), max(ns)
    if lo_n == hi_n:
        return lines
    for preset, label in cases or _cases(rows):
        lo, hi = rows.get((preset, label, lo_n)), rows.get((preset, label, hi_n))
        if lo and hi:
            lines.append(
                f"{hi_n} links / {lo_n} links ({preset}, torque {label}): "
                f"cost per depth {hi['ms'] / lo['ms']:.2f}x (target <= 2x) = "
                f"children per depth {hi['children'] / lo['children']:.2f}x "
                f"x wall per child {hi['us'] / lo['us']:.2f}x; "
                f"search alone {hi['search_ms'] / lo['search_ms']:.2f}x"
            )
    return lines


def invariance_markdown(rows: dict, ns) -> str:
    """The invariance section's table and ratio lines."""
    seeds = next(iter(rows.values()))["seeds"] if rows else 0
    parts = [
        f"Patterns P + (n-1)A, seeds 0-{seeds - 1}, medians over the seeds. Torque limit "
        "`scaled` = 2 (n/5)² N m (equal authority), `2 N m` fixed, `none` = 1e4 N m. Search "
        "ms/depth is the wall time per depth outside the dynamics kernel.",
        "",
        results.table(
            (
                "n",
                "preset",
                "torque",
                "ms/depth",
                "search ms/depth",
                "children/depth",
                "us/child",
                "verified",
                "median nodes",
                "median depth",
            ),
            [
                (
                    n,
                    preset,
                    label,
                    f"{r['ms']:.1f}",
                    f"{r['search_ms']:.1f}",
                    f"{r['children']:.0f}",
                    f"{r['us']:.2f}",
                    f"{r['verified']}/{r['seeds']}",
                    f"{r['nodes']:.0f}",
                    f"{r['depth']:.0f}",
                )
                for (preset, label, n), r in rows.items()
            ],
        ),
    ]
    ratios = invariance_ratios(rows, ns)
    if ratios:
        parts += ["", *(f"- {line}" for line in ratios)]
    return "\n".join(parts)


#: Columns of the ``--csv`` timing history.
CSV_FIELDS = (
    "utc",
    "commit",
    "drake",
    "preset",
    "pattern",
    "first_seed",
    "seeds",
    "success",
    "verified",
    "median_nodes",
    "median_wall_s",
)


def _commit() -> str:
    """Short HEAD hash of this checkout, "+dirty" with uncommitted changes ("unknown" outside
    git)."""
    commit, dirty = results.git_commit()
    return commit + ("+dirty" if dirty else "")


def read_history(path: Path) -> list[dict]:
    """The rows of a ``--csv`` file ([] if it does not exist). Raises ``ValueError`` if it is
    not one (another header), so appending never mixes formats."""
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != CSV_FIELDS:
            raise ValueError(
                f"{path} is not a bench_planner timing history: header {reader.fieldnames}, "
                f"expected {list(CSV_FIELDS)}"
            )
        return list(reader)


def append_history(path: Path, rows: dict, preset: str, first: int, seeds: int) -> None:
    """Appends the seeds section's ``rows`` to ``path`` (rewritten atomically) and prints each
    pattern's median wall time against the newest earlier row of the same preset, pattern and
    seed window."""
    drake = results.drake_version()
    old = read_history(path)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    commit = _commit()
    new = []
    for pattern, r in rows.items():
        new.append(
            dict(
                utc=stamp,
                commit=commit,
                drake=drake,
                preset=preset,
                pattern=pattern,
                first_seed=first,
                seeds=seeds,
                success=r["success"],
                verified=r["verified"],
                median_nodes=f"{_med(r['nodes']):.0f}",
                median_wall_s=f"{_med(r['wall']):.4f}",
            )
        )
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(old + new)
    atomic_write(path, buf.getvalue())
    print(f"\n== timing history: {len(new)} row(s) appended to {path} ==")
    for row in new:
        same = [
            o
            for o in old
            if (o["preset"], o["pattern"], o["first_seed"], o["seeds"])
            == (row["preset"], row["pattern"], str(row["first_seed"]), str(row["seeds"]))
        ]
        line = (
            f"{row['pattern']:8} {row['verified']}/{row['seeds']} verified, "
            f"median wall {float(row['median_wall_s']):.2f} s"
        )
        if same:
            prev = same[-1]
            a, b = float(row["median_wall_s"]), float(prev["median_wall_s"])
            ratio = a / b if b > 0 else float("nan")
            line += (
                f"; {prev['commit']} ({prev['utc']}): {prev['verified']}/{prev['seeds']}, "
                f"{b:.2f} s -> {ratio:.2f}x"
            )
        print(line)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--section", choices=["seeds", "jointspace", "invariance", "all"], default="all"
    )
    ap.add_argument("--patterns", nargs="+", default=list(PATTERNS))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="run the seeds section as a sweep on N local processes (default: serially here)",
    )
    ap.add_argument(
        "--preset",
        nargs="+",
        default=["tuned"],
        choices=sorted(PRESETS),
        help="planner preset(s) of the seeds section, each its own results section",
    )
    ap.add_argument(
        "--links",
        type=int,
        nargs="+",
        default=[3, 5, 7, 10],
        help="chain lengths of the invariance section",
    )
    ap.add_argument(
        "--invariance-seeds", type=int, default=3, help="seeds 0..N-1 of the invariance section"
    )
    ap.add_argument(
        "--csv",
        type=Path,
        default=None,
        help="append the seeds section's rows to this timing history (see the docstring)",
    )
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    if args.csv is not None:
        if args.section not in ("seeds", "all"):
            ap.error("--csv records the seeds section: use --section seeds or all")
        try:
            read_history(args.csv)  # fail before minutes of planning, not after
        except ValueError as e:
            ap.error(str(e))
    page = results.page_from_args(ap, args)
    # Warm the numba cache so the first timed run does not include compilation.
    _warm()
    if args.section in ("seeds", "all"):
        first, seeds = args.first_seed, args.seeds
        for preset in args.preset:
            rows = run_seeds(args.patterns, seeds, preset, first=first, workers=args.workers)
            results.write_section(
                page,
                f"bench_planner/seeds/{preset}",
                f"Planner over seeds {first}-{first + seeds - 1}: preset `{preset}`",
                seeds_markdown(rows, seeds)
                + (
                    f"\n\nRun as a sweep on {args.workers} worker processes."
                    if args.workers
                    else ""
                ),
            )
            if args.csv is not None:
                append_history(args.csv, rows, preset, first, seeds)
    if args.section in ("jointspace", "all"):
        out = run_jointspace()
        results.write_section(
            page,
            "bench_planner/jointspace",
            "Planner: the same search in joint space (Sec. VI-B)",
            jointspace_markdown(out),
        )
    if args.section in ("invariance", "all"):
        rows = run_invariance(ns=tuple(args.links), seeds=args.invariance_seeds)
        results.write_section(
            page,
            "bench_planner/invariance",
            "Planner: cost per depth by number of links",
            invariance_markdown(rows, args.links),
        )


def _warm():
    try:
        plan_swingup(make_pendulum_plant("PAAAA"), PlannerConfig(depth_limit=2))
    except NoPathFoundError:
        pass


if __name__ == "__main__":
    main()
