"""Task-space planning: Algorithm 1 (simple planning) with Algorithm 2 (probabilistic pruning).

The search runs over a discrete set of task-space accelerations v (N values per task
dimension; p = 2 for the COM angle + distance template, so N^p = 121 actions). Every node is
expanded by every action: TS-PFL maps the action to torques in the full robot (line 6), torques
beyond the limit are rejected (line 7), the survivors are simulated for Δt (line 8) and kept if
no joint limit is violated (line 9). When a depth has more than B leaves, Algorithm 2 keeps B of
them, sampled with a bias toward a metric H (0 = furthest, 1 = closest to the goal):
sort by (α H/2 + (1 − α)) · rand and keep the best. The search stops at the first depth where
a leaf satisfies the goal test.

Dynamics come from a :class:`~tspfl_drake.rollout.RolloutModel`; the search only sees arrays.
What is being planned -- start state, goal test, metric, constraints beyond the joint limits,
an optional null-space reference (Theorem 2) -- comes from a :class:`PlanningProblem`:
:func:`plan` is the search, :func:`plan_swingup` runs it on :class:`ChainProblem` (the pendulum
swing-up of Sec. VI), and :mod:`tspfl_drake.rear_up` runs it on LittleDog's rear-up.
"""

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.rollout import KernelRollout, RolloutModel


