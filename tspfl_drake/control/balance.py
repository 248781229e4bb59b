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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.controllers import LinearQuadraticRegulator
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.primitives import Linearize

from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.robots.actuation import require_actuators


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


def upright_state(plant) -> np.ndarray:
    """x* of a planar chain whose zero angles hang down: base joint at π, others 0, at rest."""
    x = np.zeros(plant.num_multibody_states())
    x[0] = math.pi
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
    )


def wrapped_error(x: np.ndarray, x_star: np.ndarray, n: int) -> np.ndarray:
    """x − x* with the n angle errors wrapped to [-π, π)."""
    e = np.asarray(x, float) - x_star
    e[:n] = (e[:n] + math.pi) % (2 * math.pi) - math.pi
    return e


class BalanceController(LeafSystem):
    """u = clamp(−K wrap(x − x*), ±effort limit): LQR balance at the upright pose.

    .. pydrake_system::

        name: BalanceController
        input_ports:
        - state
        output_ports:
        - actuation
    """

    def __init__(self, lqr: UprightLqr):
        super().__init__()
        self._lqr = lqr
        self._n = lqr.x_star.size // 2
        self._state = self.DeclareVectorInputPort("state", lqr.x_star.size)
        self.DeclareVectorOutputPort("actuation", lqr.K.shape[0], self._calc)

    def _calc(self, context, output):
        e = wrapped_error(self._state.Eval(context), self._lqr.x_star, self._n)
        lim = self._lqr.effort_limits
        output.SetFromVector(np.clip(-self._lqr.K @ e, -lim, lim))


class TimeSwitch(LeafSystem):
    """Passes ``before`` until ``t_switch`` (s), then ``after``: plan tracking, then balance.

    .. pydrake_system::

        name: TimeSwitch
        input_ports:
        - before
        - after
        output_ports:
        - output
    """

    def __init__(self, size: int, t_switch: float):
        super().__init__()
        self._t = float(t_switch)
        self._before = self.DeclareVectorInputPort("before", size)
        self._after = self.DeclareVectorInputPort("after", size)
        self.DeclareVectorOutputPort("output", BasicVector(size), self._calc)

    @property
    def t_switch(self) -> float:
        return self._t

    def _calc(self, context, output):
        port = self._before if context.get_time() < self._t else self._after
        output.SetFromVector(port.Eval(context))


def com_angle_error(plant, xs: np.ndarray) -> np.ndarray:
    """Wrapped COM angle from upright (rad) for each state row (ComAngleLength's y[0])."""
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
