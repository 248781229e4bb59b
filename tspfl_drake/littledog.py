"""LittleDog: the 3-D quadruped of the ``underactuated`` package and a sagittal 5-link model of it.

**3-D robot.** :func:`add_littledog` parses ``package://underactuated/models/littledog/
LittleDog.urdf`` (converted from Boston Dynamics' ``little_dog.sd``): a floating ``body`` (19
positions, 18 velocities: quaternion, position, 12 joints) and four legs ``front_left``,
``front_right``, ``back_left``, ``back_right``, each with ``<leg>_hip_roll`` (about +x),
``<leg>_hip_pitch`` and ``<leg>_knee`` (about +y) and a foot frame ``<leg>_foot_center`` at the
centre of the spherical foot. The URDF has no effort limits; we apply
:data:`LITTLEDOG_EFFORT_LIMITS`, which MultibodyPlant enforces by clamping the actuation input
(and the output of actuator PD controllers) to ±limit.

**Sagittal model.** ``models/littledog/littledog_sagittal.urdf`` is a planar PAAAA chain (all
joints revolute about +y, links in the x-z plane, ``link_i`` frame at joint ``i`` as in the
pendula of :mod:`tspfl_drake.models`)::

    world --back_foot (P)--> back_shank --back_knee (A)--> back_thigh --back_hip (A)--> body
          --front_hip (A)--> front_thigh --front_knee (A)--> front_shank

The back foot centre is pinned at the world origin; the chain climbs the back leg upside down
(foot -> knee -> hip), crosses the body and descends the front leg. Left and right legs are
lumped into one leg per side and the hip-roll links (roll held at 0) into the body; every number
is derived from the 3-D URDF by :func:`sagittal_parameters` and the shipped URDF is exactly
:func:`sagittal_urdf` (a test compares them). Unlike the pendula, the zero configuration is the
3-D robot's zero pose (legs straight down, body level), so the joint maps are sign flips:

====================  ======================================================================
sagittal joint        LittleDog joints (left and right alike)
====================  ======================================================================
``back_foot`` q1      none (passive); q1 = body pitch + back hip pitch + back knee
``back_knee`` q2      ``back_*_knee`` = -q2 (the chain runs through the knee from below)
``back_hip`` q3       ``back_*_hip_pitch`` = -q3
``front_hip`` q4      ``front_*_hip_pitch`` = +q4
``front_knee`` q5     ``front_*_knee`` = +q5
====================  ======================================================================

The map is linear without offsets, so it maps velocities the same way; a sagittal torque splits
equally onto the two joints it lumps (with the same sign flip).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from pydrake.geometry import Box, SceneGraph, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Context, DiagramBuilder

from tspfl_drake.errors import MissingDependencyError, ModelParameterError
from tspfl_drake.models import PACKAGE_NAME, ConfigureParser, model_dir

#: URL of the 3-D robot (needs the ``underactuated`` package).
LITTLEDOG_URL = "package://underactuated/models/littledog/LittleDog.urdf"
#: Model instance name the URDF gives the 3-D robot.
LITTLEDOG_MODEL_NAME = "LittleDog"
#: URL and model name of the shipped sagittal model (part of tspfl_drake; no extra dependency).
SAGITTAL_URL = f"package://{PACKAGE_NAME}/littledog/littledog_sagittal.urdf"
SAGITTAL_MODEL_NAME = "littledog_sagittal"
#: Leg name prefixes of the 3-D robot and the joint types of each leg.
LEGS = ("front_left", "front_right", "back_left", "back_right")
JOINT_TYPES = ("hip_roll", "hip_pitch", "knee")

#: Per-joint effort limits of the 3-D robot in N m, keyed by joint type.
#:
#: LittleDog's URDF (and the ``little_dog.sd`` it came from) carries no torque data and we found
#: no published per-joint torque figure, so these are engineering estimates from the model's own
#: numbers: total mass 2.746 kg, weight W = 26.9 N; thigh 0.0751 m, knee-to-foot 0.102 m.
#: Holding the robot on two legs (trot or bound stance) puts W/2 = 13.5 N on a foot. With the foot
#: under the hip, the knee carries W/2 times the horizontal knee-to-foot lever, at most the thigh
#: length: 13.5 N x 0.075 m = 1.0 N m (0.70 N m in the nominal stance). The hip pitch carries
#: W/2 times the horizontal hip-to-foot offset, up to about one thigh length in a stride: 1.0 N m.
#: Dynamic gaits see ground forces of 2-3 body weights on two legs, so we allow ~3x: 3 N m for
#: hip pitch and knee. Hip roll only resists lateral moments (the foot sits 0.024 m outboard of
#: the roll axis, up to ~0.06 m with the leg splayed): 13.5 N x 0.06 m x ~2.5 = 2 N m. These are
#: magnitudes a small geared DC motor delivers at a joint; the tests check that they hold the
#: nominal stance on two legs with a margin of at least 2.
LITTLEDOG_EFFORT_LIMITS: dict[str, float] = {"hip_roll": 2.0, "hip_pitch": 3.0, "knee": 3.0}

#: Coulomb friction of the ground (the URDF's feet default to 1.0 too), dimensionless.
GROUND_FRICTION = 1.0
#: Knee bend of the nominal stance in rad (|knee| of ``LittleDog.home()`` in RobotLocomotion's
#: LittleDog repository, whose hip pitch there puts the feet 3 cm off the hips; we re-solve the
#: hip pitch so each foot is under its hip).
NOMINAL_KNEE_BEND = 1.55

#: Sagittal joint names in chain (= position) order.
SAGITTAL_JOINT_NAMES = ("back_foot", "back_knee", "back_hip", "front_hip", "front_knee")
#: Sagittal link names in chain order.
SAGITTAL_LINK_NAMES = ("back_shank", "back_thigh", "body", "front_thigh", "front_shank")


class _ChainEntry(NamedTuple):
    joint: str  # sagittal joint at the top of `link`
    link: str  # sagittal link (its frame sits at `joint`)
    joint_frames: tuple[str, str]  # 3-D frames (left, right) located at this joint
    littledog_joints: tuple[str, ...]  # 3-D joints this sagittal joint drives
    sign: int  # littledog angle = sign * sagittal angle
    bodies: tuple[str, ...]  # 3-D bodies lumped into `link`


_CHAIN = (
    _ChainEntry(
        joint="back_foot",
        link="back_shank",
        joint_frames=("back_left_foot_center", "back_right_foot_center"),
        littledog_joints=(),
        sign=0,
        bodies=("back_left_lower_leg", "back_right_lower_leg"),
    ),
    _ChainEntry(
        joint="back_knee",
        link="back_thigh",
        joint_frames=("back_left_lower_leg", "back_right_lower_leg"),
        littledog_joints=("back_left_knee", "back_right_knee"),
        sign=-1,
        bodies=("back_left_upper_leg", "back_right_upper_leg"),
    ),
    _ChainEntry(
        joint="back_hip",
        link="body",
        joint_frames=("back_left_upper_leg", "back_right_upper_leg"),
        littledog_joints=("back_left_hip_pitch", "back_right_hip_pitch"),
        sign=-1,
        bodies=("body", "front_left_hip", "front_right_hip", "back_left_hip", "back_right_hip"),
    ),
    _ChainEntry(
        joint="front_hip",
        link="front_thigh",
        joint_frames=("front_left_upper_leg", "front_right_upper_leg"),
        littledog_joints=("front_left_hip_pitch", "front_right_hip_pitch"),
        sign=1,
        bodies=("front_left_upper_leg", "front_right_upper_leg"),
    ),
    _ChainEntry(
        joint="front_knee",
        link="front_shank",
        joint_frames=("front_left_lower_leg", "front_right_lower_leg"),
        littledog_joints=("front_left_knee", "front_right_knee"),
        sign=1,
        bodies=("front_left_lower_leg", "front_right_lower_leg"),
    ),
)
_FRONT_FOOT_FRAMES = ("front_left_foot_center", "front_right_foot_center")
#: Index of the body in the chain: joints 0.._BODY carry it (its pitch is their sum).
_BODY = SAGITTAL_LINK_NAMES.index("body")


# ---------------------------------------------------------------------------------------------
# 3-D robot
# ---------------------------------------------------------------------------------------------


def _require_underactuated() -> None:
    try:
        import underactuated  # noqa: F401
    except ImportError as e:
        raise MissingDependencyError(
            "LittleDog's URDF and meshes ship in the `underactuated` package, which is not "
            "installed; install it with: pip install underactuated"
        ) from e


def littledog_joint_type(joint_name: str) -> str:
    """The joint type (``hip_roll``, ``hip_pitch`` or ``knee``) of a LittleDog joint name."""
    for t in JOINT_TYPES:
        if joint_name.endswith("_" + t):
            return t
    raise ModelParameterError(f"{joint_name!r} is not a LittleDog leg joint ({JOINT_TYPES})")


def apply_littledog_effort_limits(
    plant: MultibodyPlant,
    model_instance: ModelInstanceIndex,
    limits: Mapping[str, float] = LITTLEDOG_EFFORT_LIMITS,
) -> None:
    """Sets every LittleDog actuator's effort limit (N m) from ``limits`` keyed by joint type.

    Works before or after Finalize (MultibodyPlant clamps actuation to the limit either way).
    """
    # GetJointActuatorIndices(model_instance) is empty before Finalize in Drake 1.51, so filter
    # the plant-wide list by instance.
    for a in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(a)
        if actuator.model_instance() != model_instance:
            continue
        actuator.set_effort_limit(float(limits[littledog_joint_type(actuator.joint().name())]))


def add_ground(plant: MultibodyPlant, *, friction: float = GROUND_FRICTION) -> None:
    """Adds the ground, a 20 m x 20 m x 1 m box whose top face is z = 0, to the world body.

    A box rather than a HalfSpace: it contacts the same way within 10 m of the origin, and Drake
    1.51 logs a warning for a rigid half-space (unsupported by deformable contact).

    Args:
      plant: an unfinalized plant registered with a SceneGraph.
      friction: static and dynamic Coulomb friction coefficient (dimensionless).
    """
    if not plant.geometry_source_is_registered():
        raise ValueError(
            "the ground needs contact geometry, but the plant is not registered with a "
            "SceneGraph: build it with AddMultibodyPlantSceneGraph or pass ground=False"
        )
    size, thickness = 20.0, 1.0  # m
    world = plant.world_body()
    X_WG = RigidTransform([0.0, 0.0, -thickness / 2])
    box = Box(size, size, thickness)
    plant.RegisterCollisionGeometry(world, X_WG, box, "ground", CoulombFriction(friction, friction))
    plant.RegisterVisualGeometry(world, X_WG, box, "ground_visual", np.array([0.85, 0.8, 0.7, 1]))


def add_littledog(plant: MultibodyPlant, *, ground: bool = True) -> ModelInstanceIndex:
    """Adds LittleDog (12 actuators; 19 positions, 18 velocities) to an unfinalized plant.

    Loads ``package://underactuated/models/littledog/LittleDog.urdf``, applies
    :data:`LITTLEDOG_EFFORT_LIMITS` to its actuators and, if ``ground``, adds a ground
    box whose top is z = 0, with friction :data:`GROUND_FRICTION` (the plant must then be
    registered with a SceneGraph). The feet are spheres of radius 0.0103 m centred on the
    frames ``<leg>_foot_center``.

    Raises:
      MissingDependencyError: if ``underactuated`` is not installed.
    """
    _require_underactuated()
    (instance,) = ConfigureParser(Parser(plant)).AddModels(url=LITTLEDOG_URL)
    apply_littledog_effort_limits(plant, instance)
    if ground:
        add_ground(plant)
    return instance


class LittleDogDiagramParts(NamedTuple):
    """What :func:`make_littledog_plant` returns: the builder and the systems it holds."""

    builder: DiagramBuilder
    plant: MultibodyPlant
    scene_graph: SceneGraph


def make_littledog_plant(
    time_step: float = 1e-3, *, ground: bool = True, finalize: bool = True
) -> LittleDogDiagramParts:
    """A DiagramBuilder holding a discrete LittleDog plant (with ground) and its SceneGraph.

    Args:
      time_step: plant time step in s (discrete, so actuator PD gains may be used).
      ground: add the ground (see :func:`add_ground`).
      finalize: finalize the plant; pass False to add models or PD gains first.

    The model instance is ``plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)``.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    add_littledog(plant, ground=ground)
    if finalize:
        plant.Finalize()
    return LittleDogDiagramParts(builder, plant, scene_graph)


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


