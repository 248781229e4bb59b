"""Closed-loop execution by replanning (tspfl_drake.execution.replan): the Replanner's decisions
on fixed measured states, and a pushed PAAAA swing-up that replans and ends upright in Drake's
Simulator."""

import math
from dataclasses import replace

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from tspfl_drake.control.balance import upright_lqr, upright_state
from tspfl_drake.execution import build_plan_tracking, catch_plan, evaluate, simulate_plan_tracking
from tspfl_drake.execution.plan_tracking import check_pushes, final_hold_time
from tspfl_drake.execution.replan import Replanner, ReplanSettings, planner_of
from tspfl_drake.execution.tvlqr_replan import TvlqrReplanner
from tspfl_drake.planning.reference import plan_reference


@pytest.fixture(scope="module")
def setup(saved_plan):
    plan = saved_plan("swingup_PAAAA")
    model = plan.make_plant()
    return plan, model, plan_reference(model, plan), upright_lqr(model)


def _decide(setup, x, t, settings=None):
    """Runs the Replanner alone with its state input fixed to ``x`` until just after the first
    check at or after ``t``; returns (replanner, its context)."""
    plan, model, reference, lqr = setup
    settings = settings or ReplanSettings()
    rp = Replanner(model, plan, planner_of(plan), lqr, settings, reference=reference)
    sim = Simulator(rp)
    ctx = sim.get_mutable_context()
    rp.GetInputPort("state").FixValue(ctx, x)
    period = settings.check_period
    check = math.ceil(t / period - 1e-9) * period
    ctx.SetTime(check - period / 2)  # the plan is that far along; one check follows
    sim.Initialize()
    sim.AdvanceTo(check + 1e-6)
    return rp, ctx


def test_on_the_plan_it_tracks_and_does_not_replan(setup):
    plan, model, reference, _ = setup
    k = int(np.searchsorted(reference.t, 1.0))
    rp, ctx = _decide(setup, reference.x[k], reference.t[k])
    assert rp.records(ctx) == ()
    assert rp.GetOutputPort("balance").Eval(ctx)[0] == 0.0
    # Its task reference is the plan's at that time: y, ẏ and ÿ.
    t = ctx.get_time()
    y = rp.GetOutputPort("y_desired").Eval(ctx)
    traj = reference.y_trajectory()
    assert np.allclose(y[:2], traj.value(t).ravel(), atol=1e-12)
    assert np.allclose(y[2:4], traj.MakeDerivative(1).value(t).ravel(), atol=1e-12)


def test_outside_the_tube_it_replans_from_the_measured_state(setup):
    plan, model, reference, _ = setup
    k = int(np.searchsorted(reference.t, 1.0))
    x = reference.x[k].copy()
    x[0] += 0.5  # the first (passive) link knocked 0.5 rad off: the COM leaves the tube
    rp, ctx = _decide(setup, x, reference.t[k])
    (rec,) = rp.records(ctx)
    assert rec.trigger == "tube" and rec.success, rec.reason
    assert rec.seed == plan.meta["seed"] + 1 and rec.wall_s > 0
    new, t0 = rp.current_plan(ctx)
    assert t0 == pytest.approx(rec.t)
    assert np.array_equal(new.x[0], x)  # planned from exactly where the robot is
    assert new.meta["problem"]["start"] == pytest.approx(x.tolist())
    # The task reference restarts at the measured COM angle and distance.
    task = rp._task
    mctx = model.CreateDefaultContext()
    model.SetPositionsAndVelocities(mctx, x)
    y_meas = task.Eval(model, mctx)[0]
    y_ref = rp.GetOutputPort("y_desired").Eval(ctx)[:2]
    assert np.allclose(y_ref, y_meas, atol=0.05)  # one check period (0.05 s) later


