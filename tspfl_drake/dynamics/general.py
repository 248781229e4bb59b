"""The kernel for any planar serial chain: revolute and prismatic joints (a cart-pole, a cart
carrying a pendulum), and TS-PFL for the COM task or any linear task y = C q.

The revolute-only chains of :mod:`~tspfl_drake.dynamics.blocks` run the O(n) composite-
body and articulated-body recursions; this path trades them for the direct formulas, O(n²) per
state and exact for both joint kinds. With ω_i and θ_i segment i's angular rate and angle, O_i
its joint point (the axis of a revolute joint, the slider's end of a prismatic one), c_i its COM
and u_j the world direction of prismatic joint j, the COM Jacobian of segment i has the columns

    revolute j <= i:   J_ij = s_j e(c_i - O_j),   e(r) = (r_z, -r_x),   Jω_ij = s_j,
    prismatic j <= i:  J_ij = u_j,                                       Jω_ij = 0,

so M = Σ_i m_i J_iᵀ J_i + I_i Jω_iᵀ Jω_i (plus the reflected rotor inertia on the diagonal) and
the bias h = Σ_i J_iᵀ m_i (c̈_i - g) + D v with c̈_i the COM accelerations at v̇ = 0, propagated
outward: a prismatic joint adds 2 q̇ ω e(u) - q ω² u (Coriolis and centripetal terms of the
slide), every offset r fixed in a segment adds -ω² r. Forward dynamics solves M v̇ = B u - h by
Cholesky. The tests prove M, h, COM, its Jacobian and its bias equal to the MultibodyPlant's.

A linear task y = C q (p = 1 or 2 rows) has J = C and J̇v = 0: collocated PFL (C selects the
actuated coordinates), non-collocated PFL (the passive ones), or a pole's absolute angle.
"""

from __future__ import annotations

import math

import numpy as np

from tspfl_drake.dynamics.blocks import (
    _DAMP,
    _DX,
    _DZ,
    _E0,
    _GAM,
    _GX,
    _GZ,
    _ICM,
    _J0X,
    _J0Z,
    _LX,
    _LZ,
    _MASS,
    _MTOT,
    _Q0REF,
    _REFL,
    _REPS,
    _ROLL,
    _S,
    _actuation,
    _chol_multi,
    _pfl_solve,
    _sincos,
    _state_ok,
    jit,
    jit_entry,
)

# Rows of the general path's per-segment workspace (shape (_GNW, n)).
_TH, _OMG, _OX, _OZ, _CX, _CZ, _VX, _VZ, _AX, _AZ, _UX, _UZ = range(12)
_GNW = 12
#: Task kinds of the general path's TS-PFL.
TASK_COM, TASK_LINEAR = 0, 1


@jit
def _gkin(q, v, prm, typ, sl, sc, w):
    """Segment angles and rates, joint points, slide directions, COMs with their velocities and
    their accelerations at v̇ = 0, outward from the first joint."""
    n = q.shape[0]
    th = 0.0
    om = 0.0
    # A rolling first joint: its point moves along x by radius per radian (0 when pinned).
    ox = sc[_J0X] + sc[_ROLL] * (q[0] - sc[_Q0REF])
    oz = sc[_J0Z]
    vox = sc[_ROLL] * v[0]
    voz = 0.0
    aox = 0.0
    aoz = 0.0
    for k in range(n):
        if k > 0:  # joint k's frame on the parent, fixed in segment k-1
            s, c = _sincos(th)
            lx = prm[_LX, k - 1]
            lz = prm[_LZ, k - 1]
            rlx = c * lx + s * lz
            rlz = -s * lx + c * lz
            ox += rlx
            oz += rlz
            vox += om * rlz
            voz -= om * rlx
            aox -= om * om * rlx
            aoz -= om * om * rlz
        ux = 0.0
        uz = 0.0
        if typ[k] == 0:  # revolute: the joint point is on the axis
            th += prm[_GAM, k] + prm[_S, k] * q[k]
            om += prm[_S, k] * v[k]
        else:  # prismatic: slide along u, which turns with the parent segment
            s, c = _sincos(th)
            ux = c * sl[k, 0] + s * sl[k, 1]
            uz = -s * sl[k, 0] + c * sl[k, 1]
            qk = q[k]
            vk = v[k]
            aox += 2.0 * vk * om * uz - qk * om * om * ux
            aoz += -2.0 * vk * om * ux - qk * om * om * uz
            vox += vk * ux + qk * om * uz
            voz += vk * uz - qk * om * ux
            ox += qk * ux
            oz += qk * uz
            th += prm[_GAM, k]
        s, c = _sincos(th)
        dx = prm[_DX, k]
        dz = prm[_DZ, k]
        rdx = c * dx + s * dz
        rdz = -s * dx + c * dz
        w[_TH, k] = th
        w[_OMG, k] = om
        w[_OX, k] = ox
        w[_OZ, k] = oz
        w[_CX, k] = ox + rdx
        w[_CZ, k] = oz + rdz
        w[_VX, k] = vox + om * rdz
        w[_VZ, k] = voz - om * rdx
        w[_AX, k] = aox - om * om * rdx
        w[_AZ, k] = aoz - om * om * rdz
        w[_UX, k] = ux
        w[_UZ, k] = uz


