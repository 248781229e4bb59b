"""The sagittal 5-link model of LittleDog, derived from the 3-D robot, and the maps between them.

``models/littledog/littledog_sagittal.urdf`` is a planar PAAAA chain (all joints revolute about
+y, links in the x-z plane, ``link_i`` frame at joint ``i`` as in the pendula of
:mod:`tspfl_drake.robots.pendulum`)::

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

A second chain, ``models/littledog/littledog_sagittal_front.urdf`` (``pivot="front"`` in the
functions below, :data:`FRONT_PIVOT_CHAIN`), is pinned at the front foot centre instead, for
the phases on the front feet (a bound's second stance)::

    world --front_foot (P)--> front_shank --front_knee (A)--> front_thigh --front_hip (A)--> body
          --back_hip (A)--> back_thigh --back_knee (A)--> back_shank

Its front joints are the LittleDog angles negated, its back joints as they are; it is derived
the same way and is the same PAAAA pattern.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from pydrake.geometry import SceneGraph, Sphere
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.files import atomic_write
from tspfl_drake.robots.littledog import LEGS, add_littledog
from tspfl_drake.robots.loading import PACKAGE_NAME, ConfigureParser, model_dir

#: Model names of the shipped sagittal models by the feet they pivot on (:data:`PIVOTS`); each
#: is ``models/littledog/<name>.urdf`` (part of tspfl_drake; no extra dependency).
MODEL_NAMES = {"back": "littledog_sagittal", "front": "littledog_sagittal_front"}
SAGITTAL_MODEL_NAME = MODEL_NAMES["back"]
SAGITTAL_URL = f"package://{PACKAGE_NAME}/littledog/{SAGITTAL_MODEL_NAME}.urdf"

#: Sagittal joint names in chain (= position) order.
SAGITTAL_JOINT_NAMES = ("back_foot", "back_knee", "back_hip", "front_hip", "front_knee")
#: Sagittal link names in chain order.
SAGITTAL_LINK_NAMES = ("back_shank", "back_thigh", "body", "front_thigh", "front_shank")
#: The front-pivot chain's joint and link names, in its chain order.
FRONT_PIVOT_JOINT_NAMES = ("front_foot", "front_knee", "front_hip", "back_hip", "back_knee")
FRONT_PIVOT_LINK_NAMES = ("front_shank", "front_thigh", "body", "back_thigh", "back_shank")


class SagittalChainEntry(NamedTuple):
    joint: str  # sagittal joint at the top of `link`
    link: str  # sagittal link (its frame sits at `joint`)
    joint_frames: tuple[str, str]  # 3-D frames (left, right) located at this joint
    littledog_joints: tuple[str, ...]  # 3-D joints this sagittal joint drives
    sign: int  # littledog angle = sign * sagittal angle
    bodies: tuple[str, ...]  # 3-D bodies lumped into `link`


SAGITTAL_CHAIN = (
    SagittalChainEntry(
        joint="back_foot",
        link="back_shank",
        joint_frames=("back_left_foot_center", "back_right_foot_center"),
        littledog_joints=(),
        sign=0,
        bodies=("back_left_lower_leg", "back_right_lower_leg"),
    ),
    SagittalChainEntry(
        joint="back_knee",
        link="back_thigh",
        joint_frames=("back_left_lower_leg", "back_right_lower_leg"),
        littledog_joints=("back_left_knee", "back_right_knee"),
        sign=-1,
        bodies=("back_left_upper_leg", "back_right_upper_leg"),
    ),
    SagittalChainEntry(
        joint="back_hip",
        link="body",
        joint_frames=("back_left_upper_leg", "back_right_upper_leg"),
        littledog_joints=("back_left_hip_pitch", "back_right_hip_pitch"),
        sign=-1,
        bodies=("body", "front_left_hip", "front_right_hip", "back_left_hip", "back_right_hip"),
    ),
    SagittalChainEntry(
        joint="front_hip",
        link="front_thigh",
        joint_frames=("front_left_upper_leg", "front_right_upper_leg"),
        littledog_joints=("front_left_hip_pitch", "front_right_hip_pitch"),
        sign=1,
        bodies=("front_left_upper_leg", "front_right_upper_leg"),
    ),
    SagittalChainEntry(
        joint="front_knee",
        link="front_shank",
        joint_frames=("front_left_lower_leg", "front_right_lower_leg"),
        littledog_joints=("front_left_knee", "front_right_knee"),
        sign=1,
        bodies=("front_left_lower_leg", "front_right_lower_leg"),
    ),
)
_FRONT_FOOT_FRAMES = ("front_left_foot_center", "front_right_foot_center")
#: Index of the body in the chain: joints 0..BODY_INDEX carry it (its pitch is their sum). The
#: same in both chains.
BODY_INDEX = SAGITTAL_LINK_NAMES.index("body")


def _mirrored(chain, end_frames) -> tuple[SagittalChainEntry, ...]:
    """``chain`` walked from its other end, pinned at ``end_frames`` (its last link's foot):
    the links in reverse order, each with its frame at the joint nearer the new pivot (the
    joint that followed it), that joint's LittleDog joints with the sign flipped (the chain
    now runs through it the other way)."""
    n = len(chain)
    links = list(reversed(chain))
    return tuple(
        SagittalChainEntry(
            joint=links[0].link.replace("_shank", "_foot") if k == 0 else chain[n - k].joint,
            link=entry.link,
            joint_frames=end_frames if k == 0 else chain[n - k].joint_frames,
            littledog_joints=() if k == 0 else chain[n - k].littledog_joints,
            sign=0 if k == 0 else -chain[n - k].sign,
            bodies=entry.bodies,
        )
        for k, entry in enumerate(links)
    )


#: The mirrored chain, for the phases on the front feet (a bound's second stance): the front
#: foot centre is the passive pivot and the chain climbs the front leg upside down, crosses the
#: body from the front hip and descends the back leg. Its link frames sit at the joint nearer
#: the pivot, so each leg joint's angle is the LittleDog angle with the sign flipped where the
#: chain runs against the leg (from the foot up), as for the back leg of SAGITTAL_CHAIN.
FRONT_PIVOT_CHAIN = _mirrored(SAGITTAL_CHAIN, _FRONT_FOOT_FRAMES)

#: The two sagittal chains by the feet they pivot on: ``"back"`` (the rear-up's, shipped as
#: ``littledog_sagittal.urdf``) and ``"front"`` (``littledog_sagittal_front.urdf``).
PIVOTS = ("back", "front")


def sagittal_chain(pivot: str = "back") -> tuple[SagittalChainEntry, ...]:
    """The chain entries of the sagittal model pivoting on the ``pivot`` feet."""
    return {"back": SAGITTAL_CHAIN, "front": FRONT_PIVOT_CHAIN}[check_pivot(pivot)]


def check_pivot(pivot) -> str:
    """``pivot`` if it is one of :data:`PIVOTS`; else a ModelParameterError naming them."""
    if pivot not in PIVOTS:
        raise ModelParameterError(f"pivot must be one of {', '.join(PIVOTS)}; got {pivot!r}")
    return pivot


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
      links, joints: in chain order (``SAGITTAL_LINK_NAMES``, ``SAGITTAL_JOINT_NAMES``; for
        the front-pivot chain ``FRONT_PIVOT_LINK_NAMES``, ``FRONT_PIVOT_JOINT_NAMES``).
      p_BodyLo_Bo: LittleDog's ``body`` frame origin (x, z) in the sagittal ``body`` link frame
        (which sits at the hip of the pivot's leg: the back hip for the back-pivot chain), in m.
      foot_radius: radius of LittleDog's spherical feet in m; the sagittal pivot is a foot
        centre, so with the feet on the ground the ground is at z = -foot_radius.
    """

    links: tuple[SagittalLink, ...]
    joints: tuple[SagittalJoint, ...]
    p_BodyLo_Bo: tuple[float, float]
    foot_radius: float

    @property
    def total_mass(self) -> float:
        return sum(lk.mass for lk in self.links)

    @property
    def pivot(self) -> str:
        """The feet the chain pivots on: ``"back"`` or ``"front"``."""
        return self.links[0].name.removesuffix("_shank")

    @property
    def model_name(self) -> str:
        return MODEL_NAMES[self.pivot]


