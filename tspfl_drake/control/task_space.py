"""Task spaces y = f(q): the output, its Jacobian J = ∂f/∂q (wrt v) and the bias J̇ v.

Each task space evaluates, from a plant context, the triple ``(y, J, Jdotv)`` with ``y`` of
size p, ``J`` of shape (p, nv) and ``Jdotv`` of size p, so that ÿ = J v̇ + J̇ v. Everything comes
from MultibodyPlant's own kinematics (``CalcJacobian*`` and ``CalcBias*``) with the chain rule
through atan2 and the norm where the output is polar; no finite differences.

Angle conventions (planar models in the x-z plane, joints about +y, see ``models.py``):
an angle "from down" is measured like the joint angles: 0 hanging straight down, positive in
the joints' sense (a point at angle φ and distance r from the pivot sits at
``(-r sin φ, -r cos φ)``). An angle "from up" is the same minus π, so the upright pose is 0
(mod 2π) and a chain hanging at rest is at -π. atan2 is unwrapped against a reference
continuous in q (the links' mass-weighted mean absolute angle), so ``y`` stays continuous
along a swing-up, but a chain folded far (the COM near the pivot) can still make it jump by
2π; so errors on :attr:`TaskSpace.angles` get wrapped. J and J̇v do not depend on it.

Scalar types. A task evaluates on a plant of any of Drake's scalar types: ``float``,
``AutoDiffXd`` and ``Expression`` (the arrays are then numpy object arrays).
:meth:`TaskSpace.ForPlant` builds the same task on another plant of the same model, typically
the plant's own scalar conversion (``plant.ToAutoDiffXd()``); that is how a converted
:class:`TaskOutput` or ``TaskSpacePFL`` gets its task. Outside double the polar tasks unwrap
atan2 as θ = atan2 − 2π ⌊(atan2 − reference + π) / 2π⌋, the double wrap written with a floor:
a constant under AutoDiffXd, so the angle's derivatives are atan2's, and Drake's symbolic floor
under Expression. Build a polar task on the double plant: reading the chain needs it.
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from operator import mul

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import atan2 as _atan2
from pydrake.math import floor as _floor
from pydrake.math import sqrt as _sqrt
from pydrake.multibody.plant import MultibodyPlant_
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.symbolic import Expression, if_then_else
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from tspfl_drake.control.scalars import default_instantiation, scalar_type, value_of, values_of
from tspfl_drake.errors import NonFiniteStateError, NonFiniteTaskError
from tspfl_drake.robots.actuation import actuated_velocity_mask, find_frame
from tspfl_drake.robots.chain import read_planar_chain
from tspfl_drake.values import wrap_angle

#: This module, for TemplateSystem.define: without it pydrake looks the module up through
#: inspect.stack(), which took most of the package's import time.
_MODULE = sys.modules[__name__]

_TWO_PI = 2.0 * math.pi
_KV = JacobianWrtVariable.kV
#: Below this squared distance (m²) of the point from the pivot a polar task's angle is
#: undefined: J and J̇v are zeros there (rank loss, never NaN).
_POLAR_R2_EPS = 1e-24


def _as_array(values, plant, shape) -> np.ndarray:
    """A user's values as an array of the plant's scalar (float, else object)."""
    dtype = float if isinstance(plant, MultibodyPlant_[float]) else object
    return np.asarray(values, dtype=dtype).reshape(shape)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


class TaskSpace:
    """Base class: an output y = f(q) of dimension ``p``; subclasses implement :meth:`Eval`."""

    #: Task dimension.
    p: int
    #: One name per output, for logs and plots.
    names: tuple[str, ...]
    #: Indices of the outputs that are angles (defined modulo 2π): a tracking error on them is
    #: wrapped to [-π, π) (``TaskSpacePD(wrap_angles=task.angles)``), since an unwrapped angle of
    #: a folded chain can jump by 2π (see the module docstring).
    angles: tuple[int, ...] = ()
    #: The plant the task was built on (its frames and bodies); None for a task that works on
    #: any plant (:class:`UserTaskSpace`). :func:`check_task_plant` refuses any other plant.
    plant = None

    def Eval(self, plant, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns ``(y, J, Jdotv)`` at the plant context (J is p x nv, wrt v).

        The arrays may be read-only and shared between calls (a constant Jacobian); copy them
        before writing into them."""
        raise NotImplementedError

    def EvalAt(self, plant, context, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`Eval` at a context already set to positions ``q`` and velocities ``v``.

        A controller that has just written (q, v) into the context passes them along so the
        task need not read them back; the default ignores them."""
        return self.Eval(plant, context)

    def EvalLists(self, plant, context, q: list, v: list) -> tuple[list, list, list]:
        """:meth:`EvalAt` with q, v and the result as Python lists (J as a list of rows): for a
        caller that computes in Python floats, where converting small arrays back and forth
        costs more than the arithmetic. The lists may be shared between calls: do not modify
        them."""
        y, J, Jdotv = self.EvalAt(plant, context, np.asarray(q), np.asarray(v))
        return np.asarray(y).tolist(), np.asarray(J).tolist(), np.asarray(Jdotv).tolist()

    def EvalY(self, plant, context) -> np.ndarray:
        """Only y (subclasses may override with something cheaper)."""
        return self.Eval(plant, context)[0]

    def ForPlant(self, plant) -> TaskSpace:
        """The same task built on ``plant``, another MultibodyPlant of the same model: usually
        the plant's scalar-converted copy (``plant.ToAutoDiffXd()``), whose frames and bodies
        have the same indices. A converted controller needs it to evaluate its task."""
        raise NotImplementedError(
            f"{type(self).__name__} does not implement ForPlant(plant), so a system using it "
            "cannot be scalar-converted"
        )


@dataclass(frozen=True)
class _Pendulum:
    """The pendulum of a planar chain, as the polar tasks measure it: the chain from its first
    revolute joint (the hinge) on, with what is welded to it.

    Attributes:
      pivot: the hinge's origin in the world (3,), where it is fixed (the hinge is the chain's
        first joint, on the world or on a base welded to it).
      hinge: the hinge joint where it moves (it sits on a cart's slider), else None.
      bodies: the pendulum's bodies; rows: per body, a_b with its absolute angle a_b · q (+ a
        constant): the axis signs of the revolute joints from the world to its segment.
      whole: the pendulum is the whole plant (nothing of mass welded to the world, no cart),
        so the plant's own COM functions give its COM.
    """

    pivot: np.ndarray
    hinge: object
    bodies: tuple
    rows: np.ndarray
    whole: bool


def _chain_from_world(plant) -> _Pendulum:
    """Reads the pendulum of a planar serial chain (:func:`~tspfl_drake.robots.chain.
    read_planar_chain`: a base welded to the world, welds between links and a cart's slider
    are fine); raises ``NotPlanarChainError`` (a ``ValueError``) naming the joint or body that
    does not fit, and ``ValueError`` for a chain without a revolute joint."""
    chain = read_planar_chain(plant)
    revolute = np.flatnonzero(chain.revolute)
    if revolute.size == 0:
        raise ValueError(
            "polar task spaces measure angles about a revolute joint; the chain has none"
        )
    hinge = int(revolute[0])
    joint = plant.GetJointByName(chain.joint_names[hinge])
    rows_of_segment = chain.absolute_angle_rows()
    bodies, rows = [], []
    for k in range(hinge, chain.n):
        for name in chain.segment_bodies[k]:
            bodies.append(plant.GetBodyByName(name))
            rows.append(rows_of_segment[k])
    ctx = plant.CreateDefaultContext()
    pivot = joint.frame_on_child().CalcPoseInWorld(ctx).translation()
    fixed = plant.CalcTotalMass(ctx) - float(chain.mass.sum())
    whole = hinge == 0 and fixed <= 1e-12 * plant.CalcTotalMass(ctx)
    return _Pendulum(
        pivot=np.asarray(pivot, dtype=float) if hinge == 0 else np.zeros(3),
        hinge=joint if hinge > 0 else None,
        bodies=tuple(bodies),
        rows=np.array(rows),
        whole=whole,
    )


def _polar(x: float, z: float, J_d, b_d, v: list, *, up: bool, reference: float, rows):
    """Polar coordinates y = [θ, r] of a planar vector d = (x, z) from the pivot, J and J̇v, as
    Python lists (J as rows).

    Args:
      x, z: the point relative to the pivot, in m.
      J_d: (3, nv) Jacobian of the point's world position wrt v (the y row is not used);
        b_d: (3,) its J̇v;  v: generalized velocities.
      up: the angle is measured from up (minus π) instead of joint-like from down.
      reference: a continuous angle near the result, for unwrapping atan2.
      rows: which of (θ, r) to return.

    At r = 0 (point on the pivot) the angle is undefined: J and J̇v are zeros (rank loss,
    never NaN). With the gradient G = ∂(θ, r)/∂(x, z) = [[z, -x] / r², [x, z] / r], J = G J_d
    and the second-order terms

    θ̈ = (z ẍ − x z̈)/r² − 2 θ̇ ṙ / r and r̈ = (x ẍ + z z̈)/r + r θ̇², with ẍ = J_x v̇ + b_x.
    """
    r2 = x * x + z * z
    r = math.sqrt(r2)
    theta = reference + wrap_angle(math.atan2(-x, -z) - reference)
    if up:
        theta -= math.pi
    if r2 < _POLAR_R2_EPS:
        y = (theta, r)
        return [y[i] for i in rows], [[0.0] * len(v) for _ in rows], [0.0 for _ in rows]
    # In Python floats: for a few velocities numpy's per-call cost exceeds the arithmetic.
    Jx, _, Jz = J_d.tolist()
    ax, az, bx_, bz_ = z / r2, -x / r2, x / r, z / r
    J0 = [ax * a + az * b for a, b in zip(Jx, Jz)]
    J1 = [bx_ * a + bz_ * b for a, b in zip(Jx, Jz)]
    thetadot, rdot = sum(map(mul, J0, v)), sum(map(mul, J1, v))
    bx, _, bz = b_d.tolist()
    Jdv0 = (z * bx - x * bz) / r2 - 2.0 * thetadot * rdot / r
    Jdv1 = (x * bx + z * bz) / r + r * thetadot * thetadot
    if rows == (0, 1):
        return [theta, r], [J0, J1], [Jdv0, Jdv1]
    if rows == (0,):
        return [theta], [J0], [Jdv0]
    return [r], [J1], [Jdv1]


def _polar_generic(x, z, J_d, b_d, v, *, up: bool, reference, rows):
    """:func:`_polar` for AutoDiffXd and Expression, on object arrays. The unwrapping is
    θ = raw − 2π ⌊(raw − reference + π) / 2π⌋: the floor is a constant under AutoDiffXd (θ's
    derivatives are atan2's) and Drake's symbolic floor under Expression, where the r = 0
    case is an ``if_then_else`` instead of a branch."""
    r2 = x * x + z * z
    raw = _atan2(-x, -z)
    theta = raw - _TWO_PI * _floor((raw - reference + math.pi) / _TWO_PI)
    if up:
        theta = theta - math.pi
    symbolic = isinstance(r2, Expression)
    if not symbolic and value_of(r2) < _POLAR_R2_EPS:
        y = (theta, _sqrt(r2) if value_of(r2) > 0.0 else 0.0 * r2)
        p = len(rows)
        return (
            np.array([y[i] for i in rows], dtype=object),
            np.zeros((p, J_d.shape[1])),
            np.zeros(p),
        )
    r = _sqrt(r2)
    # In Python arithmetic: numpy's object loops would report stale floating-point flags.
    Jx, Jz, vl = list(J_d[0]), list(J_d[2]), list(v)
    ax, az, bx_, bz_ = z / r2, -x / r2, x / r, z / r
    J = ([ax * a + az * b for a, b in zip(Jx, Jz)], [bx_ * a + bz_ * b for a, b in zip(Jx, Jz)])
    thetadot, rdot = sum(map(mul, J[0], vl)), sum(map(mul, J[1], vl))
    bx, bz = b_d[0], b_d[2]
    Jdv = (
        (z * bx - x * bz) / r2 - 2.0 * thetadot * rdot / r,
        (x * bx + z * bz) / r + r * thetadot * thetadot,
    )
    y = (theta, r)
    if symbolic:  # zeros on the pivot, as the double branch
        on_pivot = r2 < _POLAR_R2_EPS
        zero = Expression(0.0)
        J = tuple([if_then_else(on_pivot, zero, e) for e in row] for row in J)
        Jdv = tuple(if_then_else(on_pivot, zero, e) for e in Jdv)
    return tuple(np.array([part[i] for i in rows], dtype=object) for part in (y, J, Jdv))


class _PolarTask(TaskSpace):
    """Shared machinery of the angle/distance tasks about the base pivot."""

    @property
    def angles(self) -> tuple[int, ...]:
        return tuple(i for i, row in enumerate(self._rows) if row == 0)

    def __init__(self, plant, *, zero: str, rows: Sequence[int]):
        if zero not in ("up", "down"):
            raise ValueError(f"zero must be 'up' or 'down', got {zero!r}")
        self._bind(plant)
        self._zero = zero
        self._up = zero == "up"
        self._rows = tuple(rows)
        self.p = len(self._rows)
        pendulum = _chain_from_world(plant)
        self._abs_rows, self._bodies = pendulum.rows, list(pendulum.bodies)
        self._hinge_frame = None if pendulum.hinge is None else pendulum.hinge.frame_on_child()
        self._whole = pendulum.whole
        self._pivot = values_of(pendulum.pivot)
        self._px, self._pz = float(self._pivot[0]), float(self._pivot[2])

    def _bind(self, plant) -> None:
        """Takes ``plant`` as the plant to evaluate on (its world frame, its scalar type)."""
        T = scalar_type(plant)
        self.plant = plant
        self._float = T is float
        self._world = plant.world_frame()

    def ForPlant(self, plant):
        """The same task on another plant of the same model: the chain read from this task's
        plant (pivot, absolute-angle rows, bodies by index) is kept."""
        new = copy.copy(self)
        new._bind(plant)
        new._bodies = [plant.get_body(b.index()) for b in self._bodies]
        if self._hinge_frame is not None:
            new._hinge_frame = plant.get_frame(self._hinge_frame.index())
        return new

    def _from_hinge(self, plant, context, p, J, b):
        """The point's position, Jacobian and bias relative to a moving hinge (a cart's);
        unchanged where the pivot is fixed (it is subtracted as a constant)."""
        if self._hinge_frame is None:
            return p, J, b
        W, H, o = self._world, self._hinge_frame, np.zeros(3)
        p_WH = plant.CalcPointsPositions(context, H, o, W)[:, 0]
        J_H = plant.CalcJacobianTranslationalVelocity(context, _KV, H, o, W, W)
        b_H = plant.CalcBiasTranslationalAcceleration(context, _KV, H, o, W, W)[:, 0]
        return p - p_WH, J - J_H, b - b_H

    def _point(self, plant, context, q):
        """World position (3,) of the point, its Jacobian (3, nv) and bias (3,), and an angle
        reference near the point's angle (a linear function of q, of q's scalar type)."""
        raise NotImplementedError

    def Eval(self, plant, context):
        return self.EvalAt(
            plant, context, plant.GetPositions(context), plant.GetVelocities(context)
        )

    def EvalAt(self, plant, context, q, v):
        if self._float:
            y, J, Jdv = self.EvalLists(plant, context, q.tolist(), v.tolist())
            return np.array(y), np.array(J), np.array(Jdv)
        p_W, J_d, b_d, ref = self._point(plant, context, q)
        x, z = p_W[0] - self._px, p_W[2] - self._pz
        return _polar_generic(x, z, J_d, b_d, v, up=self._up, reference=ref, rows=self._rows)

    def EvalLists(self, plant, context, q, v):
        if not self._float:
            return super().EvalLists(plant, context, q, v)
        p_W, J_d, b_d, ref = self._point(plant, context, q)
        x, _, z = p_W.tolist()
        return _polar(
            x - self._px, z - self._pz, J_d, b_d, v, up=self._up, reference=ref, rows=self._rows
        )


class ComAngleLength(_PolarTask):
    """The paper's 2-DoF template (Fig. 3): y = [COM angle from the upward vertical, COM
    distance from the base pivot] (rad, m).

    On any planar serial chain: the COM is the pendulum's, the chain from its first revolute
    joint on (the whole chain of our pendula; Drake's Acrobot without its base_link welded to
    the world; the pole of a cart-pole), and the pivot is that joint (moving with the cart).

    The angle is 0 with the COM straight above the pivot and -π hanging at rest (see the module
    docstring for the sense and the unwrapping). Use ``zero="down"`` for joint-like zero.
    """

    names = ("com_angle", "com_distance")

    def __init__(self, plant, *, zero: str = "up"):
        super().__init__(plant, zero=zero, rows=(0, 1))
        ctx = plant.CreateDefaultContext()
        self._masses = values_of([b.get_mass(ctx) for b in self._bodies])
        self._total = float(self._masses.sum())
        self._coms = [values_of(b.CalcCenterOfMassInBodyFrame(ctx)) for b in self._bodies]
        # The unwrapping reference, the mass-weighted mean absolute angle, is linear in q.
        self._ref_weights = ((self._masses @ self._abs_rows) / self._total).tolist()

    def _point(self, plant, context, q):
        W = self._world
        ref = sum(map(mul, self._ref_weights, q))
        if self._whole:  # the plant's own COM is the pendulum's
            p_WCm = plant.CalcCenterOfMassPositionInWorld(context)
            J = plant.CalcJacobianCenterOfMassTranslationalVelocity(context, _KV, W, W)
            b = plant.CalcBiasCenterOfMassTranslationalAcceleration(context, _KV, W, W)
            return p_WCm, J, b, ref
        p, J, b = 0.0, 0.0, 0.0
        for body, m, c in zip(self._bodies, self._masses, self._coms, strict=True):
            if m == 0.0:
                continue
            B = body.body_frame()
            p = p + m * plant.CalcPointsPositions(context, B, c, W)[:, 0]
            J = J + m * plant.CalcJacobianTranslationalVelocity(context, _KV, B, c, W, W)
            b = b + m * plant.CalcBiasTranslationalAcceleration(context, _KV, B, c, W, W)[:, 0]
        p, J, b = self._from_hinge(
            plant, context, p / self._total, J / self._total, b / self._total
        )
        return p, J, b, ref


class ComAngle(ComAngleLength):
    """y = [COM angle from the upward vertical] (rad): the 1-DoF pendulum template."""

    names = ("com_angle",)

    def __init__(self, plant, *, zero: str = "up"):
        super().__init__(plant, zero=zero)
        self._rows = (0,)
        self.p = 1


class TipAngle(_PolarTask):
    """y = [angle from the base pivot to the end effector] (rad), Fig. 2's task.

    Args:
      frame: the frame whose origin is the tip; defaults to the ``tip`` frame that every
        pendulum URDF of ours defines at the end of the last link.
      zero: "down" (default: joint-like, 0 hanging down) or "up".
    """

    names = ("tip_angle",)

    def __init__(self, plant, *, frame: Frame | str = "tip", zero: str = "down"):
        super().__init__(plant, zero=zero, rows=(0,))
        self._F = find_frame(plant, frame)
        body = self._F.body()
        found = [i for i, b in enumerate(self._bodies) if b.index() == body.index()]
        if not found:
            raise ValueError(
                f"frame {self._F.name()!r} is on body {body.name()!r}, which is not part of the "
                "pendulum (the chain from its first revolute joint on)"
            )
        self._ref_row = self._abs_rows[found[0]].tolist()
        self._p_FT = np.zeros(3)

    def ForPlant(self, plant):
        new = super().ForPlant(plant)
        new._F = plant.get_frame(self._F.index())
        return new

    def _point(self, plant, context, q):
        W, F = self._world, self._F
        p_WT = plant.CalcPointsPositions(context, F, self._p_FT, W)[:, 0]
        J = plant.CalcJacobianTranslationalVelocity(context, _KV, F, self._p_FT, W, W)
        b = plant.CalcBiasTranslationalAcceleration(context, _KV, F, self._p_FT, W, W)[:, 0]
        p_WT, J, b = self._from_hinge(plant, context, p_WT, J, b)
        return p_WT, J, b, sum(map(mul, self._ref_row, q))


class _JointSelection(TaskSpace):
    def __init__(self, plant, mask: np.ndarray, label: str):
        self.plant = plant
        self._idx = np.flatnonzero(mask)
        if plant.num_positions() != plant.num_velocities():
            raise ValueError("joint-coordinate tasks need q̇ = v (no quaternion floating base)")
        self.p = len(self._idx)
        self.names = tuple(f"{label}_{i}" for i in self._idx)
        # Constant: shared, read-only, between evaluations.
        self._J = _read_only(np.eye(plant.num_velocities())[self._idx])
        self._Jdv = _read_only(np.zeros(self.p))
        self._idx_list = self._idx.tolist()
        self._J_rows, self._Jdv_list = self._J.tolist(), self._Jdv.tolist()

    def ForPlant(self, plant):
        new = copy.copy(self)  # the same coordinates of the same model
        new.plant = plant
        return new

    def Eval(self, plant, context):
        return plant.GetPositions(context)[self._idx], self._J, self._Jdv

    def EvalAt(self, plant, context, q, v):
        return q[self._idx], self._J, self._Jdv

    def EvalLists(self, plant, context, q, v):
        return [q[i] for i in self._idx_list], self._J_rows, self._Jdv_list


class ActuatedJoints(_JointSelection):
    """y = q2, the actuated coordinates: collocated PFL (Sec. III-A)."""

    def __init__(self, plant):
        super().__init__(plant, actuated_velocity_mask(plant), "q_actuated")


class PassiveJoints(_JointSelection):
    """y = q1, the passive coordinates: non-collocated PFL (Sec. III-A, eq. 10)."""

    def __init__(self, plant):
        super().__init__(plant, ~actuated_velocity_mask(plant), "q_passive")


class FramePoint(TaskSpace):
    """y = (x, z) in world of a point P fixed in a frame F (a foot of LittleDog), in m."""

    def __init__(self, plant, frame: Frame | str, p_FP=(0.0, 0.0, 0.0)):
        self.plant = plant
        self._F = find_frame(plant, frame)
        self._p_FP = np.asarray(p_FP, dtype=float).reshape(3)
        self._W = plant.world_frame()
        self.p = 2
        self.names = (f"{self._F.name()}_x", f"{self._F.name()}_z")

    def ForPlant(self, plant):
        return FramePoint(plant, plant.get_frame(self._F.index()), self._p_FP)

    def Eval(self, plant, context):
        F, W = self._F, self._W
        p = plant.CalcPointsPositions(context, F, self._p_FP, W)[:, 0]
        J = plant.CalcJacobianTranslationalVelocity(context, _KV, F, self._p_FP, W, W)
        b = plant.CalcBiasTranslationalAcceleration(context, _KV, F, self._p_FP, W, W)[:, 0]
        return p[[0, 2]], J[[0, 2]], b[[0, 2]]


class StackedTaskSpace(TaskSpace):
    """Several task spaces stacked into one: y = [y_1; y_2; ...]."""

    def __init__(self, tasks: Sequence[TaskSpace]):
        if not tasks:
            raise ValueError("StackedTaskSpace needs at least one task")
        plants = {id(t.plant): t.plant for t in tasks if t.plant is not None}
        if len(plants) > 1:
            raise ValueError("StackedTaskSpace: the tasks were built on different plants")
        self.plant = next(iter(plants.values()), None)
        self._tasks = list(tasks)
        self.p = sum(t.p for t in self._tasks)
        self.names = tuple(n for t in self._tasks for n in t.names)
        offsets = np.cumsum([0] + [t.p for t in self._tasks])
        self.angles = tuple(int(o + i) for t, o in zip(self._tasks, offsets) for i in t.angles)

    def ForPlant(self, plant):
        return StackedTaskSpace([t.ForPlant(plant) for t in self._tasks])

    def Eval(self, plant, context):
        return self._stack([t.Eval(plant, context) for t in self._tasks])

    def EvalAt(self, plant, context, q, v):
        return self._stack([t.EvalAt(plant, context, q, v) for t in self._tasks])

    def EvalLists(self, plant, context, q, v):
        y, J, Jdv = [], [], []
        for t in self._tasks:
            a, b, c = t.EvalLists(plant, context, q, v)
            y += a
            J += b
            Jdv += c
        return y, J, Jdv

    @staticmethod
    def _stack(parts):
        return (
            np.concatenate([p[0] for p in parts]),
            np.vstack([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]),
        )


class UserTaskSpace(TaskSpace):
    """A task space from callables, each taking ``(plant, context)``.

    The callables receive the plant they are evaluated on; for a scalar-converted controller
    that is the converted plant, so they must then compute with its scalar type (plant calls
    and numpy arithmetic, no ``float()``).

    Args:
      p: output dimension.
      f: returns y (p,).
      jacobian: returns J (p, nv), wrt v.
      jdotv: returns J̇ v (p,).
      names: optional output names.
    """

    def __init__(
        self,
        p: int,
        f: Callable,
        jacobian: Callable,
        jdotv: Callable,
        names: Sequence[str] | None = None,
    ):
        self.p = int(p)
        self._f, self._jac, self._jdv = f, jacobian, jdotv
        self.names = tuple(names) if names else tuple(f"y_{i}" for i in range(self.p))

    def ForPlant(self, plant):
        return self  # built on no plant: evaluated on whichever it is given

    def Eval(self, plant, context):
        p, nv = self.p, plant.num_velocities()
        y = _as_array(self._f(plant, context), plant, p)
        J = _as_array(self._jac(plant, context), plant, (p, nv))
        Jdv = _as_array(self._jdv(plant, context), plant, p)
        return y, J, Jdv


@TemplateSystem.define("TaskOutput_", scope=_MODULE)
def TaskOutput_(T):
    class Impl(LeafSystem_[T]):
        """y = f(q) and ẏ = J(q) q̇ of a task, as a system (for logging the true task output).

        Templated over the scalar type (``TaskOutput_[T]``; ``TaskOutput`` is the double one):
        a converted copy converts its plant with the plant's own scalar conversion and builds
        its task on it with :meth:`TaskSpace.ForPlant`. Symbolic works for the tasks without a
        value-dependent branch (joint, frame-point and user tasks).

        .. pydrake_system::

            name: TaskOutput
            input_ports:
            - state
            output_ports:
            - y
            - ydot
        """

        def _construct(self, plant, task: TaskSpace, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            if not isinstance(plant, MultibodyPlant_[T]):
                raise TypeError(f"TaskOutput_[{T.__name__}] needs a MultibodyPlant_[{T.__name__}]")
            check_task_plant(task, plant, "TaskOutput")
            self._plant, self._task = plant, task
            self._ctx = plant.CreateDefaultContext()
            self._nq = plant.num_positions()
            self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
            self._terms = self.DeclareCacheEntry(
                description="task y, ydot",
                value_producer=ValueProducer(
                    allocate=AbstractValue.Make(object()).Clone, calc=self._calc_terms
                ),
                prerequisites_of_calc={self._state.ticket()},
            )
            terms = {self._terms.ticket()}
            self.DeclareVectorOutputPort("y", task.p, self._calc_y, terms)
            self.DeclareVectorOutputPort("ydot", task.p, self._calc_ydot, terms)

        def _construct_copy(self, other, converter=None):
            plant = other._plant.ToScalarType[T]()
            Impl._construct(self, plant, other._task.ForPlant(plant), converter=converter)

        @property
        def plant(self):
            return self._plant

        @property
        def task(self) -> TaskSpace:
            return self._task

        def _calc_terms(self, context, abstract_value):
            x = self._state.Eval(context)
            self._plant.SetPositionsAndVelocities(self._ctx, x)
            q, v = x[: self._nq], x[self._nq :]
            y, J, _ = self._task.EvalAt(self._plant, self._ctx, q, v)
            if T is float:
                ydot = J @ v
                if not (np.all(np.isfinite(y)) and np.all(np.isfinite(ydot))):
                    if not np.all(np.isfinite(x)):
                        raise NonFiniteStateError(f"TaskOutput: the state has NaN or inf: {x}")
                    raise NonFiniteTaskError(
                        f"the task {type(self._task).__name__} gives non-finite y = "
                        f"{np.asarray(y).tolist()} or ydot = {ydot.tolist()} at the finite "
                        f"state {x.tolist()}"
                    )
            else:  # in Python: numpy's object loops report stale floating-point flags
                vl = v.tolist()
                ydot = [sum(map(mul, row, vl)) for row in np.asarray(J).tolist()]
            abstract_value.set_value((y, ydot))

        def _calc_y(self, context, output):
            output.SetFromVector(self._terms.Eval(context)[0])

        def _calc_ydot(self, context, output):
            output.SetFromVector(self._terms.Eval(context)[1])

    return Impl


TaskOutput = default_instantiation(TaskOutput_)


def check_task_plant(task: TaskSpace, plant, what: str = "the controller") -> None:
    """Raises ``ValueError`` unless ``task`` can be evaluated on ``plant``: it was built on this
    very plant (not a copy, not another model), and one evaluation at the plant's default
    context gives y (p,), J (p, nv) and J̇v (p,). Called when a controller is built, so a
    mismatch is reported there, not as a shape error at the first evaluation."""
    name = type(task).__name__
    if task.plant is not None and task.plant is not plant:
        raise ValueError(
            f"the task space {name} was built on another MultibodyPlant than the one {what} "
            f"uses; build it on that plant, e.g. "
            + (
                "StackedTaskSpace([...]) of tasks built on it"
                if isinstance(task, StackedTaskSpace)
                else f"{name}(plant)"
            )
        )
    nv = plant.num_velocities()
    try:
        y, J, Jdv = task.Eval(plant, plant.CreateDefaultContext())
    except ValueError as e:
        raise ValueError(
            f"the task space {name} does not fit the plant ({nv} velocities): evaluating it at "
            f"the default state failed: {e}"
        ) from None
    want = ((task.p,), (task.p, nv), (task.p,))
    got = tuple(np.shape(a) for a in (y, J, Jdv))
    if got != want:
        raise ValueError(
            f"the task space {name} does not fit the plant: (y, J, Jdotv) have shapes {got}, "
            f"expected {want} for p = {task.p} and {nv} velocities"
        )
