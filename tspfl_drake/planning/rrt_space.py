"""The task space of the RRT (:mod:`tspfl_drake.planning.rrt`): where it samples, where the goal
bias aims, how it measures distance, and the compiled nearest-node and extension choices.

The defaults are the swing-up's (COM angle, distance and their rates; see :func:`task_box`);
any other problem's box comes from ``SearchConfig.rrt_sample_low/high`` and
``rrt_goal_low/high``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tspfl_drake.planning.config import SearchConfig
from tspfl_drake.planning.problem import PlanningProblem


@dataclass
class TaskBox:
    """Where the RRT samples, what the goal bias aims at and how it measures distance.

    Arrays of one value per task-state coordinate: the sample box ``low``..``high``, the goal
    box ``goal_low``..``goal_high``, the metric ``weights`` and which coordinates are angles
    (``periodic``: differences wrapped to (-π, π]).
    """

    low: np.ndarray
    high: np.ndarray
    goal_low: np.ndarray
    goal_high: np.ndarray
    weights: np.ndarray
    periodic: np.ndarray

    def diff(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """a - b, angles wrapped (broadcasting over leading axes)."""
        d = a - b
        return np.where(self.periodic, (d + math.pi) % (2.0 * math.pi) - math.pi, d)


def task_box(problem: PlanningProblem, kernel, config: SearchConfig) -> TaskBox:
    """The sample box, goal box and metric of ``config`` (its ``rrt_*`` fields) or, where they
    are empty, the problem's defaults.

    The defaults exist for the swing-up's COM task state [angle from up, distance, their
    rates] (a problem with ``r_max`` and the swing-up's goal settings): the angle over the
    whole circle; the distance from half the straight chain's to all of it (a chain folded
    further is no use on the way up); the angle rate within ±1.5 ω, ω = √(2 ΔE / I) the rate
    at which the straight chain passes the bottom after falling from upright (ΔE the energy
    from hanging to upright, I its inertia about the pivot): every swing-up's swings stay
    below it; the distance rate within ±ω r_max / 2. The goal box is the goal's angle and
    distance window with the sample box's rates (the paper's goal does not bound them). The
    default weights scale every coordinate by the range of the sample box, so each
    counts alike in the nearest-node metric and in the Voronoi bias that spreads the tree.
    """
    q0, v0 = (np.asarray(a, dtype=float).reshape(1, -1) for a in problem.start())
    ts0 = problem.task_state(kernel, q0, v0)
    if ts0 is None:
        raise ValueError(
            f"SearchConfig.algorithm 'rrt' samples the task state, but {type(problem).__name__} "
            "defines no task_state"
        )
    k = ts0.shape[1]
    names = tuple(problem.task_state_names)
    periodic = np.array(["angle" in s and "(rad)" in s for s in names] + [False] * k)[:k]
    boxes = {}
    for low, high in (("rrt_sample_low", "rrt_sample_high"), ("rrt_goal_low", "rrt_goal_high")):
        lo, hi = getattr(config, low), getattr(config, high)
        if lo and len(lo) != k:
            raise ValueError(
                f"SearchConfig.{low} has {len(lo)} entries, but the task state of "
                f"{type(problem).__name__} has {k} ({names})"
            )
        boxes[low] = (np.asarray(lo, float), np.asarray(hi, float)) if lo else None
    if None in boxes.values():
        default = _swingup_boxes(problem, kernel, k)
        if default is None:
            raise ValueError(
                "SearchConfig.rrt_sample_low/high and rrt_goal_low/high are needed: "
                f"{type(problem).__name__} has no default task-space box for the RRT"
            )
        for key, box in zip(boxes, default):
            boxes[key] = boxes[key] if boxes[key] is not None else box
    (low, high), (goal_low, goal_high) = boxes.values()
    if config.rrt_weights:
        if len(config.rrt_weights) != k:
            raise ValueError(
                f"SearchConfig.rrt_weights has {len(config.rrt_weights)} entries, but the task "
                f"state of {type(problem).__name__} has {k} ({names})"
            )
        weights = np.asarray(config.rrt_weights, dtype=float)
    else:
        span = high - low
        weights = np.where(span > 0, 1.0 / np.where(span > 0, span, 1.0), 0.0)
    return TaskBox(low, high, goal_low, goal_high, weights, periodic)


def _swingup_boxes(problem, kernel, k):
    """The swing-up's default sample and goal boxes (see :func:`task_box`), or None."""
    goal = getattr(problem, "config", None)
    if k != 4 or not hasattr(problem, "r_max") or not hasattr(goal, "goal_angle_tol"):
        return None
    r_max = float(problem.r_max)
    hinge = int(getattr(problem, "hinge", 0))
    inertia = float(kernel.mass_matrix(np.zeros((1, kernel.n)))[0, hinge, hinge])
    omega = math.sqrt(2.0 * float(problem.energy_span) / inertia)
    high = np.array([math.pi, r_max, 1.5 * omega, 0.5 * omega * r_max])
    low = np.array([-math.pi, 0.5 * r_max, -high[2], -high[3]])
    tol = goal.goal_angle_tol
    goal_high = np.array([tol, r_max, high[2], high[3]])
    goal_low = np.array([-tol, goal.goal_distance_fraction * r_max, low[2], low[3]])
    return (low, high), (goal_low, goal_high)


