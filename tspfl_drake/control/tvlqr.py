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

Before Drake is called, the nominal is checked (finite) and its torques are moved onto the
model's effort limits where they leave them (:func:`_within_effort_limits`): Drake 1.51's design
ends the process with a segmentation fault otherwise (docs/drake_bug_tvlqr.md).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.polynomial import Polynomial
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
from tspfl_drake.control.scalars import check_finite, default_instantiation, value_of
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import TvlqrDesignError
from tspfl_drake.robots.actuation import require_actuators

#: This module, for TemplateSystem.define: without it pydrake looks the module up through
#: inspect.stack(), which took most of the package's import time.
_MODULE = sys.modules[__name__]


@dataclass
class PlanTvlqr:
    """A time-varying LQR design along a plan.

    Attributes:
      result: Drake's result (``K``, ``S``, ``k0``, ``x0``, ``u0`` trajectories).
      Q, R, Qf: the running state and input weights and the final cost.
      t0, tf: the horizon (the plan's start and end).
      wall_s: time the design took (the Riccati integration, or the sampled recursion).
      angles: position indices of the revolute joints, whose errors are wrapped (None: all).
      method: how it was designed (:data:`TVLQR_METHODS`); ``period`` the sampled design's
        period (None for ``"riccati"``).
    """

    result: FiniteHorizonLinearQuadraticRegulatorResult | SampledTvlqrResult
    Q: np.ndarray
    R: np.ndarray
    Qf: np.ndarray
    t0: float
    tf: float
    wall_s: float
    angles: np.ndarray | None = None
    method: str = "riccati"
    period: float | None = None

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


#: Drake integrators :func:`design_tvlqr` may integrate the Riccati equation with: the explicit,
#: error-controlled ones. Drake 1.51's implicit integrators (implicit_euler, radau1, radau3,
#: velocity_implicit_euler) fail an internal check in the design's dense output within 0.1 s
#: (``PiecewisePolynomial::RemoveFinalSegment(): condition '!empty()' failed``, measured on the
#: PAPAA bridge), which pydrake raises as SystemExit: the caller's process ends unless it
#: catches SystemExit. The fixed-step ones ignore the accuracy. The first is the default:
#: Drake's square-root design spends most of its time multiplying the dense output's polynomial
#: pieces (S = P Pᵀ), so its cost grows with the number of steps. RK5 is the fastest over the
#: designs of ``benchmarks/bench_tvlqr.py`` taken together: 0.28-0.98 of RK3's wall time, the
#: gains within 0.3 % of RK3's (docs/results.md, ``bench_tvlqr/design`` and ``.../repeats``).
#: Bogacki-Shampine 3 matched or beat it on the three shorter nominals but took 0.99 and 0.63
#: of RK3's time on the 10-link chain and PAPAP seed 12's bridge (RK5: 0.90 and 0.28).
RICCATI_SCHEMES = ("runge_kutta5", "runge_kutta3", "bogacki_shampine3")

#: Forms of the Riccati equation :func:`design_tvlqr` integrates. ``"square_root"`` (the
#: default) integrates a factor P of S = P Pᵀ: it stays finite on the long, nearly
#: uncontrollable stretches of passive-joint motions, where the plain form's S grows until the
#: integrator's step collapses (PAPAP seed 12's 12.6 s bridge, after 26.5 s of wall time).
#: ``"plain"`` integrates S itself and needs no product of the dense output afterwards: 0.31-0.79
#: of the square-root form's time on the other four designs of ``benchmarks/bench_tvlqr.py``.
#: Not the default for that reason: where it fails it has spent tens of seconds first.
RICCATI_FORMS = ("square_root", "plain")

#: Relative margin inside the effort limits for the ends of sloped torque pieces that reach
#: them (see :func:`_within_effort_limits`): a few ulps, so that interpolating between the ends
#: cannot round past the limit.
EFFORT_LIMIT_MARGIN = 8 * np.finfo(float).eps


