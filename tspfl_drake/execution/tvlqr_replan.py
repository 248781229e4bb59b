"""Replanning by re-optimization, tracked by the time-varying LQR: the ``"tvlqr"`` tracking of
``mode: replan`` (``ReplanSettings.tracking``).

:class:`TvlqrReplanner` is controller and decision-maker in one system. It tracks a nominal
that ends at the upright equilibrium at rest (a caught plan: :func:`~tspfl_drake.execution.
catch.catch_plan`) with its time-varying LQR, u = u0(τ) − K(τ) (x − x0(τ)), and every
``check_period`` seconds (a periodic unrestricted update) it

- re-optimizes from the measured state when the robot leaves the tube around the nominal (the
  COM angle or distance tube of :class:`~tspfl_drake.execution.replan.ReplanSettings`, or the
  TVLQR cost-to-go (x − x0)' S(τ) (x − x0) above ``tube_cost``): Drake's DirectCollocation +
  SNOPT (J minimized on coarse knots, then feasibility on fine ones, as the polish does) from
  the measured state into the upright equilibrium at rest, the rest of the nominal
  (its error to the measured state faded out) as the initial guess, the plant's torque and
  joint limits, cost ∫ u'u dt + T; then a new TVLQR along it (the sampled design unless the
  ``weights`` say otherwise). The search is not used here: the
  nominal already knows how to swing up, and a state near it is swung up best by bending the
  nominal, not by searching again. A solve that fails is recorded and the current nominal
  kept; one still running when ``budget_s`` is up is stopped there, mid-solve
  (``solve_collocation``'s time limit), and recorded as failed;
- hands over to the upright LQR at the nominal's end (``balance`` output, read by a
  :class:`~tspfl_drake.execution.replan.FlagSwitch`), and re-optimizes while balancing if the
  COM falls more than ``fall_angle`` from upright (a straight line to upright as the guess).

Simulated time stands still while it re-optimizes; each :class:`~tspfl_drake.execution.replan.
ReplanRecord` has the wall seconds (solve plus the design, sampled by default). A run is
deterministic (SNOPT and the designs are), so the record's seed is the replan count.
"""

import time
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control.balance import UprightLqr, revolute_positions, wrapped_error
from tspfl_drake.control.scalars import check_finite
from tspfl_drake.control.tvlqr import PlanTvlqr, design_tvlqr
from tspfl_drake.errors import TvlqrDesignError
from tspfl_drake.execution.replan import ReplanRecord, ReplanSettings, _ReplanningBase
from tspfl_drake.planning.bridge import upright_bounds
from tspfl_drake.planning.polish import solve_collocation
from tspfl_drake.values import wrap_angle

#: Knot spacing (s) of a re-optimization, and its bounds on the number of knots.
REOPT_SPACING, REOPT_MIN_KNOTS, REOPT_MAX_KNOTS = 0.15, 8, 60
#: The first (J-minimizing) stage of a re-optimization has this many times fewer knots, and
#: at least REOPT_MIN_COARSE_KNOTS; the second restores feasibility on the fine knots.
REOPT_COARSE_FACTOR, REOPT_MIN_COARSE_KNOTS = 3, 6
#: The longest a re-optimized nominal may last is at least this (s).
REOPT_MIN_HORIZON = 3.0


@dataclass(frozen=True)
class _Nominal:
    """The nominal being tracked from simulated time ``t0``: its TVLQR design (whose own time
    runs from ``design.t0``), so the law at simulated t uses τ = design.t0 + (t − t0)."""

    design: PlanTvlqr
    t0: float

    @property
    def duration(self) -> float:
        return self.design.tf - self.design.t0

    def tau(self, t: float) -> float:
        return min(max(self.design.t0 + (t - self.t0), self.design.t0), self.design.tf)

    def x0(self, t: float) -> np.ndarray:
        return self.design.result.x0.value(self.tau(t)).ravel()


@dataclass(frozen=True)
class _Schedule:
    nominal: _Nominal
    balancing: bool = False
    records: tuple[ReplanRecord, ...] = ()
    handover_t: float | None = None

    def __deepcopy__(self, memo):  # immutable: Drake's state copies may share it
        return self


