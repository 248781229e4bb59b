"""The extended Kalman filter (tspfl_drake/control/estimation.py): exact without noise, better
than the raw measurement with it, seeded, a restart where the model's flow fails, and bad
input."""

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, RotationalInertia, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Saturation, Sine

from tspfl_drake import robots
from tspfl_drake.control import estimation
from tspfl_drake.control.balance import BalanceController, com_angle_error, upright_lqr
from tspfl_drake.control.estimation import EstimatorSettings, ExtendedKalmanFilter
from tspfl_drake.errors import NonFiniteStateError, NotPlanarChainError, TvlqrDesignError
from tspfl_drake.execution.sensing import StateNoise, add_measured_state

SPEC = robots.paper_pendulum("PAPAA")
#: Released from a bent pose, it swings past the joint limits the continuous plant ignores.
START = np.r_[0.3, -0.4, 0.5, 0.2, -0.3, 0.0, 1.0, 0.0, -1.0, 0.0]
NOISE = StateNoise()  # the robustness cases'


def _open_loop(noise, settings, duration=3.0, seed=0, start=START, tamper=None, varying=True):
    """The plant under a torque varying at 0.5-0.8 Hz (or a constant one), measured (with
    ``noise``) through the filter (``tamper(ekf)`` may change it before the simulation).
    Returns the true state and the estimate, logged at the filter's corrections (a log at an
    instant sees the estimate before that instant's correction, moved along the model's flow
    from the last one), and the filter's restart count."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(robots.make_pendulum_plant(SPEC))
    model = robots.make_pendulum_plant(SPEC)
    estimate, ekf = add_measured_state(builder, plant, model, noise, settings)
    if varying:
        u = builder.AddSystem(Sine([0.4, 0.5, 0.3], [3.0, 4.0, 5.0], [1.0, 2.0, 3.0]))
    else:
        u = builder.AddSystem(ConstantVectorSource([0.3, -0.2, 0.1]))
    builder.Connect(u.get_output_port(0), plant.get_actuation_input_port())
    builder.Connect(u.get_output_port(0), ekf.GetInputPort("actuation"))
    logs = [
        LogVectorOutput(port, builder, settings.period)
        for port in (plant.get_state_output_port(), estimate)
    ]
    if tamper is not None:
        tamper(ekf)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    diagram.SetRandomContext(ctx, RandomGenerator(seed))
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), start)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    sim.AdvanceTo(duration)
    x, xhat = (log.FindLog(ctx).data().T for log in logs)
    ekf_ctx = ekf.GetMyContextFromRoot(ctx)
    restarts = ekf.GetOutputPort("restarts").Eval(ekf_ctx)[0]
    if tamper is not None:  # the covariance at the end, for the test that tampered
        z = ekf_ctx.get_discrete_state(0).value()
        tamper.P = z[10 : 10 + 100].reshape(10, 10)
    return x, xhat, restarts


def test_without_noise_the_estimate_is_the_state():
    """The filter's model is the plant: from the first measurement on, its prediction is the
    plant's flow (the kernel's RK4 against Drake's error-controlled integration), also past
    the joint limits that the continuous plant does not enforce, under a constant and under a
    varying torque (the estimate moves with the model under the torque applied; measured
    1e-14)."""
    for varying in (False, True):
        x, xhat, restarts = _open_loop(None, EstimatorSettings(), varying=varying)
        assert np.abs(x[:, 1:5]).max() > 2.6  # past the model's ±2.6 rad limits
        assert restarts == 0
        assert np.abs(xhat - x).max() < 1e-7


def test_with_noise_the_estimate_beats_the_measurement():
    """With the robustness cases' noise (σ_q 1e-3 rad, σ_v 1e-2 rad/s at 200 Hz) the estimate's
    error is several times smaller than the noise (measured: 1.7e-4 rad and 5.8e-4 rad/s with
    accel_std 0.01; 2.5e-4 rad and 4.9e-3 rad/s with 1.0, which trusts the model less; the
    default 0.3: 2.4e-4 rad and 2.8e-3 rad/s). Seeded: the same seed, the same estimate."""
    noise = StateNoise()
    for accel, q_ratio, v_ratio in ((1.0, 2.5, 1.5), (0.01, 4.0, 8.0)):
        x, xhat, _ = _open_loop(noise, EstimatorSettings(accel_std=accel), seed=3, duration=1.5)
        err = (xhat - x)[40:]  # after the first 0.2 s
        q_err, v_err = err[:, :5].std(axis=0), err[:, 5:].std(axis=0)
        assert q_err.max() < noise.q_std / q_ratio, (accel, q_err)
        assert v_err.max() < noise.v_std / v_ratio, (accel, v_err)
    _, again, _ = _open_loop(noise, EstimatorSettings(accel_std=0.01), seed=3, duration=1.5)
    np.testing.assert_array_equal(again, xhat)
    _, other, _ = _open_loop(noise, EstimatorSettings(accel_std=0.01), seed=4, duration=1.5)
    assert np.abs(other - xhat).max() > 0


def test_a_flow_that_fails_restarts_the_filter_from_the_measurement(monkeypatch):
    """If the model's flow from the estimate is not finite, the filter starts again from the
    measurement (covariance V) and counts it; here the prediction fails once, at the third
    correction (t = 15 ms). If the flow from the measurement is not finite either, the
    simulation stops with TvlqrDesignError instead of handing the controllers a held state."""
    calls = {"n": 0}
    real = estimation.sampled_transitions

    def failing_once(*args):
        calls["n"] += 1
        if calls["n"] == 3:
            raise TvlqrDesignError("not finite")
        return real(*args)

    def keep(ekf):
        pass

    monkeypatch.setattr(estimation, "sampled_transitions", failing_once)
    noise = StateNoise()
    x, xhat, restarts = _open_loop(noise, EstimatorSettings(), duration=0.0151, tamper=keep)
    assert restarts == 1
    np.testing.assert_array_equal(keep.P, np.diag(np.r_[[1e-6] * 5, [1e-4] * 5]))
    calls["n"] = 0
    _, _, restarts = _open_loop(noise, EstimatorSettings(), duration=0.0201, tamper=keep)
    assert restarts == 1 and not np.allclose(keep.P, np.diag(np.diag(keep.P)))  # updated since

    def never(*args):
        raise TvlqrDesignError("not finite")

    monkeypatch.setattr(estimation, "sampled_transitions", never)
    with pytest.raises(TvlqrDesignError, match="from the measured state"):
        _open_loop(noise, EstimatorSettings(), duration=0.1)


def test_estimator_bad_input():
    model = robots.make_pendulum_plant(SPEC)
    for name, bad in (("period", 0.0), ("accel_std", -1.0), ("q_std", np.nan), ("v_std", True)):
        with pytest.raises(ValueError, match=f"EstimatorSettings.{name}"):
            ExtendedKalmanFilter(model, EstimatorSettings(**{name: bad}))
    tilted = MultibodyPlant(0.0)  # a joint about x: no planar chain in the kernel's sense
    body = tilted.AddRigidBody(
        "rod",
        SpatialInertia.MakeFromCentralInertia(1.0, [0, 0, -0.5], RotationalInertia(0.1, 0.1, 0.01)),
    )
    joint = tilted.AddJoint(
        RevoluteJoint("tilted", tilted.world_frame(), body.body_frame(), [1, 0, 0])
    )
    tilted.AddJointActuator("motor", joint, 2.0)
    tilted.Finalize()
    with pytest.raises(NotPlanarChainError):
        ExtendedKalmanFilter(tilted)
    builder = DiagramBuilder()  # a sensor that reads NaN
    ekf = builder.AddSystem(ExtendedKalmanFilter(model))
    bad_y = START.copy()
    bad_y[7] = np.nan
    for port, value in (("measured_state", bad_y), ("actuation", np.zeros(3))):
        src = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(src.get_output_port(), ekf.GetInputPort(port))
    with pytest.raises(NonFiniteStateError, match="measured state"):
        Simulator(builder.Build()).Initialize()


def _balance_under_noise(estimator, duration, noise=NOISE, start=None, errors=None):
    """PAPAP's upright LQR (2 N m, gains up to 1.7e3) from exactly upright (or ``start``),
    reading the robustness cases' noisy state raw or through the filter; the COM angle error
    over time (and, into ``errors``, the estimate's largest error at each 1 ms sample)."""
    spec = robots.paper_pendulum("PAPAP")
    builder = DiagramBuilder()
    plant = builder.AddSystem(robots.make_pendulum_plant(spec))
    model = robots.make_pendulum_plant(spec)
    lqr = upright_lqr(model)
    measured, ekf = add_measured_state(builder, plant, model, noise, estimator)
    ctrl = builder.AddSystem(BalanceController(lqr))
    limit = plant.GetEffortUpperLimits()
    sat = builder.AddSystem(Saturation(-limit, limit))
    builder.Connect(measured, ctrl.get_input_port())
    builder.Connect(ctrl.get_output_port(), sat.get_input_port())
    builder.Connect(sat.get_output_port(), plant.get_actuation_input_port())
    if ekf is not None:
        builder.Connect(sat.get_output_port(), ekf.GetInputPort("actuation"))
    log = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
    fine = [LogVectorOutput(p, builder, 1e-3) for p in (plant.get_state_output_port(), measured)]
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    diagram.SetRandomContext(ctx, RandomGenerator(0))
    x0 = lqr.x_star if start is None else lqr.x_star + start
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), x0)
    sim.AdvanceTo(duration)
    if errors is not None:
        x, xhat = (f.FindLog(ctx).data().T for f in fine)
        errors.extend(np.abs(xhat - x).max(axis=1))
    return com_angle_error(model, log.FindLog(ctx).data().T)