def _effort_limits(model) -> np.ndarray:
    """The actuators' effort limits in actuation-port order (the plant clamps to ±limit)."""
    return np.array(
        [model.get_joint_actuator(a).effort_limit() for a in model.GetJointActuatorIndices()]
    )


def _segment_range(c: np.ndarray, h: float) -> tuple[float, float]:
    """Smallest and largest value of the polynomial with coefficients ``c`` (increasing powers,
    local time) on [0, h]."""
    pts = [0.0, h]
    if len(c) > 2:
        d = np.polynomial.polynomial.polyder(c)
        r = np.polynomial.polynomial.polyroots(d)
        pts += [float(z.real) for z in r if abs(z.imag) < 1e-12 and 0.0 < z.real < h]
    v = np.polynomial.polynomial.polyval(np.array(pts), c)
    return float(v.min()), float(v.max())


def _within_effort_limits(model, u0: PiecewisePolynomial) -> PiecewisePolynomial:
    """``u0`` with its torques moved onto the model's effort limits where they leave them.

    Drake's continuous MultibodyPlant clamps the actuation to ±effort_limit, and where an input
    is strictly beyond its limit the clamped value carries no derivative. When every input is
    beyond its limit at one of the instants where Drake's FiniteHorizonLinearQuadraticRegulator
    samples the input matrix B for K(t) (``MakeKTrajectories``), B comes out with no columns and
    the release build's Eigen product reads out of bounds: the process ends with SIGSEGV (PAPAP
    seed 12's bridge ends 2.8e-14 beyond the 2 N m limit on both actuators;
    docs/drake_bug_tvlqr.md). The returned trajectory is the clamp the plant applies anyway, so
    the nominal's dynamics are unchanged (to within the margin below).

    Constant pieces beyond a limit are set to it exactly (the clamp keeps the derivative of a
    torque exactly at the limit). Linear pieces that reach within EFFORT_LIMIT_MARGIN of a limit
    are split where they cross it and held that margin inside it, so that interpolation cannot
    round past it. ``u0`` itself is returned when nothing needs moving (every torque within the
    limits, as the planner's plans and bridges with a torque margin are). Raises
    TvlqrDesignError for a piece of higher degree that leaves the limits.
    """
    limit = _effort_limits(model)
    if not np.any(np.isfinite(limit)):
        return u0
    nu = u0.rows()
    breaks = list(u0.get_segment_times())
    out_breaks, pieces, changed = [breaks[0]], [], False
    for i in range(u0.get_number_of_segments()):
        t0, h = breaks[i], breaks[i + 1] - breaks[i]
        C = [np.array(u0.getPolynomial(i, r, 0).GetCoefficients(), dtype=float) for r in range(nu)]
        for r, c in enumerate(C):
            hi = float(limit[r])
            if len(c) > 2 and np.isfinite(hi):
                lo_v, hi_v = _segment_range(c, h)
                if lo_v < -hi or hi_v > hi:
                    raise TvlqrDesignError(
                        f"u0 input {r} leaves its effort limit ±{hi:g} on "
                        f"[{t0:g}, {breaks[i + 1]:g}] (range [{lo_v:g}, {hi_v:g}], a "
                        f"degree-{len(c) - 1} piece): give a nominal within the limits"
                    )
        # Linear rows that come within the margin of a limit, and where they cross it.
        cuts, touched = [], False
        for r, c in enumerate(C):
            hi = float(limit[r])
            if not np.isfinite(hi):
                continue
            if len(c) == 1 or (len(c) == 2 and c[1] == 0.0):
                touched |= abs(c[0]) > hi
            elif len(c) == 2:
                cap = hi * (1.0 - EFFORT_LIMIT_MARGIN)
                if max(abs(c[0]), abs(c[0] + c[1] * h)) > cap:
                    touched = True
                    cuts += [(s - c[0]) / c[1] for s in (-cap, cap)]
        if not touched:
            pieces.append([c.copy() for c in C])
            out_breaks.append(breaks[i + 1])
            continue
        changed = True
        tol = 1e-9 * h
        inner = sorted(x for x in cuts if tol < x < h - tol)
        local = [0.0]
        for x in inner:
            if x - local[-1] > tol:
                local.append(x)
        local.append(h)
        for a, b in zip(local[:-1], local[1:]):
            row = []
            for r, c in enumerate(C):
                hi = float(limit[r])
                if len(c) == 1 or (len(c) == 2 and c[1] == 0.0):
                    v = c[0] if not np.isfinite(hi) or abs(c[0]) <= hi else math.copysign(hi, c[0])
                    row.append(np.array([v]))
                elif len(c) == 2:
                    va, vb = c[0] + c[1] * a, c[0] + c[1] * b
                    if np.isfinite(hi):
                        cap = hi * (1.0 - EFFORT_LIMIT_MARGIN)
                        va, vb = float(np.clip(va, -cap, cap)), float(np.clip(vb, -cap, cap))
                    row.append(np.array([va, (vb - va) / (b - a)]))
                else:  # within the limits (checked above): re-expanded about the new start
                    row.append(_shifted(c, a))
            pieces.append(row)
            out_breaks.append(t0 + b if b < h else breaks[i + 1])
    if not changed:
        return u0
    mats = [np.array([[Polynomial(c)] for c in row]) for row in pieces]
    return PiecewisePolynomial(mats, out_breaks)


