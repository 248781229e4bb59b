"""The TS-PFL law as arithmetic (Theorems 1 and 2 of Shkolnik & Tedrake): from the dynamics
terms M, h, the task's J, J̇v and the command v to q̈2, q̈1 and the torque, with the rank policy.

:func:`solve_tspfl` is the public function (used by the planner's reference rollout and the
tests); :class:`~tspfl_drake.control.pfl.TaskSpacePFL` holds a solver for its plant's split.
The arithmetic runs on Python lists, not numpy arrays: for the sizes of the chains and legged
robots here (tens of coordinates) a numpy call costs more than the few dozen float operations
it would do, and the same code then serves double and AutoDiffXd alike. Its cost grows as
l² + m³ in the actuated (l) and passive (m) coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import mul

import numpy as np

from tspfl_drake.control.scalars import value_of
from tspfl_drake.errors import NonFiniteTorqueError, RankLossError

#: Default σ_min threshold of J̄ below which the pseudo-inverse is damped (or the policy raises).
#: J̄ of the COM angle+length task of the paper's 5-link chain has singular values of order
#: 0.1-10 (1/kg m scale) away from singular poses; 1e-2 keeps ÿ = v exact there while bounding
#: q̈2 ~ |v|/σ near the straight pose, where the COM distance is stationary.
DEFAULT_SIGMA_THRESHOLD = 1e-2


@dataclass
class TspflResult:
    """Everything one TS-PFL evaluation produces (see :func:`solve_tspfl`)."""

    u: np.ndarray  # actuator inputs, plant actuator order
    q2dd: np.ndarray  # actuated accelerations
    q1dd: np.ndarray  # passive accelerations
    sigma_min: float  # p-th singular value of J̄ (0 if l < p)
    damping: float  # λ used in the damped pseudo-inverse (0 = exact Theorem 1/2)
    effort_ratio: float  # max_i |u_i| / limit_i


def damping_for(sigma_min: float, sigma_threshold: float) -> float:
    """λ² of the damped pseudo-inverse: 0 above the threshold, rising smoothly to σ_th² at 0.

    λ² = σ_th² (1 − (σ_min/σ_th)²) below the threshold (Maciejewski/Nakamura-style), continuous
    at σ_min = σ_th so the torque does not jump when the flag is raised.
    """
    if sigma_min >= sigma_threshold:
        return 0.0
    return sigma_threshold**2 * (1.0 - (sigma_min / sigma_threshold) ** 2)


def check_gains(alpha, sigma_threshold, rank_policy) -> None:
    """Raises ``ValueError`` for a rank policy other than "damped"/"raise", a non-finite α or
    a threshold that is not positive and finite."""
    if rank_policy not in ("damped", "raise"):
        raise ValueError(f"rank_policy must be 'damped' or 'raise', got {rank_policy!r}")
    if not math.isfinite(alpha):
        raise ValueError(f"alpha must be a finite number, got {alpha!r}")
    if not (math.isfinite(sigma_threshold) and sigma_threshold > 0):
        raise ValueError(
            f"sigma_threshold must be a positive finite number (σ_min of J̄ below it is rank "
            f"loss), got {sigma_threshold!r}"
        )


def _dot(a, b):
    return sum(map(mul, a, b))


def _cholesky(A, sqrt):
    """Lower-triangular L with L Lᵀ = A (lists), any scalar with + − × ÷ and ``sqrt``."""
    n = len(A)
    L = [[0.0] * n for _ in range(n)]
    for j in range(n):
        Lj = L[j]
        d = A[j][j] - _dot(Lj[:j], Lj[:j])
        if value_of(d) <= 0.0:
            raise np.linalg.LinAlgError("the passive block M11 of the mass matrix is not positive")
        Lj[j] = djj = sqrt(d)
        for i in range(j + 1, n):
            Li = L[i]
            Li[j] = (A[i][j] - _dot(Li[:j], Lj[:j])) / djj
    return L


def _cholesky_solve(L, b):
    """x with L Lᵀ x = b (b a list; L from :func:`_cholesky`)."""
    n = len(L)
    w = [0.0] * n
    for i in range(n):
        w[i] = (b[i] - _dot(L[i][:i], w[:i])) / L[i][i]
    x = [0.0] * n
    for i in reversed(range(n)):
        s = w[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s / L[i][i]
    return x


class TspflSolver:
    """Eq. (3)/(11) for q̈2, eq. (6) for q̈1 and eq. (2) for τ, on Python lists.

    The split into passive and actuated coordinates, the actuation rows, the gains and the rank
    policy are fixed at construction; :meth:`solve` takes the terms of one state. It is generic
    in the scalar: ``value`` maps a scalar to its float (None for floats) for the branches, which
    take the value of AutoDiffXd scalars, and ``sqrt`` must accept the scalar.

    J̄ (p × l) is factored by Gram-Schmidt on its rows, the largest remaining row first: Π J̄ =
    L Qᵀ with L lower triangular (p × p) and Q orthonormal columns. σ_min(J̄) = σ_min(L) is then
    exact to ε σ_max (the normal matrix J̄ J̄ᵀ would give only √ε), and J̄⁺ = J̄ᵀ (J̄ J̄ᵀ + λ² I)⁻¹
    = Q Lᵀ (L Lᵀ + λ² I)⁻¹ Π, which is Q L⁻¹ Π for λ = 0. Three paths compute it: scalars for
    one passive and one actuated coordinate under a one-output task (:meth:`_scalar`), the
    factorization unrolled for one or two outputs in double (:meth:`_small`), and the general
    loops for more outputs or another scalar, which project each row twice and take σ_min of
    L from its SVD (for AutoDiffXd σ_min = uᵀ L v with the value's singular vectors u, v, whose
    derivative uᵀ dL v is exact for a simple singular value, so the damped λ² is differentiated
    too). The tests hold all three to the numpy formula.
    """

    def __init__(self, actuated, B_act, effort_limits, alpha, sigma_threshold, rank_policy):
        check_gains(alpha, sigma_threshold, rank_policy)
        actuated = np.asarray(actuated, dtype=bool)
        self.passive = np.flatnonzero(~actuated).tolist()
        self.actuated = np.flatnonzero(actuated).tolist()
        B = np.asarray(B_act, dtype=float)
        l_ = len(self.actuated)
        # u = B2⁻¹ τ2; the identity (one actuator per joint, unit gear) is skipped.
        self.B_inv = None if np.array_equal(B, np.eye(l_)) else np.linalg.inv(B).tolist()
        limits = [] if effort_limits is None else [float(e) for e in effort_limits]
        self.inv_limits = [1.0 / e for e in limits]
        self.has_limits = any(e < math.inf for e in limits)
        self.alpha = float(alpha)
        self.sigma_threshold = float(sigma_threshold)
        self.rank_policy = rank_policy
        # Rows restricted to the actuated coordinates: a slice where they are contiguous (a
        # chain with a passive base, or all actuated).
        ai = self.actuated
        contiguous = bool(ai) and ai == list(range(ai[0], ai[0] + len(ai)))
        self._slice = slice(ai[0], ai[-1] + 1) if contiguous else None
        self._i0 = self.passive[0] if len(self.passive) == 1 else None
        # One passive and one actuated coordinate (Acrobot, Pendubot, cart-pole): scalars.
        self._two_dof = len(self.passive) == 1 and l_ == 1

    def solve(self, M, h, J, Jdv, v, ref=None, value=None, sqrt=math.sqrt):
        """(u, q̈2, q̈1, σ_min, λ², effort ratio) from M (nv × nv) and J (p × nv) as lists of
        rows and h, J̇v, v and the optional q̈2_ref as lists; checks them for NaN/inf."""
        p = len(J)
        if value is None and 1 <= p <= 2:
            if p == 1 and self._two_dof:
                return self._scalar(M, h, J[0], Jdv[0], v[0], ref)
            return self._small(M, h, J, Jdv, v, ref)
        val = value or float
        self._check_finite(M, h, J, Jdv, value)
        pi, ai = self.passive, self.actuated
        m, l_ = len(pi), len(ai)
        # M11⁻¹ [M12, h1]: rows X[i] (l) and y1[i], by one Cholesky of M11 (a division if m = 1).
        if m == 1:
            row = M[pi[0]]
            inv = 1.0 / row[pi[0]]
            X = [[row[k] * inv for k in ai]]
            y1 = [h[pi[0]] * inv]
        elif m:
            L11 = _cholesky([[M[i][j] for j in pi] for i in pi], sqrt)
            cols = [_cholesky_solve(L11, [M[i][k] for i in pi]) for k in ai]
            X = [list(c) for c in zip(*cols)]
            y1 = _cholesky_solve(L11, [h[i] for i in pi])
        else:
            X, y1 = [], []
        # J̄ = J2 − J1 M11⁻¹ M12 and rhs = v − J̇v + J1 M11⁻¹ h1.
        Jbar, rhs = [], []
        for r in range(p):
            Jr = J[r]
            row = [Jr[k] for k in ai]
            e = v[r] - Jdv[r]
            for i in range(m):
                c = Jr[pi[i]]
                row = [a - c * b for a, b in zip(row, X[i])]
                e = e + c * y1[i]
            Jbar.append(row)
            rhs.append(e)
        self._check_reduced(rhs, Jbar, value)  # finite terms can still overflow in J̄
        order, L, Q = self._factor(Jbar, l_, val, sqrt)
        sigma = self._sigma_min(L, l_, p, value)
        sv = val(sigma)
        lam2 = 0.0
        if sv < self.sigma_threshold:
            if self.rank_policy == "raise":
                raise RankLossError(
                    f"J̄ lost rank: σ_min = {sv:.3g} < threshold {self.sigma_threshold:.3g} "
                    f"(task dimension {p}, {l_} actuated coordinates)"
                )
            th = self.sigma_threshold
            if value is None:
                lam2 = damping_for(sv, th)
            else:
                lam2 = th * th * (1.0 - (sigma / th) * (sigma / th))
        q2dd = self._pinv(L, Q, lam2, [rhs[i] for i in order], l_, sqrt)
        if ref is not None and self.alpha != 0.0:
            # Theorem 2: + α (I − J̄⁺ J̄) q̈2_ref, with Π J̄ q̈2_ref = L Qᵀ q̈2_ref.
            t = [_dot(q, ref) for q in Q]
            if lam2 == 0.0:
                back = self._combine(Q, t, l_)  # J̄⁺ J̄ = Q Qᵀ
            else:
                s = [_dot(L[k][: k + 1], t[: k + 1]) for k in range(p)]
                back = self._pinv(L, Q, lam2, s, l_, sqrt)
            a = self.alpha
            q2dd = [x + a * (r - b) for x, r, b in zip(q2dd, ref, back)]
        q1dd = [-(_dot(X[i], q2dd) + y1[i]) for i in range(m)]  # eq. (6)
        return self._finish(M, h, q2dd, q1dd, sigma, lam2, value)

    def _finish(self, M, h, q2dd, q1dd, sigma, lam2, value):
        """Eq. (2), τ2 = M21 q̈1 + M22 q̈2 + h2, u = B2⁻¹ τ2, the checks and the effort ratio."""
        pi, ai = self.passive, self.actuated
        tau2 = []
        for k in ai:
            Mk = M[k]
            tau2.append(h[k] + _dot([Mk[i] for i in pi], q1dd) + _dot([Mk[c] for c in ai], q2dd))
        u = tau2 if self.B_inv is None else [_dot(row, tau2) for row in self.B_inv]
        val = value or float
        self._check_solution((u, q2dd, q1dd), val(sigma), value)
        ratio = 0.0
        if self.has_limits:
            ratio = max(abs(val(x)) * w for x, w in zip(u, self.inv_limits))
        return u, q2dd, q1dd, sigma, lam2, ratio

    def _small(self, M, h, J, Jdv, v, ref):
        """The double path for p <= 2 outputs (the templates of the paper): the general
        path's factorization of J̄ unrolled, without its loops and calls."""
        sl, i0, pi, ai = self._slice, self._i0, self.passive, self.actuated

        def take(row):  # the actuated entries of a row
            return row[sl] if sl is not None else [row[k] for k in ai]

        rows, rhs = [], []
        if i0 is not None:  # one passive coordinate: M11 is a number
            M12 = take(M[i0])
            inv = 1.0 / M[i0][i0]
            y1 = h[i0] * inv  # M11⁻¹ h1
            for r, Jr in enumerate(J):
                c = Jr[i0] * inv  # J1 M11⁻¹
                rows.append([a - c * x for a, x in zip(take(Jr), M12)])
                rhs.append(v[r] - Jdv[r] + Jr[i0] * y1)
        elif pi:  # M11⁻¹ M12 by columns (XT[c] = M11⁻¹ M12[:, c]) and M11⁻¹ h1, by Cholesky
            L11 = _cholesky([[M[i][j] for j in pi] for i in pi], math.sqrt)
            XT = [_cholesky_solve(L11, [M[i][k] for i in pi]) for k in ai]
            y1 = _cholesky_solve(L11, [h[i] for i in pi])
            for r, Jr in enumerate(J):
                J1 = [Jr[i] for i in pi]
                rows.append([a - sum(map(mul, J1, x)) for a, x in zip(take(Jr), XT)])
                rhs.append(v[r] - Jdv[r] + sum(map(mul, J1, y1)))
        else:
            for r, Jr in enumerate(J):
                rows.append(take(Jr))
                rhs.append(v[r] - Jdv[r])
        al = self.alpha if ref is not None else 0.0
        if len(rows) == 1:
            a = rows[0]
            n2 = sum(map(mul, a, a))
            if not math.isfinite(n2 + rhs[0]):  # a NaN or inf in the terms propagates here
                self._check_finite(M, h, J, Jdv, None)
                self._check_reduced(rhs, rows, None)  # or J̄ overflowed
            sigma = math.sqrt(n2)
            lam2 = 0.0 if sigma >= self.sigma_threshold else self._lam2(sigma, 1)
            # J̄⁺ = aᵀ / (|a|² + λ²); J̄⁺ J̄ = a aᵀ / (|a|² + λ²).
            g = n2 + lam2
            s = rhs[0] / g
            if al:
                t = al * sum(map(mul, a, ref)) / g
                q2dd = [x * s + al * r - t * x for x, r in zip(a, ref)]
            else:
                q2dd = [x * s for x in a]
        else:
            # Π J̄ = L Qᵀ with q1 = a / r11, q2 = w / r22, w = b − (q1·b) q1. One projection
            # suffices here: the orthogonality q2 loses, δ ~ ε |b| / r22, enters J̄ J̄ᵀ only as
            # r11 r22 δ ~ ε r11 |b|, the rounding of forming J̄ J̄ᵀ itself.
            a, b = rows
            e0, e1 = rhs
            na, nb = sum(map(mul, a, a)), sum(map(mul, b, b))
            if not math.isfinite(na + nb + e0 + e1):  # a NaN or inf propagates here
                self._check_finite(M, h, J, Jdv, None)
                self._check_reduced(rhs, rows, None)  # or J̄ overflowed
            if nb > na:  # the larger row first
                a, b, e0, e1, na = b, a, e1, e0, nb
            r11 = math.sqrt(na)
            if r11 > 0.0:
                k = sum(map(mul, a, b)) / na
                w = [y - k * x for x, y in zip(a, b)]
                r21, r22 = k * r11, math.sqrt(sum(map(mul, w, w)))
            else:
                w, r21, r22 = b, 0.0, 0.0
            s2 = r11 * r11 + r21 * r21 + r22 * r22
            d = r11 * r22
            smax = math.sqrt(0.5 * (s2 + math.sqrt(max(s2 * s2 - 4.0 * d * d, 0.0))))
            sigma = d / smax if smax > 0.0 and len(a) >= 2 else 0.0
            lam2 = 0.0 if sigma >= self.sigma_threshold else self._lam2(sigma, 2)
            if lam2 == 0.0:  # J̄⁺ Π⁻¹ (e0, e1) = Q L⁻¹ (e0, e1)
                z0 = e0 / r11
                z1 = (e1 - r21 * z0) / r22
            else:  # Q Lᵀ (L Lᵀ + λ² I)⁻¹ (e0, e1)
                g00, g01 = r11 * r11 + lam2, r11 * r21
                g11 = r21 * r21 + r22 * r22 + lam2
                det = g00 * g11 - g01 * g01
                w0, w1 = (g11 * e0 - g01 * e1) / det, (g00 * e1 - g01 * e0) / det
                z0, z1 = r11 * w0 + r21 * w1, r22 * w1
            if al:  # + α (I − J̄⁺ J̄) q̈2_ref; J̄⁺ J̄ = Q Qᵀ undamped
                k0 = sum(map(mul, a, ref)) / r11 if r11 > 0.0 else 0.0
                k1 = sum(map(mul, w, ref)) / r22 if r22 > 0.0 else 0.0
                if lam2:
                    b0, b1 = r11 * k0, r21 * k0 + r22 * k1  # Π J̄ q̈2_ref = L Qᵀ q̈2_ref
                    w0, w1 = (g11 * b0 - g01 * b1) / det, (g00 * b1 - g01 * b0) / det
                    k0, k1 = r11 * w0 + r21 * w1, r22 * w1
                z0, z1 = z0 - al * k0, z1 - al * k1
            # q̈2 = z0 q1 + z1 q2 (+ α q̈2_ref), with q1, q2 never formed.
            c0 = z0 / r11 if r11 > 0.0 else 0.0
            c1 = z1 / r22 if r22 > 0.0 else 0.0
            if al:
                q2dd = [c0 * x + c1 * y + al * r for x, y, r in zip(a, w, ref)]
            else:
                q2dd = [c0 * x + c1 * y for x, y in zip(a, w)]
        # Eq. (6) and eq. (2): q̈1 = −M11⁻¹(M12 q̈2 + h1), τ2 = M21 q̈1 + M22 q̈2 + h2.
        if i0 is not None:
            q1 = -(sum(map(mul, M12, q2dd)) + h[i0]) * inv
            q1dd = [q1]
            u = [h[k] + M[k][i0] * q1 + sum(map(mul, take(M[k]), q2dd)) for k in ai]
        elif pi:
            q1dd = [-(sum(x[i] * q for x, q in zip(XT, q2dd)) + y1[i]) for i in range(len(pi))]
            u = [
                h[k] + sum(M[k][i] * q for i, q in zip(pi, q1dd)) + sum(map(mul, take(M[k]), q2dd))
                for k in ai
            ]
        else:
            q1dd = []
            u = [h[k] + sum(map(mul, take(M[k]), q2dd)) for k in ai]
        if self.B_inv is not None:
            u = [sum(map(mul, row, u)) for row in self.B_inv]
        if not math.isfinite(sum(u) + sum(q2dd) + sum(q1dd)):
            self._check_finite(M, h, J, Jdv, None)
            self._check_solution((u, q2dd, q1dd), sigma, None)
        ratio = 0.0
        if self.has_limits:
            ratio = max([abs(x) * w for x, w in zip(u, self.inv_limits)])
        return u, q2dd, q1dd, sigma, lam2, ratio

    def _scalar(self, M, h, J0, jdv, v0, ref):
        """:meth:`_small` for one passive and one actuated coordinate and a scalar task, where
        every matrix is a number."""
        i, a = self._i0, self.actuated[0]
        Mi = M[i]
        inv = 1.0 / Mi[i]
        m12, h1 = Mi[a], h[i]
        j1 = J0[i]
        jb = J0[a] - j1 * inv * m12  # J̄
        e = v0 - jdv + j1 * h1 * inv
        if not math.isfinite(jb + e):  # a NaN or inf propagates here
            self._check_finite(M, h, [J0], [jdv], None)
            self._check_reduced([e], [[jb]], None)
        sigma = abs(jb)
        lam2 = 0.0 if sigma >= self.sigma_threshold else self._lam2(sigma, 1)
        g = jb * jb + lam2
        q2 = jb * e / g
        if ref is not None and self.alpha != 0.0:
            q2 += self.alpha * (1.0 - jb * jb / g) * ref[0]  # (I − J̄⁺ J̄) q̈2_ref
        q1 = -(m12 * q2 + h1) * inv
        u = h[a] + M[a][i] * q1 + M[a][a] * q2
        if self.B_inv is not None:
            u *= self.B_inv[0][0]
        if not math.isfinite(u + q1 + q2):
            self._check_finite(M, h, [J0], [jdv], None)
            self._check_solution(([u], [q2], [q1]), sigma, None)
        ratio = abs(u) * self.inv_limits[0] if self.has_limits else 0.0
        return [u], [q2], [q1], sigma, lam2, ratio

    def _lam2(self, sigma, p):
        """λ² below the threshold (or :class:`RankLossError` under the "raise" policy)."""
        if self.rank_policy == "raise":
            raise RankLossError(
                f"J̄ lost rank: σ_min = {sigma:.3g} < threshold {self.sigma_threshold:.3g} "
                f"(task dimension {p}, {len(self.actuated)} actuated coordinates)"
            )
        return damping_for(sigma, self.sigma_threshold)

    @staticmethod
    def _factor(Jbar, l_, val, sqrt):
        """Row-pivoted Gram-Schmidt Π J̄ = L Qᵀ: (order of the rows, L as rows, Q as columns)."""
        res = Jbar
        left = list(range(len(res)))
        coef = {r: [] for r in left}
        order, L, Q = [], [], []
        while left:
            norms = [(val(_dot(res[r], res[r])), r) for r in left]
            best_norm, best = max(norms, key=lambda t: t[0] if t[0] == t[0] else -1.0)
            left.remove(best)
            order.append(best)
            if best_norm > 0.0:
                rk = sqrt(_dot(res[best], res[best]))
                inv = 1.0 / rk
                q = [a * inv for a in res[best]]
            else:
                rk, q = 0.0, [0.0] * l_
            L.append(coef[best] + [rk])
            Q.append(q)
            for r in left:
                w = res[r]
                c = _dot(q, w)
                w = [a - c * b for a, b in zip(w, q)]
                c2 = _dot(q, w)
                res[r] = [a - c2 * b for a, b in zip(w, q)]
                coef[r].append(c + c2)
        return order, L, Q

    @staticmethod
    def _sigma_min(L, l_, p, value):
        """σ_min of the p × p lower-triangular L (0 if l < p: J̄ cannot have rank p)."""
        if l_ < p or p == 0:
            return 0.0
        if p == 1:
            return L[0][0]
        if p == 2 and value is None:
            a, b, c = L[0][0], L[1][0], L[1][1]
            s2 = a * a + b * b + c * c
            d = abs(a * c)
            smax = math.sqrt(0.5 * (s2 + math.sqrt(max(s2 * s2 - 4.0 * d * d, 0.0))))
            return d / smax if smax > 0.0 else 0.0
        full = [row + [0.0] * (p - len(row)) for row in L]
        Lv = np.array([[(value or float)(x) for x in row] for row in full])
        U, s, Vt = np.linalg.svd(Lv)
        if value is None:
            return float(s[-1])
        # dσ = uᵀ dL v for a simple singular value: exact to first order.
        u, w = U[:, -1].tolist(), Vt[-1].tolist()
        return _dot(u, [_dot(row, w) for row in full])

    @staticmethod
    def _combine(Q, z, l_):
        """Σ_k z_k q_k."""
        out = [0.0] * l_
        for zk, q in zip(z, Q):
            out = [o + zk * b for o, b in zip(out, q)]
        return out

    def _pinv(self, L, Q, lam2, bp, l_, sqrt):
        """J̄⁺ b for the permuted b (bp = Π b)."""
        p = len(L)
        if lam2 == 0.0:  # Q L⁻¹ Π b, forward substitution
            z = [0.0] * p
            for k in range(p):
                z[k] = (bp[k] - _dot(L[k][:k], z[:k])) / L[k][k]
        else:  # Q Lᵀ (L Lᵀ + λ² I)⁻¹ Π b
            full = [row + [0.0] * (p - len(row)) for row in L]
            G = [[_dot(full[i], full[j]) for j in range(p)] for i in range(p)]
            for i in range(p):
                G[i][i] = G[i][i] + lam2
            w = _cholesky_solve(_cholesky(G, sqrt), bp)
            z = [_dot([full[i][k] for i in range(p)], w) for k in range(p)]
        return self._combine(Q, z, l_)

    @staticmethod
    def _check_finite(M, h, J, Jdv, value):
        if value is None and math.isfinite(sum(map(sum, M)) + sum(h) + sum(map(sum, J)) + sum(Jdv)):
            return  # a NaN or inf makes the sum non-finite; a huge sum is checked entry-wise
        val = value or float
        for name, rows in (("M", M), ("h", [h]), ("J", J), ("Jdotv", [Jdv])):
            flat = [val(x) for row in rows for x in row]
            if not all(math.isfinite(x) for x in flat):
                raise NonFiniteTorqueError(
                    f"TS-PFL: {name} has non-finite entries (state too large, or the task space "
                    f"returned NaN/inf): {flat[:8]}"
                )

    @staticmethod
    def _check_solution(parts, sigma, value):
        """NonFiniteTorqueError if the (u, q̈2, q̈1) in ``parts`` overflowed."""
        if value is None and math.isfinite(sum(map(sum, parts))):
            return
        val = value or float
        if not all(math.isfinite(val(x)) for part in parts for x in part):
            raise NonFiniteTorqueError(
                f"TS-PFL: the solution overflowed (torque {[val(x) for x in parts[0]]}, σ_min "
                f"{sigma:.3g}); the state or command is too large for double precision"
            )

    @staticmethod
    def _check_reduced(rhs, Jbar, value):
        """NonFiniteTorqueError if J̄ or the task-space right-hand side overflowed (products of
        finite but huge terms)."""
        val = value or float
        if not all(math.isfinite(val(x)) for part in (rhs, *Jbar) for x in part):
            raise NonFiniteTorqueError(
                "TS-PFL: J̄ or v − J̇v + J1 M11⁻¹ h1 overflowed; the state or command is too "
                "large for double precision"
            )


