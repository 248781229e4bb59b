"""What the search plans for: the :class:`PlanningProblem` interface and the found path.

A problem gives the search its start state, goal test, Algorithm 2's metric, constraints beyond
the joint limits and an optional null-space reference (Theorem 2); the search
(:func:`tspfl_drake.planning.search.plan`) only sees arrays.
:class:`~tspfl_drake.planning.swingup.ChainProblem` is the pendulum swing-up of Sec. VI,
:mod:`tspfl_drake.rear_up` LittleDog's rear-up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SearchResult:
    """A found path: per-knot states, held torques and the task commands that produced them."""

    success: bool
    x: np.ndarray  # (K+1, 2n) knot states
    u: np.ndarray  # (K, nu) torque over [t_k, t_k+1) ("hold"), or the knot torque ("pfl")
    v: np.ndarray  # (K, p) task commands
    dt: float
    stats: dict = field(default_factory=dict)
    durations: np.ndarray | None = None  # (K,) interval lengths; all dt but maybe the last

    def __post_init__(self):
        if self.durations is None:
            self.durations = np.full(len(self.u), self.dt)


class PlanningProblem:
    """What :func:`~tspfl_drake.planning.search.plan` searches for; subclass it (see
    :class:`~tspfl_drake.planning.swingup.ChainProblem`).

    Every method works on batches: ``q``, ``v`` of shape (B, n) in the plant's velocity order,
    ``kernel`` the rollout's :class:`~tspfl_drake.dynamics.PlanarChainKernel`. ``assess``
    returns ``(goal, info)``: the goal mask (B,) and whatever the other methods need about the
    batch.
    """

    def start(self) -> tuple[np.ndarray, np.ndarray]:
        """The root state (q0, v0), each of shape (n,)."""
        raise NotImplementedError

    def initial_stats(self) -> dict:
        """Problem-specific entries of the search statistics (updated by the methods below)."""
        return {}

    def assess(self, kernel, q, v) -> tuple[np.ndarray, object]:
        raise NotImplementedError

    def record(self, stats: dict, info) -> None:
        """Updates the statistics with a new depth's children (before the goal is tested)."""

    def metric(self, q, v, info, stats: dict) -> np.ndarray:
        """Algorithm 2's H in [0, 1] per child (1 = closest to the goal)."""
        raise NotImplementedError

    #: Names of the columns of :meth:`task_state`.
    task_state_names: tuple[str, ...] = ()

    def task_state(self, kernel, q, v) -> np.ndarray | None:
        """The task-space state (B, k) that ``SearchConfig.diversity_resolution`` bins
        children by, or None (the problem does not support diversity pruning)."""
        return None

    def task_state_of(self, kernel, q, v, info, rows=slice(None)) -> np.ndarray | None:
        """:meth:`task_state` of the ``rows`` of children :meth:`assess` has just judged
        (``info`` is what it returned for the same ``q``, ``v``), for a problem whose
        assessment already computed the ingredients. The default is :meth:`task_state`."""
        return self.task_state(kernel, q[rows], v[rows])

    def near_goal(self, info) -> np.ndarray | None:
        """Mask of the children worth a goal test between nodes (``SearchConfig.goal_substeps``);
        None tests none."""
        return None

    def near_goal_interval(self, kernel, parents, level, info) -> np.ndarray | None:
        """:meth:`near_goal` with the children's intervals at hand (``parents["q"]``, ``["v"]``
        indexed by ``level["parent"]``; the children's ``level["q"]``, ``["v"]``), for a
        problem that can rule out a crossing from both ends of an interval. The default is
        :meth:`near_goal`."""
        return self.near_goal(info)

    def action_spans(self, p: int):
        """Half-ranges (p,) of the discrete task commands, or None for the config's
        (``angle_accel_max``, ``distance_accel_max``)."""
        return None

    def admissible(self, kernel, q, v, u, q_next, v_next) -> np.ndarray | None:
        """Constraints beyond the joint limits on an interval (parent state, held torque,
        child state); a mask (B,) of the children that keep them, or None (no constraints)."""
        return None

    def q2dd_ref(self, q, v) -> np.ndarray | None:
        """Null-space reference α q̈2_ref (B, l) of Theorem 2 per node, or None."""
        return None

    def failure_summary(self, stats: dict) -> str:
        """How close the search came, for :class:`NoPathFoundError` messages."""
        return ""
