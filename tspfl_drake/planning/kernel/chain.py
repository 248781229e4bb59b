"""Reading a planar serial chain from a MultibodyPlant: what the kernel computes with.

Every number comes from the finalized plant (masses, COMs, inertias, joint frame poses, axes,
gravity, actuation matrix, reflected rotor inertia, joint damping, position and effort limits);
a plant that is not such a chain is refused with :class:`NotPlanarChainError` naming the joint
or body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint

from tspfl_drake.errors import TspflError
from tspfl_drake.planning.kernel.blocks import PLANAR_TOL


class NotPlanarChainError(TspflError, ValueError):
    """The plant is not a planar serial chain of revolute joints about y in the x-z plane."""


@dataclass(frozen=True)
class ChainParameters:
    """What :meth:`PlanarChainKernel.from_plant` read from the plant, in velocity order.

    Attributes:
      axis_sign: +1 where joint i's axis is +y, -1 where it is -y.
      angle_offset: fixed y-rotation γ_i added to body i's absolute angle, in rad.
      joint_origin: (x, z) of joint 1's axis in the world, in m.
      link_vector: (n, 2) vector from joint i to joint i+1 in body i's frame (0 for the last
        body), in m.
      com_vector: (n, 2) vector from joint i to body i's COM in body i's frame, in m.
      mass: body masses, in kg.
      inertia: rotational inertia of body i about its COM, about y, in kg m².
      reflected_inertia: actuators' reflected rotor inertia per velocity, in kg m².
      damping: joint viscous damping, in N m s / rad.
      gravity: (x, z) gravity vector (0 if disabled for the chain), in m/s².
      actuation_matrix: B (n x num_actuators), generalized force = B u.
      position_lower, position_upper: joint position limits, in rad (±inf if none).
      effort_limit: actuator effort limits in actuator order, in N m (inf if none).
    """

    axis_sign: np.ndarray
    angle_offset: np.ndarray
    joint_origin: np.ndarray
    link_vector: np.ndarray
    com_vector: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    reflected_inertia: np.ndarray
    damping: np.ndarray
    gravity: np.ndarray
    actuation_matrix: np.ndarray
    position_lower: np.ndarray
    position_upper: np.ndarray
    effort_limit: np.ndarray


def _planar_pose(X, what: str, tol: float) -> tuple[float, np.ndarray]:
    """(β, (x, z)) of a RigidTransform that is a y-rotation and an x-z translation."""
    R = X.rotation().matrix()
    p = X.translation()
    if (
        abs(R[1, 1] - 1.0) > PLANAR_TOL
        or max(abs(R[0, 1]), abs(R[1, 0]), abs(R[1, 2]), abs(R[2, 1])) > PLANAR_TOL
    ):
        raise NotPlanarChainError(
            f"{what} is rotated out of the x-z plane (rotation matrix {R.tolist()}); the kernel "
            "needs every joint frame to differ from its body frame by a rotation about y only"
        )
    if abs(p[1]) > tol:
        raise NotPlanarChainError(
            f"{what} has a y offset of {p[1]:.3g} m; the kernel needs the chain in the x-z plane"
        )
    return math.atan2(R[0, 2], R[0, 0]), np.array([p[0], p[2]])


def _read_chain(plant: MultibodyPlant, context) -> tuple[ChainParameters, list]:
    """Validates ``plant`` as a planar revolute chain and reads its parameters."""
    if not isinstance(plant, MultibodyPlant):
        raise NotPlanarChainError(f"expected a MultibodyPlant (float), got {type(plant).__name__}")
    if not plant.is_finalized():
        raise NotPlanarChainError("the MultibodyPlant is not finalized; call plant.Finalize()")
    n = plant.num_positions()
    if n == 0:
        raise NotPlanarChainError("the plant has no degrees of freedom")
    if plant.num_velocities() != n:
        floating = [plant.get_body(b).name() for b in plant.GetFloatingBaseBodies()]
        raise NotPlanarChainError(
            f"the plant has {n} positions but {plant.num_velocities()} velocities (a floating or "
            f"ball joint; floating bodies: {floating}); the kernel needs revolute joints only"
        )
    context = plant.CreateDefaultContext() if context is None else context
    world = plant.world_body().index()
    joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    for j in joints:
        if not isinstance(j, RevoluteJoint):
            raise NotPlanarChainError(
                f"joint {j.name()!r} is a {j.type_name()} joint; the kernel needs a chain of "
                "revolute joints only"
            )
    by_parent: dict = {}
    for j in joints:
        by_parent.setdefault(j.parent_body().index(), []).append(j)
    for parent, children in by_parent.items():
        if len(children) > 1:
            raise NotPlanarChainError(
                f"body {plant.get_body(parent).name()!r} is the parent of joints "
                f"{[j.name() for j in children]}; the kernel needs a serial chain (no branches)"
            )
    chain = []
    body = world
    while body in by_parent:
        j = by_parent[body][0]
        chain.append(j)
        body = j.child_body().index()
    if len(chain) != len(joints) or plant.num_bodies() - 1 != n:
        raise NotPlanarChainError(
            f"the joints {[j.name() for j in joints]} and {plant.num_bodies() - 1} bodies do not "
            "form one serial chain hanging from the world"
        )
    for k, j in enumerate(chain):
        if j.velocity_start() != k or j.position_start() != k:
            raise NotPlanarChainError(
                f"joint {j.name()!r} is at velocity index {j.velocity_start()}, not {k} (its place "
                "in the chain); the kernel assumes velocity order = chain order"
            )
    if plant.num_force_elements() != 1:
        raise NotPlanarChainError(
            f"the plant has {plant.num_force_elements() - 1} force element(s) besides gravity; "
            "the kernel models gravity, joint damping and actuation only"
        )
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices()]
    for a in actuators:
        if a.has_controller():
            raise NotPlanarChainError(
                f"actuator {a.name()!r} has PD gains; the kernel models plain torque actuators"
            )

    # Geometry: X_PF and X_CM of each joint, body COMs, inertias.
    poses = []
    for j in chain:
        X_PF = j.frame_on_parent().CalcPoseInBodyFrame(context)
        X_CM = j.frame_on_child().CalcPoseInBodyFrame(context)
        poses.append((j, X_PF, X_CM))
    reach = 0.0
    for _, X_PF, X_CM in poses:
        reach += np.linalg.norm(X_PF.translation()) + np.linalg.norm(X_CM.translation())
    tol = PLANAR_TOL * max(1.0, reach)
    sign = np.empty(n)
    gam = np.empty(n)
    pF = np.empty((n, 2))
    pM = np.empty((n, 2))
    for k, (j, X_PF, X_CM) in enumerate(poses):
        axis = np.asarray(j.revolute_axis(), dtype=float)
        if abs(axis[0]) > PLANAR_TOL or abs(axis[2]) > PLANAR_TOL:
            raise NotPlanarChainError(
                f"joint {j.name()!r} rotates about {axis.tolist()} (in its frame F); the kernel "
                "needs revolute joints about ±y"
            )
        sign[k] = 1.0 if axis[1] > 0 else -1.0
        bF, pF[k] = _planar_pose(X_PF, f"frame_on_parent of joint {j.name()!r}", tol)
        bM, pM[k] = _planar_pose(X_CM, f"frame_on_child of joint {j.name()!r}", tol)
        gam[k] = bF - bM
    mass = np.empty(n)
    inertia = np.empty(n)
    com = np.empty((n, 2))
    for k, j in enumerate(chain):
        b = j.child_body()
        M_BBo_B = b.CalcSpatialInertiaInBodyFrame(context)
        m = M_BBo_B.get_mass()
        if not (math.isfinite(m) and m >= 0.0):
            raise NotPlanarChainError(f"body {b.name()!r} has mass {m!r}")
        p = np.asarray(M_BBo_B.get_com()) if m > 0.0 else np.zeros(3)
        if abs(p[1]) > tol:
            raise NotPlanarChainError(
                f"body {b.name()!r} has its COM {p[1]:.3g} m off the x-z plane (y offset)"
            )
        mass[k] = m
        com[k] = (p[0], p[2])
        inertia[k] = M_BBo_B.Shift(p).CalcRotationalInertia().get_moments()[1]
    if not mass.sum() > 0.0:
        raise NotPlanarChainError("the chain has zero total mass; its COM is undefined")
    link = np.zeros((n, 2))
    link[:-1] = pF[1:] - pM[:-1]
    dcom = com - pM

    g3 = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
    enabled = {plant.gravity_field().is_enabled(j.child_body().model_instance()) for j in chain}
    if len(enabled) != 1:
        raise NotPlanarChainError("gravity is enabled for some bodies of the chain, not others")
    if abs(g3[1]) > PLANAR_TOL * max(1.0, np.linalg.norm(g3)):
        raise NotPlanarChainError(f"gravity {g3.tolist()} has a y component; it must lie in x-z")
    gravity = np.array([g3[0], g3[2]]) if enabled.pop() else np.zeros(2)

    refl = np.zeros(n)
    for a in actuators:
        refl[a.joint().velocity_start()] += a.calc_reflected_inertia(context)
    damping = np.array([j.GetDamping(context) for j in chain], dtype=float)
    params = ChainParameters(
        axis_sign=sign,
        angle_offset=gam,
        joint_origin=pF[0].copy(),
        link_vector=link,
        com_vector=dcom,
        mass=mass,
        inertia=inertia,
        reflected_inertia=refl,
        damping=damping,
        gravity=gravity,
        actuation_matrix=np.asarray(plant.MakeActuationMatrix(), dtype=float),
        position_lower=np.asarray(plant.GetPositionLowerLimits(), dtype=float),
        position_upper=np.asarray(plant.GetPositionUpperLimits(), dtype=float),
        effort_limit=np.array([a.effort_limit() for a in actuators], dtype=float),
    )
    for f in params.__dataclass_fields__:
        getattr(params, f).setflags(write=False)
    return params, chain
