"""Phase 1 of the rear-up, the weight shift: four feet on the ground, the body moved back and
pitched nose-up by analytic leg IK with both feet fixed, until the whole robot's COM is just
ahead of the back feet. From the nominal stance the COM is far ahead of them, so a template
pinned there would start falling forward at once; after the shift gravity's moment about the
back feet is small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import ModelParameterError
from tspfl_drake.rear_up.config import RearUpConfig
from tspfl_drake.rear_up.template import (
    BODY,
    FRONT_SHANK,
    body_low,
    chain_points,
    make_sagittal_plant,
    rot,
)
from tspfl_drake.robots.littledog_poses import (
    littledog_leg_geometry,
    littledog_standing_joint_angles,
    sagittal_standing_pose,
)
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters
from tspfl_drake.values import wrap_angle


def leg_ik(p_HF: np.ndarray, p_HK, p_KF, knee_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """Analytic IK of a LittleDog leg in the sagittal plane, batched.

    Solves p_HF = R(h) (p_HK + R(k) p_KF) for the hip pitch h and knee k (LittleDog's joint
    angles; R the y-rotation of :func:`~tspfl_drake.rear_up.template.rot`). With
    w(k) = p_HK + R(k) p_KF, |w|² = |p_HK|² + |p_KF|² + 2 p_HK·R(k) p_KF and
    p_HK·R(k) p_KF = A cos k + B sin k = ρ cos(k - β), so k = β ± acos(C / ρ),
    C = (|p_HF|² - |p_HK|² - |p_KF|²) / 2; the branch nearer ``knee_ref`` (the stance's knee) is
    kept. R(h) turns a vector's angle atan2(x, -z) down by h, so h = ∠w(k) - ∠p_HF.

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
    k = np.stack([wrap_angle(beta + d), wrap_angle(beta - d)], axis=1)
    knee = k[np.arange(len(k)), np.argmin(np.abs(k - knee_ref), axis=1)]
    w = t[:, None] + np.stack(
        [np.cos(knee) * s[0] + np.sin(knee) * s[1], -np.sin(knee) * s[0] + np.cos(knee) * s[1]]
    )
    hip = wrap_angle(np.arctan2(w[0], -w[1]) - np.arctan2(p_HF[:, 0], -p_HF[:, 1]))
    return hip, knee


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


class StanceKinematics:
    """Sagittal IK of a body pose with both feet fixed: the back foot at the pivot and the front
    foot where the nominal stance puts it, or at ``front_foot`` (template x, z) if given."""

    def __init__(self, kernel: PlanarChainKernel, front_foot=None):
        self.kernel = kernel
        params = sagittal_parameters()
        self.geometry = littledog_leg_geometry()
        self.p_BodyLo_Bo = np.array(params.p_BodyLo_Bo)
        half = self.p_BodyLo_Bo[0]  # back hip at (-half, 0) in the body frame
        self.hips = {"back": np.array([-half, 0.0]), "front": np.array([half, 0.0])}
        stance = littledog_standing_joint_angles()
        self.knee_ref = {end: stance[f"{end}_left_knee"] for end in ("back", "front")}
        q0 = sagittal_standing_pose()
        front = (FRONT_SHANK, tuple(params.links[FRONT_SHANK].p_LoNext))
        body = (BODY, tuple(params.p_BodyLo_Bo))
        pts = chain_points(kernel, q0[None], [front, body])[0]
        self.feet = {"back": np.zeros(2), "front": pts[0]}
        if front_foot is not None:
            self.feet["front"] = np.asarray(front_foot, dtype=float)
        self.stance_body = np.array([pts[1, 0], pts[1, 1], 0.0])

    def q(self, body: np.ndarray) -> np.ndarray:
        """Sagittal q (B, 5) of body poses (B, 3) [x, z, pitch nose-up]; NaN if unreachable."""
        body = np.atleast_2d(body)
        theta = -body[:, 2]  # the chain's absolute body angle (about +y)
        q = np.zeros((len(body), 5))
        joints = {}
        for end in ("back", "front"):
            hip_W = body[:, :2] + rot(theta, self.hips[end])
            p_HF = rot(-theta, (self.feet[end] - hip_W).T)
            joints[end] = leg_ik(p_HF, *self.geometry[end], self.knee_ref[end])
        # The joint map of tspfl_drake.robots.littledog_sagittal: back_knee = -q2,
        # back_hip = -q3, front + q4, q5.
        q[:, 1], q[:, 2] = -joints["back"][1], -joints["back"][0]
        q[:, 3], q[:, 4] = joints["front"][0], joints["front"][1]
        q[:, 0] = theta - q[:, 1] - q[:, 2]
        return q


def stance_margins(
    kin: StanceKinematics, plant: MultibodyPlant, body: np.ndarray, config
) -> tuple[np.ndarray, np.ndarray]:
    """Per body pose: sagittal q and whether it keeps the phase-1 margins (WeightShiftConfig)."""
    c = config
    q = kin.q(body)
    ok = np.all(np.isfinite(q), axis=1)
    qs = np.where(np.isfinite(q), q, 0.0)
    lo, hi = plant.GetPositionLowerLimits()[1:], plant.GetPositionUpperLimits()[1:]
    m = c.weight_shift.joint_margin
    ok &= np.all((qs[:, 1:] >= lo + m) & (qs[:, 1:] <= hi - m), axis=1)
    # Knees kept bent (away from the straight-leg singularity where IK and servos misbehave).
    ok &= (np.abs(qs[:, 1]) >= c.weight_shift.min_knee) & (
        np.abs(qs[:, 4]) >= c.weight_shift.min_knee
    )
    knees = chain_points(kin.kernel, qs, [(FRONT_SHANK, (0.0, 0.0)), (BODY - 1, (0.0, 0.0))])
    ok &= knees[:, :, 1].min(axis=1) >= c.goal.knee_clearance
    ok &= body_low(kin.kernel, qs, kin.p_BodyLo_Bo) >= c.goal.body_clearance
    return q, ok


def weight_shift_target(config: RearUpConfig | None = None) -> np.ndarray:
    """Phase 1's end pose of the body frame [x, z, pitch nose-up] (m, m, rad), feet fixed.

    A deterministic grid search over the body's backward shift, height change and pitch: among
    the poses that keep the margins of :func:`stance_margins` (joint limits, bent knees,
    knees and body outline above the ground) and whose whole-robot COM lies within
    ``weight_shift.com_x`` ahead of the back-foot centres, the one with the largest nose-up
    pitch (ties: the highest body). Gravity's moment about the back feet is then at most
    m g ``weight_shift.com_x`` when the front feet lift off.
    """
    c = (config or RearUpConfig()).validate()
    plant = make_sagittal_plant()
    kin = StanceKinematics(PlanarChainKernel.from_plant(plant))
    dx = np.arange(0.0, 0.16 + 1e-9, 0.005)
    dz = np.arange(-0.05, 0.05 + 1e-9, 0.005)
    pitch = np.arange(0.0, c.weight_shift.max_pitch + 1e-9, 0.025)
    D, Z, P = (a.ravel() for a in np.meshgrid(dx, dz, pitch, indexing="ij"))
    body = np.column_stack([kin.stance_body[0] - D, kin.stance_body[1] + Z, P])
    q, ok = stance_margins(kin, plant, body, c)
    com = kin.kernel.com(np.where(np.isfinite(q), q, 0.0))
    ok &= (com[:, 0] <= c.weight_shift.com_x) & (com[:, 0] >= 0.0)
    if not ok.any():
        raise ModelParameterError(
            "no weight-shift pose keeps the margins with the COM within "
            f"weight_shift.com_x = {c.weight_shift.com_x} m of the back feet"
        )
    idx = np.flatnonzero(ok)
    best = idx[np.lexsort((-body[idx, 1], -body[idx, 2]))[0]]
    return body[best]


def weight_shift_trajectory(config: RearUpConfig | None = None) -> WeightShift:
    """Phase 1: the body pose path from the nominal stance to :func:`weight_shift_target`.

    The pose moves along a straight line in (x, z, pitch) timed by the quintic smoothstep
    s(τ) = 10τ³ - 15τ⁴ + 6τ⁵ (τ = t / ``weight_shift.duration``: zero rate and acceleration at
    both ends, so it starts and ends at rest and stays quasi-static); each sample's legs come
    from :func:`leg_ik` with both feet fixed. Rates are dq/ds ṡ (dq/ds by central differences).
    The final pose is then held for ``weight_shift.settle`` seconds.

    Raises:
      ModelParameterError: if a pose on the way breaks the margins (joint limits, knees, body).
    """
    c = (config or RearUpConfig()).validate()
    plant = make_sagittal_plant()
    kin = StanceKinematics(PlanarChainKernel.from_plant(plant))
    goal = weight_shift_target(c)
    T, period = c.weight_shift.duration, c.weight_shift.sample
    K = max(2, int(math.ceil(T / period)) + 1)
    tau = np.linspace(0.0, 1.0, K)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sdot = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    pose = lambda ss: kin.stance_body + np.asarray(ss)[:, None] * (goal - kin.stance_body)  # noqa: E731
    q, ok = stance_margins(kin, plant, pose(s), c)
    if not ok.all():
        raise ModelParameterError(
            f"the weight-shift path breaks a margin at s = {s[np.flatnonzero(~ok)[0]]:.3f}"
        )
    h = 1e-6
    dq_ds = (kin.q(pose(s + h)) - kin.q(pose(s - h))) / (2 * h)
    v = dq_ds * sdot[:, None]
    t = tau * T
    if c.weight_shift.settle > 0:
        n_hold = max(1, int(math.ceil(c.weight_shift.settle / period)))
        t_hold = T + np.linspace(0, c.weight_shift.settle, n_hold + 1)[1:]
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
        settle=float(c.weight_shift.settle),
    )
