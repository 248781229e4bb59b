"""LittleDog, the 3-D quadruped of the ``underactuated`` package, loaded into a MultibodyPlant.

:func:`add_littledog` parses ``package://underactuated/models/littledog/LittleDog.urdf``
(converted from Boston Dynamics' ``little_dog.sd``): a floating ``body`` (19 positions, 18
velocities: quaternion, position, 12 joints) and four legs ``front_left``, ``front_right``,
``back_left``, ``back_right``, each with ``<leg>_hip_roll`` (about +x), ``<leg>_hip_pitch`` and
``<leg>_knee`` (about +y) and a foot frame ``<leg>_foot_center`` at the centre of the spherical
foot. The URDF has no effort limits; we apply :data:`LITTLEDOG_EFFORT_LIMITS`, which
MultibodyPlant enforces by clamping the actuation input (and the output of actuator PD
controllers) to ±limit. The sagittal 5-link model of it is
:mod:`tspfl_drake.robots.littledog_sagittal`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from pydrake.geometry import Box, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder

from tspfl_drake.errors import MissingDependencyError, ModelParameterError
from tspfl_drake.robots.loading import ConfigureParser, underactuated_package_xml

#: URL of the 3-D robot (needs the ``underactuated`` package).
LITTLEDOG_URL = "package://underactuated/models/littledog/LittleDog.urdf"
#: Model instance name the URDF gives the 3-D robot.
LITTLEDOG_MODEL_NAME = "LittleDog"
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


def _require_underactuated() -> None:
    if underactuated_package_xml() is None:
        raise MissingDependencyError(
            "LittleDog's URDF and meshes ship in the `underactuated` package, which is not "
            "installed; install it with: pip install underactuated"
        )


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


def add_step(
    plant: MultibodyPlant,
    height: float,
    x_edge: float,
    *,
    depth: float = 0.5,
    width: float = 0.8,
    friction: float = GROUND_FRICTION,
) -> None:
    """Adds a step, a box on the ground welded to the world, with collision and visual geometry.

    The box spans x in [x_edge, x_edge + depth], y in [-width/2, width/2] and z in [0, height]
    (world frame, m): its near face is the plane x = x_edge, its top the plane z = height. It is
    named ``step`` (collision) and ``step_visual``.

    Args:
      plant: an unfinalized plant registered with a SceneGraph.
      height, x_edge, depth, width: the box, m.
      friction: static and dynamic Coulomb friction coefficient (dimensionless).
    Raises:
      ModelParameterError: a size that is not a positive finite number, or a non-finite edge.
    """
    for name, value in (("height", height), ("depth", depth), ("width", width)):
        if not (np.isfinite(value) and value > 0):
            raise ModelParameterError(f"add_step: {name} must be a positive length, got {value!r}")
    if not np.isfinite(x_edge):
        raise ModelParameterError(f"add_step: x_edge must be finite, got {x_edge!r}")
    if not (np.isfinite(friction) and friction >= 0):
        raise ModelParameterError(f"add_step: friction must be >= 0, got {friction!r}")
    if not plant.geometry_source_is_registered():
        raise ValueError(
            "the step needs contact geometry, but the plant is not registered with a SceneGraph: "
            "build it with AddMultibodyPlantSceneGraph"
        )
    world = plant.world_body()
    X_WS = RigidTransform([x_edge + depth / 2, 0.0, height / 2])
    box = Box(depth, width, height)
    plant.RegisterCollisionGeometry(world, X_WS, box, "step", CoulombFriction(friction, friction))
    plant.RegisterVisualGeometry(world, X_WS, box, "step_visual", np.array([0.55, 0.5, 0.45, 1]))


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
