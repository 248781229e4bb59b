"""The N-link pendulum swing-up (Sec. VI): its problem for the search, and the planner entry
points :func:`plan_swingup` and :func:`plan_swingup_with_restarts`.

Start: hanging straight down at rest. Goal: the wrapped COM angle from upright within
``goal_angle_tol`` and the COM distance at least ``goal_distance_fraction`` of the straight
chain's. Metric: the energy difference to the goal plus the straightness penalty (and the
optional COM-height term). Everything is read from the plant, nothing retyped.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from tspfl_drake.control.balance import upright_lqr
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning.config import PlannerConfig
from tspfl_drake.planning.problem import PlanningProblem, SearchResult
from tspfl_drake.planning.rollout import RolloutModel
from tspfl_drake.planning.search import plan
from tspfl_drake.robots.actuation import actuated_velocity_mask, joint_pattern, require_actuators
from tspfl_drake.robots.chain import chain_pivot
from tspfl_drake.values import is_int_like


class ChainProblem(PlanningProblem):
    """Goal test and metric of the N-link swing-up, from the plant (nothing retyped).

    Start: hanging straight down at rest. Goal: wrapped COM angle from upright within
    ``goal_angle_tol`` and COM distance at least ``goal_distance_fraction`` of the straight
    chain's. Metric: energy difference to the goal plus the straightness penalty.
    """

    def __init__(self, plant, config: PlannerConfig):
        ctx = plant.CreateDefaultContext()  # all angles zero: hanging straight down at rest
        self.n = plant.num_positions()
        self._plant, self._lqr = plant, None
        self._actuated = np.flatnonzero(actuated_velocity_mask(plant))
        pivot = chain_pivot(plant)
        # The straight chain's COM distance from the pivot is the same hanging and upright.
        self.r_max = float(np.linalg.norm(plant.CalcCenterOfMassPositionInWorld(ctx) - pivot))
        # Upright at rest lifts the COM by 2 r_max above its hanging height.
        lift = plant.CalcTotalMass(ctx) * np.linalg.norm(plant.gravity_field().gravity_vector())
        self.energy_goal = plant.CalcPotentialEnergy(ctx) + lift * 2.0 * self.r_max
        self.energy_span = lift * 2.0 * self.r_max + 1e-12  # goal minus start: normalizes cost
        self.config = config
        w = np.zeros(self.n)
        if self.n > 1:
            w[1:] = config.straight_weight * (self.n - np.arange(1, self.n)) / (self.n - 1)
        self.straight_weights = w

    def start(self):
        return np.zeros(self.n), np.zeros(self.n)

    def initial_stats(self):
        # upright_distance_fraction: the largest COM distance (over the straight chain's) of any
        # child inside the goal's angle window; below goal_distance_fraction = arrived folded.
        return dict(
            best_metric_cost=math.inf, min_angle_error=math.inf, upright_distance_fraction=0.0
        )

    def assess(self, kernel, q, v):
        energy, angle, r = _energy_and_com(kernel, q, v)
        goal = self.goal_reached(angle, r)
        if self.config.goal_rate_max > 0 and goal.any():
            hit = np.flatnonzero(goal)
            rate = np.abs(com_angular_rate(kernel, q[hit], v[hit]))
            goal[hit[rate > self.config.goal_rate_max]] = False
        if self.config.goal_lqr_cost_max > 0 and goal.any():
            hit = np.flatnonzero(goal)
            goal[hit[self.lqr_cost(q[hit], v[hit]) > self.config.goal_lqr_cost_max]] = False
        return goal, (energy, angle, r)

    def q2dd_ref(self, q, v):
        c = self.config
        if c.posture_kp <= 0 and c.posture_kd <= 0:
            return None
        a = self._actuated
        return -c.posture_kp * q[:, a] - c.posture_kd * v[:, a]

    def lqr_cost(self, q, v) -> np.ndarray:
        """Cost-to-go x̃ᵀ S x̃ of the upright LQR for a batch (angles wrapped)."""
        if self._lqr is None:
            self._lqr = upright_lqr(self._plant)
        e = np.hstack([q, v]) - self._lqr.x_star
        e[:, : self.n] = (e[:, : self.n] + math.pi) % (2 * math.pi) - math.pi
        return np.einsum("bi,ij,bj->b", e, self._lqr.S, e)

    def record(self, stats, info):
        _, angle, r = info
        stats["min_angle_error"] = min(stats["min_angle_error"], float(np.min(np.abs(angle))))
        up = np.abs(angle) <= self.config.goal_angle_tol
        if up.any():
            stats["upright_distance_fraction"] = max(
                stats["upright_distance_fraction"], float(r[up].max() / self.r_max)
            )

    def near_goal(self, info):
        return np.abs(info[1]) < 1.0

    task_state_names = ("COM angle (rad)", "COM distance (m)", "its rate (rad/s)", "rate (m/s)")

    def task_state(self, kernel, q, v):
        return com_task_state(kernel, q, v)

    def metric(self, q, v, info, stats):
        energy = info[0]
        cost_raw = np.abs(energy - self.energy_goal) / self.energy_span
        stats["best_metric_cost"] = min(stats["best_metric_cost"], float(cost_raw.min()))
        return self.energy_metric(energy, q, com=info[1:])

    def failure_summary(self, stats):
        text = (
            f"closest wrapped COM angle {stats['min_angle_error']:.3f} rad, best energy cost "
            f"{stats['best_metric_cost']:.3f}"
        )
        rejected, simulated = stats.get("rejected_torque", 0), stats.get("nodes_simulated", 0)
        n = self.n
        weak = float(np.min(self._plant.GetEffortUpperLimits(), initial=np.inf)) < 2 * (n / 5) ** 2
        if stats["min_angle_error"] > math.pi - 0.05 and rejected > 5 * simulated and weak:
            text += (
                f"; the chain never left the hanging rest: {rejected} of "
                f"{rejected + simulated} children exceeded the torque limits (a chain of {n} "
                f"links needs about 2·({n}/5)² = {2 * (n / 5) ** 2:.2g} N m for the paper's "
                "authority; tspfl swingup --torque-limit)"
            )
        if stats["upright_distance_fraction"] > 0:
            text += (
                f"; inside the angle window the COM distance reached only "
                f"{stats['upright_distance_fraction']:.3f} of the straight chain's "
                f"({self.config.goal_distance_fraction} needed: the chain arrived folded)"
            )
        return text

    def goal_reached(self, com_angle_wrapped: np.ndarray, r: np.ndarray) -> np.ndarray:
        c = self.config
        return (np.abs(com_angle_wrapped) <= c.goal_angle_tol) & (
            r >= c.goal_distance_fraction * self.r_max
        )

    def energy_metric(self, energy: np.ndarray, q: np.ndarray, com=None) -> np.ndarray:
        """H in [0, 1]: 1 closest. Energy difference (normalized) plus the straightness penalty,
        plus the COM-height term (``PlannerConfig.height_weight``) if ``com`` = (wrapped COM
        angle, COM distance) is given."""
        cost = np.abs(energy - self.energy_goal) / self.energy_span
        if self.config.height_weight > 0 and com is not None:
            angle, r = com
            cost = cost + self.config.height_weight * (self.r_max - r * np.cos(angle)) / (
                2.0 * self.r_max
            )
        cost = cost + np.abs(q) @ self.straight_weights
        lo, hi = float(cost.min()), float(cost.max())
        if hi - lo < 1e-15:
            return np.ones_like(cost)
        return 1.0 - (cost - lo) / (hi - lo)


def com_task_state(kernel, q, v) -> np.ndarray:
    """[wrapped COM angle from up, COM distance, their time derivatives] (B, 4) for a batch:
    ComAngleLength's y (angle wrapped to (-π, π]) and ẏ = J q̇ (the tests check both against
    the plant)."""
    _, com, dd = kernel.energy_and_com(q, v)
    d = com - kernel.params.joint_origin
    r2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
    r = np.sqrt(r2)
    angle = np.arctan2(d[:, 0], d[:, 1])  # = atan2(-x, -z) - π, wrapped
    angle_rate = (d[:, 1] * dd[:, 0] - d[:, 0] * dd[:, 1]) / r2
    return np.column_stack([angle, r, angle_rate, np.sum(d * dd, axis=1) / r])


def com_angular_rate(kernel, q, v) -> np.ndarray:
    """d/dt of the COM angle about the pivot (rad/s) for a batch: ComAngleLength's ẏ[0]."""
    return com_task_state(kernel, q, v)[:, 2]