@jit
def _gjac(prm, typ, sc, w, Jb):
    """Jb[i, j] := column j of segment i's COM Jacobian (zero for j > i); a rolling first
    joint adds its point's motion (radius, 0) to column 0."""
    n = w.shape[1]
    for i in range(n):
        for j in range(n):
            if j > i:
                Jb[i, j, 0] = 0.0
                Jb[i, j, 1] = 0.0
            elif typ[j] == 0:
                s = prm[_S, j]
                Jb[i, j, 0] = s * (w[_CZ, i] - w[_OZ, j])
                Jb[i, j, 1] = -s * (w[_CX, i] - w[_OX, j])
                if j == 0:
                    Jb[i, j, 0] += sc[_ROLL]
            else:
                Jb[i, j, 0] = w[_UX, j]
                Jb[i, j, 1] = w[_UZ, j]


@jit
def _gterms(q, v, prm, typ, sl, sc, w, Jb, M, h, kv, kg, kd, pc, Jc):
    """M, the generalized forces h (kv, kg, kd as in blocks._gen_forces: (1, -1, 1) gives
    C v - τ_g + D v), COM (x, z, bias x, bias z) and COM Jacobian."""
    n = q.shape[0]
    _gkin(q, v, prm, typ, sl, sc, w)
    _gjac(prm, typ, sc, w, Jb)
    gx = kg * sc[_GX]
    gz = kg * sc[_GZ]
    mt = sc[_MTOT]
    for j in range(n):
        rj = 1.0 if typ[j] == 0 else 0.0
        for k in range(j, n):
            rk = 1.0 if typ[k] == 0 else 0.0
            t = 0.0
            for i in range(k, n):
                m = prm[_MASS, i]
                t += m * (Jb[i, j, 0] * Jb[i, k, 0] + Jb[i, j, 1] * Jb[i, k, 1])
                t += prm[_ICM, i] * rj * prm[_S, j] * rk * prm[_S, k]
            M[j, k] = t
            M[k, j] = t
        M[j, j] += prm[_REFL, j]
        t = 0.0
        for i in range(j, n):
            m = prm[_MASS, i]
            t += Jb[i, j, 0] * m * (kv * w[_AX, i] + gx) + Jb[i, j, 1] * m * (kv * w[_AZ, i] + gz)
        h[j] = t + kd * prm[_DAMP, j] * v[j]
    px = 0.0
    pz = 0.0
    ax = 0.0
    az = 0.0
    for i in range(n):
        m = prm[_MASS, i]
        px += m * w[_CX, i]
        pz += m * w[_CZ, i]
        ax += m * w[_AX, i]
        az += m * w[_AZ, i]
    pc[0] = px / mt
    pc[1] = pz / mt
    pc[2] = ax / mt
    pc[3] = az / mt
    for j in range(n):
        tx = 0.0
        tz = 0.0
        for i in range(j, n):
            tx += prm[_MASS, i] * Jb[i, j, 0]
            tz += prm[_MASS, i] * Jb[i, j, 1]
        Jc[0, j] = tx / mt
        Jc[1, j] = tz / mt


