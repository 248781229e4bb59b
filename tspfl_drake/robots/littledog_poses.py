"""Poses of LittleDog through its sagittal model: the nominal stance, and the 3-D robot's state
from a sagittal one.

The sagittal model's zero configuration is the 3-D robot's zero pose (legs straight down, body
level) and its joint map is a sign flip per joint (see
:mod:`tspfl_drake.robots.littledog_sagittal`), so it maps velocities the same way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Context

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.robots.littledog import LEGS, LITTLEDOG_MODEL_NAME
from tspfl_drake.robots.littledog_sagittal import (
    BODY_INDEX,
    SAGITTAL_JOINT_NAMES,
    SagittalParameters,
    sagittal_chain,
    sagittal_parameters,
)

#: Knee bend of the nominal stance in rad (|knee| of ``LittleDog.home()`` in RobotLocomotion's
#: LittleDog repository, whose hip pitch there puts the feet 3 cm off the hips; we re-solve the
#: hip pitch so each foot is under its hip).
NOMINAL_KNEE_BEND = 1.55


def _rot_xz(phi: float, p: Sequence[float]) -> np.ndarray:
    """(x, z) of R_y(phi) p: a positive angle turns -z towards -x (the pendulum convention)."""
    c, s = math.cos(phi), math.sin(phi)
    return np.array([c * p[0] + s * p[1], -s * p[0] + c * p[1]])


def _foot_under_hip(p_HK: np.ndarray, p_KF: np.ndarray, knee: float) -> tuple[float, float]:
    """Hip pitch putting the foot straight under the hip, and the hip-to-foot depth (m).

    ``p_HK``: knee in the thigh frame; ``p_KF``: foot in the shank frame (x, z).
    """
    p_HF = p_HK + _rot_xz(knee, p_KF)
    # R_y(theta) turns a vector's angle from -z towards +x, atan2(x, -z), down by theta.
    return math.atan2(p_HF[0], -p_HF[1]), float(np.hypot(*p_HF))


def _leg_geometry(params: SagittalParameters) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per leg end (``front``/``back``): knee in the thigh frame and foot in the shank frame."""
    link = {lk.name: lk for lk in params.links}
    return {
        "front": (np.array(link["front_thigh"].p_LoNext), np.array(link["front_shank"].p_LoNext)),
        # The chain runs up the back leg, so negate its offsets to walk it hip -> knee -> foot.
        "back": (-np.array(link["back_thigh"].p_LoNext), -np.array(link["back_shank"].p_LoNext)),
    }


