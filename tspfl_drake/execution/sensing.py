"""What the controllers of a tracking diagram see: the plant's state, with Gaussian measurement
noise (:class:`StateNoise`) and through a state estimator
(:class:`~tspfl_drake.control.estimation.ExtendedKalmanFilter`) if asked."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.systems.primitives import Adder, Gain, RandomSource

from tspfl_drake.control.estimation import EstimatorSettings, ExtendedKalmanFilter


@dataclass
class StateNoise:
    """Gaussian noise on the measured state, sampled and held at ``rate`` Hz.

    Attributes:
      q_std: standard deviation on every angle (rad).
      v_std: standard deviation on every rate (rad/s).
      rate: sampling rate (Hz).
    """

    q_std: float = 1e-3
    v_std: float = 1e-2
    rate: float = 200.0


def add_measured_state(
    builder, plant, model, noise: StateNoise | None, estimator: EstimatorSettings | None
):
    """Adds the measurement of ``plant``'s state to ``builder``: the state plus ``noise`` (if
    given), then the extended Kalman filter on the controller's ``model`` (if ``estimator`` is
    given). Returns (the port the controllers read, the filter or None); the caller connects
    the filter's ``actuation`` input to the torques applied."""
    nx, n = plant.num_multibody_states(), plant.num_positions()
    measured = plant.get_state_output_port()
    if noise is not None:
        src = builder.AddNamedSystem(
            "noise", RandomSource(RandomDistribution.kGaussian, nx, 1.0 / noise.rate)
        )
        scale = builder.AddNamedSystem(
            "noise_std", Gain(np.r_[np.full(n, noise.q_std), np.full(n, noise.v_std)])
        )
        add = builder.AddNamedSystem("measured_state", Adder(2, nx))
        builder.Connect(src.get_output_port(), scale.get_input_port())
        builder.Connect(plant.get_state_output_port(), add.get_input_port(0))
        builder.Connect(scale.get_output_port(), add.get_input_port(1))
        measured = add.get_output_port()
    if estimator is None:
        return measured, None
    ekf = builder.AddNamedSystem("state_estimator", ExtendedKalmanFilter(model, estimator))
    builder.Connect(measured, ekf.GetInputPort("measured_state"))
    return ekf.GetOutputPort("estimated_state"), ekf
