"""The N-link pendulum swing-up (Sec. VI): its problem for the search, and the planner entry
points :func:`plan_swingup` and :func:`plan_swingup_with_restarts`.

Start: hanging straight down at rest. Goal: the wrapped COM angle from upright within
``goal_angle_tol`` and the COM distance at least ``goal_distance_fraction`` of the straight
chain's. Metric: the energy difference to the goal plus the straightness penalty (and the
optional COM-height term). Everything is read from the plant, nothing retyped.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from tspfl_drake.control.balance import upright_lqr
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import ModelParameterError, StartStateError
from tspfl_drake.files import software
from tspfl_drake.planning.config import PlannerConfig
from tspfl_drake.planning.paths import hermite_samples
from tspfl_drake.planning.problem import PlanningProblem, SearchResult
from tspfl_drake.planning.rollout import KernelRollout, RolloutModel
from tspfl_drake.planning.search import plan
from tspfl_drake.robots.actuation import actuated_velocity_mask, joint_pattern, require_actuators
from tspfl_drake.robots.chain import (
    PRISMATIC,
    REVOLUTE,
    chain_kinematics,
    chain_pivot,
    read_planar_chain,
)
from tspfl_drake.robots.loading import make_pendulum_plant
from tspfl_drake.robots.model_file import recorded_file
from tspfl_drake.robots.model_file import sha256 as model_sha256
from tspfl_drake.robots.pendulum import PendulumSpec, paper_pendulum
from tspfl_drake.values import wrap_angle


class ChainProblem(PlanningProblem):
    """Goal test and metric of the N-link swing-up, from the plant (nothing retyped).

    Start: hanging straight down at rest (the model's zero configuration). Goal: the wrapped
    angle from upright of the pendulum's COM about its base joint within ``goal_angle_tol``
    and its distance at least ``goal_distance_fraction`` of the straight pendulum's (and, on a
    cart, every prismatic coordinate within ±``cart_box``). Metric: the energy difference to
    the goal plus the straightness penalty (and the cart's). The pendulum is the chain from its
    first revolute joint on: the whole chain for a pendulum hanging from the world, the pole
    of a cart-pole; bodies welded to the world are not part of it.
    """

    def __init__(self, plant, config: PlannerConfig, start=None):
        ctx = plant.CreateDefaultContext()  # all angles zero: hanging straight down at rest
        self.n = plant.num_positions()
        self._plant, self._lqr = plant, None
        self._actuated = np.flatnonzero(actuated_velocity_mask(plant))
        self.chain = read_planar_chain(plant)
        self._start = None if start is None else check_start(plant, start)
        if start is None:
            check_default_start(plant, self.chain)
        self.cart = np.flatnonzero(self.chain.joint_type == PRISMATIC)
        revolute = np.flatnonzero(self.chain.joint_type == REVOLUTE)
        if revolute.size == 0:
            raise ModelParameterError(
                "a swing-up needs a pendulum: the chain has no revolute joint"
            )
        self.hinge = int(revolute[0])
        fixed = plant.CalcTotalMass(ctx) - float(self.chain.mass.sum())
        # A chain hanging from the world with nothing of mass welded to it: the plant's own
        # COM and energies are the pendulum's. Otherwise the kernel measures the pendulum part.
        self.general = bool(self.cart.size) or fixed > 1e-12 * plant.CalcTotalMass(ctx)
        self.config = config
        if self.general:
            self._init_general(config)
            return
        pivot = chain_pivot(plant)
        d = plant.CalcCenterOfMassPositionInWorld(ctx) - pivot
        check_hangs_down(math.atan2(d[0], d[2]))
        # The straight chain's COM distance from the pivot is the same hanging and upright.
        self.r_max = float(np.linalg.norm(d))
        # Upright at rest lifts the COM by 2 r_max above its hanging height.
        lift = plant.CalcTotalMass(ctx) * np.linalg.norm(plant.gravity_field().gravity_vector())
        self.energy_goal = plant.CalcPotentialEnergy(ctx) + lift * 2.0 * self.r_max
        self.energy_span = lift * 2.0 * self.r_max + 1e-12  # goal minus start: normalizes cost
        self.config = config
        w = np.zeros(self.n)
        if self.n > 1:
            w[1:] = config.straight_weight * (self.n - np.arange(1, self.n)) / (self.n - 1)
        self.straight_weights = w

    def _init_general(self, config):
        """Goal and metric constants of a pendulum on a cart or under a welded base."""
        self._kernel = PlanarChainKernel.from_plant(self._plant)
        zero = np.zeros((1, self.n))
        angle, r, _, _ = self.pendulum_state(zero, zero)
        check_hangs_down(float(angle[0]))
        self.r_max = float(r[0])
        up = zero.copy()
        up[0, self.hinge] = math.pi
        e_hang = float(self.pendulum_energy(zero, zero)[0])
        self.energy_goal = float(self.pendulum_energy(up, zero)[0])
        self.energy_span = self.energy_goal - e_hang + 1e-12
        w = np.zeros(self.n)
        pend = [k for k in range(self.hinge + 1, self.n) if self.chain.joint_type[k] == REVOLUTE]
        m = len(pend) + 1
        for i, k in enumerate(pend, start=1):
            w[k] = config.straight_weight * (m - i) / (m - 1)
        self.straight_weights = w

    def action_spans(self, p: int):
        """A linear task's command half-ranges (``SwingupGoal.task_accel_max``; automatic from
        the effort limits at the hanging rest when 0); None for the COM task."""
        _, C = swingup_task(self._plant, self.config)
        if C is None:
            return None
        if self.config.task_accel_max > 0:
            return np.full(p, self.config.task_accel_max)
        ctx = self._plant.CreateDefaultContext()
        M = self._plant.CalcMassMatrix(ctx)
        G = np.linalg.pinv(C @ np.linalg.solve(M, self._plant.MakeActuationMatrix()))
        limits = np.asarray(self._plant.GetEffortUpperLimits(), dtype=float)
        return np.full(p, float(np.min(limits / np.abs(G).sum(axis=1))))

    def pendulum_state(self, q, v):
        """(wrapped angle from up, distance, their rates) of the pendulum's COM about its base
        joint, for a batch: the general path's measures (see the class docstring)."""
        kin = chain_kinematics(self.chain, q, v)
        m = self.chain.mass[self.hinge :]
        mp = float(m.sum())
        p = (kin["com"][:, self.hinge :] * m[None, :, None]).sum(axis=1) / mp
        pd = (kin["com_velocity"][:, self.hinge :] * m[None, :, None]).sum(axis=1) / mp
        d = p - kin["joint"][:, self.hinge]
        dd = pd - kin["joint_velocity"][:, self.hinge]
        r2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
        r = np.sqrt(r2)
        angle = np.arctan2(d[:, 0], d[:, 1])  # = atan2(-x, -z) - π, wrapped
        rate = (d[:, 1] * dd[:, 0] - d[:, 0] * dd[:, 1]) / r2
        return angle, r, rate, np.sum(d * dd, axis=1) / r

    def pendulum_energy(self, q, v) -> np.ndarray:
        """Energy (J) of the pendulum seen from its moving base joint, for a batch: the kinetic
        energy of its segments relative to the base joint's velocity plus their potential
        energy. A cart's own motion does not count, so the search is not rewarded for driving
        the cart fast; for a pendulum hanging from the world it is the pendulum's energy."""
        c = self.chain
        kin = chain_kinematics(c, q, v)
        h = self.hinge
        m, inertia = c.mass[h:], c.inertia[h:]
        rel = kin["com_velocity"][:, h:] - kin["joint_velocity"][:, h : h + 1]
        omega = kin["omega"][:, h:]
        ke = 0.5 * (np.sum(m * np.sum(rel * rel, axis=2), axis=1) + omega**2 @ inertia)
        ke = ke + 0.5 * (np.asarray(v)[:, h:] ** 2) @ c.reflected_inertia[h:]
        pe = -np.sum(m * (kin["com"][:, h:] @ c.gravity), axis=1)
        return ke + pe

    def _general_info(self, kernel, q, v):
        state = self.pendulum_state(q, v)
        return self.pendulum_energy(q, v), state[0], state[1], state

    def start(self):
        if self._start is not None:
            return self._start[: self.n].copy(), self._start[self.n :].copy()
        return np.zeros(self.n), np.zeros(self.n)

    def initial_stats(self):
        # upright_distance_fraction: the largest COM distance (over the straight chain's) of any
        # child inside the goal's angle window; below goal_distance_fraction = arrived folded.
        return dict(
            best_metric_cost=math.inf, min_angle_error=math.inf, upright_distance_fraction=0.0
        )

    def assess(self, kernel, q, v):
        if self.general:
            energy, angle, r, extra = self._general_info(kernel, q, v)
        else:
            energy, angle, r, extra = _energy_and_com(kernel, q, v)
        goal = self.goal_reached(angle, r)
        if self.cart.size and goal.any():
            goal &= np.all(np.abs(q[:, self.cart]) <= self.config.cart_box, axis=1)
        if self.config.goal_rate_max > 0 and goal.any():
            hit = np.flatnonzero(goal)
            if self.general:
                rate = np.abs(self.pendulum_state(q[hit], v[hit])[2])
            else:
                rate = np.abs(com_angular_rate(kernel, q[hit], v[hit]))
            goal[hit[rate > self.config.goal_rate_max]] = False
        if self.config.goal_lqr_cost_max > 0 and goal.any():
            hit = np.flatnonzero(goal)
            goal[hit[self.lqr_cost(q[hit], v[hit]) > self.config.goal_lqr_cost_max]] = False
        # info: energy, COM angle, COM distance, and what task_state_of builds the task state
        # from (the COM's position and velocity, or the general path's pendulum state).
        return goal, (energy, angle, r, extra)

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
        angles = np.flatnonzero(self.chain.joint_type == REVOLUTE)
        e[:, angles] = wrap_angle(e[:, angles])
        return np.einsum("bi,ij,bj->b", e, self._lqr.S, e)

    def record(self, stats, info):
        angle, r = info[1], info[2]
        stats["min_angle_error"] = min(stats["min_angle_error"], float(np.min(np.abs(angle))))
        up = np.abs(angle) <= self.config.goal_angle_tol
        if up.any():
            stats["upright_distance_fraction"] = max(
                stats["upright_distance_fraction"], float(r[up].max() / self.r_max)
            )

    def near_goal(self, info):
        return np.abs(info[1]) < 1.0

    #: Margins of :meth:`near_goal_interval`'s screen: the interpolated COM angle within this
    #: many rad of the goal's window and its distance within this fraction of the straight
    #: chain's. Measured on PAPAP searches (seeds 0-4, goal windows widened to 0.3 rad and 0.8):
    #: margins a tenth of these kept every one of 2365 children whose interval enters it.
    NEAR_ANGLE_MARGIN = 0.1
    NEAR_DISTANCE_MARGIN = 0.05

    def near_goal_interval(self, kernel, parents, level, info):
        """:meth:`near_goal`'s children (COM within 1 rad of upright) whose interval can enter
        the goal window: the COM angle and distance, interpolated by a cubic Hermite from both
        ends of the interval (values and rates), come within the margins above of the goal's
        angle and distance at one of ``HERMITE_SAMPLES`` points. On PAPAP searches this screen
        keeps about 1 % of the near children (docs/planner.md)."""
        near = self.near_goal(info)
        idx = np.flatnonzero(near)
        if len(idx) == 0:
            return near
        par = level["parent"][idx]
        if len(idx) > len(parents["q"]):  # fewer parents than children: each parent once
            a = self.task_state(kernel, parents["q"], parents["v"])[par]
        else:
            a = self.task_state(kernel, parents["q"][par], parents["v"][par])
        b = self.task_state_of(kernel, level["q"], level["v"], info, idx)
        dt = self.config.dt
        end = a[:, 0] + wrap_angle(b[:, 0] - a[:, 0])  # the angle unwrapped along the interval
        angle = wrap_angle(hermite_samples(a[:, 0], a[:, 2], end, b[:, 2], dt))
        r = hermite_samples(a[:, 1], a[:, 3], b[:, 1], b[:, 3], dt)
        tol, fraction = self.goal_window()
        may = np.any(
            (np.abs(angle) <= tol + self.NEAR_ANGLE_MARGIN)
            & (r >= (fraction - self.NEAR_DISTANCE_MARGIN) * self.r_max),
            axis=0,
        )
        out = np.zeros(len(near), dtype=bool)
        out[idx[may]] = True
        return out

    task_state_names = ("COM angle (rad)", "COM distance (m)", "its rate (rad/s)", "rate (m/s)")

    def task_state(self, kernel, q, v):
        if self.general:
            return np.column_stack(self.pendulum_state(q, v))
        return com_task_state(kernel, q, v)

    def task_state_of(self, kernel, q, v, info, rows=slice(None)):
        """:meth:`task_state` from :meth:`assess`'s ``info`` (no second pass over the chain)."""
        if self.general:
            return np.column_stack([a[rows] for a in info[3]])
        com, dd = info[3]
        return _task_from_com(kernel, com[rows], dd[rows])

    def metric(self, q, v, info, stats):
        energy = info[0]
        cost_raw = np.abs(energy - self.energy_goal) / self.energy_span
        stats["best_metric_cost"] = min(stats["best_metric_cost"], float(cost_raw.min()))
        return self.energy_metric(energy, q, com=info[1:3])

    def _paper_links(self) -> bool:
        """Whether the chain's links have the paper pendulum's masses and joint-to-joint
        lengths (the last link has no next joint)."""
        spec = PendulumSpec(pattern="P" * self.n)
        lengths = np.linalg.norm(self.chain.link_vector[:-1], axis=-1)
        return bool(
            np.allclose(self.chain.mass, spec.link("masses"))
            and np.allclose(lengths, spec.link("lengths")[:-1])
        )

    def failure_summary(self, stats):
        text = (
            f"closest wrapped COM angle {stats['min_angle_error']:.3f} rad, best energy cost "
            f"{stats['best_metric_cost']:.3f}"
        )
        rejected, simulated = stats.get("rejected_torque", 0), stats.get("nodes_simulated", 0)
        n = self.n
        weak = float(np.min(self._plant.GetEffortUpperLimits(), initial=np.inf)) < 2 * (n / 5) ** 2
        weak = weak and self._paper_links()  # the equal-authority rule is the paper pendulum's
        stuck = stats["min_angle_error"] > math.pi - 0.05 and rejected > 5 * simulated
        if stuck and (self.general or not weak):  # the grid asks more than the limits give
            c = self.config
            text += (
                f"; the chain never left the hanging rest: {rejected} of "
                f"{rejected + simulated} children exceeded the torque limits, so the COM task's "
                f"commands (up to {c.angle_accel_max:g} rad/s² and {c.distance_accel_max:g} "
                "m/s²) ask more than the limits give at rest: raise the limits (tspfl swingup "
                "--torque-limit) or lower angle_accel_max and distance_accel_max (a "
                "PlannerConfig YAML file given to --config)"
            )
        elif stuck:  # a pendulum below the paper's authority (the equal-authority rule)
            text += (
                f"; the chain never left the hanging rest: {rejected} of "
                f"{rejected + simulated} children exceeded the torque limits (a chain of {n} "
                f"links needs about 2·({n}/5)² = {2 * (n / 5) ** 2:.2g} N m for the paper's "
                "authority; tspfl swingup --torque-limit)"
            )
        refined_out = stats.get("refine_rejected", 0)
        if refined_out:
            text += (
                f"; {refined_out} goal hit(s) of the search's rollout missed the goal or a limit "
                f"when re-integrated with {self.config.refine_substeps} substeps per step (the "
                f"search integrates too coarsely for this chain: raise substeps from "
                f"{self.config.substeps}, e.g. 'substeps: {2 * self.config.substeps}' in a "
                "PlannerConfig YAML file given to tspfl swingup --config)"
            )
        grown = stats.get("growth_rejected", 0)
        if grown:
            least = stats["growth_rejected_min"]
            text += (
                f"; {grown} goal path(s) amplify an error in the start state more than "
                f"growth_max = {self.config.growth_max:g}-fold, so Drake's re-simulation would "
                "reach or miss the goal by rounding ("
                + (
                    f"the least {least:.1e})"
                    if math.isfinite(least)
                    else "each runs along a joint limit: a state 1e-7 away leaves it)"
                )
            )
        fraction = stats["upright_distance_fraction"]
        if 0 < fraction < self.config.goal_distance_fraction:
            text += (
                f"; inside the angle window the COM distance reached only "
                f"{stats['upright_distance_fraction']:.3f} of the straight chain's "
                f"({self.config.goal_distance_fraction} needed: the chain arrived folded)"
            )
        return text

    def goal_window(self) -> tuple[float, float]:
        """The goal's COM angle tolerance (rad) and distance fraction, its margin applied."""
        c = self.config
        if c.goal_margin == 0:  # the paper's goal (as published, no margin arithmetic)
            return c.goal_angle_tol, c.goal_distance_fraction
        return (
            c.goal_angle_tol * (1.0 - c.goal_margin),
            c.goal_distance_fraction + c.goal_margin * (1.0 - c.goal_distance_fraction),
        )

    def goal_reached(self, com_angle_wrapped: np.ndarray, r: np.ndarray) -> np.ndarray:
        tol, fraction = self.goal_window()
        return (np.abs(com_angle_wrapped) <= tol) & (r >= fraction * self.r_max)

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
        if self.cart.size:
            cost = cost + self.config.cart_weight * np.sum(
                (q[:, self.cart] / self.config.cart_box) ** 2, axis=1
            )
        lo, hi = float(cost.min()), float(cost.max())
        if hi - lo < 1e-15:
            return np.ones_like(cost)
        return 1.0 - (cost - lo) / (hi - lo)