@dataclass(frozen=True)
class SagittalLink:
    """One link of the sagittal model; positions are (x, z) in the link frame, in m.

    Attributes:
      name: link name.
      mass: lumped mass in kg.
      p_LoLcm: centre of mass.
      I_Lcm: (ixx, iyy, izz) about the COM in kg m^2; only iyy acts in the plane.
      p_LoNext: the next joint (for ``front_shank``: the front foot centre).
      lumped_bodies: the LittleDog bodies this link lumps.
    """

    name: str
    mass: float
    p_LoLcm: tuple[float, float]
    I_Lcm: tuple[float, float, float]
    p_LoNext: tuple[float, float]
    lumped_bodies: tuple[str, ...]


@dataclass(frozen=True)
class SagittalJoint:
    """One joint of the sagittal model (revolute about +y at the parent's ``p_LoNext``).

    Attributes:
      name: joint name (also its actuator's name).
      actuated: whether it has an actuator.
      lower, upper: position limits in rad (±inf for the passive foot).
      effort_limit: N m; the sum of the lumped LittleDog actuators' limits (inf if passive).
      littledog_joints: the LittleDog joints it drives.
      sign: LittleDog angle = sign x sagittal angle (0 for the passive foot).
    """

    name: str
    actuated: bool
    lower: float
    upper: float
    effort_limit: float
    littledog_joints: tuple[str, ...]
    sign: int


