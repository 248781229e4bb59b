"""Planner settings: the search (:class:`SearchConfig`, any problem), the swing-up problem
(:class:`SwingupGoal`) and their union :class:`PlannerConfig`, with the named presets.

:class:`SearchConfig` holds what Algorithms 1 and 2 themselves read (action grid, tree width,
step, integrator, pruning, the improvements of the search); a problem brings its own goal and
metric settings (:class:`SwingupGoal` for the pendulum swing-up, ``RearUpConfig`` for
LittleDog). :class:`PlannerConfig` is both for the swing-up, one flat YAML mapping
(``yaml_load_typed(schema=PlannerConfig, ...)``), which is what ``tspfl swingup --config``
and the presets use.

Measured success rates and timings of the presets live in ``docs/results.md`` (written by
``benchmarks/bench_planner.py``), not here.
"""

# No ``from __future__ import annotations``: yaml_load_typed reads the fields' types at run time.

import math
from dataclasses import dataclass, field

import numpy as np

from tspfl_drake.robots.pendulum import validate_pattern
from tspfl_drake.values import is_real_number

#: Largest seed: numpy's generators take any non-negative integer; this one fits an int64 (YAML,
#: JSON and Drake's yaml_load_typed read it back exactly).
MAX_SEED = 2**63 - 1
#: Upper bounds of the action grid and the step (a larger value is a typo, not a search).
MAX_VALUES = 201
MAX_DT = 2.0


#: The task spaces the swing-up search can command (SwingupGoal.task).
TASKS = ("auto", "com", "actuated", "passive")


#: The search algorithms (SearchConfig.algorithm) and the RRT's reachable sets (rrt_reach).
ALGORITHMS = ("tree", "rrt")
RRT_REACH = ("predicted", "simulated", "none")


def _box_checks(cfg, low: str, high: str) -> list[tuple[str, bool]]:
    """A box given as two lists: finite values, both empty or of one length, low <= high (a
    length or order mismatch is reported on ``high``)."""
    lo, hi = getattr(cfg, low), getattr(cfg, high)
    return [
        (low, all(_finite(x) for x in lo)),
        (
            high,
            all(_finite(x) for x in hi)
            and len(lo) == len(hi)
            and all(a <= b for a, b in zip(lo, hi)),
        ),
    ]


def _finite(x) -> bool:
    """A real number (numpy scalars too), not bool, not NaN or inf."""
    return is_real_number(x) and math.isfinite(x)


def _raise_failed(label: str, checks, obj) -> None:
    """The first failed check as ValueError: ``(name, ok)``, or ``(name, ok, why)`` where the
    value is fine alone but needs another setting."""
    for name, ok, *why in checks:
        if not ok:
            extra = f" ({why[0]})" if why else ""
            raise ValueError(f"{label}.{name} is out of range: {getattr(obj, name)!r}{extra}")