def _shifted(c: np.ndarray, a: float) -> np.ndarray:
    """Coefficients of p(τ + a) for the polynomial p with coefficients ``c``."""
    return np.polynomial.Polynomial(c)(np.polynomial.Polynomial([a, 1.0])).coef


def _check_finite(*named: tuple[str, PiecewisePolynomial]) -> None:
    """TvlqrDesignError if a trajectory of the (name, trajectory) pairs (vector or matrix
    valued) has NaN or inf at its breaks or piece midpoints."""
    for name, p in named:
        b = np.asarray(p.get_segment_times(), dtype=float)
        t = np.r_[b, 0.5 * (b[:-1] + b[1:])]
        if not np.all(np.isfinite(t)):
            raise TvlqrDesignError(f"{name} has non-finite break times")
        ok = np.array([np.all(np.isfinite(p.value(float(ti)))) for ti in t])
        if not np.all(ok):
            raise TvlqrDesignError(f"{name} is not finite at t = {t[~ok][:5].tolist()}")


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


#: How :func:`design_tvlqr` designs: ``"riccati"`` integrates the continuous Riccati equation
#: (Drake's, on its autodiff linearization of the plant); ``"sampled"`` runs the discrete
#: finite-horizon Riccati recursion of the plant sampled every ``period`` seconds, its
#: transition Jacobians from the batched kernel (:func:`sampled_transitions`): on a 14 s PAPAP
#: collocation 0.2 s instead of 12 s, where the continuous design's time goes into its dense
#: output (1173 pieces of S multiplied out), not into the plant. Its gains are those of the
#: sampled problem: their median distance from the continuous design's is 23 % of the gain at
#: a 10 ms period and 12 % at 5 ms on that collocation, halving with the period. Like Drake's
#: continuous design it has the affine term k0 for the nominal's defect (here over a period).
TVLQR_METHODS = ("riccati", "sampled")
#: The sampled design's period (s), its RK4 substeps per period (at least; more for a longer
#: period, so that no step exceeds SAMPLE_MAX_STEP s), and the state and torque offsets of
#: its finite differences (rad, rad/s, N m).
SAMPLE_PERIOD, SAMPLE_SUBSTEPS, SAMPLE_MAX_STEP, SAMPLE_EPS = 0.01, 2, 0.005, 1e-6


@dataclass(frozen=True)
class SampledTvlqrResult:
    """The trajectories of a sampled design, as Drake's
    ``FiniteHorizonLinearQuadraticRegulatorResult`` names them: ``K``, ``S`` and ``k0`` held
    over each period (zero-order holds; at tf and one period beyond: the last K, S = Qf and
    k0 = 0), ``x0`` and ``u0`` the nominal as given (u0 within the effort limits)."""

    x0: PiecewisePolynomial
    u0: PiecewisePolynomial
    K: PiecewisePolynomial
    S: PiecewisePolynomial
    k0: PiecewisePolynomial


