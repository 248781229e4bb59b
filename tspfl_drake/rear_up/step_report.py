"""Metrics of a step-up on the 3-D robot: where the feet end against the step, the body mesh's
clearance to the step and the ground, falls, slip, and the servos' demanded torque per phase.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Convex, Mesh, Role
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import CoulombFriction

from tspfl_drake.rear_up.execution import LittleDogLog
from tspfl_drake.rear_up.report import back_foot_sliding, back_foot_tilt, torque_report
from tspfl_drake.rear_up.step_config import StepUpConfig
from tspfl_drake.robots.littledog import (
    LEGS,
    LITTLEDOG_MODEL_NAME,
    add_step,
    make_littledog_plant,
)
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters


class BodyClearance:
    """Signed distances from LittleDog's body mesh to the step and to the ground, by Drake's
    geometry queries.

    The body has no collision geometry (only the lower legs collide), so this builds a plant of
    its own for the check: the robot, the ground and the step as in the run, plus the convex
    hull of the body's visual mesh registered as a collision shape of the body. The distances
    are exact for that hull (the mesh lies inside it), positive when clear.
    """

    def __init__(self, config: StepUpConfig):
        parts = make_littledog_plant(config.execution.time_step, finalize=False)
        plant, scene_graph = parts.plant, parts.scene_graph
        s = config.step
        add_step(plant, s.height, s.x_edge, depth=s.depth, width=s.width, friction=s.friction)
        inspector = scene_graph.model_inspector()
        body = plant.GetBodyByName("body", plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME))
        frame = plant.GetBodyFrameIdOrThrow(body.index())
        self._hulls = []
        for gid in inspector.GetGeometries(frame, Role.kIllustration):
            shape = inspector.GetShape(gid)
            if isinstance(shape, Mesh):
                hull = Convex(shape.source(), shape.scale3())
                self._hulls.append(
                    plant.RegisterCollisionGeometry(
                        body,
                        inspector.GetPoseInFrame(gid),
                        hull,
                        f"body_hull_{len(self._hulls)}",
                        CoulombFriction(1.0, 1.0),
                    )
                )
        plant.Finalize()
        world = {
            inspector.GetName(g): g for g in plant.GetCollisionGeometriesForBody(plant.world_body())
        }
        self._step = next(g for name, g in world.items() if name.endswith("step"))
        self._ground = next(g for name, g in world.items() if name.endswith("ground"))
        self.diagram = parts.builder.Build()
        self.plant = plant
        self._context = self.diagram.CreateDefaultContext()
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)

    def __call__(self, positions: np.ndarray) -> tuple[float, float]:
        """(clearance to the step, clearance to the ground) at the plant positions, m."""
        self.plant.SetPositions(self._plant_context, positions)
        query = self.plant.get_geometry_query_input_port().Eval(self._plant_context)
        d_step = min(
            query.ComputeSignedDistancePairClosestPoints(h, self._step).distance
            for h in self._hulls
        )
        d_ground = min(
            query.ComputeSignedDistancePairClosestPoints(h, self._ground).distance
            for h in self._hulls
        )
        return float(d_step), float(d_ground)


def step_report(log: LittleDogLog, config: StepUpConfig, phases: dict[str, tuple]) -> dict:
    """Metrics of the 3-D step-up.

    Args:
      log: the 3-D run.
      config: its settings (the step, the fall criteria).
      phases: name -> (start, end) log times of each phase, in order.

    Returns (JSON-ready): ``step`` {height, x_edge, depth}; ``feet``: per leg its final centre
    (x, y, z), ``on_step`` (its sphere resting on the top, wholly past the edge), the sphere's
    height above the top and how far past the edge it is; ``front_feet_on_step`` and
    ``all_feet_on_step``; ``phases``: per phase the servos' largest demanded torque against
    its limit (``max_demand_ratio``) and the share of samples over it; the body mesh's least
    clearance to the step and to the ground; fell; the back feet's largest horizontal
    displacement (rolling included) and sliding (what rolling does not explain); the body's
    final height and pitch.
    """
    clearance = BodyClearance(config)
    plant = clearance.plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    radius = sagittal_parameters().foot_radius
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    body = plant.GetBodyByName("body", inst)
    nq = plant.num_positions()
    s = config.step
    P, rpy, height, d_step, d_ground, back_tilt = [], [], [], [], [], []
    for x in log.x:
        plant.SetPositions(ctx, x[:nq])
        P.append([feet[leg].CalcPoseInWorld(ctx).translation() for leg in LEGS])
        back_tilt.append(back_foot_tilt(feet, ctx))
        X_WB = plant.EvalBodyPoseInWorld(ctx, body)
        rpy.append(RollPitchYaw(X_WB.rotation()).vector())
        height.append(X_WB.translation()[2])
        a, b = clearance(x[:nq])
        d_step.append(a)
        d_ground.append(b)
    P, rpy, height = np.array(P), np.array(rpy), np.array(height)
    fell = bool(
        np.any(height < config.fall.height)
        or np.any(np.abs(rpy[:, 0]) > config.fall.roll)
        or np.any(np.abs(rpy[:, 1]) > config.fall.pitch)
    )
    final = {}
    for i, leg in enumerate(LEGS):
        p = P[-1, i]
        above = p[2] - radius - s.height
        past = p[0] - radius - s.x_edge
        final[leg] = dict(
            position=p,
            height_above_top=float(above),
            past_edge=float(past),
            on_step=bool(past >= 0.0 and abs(above) <= 0.003),
        )
    back = P[:, [LEGS.index("back_left"), LEGS.index("back_right")], :2]
    slip = np.linalg.norm(back - back[0], axis=2).max(axis=1)
    sliding = back_foot_sliding(back[:, :, 0], back_tilt, radius)
    servo = log.servo
    t_servo, demanded, limits = servo.t, servo.demanded(), servo.effort_limit
    per_phase = {}
    for name, (t0, t1) in phases.items():
        mask = (log.t >= t0 - 1e-9) & (log.t <= t1 + 1e-9)
        s_mask = (t_servo > t0 + 1e-9) & (t_servo <= t1 + 1e-9)  # steps ending in the phase
        if mask.any() and s_mask.any():
            tr = torque_report(demanded[s_mask], limits)
            per_phase[name] = dict(
                start=float(t0),
                end=float(t1),
                max_demand_ratio=tr["max_torque_ratio"],
                max_joint_torque=tr["max_joint_torque"],
                time_fraction_saturated=tr["time_fraction_saturated"],
                min_body_step_clearance=float(np.min(np.array(d_step)[mask])),
                max_back_foot_sliding=float(sliding[mask].max()),
            )
    total = torque_report(demanded, limits)
    return dict(
        step=dict(height=s.height, x_edge=s.x_edge, depth=s.depth),
        feet=final,
        front_feet_on_step=all(final[leg]["on_step"] for leg in LEGS if leg.startswith("front")),
        all_feet_on_step=all(f["on_step"] for f in final.values()),
        phases=per_phase,
        max_demand_ratio=total["max_torque_ratio"],
        stance_damping_peak_torque=float(np.abs(servo.stance_damping_torque()).max(initial=0.0)),
        min_body_step_clearance=float(min(d_step)),
        min_body_ground_clearance=float(min(d_ground)),
        fell=fell,
        max_back_foot_slip=float(slip.max()),
        max_back_foot_sliding=float(sliding.max()),
        final_body_height=float(height[-1]),
        final_body_pitch=float(-rpy[-1, 1]),
        max_abs_roll=float(np.abs(rpy[:, 0]).max()),
        duration=float(log.t[-1]),
    )