def _round(x: float) -> float:
    # 12 significant digits: the derived numbers and the generated URDF text are reproducible
    # across platforms and Drake versions (last-bit noise of the kinematics drops out).
    return float(f"{x:.12g}") + 0.0  # + 0.0 turns -0.0 into 0.0


@functools.lru_cache(maxsize=2)
def sagittal_parameters(pivot: str = "back") -> SagittalParameters:
    """Derives the sagittal model from the parsed 3-D LittleDog at its zero configuration.

    ``pivot`` chooses the chain: ``"back"`` (:data:`SAGITTAL_CHAIN`, pinned at the back feet)
    or ``"front"`` (:data:`FRONT_PIVOT_CHAIN`, pinned at the front feet).

    For each sagittal link, the lumped LittleDog bodies (see the module docstring) are welded at
    the zero pose and ``MultibodyPlant.CalcSpatialInertia`` gives their mass, COM and rotational
    inertia (the parallel-axis shifts of the left/right legs and of the hip-roll links into the
    body are exact); the link frame is the LittleDog frame at the sagittal joint (left side;
    the right side must coincide in x-z). Joint limits are the LittleDog pitch/knee limits with
    the sign flip of the map; effort limits are the sum of the two lumped actuators'.

    Raises:
      MissingDependencyError: if ``underactuated`` is not installed.
    """
    chain = sagittal_chain(pivot)
    end = chain[-1].link.removesuffix("_shank")  # the last link's leg ends in its foot
    end_frames = (f"{end}_left_foot_center", f"{end}_right_foot_center")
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
    for k, entry in enumerate(chain):
        p_BLo = p_xz(entry.joint_frames)
        last = k + 1 == len(chain)
        next_frames = end_frames if last else chain[k + 1].joint_frames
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

    p_hip = p_xz(chain[BODY_INDEX].joint_frames)  # the body link's frame: the pivot side's hip
    return SagittalParameters(
        links=tuple(links),
        joints=tuple(joints),
        p_BodyLo_Bo=tuple(_round(-x) for x in p_hip),
        foot_radius=_round(radii.pop()),
    )


