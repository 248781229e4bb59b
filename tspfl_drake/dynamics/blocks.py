"""The kernel's compiled per-element building blocks (kinematics, composite inertia, mass
matrix, generalized forces, COM terms, articulated-body forward dynamics, the damped
pseudo-inverse and one node's TS-PFL map). The mathematics is in the package docstring
(:mod:`tspfl_drake.dynamics`); the loops over a batch's rows are in
:mod:`~tspfl_drake.dynamics.rows`.

Every function takes its scratch arrays from the caller: a row worker allocates one workspace
and passes it down, so nothing here allocates.

Compile time is what the first run pays: numba's type inference and lowering (in Python, per
statement compiled), then LLVM, which optimizes and generates a callee's machine code once for
the callee and again inside each caller that links it. So the blocks that several callers share
(the kinematics, the node terms :func:`_pfl_terms`, the solve :func:`_pfl_solve`) are compiled
functions their callers call, with no Python or C wrapper (``jit``: nothing calls them from
Python, and a wrapper's argument unboxing is compiled code too). The small helpers (the Cholesky
solve, the pseudo-inverses, the composite inertia, mass matrix, forces and COM terms) are
inlined by numba (``jit_inline``): as functions of their own they were compiled once for
themselves and then optimized again inside each caller. The blocks of the rollout's inner loop
(:func:`_sincos`, the kinematics, :func:`_vdot`, :func:`_actuation`, :func:`_state_ok`) are
inlined too, because there a call would cost as much as the work (a call's reference counting of
its array arguments: calling the kinematics from the rollout made it 10-15 % slower). None of
this changes a result: without fastmath every operation rounds as written (no reassociation, no
fused multiply-add), inlined or called.
"""

from __future__ import annotations

import math

from numba import njit

from tspfl_drake.dynamics import cache

#: Every kernel module's cache entries carry one stamp of all their sources (a change to a
#: callee in another module recompiles its callers; numba alone would load them stale).
cache.install()

#: Below this fraction of the chain's reach the COM distance r counts as zero (task singular).
COM_RADIUS_EPS = 1e-9

#: How every kernel function is compiled: cached on disk (the first run compiles, later runs
#: load), IEEE arithmetic (no fastmath), and NaN/inf rather than an exception on a division by
#: zero, as numpy does. Called only from compiled code: no wrappers for Python or C callers
#: (their argument unboxing would be compiled code too; see the module docstring). Calling one
#: from Python would crash the interpreter, not raise (numba has no entry point to call):
#: tests/test_kernel.py checks that nothing outside compiled code calls a ``jit`` function.
jit = njit(
    cache=True,
    fastmath=False,
    error_model="numpy",
    no_cpython_wrapper=True,
    no_cfunc_wrapper=True,
)
#: The entry points called from Python: the same, with their wrappers, and releasing the GIL
#: so that several threads can run them on parts of one batch
#: (:mod:`~tspfl_drake.dynamics.threads`).
jit_entry = njit(cache=True, fastmath=False, error_model="numpy", nogil=True)
#: Blocks numba inlines into their callers: the rollout's inner loop (forward dynamics at every
#: RK4 stage), where a call would cost as much as the work, and the small helpers.
jit_inline = njit(cache=True, fastmath=False, error_model="numpy", inline="always")


# Rows of the per-link parameter table `prm` (shape (_NPRM, n)).
_S, _GAM, _LX, _LZ, _DX, _DZ, _MASS, _MSUF, _ICM, _REFL, _DAMP = range(11)
_NPRM = 11
# Entries of the scalar parameter vector `sc`.
# _E0: the potential energy of the bodies welded to the world (a constant of the plant's energy).
# _ROLL, _Q0REF: a rolling first joint's radius and reference angle (0 = pinned; see _vdot).
_J0X, _J0Z, _GX, _GZ, _MTOT, _REPS, _E0, _ROLL, _Q0REF = range(9)
_NSC = 9
# Rows of the per-link workspace `w` (shape (_NW, n)).
_RDX, _RDZ, _RLX, _RLZ, _AX, _AZ, _HX, _HZ, _IC, _OM, _U0, _U1, _U2, _DI, _UI = range(15)
_NW = 15


