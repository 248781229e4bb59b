"""Task spaces y = f(q): the output, its Jacobian J = ∂f/∂q (wrt v) and the bias J̇ v.

Each task space evaluates, from a plant context, the triple ``(y, J, Jdotv)`` with ``y`` of
size p, ``J`` of shape (p, nv) and ``Jdotv`` of size p, so that ÿ = J v̇ + J̇ v. Everything comes
from MultibodyPlant's own kinematics (``CalcJacobian*`` and ``CalcBias*``) with the chain rule
through atan2 and the norm where the output is polar; no finite differences.

Angle conventions (planar models in the x-z plane, joints about +y, see ``models.py``):
an angle "from down" is measured like the joint angles: 0 hanging straight down, positive in
the joints' sense (a point at angle φ and distance r from the pivot sits at
``(-r sin φ, -r cos φ)``). An angle "from up" is the same minus π, so the upright pose is 0
(mod 2π) and a chain hanging at rest is at -π. atan2 alone would wrap at ±π; we unwrap it
against a reference that is itself continuous in q (the mass-weighted mean of the links'
absolute angles, i.e. sums of joint angles), so ``y`` stays continuous along a swing-up and a
tracking error never jumps by 2π. J and J̇v do not depend on the wrapping.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from pydrake.multibody.tree import Frame, JacobianWrtVariable, RevoluteJoint
from pydrake.systems.framework import LeafSystem

from tspfl_drake.robots.actuation import actuated_velocity_mask

_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Wraps an angle to [-π, π)."""
    return (a + math.pi) % _TWO_PI - math.pi


