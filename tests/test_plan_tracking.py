"""Plan tracking (tspfl_drake.execution.plan_tracking): the dense reference, every execution
mode against Drake's open-loop replay, saturation, model error, noise, robustness."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.errors import PlanModelMismatchError
from tspfl_drake.execution import (
    StateNoise,
    build_plan_tracking,
    evaluate,
    scaled_masses,
    simulate_plan_tracking,
)
from tspfl_drake.execution.plan_tracking import GAINS_WEIGHTS
from tspfl_drake.planning import PlannerConfig, plan_reference, resimulate, swingup_meta


@pytest.fixture(scope="module")
def paaaa(saved_plan):
    """The PAAAA plan of diagrams/swingup_PAAAA_joint.yaml (tuned preset, saved)."""
    plan = saved_plan("swingup_PAAAA_joint")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    return plant, plan, plan_reference(plant, plan)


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


@pytest.mark.parametrize("mode", ["open_loop", "joint", "task", "tvlqr", "gains"])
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


def test_body_masses_scaled_in_the_context_are_the_scaled_pendulum():
    """scale_body_masses (Drake's body parameters in a context, for any plant) gives the nominal
    pendulum the mass matrix, bias and gravity terms of the pendulum built with scaled links."""
    from tspfl_drake.execution.plan_tracking import scale_body_masses

    spec = robots.paper_pendulum("PAPAA")
    nominal, heavy = (robots.make_pendulum_plant(s) for s in (spec, scaled_masses(spec, 1.1)))
    cn, ch = nominal.CreateDefaultContext(), heavy.CreateDefaultContext()
    scale_body_masses(nominal, cn, 1.1)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v = rng.uniform(-2, 2, 5), rng.uniform(-3, 3, 5)
        for p, c in ((nominal, cn), (heavy, ch)):
            p.SetPositions(c, q)
            p.SetVelocities(c, v)
        for f in ("CalcMassMatrix", "CalcBiasTerm", "CalcGravityGeneralizedForces"):
            a, b = getattr(nominal, f)(cn), getattr(heavy, f)(ch)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)), err_msg=f)
    for bad in (0.0, -1.0, float("nan"), "heavy"):
        with pytest.raises(ValueError, match="mass_scale"):
            scale_body_masses(nominal, cn, bad)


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


def test_the_logs_end_at_the_runs_end_off_the_sample_grid(paaaa):
    """A plan's duration is a float sum, off the logs' sample grid: the logs still end with
    the state at the end of the run (not up to a period early), and it is the open-loop
    replay's end state (open loop on the nominal model)."""
    plant, plan, ref = paaaa
    systems = build_plan_tracking(plan=plan, mode="open_loop", reference=ref)
    duration = plan.duration - 0.0037  # between two samples
    run = simulate_plan_tracking(systems, duration)
    assert run.t[-1] == pytest.approx(duration, abs=1e-12)
    assert run.t[-2] < run.t[-1] and len(run.y) == len(run.t) == len(run.u)
    end = simulate_plan_tracking(systems, plan.duration)
    assert end.t[-1] == pytest.approx(plan.duration, abs=1e-12)
    rs = resimulate(plant, plan)
    assert np.max(np.abs(end.x[-1] - rs.x[-1])) < 1e-4


@pytest.mark.parametrize("duration", [-1.0, 0.0, float("nan"), float("inf"), "1"])
def test_a_bad_duration_is_a_value_error_not_a_system_exit(paaaa, duration):
    plant, plan, ref = paaaa
    systems = build_plan_tracking(plan=plan, mode="open_loop", reference=ref)
    with pytest.raises(ValueError, match="duration must be a positive number of seconds"):
        simulate_plan_tracking(systems, duration)


def _knot_deviation(run, plan) -> float:
    idx = [int(np.argmin(np.abs(run.t - tk))) for tk in plan.t]
    n = plan.x.shape[1] // 2
    return float(np.max(np.abs(run.x[idx, :n] - plan.x[:, :n])))


#: The gains mode's final weight (build_plan_tracking's default design).
FINAL = GAINS_WEIGHTS[2]


@pytest.mark.parametrize("name", ["swingup_PAPAP", "swingup_PAPAA"])
def test_the_gains_mode_holds_a_chaotic_plan_through_5_percent_mass_error(saved_plan, name):
    """The plan's own sampled TVLQR (every 0.03 s, designed in milliseconds) keeps PAPAP's and
    PAPAA's plans within 0.1 rad of every knot with links 5 % heavier, and the COM ends in
    the goal; open loop the same plans end tens of radians away."""
    plan = saved_plan(name)
    gains = build_plan_tracking(plan=plan, mode="gains", mass_scale=1.05)
    assert 0 < gains.gains_design_s < 5.0
    run = simulate_plan_tracking(gains, plan.duration)
    s = run.summary([2.0] * 2 if name.endswith("PAPAP") else [2.0] * 3, plan.duration)
    assert _knot_deviation(run, plan) < 0.1
    assert s["com_angle_error_at_plan_end"] < 0.1 and s["max_demand_ratio"] < 1.25
    open_loop = simulate_plan_tracking(
        build_plan_tracking(plan=plan, mode="open_loop", mass_scale=1.05), plan.duration
    )
    assert _knot_deviation(open_loop, plan) > 1.0


def test_the_sampled_controller_applies_the_discrete_design_exactly(saved_plan):
    """From every sample time t_j on, the demanded torque is u_j − K_j (x(t_j) − x_j) of the
    design for the state the plant had at t_j (to 1e-9), held until the next sample. (A log
    sample at t_j itself is published before the update at t_j, so it shows the torque of
    the sample before.)"""
    from tspfl_drake.dynamics import PlanarChainKernel
    from tspfl_drake.planning.gains import design_plan_gains

    plan = saved_plan("swingup_PAPAA")
    systems = build_plan_tracking(plan=plan, mode="gains", mass_scale=1.05, publish_period=0.01)
    run = simulate_plan_tracking(systems, 1.5)
    g = design_plan_gains(
        PlanarChainKernel.from_plant(plan.make_plant()), plan, final_weight=FINAL, period=0.03
    )
    assert len(g.u) == 5 * len(plan.u) and g.t[-1] == pytest.approx(plan.duration)
    for j in range(0, 49):  # the first 1.47 s of the plan's 6.9
        i = int(np.argmin(np.abs(run.t - g.t[j])))
        assert abs(run.t[i] - g.t[j]) < 1e-9
        want = g.u[j] - g.K[j] @ (run.x[i] - g.x_nom[j])
        for held in (1, 2):  # t_j + 0.01 and 0.02 (at t_(j+1) the rounding of the two clocks
            # decides which comes first, the log or the next update)
            np.testing.assert_allclose(run.u_demanded[i + held], want, atol=1e-9)
    # The feedback is at work: with 5 % heavier links the torque is not the plan's.
    assert np.abs(run.u_demanded[1:148] - np.repeat(g.u[:49], 3, axis=0)).max() > 1e-3


def test_the_gains_mode_refuses_what_it_cannot_follow(saved_plan):
    from tspfl_drake.control.sampled_lqr import SampledTvlqrController
    from tspfl_drake.errors import NonFiniteStateError

    bridged = saved_plan("papap_seed12_bridge")
    with pytest.raises(ValueError, match="mode 'gains' needs a plan with a knot at every torque"):
        build_plan_tracking(plan=bridged, mode="gains")
    plan = saved_plan("swingup_AAAAA")
    with pytest.raises(ValueError, match="period 0.04 s does not divide"):
        build_plan_tracking(plan=plan, mode="gains", gains_period=0.04)
    t, x, u, K = np.arange(4) * 0.1, np.zeros((4, 4)), np.zeros((3, 1)), np.zeros((3, 1, 4))
    with pytest.raises(ValueError, match="needs t"):
        SampledTvlqrController(t, x, u[:2], K)
    with pytest.raises(ValueError, match="one period apart"):
        SampledTvlqrController(np.array([0.0, 0.1, 0.3, 0.4]), x, u, K)
    with pytest.raises(ValueError, match="non-finite"):
        SampledTvlqrController(t, x, u, K * np.nan)
    systems = build_plan_tracking(plan=plan, mode="gains")
    bad = plan.x[0].copy()
    bad[3] = np.nan
    with pytest.raises(NonFiniteStateError, match="x0 has non-finite entries at indices \\[3\\]"):
        simulate_plan_tracking(systems, 0.1, x0=bad)
    with pytest.raises(ValueError, match="x0 must be a state"):
        simulate_plan_tracking(systems, 0.1, x0=bad[:4])


def test_the_sampled_controller_starts_corrected_and_holds_its_last_torque(saved_plan):
    """From a start 0.05 rad off the plan the first torque is u_0 − K_0 δx (the initialization
    update, not the discrete state's default u_0); after the plan's end, with no balance
    controller, the last sample's torque is held."""
    from tspfl_drake.dynamics import PlanarChainKernel
    from tspfl_drake.planning.gains import design_plan_gains

    plan = saved_plan("swingup_AAAAA")
    g = design_plan_gains(
        PlanarChainKernel.from_plant(plan.make_plant()), plan, final_weight=FINAL, period=0.03
    )
    systems = build_plan_tracking(plan=plan, mode="gains")
    assert systems.gains_period == 0.03
    x0 = plan.x[0].copy()
    x0[0] += 0.05
    run = simulate_plan_tracking(systems, plan.duration + 0.1, x0=x0)
    np.testing.assert_allclose(run.u_demanded[0], g.u[0] - g.K[0] @ (x0 - g.x_nom[0]), atol=1e-9)
    assert np.abs(run.u_demanded[0] - g.u[0]).max() > 1e-3
    after = run.t > plan.duration + 0.02
    assert after.sum() >= 5 and np.ptp(run.u_demanded[after], axis=0).max() == 0.0


def test_the_gains_mode_designs_with_the_weights_it_is_given(saved_plan):
    """gains_weights reach the design: with final_weight 1e4 the first torque from a start off
    the plan is that design's u_0 − K_0 δx, not the default's (1000); a bad weight is named."""
    from tspfl_drake.dynamics import PlanarChainKernel
    from tspfl_drake.planning.gains import design_plan_gains

    plan = saved_plan("swingup_AAAAA")
    kernel = PlanarChainKernel.from_plant(plan.make_plant())
    heavy = design_plan_gains(kernel, plan, final_weight=1e4, period=0.03)
    plain = design_plan_gains(kernel, plan, final_weight=1000.0, period=0.03)
    x0 = plan.x[0].copy()
    x0[0] += 0.05
    systems = build_plan_tracking(plan=plan, mode="gains", gains_weights=(1.0, 1.0, 1e4))
    assert systems.gains_weights == (1.0, 1.0, 1e4) and systems.gains.K.shape == heavy.K.shape
    run = simulate_plan_tracking(systems, 0.05, x0=x0)
    want = heavy.u[0] - heavy.K[0] @ (x0 - heavy.x_nom[0])
    np.testing.assert_allclose(run.u_demanded[0], want, atol=1e-9)
    default = simulate_plan_tracking(build_plan_tracking(plan=plan, mode="gains"), 0.05, x0=x0)
    np.testing.assert_allclose(
        default.u_demanded[0], plain.u[0] - plain.K[0] @ (x0 - plain.x_nom[0]), atol=1e-9
    )
    assert np.abs(want - (plain.u[0] - plain.K[0] @ (x0 - plain.x_nom[0]))).max() > 1e-6
    with pytest.raises(ValueError, match="final_weight"):
        build_plan_tracking(plan=plan, mode="gains", gains_weights=(1.0, 1.0, -1.0))
    with pytest.raises(ValueError, match="gains_weights must be"):
        build_plan_tracking(plan=plan, mode="gains", gains_weights=(1.0, 1.0))