# ----------------------------------------------------------------------------------------------
# Per-element building blocks (compiled; called inside the batched kernels).


# sin and cos together with one argument reduction (musl's __rem_pio2 medium case and its
# __sin/__cos kernels, to within an ulp or two): libm's separate sin and cos would be the
# largest single cost of a dynamics evaluation. Beyond |x| < 1e5 we fall back to libm.
_TOINT = 1.5 / 2.220446049250313e-16
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of π/2
_PIO2_1T = 6.07710050650619224932e-11  # π/2 - _PIO2_1
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@jit_inline
def _sincos(x):
    """(sin x, cos x)."""
    if not abs(x) < 1e5:
        return math.sin(x), math.cos(x)
    return _sincos_reduced(x)


@jit_inline
def _sincos_reduced(x):
    """(sin x, cos x) for |x| < 1e5 (no branch on x: it vectorizes over a block of rows)."""
    fn = x * _INVPIO2 + _TOINT - _TOINT  # nearest integer (round-half-even)
    r = x - fn * _PIO2_1  # exact
    wt = fn * _PIO2_1T
    y0 = r - wt
    y1 = (r - y0) - wt
    z = y0 * y0
    ww = z * z
    rs = _S2 + z * (_S3 + z * _S4) + z * ww * (_S5 + z * _S6)
    vs = z * y0
    sn = y0 - ((z * (0.5 * y1 - vs * rs) - y1) - vs * _S1)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + ww * ww * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    wc = 1.0 - hz
    cs = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1))
    # Quadrant k = fn mod 4 without branches: (sin, cos) = (sn, cs), (cs, -sn), (-sn, -cs),
    # (-cs, sn).
    k = int(fn)
    odd = k & 1
    ss = 1.0 - (k & 2)
    sc = 1.0 - ((k + 1) & 2)
    a = cs if odd else sn
    b = sn if odd else cs
    return ss * a, sc * b


def _kinematics_py(q, v, prm, sc, w):
    """Fills the rotated offsets R(θ_i) d_i, R(θ_i) ℓ_i and the v̇ = 0 COM accelerations."""
    n = q.shape[0]
    th = 0.0
    om = 0.0
    ajx = 0.0  # velocity-product acceleration of the current joint point
    ajz = 0.0
    for i in range(n):
        th += prm[_GAM, i] + prm[_S, i] * q[i]
        om += prm[_S, i] * v[i]
        s, c = _sincos(th)
        dx = prm[_DX, i]
        dz = prm[_DZ, i]
        lx = prm[_LX, i]
        lz = prm[_LZ, i]
        rdx = c * dx + s * dz
        rdz = -s * dx + c * dz
        rlx = c * lx + s * lz
        rlz = -s * lx + c * lz
        w[_RDX, i] = rdx
        w[_RDZ, i] = rdz
        w[_RLX, i] = rlx
        w[_RLZ, i] = rlz
        w[_OM, i] = om
        w2 = om * om
        w[_AX, i] = ajx - w2 * rdx
        w[_AZ, i] = ajz - w2 * rdz
        ajx -= w2 * rlx
        ajz -= w2 * rlz


#: The kinematics, compiled once and called (the node terms, the energy) ... (both come from
#: one source function, so numba names both ``_kinematics_py``; only this one is ever compiled
#: on its own and cached, the inlined one exists only inside ``_vdot``)
_kinematics = jit(_kinematics_py)
#: ... and inlined into the rollout's forward dynamics, where a call costs 10-15 % of the
#: rollout (benchmarks/bench_kernel.py).
_kinematics_inline = jit_inline(_kinematics_py)


