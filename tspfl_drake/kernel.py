"""Batched numba dynamics kernel for planar serial chains, with parameters read from a plant.

The planner expands every search node by every discrete task action and rolls each child
forward, tens of thousands of short rollouts per expansion. Doing that through a
MultibodyPlant context costs tens of microseconds per dynamics evaluation; this module does
the same mathematics for the one kind of robot the planner rolls out -- a planar serial chain
of revolute joints about +y in the x-z plane (the pendula of ``models.py``, 1..20 links) --
in compiled, batched loops. Nothing is retyped: :meth:`PlanarChainKernel.from_plant` reads
every number (masses, COMs, inertias, joint frame poses, axes, gravity, actuation matrix,
reflected rotor inertia, joint damping, position and effort limits) from a finalized plant and
refuses any plant that is not such a chain (:class:`NotPlanarChainError`). The tests prove each
quantity equal to the plant's own to 1e-9.

Planar kinematics (all vectors are (x, z) pairs in the world). A rotation by φ about +y maps
(a, b) to R(φ)(a, b) = (a cos φ + b sin φ, -a sin φ + b cos φ). Body i has absolute angle
θ_i = Σ_{j<=i} (γ_j + s_j q_j), where s_j = ±1 is the sign of joint j's axis along y and γ_j
the fixed y-rotation of its parent frame F less that of its child frame M. With ``J_i`` the
point on joint i's axis, ``ℓ_i`` the vector from joint i to joint i+1 and ``d_i`` from joint
i to the COM of body i (both fixed in body i, read from the joint frames' poses):

    J_1 = p_WF1,   J_{i+1} = J_i + R(θ_i) ℓ_i,   c_i = J_i + R(θ_i) d_i.

A joint rate s_j v_j moves every point p outboard of joint j with velocity
s_j v_j (r_z, -r_x), r = p - J_j. The composite first moment and inertia of bodies i >= k,

    h_k = Σ_{i>=k} m_i (c_i - J_k),   Ic_k = Σ_{i>=k} [I_i + m_i |c_i - J_k|²]

(I_i the rotational inertia about the COM, about y), give the composite-rigid-body mass
matrix M_jk = s_j s_k [Ic_k + (J_k - J_j) · h_k] for j <= k (plus the actuators' reflected
inertia on the diagonal), the COM p = J_1 + h_1 / m_tot and its Jacobian column
J_c[:, k] = (s_k / m_tot) (h_k,z, -h_k,x). The velocity-product (v̇ = 0) accelerations follow
from θ̈ = 0: J̈_{i+1} = J̈_i - ω_i² R(θ_i) ℓ_i, c̈_i = J̈_i - ω_i² R(θ_i) d_i with ω_i = Σ s_j v_j;
one backward Newton-Euler sweep of the forces m_i (c̈_i - g) then gives h = C(q,v) v - τ_g
(+ the joint damping D v), where moments are y components (r × f)_y = r_z f_x - r_x f_z.
Forward dynamics (M v̇ = B u - h) runs the O(n) articulated-body algorithm in the same planar
terms (see :func:`_vdot`) rather than factoring M: as fast as CRBA + Cholesky at 3-5 links,
1.4x faster at 10 and 2.2x at 20 (measured). Drake's equation is M v̇ + C v = τ_g + B u; like
the plant, the kernel clamps u to ±effort limit before applying it and ignores joint limits
in the dynamics (a continuous plant does not enforce them; :meth:`PlanarChainKernel.integrate`
flags them).

TS-PFL with the COM task (Shkolnik & Tedrake 2008, Theorem 1). The task is y = [θ, r] with
(x, z) the COM, r = |(x, z)| and θ = atan2(-x, -z) - π (upright = 0; the wrapping does not
matter for J and J̇v). With G = ∂y/∂p = [[z, -x] / r², [x, z] / r] the chain rule gives
J = G J_c and J̇v = G J̇_c v + [-2 (z ẋ - x ż)(x ẋ + z ż) / r⁴, (z ẋ - x ż)² / r³]. The
coordinates split into passive (1) and actuated (2) ones by the rows of the actuation matrix;
with h = C v - τ_g + D v:

    J̄ = J2 - J1 M11⁻¹ M12,    q̈2 = J̄⁺ [V - J̇v + J1 M11⁻¹ h1],    q̈1 = -M11⁻¹ (M12 q̈2 + h1),
    τ2 = M21 q̈1 + M22 q̈2 + h2,    u = B2⁺ τ2  (B2 = actuated rows of the actuation matrix),

where J̄⁺ = J̄ᵀ (J̄ J̄ᵀ + λ² I)⁻¹ is damped near rank loss: σ_min is the p-th (= 2nd) singular
value of J̄ (0 if fewer than 2 joints are actuated) and λ² = 0 if σ_min >= σ_th, else
σ_th² (1 - (σ_min / σ_th)²). The 2 x l matrix J̄ is factored as J̄ = L Qᵀ (Gram-Schmidt on its
rows, larger row first, L lower triangular), which gives σ_min to absolute precision
ε σ_max (the normal matrix J̄ J̄ᵀ would give only √ε) and J̄⁺ = Q Lᵀ (L Lᵀ + λ² I)⁻¹ in a closed
form without cancellation. τ is affine in V, so each node's map u = A V + b is built once and
applied to every action. Where r is below ``COM_RADIUS_EPS`` times the chain's reach the task
is singular: J and J̇v are taken as zero, so σ_min = 0 and the torques stay finite.

Every batch element is independent and the batch is split into fixed chunks over ``prange``,
so results do not depend on the number of threads or their scheduling.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit, prange, set_parallel_chunksize
from numba.core.errors import NumbaPerformanceWarning
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint

from tspfl_drake.errors import NonFiniteStateError, TspflError

#: Below this fraction of the chain's reach the COM distance r counts as zero (task singular).
COM_RADIUS_EPS = 1e-9
#: Tolerance for "is planar" checks on rotations (unitless) and offsets (relative to reach).
PLANAR_TOL = 1e-12
#: Batch elements per parallel work item (a scratch workspace is allocated per item).
_CHUNK = 32


# Rows of the per-link parameter table `prm` (shape (_NPRM, n)).
_S, _GAM, _LX, _LZ, _DX, _DZ, _MASS, _MSUF, _ICM, _REFL, _DAMP = range(11)
_NPRM = 11
# Entries of the scalar parameter vector `sc`.
_J0X, _J0Z, _GX, _GZ, _MTOT, _REPS = range(6)
_NSC = 6
# Rows of the per-link workspace `w` (shape (_NW, n)).
_RDX, _RDZ, _RLX, _RLZ, _AX, _AZ, _HX, _HZ, _IC, _OM, _U0, _U1, _U2, _DI, _UI = range(15)
_NW = 15


class NotPlanarChainError(TspflError, ValueError):
    """The plant is not a planar serial chain of revolute joints about y in the x-z plane."""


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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _sincos(x):
    """(sin x, cos x)."""
    if not abs(x) < 1e5:
        return math.sin(x), math.cos(x)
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _kinematics(q, v, prm, sc, w):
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _vdot(q, v, tau_u, prm, sc, w, out):
    """Forward dynamics v̇ = M⁻¹ (B u - h) by the articulated-body algorithm, O(n).

    Planar spatial vectors at a joint point, world-aligned: motions (α, a_x, a_z), forces
    (τ_y, f_x, f_z). Body i's inertia at J_i is [[I_i + m|R d_i|², m e(R d_i)ᵀ], [m e(R d_i),
    m I₂]] with e(r) = ŷ × r = (r_z, -r_x); joint i's motion subspace is (s_i, 0, 0); moving
    the reference point from J_i to J_{i+1} = J_i + R ℓ_i maps a motion (α, a) to
    (α, a + α e(R ℓ_i)); gravity enters as the base acceleration -g.
    """
    n = q.shape[0]
    _kinematics(q, v, prm, sc, w)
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _pfl_node(
    q, v, prm, sc, pidx, aidx, b2p, sig_th, w, M, h, pc, Jc, A11, X, jt, jb, K, aq, bq, au, bu
):
    """One node's TS-PFL map: q̈ = aq V + bq (n x 2, n) and u = au V + bu; returns σ_min.

    The arrays from ``w`` on are scratch (see :func:`_pfl_rows` for their shapes).
    """
    n = q.shape[0]
    nm = pidx.shape[0]
    nl = aidx.shape[0]
    na = b2p.shape[0]
    _kinematics(q, v, prm, sc, w)
    _composite(prm, w)
    _mass_matrix(prm, w, M)
    _gen_forces(v, prm, sc, w, 1.0, -1.0, 1.0, h)
    _com_terms(v, prm, sc, w, pc, Jc)
    # Task Jacobian jt (2 x n) and bias (c0, c1) = J̇v by the chain rule through atan2 / norm.
    x = pc[0]
    z = pc[1]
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
        cc1 += jt[1, pidx[a]] * X[a, nl]
    for c in range(nl):
        t0 = jt[0, aidx[c]]
        t1 = jt[1, aidx[c]]
        for a in range(nm):
            t0 -= jt[0, pidx[a]] * X[a, c]
            t1 -= jt[1, pidx[a]] * X[a, c]
        jb[0, c] = t0
        jb[1, c] = t1
    smin = _damped_pinv(jb, sig_th, K)
    # q̈2 = K V + K c;  q̈1 = -X12 q̈2 - Xh.
    for c in range(nl):
        i = aidx[c]
        aq[i, 0] = K[c, 0]
        aq[i, 1] = K[c, 1]
        bq[i] = K[c, 0] * cc0 + K[c, 1] * cc1
    for a in range(nm):
        t0 = 0.0
        t1 = 0.0
        tb = X[a, nl]
        for c in range(nl):
            xa = X[a, c]
            t0 += xa * K[c, 0]
            t1 += xa * K[c, 1]
            tb += xa * bq[aidx[c]]
        i = pidx[a]
        aq[i, 0] = -t0
        aq[i, 1] = -t1
        bq[i] = -tb
    # τ2 = [M21 M22] q̈ + h2, then u = B2⁺ τ2.
    for k in range(na):
        bu[k] = 0.0
        au[k, 0] = 0.0
        au[k, 1] = 0.0
    for c in range(nl):
        i = aidx[c]
        t0 = 0.0
        t1 = 0.0
        tb = h[i]
        for j in range(n):
            mij = M[i, j]
            t0 += mij * aq[j, 0]
            t1 += mij * aq[j, 1]
            tb += mij * bq[j]
        for k in range(na):
            bk = b2p[k, c]
            if bk != 0.0:
                au[k, 0] += bk * t0
                au[k, 1] += bk * t1
                bu[k] += bk * tb
    return smin


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _state_ok(q, v, qlo, qhi):
    for i in range(q.shape[0]):
        qi = q[i]
        if not (math.isfinite(qi) and math.isfinite(v[i])):
            return False
        if qi < qlo[i] or qi > qhi[i]:
            return False
    return True


# ----------------------------------------------------------------------------------------------
# Batched kernels. Each is a worker for the rows [lo, hi) of the batch, allocating its own
# scratch, and a thin prange over fixed chunks of rows around it. The workers hold no prange
# but are compiled with parallel=True anyway: numba's parallel pipeline makes 15-30% faster
# code of these loops (measured; serial njit of the same source is slower), and keeping the
# prange in a thin wrapper keeps its compile time down. Numba's "no transformation for parallel
# execution" warning about the workers is silenced (see :func:`_run`).


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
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


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _terms_batch(q, v, prm, sc, M, cv, tg, pc, Jc):
    """Mass matrix, C v, τ_g, COM (x, z, J̇v x, J̇v z) and COM Jacobian for every row."""
    nb = q.shape[0]
    for ch in prange((nb + _CHUNK - 1) // _CHUNK):
        _terms_rows(ch * _CHUNK, min(nb, (ch + 1) * _CHUNK), q, v, prm, sc, M, cv, tg, pc, Jc)


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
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
        out[b, 0] = ke - (px * sc[_GX] + pz * sc[_GZ])
        out[b, 1] = px / mt
        out[b, 2] = pz / mt
        out[b, 3] = vx / mt
        out[b, 4] = vz / mt


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _com_state_batch(q, v, prm, sc, out):
    """Rows of [kinetic + potential energy, COM x, z, COM ẋ, ż]."""
    nb = q.shape[0]
    for ch in prange((nb + _CHUNK - 1) // _CHUNK):
        _com_state_rows(ch * _CHUNK, min(nb, (ch + 1) * _CHUNK), q, v, prm, sc, out)


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _forward_dynamics_rows(lo, hi, q, v, u, prm, sc, bmat, elim, out):
    n = q.shape[1]
    w = np.empty((_NW, n))
    tau = np.empty(n)
    for b in range(lo, hi):
        _actuation(u[b], elim, bmat, tau)
        _vdot(q[b], v[b], tau, prm, sc, w, out[b])


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _forward_dynamics_batch(q, v, u, prm, sc, bmat, elim, out):
    nb = q.shape[0]
    for ch in prange((nb + _CHUNK - 1) // _CHUNK):
        _forward_dynamics_rows(
            ch * _CHUNK, min(nb, (ch + 1) * _CHUNK), q, v, u, prm, sc, bmat, elim, out
        )


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _integrate_rows(lo, hi, q, v, u, hh, substeps, prm, sc, bmat, elim, qlo, qhi, qout, vout, ok):
    """RK4 with B u held for rows [lo, hi); stops a row at the first substep end out of limits."""
    n = q.shape[1]
    w = np.empty((_NW, n))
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
            for st in range(4):  # stages k1..k4 (one call site: _vdot is inlined once)
                _vdot(qs, vs, tau, prm, sc, w, a)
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


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _integrate_batch(q, v, u, dt, substeps, prm, sc, bmat, elim, qlo, qhi, qout, vout, ok):
    nb = q.shape[0]
    hh = dt / substeps
    for ch in prange((nb + _CHUNK - 1) // _CHUNK):
        _integrate_rows(
            ch * _CHUNK,
            min(nb, (ch + 1) * _CHUNK),
            q,
            v,
            u,
            hh,
            substeps,
            prm,
            sc,
            bmat,
            elim,
            qlo,
            qhi,
            qout,
            vout,
            ok,
        )


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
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
        sig[b] = _pfl_node(
            q[b],
            v[b],
            prm,
            sc,
            pidx,
            aidx,
            b2p,
            sig_th,
            w,
            M,
            h,
            pc,
            Jc,
            A11,
            X,
            jt,
            jb,
            K,
            aq,
            bq,
            au,
            bu,
        )
        if use_ref:
            _null_space_term(R[b], M, X, jb, K, pidx, aidx, b2p, dq, bu)
        for ia in range(V.shape[0]):
            v0 = V[ia, 0]
            v1 = V[ia, 1]
            for k in range(na):
                tau[b, ia, k] = au[k, 0] * v0 + au[k, 1] * v1 + bu[k]


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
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


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _pfl_batch(q, v, V, R, use_ref, prm, sc, pidx, aidx, b2p, sig_th, tau, sig):
    nb = q.shape[0]
    for ch in prange((nb + _CHUNK - 1) // _CHUNK):
        _pfl_rows(
            ch * _CHUNK,
            min(nb, (ch + 1) * _CHUNK),
            q,
            v,
            V,
            R,
            use_ref,
            prm,
            sc,
            pidx,
            aidx,
            b2p,
            sig_th,
            tau,
            sig,
        )


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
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
            for st in range(4):  # one call site: _pfl_node is inlined once
                _pfl_node(
                    qs,
                    vs,
                    prm,
                    sc,
                    pidx,
                    aidx,
                    b2p,
                    sig_th,
                    w,
                    M,
                    h,
                    pc,
                    Jc,
                    A11,
                    X,
                    jt,
                    jb,
                    K,
                    aq,
                    bq,
                    au,
                    bu,
                )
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


@njit(cache=True, fastmath=False, error_model="numpy", parallel=True)
def _pfl_integrate_batch(
    q,
    v,
    vsel,
    dt,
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
    nb = q.shape[0]
    hh = dt / substeps
    for ch in prange((nb + _CHUNK - 1) // _CHUNK):
        _pfl_integrate_rows(
            ch * _CHUNK,
            min(nb, (ch + 1) * _CHUNK),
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
        )


_STARTED: set = set()


def _run(kernel, *args) -> None:
    """Calls a batched kernel with chunks handed out to threads one by one (so a thread slowed by
    another process does not hold up the batch; results do not depend on it). The first call
    (which compiles the kernel or loads it from numba's cache) hides numba's warning that the
    row workers hold no prange (intended, see above)."""
    chunk = set_parallel_chunksize(1)
    try:
        if kernel in _STARTED:
            kernel(*args)
            return
        with warnings.catch_warnings():
            warnings.filterwarnings(
                "ignore",
                message=r"(?s).*parallel=True.*no transformation",
                category=NumbaPerformanceWarning,
            )
            kernel(*args)
        _STARTED.add(kernel)
    finally:
        set_parallel_chunksize(chunk)


# ----------------------------------------------------------------------------------------------
# Reading the plant.


@dataclass(frozen=True)
class ChainParameters:
    """What :meth:`PlanarChainKernel.from_plant` read from the plant, in velocity order.

    Attributes:
      axis_sign: +1 where joint i's axis is +y, -1 where it is -y.
      angle_offset: fixed y-rotation γ_i added to body i's absolute angle, in rad.
      joint_origin: (x, z) of joint 1's axis in the world, in m.
      link_vector: (n, 2) vector from joint i to joint i+1 in body i's frame (0 for the last
        body), in m.
      com_vector: (n, 2) vector from joint i to body i's COM in body i's frame, in m.
      mass: body masses, in kg.
      inertia: rotational inertia of body i about its COM, about y, in kg m².
      reflected_inertia: actuators' reflected rotor inertia per velocity, in kg m².
      damping: joint viscous damping, in N m s / rad.
      gravity: (x, z) gravity vector (0 if disabled for the chain), in m/s².
      actuation_matrix: B (n x num_actuators), generalized force = B u.
      position_lower, position_upper: joint position limits, in rad (±inf if none).
      effort_limit: actuator effort limits in actuator order, in N m (inf if none).
    """

    axis_sign: np.ndarray
    angle_offset: np.ndarray
    joint_origin: np.ndarray
    link_vector: np.ndarray
    com_vector: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    reflected_inertia: np.ndarray
    damping: np.ndarray
    gravity: np.ndarray
    actuation_matrix: np.ndarray
    position_lower: np.ndarray
    position_upper: np.ndarray
    effort_limit: np.ndarray


def _planar_pose(X, what: str, tol: float) -> tuple[float, np.ndarray]:
    """(β, (x, z)) of a RigidTransform that is a y-rotation and an x-z translation."""
    R = X.rotation().matrix()
    p = X.translation()
    if (
        abs(R[1, 1] - 1.0) > PLANAR_TOL
        or max(abs(R[0, 1]), abs(R[1, 0]), abs(R[1, 2]), abs(R[2, 1])) > PLANAR_TOL
    ):
        raise NotPlanarChainError(
            f"{what} is rotated out of the x-z plane (rotation matrix {R.tolist()}); the kernel "
            "needs every joint frame to differ from its body frame by a rotation about y only"
        )
    if abs(p[1]) > tol:
        raise NotPlanarChainError(
            f"{what} has a y offset of {p[1]:.3g} m; the kernel needs the chain in the x-z plane"
        )
    return math.atan2(R[0, 2], R[0, 0]), np.array([p[0], p[2]])


def _read_chain(plant: MultibodyPlant, context) -> tuple[ChainParameters, list]:
    """Validates ``plant`` as a planar revolute chain and reads its parameters."""
    if not isinstance(plant, MultibodyPlant):
        raise NotPlanarChainError(f"expected a MultibodyPlant (float), got {type(plant).__name__}")
    if not plant.is_finalized():
        raise NotPlanarChainError("the MultibodyPlant is not finalized; call plant.Finalize()")
    n = plant.num_positions()
    if n == 0:
        raise NotPlanarChainError("the plant has no degrees of freedom")
    if plant.num_velocities() != n:
        floating = [plant.get_body(b).name() for b in plant.GetFloatingBaseBodies()]
        raise NotPlanarChainError(
            f"the plant has {n} positions but {plant.num_velocities()} velocities (a floating or "
            f"ball joint; floating bodies: {floating}); the kernel needs revolute joints only"
        )
    context = plant.CreateDefaultContext() if context is None else context
    world = plant.world_body().index()
    joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    for j in joints:
        if not isinstance(j, RevoluteJoint):
            raise NotPlanarChainError(
                f"joint {j.name()!r} is a {j.type_name()} joint; the kernel needs a chain of "
                "revolute joints only"
            )
    by_parent: dict = {}
    for j in joints:
        by_parent.setdefault(j.parent_body().index(), []).append(j)
    for parent, children in by_parent.items():
        if len(children) > 1:
            raise NotPlanarChainError(
                f"body {plant.get_body(parent).name()!r} is the parent of joints "
                f"{[j.name() for j in children]}; the kernel needs a serial chain (no branches)"
            )
    chain = []
    body = world
    while body in by_parent:
        j = by_parent[body][0]
        chain.append(j)
        body = j.child_body().index()
    if len(chain) != len(joints) or plant.num_bodies() - 1 != n:
        raise NotPlanarChainError(
            f"the joints {[j.name() for j in joints]} and {plant.num_bodies() - 1} bodies do not "
            "form one serial chain hanging from the world"
        )
    for k, j in enumerate(chain):
        if j.velocity_start() != k or j.position_start() != k:
            raise NotPlanarChainError(
                f"joint {j.name()!r} is at velocity index {j.velocity_start()}, not {k} (its place "
                "in the chain); the kernel assumes velocity order = chain order"
            )
    if plant.num_force_elements() != 1:
        raise NotPlanarChainError(
            f"the plant has {plant.num_force_elements() - 1} force element(s) besides gravity; "
            "the kernel models gravity, joint damping and actuation only"
        )
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices()]
    for a in actuators:
        if a.has_controller():
            raise NotPlanarChainError(
                f"actuator {a.name()!r} has PD gains; the kernel models plain torque actuators"
            )

    # Geometry: X_PF and X_CM of each joint, body COMs, inertias.
    poses = []
    for j in chain:
        X_PF = j.frame_on_parent().CalcPoseInBodyFrame(context)
        X_CM = j.frame_on_child().CalcPoseInBodyFrame(context)
        poses.append((j, X_PF, X_CM))
    reach = 0.0
    for _, X_PF, X_CM in poses:
        reach += np.linalg.norm(X_PF.translation()) + np.linalg.norm(X_CM.translation())
    tol = PLANAR_TOL * max(1.0, reach)
    sign = np.empty(n)
    gam = np.empty(n)
    pF = np.empty((n, 2))
    pM = np.empty((n, 2))
    for k, (j, X_PF, X_CM) in enumerate(poses):
        axis = np.asarray(j.revolute_axis(), dtype=float)
        if abs(axis[0]) > PLANAR_TOL or abs(axis[2]) > PLANAR_TOL:
            raise NotPlanarChainError(
                f"joint {j.name()!r} rotates about {axis.tolist()} (in its frame F); the kernel "
                "needs revolute joints about ±y"
            )
        sign[k] = 1.0 if axis[1] > 0 else -1.0
        bF, pF[k] = _planar_pose(X_PF, f"frame_on_parent of joint {j.name()!r}", tol)
        bM, pM[k] = _planar_pose(X_CM, f"frame_on_child of joint {j.name()!r}", tol)
        gam[k] = bF - bM
    mass = np.empty(n)
    inertia = np.empty(n)
    com = np.empty((n, 2))
    for k, j in enumerate(chain):
        b = j.child_body()
        M_BBo_B = b.CalcSpatialInertiaInBodyFrame(context)
        m = M_BBo_B.get_mass()
        if not (math.isfinite(m) and m >= 0.0):
            raise NotPlanarChainError(f"body {b.name()!r} has mass {m!r}")
        p = np.asarray(M_BBo_B.get_com()) if m > 0.0 else np.zeros(3)
        if abs(p[1]) > tol:
            raise NotPlanarChainError(
                f"body {b.name()!r} has its COM {p[1]:.3g} m off the x-z plane (y offset)"
            )
        mass[k] = m
        com[k] = (p[0], p[2])
        inertia[k] = M_BBo_B.Shift(p).CalcRotationalInertia().get_moments()[1]
    if not mass.sum() > 0.0:
        raise NotPlanarChainError("the chain has zero total mass; its COM is undefined")
    link = np.zeros((n, 2))
    link[:-1] = pF[1:] - pM[:-1]
    dcom = com - pM

    g3 = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
    enabled = {plant.gravity_field().is_enabled(j.child_body().model_instance()) for j in chain}
    if len(enabled) != 1:
        raise NotPlanarChainError("gravity is enabled for some bodies of the chain, not others")
    if abs(g3[1]) > PLANAR_TOL * max(1.0, np.linalg.norm(g3)):
        raise NotPlanarChainError(f"gravity {g3.tolist()} has a y component; it must lie in x-z")
    gravity = np.array([g3[0], g3[2]]) if enabled.pop() else np.zeros(2)

    refl = np.zeros(n)
    for a in actuators:
        refl[a.joint().velocity_start()] += a.calc_reflected_inertia(context)
    damping = np.array([j.GetDamping(context) for j in chain], dtype=float)
    params = ChainParameters(
        axis_sign=sign,
        angle_offset=gam,
        joint_origin=pF[0].copy(),
        link_vector=link,
        com_vector=dcom,
        mass=mass,
        inertia=inertia,
        reflected_inertia=refl,
        damping=damping,
        gravity=gravity,
        actuation_matrix=np.asarray(plant.MakeActuationMatrix(), dtype=float),
        position_lower=np.asarray(plant.GetPositionLowerLimits(), dtype=float),
        position_upper=np.asarray(plant.GetPositionUpperLimits(), dtype=float),
        effort_limit=np.array([a.effort_limit() for a in actuators], dtype=float),
    )
    for f in params.__dataclass_fields__:
        getattr(params, f).setflags(write=False)
    return params, chain


def _fresh(x) -> np.ndarray:
    """A writable C-ordered float64 copy: the one array type the kernels are compiled for."""
    return np.array(x, dtype=np.float64, order="C")


def _as_batch(name: str, x, width: int) -> np.ndarray:
    """``x`` as a (B, width) float64 batch; raises ``ValueError`` on a wrong shape or a complex
    array and :class:`NonFiniteStateError` on NaN/inf (the kernels would return NaN)."""
    if np.iscomplexobj(x):
        raise ValueError(f"{name} must be real, got a complex array")
    a = np.ascontiguousarray(x, dtype=np.float64)
    if not a.flags.writeable:  # a read-only array would compile the kernels a second time
        a = a.copy()
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{name} must have shape (B, {width}), got {np.shape(x)}")
    if not np.isfinite(a).all():
        rows = np.flatnonzero(~np.isfinite(a).all(axis=1))
        raise NonFiniteStateError(
            f"{name} has non-finite entries in rows {rows[:10].tolist()}"
            + (f" (+{len(rows) - 10} more)" if len(rows) > 10 else "")
        )
    return a


class PlanarChainKernel:
    """Batched, compiled dynamics of a planar revolute chain read from a MultibodyPlant.

    Build with :meth:`from_plant`. Every method takes batches (B rows) of float64 states in the
    plant's velocity order and returns float64 arrays; see the module docstring for the
    mathematics. Results are deterministic (independent of the thread count).
    """

    def __init__(self, params: ChainParameters, joint_names: tuple[str, ...] = ()):
        p = params
        n = p.mass.shape[0]
        self.params = p
        self.joint_names = tuple(joint_names)
        self.n = n
        B = p.actuation_matrix
        self.num_actuators = B.shape[1]
        actuated = np.any(B != 0.0, axis=1)
        self.actuated_indices = np.flatnonzero(actuated).astype(np.int64)
        self.passive_indices = np.flatnonzero(~actuated).astype(np.int64)
        #: P/A pattern in velocity order (A = some actuator drives this joint).
        self.pattern = "".join("A" if a else "P" for a in actuated)
        B2 = B[self.actuated_indices, :]
        if B2.shape[0] == B2.shape[1] and np.array_equal(B2 @ B2.T, np.eye(B2.shape[0])):
            self._b2p = _fresh(B2.T)  # a signed permutation: exact inverse
        else:
            self._b2p = _fresh(np.linalg.pinv(B2))
        prm = np.zeros((_NPRM, n))
        prm[_S] = p.axis_sign
        prm[_GAM] = p.angle_offset
        prm[_LX], prm[_LZ] = p.link_vector.T
        prm[_DX], prm[_DZ] = p.com_vector.T
        prm[_MASS] = p.mass
        prm[_MSUF] = np.cumsum(p.mass[::-1])[::-1]
        prm[_ICM] = p.inertia
        prm[_REFL] = p.reflected_inertia
        prm[_DAMP] = p.damping
        self._prm = prm
        reach = (
            np.linalg.norm(p.joint_origin)
            + np.linalg.norm(p.link_vector, axis=1).sum()
            + np.linalg.norm(p.com_vector, axis=1).max()
        )
        sc = np.zeros(_NSC)
        sc[_J0X], sc[_J0Z] = p.joint_origin
        sc[_GX], sc[_GZ] = p.gravity
        sc[_MTOT] = p.mass.sum()
        sc[_REPS] = COM_RADIUS_EPS * max(reach, 1e-300)
        self._sc = sc
        self._bmat = _fresh(B)
        self._qlo = _fresh(p.position_lower)
        self._qhi = _fresh(p.position_upper)
        self._elim = _fresh(p.effort_limit)

    @classmethod
    def from_plant(cls, plant: MultibodyPlant, context=None) -> PlanarChainKernel:
        """Reads a finalized plant (parameters from ``context``, default: the plant's defaults).

        Raises:
          NotPlanarChainError: the plant is not a serial chain of revolute joints about ±y with
            every frame in the x-z plane, has other force elements, PD actuators, ...
        """
        params, chain = _read_chain(plant, context)
        return cls(params, tuple(j.name() for j in chain))

    # -- dynamics terms (for checks and the planner's bookkeeping) ---------------------------

    def _qv(self, q, v=None):
        q = _as_batch("q", q, self.n)
        v = np.zeros_like(q) if v is None else _as_batch("v", v, self.n)
        if v.shape != q.shape:
            raise ValueError(f"q and v must have the same shape, got {q.shape} and {v.shape}")
        return q, v

    def _terms(self, q, v=None):
        q, v = self._qv(q, v)
        nb = q.shape[0]
        M = np.empty((nb, self.n, self.n))
        cv = np.empty((nb, self.n))
        tg = np.empty((nb, self.n))
        pc = np.empty((nb, 4))
        Jc = np.empty((nb, 2, self.n))
        _run(_terms_batch, q, v, self._prm, self._sc, M, cv, tg, pc, Jc)
        return M, cv, tg, pc, Jc

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), shape (B, n, n), as ``plant.CalcMassMatrix`` (incl. reflected rotor inertia)."""
        return self._terms(q)[0]

    def bias(self, q, v) -> np.ndarray:
        """C(q, v) v, shape (B, n), as ``plant.CalcBiasTerm``."""
        return self._terms(q, v)[1]

    def gravity(self, q) -> np.ndarray:
        """τ_g(q), shape (B, n), as ``plant.CalcGravityGeneralizedForces``."""
        return self._terms(q)[2]

    def com(self, q) -> np.ndarray:
        """(x, z) of the system COM in the world, shape (B, 2), in m."""
        return self._terms(q)[3][:, :2]

    def com_jacobian(self, q) -> np.ndarray:
        """Rows x, z of the COM translational-velocity Jacobian wrt v, shape (B, 2, n)."""
        return self._terms(q)[4]

    def com_bias(self, q, v) -> np.ndarray:
        """(x, z) of the COM bias acceleration J̇_c v, shape (B, 2), in m/s²."""
        return self._terms(q, v)[3][:, 2:]

    def energy_and_com(self, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Total energy, COM position and COM velocity of a batch in one O(n) sweep.

        Returns ``(energy (B,), com (B, 2), com_velocity (B, 2))``: energy = ½ vᵀ M v (M as
        :meth:`mass_matrix`, incl. reflected rotor inertia) plus the gravitational potential
        energy as ``plant.CalcPotentialEnergy``; com and its velocity in the world's (x, z) as
        ``plant.CalcCenterOfMassPositionInWorld`` and
        ``CalcCenterOfMassTranslationalVelocityInWorld``. The planner evaluates this for every
        child; it avoids :meth:`mass_matrix`'s O(n²) matrix per state.
        """
        q, v = self._qv(q, v)
        out = np.empty((q.shape[0], 5))
        _run(_com_state_batch, q, v, self._prm, self._sc, out)
        return out[:, 0], out[:, 1:3], out[:, 3:5]

    # -- forward dynamics and rollouts --------------------------------------------------------

    def _qvu(self, q, v, u):
        q = _as_batch("q", q, self.n)
        v = _as_batch("v", v, self.n)
        u = _as_batch("u", u, self.num_actuators)
        if not q.shape[0] == v.shape[0] == u.shape[0]:
            raise ValueError(
                f"q, v, u must have the same batch size, got {q.shape}, {v.shape}, {u.shape}"
            )
        return q, v, u

    def forward_dynamics(self, q, v, u) -> np.ndarray:
        """v̇ = M⁻¹ (B u - C v + τ_g - D v), shape (B, n); u (B, num_actuators) in N m.

        Like MultibodyPlant, u is first clamped to ±effort limit per actuator.
        """
        q, v, u = self._qvu(q, v, u)
        out = np.empty_like(q)
        _run(_forward_dynamics_batch, q, v, u, self._prm, self._sc, self._bmat, self._elim, out)
        return out

    @staticmethod
    def _steps(dt, substeps) -> tuple[float, int]:
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        return dt, int(substeps)

    def integrate(self, q, v, u, dt: float, substeps: int):
        """Classic RK4 over ``dt`` seconds in ``substeps`` equal steps with u held constant.

        The dynamics are :meth:`forward_dynamics` (u clamped to the effort limits).

        Returns ``(q_new, v_new, ok)``. ``ok[b]`` is False if, at the end of some substep, the
        state left a finite joint position limit or became non-finite; that element's
        integration stops there and ``q_new[b], v_new[b]`` hold the offending state.
        """
        q, v, u = self._qvu(q, v, u)
        dt, substeps = self._steps(dt, substeps)
        qo = np.empty_like(q)
        vo = np.empty_like(v)
        ok = np.empty(q.shape[0], dtype=np.bool_)
        _run(
            _integrate_batch,
            q,
            v,
            u,
            dt,
            substeps,
            self._prm,
            self._sc,
            self._bmat,
            self._elim,
            self._qlo,
            self._qhi,
            qo,
            vo,
            ok,
        )
        return qo, vo, ok

    # -- TS-PFL with the COM angle + distance task --------------------------------------------

    def _check_pfl(self, sigma_threshold) -> float:
        if self.num_actuators == 0:
            raise ValueError("TS-PFL needs at least one actuator; this chain has none")
        s = float(sigma_threshold)
        if not (math.isfinite(s) and s > 0.0):  # as TaskSpacePFL and PlannerConfig
            raise ValueError(f"sigma_threshold must be a positive finite number, got {s!r}")
        return s

    def pfl_com_task(self, q, v, V, sigma_threshold: float, q2dd_ref=None):
        """TS-PFL torques for the task y = [COM angle from up, COM distance] (Theorem 1).

        Args:
          q, v: node states, shape (B, n).
          V: task accelerations, shape (A, 2): [θ̈ in rad/s², r̈ in m/s²] per action.
          sigma_threshold: σ_min below which J̄⁺ is damped (see the module docstring).
          q2dd_ref: optional null-space reference α q̈2_ref of Theorem 2 per node, shape
            (B, number of actuated joints), in rad/s², actuated joints in velocity order: adds
            (I - J̄⁺J̄) q̈2_ref to q̈2, which leaves ÿ = V unchanged (where J̄ has full rank).

        Returns:
          ``(tau, sigma_min)``: actuator inputs (B, A, num_actuators) in actuator order, in N m,
          and the 2nd singular value of J̄ per node (B,).
        """
        s = self._check_pfl(sigma_threshold)
        q = _as_batch("q", q, self.n)
        v = _as_batch("v", v, self.n)
        V = _as_batch("V", V, 2)
        if v.shape != q.shape:
            raise ValueError(f"q and v must have the same shape, got {q.shape} and {v.shape}")
        tau = np.empty((q.shape[0], V.shape[0], self.num_actuators))
        sig = np.empty(q.shape[0])
        if q2dd_ref is None:
            R, use_ref = np.zeros((q.shape[0], len(self.actuated_indices))), False
        else:
            R, use_ref = _as_batch("q2dd_ref", q2dd_ref, len(self.actuated_indices)), True
            if R.shape[0] != q.shape[0]:
                raise ValueError(
                    f"q2dd_ref must have one row per state, got {R.shape} for {q.shape}"
                )
        _run(
            _pfl_batch,
            q,
            v,
            V,
            R,
            use_ref,
            self._prm,
            self._sc,
            self.passive_indices,
            self.actuated_indices,
            self._b2p,
            s,
            tau,
            sig,
        )
        return tau, sig

    def pfl_com_task_integrate(self, q, v, Vsel, dt: float, substeps: int, sigma_threshold: float):
        """RK4 rollout with the TS-PFL torque re-evaluated at every stage for the held command.

        Each stage uses the TS-PFL accelerations (q̈1, q̈2) themselves, which are exactly the
        plant's response to the TS-PFL torque while that torque is within the effort limits.
        The torque is *not* clamped here: a child whose ``effort_ratio`` exceeds 1 would have
        been saturated by the plant, and the ratio is what tells the planner so.

        Args:
          q, v: states, shape (B, n).
          Vsel: the held task acceleration command per element, shape (B, 2).
          dt, substeps: as in :meth:`integrate`.
          sigma_threshold: as in :meth:`pfl_com_task`.

        Returns:
          ``(q_new, v_new, ok, effort_ratio)``; ``ok`` as in :meth:`integrate`;
          ``effort_ratio[b]`` = max over all stages and actuators of |u_k| / effort_limit_k
          (actuators without a limit count 0).
        """
        s = self._check_pfl(sigma_threshold)
        q = _as_batch("q", q, self.n)
        v = _as_batch("v", v, self.n)
        Vsel = _as_batch("Vsel", Vsel, 2)
        if not q.shape[0] == v.shape[0] == Vsel.shape[0]:
            raise ValueError(
                f"q, v, Vsel must have the same batch size, got {q.shape}, {v.shape}, {Vsel.shape}"
            )
        dt, substeps = self._steps(dt, substeps)
        qo = np.empty_like(q)
        vo = np.empty_like(v)
        ok = np.empty(q.shape[0], dtype=np.bool_)
        ratio = np.empty(q.shape[0])
        _run(
            _pfl_integrate_batch,
            q,
            v,
            Vsel,
            dt,
            substeps,
            self._prm,
            self._sc,
            self.passive_indices,
            self.actuated_indices,
            self._b2p,
            s,
            self._elim,
            self._qlo,
            self._qhi,
            qo,
            vo,
            ok,
            ratio,
        )
        return qo, vo, ok, ratio