@dataclass(frozen=True)
class SagittalParameters:
    """Parameters of the sagittal LittleDog, derived by :func:`sagittal_parameters`.

    Attributes:
      links, joints: in chain order (``SAGITTAL_LINK_NAMES``, ``SAGITTAL_JOINT_NAMES``).
      p_BodyLo_Bo: LittleDog's ``body`` frame origin (x, z) in the sagittal ``body`` link frame
        (which sits at the back hip), in m.
      foot_radius: radius of LittleDog's spherical feet in m; the sagittal pivot is the back foot
        centre, so with the feet on the ground the ground is at z = -foot_radius.
    """

    links: tuple[SagittalLink, ...]
    joints: tuple[SagittalJoint, ...]
    p_BodyLo_Bo: tuple[float, float]
    foot_radius: float

    @property
    def total_mass(self) -> float:
        return sum(lk.mass for lk in self.links)


def _round(x: float) -> float:
    # 12 significant digits: the derived numbers and the generated URDF text are reproducible
    # across platforms and Drake versions (last-bit noise of the kinematics drops out).
    return float(f"{x:.12g}") + 0.0  # + 0.0 turns -0.0 into 0.0


@functools.lru_cache(maxsize=1)
def sagittal_parameters() -> SagittalParameters:
    """Derives the sagittal model from the parsed 3-D LittleDog at its zero configuration.

    For each sagittal link, the lumped LittleDog bodies (see the module docstring) are welded at
    the zero pose and ``MultibodyPlant.CalcSpatialInertia`` gives their mass, COM and rotational
    inertia (the parallel-axis shifts of the left/right legs and of the hip-roll links into the
    body are exact); the link frame is the LittleDog frame at the sagittal joint (left side;
    the right side must coincide in x-z). Joint limits are the LittleDog pitch/knee limits with
    the sign flip of the map; effort limits are the sum of the two lumped actuators'.

    Raises:
      MissingDependencyError: if ``underactuated`` is not installed.
    """
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    instance = add_littledog(plant, ground=False)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    F_body = plant.GetBodyByName("body", instance).body_frame()

    def p_xz(frame_names: Sequence[str], origin: np.ndarray | None = None) -> np.ndarray:
        """(x, z) in the body frame of frames that must coincide in x-z, minus ``origin``."""
        points = []
        for name in frame_names:
            X_BF = plant.CalcRelativeTransform(
                context, F_body, plant.GetFrameByName(name, instance)
            )
            if not X_BF.rotation().IsNearlyIdentity(1e-12):
                raise ModelParameterError(f"LittleDog frame {name} is not aligned with the body")
            points.append(X_BF.translation()[[0, 2]])
        if np.ptp(points, axis=0).max() > 1e-9:
            raise ModelParameterError(f"LittleDog frames {frame_names} differ in x-z: {points}")
        p = points[0]
        return p if origin is None else p - origin

    links, joints = [], []
    for k, entry in enumerate(_CHAIN):
        p_BLo = p_xz(entry.joint_frames)
        next_frames = _CHAIN[k + 1].joint_frames if k + 1 < len(_CHAIN) else _FRONT_FOOT_FRAMES
        F_L = plant.GetFrameByName(entry.joint_frames[0], instance)
        bodies = [plant.GetBodyByName(b, instance).index() for b in entry.bodies]
        M_LLo_L = plant.CalcSpatialInertia(context, F_L, bodies)
        p_LoLcm = M_LLo_L.get_com()
        I_Lcm = M_LLo_L.Shift(p_LoLcm).CalcRotationalInertia().get_moments()
        links.append(
            SagittalLink(
                name=entry.link,
                mass=_round(M_LLo_L.get_mass()),
                p_LoLcm=(_round(p_LoLcm[0]), _round(p_LoLcm[2])),
                I_Lcm=tuple(_round(i) for i in I_Lcm),
                p_LoNext=tuple(_round(x) for x in p_xz(next_frames, p_BLo)),
                lumped_bodies=entry.bodies,
            )
        )
        if entry.sign == 0:
            joints.append(SagittalJoint(entry.joint, False, -math.inf, math.inf, math.inf, (), 0))
            continue
        bounds = set()
        for name in entry.littledog_joints:
            j = plant.GetJointByName(name, instance)
            lo, hi = j.position_lower_limits()[0], j.position_upper_limits()[0]
            bounds.add((lo, hi) if entry.sign > 0 else (-hi, -lo))
        if len(bounds) != 1:
            raise ModelParameterError(f"{entry.littledog_joints} have different limits: {bounds}")
        ((lower, upper),) = bounds
        effort = sum(
            plant.GetJointActuatorByName(name, instance).effort_limit()
            for name in entry.littledog_joints
        )
        joints.append(
            SagittalJoint(
                entry.joint,
                True,
                _round(lower),
                _round(upper),
                _round(effort),
                entry.littledog_joints,
                entry.sign,
            )
        )

    # Foot radius: the spherical collision geometry centred on the foot frame.
    inspector = scene_graph.model_inspector()
    radii = set()
    for leg in LEGS:
        body = plant.GetBodyByName(f"{leg}_lower_leg", instance)
        p_foot = plant.GetFrameByName(f"{leg}_foot_center", instance).GetFixedPoseInBodyFrame()
        for gid in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(gid)
            at_foot = np.allclose(
                inspector.GetPoseInFrame(gid).translation(), p_foot.translation(), atol=1e-12
            )
            if isinstance(shape, Sphere) and at_foot:
                radii.add(shape.radius())
    if len(radii) != 1:
        raise ModelParameterError(f"LittleDog's feet are not equal spheres: radii {radii}")

    p_back_hip = p_xz(_CHAIN[_BODY].joint_frames)
    return SagittalParameters(
        links=tuple(links),
        joints=tuple(joints),
        p_BodyLo_Bo=tuple(_round(-x) for x in p_back_hip),
        foot_radius=_round(radii.pop()),
    )