@dataclass
class SearchConfig:
    """Algorithm 1 + 2 settings; the defaults are the paper's (Sec. VI)."""

    # Discrete values per task dimension (N); actions = N^p.
    n_values: int = 11
    # COM-angle accelerations span ±angle_accel_max (rad/s²). The range must cover the
    # accelerations of the free swing, while its step 2·max/(N−1) stays within what the torque
    # limit can produce at rest; too coarse a grid never leaves the bottom.
    angle_accel_max: float = 10.0
    # COM-distance accelerations span ±distance_accel_max (m/s²).
    distance_accel_max: float = 2.0
    # Average branching factor K; the leaf limit is B = K·N^p unless leaf_limit > 0.
    branching: int = 2
    leaf_limit: int = 0
    # Depth limit D and the time step Δt (s) of one action.
    depth_limit: int = 65
    dt: float = 0.15
    # RK4 sub-steps per Δt of the search's own integrator.
    substeps: int = 10
    # "hold": torque computed at the node and held over Δt (Alg. 1 lines 6-8, default);
    # "pfl": TS-PFL re-evaluated at every integration stage with v held.
    torque_mode: str = "hold"
    # Algorithm 2's α in (0, 1): weight of the metric against pure chance.
    alpha: float = 0.9
    # σ_min threshold of J̄ below which the pseudo-inverse is damped.
    sigma_threshold: float = 1e-2
    # Scales the plant's effort limits in the planner's torque test (1.0 = the plant's limits).
    torque_limit_scale: float = 1.0
    # Seed of every random choice (pruning).
    seed: int = 0
    # Improvement beyond the paper (0 = off): drop children whose state rounds to the same cell
    # as another's (cell size in rad and rad/s). At the singular hanging pose every command with
    # zero angle acceleration maps to zero torque, so identical copies of the rest state would
    # otherwise fill the tree.
    dedup_resolution: float = 0.0
    # Improvement beyond the paper (0 = off): before accepting a goal leaf, re-integrate its
    # torque sequence from the start with this many RK4 sub-steps per Δt and accept it only if
    # that accurate rollout also keeps the limits and reaches the goal (else try the next goal
    # leaf, or search on). The plan then stores the accurate states, which match Drake's
    # re-simulation even where a chaotic chain amplifies the search integrator's error
    # (torque_mode "hold" only).
    refine_substeps: int = 0
    # Improvement beyond the paper (0 = off): also test the goal between nodes, at this many
    # equal sub-intervals of Δt, for children the problem marks as near the goal. Near the top
    # the COM can cross the goal window in less than one Δt, which node-only tests step over; a
    # hit ends the plan with a shortened last interval.
    goal_substeps: int = 0
    # Improvement beyond the paper (empty = off): diversity in Algorithm 2's pruning. Children
    # are binned by the problem's task state (PlanningProblem.task_state; for the swing-up
    # [COM angle, COM distance, their rates], in rad, m, rad/s, m/s) in cells of these sizes,
    # and only the best-scored child of each cell competes for the B leaf slots first; the
    # others fill the slots left over, in score order. Without it the kept leaves soon all
    # descend from one node a few depths back, so a seed's fate is settled early.
    diversity_resolution: list[float] = field(default_factory=list)
    # Improvement beyond the paper (0 = off; torque_mode "hold" only): after pruning,
    # re-integrate every kept leaf from its parent with this many RK4 sub-steps per Δt
    # (dropping any that then breaks a limit), so the tree holds accurate states and the search
    # integrator only screens children. On chaotic chains the search integrator's error
    # otherwise grows over the depths until goal leaves are integration artefacts.
    leaf_substeps: int = 0
    # Improvement beyond the paper (0 = off; torque_mode "hold" only; on in the default
    # strategy, planning/strategy.py): the most a plan may amplify an error in its start
    # state, G = the largest singular value of ∂x(T)/∂x(0) (tspfl_drake.planning.growth), on
    # the path as the search returns it (re-integrated if refine_substeps). Drake's
    # re-simulation differs from the planner's rollout by about its integrator's accuracy, and
    # a plan with G ~1e7 reaches the goal or misses it by that rounding. A goal path with a
    # larger G is not returned; the search goes on.
    growth_max: float = 0.0
    # Stop (NoPathFoundError) once this many children were simulated; 0 = no budget.
    max_nodes: int = 0
    # The search algorithm: "tree" (Algorithms 1 + 2, exactly as above) or "rrt" (a kinodynamic
    # RRT in the problem's task state, tspfl_drake.planning.rrt: the paper's future work). The
    # RRT also reads the action grid, dt, substeps, torque_limit_scale, sigma_threshold, seed,
    # depth_limit (the longest path, in steps), max_nodes, dedup_resolution, goal_substeps and
    # refine_substeps; the rrt_* fields below are its own (the tree ignores them).
    algorithm: str = "tree"
    # Task-state samples drawn per iteration; their extensions share one kernel call, so a
    # larger batch keeps the kernel busy at the price of a less greedy tree.
    rrt_batch: int = 64
    # Fraction of the samples drawn from the goal region instead of the whole sample box.
    rrt_goal_bias: float = 0.05
    # Reachable set of a node under the discrete actions (RG-RRT): "simulated" (every action
    # within the torque limits simulated for dt, Shkolnik's exact reachable set), "predicted"
    # (the torque test at the node and a second-order Taylor step of the forward dynamics per
    # action, mapped to the task state; only the chosen extension is simulated; at dt = 0.15
    # its error is up to ~30 % of the children's move, see rrt.py) or "none" (a plain RRT: the
    # nearest node extends with its predicted action that gets closest, even if no closer).
    rrt_reach: str = "simulated"
    # Nearest nodes (by the task-space metric) checked per sample for one whose reachable set
    # lies closer to the sample than the node itself; none = the sample is dropped.
    rrt_candidates: int = 8
    # Steps one sample may extend the tree by (each step's child must get closer to it).
    rrt_extend_steps: int = 1
    # Stop (NoPathFoundError) once the tree holds this many nodes.
    rrt_max_tree: int = 20000
    # Weights of the task-space metric per task-state coordinate (empty = 1/range of the
    # sample box per coordinate, so every coordinate spans the same length; see rrt.py).
    rrt_weights: list[float] = field(default_factory=list)
    # Sample box and goal box in the task state (empty = the problem's; the swing-up's is
    # derived from the chain, see rrt.py); each a value per task-state coordinate.
    rrt_sample_low: list[float] = field(default_factory=list)
    rrt_sample_high: list[float] = field(default_factory=list)
    rrt_goal_low: list[float] = field(default_factory=list)
    rrt_goal_high: list[float] = field(default_factory=list)

    def validate(self) -> "SearchConfig":
        """Returns self; raises ``ValueError`` naming the first field out of range."""
        _raise_failed(type(self).__name__, self._search_checks(), self)
        return self

    def _search_checks(self) -> list[tuple[str, bool]]:
        # Every number finite (NaN fails every comparison, inf makes the action grid
        # meaningless), then its range.
        # Upper bounds keep a typo from asking for memory or time no run could have (the
        # action grid holds n_values^p commands; children are evaluated in chunks).
        return [
            ("n_values", 2 <= self.n_values <= MAX_VALUES, f"must be 2..{MAX_VALUES}"),
            ("branching", self.branching >= 1),
            ("leaf_limit", 0 <= self.leaf_limit <= 1_000_000, "must be 0 (automatic)..1e6"),
            ("depth_limit", 1 <= self.depth_limit <= 100_000, "must be 1..100000"),
            ("dt", _finite(self.dt) and 0 < self.dt <= MAX_DT, f"must be in (0, {MAX_DT}] s"),
            ("substeps", 1 <= self.substeps <= 10_000, "must be 1..10000"),
            ("alpha", _finite(self.alpha) and 0.0 < self.alpha < 1.0),
            ("angle_accel_max", _finite(self.angle_accel_max) and self.angle_accel_max > 0),
            (
                "distance_accel_max",
                _finite(self.distance_accel_max) and self.distance_accel_max >= 0,
            ),
            ("sigma_threshold", _finite(self.sigma_threshold) and self.sigma_threshold > 0),
            ("torque_mode", self.torque_mode in ("hold", "pfl"), "one of hold, pfl"),
            (
                "torque_limit_scale",
                _finite(self.torque_limit_scale) and self.torque_limit_scale > 0,
            ),
            ("seed", 0 <= self.seed <= MAX_SEED),
            ("dedup_resolution", _finite(self.dedup_resolution) and self.dedup_resolution >= 0),
            ("refine_substeps", self.refine_substeps >= 0),
            ("goal_substeps", self.goal_substeps >= 0),
            (
                "leaf_substeps",
                self.leaf_substeps >= 0 and (self.leaf_substeps == 0 or self.torque_mode == "hold"),
            ),
            (
                "diversity_resolution",
                all(_finite(r) and r > 0 for r in self.diversity_resolution),
            ),
            (
                "growth_max",
                _finite(self.growth_max)
                and (self.growth_max == 0 or (self.growth_max > 1 and self.torque_mode == "hold")),
                "must be 0 (off) or above 1, with torque_mode 'hold'",
            ),
            ("max_nodes", self.max_nodes >= 0),
            ("algorithm", self.algorithm in ALGORITHMS, f"one of {', '.join(ALGORITHMS)}"),
            ("rrt_batch", self.rrt_batch >= 1),
            ("rrt_goal_bias", _finite(self.rrt_goal_bias) and 0 <= self.rrt_goal_bias <= 1),
            ("rrt_reach", self.rrt_reach in RRT_REACH, f"one of {', '.join(RRT_REACH)}"),
            ("rrt_candidates", self.rrt_candidates >= 1),
            ("rrt_extend_steps", self.rrt_extend_steps >= 1),
            ("rrt_max_tree", self.rrt_max_tree >= 2),
            ("rrt_weights", all(_finite(w) and w >= 0 for w in self.rrt_weights)),
            *_box_checks(self, "rrt_sample_low", "rrt_sample_high"),
            *_box_checks(self, "rrt_goal_low", "rrt_goal_high"),
            (
                "torque_mode",
                self.algorithm != "rrt" or self.torque_mode == "hold",
            ),
        ]

    @property
    def leaves(self) -> int:
        """Algorithm 2's leaf limit B."""
        return self.leaf_limit if self.leaf_limit > 0 else self.branching * self.n_values**2

    def leaves_for(self, p: int) -> int:
        """The leaf limit B for a task of dimension p: ``leaf_limit``, else K·N^p."""
        return self.leaf_limit if self.leaf_limit > 0 else self.branching * self.n_values**p

    def actions(self, p: int = 2, spans=None) -> np.ndarray:
        """The discrete task commands V (N^p, p), N values per output on a grid: by default
        ±angle_accel_max for the first output (the COM angle) and ±distance_accel_max for the
        second (the COM distance); ``spans`` (p,) gives other half-ranges (a linear task's,
        see ``SwingupGoal.task_accel_max``)."""
        if spans is None:
            spans = (self.angle_accel_max, self.distance_accel_max)[:p]
        if len(spans) != p:
            raise ValueError(f"{len(spans)} action spans for a task of {p} outputs")
        axes = [np.linspace(-s, s, self.n_values) for s in spans]
        grid = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([g.ravel() for g in grid])