@jit_inline
def _composite(prm, w):
    """Backward sweep: composite first moments h_k (rows _HX, _HZ) and inertias Ic_k about J_k."""
    n = w.shape[1]
    hx = 0.0
    hz = 0.0
    ic = 0.0
    for k in range(n - 1, -1, -1):
        m = prm[_MASS, k]
        mo = prm[_MSUF, k + 1] if k + 1 < n else 0.0  # mass outboard of joint k+1
        rdx = w[_RDX, k]
        rdz = w[_RDZ, k]
        rlx = w[_RLX, k]
        rlz = w[_RLZ, k]
        # Shift the outboard composite from J_{k+1} to J_k = J_{k+1} - R ℓ_k, then add body k.
        ic = (
            prm[_ICM, k]
            + m * (rdx * rdx + rdz * rdz)
            + ic
            + 2.0 * (rlx * hx + rlz * hz)
            + mo * (rlx * rlx + rlz * rlz)
        )
        hx = m * rdx + mo * rlx + hx
        hz = m * rdz + mo * rlz + hz
        w[_HX, k] = hx
        w[_HZ, k] = hz
        w[_IC, k] = ic


@jit_inline
def _mass_matrix(prm, w, M):
    """M_jk = s_j s_k [Ic_k + (J_k - J_j) · h_k] (j <= k), reflected inertia on the diagonal."""
    n = w.shape[1]
    for k in range(n):
        ick = w[_IC, k]
        hx = w[_HX, k]
        hz = w[_HZ, k]
        sk = prm[_S, k]
        M[k, k] = ick + prm[_REFL, k]
        dx = 0.0
        dz = 0.0
        for j in range(k - 1, -1, -1):
            dx += w[_RLX, j]
            dz += w[_RLZ, j]
            val = prm[_S, j] * sk * (ick + dx * hx + dz * hz)
            M[j, k] = val
            M[k, j] = val


@jit_inline
def _gen_forces(v, prm, sc, w, kv, kg, kd, out):
    """out_j = s_j Σ_{i>=j} ((c_i - J_j) × m_i (kv c̈_i + kg g))_y + kd d_j v_j (backward sweep).

    (kv, kg, kd) = (1, -1, 1) gives h = C v - τ_g + D v, (1, 0, 0) gives C v, (0, 1, 0) τ_g.
    """
    n = w.shape[1]
    gx = kg * sc[_GX]
    gz = kg * sc[_GZ]
    fx = 0.0  # force of the outboard bodies
    fz = 0.0
    mom = 0.0  # their moment about the current joint
    for j in range(n - 1, -1, -1):
        m = prm[_MASS, j]
        bx = m * (kv * w[_AX, j] + gx)
        bz = m * (kv * w[_AZ, j] + gz)
        mom += (w[_RDZ, j] * bx - w[_RDX, j] * bz) + (w[_RLZ, j] * fx - w[_RLX, j] * fz)
        fx += bx
        fz += bz
        out[j] = prm[_S, j] * mom + kd * prm[_DAMP, j] * v[j]


@jit_inline
def _com_terms(v, prm, sc, w, pc, Jc):
    """COM position, Jacobian (2 x n, wrt v) and bias J̇_c v; returns (x, z, ax, az)."""
    n = w.shape[1]
    mt = sc[_MTOT]
    ax = 0.0
    az = 0.0
    for i in range(n):
        ax += prm[_MASS, i] * w[_AX, i]
        az += prm[_MASS, i] * w[_AZ, i]
        Jc[0, i] = prm[_S, i] * w[_HZ, i] / mt
        Jc[1, i] = -prm[_S, i] * w[_HX, i] / mt
    pc[0] = sc[_J0X] + w[_HX, 0] / mt
    pc[1] = sc[_J0Z] + w[_HZ, 0] / mt
    pc[2] = ax / mt
    pc[3] = az / mt


@jit_inline
def _rolling_mass(prm, sc, w, M):
    """A rolling first joint's additions (radius r = ``sc[_ROLL]``) to the pinned chain's mass
    matrix: every point also moves by (r, 0) per unit v_0, so M_00 gains
    2 r s_0 h_0,z + r² m_tot and M_0k (k >= 1) gains r s_k h_k,z."""
    n = w.shape[1]
    r = sc[_ROLL]
    M[0, 0] += r * (2.0 * prm[_S, 0] * w[_HZ, 0] + r * sc[_MTOT])
    for k in range(1, n):
        val = r * prm[_S, k] * w[_HZ, k]
        M[0, k] += val
        M[k, 0] += val