def _fmt(x: float) -> str:
    return repr(float(x))


def _xyz(p_xz: Sequence[float]) -> str:
    return f"{_fmt(p_xz[0])} 0 {_fmt(p_xz[1])}"


def sagittal_urdf(params: SagittalParameters | None = None) -> str:
    """The URDF text of the sagittal LittleDog (``models/littledog/littledog_sagittal.urdf``).

    Visuals (for Meshcat): a rod per leg link, a box for the body (its size is a stand-in; the
    3-D body is a mesh), a sphere per joint (white passive, red actuated) and the two feet.
    Frames ``back_foot_center``, ``body_center`` (LittleDog's body frame) and
    ``front_foot_center`` mark the points the 3-D robot is compared at.
    """
    params = params or sagittal_parameters()
    r_foot = params.foot_radius
    rod, joint_ball = 0.006, 0.012  # m, visual only
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by tspfl_drake.littledog.sagittal_urdf from the underactuated package's",
        "     models/littledog/LittleDog.urdf; do not edit by hand (see README.md). -->",
        f'<robot name="{SAGITTAL_MODEL_NAME}">',
        '  <material name="passive"><color rgba="0.95 0.95 0.95 1"/></material>',
        '  <material name="actuated"><color rgba="0.8 0.2 0.1 1"/></material>',
        '  <material name="link"><color rgba="0.15 0.15 0.15 1"/></material>',
        '  <material name="foot"><color rgba="0.2 0.35 0.8 1"/></material>',
    ]
    parent, p_parent_next = "world", (0.0, 0.0)
    for link, joint in zip(params.links, params.joints, strict=True):
        ixx, iyy, izz = link.I_Lcm
        lines += [
            f'  <link name="{link.name}">',
            "    <inertial>",
            f'      <origin xyz="{_xyz(link.p_LoLcm)}"/>',
            f'      <mass value="{_fmt(link.mass)}"/>',
            f'      <inertia ixx="{_fmt(ixx)}" ixy="0" ixz="0" iyy="{_fmt(iyy)}" iyz="0"'
            f' izz="{_fmt(izz)}"/>',
            "    </inertial>",
        ]
        dx, dz = link.p_LoNext
        mid = (_round(dx / 2), _round(dz / 2))
        if link.name == "body":
            width, height = 0.08, 0.04  # m, visual stand-in for body.obj
            lines += [
                "    <visual>",
                f'      <origin xyz="{_xyz(params.p_BodyLo_Bo)}"/>',
                f'      <geometry><box size="{_fmt(_round(math.hypot(dx, dz) + 0.05))} '
                f'{_fmt(width)} {_fmt(height)}"/></geometry>',
                '      <material name="link"/>',
                "    </visual>",
            ]
        else:
            pitch = _round(math.atan2(dx, dz))  # R_y(pitch) turns the cylinder's z onto d
            lines += [
                "    <visual>",
                f'      <origin xyz="{_xyz(mid)}" rpy="0 {_fmt(pitch)} 0"/>',
                f'      <geometry><cylinder radius="{_fmt(rod)}" '
                f'length="{_fmt(_round(math.hypot(dx, dz)))}"/></geometry>',
                '      <material name="link"/>',
                "    </visual>",
            ]
        feet = []
        if link.name == "back_shank":
            feet.append((0.0, 0.0))
        if link.name == "front_shank":
            feet.append(link.p_LoNext)
        for p in feet:
            lines += [
                "    <visual>",
                f'      <origin xyz="{_xyz(p)}"/>',
                f'      <geometry><sphere radius="{_fmt(r_foot)}"/></geometry>',
                '      <material name="foot"/>',
                "    </visual>",
            ]
        lines += [
            "    <visual>",
            f'      <geometry><sphere radius="{_fmt(joint_ball)}"/></geometry>',
            f'      <material name="{"actuated" if joint.actuated else "passive"}"/>',
            "    </visual>",
            "  </link>",
        ]
        jtype = "revolute" if math.isfinite(joint.lower) else "continuous"
        lines += [
            f'  <joint name="{joint.name}" type="{jtype}">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{link.name}"/>',
            f'    <origin xyz="{_xyz(p_parent_next)}"/>',
            '    <axis xyz="0 1 0"/>',
        ]
        if joint.actuated:
            lines.append(
                f'    <limit lower="{_fmt(joint.lower)}" upper="{_fmt(joint.upper)}"'
                f' effort="{_fmt(joint.effort_limit)}"/>'
            )
        lines.append("  </joint>")
        if joint.actuated:
            lines += [
                '  <transmission type="SimpleTransmission">',
                f'    <joint name="{joint.name}"/>',
                f'    <actuator name="{joint.name}"/>',
                "  </transmission>",
            ]
        parent, p_parent_next = link.name, link.p_LoNext
    lines += [
        '  <frame name="back_foot_center" link="back_shank" xyz="0 0 0"/>',
        f'  <frame name="body_center" link="body" xyz="{_xyz(params.p_BodyLo_Bo)}"/>',
        f'  <frame name="front_foot_center" link="front_shank"'
        f' xyz="{_xyz(params.links[-1].p_LoNext)}"/>',
        "</robot>",
    ]
    return "\n".join(lines) + "\n"


