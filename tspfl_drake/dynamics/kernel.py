"""PlanarChainKernel: the kernel's Python face (batches in, arrays out)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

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
    _MSUF,
    _MTOT,
    _NPRM,
    _NSC,
    _Q0REF,
    _REFL,
    _REPS,
    _ROLL,
    _S,
    COM_RADIUS_EPS,
)
from tspfl_drake.dynamics.collocation import FD_STEP, _hs_defect_rows
from tspfl_drake.dynamics.general import (
    TASK_COM,
    TASK_LINEAR,
    _gcom_state_rows,
    _gforward_rows,
    _gintegrate_rows,
    _gpfl_integrate_rows,
    _gpfl_rows,
    _gterms_rows,
)
from tspfl_drake.dynamics.rows import (
    _com_state_rows,
    _forward_dynamics_rows,
    _integrate_rows,
    _pfl_integrate_rows,
    _pfl_rows,
    _terms_rows,
)
from tspfl_drake.dynamics.threads import run_rows
from tspfl_drake.errors import NonFiniteStateError
from tspfl_drake.robots.chain import PRISMATIC, REVOLUTE, PlanarChain, read_planar_chain

#: The kernel's parameters are the planar chain read from the plant.
ChainParameters = PlanarChain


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
    """Batched, compiled dynamics of a planar serial chain read from a MultibodyPlant.

    Build with :meth:`from_plant`. Every method takes batches (B rows) of float64 states in the
    plant's velocity order and returns float64 arrays; see :mod:`tspfl_drake.dynamics` for the
    mathematics. Chains of revolute joints run the O(n) recursions of
    :mod:`~tspfl_drake.dynamics.blocks`, a rolling first joint included (its terms added); a
    chain with a prismatic joint, and every linear task, run
    :mod:`~tspfl_drake.dynamics.general`. Results are deterministic (independent of the thread
    count).
    """

    def __init__(self, params: ChainParameters, joint_names: tuple[str, ...] = ()):
        p = params
        n = p.mass.shape[0]
        self.params = p
        self.joint_names = tuple(joint_names) or tuple(p.joint_names)
        self.n = n
        #: True when some joint is prismatic: every call runs the general path. A rolling first
        #: joint runs the O(n) recursions with its terms added (``blocks._rolling_mass``,
        #: ``_rolling_force``, ``_vdot``).
        self.general = bool(np.any(p.joint_type == PRISMATIC))
        if p.rolling_radius != 0.0 and (p.joint_type[0] != REVOLUTE or p.axis_sign[0] != 1):
            raise ValueError("a rolling first joint must be revolute about +y")
        self._typ = np.ascontiguousarray(p.joint_type, dtype=np.int64).copy()
        self._sl = _fresh(p.slide_axis)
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
        sc[_E0] = p.fixed_potential_energy
        sc[_ROLL] = p.rolling_radius
        sc[_Q0REF] = p.rolling_reference
        self._sc = sc
        self._bmat = _fresh(B)
        self._qlo = _fresh(p.position_lower)
        self._qhi = _fresh(p.position_upper)
        self._elim = _fresh(p.effort_limit)

    @classmethod
    def from_plant(
        cls,
        plant: MultibodyPlant,
        context=None,
        *,
        rolling_radius: float = 0.0,
        rolling_reference: float = 0.0,
    ) -> PlanarChainKernel:
        """Reads a finalized plant (parameters from ``context``, default: the plant's defaults).

        ``rolling_radius`` > 0 makes the first (revolute, +y) joint roll: its point is the
        centre of a disc of that radius rolling on the world's x axis (a sphere foot on flat
        ground), at the plant's joint origin when q0 = ``rolling_reference``. The plant itself
        stays pinned; the kernel's dynamics, COM and task are the rolling chain's.

        Raises:
          NotPlanarChainError: the plant is not a serial chain of revolute joints about ±y with
            every frame in the x-z plane, has other force elements, PD actuators, ...
        """
        params = read_planar_chain(plant, context)
        if rolling_radius:
            if not (0.0 < rolling_radius < math.inf):
                raise ValueError(f"rolling_radius must be finite and >= 0: {rolling_radius!r}")
            params = dataclasses.replace(
                params,
                rolling_radius=float(rolling_radius),
                rolling_reference=float(rolling_reference),
            )
        return cls(params, params.joint_names)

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
        if self.general:
            run_rows(_gterms_rows, nb, q, v, self._prm, self._typ, self._sl, self._sc, M, cv, tg,
                     pc, Jc)  # fmt: skip
        else:
            run_rows(_terms_rows, nb, q, v, self._prm, self._sc, M, cv, tg, pc, Jc)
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

    def com_terms(self, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`com`, :meth:`com_jacobian` and :meth:`com_bias` from one evaluation: the COM
        (B, 2), its Jacobian (B, 2, n) and bias acceleration (B, 2)."""
        _, _, _, pc, Jc = self._terms(q, v)
        return pc[:, :2], Jc, pc[:, 2:]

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
        if self.general:
            run_rows(
                _gcom_state_rows, q.shape[0], q, v, self._prm, self._typ, self._sl, self._sc, out
            )
        else:
            run_rows(_com_state_rows, q.shape[0], q, v, self._prm, self._sc, out)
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
        nb, lim = q.shape[0], (self._bmat, self._elim, out)
        if self.general:
            run_rows(_gforward_rows, nb, q, v, u, self._prm, self._typ, self._sl, self._sc, *lim)
        else:
            run_rows(_forward_dynamics_rows, nb, q, v, u, self._prm, self._sc, *lim)
        return out

    def collocation_defects(self, Z, fd: float = FD_STEP) -> tuple[np.ndarray, np.ndarray]:
        """Hermite-Simpson defects of knot intervals and their gradients, as Drake's
        ``DirectCollocationConstraint`` on the plant (:mod:`~tspfl_drake.dynamics.collocation`).

        Args:
          Z: rows [h, q0, v0, q1, v1, u0, u1], shape (B, 1 + 4n + 2m); h > 0.
          fd: step of the fourth-order central differences for ∂v̇/∂q and ∂v̇/∂v.
        Returns:
          (defects (B, 2n), gradients (B, 2n, 1 + 4n + 2m)).
        """
        n2, m = 2 * self.n, self.num_actuators
        Z = _as_batch("Z", Z, 1 + 2 * n2 + 2 * m)
        if np.any(Z[:, 0] <= 0.0):
            raise ValueError("a knot interval's h must be positive")
        nb = Z.shape[0]
        D = np.empty((nb, n2))
        G = np.empty((nb, n2, Z.shape[1]))
        run_rows(_hs_defect_rows, nb, Z, self.general, self._prm, self._typ, self._sl, self._sc,
                 self._bmat, self._elim, float(fd), D, G)  # fmt: skip
        return D, G

    def collocation_defect_into(self, z: np.ndarray, D: np.ndarray, G: np.ndarray) -> None:
        """:meth:`collocation_defects` of one interval into preallocated D (1, 2n) and G
        (1, 2n, 1 + 4n + 2m), ``z`` a (1, 1 + 4n + 2m) float64 row, without the batch checks:
        SNOPT's hot loop (:class:`~tspfl_drake.planning.collocation_kernel.KernelDefect`)."""
        _hs_defect_rows(0, 1, z, self.general, self._prm, self._typ, self._sl, self._sc,
                        self._bmat, self._elim, FD_STEP, D, G)  # fmt: skip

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
        limits = (self._bmat, self._elim, self._qlo, self._qhi, qo, vo, ok)
        nb, hh = q.shape[0], dt / substeps
        if self.general:
            run_rows(_gintegrate_rows, nb, q, v, u, hh, substeps, self._prm, self._typ, self._sl,
                     self._sc, *limits)  # fmt: skip
        else:
            run_rows(_integrate_rows, nb, q, v, u, hh, substeps, self._prm, self._sc, *limits)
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
          sigma_threshold: σ_min below which J̄⁺ is damped (see :mod:`tspfl_drake.dynamics`).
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
        node = (self.passive_indices, self.actuated_indices, self._b2p, s, tau, sig)
        nb = q.shape[0]
        if self.general:
            C = np.zeros((2, self.n))
            run_rows(_gpfl_rows, nb, q, v, V, R, use_ref, self._prm, self._typ, self._sl, self._sc,
                     TASK_COM, C, *node)  # fmt: skip
        else:
            run_rows(_pfl_rows, nb, q, v, V, R, use_ref, self._prm, self._sc, *node)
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
        node = (self.passive_indices, self.actuated_indices, self._b2p, s, self._elim)
        out = (self._qlo, self._qhi, qo, vo, ok, ratio)
        nb, hh = q.shape[0], dt / substeps
        if self.general:
            C = np.zeros((2, self.n))
            run_rows(_gpfl_integrate_rows, nb, q, v, Vsel, hh, substeps, self._prm, self._typ,
                     self._sl, self._sc, TASK_COM, C, *node, *out)  # fmt: skip
        else:
            run_rows(_pfl_integrate_rows, nb, q, v, Vsel, hh, substeps, self._prm, self._sc, *node,
                     *out)  # fmt: skip
        return qo, vo, ok, ratio

    # -- TS-PFL with a linear task y = C q ------------------------------------------------------

    def _task_matrix(self, C) -> np.ndarray:
        C = np.array(C, dtype=np.float64, order="C", ndmin=2)
        if C.ndim != 2 or C.shape[1] != self.n or C.shape[0] not in (1, 2):
            raise ValueError(
                f"a linear task C must have 1 or 2 rows of {self.n} entries, got {np.shape(C)}"
            )
        if not np.all(np.isfinite(C)):
            raise ValueError("a linear task C must be finite")
        return C

    def pfl_linear_task(self, q, v, V, C, sigma_threshold: float, q2dd_ref=None):
        """TS-PFL torques for the task y = C q (Theorem 1; C of 1 or 2 rows, constant, so
        J = C and J̇v = 0): collocated PFL with C selecting the actuated coordinates,
        non-collocated with the passive ones, or any fixed combination (a pole's absolute
        angle). As :meth:`pfl_com_task` otherwise; V has one column per row of C."""
        s = self._check_pfl(sigma_threshold)
        C = self._task_matrix(C)
        q, v = self._qv(q, v)
        V = _as_batch("V", V, C.shape[0])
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
        node = (self.passive_indices, self.actuated_indices, self._b2p, s, tau, sig)
        run_rows(_gpfl_rows, q.shape[0], q, v, V, R, use_ref, self._prm, self._typ, self._sl,
                 self._sc, TASK_LINEAR, C, *node)  # fmt: skip
        return tau, sig

    def pfl_linear_task_integrate(
        self, q, v, Vsel, C, dt: float, substeps: int, sigma_threshold: float
    ):
        """As :meth:`pfl_com_task_integrate`, for the task y = C q."""
        s = self._check_pfl(sigma_threshold)
        C = self._task_matrix(C)
        q, v = self._qv(q, v)
        Vsel = _as_batch("Vsel", Vsel, C.shape[0])
        if Vsel.shape[0] != q.shape[0]:
            raise ValueError(f"Vsel must have one row per state, got {Vsel.shape} for {q.shape}")
        dt, substeps = self._steps(dt, substeps)
        qo = np.empty_like(q)
        vo = np.empty_like(v)
        ok = np.empty(q.shape[0], dtype=np.bool_)
        ratio = np.empty(q.shape[0])
        node = (self.passive_indices, self.actuated_indices, self._b2p, s, self._elim)
        out = (self._qlo, self._qhi, qo, vo, ok, ratio)
        run_rows(_gpfl_integrate_rows, q.shape[0], q, v, Vsel, dt / substeps, substeps,
                 self._prm, self._typ, self._sl, self._sc, TASK_LINEAR, C, *node, *out)  # fmt: skip
        return qo, vo, ok, ratio
