"""Closed-loop execution by replanning: track the plan, replan from the measured state when the
robot leaves a tube around it, balance at the top.

:class:`Replanner` is the decision-maker inside the diagram. Every ``check_period`` seconds (a
periodic unrestricted update) it compares the measured COM angle and distance with the current
plan's and

- replans from the measured state (:func:`~tspfl_drake.planning.swingup.plan_swingup` with
  ``start=x``, the planner's from-any-state entry point) when the error leaves the tube
  (``tube_angle``, ``tube_distance``, or a joint ``tube_joint`` away from the plan's: the
  COM task can stay on track while a link spins in the null space), within a wall-time budget
  per search; a search that finds
  nothing, runs over its budget or is refused (a state outside the joint limits) is recorded
  and the current plan kept;
- hands over to the upright LQR when the plan ends inside the LQR's estimated region of
  attraction (cost-to-go at most ``balance_cost``); when it ends outside, it replans, and if
  that search fails the LQR takes over all the same (the estimate is conservative);
- replans while balancing if the COM falls more than ``fall_angle`` from upright.

After a failed search it waits ``retry_period`` before the next one. The simulated plant does
not enforce joint limits, so the measured state may have a joint wound past a full turn or
beyond the planner's limit: the search starts from the state with every limited revolute angle
wrapped to [-π, π) (the same configuration) and those still beyond a limit moved ``limit_margin``
inside it (the record's ``projected`` says by how much; the feedback absorbs it).

The plan is tracked as in ``build_plan_tracking(mode="task")``: TS-PFL on the plan's COM task
with a task-space PD, the plan's actuated-joint motion as Theorem 2's null-space task. The
Replanner's outputs are the references those systems read (``y_desired``, ``q2_desired``, the
stacks a ``TrajectorySource`` with two derivatives gives) and the ``balance`` flag a
:class:`FlagSwitch` reads; the wiring is :func:`build_replanning`.

Planning happens inside the simulation: simulated time stands still while the search runs, so
the wall seconds of each replan (:class:`ReplanRecord`) say how far this is from real time.
Every search takes its seed from the replan count (``config.seed + k`` for the k-th), so a run
is reproducible.
"""

# No ``from __future__ import annotations``: a scenario's ``replan:`` block is read into
# ReplanSettings by yaml_load_typed, which needs the fields' types at run time.
import math
import time
from dataclasses import dataclass, field, fields, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from tspfl_drake.control.balance import UprightLqr, revolute_positions, wrapped_error
from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.errors import NoPathFoundError, StartStateError
from tspfl_drake.planning.config import PlannerConfig
from tspfl_drake.planning.plan import Plan, plan_from_search
from tspfl_drake.planning.reference import PlanReference, plan_reference
from tspfl_drake.planning.swingup import plan_swingup, swingup_meta
from tspfl_drake.robots.actuation import actuated_velocity_mask
from tspfl_drake.robots.model_file import ModelFile
from tspfl_drake.values import is_int_like, is_real_number, wrap_angle

#: How a replanning run tracks its plan (``ReplanSettings.tracking``).
TRACKINGS = ("task", "tvlqr")