def sagittal_urdf_path() -> Path:
    """Path of the shipped sagittal URDF inside the installed ``models/`` folder."""
    return model_dir() / "littledog" / "littledog_sagittal.urdf"


def write_shipped_sagittal(path: Path | None = None) -> Path:
    """(Re)writes the shipped sagittal URDF; ``python -m tspfl_drake.littledog`` calls this."""
    from tspfl_drake.files import atomic_write

    path = Path(path) if path is not None else sagittal_urdf_path()
    return atomic_write(path, sagittal_urdf())


def add_littledog_sagittal(plant: MultibodyPlant) -> ModelInstanceIndex:
    """Adds the shipped sagittal LittleDog (PAAAA, 5 positions) to an unfinalized plant."""
    (instance,) = ConfigureParser(Parser(plant)).AddModels(url=SAGITTAL_URL)
    return instance


def make_littledog_sagittal_plant(*, time_step: float = 0.0) -> MultibodyPlant:
    """A finalized continuous (by default) MultibodyPlant holding the sagittal LittleDog."""
    plant = MultibodyPlant(time_step)
    add_littledog_sagittal(plant)
    plant.Finalize()
    return plant


def _as_sagittal_vector(q: Sequence[float], what: str = "q_sagittal") -> np.ndarray:
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (len(SAGITTAL_JOINT_NAMES),):
        raise ModelParameterError(
            f"{what} must have {len(SAGITTAL_JOINT_NAMES)} entries "
            f"{SAGITTAL_JOINT_NAMES}, got shape {q.shape}"
        )
    return q