class TaskSpace:
    """Base class: an output y = f(q) of dimension ``p``; subclasses implement :meth:`Eval`."""

    #: Task dimension.
    p: int
    #: One name per output, for logs and plots.
    names: tuple[str, ...]
    #: The plant the task was built on (its frames and bodies); None for a task that works on
    #: any plant (:class:`UserTaskSpace`). :func:`check_task_plant` refuses any other plant.
    plant = None

    def Eval(self, plant, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns ``(y, J, Jdotv)`` at the plant context (J is p x nv, wrt v)."""
        raise NotImplementedError

    def EvalY(self, plant, context) -> np.ndarray:
        """Only y (subclasses may override with something cheaper)."""
        return self.Eval(plant, context)[0]


def _chain_from_world(plant):
    """Revolute joints of the planar chain hanging from the world, body by body.

    Returns ``(pivot_W, abs_angle_rows, masses_of_bodies)`` where ``abs_angle_rows[i]`` is a
    row vector a_i with absolute angle of body i = a_i · q (sums of joint angles along the path;
    the sign follows the joint axis: +y counts +1, -y counts -1).
    """
    joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    by_child = {j.child_body().index(): j for j in joints if j.num_velocities() > 0}
    world = plant.world_body().index()
    rows, bodies, root = [], [], None
    for j in joints:
        if j.num_velocities() == 0:
            continue
        body = j.child_body()
        a = np.zeros(plant.num_positions())
        b = body
        while b.index() != world:
            jj = by_child.get(b.index())
            if not isinstance(jj, RevoluteJoint):
                raise ValueError(
                    f"polar task spaces need a chain of revolute joints from the world; body "
                    f"{b.name()!r} hangs on {type(jj).__name__ if jj else 'no joint'}"
                )
            axis = jj.revolute_axis()
            if not np.allclose(np.abs(axis), [0.0, 1.0, 0.0]):
                raise ValueError(f"joint {jj.name()!r} does not rotate about ±y: axis {axis}")
            a[jj.position_start()] += float(np.sign(axis[1]))
            if jj.parent_body().index() == world:
                root = jj
            b = jj.parent_body()
        rows.append(a)
        bodies.append(body)
    if root is None:
        raise ValueError("the plant has no joint attached to the world")
    X_WP = root.frame_on_parent().GetFixedPoseInBodyFrame()
    return X_WP.translation(), np.array(rows), bodies


def _polar(d, ddot_J, dbias, v, *, zero: str, reference: float):
    """Polar coordinates y = [θ, r] of a planar vector d = (x, z) from the pivot, J and J̇v.

    Args:
      d: (x, z) of the point relative to the pivot, in m.
      ddot_J: (2, nv) Jacobian of d wrt v;  dbias: (2,) its J̇v;  v: generalized velocities.
      zero: "down" (joint-like) or "up" (minus π).
      reference: a continuous angle near the result, for unwrapping atan2.

    At r = 0 (point on the pivot) the angle is undefined: J and J̇v are zeros (rank loss,
    never NaN). The second-order terms:

    θ̈ = (z ẍ − x z̈)/r² − 2 θ̇ ṙ / r and r̈ = (x ẍ + z z̈)/r + r θ̇², with ẍ = J_x v̇ + b_x.
    """
    x, z = float(d[0]), float(d[1])
    r2 = x * x + z * z
    r = math.sqrt(r2)
    raw = math.atan2(-x, -z)
    theta = reference + _wrap(raw - reference)
    if zero == "up":
        theta -= math.pi
    y = np.array([theta, r])
    nv = ddot_J.shape[1]
    J = np.zeros((2, nv))
    Jdv = np.zeros(2)
    if r2 < 1e-24:
        return y, J, Jdv
    Jx, Jz = ddot_J[0], ddot_J[1]
    J[0] = (z * Jx - x * Jz) / r2
    J[1] = (x * Jx + z * Jz) / r
    thetadot = float(J[0] @ v)
    rdot = float(J[1] @ v)
    bx, bz = float(dbias[0]), float(dbias[1])
    Jdv[0] = (z * bx - x * bz) / r2 - 2.0 * thetadot * rdot / r
    Jdv[1] = (x * bx + z * bz) / r + r * thetadot * thetadot
    return y, J, Jdv


class _PolarTask(TaskSpace):
    """Shared machinery of the angle/distance tasks about the base pivot."""

    def __init__(self, plant, *, zero: str, rows: Sequence[int]):
        if zero not in ("up", "down"):
            raise ValueError(f"zero must be 'up' or 'down', got {zero!r}")
        self.plant = plant
        self._zero = zero
        self._rows = list(rows)
        self.p = len(self._rows)
        self._pivot, self._abs_rows, self._bodies = _chain_from_world(plant)
        self._world = plant.world_frame()

    def _point(self, plant, context):
        """(p_WP - pivot) in x,z, its Jacobian (2, nv) and bias (2,); and an angle reference."""
        raise NotImplementedError

    def Eval(self, plant, context):
        d, Jd, bd, ref = self._point(plant, context)
        y, J, Jdv = _polar(d, Jd, bd, plant.GetVelocities(context), zero=self._zero, reference=ref)
        return y[self._rows], J[self._rows], Jdv[self._rows]


class ComAngleLength(_PolarTask):
    """The paper's 2-DoF template (Fig. 3): y = [COM angle from the upward vertical, COM
    distance from the base pivot] (rad, m).

    The angle is 0 with the COM straight above the pivot and -π hanging at rest (see the module
    docstring for the sense and the unwrapping). Use ``zero="down"`` for joint-like zero.
    """

    names = ("com_angle", "com_distance")

    def __init__(self, plant, *, zero: str = "up"):
        super().__init__(plant, zero=zero, rows=(0, 1))
        ctx = plant.CreateDefaultContext()
        self._masses = np.array([b.get_mass(ctx) for b in self._bodies])

    def _point(self, plant, context):
        W = self._world
        p_WCm = plant.CalcCenterOfMassPositionInWorld(context)
        J = plant.CalcJacobianCenterOfMassTranslationalVelocity(
            context, JacobianWrtVariable.kV, W, W
        )
        b = plant.CalcBiasCenterOfMassTranslationalAcceleration(
            context, JacobianWrtVariable.kV, W, W
        )
        d = (p_WCm - self._pivot)[[0, 2]]
        ref = float(self._masses @ (self._abs_rows @ plant.GetPositions(context)))
        ref /= float(self._masses.sum())
        return d, J[[0, 2]], b[[0, 2]], ref


class ComAngle(ComAngleLength):
    """y = [COM angle from the upward vertical] (rad): the 1-DoF pendulum template."""

    names = ("com_angle",)

    def __init__(self, plant, *, zero: str = "up"):
        super().__init__(plant, zero=zero)
        self._rows = [0]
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
        self._F = plant.GetFrameByName(frame) if isinstance(frame, str) else frame
        body = self._F.body()
        idx = [b.index() for b in self._bodies].index(body.index())
        self._ref_row = self._abs_rows[idx]
        self._p_FT = np.zeros(3)

    def _point(self, plant, context):
        W, F = self._world, self._F
        p_WT = plant.CalcPointsPositions(context, F, self._p_FT, W).ravel()
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, F, self._p_FT, W, W
        )
        b = plant.CalcBiasTranslationalAcceleration(
            context, JacobianWrtVariable.kV, F, self._p_FT, W, W
        ).ravel()
        ref = float(self._ref_row @ plant.GetPositions(context))
        return (p_WT - self._pivot)[[0, 2]], J[[0, 2]], b[[0, 2]], ref


class _JointSelection(TaskSpace):
    def __init__(self, plant, mask: np.ndarray, label: str):
        self.plant = plant
        self._idx = np.flatnonzero(mask)
        if plant.num_positions() != plant.num_velocities():
            raise ValueError("joint-coordinate tasks need q̇ = v (no quaternion floating base)")
        self.p = len(self._idx)
        self.names = tuple(f"{label}_{i}" for i in self._idx)
        self._J = np.eye(plant.num_velocities())[self._idx]

    def Eval(self, plant, context):
        return plant.GetPositions(context)[self._idx], self._J.copy(), np.zeros(self.p)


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
        self._F = plant.GetFrameByName(frame) if isinstance(frame, str) else frame
        self._p_FP = np.asarray(p_FP, dtype=float).reshape(3)
        self._W = plant.world_frame()
        self.p = 2
        self.names = (f"{self._F.name()}_x", f"{self._F.name()}_z")

    def Eval(self, plant, context):
        F, W = self._F, self._W
        p = plant.CalcPointsPositions(context, F, self._p_FP, W).ravel()
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, F, self._p_FP, W, W
        )
        b = plant.CalcBiasTranslationalAcceleration(
            context, JacobianWrtVariable.kV, F, self._p_FP, W, W
        )
        return p[[0, 2]], J[[0, 2]], b.ravel()[[0, 2]]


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

    def Eval(self, plant, context):
        parts = [t.Eval(plant, context) for t in self._tasks]
        return (
            np.concatenate([p[0] for p in parts]),
            np.vstack([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]),
        )


class UserTaskSpace(TaskSpace):
    """A task space from callables, each taking ``(plant, context)``.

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

    def Eval(self, plant, context):
        y = np.asarray(self._f(plant, context), dtype=float).reshape(self.p)
        J = np.asarray(self._jac(plant, context), dtype=float).reshape(
            self.p, plant.num_velocities()
        )
        Jdv = np.asarray(self._jdv(plant, context), dtype=float).reshape(self.p)
        return y, J, Jdv


