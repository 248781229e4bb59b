"""The time-varying LQR along a plan (tspfl_drake.control.tvlqr): bad input, the final-cost
floor that lets passive chains design, the Riccati integrators, and tracking through model error."""

from dataclasses import replace

import numpy as np
import pytest
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake import robots
from tspfl_drake.control import TvlqrController, balance, design_tvlqr, plan_tvlqr
from tspfl_drake.control.tvlqr import (
    QF_EIGENVALUE_FLOOR,
    SAMPLE_PERIOD,
    SAMPLE_SUBSTEPS,
    _check_finite,
    _floored,
    _period_means,
    riccati_recursion,
    sampled_transitions,
)
from tspfl_drake.dynamics import PlanarChainKernel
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


def sliced_nominal(plan, seconds: float):
    """(plant, x0, u0): the plan's nominal (its Drake replay and held torques) over its first
    ``seconds``."""
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    ref = plan_reference(plant, plan)
    x0, u0 = ref.state_trajectory(plant), ref.u_trajectory()
    x0 = x0.slice(0, x0.get_segment_index(seconds) + 1)
    u0 = u0.slice(0, u0.get_segment_index(x0.end_time()) + 1)
    return plant, x0, u0


def test_rk5_riccati_gains_are_rk3_gains(saved_plan):
    """The default Riccati integrator (RK5, fewer steps and so fewer dense-output pieces for
    Drake to multiply) gives the gains RK3 gives, to within 1 % of the largest gain, along the
    PAPAA plan's first half second, and so does the plain form of the Riccati equation
    (benchmarks/bench_tvlqr.py measures whole designs, Bogacki-Shampine 3's too)."""
    plant, x0, u0 = sliced_nominal(saved_plan("swingup_PAPAA_tvlqr"), 0.5)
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


# -- the sampled design ---------------------------------------------------------------------