def sagittal_to_littledog_joints(q_sagittal: Sequence[float]) -> dict[str, float]:
    """LittleDog's 12 joint angles (rad) for a sagittal configuration; also maps velocities.

    Left and right legs both copy the sagittal leg of their end (front/back) and every hip roll
    is 0; see the module docstring for the signs. The passive ``back_foot`` angle is not a joint
    of LittleDog: it sets the body pitch (see :func:`sagittal_body_pose`).
    """
    q = _as_sagittal_vector(q_sagittal)
    angles = {f"{leg}_hip_roll": 0.0 for leg in LEGS}
    for qi, entry in zip(q, _CHAIN, strict=True):
        for name in entry.littledog_joints:
            angles[name] = entry.sign * float(qi)
    return angles


def sagittal_from_littledog_joints(
    joint_angles: Mapping[str, float], body_pitch: float = 0.0
) -> np.ndarray:
    """The sagittal configuration of a LittleDog pose (the inverse of the joint map).

    Args:
      joint_angles: LittleDog joint angles in rad, keyed by joint name (the left legs are used).
      body_pitch: the body's pitch about world +y in rad.
    """
    q = np.zeros(len(_CHAIN))
    for i, entry in enumerate(_CHAIN):
        if entry.littledog_joints:
            q[i] = entry.sign * float(joint_angles[entry.littledog_joints[0]])
    # The chain's absolute link angles add up: body pitch = q1 + q2 + q3.
    q[0] = body_pitch - q[1 : _BODY + 1].sum()
    return q


