"""Phase 2 of the rear-up, planned in the sagittal template: the problem the search solves
(start, goal, metric, contact constraints, the front-foot task in J̄'s null space) and the plan.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import ModelParameterError
from tspfl_drake.planning.problem import PlanningProblem, SearchResult
from tspfl_drake.planning.rollout import KernelRollout
from tspfl_drake.planning.search import plan
from tspfl_drake.rear_up.config import RearUpConfig
from tspfl_drake.rear_up.template import (
    BODY,
    FRONT_SHANK,
    FRONT_THIGH,
    ChainPose,
    body_low,
    body_outline_points,
    chain_points,
    chain_pose,
    coarse_body_outline,
    link_angles,
    link_points,
    make_sagittal_plant,
    pivot_force,
    pivot_point,
    rot,
    shank_capsule,
)
from tspfl_drake.rear_up.terrain import Terrain
from tspfl_drake.rear_up.weight_shift import WeightShift, weight_shift_trajectory
from tspfl_drake.robots.littledog_poses import sagittal_standing_pose
from tspfl_drake.robots.littledog_sagittal import SAGITTAL_LINK_NAMES, sagittal_parameters


class RearUpProblem(PlanningProblem):
    """Start, goal, metric, contact constraints and null-space task of the rear-up.

    See :mod:`tspfl_drake.rear_up`. ``assess`` returns the goal mask and the template's key points
    (front foot, front knee, front hip, back hip, back knee, body centre) and body pitch.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        config: RearUpConfig,
        q_start: np.ndarray | None = None,
        *,
        terrain: Terrain | None = None,
    ):
        self.config = config
        self.terrain = terrain or Terrain.flat()
        if q_start is None:
            q_start = (
                weight_shift_trajectory(config).q[-1]
                if config.weight_shift.enabled
                else sagittal_standing_pose()
            )
        self.q0 = np.array(q_start, dtype=float)
        params = sagittal_parameters()
        #: The quasi-static four-foot phases' kernel: the back foot pinned at the pivot.
        self.stance_kernel = PlanarChainKernel.from_plant(plant)
        #: The rear-up's kernel: with ``goal.rolling_feet`` the back feet roll (their centre at
        #: the pivot in the nominal stance, where the 3-D robot starts, moving foot_radius per
        #: radian of the passive joint: the weight shift has rolled them a little already).
        self.kernel = (
            PlanarChainKernel.from_plant(
                plant,
                rolling_radius=params.foot_radius,
                rolling_reference=float(sagittal_standing_pose()[0]),
            )
            if config.goal.rolling_feet
            else self.stance_kernel
        )
        if self.kernel.pattern != "PAAAA" or self.kernel.n != len(SAGITTAL_LINK_NAMES):
            raise ModelParameterError(
                f"the rear-up needs the sagittal LittleDog (PAAAA), got {self.kernel.pattern}"
            )
        links = {lk.name: lk for lk in params.links}
        self._thigh = np.array(links["front_thigh"].p_LoNext)  # front knee in the thigh frame
        self._shank = np.array(links["front_shank"].p_LoNext)  # front foot in the shank frame
        self.points = [
            (FRONT_SHANK, tuple(self._shank)),  # 0: front foot centre
            (FRONT_SHANK, (0.0, 0.0)),  # 1: front knee
            (FRONT_THIGH, (0.0, 0.0)),  # 2: front hip
            (BODY, (0.0, 0.0)),  # 3: back hip
            (BODY - 1, (0.0, 0.0)),  # 4: back knee
            (BODY, tuple(params.p_BodyLo_Bo)),  # 5: body centre (LittleDog's body frame)
        ]
        # The front shank's collision capsule (LittleDog's lower legs collide, the rest of the
        # robot does not): its axis ends in the shank frame and its radius.
        a, b, self._capsule_radius = shank_capsule()
        self._capsule = ((FRONT_SHANK, a), (FRONT_SHANK, b))
        self._p_BodyLo_Bo = np.array(params.p_BodyLo_Bo)
        self._radius = params.foot_radius
        self._actuated = self.kernel.actuated_indices
        self._front = np.array([FRONT_THIGH, FRONT_SHANK])
        self._front_cols = np.searchsorted(self._actuated, self._front)

    def pinned_view(self) -> RearUpProblem:
        """This problem on the pinned kernel (``stance_kernel``): the quasi-static four-foot
        phases' geometry, whose leg IK keeps the back foot at the pivot; itself if the
        problem's kernel is the pinned one."""
        if self.kernel is self.stance_kernel:
            return self
        view = copy.copy(self)
        view.kernel = self.stance_kernel
        return view

    def rollout(self, plant: MultibodyPlant, search) -> KernelRollout:
        """The search's rollout model on this problem's kernel (rolling feet or pinned)."""
        return KernelRollout(
            plant,
            dt=search.dt,
            substeps=search.substeps,
            sigma_threshold=search.sigma_threshold,
            kernel=self.kernel,
        )

    # -- PlanningProblem ---------------------------------------------------------------------

    def start(self):
        return self.q0.copy(), np.zeros_like(self.q0)

    def initial_stats(self):
        return dict(
            best_foot_clearance=-math.inf,
            best_body_pitch=-math.inf,
            best_goal_cost=math.inf,
        )

    def features(self, q, pose: ChainPose | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Key points (B, 6, 2) and body pitch nose-up (B,) of configurations q (``pose``: their
        :func:`~tspfl_drake.rear_up.template.chain_pose`, if already computed)."""
        q = np.atleast_2d(q)
        pose = pose or chain_pose(self.kernel, q)
        return chain_points(self.kernel, q, self.points, pose), -pose.theta[:, BODY]

    def goal_parts(self, q, v=None) -> dict[str, np.ndarray]:
        """Goal quantities: front-foot clearance and lead over the front hip (m), nose-up body
        pitch (rad), the COM's x ahead of the back feet (m); with ``v`` also the largest actuated
        joint speed (rad/s) and the COM angle's rate θ̇ = (z ẋ - x ż) / r² (rad/s)."""
        q = np.atleast_2d(q)
        pts, pitch = self.features(q)
        com, Jc, _ = self.kernel.com_terms(q, np.zeros_like(q) if v is None else np.atleast_2d(v))
        com = com - pivot_point(self.kernel, q)  # from the back feet's centre
        out = dict(
            foot_clearance=pts[:, 0, 1],
            foot_ahead=pts[:, 0, 0] - pts[:, 2, 0],
            body_pitch=pitch,
            com_x=com[:, 0],
        )
        if v is not None:
            v = np.atleast_2d(v)
            cdot = np.einsum("bij,bj->bi", Jc, v)
            cdot[:, 0] -= self.kernel.params.rolling_radius * v[:, 0]
            r2 = np.sum(com**2, axis=1)
            out["joint_speed"] = np.abs(v[:, self._actuated]).max(axis=1)
            out["com_rate"] = (com[:, 1] * cdot[:, 0] - com[:, 0] * cdot[:, 1]) / r2
        return out

    def goal_costs(self, g) -> np.ndarray:
        """How far each state is from the goal (0 = reached): each unmet requirement's shortfall
        over its scale, summed."""
        c = self.config.goal
        return (
            np.maximum(0.0, c.foot_clearance - g["foot_clearance"]) / c.foot_clearance
            + np.maximum(0.0, -g["foot_ahead"]) / 0.05
            + np.maximum(0.0, c.min_body_pitch - g["body_pitch"]) / max(c.min_body_pitch, 0.1)
            + np.maximum(0.0, g["joint_speed"] - c.goal_joint_speed) / max(c.goal_joint_speed, 1)
            + np.maximum(0.0, np.abs(g["com_rate"]) - c.goal_com_rate) / max(c.goal_com_rate, 0.1)
        )

    def assess(self, kernel, q, v):
        g = self.goal_parts(q, v)
        c = self.config.goal
        goal = (
            (g["foot_clearance"] >= c.foot_clearance)
            & (g["foot_ahead"] >= 0.0)
            & (g["body_pitch"] >= c.min_body_pitch)
            & (g["joint_speed"] <= c.goal_joint_speed)
            & (np.abs(g["com_rate"]) <= c.goal_com_rate)
        )
        return goal, g

    def record(self, stats, info):
        stats["best_foot_clearance"] = max(
            stats["best_foot_clearance"], float(info["foot_clearance"].max())
        )
        stats["best_body_pitch"] = max(stats["best_body_pitch"], float(info["body_pitch"].max()))
        stats["best_goal_cost"] = min(stats["best_goal_cost"], float(self.goal_costs(info).min()))

    def metric(self, q, v, info, stats):
        cost = self.goal_costs(info)
        lo, hi = float(cost.min()), float(cost.max())
        if hi - lo < 1e-15:
            return np.ones_like(cost)
        return 1.0 - (cost - lo) / (hi - lo)

    def contact_margins(self, q, v, u) -> dict[str, np.ndarray]:
        """Per state: pivot force F (B, 2) and clearances of the key points (m).

        Heights are above the template's origin (the ground is z = -foot_radius); with a step
        (``terrain.has_step``) also ``step_*``: the signed clearances of the front foot's
        sphere, the front shank's capsule, the knees and hips and the body's outline to it.
        ``step_body`` is exact where it is below ``goal.body_clearance`` and otherwise a lower
        bound above it, from the coarse outline
        (:func:`~tspfl_drake.rear_up.template.coarse_body_outline`).
        """
        q = np.atleast_2d(q)
        pose = chain_pose(self.kernel, q)  # shared by every point below
        pts, _ = self.features(q, pose)
        out = dict(
            force=pivot_force(self.kernel, q, v, u),
            foot_z=pts[:, 0, 1],
            knee_z=pts[:, 1, 1],
            hips_z=pts[:, 2:, 1].min(axis=1),
            body_low=body_low(self.kernel, q, self._p_BodyLo_Bo, pose),
        )
        if self.terrain.has_step:
            tr = self.terrain
            cap = chain_points(self.kernel, q, self._capsule, pose)
            # A lower bound from the coarse outline; the exact outline where that is too low.
            coarse, tol = coarse_body_outline()
            offsets = self._p_BodyLo_Bo + coarse
            body = tr.polygon_clearance(link_points(self.kernel, q, BODY, offsets, pose)) - tol
            near = body < self.config.goal.body_clearance
            if near.any():
                outline = body_outline_points(self.kernel, q[near], self._p_BodyLo_Bo)
                body[near] = tr.polygon_clearance(outline)
            out.update(
                step_foot=tr.point_clearance(pts[:, 0], self._radius),
                step_shank=tr.segment_clearance(cap[:, 0], cap[:, 1], self._capsule_radius),
                step_joints=tr.point_clearance(pts[:, 1:5]).min(axis=1),
                step_body=body,
            )
        return out

    def admissible(self, kernel, q, v, u, q_next, v_next):
        c = self.config.goal
        ok = np.ones(len(q), dtype=bool)
        for qq, vv in ((q, v), (q_next, v_next)):
            m = self.contact_margins(qq, vv, u)
            F = m["force"]
            mu = c.friction * c.friction_margin
            ok &= (F[:, 1] >= 0.0) & (np.abs(F[:, 0]) <= mu * F[:, 1])
            ok &= np.all(np.abs(vv[:, self._actuated]) <= c.max_joint_speed, axis=1)
            ok &= m["foot_z"] >= -c.foot_tolerance
            ok &= (m["knee_z"] >= c.knee_clearance) & (m["hips_z"] >= c.hip_clearance)
            ok &= m["body_low"] >= c.body_clearance
            if "step_foot" in m:
                ok &= m["step_foot"] >= -c.foot_tolerance
                ok &= m["step_shank"] >= 0.0
                ok &= m["step_joints"] >= c.knee_clearance
                ok &= m["step_body"] >= c.body_clearance
        return ok

    def q2dd_ref(self, q, v):
        if not self.config.foot_placement.enabled:
            return None
        return self.null_space_reference(q, v)

    def failure_summary(self, stats):
        return (
            f"best front-foot clearance {stats['best_foot_clearance']:.3f} m, best body pitch "
            f"{stats['best_body_pitch']:.3f} rad, best goal cost {stats['best_goal_cost']:.3f}"
        )

    # -- the null-space task -----------------------------------------------------------------

    def null_space_reference(self, q, v) -> np.ndarray:
        """q̈2_ref (B, 4): front-foot placement PD on the front leg, posture PD on the back leg.

        The front foot relative to the front hip, in body axes, is p = R(q4) t + R(q4 + q5) s
        (t: hip to knee, s: knee to foot), with Jacobian columns e(p), e(R(q4 + q5) s),
        e(r) = (r_z, -r_x), and p̈ = J q̈ - q̇4² R(q4) t - (q̇4 + q̇5)² R(q4 + q5) s. The PD
        acceleration a = kp (p* - p) - kd ṗ is mapped to (q̈4, q̈5) by a damped inverse of J
        (the foot moves straight to the target, away from the ground, rather than along the
        joint-space line).
        """
        q, v = np.atleast_2d(q), np.atleast_2d(v)
        return self.front_leg_reference(q, v, self.foot_target(q, v))

    def foot_target(self, q, v) -> np.ndarray:
        """The front foot's target relative to the front hip, body axes (B, 2), m: the rear-up's
        is ``foot_placement.target``, ahead of the hip and a little above it."""
        return np.broadcast_to(np.asarray(self.config.foot_placement.target, float), (len(q), 2))

    def world_to_hip(self, q, p_world: np.ndarray) -> np.ndarray:
        """Template points (B, 2) as vectors from the front hip in body axes (B, 2)."""
        hip = chain_points(self.kernel, q, [self.points[2]])[:, 0]
        theta = link_angles(self.kernel, q)[:, BODY]
        return rot(-theta, (np.asarray(p_world) - hip).T)

    def front_leg_reference(self, q, v, target) -> np.ndarray:
        """q̈2_ref (B, 4) driving the front foot to ``target`` (B, 2) (relative to the hip, body
        axes), posture PD on the back leg; see :meth:`null_space_reference`."""
        c = self.config.foot_placement
        i4, i5 = self._front
        a4, a45 = q[:, i4], q[:, i4] + q[:, i5]
        w4, w45 = v[:, i4], v[:, i4] + v[:, i5]
        r_t, r_s = rot(a4, self._thigh), rot(a45, self._shank)
        p = r_t + r_s
        J = np.stack([np.stack([p[:, 1], -p[:, 0]], 1), np.stack([r_s[:, 1], -r_s[:, 0]], 1)], 2)
        pdot = np.einsum("bij,bj->bi", J, v[:, [i4, i5]])
        bias = -(w4[:, None] ** 2 * r_t + w45[:, None] ** 2 * r_s)
        a = c.kp * (target - p) - c.kd * pdot - bias
        JT = np.transpose(J, (0, 2, 1))
        G = J @ JT + 1e-6 * np.eye(2)
        front = np.einsum("bij,bj->bi", JT, np.linalg.solve(G, a[..., None])[..., 0])
        idx = self._actuated
        ref = c.posture_kp * (self.q0[idx] - q[:, idx]) - c.posture_kd * v[:, idx]
        ref[:, self._front_cols] = front
        # Saturated: a servo-friendly, bounded joint acceleration (the foot's error is large at
        # lift-off, and the leg's Jacobian is poorly conditioned near the stretched stance).
        # Scaled as a whole per node, so the foot keeps its direction (lifts off the ground).
        peak = np.abs(ref).max(axis=1, keepdims=True)
        return ref * np.minimum(1.0, c.accel_max / np.maximum(peak, 1e-12))


@dataclass
class RearUpPlan:
    """A planned rear-up in the sagittal template (times in s, angles in rad, torques in N m).

    ``x[k]`` is the state at ``t[k]`` (5 positions then 5 velocities, ``SAGITTAL_JOINT_NAMES``
    order); ``u[k]`` the actuator input (4, back knee, back hip, front hip, front knee) held on
    [t[k], t[k+1]); ``v[k]`` the template command [θ̈, r̈] that produced it.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    v: np.ndarray
    stats: dict
    wall_s: float
    # Phase 1 (four feet down) that brings the robot from the stance to x[0]; None if phase 2
    # starts from the stance (RearUpConfig.weight_shift.enabled = False).
    weight_shift: WeightShift | None = None

    @property
    def duration(self) -> float:
        """Phase 2's duration (the planned rear-up), s."""
        return float(self.t[-1])


def plan_rear_up(
    config: RearUpConfig | None = None, *, plant: MultibodyPlant | None = None
) -> RearUpPlan:
    """Plans the rear-up with :func:`tspfl_drake.planning.search.plan` on the sagittal LittleDog.

    Args:
      config: settings; defaults to :class:`RearUpConfig` (seed in ``config.planner.seed``).
      plant: the continuous sagittal plant; built if None.
    Raises:
      NoPathFoundError: if no rear-up exists within the planner's limits, e.g. every command
        needs more torque than ``planner.torque_limit_scale`` times the effort limits allows.
    """
    config = (config or RearUpConfig()).validate()
    plant = plant or make_sagittal_plant()
    shift = weight_shift_trajectory(config) if config.weight_shift.enabled else None
    q_start = shift.q[-1] if shift is not None else sagittal_standing_pose()
    t0 = time.perf_counter()
    problem = RearUpProblem(plant, config, q_start)
    result: SearchResult = plan(
        plant, problem, config.planner, rollout=problem.rollout(plant, config.planner)
    )
    t = np.concatenate([[0.0], np.cumsum(result.durations)])
    return RearUpPlan(
        t=t,
        x=result.x,
        u=result.u,
        v=result.v,
        stats=result.stats,
        wall_s=time.perf_counter() - t0,
        weight_shift=shift,
    )
