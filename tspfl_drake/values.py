"""Plain values shared by every layer: checks of real numbers and integers (numpy's included),
and the wrap of an angle."""

from __future__ import annotations

import math
import numbers

import numpy as np


def is_real_number(x) -> bool:
    """A real number: Python or numpy ints and floats, not bool, not a string."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool | np.bool_)


def is_int_like(x) -> bool:
    """A real number with an integer value (``3``, ``3.0``, ``np.int64(3)``)."""
    return is_real_number(x) and float(x).is_integer()


def wrap_angle(a):
    """``a`` wrapped to [-π, π): ``(a + π) mod 2π - π``, for a float, a numpy array (elementwise)
    or any scalar with ``+`` and ``%``."""
    return (a + math.pi) % (2 * math.pi) - math.pi