def sagittal_standing_pose(knee_bend: float = NOMINAL_KNEE_BEND) -> np.ndarray:
    """Sagittal q (rad, ``SAGITTAL_JOINT_NAMES`` order) of the 3-D nominal stance (body level)."""
    return sagittal_from_littledog_joints(littledog_standing_joint_angles(knee_bend), 0.0)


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
    q_sagittal: Sequence[float], *, p_W_pivot: Sequence[float] | None = None
) -> RigidTransform:
    """Pose X_WB of LittleDog's ``body`` frame for a sagittal configuration.

    Args:
      q_sagittal: sagittal configuration in rad.
      p_W_pivot: where the sagittal pivot (the back foot centres' x-z) goes in world, in m; its
        y is the body's lateral position. Defaults to (0, 0, foot_radius): feet on z = 0.
    """
    q = _as_sagittal_vector(q_sagittal)
    params = sagittal_parameters()
    if p_W_pivot is None:
        p_W_pivot = (0.0, 0.0, params.foot_radius)
    _, angles, p_body = _sagittal_points(q, params)
    p_WB = np.array([p_body[0], 0.0, p_body[1]]) + np.asarray(p_W_pivot, dtype=float)
    return RigidTransform(RotationMatrix.MakeYRotation(angles[_BODY]), p_WB)


