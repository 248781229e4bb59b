"""Task-space partial feedback linearization (TS-PFL): Theorems 1 and 2 of Shkolnik & Tedrake.

The math lives in :mod:`tspfl_drake.control.pfl_solver` (:func:`solve_tspfl`, a pure function
of the dynamics terms, re-exported here); :class:`TaskSpacePFL` wraps it as a Drake
``LeafSystem``, templated over the scalar type, with :class:`PlantTerms` evaluating the terms
on the plant.
"""

from __future__ import annotations

import math
import sys
from operator import mul

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.math import sqrt as _generic_sqrt
from pydrake.multibody.plant import MultibodyPlant_
from pydrake.multibody.tree import MultibodyForces_
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from tspfl_drake.control.pfl_fast import fast_law
from tspfl_drake.control.pfl_solver import (
    DEFAULT_SIGMA_THRESHOLD,
    TspflResult,
    TspflSolver,
    check_gains,
    damping_for,
    solve_tspfl,
)
from tspfl_drake.control.scalars import (
    check_finite,
    default_instantiation,
    scalar_type,
    value_of,
    values_of,
)
from tspfl_drake.control.task_space import TaskSpace, check_task_plant
from tspfl_drake.dynamics.law import OK
from tspfl_drake.errors import NonFiniteTaskError
from tspfl_drake.robots.actuation import actuated_velocity_mask, require_actuators

#: This module, for TemplateSystem.define: without it pydrake looks the module up through
#: inspect.stack(), which took most of the package's import time.
_MODULE = sys.modules[__name__]

__all__ = [
    "DEFAULT_SIGMA_THRESHOLD",
    "PlantTerms",
    "TaskSpacePFL",
    "TaskSpacePFL_",
    "TspflResult",
    "damping_for",
    "solve_tspfl",
]