class TvlqrReplanner(_ReplanningBase):
    """TVLQR tracking of a caught nominal with re-optimization from the measured state (see the
    module docstring).

    .. pydrake_system::

        name: TvlqrReplanner
        input_ports:
        - state
        output_ports:
        - actuation
        - balance
        - replans

    Args:
      model: the controller's plant (finalized, continuous): what it re-optimizes and designs
        on.
      design: the TVLQR design of the first nominal (e.g. ``catch_plan(...).tvlqr``); the
        nominal should end at the upright equilibrium at rest.
      lqr: the upright balance design (the handover at the end).
      settings: :class:`~tspfl_drake.execution.replan.ReplanSettings` (``budget_s`` bounds each
        re-optimization; ``tube_cost`` adds the cost-to-go tube).
      weights: keyword arguments of :func:`~tspfl_drake.control.tvlqr.design_tvlqr` for the
        new designs (``method="sampled"`` unless given: milliseconds instead of seconds).
    """

    def __init__(
        self,
        model,
        design: PlanTvlqr,
        lqr: UprightLqr,
        settings: ReplanSettings | None = None,
        *,
        weights: dict | None = None,
    ):
        super().__init__()
        # The collocation keeps its knots 0.05 rad inside the joint limits (its joint_margin):
        # a start is moved that much further in.
        self._setup(model, settings, extra_margin=0.05)
        self._lqr = lqr
        self._weights = {"method": "sampled", **(weights or {})}
        self._angles = revolute_positions(model)
        self._schedule = self.DeclareAbstractState(
            AbstractValue.Make(_Schedule(_Nominal(design, 0.0)))
        )
        self._state = self.DeclareVectorInputPort("state", model.num_multibody_states())
        deps = {self.time_ticket(), self.abstract_state_ticket(self._schedule)}
        self.DeclareVectorOutputPort(
            "actuation", model.num_actuators(), self._calc_u, deps | {self.all_input_ports_ticket()}
        )
        self.DeclareVectorOutputPort("balance", 1, self._calc_balance, deps)
        self.DeclareVectorOutputPort("replans", 1, self._calc_replans, deps)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            self._settings.check_period, self._settings.check_period, self._check
        )

    # -- outputs ----------------------------------------------------------------------------

    def _calc_u(self, context, output: BasicVector):
        x = np.asarray(self._state.Eval(context), dtype=float)
        check_finite(x)
        nom = self._get(context).nominal
        r, tau = nom.design.result, nom.tau(context.get_time())
        e = wrapped_error(x, r.x0.value(tau).ravel(), self._angles)
        u = r.u0.value(tau).ravel() - r.K.value(tau) @ e - r.k0.value(tau).ravel()
        output.SetFromVector(u)

    def current_design(self, context) -> tuple[PlanTvlqr, float]:
        """The TVLQR design being tracked and the simulated time its nominal started at."""
        nom = self._get(self._own(context)).nominal
        return nom.design, nom.t0

    # -- the decision -----------------------------------------------------------------------

    def _check(self, context, state):
        s = self._get(context)
        t, x = context.get_time(), np.asarray(self._state.Eval(context), dtype=float)
        if not np.all(np.isfinite(x)):
            return  # the actuation output raises NonFiniteStateError on it
        cfg = self._settings
        y = self._polar(x)
        if s.balancing:
            if abs(wrap_angle(y[0])) > cfg.fall_angle:
                self._reoptimize(s, state, t, x, "fall")
            return
        nom = s.nominal
        if t - nom.t0 >= nom.duration - 1e-9:
            e = wrapped_error(x, self._lqr.x_star, self._angles)
            if float(e @ self._lqr.S @ e) > cfg.balance_cost and self._reoptimize(
                s, state, t, x, "plan_end"
            ):
                return
            s = state.get_abstract_state(0).get_value()  # with the failed solve's record
            state.get_mutable_abstract_state(0).set_value(replace(s, balancing=True, handover_t=t))
            return
        x0 = nom.x0(t)
        yd = self._polar(x0)
        e = wrapped_error(x, x0, self._angles)
        cost = float(e @ nom.design.result.S.value(nom.tau(t)) @ e)
        if (
            abs(wrap_angle(y[0] - yd[0])) > cfg.tube_angle
            or abs(y[1] - yd[1]) > cfg.tube_distance
            or (cfg.tube_cost > 0 and cost > cfg.tube_cost)
        ):
            self._reoptimize(s, state, t, x, "tube")

    def _reoptimize(self, s: _Schedule, state, t: float, x: np.ndarray, trigger: str) -> bool:
        """Re-optimizes from ``x``; True if a new nominal is being tracked."""
        if not self._may_replan(s, t):
            return False
        wall0 = time.perf_counter()
        k = len(s.records) + 1
        x, moved = self._projected(x)
        try:
            design, duration = self._solve(s, t, x, trigger, wall0)
        except _ReoptFailed as e:
            rec = ReplanRecord(
                t, time.perf_counter() - wall0, k, False, trigger, str(e), projected=moved
            )
            state.get_mutable_abstract_state(0).set_value(replace(s, records=s.records + (rec,)))
            return False
        rec = ReplanRecord(
            t, time.perf_counter() - wall0, k, True, trigger, duration_s=duration, projected=moved
        )
        state.get_mutable_abstract_state(0).set_value(
            _Schedule(_Nominal(design, t), False, s.records + (rec,), s.handover_t)
        )
        return True

    def _solve(self, s: _Schedule, t: float, x: np.ndarray, trigger: str, wall0: float):
        nom = s.nominal
        r = nom.design.result
        tau = nom.tau(t)
        remaining = nom.design.tf - tau
        x_end = r.x0.value(nom.design.tf).ravel()
        if trigger == "fall" or remaining < REOPT_SPACING:
            x_end = self._lqr.x_star.copy()
            x_end[0] = x[0] + wrap_angle(x_end[0] - x[0])  # the upright pose nearest the base angle
            remaining = 2.0
            times = np.array([0.0, remaining])
            xg = PiecewisePolynomial.FirstOrderHold(times, np.column_stack([x, x_end]))
            ug = PiecewisePolynomial.ZeroOrderHold(
                times, np.zeros((self._model.num_actuators(), 2))
            )
        else:
            knots = np.linspace(tau, nom.design.tf, 25)
            xs = np.column_stack([r.x0.value(tk).ravel() for tk in knots])
            gap = x - xs[:, 0]
            gap[self._angles] = wrapped_error(x, xs[:, 0], self._angles)[self._angles]
            fade = 1.0 - (knots - tau) / remaining
            xs = xs + np.outer(gap, fade)
            us = np.column_stack([r.u0.value(tk).ravel() for tk in knots])
            xg = PiecewisePolynomial.FirstOrderHold(knots - tau, xs)
            ug = PiecewisePolynomial.FirstOrderHold(knots - tau, us)
        # Near the end of the nominal a disturbed robot needs longer than what is left: the
        # duration may stretch to at least REOPT_MIN_HORIZON s, with knots for that.
        longest = max(1.5 * remaining + 1.0, REOPT_MIN_HORIZON)
        samples = round(0.5 * (remaining + longest) / REOPT_SPACING) + 1
        samples = int(np.clip(samples, REOPT_MIN_KNOTS, REOPT_MAX_KNOTS))
        lo, hi = upright_bounds(self._model, x_end)
        budget = self._settings.budget_s
        # In two stages, as the polish does: J minimized on coarse knots, where SNOPT converges
        # in few cheap iterations, then feasibility only on the fine knots from there (on a
        # pushed PAPAA swing-up 2-5 s of SNOPT instead of 18-50 s in one solve).
        coarse = max(REOPT_MIN_COARSE_KNOTS, round(samples / REOPT_COARSE_FACTOR))
        sol = None
        for knots, weight in ((coarse, 1.0), (samples, None)):
            sol = solve_collocation(
                self._model,
                x,
                (lo, hi),
                xg if sol is None else sol.x,
                ug if sol is None else sol.u,
                samples=knots,
                duration=(max(0.2, 0.5 * remaining), longest),
                time_weight=weight,
                major_iterations_limit=500,
                time_limit_s=max(budget - (time.perf_counter() - wall0), 1e-3),
            )
            if sol.timed_out:
                raise _ReoptFailed(
                    f"over the {budget:g} s budget: SNOPT stopped on {knots} knots after "
                    f"{time.perf_counter() - wall0:.2f} s"
                )
            if not sol.success:
                raise _ReoptFailed(f"SNOPT: {sol.status} on {knots} knots in {sol.seconds:.2f} s")
        try:
            design = design_tvlqr(self._model, sol.x, sol.u, **self._weights)
        except TvlqrDesignError as e:
            raise _ReoptFailed(f"TVLQR design: {e}") from None
        return design, sol.duration


class _ReoptFailed(Exception):
    pass
