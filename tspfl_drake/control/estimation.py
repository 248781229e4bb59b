"""State estimation from a noisy measured state: an extended Kalman filter on the kernel.

A chain with passive joints is balanced, and swung up through its last second, with large
gains: PAPAP's upright LQR has gains up to 1.7e3 N m per rad/s, so the measurement noise of the
robustness cases (σ_q 1e-3 rad, σ_v 1e-2 rad/s) alone demands torques of 13-20 N m standard
deviation from a 2 N m actuator, and no replanning can hold it. :class:`ExtendedKalmanFilter`
gives the controllers an estimate instead of the raw measurement: every ``period`` seconds it

- predicts with the controller's model: between corrections the estimate is a continuous
  state that Drake's integrator moves with the model's dynamics (the kernel's forward
  dynamics) under the torque the actuators apply (the ``actuation`` input), so x⁻ is the
  model's flow under the live torque; P⁻ = A P A' + W, A the flow's Jacobian from the last
  correction under the period's mean torque (one batched kernel call,
  :func:`~tspfl_drake.control.tvlqr.sampled_transitions`, proven equal to Drake's Simulator
  and its finite differences in tests/test_tvlqr.py);
- corrects with the measurement y (the full state, noise covariance V):
  G = P⁻ (P⁻ + V)⁻¹, x̂ = x⁻ + G (y − x⁻), P = (I − G) P⁻ (I − G)' + G V G'.

W is a white acceleration disturbance of ``accel_std`` rad/s² on every rate (model error:
a mass error of 10 % is an acceleration error of about 1 rad/s² mid-swing), V the sensor's
noise. Drake's own estimators (``LuenbergerObserver``, ``SteadyStateKalmanFilter``) hold one
gain for one linearization; a swing-up crosses the whole state space, so the gain here is
re-computed along the estimate. Started at the first measurement (an initialization event);
if the model's flow from the estimate is not finite, the filter restarts there from the
measurement and counts the restart (``restarts`` output); if the flow is not finite from that
measurement either, it raises ``TvlqrDesignError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from tspfl_drake.control.scalars import check_finite
from tspfl_drake.control.tvlqr import (
    SAMPLE_MAX_STEP,
    SAMPLE_SUBSTEPS,
    sampled_transitions,
    without_position_limits,
)
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import TvlqrDesignError
from tspfl_drake.values import is_real_number


@dataclass(frozen=True)
class EstimatorSettings:
    """The extended Kalman filter's settings.

    Attributes:
      period: seconds between corrections (the sensor's period; 5 ms is the noise's 200 Hz).
      accel_std: process noise, a white acceleration disturbance on every rate (rad/s²). The
        default 0.3 lets PAPAP's upright LQR balance under the noise (at 1.0 it falls; at 0.01,
        which trusts the model most, it stays closest to upright: tests/test_estimation.py).
      q_std, v_std: the measurement noise the filter assumes on every angle (rad) and rate
        (rad/s); the defaults are :class:`~tspfl_drake.execution.sensing.StateNoise`'s.
    """

    period: float = 0.005
    accel_std: float = 0.3
    q_std: float = 1e-3
    v_std: float = 1e-2

    def validate(self) -> EstimatorSettings:
        """Returns self; ValueError naming the first setting that is not a finite positive
        number."""
        for name in ("period", "accel_std", "q_std", "v_std"):
            value = getattr(self, name)
            if not (is_real_number(value) and math.isfinite(value) and value > 0):
                raise ValueError(
                    f"EstimatorSettings.{name} must be a finite positive number, got {value!r}"
                )
        return self


class ExtendedKalmanFilter(LeafSystem):
    """The estimator of the module docstring, for ``model`` (a planar chain the kernel reads).

    Input ports: ``measured_state`` (the noisy full state), ``actuation`` (the torques applied,
    after the effort limits). Output ports: ``estimated_state``; ``restarts`` (how often the
    filter restarted from the measurement). The estimate depends on the filter's continuous
    state only (no direct feedthrough), so the controllers may read it and drive ``actuation``
    without an algebraic loop.

    The estimate moves with the model under the torque actually applied (a continuous state,
    integrated with the plant), so a controller that changes its torque the moment the estimate
    is corrected (PAPAP's balance gains are 1e3) is predicted with the torque it applies; the
    covariance's Jacobian uses the period's mean torque (the filter integrates ``actuation``).

    Raises:
      NotPlanarChainError: the kernel cannot read ``model``.
      NonFiniteStateError (from the simulation): the measured state or the actuation input has
        NaN or inf entries.
      TvlqrDesignError (from the simulation): the model's flow is not finite even from the
        measured state.
    """

    def __init__(self, model, settings: EstimatorSettings | None = None):
        super().__init__()
        s = (settings or EstimatorSettings()).validate()
        self._settings = s
        # The continuous plant does not enforce joint limits, so neither does the model's flow.
        self._kernel = without_position_limits(PlanarChainKernel.from_plant(model))
        n = model.num_positions()
        nx, nu = 2 * n, model.num_actuators()
        self._nx, self._nu = nx, nu
        self._substeps = max(SAMPLE_SUBSTEPS, math.ceil(s.period / SAMPLE_MAX_STEP - 1e-9))
        self._V = np.diag(np.r_[np.full(n, s.q_std**2), np.full(n, s.v_std**2)])
        self._y = self.DeclareVectorInputPort("measured_state", nx)
        self._u = self.DeclareVectorInputPort("actuation", nu)
        # Continuous: [x̂ (moved by the model under the applied torque), ∫ u dt since the last
        # correction]. Discrete: [x̂ at the last correction, P (row-major), its time, restarts].
        self.DeclareContinuousState(nx + nu)
        self._index = self.DeclareDiscreteState(nx + nx * nx + 3)  # ... + restarted flag
        self.DeclareVectorOutputPort(  # the continuous state only: no direct feedthrough
            "estimated_state",
            nx,
            self._calc_estimate,
            prerequisites_of_calc={self.xc_ticket()},
        )
        self.DeclareVectorOutputPort(
            "restarts",
            1,
            self._calc_restarts,
            prerequisites_of_calc={self.discrete_state_ticket(self._index)},
        )
        # Unrestricted updates: a correction changes the continuous estimate and resets the
        # torque's integral.
        self.DeclareInitializationUnrestrictedUpdateEvent(self._start)
        self.DeclarePeriodicUnrestrictedUpdateEvent(s.period, 0.0, self._update)

    @property
    def settings(self) -> EstimatorSettings:
        return self._settings

    def DoCalcTimeDerivatives(self, context, derivatives):
        z = context.get_continuous_state_vector().CopyToVector()
        n = self._nx // 2
        u = np.asarray(self._u.Eval(context), dtype=float)
        check_finite(u, "actuation input")
        vdot = self._kernel.forward_dynamics(z[None, :n], z[None, n : 2 * n], u[None])[0]
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([z[n : 2 * n], vdot, u]))

    def _process_noise(self, h: float) -> np.ndarray:
        """W over h s: a white acceleration of std accel_std, held over the period, acting on
        every rate (and, integrated, on its angle)."""
        n = self._nx // 2
        g = np.r_[np.full(n, 0.5 * h * h), np.full(n, h)] * self._settings.accel_std
        return np.outer(g, g) * np.kron(np.ones((2, 2)), np.eye(n))

    def _measured(self, context) -> np.ndarray:
        y = np.asarray(self._y.Eval(context), dtype=float)
        check_finite(y, "measured state")
        return y

    def _unpack(self, context):
        nx, z = self._nx, context.get_discrete_state(self._index).value()
        return z[:nx], z[nx : nx + nx * nx].reshape(nx, nx), z[-3], z[-2], z[-1] > 0

    def _start(self, context, state):
        self._write(context, state, self._measured(context), self._V, 0.0, restarted=True)

    def _update(self, context, state):
        x_last, P, t_last, restarts, restarted = self._unpack(context)
        elapsed = context.get_time() - t_last
        if elapsed <= 1e-12:  # the periodic event at the initialization's instant
            return
        y = self._measured(context)
        z = context.get_continuous_state_vector().CopyToVector()
        # The torque's integral is finite: every derivative evaluation checked the torque.
        xp, u_mean = z[: self._nx], z[self._nx :] / elapsed
        A = self._jacobian(x_last, u_mean, elapsed) if np.all(np.isfinite(xp)) else None
        if A is None:  # the estimate left the model's flow: start again from y
            if restarted:  # ... which it did from the last measurement already
                raise TvlqrDesignError(
                    f"ExtendedKalmanFilter: the model's flow from the measured state "
                    f"{x_last.tolist()} at t = {t_last:.6g} s is not finite over "
                    f"{elapsed:g} s"
                )
            self._write(context, state, y, self._V, restarts + 1, restarted=True)
            return
        Pp = A @ P @ A.T + self._process_noise(elapsed)
        G = np.linalg.solve((Pp + self._V).T, Pp.T).T  # Pp (Pp + V)^-1
        IG = np.eye(self._nx) - G
        P = IG @ Pp @ IG.T + G @ self._V @ G.T  # Joseph form: stays symmetric positive
        self._write(context, state, xp + G @ (y - xp), 0.5 * (P + P.T), restarts)

    def _jacobian(self, x, u, h):
        """∂Φ/∂x of the model's flow over h s from x under u held, or None if that flow is not
        finite."""
        try:
            return sampled_transitions(self._kernel, x[None], u[None], h, self._substeps)[1][0]
        except TvlqrDesignError:
            return None

    def _write(self, context, state, x, P, restarts, *, restarted=False):
        state.get_mutable_discrete_state(self._index).SetFromVector(
            np.concatenate([x, P.ravel(), [context.get_time(), restarts, float(restarted)]])
        )
        state.get_mutable_continuous_state().SetFromVector(np.r_[x, np.zeros(self._nu)])

    def _calc_estimate(self, context, output: BasicVector):
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector()[: self._nx])

    def _calc_restarts(self, context, output: BasicVector):
        output.SetFromVector([self._unpack(context)[3]])
