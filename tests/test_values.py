"""The plain values every layer shares (tspfl_drake/values.py)."""

from __future__ import annotations

import math

import numpy as np

from tspfl_drake.values import wrap_angle


def test_wrap_angle_lands_in_minus_pi_to_pi_and_keeps_the_angle():
    """Every angle wraps into [-π, π) by a whole number of turns, floats and arrays alike (the
    planner, the replanners, the task-space controller and the leg IK share this one wrap)."""
    a = np.concatenate([np.linspace(-20.0, 20.0, 4001), [math.pi, -math.pi, 0.0, 3 * math.pi]])
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    turns = (a - w) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
    assert wrap_angle(math.pi) == -math.pi and wrap_angle(-math.pi) == -math.pi
    assert isinstance(wrap_angle(7.0), float)
    np.testing.assert_array_equal([wrap_angle(float(x)) for x in a], w)  # scalar = elementwise