# -- compiled helpers (numba, cached on disk): loops over samples x nodes without temporaries --


@njit(cache=True, inline="always")
def _term(a, b, weight, periodic) -> float:
    """One coordinate's share of the squared metric (an angle's difference wrapped; the
    arguments are within a turn of each other)."""
    d = a - b
    if periodic:
        if d > math.pi:
            d -= 2.0 * math.pi
        elif d < -math.pi:
            d += 2.0 * math.pi
    return (weight * d) ** 2


@njit(cache=True)
def k_nearest(samples, ts, live, weights, periodic, K):
    """For each sample the K live rows of ``ts`` nearest it, nearest first; a tie goes to the
    lower index, so the result depends on nothing but the inputs."""
    S, N, k = samples.shape[0], ts.shape[0], samples.shape[1]
    # |difference| folded into half a turn for an angle; an infinite period leaves it as is.
    period = np.where(periodic, 2.0 * math.pi, np.inf)
    out = np.full((S, K), -1, dtype=np.int64)
    best = np.empty(K)
    for s in range(S):
        m, bound = 0, np.inf
        for i in range(N):
            d = 0.0
            for j in range(k):
                e = abs(samples[s, j] - ts[i, j])
                e = min(e, period[j] - e) * weights[j]
                d += e * e
            if d >= bound or not live[i]:
                continue
            j = m if m < K else K - 1
            while j > 0 and best[j - 1] > d:
                best[j] = best[j - 1]
                out[s, j] = out[s, j - 1]
                j -= 1
            best[j] = d
            out[s, j] = i
            m = min(m + 1, K)
            if m == K:
                bound = best[K - 1]
    return out


@njit(cache=True)
def select_extensions(samples, cand, reach, open_, node_ts, w, per, guided):
    """Per sample the first candidate (in order) with an open action whose reachable point
    ``reach[s, c, a]`` is nearer the sample than the candidate (``guided``; else any open
    action), and that action (the nearest; ties to the lower index); -1, -1 if none."""
    S, K, A = open_.shape
    k = samples.shape[1]
    node = np.full(S, -1, dtype=np.int64)
    act = np.full(S, -1, dtype=np.int64)
    for s in range(S):
        for c in range(K):
            if cand[s, c] < 0:
                break
            best, arg = np.inf, -1
            for a in range(A):
                if not open_[s, c, a]:
                    continue
                d = 0.0
                for j in range(k):
                    d += _term(samples[s, j], reach[s, c, a, j], w[j], per[j])
                if d < best:
                    best, arg = d, a
            if arg < 0:
                continue
            if guided:
                d = 0.0
                for j in range(k):
                    d += _term(samples[s, j], node_ts[s, c, j], w[j], per[j])
                if not best < d:
                    continue
            node[s], act[s] = cand[s, c], arg
            break
    return node, act