def check_hangs_down(angle: float) -> None:
    """Refuses a model whose zero configuration does not hang straight down: ``angle`` is its
    pendulum's COM angle from upright there (rad)."""
    if not abs(abs(angle) - math.pi) < 1e-6:
        raise ModelParameterError(
            "the swing-up starts hanging straight down at rest, so the model's zero "
            f"configuration must hang straight down; its pendulum's COM is {angle:.3g} "
            "rad from upright there, not π (the links must point along -z at zero)"
        )


def check_default_start(plant, chain) -> None:
    """Refuses a model whose hanging rest (every position zero; ``chain`` is its
    :func:`~tspfl_drake.robots.chain.read_planar_chain`, one position per joint) is outside
    its joint limits: the swing-up's default start, so no child of it could keep the limits."""
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    out = np.flatnonzero((lo > 0) | (hi < 0))
    if out.size:
        k = int(out[0])
        raise StartStateError(
            f"the swing-up starts hanging at rest with every position zero, but position {k} "
            f"(joint {chain.joint_names[k]!r}) has joint limits [{lo[k]:.6g}, {hi[k]:.6g}], "
            "which exclude 0 (widen the limits, or plan from a state inside them: start=..., "
            "--start)"
        )


def check_start(plant, start) -> np.ndarray:
    """``start`` as the state [q, v] (2n,) a search may start from.

    Raises:
      StartStateError: it has the wrong size, NaN or inf, or positions outside the joint
        limits (the message names the entries).
    """
    n = plant.num_positions()
    try:
        x = np.asarray(start, dtype=float)
    except (TypeError, ValueError) as e:
        raise StartStateError(
            f"the start state must be numbers [q, v], got {start!r}: {e}"
        ) from None
    if x.ndim != 1:  # a (2, n) array is not [q, v] flattened by chance
        raise StartStateError(f"the start state must be a flat [q, v], got shape {x.shape}")
    if x.size != 2 * n:
        raise StartStateError(
            f"the start state has {x.size} entries; the {joint_pattern(plant)} chain needs "
            f"{2 * n} (its {n} positions, then its {n} velocities)"
        )
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise StartStateError(f"the start state has NaN or inf at entries {bad.tolist()}: {x}")
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    out = np.flatnonzero((x[:n] < lo) | (x[:n] > hi))
    if out.size:
        k = int(out[0])
        raise StartStateError(
            f"the start state's position {k} is {x[k]:.6g}, outside its joint limits "
            f"[{lo[k]:.6g}, {hi[k]:.6g}]"
        )
    return x


