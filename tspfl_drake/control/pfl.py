"""Task-space partial feedback linearization (TS-PFL): Theorems 1 and 2 of Shkolnik & Tedrake.

The math lives in :func:`solve_tspfl` (a pure function of the dynamics terms, used by the
controller, the planner's reference rollout and the tests); :class:`TaskSpacePFL` wraps it as a
Drake ``LeafSystem``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.framework import LeafSystem, ValueProducer

from tspfl_drake.control.task_space import TaskSpace, check_task_plant
from tspfl_drake.errors import NonFiniteStateError, NonFiniteTorqueError, RankLossError
from tspfl_drake.robots.actuation import actuated_velocity_mask, require_actuators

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
    """Eq. (3)/(11) for q̈2, eq. (6) for q̈1 and eq. (2) for τ.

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
    _check_gains(alpha, sigma_threshold, rank_policy)
    for name, arr in (("M", M), ("h", h), ("J", J), ("Jdotv", Jdotv)):
        if not np.all(np.isfinite(arr)):
            raise NonFiniteTorqueError(
                f"TS-PFL: {name} has non-finite entries (state too large, or the task space "
                f"returned NaN/inf): {np.asarray(arr).ravel()[:8]}"
            )
    passive = ~actuated
    M11 = M[np.ix_(passive, passive)]
    M12 = M[np.ix_(passive, actuated)]
    M21 = M[np.ix_(actuated, passive)]
    M22 = M[np.ix_(actuated, actuated)]
    h1, h2 = h[passive], h[actuated]
    J1, J2 = J[:, passive], J[:, actuated]
    p, l_ = J2.shape
    if passive.any():
        # One Cholesky of M11 serves M11⁻¹M12 and M11⁻¹h1.
        L = np.linalg.cholesky(M11)
        sol = np.linalg.solve(L.T, np.linalg.solve(L, np.column_stack([M12, h1])))
        M11inv_M12, M11inv_h1 = sol[:, :-1], sol[:, -1]
        Jbar = J2 - J1 @ M11inv_M12  # J̄ = J2 − J1 M11⁻¹ M12
        rhs = v_des - Jdotv + J1 @ M11inv_h1
    else:
        M11inv_M12 = np.zeros((0, l_))
        M11inv_h1 = np.zeros(0)
        Jbar = J2
        rhs = v_des - Jdotv
    s = np.linalg.svd(Jbar, compute_uv=False)
    sigma_min = float(s[p - 1]) if l_ >= p and p > 0 else 0.0
    lam2 = damping_for(sigma_min, sigma_threshold)
    if lam2 > 0.0 and rank_policy == "raise":
        raise RankLossError(
            f"J̄ lost rank: σ_min = {sigma_min:.3g} < threshold {sigma_threshold:.3g} "
            f"(task dimension {p}, {l_} actuated coordinates)"
        )
    # J̄⁺ = J̄ᵀ (J̄ J̄ᵀ + λ² I)⁻¹ (λ = 0: the right Moore-Penrose inverse of Theorem 1).
    G = Jbar @ Jbar.T + lam2 * np.eye(p)
    Jbar_pinv = np.linalg.solve(G, Jbar).T
    q2dd = Jbar_pinv @ rhs
    if q2dd_ref is not None and alpha != 0.0:
        N = np.eye(l_) - Jbar_pinv @ Jbar  # null-space projector of Theorem 2
        q2dd = q2dd + alpha * (N @ q2dd_ref)
    q1dd = -(M11inv_M12 @ q2dd + M11inv_h1)  # eq. (6)
    tau2 = M21 @ q1dd + M22 @ q2dd + h2  # eq. (2)
    u = np.linalg.solve(B_act, tau2)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(q2dd)) and np.all(np.isfinite(q1dd))):
        raise NonFiniteTorqueError(
            f"TS-PFL: the solution overflowed (torque {u}, σ_min {sigma_min:.3g}); the state or "
            "command is too large for double precision"
        )
    ratio = 0.0
    if effort_limits is not None and len(u):
        with np.errstate(divide="ignore"):
            ratio = float(np.max(np.abs(u) / effort_limits))
    return TspflResult(
        u=u, q2dd=q2dd, q1dd=q1dd, sigma_min=sigma_min, damping=math.sqrt(lam2), effort_ratio=ratio
    )


def _check_gains(alpha, sigma_threshold, rank_policy) -> None:
    if rank_policy not in ("damped", "raise"):
        raise ValueError(f"rank_policy must be 'damped' or 'raise', got {rank_policy!r}")
    if not math.isfinite(alpha):
        raise ValueError(f"alpha must be a finite number, got {alpha!r}")
    if not (math.isfinite(sigma_threshold) and sigma_threshold > 0):
        raise ValueError(
            f"sigma_threshold must be a positive finite number (σ_min of J̄ below it is rank "
            f"loss), got {sigma_threshold!r}"
        )