@dataclass
class SwingupGoal:
    """The N-link swing-up of Sec. VI: the chain, the goal and the metric of Algorithm 2."""

    # Joint pattern of the pendulum, base joint first.
    pattern: str = "PAAAA"
    # Metric: energy difference to the goal, penalized by a weighted joint-space distance from
    # the straight pose; joint k (k = 2..n) weighs straight_weight·(n−k+1)/(n−1) (base-side
    # joints more).
    straight_weight: float = 0.5
    # Goal: wrapped COM angle from upright within goal_angle_tol (rad) AND COM distance at least
    # goal_distance_fraction of the straight chain's (the angle alone is met by a folded chain
    # whose COM sits next to the pivot).
    goal_angle_tol: float = 0.1
    goal_distance_fraction: float = 0.9
    # Improvement beyond the paper (0 = off): the search's own goal test is tighter than the
    # verification's by this fraction: the COM angle within goal_angle_tol·(1 − goal_margin),
    # the distance at least goal_distance_fraction + goal_margin·(1 − goal_distance_fraction)
    # of the straight chain's. Drake's re-simulation keeps the nominal goal, so a plan that
    # ends at the edge of the goal region under the search's integrator does not count on
    # luck under Drake's.
    goal_margin: float = 0.0
    # Improvement beyond the paper (0 = off): the goal also requires the COM's angular rate
    # about the pivot to be at most goal_rate_max (rad/s), so the plan ends slowly enough for a
    # balance controller to catch it (the paper's goal bounds only where the COM is).
    goal_rate_max: float = 0.0
    # Improvement beyond the paper (0 = off): the goal also requires the state's cost-to-go
    # x̃ᵀ S x̃ under the upright LQR (control.balance.upright_lqr, default weights; angles
    # wrapped) to be at most goal_lqr_cost_max: an estimate of the balance controller's region
    # of attraction, so the plan ends where the LQR can catch it.
    goal_lqr_cost_max: float = 0.0
    # Improvement beyond the paper (0 = off): Theorem 2's redundancy task in the planner's
    # TS-PFL, q̈2_ref = -posture_kp q2 - posture_kd q̇2 on the actuated joints (toward the
    # straight chain), acting only in J̄'s null space: the COM command is unchanged, the
    # internal motion is pulled straight instead of left to the minimum-norm solution.
    posture_kp: float = 0.0
    posture_kd: float = 0.0
    # Improvement beyond the paper (0 = off): add height_weight·(r_max − h)/(2 r_max) to the
    # metric's cost, h = r·cos(COM angle from up) the COM's height above the pivot. The energy
    # term alone is satisfied by a folded chain spinning through the top; rewarding the COM's
    # height favours leaves that arrive high, i.e. straight, instead of merely energetic.
    height_weight: float = 0.0
    # The task space the search commands: "com" (the paper's COM angle + distance, p = 2),
    # "actuated" (collocated PFL, y = q2), "passive" (non-collocated PFL, y = q1) or "auto":
    # "com" for chains of revolute joints with two or more actuators, else "actuated" (one
    # actuator cannot command two task outputs; a cart's position is its natural output).
    task: str = "auto"
    # A chain on a cart (a prismatic joint): the goal also keeps every prismatic coordinate
    # within ±cart_box (m) of its zero, and the metric adds cart_weight·(x/cart_box)² per
    # prismatic joint, so the search pumps energy without driving the cart away.
    cart_box: float = 1.0
    cart_weight: float = 0.5
    # A linear task's commands (task "actuated" or "passive") span ±task_accel_max per output
    # (rad/s² or m/s²); 0 = automatic: the largest command that every actuator can deliver
    # from the hanging rest within its effort limit, min_i limit_i / Σ_j |G_ij| with
    # u = G ÿ, G = (C M⁻¹ B)⁺ at rest (Drake's Acrobot at 8 N m: 48 rad/s² on the elbow; the
    # cart-pole at 30 N: 3 m/s² on the cart). The COM task keeps angle/distance_accel_max.
    task_accel_max: float = 0.0

    def validate(self) -> "SwingupGoal":
        """Returns self; raises ``PatternError`` or ``ValueError`` naming the bad field."""
        validate_pattern(self.pattern)
        _raise_failed(type(self).__name__, self._goal_checks(), self)
        return self

    def _goal_checks(self) -> list[tuple[str, bool]]:
        return [
            ("straight_weight", _finite(self.straight_weight) and self.straight_weight >= 0),
            (
                "goal_angle_tol",
                _finite(self.goal_angle_tol) and 0 < self.goal_angle_tol < math.pi,
            ),
            (
                "goal_distance_fraction",
                _finite(self.goal_distance_fraction) and 0 <= self.goal_distance_fraction <= 1,
            ),
            ("goal_rate_max", _finite(self.goal_rate_max) and self.goal_rate_max >= 0),
            ("height_weight", _finite(self.height_weight) and self.height_weight >= 0),
            (
                "goal_lqr_cost_max",
                _finite(self.goal_lqr_cost_max) and self.goal_lqr_cost_max >= 0,
            ),
            ("goal_margin", _finite(self.goal_margin) and 0 <= self.goal_margin < 1),
            ("posture_kp", _finite(self.posture_kp) and self.posture_kp >= 0),
            ("posture_kd", _finite(self.posture_kd) and self.posture_kd >= 0),
            ("task", self.task in TASKS),
            ("cart_box", _finite(self.cart_box) and self.cart_box > 0),
            ("cart_weight", _finite(self.cart_weight) and self.cart_weight >= 0),
            ("task_accel_max", _finite(self.task_accel_max) and self.task_accel_max >= 0),
        ]