@dataclass
class PlannerConfig:
    """Planner settings; the defaults are the paper's (Sec. VI) and PROBLEM.md's choices.

    Load from YAML with ``pydrake.common.yaml.yaml_load_typed(schema=PlannerConfig, ...)``.
    """

    # Joint pattern of the pendulum, base joint first.
    pattern: str = "PAAAA"
    # Discrete values per task dimension (N); actions = N^p.
    n_values: int = 11
    # COM-angle accelerations span ±angle_accel_max (rad/s²): it must cover the free-swing
    # accelerations (~±10 here) while its step (2·max/(N−1)) stays within what the torque
    # limit produces at rest (~±4.8 rad/s² for PAAAA), see PROBLEM.md.
    angle_accel_max: float = 10.0
    # COM-distance accelerations span ±distance_accel_max (m/s²).
    distance_accel_max: float = 2.0
    # Average branching factor K; the leaf limit is B = K·N^p unless leaf_limit > 0.
    branching: int = 2
    leaf_limit: int = 0
    # Depth limit D and the time step Δt (s) of one action.
    depth_limit: int = 65
    dt: float = 0.15
    # RK4 sub-steps per Δt (the integrator's accuracy, see tests/test_rollout.py).
    substeps: int = 10
    # "hold": torque computed at the node and held over Δt (Alg. 1 lines 6-8, default);
    # "pfl": TS-PFL re-evaluated at every integration stage with v held.
    torque_mode: str = "hold"
    # Algorithm 2's α in (0, 1): weight of the metric against pure chance.
    alpha: float = 0.9
    # Metric: energy difference to the goal, penalized by a weighted joint-space distance from
    # the straight pose; joint k (k = 2..n) weighs straight_weight·(n−k+1)/(n−1) (base-side
    # joints more).
    straight_weight: float = 0.5
    # Goal: wrapped COM angle from upright within goal_angle_tol (rad) AND COM distance at least
    # goal_distance_fraction of the straight chain's.
    goal_angle_tol: float = 0.1
    goal_distance_fraction: float = 0.9
    # Improvement beyond the paper (0 = off): the goal also requires the COM's angular rate
    # about the pivot to be at most goal_rate_max (rad/s), so the plan ends slowly enough for a
    # balance controller to catch it (the paper's goal, and ours by default, bounds only where
    # the COM is, not how fast it moves).
    goal_rate_max: float = 0.0
    # Improvement beyond the paper (0 = off): the goal also requires the state's cost-to-go
    # x̃ᵀ S x̃ under the upright LQR (tspfl_drake.balance.upright_lqr, default weights; angles
    # wrapped) to be at most goal_lqr_cost_max: an estimate of the balance controller's region
    # of attraction, so the plan ends where the LQR can catch it.
    goal_lqr_cost_max: float = 0.0
    # Improvement beyond the paper (0 = off): Theorem 2's redundancy task in the planner's
    # TS-PFL, q̈2_ref = -posture_kp q2 - posture_kd q̇2 on the actuated joints (toward the
    # straight chain), acting only in J̄'s null space: the COM command is unchanged, the
    # internal motion is pulled straight instead of left to the minimum-norm solution.
    posture_kp: float = 0.0
    posture_kd: float = 0.0
    # σ_min threshold of J̄ for the damped pseudo-inverse.
    sigma_threshold: float = 1e-2
    # Torque limits: scale the plant's effort limits by this factor in the planner's test
    # (1.0 = the plant's limits).
    torque_limit_scale: float = 1.0
    # Seed of every random choice (pruning).
    seed: int = 0
    # Improvement beyond the paper (off by default): drop children whose state rounds to the
    # same cell as another's (cell size dedup_resolution in rad and rad/s); 0 disables it.
    dedup_resolution: float = 0.0
    # Improvement beyond the paper (0 = off): before accepting a goal leaf, re-integrate its
    # torque sequence from the start with this many RK4 sub-steps per Δt and accept it only if
    # that accurate rollout also keeps the joint limits and reaches the goal (otherwise try the
    # next goal leaf, or search on). The plan then stores the accurate states, which match
    # Drake's re-simulation even where the chain's chaotic dynamics amplify the search
    # integrator's small errors (torque_mode "hold" only).
    refine_substeps: int = 0
    # Improvement beyond the paper (0 = off): also test the goal between nodes, at this many
    # equal sub-intervals of Δt, for children within 1 rad of upright. Near the top the COM moves
    # 0.3-0.6 rad per Δt, more than the ±0.1 rad goal window, so node-only tests step over it;
    # a hit ends the plan with a shortened last interval.
    goal_substeps: int = 0
    # Improvement beyond the paper (0 = off): add height_weight·(r_max − h)/(2 r_max) to the
    # metric's cost, h = r·cos(COM angle from up) the COM's height above the pivot. The energy
    # term alone is satisfied by a folded chain spinning through the top (PAPAP: r ≈ 0.31-0.38 m
    # there vs 0.45 m required); rewarding the COM's height favours leaves that arrive high,
    # i.e. straight, instead of merely energetic.
    height_weight: float = 0.0
    # Improvement beyond the paper (empty = off): diversity in Algorithm 2's pruning. Children
    # are binned by their task state (the problem's PlanningProblem.task_state; for the swing-up
    # [COM angle, COM distance, their rates]) in cells of these sizes (rad, m, rad/s, m/s), and
    # only the best-scored child of each cell competes for the B leaf slots; the others fill
    # the slots left over, in score order. Without it the kept leaves soon all descend from one
    # node a few depths back (measured: by depth 20 every PAPAA leaf shares its depth-5
    # ancestor), so a seed's fate is settled early; near-identical children also waste slots.
    diversity_resolution: list[float] = field(default_factory=list)
    # Improvement beyond the paper (0 = off; torque_mode "hold" only): after pruning,
    # re-integrate every kept leaf from its parent with this many RK4 sub-steps per Δt
    # (dropping any that then breaks a joint limit), so the tree holds accurate states and
    # the search integrator only screens the children. On chaotic chains (PAPAP) the search
    # integrator's error otherwise grows over the depths until goal leaves are integration
    # artefacts that refine_substeps rejects.
    # Measured cost (PAPAA, "diverse" with 10 search sub-steps, one thread): +40 % wall at 50
    # sub-steps, +116 % at 200.
    leaf_substeps: int = 0
    # Stop (NoPathFoundError) once this many children were simulated; 0 = no budget.
    max_nodes: int = 0

    def validate(self) -> "PlannerConfig":
        from tspfl_drake.models import validate_pattern

        validate_pattern(self.pattern)
        from tspfl_drake.models import is_real_number

        def finite(x) -> bool:  # a real number (numpy scalars too), not bool, not NaN/inf
            return is_real_number(x) and math.isfinite(x)

        # Every number finite (NaN fails every comparison below, inf makes the goal or the
        # action grid meaningless), then its range.
        checks = [
            ("n_values", self.n_values >= 2),
            ("branching", self.branching >= 1),
            ("leaf_limit", self.leaf_limit >= 0),
            ("depth_limit", self.depth_limit >= 1),
            ("dt", finite(self.dt) and self.dt > 0),
            ("substeps", self.substeps >= 1),
            ("alpha", finite(self.alpha) and 0.0 < self.alpha < 1.0),
            ("angle_accel_max", finite(self.angle_accel_max) and self.angle_accel_max > 0),
            (
                "distance_accel_max",
                finite(self.distance_accel_max) and self.distance_accel_max >= 0,
            ),
            ("straight_weight", finite(self.straight_weight) and self.straight_weight >= 0),
            ("goal_angle_tol", finite(self.goal_angle_tol) and 0 < self.goal_angle_tol < math.pi),
            (
                "goal_distance_fraction",
                finite(self.goal_distance_fraction) and 0 <= self.goal_distance_fraction <= 1,
            ),
            ("goal_rate_max", finite(self.goal_rate_max) and self.goal_rate_max >= 0),
            ("height_weight", finite(self.height_weight) and self.height_weight >= 0),
            ("goal_lqr_cost_max", finite(self.goal_lqr_cost_max) and self.goal_lqr_cost_max >= 0),
            ("posture_kp", finite(self.posture_kp) and self.posture_kp >= 0),
            ("posture_kd", finite(self.posture_kd) and self.posture_kd >= 0),
            ("sigma_threshold", finite(self.sigma_threshold) and self.sigma_threshold > 0),
            ("torque_mode", self.torque_mode in ("hold", "pfl")),
            ("torque_limit_scale", finite(self.torque_limit_scale) and self.torque_limit_scale > 0),
            ("seed", self.seed >= 0),  # numpy's generators take non-negative seeds
            ("dedup_resolution", finite(self.dedup_resolution) and self.dedup_resolution >= 0),
            ("refine_substeps", self.refine_substeps >= 0),
            ("goal_substeps", self.goal_substeps >= 0),
            (
                "leaf_substeps",
                self.leaf_substeps >= 0 and (self.leaf_substeps == 0 or self.torque_mode == "hold"),
            ),
            ("diversity_resolution", all(finite(r) and r > 0 for r in self.diversity_resolution)),
            ("max_nodes", self.max_nodes >= 0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"PlannerConfig.{name} is out of range: {getattr(self, name)!r}")
        return self

    @classmethod
    def preset(cls, name: str, **overrides) -> "PlannerConfig":
        """Named settings: ``"paper"`` is Algorithms 1 + 2 exactly as published (the class
        defaults); ``"catch"`` is ``"tuned"`` with a goal the upright LQR can catch
        (``goal_lqr_cost_max``); ``"tuned"`` adds this project's measured choices: state
        de-duplication (the one change to the algorithm: it removes the identical copies of
        the rest state that otherwise fill the tree, since every command with zero angle
        acceleration maps to zero torque at the singular hanging pose) and settings the paper
        leaves open (action ranges, σ threshold, α, metric weight), chosen from seed sweeps
        on AAAAA/PAAAA/PAPAA; ``"diverse"`` is ``"tuned"`` with diversity pruning
        (``diversity_resolution``), K = 6 and accurate re-integration of the kept leaves
        (``leaf_substeps``), the reliable choice for PAPAA; ``"papap"`` widens that for PAPAP;
        ``"long"`` straightens it for chains of 7-10 links (see :data:`PRESETS`)."""
        if name not in PRESETS:
            raise ValueError(f"unknown planner preset {name!r}; choose from {sorted(PRESETS)}")
        return cls(**{**PRESETS[name], **overrides})

    @property
    def leaves(self) -> int:
        return self.leaf_limit if self.leaf_limit > 0 else self.branching * self.n_values**2

    def actions(self) -> np.ndarray:
        """The discrete task commands V (N^2, 2): [COM angle accel, COM distance accel]."""
        a = np.linspace(-self.angle_accel_max, self.angle_accel_max, self.n_values)
        d = np.linspace(-self.distance_accel_max, self.distance_accel_max, self.n_values)
        A, D = np.meshgrid(a, d, indexing="ij")
        return np.column_stack([A.ravel(), D.ravel()])


#: Named planner settings (see :meth:`PlannerConfig.preset`).
PRESETS: dict[str, dict] = {
    "paper": {},
    "tuned": dict(
        dedup_resolution=1e-6,
        straight_weight=0.2,
        alpha=0.9,
        sigma_threshold=0.003,
        distance_accel_max=4.0,
        angle_accel_max=12.5,
        refine_substeps=200,
        goal_substeps=10,
    ),
}
#: "catch": "tuned" plus a goal inside the upright LQR's estimated region of attraction
#: (cost-to-go <= 12, measured: PAAAA plans ending below ~15 are held by the 2 N m LQR, above
#: ~30 they fall), so a balance controller can keep the chain up after the plan.
PRESETS["catch"] = dict(PRESETS["tuned"], goal_lqr_cost_max=12.0)
#: "diverse": "tuned" with diversity pruning (one leaf per task-state cell first), a wider tree
#: (K = 6, B = 726) and the kept leaves re-integrated with 50 sub-steps (leaf_substeps):
#: PAPAA 29/30 seeds (0-29) against 10/30 for "tuned" (K = 6 alone: 18/30; cells + K = 6
#: without the re-integration: 27/30). As the tree's states come from the re-integration, the
#: search integrator only screens children and 5 sub-steps do (measured against 10: PAPAA
#: 29/30 either way; bench_planner seeds 0-9: PAAAA 10/10 in 1.62 s median wall instead of
#: 2.43 s, PAPAA 1.36 s instead of 1.96 s; 3 sub-steps lose PAPAA seeds; long chains need 10,
#: see "long").
PRESETS["diverse"] = dict(
    PRESETS["tuned"],
    branching=6,
    diversity_resolution=[0.15, 0.03, 0.6, 0.15],
    leaf_substeps=50,
    substeps=5,
)
#: "long": "diverse" with the straightness penalty raised to 0.5, for long chains (the
#: invariance study, P + (n-1)A with the torque scaled to 2 (n/5)² N m): "diverse" folds the
#: 10-link chain (COM distance 0.56-0.66 of the straight chain's inside the goal's angle
#: window); "long" gives Drake-verified swing-ups on seeds 0-9 for 10/10 at n = 3, 5 and 7
#: and 7/10 at n = 10. Not for passive elbows: PAPAA 4/10 (against 10/10 with "diverse"),
#: PAPAP 0/10, the chain arriving folded (0.57-0.90 of the straight distance). 10 search
#: sub-steps: with 5, 10 links succeed on 4/10 seeds instead of 7/10.
PRESETS["long"] = dict(PRESETS["diverse"], straight_weight=0.5, substeps=10)
#: "papap": "diverse" with a wider tree (K = 12), the COM-height term in the metric
#: (height_weight) and accurate re-integration of the kept leaves (leaf_substeps), for the
#: chaotic PAPAP chain: 6 of seeds 0-19 give verified swing-ups (seeds 0, 2, 9, 11, 12, 14); the
#: earlier setting (tuned + height term + 30 search sub-steps) found 1 in 40.
PRESETS["papap"] = dict(
    PRESETS["diverse"],
    pattern="PAPAP",
    branching=12,
    height_weight=1.0,
    leaf_substeps=200,
    substeps=10,  # as measured; "diverse" screens with 5
)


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
    """What :func:`plan` searches for; subclass it (see :class:`ChainProblem`).

    Every method works on batches: ``q``, ``v`` of shape (B, n) in the plant's velocity order,
    ``kernel`` the rollout's :class:`~tspfl_drake.kernel.PlanarChainKernel`. ``assess`` returns
    ``(goal, info)``: the goal mask (B,) and whatever the other methods need about the batch.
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
        """The task-space state (B, k) that ``PlannerConfig.diversity_resolution`` bins
        children by, or None (the problem does not support diversity pruning)."""
        return None

    def near_goal(self, info) -> np.ndarray | None:
        """Mask of the children worth a goal test between nodes (``PlannerConfig.goal_substeps``);
        None tests none."""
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
        from tspfl_drake.models import actuated_velocity_mask

        self._actuated = np.flatnonzero(actuated_velocity_mask(plant))
        pivot = _chain_pivot(plant)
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
            from tspfl_drake.balance import upright_lqr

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


def _chain_pivot(plant) -> np.ndarray:
    """World position of the chain's base joint (the pendulum's pivot)."""
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        if joint.num_velocities() and joint.parent_body().index() == plant.world_body().index():
            return (
                joint.frame_on_parent().CalcPoseInWorld(plant.CreateDefaultContext()).translation()
            )
    raise ValueError("the plant has no joint attached to the world (no pivot)")


def com_task_state(kernel, q, v) -> np.ndarray:
    """[wrapped COM angle from up, COM distance, their time derivatives] (B, 4) for a batch:
    ComAngleLength's y (angle wrapped to (-π, π]) and ẏ = J q̇ (checked against the plant in
    tests/test_planner.py and tests/test_tracking.py)."""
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
        within = np.all(np.abs(tau) < limits, axis=2)  # line 7
        stats["rejected_torque"] += int(within.size - within.sum())
        nodes, acts = np.nonzero(within)
        u_child = tau[nodes, acts]
        if config.torque_mode == "hold":  # line 8: torque held over Δt
            qc, vc, ok = rollout.step(qs[nodes], vs[nodes], u_child)
        else:  # TS-PFL re-evaluated at every stage, v held
            qc, vc, ok, ratio = rollout.step_pfl(qs[nodes], vs[nodes], V[acts])
            ok = ok & (ratio < 1.0)
        qc, vc, ok = _without_diverged(qc, vc, ok)
        stats["nodes_simulated"] += len(nodes)
        stats["rejected_joint_limit"] += int(len(ok) - ok.sum())  # line 9
        extra = problem.admissible(kernel, qs[nodes], vs[nodes], u_child, qc, vc)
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
    return tuple(np.concatenate([o[i] for o in out]) for i in range(6))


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
    from tspfl_drake.models import joint_pattern, require_actuators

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


def plan(
    plant,
    problem: PlanningProblem,
    config: PlannerConfig,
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
        by :class:`ChainProblem`).
      rollout, actions, progress: as in :func:`plan_swingup`.
    Raises:
      NoPathFoundError: with diagnostics in ``.stats`` if the depth limit is reached or every
        child is rejected (torque limits, joint limits or the problem's constraints).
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
    V = config.actions() if actions is None else np.asarray(actions, dtype=float)
    limits = rollout.effort_limits * config.torque_limit_scale
    B = config.leaves

    q0, v0 = problem.start()
    q = np.asarray(q0, dtype=float).reshape(1, -1)
    v = np.asarray(v0, dtype=float).reshape(1, -1)
    if config.diversity_resolution:
        _cells(problem, kern, dict(q=q, v=v), config)  # a bad setting fails before the search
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
            _, first = np.unique(cells, axis=0, return_index=True)
            first.sort()
            stats["dedup_dropped"] += len(keep) - len(first)
            nodes, acts, u_child, qc, vc = (a[first] for a in (nodes, acts, u_child, qc, vc))
        goal, info = problem.assess(kern, qc, vc)
        problem.record(stats, info)
        level = dict(parent=nodes, action=acts, u=u_child, q=qc, v=vc)
        candidates = [(levels + [level], int(h), None) for h in np.flatnonzero(goal)]
        if not candidates and config.goal_substeps > 0 and config.torque_mode == "hold":
            candidates = [
                (levels + [one], 0, last)
                for one, last in _goal_between_nodes(
                    kern, problem, config, levels[-1], level, problem.near_goal(info)
                )
            ]
        if candidates:  # line 16: the first node that reaches the goal
            found = None
            for lv, hit, last in candidates:
                found = _extract(lv, hit, V, config.dt, stats)
                if last is not None:
                    found.durations[-1] = last
                if config.refine_substeps <= 0 or config.torque_mode != "hold":
                    break
                refined = _refine(kern, problem, found, config)
                stats["refine_rejected"] = stats.get("refine_rejected", 0) + (refined is None)
                if refined is not None:
                    found = refined
                    found.stats["refine_rejected"] = stats["refine_rejected"]
                    break
                found = None
            if found is not None:
                levels.append(level)
                stats["wall_s"] = time.perf_counter() - t0
                stats["leaves_per_depth"].append(int(len(qc)))
                extra = {k: v for k, v in found.stats.items() if k.startswith("refine")}
                found.stats = {**stats, **extra}
                if progress:
                    progress(depth, stats)
                return found
        H = problem.metric(qc, vc, info, stats)
        if len(qc) > B:  # line 22-23, Algorithm 2
            score = (config.alpha * (H / 2.0) + (1.0 - config.alpha)) * rng.random(len(qc))
            order = np.argsort(-score, kind="stable")
            if config.diversity_resolution:
                order = _one_per_cell_first(order, _cells(problem, kern, level, config))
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


def _without_diverged(q, v, ok):
    """Rows whose rollout diverged (NaN/inf; the rollout already flags them) set to 0, so the
    batch evaluations that follow (goal tests, constraints, the next piece), which refuse
    non-finite input, stay finite; the rows stay rejected (``ok`` False)."""
    bad = ~(np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1))
    if bad.any():
        q, v = q.copy(), v.copy()
        q[bad], v[bad] = 0.0, 0.0
        ok = ok & ~bad
    return q, v, ok


def _reintegrate(kernel, problem, config, parents, level, stats, depth):
    """The kept leaves re-integrated from their parents (PlannerConfig.leaf_substeps)."""
    par = level["parent"]
    qp, vp = parents["q"][par], parents["v"][par]
    q, v, ok = _without_diverged(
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


def _cells(problem, kernel, level, config) -> np.ndarray:
    """Cell index per child of ``level`` on the problem's task-state grid."""
    ts = problem.task_state(kernel, level["q"], level["v"])
    if ts is None:
        raise ValueError(
            f"PlannerConfig.diversity_resolution is set but {type(problem).__name__} defines no "
            "task_state to bin children by"
        )
    res = np.asarray(config.diversity_resolution, dtype=float)
    if ts.shape[1] != len(res):
        raise ValueError(
            f"PlannerConfig.diversity_resolution has {len(res)} entries, but the task state of "
            f"{type(problem).__name__} has {ts.shape[1]} ({problem.task_state_names})"
        )
    _, cell = np.unique(np.floor(ts / res).astype(np.int64), axis=0, return_inverse=True)
    return cell.ravel()


