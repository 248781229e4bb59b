"""A plan's own feedback: a discrete time-varying LQR along its knots, designed in milliseconds
from the planner's kernel, for Drake's stabilized re-simulation (resim.verify).

A plan is a state sequence x_0 .. x_K joined by held torques. Whether those states are a
trajectory of the plant is one question; whether the torques alone, open loop, lead a chaotic
chain along it is another. On PAPAP a plan amplifies a start-state error 1e9-1e15-fold, so the
open-loop replay ends where the integrator's rounding sends it whatever the plan is worth.
The gains answer the first question: Drake replays the torques plus u_k - K_k (x(t_k) - x_k)
at each knot, and a plan that is a trajectory of the plant needs only corrections of the size
of the integration error (micro-newton-metres), where a plan off the plant's dynamics (a wrong
model, a torque not applied, a mass error) needs corrections of its own size.

Design: on every interval k the knot and its shadows (ε along every state and, inward from the
limit, along every torque) are integrated under the held torque in one kernel call; central
differences give A_k = ∂x_{k+1}/∂x_k, and one-sided ones, every torque perturbed towards zero
(inwards from its effort limit, which the kernel clamps as the plant does), B_k = ∂x_{k+1}/∂u_k.
A state shadow that leaves a joint limit is replaced by the one-sided difference of the other.
The Riccati recursion S_k = Q + A_kᵀ S_{k+1} (A_k − B_k K_k),
K_k = (R + B_kᵀ S_{k+1} B_k)⁻¹ B_kᵀ S_{k+1} A_k runs backwards from S_K = Q_f.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import numpy as np

#: State offset of the finite differences (rad, rad/s) and torque offset (N m).
EPS = 1e-6
#: Largest RK4 step of the design's integrations (s): 20 per the swing-up's Δt of 0.15 s.
STEP = 0.0075


class GainDesignError(ValueError):
    """The gains cannot be designed along the plan: the planner's kernel leaves the joint
    limits on one of its intervals (from the knot, or from both shadows of a coordinate), so
    the plan is not a trajectory within the limits (verify fails it)."""


class NoKnotsError(GainDesignError):
    """The plan's knots are not states its held torques lead through: it has torque breaks
    without a knot, or it was made by DirectCollocation (collocation points). It cannot carry
    gains (verify replays it open loop)."""


@dataclass
class PlanGains:
    """Discrete TVLQR along a plan: at time ``t[k]`` apply ``u[k] - K[k] @ (x - x_nom[k])``
    until ``t[k + 1]`` (the plan's knots, or every ``period`` seconds)."""

    t: np.ndarray  # (K+1,) sample times (s): the plan's torque breaks, or multiples of period
    x_nom: np.ndarray  # (K+1, 2n) nominal states at the samples
    u: np.ndarray  # (K, nu) held torques
    K: np.ndarray  # (K, nu, 2n)
    design_s: float  # wall seconds of the design
    period: float | None = None  # the sampling period, None: at the plan's torque breaks
    weights: tuple = (1.0, 1.0, 100.0)  # the design's (q_weight, r_weight, final_weight)

    def correction(self, k: int, x: np.ndarray) -> np.ndarray:
        """The feedback term at knot ``k`` for the measured state ``x``."""
        return -self.K[k] @ (np.asarray(x, float) - self.x_nom[k])


#: Meta entries of plans made by DirectCollocation (bridge.collocation_plan, the bridge, the
#: polish): their knots are collocation points.
COLLOCATION_KEYS = ("collocation", "bridge", "polish")


def knot_states(plan) -> np.ndarray:
    """The plan's state at every torque break ``t_u`` (K+1 rows, the end included).

    Raises:
      NoKnotsError: a break with no knot, or a plan made by DirectCollocation
        (:data:`COLLOCATION_KEYS` in its meta), whose knots are collocation points.
    """
    return plan.x[_knot_rows(plan)]


def _knot_rows(plan) -> np.ndarray:
    """The index into ``plan.x`` of every torque break's knot (:func:`knot_states`)."""
    made = [k for k in COLLOCATION_KEYS if isinstance(plan.meta, dict) and k in plan.meta]
    if made:
        raise NoKnotsError(
            f"a collocation plan (meta {made[0]!r}): its knots are collocation points, which its "
            "held torque pieces reach only approximately (by up to 2 rad on a bridged PAPAP "
            "plan), not states of a trajectory the gains could follow"
        )
    index = {round(float(t), 9): k for k, t in enumerate(plan.t)}
    rows = [index.get(round(float(t), 9)) for t in plan.t_u]
    if any(r is None for r in rows):
        raise NoKnotsError(
            f"the plan has {len(plan.t_u) - 1} torque pieces on {len(plan.t) - 1} knot "
            "intervals: gains need a knot at every torque break"
        )
    return np.array(rows)


def _samples(plan, period: float | None):
    """The sample instants of the design: ``(t, knot row or -1, piece)``, the end last.
    Without ``period`` the torque breaks, each at a knot (:func:`knot_states`); with it every
    multiple of ``period`` from 0 to the end (the breaks must be among them), anchored at the
    plan's knots where a sample falls on one (row -1: the state comes from the kernel)."""
    t_u = np.asarray(plan.t_u, float)
    rows = _knot_rows(plan)  # raises NoKnotsError for a break without a knot
    if period is None:
        return t_u, rows, np.arange(len(t_u) - 1)
    if not (
        isinstance(period, numbers.Real)
        and not isinstance(period, bool)
        and math.isfinite(period)
        and period > 0
    ):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    period = float(period)
    if abs(t_u[0]) > 1e-9:
        raise ValueError(
            f"gains at a period need a plan that starts at t = 0, this one starts at {t_u[0]:g} s"
        )
    if not divides(period, t_u):
        raise ValueError(
            f"period {period:g} s does not divide the plan's torque breaks (pieces of "
            f"{np.diff(t_u).min():g}-{np.diff(t_u).max():g} s): choose a divisor of them "
            "(gains_period=)"
        )
    count = int(np.floor(t_u[-1] / period + 1e-6))
    t = period * np.arange(count + 1)
    if t_u[-1] - t[-1] > 1e-6 * period:
        t = np.append(t, t_u[-1])
    else:
        t[-1] = t_u[-1]
    on_grid = _multiples(plan.t, period)
    knot = {int(round(tk / period)): k for k, tk in enumerate(plan.t) if on_grid[k]}
    rows = np.array([knot.get(j, -1) for j in range(len(t))])
    rows[-1] = len(plan.t) - 1
    piece = np.searchsorted(t_u, t[:-1] + 1e-9, side="right") - 1
    return t, rows, piece


def _multiples(times, period: float) -> np.ndarray:
    """Which of ``times`` are multiples of ``period`` (to 1e-6 of a period)."""
    steps = np.asarray(times, float) / period
    return np.abs(steps - np.round(steps)) <= 1e-6


def divides(period: float, times) -> bool:
    """Every time of ``times`` but the last (a plan's end) a multiple of ``period``."""
    return bool(_multiples(np.asarray(times, float)[:-1], period).all())


def design_plan_gains(
    kernel,
    plan,
    *,
    q_weight: float = 1.0,
    r_weight: float = 1.0,
    final_weight: float = 100.0,
    period: float | None = None,
) -> PlanGains:
    """The discrete TVLQR of ``plan`` on the planner's ``kernel``
    (:class:`~tspfl_drake.dynamics.PlanarChainKernel` of the plan's plant), cost
    Σ q_weight |δx|² + r_weight |δu|² plus final_weight |δx_K|².

    Without ``period`` the gains act at the plan's torque breaks, each of which must be a knot
    (the stabilized replay's); with it (e.g. 0.03 s, Δt/5) at every multiple of ``period``, for
    execution at a control rate: the nominal state at a sample that is no knot comes from the
    kernel, integrated from the sample before under its held torque, and a sample on a knot
    takes the knot's state. (A bridged PAPAP plan, whose collocation knots are up to 2 rad
    from the states the kernel reaches from the knot before under its held pieces, cannot be
    followed this way.)

    Raises:
      NoKnotsError: a torque break without a knot (a collocation plan).
      GainDesignError: see :class:`GainDesignError`.
      ValueError: a weight that is not a positive finite number; a ``period`` that is not
        positive or does not divide the plan's torque breaks, or a plan that does not start
        at t = 0.
    """
    for name, w in (("q_weight", q_weight), ("r_weight", r_weight), ("final_weight", final_weight)):
        if not (isinstance(w, float | int) and math.isfinite(w) and w > 0):
            raise ValueError(f"{name} must be a positive finite number, got {w!r}")
    t0 = time.perf_counter()
    times, rows, piece = _samples(plan, period)
    knots = np.asarray(plan.x, float)
    u = np.asarray(plan.u, float)[piece]
    n2, nu = knots.shape[1], u.shape[1]
    n = n2 // 2
    limit = np.asarray(kernel.params.effort_limit, float)
    A = np.empty((len(u), n2, n2))
    B = np.empty((len(u), n2, nu))
    x = np.empty((len(times), n2))
    eye = np.eye(n2)
    for k in range(len(u)):
        if rows[k] >= 0:  # on a knot; else x[k] is the previous sample's integration
            x[k] = knots[rows[k]]
        h = float(times[k + 1] - times[k])
        steps = max(1, math.ceil(h / STEP - 1e-9))
        inward = np.where(u[k] > 0, -1.0, 1.0)  # a torque at +limit only goes down
        rows_x = np.vstack([x[k], x[k] + EPS * eye, x[k] - EPS * eye, np.repeat(x[k][None], nu, 0)])
        rows_u = np.vstack([np.repeat(u[k][None], 1 + 2 * n2, 0), u[k] + EPS * np.diag(inward)])
        rows_u[1 + 2 * n2 :] = np.clip(rows_u[1 + 2 * n2 :], -limit, limit)
        q1, v1, ok = kernel.integrate(rows_x[:, :n], rows_x[:, n:], rows_u, h, steps)
        end = np.hstack([q1, v1])
        plus, minus = end[1 : 1 + n2], end[1 + n2 : 1 + 2 * n2]
        ok_p, ok_m = ok[1 : 1 + n2], ok[1 + n2 : 1 + 2 * n2]
        if not ok[0] or not (ok_p | ok_m).all() or not ok[1 + 2 * n2 :].all():
            raise GainDesignError(
                f"the planner's kernel leaves the joint limits on interval {piece[k]} "
                f"(t = {times[k]:.3f} s) of the plan" + ("" if ok[0] else " from its knot")
            )
        # Central differences; one-sided from the knot where a shadow leaves a joint limit.
        A[k] = np.where(
            (ok_p & ok_m)[:, None],
            (plus - minus) / (2 * EPS),
            np.where(ok_p[:, None], (plus - end[0]) / EPS, (end[0] - minus) / EPS),
        ).T
        B[k] = ((end[1 + 2 * n2 :] - end[0]) / (EPS * inward[:, None])).T
        x[k + 1] = end[0]
    x[-1] = knots[rows[-1]]
    Q, R = q_weight * np.eye(n2), r_weight * np.eye(nu)
    S = final_weight * np.eye(n2)
    K = np.empty((len(u), nu, n2))
    for k in range(len(u) - 1, -1, -1):
        BS = B[k].T @ S
        K[k] = np.linalg.solve(R + BS @ B[k], BS @ A[k])
        S = Q + A[k].T @ S @ (A[k] - B[k] @ K[k])
        S = 0.5 * (S + S.T)
    if not np.isfinite(K).all():
        raise GainDesignError("the Riccati recursion along the plan diverged (non-finite gains)")
    return PlanGains(
        t=times.copy(),
        x_nom=x,
        u=u.copy(),
        K=K,
        design_s=time.perf_counter() - t0,
        period=period,
        weights=(float(q_weight), float(r_weight), float(final_weight)),
    )
