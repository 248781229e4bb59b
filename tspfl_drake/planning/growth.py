"""How much a path amplifies a state error: the search's guard against plans that integration
error decides (SearchConfig.growth_max).

A plan is an open-loop torque sequence. Drake's re-simulation replays it with its own integrator,
whose error differs from the planner's by about its accuracy (1e-8 .. 1e-12); along the path
that difference grows by the path's *growth factor* G = |δx(T)| / |δx(0)| for the worst initial
error δx(0). On PAPAP the plans Drake verifies at 1e-8, 1e-10 and 1e-12 have G ~1e4-2e5, those it
rejects G ~8e6-1e9 (docs/planner.md): G decides the verdict before Drake is asked.

G is estimated by finite differences of the planner's own integrator: a shadow state ε away
(ε = :data:`EPS`) is integrated under the same held torques, and after every interval its
offset is measured and scaled back to length ε (Benettin's renormalization, so the offset stays
in the linear range however large G gets). The product of the stretch factors is G along the
offset's direction, which turns toward the most-amplified one within a few intervals.
"""

from __future__ import annotations

import numpy as np

#: Length of the shadow offset (state units: rad, rad/s).
EPS = 1e-7
#: Initial offsets :func:`path_growth` follows.
DIRECTIONS = 8
#: RK4 steps per Δt of the shadows and their states (the offset's stretch, not the path,
#: needs the accuracy; tests/test_growth.py compares it with Drake's).
SUBSTEPS = 20


def unit_offsets(count: int, n: int) -> np.ndarray:
    """``count`` fixed unit offsets in the 2n-dimensional state space: the first along every
    coordinate equally, the others deterministic pseudo-random (the same on every run)."""
    first = np.full((1, 2 * n), 1.0 / np.sqrt(2 * n))
    if count <= 1:
        return first
    rest = np.random.default_rng(20261224).standard_normal((count - 1, 2 * n))
    rest /= np.linalg.norm(rest, axis=1, keepdims=True)
    return np.vstack([first, rest])


def step_offsets(kernel, q0, v0, offsets, u, dt: float, substeps: int):
    """One interval of the shadows of states ``(q0, v0)`` (B, n): each state and its shadow
    ``EPS * offsets`` (B, 2n) away integrated under ``u`` for ``dt`` in one kernel call, so the
    offset is measured with the integrator's error common to both.

    Returns the new unit offsets (B, 2n) and log of each offset's stretch (B,); a shadow or
    state that leaves the joint limits or diverges has stretch inf (a knife edge).
    """
    n, b = q0.shape[1], q0.shape[0]
    q = np.vstack([q0, q0 + EPS * offsets[:, :n]])
    v = np.vstack([v0, v0 + EPS * offsets[:, n:]])
    q1, v1, ok = kernel.integrate(q, v, np.vstack([u, u]), dt, substeps)
    d = np.hstack([q1[b:] - q1[:b], v1[b:] - v1[:b]]) / EPS
    stretch = np.linalg.norm(d, axis=1)
    good = ok[:b] & ok[b:] & np.isfinite(stretch) & (stretch > 0)
    unit = np.where(good[:, None], d / np.where(good, stretch, 1.0)[:, None], offsets)
    return unit, np.where(good, np.log(np.where(good, stretch, 1.0)), np.inf)


def path_growth(
    kernel, x, u, durations, dt: float, substeps: int = SUBSTEPS, directions: int = DIRECTIONS
) -> float:
    """G of a path: knot states ``x`` (K+1, 2n), held torques ``u`` (K, nu) over ``durations``
    (K,); each interval starts from its knot, integrated with ``substeps`` RK4 steps per ``dt``
    (fewer for a shorter interval); the largest over ``directions`` fixed initial offsets
    (:func:`unit_offsets`). inf if a shadow leaves the limits."""
    x = np.asarray(x, dtype=float)
    n = x.shape[1] // 2
    offsets = unit_offsets(directions, n)
    log_g = np.zeros(len(offsets))
    for k, (uk, d) in enumerate(zip(np.asarray(u, float), np.asarray(durations, float))):
        steps = max(1, int(np.ceil(substeps * d / dt - 1e-9)))
        q0 = np.repeat(x[k : k + 1, :n], len(offsets), axis=0)
        v0 = np.repeat(x[k : k + 1, n:], len(offsets), axis=0)
        uu = np.repeat(uk[None, :], len(offsets), axis=0)
        offsets, lg = step_offsets(kernel, q0, v0, offsets, uu, float(d), steps)
        log_g += lg
    return float(np.exp(np.max(log_g)))
