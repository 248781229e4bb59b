"""Planner benchmarks (print figures; nothing is asserted on time).

    python benchmarks/bench_planner.py                 # every section
    python benchmarks/bench_planner.py --section seeds --patterns PAAAA --seeds 10

Sections:
  seeds       per pattern over seeds 0..S-1: success rate, nodes simulated, wall s, duration,
              Drake re-simulation verdict (tuned preset; --preset paper for the exact paper,
              --preset diverse for diversity pruning, --first-seed to move the seed window)
  jointspace  Sec. VI-B: the same search with actions in full joint space (N values per
              actuated joint, collocated PFL y = q2) under the task-space run's node budget
  invariance  patterns P + (n-1)A for n = 3, 5, 7, 10: cost per depth, nodes, Drake-verified
              success, with the torque limit scaled to equal authority 2 (n/5)^2 N m, a fixed
              2 N m and none (tuned preset), and scaled with the "long" preset; cost per depth
              is split into children per depth x wall time per child
``--csv FILE`` appends the seeds section's rows (UTC time, commit, Drake version, preset, pattern,
seed window, successes, verified, median nodes and wall s) to FILE, rewritten atomically, and
prints each row's wall time against the newest earlier row of the same preset, pattern and
seed window: a timing history over commits (printed, never asserted).
Child rollouts/s of the kernel vs the MultibodyPlant reference: benchmarks/bench_kernel.py.
DirectCollocation + SNOPT on the same swing-up: benchmarks/bench_direct_collocation.py.
"""

import argparse
import csv
import datetime
import io
import statistics
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from tspfl_drake import models
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.files import atomic_write
from tspfl_drake.plan import plan_from_search, resimulate
from tspfl_drake.planner import PRESETS, PlannerConfig, plan_swingup
from tspfl_drake.rollout import KernelRollout


def _med(a):
    return statistics.median(a) if a else float("nan")


def run_seeds(patterns, seeds, preset, verify=True, first=0):
    print(f"\n== seeds: preset '{preset}', seeds {first}..{first + seeds - 1} ==")
    print(
        f"{'pattern':8} {'success':>8} {'verified':>9} {'med nodes':>10} {'med wall s':>10} "
        f"{'med dur s':>9}  failures (seed: closest wrapped COM angle/best r fraction in it)"
    )
    rows = {}
    for pattern in patterns:
        plant = models.make_pendulum_plant(pattern)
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
                rs = resimulate(plant, plan_from_search(plant, res, meta={}))
                verified += int(rs.passed)
        print(
            f"{pattern:8} {ok:>5}/{seeds:<2} {verified:>6}/{seeds:<2} {_med(nodes):>10.0f} "
            f"{_med(wall):>10.2f} {_med(dur):>9.2f}  {' '.join(fails)}"
        )
        rows[pattern] = dict(success=ok, verified=verified, nodes=nodes, wall=wall)
    return rows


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