@dataclass
class ReplanSettings:
    """When the :class:`Replanner` replans and hands over.

    Attributes:
      tube_angle: COM angle error (rad) beyond which it replans. With ``tracking="tvlqr"`` a
        tighter tube (0.1) re-optimizes before a robot pushed near the top is beyond recovery
        (bench_replan.py uses 0.1 there).
      tube_distance: COM distance error (m) beyond which it replans.
      tube_joint: error of any joint angle (rad, wrapped) beyond which it replans; 0 = no
        joint tube (the default: on the PAAAA push case it replanned from states the planner
        could not swing up from, where the task tube alone recovered).
      check_period: seconds of simulated time between checks.
      budget_s: wall seconds a search (``"task"``) or a re-optimization's SNOPT solve
        (``"tvlqr"``) may take; one still running then is stopped mid-way and counts as
        failed.
      max_replans: searches per run, failed ones included (then it tracks what it has).
      balance_cost: the LQR cost-to-go (x − x*)' S (x − x*) under which the balance controller
        takes over at the plan's end (12: the ``catch`` preset's goal).
      fall_angle: COM angle error (rad) while balancing that counts as falling: it replans.
      retry_period: simulated seconds after a failed search before the next one.
      limit_margin: how far inside the joint limits (rad) a start beyond them is moved.
      tracking: ``"task"`` (TS-PFL + task PD on the plan, replanning by the search) or
        ``"tvlqr"`` (the plan's time-varying LQR, replanning by re-optimization from the
        measured state: :class:`~tspfl_drake.execution.tvlqr_replan.TvlqrReplanner`; give it
        a caught plan, which ends upright at rest).
      tube_cost: ``"tvlqr"`` tracking: also replan when the TVLQR cost-to-go
        (x − x0)' S(t) (x − x0) exceeds this (0 = no cost tube).
    """

    tube_angle: float = 0.3
    tube_distance: float = 0.1
    tube_joint: float = 0.0
    check_period: float = 0.05
    budget_s: float = 10.0
    max_replans: int = 20
    balance_cost: float = 12.0
    fall_angle: float = 0.5
    retry_period: float = 0.25
    limit_margin: float = 0.05
    tracking: str = "task"
    tube_cost: float = 0.0

    def validate(self) -> "ReplanSettings":
        """Returns self; raises ``ValueError`` naming the first field out of range."""
        positive = (
            "tube_angle",
            "tube_distance",
            "check_period",
            "budget_s",
            "balance_cost",
        )
        zero_ok = ("retry_period", "limit_margin", "tube_joint", "tube_cost")
        for name in (*positive, *zero_ok):
            value = getattr(self, name)
            if not (is_real_number(value) and math.isfinite(value) and value > 0) and not (
                name in zero_ok and value == 0
            ):
                raise ValueError(f"ReplanSettings.{name} must be a positive number, got {value!r}")
        if not (is_real_number(self.fall_angle) and 0 < self.fall_angle <= math.pi):
            raise ValueError(
                f"ReplanSettings.fall_angle must be in (0, pi], got {self.fall_angle!r}"
            )
        if self.tracking not in TRACKINGS:
            raise ValueError(
                f"ReplanSettings.tracking must be one of {', '.join(TRACKINGS)}, got "
                f"{self.tracking!r}"
            )
        if not is_int_like(self.max_replans) or self.max_replans < 0:
            raise ValueError(
                f"ReplanSettings.max_replans must be a non-negative integer, got "
                f"{self.max_replans!r}"
            )
        return self


@dataclass(frozen=True)
class ReplanRecord:
    """One search of a run: simulated time ``t`` it started at, its wall seconds, its seed,
    whether it found a plan (``success``; else ``reason``), why it was started (``trigger``:
    "tube", "plan_end" or "fall"), and the new plan's duration."""

    t: float
    wall_s: float
    seed: int
    success: bool
    trigger: str
    reason: str = ""
    duration_s: float = 0.0
    projected: float = 0.0  # how far the start's positions were moved into the joint limits


@dataclass(frozen=True)
class _Segment:
    """The plan being tracked, from simulated time ``t0``: trajectories evaluated at t − t0."""

    reference: PlanReference
    t0: float
    y: tuple  # y_d(τ) and its first two derivatives (PiecewisePolynomial)
    q: tuple  # every position q_d(τ) and its first two derivatives

    @property
    def duration(self) -> float:
        return self.reference.duration

    def _stack(self, trajectories: tuple, t: float, rows=slice(None)) -> np.ndarray:
        """[value; rate; acceleration] of ``rows`` at simulated time t (held at rest after the
        end)."""
        tau = min(max(t - self.t0, 0.0), self.duration)
        moving = 1.0 if t - self.t0 < self.duration else 0.0
        value, rate, accel = (traj.value(tau).ravel()[rows] for traj in trajectories)
        return np.concatenate([value, moving * rate, moving * accel])

    def y_at(self, t: float) -> np.ndarray:
        """[y; ẏ; ÿ] at t."""
        return self._stack(self.y, t)

    def q_at(self, t: float, rows=slice(None)) -> np.ndarray:
        """[q; q̇; q̈] of the positions ``rows`` at t."""
        return self._stack(self.q, t, rows)