def solve_tspfl(
    M: np.ndarray,
    h: np.ndarray,
    actuated: np.ndarray,
    B_act: np.ndarray,
    J: np.ndarray,
    Jdotv: np.ndarray,
    v_des: np.ndarray,
    *,
    q2dd_ref: np.ndarray | None = None,
    alpha: float = 1.0,
    sigma_threshold: float = DEFAULT_SIGMA_THRESHOLD,
    rank_policy: str = "damped",
    effort_limits: np.ndarray | None = None,
) -> TspflResult:
    """Eq. (3)/(11) for q̈2, eq. (6) for q̈1 and eq. (2) for τ (in double).

    Args:
      M: mass matrix (nv, nv).
      h: bias h + φ of eqs. (1)-(2): everything but M v̇ and the actuation, i.e.
        M v̇ + h = Bu (Drake: h = C(q, v) v − τ_g − τ_applied).
      actuated: boolean mask (nv,) of actuated velocities (rows of B with an entry).
      B_act: the actuated rows of the actuation matrix (l, nu), invertible.
      J, Jdotv: task Jacobian (p, nv) and bias (p,).
      v_des: commanded task acceleration v (p,).
      q2dd_ref: lower-priority actuated acceleration (l,) of Theorem 2; None = 0.
      alpha: gain of the null-space term.
      sigma_threshold: σ_min of J̄ below which the rank policy applies.
      rank_policy: "damped" (damped least squares, λ from :func:`damping_for`) or "raise"
        (:class:`RankLossError`).
      effort_limits: per-actuator limits for the effort ratio (inf = none).
    """
    solver = TspflSolver(actuated, B_act, effort_limits, alpha, sigma_threshold, rank_policy)
    ref = None if q2dd_ref is None else np.asarray(q2dd_ref, dtype=float).tolist()
    u, q2dd, q1dd, sigma, lam2, ratio = solver.solve(
        np.asarray(M, dtype=float).tolist(),
        np.asarray(h, dtype=float).tolist(),
        np.asarray(J, dtype=float).tolist(),
        np.asarray(Jdotv, dtype=float).tolist(),
        np.asarray(v_des, dtype=float).tolist(),
        ref,
    )
    return TspflResult(
        u=np.array(u, dtype=float),
        q2dd=np.array(q2dd, dtype=float),
        q1dd=np.array(q1dd, dtype=float),
        sigma_min=float(sigma),
        damping=math.sqrt(lam2),
        effort_ratio=float(ratio),
    )
