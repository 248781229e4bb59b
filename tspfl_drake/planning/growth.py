"""How much a path amplifies a state error: the default strategy's guard against plans that
integration error decides (SearchConfig.growth_max).

A plan is an open-loop torque sequence. Drake's re-simulation replays it with its own integrator,
whose error differs from the planner's by about its accuracy (1e-8 .. 1e-12); along the path an
error in the start state grows by up to the path's *growth factor* G, the largest singular value
of the state transition matrix Φ = ∂x(T)/∂x(0). On PAPAP, Drake confirms the plans with small G
at 1e-8, 1e-10 and 1e-12 and rejects those with large G (docs/planner.md, results.md
``bench_growth``), so G tells the verdict before Drake is asked.

Φ comes from finite differences of the planner's own kernel: on every interval the knot state
and 2n shadow states, ε = :data:`EPS` away along an orthonormal basis, are integrated under the
interval's held torque in one kernel call. Their offsets, divided by ε, give the interval's
Jacobian times the basis, J Q = Q' R (QR); the next interval's shadows go along Q', and
Φ = Q_K R_K ... R_1, so G = σ_max(R_K ... R_1). The basis is re-orthonormalized every interval,
so every offset stays in the linear range however large G gets. G is the growth from the start;
an error that enters later, e.g. from the integrator mid-path, grows by the rest of the path's.
"""

from __future__ import annotations

import math

import numpy as np

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import NotPlanarChainError
from tspfl_drake.planning.gains import NoKnotsError, knot_states

#: Length of the shadow offsets (state units: rad, rad/s).
EPS = 1e-7
#: RK4 steps per Δt of the shadows and their knot state (the offsets' stretch, not the path,
#: needs the accuracy; tests/test_growth.py compares 20 with 200 and with Drake's replay).
SUBSTEPS = 20


def path_growth(kernel, x, u, durations, dt: float, substeps: int = SUBSTEPS) -> float:
    """G of a path: knot states ``x`` (K+1, 2n), held torques ``u`` (K, nu) over ``durations``
    (K,), each interval integrated from its knot with ``substeps`` RK4 steps per ``dt`` (fewer
    for a shorter interval). inf if the knot's or a shadow's integration leaves the joint
    limits or diverges (the path runs along a limit).

    Raises:
      ValueError: shapes that do not describe one path.
    """
    x, u, durations = (np.asarray(a, dtype=float) for a in (x, u, durations))
    if x.ndim != 2 or x.shape[1] % 2 or u.ndim != 2 or durations.ndim != 1:
        raise ValueError(
            f"path_growth needs x (K+1, 2n), u (K, nu), durations (K,); got {x.shape}, "
            f"{u.shape}, {durations.shape}"
        )
    if not (len(x) == len(u) + 1 == len(durations) + 1):
        raise ValueError(
            f"path_growth: {len(x)} knots, {len(u)} torques and {len(durations)} durations do "
            "not make one path (K+1, K, K)"
        )
    n2 = x.shape[1]
    n = n2 // 2
    basis = np.eye(n2)
    product = np.eye(n2)  # R_k ... R_1
    for k in range(len(u)):
        steps = max(1, int(np.ceil(substeps * durations[k] / dt - 1e-9)))
        start = np.vstack([x[k], x[k] + EPS * basis.T])  # the knot, then one shadow per column
        q1, v1, ok = kernel.integrate(
            start[:, :n], start[:, n:], np.repeat(u[k][None, :], n2 + 1, axis=0),
            float(durations[k]), steps,
        )  # fmt: skip
        end = np.hstack([q1, v1])
        if not ok.all() or not np.isfinite(end).all():
            return math.inf
        basis, r = np.linalg.qr(((end[1:] - end[0]) / EPS).T)
        product = r @ product
    return float(np.linalg.norm(product, 2))


def plan_growth(plant, plan, dt: float, known: float | None = None) -> float | None:
    """G of a saved ``plan`` (its knots and held torques) on ``plant``'s kernel, or ``known``
    if the search measured it already; None for a plan whose knots are not states its held
    torques lead through (:func:`~tspfl_drake.planning.gains.knot_states`: DirectCollocation's)
    or a plant the kernel cannot read."""
    if known is not None:
        return float(known)
    try:
        x = knot_states(plan)
        kernel = PlanarChainKernel.from_plant(plant)
    except (NoKnotsError, NotPlanarChainError):
        return None
    return path_growth(kernel, x, plan.u, np.diff(plan.t_u), dt)
