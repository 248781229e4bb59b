"""Hermite-Simpson collocation defects and their gradients, on the kernel's forward dynamics.

One row per knot interval, z = [h, x0, x1, u0, u1] (the variables of Drake's
``DirectCollocationConstraint``, in its order), x = [q; v]:

    f(x, u) = [v; v̇(q, v, u)],  x_c = (x0 + x1)/2 + h/8 (f0 − f1),  u_c = (u0 + u1)/2,
    defect = −3/(2h) (x0 − x1) − (f0 + f1)/4 − f(x_c, u_c),

and d defect / dz by the chain rule. The Jacobians of f come from the same forward dynamics:
∂v̇/∂q and ∂v̇/∂v by fourth-order central differences of step ``fd``, ∂v̇/∂u by a one-sided
difference of half the actuator's effort limit (exact up to rounding: v̇ is affine in u
inside the limits), taken away from the nearer limit so that the plant's clamp never acts on
it. Used by :mod:`tspfl_drake.planning.collocation_kernel`.
"""

from __future__ import annotations

import numpy as np

from tspfl_drake.dynamics.blocks import _NW, _actuation, _vdot, jit, jit_entry
from tspfl_drake.dynamics.general import _GNW, _gvdot

#: Step (rad, m, rad/s or m/s) of the fourth-order central differences for ∂v̇/∂q and ∂v̇/∂v:
#: about the fifth root of the machine epsilon, where truncation and rounding errors balance
#: (gradients within 1e-9 of Drake's autodiff on the kernel's test models).
FD_STEP = 1e-3


@jit
def _accel(q, v, u, general, prm, typ, sl, sc, bmat, elim, tau, w, gw, Jb, M, h, pc, Jc, X, out):
    _actuation(u, elim, bmat, tau)
    if general:
        _gvdot(q, v, tau, prm, typ, sl, sc, gw, Jb, M, h, pc, Jc, X, out)
    else:
        _vdot(q, v, tau, prm, sc, w, out)


@jit
def _f_jacobians(x, u, general, prm, typ, sl, sc, bmat, elim, fd, f, A, B, s):
    """f (2n), A = ∂f/∂x (2n, 2n), B = ∂f/∂u (2n, m) at (x, u); ``s`` is the scratch tuple."""
    tau, w, gw, Jb, M, h, pc, Jc, X, a0, ap, am, xp = s
    n = a0.shape[0]
    m = u.shape[0]
    _accel(x[:n], x[n:], u, general, prm, typ, sl, sc, bmat, elim, tau, w, gw, Jb, M, h, pc, Jc,
           X, a0)  # fmt: skip
    for i in range(n):
        f[i] = x[n + i]
        f[n + i] = a0[i]
    for i in range(2 * n):
        for j in range(2 * n):
            A[i, j] = 0.0
        for k in range(m):
            B[i, k] = 0.0
    for i in range(n):
        A[i, n + i] = 1.0
    for j in range(2 * n):
        for i in range(2 * n):
            xp[i] = x[i]
        for i in range(n):
            ap[i] = 0.0
        # Fourth-order central difference: (8 (f(+d) - f(-d)) - (f(+2d) - f(-2d))) / (12 d).
        for step, weight in ((fd, 8.0), (-fd, -8.0), (2.0 * fd, -1.0), (-2.0 * fd, 1.0)):
            xp[j] = x[j] + step
            _accel(xp[:n], xp[n:], u, general, prm, typ, sl, sc, bmat, elim, tau, w, gw, Jb, M,
                   h, pc, Jc, X, am)  # fmt: skip
            for i in range(n):
                ap[i] += weight * am[i]
        for i in range(n):
            A[n + i, j] = ap[i] / (12.0 * fd)
    up = np.empty(m)
    for k in range(m):
        if abs(u[k]) > elim[k]:
            continue  # clamped by the plant: no dependence
        du = 0.5 * elim[k] if np.isfinite(elim[k]) else 1.0
        if u[k] > 0.0:
            du = -du
        for i in range(m):
            up[i] = u[i]
        up[k] = u[k] + du
        _accel(x[:n], x[n:], up, general, prm, typ, sl, sc, bmat, elim, tau, w, gw, Jb, M, h,
               pc, Jc, X, ap)  # fmt: skip
        for i in range(n):
            B[n + i, k] = (ap[i] - a0[i]) / du


