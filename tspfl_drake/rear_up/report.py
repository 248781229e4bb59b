"""Metrics of a rear-up: the 3-D run (front-foot height, pitch, back-foot slip and sliding,
falls, the servos' demanded torque per phase) and the sagittal re-simulation (the same, with the
ground reaction the pinned pivot would need)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RollPitchYaw

from tspfl_drake.rear_up.config import RearUpConfig
from tspfl_drake.rear_up.execution import LittleDogLog
from tspfl_drake.rear_up.problem import RearUpPlan, RearUpProblem
from tspfl_drake.rear_up.template import make_sagittal_plant, mesh_vertices, pivot_force
from tspfl_drake.robots.littledog import (
    LEGS,
    LITTLEDOG_MODEL_NAME,
    littledog_joint_type,
    make_littledog_plant,
)
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters


def torque_report(demanded: np.ndarray, limits: np.ndarray) -> dict:
    ratio = np.abs(demanded) / limits
    return dict(
        max_joint_torque=float(np.max(np.abs(demanded))),
        max_torque_ratio=float(np.max(ratio)),
        effort_limit=float(np.max(limits)),
        time_fraction_saturated=float(np.mean(np.any(ratio > 1.0, axis=1))),
    )


def back_foot_tilt(feet: dict, ctx) -> list[float]:
    """The back lower legs' rotation about +y (rad) at the plant context's positions: what a
    back foot sphere has rolled by (:func:`back_foot_sliding`)."""
    tilt = []
    for leg in ("back_left", "back_right"):
        R = feet[leg].body().EvalPoseInWorld(ctx).rotation().matrix()
        tilt.append(math.atan2(R[0, 2], R[2, 2]))
    return tilt


def back_foot_sliding(back_x: np.ndarray, back_tilt, radius: float) -> np.ndarray:
    """Per sample, the back feet's largest sliding (m): a spherical foot that rolls without
    slipping moves its centre by r Δφ (φ its lower leg's rotation about +y), so the centre's x
    displacement less that is true sliding. ``back_x`` (T, 2): the feet centres' x;
    ``back_tilt`` (T, 2): :func:`back_foot_tilt` per sample."""
    tilt = np.unwrap(np.array(back_tilt), axis=0)
    rolled = radius * (tilt - tilt[0])
    return np.abs(back_x - back_x[0] - rolled).max(axis=1)


def littledog_report(
    log: LittleDogLog, config: RearUpConfig, plan_duration: float, plan_start: float = 0.0
) -> dict:
    """Metrics of the 3-D run: front-foot height, pitch, back-foot slip, falls, torques.

    Heights are of the foot sphere's bottom above the ground (z = 0); pitch is the body's
    nose-up pitch (-RollPitchYaw pitch about +y); slip is the largest horizontal displacement of
    a back foot centre from its start (rolling included), sliding the part of the x
    displacement that rolling does not explain; the demanded torque is the actuator PD law plus the
    feedforward at every plant step (:class:`~tspfl_drake.rear_up.execution.ServoLog`), before
    MultibodyPlant clamps it at the effort limit.
    """
    parts = make_littledog_plant(config.execution.time_step, finalize=False)
    plant, scene_graph = parts.plant, parts.scene_graph
    plant.Finalize()
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    radius = sagittal_parameters().foot_radius
    body = plant.GetBodyByName("body", inst)
    verts = mesh_vertices(scene_graph, plant, body)
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    nq = plant.num_positions()
    front_h, back_xy, rpy, height, body_low, back_tilt = [], [], [], [], [], []
    for x in log.x:
        plant.SetPositions(ctx, x[:nq])
        p = {leg: f.CalcPoseInWorld(ctx).translation() for leg, f in feet.items()}
        back_tilt.append(back_foot_tilt(feet, ctx))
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
    sliding = back_foot_sliding(back_xy[:, :, 0], back_tilt, radius)
    pitch_up = -rpy[:, 1]
    height = np.array(height)
    fell = bool(
        np.any(height < config.fall.height)
        or np.any(np.abs(rpy[:, 0]) > config.fall.roll)
        or np.any(np.abs(rpy[:, 1]) > config.fall.pitch)
    )
    # plan_duration is the log time at which the plan (phase 2) ends; it starts at plan_start.
    in_plan = (log.t >= plan_start - 1e-9) & (log.t <= plan_duration + 1e-9)
    in_shift = log.t < plan_start - 1e-9
    servo = log.servo
    t_servo, demanded, limits = servo.t, servo.demanded(), servo.effort_limit
    i_peak = int(np.argmax(front_h))
    phases = {}
    # A plant step belongs to the phase its end falls in: (start, end].
    s_plan = (t_servo > plan_start + 1e-9) & (t_servo <= plan_duration + 1e-9)
    s_shift = t_servo <= plan_start + 1e-9
    for name, mask, s_mask in (
        ("weight_shift", in_shift, s_shift),
        ("rear_up", in_plan, s_plan),
        ("after", ~in_plan & ~in_shift, ~s_plan & ~s_shift),
    ):
        if mask.any() and s_mask.any():
            tr = torque_report(demanded[s_mask], limits)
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
        stance_damping_peak_torque=float(np.abs(servo.stance_damping_torque()).max(initial=0.0)),
        max_back_foot_slip_during_plan=float(slip[in_plan].max()) if in_plan.any() else None,
        max_back_foot_sliding=float(sliding.max()),
        min_body_height=float(height.min()),
        min_body_geometry_height=float(min(body_low)),
        fell=fell,
        **torque_report(demanded, limits),
        torque_limit_by_joint_type={
            t: float(limits[[littledog_joint_type(j) == t for j in log.actuator_joint_names]].max())
            for t in ("hip_roll", "hip_pitch", "knee")
        },
        duration=float(log.t[-1]),
    )


def sagittal_report(rear_up_plan: RearUpPlan, config: RearUpConfig, resim: dict) -> dict:
    """The metrics of :func:`littledog_report` for the sagittal re-simulation (plan window).

    The back foot is the pivot, pinned (its slip is 0 by construction) or rolling
    (``goal.rolling_feet``: its centre moves r per radian); the ground reaction it needs is
    reported too (min F_z, max |F_x| / F_z against the friction μ).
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
        np.any(body_height < config.fall.height) or np.any(np.abs(pitch) > config.fall.pitch)
    )
    return dict(
        max_front_foot_height=float(g["foot_clearance"].max()),
        front_foot_height_at_plan_end=float(g["foot_clearance"][-1]),
        front_foot_ahead_of_hip_at_plan_end=float(g["foot_ahead"][-1]),
        max_body_pitch=float(pitch.max()),
        min_body_pitch=float(pitch.min()),
        body_pitch_at_plan_end=float(pitch[-1]),
        # A rolling pivot's centre moves r per radian of the passive joint.
        max_back_foot_slip=float(
            problem.kernel.params.rolling_radius * np.max(np.abs(q[:, 0] - q[0, 0]))
        ),
        back_foot_pinned=problem.kernel.params.rolling_radius == 0.0,
        min_pivot_normal_force=float(F[:, 1].min()),
        max_pivot_friction_ratio=float(np.max(np.abs(F[:, 0]) / np.maximum(F[:, 1], 1e-12))),
        friction=float(config.goal.friction),
        min_body_height=float(body_height.min()),
        fell=fell,
        **torque_report(u, limits),
        max_joint_torque_per_littledog_joint=float(np.max(np.abs(u)) / 2.0),
        max_state_deviation_from_plan=deviation,
        duration=float(resim["t"][-1]),
    )
