"""The paper's Fig. 2 experiment: Acrobot tip-angle tracking under TS-PFL (no planning)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
import acrobot_tracking  # noqa: E402


def test_tip_angle_constant_is_tracked_and_the_arm_oscillates():
    r = acrobot_tracking.simulate("tip", "constant", 10.0)
    # PD with ωn = 5 rad/s, critically damped: an initial error e0 ~ 0.9 rad decays like
    # (1 + 5t) e^{-5t} e0, i.e. below 1e-9 rad after 5 s; the integrator (accuracy 1e-6)
    # bounds what is left (measured: 1.8e-8 rad RMS). 1e-7 rad leaves a margin over both.
    assert acrobot_tracking.rms_last(r, 5.0) < 1e-7
    # Fig. 2's observation for a long second link: the first link oscillates, it does not spin.
    assert np.ptp(r["x"][:, 0]) < 2 * np.pi
    assert np.max(np.abs(r["u"])) < 50.0


@pytest.mark.slow
def test_tip_angle_sine_is_tracked():
    r = acrobot_tracking.simulate("tip", "sine", 10.0)
    assert acrobot_tracking.rms_last(r, 5.0) < 1e-5


def test_com_angle_task_demands_excessive_torque_and_spins():
    """Sec. IV: θ_COM tracked with unconstrained torque: excessive torques, the joint spins."""
    r = acrobot_tracking.simulate("com", "sine", 1.0)
    assert np.max(np.abs(r["u"])) > 100.0
    assert np.ptp(r["x"][:, 1]) > 2 * np.pi