@jit_entry
def _hs_defect_rows(lo, hi, Z, general, prm, typ, sl, sc, bmat, elim, fd, D, G):
    """D[b] := the defect of interval b (2n), G[b] := its gradient wrt Z[b] (2n, 1 + 4n + 2m)."""
    n = prm.shape[1]
    m = bmat.shape[1]
    n2 = 2 * n
    s = (
        np.empty(n),
        np.empty((_NW, n)),
        np.empty((_GNW, n)),
        np.empty((n, n, 2)),
        np.empty((n, n)),
        np.empty(n),
        np.empty(4),
        np.empty((2, n)),
        np.empty((n, 1)),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n2),
    )
    f0 = np.empty(n2)
    f1 = np.empty(n2)
    fc = np.empty(n2)
    A0 = np.empty((n2, n2))
    A1 = np.empty((n2, n2))
    Ac = np.empty((n2, n2))
    B0 = np.empty((n2, m))
    B1 = np.empty((n2, m))
    Bc = np.empty((n2, m))
    xc = np.empty(n2)
    uc = np.empty(m)
    for b in range(lo, hi):
        z = Z[b]
        hh = z[0]
        x0 = z[1 : 1 + n2]
        x1 = z[1 + n2 : 1 + 2 * n2]
        u0 = z[1 + 2 * n2 : 1 + 2 * n2 + m]
        u1 = z[1 + 2 * n2 + m : 1 + 2 * n2 + 2 * m]
        _f_jacobians(x0, u0, general, prm, typ, sl, sc, bmat, elim, fd, f0, A0, B0, s)
        _f_jacobians(x1, u1, general, prm, typ, sl, sc, bmat, elim, fd, f1, A1, B1, s)
        for i in range(n2):
            xc[i] = 0.5 * (x0[i] + x1[i]) + hh / 8.0 * (f0[i] - f1[i])
        for k in range(m):
            uc[k] = 0.5 * (u0[k] + u1[k])
        _f_jacobians(xc, uc, general, prm, typ, sl, sc, bmat, elim, fd, fc, Ac, Bc, s)
        g = G[b]
        for i in range(n2):
            D[b, i] = -1.5 / hh * (x0[i] - x1[i]) - 0.25 * (f0[i] + f1[i]) - fc[i]
            # d/dh: x_c moves by (f0 - f1)/8.
            acc = 1.5 / (hh * hh) * (x0[i] - x1[i])
            for j in range(n2):
                acc -= Ac[i, j] * (f0[j] - f1[j]) / 8.0
            g[i, 0] = acc
            # d/dx0 and d/dx1: x_c = (x0 + x1)/2 ± h/8 A x.
            for j in range(n2):
                s0 = 0.0
                s1 = 0.0
                for k in range(n2):
                    s0 += Ac[i, k] * A0[k, j]
                    s1 += Ac[i, k] * A1[k, j]
                g[i, 1 + j] = -0.25 * A0[i, j] - 0.5 * Ac[i, j] - hh / 8.0 * s0
                g[i, 1 + n2 + j] = -0.25 * A1[i, j] - 0.5 * Ac[i, j] + hh / 8.0 * s1
            g[i, 1 + i] -= 1.5 / hh
            g[i, 1 + n2 + i] += 1.5 / hh
            for k in range(m):
                s0 = 0.0
                s1 = 0.0
                for j in range(n2):
                    s0 += Ac[i, j] * B0[j, k]
                    s1 += Ac[i, j] * B1[j, k]
                g[i, 1 + 2 * n2 + k] = -0.25 * B0[i, k] - hh / 8.0 * s0 - 0.5 * Bc[i, k]
                g[i, 1 + 2 * n2 + m + k] = -0.25 * B1[i, k] + hh / 8.0 * s1 - 0.5 * Bc[i, k]