def _fmt(x: float) -> str:
    return repr(float(x))


def _xyz(p_xz: Sequence[float]) -> str:
    return f"{_fmt(p_xz[0])} 0 {_fmt(p_xz[1])}"


def sagittal_urdf(params: SagittalParameters | None = None) -> str:
    """The URDF text of the sagittal LittleDog (``models/littledog/littledog_sagittal.urdf``;
    for the front-pivot chain's parameters, ``littledog_sagittal_front.urdf``).

    Visuals (for Meshcat): a rod per leg link, a box for the body (its size is a stand-in; the
    3-D body is a mesh), a sphere per joint (white passive, red actuated) and the two feet.
    Frames ``back_foot_center``, ``body_center`` (LittleDog's body frame) and
    ``front_foot_center`` mark the points the 3-D robot is compared at.
    """
    params = params or sagittal_parameters()
    first, last = params.links[0].name, params.links[-1].name
    r_foot = params.foot_radius
    rod, joint_ball = 0.006, 0.012  # m, visual only
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by tspfl_drake.robots.littledog_sagittal.sagittal_urdf from the",
        "     underactuated package's models/littledog/LittleDog.urdf; do not edit by hand",
        "     (see README.md). -->",
        f'<robot name="{params.model_name}">',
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
        if link.name == first:
            feet.append((0.0, 0.0))
        if link.name == last:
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
        f'  <frame name="{_foot_frame(first)}" link="{first}" xyz="0 0 0"/>',
        f'  <frame name="body_center" link="body" xyz="{_xyz(params.p_BodyLo_Bo)}"/>',
        f'  <frame name="{_foot_frame(last)}" link="{last}"'
        f' xyz="{_xyz(params.links[-1].p_LoNext)}"/>',
        "</robot>",
    ]
    return "\n".join(lines) + "\n"


def _foot_frame(shank: str) -> str:
    return shank.replace("_shank", "_foot_center")


def sagittal_urdf_path(pivot: str = "back") -> Path:
    """Path of the shipped sagittal URDF (of the chain on the ``pivot`` feet) inside the
    installed ``models/`` folder."""
    return model_dir() / "littledog" / f"{MODEL_NAMES[check_pivot(pivot)]}.urdf"


def write_shipped_sagittal(path: Path | None = None, *, pivot: str = "back") -> Path:
    """(Re)writes the shipped sagittal URDF of the chain on the ``pivot`` feet;
    ``python -m tspfl_drake.robots`` calls this."""
    path = Path(path) if path is not None else sagittal_urdf_path(pivot)
    return atomic_write(path, sagittal_urdf(sagittal_parameters(pivot)))


def add_littledog_sagittal(plant: MultibodyPlant, *, pivot: str = "back") -> ModelInstanceIndex:
    """Adds the shipped sagittal LittleDog (PAAAA, 5 positions) pinned at the ``pivot`` feet
    to an unfinalized plant."""
    url = f"package://{PACKAGE_NAME}/littledog/{MODEL_NAMES[check_pivot(pivot)]}.urdf"
    (instance,) = ConfigureParser(Parser(plant)).AddModels(url=url)
    return instance


def make_littledog_sagittal_plant(*, time_step: float = 0.0, pivot: str = "back") -> MultibodyPlant:
    """A finalized continuous (by default) MultibodyPlant holding the sagittal LittleDog pinned
    at the ``pivot`` feet."""
    plant = MultibodyPlant(time_step)
    add_littledog_sagittal(plant, pivot=pivot)
    plant.Finalize()
    return plant
