"""State estimation from a noisy measured state: an extended Kalman filter on the kernel.

A chain with passive joints is balanced, and swung up through its last second, with large
gains: PAPAP's upright LQR has gains up to 1.7e3 N m per rad/s, so the measurement noise of the
robustness cases (σ_q 1e-3 rad, σ_v 1e-2 rad/s) alone demands torques of 13-20 N m standard
deviation from a 2 N m actuator, and no replanning can hold it. :class:`ExtendedKalmanFilter`
gives the controllers an estimate instead of the raw measurement: every ``period`` seconds it

- predicts with the controller's model: the estimate's flow over the period under the torque
  the actuators applied (the ``actuation`` input, held), and its Jacobian A (one batched kernel
  call, :func:`~tspfl_drake.control.tvlqr.sampled_transitions`, proven equal to Drake's
  Simulator and its finite differences in tests/test_tvlqr.py): x⁻ = Φ(x̂, u),
  P⁻ = A P A' + W;
- corrects with the measurement y (the full state, noise covariance V):
  G = P⁻ (P⁻ + V)⁻¹, x̂ = x⁻ + G (y − x⁻), P = (I − G) P⁻ (I − G)' + G V G'.

W is a white acceleration disturbance of ``accel_std`` rad/s² on every rate (model error:
a mass error of 10 % is an acceleration error of about 1 rad/s² mid-swing), V the sensor's
noise. Drake's own estimators (``LuenbergerObserver``, ``SteadyStateKalmanFilter``) hold one
gain for one linearization; a swing-up crosses the whole state space, so the gain here is
re-computed along the estimate. Started at the first measurement (an initialization event);
if the model's flow from the estimate is not finite, the filter restarts there from the
measurement and counts the restart (``restarts`` output).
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
        (rad/s); the defaults are :class:`~tspfl_drake.execution.plan_tracking.StateNoise`'s.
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
    filter restarted from the measurement). The estimate depends on the filter's state and the
    time only (no direct feedthrough), so the controllers may read it and drive ``actuation``
    without an algebraic loop.

    The prediction over a period uses the mean torque applied over it (the filter integrates
    ``actuation``): a controller's torque changes the moment the estimate is corrected, so the
    torque read at a correction is not the one the next period will apply (with PAPAP's
    balance gains of 1e3 the difference is up to 1 N m). Between corrections the estimate
    moves along the model's flow from the last correction under the torque read then, so the
    controllers see the present state, not one held for up to a period.

    Raises:
      NotPlanarChainError: the kernel cannot read ``model``.
      NonFiniteStateError (from the simulation): the measured state has NaN or inf entries.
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
        h = s.period
        # A white acceleration of std accel_std over each period: its effect on q and v.
        g = np.r_[np.full(n, 0.5 * h * h), np.full(n, h)] * s.accel_std
        self._W = np.outer(g, g) * np.kron(np.ones((2, 2)), np.eye(n))
        self._V = np.diag(np.r_[np.full(n, s.q_std**2), np.full(n, s.v_std**2)])
        self._y = self.DeclareVectorInputPort("measured_state", nx)
        self._u = self.DeclareVectorInputPort("actuation", nu)
        self.DeclareContinuousState(nu)  # ∫ u dt
        # [x̂ at the last correction, the flow from it one period on (under the torque read
        #  then), P (row-major), ∫ u dt at the correction, its time, restarts]
        self._index = self.DeclareDiscreteState(2 * nx + nx * nx + nu + 2)
        ticket = {self.time_ticket(), self.discrete_state_ticket(self._index)}
        self.DeclareVectorOutputPort(
            "estimated_state", nx, self._calc_estimate, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "restarts", 1, self._calc_restarts, prerequisites_of_calc=ticket
        )
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)

    @property
    def settings(self) -> EstimatorSettings:
        return self._settings

    def DoCalcTimeDerivatives(self, context, derivatives):
        derivatives.get_mutable_vector().SetFromVector(self._u.Eval(context))

    def _measured(self, context) -> np.ndarray:
        y = np.asarray(self._y.Eval(context), dtype=float)
        check_finite(y, "measured state")
        return y

    def _unpack(self, context):
        nx, nu, z = self._nx, self._nu, context.get_discrete_state(self._index).value()
        m = 2 * nx + nx * nx
        return z[:nx], z[nx : 2 * nx], z[2 * nx : m].reshape(nx, nx), z[m : m + nu], z[-2], z[-1]

    def _start(self, context, discrete_state):
        self._store(context, discrete_state, self._measured(context), self._V, 0.0)

    def _update(self, context, discrete_state):
        x, _, P, integral, t_last, restarts = self._unpack(context)
        elapsed = context.get_time() - t_last
        if elapsed < 0.5 * self._settings.period:
            return  # the periodic event at the initialization's instant
        y = self._measured(context)
        done = np.asarray(context.get_continuous_state_vector().CopyToVector())
        u_mean = (done - integral) / elapsed
        try:
            phi, A, _ = sampled_transitions(
                self._kernel, x[None], u_mean[None], elapsed, self._substeps
            )
        except TvlqrDesignError:  # the estimate left the model's flow: start again from y
            self._store(context, discrete_state, y, self._V, restarts + 1)
            return
        xp, A = phi[0], A[0]
        Pp = A @ P @ A.T + self._W
        G = np.linalg.solve((Pp + self._V).T, Pp.T).T  # Pp (Pp + V)^-1
        IG = np.eye(self._nx) - G
        P = IG @ Pp @ IG.T + G @ self._V @ G.T  # Joseph form: stays symmetric positive
        self._store(context, discrete_state, xp + G @ (y - xp), 0.5 * (P + P.T), restarts)

    def _store(self, context, discrete_state, x, P, restarts):
        """Stores the corrected x and P, and the flow from x over the next period under the
        torque read now (what the estimate moves along until the next correction)."""
        u = np.asarray(self._u.Eval(context), dtype=float)
        n = self._nx // 2
        q1, v1, ok = self._kernel.integrate(
            x[None, :n], x[None, n:], u[None], self._settings.period, self._substeps
        )
        ahead = np.r_[q1[0], v1[0]] if ok[0] else x  # not finite: held (restarts next)
        integral = context.get_continuous_state_vector().CopyToVector()
        discrete_state.get_mutable_vector(self._index).SetFromVector(
            np.concatenate([x, ahead, P.ravel(), integral, [context.get_time(), restarts]])
        )

    def _calc_estimate(self, context, output: BasicVector):
        x, ahead, _, _, t_last, _ = self._unpack(context)
        s = min(max((context.get_time() - t_last) / self._settings.period, 0.0), 1.0)
        output.SetFromVector(x + s * (ahead - x))

    def _calc_restarts(self, context, output: BasicVector):
        output.SetFromVector([self._unpack(context)[-1]])
