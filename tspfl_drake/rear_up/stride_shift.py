"""The bound's weight shifts from where the 3-D robot stands (:func:`stance_shift`), and the
template state of a 3-D state on either pair of feet (:func:`chain_state`).

After a half-stride the feet are no longer in the nominal stance and the body is wherever the
landing left it, often pitched and over the feet it just stood on. The next shift starts at the
measured pose and moves the body, quasi-statically on four feet, until the COM is just inside
the new pivot feet. The feet are spheres: as a shank turns its foot rolls (foot_radius per
radian) instead of staying at a point, which the leg IK here follows, so that the shift does
not drag the feet.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RollPitchYaw

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import ModelParameterError
from tspfl_drake.rear_up.template import (
    BODY,
    FRONT_SHANK,
    chain_points,
    link_angles,
    make_sagittal_plant,
)
from tspfl_drake.rear_up.weight_shift import StanceKinematics, WeightShift, stance_margins
from tspfl_drake.robots.littledog import LITTLEDOG_MODEL_NAME
from tspfl_drake.robots.littledog_poses import sagittal_from_littledog_joints
from tspfl_drake.robots.littledog_sagittal import check_pivot, sagittal_parameters

#: The shift's end pitch (rad, nose-up in the pivot's template: the free end up) aimed at.
PITCH_AIM = 0.1
#: End poses whose straight paths are tried, best first.
MAX_GOALS = 50
#: Pitch rate (rad/s) of the later shifts, beside ``BoundConfig.shift_speed``.
SHIFT_PITCH_RATE = 0.2


def chain_state(plant, x: np.ndarray, pivot: str) -> tuple[np.ndarray, np.ndarray]:
    """The template state (q, v) of the 3-D LittleDog state ``x`` on the ``pivot`` feet: left
    and right legs averaged, the body's pitch and pitch rate; for ``pivot="front"`` in the
    mirrored template (the front-pivot chain's vector negated, see
    :func:`~tspfl_drake.rear_up.execution.joint_map`)."""
    check_pivot(pivot)
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, x)
    nq = plant.num_positions()
    angle, rate = {}, {}
    for j in map(plant.get_joint, plant.GetJointIndices(inst)):
        if j.num_positions() == 1:
            angle[j.name()] = x[j.position_start()]
            rate[j.name()] = x[nq + j.velocity_start()]
    for end in ("front", "back"):
        for kind in ("hip_pitch", "knee"):
            left, right = f"{end}_left_{kind}", f"{end}_right_{kind}"
            angle[left] = 0.5 * (angle[left] + angle[right])
            rate[left] = 0.5 * (rate[left] + rate[right])
    body = plant.GetBodyByName("body", inst)
    pitch = RollPitchYaw(plant.EvalBodyPoseInWorld(ctx, body).rotation()).pitch_angle()
    pitch_rate = plant.EvalBodySpatialVelocityInWorld(ctx, body).rotational()[1]
    sign = 1.0 if pivot == "back" else -1.0
    q = sagittal_from_littledog_joints(angle, pitch, pivot=pivot)
    v = sagittal_from_littledog_joints(rate, pitch_rate, pivot=pivot)
    return sign * q, sign * v


class RollingStance(StanceKinematics):
    """Four-foot leg IK from the template pose ``q_start``: the pivot foot's centre at the
    origin and the free foot's where ``q_start`` has it (not below the ground), each rolling
    without slip
    (foot_radius per radian its shank turns from ``q_start``)."""

    def __init__(self, kernel: PlanarChainKernel, q_start: np.ndarray):
        self.q_start = np.asarray(q_start, dtype=float)
        params = sagittal_parameters()
        foot = (FRONT_SHANK, tuple(params.links[FRONT_SHANK].p_LoNext))
        p = chain_points(kernel, self.q_start[None], [foot])[0, 0]
        # Where it stands, lifted to the ground if it is in it (a foot pressed in, or the
        # averaged legs); a foot a little above the ground stays there, as the leg may not
        # reach lower from the measured pose.
        self.free0 = np.array([p[0], max(float(p[1]), 0.0)])
        super().__init__(kernel, front_foot=self.free0)
        body = (BODY, tuple(params.p_BodyLo_Bo))
        centre = chain_points(kernel, self.q_start[None], [body])[0, 0]
        theta = link_angles(kernel, self.q_start[None])[0, BODY]
        self.stance_body = np.array([centre[0], centre[1], -theta])
        self._radius = params.foot_radius

    def q(self, body: np.ndarray) -> np.ndarray:
        body = np.atleast_2d(body)
        n = len(body)
        back, front = np.zeros((n, 2)), np.tile(self.free0, (n, 1))
        q = None
        for _ in range(8):  # fixed point: the feet roll by the shank angles the IK gives
            self.feet = {"back": back, "front": front}
            q = StanceKinematics.q(self, body)
            qq = np.where(np.isfinite(q), q, 0.0)
            back = np.zeros((n, 2))
            back[:, 0] = self._radius * (qq[:, 0] - self.q_start[0])
            front = np.tile(self.free0, (n, 1))
            front[:, 0] += self._radius * (qq.sum(axis=1) - self.q_start.sum())
        return q


def stance_shift(q_start: np.ndarray, config) -> WeightShift:
    """A weight shift from the template pose ``q_start`` at rest (the measured pose, in the
    pivot's template) to a pose that puts the COM within ``weight_shift.com_x`` just inside the
    pivot feet (from ``config.com_inset`` in), its pitch nearest ``PITCH_AIM`` (ties: the
    highest). The path is a straight line in (x, z, pitch) timed by the quintic smoothstep over
    ``weight_shift.duration`` s, or longer at ``shift_speed`` m/s and ``SHIFT_PITCH_RATE``. If
    the straight paths to the ``MAX_GOALS`` best poses all break a margin, the height and pitch
    are set first, in place, and the body moved after. The IK's start is blended onto
    ``q_start``, so the command starts where the robot is.

    The margins (:func:`~tspfl_drake.rear_up.weight_shift.stance_margins`) must hold
    along the path from its first sample that keeps them on: the measured pose may break one.

    Raises:
      ModelParameterError: no pose within the margins reaches the COM window (the feet are
        too far apart), or every path tried breaks a margin.
    """
    c = config
    plant = make_sagittal_plant()
    kernel = PlanarChainKernel.from_plant(plant)
    kin = RollingStance(kernel, q_start)
    dx = np.arange(-0.10, 0.32 + 1e-9, 0.005)
    dz = np.arange(-0.05, 0.10 + 1e-9, 0.005)
    pitch = np.arange(-0.4, c.weight_shift.max_pitch + 1e-9, 0.025)
    D, Z, P = (a.ravel() for a in np.meshgrid(dx, dz, pitch, indexing="ij"))
    body = np.column_stack([kin.stance_body[0] - D, kin.stance_body[1] + Z, P])
    q, ok = stance_margins(kin, plant, body, c)
    com = kernel.com(np.where(np.isfinite(q), q, 0.0))
    inset = c.com_inset
    inside = ok & (com[:, 0] >= inset) & (com[:, 0] <= inset + c.weight_shift.com_x)
    if not inside.any():
        reach = float(com[ok, 0].min()) if ok.any() else math.inf
        raise ModelParameterError(
            f"no four-foot pose brings the COM within {c.weight_shift.com_x} m of the pivot "
            f"feet from this stance (free foot {kin.free0[0]:.3f} m away; the COM gets to "
            f"{reach:.3f} m): take a shorter reach"
        )
    start = kin.stance_body
    idx = np.flatnonzero(inside)
    order = idx[np.lexsort((-body[idx, 1], np.abs(body[idx, 2] - PITCH_AIM)))][:MAX_GOALS]
    path = None
    # The most level end pose first, on a straight path; the next if that is blocked; then each
    # with its height and pitch set first, in place, and the body moved after.
    for via in (False, True):
        for i in order:
            goal = body[i]
            points = [start, np.array([start[0], goal[1], goal[2]]), goal] if via else [start, goal]
            path = _path(kin, plant, c, points)
            if path is not None:
                break
        if path is not None:
            break
    if path is None:
        raise ModelParameterError(
            f"every weight-shift path to the {len(order)} best end poses breaks a margin "
            "(joint limits, bent knees, knee and body clearance)"
        )
    t, q, v, poses, sigma, sigma_dot = path
    error = kin.q_start - q[0]  # the IK's start against the measured joints: faded out
    q = q + (1.0 - sigma)[:, None] * error[None]
    v = v - sigma_dot[:, None] * error[None]
    period = c.weight_shift.sample
    T = float(t[-1])
    n_hold = max(1, int(math.ceil(c.weight_shift.settle / period)))
    t = np.concatenate([t, T + np.linspace(0, c.weight_shift.settle, n_hold + 1)[1:]])
    q = np.vstack([q, np.repeat(q[-1:], n_hold, axis=0)])
    v = np.vstack([v, np.zeros((n_hold, q.shape[1]))])
    v[-1] = 0.0
    return WeightShift(
        t=t,
        q=q,
        v=v,
        body=np.vstack([poses, np.repeat(poses[-1:], n_hold, axis=0)]),
        com=kernel.com(q),
        duration=T,
        settle=float(c.weight_shift.settle),
    )


def _path(kin, plant, c, points):
    """Body poses through ``points`` (straight segments, each timed by the quintic smoothstep
    over max(``weight_shift.duration``, its travel at ``shift_speed`` and
    ``SHIFT_PITCH_RATE``), at rest at every point) and their joints; None if the path breaks
    a margin after its first sample that keeps them (the measured pose may break one). Returns
    ``(t, q, v, poses, sigma, sigma_dot)``: σ is the first segment's progress (0 to 1, then 1)."""
    period = c.weight_shift.sample
    ts, P, D, S, Sd = [], [], [], [], []
    t0 = 0.0
    for k, (a, b) in enumerate(zip(points[:-1], points[1:], strict=True)):
        T = max(
            c.weight_shift.duration,
            float(np.abs(b[:2] - a[:2]).max()) / c.shift_speed,
            abs(b[2] - a[2]) / SHIFT_PITCH_RATE,
        )
        K = max(2, int(math.ceil(T / period)) + 1)
        tau = np.linspace(0.0, 1.0, K)[(1 if k else 0) :]
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sdot = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        ts.append(t0 + tau * T)
        P.append(_pose(a, b, s))
        D.append(sdot[:, None] * (b - a)[None])
        S.append(s if k == 0 else np.ones_like(s))
        Sd.append(sdot if k == 0 else np.zeros_like(s))
        t0 += T
    t, poses, rates = np.concatenate(ts), np.vstack(P), np.vstack(D)
    q, ok = stance_margins(kin, plant, poses, c)
    if not (np.all(np.isfinite(q)) and ok[-1] and ok[np.argmax(ok) :].all()):
        return None
    h = 1e-6
    v = (kin.q(poses + h * rates) - kin.q(poses - h * rates)) / (2 * h)
    return t, q, v, poses, np.concatenate(S), np.concatenate(Sd)


def _pose(start: np.ndarray, goal: np.ndarray, s) -> np.ndarray:
    return start + np.asarray(s)[:, None] * (goal - start)
