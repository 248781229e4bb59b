"""Plan execution: tracking diagrams, LQR catch at the top, robustness (issue #5)."""

import math

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.control import balance
from tspfl_drake.execution import (
    simulate_balance,
    StateNoise,
    build_plan_tracking,
    evaluate,
    scaled_masses,
    simulate_plan_tracking,
)
from tspfl_drake.planning import (
    PlannerConfig,
    plan_from_search,
    plan_reference,
    plan_swingup,
    resimulate,
)


def _plan(pattern, seed=0):
    plant = robots.make_pendulum_plant(pattern)
    res = plan_swingup(plant, PlannerConfig.preset("tuned", pattern=pattern, seed=seed))
    return plant, plan_from_search(plant, res, meta=dict(seed=seed))


@pytest.fixture(scope="module")
def paaaa():
    plant, plan = _plan("PAAAA")
    return plant, plan, plan_reference(plant, plan)


@pytest.fixture(scope="module")
def aaaaa():
    return _plan("AAAAA")


def test_reference_matches_plan_knots(paaaa):
    plant, plan, ref = paaaa
    # The dense reference passes through the plan's (Drake-verified) knot states and y.
    for k, tk in enumerate(plan.t):
        i = int(np.argmin(np.abs(ref.t - tk)))
        assert abs(ref.t[i] - tk) < 1e-9
        assert np.max(np.abs(ref.x[i] - plan.x[k])) < 1e-6
        assert np.max(np.abs(ref.y[i] - plan.y[k])) < 1e-6
    # ẏ is J q̇: its integral (trapezoid) must give back y, for both outputs.
    for j in range(2):  # COM angle and distance
        steps = 0.5 * (ref.ydot[1:, j] + ref.ydot[:-1, j]) * np.diff(ref.t)
        drift = ref.y[:, j] - ref.y[0, j] - np.concatenate([[0.0], np.cumsum(steps)])
        assert np.max(np.abs(drift)) < 1e-3 * np.ptp(ref.y[:, j]), (j, np.max(np.abs(drift)))


@pytest.mark.parametrize("mode", ["open_loop", "joint", "task", "tvlqr"])
def test_every_mode_reproduces_the_plan_on_the_nominal_model(paaaa, mode):
    plant, plan, ref = paaaa
    rs = resimulate(plant, plan)
    systems = build_plan_tracking(plan=plan, mode=mode, reference=ref)
    run = simulate_plan_tracking(systems, plan.duration + 0.01)
    s = run.summary([2.0] * 4, plan.duration)
    # Same end state as Drake's open-loop re-simulation.
    assert s["com_angle_error_at_plan_end"] == pytest.approx(rs.final_com_angle_error, abs=1e-3)
    assert s["com_angle_error_at_plan_end"] <= 0.1
    # The controllers add (almost) nothing on the nominal model: demand stays at the limit.
    assert s["max_abs_torque_demanded"] < 2.2


def test_plan_tracking_rejects_a_plan_for_another_model(paaaa):
    _, plan, ref = paaaa
    with pytest.raises(ValueError, match="PAAAA"):
        build_plan_tracking(plan=plan, spec="AAAAA", reference=ref)
    with pytest.raises(ValueError, match="mode"):
        build_plan_tracking(plan=plan, mode="bogus", reference=ref)
    # A controller model with another torque limit than the plan's is refused, not saturated.
    from dataclasses import replace
    from types import SimpleNamespace

    from tspfl_drake.errors import PlanModelMismatchError
    from tspfl_drake.planning import swingup_meta

    meta = swingup_meta(
        PlannerConfig.preset("tuned"), SimpleNamespace(stats={}), robots.paper_pendulum("PAAAA")
    )
    recorded = replace(plan, meta=meta)
    with pytest.raises(PlanModelMismatchError, match="made for a 2 N m pendulum"):
        build_plan_tracking(
            plan=recorded, spec=robots.paper_pendulum("PAAAA", torque_limit=8.0), reference=ref
        )


def test_saturation_clamps_the_demand_and_the_summary_says_so(paaaa):
    """With links 30 % lighter the task-space tracker asks for more than 2 N m: the plant gets
    exactly the demand clamped at ±2 N m, and the summary reports the excess."""
    _, plan, ref = paaaa
    spec = plan.pendulum_spec()
    systems = build_plan_tracking(
        plan=plan, mode="task", simulated_spec=scaled_masses(spec, 0.7), reference=ref
    )
    run = simulate_plan_tracking(systems, plan.duration + 0.01)
    np.testing.assert_array_equal(run.u, np.clip(run.u_demanded, -2.0, 2.0))
    s = run.summary([2.0] * 4, plan.duration)
    over = np.any(np.abs(run.u_demanded) > 2.0 + 1e-9, axis=1)
    assert over.any() and s["saturated_fraction"] == pytest.approx(over.mean())
    assert s["max_demand_ratio"] == pytest.approx(np.abs(run.u_demanded).max() / 2.0)
    assert s["max_demand_ratio"] > 1.0