def _segment(reference: PlanReference, t0: float) -> _Segment:
    def with_derivatives(traj):
        return (traj, traj.MakeDerivative(1), traj.MakeDerivative(2))

    n = reference.x.shape[1] // 2
    return _Segment(
        reference=reference,
        t0=float(t0),
        y=with_derivatives(reference.y_trajectory()),
        q=with_derivatives(reference.joint_trajectory(np.arange(n))),
    )


@dataclass(frozen=True)
class _Schedule:
    """The Replanner's abstract state: immutable, so a copy of the context shares it."""

    segment: _Segment
    balancing: bool = False
    records: tuple[ReplanRecord, ...] = ()
    handover_t: float | None = None

    def __deepcopy__(self, memo):  # immutable: Drake's state copies may share it
        return self


class _OverBudget(Exception):
    pass


class _ReplanningBase(LeafSystem):
    """What the :class:`Replanner` and the
    :class:`~tspfl_drake.execution.tvlqr_replan.TvlqrReplanner` share: the schedule in abstract
    state 0 (with ``balancing``, ``records`` and ``handover_t``), its ``balance`` and
    ``replans`` outputs, the records and the handover, the retry rule, the measured COM polar
    coordinates and the start projected into the joint limits."""

    def _setup(self, model, settings: ReplanSettings | None, extra_margin: float = 0.0) -> None:
        self._model = model
        self._settings = (settings or ReplanSettings()).validate()
        self._task = ComAngleLength(model)
        self._ctx = model.CreateDefaultContext()
        self._n = model.num_positions()
        # Revolute joints with limits (a pendulum's relative joints): a full turn there is the
        # same configuration. The unlimited base joint is never wrapped, so that the new plan's
        # COM angle continues the measured one (the task PD does not wrap it).
        lo, hi = model.GetPositionLowerLimits(), model.GetPositionUpperLimits()
        rev = revolute_positions(model)
        self._revolute = rev[(np.isfinite(lo) | np.isfinite(hi))[rev]]
        m = self._settings.limit_margin + extra_margin
        both = np.isfinite(lo) & np.isfinite(hi)
        mid = np.where(both, (np.where(both, lo, 0.0) + np.where(both, hi, 0.0)) / 2, 0.0)
        self._lo = np.where(both, np.minimum(lo + m, mid), lo)
        self._hi = np.where(both, np.maximum(hi - m, mid), hi)

    def _get(self, context):
        return context.get_abstract_state(0).get_value()

    def _calc_balance(self, context, output: BasicVector):
        output.SetFromVector([1.0 if self._get(context).balancing else 0.0])

    def _calc_replans(self, context, output: BasicVector):
        output.SetFromVector([float(sum(r.success for r in self._get(context).records))])

    def records(self, context) -> tuple[ReplanRecord, ...]:
        """Every replan so far in this run (the system's own context, or a root one)."""
        return self._get(self._own(context)).records

    def handover_time(self, context) -> float | None:
        """Simulated time the balance LQR last took over (None: it has not)."""
        return self._get(self._own(context)).handover_t

    def _own(self, context):
        try:
            return self.GetMyContextFromRoot(context)
        except RuntimeError:
            return context

    def _may_replan(self, s, t: float) -> bool:
        if len(s.records) >= self._settings.max_replans:
            return False
        last = s.records[-1] if s.records else None
        return last is None or last.success or t >= last.t + self._settings.retry_period - 1e-9

    def _polar(self, x) -> np.ndarray:
        self._model.SetPositionsAndVelocities(self._ctx, x)
        return np.asarray(self._task.Eval(self._model, self._ctx)[0], dtype=float)

    def _projected(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """``x`` with every limited revolute angle wrapped to [-π, π) (the same configuration)
        and the positions still beyond a limit moved ``limit_margin`` (+ the extra margin)
        inside it; and how far they moved."""
        q = x[: self._n].copy()
        rev = q[self._revolute]
        q[self._revolute] = np.where(np.abs(rev) > math.pi, wrap_angle(rev), rev)
        clipped = np.clip(q, self._lo, self._hi)
        moved = float(np.max(np.abs(clipped - q), initial=0.0))
        return np.concatenate([clipped, x[self._n :]]), moved


class Replanner(_ReplanningBase):
    """Tracks a plan's references, replans from the measured state, decides the balance
    handover (see the module docstring).

    .. pydrake_system::

        name: Replanner
        input_ports:
        - state
        output_ports:
        - y_desired
        - q2_desired
        - balance
        - replans

    Args:
      model: the controller's plant (finalized, continuous): what it plans on.
      plan: the plan to start with.
      config: the planner settings of every replan (its seed is the first replan's minus 1).
      lqr: the upright balance design (its S and x* decide the handover).
      settings: :class:`ReplanSettings`.
      spec: the model the plans are made for (recorded in each new plan's meta; default: the
        first plan's own).
    """

    def __init__(
        self,
        model,
        plan: Plan,
        config: PlannerConfig,
        lqr: UprightLqr,
        settings: ReplanSettings | None = None,
        *,
        spec=None,
        reference: PlanReference | None = None,
    ):
        super().__init__()
        self._setup(model, settings)
        self._config = config.validate()
        self._lqr = lqr
        self._spec = spec if spec is not None else plan.model_source()
        self._actuated = np.flatnonzero(actuated_velocity_mask(model))
        first = _segment(reference or plan_reference(model, plan), 0.0)
        self._schedule = self.DeclareAbstractState(AbstractValue.Make(_Schedule(first)))
        self._state = self.DeclareVectorInputPort("state", model.num_multibody_states())
        deps = {self.time_ticket(), self.abstract_state_ticket(self._schedule)}
        self.DeclareVectorOutputPort("y_desired", 3 * self._task.p, self._calc_y, deps)
        self.DeclareVectorOutputPort("q2_desired", 3 * len(self._actuated), self._calc_q2, deps)
        self.DeclareVectorOutputPort("balance", 1, self._calc_balance, deps)
        self.DeclareVectorOutputPort("replans", 1, self._calc_replans, deps)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            self._settings.check_period, self._settings.check_period, self._check
        )

    # -- outputs ----------------------------------------------------------------------------

    def _calc_y(self, context, output: BasicVector):
        output.SetFromVector(self._get(context).segment.y_at(context.get_time()))

    def _calc_q2(self, context, output: BasicVector):
        output.SetFromVector(self._get(context).segment.q_at(context.get_time(), self._actuated))

    def current_plan(self, context) -> tuple[Plan, float]:
        """The plan being tracked and the simulated time it started at."""
        seg = self._get(self._own(context)).segment
        return seg.reference.plan, seg.t0

    # -- the decision -----------------------------------------------------------------------

    def _check(self, context, state):
        s = self._get(context)
        t, x = context.get_time(), np.asarray(self._state.Eval(context), dtype=float)
        if not np.all(np.isfinite(x)):
            return  # the controllers raise NonFiniteStateError on it themselves
        cfg = self._settings
        y = self._polar(x)
        if s.balancing:
            if abs(wrap_angle(y[0])) > cfg.fall_angle:
                self._replan(s, state, t, x, "fall")
            return
        seg = s.segment
        if t - seg.t0 >= seg.duration - 1e-9:
            e = wrapped_error(x, self._lqr.x_star, self._lqr_angles())
            if float(e @ self._lqr.S @ e) > cfg.balance_cost and self._replan(
                s, state, t, x, "plan_end"
            ):
                return
            s = state.get_abstract_state(0).get_value()  # with the failed search's record
            state.get_mutable_abstract_state(0).set_value(replace(s, balancing=True, handover_t=t))
            return
        yd = seg.y_at(t)[: self._task.p]
        dq = np.abs(wrap_angle(x[: self._n] - seg.q_at(t)[: self._n]))
        if (
            abs(wrap_angle(y[0] - yd[0])) > cfg.tube_angle
            or abs(y[1] - yd[1]) > cfg.tube_distance
            or (cfg.tube_joint > 0 and float(dq.max()) > cfg.tube_joint)
        ):
            self._replan(s, state, t, x, "tube")

    def _lqr_angles(self):
        return self._n if self._lqr.angles is None else self._lqr.angles

    def _replan(self, s: _Schedule, state, t: float, x: np.ndarray, trigger: str) -> bool:
        """Searches from ``x``; True if a new plan is being tracked."""
        if not self._may_replan(s, t):
            return False
        seed = self._config.seed + len(s.records) + 1
        cfg = replace(self._config, seed=seed)
        budget = self._settings.budget_s
        t_wall = time.perf_counter()

        def over_budget(depth, stats):
            if time.perf_counter() - t_wall > budget:
                raise _OverBudget(f"over the {budget:g} s budget at depth {depth}")

        x, moved = self._projected(x)
        try:
            result = plan_swingup(self._model, cfg, start=x, progress=over_budget)
            plan = plan_from_search(self._model, result, meta=self._meta(cfg, result, x))
            reference = plan_reference(self._model, plan)
        except (NoPathFoundError, StartStateError, _OverBudget) as e:
            rec = ReplanRecord(
                t, time.perf_counter() - t_wall, seed, False, trigger, str(e), projected=moved
            )
            state.get_mutable_abstract_state(0).set_value(replace(s, records=s.records + (rec,)))
            return False
        rec = ReplanRecord(
            t,
            time.perf_counter() - t_wall,
            seed,
            True,
            trigger,
            duration_s=plan.duration,
            projected=moved,
        )
        new = _Schedule(
            segment=_segment(reference, t),
            balancing=False,
            records=s.records + (rec,),
            handover_t=s.handover_t,
        )
        state.get_mutable_abstract_state(0).set_value(new)
        return True

    def _meta(self, cfg, result, x) -> dict:
        if isinstance(self._spec, ModelFile):
            return swingup_meta(cfg, result, model=self._spec, plant=self._model, start=x)
        return swingup_meta(cfg, result, self._spec, start=x)


