"""Forward dynamics of a block of rows at once, stored link-major, for the rollout's hot loop.

:func:`~tspfl_drake.dynamics.blocks._vdot` computes one row (one state) at a time: its loops
run over the chain's links, a handful of iterations with a dependency from each to the next,
so the CPU's vector units stay idle. :func:`_vdot_block` computes the same recursion for up to
:data:`BLOCK_ROWS` rows together, with every per-link quantity stored as a row of an
``(n, m)`` array: its innermost loops run over the rows, which are independent, and LLVM
vectorizes them (about 2x faster per row than row by row on this machine, see
benchmarks/bench_kernel.py).

Each row sees exactly the operations of :func:`~tspfl_drake.dynamics.blocks._vdot`, in the same
order, with no fastmath: the results are the same to the bit (a test compares them, rows with
angles beyond the reduced sin/cos's range, rows that overflow and chains longer than the
workspace's accumulator rows included).
"""

from __future__ import annotations

import math

from tspfl_drake.dynamics.blocks import (
    _DAMP,
    _DX,
    _DZ,
    _GAM,
    _GX,
    _GZ,
    _ICM,
    _LX,
    _LZ,
    _MASS,
    _REFL,
    _ROLL,
    _S,
    _sincos_reduced,
    jit,
)

#: Rows per block: enough for the vector loops, few enough that a block's work arrays
#: (about 30 rows of this many doubles per link) stay in the CPU's first-level caches.
BLOCK_ROWS = 64

# Rows of the block workspace W (shape (_NWB, max(n, _NACC), BLOCK_ROWS)): W[0, k] holds the
# per-row accumulators, W[1..] the per-link quantities (rows of a link in W[k, i]).
_ACC, _RDX, _RDZ, _RLX, _RLZ, _OM, _U0, _U1, _U2, _DI, _UI = range(11)
_NWB = 11
# Accumulators in W[_ACC]: the angle and rate sums, the articulated inertia and bias force of
# the backward sweep, and the spatial acceleration of the forward sweep.
_TH, _OMS, _A00, _A01, _A02, _A11, _A12, _A22, _P0, _P1, _P2, _AL, _AX, _AZ = range(14)
_NACC = 14