def without_position_limits(kernel: PlanarChainKernel) -> PlanarChainKernel:
    """``kernel`` itself if it has no finite joint position limits, else a copy without them
    (the continuous plant does not enforce them)."""
    p = kernel.params
    if not (np.isfinite(p.position_lower).any() or np.isfinite(p.position_upper).any()):
        return kernel
    inf = np.full(kernel.n, np.inf)
    return PlanarChainKernel(
        replace(p, position_lower=-inf, position_upper=inf), kernel.joint_names
    )


def sampled_transitions(kernel, X: np.ndarray, U: np.ndarray, h: float, substeps: int):
    """The plant's flow over ``h`` s from each state X[k] under the held torque U[k] and its
    Jacobians, from one batched kernel call (RK4, ``substeps`` steps; the knot and its shadows
    ± :data:`SAMPLE_EPS` along every state and, inward from the nearer effort limit, along
    every torque; central differences in the state, one-sided in the torque). Returns
    (Φ (N, 2n), A = ∂Φ/∂x (N, 2n, 2n), B = ∂Φ/∂u (N, 2n, m)).

    Joint limits play no part: Drake's continuous plant does not enforce them either, and a
    nominal may touch one between its collocation knots (a re-optimized PAPAP swing-up did,
    within 10 ms of its start). ``kernel`` is used without its position limits.

    Raises:
      TvlqrDesignError: the flow from some X[k] or a shadow is not finite.
    """
    free = without_position_limits(kernel)
    N, n2 = X.shape
    nu, n, eps = U.shape[1], n2 // 2, SAMPLE_EPS
    limit = np.asarray(kernel.params.effort_limit, float)
    inward = np.where(U > 0, -1.0, 1.0)
    rows = 1 + 2 * n2 + nu
    RX = np.repeat(X[:, None], rows, axis=1)
    RX[:, 1 : 1 + n2] += eps * np.eye(n2)
    RX[:, 1 + n2 : 1 + 2 * n2] -= eps * np.eye(n2)
    RU = np.repeat(U[:, None], rows, axis=1)
    RU[:, 1 + 2 * n2 :] += eps * inward[:, :, None] * np.eye(nu)
    RU = np.clip(RU, -limit, limit)
    RX, RU = RX.reshape(-1, n2), RU.reshape(-1, nu)
    q1, v1, ok = free.integrate(RX[:, :n], RX[:, n:], RU, h, substeps)
    E = np.hstack([q1, v1]).reshape(N, rows, n2)
    bad = ~ok.reshape(N, rows).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise TvlqrDesignError(
            f"the plant's flow over {h:g} s from sample {k} (of {N}) of the nominal is not "
            "finite: the sampled design cannot linearize the plant there"
        )
    A = (E[:, 1 : 1 + n2] - E[:, 1 + n2 : 1 + 2 * n2]) / (2 * eps)
    B = (E[:, 1 + 2 * n2 :] - E[:, :1]) / (eps * inward[:, :, None])
    return E[:, 0], np.swapaxes(A, 1, 2), np.swapaxes(B, 1, 2)