def com_task_state(kernel, q, v) -> np.ndarray:
    """[wrapped COM angle from up, COM distance, their time derivatives] (B, 4) for a batch:
    ComAngleLength's y (angle wrapped to (-π, π]) and ẏ = J q̇ (the tests check both against
    the plant)."""
    _, com, dd = kernel.energy_and_com(q, v)
    return _task_from_com(kernel, com, dd)


def _task_from_com(kernel, com, dd) -> np.ndarray:
    """:func:`com_task_state` from the COM's position and velocity (B, 2)."""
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
    """Total energy (J) and COM polar coordinates [wrapped angle from up, distance] of a batch,
    and the COM's position and velocity."""
    energy, com, dd = kernel.energy_and_com(q, v)
    d = com - kernel.params.joint_origin
    angle = wrap_angle(np.arctan2(-d[:, 0], -d[:, 1]) - math.pi)
    return energy, angle, np.hypot(d[:, 0], d[:, 1]), (com, dd)


def plan_swingup(
    plant,
    config: PlannerConfig,
    *,
    rollout: RolloutModel | None = None,
    actions: np.ndarray | None = None,
    progress: Callable[[int, dict], None] | None = None,
    start=None,
) -> SearchResult:
    """Algorithm 1 + 2 from the hanging rest state (or ``start``) to the COM-upright goal.

    Args:
      plant: the finalized (continuous) pendulum plant.
      config: planner settings (validated here).
      start: the state [q, v] to plan from (default: hanging at rest), e.g. where the robot
        is now (:func:`check_start`: the right size, finite, within the joint limits).
      rollout: the dynamics; defaults to :class:`KernelRollout`.
      actions: the discrete commands handed to ``rollout.torques``; defaults to
        ``config.actions()`` (task-space accelerations). A rollout that interprets commands
        differently (e.g. joint accelerations, benchmarks/bench_planner.py) can pass its own.
      progress: called after every depth with ``(depth, stats)``.
    Raises:
      NoPathFoundError: with diagnostics in ``.stats`` if the depth limit is reached or every
        child is rejected.
      StartStateError: a bad ``start``.
    """
    if not isinstance(config, PlannerConfig):
        raise TypeError(
            f"config must be a PlannerConfig (PlannerConfig.preset(...)), got "
            f"{type(config).__name__}"
        )
    config.validate()
    require_actuators(plant, "the swing-up planner")
    if joint_pattern(plant) != config.pattern:
        raise ValueError(
            f"PlannerConfig.pattern is {config.pattern!r} but the plant is "
            f"{joint_pattern(plant)!r}: the plan's record would name the wrong pendulum"
        )
    _, C = swingup_task(plant, config)
    if rollout is None and C is not None:
        rollout = KernelRollout(
            plant,
            dt=config.dt,
            substeps=config.substeps,
            sigma_threshold=config.sigma_threshold,
            task=C,
        )
    return plan(
        plant,
        ChainProblem(plant, config, start),
        config,
        rollout=rollout,
        actions=actions,
        progress=progress,
    )


