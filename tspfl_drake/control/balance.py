"""Catch and balance at the top: LQR on the plant linearized at the upright straight pose.

The planner stops as soon as the COM enters the goal region, still moving. To keep the chain
up, a diagram switches (:class:`TimeSwitch`) from plan tracking to :class:`BalanceController`,
whose gain comes from Drake's ``LinearQuadraticRegulator`` on the MultibodyPlant itself
(linearized at q* = (π, 0, …, 0), v* = 0, u* = 0: with the pendula's zero angles hanging down,
the base joint is at π when upright). The controller wraps every angle error to [-π, π), so any
upright multiple of 2π is caught, and clamps its torque to the actuators' effort limits.

Passive joints make the linearization underactuated: :func:`upright_lqr` reports the dimension
of its controllable subspace (:func:`controllability_rank`, a staircase iteration) so a user
sees before simulating whether LQR can stabilize the pattern at all.

:class:`BalanceController` and :class:`TimeSwitch` are templated over double and AutoDiffXd
(``BalanceController_[T]``, ``TimeSwitch_[T]``), so a closed loop holding them can be
linearized. Their branches (the angle wrap, the torque clamp, the switching time) are taken on
the values; a clamped torque has zero derivative. They have no symbolic form.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.controllers import LinearQuadraticRegulator
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.primitives import Linearize
from pydrake.systems.scalar_conversion import TemplateSystem

from tspfl_drake.control.scalars import check_finite, default_instantiation, value_of
from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.robots.actuation import require_actuators
from tspfl_drake.robots.chain import REVOLUTE, read_planar_chain

#: This module, for TemplateSystem.define: without it pydrake looks the module up through
#: inspect.stack(), which took most of the package's import time.
_MODULE = sys.modules[__name__]


@dataclass
class UprightLqr:
    """The balance design at the upright straight pose.

    Attributes:
      K: LQR gain (nu, 2n): u = −K (x − x*).
      S: cost-to-go matrix of the LQR.
      x_star: the upright state.
      A, B: the linearization (continuous time).
      controllability_rank: dimension of the controllable subspace
        (:func:`controllability_rank`); 2n means controllable.
      controllable: ``controllability_rank == 2n``.
      closed_loop_poles: eigenvalues of A − BK (all real parts < 0 when controllable).
      effort_limits: the actuators' limits the controller clamps to.
      angles: position indices of the revolute joints, whose errors are wrapped (None: all).
    """

    K: np.ndarray
    S: np.ndarray
    x_star: np.ndarray
    A: np.ndarray
    B: np.ndarray
    controllability_rank: int
    controllable: bool
    closed_loop_poles: np.ndarray
    effort_limits: np.ndarray
    angles: np.ndarray | None = None


def upright_state(plant) -> np.ndarray:
    """x* of a planar chain whose zero configuration hangs straight down: the first revolute
    joint (the pendulum's base; after a cart's slider on a cart-pole) at π, every other
    coordinate 0, at rest."""
    x = np.zeros(plant.num_multibody_states())
    x[int(np.flatnonzero(read_planar_chain(plant).joint_type == REVOLUTE)[0])] = math.pi
    return x


def controllability_rank(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> int:
    """Dimension of the controllable subspace of ẋ = A x + B u.

    Staircase iteration on an orthonormal basis Q: start from range(B), add the part of A Q
    orthogonal to Q (singular values above ``tol`` times ‖A‖, or ‖B‖ for range(B)) until nothing
    new appears. Each step multiplies by A once, so nothing grows like the powers in the Krylov
    matrix [B, AB, ..., A^(N-1) B] (Drake's ControllabilityMatrix), which is numerically useless
    for long chains: its columns span so many orders of magnitude that its numerical rank falls
    short of the controllable dimension even where the PBH test (σ_min [λI - A, B] bounded away
    from 0 at every eigenvalue λ) shows the pair controllable.
    """
    A = np.asarray(A, dtype=float)
    N = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(N, -1)

    def new_directions(Z, scale):
        if Z.size == 0 or scale == 0.0:
            return np.zeros((N, 0))
        U, sv, _ = np.linalg.svd(Z, full_matrices=False)
        return U[:, : int(np.sum(sv > tol * scale))]

    Q = new_directions(B, np.linalg.norm(B, 2) if B.size else 0.0)
    scale_a = float(np.linalg.norm(A, 2))
    while 0 < Q.shape[1] < N:
        Z = A @ Q
        for _ in range(2):  # project twice: Gram-Schmidt loses orthogonality once
            Z = Z - Q @ (Q.T @ Z)
        add = new_directions(Z, scale_a)
        if add.shape[1] == 0:
            break
        Q, _ = np.linalg.qr(np.hstack([Q, add]))
    return int(Q.shape[1])


def upright_lqr(plant, *, q_weight: float = 10.0, v_weight: float = 1.0, r_weight: float = 1.0):
    """LQR at the upright straight pose, from Drake's linearization of the (continuous) plant.

    Args:
      plant: finalized continuous MultibodyPlant of a planar chain.
      q_weight, v_weight: diagonal state weights on angles and rates.
      r_weight: diagonal input weight (per N m²).
    Returns:
      :class:`UprightLqr`. For an uncontrollable linearization K is all zeros and
      ``controllable`` is False (Drake's Riccati solver would fail).
    """
    require_actuators(plant, "the balance LQR")
    n, nu = plant.num_positions(), plant.num_actuators()
    x_star = upright_state(plant)
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, x_star)
    port = plant.get_actuation_input_port()
    port.FixValue(ctx, np.zeros(nu))
    lin = Linearize(
        plant,
        ctx,
        input_port_index=port.get_index(),
        output_port_index=plant.get_state_output_port().get_index(),
    )
    A, B = lin.A(), lin.B()
    rank = controllability_rank(A, B)
    controllable = rank == 2 * n
    Q = np.diag([q_weight] * n + [v_weight] * n)
    R = r_weight * np.eye(nu)
    if controllable:
        K, S = LinearQuadraticRegulator(A, B, Q, R)
    else:
        K, S = np.zeros((nu, 2 * n)), np.zeros((2 * n, 2 * n))
    limits = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    return UprightLqr(
        K=K,
        S=S,
        x_star=x_star,
        A=A,
        B=B,
        controllability_rank=rank,
        controllable=controllable,
        closed_loop_poles=np.linalg.eigvals(A - B @ K),
        effort_limits=limits,
        angles=revolute_positions(plant),
    )


def revolute_positions(plant) -> np.ndarray:
    """Position indices of a planar chain's revolute joints (a cart's slider is not an angle)."""
    return np.flatnonzero(read_planar_chain(plant).joint_type == REVOLUTE)


def wrapped_error(x: np.ndarray, x_star: np.ndarray, angles) -> np.ndarray:
    """x − x* with the angle errors wrapped to [-π, π): ``angles`` is the number n of leading
    angle coordinates, or their indices (a cart's position is not wrapped).

    For an object array (AutoDiffXd) the wrap adds the multiple of 2π chosen on the value, so
    the derivatives are those of x − x*."""
    idx = range(angles) if isinstance(angles, int | np.integer) else [int(i) for i in angles]
    if np.asarray(x).dtype == object:
        e = np.asarray(x) - x_star
        for i in idx:
            ev = value_of(e[i])
            e[i] = e[i] + ((ev + math.pi) % (2 * math.pi) - math.pi - ev)
        return e
    e = np.asarray(x, float) - x_star
    if isinstance(angles, int | np.integer):
        e[:angles] = (e[:angles] + math.pi) % (2 * math.pi) - math.pi
    else:
        e[idx] = (e[idx] + math.pi) % (2 * math.pi) - math.pi
    return e


def _clamp(u: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """u clamped to ±limit; an object array is clamped by value (a clamped entry is constant)."""
    if u.dtype != object:
        return np.clip(u, -limit, limit)
    out = u.copy()
    for i, (ui, li) in enumerate(zip(u, limit, strict=True)):
        if abs(value_of(ui)) > li:
            out[i] = math.copysign(float(li), value_of(ui))
    return out


@TemplateSystem.define("BalanceController_", T_list=(float, AutoDiffXd), scope=_MODULE)
def BalanceController_(T):
    class Impl(LeafSystem_[T]):
        """u = clamp(−K wrap(x − x*), ±effort limit): LQR balance at the upright pose. Raises
        :class:`~tspfl_drake.errors.NonFiniteStateError` on a non-finite state instead of
        producing a NaN (or silently saturated) torque.

        ``BalanceController_[T]`` for double and AutoDiffXd; the wrap and the clamp are taken
        on the values (a clamped torque is constant). No Expression form: the clamp needs a
        value.

        .. pydrake_system::

            name: BalanceController
            input_ports:
            - state
            output_ports:
            - actuation
        """

        def _construct(self, lqr: UprightLqr, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self._lqr = lqr
            n = lqr.x_star.size // 2
            self._n = n if lqr.angles is None else np.asarray(lqr.angles, dtype=int)
            self._state = self.DeclareVectorInputPort("state", lqr.x_star.size)
            self.DeclareVectorOutputPort("actuation", lqr.K.shape[0], self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._lqr, converter=converter)

        def _calc(self, context, output):
            x = self._state.Eval(context)
            check_finite(x)  # a NaN would pass the clamp, an inf saturate
            e = wrapped_error(x, self._lqr.x_star, self._n)
            output.SetFromVector(_clamp(-self._lqr.K @ e, self._lqr.effort_limits))

    return Impl


BalanceController = default_instantiation(BalanceController_)


@TemplateSystem.define("TimeSwitch_", T_list=(float, AutoDiffXd), scope=_MODULE)
def TimeSwitch_(T):
    class Impl(LeafSystem_[T]):
        """Passes ``before`` until ``t_switch`` (s), then ``after``: plan tracking, then balance.

        ``TimeSwitch_[T]`` for double and AutoDiffXd (the switch is taken on the time's value);
        no Expression form: a symbolic time has no value to compare.

        .. pydrake_system::

            name: TimeSwitch
            input_ports:
            - before
            - after
            output_ports:
            - output
        """

        def _construct(self, size: int, t_switch: float, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self._size = int(size)
            self._t = float(t_switch)
            self._before = self.DeclareVectorInputPort("before", self._size)
            self._after = self.DeclareVectorInputPort("after", self._size)
            self.DeclareVectorOutputPort("output", self._size, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._size, other._t, converter=converter)

        @property
        def t_switch(self) -> float:
            return self._t

        def _calc(self, context, output):
            port = self._before if value_of(context.get_time()) < self._t else self._after
            output.SetFromVector(port.Eval(context))

    return Impl


TimeSwitch = default_instantiation(TimeSwitch_)


def com_angle_error(plant, xs: np.ndarray) -> np.ndarray:
    """Wrapped COM angle from upright (rad) for each state row (ComAngleLength's y[0]: the
    pendulum's COM about its first revolute joint)."""
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    out = np.empty(len(xs))
    for i, x in enumerate(xs):
        plant.SetPositionsAndVelocities(ctx, x)
        a = task.EvalY(plant, ctx)[0]
        out[i] = abs((a + math.pi) % (2 * math.pi) - math.pi)
    return out


def hold_time(t: np.ndarray, error: np.ndarray, tol: float = 0.1) -> float:
    """Time from t[0] until ``error`` first exceeds ``tol`` (the whole span if it never does)."""
    bad = np.flatnonzero(np.asarray(error) > tol)
    return float((t[bad[0]] if bad.size else t[-1]) - t[0])