@jit_inline
def _rolling_force(prm, sc, w, kv, kg):
    """A rolling first joint's addition to generalized force 0 of :func:`_gen_forces` with the
    same (kv, kg): r times the bodies' total force in x, Σ m_i (kv c̈_i,x + kg g_x). J_1 has no
    velocity-product acceleration, so the other forces are the pinned chain's."""
    fx = 0.0
    for i in range(w.shape[1]):
        fx += prm[_MASS, i] * (kv * w[_AX, i] + kg * sc[_GX])
    return sc[_ROLL] * fx


@jit_inline
def _rolling_terms(q, prm, sc, w, M, cv, tg, pc, Jc):
    """A rolling first joint's additions to the pinned chain's M, C v, τ_g and COM terms
    (:func:`_rolling_mass`, :func:`_rolling_force`): the COM moves by r (q_0 - q0_ref) in x and
    its Jacobian's column 0 by (r, 0); its bias is the pinned chain's."""
    _rolling_mass(prm, sc, w, M)
    cv[0] += _rolling_force(prm, sc, w, 1.0, 0.0)
    tg[0] += _rolling_force(prm, sc, w, 0.0, 1.0)
    pc[0] += sc[_ROLL] * (q[0] - sc[_Q0REF])
    Jc[0, 0] += sc[_ROLL]


@jit_inline
def _vdot(q, v, tau_u, prm, sc, w, out):
    """Forward dynamics v̇ = M⁻¹ (B u - h) by the articulated-body algorithm, O(n).

    Planar spatial vectors at a joint point, world-aligned: motions (α, a_x, a_z), forces
    (τ_y, f_x, f_z). Body i's inertia at J_i is [[I_i + m|R d_i|², m e(R d_i)ᵀ], [m e(R d_i),
    m I₂]] with e(r) = ŷ × r = (r_z, -r_x); joint i's motion subspace is (s_i, 0, 0); moving
    the reference point from J_i to J_{i+1} = J_i + R ℓ_i maps a motion (α, a) to
    (α, a + α e(R ℓ_i)); gravity enters as the base acceleration -g.

    A rolling first joint (radius r = ``sc[_ROLL]`` > 0, s_0 = +1) moves its point J_1 along x
    by r per radian: its motion subspace is (1, r, 0), with no velocity-product term (J_1's
    acceleration is (r q̈_0, 0)), so only joint 0's U = IA S, D = Sᵀ IA S and u = τ - Sᵀ p
    change, and the forward sweep adds r q̈_0 to J_1's acceleration.
    """
    n = q.shape[0]
    roll = sc[_ROLL]
    _kinematics_inline(q, v, prm, sc, w)
    # Backward sweep: articulated inertia (a00, a01, a02, a11, a12, a22) and bias force.
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    p0 = p1 = p2 = 0.0
    for i in range(n - 1, -1, -1):
        m = prm[_MASS, i]
        rdx = w[_RDX, i]
        rdz = w[_RDZ, i]
        om = w[_OM, i]
        # Add body i's own inertia and velocity-product force (0, -m ω² R d_i) at J_i.
        a00 += prm[_ICM, i] + m * (rdx * rdx + rdz * rdz)
        a01 += m * rdz
        a02 -= m * rdx
        a11 += m
        a22 += m
        p1 -= m * om * om * rdx
        p2 -= m * om * om * rdz
        si = prm[_S, i]
        d = a00 + prm[_REFL, i]
        ui = tau_u[i] - prm[_DAMP, i] * v[i] - si * p0
        w[_U0, i] = si * a00
        w[_U1, i] = si * a01
        w[_U2, i] = si * a02
        if i == 0 and roll != 0.0:  # S = (1, r, 0)
            w[_U0, i] += roll * a01
            w[_U1, i] += roll * a11
            w[_U2, i] += roll * a12
            d += roll * (2.0 * si * a01 + roll * a11)
            ui -= roll * p1
        inv = 1.0 / d
        w[_DI, i] = inv
        w[_UI, i] = ui
        if i == 0:
            break
        # Articulated inertia seen through the joint: Ia = IA - U Uᵀ / D, pa = pA + Ia c + U u / D.
        b00 = a00 - a00 * a00 * inv
        b01 = a01 - a00 * a01 * inv
        b02 = a02 - a00 * a02 * inv
        b11 = a11 - a01 * a01 * inv
        b12 = a12 - a01 * a02 * inv
        b22 = a22 - a02 * a02 * inv
        uo = ui * inv * si  # U u / D = (a00, a01, a02) si u / D
        omp = w[_OM, i - 1]
        rlx = w[_RLX, i - 1]
        rlz = w[_RLZ, i - 1]
        cx = -omp * omp * rlx  # velocity-product acceleration of J_i on body i-1
        cz = -omp * omp * rlz
        q0 = p0 + b01 * cx + b02 * cz + a00 * uo
        q1 = p1 + b11 * cx + b12 * cz + a01 * uo
        q2 = p2 + b12 * cx + b22 * cz + a02 * uo
        # Shift to J_{i-1}: Xᵀ Ia X and Xᵀ pa with X = [[1, 0, 0], [ex, 1, 0], [ez, 0, 1]].
        ex = rlz
        ez = -rlx
        t1 = b01 + ex * b11 + ez * b12  # (Ia X)[0..2, 0] pieces
        t2 = b02 + ex * b12 + ez * b22
        a00 = b00 + ex * b01 + ez * b02 + ex * t1 + ez * t2
        a01 = t1
        a02 = t2
        a11 = b11
        a12 = b12
        a22 = b22
        p0 = q0 + ex * q1 + ez * q2
        p1 = q1
        p2 = q2
    # Forward sweep from the base acceleration (0, -g) at J_1.
    al = 0.0
    ax = -sc[_GX]
    az = -sc[_GZ]
    for i in range(n):
        if i > 0:
            omp = w[_OM, i - 1]
            rlx = w[_RLX, i - 1]
            rlz = w[_RLZ, i - 1]
            ax += al * rlz - omp * omp * rlx
            az += -al * rlx - omp * omp * rlz
        qdd = (w[_UI, i] - (w[_U0, i] * al + w[_U1, i] * ax + w[_U2, i] * az)) * w[_DI, i]
        out[i] = qdd
        al += prm[_S, i] * qdd
        if i == 0 and roll != 0.0:
            ax += roll * qdd


