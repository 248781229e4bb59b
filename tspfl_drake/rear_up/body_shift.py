"""Phases 3 and 4 of the step-up in the template: the pose the robot lands in when it tips onto
its front feet, and the body shift that follows with all four feet down (the rear legs
follow the front ones: the body moves forward and up over the step's edge).

Both are four-foot stances, solved like the weight shift by analytic leg IK
(:class:`~tspfl_drake.rear_up.weight_shift.StanceKinematics`) with the back foot at the pivot
and the front foot where it landed on the step.
"""

from __future__ import annotations

import math

import numpy as np

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.rear_up.step import StepUpProblem
from tspfl_drake.rear_up.step_config import StepUpConfig
from tspfl_drake.rear_up.template import BODY, chain_points, link_angles
from tspfl_drake.rear_up.weight_shift import StanceKinematics, WeightShift, leg_ik
from tspfl_drake.robots.littledog_poses import littledog_leg_geometry

#: How much deeper (m) than in the landed pose the front shin's capsule may overlap the step
#: during the body shift: standing on the top, the shin leans back over the top and the edge
#: beside the foot and may rest on them, but the shift must not press it into the step.
SHIN_REST = 0.001


def landed_pose(problem: StepUpProblem, q_stop: np.ndarray) -> np.ndarray:
    """``q_stop`` tipped about the back feet (the passive angle changed, every actuated joint
    kept) until the front foot's sphere rests on the surface under it: the pose the held joints
    come to rest in when the robot falls onto its front feet.

    Raises:
      ModelParameterError: no tilt within ±0.6 rad puts the foot on the surface.
    """
    a = np.linspace(-0.6, 0.6, 2401)
    Q = np.repeat(np.asarray(q_stop, dtype=float)[None], len(a), axis=0)
    Q[:, 0] += a
    hover = problem.goal_parts(Q)["hover"]
    crossing = np.flatnonzero(np.sign(hover[:-1]) != np.sign(hover[1:]))
    if len(crossing) == 0:
        raise ModelParameterError("the front foot does not reach the surface when the robot tips")
    i = crossing[np.argmin(np.abs(a[crossing]))]
    # Linear interpolation between the two grid points around the root.
    w = hover[i] / (hover[i] - hover[i + 1])
    q = np.asarray(q_stop, dtype=float).copy()
    q[0] += a[i] + w * (a[i + 1] - a[i])
    return q


def set_down_pose(problem: StepUpProblem, q_stop: np.ndarray) -> np.ndarray:
    """``q_stop`` with the front leg re-solved (analytic leg IK, the knee on its branch) so the
    foot's sphere rests on the surface straight below its centre, the body where ``q_stop``
    has it: the pose the set-down brings the joints to, a four-foot stance if the robot is
    where the template says.

    Raises:
      ModelParameterError: the surface is out of the front leg's reach from there.
    """
    q = np.asarray(q_stop, dtype=float).copy()
    # The landing's geometry: the template's (its back feet rolled, if they roll).
    foot = chain_points(problem.kernel, q[None], [problem.points[0]])[0, 0]
    target = np.array([foot[0], problem.terrain.surface_z(foot[:1])[0] + problem._radius])
    p_HF = problem.world_to_hip(q[None], target[None])
    p_HK, p_KF = littledog_leg_geometry()["front"]
    hip, knee = leg_ik(p_HF, p_HK, p_KF, knee_ref=q[4])
    if not (np.isfinite(hip[0]) and np.isfinite(knee[0])):
        raise ModelParameterError("the surface below the front foot is out of its leg's reach")
    q[3], q[4] = hip[0], knee[0]  # front hip = +q4, front knee = +q5 (LittleDog's angles)
    return q


def body_pose(problem: StepUpProblem, q: np.ndarray) -> np.ndarray:
    """The body frame's pose [x, z, pitch nose-up] of template poses q (B, 5)."""
    q = np.atleast_2d(q)
    centre = chain_points(problem.stance_kernel, q, [problem.points[5]])[:, 0]
    return np.column_stack([centre, -link_angles(problem.stance_kernel, q)[:, BODY]])


def _stance_ok(problem, kin, plant, body, config, shin_floor) -> tuple[np.ndarray, np.ndarray]:
    """Per body pose: the stance's q and whether it keeps the weight shift's joint margins and
    the goal's clearances to the ground and the step (the shin's down to ``shin_floor``)."""
    q = kin.q(body)
    ok = np.all(np.isfinite(q), axis=1)
    qs = np.where(np.isfinite(q), q, 0.0)
    lo, hi = plant.GetPositionLowerLimits()[1:], plant.GetPositionUpperLimits()[1:]
    w, g = config.weight_shift, config.goal
    ok &= np.all((qs[:, 1:] >= lo + w.joint_margin) & (qs[:, 1:] <= hi - w.joint_margin), axis=1)
    ok &= (np.abs(qs[:, 1]) >= w.min_knee) & (np.abs(qs[:, 4]) >= w.min_knee)
    m = problem.contact_margins(qs, np.zeros_like(qs), np.zeros((len(qs), 4)))
    ok &= (m["knee_z"] >= g.knee_clearance) & (m["hips_z"] >= g.hip_clearance)
    ok &= m["body_low"] >= g.body_clearance
    ok &= (m["step_body"] >= g.body_clearance) & (m["step_joints"] >= g.knee_clearance)
    ok &= m["step_shank"] >= shin_floor
    return q, ok