@pytest.mark.parametrize("scale", [0.95, 1.05])
def test_tracking_survives_5_percent_mass_error(paaaa, scale):
    """The robustness table's ±5 % rows: both feedback modes end within 0.2 rad of upright
    through the 2 N m actuators; open-loop replay of the same plan ends farther from upright."""
    _, plan, ref = paaaa
    ends = {}
    for mode in ("open_loop", "task", "joint"):
        r = evaluate(plan, mode, mass_scale=scale, reference=ref)
        if mode == "open_loop":  # the plan's own torques: within the limits, nothing clamped
            assert r["max_demand_ratio"] <= 1.0 + 1e-9 and r["saturated_fraction"] == 0.0
        ends[mode] = r["com_angle_error_at_plan_end"]
    assert ends["task"] < 0.2 and ends["joint"] < 0.2
    assert ends["open_loop"] > max(ends["task"], ends["joint"])


def test_scaled_masses_scale_the_plant():
    spec = robots.paper_pendulum("PAAAA")
    heavy = robots.make_pendulum_plant(scaled_masses(spec, 1.1))
    base = robots.make_pendulum_plant(spec)
    m = [p.CalcTotalMass(p.CreateDefaultContext()) for p in (base, heavy)]
    assert m[1] == pytest.approx(1.1 * m[0], rel=1e-12)
    with pytest.raises(ValueError):
        scaled_masses(spec, 0.0)


def test_measurement_noise_is_seeded(paaaa):
    _, plan, ref = paaaa
    sysn = build_plan_tracking(plan=plan, mode="joint", reference=ref, noise=StateNoise())
    a = simulate_plan_tracking(sysn, 1.0, seed=3)
    b = simulate_plan_tracking(sysn, 1.0, seed=3)
    c = simulate_plan_tracking(sysn, 1.0, seed=4)
    clean = simulate_plan_tracking(build_plan_tracking(plan=plan, mode="joint", reference=ref), 1.0)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.max(np.abs(a.x - c.x)) > 0
    # 1e-3 rad of measurement noise moves the tracked joints by about that much, not more.
    dev = np.max(np.abs(a.x[:, :5] - clean.x[:, :5]))
    assert 1e-5 < dev < 0.05


@pytest.mark.parametrize("pattern", ["AAAAA", "PAAAA", "PAPAA", "PAPAP", "PPPPA", "P" + "A" * 9])
def test_upright_linearization_is_controllable(pattern):
    plant = robots.make_pendulum_plant(pattern)
    lqr = balance.upright_lqr(plant)
    # Drake's linearization at the upright straight pose: an unstable equilibrium ...
    assert np.max(np.linalg.eigvals(lqr.A).real) > 1.0
    # ... controllable even through passive joints (all 2n directions; the Krylov matrix's
    # numerical rank is 18 of 20 at 10 links) ...
    assert lqr.controllability_rank == 2 * plant.num_positions() and lqr.controllable
    # ... and stabilized by the LQR gain.
    assert np.max(lqr.closed_loop_poles.real) < 0


