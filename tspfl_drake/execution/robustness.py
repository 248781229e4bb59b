"""Robustness of plan execution: model error (link masses) and state-measurement noise.

:func:`evaluate` runs one plan in one execution mode (open-loop replay, task-space tracking,
joint-space tracking, time-varying LQR;
:func:`~tspfl_drake.execution.plan_tracking.build_plan_tracking`) on a simulated plant whose
link masses (and, with them, inertias: same shape, different density) are scaled by
``mass_scale``, while every controller keeps the nominal model; a plan on a model file as well
as one on our pendula.
``benchmarks/bench_robustness.py`` prints the table (and writes it to docs/results.md); the
tests check its ±5 % rows.
"""

from __future__ import annotations

from dataclasses import replace

from tspfl_drake.execution.plan_tracking import (
    StateNoise,
    build_plan_tracking,
    simulate_plan_tracking,
)
from tspfl_drake.planning.plan import Plan
from tspfl_drake.planning.reference import PlanReference
from tspfl_drake.robots.pendulum import PendulumSpec


def scaled_masses(spec: PendulumSpec, mass_scale: float) -> PendulumSpec:
    """``spec`` with every link's mass and rotational inertia multiplied by ``mass_scale``."""
    if not mass_scale > 0:
        raise ValueError(f"mass_scale must be positive, got {mass_scale!r}")
    return replace(
        spec,
        masses=tuple(m * mass_scale for m in spec.link("masses")),
        inertias=tuple(i * mass_scale for i in spec.link("inertias")),
        name=f"{spec.model_name}_mass_x{mass_scale:g}",
    )


def evaluate(
    plan: Plan,
    mode: str,
    *,
    mass_scale: float = 1.0,
    noise: StateNoise | None = None,
    seed: int = 0,
    reference: PlanReference | None = None,
    extra_time: float = 0.01,
    pushes=(),
    **options,
) -> dict:
    """Executes ``plan`` in ``mode`` on the perturbed plant; returns the run's summary dict.

    ``pushes``: ``(t, dv)`` velocity jumps of the simulated plant (see
    :func:`~tspfl_drake.execution.plan_tracking.simulate_plan_tracking`); ``options`` go to
    :func:`~tspfl_drake.execution.plan_tracking.build_plan_tracking` (e.g. ``balance=True``,
    ``replan=ReplanSettings(...)`` in ``"replan"`` mode).

    Works for a plan on a model file as for one on our pendula: the simulated plant's bodies
    are scaled in its context (:func:`~tspfl_drake.execution.plan_tracking.scale_body_masses`),
    which gives a pendulum the dynamics of :func:`scaled_masses`' spec to rounding (the mass
    matrix, bias and gravity terms agreed to the bit at the states tested)."""
    systems = build_plan_tracking(
        plan=plan,
        mode=mode,
        mass_scale=mass_scale,
        noise=noise,
        reference=reference,
        **options,
    )
    run = simulate_plan_tracking(systems, plan.duration + extra_time, seed=seed, pushes=pushes)
    limits = [float(x) for x in systems.plant.GetEffortUpperLimits()]
    out = run.summary(limits, plan.duration)
    out.update(
        mode=mode, mass_scale=mass_scale, noise=noise is not None, seed=seed, pushes=list(pushes)
    )
    return out
