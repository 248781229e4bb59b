"""Drake's scalar types as the control systems meet them: which one a plant has, and the float
value of a scalar (for the branches a system takes on values: rank policy, wrap, clamp)."""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.multibody.plant import MultibodyPlant_
from pydrake.symbolic import Expression


def scalar_type(plant) -> type:
    """The scalar type of a MultibodyPlant: ``float``, ``AutoDiffXd`` or ``Expression``."""
    for T in (float, AutoDiffXd, Expression):
        if isinstance(plant, MultibodyPlant_[T]):
            return T
    raise TypeError(f"expected a MultibodyPlant, got {type(plant).__name__}")


def value_of(s) -> float:
    """The float value of a float, an AutoDiffXd or a constant Expression."""
    if isinstance(s, AutoDiffXd):
        return s.value()
    if isinstance(s, Expression):
        return s.Evaluate()  # raises for an expression with free variables
    return float(s)


def values_of(a) -> np.ndarray:
    """The float values of an array of floats, AutoDiffXd or constant Expressions."""
    a = np.asarray(a)
    if a.dtype != object:
        return a.astype(float)
    return np.array([value_of(s) for s in a.flat], dtype=float).reshape(a.shape)