@dataclass
class PlannerConfig(SwingupGoal, SearchConfig):
    """A swing-up planner: :class:`SearchConfig` and :class:`SwingupGoal` in one flat mapping.

    Load from YAML with ``pydrake.common.yaml.yaml_load_typed(schema=PlannerConfig, ...)``;
    :meth:`preset` gives the named settings of :data:`PRESETS`.
    """

    def validate(self) -> "PlannerConfig":
        """Returns self; raises ``PatternError`` or ``ValueError`` naming the bad field."""
        validate_pattern(self.pattern)
        _raise_failed("PlannerConfig", self._search_checks() + self._goal_checks(), self)
        return self

    def search(self) -> SearchConfig:
        """The search settings alone."""
        return SearchConfig(**{k: getattr(self, k) for k in SearchConfig.__dataclass_fields__})

    def goal(self) -> SwingupGoal:
        """The swing-up goal and metric settings alone."""
        return SwingupGoal(**{k: getattr(self, k) for k in SwingupGoal.__dataclass_fields__})

    @classmethod
    def preset(cls, name: str, **overrides) -> "PlannerConfig":
        """Named settings (see :data:`PRESETS`) with ``overrides`` (any field)."""
        if name not in PRESETS:
            raise ValueError(f"unknown planner preset {name!r}; choose from {sorted(PRESETS)}")
        return cls(**{**PRESETS[name], **overrides})