def littledog_leg_geometry() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per leg end (``front``/``back``), in LittleDog's joint convention: the knee in the thigh
    frame and the foot centre in the shank frame, (x, z) in m (left and right legs alike).

    A foot then sits at R(hip) (p_HK + R(knee) p_KF) from its hip pitch axis, in body axes, with
    R the y-rotation and (hip, knee) the LittleDog joint angles.
    """
    return _leg_geometry(sagittal_parameters())


def littledog_standing_joint_angles(knee_bend: float = NOMINAL_KNEE_BEND) -> dict[str, float]:
    """Joint angles (rad) of the nominal stance: hip roll 0, knees bent, each foot under its hip.

    The front knees bend by ``-knee_bend`` and the back knees by ``+knee_bend`` (LittleDog's
    knees point towards the body centre); each hip pitch is solved so the foot centre lies
    straight below the hip pitch axis with the body level.
    """
    angles = {}
    for end, (p_HK, p_KF) in _leg_geometry(sagittal_parameters()).items():
        knee = -knee_bend if end == "front" else knee_bend
        hip, _ = _foot_under_hip(p_HK, p_KF, knee)
        for side in ("left", "right"):
            angles[f"{end}_{side}_hip_roll"] = 0.0
            angles[f"{end}_{side}_hip_pitch"] = hip
            angles[f"{end}_{side}_knee"] = knee
    return angles


def littledog_standing_height(knee_bend: float = NOMINAL_KNEE_BEND) -> float:
    """Height in m of the body frame above the ground when standing with ``knee_bend``.

    The hip pitch axes lie in the body frame's x-y plane, so this is the hip-to-foot-centre
    depth plus the foot radius: all four feet then touch z = 0.
    """
    params = sagittal_parameters()
    depths = []
    for end, (p_HK, p_KF) in _leg_geometry(params).items():
        knee = -knee_bend if end == "front" else knee_bend
        depths.append(_foot_under_hip(p_HK, p_KF, knee)[1])
    return max(depths) + params.foot_radius


def set_littledog_standing_pose(
    plant: MultibodyPlant,
    context: Context,
    *,
    model_instance: ModelInstanceIndex | None = None,
    knee_bend: float = NOMINAL_KNEE_BEND,
    p_WB_xy: Sequence[float] = (0.0, 0.0),
) -> None:
    """Puts LittleDog in the nominal stance on the ground (z = 0) at rest.

    Args:
      plant: a finalized plant holding LittleDog.
      context: the plant's context, modified in place.
      model_instance: LittleDog's instance; defaults to the one named ``LittleDog``.
      knee_bend: knee bend in rad (see :func:`littledog_standing_joint_angles`).
      p_WB_xy: horizontal position of the body frame in world, in m.
    """
    if model_instance is None:
        model_instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    for name, angle in littledog_standing_joint_angles(knee_bend).items():
        joint = plant.GetJointByName(name, model_instance)
        joint.set_angle(context, angle)
        joint.set_angular_rate(context, 0.0)
    body = plant.GetBodyByName("body", model_instance)
    p_WB = [float(p_WB_xy[0]), float(p_WB_xy[1]), littledog_standing_height(knee_bend)]
    plant.SetFreeBodyPose(context, body, RigidTransform(p_WB))
    plant.SetFreeBodySpatialVelocity(context, body, SpatialVelocity.Zero())


# ---------------------------------------------------------------------------------------------
# Sagittal model
# ---------------------------------------------------------------------------------------------


def _as_sagittal_vector(q: Sequence[float], what: str = "q_sagittal") -> np.ndarray:
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (len(SAGITTAL_JOINT_NAMES),):
        raise ModelParameterError(
            f"{what} must have {len(SAGITTAL_JOINT_NAMES)} entries "
            f"{SAGITTAL_JOINT_NAMES}, got shape {q.shape}"
        )
    return q


def sagittal_to_littledog_joints(
    q_sagittal: Sequence[float], *, pivot: str = "back"
) -> dict[str, float]:
    """LittleDog's 12 joint angles (rad) for a sagittal configuration; also maps velocities.

    Left and right legs both copy the sagittal leg of their end (front/back) and every hip roll
    is 0; see the module docstring for the signs. The passive ``back_foot`` angle is not a joint
    of LittleDog: it sets the body pitch (see :func:`sagittal_body_pose`). ``pivot`` names the
    chain q belongs to (``"front"``: the chain pinned at the front feet).
    """
    q = _as_sagittal_vector(q_sagittal)
    angles = {f"{leg}_hip_roll": 0.0 for leg in LEGS}
    for qi, entry in zip(q, sagittal_chain(pivot), strict=True):
        for name in entry.littledog_joints:
            angles[name] = entry.sign * float(qi)
    return angles


def sagittal_from_littledog_joints(
    joint_angles: Mapping[str, float], body_pitch: float = 0.0, *, pivot: str = "back"
) -> np.ndarray:
    """The sagittal configuration of a LittleDog pose (the inverse of the joint map).

    Args:
      joint_angles: LittleDog joint angles in rad, keyed by joint name (the left legs are used).
      body_pitch: the body's pitch about world +y in rad.
      pivot: the chain to express it in (``"back"`` or ``"front"``).
    """
    chain = sagittal_chain(pivot)
    q = np.zeros(len(chain))
    for i, entry in enumerate(chain):
        if entry.littledog_joints:
            q[i] = entry.sign * float(joint_angles[entry.littledog_joints[0]])
    # The chain's absolute link angles add up: body pitch = q1 + q2 + q3 (both chains).
    q[0] = body_pitch - q[1 : BODY_INDEX + 1].sum()
    return q


def sagittal_standing_pose(
    knee_bend: float = NOMINAL_KNEE_BEND, *, pivot: str = "back"
) -> np.ndarray:
    """Sagittal q (rad, in the ``pivot`` chain's joint order) of the 3-D nominal stance (body
    level)."""
    angles = littledog_standing_joint_angles(knee_bend)
    return sagittal_from_littledog_joints(angles, 0.0, pivot=pivot)


def _sagittal_points(q: np.ndarray, params: SagittalParameters):
    """World (x, z) of each sagittal joint and of the body centre, and the link angles."""
    origins, angles = [], []
    p, phi = np.zeros(2), 0.0
    for qi, link in zip(q, params.links, strict=True):
        phi += qi
        origins.append(p)
        angles.append(phi)
        if link.name == "body":
            p_body_center = p + _rot_xz(phi, params.p_BodyLo_Bo)
        p = p + _rot_xz(phi, link.p_LoNext)
    return origins, angles, p_body_center


def sagittal_body_pose(
    q_sagittal: Sequence[float],
    *,
    p_W_pivot: Sequence[float] | None = None,
    pivot: str = "back",
) -> RigidTransform:
    """Pose X_WB of LittleDog's ``body`` frame for a sagittal configuration.

    Args:
      q_sagittal: sagittal configuration in rad.
      p_W_pivot: where the sagittal pivot (the pivot feet centres' x-z) goes in world, in m; its
        y is the body's lateral position. Defaults to (0, 0, foot_radius): feet on z = 0.
      pivot: the chain q belongs to (``"back"`` or ``"front"``).
    """
    q = _as_sagittal_vector(q_sagittal)
    params = sagittal_parameters(pivot)
    if p_W_pivot is None:
        p_W_pivot = (0.0, 0.0, params.foot_radius)
    _, angles, p_body = _sagittal_points(q, params)
    p_WB = np.array([p_body[0], 0.0, p_body[1]]) + np.asarray(p_W_pivot, dtype=float)
    return RigidTransform(RotationMatrix.MakeYRotation(angles[BODY_INDEX]), p_WB)


def set_littledog_from_sagittal(
    plant: MultibodyPlant,
    context: Context,
    q_sagittal: Sequence[float],
    v_sagittal: Sequence[float] | None = None,
    *,
    model_instance: ModelInstanceIndex | None = None,
    p_W_pivot: Sequence[float] | None = None,
    pivot: str = "back",
) -> None:
    """Sets LittleDog's state to the sagittal state (legs mirrored, hip roll 0).

    Args:
      plant, context: a finalized plant holding LittleDog and its context (modified).
      q_sagittal: sagittal configuration in rad.
      v_sagittal: sagittal joint rates in rad/s; zero if None.
      model_instance: LittleDog's instance; defaults to the one named ``LittleDog``.
      p_W_pivot: world point of the sagittal pivot, in m (see :func:`sagittal_body_pose`).
      pivot: the chain the state belongs to (``"back"`` or ``"front"``).
    """
    if model_instance is None:
        model_instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    q = _as_sagittal_vector(q_sagittal)
    v = np.zeros_like(q) if v_sagittal is None else _as_sagittal_vector(v_sagittal, "v_sagittal")
    rates = sagittal_to_littledog_joints(v, pivot=pivot)
    for name, angle in sagittal_to_littledog_joints(q, pivot=pivot).items():
        joint = plant.GetJointByName(name, model_instance)
        joint.set_angle(context, angle)
        joint.set_angular_rate(context, rates[name])
    body = plant.GetBodyByName("body", model_instance)
    X_WB = sagittal_body_pose(q, p_W_pivot=p_W_pivot, pivot=pivot)
    plant.SetFreeBodyPose(context, body, X_WB)
    # Body velocity: joint i (at world point o_i) turning at v_i about +y moves a point p at
    # v_i * (y x (p - o_i)) = v_i * ((p - o_i)_z, 0, -(p - o_i)_x); the body sees the joints
    # from the pivot foot up to the pivot leg's hip.
    origins, _, p_body = _sagittal_points(q, sagittal_parameters(pivot))
    v_WB = np.zeros(3)
    for v_i, o_i in zip(v[: BODY_INDEX + 1], origins[: BODY_INDEX + 1], strict=True):
        r = p_body - o_i
        v_WB += v_i * np.array([r[1], 0.0, -r[0]])
    w_WB = np.array([0.0, v[: BODY_INDEX + 1].sum(), 0.0])
    plant.SetFreeBodySpatialVelocity(context, body, SpatialVelocity(w=w_WB, v=v_WB))
