"""LittleDog rear-up: planned in the sagittal template, executed on the 3-D robot (Sec. VII-C).

The paper's motivating application: LittleDog modelled in the sagittal plane as the 5-link
PAAAA chain of :mod:`tspfl_drake.littledog` (the back feet are the passive pivot), planned with
the COM angle + length template (:class:`~tspfl_drake.task_space.ComAngleLength`) and the
task-space planner (:func:`tspfl_drake.planner.plan`), with the null space of J̄ used for foot
placement (Theorem 2).

The motion has three parts, as a quadruped rears up:

1. **Weight shift** (:func:`weight_shift_trajectory`, four feet on the ground, quasi-static,
   ``weight_shift_duration`` s plus a ``weight_shift_settle``): the body moves back and pitches
   nose-up until the whole-robot COM is just ahead of the back feet (at most
   ``weight_shift_com_x``), solved by analytic two-link leg IK (:func:`leg_ik`) with both feet
   fixed, within joint-limit margins. From the nominal stance the COM is far ahead of the back
   feet, so a template pinned there would start falling forward at once; after the shift
   gravity's moment about the back feet is small.
2. **Rear-up** (:class:`RearUpProblem`, the paper's template): from the weight-shift pose at
   rest, Algorithms 1 + 2 on the sagittal chain plan until the front foot's sphere is at least
   ``foot_clearance`` above the ground, its centre ahead of the front hip ("in front of the
   body"), the body pitched nose-up by at least ``min_body_pitch``, every joint slower than
   ``goal_joint_speed`` and the COM turning slower than ``goal_com_rate`` about the back feet.
   The sagittal pivot is the back foot's centre, so the ground is at z = -foot_radius and the
   front foot's clearance equals its centre's z. The template ignores contact, so the problem
   adds, on every interval (at its start and end, with the held torque):

   * the ground only pushes on the back feet: with the COM acceleration a = J_c v̇ + J̇_c v, the
     pivot force is F = m (a - g) and must satisfy F_z >= 0 and |F_x| <= μ F_z (μ the ground's
     friction, :data:`~tspfl_drake.littledog.GROUND_FRICTION`);
   * nothing enters the ground: the front foot centre stays above z = -``foot_tolerance``, the
     knees above ``knee_clearance``, the hips and body centre above ``hip_clearance`` and the
     body's outline (:func:`body_outline`) above ``body_clearance``.

   The minimum-norm TS-PFL solution leaves the light front leg to gravity (its foot sinks into
   the ground for every template command), so the null space does the foot placement: a PD law
   on the front foot's position relative to the front hip (target ahead of the hip, its
   acceleration capped at ``null_space_accel_max``) and a weak posture PD on the back leg give
   q̈2_ref, which enters as α (I - J̄⁺J̄) q̈2_ref and leaves the COM motion untouched
   (:func:`null_space_comparison` shows it).
3. **Landing** (``land_time`` s): the front hip and knee return to their weight-shift angles
   (back legs held as the plan ends), putting the front feet down before the forward drift
   lands the robot on them; then the pose is held for ``hold`` s.

**Execution** (:func:`simulate_littledog`): the discrete 3-D plant (SAP contact, ground box) with
LittleDog's joints position-controlled by MultibodyPlant's own JointActuator PD gains; the
desired state is the plan mapped to the 12 joints (legs mirrored, hip roll 0) and the feedforward
is the plan's torque split equally between left and right. We use the actuator PD rather than a
PD LeafSystem because SAP integrates the PD forces implicitly (stiff gains stay stable at 1 ms,
no algebraic loop through a controller) and clamps PD + feedforward together at the effort limit,
as a position-controlled servo does. :func:`run_rear_up` plans, executes, re-simulates the plan
on the sagittal plant and reports the metrics of both (:class:`RearUpResult`).
"""

from __future__ import annotations

import functools
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.kernel import PlanarChainKernel
from tspfl_drake.littledog import (
    GROUND_FRICTION,
    LEGS,
    LITTLEDOG_MODEL_NAME,
    SAGITTAL_LINK_NAMES,
    add_littledog_sagittal,
    littledog_joint_type,
    littledog_leg_geometry,
    littledog_standing_joint_angles,
    make_littledog_plant,
    sagittal_parameters,
    sagittal_standing_pose,
    sagittal_to_littledog_joints,
    set_littledog_from_sagittal,
)
from tspfl_drake.planner import PlannerConfig, PlanningProblem, SearchResult, plan

#: Chain index of the sagittal body link and of the front thigh / shank.
_BODY = SAGITTAL_LINK_NAMES.index("body")
_FRONT_THIGH = SAGITTAL_LINK_NAMES.index("front_thigh")
_FRONT_SHANK = SAGITTAL_LINK_NAMES.index("front_shank")

#: Planner settings of the rear-up (the search itself is the paper's Algorithms 1 + 2). The
#: template moves fast -- the light legs reach their targets in a few hundredths of a second
#: and the unsupported chain falls forward at ~35 rad/s² in COM angle -- so the step is short
#: (20 ms) and the command grid wide; de-duplication and refinement as in the "tuned" preset.
REAR_UP_PLANNER = dict(
    angle_accel_max=8.0,
    distance_accel_max=2.0,
    dt=0.04,
    depth_limit=30,
    substeps=10,
    dedup_resolution=1e-6,
    refine_substeps=100,
)


def rear_up_planner_config(**overrides) -> PlannerConfig:
    """:data:`REAR_UP_PLANNER` with ``overrides`` (any :class:`PlannerConfig` field)."""
    return PlannerConfig(**{**REAR_UP_PLANNER, **overrides})


@dataclass
class RearUpConfig:
    """Everything the rear-up pipeline reads; lengths in m, angles in rad, times in s."""

    # Goal: front-foot clearance above the ground, body pitch nose-up.
    foot_clearance: float = 0.10
    min_body_pitch: float = 0.1
    # Contact constraints of the template (see the module docstring): the pivot force stays
    # within friction_margin times the ground's friction cone. (The template's own forward fall
    # from the stance already needs |F_x| / F_z ~ 0.75, so margins below ~0.95 find no plan.)
    friction: float = GROUND_FRICTION
    friction_margin: float = 1.0
    foot_tolerance: float = 5e-4
    knee_clearance: float = 0.02
    hip_clearance: float = 0.04
    # Joint-speed cap of the actuated joints (rad/s) in the plan: a motion the 3-D robot's
    # position servos, limited to their effort limits, can follow.
    max_joint_speed: float = 25.0
    # Goal of phase 2 beyond the pose: the robot nearly at rest, every actuated joint slower
    # than goal_joint_speed (rad/s) and the COM angle about the back feet turning slower than
    # goal_com_rate (rad/s), so it is not already falling hard when the plan ends.
    goal_joint_speed: float = 5.0
    goal_com_rate: float = 1.5
    # Null-space task (Theorem 2): front foot toward foot_target (relative to the front hip,
    # body frame: x forward, z up) with foot_kp, foot_kd (1/s², 1/s); back leg toward the stance
    # with posture_kp, posture_kd. null_space=False plans with the minimum-norm solution only.
    null_space: bool = True
    foot_target: tuple[float, float] = (0.10, 0.03)
    foot_kp: float = 64.0
    foot_kd: float = 16.0
    posture_kp: float = 36.0
    posture_kd: float = 12.0
    # Bound on each joint's null-space reference acceleration |q̈2_ref| (rad/s²).
    null_space_accel_max: float = 80.0
    # Planner settings (seed included).
    planner: PlannerConfig = field(default_factory=rear_up_planner_config)
    # 3-D execution: plant step, actuator PD gains (N m/rad, N m s/rad), feedforward on/off,
    # the time to bring the joints to rest after the plan, how long that pose is then held, and
    # the log period.
    time_step: float = 1e-3
    pd_kp: float = 300.0
    pd_kd: float = 3.0
    feedforward: bool = True
    stop_time: float = 0.1
    # After a two-phase plan: put the front feet back down, returning to the weight-shift pose
    # in land_time s (0 = bring the joints to rest in stop_time s and hold that pose instead).
    land_time: float = 0.12
    hold: float = 0.5
    log_period: float = 2e-3
    # "Fell": body frame below fall_height, or |roll| / |pitch| beyond these.
    fall_height: float = 0.06
    fall_roll: float = 0.6
    fall_pitch: float = 1.2
    # Phase 1 (weight shift, four feet down): motion time, rest before phase 2, sample period
    # (s); the end pose's COM is at most weight_shift_com_x (m) ahead of the back feet, with
    # pitch up to weight_shift_max_pitch (rad), joint-limit margin (rad), knees bent at least
    # weight_shift_min_knee (rad) and the body outline body_clearance (m) above the ground.
    # weight_shift=False starts phase 2 from the nominal stance (the first cut's problem).
    weight_shift: bool = True
    weight_shift_duration: float = 1.5
    weight_shift_settle: float = 0.3
    weight_shift_sample: float = 0.01
    weight_shift_com_x: float = 0.004
    weight_shift_max_pitch: float = 0.6
    weight_shift_joint_margin: float = 0.15
    weight_shift_min_knee: float = 0.4
    body_clearance: float = 0.015

    def validate(self) -> RearUpConfig:
        checks = [
            ("foot_clearance", self.foot_clearance > 0),
            ("friction", self.friction > 0),
            ("time_step", self.time_step > 0),
            ("hold", self.hold >= 0),
            ("log_period", self.log_period > 0),
            ("pd_kp", self.pd_kp > 0),
            ("pd_kd", self.pd_kd >= 0),
        ]
        for name, ok in checks:
            if not ok:
                raise ModelParameterError(
                    f"RearUpConfig.{name} is out of range: {getattr(self, name)!r}"
                )
        self.planner.validate()
        return self


