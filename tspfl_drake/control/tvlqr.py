"""Time-varying LQR along a plan: Drake's ``FiniteHorizonLinearQuadraticRegulator``.

A plan through passive joints is fragile: with a 5 % link-mass error, fixed-gain task-space and
joint-space PD trackers can end it far from upright (``benchmarks/bench_robustness.py``; see
docs/results.md). The time-varying LQR linearizes the plant along the plan's own nominal
trajectory x0(t), u0(t) and integrates the Riccati equation backward from a final cost Qf, so its
gain K(t) knows how each passive joint responds to the actuators at every instant of the motion:

    u(t) = u0(t) - K(t) (x - x0(t)) - k0(t),

with angle errors wrapped to [-π, π). :func:`plan_tvlqr` does the design on the controller's
model (Drake's autodiff linearization of the MultibodyPlant, its Riccati integrator);
:class:`TvlqrController` is the LeafSystem that applies it in a diagram (``mode="tvlqr"`` in
:func:`~tspfl_drake.execution.plan_tracking.build_plan_tracking`). The nominal x0(t) is a cubic
Hermite through Drake's dense re-simulation of the plan
(:func:`~tspfl_drake.planning.reference.plan_reference`) with the plant's own time derivatives
at the samples, u0(t) the plan's held torques. The default final cost is the upright LQR's
cost-to-go S (:func:`~tspfl_drake.control.balance.upright_lqr`), so the gains near the end
already steer toward the balance controller that takes over.

:func:`design_tvlqr` takes any nominal x0(t), u0(t);
:func:`~tspfl_drake.execution.catch.bridged_tvlqr` designs along a plan whose tail
:func:`~tspfl_drake.planning.bridge.bridge_to_upright` re-optimized into the upright
equilibrium at rest, so that the upright LQR can take over exactly there (how a plan through
passive joints is caught).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.controllers import (
    FiniteHorizonLinearQuadraticRegulator,
    FiniteHorizonLinearQuadraticRegulatorOptions,
    FiniteHorizonLinearQuadraticRegulatorResult,
)
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control.balance import revolute_positions, upright_lqr, wrapped_error
from tspfl_drake.control.scalars import value_of, values_of
from tspfl_drake.errors import NonFiniteStateError
from tspfl_drake.robots.actuation import require_actuators


@dataclass
class PlanTvlqr:
    """A time-varying LQR design along a plan.

    Attributes:
      result: Drake's result (``K``, ``S``, ``k0``, ``x0``, ``u0`` trajectories).
      Q, R, Qf: the running state and input weights and the final cost.
      t0, tf: the horizon (the plan's start and end).
      wall_s: time the Riccati integration took.
      angles: position indices of the revolute joints, whose errors are wrapped (None: all).
    """

    result: FiniteHorizonLinearQuadraticRegulatorResult
    Q: np.ndarray
    R: np.ndarray
    Qf: np.ndarray
    t0: float
    tf: float
    wall_s: float
    angles: np.ndarray | None = None

    def gain(self, t: float) -> np.ndarray:
        """K(t), held at the horizon's ends outside [t0, tf]."""
        return self.result.K.value(min(max(t, self.t0), self.tf))


#: Smallest eigenvalue of the final cost, relative to its largest (see :func:`_floored`).
QF_EIGENVALUE_FLOOR = 1e-7


def _floored(S: np.ndarray) -> np.ndarray:
    """S with its eigenvalues raised to at least QF_EIGENVALUE_FLOOR times the largest.

    The square-root Riccati method needs a strictly positive definite Qf, and Drake's test
    refuses an S whose smallest eigenvalue is tiny next to its largest, as the upright S of a
    chain with passive joints can be. Raising the few tiny eigenvalues only makes the final cost
    stiffer along those directions. S is returned unchanged where no eigenvalue is below the
    floor.
    """
    w, V = np.linalg.eigh(S)
    low = QF_EIGENVALUE_FLOOR * max(float(w[-1]), 0.0)
    if w[0] >= low:
        return S
    out = (V * np.maximum(w, low)) @ V.T
    return 0.5 * (out + out.T)


def _weights(model, q_weight, v_weight, r_weight, final_cost):
    require_actuators(model)
    for name, w in (("q_weight", q_weight), ("v_weight", v_weight), ("r_weight", r_weight)):
        if not (w > 0 and math.isfinite(w)):
            raise ValueError(f"{name} must be positive and finite, got {w!r}")
    if final_cost not in ("upright", "running"):
        raise ValueError(f"final_cost must be 'upright' or 'running', got {final_cost!r}")
    n, nu = model.num_positions(), model.num_actuators()
    Q = np.diag(np.r_[np.full(n, q_weight), np.full(n, v_weight)])
    R = r_weight * np.eye(nu)
    if final_cost == "upright":
        S = upright_lqr(model, q_weight=q_weight, v_weight=v_weight, r_weight=r_weight).S
        Qf = _floored(0.5 * (S + S.T))  # symmetric to round-off, as Drake's check requires
    else:
        Qf = Q.copy()
    return Q, R, Qf


def design_tvlqr(
    model,
    x0: PiecewisePolynomial,
    u0: PiecewisePolynomial,
    *,
    q_weight: float = 10.0,
    v_weight: float = 1.0,
    r_weight: float = 1.0,
    final_cost: str = "upright",
    riccati_accuracy: float = 1e-2,
) -> PlanTvlqr:
    """Time-varying LQR along the nominal ``x0(t)``, ``u0(t)`` (Drake's Riccati integration in
    its square-root form, which stays finite on the long, nearly uncontrollable stretches of
    passive-joint motions where the plain form's step size collapses).

    Args:
      model: the controller's (continuous, finalized) plant.
      q_weight, v_weight, r_weight: Q = diag(q_weight on angles, v_weight on rates),
        R = r_weight I.
      final_cost: ``"upright"`` (Qf = the upright LQR's S with the same weights) or
        ``"running"`` (Qf = Q).
      riccati_accuracy: target accuracy of Drake's error-controlled RK3 on the Riccati
        equation. Looser than Drake's default (1e-4): the Riccati integration is the cost of
        the design and grows as the accuracy tightens, while the gains only have to stabilize
        the motion, not be exact; the catches of the tests and benchmarks use this default.
    Raises:
      ValueError: for non-positive weights or accuracy, or an unknown ``final_cost``;
      NoActuatorsError: if the model has no actuators.
    """
    if not (riccati_accuracy > 0 and math.isfinite(riccati_accuracy)):
        raise ValueError(f"riccati_accuracy must be positive, got {riccati_accuracy!r}")
    Q, R, Qf = _weights(model, q_weight, v_weight, r_weight, final_cost)
    if (x0.rows(), u0.rows()) != (model.num_multibody_states(), model.num_actuators()):
        raise ValueError(
            f"nominal has {x0.rows()} states and {u0.rows()} inputs, the model "
            f"{model.num_multibody_states()} and {model.num_actuators()}"
        )
    options = FiniteHorizonLinearQuadraticRegulatorOptions()
    options.x0 = x0
    options.u0 = u0
    options.Qf = Qf
    options.use_square_root_method = True
    options.simulator_config = SimulatorConfig(
        integration_scheme="runge_kutta3", accuracy=riccati_accuracy, max_step_size=0.1
    )
    options.input_port_index = model.get_actuation_input_port().get_index()
    t0, tf = float(x0.start_time()), float(x0.end_time())
    start = time.perf_counter()
    result = FiniteHorizonLinearQuadraticRegulator(
        model, model.CreateDefaultContext(), t0, tf, Q, R, options
    )
    wall = time.perf_counter() - start
    return PlanTvlqr(result, Q, R, Qf, t0, tf, wall, angles=revolute_positions(model))


def plan_tvlqr(model, reference, **weights) -> PlanTvlqr:
    """:func:`design_tvlqr` along ``reference``
    (a :class:`~tspfl_drake.planning.reference.PlanReference`): x0 a cubic Hermite through its
    states with the plant's own ẋ, u0 the plan's held torques. ``weights``: the keyword
    arguments of :func:`design_tvlqr`."""
    require_actuators(model)
    if reference.x.shape[1] != model.num_multibody_states():
        raise ValueError(
            f"the reference has {reference.x.shape[1]} states, the model "
            f"{model.num_multibody_states()}: it is not this model's plan"
        )
    x0 = reference.state_trajectory(model)
    return design_tvlqr(model, x0, reference.u_trajectory(), **weights)


@TemplateSystem.define("TvlqrController_", T_list=(float, AutoDiffXd))
def TvlqrController_(T):
    class Impl(LeafSystem_[T]):
        """u = u0(t) − K(t) (x − x0(t)) − k0(t) from a :class:`PlanTvlqr`; angle errors wrapped.

        Input ``state`` [q, v]; output ``actuation`` (not clamped: the diagram saturates it).
        Outside [t0, tf] the design is held at its ends (u0, x0, K of the final instant).
        Raises :class:`~tspfl_drake.errors.NonFiniteStateError` on a non-finite state instead
        of producing a NaN torque.

        Templated over double and AutoDiffXd (``TvlqrController_[T]``): the law is affine in
        the state; the nominal is evaluated at the value of the time (the linearizations Drake
        takes differentiate with respect to state and input). No Expression form: the gain
        trajectories are evaluated at a numeric time.
        """

        def _construct(self, design: PlanTvlqr, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self._d = design
            r = design.result
            self._n = r.x0.rows() // 2
            self._angles = self._n if design.angles is None else np.asarray(design.angles, int)
            self.DeclareVectorInputPort("state", 2 * self._n)
            self.DeclareVectorOutputPort("actuation", r.u0.rows(), self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._d, converter=converter)

        def _calc(self, context, output):
            x = self.get_input_port().Eval(context)
            xv = values_of(x)
            if not np.all(np.isfinite(xv)):
                bad = np.flatnonzero(~np.isfinite(xv)).tolist()
                raise NonFiniteStateError(f"state has non-finite entries at indices {bad}: {xv}")
            d, r = self._d, self._d.result
            t = min(max(value_of(context.get_time()), d.t0), d.tf)
            e = wrapped_error(x, r.x0.value(t).ravel(), self._angles)
            output.SetFromVector(r.u0.value(t).ravel() - r.K.value(t) @ e - r.k0.value(t).ravel())

    return Impl


TvlqrController = TvlqrController_[None]
