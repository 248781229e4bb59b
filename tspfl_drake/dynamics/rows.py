"""The kernel's row workers: each computes rows [lo, hi) of a batch, allocating its scratch
once, and releases the GIL (:mod:`~tspfl_drake.dynamics.threads` runs parts of a batch on
several threads at once). Rows are independent, so a result never depends on how a batch is
split.
"""

from __future__ import annotations

import math

import numpy as np

from tspfl_drake.dynamics.blocked import _NACC, _NWB, BLOCK_ROWS, _vdot_block
from tspfl_drake.dynamics.blocks import (
    _E0,
    _GX,
    _GZ,
    _ICM,
    _J0X,
    _J0Z,
    _MASS,
    _MTOT,
    _NW,
    _OM,
    _Q0REF,
    _RDX,
    _RDZ,
    _REFL,
    _RLX,
    _RLZ,
    _ROLL,
    _actuation,
    _com_terms,
    _composite,
    _gen_forces,
    _kinematics,
    _mass_matrix,
    _pfl_solve,
    _pfl_terms,
    _rolling_terms,
    _state_ok,
    _vdot,
    jit,
    jit_entry,
)


@jit_entry
def _terms_rows(lo, hi, q, v, prm, sc, M, cv, tg, pc, Jc):
    n = q.shape[1]
    w = np.empty((_NW, n))
    for b in range(lo, hi):
        _kinematics(q[b], v[b], prm, sc, w)
        _composite(prm, w)
        _mass_matrix(prm, w, M[b])
        _gen_forces(v[b], prm, sc, w, 1.0, 0.0, 0.0, cv[b])
        _gen_forces(v[b], prm, sc, w, 0.0, 1.0, 0.0, tg[b])
        _com_terms(v[b], prm, sc, w, pc[b], Jc[b])
        if sc[_ROLL] != 0.0:
            _rolling_terms(q[b], prm, sc, w, M[b], cv[b], tg[b], pc[b], Jc[b])


@jit_entry
def _com_state_rows(lo, hi, q, v, prm, sc, out):
    """Energy, COM position and COM velocity for rows [lo, hi) in one O(n) outward sweep."""
    n = q.shape[1]
    mt = sc[_MTOT]
    w = np.empty((_NW, n))
    for b in range(lo, hi):
        _kinematics(q[b], v[b], prm, sc, w)
        jx = sc[_J0X]  # joint point J_i and its velocity
        jz = sc[_J0Z]
        jvx = 0.0
        jvz = 0.0
        if sc[_ROLL] != 0.0:  # a rolling first joint's point moves along x
            jx += sc[_ROLL] * (q[b, 0] - sc[_Q0REF])
            jvx = sc[_ROLL] * v[b, 0]
        ke = 0.0
        px = pz = vx = vz = 0.0
        for i in range(n):
            om = w[_OM, i]
            rdx = w[_RDX, i]
            rdz = w[_RDZ, i]
            m = prm[_MASS, i]
            cvx = jvx + om * rdz  # ω ŷ × (R d_i) = ω (r_z, -r_x)
            cvz = jvz - om * rdx
            ke += 0.5 * (m * (cvx * cvx + cvz * cvz) + prm[_ICM, i] * om * om)
            ke += 0.5 * prm[_REFL, i] * v[b, i] * v[b, i]
            px += m * (jx + rdx)
            pz += m * (jz + rdz)
            vx += m * cvx
            vz += m * cvz
            jx += w[_RLX, i]
            jz += w[_RLZ, i]
            jvx += om * w[_RLZ, i]
            jvz -= om * w[_RLX, i]
        out[b, 0] = ke - (px * sc[_GX] + pz * sc[_GZ]) + sc[_E0]
        out[b, 1] = px / mt
        out[b, 2] = pz / mt
        out[b, 3] = vx / mt
        out[b, 4] = vz / mt


@jit_entry
def _forward_dynamics_rows(lo, hi, q, v, u, prm, sc, bmat, elim, out):
    n = q.shape[1]
    w = np.empty((_NW, n))
    tau = np.empty(n)
    for b in range(lo, hi):
        _actuation(u[b], elim, bmat, tau)
        _vdot(q[b], v[b], tau, prm, sc, w, out[b])