@jit_inline
def _damped_pinv(jb, sig_th, K):
    """K := damped pseudo-inverse J̄⁺ (l x 2) of jb (2 x l); returns σ_min (2nd singular value)."""
    l = jb.shape[1]
    na2 = 0.0
    nb2 = 0.0
    for k in range(l):
        na2 += jb[0, k] * jb[0, k]
        nb2 += jb[1, k] * jb[1, k]
    ia = 1 if nb2 > na2 else 0  # pivot: the longer row goes first
    ib = 1 - ia
    l00 = math.sqrt(max(na2, nb2))
    if not l00 > 0.0:  # J̄ = 0 (or NaN): nothing to invert
        for k in range(l):
            K[k, 0] = 0.0
            K[k, 1] = 0.0
        return 0.0 if l00 == 0.0 else l00
    # Gram-Schmidt (twice, for orthogonality): row a = l00 e1, row b = l10 e1 + l11 e2.
    l10 = 0.0
    for k in range(l):
        l10 += jb[ib, k] * jb[ia, k]
    l10 /= l00
    c = 0.0
    for k in range(l):
        c += (jb[ib, k] - l10 * jb[ia, k] / l00) * jb[ia, k]
    l10 += c / l00
    l11sq = 0.0
    if l >= 2:
        for k in range(l):
            e = jb[ib, k] - l10 * jb[ia, k] / l00
            l11sq += e * e
    l11 = math.sqrt(l11sq)
    s = l00 * l00 + l10 * l10 + l11 * l11
    pp = l00 * l11
    # σ_max² + σ_min² = s and σ_max σ_min = pp; s² - 4 pp² written without cancellation.
    a2 = l00 * l00
    c2 = l10 * l10
    d2 = l11 * l11
    disc = (a2 - d2) * (a2 - d2) + c2 * (c2 + 2.0 * a2 + 2.0 * d2)
    smax = math.sqrt(0.5 * (s + math.sqrt(disc)))
    smin = pp / smax
    lam2 = 0.0
    if smin < sig_th:
        r = smin / sig_th
        lam2 = sig_th * sig_th * (1.0 - r * r)
    det = pp * pp + lam2 * s + lam2 * lam2
    # Kt = Lᵀ (L Lᵀ + λ² I)⁻¹ (rows: e1, e2; columns: pivoted task rows a, b).
    if det > 0.0:
        k00 = l00 * (d2 + lam2) / det
        k01 = l10 * lam2 / det
        k10 = -l00 * l10 * l11 / det
        k11 = l11 * (a2 + lam2) / det
    else:  # λ = 0 and rank 1: plain pseudo-inverse of the rank-1 matrix
        k00 = l00 / (a2 + c2)
        k01 = l10 / (a2 + c2)
        k10 = 0.0
        k11 = 0.0
    for k in range(l):
        e1 = jb[ia, k] / l00
        e2 = 0.0
        if l11 > 0.0:
            e2 = (jb[ib, k] - l10 * e1) / l11
        K[k, ia] = e1 * k00 + e2 * k10
        K[k, ib] = e1 * k01 + e2 * k11
    return smin


