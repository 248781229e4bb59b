"""TS-PFL for one state of a planar chain, compiled: the fast path of
:class:`~tspfl_drake.control.pfl.TaskSpacePFL`.

A ``TaskSpacePFL`` evaluation from Python costs a dozen MultibodyPlant calls (mass matrix,
inverse dynamics, COM position, Jacobian and bias) and the law's arithmetic on lists. On a
planar chain (:func:`~tspfl_drake.robots.chain.read_planar_chain`) the kernel computes the same
terms in one compiled call. :func:`_law` evaluates the task, y = [COM angle, COM distance],
y = [COM angle] (about the chain's pivot, as :mod:`tspfl_drake.control.task_space` defines them)
or y = C q (rows of C select joint coordinates), then hands J and J̇v to the kernel's TS-PFL map
(:func:`~tspfl_drake.dynamics.general._gpfl_node`, the planner's own, with J as the task
matrix and the command v − J̇v: for ÿ = J q̈ + J̇v the two are the same law) and adds Theorem
2's null-space term. So the controller and the planner share their compiled code and the
mathematics the tests prove against the plant.

:meth:`TspflLaw.solve` fills :attr:`TspflLaw.out` with y, ẏ, the torque u, q̈2, q̈1, σ_min, λ²
and the effort ratio, and returns a status; anything but :data:`OK` (a non-finite input or
result, rank loss under the "raise" policy) means: ask the plant's path, which raises the error
with its message.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from tspfl_drake.dynamics.blocks import (
    _J0X,
    _J0Z,
    _NPRM,
    _NSC,
    _NW,
    _com_terms,
    _composite,
    _gen_forces,
    _kinematics,
    _mass_matrix,
    _pfl_solve,
    jit,
    jit_entry,
)
from tspfl_drake.dynamics.general import _GNW, _gnull_space_term, _gterms
from tspfl_drake.dynamics.threads import wait_for_compile

if TYPE_CHECKING:  # the compiled functions here are compiled ahead without pydrake (warmup)
    from tspfl_drake.dynamics.kernel import PlanarChainKernel

#: Status of :meth:`TspflLaw.solve`: the result is in :attr:`TspflLaw.out`.
OK = 0
#: The state, the command or the null-space reference is not finite.
BAD_INPUT = 1
#: σ_min is below the threshold and the rank policy is "raise".
RANK_LOSS = 2
#: The task or the solution overflowed.
NOT_FINITE = 3

#: Task kinds: y = [COM angle, COM distance], y = [COM angle], y = C q.
COM_ANGLE_LENGTH, COM_ANGLE, LINEAR = 0, 1, 2
#: Modes of the compiled law: y and ẏ only; the law; the law with q̈2_ref.
TASK, SOLVE, SOLVE_REF = 0, 1, 2

# The integer layout I: sizes and flags, then joint types, passive and actuated indices.
_N, _P, _KIND, _RAISE, _NM, _NL, _NA = range(7)
_IHEAD = 7
# The float layout F: sc, prm, slide axes, these scalars, B2⁺, 1 / effort limits, the COM
# angle's unwrapping weights, C.
_TH, _ALPHA, _EPS = range(3)
_FHEAD = 3
# Where the output holds the COM angle's unwrapping reference (after the law's outputs).
_WRAP = -1
_TWO_PI = 2.0 * math.pi


@jit
def _sum(a):
    s = 0.0
    for k in range(a.shape[0]):
        s += a[k]
    return s


@jit
def _inputs_finite(x, vd, ref, mode):
    """The state, and in the SOLVE modes the command (and q̈2_ref), are finite (a NaN or inf
    makes a sum non-finite; so does a sum that overflows, which the plant's path then judges
    entry by entry)."""
    if not math.isfinite(_sum(x)):
        return False
    if mode != TASK and not math.isfinite(_sum(vd)):
        return False
    return mode != SOLVE_REF or math.isfinite(_sum(ref))


@jit
def _law_finish(q, v, vd, ref, M, h, pc, Jc, F, I, out, mode):
    """The task from the terms (``pc``: the COM from the pivot and its bias, ``Jc``: the COM
    Jacobian), then the law; writes ``out`` and returns a status."""
    n, p, kind, nm, nl, na = I[_N], I[_P], I[_KIND], I[_NM], I[_NL], I[_NA]
    o = _NSC + _NPRM * n + 2 * n
    th, alpha = F[o + _TH], F[o + _ALPHA]
    o += _FHEAD
    b2p = F[o : o + na * nl].reshape((na, nl))
    inv_lim = F[o + na * nl : o + na * nl + na]
    o += na * nl + na
    refw = F[o : o + n]
    C = F[o + n : o + n + p * n].reshape((p, n))
    pidx = I[_IHEAD + n : _IHEAD + n + nm]
    aidx = I[_IHEAD + n + nm : _IHEAD + n + nm + nl]
    jt = np.zeros((p, n))  # the task Jacobian J
    jv0 = jv1 = 0.0  # and J̇v
    if kind == LINEAR:  # J = C, rows of the identity: y = C q
        for r in range(p):
            t = 0.0
            for i in range(n):
                jt[r, i] = C[r, i]
                if C[r, i] != 0.0:
                    t = q[i]
            out[r] = t
    else:  # polar coordinates of the COM about the pivot, as control.task_space._polar
        cx, cz = pc[0], pc[1]
        r2 = cx * cx + cz * cz
        rr = math.sqrt(r2)
        reference = 0.0
        for i in range(n):
            reference += refw[i] * q[i]
        # The angle is wrapped in Python (TspflLaw.y): here atan2 and the reference.
        out[0] = math.atan2(-cx, -cz)
        out[_WRAP] = reference
        if p == 2:
            out[1] = rr
        if rr > F[_NSC + _NPRM * n + 2 * n + _EPS]:
            ax, az, bx, bz = cz / r2, -cx / r2, cx / rr, cz / rr
            td = rd = 0.0
            for i in range(n):
                jt[0, i] = ax * Jc[0, i] + az * Jc[1, i]
                td += jt[0, i] * v[i]
                rd += (bx * Jc[0, i] + bz * Jc[1, i]) * v[i]
                if p == 2:
                    jt[1, i] = bx * Jc[0, i] + bz * Jc[1, i]
            jv0 = (cz * pc[2] - cx * pc[3]) / r2 - 2.0 * td * rd / rr
            jv1 = (cx * pc[2] + cz * pc[3]) / rr + rr * td * td
    for r in range(p):  # ẏ = J v
        t = 0.0
        for i in range(n):
            t += jt[r, i] * v[i]
        out[p + r] = t
    if mode == TASK:
        return OK
    A11 = np.empty((nm, nm))
    X = np.empty((nm, nl + 1))
    jb = np.empty((p, nl))
    K = np.empty((nl, p))
    aq = np.empty((n, p))
    bq = np.empty(n)
    au = np.empty((na, p))
    bu = np.empty(na)
    dq = np.zeros(n)
    sigma = _pfl_solve(M, h, jt, jv0, jv1, pidx, aidx, b2p, th, A11, X, jb, K, aq, bq, au, bu)
    lam2 = 0.0
    if sigma < th:
        if I[_RAISE]:
            return RANK_LOSS
        s = sigma / th
        lam2 = th * th * (1.0 - s * s)
    if mode == SOLVE_REF and alpha != 0.0:  # Theorem 2: + α (I − J̄⁺J̄) q̈2_ref
        r_ = np.empty(nl)
        for c in range(nl):
            r_[c] = alpha * ref[c]
        _gnull_space_term(r_, M, X, jb, K, pidx, aidx, b2p, dq, bu)
    o = 2 * p
    total = sigma
    for k in range(na):  # u = au V + bu
        t = bu[k]
        for r in range(p):
            t += au[k, r] * vd[r]
        out[o + k] = t
        total += t
    for c in range(nl + nm):  # q̈2, then q̈1
        i = aidx[c] if c < nl else pidx[c - nl]
        t = bq[i] + dq[i]
        for r in range(p):
            t += aq[i, r] * vd[r]
        out[o + na + c] = t
        total += t
    if not math.isfinite(total):
        return NOT_FINITE
    ratio = 0.0
    for k in range(na):
        t = abs(out[o + k]) * inv_lim[k]
        if t > ratio:
            ratio = t
    o += na + nl + nm
    out[o] = sigma
    out[o + 1] = lam2
    out[o + 2] = ratio
    return OK


@jit_entry
def _law_revolute(x, vd, ref, F, I, out, mode):
    """:func:`_law_finish` on the O(n) recursions of a chain of revolute joints."""
    if not _inputs_finite(x, vd, ref, mode):
        return BAD_INPUT
    n = I[_N]
    sc = F[:_NSC]
    prm = F[_NSC : _NSC + _NPRM * n].reshape((_NPRM, n))
    q, v = x[:n], x[n:]
    w = np.empty((_NW, n))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    _kinematics(q, v, prm, sc, w)
    _composite(prm, w)
    _com_terms(v, prm, sc, w, pc, Jc)
    pc[0] -= sc[_J0X]  # the COM from the pivot (the first joint)
    pc[1] -= sc[_J0Z]
    if mode != TASK:
        _mass_matrix(prm, w, M)
        _gen_forces(v, prm, sc, w, 1.0, -1.0, 1.0, h)
    return _law_finish(q, v, vd, ref, M, h, pc, Jc, F, I, out, mode)


@jit_entry
def _law_general(x, vd, ref, F, I, out, mode):
    """:func:`_law_finish` on the general path's terms (a chain with a prismatic joint)."""
    if not _inputs_finite(x, vd, ref, mode):
        return BAD_INPUT
    n = I[_N]
    sc = F[:_NSC]
    prm = F[_NSC : _NSC + _NPRM * n].reshape((_NPRM, n))
    sl = F[_NSC + _NPRM * n : _NSC + _NPRM * n + 2 * n].reshape((n, 2))
    typ = I[_IHEAD : _IHEAD + n]
    q, v = x[:n], x[n:]
    w = np.empty((_GNW, n))
    Jb = np.empty((n, n, 2))
    M = np.empty((n, n))
    h = np.empty(n)
    pc = np.empty(4)
    Jc = np.empty((2, n))
    _gterms(q, v, prm, typ, sl, sc, w, Jb, M, h, 1.0, -1.0, 1.0, pc, Jc)
    pc[0] -= sc[_J0X]
    pc[1] -= sc[_J0Z]
    return _law_finish(q, v, vd, ref, M, h, pc, Jc, F, I, out, mode)


