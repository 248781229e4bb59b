"""A sampled time-varying LQR in a diagram: every ``period`` seconds the torque becomes
u_k − K_k (x − x_k) and is held until the next sample (a zero-order hold, as a digital
controller applies it).

The gains come from a discrete design on the same samples (for a plan:
:func:`tspfl_drake.planning.gains.design_plan_gains` with ``period``), so the law is exactly the
one the design assumed, unlike a continuous TVLQR evaluated at a control rate. Designing one
takes milliseconds; Drake's continuous ``FiniteHorizonLinearQuadraticRegulator``
(:mod:`tspfl_drake.control.tvlqr`) integrates a Riccati equation for seconds to minutes.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from tspfl_drake.control.scalars import check_finite


class SampledTvlqrController(LeafSystem):
    """u(t) = u_k − K_k (x(t_k) − x_k) on [t_k, t_k + period), t_k = k·period.

    Args:
      t: sample times (J+1,), multiples of one period from 0, the last the end (which may
        come sooner than a period after the one before it).
      x_nom: nominal states at ``t`` (J+1, 2n); u: nominal torques (J, nu); K: gains (J, nu,
        2n).
    Input ``state`` [q, v]; output ``actuation`` (its discrete state; not clamped: the diagram
    saturates it). From ``t[-1]`` on, the last torque is held (switch to a balance controller
    there). A non-finite state raises :class:`~tspfl_drake.errors.NonFiniteStateError` instead
    of producing a NaN torque.

    Raises:
      ValueError: shapes that do not fit, non-finite entries, or sample times not one period
        apart.
    """

    def __init__(self, t, x_nom, u, K):
        super().__init__()
        t, x_nom, u, K = (np.asarray(a, float) for a in (t, x_nom, u, K))
        J = len(u)
        if not (
            J >= 1
            and t.shape == (J + 1,)
            and x_nom.ndim == 2
            and x_nom.shape[0] == J + 1
            and u.ndim == 2
            and K.shape == (J, u.shape[1], x_nom.shape[1])
        ):
            raise ValueError(
                f"SampledTvlqrController needs t (J+1,), x_nom (J+1, 2n), u (J, nu), K (J, nu, "
                f"2n); got {t.shape}, {x_nom.shape}, {u.shape}, {K.shape}"
            )
        if not all(np.isfinite(a).all() for a in (t, x_nom, u, K)):
            raise ValueError("SampledTvlqrController: non-finite times, states, torques or gains")
        period = float(t[1] - t[0])
        steps = np.diff(t)
        if not (
            period > 0
            and t[0] == 0.0
            and np.allclose(steps[:-1], period, rtol=0.0, atol=1e-9)
            and 0 < steps[-1] <= period + 1e-9
        ):
            raise ValueError(
                "SampledTvlqrController: the sample times must start at 0 and be one period "
                f"apart (the last step at most one), got steps {steps.min():g}..{steps.max():g} s"
            )
        self._x, self._u, self._K = x_nom, u, K
        self.period = period
        self.DeclareVectorInputPort("state", x_nom.shape[1])
        index = self.DeclareDiscreteState(BasicVector(u[0].copy()))
        self.DeclareStateOutputPort("actuation", index)
        self.DeclareInitializationDiscreteUpdateEvent(self._sample)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._sample)

    def sample_index(self, time: float) -> int:
        """The sample whose torque holds at ``time`` (J: past the end)."""
        j = int(math.floor(time / self.period + 1e-6))
        return min(j, len(self._u))

    def _sample(self, context, discrete_state):
        j = self.sample_index(context.get_time())
        if j >= len(self._u):  # past the end: hold
            return EventStatus.DidNothing()
        x = self.get_input_port().Eval(context)
        check_finite(x)
        u = self._u[j] - self._K[j] @ (x - self._x[j])
        discrete_state.get_mutable_vector().SetFromVector(u)
        return EventStatus.Succeeded()