@jit
def _pfl_terms(q, v, prm, sc, w, M, h, pc, Jc, jt):
    """One node's terms of the COM task's TS-PFL map: M, h = C v - τ_g + D v, the task Jacobian
    jt (2 x n) of y = (COM angle, COM distance); returns its bias J̇v = (jv0, jv1).
    :func:`_pfl_solve` then makes the map from them (a node's map is the two in turn: compiled
    apart, the two can compile at the same time in two processes on the first run).

    ``w``, ``pc``, ``Jc`` are scratch (see :func:`~tspfl_drake.dynamics.rows._pfl_rows`).

    A rolling first joint (``sc[_ROLL]`` > 0) adds its terms to M and h; the task is the COM
    from the rolling foot centre, which moves with the chain, so its Jacobian and bias are the
    pinned chain's (``pc``, ``Jc`` stay the pinned chain's COM terms).
    """
    n = q.shape[0]
    _kinematics(q, v, prm, sc, w)
    _composite(prm, w)
    _mass_matrix(prm, w, M)
    _gen_forces(v, prm, sc, w, 1.0, -1.0, 1.0, h)
    if sc[_ROLL] != 0.0:
        _rolling_mass(prm, sc, w, M)
        h[0] += _rolling_force(prm, sc, w, 1.0, -1.0)
    _com_terms(v, prm, sc, w, pc, Jc)
    # Task Jacobian jt (2 x n) and bias (c0, c1) = J̇v by the chain rule through atan2 / norm.
    x = pc[0] - sc[_J0X]  # the COM from the chain's pivot
    z = pc[1] - sc[_J0Z]
    r2 = x * x + z * z
    r = math.sqrt(r2)
    jv0 = 0.0
    jv1 = 0.0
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
    return jv0, jv1


@jit_inline
def _damped_pinv1(jb, sig_th, K):
    """K := damped pseudo-inverse (l x 1) of the 1 x l row jb; returns its singular value."""
    l = jb.shape[1]
    s2 = 0.0
    for k in range(l):
        s2 += jb[0, k] * jb[0, k]
    smin = math.sqrt(s2)
    lam2 = 0.0
    if smin < sig_th:
        r = smin / sig_th
        lam2 = sig_th * sig_th * (1.0 - r * r)
    den = s2 + lam2
    for k in range(l):
        K[k, 0] = jb[0, k] / den if den > 0.0 else 0.0
    return smin