def test_the_filter_lets_papaps_upright_lqr_balance_under_the_noise():
    """Reading the raw noisy state, PAPAP's upright LQR demands torques of 13-20 N m standard
    deviation from its 2 N m actuators: the chain falls within 3 s (measured: COM 1.4 rad off
    at 2.5 s). Reading the filter's estimate it stays upright for 10 s (measured: the COM
    within 0.011 rad with accel_std 0.01, 0.021 with the default 0.3; with 1.0 it falls)."""
    raw = _balance_under_noise(None, 3.0)
    assert raw.max() > 1.0
    for settings in (EstimatorSettings(accel_std=0.01), EstimatorSettings()):
        filtered = _balance_under_noise(settings, 10.0)
        assert filtered.max() < 0.05, (settings, filtered.max())


def test_in_a_closed_loop_without_noise_the_controller_reads_the_state():
    """Noise-free, from 1e-4 rad off upright, PAPAP's upright LQR reading the filter reads the
    state at every millisecond from the start (the estimate moves with the model under the
    torque applied, so the torque's reaction to each correction is predicted too; an earlier
    version that extrapolated under the torque read at the correction was 0.02 off within
    the first 5 ms), and the chain moves as it does on the raw state."""
    errors = []
    start = np.r_[np.full(5, 1e-4), np.zeros(5)]
    com = _balance_under_noise(EstimatorSettings(), 2.0, noise=None, start=start, errors=errors)
    raw = _balance_under_noise(None, 2.0, noise=None, start=start)
    assert max(errors) < 1e-6, max(errors)
    np.testing.assert_allclose(com, raw, rtol=0, atol=1e-6)
    assert com[-1] < 1e-4