class PlantTerms:
    """Evaluates M, h, the task triple and the actuation split of a plant at a state.

    Holds a scratch plant context as a cache only: :meth:`Set` overwrites it completely before
    every use, so no state leaks between evaluations.
    """

    def __init__(self, plant, task: TaskSpace):
        require_actuators(plant, "TS-PFL")
        check_task_plant(task, plant, "TS-PFL")
        self.plant, self.task = plant, task
        self.context = plant.CreateDefaultContext()
        self.actuated = actuated_velocity_mask(plant)
        self.B_act = plant.MakeActuationMatrix()[self.actuated]
        if self.B_act.shape[0] != self.B_act.shape[1]:
            raise ValueError(
                f"each actuator must drive one velocity: actuation matrix rows {self.B_act.shape}"
            )
        self.effort_limits = np.array(
            [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
        )
        self._forces = MultibodyForces(plant)
        self._zero_vdot = np.zeros(plant.num_velocities())

    def Set(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            bad = np.flatnonzero(~np.isfinite(x)).tolist()
            raise NonFiniteStateError(f"state has non-finite entries at indices {bad}: {x}")
        self.plant.SetPositionsAndVelocities(self.context, x)

    def Dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, h) with M v̇ + h = B u; h includes gravity and every force element (damping)."""
        plant, ctx = self.plant, self.context
        M = plant.CalcMassMatrix(ctx)
        plant.CalcForceElementsContribution(ctx, self._forces)
        h = plant.CalcInverseDynamics(ctx, self._zero_vdot, self._forces)
        return M, h


class TaskSpacePFL(LeafSystem):
    r"""Task-space partial feedback linearization (Shkolnik & Tedrake, Theorems 1 and 2).

    Split the coordinates into passive q1 (m) and actuated q2 (l) — the split comes from the
    plant's actuation matrix, so any pattern (PA, PAPAA, a floating base) works. The dynamics
    are (eqs. 1-2)

        M11 q̈1 + M12 q̈2 + h1 = 0,      M21 q̈1 + M22 q̈2 + h2 = τ.

    For a task y = f(q) with J = [J1, J2], ÿ = J q̈ + J̇ q̇. Eliminating q̈1 with (6),
    q̈1 = −M11⁻¹(M12 q̈2 + h1), gives ÿ = J̇q̇ + J̄ q̈2 − J1 M11⁻¹ h1 with
    J̄ = J2 − J1 M11⁻¹ M12. Commanding (eq. 11)

        q̈2 = J̄⁺ [v − J̇q̇ + J1 M11⁻¹ h1] + α (I − J̄⁺ J̄) q̈2_ref,   J̄⁺ = J̄ᵀ (J̄ J̄ᵀ)⁻¹,

    yields ÿ = v whenever rank(J̄) = p (5): J̄ J̄⁺ = I and J̄ annihilates the null-space term.
    The torque follows from (6) and (2): τ = M21 q̈1 + M22 q̈2 + h2. With y = q2 this is the
    collocated PFL (J̄ = I); with y = q1 the non-collocated PFL, eq. (10), whose rank condition
    is Spong's strong inertial coupling.

    Rank policy: σ_min, the p-th singular value of J̄, is always on the ``sigma_min`` port.
    Below ``sigma_threshold`` the default policy ``"damped"`` uses the damped least-squares
    inverse J̄ᵀ(J̄J̄ᵀ + λ²I)⁻¹ (λ from :func:`damping_for`, continuous at the threshold) and
    raises ``rank_deficient`` to 1; ``"raise"`` throws :class:`RankLossError` instead. No port
    ever carries NaN or inf: a non-finite state or command raises
    :class:`NonFiniteStateError`, and a solution that overflows (a finite but huge state, a task
    returning NaN) raises :class:`NonFiniteTorqueError`.

    Torque limits: ``actuation`` is the torque demanded, never clamped here (Drake's plant clamps
    to the actuators' effort limits); ``effort_ratio`` = max_i |τ_i| / limit_i of the demanded
    torque, so saturation is visible (> 1) even though the plant clamps.

    .. pydrake_system::

        name: TaskSpacePFL
        input_ports:
        - state
        - v_desired
        - q2dd_ref (optional)
        output_ports:
        - actuation
        - y
        - ydot
        - q2dd
        - sigma_min
        - effort_ratio
        - rank_deficient

    Args:
      plant: a finalized MultibodyPlant (double) with at least one actuator.
      task: the task space (e.g. ``task_space.ComAngleLength(plant)``).
      alpha: gain α of the null-space term of Theorem 2.
      sigma_threshold: see the rank policy above.
      rank_policy: "damped" or "raise".
    """

    def __init__(
        self,
        plant,
        task: TaskSpace,
        *,
        alpha: float = 1.0,
        sigma_threshold: float = DEFAULT_SIGMA_THRESHOLD,
        rank_policy: str = "damped",
    ):
        super().__init__()
        _check_gains(alpha, sigma_threshold, rank_policy)
        self._terms = PlantTerms(plant, task)
        self._task = task
        self._alpha = float(alpha)
        self._sigma_threshold = float(sigma_threshold)
        self._rank_policy = rank_policy
        nx = plant.num_multibody_states()
        l_ = int(self._terms.actuated.sum())
        p = task.p
        self._state = self.DeclareVectorInputPort("state", nx)
        self._v_desired = self.DeclareVectorInputPort("v_desired", p)
        self._q2dd_ref = self.DeclareVectorInputPort("q2dd_ref", l_)
        state_ticket = {self._state.ticket()}
        all_inputs = {self._state.ticket(), self._v_desired.ticket(), self._q2dd_ref.ticket()}
        # (y, J, J̇v) depend on the state only; y, ydot and the solution share one evaluation.
        self._task_terms = self.DeclareCacheEntry(
            description="task y, J, Jdotv",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(object()).Clone, calc=self._calc_task_terms
            ),
            prerequisites_of_calc=state_ticket,
        )
        self._solution = self.DeclareCacheEntry(
            description="tspfl solution",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(object()).Clone, calc=self._calc_solution
            ),
            prerequisites_of_calc=all_inputs,
        )
        sol = {self._solution.ticket()}
        self.DeclareVectorOutputPort("actuation", plant.num_actuators(), self._calc_actuation, sol)
        # y and ydot depend on the state only, so a PD law fed by them makes no algebraic loop.
        self.DeclareVectorOutputPort("y", p, self._calc_y, state_ticket)
        self.DeclareVectorOutputPort("ydot", p, self._calc_ydot, state_ticket)
        self.DeclareVectorOutputPort("q2dd", l_, self._calc_q2dd, sol)
        self.DeclareVectorOutputPort("sigma_min", 1, self._calc_sigma_min, sol)
        self.DeclareVectorOutputPort("effort_ratio", 1, self._calc_effort_ratio, sol)
        self.DeclareVectorOutputPort("rank_deficient", 1, self._calc_rank_deficient, sol)

    @property
    def task(self) -> TaskSpace:
        return self._task

    def _calc_task_terms(self, context, abstract_value):
        t = self._terms
        x = np.array(self._state.Eval(context))
        t.Set(x)
        y, J, Jdotv = self._task.Eval(t.plant, t.context)
        abstract_value.set_value((y, J, Jdotv, J @ x[t.plant.num_positions() :]))

    def _task_at(self, context):
        """(y, J, J̇v, ẏ) at the state on the ``state`` port (cached)."""
        return self._task_terms.Eval(context)

    def _calc_solution(self, context, abstract_value):
        t = self._terms
        v_des = np.asarray(self._v_desired.Eval(context), dtype=float)
        if not np.all(np.isfinite(v_des)):
            raise NonFiniteStateError(f"v_desired has non-finite entries: {v_des}")
        ref = None
        if self._q2dd_ref.HasValue(context):
            ref = np.asarray(self._q2dd_ref.Eval(context), dtype=float)
            if not np.all(np.isfinite(ref)):
                raise NonFiniteStateError(f"q2dd_ref has non-finite entries: {ref}")
        _, J, Jdotv, _ = self._task_at(context)
        # The scratch plant context is only a cache: set it to this state before using it.
        t.Set(self._state.Eval(context))
        M, h = t.Dynamics()
        result = solve_tspfl(
            M,
            h,
            t.actuated,
            t.B_act,
            J,
            Jdotv,
            v_des,
            q2dd_ref=ref,
            alpha=self._alpha,
            sigma_threshold=self._sigma_threshold,
            rank_policy=self._rank_policy,
            effort_limits=t.effort_limits,
        )
        abstract_value.set_value(result)

    def _result(self, context) -> TspflResult:
        return self._solution.Eval(context)

    def _calc_actuation(self, context, output):
        output.SetFromVector(self._result(context).u)

    def _calc_y(self, context, output):
        output.SetFromVector(self._task_at(context)[0])

    def _calc_ydot(self, context, output):
        output.SetFromVector(self._task_at(context)[3])

    def _calc_q2dd(self, context, output):
        output.SetFromVector(self._result(context).q2dd)

    def _calc_sigma_min(self, context, output):
        output.SetAtIndex(0, self._result(context).sigma_min)

    def _calc_effort_ratio(self, context, output):
        output.SetAtIndex(0, self._result(context).effort_ratio)

    def _calc_rank_deficient(self, context, output):
        output.SetAtIndex(0, 1.0 if self._result(context).damping > 0.0 else 0.0)