def planner_of(plan: Plan) -> PlannerConfig:
    """The planner settings recorded in ``plan``'s meta (fields it lacks keep their defaults).

    Raises:
      ValueError: the plan records no planner settings, or settings out of range."""
    recorded = plan.meta.get("planner")
    if not isinstance(recorded, dict):
        raise ValueError(
            "the plan records no planner settings (meta['planner']): pass planner= to replan"
        )
    names = {f.name for f in fields(PlannerConfig)}
    return PlannerConfig(**{k: v for k, v in recorded.items() if k in names}).validate()


class FlagSwitch(LeafSystem):
    """Passes ``before`` while the ``flag`` input is below 0.5, ``after`` from then on (the
    Replanner's ``balance`` output picks the balance controller).

    .. pydrake_system::

        name: FlagSwitch
        input_ports:
        - before
        - after
        - flag
        output_ports:
        - output
    """

    def __init__(self, size: int):
        super().__init__()
        self._before = self.DeclareVectorInputPort("before", size)
        self._after = self.DeclareVectorInputPort("after", size)
        self._flag = self.DeclareVectorInputPort("flag", 1)
        self.DeclareVectorOutputPort("output", size, self._calc)

    def _calc(self, context, output):
        on = self._flag.Eval(context)[0] >= 0.5
        output.SetFromVector((self._after if on else self._before).Eval(context))


@dataclass
class ReplanOutcome:
    """What a replanning run did: its searches and the balance handover."""

    records: tuple[ReplanRecord, ...] = field(default_factory=tuple)
    handover_t: float | None = None

    def summary(self) -> dict:
        walls = [r.wall_s for r in self.records]
        return dict(
            replans=int(sum(r.success for r in self.records)),
            replans_failed=int(sum(not r.success for r in self.records)),
            replan_wall_s=[round(w, 4) for w in walls],
            replan_wall_s_max=max(walls) if walls else 0.0,
            replan_times=[round(r.t, 4) for r in self.records],
            replan_triggers=[r.trigger for r in self.records],
            balance_from_s=self.handover_t,
        )
