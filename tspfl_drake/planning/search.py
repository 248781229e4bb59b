"""Task-space planning: Algorithm 1 (simple planning) with Algorithm 2 (probabilistic pruning).

The search runs over a discrete set of task-space accelerations v (N values per task
dimension; p = 2 for the COM angle + distance template, so N^p = 121 actions). Every node is
expanded by every action: TS-PFL maps the action to torques in the full robot (line 6), torques
beyond the limit are rejected (line 7), the survivors are simulated for Δt (line 8) and kept if
no joint limit is violated (line 9). When a depth has more than B leaves, Algorithm 2 keeps B of
them, sampled with a bias toward a metric H (0 = furthest, 1 = closest to the goal):
sort by (α H/2 + (1 − α)) · rand and keep the best. The search stops at the first depth where
a leaf satisfies the goal test.

Dynamics come from a :class:`~tspfl_drake.planning.rollout.RolloutModel`; what is planned comes
from a :class:`~tspfl_drake.planning.problem.PlanningProblem`. The improvements beyond the paper
(de-duplication, goal tests between nodes, accurate re-integration, diversity pruning) are
switched by :class:`~tspfl_drake.planning.config.SearchConfig` fields, all off by default.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import rrt  # SearchConfig.algorithm "rrt"
from tspfl_drake.planning.cells import first_in_order, first_of_each, labels
from tspfl_drake.planning.config import SearchConfig
from tspfl_drake.planning.paths import first_robust, goal_between_nodes, without_diverged
from tspfl_drake.planning.problem import PlanningProblem, SearchResult
from tspfl_drake.planning.rollout import KernelRollout, RolloutModel

#: Children evaluated per chunk: bounds the (nodes x actions x actuators) torque array.
CHILD_CHUNK = 1 << 18


def _expand(rollout, kernel, problem, config, q, v, V, limits, stats, depth, t0):
    """Lines 4-15 of Algorithm 1 for one depth: every node under every action.

    Returns the (node, action) pairs within the torque limits, their torques, the simulated
    children and the validity flags (joint limits, and the problem's own constraints). Works in
    chunks of nodes so memory stays bounded when the action set is large (the joint-space
    comparison has 11^4 actions).
    """
    chunk = max(1, CHILD_CHUNK // max(1, len(V)))
    out = []
    for s0 in range(0, len(q), chunk):
        qs, vs = q[s0 : s0 + chunk], v[s0 : s0 + chunk]
        ref = problem.q2dd_ref(qs, vs)
        if ref is None:
            tau, _sigma = rollout.torques(qs, vs, V)  # line 6: (nodes, A, nu)
        else:
            tau, _sigma = rollout.torques(qs, vs, V, q2dd_ref=ref)
        within = _within_limits(tau, limits)  # line 7
        stats["rejected_torque"] += int(within.size - within.sum())
        nodes, acts = np.nonzero(within)
        u_child = tau[nodes, acts]
        qn, vn = qs[nodes], vs[nodes]  # each child's parent state
        if config.torque_mode == "hold":  # line 8: torque held over Δt
            qc, vc, ok = rollout.step(qn, vn, u_child)
        else:  # TS-PFL re-evaluated at every stage, v held
            qc, vc, ok, ratio = rollout.step_pfl(qn, vn, V[acts])
            ok = ok & (ratio < 1.0)
        qc, vc, ok = without_diverged(qc, vc, ok)
        stats["nodes_simulated"] += len(nodes)
        stats["rejected_joint_limit"] += int(len(ok) - ok.sum())  # line 9
        extra = problem.admissible(kernel, qn, vn, u_child, qc, vc)
        if extra is not None:
            stats["rejected_constraint"] = stats.get("rejected_constraint", 0) + int(
                (ok & ~extra).sum()
            )
            ok = ok & extra
        out.append((nodes + s0, acts, u_child, qc, vc, ok))
        if config.max_nodes and stats["nodes_simulated"] > config.max_nodes:
            stats["depth_reached"] = depth
            stats["wall_s"] = time.perf_counter() - t0
            raise NoPathFoundError(
                f"no path found within the node budget {config.max_nodes}: "
                f"{problem.failure_summary(stats)}",
                stats,
            )
    if sum(len(o[0]) for o in out) == 0:
        stats["depth_reached"] = depth
        raise NoPathFoundError(
            f"no path found: every child at depth {depth} exceeds the torque limits"
            + _summary(problem, stats),
            stats,
        )
    if len(out) == 1:  # one chunk (the rule): its arrays as they are, not copies
        return out[0]
    return tuple(np.concatenate([o[i] for o in out]) for i in range(6))


def plan(
    plant,
    problem: PlanningProblem,
    config: SearchConfig,
    *,
    rollout: RolloutModel | None = None,
    actions: np.ndarray | None = None,
    progress: Callable[[int, dict], None] | None = None,
) -> SearchResult:
    """Algorithm 1 + 2 from ``problem.start()`` to the first node passing ``problem``'s goal.

    Args:
      plant: the finalized (continuous) planar-chain plant the rollout is built from.
      problem: start, goal, metric and constraints (see :class:`PlanningProblem`).
      config: planner settings (validated here; ``pattern`` and the goal fields are only read
        by :class:`~tspfl_drake.planning.swingup.ChainProblem`).
      rollout, actions, progress: as in :func:`~tspfl_drake.planning.swingup.plan_swingup`.
    Raises:
      NoPathFoundError: with diagnostics in ``.stats`` if the depth limit is reached or every
        child is rejected (torque limits, joint limits or the problem's constraints).

    ``config.algorithm`` "rrt" hands the search to :func:`~tspfl_drake.planning.rrt.rrt_plan`.
    """
    config.validate()
    if config.algorithm == "rrt":
        return rrt.rrt_plan(
            plant, problem, config, rollout=rollout, actions=actions, progress=progress
        )
    t0 = time.perf_counter()
    rollout = rollout or KernelRollout(
        plant, dt=config.dt, substeps=config.substeps, sigma_threshold=config.sigma_threshold
    )
    kern = (
        rollout.kernel
        if hasattr(rollout, "kernel")
        else KernelRollout(plant, dt=config.dt, substeps=1).kernel
    )
    rng = np.random.default_rng(config.seed)
    if actions is None:  # the task's own grid: N^p commands, B = K N^p leaves
        p = getattr(rollout, "p", 2)
        V = config.actions(p, problem.action_spans(p))
        B = config.leaves_for(V.shape[1])
    else:  # commands of the caller's (e.g. joint space), with the task-space tree's width
        V = np.asarray(actions, dtype=float)
        B = config.leaves
    limits = rollout.effort_limits * config.torque_limit_scale

    q0, v0 = problem.start()
    q = np.asarray(q0, dtype=float).reshape(1, -1)
    v = np.asarray(v0, dtype=float).reshape(1, -1)
    if config.diversity_resolution:
        # A bad setting fails before the search.
        _cells(problem, kern, dict(q=q, v=v), config, problem.assess(kern, q, v)[1])
    # Tree, one level per depth: parent index into the previous level, action, torque, state.
    levels = [
        dict(parent=np.array([-1]), action=np.array([-1]), u=np.zeros((1, len(limits))), q=q, v=v)
    ]
    stats = dict(
        nodes_simulated=0,
        rejected_torque=0,
        rejected_joint_limit=0,
        depth_reached=0,
        leaves_per_depth=[],
        dedup_dropped=0,
        growth_rejected=0,  # goal paths over growth_max (planning.paths)
        **problem.initial_stats(),
    )
    for depth in range(1, config.depth_limit + 1):
        nodes, acts, u_child, qc, vc, ok = _expand(
            rollout, kern, problem, config, q, v, V, limits, stats, depth, t0
        )
        keep = np.flatnonzero(ok)  # line 9
        nodes, acts, u_child, qc, vc = nodes[keep], acts[keep], u_child[keep], qc[keep], vc[keep]
        stats["depth_reached"] = depth
        if len(keep) == 0:
            raise NoPathFoundError(
                f"no path found: every child at depth {depth} violates a joint limit"
                + (" or a constraint" if stats.get("rejected_constraint") else "")
                + _summary(problem, stats),
                stats,
            )
        if config.dedup_resolution > 0:
            cells = np.round(np.hstack([qc, vc]) / config.dedup_resolution).astype(np.int64)
            first = first_of_each(cells)
            stats["dedup_dropped"] += len(keep) - len(first)
            nodes, acts, u_child, qc, vc = (a[first] for a in (nodes, acts, u_child, qc, vc))
        goal, info = problem.assess(kern, qc, vc)
        problem.record(stats, info)
        level = dict(parent=nodes, action=acts, u=u_child, q=qc, v=vc)
        candidates = [(levels + [level], int(h), None) for h in np.flatnonzero(goal)]
        if not candidates and config.goal_substeps > 0 and config.torque_mode == "hold":
            candidates = [
                (levels + [one], 0, last)
                for one, last in goal_between_nodes(
                    kern,
                    problem,
                    config,
                    levels[-1],
                    level,
                    problem.near_goal_interval(kern, levels[-1], level, info),
                )
            ]
        if candidates:  # line 16: the first node that reaches the goal
            paths = []
            for lv, hit, last in candidates:
                paths.append(_extract(lv, hit, V, config.dt, stats))
                if last is not None:
                    paths[-1].durations[-1] = last
            found = paths[0]
            if config.torque_mode == "hold":  # refine and growth_max judge held torques
                found = first_robust(kern, problem, paths, config, stats)
            if found is not None:
                levels.append(level)
                stats["wall_s"] = time.perf_counter() - t0
                stats["leaves_per_depth"].append(int(len(qc)))
                # What the checks found about this path; their counters are the search's.
                extra = {
                    k: found.stats[k]
                    for k in ("refine_max_deviation", "path_growth")
                    if k in found.stats
                }
                found.stats = {**stats, **extra}
                if progress:
                    progress(depth, stats)
                return found
        H = problem.metric(qc, vc, info, stats)
        if len(qc) > B:  # line 22-23, Algorithm 2
            score = (config.alpha * (H / 2.0) + (1.0 - config.alpha)) * rng.random(len(qc))
            order = np.argsort(-score, kind="stable")
            if config.diversity_resolution:
                order = _one_per_cell_first(order, _cells(problem, kern, level, config, info))
            best = np.sort(order[:B])
            level = {k: a[best] for k, a in level.items()}
        if config.leaf_substeps > 0:  # torque_mode "hold" (validated)
            level = _reintegrate(kern, problem, config, levels[-1], level, stats, depth)
        levels.append(level)
        q, v = level["q"], level["v"]
        stats["leaves_per_depth"].append(int(len(q)))
        if progress:
            progress(depth, stats)
    stats["wall_s"] = time.perf_counter() - t0
    raise NoPathFoundError(
        f"no path found within the depth limit {config.depth_limit}: "
        f"{problem.failure_summary(stats)}",
        stats,
    )


def _within_limits(tau, limits) -> np.ndarray:
    """``np.all(np.abs(tau) < limits, axis=2)`` for torques (nodes, actions, actuators), one
    actuator at a time: numpy's reduction over a last axis of one to a few entries costs many
    times these comparisons, and this runs on every child of every depth."""
    within = np.abs(tau[..., 0]) < limits[0]
    for j in range(1, tau.shape[2]):
        within &= np.abs(tau[..., j]) < limits[j]
    return within


def _reintegrate(kernel, problem, config, parents, level, stats, depth):
    """The kept leaves re-integrated from their parents (SearchConfig.leaf_substeps)."""
    par = level["parent"]
    qp, vp = parents["q"][par], parents["v"][par]
    q, v, ok = without_diverged(
        *kernel.integrate(qp, vp, level["u"], config.dt, config.leaf_substeps)
    )
    extra = problem.admissible(kernel, qp, vp, level["u"], q, v)
    if extra is not None:
        ok = ok & extra
    stats["leaf_reintegration_dropped"] = stats.get("leaf_reintegration_dropped", 0) + int(
        len(ok) - ok.sum()
    )
    stats["leaf_reintegration_max_change"] = max(
        stats.get("leaf_reintegration_max_change", 0.0),
        float(np.max(np.abs(q - level["q"]), initial=0.0)),
    )
    if not ok.any():
        stats["depth_reached"] = depth
        raise NoPathFoundError(
            f"no path found: every kept leaf at depth {depth} breaks a joint limit or constraint "
            f"when re-integrated accurately{_summary(problem, stats)}",
            stats,
        )
    keep = np.flatnonzero(ok)
    out = {k: a[keep] for k, a in level.items()}
    out["q"], out["v"] = q[keep], v[keep]
    return out


def _summary(problem, stats) -> str:
    """``"; "`` + the problem's account of how close the search came, if it gives one."""
    text = problem.failure_summary(stats)
    return f"; {text}" if text else ""


def _cells(problem, kernel, level, config, info) -> np.ndarray:
    """Cell index per child of ``level`` (``info``: the problem's assessment of it) on the
    problem's task-state grid."""
    ts = problem.task_state_of(kernel, level["q"], level["v"], info)
    if ts is None:
        raise ValueError(
            f"SearchConfig.diversity_resolution is set but {type(problem).__name__} defines no "
            "task_state to bin children by"
        )
    res = np.asarray(config.diversity_resolution, dtype=float)
    if ts.shape[1] != len(res):
        raise ValueError(
            f"SearchConfig.diversity_resolution has {len(res)} entries, but the task state of "
            f"{type(problem).__name__} has {ts.shape[1]} ({problem.task_state_names})"
        )
    return labels(np.floor(ts / res).astype(np.int64))


def _one_per_cell_first(order: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """``order`` (children, best first) with every child but the best of its cell moved behind
    all the cells' best ones (keeping score order within both groups); ``cell``: each
    child's cell, any integer label."""
    lead = first_in_order(order, cell)
    return np.concatenate([order[lead], order[~lead]])


def _extract(levels, hit, V, dt, stats) -> SearchResult:
    xs, us, vs = [], [], []
    idx = hit
    for level in reversed(levels[1:]):
        xs.append(np.concatenate([level["q"][idx], level["v"][idx]]))
        us.append(level["u"][idx])
        vs.append(V[level["action"][idx]])
        idx = int(level["parent"][idx])
    root = levels[0]
    xs.append(np.concatenate([root["q"][0], root["v"][0]]))
    return SearchResult(
        success=True,
        x=np.array(xs[::-1]),
        u=np.array(us[::-1]),
        v=np.array(vs[::-1]),
        dt=dt,
        stats=stats,
    )