@jit
def _gvdot(q, v, tau, prm, typ, sl, sc, w, Jb, M, h, pc, Jc, X, out):
    """v̇ = M⁻¹ (τ - h) (τ the generalized actuation), by Cholesky; M is overwritten."""
    n = q.shape[0]
    _gterms(q, v, prm, typ, sl, sc, w, Jb, M, h, 1.0, -1.0, 1.0, pc, Jc)
    for i in range(n):
        X[i, 0] = tau[i] - h[i]
    _chol_multi(M, X, n, 1)
    for i in range(n):
        out[i] = X[i, 0]


@jit
def _gpfl_node(
    q, v, prm, typ, sl, sc, tk, C, pidx, aidx, b2p, sig_th, w, Jb, M, h, pc, Jc, A11, X, jt,
    jb, K, aq, bq, au, bu,
):  # fmt: skip
    """One node's TS-PFL map q̈ = aq V + bq, u = au V + bu for the COM task (tk = TASK_COM,
    p = 2) or y = C q (tk = TASK_LINEAR, p = C.shape[0]); returns σ_min."""
    n = q.shape[0]
    p = jt.shape[0]
    _gterms(q, v, prm, typ, sl, sc, w, Jb, M, h, 1.0, -1.0, 1.0, pc, Jc)
    jv0 = 0.0
    jv1 = 0.0
    if tk == TASK_COM:
        # The COM from the chain's pivot (a rolling pivot's point moves: the COM relative to
        # it has the Jacobian Jc less the point's (radius, 0) in column 0, the same bias).
        x = pc[0] - sc[_J0X] - sc[_ROLL] * (q[0] - sc[_Q0REF])
        z = pc[1] - sc[_J0Z]
        Jc[0, 0] -= sc[_ROLL]
        r2 = x * x + z * z
        r = math.sqrt(r2)
        if r > sc[_REPS]:
            xd = 0.0
            zd = 0.0
            for i in range(n):
                xd += Jc[0, i] * v[i]
                zd += Jc[1, i] * v[i]
            for i in range(n):
                jt[0, i] = (z * Jc[0, i] - x * Jc[1, i]) / r2
                jt[1, i] = (x * Jc[0, i] + z * Jc[1, i]) / r
            cr = z * xd - x * zd
            dr = x * xd + z * zd
            jv0 = (z * pc[2] - x * pc[3]) / r2 - 2.0 * cr * dr / (r2 * r2)
            jv1 = (x * pc[2] + z * pc[3]) / r + cr * cr / (r2 * r)
        else:
            for i in range(n):
                jt[0, i] = 0.0
                jt[1, i] = 0.0
    else:
        for ri in range(p):
            for i in range(n):
                jt[ri, i] = C[ri, i]
    return _pfl_solve(M, h, jt, jv0, jv1, pidx, aidx, b2p, sig_th, A11, X, jb, K, aq, bq, au, bu)


@jit
def _gnull_space_term(r, M, X, jb, K, pidx, aidx, b2p, dq, bu):
    """Adds Theorem 2's (I - J̄⁺J̄) q̈2_ref (``r``) to a node's map, for p task rows."""
    n = M.shape[0]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    p = jb.shape[0]
    for c in range(nl):
        dq[aidx[c]] = r[c]
    for ri in range(p):
        t = 0.0
        for c in range(nl):
            t += jb[ri, c] * r[c]
        for c in range(nl):
            dq[aidx[c]] -= K[c, ri] * t
    for a in range(nm):
        t = 0.0
        for c in range(nl):
            t += X[a, c] * dq[aidx[c]]
        dq[pidx[a]] = -t
    for c in range(nl):
        i = aidx[c]
        t = 0.0
        for j in range(n):
            t += M[i, j] * dq[j]
        for k in range(na):
            bk = b2p[k, c]
            if bk != 0.0:
                bu[k] += bk * t


