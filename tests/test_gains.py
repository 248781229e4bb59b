"""A plan's own gains (planning/gains.py) and the stabilized re-simulation verify runs with
them: a chaotic plan that is a trajectory of the plant needs corrections of the integration
error's size at every accuracy; a plan off the plant's dynamics needs corrections of its own
size and fails."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from tspfl_drake import robots
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.execution.robustness import scaled_masses
from tspfl_drake.planning import VERIFY_ACCURACIES, PlannerConfig, verify
from tspfl_drake.planning.gains import GainDesignError, design_plan_gains
from tspfl_drake.planning.growth import path_growth
from tspfl_drake.planning.resim import CORRECTION_MAX, correction_bound, resimulate
from tspfl_drake.planning.strategy import (
    DEFAULT_INTEGRATION,
    DEFAULT_PAPAP_DEPTH,
    default_portfolio,
)


def _closed_loop_growth(kernel, plan, gains) -> float:
    """σ_max of Π (A_k − B_k K_k): the growth of a start error under the gains, from the same
    finite differences the design uses (A, B recomputed here from the kernel)."""
    n2 = plan.x.shape[1]
    n = n2 // 2
    eps, prod = 1e-6, np.eye(n2)
    for k in range(len(plan.u)):
        h = float(plan.t_u[k + 1] - plan.t_u[k])
        rows = np.vstack([plan.x[k] + eps * np.eye(n2), plan.x[k] - eps * np.eye(n2)])
        u = np.repeat(plan.u[k][None], 2 * n2, 0)
        q1, v1, ok = kernel.integrate(rows[:, :n], rows[:, n:], u, h, 20)
        end = np.hstack([q1, v1])
        A = ((end[:n2] - end[n2:]) / (2 * eps)).T
        inward = np.where(plan.u[k] > 0, -1.0, 1.0)
        Bu = plan.u[k] + eps * np.diag(inward)
        qb, vb, _ = kernel.integrate(
            np.repeat(plan.x[k][None, :n], len(Bu) + 1, 0),
            np.repeat(plan.x[k][None, n:], len(Bu) + 1, 0),
            np.vstack([plan.u[k][None], Bu]),
            h,
            20,
        )
        eb = np.hstack([qb, vb])
        B = ((eb[1:] - eb[0]) / (eps * inward[:, None])).T
        prod = (A - B @ gains.K[k]) @ prod
    return float(np.linalg.norm(prod, 2))


def test_a_knife_edge_papap_plan_is_a_trajectory_of_the_plant(saved_plan):
    """The saved PAPAP plan (9.6 s, G > 1e8) passes Drake's open-loop replay only at 1e-12; with
    its gains it passes at 1e-8, 1e-10 and 1e-12, within 1e-4 rad of every knot and with
    corrections below 1e-5 N m (the bound is 2e-4 N m). Under the gains a start error grows at
    most 10-fold over the plan instead of 1e8-fold."""
    plan = saved_plan("swingup_PAPAP")
    plant = plan.make_plant()
    open_loop = verify(plant, plan, feedback=False)
    assert open_loop.runs[1e-12].passed and not open_loop.passed
    v = verify(plant, plan)
    assert v.passed and v.feedback and not v.feedback_note
    for a in VERIFY_ACCURACIES:
        run = v.runs[a]
        assert run.feedback and run.correction_ok and run.goal_reached
        assert 0 < run.max_correction < 1e-5 and run.max_state_deviation < 1e-4
        assert run.max_abs_torque <= 2.0
    summary = v.summary()
    assert summary["feedback"] and summary["max_correction"] < 1e-5
    kernel = PlanarChainKernel.from_plant(plant)
    gains = design_plan_gains(kernel, plan)
    assert gains.K.shape == (len(plan.u), 2, 10) and np.isfinite(gains.K).all()
    assert np.array_equal(gains.x_nom, plan.x) and gains.design_s < 5.0
    g = path_growth(kernel, plan.x, plan.u, np.diff(plan.t_u), 0.15)
    assert g > 1e8 and _closed_loop_growth(kernel, plan, gains) < 10.0


def test_a_plan_off_the_plants_dynamics_fails_the_stabilized_replay(saved_plan):
    """A PAAAA plan passes either way. With one torque 5 mN m off its knots' near the end (the
    states left as they are) the open-loop replay still reaches the goal, but the gains must
    correct the difference and the plan fails on the correction; the same on a plant 1 %
    heavier. (5 mN m early in the plan misses the goal open loop too.)"""
    plan = saved_plan("swingup_PAAAA")
    plant = plan.make_plant()
    assert verify(plant, plan).passed and verify(plant, plan, feedback=False).passed
    u = plan.u.copy()
    k = len(u) - 5
    u[k] -= 0.005 * np.sign(u[k])  # inwards: still within the limits
    off = dataclasses.replace(plan, u=u)
    assert verify(plant, off, feedback=False).passed
    v = verify(plant, off)
    assert not v.passed
    run = v.deciding
    assert not run.correction_ok and run.max_correction > CORRECTION_MAX * 2.0
    assert "feedback correction" in v.failure_reason() and "not a trajectory" in v.failure_reason()
    heavy = robots.make_pendulum_plant(scaled_masses(plan.pendulum_spec(), 1.01))
    gains = design_plan_gains(PlanarChainKernel.from_plant(heavy), plan)
    run = resimulate(heavy, plan, gains=gains)
    assert not run.passed and not run.correction_ok


def test_a_collocation_plan_is_replayed_open_loop_and_says_so(saved_plan):
    """DirectCollocation's plans hold several torque pieces per knot interval, which gains
    cannot follow: verify replays them open loop and its summary says why; the design itself
    raises GainDesignError."""
    plan = saved_plan("papap_seed12_bridge")
    plant = plan.make_plant()
    with pytest.raises(GainDesignError, match="a collocation plan .meta 'bridge'"):
        design_plan_gains(PlanarChainKernel.from_plant(plant), plan)
    v = verify(plant, plan, accuracies=(1e-8,))
    assert not v.feedback and "replayed open loop" in v.summary()["feedback_note"]
    assert not v.runs[1e-8].feedback and v.runs[1e-8].max_correction == 0.0
    # One torque piece per knot interval is no way round it: the knots are collocation points
    # (marked by bridge.collocation_plan), so the plan is replayed open loop too.
    search = saved_plan("swingup_PAAAA")
    marked = dataclasses.replace(search, meta={**search.meta, "collocation": {"zoh": 1}})
    v = verify(search.make_plant(), marked, accuracies=(1e-8,))
    assert v.passed and not v.feedback and "collocation plan" in v.feedback_note


@pytest.mark.parametrize("name", ["q_weight", "r_weight", "final_weight"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), "1"])
def test_gain_weights_must_be_positive_numbers(saved_plan, name, value):
    plan = saved_plan("swingup_AAAAA")
    kernel = PlanarChainKernel.from_plant(plan.make_plant())
    with pytest.raises(ValueError, match=f"{name} must be a positive finite number"):
        design_plan_gains(kernel, plan, **{name: value})


def test_a_plan_the_kernel_cannot_keep_within_the_joint_limits_fails(saved_plan):
    """A knot moved to 2.59 rad on a 2.6 rad joint limit, turning outwards at 5 rad/s: the
    gains' design leaves the limit on that interval, and verify fails the plan saying so (it
    does not fall back to the open-loop replay's verdict)."""
    plan = saved_plan("swingup_PAAAA")
    plant = plan.make_plant()
    x = plan.x.copy()
    k = 10
    x[k, 2], x[k, 5 + 2] = 2.59, 5.0
    bad = dataclasses.replace(plan, x=x)
    with pytest.raises(GainDesignError, match=f"leaves the joint limits on interval {k}"):
        design_plan_gains(PlanarChainKernel.from_plant(plant), bad)
    v = verify(plant, bad, accuracies=(1e-8,))
    assert not v.passed and not v.feedback
    assert f"leaves the joint limits on interval {k}" in v.failure_reason()
    assert "design_failure" in v.summary()


