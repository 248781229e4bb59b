"""A kinodynamic RRT in the task space: the paper's next step (Sec. VII-A), beside Algorithm 1 + 2.

The tree grows from ``problem.start()`` toward random samples of the problem's task state
(:meth:`~tspfl_drake.planning.problem.PlanningProblem.task_state`; for the swing-up the COM
angle, the COM distance and their rates), with a bias toward the goal region. A sample picks
its nearest node by a weighted task-space metric; with reachability guidance (RG-RRT,
Shkolnik, Walter and Tedrake 2009) only a node whose reachable set lies closer to the sample
than the node itself may extend toward it, so the tree does not pile up against the torque
limits. A node's reachable set is its children under the discrete TS-PFL actions (the tree's
action grid) within the torque limits, either simulated (Shkolnik's exact set, the default) or
predicted (a second-order Taylor step of the forward dynamics per action with the node's
torque, cheap: only the chosen extension is simulated). The prediction is a truncation of the
step, not of the set: at the presets' Δt = 0.15 s its error is up to about 30 % of how far
the children move in the task state (measured on PAAAA: about 6 % in the COM angle, 14 % in
the distance, 25-30 % in their rates), shrinking as Δt³ (about 1 % at Δt = 0.05 s).
The extension is the action whose child gets closest to the sample, simulated for Δt with its
torque held (Algorithm 1, lines 6-9: the same torque and joint limit tests), possibly for
several steps. Every extension of a batch of samples goes to the rollout in one call.

A child that passes ``problem.assess`` (or a goal test between nodes,
``SearchConfig.goal_substeps``) ends the search; with ``refine_substeps`` its path is
re-integrated accurately first (:func:`~tspfl_drake.planning.paths.refine`) and a path that
then misses the goal, or with ``growth_max`` amplifies a start-state error more than that
(:func:`~tspfl_drake.planning.paths.robust`), is dropped and the search goes on. Every random
choice comes from ``default_rng(config.seed)`` and every array operation is row-wise, so a
seed gives the same plan on any machine load and any thread count.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning.config import SearchConfig
from tspfl_drake.planning.paths import goal_between_nodes, robust, without_diverged
from tspfl_drake.planning.problem import PlanningProblem, SearchResult
from tspfl_drake.planning.rollout import KernelRollout, RolloutModel
from tspfl_drake.planning.rrt_space import TaskBox, k_nearest, select_extensions, task_box

#: Consecutive iterations without a new node after which the tree counts as stuck.
STALL_ITERATIONS = 200


class _Tree:
    """The RRT's nodes in growing arrays: state, task state, parent, action, torque, depth,
    which actions are still open (within the torque limits, not yet taken), and the reachable
    set ``reach`` (the task state after each action, simulated or predicted)."""

    def __init__(self, n, nu, k, A):
        self.size, self.cap = 0, 1024
        self.shapes = dict(
            q=(n,), v=(n,), ts=(k,), parent=(), action=(), u=(nu,), depth=(), open=(A,)
        )
        self.shapes.update(reach=(A, k))
        ints = ("parent", "action", "depth")
        self.a = {
            key: np.zeros(
                (self.cap, *shape),
                dtype=bool if key == "open" else np.int64 if key in ints else float,
            )
            for key, shape in self.shapes.items()
        }

    def add(self, **rows) -> np.ndarray:
        m = len(rows["q"])
        while self.size + m > self.cap:
            self.cap *= 2
            for key, arr in self.a.items():
                grown = np.zeros((self.cap, *arr.shape[1:]), dtype=arr.dtype)
                grown[: self.size] = arr[: self.size]
                self.a[key] = grown
        idx = np.arange(self.size, self.size + m)
        for key, val in rows.items():
            self.a[key][idx] = val
        self.size += m
        return idx

    def __getitem__(self, key):
        return self.a[key][: self.size]


def rrt_plan(
    plant,
    problem: PlanningProblem,
    config: SearchConfig,
    *,
    rollout: RolloutModel | None = None,
    actions: np.ndarray | None = None,
    progress: Callable[[int, dict], None] | None = None,
) -> SearchResult:
    """The task-space RRT from ``problem.start()`` to the first node passing ``problem``'s goal.

    The contract is :func:`~tspfl_drake.planning.search.plan`'s; ``progress`` is called after
    every batch of samples with ``(iteration, stats)``. ``stats`` holds the tree's keys where
    they mean the same (``nodes_simulated`` = children simulated, also to compute simulated
    reachable sets; ``rejected_torque`` = (node, action) pairs beyond the torque limits;
    ``rejected_joint_limit``; ``wall_s``; the problem's own, e.g. ``best_metric_cost``) and
    ``depth_reached`` = the found path's length in steps, or on failure the deepest node's;
    besides them ``iterations`` (batches of samples), ``tree_nodes`` and ``samples_dropped``
    (samples no candidate node could get closer to).

    Raises:
      NoPathFoundError: with diagnostics in ``.stats`` when the tree is full
        (``rrt_max_tree``), the node budget ``max_nodes`` is spent, or the tree stops growing.
      ValueError: the problem has no task state, or a task box of the wrong size.
    """
    config.validate()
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
    if actions is None:
        p = getattr(rollout, "p", 2)
        spans = problem.action_spans(p)
        V = config.actions(p, spans)
    else:
        V = np.asarray(actions, dtype=float)
    spans = np.max(np.abs(V), axis=0)
    limits = rollout.effort_limits * config.torque_limit_scale
    box = task_box(problem, kern, config)
    stats = dict(
        nodes_simulated=0,
        rejected_torque=0,
        rejected_joint_limit=0,
        depth_reached=0,
        iterations=0,
        tree_nodes=0,
        samples_dropped=0,
        dedup_dropped=0,
        growth_rejected=0,  # goal paths over growth_max (planning.paths)
        **problem.initial_stats(),
    )
    grow = _Grower(rollout, kern, problem, config, V, spans, limits, box, stats)
    q0, v0 = (np.asarray(a, dtype=float).reshape(1, -1) for a in problem.start())
    grow.add(q0, v0, np.array([-1]), np.array([-1]), np.zeros((1, len(limits))))
    stall = 0
    while True:
        stats["iterations"] += 1
        samples = _draw(rng, box, config)
        before = grow.tree.size
        found = grow.extend(samples)
        stats["tree_nodes"] = grow.tree.size
        stats["depth_reached"] = int(grow.tree["depth"].max())
        stats["wall_s"] = time.perf_counter() - t0
        if found is not None:
            found.stats = {**stats, **found.stats, "depth_reached": len(found.u)}
            found.stats["wall_s"] = time.perf_counter() - t0
            if progress:
                progress(stats["iterations"], found.stats)
            return found
        if progress:
            progress(stats["iterations"], stats)
        stall = 0 if grow.tree.size > before else stall + 1
        why = None
        if grow.tree.size >= config.rrt_max_tree:
            why = f"the tree is full ({grow.tree.size} nodes, rrt_max_tree {config.rrt_max_tree})"
        elif config.max_nodes and stats["nodes_simulated"] > config.max_nodes:
            why = f"within the node budget {config.max_nodes}"
        elif not grow.tree["open"].any():
            why = "every node's actions are taken or beyond the limits"
        elif stall >= STALL_ITERATIONS:
            why = f"the tree stopped growing ({stall} batches of samples added no node)"
        if why:
            summary = problem.failure_summary(stats)
            raise NoPathFoundError(
                f"no path found by the RRT: {why}" + (f"; {summary}" if summary else ""), stats
            )


def _draw(rng, box: TaskBox, config: SearchConfig) -> np.ndarray:
    """A batch of task-state samples: a ``rrt_goal_bias`` share from the goal box."""
    S, k = config.rrt_batch, len(box.low)
    to_goal = rng.random(S) < config.rrt_goal_bias
    unit = rng.random((S, k))
    lo = np.where(to_goal[:, None], box.goal_low, box.low)
    hi = np.where(to_goal[:, None], box.goal_high, box.high)
    return lo + unit * (hi - lo)


class _Grower:
    """The tree and the steps that grow it (reachable sets, selection, extension, goal)."""

    def __init__(self, rollout, kern, problem, config, V, spans, limits, box, stats):
        self.rollout, self.kern, self.problem, self.config = rollout, kern, problem, config
        self.V, self.spans, self.limits, self.box, self.stats = V, spans, limits, box, stats
        self.simulated = config.rrt_reach == "simulated"
        self.tree = _Tree(kern.n, len(limits), len(box.low), len(V))
        self.cells: set[bytes] = set()

    # -- reachable sets ---------------------------------------------------------------------

    def _torques(self, q, v, V):
        ref = self.problem.q2dd_ref(q, v)
        if ref is None:
            return self.rollout.torques(q, v, V)[0]
        return self.rollout.torques(q, v, V, q2dd_ref=ref)[0]

    def add(self, q, v, parent, action, u) -> np.ndarray:
        """Adds nodes with their reachable sets; returns their indices."""
        cfg, tree = self.config, self.tree
        tau = self._torques(q, v, self.V)  # (m, A, nu)
        within = np.all(np.abs(tau) < self.limits, axis=2)
        self.stats["rejected_torque"] += int(within.size - within.sum())
        depth = np.where(parent >= 0, tree.a["depth"][np.maximum(parent, 0)] + 1, 0)
        within &= (depth < cfg.depth_limit)[:, None]
        rows = dict(q=q, v=v, parent=parent, action=action, u=u, depth=depth)
        rows["ts"] = self.problem.task_state(self.kern, q, v)
        if self.simulated:
            rows["reach"], within = self._simulated_reach(q, v, tau, within)
        else:
            rows["reach"] = self._predicted_reach(q, v, tau, within)
        rows["open"] = within
        self.last_tau, self.last_first = tau, tree.size
        return tree.add(**rows)

    def _simulated_reach(self, q, v, tau, within):
        nodes, acts = np.nonzero(within)
        reach = np.zeros((len(q), len(self.V), len(self.box.low)))
        if len(nodes):
            qc, vc, ok = self._step(q[nodes], v[nodes], tau[nodes, acts])
            reach[nodes, acts] = self.problem.task_state(self.kern, qc, vc)
            within = within.copy()
            within[nodes[~ok], acts[~ok]] = False
        return reach, within

    def _predicted_reach(self, q, v, tau, within):
        """The task state after Δt under each open action, predicted by the Taylor step
        q + q̇Δt + q̈Δt²/2, q̇ + q̈Δt of the forward dynamics with the action's torque held
        (q̈ = M⁻¹(Bu − h) is affine in u: evaluated once per actuator at half its limit, so
        that no torque is clamped, and combined per action)."""
        m, n, nu = len(q), q.shape[1], len(self.limits)
        dt, probe = self.config.dt, 0.5 * self.limits
        qa = np.repeat(q, nu + 1, axis=0)
        va = np.repeat(v, nu + 1, axis=0)
        ua = np.tile(np.vstack([np.zeros(nu), np.diag(probe)]), (m, 1))
        acc = self.kern.forward_dynamics(qa, va, ua).reshape(m, nu + 1, n)
        free = acc[:, 0]
        gain = (acc[:, 1:] - free[:, None]) / probe[None, :, None]  # (m, nu, n)
        reach = np.zeros((m, len(self.V), len(self.box.low)))
        nodes, acts = np.nonzero(within)
        if len(nodes):
            qdd = free[nodes] + np.einsum("bi,bij->bj", tau[nodes, acts], gain[nodes])
            qt = q[nodes] + v[nodes] * dt + 0.5 * dt * dt * qdd
            reach[nodes, acts] = self.problem.task_state(self.kern, qt, v[nodes] + dt * qdd)
        return reach

    def reach(self, nodes) -> np.ndarray:
        """The reachable set (len(nodes), A, k) of ``nodes``, in the task state."""
        return self.tree["reach"][nodes]

    # -- selection --------------------------------------------------------------------------

    def _nearest(self, samples) -> np.ndarray:
        """The ``rrt_candidates`` nodes with an open action nearest each sample, nearest
        first, ties to the older node (S, K); -1 where there are fewer."""
        tree, box = self.tree, self.box
        return k_nearest(
            samples,
            tree["ts"],
            tree["open"].any(axis=1),
            box.weights,
            box.periodic,
            self.config.rrt_candidates,
        )

    def select(self, samples, cand, guided) -> tuple[np.ndarray, np.ndarray]:
        """Per sample the (node, action) that extends toward it, or (-1, -1): among the
        candidate nodes ``cand`` (S, K; nearest first) the first whose best open action's
        reachable point is closer to the sample than the node (``guided``, RG-RRT), else the
        first with an open action."""
        tree = self.tree
        c = np.where(cand >= 0, cand, 0)
        return select_extensions(
            samples,
            cand,
            tree["reach"][c],
            tree["open"][c],
            tree["ts"][c],
            self.box.weights,
            self.box.periodic,
            guided,
        )

    # -- extension --------------------------------------------------------------------------

    def _step(self, q, v, u):
        qc, vc, ok = self.rollout.step(q, v, u)
        qc, vc, ok = without_diverged(qc, vc, ok)
        self.stats["nodes_simulated"] += len(q)
        extra = self.problem.admissible(self.kern, q, v, u, qc, vc)
        if extra is not None:
            ok = ok & extra
        self.stats["rejected_joint_limit"] += int(len(ok) - ok.sum())
        return qc, vc, ok

    def extend(self, samples) -> SearchResult | None:
        """Grows the tree toward a batch of samples; returns a found path, or None. The goal
        tests run once, on every node the batch added (fewer, larger kernel calls)."""
        tree, cfg = self.tree, self.config
        node, act = self.select(samples, self._nearest(samples), cfg.rrt_reach != "none")
        self.stats["samples_dropped"] += int((node < 0).sum())
        owner = np.flatnonzero(node >= 0)
        node, act = node[owner], act[owner]
        added = []
        for step in range(cfg.rrt_extend_steps):
            if step > 0:  # the samples still extending, each from the node it just added,
                # while that gets closer to it
                node, act = self.select(samples[owner], node[:, None], True)
                owner, node, act = owner[node >= 0], node[node >= 0], act[node >= 0]
            # One extension per (node, action): the first sample asking for it owns it.
            _, first = np.unique(node * len(self.V) + act, return_index=True)
            first.sort()
            owner, node, act = owner[first], node[first], act[first]
            if len(node) == 0:
                break
            tree["open"][node, act] = False
            q, v = tree["q"][node], tree["v"][node]
            if step == 0:
                u = self._torques(q, v, self.V)[np.arange(len(node)), act]
            else:  # nodes of the previous step: their torques are at hand
                u = self.last_tau[node - self.last_first, act]
            qc, vc, ok = self._step(q, v, u)
            keep = ok & self._new_cells(qc, vc, ok)
            owner, node, act, u, qc, vc = (a[keep] for a in (owner, node, act, u, qc, vc))
            if len(node) == 0:
                break
            node = self.add(qc, vc, node, act, u)
            added.append(node)
        return self._goal(np.concatenate(added)) if added else None

    def _new_cells(self, qc, vc, ok) -> np.ndarray:
        """Mask of the children whose state cell (``dedup_resolution``) is new to the tree."""
        res = self.config.dedup_resolution
        if res <= 0:
            return np.ones(len(qc), dtype=bool)
        cells = np.round(np.hstack([qc, vc]) / res).astype(np.int64)
        fresh = np.zeros(len(qc), dtype=bool)
        for i in np.flatnonzero(ok):
            key = cells[i].tobytes()
            if key not in self.cells:
                self.cells.add(key)
                fresh[i] = True
        self.stats["dedup_dropped"] += int(ok.sum() - fresh.sum())
        return fresh

    # -- goal -------------------------------------------------------------------------------

    def _goal(self, new) -> SearchResult | None:
        """The first new node (or crossing between a new node and its parent) that passes the
        goal, with its path refined; None if there is none (or none survives refinement)."""
        tree, problem, cfg = self.tree, self.problem, self.config
        q, v = tree["q"][new], tree["v"][new]
        goal, info = problem.assess(self.kern, q, v)
        problem.record(self.stats, info)
        problem.metric(q, v, info, self.stats)
        hits = [(int(new[i]), None, None) for i in np.flatnonzero(goal)]
        if not hits and cfg.goal_substeps > 0:
            par = tree["parent"][new]
            level = dict(
                parent=np.arange(len(new)),
                action=tree["action"][new],
                u=tree["u"][new],
                q=q,
                v=v,
            )
            parents = dict(q=tree["q"][par], v=tree["v"][par])
            near = problem.near_goal_interval(self.kern, parents, level, info)
            for one, last in goal_between_nodes(self.kern, problem, cfg, parents, level, near):
                i = int(one["parent"][0])
                hits.append((int(par[i]), (int(new[i]), one), last))
        for at, crossing, last in hits:
            found = robust(self.kern, problem, self._path(at, crossing, last), cfg, self.stats)
            if found is not None:
                return found
        return None

    def _path(self, at, crossing, last) -> SearchResult:
        """The path root → ``at`` (then, for a crossing, the partial step to the hit)."""
        tree = self.tree
        chain = []
        i = at
        while i >= 0:
            chain.append(i)
            i = int(tree["parent"][i])
        chain.reverse()
        x = [np.concatenate([tree["q"][i], tree["v"][i]]) for i in chain]
        steps = chain[1:]
        u = [tree["u"][i] for i in steps]
        acts = [int(tree["action"][i]) for i in steps]
        durations = [self.config.dt] * len(steps)
        if crossing is not None:
            child, one = crossing
            x.append(np.concatenate([one["q"][0], one["v"][0]]))
            u.append(tree["u"][child])
            acts.append(int(tree["action"][child]))
            durations.append(last)
        return SearchResult(
            success=True,
            x=np.array(x),
            u=np.array(u),
            v=self.V[np.array(acts, dtype=int)],
            dt=self.config.dt,
            stats={},
            durations=np.array(durations),
        )