# ----------------------------------------------------------------------------------------------
# Row workers of the general path (rows [lo, hi), as in rows.py).


@jit_entry
def _gterms_rows(lo, hi, q, v, prm, typ, sl, sc, M, cv, tg, pc, Jc):
    n = q.shape[1]
    w = np.empty((_GNW, n))
    Jb = np.empty((n, n, 2))
    for b in range(lo, hi):
        _gterms(q[b], v[b], prm, typ, sl, sc, w, Jb, M[b], cv[b], 1.0, 0.0, 0.0, pc[b], Jc[b])
        _gterms(q[b], v[b], prm, typ, sl, sc, w, Jb, M[b], tg[b], 0.0, 1.0, 0.0, pc[b], Jc[b])


@jit_entry
def _gcom_state_rows(lo, hi, q, v, prm, typ, sl, sc, out):
    n = q.shape[1]
    mt = sc[_MTOT]
    w = np.empty((_GNW, n))
    for b in range(lo, hi):
        _gkin(q[b], v[b], prm, typ, sl, sc, w)
        ke = 0.0
        px = pz = vx = vz = 0.0
        for i in range(n):
            m = prm[_MASS, i]
            om = w[_OMG, i]
            ke += 0.5 * (m * (w[_VX, i] ** 2 + w[_VZ, i] ** 2) + prm[_ICM, i] * om * om)
            ke += 0.5 * prm[_REFL, i] * v[b, i] * v[b, i]
            px += m * w[_CX, i]
            pz += m * w[_CZ, i]
            vx += m * w[_VX, i]
            vz += m * w[_VZ, i]
        out[b, 0] = ke - (px * sc[_GX] + pz * sc[_GZ]) + sc[_E0]
        out[b, 1] = px / mt
        out[b, 2] = pz / mt
        out[b, 3] = vx / mt
        out[b, 4] = vz / mt


@jit_entry
def _gforward_rows(lo, hi, q, v, u, prm, typ, sl, sc, bmat, elim, out):
    n = q.shape[1]
    w = np.empty((_GNW, n))
    Jb = np.empty((n, n, 2))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    X = np.empty((n, 1))
    tau = np.empty(n)
    for b in range(lo, hi):
        _actuation(u[b], elim, bmat, tau)
        _gvdot(q[b], v[b], tau, prm, typ, sl, sc, w, Jb, M, h, pc, Jc, X, out[b])


@jit_entry
def _gintegrate_rows(
    lo, hi, q, v, u, hh, substeps, prm, typ, sl, sc, bmat, elim, qlo, qhi, qout, vout, ok
):
    """RK4 with B u held (as rows._integrate_rows) on the general dynamics."""
    n = q.shape[1]
    w = np.empty((_GNW, n))
    Jb = np.empty((n, n, 2))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    X = np.empty((n, 1))
    tau = np.empty(n)
    qs = np.empty(n)
    vs = np.empty(n)
    a = np.empty(n)
    sq = np.empty(n)
    sv = np.empty(n)
    for b in range(lo, hi):
        _actuation(u[b], elim, bmat, tau)
        qb = qout[b]
        vb = vout[b]
        for i in range(n):
            qb[i] = q[b, i]
            vb[i] = v[b, i]
        good = True
        for _ in range(substeps):
            for i in range(n):
                qs[i] = qb[i]
                vs[i] = vb[i]
                sq[i] = 0.0
                sv[i] = 0.0
            for st in range(4):
                _gvdot(qs, vs, tau, prm, typ, sl, sc, w, Jb, M, h, pc, Jc, X, a)
                wt = 2.0 if st == 1 or st == 2 else 1.0
                c = hh if st == 2 else 0.5 * hh
                for i in range(n):
                    sq[i] += wt * vs[i]
                    sv[i] += wt * a[i]
                    qs[i] = qb[i] + c * vs[i]
                    vs[i] = vb[i] + c * a[i]
            for i in range(n):
                qb[i] += hh / 6.0 * sq[i]
                vb[i] += hh / 6.0 * sv[i]
            if not _state_ok(qb, vb, qlo, qhi):
                good = False
                break
        ok[b] = good