def test_a_search_over_its_budget_is_recorded_and_the_plan_kept(setup):
    plan, _, reference, _ = setup
    k = int(np.searchsorted(reference.t, 1.0))
    x = reference.x[k].copy()
    x[0] += 0.5
    rp, ctx = _decide(setup, x, reference.t[k], ReplanSettings(budget_s=1e-9))
    (rec,) = rp.records(ctx)
    assert not rec.success and "budget" in rec.reason
    kept, t0 = rp.current_plan(ctx)
    assert kept is plan and t0 == 0.0


def test_at_the_end_inside_the_lqr_region_the_lqr_takes_over(setup):
    plan, model, _, lqr = setup
    x = upright_state(model) + 1e-3  # at the top, nearly at rest: cost-to-go far below 12
    rp, ctx = _decide(setup, x, plan.duration)
    assert rp.GetOutputPort("balance").Eval(ctx)[0] == 1.0
    assert rp.handover_time(ctx) == pytest.approx(ctx.get_time(), abs=0.06)
    assert rp.records(ctx) == ()


@pytest.mark.parametrize(
    "field, value",
    [
        ("tube_angle", 0.0),
        ("budget_s", math.nan),
        ("max_replans", -1),
        ("fall_angle", 4.0),
        ("check_period", -0.1),
        ("tracking", "search"),
        ("tube_cost", -1.0),
    ],  # fmt: skip
)
def test_bad_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"ReplanSettings.{field}"):
        replace(ReplanSettings(), **{field: value}).validate()


@pytest.mark.parametrize("push", [(1.0,), ("a", 0.5), (-1.0, 0.5), (1.0, math.inf)])
def test_bad_pushes_are_refused(push):
    with pytest.raises(ValueError, match="push"):
        check_pushes([push])


def test_final_hold_counts_the_end_of_the_log():
    t = np.linspace(0.0, 4.0, 9)
    err = np.array([1.0, 0.5, 0.05, 0.2, 0.05, 0.0, 0.0, 0.0, 0.0])
    assert final_hold_time(t, err) == pytest.approx(4.0 - 2.0)
    assert final_hold_time(t, np.zeros(9)) == pytest.approx(4.0)
    assert final_hold_time(t, np.r_[np.zeros(8), 1.0]) == 0.0


def test_a_pushed_swingup_replans_and_ends_upright(saved_plan):
    """0.5 rad/s on every joint at 40 % of the plan: the Replanner replans from the measured
    state at least once, the LQR takes over, and the robot ends upright in Drake's Simulator;
    every torque stays within the 2 N m limit (the diagram saturates, the demand is logged)."""
    plan = saved_plan("swingup_PAAAA")
    systems = build_plan_tracking(plan=plan, mode="replan")
    T = plan.duration
    run = simulate_plan_tracking(systems, T + 3.0, pushes=[(0.4 * T, 0.5)])
    s = run.summary([2.0] * 4, T)
    assert s["replans"] >= 1 and "tube" in s["replan_triggers"]
    assert all(w > 0 for w in s["replan_wall_s"])
    assert s["balance_from_s"] is not None
    assert s["final_com_angle_error"] < 0.02
    assert s["final_hold_s"] > 2.0
    assert np.max(np.abs(run.u)) <= 2.0 + 1e-9
    # Nothing left the tube before the push.
    assert min(s["replan_times"]) >= 0.4 * T


# ---------------------------------------------------------------------------------------------
# tracking="tvlqr": the TvlqrReplanner (TVLQR along a caught plan, re-optimization)


@pytest.fixture(scope="module")
def caught(setup):
    """The PAAAA plan caught (polished into upright at rest) with its TVLQR."""
    plan, model, _, _ = setup
    catch = catch_plan(model, plan)
    assert catch.method == "polish", catch.reason
    return catch


def _tvlqr_replan(catch, **kw):
    return evaluate(
        catch.plan,
        "replan",
        reference=catch.reference,
        tvlqr=catch.tvlqr,
        replan=ReplanSettings(tracking="tvlqr"),
        **kw,
    )