def test_riccati_recursion_converges_to_drakes_discrete_riccati_solution():
    """Time-invariant A, B over a long horizon: the recursion's S_0 and K_0 are Drake's
    DiscreteAlgebraicRiccatiEquation solution and DiscreteTimeLinearQuadraticRegulator gain."""
    from pydrake.math import DiscreteAlgebraicRiccatiEquation
    from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator

    rng = np.random.default_rng(0)
    A = np.eye(4) + 0.05 * rng.normal(size=(4, 4))
    B = 0.1 * rng.normal(size=(4, 2))
    Q, R = np.diag([3.0, 2.0, 1.0, 0.5]), np.diag([1.0, 2.0])
    N = 3000
    K, S, k0 = riccati_recursion(
        np.repeat(A[None], N, 0), np.repeat(B[None], N, 0), Q, R, np.eye(4)
    )
    S_drake = DiscreteAlgebraicRiccatiEquation(A, B, Q, R)
    K_drake, _ = DiscreteTimeLinearQuadraticRegulator(A, B, Q, R)
    np.testing.assert_allclose(S[0], S_drake, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(K[0], K_drake, rtol=1e-9, atol=1e-9)
    assert K.shape == (N, 2, 4) and S.shape == (N + 1, 4, 4)
    np.testing.assert_array_equal(k0, 0.0)  # no defects, no affine term


def test_riccati_recursion_affine_term_is_the_augmented_systems_gain():
    """With defects c_k, the affine term k0 is the last column of the gain of the augmented,
    defect-free system [δx; 1] (A_aug = [[A, c], [0, 1]]), and K the others."""
    rng = np.random.default_rng(1)
    N, nx, nu = 40, 4, 2
    A = np.eye(nx) + 0.1 * rng.normal(size=(N, nx, nx))
    B = 0.2 * rng.normal(size=(N, nx, nu))
    c = 0.05 * rng.normal(size=(N, nx))
    Q, R, Qf = np.eye(nx), 0.5 * np.eye(nu), 10 * np.eye(nx)
    K, S, k0 = riccati_recursion(A, B, Q, R, Qf, c=c)
    Aa = np.zeros((N, nx + 1, nx + 1))
    Aa[:, :nx, :nx], Aa[:, :nx, nx], Aa[:, nx, nx] = A, c, 1.0
    Ba = np.concatenate([B, np.zeros((N, 1, nu))], axis=1)
    pad = np.zeros((nx + 1, nx + 1))
    Qa, Qfa = pad.copy(), pad.copy()
    Qa[:nx, :nx], Qfa[:nx, :nx] = Q, Qf
    Ka, Sa, _ = riccati_recursion(Aa, Ba, Qa, R, Qfa)
    np.testing.assert_allclose(K, Ka[:, :, :nx], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(k0, Ka[:, :, nx], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(S, Sa[:, :nx, :nx], rtol=1e-10, atol=1e-12)


def test_sampled_transitions_are_drakes_flow_and_its_jacobian(saved_plan):
    """The kernel's flow over one period from states along a plan, under the held torque, is
    Drake's Simulator's on the plant (accuracy 1e-12), and its Jacobians are central
    differences of Drake's flow."""
    from pydrake.systems.analysis import Simulator

    plan = saved_plan("swingup_PAPAA_tvlqr")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    kernel = PlanarChainKernel.from_plant(plant)
    X, U, h = plan.x[[3, 10, 20]], plan.u[[3, 10, 20]], SAMPLE_PERIOD
    Phi, A, B = sampled_transitions(kernel, X, U, h, SAMPLE_SUBSTEPS)
    ctx = plant.CreateDefaultContext()
    sim = Simulator(plant, ctx)
    sim.get_mutable_integrator().set_target_accuracy(1e-12)

    def flow(x, u):
        ctx.SetTime(0.0)
        ctx.SetContinuousState(x)
        plant.get_actuation_input_port().FixValue(ctx, u)
        sim.Initialize()
        sim.AdvanceTo(h)
        return ctx.get_continuous_state_vector().CopyToVector()

    eps = 1e-5
    for k in range(len(X)):
        np.testing.assert_allclose(Phi[k], flow(X[k], U[k]), rtol=0, atol=1e-9)
        A_drake = np.column_stack(
            [
                (flow(X[k] + eps * e, U[k]) - flow(X[k] - eps * e, U[k])) / (2 * eps)
                for e in np.eye(X.shape[1])
            ]  # fmt: skip
        )
        B_drake = np.column_stack(
            [
                (flow(X[k], U[k] - eps * e) - flow(X[k], U[k] + eps * e)) / (-2 * eps)
                for e in np.eye(U.shape[1])
            ]  # fmt: skip
        )
        np.testing.assert_allclose(A[k], A_drake, rtol=0, atol=1e-6 * np.abs(A_drake).max())
        np.testing.assert_allclose(B[k], B_drake, rtol=0, atol=1e-6 * np.abs(B_drake).max())


def test_sampled_gains_converge_to_the_continuous_design(saved_plan):
    """Along the PAPAA plan's first second, the sampled design's gains approach the continuous
    (Riccati) design's as the period shrinks."""
    plant, x0, u0 = sliced_nominal(saved_plan("swingup_PAPAA_tvlqr"), 1.0)
    exact = design_tvlqr(plant, x0, u0)
    t = np.linspace(exact.t0, exact.tf - 0.05, 150)
    K = np.array([exact.gain(float(ti)) for ti in t])
    errors = []
    for period in (0.02, 0.01, 0.005):
        d = design_tvlqr(plant, x0, u0, method="sampled", period=period)
        assert (d.method, d.period) == ("sampled", period)
        Ks = np.array([d.gain(float(ti)) for ti in t])
        errors.append(np.median(np.abs(Ks - K).max(axis=(1, 2)) / np.abs(K).max(axis=(1, 2))))
    # First order in the period: the median error about halves with it (0.39, 0.21, 0.12).
    assert errors[0] > 1.5 * errors[1] > 2.25 * errors[2], errors
    assert errors[2] < 0.15, errors


def test_sampled_design_tracks_the_papaa_plan_through_model_error(saved_plan):
    plan = saved_plan("swingup_PAPAA_tvlqr")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    ref = plan_reference(plant, plan)
    design = plan_tvlqr(plant, ref, method="sampled")
    assert design.wall_s < 5.0  # one kernel call and a recursion, not a Riccati integration
    for scale in (0.9, 1.1):
        r = evaluate(plan, "tvlqr", reference=ref, tvlqr=design, mass_scale=scale)
        assert r["final_com_angle_error"] < 0.1, (scale, r["final_com_angle_error"])


def test_sampled_design_bad_input(saved_plan):
    plan = saved_plan("swingup_AAAAA")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    ref = plan_reference(plant, plan)
    with pytest.raises(ValueError, match="method must be one of riccati, sampled"):
        plan_tvlqr(plant, ref, method="discrete")
    for period in (0.0, -0.01, float("nan"), "0.01"):
        with pytest.raises(ValueError, match="period must be a positive number"):
            plan_tvlqr(plant, ref, method="sampled", period=period)
    # A nominal through a joint limit designs (the continuous plant does not enforce limits,
    # and neither does the design), with the gains of the same nominal by the Riccati design.
    hi = plant.GetPositionUpperLimits()
    x = np.zeros(10)
    x[1] = hi[1] - 1e-9
    x[6] = 5.0  # moving out through the limit
    x0 = PiecewisePolynomial.FirstOrderHold([0.0, 0.1], np.column_stack([x, x]))
    u0 = PiecewisePolynomial.ZeroOrderHold([0.0, 0.1], np.zeros((5, 2)))
    sampled = design_tvlqr(plant, x0, u0, method="sampled")
    assert np.isfinite(sampled.gain(0.0)).all() and np.abs(sampled.gain(0.0)).max() > 0


def test_period_means_are_exact_across_the_torques_own_breaks():
    held = PiecewisePolynomial.ZeroOrderHold([0, 1, 2], np.array([[1.0, 3.0, 99.0]]))
    ramp = PiecewisePolynomial.FirstOrderHold([0, 1, 2], np.array([[0.0, 1.0, 0.0]]))
    t = np.array([0.0, 0.5, 1.5, 2.0])
    np.testing.assert_allclose(_period_means(held, t).ravel(), [1.0, 2.0, 3.0], atol=1e-14)
    np.testing.assert_allclose(_period_means(ramp, t).ravel(), [0.25, 0.75, 0.25], atol=1e-14)


def _track(spec, design, x_start, duration):
    """A plant of ``spec`` + TvlqrController from x_start; the largest |x - x0(t)| over the
    run."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    builder = DiagramBuilder()
    p = builder.AddSystem(robots.make_pendulum_plant(spec))
    ctrl = builder.AddSystem(TvlqrController(design))
    builder.Connect(p.get_state_output_port(), ctrl.get_input_port())
    builder.Connect(ctrl.get_output_port(), p.get_actuation_input_port())
    log = LogVectorOutput(p.get_state_output_port(), builder, 0.01)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    p.SetPositionsAndVelocities(p.GetMyMutableContextFromRoot(ctx), x_start)
    sim.get_mutable_integrator().set_target_accuracy(1e-8)
    sim.AdvanceTo(duration)
    data = log.FindLog(ctx)
    x0 = design.result.x0.vector_values(data.sample_times()).T
    return float(np.abs(data.data().T - x0).max())


def test_sampled_affine_term_pulls_a_nominal_that_is_no_flow_back(saved_plan):
    """A nominal whose torques are 20 % short of those that make it a trajectory: the sampled
    design's affine term (from the defect over each period) keeps the plant near it; the same
    gains without it, or with it negated, let it drift further. Beyond tf the design holds
    the last gain with S = Qf and no affine term."""
    plan = saved_plan("swingup_AAAAA")
    plant, x0, u0 = sliced_nominal(plan, 1.0)
    short = PiecewisePolynomial.ZeroOrderHold(
        np.asarray(u0.get_segment_times()),
        0.8 * u0.vector_values(np.asarray(u0.get_segment_times())),
    )
    design = design_tvlqr(plant, x0, short, method="sampled")
    r = design.result
    assert np.abs(r.k0.vector_values(np.linspace(0, design.tf - 0.01, 20))).max() > 0.1
    for t in (design.tf, design.tf + 0.5 * design.period):
        np.testing.assert_array_equal(r.k0.value(t), 0.0)
        np.testing.assert_array_equal(r.S.value(t), design.Qf)
    errors = {}
    for sign in (1.0, 0.0, -1.0):
        k0 = PiecewisePolynomial.ZeroOrderHold(
            np.asarray(r.k0.get_segment_times()),
            sign * r.k0.vector_values(np.asarray(r.k0.get_segment_times())),
        )
        d = replace(design, result=replace(r, k0=k0))
        errors[sign] = _track(plan.pendulum_spec(), d, x0.value(0.0).ravel(), design.tf)
    # Measured: 0.24 rad with it, 0.33 without, 0.46 negated.
    assert errors[1.0] < 0.8 * errors[0.0] < 0.8**2 * errors[-1.0], errors
