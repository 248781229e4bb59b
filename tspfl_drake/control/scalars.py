"""Drake's scalar types as the control systems meet them: which one a plant has, the float
value of a scalar (for the branches a system takes on values: rank policy, wrap, clamp), and a
template system's default instantiation without pydrake's stack inspection."""

from __future__ import annotations

import inspect
import math
import sys

import numpy as np
import pydrake.common.cpp_template as _cpp_template
from pydrake.autodiffutils import AutoDiffXd
from pydrake.multibody.plant import MultibodyPlant_
from pydrake.symbolic import Expression

from tspfl_drake.errors import NonFiniteStateError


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


def check_finite(x, what: str = "state") -> None:
    """NonFiniteStateError naming the bad entries of x (floats or AutoDiffXd)."""
    if x.dtype == object:
        ok = [math.isfinite(value_of(s)) for s in x]
    elif math.isfinite(sum(x.tolist())):  # a NaN or inf makes the sum non-finite
        return
    else:  # or a huge sum of finite entries
        ok = np.isfinite(x).tolist()
    if not all(ok):
        bad = [i for i, good in enumerate(ok) if not good]
        raise NonFiniteStateError(f"{what} has non-finite entries at indices {bad}: {x}")


def _module_of_frame(frame=2):
    """What pydrake's ``_get_module_from_stack`` returns (the module of the code ``frame``
    levels up), from that one frame: pydrake builds ``inspect.stack()``, every frame's source
    context, for it."""
    return inspect.getmodule(sys._getframe(frame))


def default_instantiation(template):
    """``template[None]``: the default (float) instantiation of a ``TemplateSystem``.

    Instantiating one gives its class two ``TemplateMethod`` (``ToScalarType`` and
    ``ToScalarTypeMaybe``), and pydrake finds each one's module by ``inspect.stack()``, which
    reads the source context of every frame on the stack: about 0.1 s per call inside an
    import: 1.7 s of the 2.4 s that ``import tspfl_drake.cli`` took after pydrake and
    matplotlib (docs/results.md, ``bench_first_run/main_job``). For the instantiation the
    lookup reads the one frame it needs, which gives the same module; pydrake's own function
    is restored afterwards. (If pydrake has no such function, the instantiation goes through
    pydrake unchanged.) A Drake bug report draft with a reproduction:
    docs/drake_bug_template_scope.md."""
    original = getattr(_cpp_template, "_get_module_from_stack", None)
    if original is None:
        return template[None]
    _cpp_template._get_module_from_stack = _module_of_frame
    try:
        return template[None]
    finally:
        _cpp_template._get_module_from_stack = original