def test_tvlqr_replanner_law_is_the_tvlqr_on_the_plan(setup, caught):
    """Unperturbed, it is the caught plan's TVLQR (the same torque at a state off the nominal)
    and hands over to the LQR at the plan's end without re-optimizing."""
    _, model, _, lqr = setup
    rp = TvlqrReplanner(model, caught.tvlqr, lqr)
    ctx = rp.CreateDefaultContext()
    r = caught.tvlqr.result
    t = 0.5 * caught.plan.duration
    x = r.x0.value(t).ravel() + 0.01
    rp.GetInputPort("state").FixValue(ctx, x)
    ctx.SetTime(t)
    e = x - r.x0.value(t).ravel()
    expected = r.u0.value(t).ravel() - r.K.value(t) @ e - r.k0.value(t).ravel()
    np.testing.assert_allclose(rp.GetOutputPort("actuation").Eval(ctx), expected, atol=1e-12)
    rp.GetInputPort("state").FixValue(ctx, np.full(x.size, np.nan))
    with pytest.raises(Exception, match="non-finite"):
        rp.GetOutputPort("actuation").Eval(ctx)
    s = _tvlqr_replan(caught, extra_time=2.0)
    assert s["replans"] == 0 and s["replans_failed"] == 0
    assert s["balance_from_s"] == pytest.approx(caught.plan.duration, abs=0.06)
    assert s["final_com_angle_error"] < 1e-3


def test_a_reoptimization_over_its_budget_is_stopped_mid_solve(setup, caught):
    """Off the nominal (outside the tube) with a budget of 1 ms: SNOPT is stopped at its
    first evaluation after the budget (solve_collocation's time limit), the failure recorded
    with why, and the caught plan's TVLQR kept; the same state with the default budget
    re-optimizes."""
    _, model, _, lqr = setup
    r = caught.tvlqr.result
    t = 0.5 * caught.plan.duration
    x = r.x0.value(t).ravel()
    x[0] += 0.5  # the COM 0.5 rad off the nominal's: outside the 0.3 rad tube

    def decide(settings):
        rp = TvlqrReplanner(model, caught.tvlqr, lqr, settings)
        sim = Simulator(rp)
        ctx = sim.get_mutable_context()
        rp.GetInputPort("state").FixValue(ctx, x)
        period = settings.check_period
        check = math.ceil(t / period - 1e-9) * period
        ctx.SetTime(check - period / 2)
        sim.Initialize()
        sim.AdvanceTo(check + 1e-6)
        return rp.records(ctx)

    (rec,) = decide(ReplanSettings(tracking="tvlqr", budget_s=1e-3))
    assert not rec.success and "over the 0.001 s budget: SNOPT stopped" in rec.reason
    (full,) = decide(ReplanSettings(tracking="tvlqr"))
    assert full.success, full.reason
    assert rec.wall_s < full.wall_s


@pytest.mark.slow
def test_tvlqr_replanning_recovers_a_push_the_tvlqr_alone_does_not(caught):
    """1.5 rad/s on every joint at 40 % of the caught PAAAA plan: its TVLQR alone falls; with
    re-optimization from the measured state the robot ends upright and stays there (measured:
    the last 4.36 s of the 5 s after the plan with the sampled designs, the defaults of
    catch_plan and the replanner; 6.1 s, three re-optimizations, with Riccati designs)."""
    push = dict(pushes=[(0.4 * caught.plan.duration, 1.5)], extra_time=5.0)
    alone = evaluate(**caught.tracking(), **push)
    assert alone["final_hold_s"] < 1.0
    s = _tvlqr_replan(caught, **push)
    assert s["replans"] >= 1 and "tube" in s["replan_triggers"]
    assert min(s["replan_times"]) >= 0.4 * caught.plan.duration
    assert s["final_hold_s"] >= 4.0 and s["final_com_angle_error"] < 0.02