def _energy_and_com(kernel, q, v):
    """Total energy (J) and COM polar coordinates [wrapped angle from up, distance] of a batch."""
    energy, com, _ = kernel.energy_and_com(q, v)
    d = com - kernel.params.joint_origin
    angle = np.arctan2(-d[:, 0], -d[:, 1]) - math.pi
    angle = (angle + math.pi) % (2 * math.pi) - math.pi
    return energy, angle, np.hypot(d[:, 0], d[:, 1])


def plan_swingup(
    plant,
    config: PlannerConfig,
    *,
    rollout: RolloutModel | None = None,
    actions: np.ndarray | None = None,
    progress: Callable[[int, dict], None] | None = None,
) -> SearchResult:
    """Algorithm 1 + 2 from the hanging rest state to the COM-upright goal.

    Args:
      plant: the finalized (continuous) pendulum plant.
      config: planner settings (validated here).
      rollout: the dynamics; defaults to :class:`KernelRollout`.
      actions: the discrete commands handed to ``rollout.torques``; defaults to
        ``config.actions()`` (task-space accelerations). A rollout that interprets commands
        differently (e.g. joint accelerations, benchmarks/bench_planner.py) can pass its own.
      progress: called after every depth with ``(depth, stats)``.
    Raises:
      NoPathFoundError: with diagnostics in ``.stats`` if the depth limit is reached or every
        child is rejected.
    """
    config.validate()
    require_actuators(plant, "the swing-up planner")
    if joint_pattern(plant) != config.pattern:
        raise ValueError(
            f"PlannerConfig.pattern is {config.pattern!r} but the plant is "
            f"{joint_pattern(plant)!r}: the plan's record would name the wrong pendulum"
        )
    return plan(
        plant,
        ChainProblem(plant, config),
        config,
        rollout=rollout,
        actions=actions,
        progress=progress,
    )