class PlantTerms:
    """Evaluates M, h, the task triple and the actuation split of a plant at a state.

    Holds a scratch plant context as a cache only: :meth:`Set` overwrites it completely before
    every use, so no state leaks between evaluations. Works for a plant of any scalar type
    (the arrays are then object arrays of that scalar).
    """

    def __init__(self, plant, task: TaskSpace):
        require_actuators(plant, "TS-PFL")
        if not isinstance(task, TaskSpace):
            raise TypeError(f"TS-PFL needs a TaskSpace (e.g. ComAngleLength(plant)), got {task!r}")
        check_task_plant(task, plant, "TS-PFL")
        self.plant, self.task = plant, task
        self.scalar = scalar_type(plant)
        self.context = plant.CreateDefaultContext()
        self.actuated = actuated_velocity_mask(plant)
        self.B_act = values_of(plant.MakeActuationMatrix())[self.actuated]
        if self.B_act.shape[0] != self.B_act.shape[1]:
            raise ValueError(
                f"each actuator must drive one velocity: actuation matrix rows {self.B_act.shape}"
            )
        self.effort_limits = np.array(
            [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
        )
        self.forces = MultibodyForces_[self.scalar](plant)
        self.zero_vdot = np.zeros(plant.num_velocities())
        self._dtype = float if self.scalar is float else object
        # The state last written into the context (an array this object does not modify).
        self.state = None

    def Set(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=self._dtype)
        check_finite(x, "state")
        self.plant.SetPositionsAndVelocities(self.context, x)
        self.state = x

    def Dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, h) with M v̇ + h = B u; h includes gravity and every force element (damping)."""
        plant, ctx = self.plant, self.context
        M = plant.CalcMassMatrix(ctx)
        plant.CalcForceElementsContribution(ctx, self.forces)
        h = plant.CalcInverseDynamics(ctx, self.zero_vdot, self.forces)
        return M, h


@TemplateSystem.define("TaskSpacePFL_", T_list=(float, AutoDiffXd), scope=_MODULE)
def TaskSpacePFL_(T):
    class Impl(LeafSystem_[T]):
        r"""Task-space partial feedback linearization (Shkolnik & Tedrake, Theorems 1 and 2).

        Split the coordinates into passive q1 (m) and actuated q2 (l) — the split comes from
        the plant's actuation matrix, so any pattern (PA, PAPAA, a floating base) works. The
        dynamics are (eqs. 1-2)

            M11 q̈1 + M12 q̈2 + h1 = 0,      M21 q̈1 + M22 q̈2 + h2 = τ.

        For a task y = f(q) with J = [J1, J2], ÿ = J q̈ + J̇ q̇. Eliminating q̈1 with (6),
        q̈1 = −M11⁻¹(M12 q̈2 + h1), gives ÿ = J̇q̇ + J̄ q̈2 − J1 M11⁻¹ h1 with
        J̄ = J2 − J1 M11⁻¹ M12. Commanding (eq. 11)

            q̈2 = J̄⁺ [v − J̇q̇ + J1 M11⁻¹ h1] + α (I − J̄⁺ J̄) q̈2_ref,   J̄⁺ = J̄ᵀ (J̄ J̄ᵀ)⁻¹,

        yields ÿ = v whenever rank(J̄) = p (5): J̄ J̄⁺ = I and J̄ annihilates the null-space
        term. The torque follows from (6) and (2): τ = M21 q̈1 + M22 q̈2 + h2. With y = q2 this
        is the collocated PFL (J̄ = I); with y = q1 the non-collocated PFL, eq. (10), whose rank
        condition is Spong's strong inertial coupling.

        Rank policy: σ_min, the p-th singular value of J̄, is always on the ``sigma_min`` port.
        Below ``sigma_threshold`` the default policy ``"damped"`` uses the damped least-squares
        inverse J̄ᵀ(J̄J̄ᵀ + λ²I)⁻¹ (λ from :func:`damping_for`, continuous at the threshold) and
        raises ``rank_deficient`` to 1; ``"raise"`` throws :class:`RankLossError` instead. No
        port ever carries NaN or inf: a non-finite state or command raises
        :class:`NonFiniteStateError`, and a solution that overflows (a finite but huge state, a
        task returning NaN) raises :class:`NonFiniteTorqueError`.

        Torque limits: ``actuation`` is the torque demanded, never clamped here (Drake's plant
        clamps to the actuators' effort limits); ``effort_ratio`` = max_i |τ_i| / limit_i of
        the demanded torque, so saturation is visible (> 1) even though the plant clamps.

        Scalar types: ``TaskSpacePFL_[T]`` for T = float (``TaskSpacePFL``) and AutoDiffXd, so
        ``diagram.ToAutoDiffXd()``, ``Linearize`` and ``FirstOrderTaylorApproximation`` accept a
        closed loop holding it. A converted copy evaluates the dynamics on the plant's own
        scalar conversion (``plant.ToScalarType[T]()``, the model the converted diagram's
        plant is made from; Drake gives a system no handle on its converted siblings) and the
        task rebuilt on it by :meth:`TaskSpace.ForPlant`. Under AutoDiffXd the derivatives are
        exact: σ_min's is uᵀ dJ̄ v from J̄'s singular vectors, so the damped branch is
        differentiated too; the branches (damping on or off, atan2's unwrapping, the
        finiteness checks) are taken on the values. Symbolic is not supported: the rank
        policy branches on the value of σ_min, and an Expression has none.

        Fast path: the double controller on a planar serial chain with the COM angle (and
        distance) task or a joint task of one or two coordinates evaluates every port with one
        compiled call (:mod:`tspfl_drake.control.pfl_fast`): the dynamics kernel's M, h and
        COM terms and the same law, operation for operation, instead of a dozen plant calls
        and the law in Python. The two paths agree to rounding (the tests hold them to 1e-12);
        wherever the fast path meets a non-finite value or the "raise" policy's rank loss it
        hands the state to the plant's path, which raises with its message. Both read the
        plant's parameters from the scratch context made when the controller is built.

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
          plant: a finalized MultibodyPlant (of the scalar T) with at least one actuator.
          task: the task space (e.g. ``task_space.ComAngleLength(plant)``).
          alpha: gain α of the null-space term of Theorem 2.
          sigma_threshold: see the rank policy above.
          rank_policy: "damped" or "raise".
          fast_path: use the fast path where it applies (False: always the plant's terms, the
            reference the tests and benchmarks compare it with).
        """

        def _construct(
            self,
            plant,
            task: TaskSpace,
            *,
            alpha: float = 1.0,
            sigma_threshold: float = DEFAULT_SIGMA_THRESHOLD,
            rank_policy: str = "damped",
            fast_path: bool = True,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter=converter)
            if not isinstance(plant, MultibodyPlant_[T]):
                raise TypeError(
                    f"TaskSpacePFL_[{T.__name__}] needs a MultibodyPlant_[{T.__name__}], got "
                    f"{type(plant).__name__}"
                )
            check_gains(alpha, sigma_threshold, rank_policy)
            self._terms = terms = PlantTerms(plant, task)
            self._task = task
            self._alpha = float(alpha)
            self._sigma_threshold = float(sigma_threshold)
            self._rank_policy = rank_policy
            self._solver = TspflSolver(
                terms.actuated,
                terms.B_act,
                terms.effort_limits,
                alpha,
                sigma_threshold,
                rank_policy,
            )
            # The compiled law where it applies; None: the plant's terms and the solver.
            self._fast_path = bool(fast_path)
            self._fast = None
            if fast_path and T is float:
                self._fast = fast_law(plant, task, terms, self._solver)
            fast = self._fast is not None
            self._nq = plant.num_positions()
            nx = plant.num_multibody_states()
            l_ = int(terms.actuated.sum())
            p = task.p
            self._state = self.DeclareVectorInputPort("state", nx)
            self._v_desired = self.DeclareVectorInputPort("v_desired", p)
            self._q2dd_ref = self.DeclareVectorInputPort("q2dd_ref", l_)
            state_ticket = {self._state.ticket()}
            all_inputs = {self._state.ticket(), self._v_desired.ticket(), self._q2dd_ref.ticket()}
            # (y, J, J̇v) depend on the state only; y, ydot and the solution share one
            # evaluation.
            self._task_terms = self.DeclareCacheEntry(
                description="task y, J, Jdotv",
                value_producer=ValueProducer(
                    allocate=AbstractValue.Make(object()).Clone,
                    calc=self._calc_task_fast if fast else self._calc_task_terms,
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
            self.DeclareVectorOutputPort(
                "actuation",
                plant.num_actuators(),
                self._calc_actuation_fast if fast else self._calc_actuation,
                all_inputs,
            )
            # y and ydot depend on the state only, so a PD law fed by them makes no algebraic
            # loop.
            self.DeclareVectorOutputPort("y", p, self._calc_y, state_ticket)
            self.DeclareVectorOutputPort(
                "ydot", p, self._calc_ydot_fast if fast else self._calc_ydot, state_ticket
            )
            self.DeclareVectorOutputPort("q2dd", l_, self._calc_q2dd, sol)
            self.DeclareVectorOutputPort("sigma_min", 1, self._calc_sigma_min, sol)
            self.DeclareVectorOutputPort("effort_ratio", 1, self._calc_effort_ratio, sol)
            self.DeclareVectorOutputPort("rank_deficient", 1, self._calc_rank_deficient, sol)

        def _construct_copy(self, other, converter=None):
            plant = other.plant.ToScalarType[T]()
            Impl._construct(
                self,
                plant,
                other.task.ForPlant(plant),
                alpha=other._alpha,
                sigma_threshold=other._sigma_threshold,
                rank_policy=other._rank_policy,
                fast_path=other._fast_path,
                converter=converter,
            )

        @property
        def task(self) -> TaskSpace:
            return self._task

        @property
        def uses_fast_path(self) -> bool:
            """Whether this controller evaluates through the compiled law (see Fast path)."""
            return self._fast is not None

        @property
        def plant(self):
            """The plant the controller evaluates the dynamics on (of its scalar type)."""
            return self._terms.plant

        def _eval_task(self, context):
            """(y, J, J̇v, x, v): the task at the state on the port, as lists (J as rows), and
            the state, also written into the scratch plant context."""
            t = self._terms
            x = self._state.Eval(context)
            if T is float:
                xl = x.tolist()
                if not math.isfinite(sum(xl)):  # a NaN or inf makes the sum non-finite
                    check_finite(x, "state")
                t.plant.SetPositionsAndVelocities(t.context, x)
                t.state = x
                v = xl[self._nq :]
                y, J, Jdotv = self._task.EvalLists(t.plant, t.context, xl[: self._nq], v)
                if not math.isfinite(sum(y) + sum(map(sum, J)) + sum(Jdotv)):
                    self._non_finite_task(y, J, Jdotv, x)
                return y, J, Jdotv, x, v
            t.Set(x)
            x = t.state
            y, J, Jdotv = self._task.EvalAt(t.plant, t.context, x[: self._nq], x[self._nq :])
            lists = (np.asarray(a).tolist() for a in (y, J, Jdotv, x[self._nq :]))
            y, J, Jdotv, v = lists
            return y, J, Jdotv, x, v

        def _non_finite_task(self, y, J, Jdotv, x):
            parts = dict(y=y, J=J, Jdotv=Jdotv)
            bad = [k for k, a in parts.items() if not np.all(np.isfinite(np.asarray(a, float)))]
            raise NonFiniteTaskError(
                f"the task {type(self._task).__name__} returned non-finite {', '.join(bad)} at "
                f"the finite state {np.asarray(x).tolist()}: {parts}"
            )

        def _calc_task_terms(self, context, abstract_value):
            abstract_value.set_value(self._eval_task(context))

        def _task_at(self, context):
            """(y, J, J̇v, x, v): the task cache entry if it is up to date, else computed here
            without filling it. In a closed loop the PD law has filled it (through y and ẏ)
            before ``v_desired`` is known; with ``v_desired`` fixed nothing else reads it, and
            computing it here saves a callback. (On the fast path the entry holds y and ẏ
            only.)"""
            if self._fast is not None or self._task_terms.is_out_of_date(context):
                return self._eval_task(context)
            return self._task_terms.Eval(context)

        def _solve(self, context):
            """The solver's tuple (u, q̈2, q̈1, σ_min, λ², effort ratio) at the context."""
            v_des = self._v_desired.Eval(context)  # first: it may fill the task cache entry
            vl = v_des.tolist()
            if T is not float or not math.isfinite(sum(vl)):
                check_finite(v_des, "v_desired")
            _, J, Jdotv, x, _ = self._task_at(context)
            ref = None
            if self._q2dd_ref.HasValue(context):
                ref = self._q2dd_ref.Eval(context)
                check_finite(ref, "q2dd_ref")
                ref = ref.tolist()
            t = self._terms
            plant, ctx = t.plant, t.context
            # The scratch plant context is only a cache: it must hold this state.
            if t.state is not x:
                plant.SetPositionsAndVelocities(ctx, x)
                t.state = x
            M = plant.CalcMassMatrix(ctx)
            plant.CalcForceElementsContribution(ctx, t.forces)
            h = plant.CalcInverseDynamics(ctx, t.zero_vdot, t.forces)
            args = (M.tolist(), h.tolist(), J, Jdotv, vl, ref)
            if T is float:
                return self._solver.solve(*args)
            return self._solver.solve(*args, value_of, _generic_sqrt)

        def _calc_solution(self, context, abstract_value):
            abstract_value.set_value(
                self._solve_fast(context) if self._fast else self._solve(context)
            )

        # -- the fast path (self._fast: the compiled law) ------------------------------------

        def _run_fast(self, context) -> bool:
            """Runs the compiled law at the context; False: the plant's path must answer."""
            v_des = self._v_desired.Eval(context)
            ref = self._q2dd_ref.Eval(context) if self._q2dd_ref.HasValue(context) else None
            return self._fast.solve(self._state.Eval(context), v_des, ref) == OK

        def _solve_fast(self, context):
            if self._run_fast(context):
                return self._fast.solution()
            return self._solve(context)  # raises with the plant's message, or answers

        def _calc_actuation_fast(self, context, output):
            if self._run_fast(context):
                output.SetFromVector(self._fast.u)
            else:
                output.SetFromVector(self._solve(context)[0])

        def _calc_task_fast(self, context, abstract_value):
            f = self._fast
            if f.task(self._state.Eval(context)) == OK:
                abstract_value.set_value((f.y(), f.ydot.tolist()))
                return
            y, J, _, _, v = self._eval_task(context)  # raises on a non-finite state
            abstract_value.set_value((y, [sum(map(mul, row, v)) for row in J]))

        def _calc_ydot_fast(self, context, output):
            output.SetFromVector(self._task_terms.Eval(context)[1])

        def _calc_actuation(self, context, output):
            # Solved here rather than read from the solution cache entry: that saves a
            # callback on every evaluation; the diagnostics ports, read at logging rates,
            # share the cache entry and repeat the solve once per sample.
            output.SetFromVector(self._solve(context)[0])

        def _calc_y(self, context, output):
            output.SetFromVector(self._task_terms.Eval(context)[0])

        def _calc_ydot(self, context, output):
            _, J, _, _, v = self._task_terms.Eval(context)
            output.SetFromVector([sum(map(mul, row, v)) for row in J])

        def _calc_q2dd(self, context, output):
            output.SetFromVector(self._solution.Eval(context)[1])

        def _calc_sigma_min(self, context, output):
            output.SetAtIndex(0, self._solution.Eval(context)[3])

        def _calc_effort_ratio(self, context, output):
            output.SetAtIndex(0, self._solution.Eval(context)[5])

        def _calc_rank_deficient(self, context, output):
            lam2 = self._solution.Eval(context)[4]
            output.SetAtIndex(0, 1.0 if (value_of(lam2) > 0.0) else 0.0)

    return Impl


#: The double instantiation: ``TaskSpacePFL(plant, task, ...)``.
TaskSpacePFL = default_instantiation(TaskSpacePFL_)