@jit
def _pfl_solve(M, h, jt, jv0, jv1, pidx, aidx, b2p, sig_th, A11, X, jb, K, aq, bq, au, bu):
    """The TS-PFL map of one state from its terms: M, h = C v - τ_g + D v, the task Jacobian
    jt (p x n, p = 1 or 2) and bias J̇v = (jv0, jv1); fills q̈ = aq V + bq and u = au V + bu
    and returns σ_min. A11 (m x m), X (m x (l + 1)), jb (p x l), K (l x p) are scratch."""
    n = M.shape[0]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    p = jt.shape[0]
    # X = M11⁻¹ [M12 | h1]  (nm x (nl + 1)).
    for a in range(nm):
        for b in range(nm):
            A11[a, b] = M[pidx[a], pidx[b]]
    for a in range(nm):
        for c in range(nl):
            X[a, c] = M[pidx[a], aidx[c]]
        X[a, nl] = h[pidx[a]]
    _chol_multi(A11, X, nm, nl + 1)
    # J̄ = J2 - J1 X12 and c = -J̇v + J1 Xh.
    cc0 = -jv0
    cc1 = -jv1
    for a in range(nm):
        cc0 += jt[0, pidx[a]] * X[a, nl]
        if p > 1:
            cc1 += jt[1, pidx[a]] * X[a, nl]
    for ri in range(p):
        for c in range(nl):
            t = jt[ri, aidx[c]]
            for a in range(nm):
                t -= jt[ri, pidx[a]] * X[a, c]
            jb[ri, c] = t
    if p == 2:
        smin = _damped_pinv(jb, sig_th, K)
    else:
        smin = _damped_pinv1(jb, sig_th, K)
    # q̈2 = K V + K c;  q̈1 = -X12 q̈2 - Xh.
    for c in range(nl):
        i = aidx[c]
        for ri in range(p):
            aq[i, ri] = K[c, ri]
        t = K[c, 0] * cc0
        if p > 1:
            t += K[c, 1] * cc1
        bq[i] = t
    for a in range(nm):
        tb = X[a, nl]
        for ri in range(p):
            t = 0.0
            for c in range(nl):
                t += X[a, c] * K[c, ri]
            aq[pidx[a], ri] = -t
        for c in range(nl):
            tb += X[a, c] * bq[aidx[c]]
        bq[pidx[a]] = -tb
    # τ2 = [M21 M22] q̈ + h2, then u = B2⁺ τ2.
    for k in range(na):
        bu[k] = 0.0
        for ri in range(p):
            au[k, ri] = 0.0
    for c in range(nl):
        i = aidx[c]
        tb = h[i]
        for j in range(n):
            tb += M[i, j] * bq[j]
        for k in range(na):
            bk = b2p[k, c]
            if bk != 0.0:
                bu[k] += bk * tb
        for ri in range(p):
            t = 0.0
            for j in range(n):
                t += M[i, j] * aq[j, ri]
            for k in range(na):
                bk = b2p[k, c]
                if bk != 0.0:
                    au[k, ri] += bk * t
    return smin


@jit_inline
def _chol_multi(A, X, nm, ncol):
    """Solves A Y = X[:nm, :ncol] in place (A := its Cholesky factor)."""
    for j in range(nm):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        d = math.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, nm):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / d
    for c in range(ncol):
        for i in range(nm):
            t = X[i, c]
            for k in range(i):
                t -= A[i, k] * X[k, c]
            X[i, c] = t / A[i, i]
        for i in range(nm - 1, -1, -1):
            t = X[i, c]
            for k in range(i + 1, nm):
                t -= A[k, i] * X[k, c]
            X[i, c] = t / A[i, i]


@jit_inline
def _actuation(u, elim, bmat, tau):
    """tau := B clamp(u, ±effort limit), as MultibodyPlant applies its actuation input."""
    n, na = bmat.shape
    for i in range(n):
        tau[i] = 0.0
    for k in range(na):
        uk = u[k]
        if uk > elim[k]:
            uk = elim[k]
        elif uk < -elim[k]:
            uk = -elim[k]
        for i in range(n):
            tau[i] += bmat[i, k] * uk


@jit_inline
def _state_ok(q, v, qlo, qhi):
    for i in range(q.shape[0]):
        qi = q[i]
        if not (math.isfinite(qi) and math.isfinite(v[i])):
            return False
        if qi < qlo[i] or qi > qhi[i]:
            return False
    return True