# ---------------------------------------------------------------------------------------------
# Template kinematics (batched, from the kernel's parameters)
# ---------------------------------------------------------------------------------------------


def _rot(theta: np.ndarray, p) -> np.ndarray:
    """R(θ) p for a batch of angles: (x, z) -> (x cos θ + z sin θ, -x sin θ + z cos θ)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * p[0] + s * p[1], -s * p[0] + c * p[1]], axis=-1)


def link_angles(kernel: PlanarChainKernel, q: np.ndarray) -> np.ndarray:
    """Absolute link angles θ_i = Σ_{j<=i} (γ_j + s_j q_j), shape (B, n), in rad."""
    p = kernel.params
    return np.cumsum(p.angle_offset + p.axis_sign * np.asarray(q, dtype=float), axis=1)


def chain_points(kernel: PlanarChainKernel, q: np.ndarray, points) -> np.ndarray:
    """World (x, z) of points fixed in the chain's links, shape (B, len(points), 2), in m.

    Args:
      kernel: the chain's kernel (its geometry is the plant's).
      q: configurations (B, n).
      points: ``(link index, (x, z))`` pairs: a point at (x, z) from the link's joint, in the
        link's axes (for the sagittal LittleDog, the link frame sits at its joint).
    """
    p = kernel.params
    q = np.atleast_2d(q)
    theta = link_angles(kernel, q)
    joints = [np.broadcast_to(p.joint_origin, (len(q), 2))]
    for i in range(kernel.n):
        joints.append(joints[-1] + _rot(theta[:, i], p.link_vector[i]))
    return np.stack([joints[i] + _rot(theta[:, i], off) for i, off in points], axis=1)


def pivot_force(kernel: PlanarChainKernel, q, v, u) -> np.ndarray:
    """Ground force on the chain at its pivot, F = m (a_COM - g), shape (B, 2) [x, z], in N."""
    vdot = kernel.forward_dynamics(q, v, u)
    a = np.einsum("bij,bj->bi", kernel.com_jacobian(q), vdot) + kernel.com_bias(q, v)
    return float(kernel.params.mass.sum()) * (a - kernel.params.gravity)


# ---------------------------------------------------------------------------------------------
# Phase 1: the weight shift (four feet on the ground, kinematic)
# ---------------------------------------------------------------------------------------------


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def leg_ik(p_HF: np.ndarray, p_HK, p_KF, knee_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """Analytic IK of a LittleDog leg in the sagittal plane, batched.

    Solves p_HF = R(h) (p_HK + R(k) p_KF) for the hip pitch h and knee k (LittleDog's joint
    angles; R the y-rotation of :func:`_rot`). With w(k) = p_HK + R(k) p_KF,
    |w|² = |p_HK|² + |p_KF|² + 2 p_HK·R(k) p_KF and p_HK·R(k) p_KF = A cos k + B sin k
    = ρ cos(k - β), so k = β ± acos(C / ρ), C = (|p_HF|² - |p_HK|² - |p_KF|²) / 2; the branch
    nearer ``knee_ref`` (the stance's knee) is kept. R(h) turns a vector's angle
    atan2(x, -z) down by h, so h = ∠w(k) - ∠p_HF.

    Args:
      p_HF: foot centre relative to the hip pitch axis, body axes (x, z), shape (B, 2), in m.
      p_HK: knee in the thigh frame; p_KF: foot centre in the shank frame (x, z), in m.
      knee_ref: knee angle (rad) whose branch is wanted.
    Returns:
      ``(hip, knee)`` (B,) each, in rad; NaN where the foot is out of reach.
    """
    p_HF = np.atleast_2d(p_HF)
    t, s = np.asarray(p_HK, dtype=float), np.asarray(p_KF, dtype=float)
    A, B = t @ s, t[0] * s[1] - t[1] * s[0]
    rho, beta = math.hypot(A, B), math.atan2(B, A)
    C = (np.sum(p_HF**2, axis=1) - t @ t - s @ s) / 2.0
    with np.errstate(invalid="ignore"):
        d = np.arccos(C / rho)  # NaN out of reach
    k = np.stack([_wrap(beta + d), _wrap(beta - d)], axis=1)
    knee = k[np.arange(len(k)), np.argmin(np.abs(k - knee_ref), axis=1)]
    w = t[:, None] + np.stack(
        [np.cos(knee) * s[0] + np.sin(knee) * s[1], -np.sin(knee) * s[0] + np.cos(knee) * s[1]]
    )
    hip = _wrap(np.arctan2(w[0], -w[1]) - np.arctan2(p_HF[:, 0], -p_HF[:, 1]))
    return hip, knee


@functools.lru_cache(maxsize=1)
def body_outline() -> np.ndarray:
    """Convex hull (x, z) of LittleDog's body mesh, in its body frame (N, 2), in m.

    LittleDog's ``body`` has no collision geometry, so the template and the 3-D metrics judge
    "the body touches the ground" on this outline of its visual mesh (see :func:`_mesh_vertices`).
    """
    parts = make_littledog_plant(finalize=False)
    parts.plant.Finalize()
    V = _mesh_vertices(parts.scene_graph, parts.plant, parts.plant.GetBodyByName("body"))
    pts = sorted({(round(float(x), 6), round(float(z), 6)) for x, z in V[:, [0, 2]]})

    def half(points):  # Andrew's monotone chain
        h = []
        for p in points:
            while (
                len(h) >= 2
                and (
                    (h[-1][0] - h[-2][0]) * (p[1] - h[-2][1])
                    - (h[-1][1] - h[-2][1]) * (p[0] - h[-2][0])
                )
                <= 0
            ):
                h.pop()
            h.append(p)
        return h[:-1]

    return np.array(half(pts) + half(pts[::-1]))


@dataclass
class WeightShift:
    """Phase 1: the body moved back and pitched nose-up over the fixed four feet, at rest at
    both ends (times in s, sagittal q in rad, ``SAGITTAL_JOINT_NAMES`` order).

    Attributes:
      t: sample times (K,), from 0; the last ``settle`` seconds hold the final pose.
      q, v: sagittal positions and rates (K, 5); both feet stay on their stance points.
      body: the body frame's pose per sample (K, 3): x, z (m, relative to the back-foot centre)
        and nose-up pitch (rad).
      com: the whole robot's COM (x, z) per sample (K, 2), m, relative to the back-foot centre.
      duration: motion time; settle: rest time at the final pose (s).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    body: np.ndarray
    com: np.ndarray
    duration: float
    settle: float

    @property
    def end_time(self) -> float:
        return float(self.t[-1])


class _WeightShiftKinematics:
    """Sagittal IK of a body pose with both feet fixed where the nominal stance puts them."""

    def __init__(self, kernel: PlanarChainKernel):
        self.kernel = kernel
        params = sagittal_parameters()
        self.geometry = littledog_leg_geometry()
        self.p_BodyLo_Bo = np.array(params.p_BodyLo_Bo)
        half = self.p_BodyLo_Bo[0]  # back hip at (-half, 0) in the body frame
        self.hips = {"back": np.array([-half, 0.0]), "front": np.array([half, 0.0])}
        stance = littledog_standing_joint_angles()
        self.knee_ref = {end: stance[f"{end}_left_knee"] for end in ("back", "front")}
        q0 = sagittal_standing_pose()
        front = (_FRONT_SHANK, tuple(params.links[_FRONT_SHANK].p_LoNext))
        body = (_BODY, tuple(params.p_BodyLo_Bo))
        pts = chain_points(kernel, q0[None], [front, body])[0]
        self.feet = {"back": np.zeros(2), "front": pts[0]}
        self.stance_body = np.array([pts[1, 0], pts[1, 1], 0.0])

    def q(self, body: np.ndarray) -> np.ndarray:
        """Sagittal q (B, 5) of body poses (B, 3) [x, z, pitch nose-up]; NaN if unreachable."""
        body = np.atleast_2d(body)
        theta = -body[:, 2]  # the chain's absolute body angle (about +y)
        q = np.zeros((len(body), 5))
        joints = {}
        for end in ("back", "front"):
            hip_W = body[:, :2] + _rot(theta, self.hips[end])
            p_HF = _rot(-theta, (self.feet[end] - hip_W).T)
            joints[end] = leg_ik(p_HF, *self.geometry[end], self.knee_ref[end])
        # The joint map of tspfl_drake.littledog: back_knee = -q2, back_hip = -q3, front + q4, q5.
        q[:, 1], q[:, 2] = -joints["back"][1], -joints["back"][0]
        q[:, 3], q[:, 4] = joints["front"][0], joints["front"][1]
        q[:, 0] = theta - q[:, 1] - q[:, 2]
        return q


def _weight_shift_margins(
    kin: _WeightShiftKinematics, plant: MultibodyPlant, body: np.ndarray, config
) -> tuple[np.ndarray, np.ndarray]:
    """Per body pose: sagittal q and whether it keeps the phase-1 margins (see the config)."""
    c = config
    q = kin.q(body)
    ok = np.all(np.isfinite(q), axis=1)
    qs = np.where(np.isfinite(q), q, 0.0)
    lo, hi = plant.GetPositionLowerLimits()[1:], plant.GetPositionUpperLimits()[1:]
    m = c.weight_shift_joint_margin
    ok &= np.all((qs[:, 1:] >= lo + m) & (qs[:, 1:] <= hi - m), axis=1)
    # Knees kept bent (away from the straight-leg singularity where IK and servos misbehave).
    ok &= (np.abs(qs[:, 1]) >= c.weight_shift_min_knee) & (
        np.abs(qs[:, 4]) >= c.weight_shift_min_knee
    )
    knees = chain_points(kin.kernel, qs, [(_FRONT_SHANK, (0.0, 0.0)), (_BODY - 1, (0.0, 0.0))])
    ok &= knees[:, :, 1].min(axis=1) >= c.knee_clearance
    ok &= _body_low(kin.kernel, qs, kin.p_BodyLo_Bo) >= c.body_clearance
    return q, ok


def _body_low(kernel, q, p_BodyLo_Bo) -> np.ndarray:
    """Lowest point of the body outline above the ground (z = -foot_radius), m, per q."""
    radius = sagittal_parameters().foot_radius
    pts = [(_BODY, tuple(p_BodyLo_Bo + v)) for v in body_outline()]
    return chain_points(kernel, q, pts)[:, :, 1].min(axis=1) + radius


def weight_shift_target(config: RearUpConfig | None = None) -> np.ndarray:
    """Phase 1's end pose of the body frame [x, z, pitch nose-up] (m, m, rad), feet fixed.

    A deterministic grid search over the body's backward shift, height change and pitch: among
    the poses that keep the margins of :func:`_weight_shift_margins` (joint limits, bent knees,
    knees and body outline above the ground) and whose whole-robot COM lies within
    ``weight_shift_com_x`` ahead of the back-foot centres, the one with the largest nose-up pitch
    (ties: the highest body). Gravity's moment about the back feet is then at most
    m g ``weight_shift_com_x`` when the front feet lift off.
    """
    c = (config or RearUpConfig()).validate()
    plant = make_sagittal_plant()
    kin = _WeightShiftKinematics(PlanarChainKernel.from_plant(plant))
    dx = np.arange(0.0, 0.16 + 1e-9, 0.005)
    dz = np.arange(-0.05, 0.05 + 1e-9, 0.005)
    pitch = np.arange(0.0, c.weight_shift_max_pitch + 1e-9, 0.025)
    D, Z, P = (a.ravel() for a in np.meshgrid(dx, dz, pitch, indexing="ij"))
    body = np.column_stack([kin.stance_body[0] - D, kin.stance_body[1] + Z, P])
    q, ok = _weight_shift_margins(kin, plant, body, c)
    com = kin.kernel.com(np.where(np.isfinite(q), q, 0.0))
    ok &= (com[:, 0] <= c.weight_shift_com_x) & (com[:, 0] >= 0.0)
    if not ok.any():
        raise ModelParameterError(
            "no weight-shift pose keeps the margins with the COM within "
            f"weight_shift_com_x = {c.weight_shift_com_x} m of the back feet"
        )
    idx = np.flatnonzero(ok)
    best = idx[np.lexsort((-body[idx, 1], -body[idx, 2]))[0]]
    return body[best]


def weight_shift_trajectory(config: RearUpConfig | None = None) -> WeightShift:
    """Phase 1: the body pose path from the nominal stance to :func:`weight_shift_target`.

    The pose moves along a straight line in (x, z, pitch) timed by the quintic smoothstep
    s(τ) = 10τ³ - 15τ⁴ + 6τ⁵ (τ = t / ``weight_shift_duration``: zero rate and acceleration at
    both ends, so it starts and ends at rest and stays quasi-static); each sample's legs come
    from :func:`leg_ik` with both feet fixed. Rates are dq/ds ṡ (dq/ds by central differences).
    The final pose is then held for ``weight_shift_settle`` seconds.

    Raises:
      ModelParameterError: if a pose on the way breaks the margins (joint limits, knees, body).
    """
    c = (config or RearUpConfig()).validate()
    plant = make_sagittal_plant()
    kin = _WeightShiftKinematics(PlanarChainKernel.from_plant(plant))
    goal = weight_shift_target(c)
    T, period = c.weight_shift_duration, c.weight_shift_sample
    K = max(2, int(math.ceil(T / period)) + 1)
    tau = np.linspace(0.0, 1.0, K)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sdot = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    pose = lambda ss: kin.stance_body + np.asarray(ss)[:, None] * (goal - kin.stance_body)  # noqa: E731
    q, ok = _weight_shift_margins(kin, plant, pose(s), c)
    if not ok.all():
        raise ModelParameterError(
            f"the weight-shift path breaks a margin at s = {s[np.flatnonzero(~ok)[0]]:.3f}"
        )
    h = 1e-6
    dq_ds = (kin.q(pose(s + h)) - kin.q(pose(s - h))) / (2 * h)
    v = dq_ds * sdot[:, None]
    t = tau * T
    if c.weight_shift_settle > 0:
        n_hold = max(1, int(math.ceil(c.weight_shift_settle / period)))
        t_hold = T + np.linspace(0, c.weight_shift_settle, n_hold + 1)[1:]
        t = np.concatenate([t, t_hold])
        q = np.vstack([q, np.repeat(q[-1:], n_hold, axis=0)])
        v = np.vstack([v, np.zeros((n_hold, 5))])
        s = np.concatenate([s, np.ones(n_hold)])
    v[-1] = 0.0
    return WeightShift(
        t=t,
        q=q,
        v=v,
        body=pose(s),
        com=kin.kernel.com(q),
        duration=float(T),
        settle=float(c.weight_shift_settle),
    )


# ---------------------------------------------------------------------------------------------
# Planning
# ---------------------------------------------------------------------------------------------


def make_sagittal_plant(*, unlimited: bool = False) -> MultibodyPlant:
    """The continuous sagittal LittleDog; ``unlimited`` drops the effort limits (for checks of
    Theorem 2 with the torque the controller demands, which the plant would otherwise clamp)."""
    plant = MultibodyPlant(0.0)
    add_littledog_sagittal(plant)
    if unlimited:
        for a in plant.GetJointActuatorIndices():
            plant.get_joint_actuator(a).set_effort_limit(math.inf)
    plant.Finalize()
    return plant


class RearUpProblem(PlanningProblem):
    """Start, goal, metric, contact constraints and null-space task of the rear-up.

    See the module docstring. ``assess`` returns the goal mask and the template's key points
    (front foot, front knee, front hip, back hip, back knee, body centre) and body pitch.
    """

    def __init__(
        self, plant: MultibodyPlant, config: RearUpConfig, q_start: np.ndarray | None = None
    ):
        self.config = config
        self.kernel = PlanarChainKernel.from_plant(plant)
        if self.kernel.pattern != "PAAAA" or self.kernel.n != len(SAGITTAL_LINK_NAMES):
            raise ModelParameterError(
                f"the rear-up needs the sagittal LittleDog (PAAAA), got {self.kernel.pattern}"
            )
        params = sagittal_parameters()
        links = {lk.name: lk for lk in params.links}
        self._thigh = np.array(links["front_thigh"].p_LoNext)  # front knee in the thigh frame
        self._shank = np.array(links["front_shank"].p_LoNext)  # front foot in the shank frame
        self.points = [
            (_FRONT_SHANK, tuple(self._shank)),  # 0: front foot centre
            (_FRONT_SHANK, (0.0, 0.0)),  # 1: front knee
            (_FRONT_THIGH, (0.0, 0.0)),  # 2: front hip
            (_BODY, (0.0, 0.0)),  # 3: back hip
            (_BODY - 1, (0.0, 0.0)),  # 4: back knee
            (_BODY, tuple(params.p_BodyLo_Bo)),  # 5: body centre (LittleDog's body frame)
        ]
        if q_start is None:
            q_start = (
                weight_shift_trajectory(config).q[-1]
                if config.weight_shift
                else sagittal_standing_pose()
            )
        self.q0 = np.array(q_start, dtype=float)
        self._p_BodyLo_Bo = np.array(params.p_BodyLo_Bo)
        self._actuated = self.kernel.actuated_indices
        self._front = np.array([_FRONT_THIGH, _FRONT_SHANK])
        self._front_cols = np.searchsorted(self._actuated, self._front)

    # -- PlanningProblem ---------------------------------------------------------------------

    def start(self):
        return self.q0.copy(), np.zeros_like(self.q0)

    def initial_stats(self):
        return dict(
            best_foot_clearance=-math.inf,
            best_body_pitch=-math.inf,
            best_goal_cost=math.inf,
        )

    def features(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Key points (B, 6, 2) and body pitch nose-up (B,) of configurations q."""
        q = np.atleast_2d(q)
        pitch = -link_angles(self.kernel, q)[:, _BODY]
        return chain_points(self.kernel, q, self.points), pitch

    def goal_parts(self, q, v=None) -> dict[str, np.ndarray]:
        """Goal quantities: front-foot clearance and lead over the front hip (m), nose-up body
        pitch (rad), the COM's x ahead of the back feet (m); with ``v`` also the largest actuated
        joint speed (rad/s) and the COM angle's rate θ̇ = (z ẋ - x ż) / r² (rad/s)."""
        q = np.atleast_2d(q)
        pts, pitch = self.features(q)
        com = self.kernel.com(q)
        out = dict(
            foot_clearance=pts[:, 0, 1],
            foot_ahead=pts[:, 0, 0] - pts[:, 2, 0],
            body_pitch=pitch,
            com_x=com[:, 0],
        )
        if v is not None:
            v = np.atleast_2d(v)
            cdot = np.einsum("bij,bj->bi", self.kernel.com_jacobian(q), v)
            r2 = np.sum(com**2, axis=1)
            out["joint_speed"] = np.abs(v[:, self._actuated]).max(axis=1)
            out["com_rate"] = (com[:, 1] * cdot[:, 0] - com[:, 0] * cdot[:, 1]) / r2
        return out

    def goal_costs(self, g) -> np.ndarray:
        """How far each state is from the goal (0 = reached): each unmet requirement's shortfall
        over its scale, summed."""
        c = self.config
        return (
            np.maximum(0.0, c.foot_clearance - g["foot_clearance"]) / c.foot_clearance
            + np.maximum(0.0, -g["foot_ahead"]) / 0.05
            + np.maximum(0.0, c.min_body_pitch - g["body_pitch"]) / max(c.min_body_pitch, 0.1)
            + np.maximum(0.0, g["joint_speed"] - c.goal_joint_speed) / max(c.goal_joint_speed, 1)
            + np.maximum(0.0, np.abs(g["com_rate"]) - c.goal_com_rate) / max(c.goal_com_rate, 0.1)
        )

    def assess(self, kernel, q, v):
        g = self.goal_parts(q, v)
        c = self.config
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
        """Per state: pivot force F (B, 2) and clearances of the key points (m)."""
        pts, _ = self.features(q)
        return dict(
            force=pivot_force(self.kernel, q, v, u),
            foot_z=pts[:, 0, 1],
            knee_z=pts[:, 1, 1],
            hips_z=pts[:, 2:, 1].min(axis=1),
            body_low=_body_low(self.kernel, q, self._p_BodyLo_Bo),
        )

    def admissible(self, kernel, q, v, u, q_next, v_next):
        c = self.config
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
        return ok

    def q2dd_ref(self, q, v):
        if not self.config.null_space:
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
        c = self.config
        q, v = np.atleast_2d(q), np.atleast_2d(v)
        i4, i5 = self._front
        a4, a45 = q[:, i4], q[:, i4] + q[:, i5]
        w4, w45 = v[:, i4], v[:, i4] + v[:, i5]
        r_t, r_s = _rot(a4, self._thigh), _rot(a45, self._shank)
        p = r_t + r_s
        J = np.stack([np.stack([p[:, 1], -p[:, 0]], 1), np.stack([r_s[:, 1], -r_s[:, 0]], 1)], 2)
        pdot = np.einsum("bij,bj->bi", J, v[:, [i4, i5]])
        bias = -(w4[:, None] ** 2 * r_t + w45[:, None] ** 2 * r_s)
        a = c.foot_kp * (np.asarray(c.foot_target) - p) - c.foot_kd * pdot - bias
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
        return ref * np.minimum(1.0, c.null_space_accel_max / np.maximum(peak, 1e-12))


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
    # starts from the stance (RearUpConfig.weight_shift = False).
    weight_shift: WeightShift | None = None

    @property
    def duration(self) -> float:
        """Phase 2's duration (the planned rear-up), s."""
        return float(self.t[-1])


def plan_rear_up(
    config: RearUpConfig | None = None, *, plant: MultibodyPlant | None = None
) -> RearUpPlan:
    """Plans the rear-up with :func:`tspfl_drake.planner.plan` on the sagittal LittleDog.

    Args:
      config: settings; defaults to :class:`RearUpConfig` (seed in ``config.planner.seed``).
      plant: the continuous sagittal plant; built if None.
    Raises:
      NoPathFoundError: if no rear-up exists within the planner's limits, e.g. every command
        needs more torque than ``planner.torque_limit_scale`` times the effort limits allows.
    """
    config = (config or RearUpConfig()).validate()
    plant = plant or make_sagittal_plant()
    shift = weight_shift_trajectory(config) if config.weight_shift else None
    q_start = shift.q[-1] if shift is not None else sagittal_standing_pose()
    t0 = time.perf_counter()
    result: SearchResult = plan(plant, RearUpProblem(plant, config, q_start), config.planner)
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


# ---------------------------------------------------------------------------------------------
# Theorem 2 on the sagittal plant
# ---------------------------------------------------------------------------------------------


class _NullSpaceReference(LeafSystem):
    """``state`` -> ``q2dd_ref``: :meth:`RearUpProblem.null_space_reference` as a system."""

    def __init__(self, problem: RearUpProblem, nq: int):
        super().__init__()
        self._problem, self._nq = problem, nq
        self._state = self.DeclareVectorInputPort("state", 2 * nq)
        self.DeclareVectorOutputPort(
            "q2dd_ref", len(problem.kernel.actuated_indices), self._calc_ref
        )

    def _calc_ref(self, context, output):
        x = self._state.Eval(context)
        q, v = x[None, : self._nq], x[None, self._nq :]
        output.SetFromVector(self._problem.null_space_reference(q, v)[0])


def null_space_comparison(
    rear_up_plan: RearUpPlan, config: RearUpConfig | None = None, *, samples: int = 5
) -> dict[str, dict[str, np.ndarray]]:
    """The plan's template commands under TaskSpacePFL in Drake, with and without the null space.

    Runs :class:`~tspfl_drake.pfl.TaskSpacePFL` (COM angle + length task) on the sagittal plant
    (effort limits off, so the plant applies the demanded torque) from the plan's start, with
    ``v_desired`` = the plan's command on each interval, once with α = 0 and once with the
    front-foot task on ``q2dd_ref``. Theorem 2: ÿ = v in both, so the COM paths agree, while the
    internal motion -- the front foot -- differs.

    Returns:
      ``{"minimum_norm": ..., "null_space": ...}``, each with ``t`` (s), ``com`` (COM x, z in
      m), ``y`` (COM angle, distance), ``foot`` (front foot centre x, z in m), ``sigma_min``.
    """
    from tspfl_drake.pfl import TaskSpacePFL
    from tspfl_drake.task_space import ComAngleLength

    config = config or RearUpConfig()
    out = {}
    for label, use in (("minimum_norm", False), ("null_space", True)):
        plant = make_sagittal_plant(unlimited=True)
        problem = RearUpProblem(plant, config)
        builder = DiagramBuilder()
        builder.AddSystem(plant)
        pfl = builder.AddSystem(
            TaskSpacePFL(
                plant,
                ComAngleLength(plant),
                alpha=1.0 if use else 0.0,
                sigma_threshold=config.planner.sigma_threshold,
            )
        )
        builder.Connect(plant.get_state_output_port(), pfl.GetInputPort("state"))
        builder.Connect(pfl.GetOutputPort("actuation"), plant.get_actuation_input_port())
        if use:
            ref = builder.AddSystem(_NullSpaceReference(problem, plant.num_positions()))
            builder.Connect(plant.get_state_output_port(), ref.get_input_port())
            builder.Connect(ref.get_output_port(), pfl.GetInputPort("q2dd_ref"))
        diagram = builder.Build()
        sim = Simulator(diagram)
        root = sim.get_mutable_context()
        ctx = plant.GetMyMutableContextFromRoot(root)
        pctx = pfl.GetMyMutableContextFromRoot(root)
        plant.SetPositionsAndVelocities(ctx, rear_up_plan.x[0])
        sim.get_mutable_integrator().set_target_accuracy(1e-10)
        port = pfl.GetInputPort("v_desired")
        foot = plant.GetFrameByName("front_foot_center")
        rec = dict(t=[], com=[], y=[], foot=[], sigma_min=[])

        def sample(tt, rec=rec, plant=plant, ctx=ctx, pfl=pfl, pctx=pctx, foot=foot):
            rec["t"].append(tt)
            rec["com"].append(plant.CalcCenterOfMassPositionInWorld(ctx)[[0, 2]])
            rec["y"].append(pfl.GetOutputPort("y").Eval(pctx).copy())
            rec["foot"].append(foot.CalcPoseInWorld(ctx).translation()[[0, 2]])
            rec["sigma_min"].append(float(pfl.GetOutputPort("sigma_min").Eval(pctx)[0]))

        port.FixValue(pctx, rear_up_plan.v[0])
        sim.Initialize()
        sample(0.0)
        for k, vk in enumerate(rear_up_plan.v):
            port.FixValue(pctx, vk)
            t_a, t_b = rear_up_plan.t[k], rear_up_plan.t[k + 1]
            for tt in np.linspace(t_a, t_b, samples + 1)[1:]:
                sim.AdvanceTo(float(tt))
                sample(float(tt))
        out[label] = {k: np.array(val) for k, val in rec.items()}
    return out


# ---------------------------------------------------------------------------------------------
# Execution on the 3-D robot
# ---------------------------------------------------------------------------------------------


@dataclass
class LittleDogLog:
    """Logged 3-D state: ``x[i]`` = full plant state (positions, then velocities) at ``t[i]``."""

    t: np.ndarray
    x: np.ndarray
    position_names: list[str]
    # Per log sample, per actuator (plant actuator order): commanded (q_d, v_d, u_ff).
    q_desired: np.ndarray
    v_desired: np.ndarray
    u_feedforward: np.ndarray
    actuator_joint_names: list[str]


def _desired_littledog(rear_up_plan: RearUpPlan, joint_names: list[str], config: RearUpConfig):
    """Desired joint trajectory and feedforward of the 3-D actuators (plant actuator order).

    The plan's knots are joined by cubic Hermite segments (q and v at both ends, so v_d is the
    derivative of q_d), mapped through :func:`sagittal_to_littledog_joints` (legs mirrored, hip
    roll 0). After the plan, if ``stop_time`` > 0, one more Hermite segment brings the joints to
    rest (uniform deceleration from the final rates), then that pose is held until ``t_final``.
    The feedforward on [t_k, t_k+1) is the plan's torque u_k, each sagittal actuator's torque
    split equally over the two joints it lumps, and zero after the plan.

    Returns ``(q_traj, t_motion_end, u_traj, t_plan_end, t_final)``.
    """
    n = len(sagittal_standing_pose())
    K = len(rear_up_plan.t)

    def mapped(vec):
        m = sagittal_to_littledog_joints(vec)
        return [m[j] for j in joint_names]

    ws = rear_up_plan.weight_shift
    t1 = ws.end_time if ws is not None else 0.0  # phase 2 starts here
    t = list(rear_up_plan.t + t1)
    Q = [mapped(x[:n]) for x in rear_up_plan.x]
    Vd = [mapped(x[n:]) for x in rear_up_plan.x]
    if ws is not None:  # phase 1's samples; its last one is the plan's start (both at rest)
        t = list(ws.t[:-1]) + t
        Q = [mapped(q) for q in ws.q[:-1]] + Q
        Vd = [mapped(v) for v in ws.v[:-1]] + Vd
    t_plan = float(t[-1])
    if ws is not None and config.land_time > 0:
        # Landing: one Hermite segment from the plan's end (its rates included) back to the
        # weight-shift pose, all four feet on the ground, at rest: the front feet are put
        # down before the forward drift lands the robot on them.
        q_land = rear_up_plan.x[-1][:n].copy()
        q_land[_FRONT_THIGH:] = ws.q[-1][_FRONT_THIGH:]  # front hip and knee as in phase 1
        t.append(t_plan + config.land_time)
        Q.append(mapped(q_land))
        Vd.append([0.0] * len(joint_names))
    elif config.stop_time > 0:
        # Uniform deceleration from the plan's final joint rates to rest: a sudden stop would
        # jerk the body and make the back feet slide. Sagittal joint limits keep it in range.
        x_end = rear_up_plan.x[-1]
        plant = make_sagittal_plant()
        lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        q_stop = np.clip(x_end[:n] + 0.5 * config.stop_time * x_end[n:], lo, hi)
        t.append(t_plan + config.stop_time)
        Q.append(mapped(q_stop))
        Vd.append([0.0] * len(joint_names))
    q_traj = PiecewisePolynomial.CubicHermite(np.array(t), np.array(Q).T, np.array(Vd).T)
    t_motion = float(t[-1])
    t_final = t_motion + max(config.hold, config.time_step)
    # Feedforward: equal power, τ_i q̇_i = Σ_{left, right} τ_j φ̇_j with φ_j = s q_i, gives
    # τ_j = s τ_i / 2: the angle map applied to the torque, halved.
    U = np.zeros((len(joint_names), K))
    if config.feedforward:
        for k, u in enumerate(rear_up_plan.u):
            tau = np.zeros(n)
            tau[1:] = u  # the actuated sagittal joints 2..5, in actuator order
            U[:, k] = 0.5 * np.array(mapped(tau))
    knots = np.append(rear_up_plan.t + t1, t_final)
    values = np.column_stack([U[:, :-1], np.zeros((len(U), 2))])
    if ws is not None and config.feedforward and ws.settle > 0:
        # Phase 1: no feedforward while the body moves (the four-foot load split is the PD's);
        # during the settle the plan's first torque is ramped in, moving the load onto the
        # back legs before the front feet lift.
        ramp = np.linspace(t1 - ws.settle, t1, 11)[:-1]
        knots = np.concatenate([[0.0], ramp, knots])
        values = np.column_stack(
            [np.zeros((len(U), 1)), np.outer(U[:, 0], (ramp - ramp[0]) / ws.settle), values]
        )
        u_traj = PiecewisePolynomial.FirstOrderHold(knots, values)
        return q_traj, t_motion, u_traj, t_plan, t_final
    if ws is not None:
        knots = np.concatenate([[0.0], knots])
        values = np.column_stack([np.zeros((len(U), 1)), values])
    u_traj = PiecewisePolynomial.ZeroOrderHold(knots, values)
    return q_traj, t_motion, u_traj, t_plan, t_final


class _DesiredState(LeafSystem):
    """Time -> [q_d; v_d] of the actuated joints: the Hermite curve, then the final pose held.

    .. pydrake_system::

        name: _DesiredState
        output_ports:
        - desired_state
    """

    def __init__(self, q_traj, t_end: float):
        super().__init__()
        self._q, self._qd, self._t_end = q_traj, q_traj.derivative(1), t_end
        self.DeclareVectorOutputPort("desired_state", 2 * q_traj.rows(), self._calc)

    def value(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if t < self._t_end:
            return self._q.value(t).ravel(), self._qd.value(t).ravel()
        return self._q.value(self._t_end).ravel(), np.zeros(self._q.rows())

    def _calc(self, context, output):
        q, v = self.value(context.get_time())
        output.SetFromVector(np.concatenate([q, v]))


@dataclass
class LittleDogExecution:
    """The assembled 3-D execution diagram of a rear-up (:func:`build_littledog_execution`)."""

    diagram: object
    plant: MultibodyPlant
    desired: object  # _DesiredState: q_d(t), v_d(t) for the actuator PD
    logger: VectorLogSink
    u_traj: PiecewisePolynomial  # feedforward torque
    joint_names: list[str]
    t_final: float


def build_littledog_execution(
    rear_up_plan: RearUpPlan, config: RearUpConfig | None = None, *, meshcat=None
) -> LittleDogExecution:
    """The discrete 3-D LittleDog with its actuator PD driven by the plan (see the module
    docstring): desired state and feedforward sources, a state logger, an optional Meshcat."""
    config = (config or RearUpConfig()).validate()
    builder, plant, scene_graph = make_littledog_plant(config.time_step, finalize=False)
    instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    gains = PdControllerGains(p=config.pd_kp, d=config.pd_kd)
    for a in plant.GetJointActuatorIndices():
        plant.get_joint_actuator(a).set_controller_gains(gains)
    plant.Finalize()
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(instance)]
    joint_names = [a.joint().name() for a in actuators]
    q_traj, t_motion, u_traj, _, t_final = _desired_littledog(rear_up_plan, joint_names, config)
    desired = builder.AddNamedSystem("desired_joint_state", _DesiredState(q_traj, t_motion))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(instance))
    ff = builder.AddNamedSystem("feedforward", TrajectorySource(u_traj))
    builder.Connect(ff.get_output_port(), plant.get_actuation_input_port(instance))
    logger = builder.AddNamedSystem(
        "state_log", VectorLogSink(plant.num_multibody_states(), config.log_period)
    )
    builder.Connect(plant.get_state_output_port(), logger.get_input_port())
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("littledog_rear_up")
    return LittleDogExecution(diagram, plant, desired, logger, u_traj, joint_names, t_final)


def simulate_littledog(
    rear_up_plan: RearUpPlan, config: RearUpConfig | None = None, *, meshcat=None
) -> LittleDogLog:
    """Executes the plan on the discrete 3-D LittleDog (see the module docstring) and logs it.

    Args:
      rear_up_plan: from :func:`plan_rear_up`.
      config: settings (PD gains, time step, hold time, feedforward, log period).
      meshcat: an optional ``pydrake.geometry.Meshcat``; a MeshcatVisualizer is added if given
        (this function never starts a Meshcat server itself).
    """
    ex = build_littledog_execution(rear_up_plan, config, meshcat=meshcat)
    diagram, plant, desired, logger = ex.diagram, ex.plant, ex.desired, ex.logger
    u_traj, joint_names, t_final = ex.u_traj, ex.joint_names, ex.t_final
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    n = len(sagittal_standing_pose())
    ws = rear_up_plan.weight_shift
    if ws is not None:  # phase 1 starts from the nominal stance at rest
        set_littledog_from_sagittal(plant, ctx, ws.q[0], ws.v[0])
    else:
        set_littledog_from_sagittal(plant, ctx, rear_up_plan.x[0][:n], rear_up_plan.x[0][n:])
    sim.Initialize()
    sim.AdvanceTo(t_final)
    log = logger.FindLog(sim.get_context())
    t = np.array(log.sample_times())
    x = np.array(log.data()).T
    qv = [desired.value(float(tt)) for tt in t]
    uff = np.array([u_traj.value(min(float(tt), t_final)).ravel() for tt in t])
    return LittleDogLog(
        t=t,
        x=x,
        position_names=list(plant.GetPositionNames()),
        q_desired=np.array([a for a, _ in qv]),
        v_desired=np.array([b for _, b in qv]),
        u_feedforward=uff,
        actuator_joint_names=joint_names,
    )


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------


def _mesh_vertices(scene_graph, plant, body) -> np.ndarray:
    """Vertices (N, 3), in the body frame, of the convex hulls of a body's mesh visuals.

    LittleDog's ``body`` has no collision geometry (only the lower legs do), so "the body
    touches the ground" is judged on its visual mesh (``body.obj``, scaled as in the URDF); the
    hull has the mesh's lowest point.
    """
    from pydrake.geometry import Mesh, Role

    inspector = scene_graph.model_inspector()
    frame_id = plant.GetBodyFrameIdOrThrow(body.index())
    pts = []
    for gid in inspector.GetGeometries(frame_id, Role.kIllustration):
        shape = inspector.GetShape(gid)
        if not isinstance(shape, Mesh):
            continue
        hull = shape.GetConvexHull()  # in the geometry frame, scale applied
        V = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
        X_BG = inspector.GetPoseInFrame(gid)
        pts.append((X_BG.rotation().matrix() @ V.T).T + X_BG.translation())
    if not pts:
        raise ModelParameterError(f"body {body.name()!r} has no mesh visual")
    return np.vstack(pts)


def _torque_report(demanded: np.ndarray, limits: np.ndarray) -> dict:
    ratio = np.abs(demanded) / limits
    return dict(
        max_joint_torque=float(np.max(np.abs(demanded))),
        max_torque_ratio=float(np.max(ratio)),
        effort_limit=float(np.max(limits)),
        time_fraction_saturated=float(np.mean(np.any(ratio > 1.0, axis=1))),
    )


def littledog_report(
    log: LittleDogLog, config: RearUpConfig, plan_duration: float, plan_start: float = 0.0
) -> dict:
    """Metrics of the 3-D run: front-foot height, pitch, back-foot slip, falls, torques.

    Heights are of the foot sphere's bottom above the ground (z = 0); pitch is the body's
    nose-up pitch (-RollPitchYaw pitch about +y); slip is the largest horizontal displacement of
    a back foot centre from its start (rolling included), sliding the part of the x
    displacement that rolling does not explain; the demanded torque is the actuator PD law plus the
    feedforward at each log sample, before MultibodyPlant clamps it at the effort limit.
    """
    parts = make_littledog_plant(config.time_step, finalize=False)
    plant, scene_graph = parts.plant, parts.scene_graph
    plant.Finalize()
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    radius = sagittal_parameters().foot_radius
    body = plant.GetBodyByName("body", inst)
    verts = _mesh_vertices(scene_graph, plant, body)
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    nq = plant.num_positions()
    front_h, back_xy, rpy, height, body_low, back_tilt = [], [], [], [], [], []
    for x in log.x:
        plant.SetPositions(ctx, x[:nq])
        p = {leg: f.CalcPoseInWorld(ctx).translation() for leg, f in feet.items()}
        tilt = []
        for leg in ("back_left", "back_right"):
            R = feet[leg].body().EvalPoseInWorld(ctx).rotation().matrix()
            tilt.append(math.atan2(R[0, 2], R[2, 2]))  # the lower leg's rotation about +y
        back_tilt.append(tilt)
        front_h.append(min(p["front_left"][2], p["front_right"][2]) - radius)
        back_xy.append([p["back_left"][:2], p["back_right"][:2]])
        X_WB = plant.EvalBodyPoseInWorld(ctx, body)
        rpy.append(RollPitchYaw(X_WB.rotation()).vector())
        height.append(X_WB.translation()[2])
        body_low.append(
            float(np.min((X_WB.rotation().matrix() @ verts.T)[2] + X_WB.translation()[2]))
        )
    front_h, rpy = np.array(front_h), np.array(rpy)
    back_xy = np.array(back_xy)
    slip = np.linalg.norm(back_xy - back_xy[0], axis=2).max(axis=1)
    # Sliding: a spherical foot that rolls without slipping moves its centre by r Δφ (φ its
    # lower leg's rotation about +y), so the centre's displacement minus that is true sliding.
    tilt = np.unwrap(np.array(back_tilt), axis=0)
    rolled = radius * (tilt - tilt[0])
    sliding = np.abs(back_xy[:, :, 0] - back_xy[0, :, 0] - rolled).max(axis=1)
    pitch_up = -rpy[:, 1]
    height = np.array(height)
    fell = bool(
        np.any(height < config.fall_height)
        or np.any(np.abs(rpy[:, 0]) > config.fall_roll)
        or np.any(np.abs(rpy[:, 1]) > config.fall_pitch)
    )
    # plan_duration is the log time at which the plan (phase 2) ends; it starts at plan_start.
    in_plan = (log.t >= plan_start - 1e-9) & (log.t <= plan_duration + 1e-9)
    in_shift = log.t < plan_start - 1e-9
    # Demanded actuation: u_ff + kp (q_d - q) + kd (v_d - v), actuator order.
    q_act = np.array(
        [[plant.GetJointByName(j, inst).position_start() for j in log.actuator_joint_names]]
    )[0]
    v_act = np.array(
        [plant.GetJointByName(j, inst).velocity_start() for j in log.actuator_joint_names]
    )
    demanded = (
        log.u_feedforward
        + config.pd_kp * (log.q_desired - log.x[:, q_act])
        + config.pd_kd * (log.v_desired - log.x[:, nq + v_act])
    )
    limits = np.array(
        [plant.GetJointActuatorByName(j, inst).effort_limit() for j in log.actuator_joint_names]
    )
    i_peak = int(np.argmax(front_h))
    phases = {}
    for name, mask in (
        ("weight_shift", in_shift),
        ("rear_up", in_plan),
        ("after", ~in_plan & ~in_shift),
    ):
        if mask.any():
            tr = _torque_report(demanded[mask], limits)
            phases[name] = dict(
                max_back_foot_slip=float(slip[mask].max()),
                max_front_foot_height=float(front_h[mask].max()),
                max_body_pitch=float(pitch_up[mask].max()),
                max_joint_torque=tr["max_joint_torque"],
                max_torque_ratio=tr["max_torque_ratio"],
                time_fraction_saturated=tr["time_fraction_saturated"],
            )
    return dict(
        phases=phases,
        plan_start_time=float(plan_start),
        plan_end_time=float(plan_duration),
        max_front_foot_height=float(front_h.max()),
        time_of_max_front_foot_height=float(log.t[i_peak]),
        front_foot_height_at_plan_end=float(np.interp(plan_duration, log.t, front_h)),
        max_body_pitch=float(pitch_up.max()),
        min_body_pitch=float(pitch_up.min()),
        body_pitch_at_plan_end=float(np.interp(plan_duration, log.t, pitch_up)),
        max_abs_roll=float(np.abs(rpy[:, 0]).max()),
        max_back_foot_slip=float(slip.max()),
        max_back_foot_slip_during_plan=float(slip[in_plan].max()),
        max_back_foot_sliding=float(sliding.max()),
        min_body_height=float(height.min()),
        min_body_geometry_height=float(min(body_low)),
        fell=fell,
        **_torque_report(demanded, limits),
        torque_limit_by_joint_type={
            t: float(limits[[littledog_joint_type(j) == t for j in log.actuator_joint_names]].max())
            for t in ("hip_roll", "hip_pitch", "knee")
        },
        duration=float(log.t[-1]),
    )


def simulate_sagittal(rear_up_plan: RearUpPlan, *, samples_per_interval: int = 10) -> dict:
    """Replays the plan's torques open loop on the continuous sagittal plant (Drake Simulator).

    Returns the sampled times ``t`` and states ``x`` (positions then velocities).
    """
    from pydrake.systems.analysis import ResetIntegratorFromFlags

    plant = make_sagittal_plant()
    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(ctx, rear_up_plan.x[0])
    ResetIntegratorFromFlags(sim, "runge_kutta5", 1e-3)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    port = plant.get_actuation_input_port()
    port.FixValue(ctx, rear_up_plan.u[0])
    sim.Initialize()
    ts, xs, us = [0.0], [rear_up_plan.x[0].copy()], [rear_up_plan.u[0]]
    for k, u in enumerate(rear_up_plan.u):
        port.FixValue(ctx, u)
        t_a, t_b = rear_up_plan.t[k], rear_up_plan.t[k + 1]
        for tt in np.linspace(t_a, t_b, samples_per_interval + 1)[1:]:
            sim.AdvanceTo(float(tt))
            ts.append(float(tt))
            xs.append(plant.GetPositionsAndVelocities(ctx).copy())
            us.append(u)
    return dict(t=np.array(ts), x=np.array(xs), u=np.array(us))


def sagittal_report(rear_up_plan: RearUpPlan, config: RearUpConfig, resim: dict) -> dict:
    """The metrics of :func:`littledog_report` for the sagittal re-simulation (plan window).

    The back foot is the pinned pivot, so its slip is 0 by construction; the ground reaction it
    would need is reported instead (min F_z, max |F_x| / F_z against the friction μ).
    """
    plant = make_sagittal_plant()
    problem = RearUpProblem(plant, config)
    n = plant.num_positions()
    q, v, u = resim["x"][:, :n], resim["x"][:, n:], resim["u"]
    g = problem.goal_parts(q)
    pts, pitch = problem.features(q)
    F = pivot_force(problem.kernel, q, v, u)
    radius = sagittal_parameters().foot_radius
    body_height = pts[:, 5, 1] + radius  # the body frame above the ground (z = -radius)
    limits = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    knots = np.searchsorted(resim["t"], rear_up_plan.t - 1e-12)
    deviation = float(np.max(np.abs(resim["x"][knots, :n] - rear_up_plan.x[:, :n])))
    fell = bool(
        np.any(body_height < config.fall_height) or np.any(np.abs(pitch) > config.fall_pitch)
    )
    return dict(
        max_front_foot_height=float(g["foot_clearance"].max()),
        front_foot_height_at_plan_end=float(g["foot_clearance"][-1]),
        front_foot_ahead_of_hip_at_plan_end=float(g["foot_ahead"][-1]),
        max_body_pitch=float(pitch.max()),
        min_body_pitch=float(pitch.min()),
        body_pitch_at_plan_end=float(pitch[-1]),
        max_back_foot_slip=0.0,
        back_foot_pinned=True,
        min_pivot_normal_force=float(F[:, 1].min()),
        max_pivot_friction_ratio=float(np.max(np.abs(F[:, 0]) / np.maximum(F[:, 1], 1e-12))),
        friction=float(config.friction),
        min_body_height=float(body_height.min()),
        fell=fell,
        **_torque_report(u, limits),
        max_joint_torque_per_littledog_joint=float(np.max(np.abs(u)) / 2.0),
        max_state_deviation_from_plan=deviation,
        duration=float(resim["t"][-1]),
    )


@dataclass
class RearUpResult:
    """Everything :func:`run_rear_up` produced.

    Attributes:
      plan: the sagittal plan.
      t, x, position_names: the 3-D log (``x[i]``: the plant's full state at ``t[i]``,
        positions then velocities in the plant's order; ``position_names`` its position names).
      report: ``{"plan": ..., "littledog": ..., "sagittal": ..., "gap": ...}`` (JSON-ready).
      log: the full :class:`LittleDogLog` (desired joint states and feedforward too).
      sagittal: the sagittal re-simulation (``t``, ``x``, ``u``).
    """

    plan: RearUpPlan
    t: np.ndarray
    x: np.ndarray
    position_names: list[str]
    report: dict
    log: LittleDogLog
    sagittal: dict

    def save(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Writes ``out_dir/log.npz`` (t, x, position_names) and ``out_dir/report.json``, each
        atomically (a temporary file in ``out_dir``, then ``os.replace``)."""
        from tspfl_drake.files import atomic_write, save_npz

        out = Path(out_dir)
        log_path = save_npz(
            out / "log.npz",
            t=self.t,
            x=self.x,
            position_names=np.array(self.position_names, dtype=str),
        )
        text = json.dumps(self.report, indent=2, sort_keys=True) + "\n"
        report_path = atomic_write(out / "report.json", text)
        return log_path, report_path


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else str(float(obj))
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def run_rear_up(
    config: RearUpConfig | None = None,
    *,
    meshcat=None,
    rear_up_plan: RearUpPlan | None = None,
) -> RearUpResult:
    """Plans the rear-up, executes it on the 3-D LittleDog, re-simulates it on the sagittal
    plant and reports both (see the module docstring).

    Args:
      config: settings; defaults to :class:`RearUpConfig`.
      meshcat: optional Meshcat for the 3-D run (never started here).
      rear_up_plan: reuse a plan instead of planning.
    Raises:
      NoPathFoundError: the planner found no rear-up (nothing is executed then).
    """
    config = (config or RearUpConfig()).validate()
    rear_up_plan = rear_up_plan or plan_rear_up(config)
    log = simulate_littledog(rear_up_plan, config, meshcat=meshcat)
    resim = simulate_sagittal(rear_up_plan)
    ws = rear_up_plan.weight_shift
    t1 = ws.end_time if ws is not None else 0.0
    dog = littledog_report(log, config, t1 + rear_up_plan.duration, t1)
    sag = sagittal_report(rear_up_plan, config, resim)
    stats = rear_up_plan.stats
    plan_report = dict(
        wall_s=rear_up_plan.wall_s,
        nodes_simulated=stats["nodes_simulated"],
        depth=len(rear_up_plan.u),
        duration=rear_up_plan.duration,
        weight_shift_duration=ws.duration if ws is not None else 0.0,
        weight_shift_settle=ws.settle if ws is not None else 0.0,
        weight_shift_body_end=ws.body[-1] if ws is not None else None,
        com_x_at_plan_start=float(
            RearUpProblem(make_sagittal_plant(), config, rear_up_plan.x[0, :5]).goal_parts(
                rear_up_plan.x[:1, :5]
            )["com_x"][0]
        ),
        seed=config.planner.seed,
        max_torque=float(np.max(np.abs(rear_up_plan.u))),
        rejected_torque=stats["rejected_torque"],
        rejected_joint_limit=stats["rejected_joint_limit"],
        rejected_constraint=stats.get("rejected_constraint", 0),
    )
    keys = ("front_foot_height_at_plan_end", "body_pitch_at_plan_end", "max_body_pitch")
    gap = {f"{k} (3-D minus sagittal)": dog[k] - sag[k] for k in keys}
    gap["max_back_foot_slip (3-D; sagittal is pinned)"] = dog["max_back_foot_slip"]
    cfg = asdict(config)
    report = _jsonable(dict(plan=plan_report, littledog=dog, sagittal=sag, gap=gap, config=cfg))
    return RearUpResult(
        plan=rear_up_plan,
        t=log.t,
        x=log.x,
        position_names=log.position_names,
        report=report,
        log=log,
        sagittal=resim,
    )