def test_the_correction_bound_has_a_floor_of_1e4_newton_metres():
    """2e-4 N m at the paper's 2 N m, but 1e-4 N m (not 2e-5) at 0.2 N m: the integration
    error's corrections do not shrink with the torque limit."""
    for limit, bound in ((2.0, 2e-4), (0.2, 1e-4), (8.0, 8e-4)):
        plant = robots.make_pendulum_plant(robots.paper_pendulum("PAAAA", limit))
        assert correction_bound(plant) == pytest.approx([bound] * 4)


def test_the_default_strategy_searches_papap_deeper_without_a_growth_budget():
    papap = default_portfolio("PAPAP", 3, attempts=2)
    assert [c.seed for c in papap] == [3, 4]
    assert all(c.depth_limit == DEFAULT_PAPAP_DEPTH == 110 and c.growth_max == 0 for c in papap)
    assert all(
        (c.leaf_substeps, c.refine_substeps, c.substeps) == (25, 25, 5)
        and c.branching == PlannerConfig.preset("papap").branching
        for c in papap
    )
    assert default_portfolio("PAPAP", 0, attempts=1, leaf_substeps=200)[0].leaf_substeps == 200
    papaa = default_portfolio("PAPAA", 0, attempts=1)[0]
    assert (papaa.leaf_substeps, papaa.refine_substeps, papaa.substeps) == (25, 25, 3)
    assert papaa.diversity_resolution == PlannerConfig.preset("diverse").diversity_resolution
    long = default_portfolio("PAAAAAA", 0, attempts=1)[0]
    assert (long.leaf_substeps, long.refine_substeps, long.substeps) == (25, 25, 5)
    model = default_portfolio("PA", 0, attempts=1, model_file=True)[0]  # a model file: as preset
    assert (model.leaf_substeps, model.refine_substeps) == (50, 200)
    paaaa = default_portfolio("PAAAA", 0, attempts=1)[0]
    assert paaaa.depth_limit == 65 and paaaa.growth_max == 0
    assert default_portfolio("PAPAP", 0, attempts=1, depth_limit=70)[0].depth_limit == 70


