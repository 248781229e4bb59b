"""TaskSpacePFL's fast path: the compiled law of :mod:`tspfl_drake.dynamics.law` for a planar
chain and a task the kernel computes.

:func:`fast_law` decides, once, when the controller is built, whether the fast path applies:

- the controller is the double one (a scalar-converted copy evaluates through the plant, whose
  AutoDiffXd or symbolic terms the kernel does not compute);
- the plant is a planar serial chain (:func:`~tspfl_drake.robots.chain.read_planar_chain`);
- the task is exactly :class:`~tspfl_drake.control.task_space.ComAngleLength` or
  :class:`~tspfl_drake.control.task_space.ComAngle` (about the chain's own pivot, on a plant
  whose every body with mass moves with the chain, so that Drake's COM is the chain's), or
  :class:`~tspfl_drake.control.task_space.ActuatedJoints` or
  :class:`~tspfl_drake.control.task_space.PassiveJoints` with one or two coordinates;
  subclasses and every other task keep the reference path.

Parameters: the reference path evaluates the plant at a scratch context made by
``plant.CreateDefaultContext()`` when the controller is built, so it sees the plant's default
parameters of that moment and never a diagram context's; the kernel is read from that same
context, so both paths use the same masses, lengths, inertias, damping and gravity.
"""

from __future__ import annotations

import math

import numpy as np

from tspfl_drake.control.task_space import (
    _POLAR_R2_EPS,
    ActuatedJoints,
    ComAngle,
    ComAngleLength,
    PassiveJoints,
)
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.dynamics.law import COM_ANGLE, COM_ANGLE_LENGTH, LINEAR, TspflLaw
from tspfl_drake.errors import NotPlanarChainError


def _task_kind(task, kernel: PlanarChainKernel, plant, context):
    """(kind, task matrix) of the compiled law for ``task``, or None where it does not
    apply."""
    kind = type(task)
    if kind in (ActuatedJoints, PassiveJoints):
        return (LINEAR, np.asarray(task._J)) if 1 <= task.p <= 2 else None
    if kind not in (ComAngleLength, ComAngle):
        return None
    chain = kernel.params
    pivot = np.asarray(task._pivot, dtype=float)[[0, 2]]
    if not np.allclose(pivot, chain.joint_origin, rtol=0.0, atol=1e-12):
        return None
    # Drake's COM counts every body; bodies welded to the world would shift it.
    total, moving = plant.CalcTotalMass(context), float(chain.mass.sum())
    if abs(total - moving) > 1e-12 * total:
        return None
    return (COM_ANGLE_LENGTH if kind is ComAngleLength else COM_ANGLE), None


def fast_law(plant, task, terms, solver) -> TspflLaw | None:
    """The compiled law for the controller's plant and task (its :class:`PlantTerms` and
    :class:`TspflSolver`), or None where the fast path does not apply (see the module
    docstring)."""
    if terms.scalar is not float:
        return None
    try:
        kernel = PlanarChainKernel.from_plant(plant, terms.context)
    except NotPlanarChainError:
        return None
    found = _task_kind(task, kernel, plant, terms.context)
    if found is None:
        return None
    kind, C = found
    polar = kind != LINEAR
    return TspflLaw(
        kernel,
        kind=kind,
        task_matrix=C,
        from_up=bool(polar and task._up),
        reference_weights=task._ref_weights if polar else None,
        polar_eps=math.sqrt(_POLAR_R2_EPS),
        alpha=solver.alpha,
        sigma_threshold=solver.sigma_threshold,
        raise_on_rank_loss=solver.rank_policy == "raise",
    )


__all__ = ["fast_law"]