def body_shift_trajectory(
    problem: StepUpProblem, q_land: np.ndarray, config: StepUpConfig, plant
) -> WeightShift:
    """Phase 4: the body from the landed pose to the shift's target, feet fixed.

    The target is searched on a grid of body poses around the landed one: those keeping
    :func:`_stance_ok`'s margins with the whole robot's COM within ``com_tolerance`` of
    ``com_fraction`` of the way to the front foot, most level first, then highest; the first
    whose straight path in (x, z, pitch), timed by the quintic smoothstep over
    ``body_shift.duration``, keeps the margins all the way is taken. Then the pose is held for
    ``body_shift.hold``.

    Raises:
      ModelParameterError: no such target, or none reachable by a straight path.
    """
    # The four-foot phase's geometry throughout: IK, COM and clearances on the pinned pivot.
    problem = problem.pinned_view()
    c = config.body_shift
    foot = chain_points(problem.stance_kernel, q_land[None], [problem.points[0]])[0, 0]
    kin = StanceKinematics(problem.stance_kernel, front_foot=foot)
    kin.knee_ref = {"back": -q_land[1], "front": q_land[4]}
    start = body_pose(problem, q_land)[0]
    q_start = kin.q(start[None])[0]
    if not np.allclose(q_start, q_land, atol=1e-6):
        raise ModelParameterError("the landed pose is not a four-foot stance of the IK")
    dx = np.arange(-0.02, 0.2 + 1e-9, 0.005)
    dz = np.arange(-0.04, 0.1 + 1e-9, 0.005)
    pitch = np.arange(start[2] - 0.7, start[2] + 0.2 + 1e-9, 0.025)
    D, Z, P = (a.ravel() for a in np.meshgrid(dx, dz, pitch, indexing="ij"))
    bodies = np.column_stack([start[0] + D, start[1] + Z, P])
    shin = problem.contact_margins(q_land[None], np.zeros((1, 5)), np.zeros((1, 4)))["step_shank"]
    shin_floor = min(float(shin[0]), 0.0) - SHIN_REST
    q, ok = _stance_ok(problem, kin, plant, bodies, config, shin_floor)
    com = problem.stance_kernel.com(np.where(np.isfinite(q), q, 0.0))
    ok &= np.abs(com[:, 0] - c.com_fraction * foot[0]) <= c.com_tolerance
    # At the target the front feet carry the load: the shin's capsule (thicker than the foot's
    # sphere) clear of the step, i.e. the shank steep enough that it does not lie on the top.
    m = problem.contact_margins(
        q0 := np.where(np.isfinite(q), q, 0.0), 0 * q0, np.zeros((len(q0), 4))
    )
    ok &= m["step_shank"] >= c.shin_clearance
    if not ok.any():
        raise ModelParameterError(
            f"no body pose over the landed feet puts the COM at body_shift.com_fraction = "
            f"{c.com_fraction} of the way to the front foot within the margins"
        )
    idx = np.flatnonzero(ok)
    order = idx[np.lexsort((-bodies[idx, 1], np.round(np.abs(bodies[idx, 2]) / 0.025)))]
    K = max(2, int(math.ceil(c.duration / c.sample)) + 1)
    tau = np.linspace(0.0, 1.0, K)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sdot = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / c.duration
    for best in order[:50]:
        goal = bodies[best]
        path = start + s[:, None] * (goal - start)
        qp, okp = _stance_ok(problem, kin, plant, path, config, shin_floor)
        if not okp[1:].all():
            continue
        h = 1e-6
        dq_ds = (
            kin.q(start + (s + h)[:, None] * (goal - start))
            - kin.q(start + (s - h)[:, None] * (goal - start))
        ) / (2 * h)
        v = dq_ds * sdot[:, None]
        v[-1] = 0.0
        qp[0] = q_land
        n_hold = max(1, int(math.ceil(c.hold / c.sample)))
        t = np.concatenate([tau * c.duration, c.duration + np.linspace(0, c.hold, n_hold + 1)[1:]])
        qp = np.vstack([qp, np.repeat(qp[-1:], n_hold, axis=0)])
        v = np.vstack([v, np.zeros((n_hold, 5))])
        return WeightShift(
            t=t,
            q=qp,
            v=v,
            body=np.vstack([path, np.repeat(path[-1:], n_hold, axis=0)]),
            com=problem.stance_kernel.com(qp),
            duration=float(c.duration),
            settle=float(c.hold),
        )
    raise ModelParameterError("no body-shift target is reachable by a straight path")