@jit_entry
def _integrate_rows(lo, hi, q, v, u, hh, substeps, prm, sc, bmat, elim, qlo, qhi, qout, vout, ok):
    """RK4 with B u held for rows [lo, hi); stops a row at the first substep end out of limits.

    The rows go through in blocks of BLOCK_ROWS, stored link-major (:mod:`~tspfl_drake.
    dynamics.blocked`): every row gets the arithmetic of RK4 on blocks._vdot row by row, to the
    bit; a row that has stopped keeps its state while the rest of its block goes on."""
    n = q.shape[1]
    m0 = BLOCK_ROWS
    W = np.empty((_NWB, max(n, _NACC), m0))
    qb = np.empty((n, m0))
    vb = np.empty((n, m0))
    qs = np.empty((n, m0))
    vs = np.empty((n, m0))
    sq = np.empty((n, m0))
    sv = np.empty((n, m0))
    a = np.empty((n, m0))
    tau = np.empty((n, m0))
    live = np.empty(m0, dtype=np.bool_)
    taurow = np.empty(n)
    h6 = hh / 6.0
    for start in range(lo, hi, m0):
        m = min(m0, hi - start)
        for j in range(m):
            b = start + j
            _actuation(u[b], elim, bmat, taurow)
            for i in range(n):
                tau[i, j] = taurow[i]
                qb[i, j] = q[b, i]
                vb[i, j] = v[b, i]
            live[j] = True
        for _ in range(substeps):
            for i in range(n):
                for j in range(m):
                    qs[i, j] = qb[i, j]
                    vs[i, j] = vb[i, j]
                    sq[i, j] = 0.0
                    sv[i, j] = 0.0
            for st in range(4):  # stages k1..k4
                _vdot_block(m, qs, vs, tau, prm, sc, a, W)
                wt = 2.0 if st == 1 or st == 2 else 1.0
                c = hh if st == 2 else 0.5 * hh
                for i in range(n):
                    for j in range(m):
                        sq[i, j] += wt * vs[i, j]
                        sv[i, j] += wt * a[i, j]
                        qs[i, j] = qb[i, j] + c * vs[i, j]
                        vs[i, j] = vb[i, j] + c * a[i, j]
            for i in range(n):
                for j in range(m):
                    if live[j]:
                        qb[i, j] += h6 * sq[i, j]
                        vb[i, j] += h6 * sv[i, j]
            going = False
            for j in range(m):
                if live[j] and not _state_ok(qb[:, j], vb[:, j], qlo, qhi):
                    live[j] = False
                going = going or live[j]
            if not going:
                break
        for j in range(m):
            b = start + j
            for i in range(n):
                qout[b, i] = qb[i, j]
                vout[b, i] = vb[i, j]
            ok[b] = live[j]


@jit_entry
def _pfl_rows(lo, hi, q, v, V, R, use_ref, prm, sc, pidx, aidx, b2p, sig_th, tau, sig):
    """Torques of nodes lo..hi-1 under every action; with ``use_ref`` plus Theorem 2's
    null-space reference R[b] (nl,) of every node (R is ignored otherwise)."""
    n = q.shape[1]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    w = np.empty((_NW, n))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    A11 = np.empty((nm, nm))
    X = np.empty((nm, nl + 1))
    jt = np.empty((2, n))
    jb = np.empty((2, nl))
    K = np.empty((nl, 2))
    aq = np.empty((n, 2))
    bq = np.empty(n)
    au = np.empty((na, 2))
    bu = np.empty(na)
    dq = np.empty(n)
    for b in range(lo, hi):
        jv0, jv1 = _pfl_terms(q[b], v[b], prm, sc, w, M, h, pc, Jc, jt)
        sig[b] = _pfl_solve(M, h, jt, jv0, jv1, pidx, aidx, b2p, sig_th, A11, X, jb, K, aq, bq, au, bu)  # fmt: skip  # noqa: E501
        if use_ref:
            _null_space_term(R[b], M, X, jb, K, pidx, aidx, b2p, dq, bu)
        for ia in range(V.shape[0]):
            v0 = V[ia, 0]
            v1 = V[ia, 1]
            for k in range(na):
                tau[b, ia, k] = au[k, 0] * v0 + au[k, 1] * v1 + bu[k]


@jit
def _null_space_term(r, M, X, jb, K, pidx, aidx, b2p, dq, bu):
    """Adds Theorem 2's α (I - J̄⁺J̄) q̈2_ref (``r``, α folded in) to a node's map (bu).

    δq̈2 = r - K (J̄ r), δq̈1 = -M11⁻¹ M12 δq̈2 (= -X12 δq̈2), δτ2 = [M21 M22] δq̈, δu = B2⁺ δτ2;
    ``dq`` is scratch (n,). The task acceleration is unchanged: J̄ δq̈2 = 0 exactly where λ = 0.
    """
    n = M.shape[0]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    t0 = 0.0
    t1 = 0.0
    for c in range(nl):
        t0 += jb[0, c] * r[c]
        t1 += jb[1, c] * r[c]
    for c in range(nl):
        dq[aidx[c]] = r[c] - (K[c, 0] * t0 + K[c, 1] * t1)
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


@jit_entry
def _pfl_integrate_rows(
    lo,
    hi,
    q,
    v,
    vsel,
    hh,
    substeps,
    prm,
    sc,
    pidx,
    aidx,
    b2p,
    sig_th,
    elim,
    qlo,
    qhi,
    qout,
    vout,
    ok,
    ratio,
):
    """RK4 under the TS-PFL law, re-evaluated at every stage for the held command."""
    n = q.shape[1]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    w = np.empty((_NW, n))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    A11 = np.empty((nm, nm))
    X = np.empty((nm, nl + 1))
    jt = np.empty((2, n))
    jb = np.empty((2, nl))
    K = np.empty((nl, 2))
    aq = np.empty((n, 2))
    bq = np.empty(n)
    au = np.empty((na, 2))
    bu = np.empty(na)
    qs = np.empty(n)
    vs = np.empty(n)
    a = np.empty(n)
    sq = np.empty(n)
    sv = np.empty(n)
    for b in range(lo, hi):
        c0 = vsel[b, 0]
        c1 = vsel[b, 1]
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
            for st in range(4):  # stages k1..k4
                jv0, jv1 = _pfl_terms(qs, vs, prm, sc, w, M, h, pc, Jc, jt)
                _pfl_solve(M, h, jt, jv0, jv1, pidx, aidx, b2p, sig_th, A11, X, jb, K, aq, bq, au, bu)  # fmt: skip  # noqa: E501
                for i in range(n):
                    a[i] = aq[i, 0] * c0 + aq[i, 1] * c1 + bq[i]
                for k in range(na):
                    if math.isfinite(elim[k]):
                        r = abs(au[k, 0] * c0 + au[k, 1] * c1 + bu[k]) / elim[k]
                        if not r <= rmax:  # also keeps a NaN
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