def run_jointspace(pattern="PAAAA", seed=0, accel_max=20.0):
    print(f"\n== jointspace: {pattern}, seed {seed} ==")
    plant = models.make_pendulum_plant(pattern)
    cfg = PlannerConfig.preset("tuned", pattern=pattern, seed=seed)
    t0 = time.perf_counter()
    res = plan_swingup(plant, cfg)
    budget = res.stats["nodes_simulated"]
    print(
        f"task space (p=2, {cfg.n_values**2} actions, B={cfg.leaves}): goal reached at depth "
        f"{len(res.u)} after {budget} nodes, {time.perf_counter() - t0:.2f} s"
    )
    l_ = plant.num_actuators()
    grid = np.linspace(-accel_max, accel_max, cfg.n_values)
    actions = np.stack(np.meshgrid(*[grid] * l_, indexing="ij"), -1).reshape(-1, l_)
    jcfg = replace(cfg, leaf_limit=cfg.branching * len(actions), max_nodes=budget)
    ro = JointSpaceRollout(plant, dt=cfg.dt, substeps=cfg.substeps)
    t0 = time.perf_counter()
    try:
        plan_swingup(plant, jcfg, rollout=ro, actions=actions)
        print("joint space: reached the goal (unexpected)")
    except NoPathFoundError as e:
        st = e.stats
        print(
            f"joint space ({len(actions)} actions, B={jcfg.leaves}): stopped at depth "
            f"{st['depth_reached']} after {st['nodes_simulated']} nodes "
            f"({time.perf_counter() - t0:.2f} s); closest wrapped COM angle "
            f"{st['min_angle_error']:.3f} rad (task space: < {cfg.goal_angle_tol}); "
            f"rejections: torque {st['rejected_torque']}, joint limit "
            f"{st['rejected_joint_limit']}"
        )
    full = cfg.depth_limit * cfg.branching * cfg.n_values ** (2 * l_)
    print(
        f"paper's estimate D·K·N^(2l) at full depth: {full:.3g} joint-space nodes vs "
        f"D·K·N^(2p) = {cfg.depth_limit * cfg.branching * cfg.n_values**4:.3g}"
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


def run_invariance(ns=(3, 5, 7, 10), seeds=3, cases=None):
    """Cost per depth = children simulated per depth (the search's cost, which the paper says
    is invariant to the number of links) x wall time per simulated child (the dynamics' cost,
    O(n) per evaluation with the articulated-body kernel). Torque limits: scaled to equal
    authority 2 (n/5)^2 N m, a fixed 2 N m, and none (1e4 N m), where no child is rejected on
    torque and the trees of every n are as wide as the search allows. Cases are (preset,
    torque) pairs: "tuned" under all three limits, and "long" (the preset for long chains)
    under the scaled one. Every plan found is re-simulated in Drake ("verified"). "search
    ms/depth" is the wall time per depth outside the dynamics kernel (expansion bookkeeping,
    the metric's arithmetic, de-duplication, diversity cells, pruning): the search itself."""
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
            plant = models.make_pendulum_plant(
                models.PendulumSpec(pattern=pattern, torque_limit=INVARIANCE_TORQUES[label](n))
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
                    ok += int(resimulate(plant, plan_from_search(plant, res, meta={})).passed)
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
            )
            print(
                f"{n:>3} {preset:>7} {label:>7} {r['ms']:>9.1f} {r['search_ms']:>15.1f} "
                f"{r['children']:>14.0f} "
                f"{r['us']:>9.2f} {ok:>5}/{seeds:<2} {statistics.median(nodes):>10.0f} "
                f"{statistics.median(depths):>9.0f}"
            )
    for preset, label in cases:
        lo, hi = rows.get((preset, label, 3)), rows.get((preset, label, max(ns)))
        if lo and hi:
            print(
                f"{max(ns)} links / 3 links ({preset}, torque {label}): "
                f"cost per depth {hi['ms'] / lo['ms']:.2f}x (target <= 2x) = "
                f"children per depth {hi['children'] / lo['children']:.2f}x "
                f"x wall per child {hi['us'] / lo['us']:.2f}x; "
                f"search alone {hi['search_ms'] / lo['search_ms']:.2f}x"
            )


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
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
        )
    except OSError:
        return "unknown"
    if head.returncode != 0:
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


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
    from importlib.metadata import PackageNotFoundError, version

    try:
        drake = version("drake")
    except PackageNotFoundError:  # a Drake build not installed as a wheel
        drake = "unknown"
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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--section", choices=["seeds", "jointspace", "invariance", "all"], default="all"
    )
    ap.add_argument("--patterns", nargs="+", default=["AAAAA", "PAAAA", "PAPAA", "PAPAP"])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--preset", default="tuned", choices=sorted(PRESETS))
    ap.add_argument(
        "--csv",
        type=Path,
        default=None,
        help="append the seeds section's rows to this timing history (see the docstring)",
    )
    args = ap.parse_args()
    if args.csv is not None:
        if args.section not in ("seeds", "all"):
            ap.error("--csv records the seeds section: use --section seeds or all")
        try:
            read_history(args.csv)  # fail before minutes of planning, not after
        except ValueError as e:
            ap.error(str(e))
    # Warm the numba cache so the first timed run does not include compilation.
    _warm()
    if args.section in ("seeds", "all"):
        rows = run_seeds(args.patterns, args.seeds, args.preset, first=args.first_seed)
        if args.csv is not None:
            append_history(args.csv, rows, args.preset, args.first_seed, args.seeds)
    if args.section in ("jointspace", "all"):
        run_jointspace()
    if args.section in ("invariance", "all"):
        run_invariance()


def _warm():
    try:
        plan_swingup(models.make_pendulum_plant("PAAAA"), PlannerConfig(depth_limit=2))
    except NoPathFoundError:
        pass


if __name__ == "__main__":
    main()