class TspflLaw:
    """The compiled TS-PFL law for one planar chain and task; see the module docstring.

    Args:
      kernel: the plant's kernel (:meth:`PlanarChainKernel.from_plant`), for its parameters.
      kind: :data:`COM_ANGLE_LENGTH`, :data:`COM_ANGLE` or :data:`LINEAR`.
      task_matrix: for :data:`LINEAR`, C: 1 or 2 rows of the identity (the joint coordinates
        y selects).
      from_up: the COM angle is measured from up (the upright pose is 0), else from down.
      reference_weights: the COM angle's unwrapping reference, a linear function of q (n,).
      polar_eps: at a COM distance from the pivot at most this (m), J and J̇v are zero.
      alpha, sigma_threshold, raise_on_rank_loss: the law's gains and rank policy.
    """

    def __init__(
        self,
        kernel: PlanarChainKernel,
        *,
        kind: int,
        task_matrix=None,
        from_up: bool = True,
        reference_weights=None,
        polar_eps: float = 0.0,
        alpha: float,
        sigma_threshold: float,
        raise_on_rank_loss: bool,
    ):
        wait_for_compile()
        k = kernel
        if k.params.rolling_radius != 0.0:
            raise ValueError("the compiled law is for a plant's own chain, not a rolling one")
        n, nm, nl, na = k.n, len(k.passive_indices), len(k.actuated_indices), k.num_actuators
        if kind == LINEAR:
            C = np.array(task_matrix, dtype=float, ndmin=2)
            if C.shape[1] != n or not np.all(((C == 0.0) | (C == 1.0)) & (C.sum(1) == 1)[:, None]):
                raise ValueError(f"a linear task here selects joint coordinates, got C = {C}")
        else:
            C = np.zeros((1 if kind == COM_ANGLE else 2, n))
        p = C.shape[0]
        if not 1 <= p <= 2:
            raise ValueError(f"the compiled law takes 1 or 2 task outputs, got {p}")
        self.p, self.polar = p, kind != LINEAR
        self._offset = math.pi if from_up else 0.0
        head = np.array([n, p, kind, raise_on_rank_loss, nm, nl, na], dtype=np.int64)
        self._I = np.concatenate([head, k._typ, k.passive_indices, k.actuated_indices])
        refw = np.zeros(n) if reference_weights is None else reference_weights
        scalars = [sigma_threshold, alpha, polar_eps]
        parts = [k._sc, k._prm, k._sl, scalars, k._b2p, 1.0 / k._elim, refw, C]
        self._F = np.concatenate([np.ravel(np.asarray(a, dtype=float)) for a in parts])
        self._run = _law_general if k.general else _law_revolute
        self._zero_ref = np.zeros(nl)
        self._vd0 = np.zeros(p)
        #: y (the COM angle before wrapping), ẏ, u, q̈2, q̈1, σ_min, λ², effort ratio of the last
        #: call, then the angle's unwrapping reference.
        self.out = np.zeros(2 * p + na + nl + nm + 4)
        o = 2 * p
        self.ydot = self.out[p:o]
        self.u = self.out[o : o + na]
        self.q2dd = self.out[o + na : o + na + nl]
        self.q1dd = self.out[o + na + nl : o + na + nl + nm]
        self._tail = o + na + nl + nm

    def task(self, x: np.ndarray) -> int:
        """y and ẏ at the state x = (q, v) (see :meth:`y`, :attr:`ydot`); returns a status."""
        return self._run(x, self._vd0, self._zero_ref, self._F, self._I, self.out, TASK)

    def solve(self, x: np.ndarray, v_desired: np.ndarray, q2dd_ref=None) -> int:
        """The law at the state x for the command v (and q̈2_ref) into :attr:`out`; returns a
        status (:data:`OK`, or why the plant's path must answer)."""
        if q2dd_ref is None:
            return self._run(x, v_desired, self._zero_ref, self._F, self._I, self.out, SOLVE)
        return self._run(x, v_desired, q2dd_ref, self._F, self._I, self.out, SOLVE_REF)

    def y(self) -> list:
        """y of the last call: the COM angle unwrapped against its reference as
        :mod:`~tspfl_drake.control.task_space` does (``reference + wrap(atan2 - reference)``,
        minus π from up), in Python's arithmetic so that it is the same number."""
        y = self.out[: self.p].tolist()
        if self.polar:
            ref = float(self.out[_WRAP])
            y[0] = ref + ((y[0] - ref + math.pi) % _TWO_PI - math.pi) - self._offset
        return y

    def solution(self) -> tuple:
        """The last :meth:`solve` as the plant path's tuple (u, q̈2, q̈1, σ_min, λ², effort
        ratio), copied."""
        t = self._tail
        sigma, lam2, ratio = self.out[t : t + 3].tolist()
        return self.u.tolist(), self.q2dd.tolist(), self.q1dd.tolist(), sigma, lam2, ratio
