"""The time-varying LQR along a plan (tspfl_drake.control.tvlqr): bad input, the final-cost
floor that lets passive chains design, the Riccati integrators, and tracking through model error."""

import numpy as np
import pytest
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake import robots
from tspfl_drake.control import TvlqrController, balance, design_tvlqr, plan_tvlqr
from tspfl_drake.control.tvlqr import QF_EIGENVALUE_FLOOR, _check_finite, _floored
from tspfl_drake.errors import NoActuatorsError, NonFiniteStateError, TvlqrDesignError
from tspfl_drake.execution import evaluate
from tspfl_drake.planning import plan_reference


def test_tvlqr_bad_input(saved_plan):
    plan = saved_plan("swingup_AAAAA")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    ref = plan_reference(plant, plan)
    with pytest.raises(ValueError, match="r_weight"):
        plan_tvlqr(plant, ref, r_weight=0.0)
    with pytest.raises(ValueError, match="final_cost"):
        plan_tvlqr(plant, ref, final_cost="nope")
    with pytest.raises(NoActuatorsError):
        plan_tvlqr(robots.make_pendulum_plant("PP"), ref)
    # Drake's implicit integrators fail an internal check in this design, raised as SystemExit
    # (measured on the PAPAA bridge); the fixed-step ones ignore the accuracy: refused before
    # Drake runs.
    for scheme in ("radau3", "implicit_euler", "runge_kutta2", "rk5"):
        with pytest.raises(ValueError, match="riccati_scheme must be one of runge_kutta5"):
            plan_tvlqr(plant, ref, riccati_scheme=scheme)
    with pytest.raises(ValueError, match="riccati_form must be one of square_root, plain"):
        plan_tvlqr(plant, ref, riccati_form="sqrt")
    ctrl = TvlqrController(plan_tvlqr(plant, ref, final_cost="running"))
    ctx = ctrl.CreateDefaultContext()
    x = np.zeros(10)
    x[3] = np.nan
    ctrl.get_input_port().FixValue(ctx, x)
    with pytest.raises(NonFiniteStateError, match="indices \\[3\\]"):
        ctrl.get_output_port().Eval(ctx)


def test_rk5_riccati_gains_are_rk3_gains(saved_plan):
    """The default Riccati integrator (RK5, fewer steps and so fewer dense-output pieces for
    Drake to multiply) gives the gains RK3 gives, to within 1 % of the largest gain, along the
    PAPAA plan's first half second, and so does the plain form of the Riccati equation
    (benchmarks/bench_tvlqr.py measures whole designs, Bogacki-Shampine 3's too)."""
    plan = saved_plan("swingup_PAPAA_tvlqr")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    ref = plan_reference(plant, plan)
    x0, u0 = ref.state_trajectory(plant), ref.u_trajectory()
    x0 = x0.slice(0, x0.get_segment_index(0.5) + 1)
    u0 = u0.slice(0, u0.get_segment_index(x0.end_time()) + 1)
    assert u0.end_time() < 1.0  # both sliced
    rk3 = design_tvlqr(plant, x0, u0, riccati_scheme="runge_kutta3")
    rk5 = design_tvlqr(plant, x0, u0)  # the default
    plain = design_tvlqr(plant, x0, u0, riccati_form="plain")
    t = np.linspace(rk3.t0, rk3.tf, 200)
    K3 = np.array([rk3.gain(float(ti)) for ti in t])
    for name, d in (("rk5", rk5), ("plain", plain)):
        K = np.array([d.gain(float(ti)) for ti in t])
        assert np.all(np.isfinite(K)) and np.max(np.abs(K3)) > 1.0, name
        assert np.max(np.abs(K - K3)) <= 0.01 * np.max(np.abs(K3)), name
    # Fewer steps: fewer pieces in the dense output (the design's cost).
    assert rk5.result.S.get_number_of_segments() < rk3.result.S.get_number_of_segments()


def test_a_non_finite_gain_is_refused_where_it_is():
    """The check every design's K(t) passes (a controller with a NaN gain would command NaN
    torques): matrix-valued, it names the instants (breaks, then piece midpoints) at which an
    entry is not finite; the piece held on [2, 3) holds at its end too."""
    K = np.ones((2, 3))
    bad = K.copy()
    bad[1, 2] = np.nan
    gain = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0, 2.0, 3.0], [K, K, bad, K])
    with pytest.raises(TvlqrDesignError, match=r"gain K is not finite at t = \[2.0, 3.0, 2.5\]"):
        _check_finite(("gain K", gain))
    _check_finite(("gain K", PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], [K, K])))


def test_tvlqr_final_cost_floor_lets_papap_design():
    """PAPAP's upright cost-to-go S is so ill-conditioned that Drake's square-root Riccati
    refuses it as not strictly positive definite. The floor raises only eigenvalues below 1e-7
    of the largest, leaves better-conditioned S (PAPAA) untouched, and the design then runs."""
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


@pytest.mark.slow
def test_tvlqr_tracks_the_papaa_plan_through_model_error(saved_plan):
    """PAPAA (two passive joints): with 5 % heavier links the task-space tracker ends far from
    upright, while the time-varying LQR along the plan, designed on the nominal model, ends
    within 0.05 rad; the design's gains are finite along the horizon."""
    plan = saved_plan("swingup_PAPAA")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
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