@jit_entry
def _gpfl_rows(lo, hi, q, v, V, R, use_ref, prm, typ, sl, sc, tk, C, pidx, aidx, b2p, sig_th, tau, sig):  # fmt: skip  # noqa: E501
    n = q.shape[1]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    p = V.shape[1]
    w = np.empty((_GNW, n))
    Jb = np.empty((n, n, 2))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    A11 = np.empty((nm, nm))
    X = np.empty((nm, nl + 1))
    jt = np.empty((p, n))
    jb = np.empty((p, nl))
    K = np.empty((nl, p))
    aq = np.empty((n, p))
    bq = np.empty(n)
    au = np.empty((na, p))
    bu = np.empty(na)
    dq = np.empty(n)
    for b in range(lo, hi):
        sig[b] = _gpfl_node(
            q[b], v[b], prm, typ, sl, sc, tk, C, pidx, aidx, b2p, sig_th, w, Jb, M, h, pc, Jc,
            A11, X, jt, jb, K, aq, bq, au, bu,
        )  # fmt: skip
        if use_ref:
            _gnull_space_term(R[b], M, X, jb, K, pidx, aidx, b2p, dq, bu)
        for ia in range(V.shape[0]):
            for k in range(na):
                t = bu[k]
                for ri in range(p):
                    t += au[k, ri] * V[ia, ri]
                tau[b, ia, k] = t


@jit_entry
def _gpfl_integrate_rows(
    lo, hi, q, v, vsel, hh, substeps, prm, typ, sl, sc, tk, C, pidx, aidx, b2p, sig_th, elim,
    qlo, qhi, qout, vout, ok, ratio,
):  # fmt: skip
    """RK4 under the TS-PFL law (as rows._pfl_integrate_rows) on the general path."""
    n = q.shape[1]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    p = vsel.shape[1]
    w = np.empty((_GNW, n))
    Jb = np.empty((n, n, 2))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    A11 = np.empty((nm, nm))
    X = np.empty((nm, nl + 1))
    jt = np.empty((p, n))
    jb = np.empty((p, nl))
    K = np.empty((nl, p))
    aq = np.empty((n, p))
    bq = np.empty(n)
    au = np.empty((na, p))
    bu = np.empty(na)
    qs = np.empty(n)
    vs = np.empty(n)
    a = np.empty(n)
    sq = np.empty(n)
    sv = np.empty(n)
    for b in range(lo, hi):
        qb = qout[b]
        vb = vout[b]
        for i in range(n):
            qb[i] = q[b, i]
            vb[i] = v[b, i]
        good = True
        rmax = 0.0
        for _ in range(substeps):
            for i in range(n):
                qs[i] = qb[i]
                vs[i] = vb[i]
                sq[i] = 0.0
                sv[i] = 0.0
            for st in range(4):
                _gpfl_node(
                    qs, vs, prm, typ, sl, sc, tk, C, pidx, aidx, b2p, sig_th, w, Jb, M, h, pc,
                    Jc, A11, X, jt, jb, K, aq, bq, au, bu,
                )  # fmt: skip
                for i in range(n):
                    t = bq[i]
                    for ri in range(p):
                        t += aq[i, ri] * vsel[b, ri]
                    a[i] = t
                for k in range(na):
                    if math.isfinite(elim[k]):
                        t = bu[k]
                        for ri in range(p):
                            t += au[k, ri] * vsel[b, ri]
                        r = abs(t) / elim[k]
                        if not r <= rmax:
                            rmax = r
                wt = 2.0 if st == 1 or st == 2 else 1.0
                c = hh if st == 2 else 0.5 * hh
                for i in range(n):
                    sq[i] += wt * vs[i]
                    sv[i] += wt * a[i]
                    qs[i] = qb[i] + c * vs[i]
                    vs[i] = vb[i] + c * a[i]
            for i in range(n):
                qb[i] += hh / 6.0 * sq[i]
                vb[i] += hh / 6.0 * sv[i]
            if not _state_ok(qb, vb, qlo, qhi):
                good = False
                break
        ok[b] = good
        ratio[b] = rmax