def test_gains_at_a_period_sample_the_plan_and_anchor_at_its_knots(saved_plan):
    """Every 0.03 s on a 0.15 s plan: every 5th sample is a knot, with the knot's state
    exactly; the pieces are the plan's; a period of Δt gives the knot design again; a plan
    that does not start at 0, a period that does not divide Δt or that is not a number, and a
    collocation plan are refused."""
    from tspfl_drake.planning.gains import NoKnotsError, _samples

    plan = saved_plan("swingup_PAPAA")
    kernel = PlanarChainKernel.from_plant(plan.make_plant())
    t, rows, piece = _samples(plan, 0.03)
    assert len(t) == 5 * len(plan.u) + 1 and t[-1] == plan.t_u[-1]
    assert np.array_equal(rows[::5], np.arange(len(plan.t))) and (rows[1::5] == -1).all()
    assert np.array_equal(piece, np.arange(len(piece)) // 5)
    g = design_plan_gains(kernel, plan, period=0.03)
    assert np.array_equal(g.x_nom[::5], plan.x) and g.period == 0.03
    assert np.array_equal(g.u, np.repeat(plan.u, 5, axis=0))
    knots, same = design_plan_gains(kernel, plan), design_plan_gains(kernel, plan, period=0.15)
    assert np.array_equal(knots.x_nom, same.x_nom)
    np.testing.assert_allclose(same.K, knots.K, atol=1e-5)
    late = dataclasses.replace(plan, t_u=plan.t_u + 0.3, t=plan.t + 0.3)
    with pytest.raises(ValueError, match="starts at t = 0"):
        design_plan_gains(kernel, late, period=0.03)
    for bad, match in ((0.04, "does not divide"), (True, "positive number"), (-0.03, "positive")):
        with pytest.raises(ValueError, match=match):
            design_plan_gains(kernel, plan, period=bad)
    assert design_plan_gains(kernel, plan, period=np.float64(0.03)).period == 0.03
    bridged = saved_plan("papap_seed12_bridge")
    with pytest.raises(NoKnotsError):
        design_plan_gains(PlanarChainKernel.from_plant(bridged.make_plant()), bridged, period=0.025)


def test_a_plans_reference_is_its_open_loop_replay_unless_that_leaves_it(saved_plan, monkeypatch):
    """The saved PAPAP plan's open-loop replay at 1e-12 stays within 0.009 rad of its knots, so
    it is the plan's reference (as before the stabilized replay existed); a plan whose replay
    leaves its knots by more than REFERENCE_DEVIATION_MAX gets the stabilized replay, which
    follows them to 1e-6 (here the bound is lowered to make the saved plan one)."""
    from tspfl_drake.planning import reference

    plan = saved_plan("swingup_PAPAP")
    plant = plan.make_plant()
    idx = None

    def distance(ref):
        nonlocal idx
        idx = [int(np.argmin(np.abs(ref.t - tk))) for tk in plan.t]
        return float(np.max(np.abs(ref.x[idx, :5] - plan.x[:, :5])))

    open_loop = resimulate(plant, plan).max_state_deviation
    assert 1e-3 < open_loop < reference.REFERENCE_DEVIATION_MAX
    assert distance(reference.plan_reference(plant, plan)) == pytest.approx(open_loop, rel=1e-9)
    monkeypatch.setattr(reference, "REFERENCE_DEVIATION_MAX", 1e-3)
    assert distance(reference.plan_reference(plant, plan)) < 1e-6


def test_the_default_papap_sub_steps_leave_corrections_far_below_the_bound(saved_plan):
    """Why the default strategy re-integrates PAPAP's kept leaves with 25 RK4 sub-steps instead
    of the papap preset's 200: from every knot of the saved PAPAP swing-up, one Δt under its
    held torque at 25 sub-steps ends within 2e-6 of Drake's error-controlled RK5 at 1e-10, and
    the plan's own gains (their largest row sum times that error: an upper bound) turn it into
    corrections below a fifth of verify's bound. At 5 sub-steps (a child's screening) the same
    estimate exceeds the bound a hundredfold."""
    plan = saved_plan("swingup_PAPAP")
    plant = plan.make_plant()
    kernel = PlanarChainKernel.from_plant(plant)
    n = kernel.n
    sim = Simulator(plant)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    ctx = sim.get_mutable_context()
    drake = []
    for k in range(len(plan.u)):
        ctx.SetTime(0.0)
        plant.SetPositions(ctx, plan.x[k, :n])
        plant.SetVelocities(ctx, plan.x[k, n:])
        plant.get_actuation_input_port().FixValue(ctx, plan.u[k])
        sim.Initialize()
        sim.AdvanceTo(plan.t_u[k + 1] - plan.t_u[k])
        drake.append(plant.GetPositionsAndVelocities(ctx).copy())
    drake = np.array(drake)
    dur = np.diff(plan.t_u)
    assert np.allclose(dur, 0.15)
    gain = np.abs(design_plan_gains(kernel, plan).K).sum(axis=2).max()  # worst row, ∞-norm
    bound = correction_bound(plant).min()
    error = {}
    for substeps in (DEFAULT_INTEGRATION["papap"]["leaf_substeps"], 5):
        q, v, ok = kernel.integrate(plan.x[:-1, :n], plan.x[:-1, n:], plan.u, 0.15, substeps)
        assert ok.all()
        error[substeps] = float(np.abs(np.hstack([q, v]) - drake).max())
    print(f"max one-interval error by sub-steps {error}, gains' row sum {gain:.3g}")
    assert error[25] < 2e-6
    assert gain * error[25] < bound / 5
    assert gain * error[5] > 100 * bound