def _sampled_design(model, x0, u0, Q, R, Qf, period: float) -> SampledTvlqrResult:
    """The discrete finite-horizon LQR of the plant sampled along the nominal (see
    :data:`TVLQR_METHODS`): δx[k+1] = A_k δx[k] + B_k δu[k] + c_k (c_k the nominal's defect
    over the period), cost Σ period (δx'Q δx + δu'R δu) + δx_N' Qf δx_N, by
    :func:`riccati_recursion`.
    (Drake 1.51's discrete FiniteHorizonLinearQuadraticRegulator on the same matrices, as a
    discrete TrajectoryAffineSystem, agrees on the last steps and then diverges, S reaching
    1e120 on a PAAAA plan, so the recursion is done here; tests/test_tvlqr.py checks it
    against Drake's DiscreteAlgebraicRiccatiEquation in the time-invariant limit.)"""
    kernel = PlanarChainKernel.from_plant(model)
    t0, tf = float(x0.start_time()), float(x0.end_time())
    N = max(1, math.ceil((tf - t0) / period - 1e-9))
    t = np.linspace(t0, tf, N + 1)
    h = (tf - t0) / N
    X = x0.vector_values(t).T
    # The held torque of each period is u0's mean over it, exact for any polynomial pieces
    # (a break of u0 inside a period included), so that the defect below is the nominal's,
    # not that of a torque the controller never applies.
    U = _period_means(u0, t)
    substeps = max(SAMPLE_SUBSTEPS, math.ceil(h / SAMPLE_MAX_STEP - 1e-9))
    Phi, A, B = sampled_transitions(kernel, X[:-1], U, h, substeps)
    # The nominal is not exactly a flow of the sampled plant (a collocation between its
    # collocation points, torques moved onto the limits): its defect over each period drives
    # the affine term k0, without which a PAPAP collocation's gains (up to 4e3) fight the
    # defect and the chain falls (measured on PAPAP seed 1's polished plan, at 2.5-10 ms).
    K, S, k0 = riccati_recursion(A, B, Q * h, R * h, Qf, c=Phi - X[1:])
    for name, values in (("gain K", K), ("affine term k0", k0), ("cost-to-go S", S)):
        bad = ~np.isfinite(values).reshape(len(values), -1).all(axis=1)
        if bad.any():  # a controller with it would command NaN torques
            raise TvlqrDesignError(
                f"the sampled design's {name} is not finite at t = "
                f"{np.round(t[np.flatnonzero(bad)][:5], 3).tolist()}"
            )
    # Held over each period; from tf on (one more period, where the controller holds the
    # design's end): the last gain, S = Qf and no affine term, as Drake's design ends.
    t_ext = np.append(t, tf + h)
    held = PiecewisePolynomial.ZeroOrderHold
    return SampledTvlqrResult(
        x0=x0,
        u0=u0,
        K=held(t_ext, [*K, K[-1], K[-1]]),
        S=held(t_ext, [*S, Qf]),
        k0=held(t_ext, [*k0[:, :, None], np.zeros((k0.shape[1], 1)), np.zeros((k0.shape[1], 1))]),
    )


def _period_means(u0: PiecewisePolynomial, t: np.ndarray) -> np.ndarray:
    """u0's mean over each [t_k, t_{k+1}] (rows), by 3-point Gauss-Legendre quadrature on the
    pieces between the t_k and u0's own breaks: exact for pieces of degree up to 5."""
    breaks = np.asarray(u0.get_segment_times(), float)
    grid = np.union1d(t, breaks[(breaks > t[0]) & (breaks < t[-1])])
    nodes, weights = np.polynomial.legendre.leggauss(3)
    mid, half = 0.5 * (grid[:-1] + grid[1:]), 0.5 * np.diff(grid)
    values = u0.vector_values((mid[:, None] + half[:, None] * nodes).ravel()).T
    pieces = half[:, None] * np.einsum("j,kju->ku", weights, values.reshape(len(mid), 3, -1))
    cumulative = np.vstack([np.zeros((1, pieces.shape[1])), np.cumsum(pieces, axis=0)])
    at_t = cumulative[np.searchsorted(grid, t)]
    return np.diff(at_t, axis=0) / np.diff(t)[:, None]