def _one_per_cell_first(order: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """``order`` (children, best first) with every child but the best of its cell moved behind
    all the cells' best ones (keeping score order within both groups)."""
    _, first = np.unique(cell[order], return_index=True)  # first = best in each cell
    lead = np.zeros(len(order), dtype=bool)
    lead[first] = True
    return np.concatenate([order[lead], order[~lead]])


def _goal_between_nodes(kernel, problem, config, parents, level, near_mask):
    """Children near the goal re-integrated in ``goal_substeps`` pieces; goal hits inside Δt.

    Returns ``(level, last_duration)`` pairs in child order: a one-entry tree level holding the
    child's state at the hit, and the shortened length of its interval.
    """
    if near_mask is None:
        return []
    near = np.flatnonzero(near_mask)
    if len(near) == 0:
        return []
    G = config.goal_substeps
    sub = max(1, -(-config.substeps // G))
    par = level["parent"][near]
    q, v = parents["q"][par], parents["v"][par]
    u = level["u"][near]
    hit_at = np.full(len(near), -1)
    hq, hv = np.zeros_like(q), np.zeros_like(v)
    alive = np.ones(len(near), dtype=bool)
    q_prev, v_prev = q, v
    for g in range(G):
        q, v, ok = _without_diverged(*kernel.integrate(q, v, u, config.dt / G, sub))
        alive &= ok
        extra = problem.admissible(kernel, q_prev, v_prev, u, q, v)
        if extra is not None:
            alive &= extra
        q_prev, v_prev = q, v
        goal, _ = problem.assess(kernel, q, v)
        new = alive & (hit_at < 0) & goal
        hit_at[new], hq[new], hv[new] = g, q[new], v[new]
    out = []
    for i in np.flatnonzero(hit_at >= 0):
        c = near[i]
        one = dict(
            parent=level["parent"][c : c + 1],
            action=level["action"][c : c + 1],
            u=level["u"][c : c + 1],
            q=hq[i : i + 1],
            v=hv[i : i + 1],
        )
        out.append((one, (hit_at[i] + 1) * config.dt / G))
    return out


def _refine(kernel, problem, found: SearchResult, config) -> SearchResult | None:
    """Re-integrates a found path's torques accurately (see PlannerConfig.refine_substeps)."""
    n = found.x.shape[1] // 2
    q, v = found.x[:1, :n].copy(), found.x[:1, n:].copy()
    xs = [found.x[0]]
    for u, d in zip(found.u, found.durations):
        steps = max(1, int(np.ceil(config.refine_substeps * d / config.dt - 1e-9)))
        q_prev, v_prev = q, v
        q, v, ok = kernel.integrate(q, v, u[None, :], float(d), steps)
        if not ok[0]:
            return None
        extra = problem.admissible(kernel, q_prev, v_prev, u[None, :], q, v)
        if extra is not None and not extra[0]:
            return None
        xs.append(np.concatenate([q[0], v[0]]))
    goal, _ = problem.assess(kernel, q, v)
    if not goal[0]:
        return None
    x = np.array(xs)
    stats = dict(found.stats)
    stats["refine_max_deviation"] = float(np.max(np.abs(x[:, :n] - found.x[:, :n])))
    return SearchResult(
        success=True, x=x, u=found.u, v=found.v, dt=found.dt, stats=stats, durations=found.durations
    )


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


def is_int_like(x) -> bool:
    from tspfl_drake.models import is_real_number

    return is_real_number(x) and float(x).is_integer()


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
    from dataclasses import replace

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
