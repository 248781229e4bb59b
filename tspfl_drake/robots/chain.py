"""Reading a planar serial chain from any MultibodyPlant: a pendulum of ours, Drake's Acrobot,
a cart-pole, a user's URDF or SDF.

A *planar serial chain* is what the planner's kernel and the polar task spaces compute with: one
chain of moving joints from the world, each revolute about ±y or prismatic along a direction in
the x-z plane, every frame rotated about y only. Welded bodies are allowed anywhere: a base
welded to the world is part of the world (it only moves the first joint), and a body welded to a
moving body is lumped into it (mass, COM and rotational inertia of the group). Offsets along y
(Drake's Acrobot shifts its joints sideways) do not change planar motion and are ignored.

:func:`read_planar_chain` reads every number from the plant (frames, masses, COMs, inertias,
axes, gravity, actuation matrix, reflected rotor inertia, joint damping, position and effort
limits) and refuses what it cannot represent with :class:`~tspfl_drake.errors.NotPlanarChainError`
naming the joint or body: a floating base, a branch, a joint that is neither revolute, prismatic
nor a weld, an axis out of the plane, a frame rotated out of it, other force elements.

Conventions (as the kernel's, see :mod:`tspfl_drake.dynamics`): segment k is the child
body of moving joint k with what is welded to it, and its frame is that body's frame. The
rotation by φ about +y maps (a, b) to R(φ)(a, b) = (a cos φ + b sin φ, -a sin φ + b cos φ).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, PrismaticJoint, RevoluteJoint, WeldJoint

from tspfl_drake.errors import NotPlanarChainError

#: Tolerance for "is planar" checks on rotations (unitless) and offsets (relative to reach).
PLANAR_TOL = 1e-12
#: Joint kinds of :attr:`PlanarChain.joint_type`.
REVOLUTE, PRISMATIC = 0, 1


@dataclass(frozen=True)
class PlanarChain:
    """What :func:`read_planar_chain` read, in velocity (= chain) order; lengths in m.

    Attributes:
      joint_names, joint_type: the moving joints and their kind (:data:`REVOLUTE` or
        :data:`PRISMATIC`).
      axis_sign: +1 where a revolute joint's axis is +y, -1 where it is -y (0 for prismatic).
      slide_axis: (n, 2) unit direction of a prismatic joint in its parent segment's frame
        (the world for the first joint); zeros for revolute joints.
      angle_offset: fixed y-rotation γ_k added to segment k's absolute angle, in rad.
      joint_origin: (x, z) of the first joint in the world.
      link_vector: (n, 2) vector from joint k to joint k+1 in segment k's frame (0 for the last).
      com_vector: (n, 2) vector from joint k to segment k's COM in segment k's frame.
      mass, inertia: segment mass (kg) and rotational inertia about its COM about y (kg m²).
      segment_bodies: the bodies of each segment (the joint's child body first).
      reflected_inertia, damping: per velocity (kg m² or kg; N m s or N s / m).
      gravity: (x, z) gravity in m/s² (0 if disabled for the chain).
      actuation_matrix: B (n x num_actuators), generalized force = B u.
      position_lower, position_upper: joint position limits (±inf if none).
      effort_limit: actuator effort limits in actuator order (inf if none).
      world_bodies: bodies welded to the world (fixed: they are not part of the chain's COM
        or dynamics).
      fixed_potential_energy: their gravitational potential energy (J), the constant that makes
        an energy of the chain equal to the plant's ``CalcPotentialEnergy`` + kinetic energy.
      rolling_radius, rolling_reference: a first revolute joint that rolls (m; 0 = pinned): the
        joint point is the centre of a disc of that radius rolling on the world's x axis, at
        ``joint_origin`` + (radius (q0 - rolling_reference), 0) (rotation about +y moves it to
        +x). Not read from a plant (a MultibodyPlant has no rolling joint): see
        :meth:`~tspfl_drake.dynamics.PlanarChainKernel.from_plant`.
    """

    joint_names: tuple[str, ...]
    joint_type: np.ndarray
    axis_sign: np.ndarray
    slide_axis: np.ndarray
    angle_offset: np.ndarray
    joint_origin: np.ndarray
    link_vector: np.ndarray
    com_vector: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    segment_bodies: tuple[tuple[str, ...], ...]
    reflected_inertia: np.ndarray
    damping: np.ndarray
    gravity: np.ndarray
    actuation_matrix: np.ndarray
    position_lower: np.ndarray
    position_upper: np.ndarray
    effort_limit: np.ndarray
    world_bodies: tuple[str, ...] = ()
    fixed_potential_energy: float = 0.0
    rolling_radius: float = 0.0
    rolling_reference: float = 0.0

    @property
    def n(self) -> int:
        return len(self.joint_names)

    @property
    def revolute(self) -> np.ndarray:
        """Mask (n,) of the revolute joints."""
        return self.joint_type == REVOLUTE

    def absolute_angle_rows(self) -> np.ndarray:
        """Rows a_k (n, n) with segment k's absolute angle = a_k · q + Σ_{j<=k} γ_j: the axis
        signs of the revolute joints from the world to k."""
        a = np.where(self.revolute, self.axis_sign, 0.0)
        return np.tril(np.broadcast_to(a, (self.n, self.n)))


def _planar_pose(X, what: str, tol: float) -> tuple[float, np.ndarray]:
    """(β, (x, z)) of a RigidTransform that is a y-rotation (any y offset is ignored)."""
    R = X.rotation().matrix()
    if (
        abs(R[1, 1] - 1.0) > PLANAR_TOL
        or max(abs(R[0, 1]), abs(R[1, 0]), abs(R[1, 2]), abs(R[2, 1])) > PLANAR_TOL
    ):
        raise NotPlanarChainError(
            f"{what} is rotated out of the x-z plane (rotation matrix {R.tolist()}); every joint "
            "frame must differ from its body frame by a rotation about y only"
        )
    p = X.translation()
    return math.atan2(R[0, 2], R[0, 0]), np.array([p[0], p[2]])


def _check_plant(plant) -> None:
    if not isinstance(plant, MultibodyPlant):
        raise NotPlanarChainError(f"expected a MultibodyPlant (float), got {type(plant).__name__}")
    if not plant.is_finalized():
        raise NotPlanarChainError("the MultibodyPlant is not finalized; call plant.Finalize()")
    floating = [plant.get_body(b).name() for b in plant.GetFloatingBaseBodies()]
    if floating or plant.num_velocities() != plant.num_positions():
        raise NotPlanarChainError(
            f"the plant has a floating base (bodies {floating}; {plant.num_positions()} positions, "
            f"{plant.num_velocities()} velocities): a planar chain must hang from the world by "
            "revolute or prismatic joints, or be welded to it"
        )
    if plant.num_positions() == 0:
        raise NotPlanarChainError("the plant has no degrees of freedom")


def _walk(plant):
    """The chain from the world: ``(moving joints, segments, world group)`` where a segment is
    the list of body indices rigidly attached to a moving joint's child body (that body first).
    Raises on a branch, an unsupported joint type, or bodies that the chain does not reach."""
    joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    for j in joints:
        if not isinstance(j, RevoluteJoint | PrismaticJoint | WeldJoint):
            raise NotPlanarChainError(
                f"joint {j.name()!r} is a {j.type_name()} joint; a planar chain has revolute, "
                "prismatic and weld joints only"
            )
    children: dict = {}
    for j in joints:
        children.setdefault(j.parent_body().index(), []).append(j)

    def group(root):
        """Bodies welded to ``root`` (``root`` first), and the moving joints leaving them."""
        bodies, moving, todo = [root], [], [root]
        while todo:
            b = todo.pop()
            for j in children.get(b, []):
                if isinstance(j, WeldJoint):
                    bodies.append(j.child_body().index())
                    todo.append(j.child_body().index())
                else:
                    moving.append(j)
        return bodies, moving

    world = plant.world_body().index()
    world_group, moving = group(world)
    chain, segments = [], []
    while moving:
        if len(moving) > 1:
            names = [j.name() for j in moving]
            parents = sorted({j.parent_body().name() for j in moving})
            raise NotPlanarChainError(
                f"{' and '.join(repr(p) for p in parents)} "
                f"{'carry' if len(parents) > 1 else 'carries'} the moving joints {names}: a "
                "planar chain is one serial chain (no branches, no second chain)"
            )
        (j,) = moving
        bodies, moving = group(j.child_body().index())
        chain.append(j)
        segments.append(bodies)
    reached = {int(b) for b in world_group} | {int(b) for s in segments for b in s}
    stray = [
        plant.get_body(BodyIndex(b)).name() for b in range(plant.num_bodies()) if b not in reached
    ]
    if stray:
        raise NotPlanarChainError(f"bodies {stray} are not part of the chain from the world")
    for k, j in enumerate(chain):
        if j.velocity_start() != k or j.position_start() != k:
            raise NotPlanarChainError(
                f"joint {j.name()!r} is at velocity index {j.velocity_start()}, not {k} (its place "
                "in the chain); velocity order must be chain order"
            )
    return chain, segments, world_group


def _fixed_pose_in(plant, context, frame, root_body):
    """Pose of ``frame`` in the body frame of ``root_body`` when the frame's body is welded to
    ``root_body`` (the same body: the frame's fixed pose itself, exactly)."""
    X_BF = frame.CalcPoseInBodyFrame(context)
    if frame.body().index() == root_body:
        return X_BF
    root = plant.get_body(root_body).body_frame()
    return plant.CalcRelativeTransform(context, root, frame.body().body_frame()).multiply(X_BF)


def read_planar_chain(plant: MultibodyPlant, context=None) -> PlanarChain:
    """Validates ``plant`` as a planar serial chain and reads its parameters (from ``context``,
    default: the plant's default context; see the module docstring).

    Raises:
      NotPlanarChainError: naming the joint or body that does not fit.
    """
    _check_plant(plant)
    context = plant.CreateDefaultContext() if context is None else context
    chain, segments, world_group = _walk(plant)
    n = len(chain)
    if plant.num_force_elements() != 1:
        raise NotPlanarChainError(
            f"the plant has {plant.num_force_elements() - 1} force element(s) besides gravity; "
            "a planar chain models gravity, joint damping and actuation only"
        )
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices()]
    for a in actuators:
        if a.has_controller():
            raise NotPlanarChainError(
                f"actuator {a.name()!r} has PD gains; only plain torque actuators are modelled"
            )
    world = plant.world_body().index()
    roots = [world] + [s[0] for s in segments[:-1]]  # each joint's parent segment body
    poses = []
    for j, root in zip(chain, roots):
        X_PF = _fixed_pose_in(plant, context, j.frame_on_parent(), root)
        X_CM = j.frame_on_child().CalcPoseInBodyFrame(context)
        poses.append((j, X_PF, X_CM))
    reach = sum(
        np.linalg.norm(a.translation()) + np.linalg.norm(b.translation()) for _, a, b in poses
    )
    tol = PLANAR_TOL * max(1.0, reach)
    kind = np.empty(n, dtype=np.int64)
    sign = np.zeros(n)
    slide = np.zeros((n, 2))
    gam = np.empty(n)
    pF = np.empty((n, 2))
    pM = np.empty((n, 2))
    for k, (j, X_PF, X_CM) in enumerate(poses):
        bF, pF[k] = _planar_pose(X_PF, f"frame_on_parent of joint {j.name()!r}", tol)
        bM, pM[k] = _planar_pose(X_CM, f"frame_on_child of joint {j.name()!r}", tol)
        gam[k] = bF - bM
        if isinstance(j, RevoluteJoint):
            axis = np.asarray(j.revolute_axis(), dtype=float)
            if abs(axis[0]) > PLANAR_TOL or abs(axis[2]) > PLANAR_TOL:
                raise NotPlanarChainError(
                    f"joint {j.name()!r} rotates about {axis.tolist()} (in its frame F); a planar "
                    "chain's revolute joints rotate about ±y, all axes parallel"
                )
            kind[k], sign[k] = REVOLUTE, 1.0 if axis[1] > 0 else -1.0
        else:
            axis = np.asarray(j.translation_axis(), dtype=float)
            if abs(axis[1]) > PLANAR_TOL:
                raise NotPlanarChainError(
                    f"joint {j.name()!r} slides along {axis.tolist()} (in its frame F); a planar "
                    "chain's prismatic joints slide in the x-z plane"
                )
            c, s = math.cos(bF), math.sin(bF)  # the axis in the parent segment's frame
            kind[k] = PRISMATIC
            slide[k] = (c * axis[0] + s * axis[2], -s * axis[0] + c * axis[2])
    mass = np.empty(n)
    inertia = np.empty(n)
    com = np.empty((n, 2))
    for k, bodies in enumerate(segments):
        if len(bodies) == 1:
            body = plant.get_body(bodies[0])
            M_SSo_S = body.CalcSpatialInertiaInBodyFrame(context)
        else:  # the welded group about and in the segment body's frame
            body = plant.get_body(bodies[0])
            M_SSo_S = plant.CalcSpatialInertia(context, body.body_frame(), bodies)
        m = M_SSo_S.get_mass()
        if not (math.isfinite(m) and m >= 0.0):
            raise NotPlanarChainError(f"body {body.name()!r} has mass {m!r}")
        p = np.asarray(M_SSo_S.get_com()) if m > 0.0 else np.zeros(3)
        mass[k] = m
        com[k] = (p[0], p[2])
        inertia[k] = M_SSo_S.Shift(p).CalcRotationalInertia().get_moments()[1]
    if not mass.sum() > 0.0:
        raise NotPlanarChainError("the chain has zero total mass; its COM is undefined")
    link = np.zeros((n, 2))
    link[:-1] = pF[1:] - pM[:-1]
    g3 = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
    enabled = {plant.gravity_field().is_enabled(j.child_body().model_instance()) for j in chain}
    if len(enabled) != 1:
        raise NotPlanarChainError("gravity is enabled for some bodies of the chain, not others")
    if abs(g3[1]) > PLANAR_TOL * max(1.0, np.linalg.norm(g3)):
        raise NotPlanarChainError(f"gravity {g3.tolist()} has a y component; it must lie in x-z")
    refl = np.zeros(n)
    for a in actuators:
        refl[a.joint().velocity_start()] += a.calc_reflected_inertia(context)
    chain_out = PlanarChain(
        joint_names=tuple(j.name() for j in chain),
        joint_type=kind,
        axis_sign=sign,
        slide_axis=slide,
        angle_offset=gam,
        joint_origin=pF[0].copy(),
        link_vector=link,
        com_vector=com - pM,
        mass=mass,
        inertia=inertia,
        segment_bodies=tuple(tuple(plant.get_body(b).name() for b in s) for s in segments),
        reflected_inertia=refl,
        damping=np.array([j.GetDamping(context) for j in chain], dtype=float),
        gravity=np.array([g3[0], g3[2]]) if enabled.pop() else np.zeros(2),
        actuation_matrix=np.asarray(plant.MakeActuationMatrix(), dtype=float),
        position_lower=np.asarray(plant.GetPositionLowerLimits(), dtype=float),
        position_upper=np.asarray(plant.GetPositionUpperLimits(), dtype=float),
        effort_limit=np.array([a.effort_limit() for a in actuators], dtype=float),
        world_bodies=tuple(plant.get_body(b).name() for b in world_group[1:]),
        fixed_potential_energy=_fixed_potential_energy(plant, context, world_group[1:], g3),
    )
    for f in chain_out.__dataclass_fields__:
        value = getattr(chain_out, f)
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return chain_out


def _fixed_potential_energy(plant, context, bodies, g3) -> float:
    """-Σ m g · p_com of the bodies welded to the world (0 if none or massless)."""
    if not bodies:
        return 0.0
    M = plant.CalcSpatialInertia(context, plant.world_frame(), list(bodies))
    m = M.get_mass()
    if not m > 0.0:
        return 0.0
    if not plant.gravity_field().is_enabled(plant.get_body(bodies[0]).model_instance()):
        return 0.0
    return float(-m * np.dot(g3, M.get_com()))


def chain_pivot(plant: MultibodyPlant) -> np.ndarray:
    """World position (x, y, z) of the joint that attaches the chain to the world (the
    pendulum's pivot, or the first moving joint after a base welded to the world), in m, at the
    plant's default context.

    Raises:
      ValueError: no moving joint hangs from the world or from a body welded to it.
    """
    context = plant.CreateDefaultContext()
    world = plant.world_body().index()
    welded = {world}
    joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    grew = True
    while grew:  # bodies welded to the world, directly or through other welds
        grew = False
        for j in joints:
            if j.num_velocities() == 0 and j.parent_body().index() in welded:
                if j.child_body().index() not in welded:
                    welded.add(j.child_body().index())
                    grew = True
    for j in joints:
        if j.num_velocities() and j.parent_body().index() in welded:
            return j.frame_on_parent().CalcPoseInWorld(context).translation()
    raise ValueError("the plant has no moving joint attached to the world (no pivot)")


def _rot(theta: np.ndarray, r: np.ndarray) -> np.ndarray:
    """R(θ) r for batches: θ (B,), r (2,) or (B, 2) -> (B, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    r = np.broadcast_to(r, (len(theta), 2))
    return np.stack([c * r[:, 0] + s * r[:, 1], -s * r[:, 0] + c * r[:, 1]], axis=1)


def chain_kinematics(chain: PlanarChain, q, v=None) -> dict[str, np.ndarray]:
    """Planar forward kinematics of a batch, in numpy (the kernel's, for the few quantities the
    problems need beyond its outputs).

    Args:
      q, v: (B, n) positions and velocities (v defaults to zeros).
    Returns:
      ``theta`` (B, n) segment angles, ``omega`` (B, n) their rates, ``joint`` and
      ``joint_velocity`` (B, n, 2) the joint points (a revolute joint's axis, a prismatic
      joint's slider end) and their velocities, ``com`` and ``com_velocity`` (B, n, 2) of every
      segment, in the world's (x, z).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    v = np.zeros_like(q) if v is None else np.atleast_2d(np.asarray(v, dtype=float))
    B, n = q.shape
    theta = np.zeros((B, n))
    omega = np.zeros((B, n))
    joint = np.zeros((B, n, 2))
    joint_v = np.zeros((B, n, 2))
    com = np.zeros((B, n, 2))
    com_v = np.zeros((B, n, 2))
    th, om = np.zeros(B), np.zeros(B)
    o = np.broadcast_to(chain.joint_origin, (B, 2)).copy()
    vo = np.zeros((B, 2))
    for k in range(n):
        if k > 0:
            rl = _rot(th, chain.link_vector[k - 1])
            o = o + rl
            vo = vo + om[:, None] * np.stack([rl[:, 1], -rl[:, 0]], axis=1)
        if chain.joint_type[k] == REVOLUTE:
            th = th + chain.angle_offset[k] + chain.axis_sign[k] * q[:, k]
            om = om + chain.axis_sign[k] * v[:, k]
        else:
            u = _rot(th, chain.slide_axis[k])
            eu = np.stack([u[:, 1], -u[:, 0]], axis=1)
            vo = vo + v[:, k : k + 1] * u + q[:, k : k + 1] * om[:, None] * eu
            o = o + q[:, k : k + 1] * u
            th = th + chain.angle_offset[k]
        rd = _rot(th, chain.com_vector[k])
        theta[:, k], omega[:, k], joint[:, k], joint_v[:, k] = th, om, o, vo
        com[:, k] = o + rd
        com_v[:, k] = vo + om[:, None] * np.stack([rd[:, 1], -rd[:, 0]], axis=1)
    return dict(
        theta=theta,
        omega=omega,
        joint=joint,
        joint_velocity=joint_v,
        com=com,
        com_velocity=com_v,
    )