#: Named planner settings (:meth:`PlannerConfig.preset`); fields not named keep the defaults.
#:
#: - ``paper``: Algorithms 1 + 2 exactly as published (the class defaults).
#: - ``tuned``: state de-duplication (the one change to the algorithm), goal tests between
#:   nodes, accurate re-integration of a found path, and the settings the paper leaves open
#:   (action ranges, σ threshold, α, metric weight), chosen from seed sweeps.
#: - ``catch``: ``tuned`` plus a goal inside the upright LQR's estimated region of attraction
#:   (cost-to-go at most 12: plans ending well below that are held by the 2 N m LQR, plans far
#:   above it fall), so a balance controller can keep the chain up after the plan.
#: - ``diverse``: ``tuned`` with diversity pruning, a wider tree (K = 6) and the kept leaves
#:   re-integrated accurately (leaf_substeps); the tree's states then come from the
#:   re-integration, so the search integrator only screens children and 5 sub-steps do.
#: - ``long``: ``diverse`` with a stronger straightness penalty and 10 search sub-steps, for
#:   chains of 7-10 links (``diverse`` folds them on the way up). Not for passive elbows.
#: - ``papap``: ``diverse`` with K = 12, the COM-height term in the metric and 200
#:   re-integration sub-steps, for the chaotic PAPAP chain (the default strategy searches it
#:   deeper and with 25: planning/strategy.py).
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
PRESETS["catch"] = dict(PRESETS["tuned"], goal_lqr_cost_max=12.0)
PRESETS["diverse"] = dict(
    PRESETS["tuned"],
    branching=6,
    diversity_resolution=[0.15, 0.03, 0.6, 0.15],
    leaf_substeps=50,
    substeps=5,
)
# A user's model file (tspfl swingup --model's default): the diverse search with linear tasks'
# automatic command ranges and no straightness penalty (a 2-link chain or a cart-pole has at
# most one joint to straighten, and penalizing it kept Drake's Acrobot from pumping).
PRESETS["model"] = dict(PRESETS["diverse"], straight_weight=0.0)
PRESETS["long"] = dict(PRESETS["diverse"], straight_weight=0.5, substeps=10)
# The task-space RRT (SearchConfig.algorithm "rrt") on the tuned preset's action grid, goal tests
# and re-integration, with reachability guidance.
PRESETS["rrt"] = dict(
    PRESETS["tuned"],
    algorithm="rrt",
    rrt_batch=256,
    rrt_goal_bias=0.2,
    rrt_extend_steps=8,
)
PRESETS["papap"] = dict(
    PRESETS["diverse"],
    pattern="PAPAP",
    branching=12,
    height_weight=1.0,
    leaf_substeps=200,
    substeps=10,
)