def riccati_recursion(A, B, Q, R, Qf, c=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The finite-horizon discrete LQR of δx[k+1] = A_k δx[k] + B_k δu[k] + c_k (A (N, nx, nx),
    B (N, nx, nu), the defects c (N, nx), default none), cost Σ δx'Q δx + δu'R δu + δx_N' Qf
    δx_N, backwards from S_N = Qf, s_N = 0 (value δx'S_k δx + 2 s_k'δx + const):

        G = R + B'S'B,  K = G⁻¹ B'S'A,  k0 = G⁻¹ B'(S'c + s'),
        S = Q + A'S'(A − BK),  s = (A − BK)'(S'c + s'),

    so that δu = −K δx − k0. Returns (K (N, nu, nx), S (N + 1, nx, nx), k0 (N, nu)); S is kept
    symmetric."""
    N, nx = A.shape[0], A.shape[1]
    c = np.zeros((N, nx)) if c is None else c
    K = np.empty((N, B.shape[2], nx))
    k0 = np.empty((N, B.shape[2]))
    S = np.empty((N + 1, nx, nx))
    S[N], s = Qf, np.zeros(nx)
    for k in range(N - 1, -1, -1):
        BS = B[k].T @ S[k + 1]
        G = R + BS @ B[k]
        w = S[k + 1] @ c[k] + s
        K[k] = np.linalg.solve(G, BS @ A[k])
        k0[k] = np.linalg.solve(G, B[k].T @ w)
        closed = A[k] - B[k] @ K[k]
        s = closed.T @ w
        Sk = Q + A[k].T @ S[k + 1] @ closed
        S[k] = 0.5 * (Sk + Sk.T)
    return K, S, k0


#: The start of Drake's message when its error-controlled integrator cannot take a step (the
#: plain Riccati form's failure where S grows fast).
STEP_COLLAPSE = "Error control wants to select step smaller than minimum allowed"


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
    riccati_scheme: str = RICCATI_SCHEMES[0],
    riccati_form: str = RICCATI_FORMS[0],
    method: str = TVLQR_METHODS[0],
    period: float = SAMPLE_PERIOD,
) -> PlanTvlqr:
    """Time-varying LQR along the nominal ``x0(t)``, ``u0(t)`` (Drake's Riccati integration, by
    default in its square-root form, which stays finite on the long, nearly uncontrollable
    stretches of passive-joint motions where the plain form's step size collapses).

    Args:
      model: the controller's (continuous, finalized) plant.
      q_weight, v_weight, r_weight: Q = diag(q_weight on angles, v_weight on rates),
        R = r_weight I.
      final_cost: ``"upright"`` (Qf = the upright LQR's S with the same weights) or
        ``"running"`` (Qf = Q).
      riccati_accuracy: target accuracy of Drake's error-controlled integrator on the Riccati
        equation. Looser than Drake's default (1e-4): the Riccati integration is the cost of
        the design and grows as the accuracy tightens, while the gains only have to stabilize
        the motion, not be exact; the catches of the tests and benchmarks use this default.
      riccati_scheme: that integrator, one of :data:`RICCATI_SCHEMES` (the default, RK5, is
        the fastest measured; see there).
      riccati_form: ``"square_root"`` or ``"plain"`` (:data:`RICCATI_FORMS`: the plain form took
        0.31-0.79 of the square-root form's time where it worked, and raises TvlqrDesignError
        where it does not).
      method: ``"riccati"`` (the continuous design; the ``riccati_*`` arguments apply) or
        ``"sampled"`` (the discrete Riccati recursion of the plant sampled every ``period``
        s, with the kernel's transition Jacobians: :data:`TVLQR_METHODS`); the plant must be
        one the kernel reads. The controller applies either continuously, a sampled design's
        K and k0 held over each period.
    Returns:
      the design; its ``result.u0`` is ``u0`` moved onto the model's effort limits where it
      leaves them (the plant clamps it there anyway; :func:`_within_effort_limits`), else
      ``u0`` itself.
    Raises:
      ValueError: for non-positive weights or accuracy, an unknown ``final_cost``, or a
        ``riccati_scheme`` or ``riccati_form`` not among :data:`RICCATI_SCHEMES` and
        :data:`RICCATI_FORMS`;
      NoActuatorsError: if the model has no actuators;
      TvlqrDesignError: for a nominal with NaN or inf, or a u0 piece of degree two or more
        beyond the effort limits (raised before Drake runs; Drake would crash the process);
        when the plain form's integration fails (its step size collapses: use the
        square-root form); when the gains come out non-finite; for the sampled design, when
        the plant's flow from the nominal is not finite;
      NotPlanarChainError: the sampled design on a plant the kernel cannot read.
    """
    if not (riccati_accuracy > 0 and math.isfinite(riccati_accuracy)):
        raise ValueError(f"riccati_accuracy must be positive, got {riccati_accuracy!r}")
    if riccati_scheme not in RICCATI_SCHEMES:
        raise ValueError(
            f"riccati_scheme must be one of {', '.join(RICCATI_SCHEMES)} (Drake's explicit "
            f"error-controlled integrators; its implicit ones fail an internal check in this "
            f"design and raise SystemExit), got {riccati_scheme!r}"
        )
    if riccati_form not in RICCATI_FORMS:
        raise ValueError(
            f"riccati_form must be one of {', '.join(RICCATI_FORMS)}, got {riccati_form!r}"
        )
    if method not in TVLQR_METHODS:
        raise ValueError(f"method must be one of {', '.join(TVLQR_METHODS)}, got {method!r}")
    if not (isinstance(period, float | int) and math.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    Q, R, Qf = _weights(model, q_weight, v_weight, r_weight, final_cost)
    if (x0.rows(), u0.rows()) != (model.num_multibody_states(), model.num_actuators()):
        raise ValueError(
            f"nominal has {x0.rows()} states and {u0.rows()} inputs, the model "
            f"{model.num_multibody_states()} and {model.num_actuators()}"
        )
    _check_finite(("x0", x0), ("u0", u0))
    u0 = _within_effort_limits(model, u0)  # else Drake can segfault (docs/drake_bug_tvlqr.md)
    if method == "sampled":
        start = time.perf_counter()
        result = _sampled_design(model, x0, u0, Q, R, Qf, float(period))
        return PlanTvlqr(result, Q, R, Qf, float(x0.start_time()), float(x0.end_time()),
                         time.perf_counter() - start, angles=revolute_positions(model),
                         method=method, period=float(period))  # fmt: skip
    options = FiniteHorizonLinearQuadraticRegulatorOptions()
    options.x0 = x0
    options.u0 = u0
    options.Qf = Qf
    options.use_square_root_method = riccati_form == "square_root"
    options.simulator_config = SimulatorConfig(
        integration_scheme=riccati_scheme, accuracy=riccati_accuracy, max_step_size=0.1
    )
    options.input_port_index = model.get_actuation_input_port().get_index()
    t0, tf = float(x0.start_time()), float(x0.end_time())
    start = time.perf_counter()
    try:
        result = FiniteHorizonLinearQuadraticRegulator(
            model, model.CreateDefaultContext(), t0, tf, Q, R, options
        )
    except RuntimeError as e:
        if riccati_form != "plain" or STEP_COLLAPSE not in str(e):
            raise
        raise TvlqrDesignError(
            f"the plain Riccati form failed after {time.perf_counter() - start:.1f} s of wall "
            f"time on the nominal's [{t0:g}, {tf:g}] s: Drake's integrator says "
            f"{str(e).splitlines()[0][:110]!r}; the square-root form "
            f"(riccati_form='square_root', the default) stays finite where S grows this fast"
        ) from e
    wall = time.perf_counter() - start
    # A controller with a non-finite gain would command NaN torques.
    _check_finite((f"the {riccati_form} Riccati form's gain K", result.K))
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


@TemplateSystem.define("TvlqrController_", T_list=(float, AutoDiffXd), scope=_MODULE)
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
            check_finite(x)
            d, r = self._d, self._d.result
            t = min(max(value_of(context.get_time()), d.t0), d.tf)
            e = wrapped_error(x, r.x0.value(t).ravel(), self._angles)
            output.SetFromVector(r.u0.value(t).ravel() - r.K.value(t) @ e - r.k0.value(t).ravel())

    return Impl


TvlqrController = default_instantiation(TvlqrController_)