@jit
def _vdot_block(m, qs, vs, tau, prm, sc, out, W):
    """out[:, :m] := v̇ of rows 0..m-1 of the link-major states qs, vs (n x BLOCK_ROWS) under the
    generalized forces tau (n x BLOCK_ROWS): :func:`~tspfl_drake.dynamics.blocks._vdot` row by
    row. ``W`` is the block workspace (see :data:`_NWB`)."""
    n = qs.shape[0]
    roll = sc[_ROLL]  # a rolling first joint (blocks._vdot)
    acc = W[_ACC]
    th = acc[_TH]
    oms = acc[_OMS]
    for b in range(m):
        th[b] = 0.0
        oms[b] = 0.0
    # Kinematics (blocks._kinematics_py): the rotated offsets and the absolute rates.
    for i in range(n):
        s_ = prm[_S, i]
        g_ = prm[_GAM, i]
        dx = prm[_DX, i]
        dz = prm[_DZ, i]
        lx = prm[_LX, i]
        lz = prm[_LZ, i]
        rdx = W[_RDX, i]
        rdz = W[_RDZ, i]
        rlx = W[_RLX, i]
        rlz = W[_RLZ, i]
        omi = W[_OM, i]
        qi = qs[i]
        vi = vs[i]
        for b in range(m):
            t = th[b] + (g_ + s_ * qi[b])
            th[b] = t
            o = oms[b] + s_ * vi[b]
            oms[b] = o
            omi[b] = o
            # Out of range (or NaN): a harmless argument, overwritten by the pass below.
            s, c = _sincos_reduced(t if abs(t) < 1e5 else 0.0)
            rdx[b] = c * dx + s * dz
            rdz[b] = -s * dx + c * dz
            rlx[b] = c * lx + s * lz
            rlz[b] = -s * lx + c * lz
        for b in range(m):  # beyond the reduced range (or NaN): libm, as blocks._sincos does
            t = th[b]
            if not abs(t) < 1e5:
                s = math.sin(t)
                c = math.cos(t)
                rdx[b] = c * dx + s * dz
                rdz[b] = -s * dx + c * dz
                rlx[b] = c * lx + s * lz
                rlz[b] = -s * lx + c * lz
    # Backward sweep: articulated inertia (a00 .. a22) and bias force (p0 .. p2) per row.
    a00 = acc[_A00]
    a01 = acc[_A01]
    a02 = acc[_A02]
    a11 = acc[_A11]
    a12 = acc[_A12]
    a22 = acc[_A22]
    p0 = acc[_P0]
    p1 = acc[_P1]
    p2 = acc[_P2]
    for b in range(m):
        a00[b] = 0.0
        a01[b] = 0.0
        a02[b] = 0.0
        a11[b] = 0.0
        a12[b] = 0.0
        a22[b] = 0.0
        p0[b] = 0.0
        p1[b] = 0.0
        p2[b] = 0.0
    for i in range(n - 1, -1, -1):
        mi = prm[_MASS, i]
        icm = prm[_ICM, i]
        si = prm[_S, i]
        refl = prm[_REFL, i]
        damp = prm[_DAMP, i]
        rdx_ = W[_RDX, i]
        rdz_ = W[_RDZ, i]
        om_ = W[_OM, i]
        u0 = W[_U0, i]
        u1 = W[_U1, i]
        u2 = W[_U2, i]
        di = W[_DI, i]
        ui_ = W[_UI, i]
        ti = tau[i]
        vi = vs[i]
        k = i - 1 if i > 0 else 0
        omp_ = W[_OM, k]
        rlxp = W[_RLX, k]
        rlzp = W[_RLZ, k]
        rolls = i == 0 and roll != 0.0
        for b in range(m):
            rdx = rdx_[b]
            rdz = rdz_[b]
            om = om_[b]
            A00 = a00[b] + (icm + mi * (rdx * rdx + rdz * rdz))
            A01 = a01[b] + mi * rdz
            A02 = a02[b] - mi * rdx
            A11 = a11[b] + mi
            A12 = a12[b]
            A22 = a22[b] + mi
            P0 = p0[b]
            P1 = p1[b] - mi * om * om * rdx
            P2 = p2[b] - mi * om * om * rdz
            d = A00 + refl
            ui = ti[b] - damp * vi[b] - si * P0
            u0[b] = si * A00
            u1[b] = si * A01
            u2[b] = si * A02
            if rolls:
                u0[b] += roll * A01
                u1[b] += roll * A11
                u2[b] += roll * A12
                d += roll * (2.0 * si * A01 + roll * A11)
                ui -= roll * P1
            inv = 1.0 / d
            di[b] = inv
            ui_[b] = ui
            if i > 0:
                b00 = A00 - A00 * A00 * inv
                b01 = A01 - A00 * A01 * inv
                b02 = A02 - A00 * A02 * inv
                b11 = A11 - A01 * A01 * inv
                b12 = A12 - A01 * A02 * inv
                b22 = A22 - A02 * A02 * inv
                uo = ui * inv * si
                omp = omp_[b]
                rlx = rlxp[b]
                rlz = rlzp[b]
                cx = -omp * omp * rlx
                cz = -omp * omp * rlz
                q0 = P0 + b01 * cx + b02 * cz + A00 * uo
                q1 = P1 + b11 * cx + b12 * cz + A01 * uo
                q2 = P2 + b12 * cx + b22 * cz + A02 * uo
                ex = rlz
                ez = -rlx
                t1 = b01 + ex * b11 + ez * b12
                t2 = b02 + ex * b12 + ez * b22
                a00[b] = b00 + ex * b01 + ez * b02 + ex * t1 + ez * t2
                a01[b] = t1
                a02[b] = t2
                a11[b] = b11
                a12[b] = b12
                a22[b] = b22
                p0[b] = q0 + ex * q1 + ez * q2
                p1[b] = q1
                p2[b] = q2
    # Forward sweep from the base acceleration (0, -g) at J_1.
    al = acc[_AL]
    ax = acc[_AX]
    az = acc[_AZ]
    gx = -sc[_GX]
    gz = -sc[_GZ]
    for b in range(m):
        al[b] = 0.0
        ax[b] = gx
        az[b] = gz
    for i in range(n):
        si = prm[_S, i]
        u0 = W[_U0, i]
        u1 = W[_U1, i]
        u2 = W[_U2, i]
        di = W[_DI, i]
        ui_ = W[_UI, i]
        oi = out[i]
        k = i - 1 if i > 0 else 0
        omp_ = W[_OM, k]
        rlxp = W[_RLX, k]
        rlzp = W[_RLZ, k]
        rolls = i == 0 and roll != 0.0
        for b in range(m):
            AL = al[b]
            AX = ax[b]
            AZ = az[b]
            if i > 0:
                omp = omp_[b]
                rlx = rlxp[b]
                rlz = rlzp[b]
                AX += AL * rlz - omp * omp * rlx
                AZ += -AL * rlx - omp * omp * rlz
            qdd = (ui_[b] - (u0[b] * AL + u1[b] * AX + u2[b] * AZ)) * di[b]
            oi[b] = qdd
            al[b] = AL + si * qdd
            ax[b] = AX + roll * qdd if rolls else AX
            az[b] = AZ