def set_littledog_from_sagittal(
    plant: MultibodyPlant,
    context: Context,
    q_sagittal: Sequence[float],
    v_sagittal: Sequence[float] | None = None,
    *,
    model_instance: ModelInstanceIndex | None = None,
    p_W_pivot: Sequence[float] | None = None,
) -> None:
    """Sets LittleDog's state to the sagittal state (legs mirrored, hip roll 0).

    Args:
      plant, context: a finalized plant holding LittleDog and its context (modified).
      q_sagittal: sagittal configuration in rad.
      v_sagittal: sagittal joint rates in rad/s; zero if None.
      model_instance: LittleDog's instance; defaults to the one named ``LittleDog``.
      p_W_pivot: world point of the sagittal pivot, in m (see :func:`sagittal_body_pose`).
    """
    if model_instance is None:
        model_instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    q = _as_sagittal_vector(q_sagittal)
    v = np.zeros_like(q) if v_sagittal is None else _as_sagittal_vector(v_sagittal, "v_sagittal")
    rates = sagittal_to_littledog_joints(v)
    for name, angle in sagittal_to_littledog_joints(q).items():
        joint = plant.GetJointByName(name, model_instance)
        joint.set_angle(context, angle)
        joint.set_angular_rate(context, rates[name])
    body = plant.GetBodyByName("body", model_instance)
    X_WB = sagittal_body_pose(q, p_W_pivot=p_W_pivot)
    plant.SetFreeBodyPose(context, body, X_WB)
    # Body velocity: joint i (at world point o_i) turning at v_i about +y moves a point p at
    # v_i * (y x (p - o_i)) = v_i * ((p - o_i)_z, 0, -(p - o_i)_x); the body sees the joints
    # from the back foot up to the back hip.
    origins, _, p_body = _sagittal_points(q, sagittal_parameters())
    v_WB = np.zeros(3)
    for v_i, o_i in zip(v[: _BODY + 1], origins[: _BODY + 1], strict=True):
        r = p_body - o_i
        v_WB += v_i * np.array([r[1], 0.0, -r[0]])
    w_WB = np.array([0.0, v[: _BODY + 1].sum(), 0.0])
    plant.SetFreeBodySpatialVelocity(context, body, SpatialVelocity(w=w_WB, v=v_WB))


if __name__ == "__main__":
    repo_models = Path(__file__).resolve().parent.parent / "models"
    print("wrote", write_shipped_sagittal(repo_models / "littledog" / "littledog_sagittal.urdf"))