class TaskOutput(LeafSystem):
    """y = f(q) and ẏ = J(q) q̇ of a task, as a system (for logging the true task output).

    .. pydrake_system::

        name: TaskOutput
        input_ports:
        - state
        output_ports:
        - y
        - ydot
    """

    def __init__(self, plant, task: TaskSpace):
        super().__init__()
        check_task_plant(task, plant, "TaskOutput")
        self._plant, self._task = plant, task
        self._ctx = plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.DeclareVectorOutputPort("y", task.p, self._calc_y)
        self.DeclareVectorOutputPort("ydot", task.p, self._calc_ydot)

    def _eval(self, context):
        x = self._state.Eval(context)
        self._plant.SetPositionsAndVelocities(self._ctx, x)
        y, J, _ = self._task.Eval(self._plant, self._ctx)
        return y, J @ x[self._nq :]

    def _calc_y(self, context, output):
        output.SetFromVector(self._eval(context)[0])

    def _calc_ydot(self, context, output):
        output.SetFromVector(self._eval(context)[1])


def check_task_plant(task: TaskSpace, plant, what: str = "the controller") -> None:
    """Raises ``ValueError`` unless ``task`` can be evaluated on ``plant``: it was built on this
    very plant (not a copy, not another model), and one evaluation at the plant's default
    context gives y (p,), J (p, nv) and J̇v (p,). Called when a controller is built, so a
    mismatch is reported there, not as a shape error at the first evaluation."""
    name = type(task).__name__
    if task.plant is not None and task.plant is not plant:
        raise ValueError(
            f"the task space {name} was built on another MultibodyPlant than the one {what} "
            f"uses; build it on that plant, e.g. {name}(plant)"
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