def swingup_task(plant, config) -> tuple[str, np.ndarray | None]:
    """The task the swing-up search commands (``SwingupGoal.task``, "auto" resolved) and its
    matrix C for a linear task y = C q (None for the COM task).

    Raises:
      ValueError: the task would have more than two outputs (the search's grid is N^p).
    """
    chain = read_planar_chain(plant)
    name = config.task
    if name == "auto":
        cart = bool(np.any(chain.joint_type == PRISMATIC))
        name = "actuated" if cart or plant.num_actuators() < 2 else "com"
    if name == "com":
        return name, None
    mask = actuated_velocity_mask(plant)
    rows = np.flatnonzero(mask if name == "actuated" else ~mask)
    if not 1 <= rows.size <= 2:
        raise ValueError(
            f"SwingupGoal.task {name!r} has {rows.size} outputs on the {joint_pattern(plant)} "
            "chain; the search commands one or two task outputs (choose another task, e.g. com)"
        )
    return name, np.eye(plant.num_positions())[rows]


def swingup_meta(config, result, spec=None, *, model=None, plant=None, start=None) -> dict:
    """``meta`` of a swing-up plan (JSON-ready): the problem, the planner parameters, the seed
    and the search statistics.

    The problem records what the plan was made for, so that it is never judged or run on
    another model: the pendulum ``spec`` (by default the paper's of ``config.pattern``; read
    back by :meth:`~tspfl_drake.planning.plan.Plan.pendulum_spec`), or the model file
    ``model`` (a :class:`~tspfl_drake.robots.model_file.ModelFile`; its path or URL, SHA-256,
    torque limit and the plant's effort and position limits); and the task the search
    commanded (its matrix C for a linear task; ``plant`` is needed to resolve it, default: the
    pendulum's plant); the ``start`` state if the search did not start hanging at rest.
    """
    if model is not None:
        if plant is None:
            raise ValueError("swingup_meta(model=...) needs the model's plant")
        problem = dict(
            pattern=config.pattern,
            model=dict(
                file=recorded_file(model.file),
                sha256=model_sha256(model.file),
                torque_limit=model.torque_limit,
            ),
            effort_limits=[float(x) for x in plant.GetEffortUpperLimits()],
            position_lower=[float(x) for x in plant.GetPositionLowerLimits()],
            position_upper=[float(x) for x in plant.GetPositionUpperLimits()],
        )
    else:
        spec = spec if spec is not None else paper_pendulum(config.pattern)
        if spec.pattern != config.pattern:
            raise ValueError(f"spec is for {spec.pattern}, the planner for {config.pattern}")
        problem = dict(
            pattern=config.pattern,
            masses=spec.link("masses"),
            lengths=spec.link("lengths"),
            inertias=spec.link("inertias"),
            com_fractions=spec.link("com_fractions"),
            name=spec.name,
            torque_limit=spec.torque_limit,
            joint_limit=spec.joint_limit,
        )
    problem.update(
        start="hanging at rest" if start is None else [float(x) for x in np.ravel(start)],
        goal=dict(angle_tol=config.goal_angle_tol, distance_fraction=config.goal_distance_fraction),
    )
    if config.task != "com":
        name, C = swingup_task(plant if plant is not None else make_pendulum_plant(spec), config)
        if C is not None:
            problem["task"] = dict(name=name, C=C.tolist())
            problem["goal"]["cart_box"] = config.cart_box
    meta = dict(
        problem=problem,
        planner=asdict(config),
        seed=config.seed,
        stats={k: v for k, v in result.stats.items() if k != "leaves_per_depth"},
        software=software(),
    )
    return json.loads(json.dumps(meta))