#: Diagnostics kept per failed attempt of :func:`plan_swingup_with_restarts`.
FAILURE_KEYS = (
    "depth_reached",
    "nodes_simulated",
    "rejected_torque",
    "rejected_joint_limit",
    "min_angle_error",
    "upright_distance_fraction",
)


def check_restarts(restarts) -> int:
    """``restarts`` as an int; raises ``ValueError`` unless it is a non-negative integer."""
    if not is_int_like(restarts) or restarts < 0:
        raise ValueError(f"restarts must be a non-negative integer, got {restarts!r}")
    return int(restarts)


def plan_swingup_with_restarts(
    plant,
    config: PlannerConfig,
    restarts: int,
    *,
    progress_for: Callable[[PlannerConfig], Callable | None] | None = None,
    on_failure: Callable[[PlannerConfig, NoPathFoundError], None] | None = None,
):
    """:func:`plan_swingup` with ``config.seed``, then the next ``restarts`` seeds.

    Args:
      progress_for: called with each attempt's config; returns its ``progress`` callback.
      on_failure: called with the config and the error of each failed attempt.
    Returns:
      ``(result, config_used, failures)``: ``result`` is None if every seed failed; each
      failure is a dict with ``seed``, ``message`` and the :data:`FAILURE_KEYS` statistics.
    """

    restarts = check_restarts(restarts)
    failures = []
    for attempt in range(int(restarts) + 1):
        c = replace(config, seed=config.seed + attempt)
        try:
            result = plan_swingup(plant, c, progress=progress_for(c) if progress_for else None)
        except NoPathFoundError as e:
            failures.append(
                dict(seed=c.seed, message=str(e), **{k: e.stats.get(k) for k in FAILURE_KEYS})
            )
            if on_failure:
                on_failure(c, e)
            continue
        return result, c, failures
    return None, config, failures