def test_controllability_rank_finds_uncontrollable_modes():
    """The rank against systems whose controllable subspace is known."""
    rank = balance.controllability_rank
    A = np.diag([1.0, 2.0, -3.0])
    assert rank(A, np.array([[1.0], [1.0], [1.0]])) == 3
    assert rank(A, np.array([[1.0], [0.0], [1.0]])) == 2
    assert rank(A, np.zeros((3, 1))) == 0
    assert rank(np.zeros((3, 3)), np.zeros((3, 1))) == 0
    # Two decoupled identical modes and one input: only one direction is reachable.
    assert rank(np.eye(2), np.array([[1.0], [1.0]])) == 1
    # Jordan blocks: driven through the velocity, a double integrator is controllable; through
    # the position only that direction is reached.
    assert rank(np.array([[0.0, 1.0], [0.0, 0.0]]), [[0.0], [1.0]]) == 2
    assert rank(np.array([[0.0, 1.0], [0.0, 0.0]]), [[1.0], [0.0]]) == 1
    # Complex eigenvalues (an oscillator) and a decoupled third state.
    osc = np.array([[0.0, 1.0, 0.0], [-4.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    assert rank(osc, [[1.0], [0.0], [0.0]]) == 2
    # Agrees with Drake's Krylov matrix where that is well conditioned (5 links) ...
    from pydrake.systems.primitives import ControllabilityMatrix, LinearSystem

    lqr = balance.upright_lqr(robots.make_pendulum_plant("PAPAA"))
    krylov = ControllabilityMatrix(LinearSystem(lqr.A, lqr.B, np.eye(10), np.zeros((10, 3))))
    assert rank(lqr.A, lqr.B) == np.linalg.matrix_rank(krylov) == 10
    # ... and has margin at 10 links, where the Krylov matrix's numerical rank is 18.
    lqr = balance.upright_lqr(robots.make_pendulum_plant("P" + "A" * 9))
    assert rank(lqr.A, lqr.B, tol=1e-4) == 20


def test_balance_controller_clamps_and_wraps():
    plant = robots.make_pendulum_plant("PAAAA")
    lqr = balance.upright_lqr(plant)
    ctrl = balance.BalanceController(lqr)
    ctx = ctrl.CreateDefaultContext()
    x = lqr.x_star.copy()
    x[1] = 0.5  # far from upright: the LQR asks for more than 2 N m
    ctrl.get_input_port().FixValue(ctx, x)
    u = ctrl.get_output_port().Eval(ctx)
    assert np.max(np.abs(u)) == pytest.approx(2.0) and np.all(np.abs(u) <= 2.0)
    # Upright modulo 2π is the same upright: zero torque at q1 = π + 2π and q1 = -π.
    for q1 in (3 * math.pi, -math.pi):
        x = lqr.x_star.copy()
        x[0] = q1
        ctrl.get_input_port().FixValue(ctx, x)
        np.testing.assert_allclose(ctrl.get_output_port().Eval(ctx), 0.0, atol=1e-9)


def test_lqr_catches_the_aaaaa_plan_and_holds_it_up(aaaaa):
    """AAAAA: from the plan's actual end state (Drake re-simulation), the switch to LQR keeps
    the COM within 0.1 rad of upright for the full 10 s, within the torque limit."""
    plant, plan = aaaaa
    systems = build_plan_tracking(plan=plan, mode="joint", balance=True)
    run = simulate_plan_tracking(systems, plan.duration + 10.0)
    s = run.summary([2.0] * 5, plan.duration)
    assert s["upright_hold_s"] == pytest.approx(10.0, abs=0.02)
    assert s["final_com_angle_error"] < 1e-3
    # The chain ends straight and at rest.
    n = plant.num_positions()
    err = balance.wrapped_error(run.x[-1], balance.upright_state(plant), n)
    assert np.max(np.abs(err)) < 1e-3


def test_lqr_catch_fails_for_paaaa_from_its_plan_end(paaaa):
    """PAAAA reaches the goal with the COM moving at ~2.5 rad/s and the chain bent: 2 N m of
    LQR cannot catch it (reported, not hidden); near upright the same LQR does hold it."""
    plant, plan, ref = paaaa
    systems = build_plan_tracking(plan=plan, mode="joint", balance=True, reference=ref)
    s = simulate_plan_tracking(systems, plan.duration + 3.0).summary([2.0] * 4, plan.duration)
    assert s["upright_hold_s"] < 1.0
    near = balance.upright_state(plant)
    near[:3] += [0.05, 0.05, -0.05]
    t, x, u = simulate_balance("PAAAA", near, 5.0)
    err = balance.com_angle_error(plant, x)
    assert balance.hold_time(t, err) == pytest.approx(5.0, abs=0.02)
    assert err[-1] < 1e-4 and np.max(np.abs(u)) <= 2.0


def test_com_angular_rate_matches_the_plant():
    from tspfl_drake.planning.kernel.core import PlanarChainKernel
    from tspfl_drake.planning.swingup import com_angular_rate
    from tspfl_drake.task_space import ComAngleLength

    plant = robots.make_pendulum_plant("PAPAA")
    kern = PlanarChainKernel.from_plant(plant)
    rng = np.random.default_rng(7)
    q, v = rng.uniform(-2, 2, (20, 5)), rng.uniform(-3, 3, (20, 5))
    rate = com_angular_rate(kern, q, v)
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    for i in range(20):
        plant.SetPositionsAndVelocities(ctx, np.r_[q[i], v[i]])
        _, J, _ = task.Eval(plant, ctx)
        assert rate[i] == pytest.approx((J @ v[i])[0], abs=1e-9)


def test_catch_preset_plan_is_held_up_by_lqr():
    """PAAAA with the "catch" preset (goal inside the LQR's region of attraction): the plan
    passes Drake's re-simulation, ends with LQR cost-to-go <= 12, and TS-PFL tracking followed
    by the LQR keeps the COM within 0.1 rad of upright for 10 s within the 2 N m limit."""
    plant = robots.make_pendulum_plant("PAAAA")
    cfg = PlannerConfig.preset("catch", pattern="PAAAA", seed=0)
    res = plan_swingup(plant, cfg)
    plan = plan_from_search(plant, res, meta=dict(seed=0))
    rs = resimulate(plant, plan)
    assert rs.passed
    lqr = balance.upright_lqr(plant)
    e = balance.wrapped_error(rs.x[-1], lqr.x_star, 5)
    assert e @ lqr.S @ e <= 12.0 + 1e-6
    systems = build_plan_tracking(plan=plan, mode="task", balance=True)
    run = simulate_plan_tracking(systems, plan.duration + 10.0)
    s = run.summary([2.0] * 4, plan.duration)
    assert s["upright_hold_s"] == pytest.approx(10.0, abs=0.02)
    assert s["final_com_angle_error"] < 1e-3


def test_tvlqr_tracks_the_papaa_plan_through_model_error():
    """PAPAA (two passive joints): with 5 % heavier links the task-space tracker ends far from
    upright (measured 2.1 rad), while the time-varying LQR along the plan, designed on the
    nominal model, ends within 0.05 rad; the design's gains are finite along the horizon."""
    from tspfl_drake.control import plan_tvlqr

    plant, plan = _plan("PAPAA")
    ref = plan_reference(plant, plan)
    design = plan_tvlqr(plant, ref)
    assert design.result.K.start_time() == pytest.approx(0.0)
    assert design.result.K.end_time() == pytest.approx(plan.duration)
    assert all(np.all(np.isfinite(design.gain(t))) for t in np.linspace(0, plan.duration, 50))
    ends = {}
    for mode in ("task", "tvlqr"):
        extra = dict(tvlqr=design) if mode == "tvlqr" else {}
        r = evaluate(plan, mode, mass_scale=1.05, reference=ref, **extra)
        ends[mode] = r["com_angle_error_at_plan_end"]
    assert ends["tvlqr"] < 0.05, ends
    assert ends["task"] > 0.5, ends


def test_tvlqr_bad_input():
    from tspfl_drake.control import TvlqrController, plan_tvlqr
    from tspfl_drake.errors import NoActuatorsError, NonFiniteStateError

    plant, plan = _plan("AAAAA")
    ref = plan_reference(plant, plan)
    with pytest.raises(ValueError, match="r_weight"):
        plan_tvlqr(plant, ref, r_weight=0.0)
    with pytest.raises(ValueError, match="final_cost"):
        plan_tvlqr(plant, ref, final_cost="nope")
    with pytest.raises(NoActuatorsError):
        plan_tvlqr(robots.make_pendulum_plant("PP"), ref)
    ctrl = TvlqrController(plan_tvlqr(plant, ref, final_cost="running"))
    ctx = ctrl.CreateDefaultContext()
    x = np.zeros(10)
    x[3] = np.nan
    ctrl.get_input_port().FixValue(ctx, x)
    with pytest.raises(NonFiniteStateError, match="indices \\[3\\]"):
        ctrl.get_output_port().Eval(ctx)


def test_tvlqr_final_cost_floor_lets_papap_design():
    """PAPAP's upright cost-to-go S spans 0.019 to 6.5e6: Drake's square-root Riccati refuses
    it as not strictly positive definite. The floor raises only eigenvalues below 1e-7 of the
    largest, leaves better-conditioned S (PAPAA) untouched, and the design then runs."""
    from pydrake.trajectories import PiecewisePolynomial

    from tspfl_drake.control import design_tvlqr
    from tspfl_drake.control.tvlqr import QF_EIGENVALUE_FLOOR, _floored

    S = np.diag([1e-12, 0.5, 1.0])
    F = _floored(S)
    np.testing.assert_allclose(np.linalg.eigvalsh(F), [QF_EIGENVALUE_FLOOR, 0.5, 1.0])
    good = balance.upright_lqr(robots.make_pendulum_plant("PAPAA")).S
    good = 0.5 * (good + good.T)
    assert _floored(good) is good
    plant = robots.make_pendulum_plant("PAPAP")
    lqr = balance.upright_lqr(plant)
    w = np.linalg.eigvalsh(0.5 * (lqr.S + lqr.S.T))
    assert w[0] > 0 and w[0] / w[-1] < QF_EIGENVALUE_FLOOR  # PD, but below Drake's tolerance
    x0 = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([lqr.x_star] * 2))
    u0 = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.zeros((2, 2)))
    design = design_tvlqr(plant, x0, u0)
    # At the upright the finite-horizon gain approaches the infinite-horizon LQR's.
    assert np.allclose(design.gain(0.0), lqr.K, rtol=0.05, atol=0.05 * np.abs(lqr.K).max())
