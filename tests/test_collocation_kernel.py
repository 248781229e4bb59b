"""DirectCollocation's dynamics constraints on the batched kernel: equal to Drake's own
``DirectCollocationConstraint`` (values and gradients) on every model the kernel reads, the
same SNOPT solution as with Drake's constraints, and Drake's constraints kept where the kernel
cannot read the plant."""

import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, RotationalInertia, SpatialInertia

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_kernel import MODELS, model  # noqa: E402  (tests/ is on the path)

from tspfl_drake.errors import NotPlanarChainError  # noqa: E402
from tspfl_drake.planning.bridge import (  # noqa: E402
    COLLOCATION_DYNAMICS,
    collocation,
    upright_bounds,
)
from tspfl_drake.planning.collocation_kernel import KernelDefect, use_kernel_dynamics  # noqa: E402
from tspfl_drake.planning.polish import (  # noqa: E402
    SPACING,
    TAIL_S,
    search_guess,
    solve_collocation,
)


def dynamics_bindings(dc):
    return [
        b
        for b in dc.prog().GetAllConstraints()
        if type(b.evaluator()).__name__.startswith("DirectCollocationConstraint")
    ]


def interval_points(plant, rng, count, *, u_scale=0.9):
    """Random interval variables [h, x0, x1, u0, u1] within the effort limits (by u_scale)."""
    n, m = plant.num_positions(), plant.num_actuators()
    effort = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    effort = np.where(np.isfinite(effort), effort, 5.0)
    for _ in range(count):
        h = rng.uniform(0.02, 0.5)
        x = rng.uniform(-2.0, 2.0, 4 * n)
        u = rng.uniform(-u_scale, u_scale, 2 * m) * np.tile(effort, 2)
        yield np.concatenate([[h], x, u])


@pytest.mark.parametrize("name", list(MODELS))
def test_defect_and_gradient_equal_drakes_constraint(name):
    plant = model(name)[0]
    dc = collocation(plant, samples=3, duration=(0.1, 2.0), dynamics="drake")
    drake = dynamics_bindings(dc)[0].evaluator()
    kernel = KernelDefect(plant)
    worst_value = worst_gradient = 0.0
    for z in interval_points(plant, np.random.default_rng(0), 12):
        ours, theirs = kernel(InitializeAutoDiff(z)), drake.Eval(InitializeAutoDiff(z))
        v, g = ExtractValue(theirs).ravel(), ExtractGradient(theirs)
        scale_v, scale_g = max(1.0, np.abs(v).max()), max(1.0, np.abs(g).max())
        worst_value = max(worst_value, np.abs(ExtractValue(ours).ravel() - v).max() / scale_v)
        worst_gradient = max(worst_gradient, np.abs(ExtractGradient(ours) - g).max() / scale_g)
        np.testing.assert_array_equal(kernel(z), ExtractValue(ours).ravel())  # floats alike
    assert worst_value < 1e-12, worst_value
    assert worst_gradient < 1e-8, worst_gradient


def test_gradient_is_chained_through_the_callers_derivatives():
    plant = model("PAPAP")[0]
    kernel = KernelDefect(plant)
    z = next(interval_points(plant, np.random.default_rng(1), 1))
    dz = np.random.default_rng(2).normal(size=(z.size, 4))
    ours = kernel(InitializeAutoDiff(z, dz))
    expected = ExtractGradient(kernel(InitializeAutoDiff(z))) @ dz
    np.testing.assert_allclose(ExtractGradient(ours), expected, rtol=0, atol=1e-12)


def test_torque_beyond_the_limit_is_clamped_as_the_plant_does():
    plant = model("PAAAA")[0]
    dc = collocation(plant, samples=3, duration=(0.1, 2.0), dynamics="drake")
    drake = dynamics_bindings(dc)[0].evaluator()
    z = next(interval_points(plant, np.random.default_rng(3), 1, u_scale=3.0))
    effort = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    assert np.any(np.abs(z[-2 * plant.num_actuators() :]) > np.tile(effort, 2))  # clamped
    ours, theirs = KernelDefect(plant)(InitializeAutoDiff(z)), drake.Eval(InitializeAutoDiff(z))
    np.testing.assert_allclose(ExtractValue(ours), ExtractValue(theirs), rtol=1e-12, atol=1e-12)
    g, G = ExtractGradient(theirs), ExtractGradient(ours)
    np.testing.assert_allclose(G, g, rtol=0, atol=1e-8 * max(1.0, np.abs(g).max()))


def test_kernel_collocation_replaces_every_dynamics_constraint():
    plant = model("PAPAP")[0]
    dc = collocation(plant, samples=9, duration=(1.0, 4.0))  # the default: kernel
    assert dynamics_bindings(dc) == []
    kernel = [b for b in dc.prog().GetAllConstraints() if b.evaluator().get_description()
              == "kernel collocation"]  # fmt: skip
    assert len(kernel) == 8
    assert all(b.variables().size == 1 + 4 * 5 + 2 * 2 for b in kernel)


def test_same_solution_as_with_drakes_constraints(saved_plan):
    """The polish's first (J-minimizing) stage on the saved AAAAA plan, solved on Drake's
    constraints and on the kernel's: the same solution, to the solver's tolerance."""
    plan = saved_plan("swingup_AAAAA")
    plant = plan.make_plant()
    lo, hi = upright_bounds(plant, plan.x[-1])
    guess = search_guess(plan, np.clip(plan.x[-1], lo, hi), TAIL_S)
    T = plan.duration
    solved = {
        d: solve_collocation(
            plant,
            plan.x[0],
            (lo, hi),
            *guess,
            samples=int(np.ceil((T + TAIL_S) / SPACING[0])) + 1,
            duration=(0.5 * T, 2.0 * T),
            time_weight=1.0,
            dynamics=d,
        )  # fmt: skip
        for d in COLLOCATION_DYNAMICS
    }
    kernel, drake = solved["kernel"], solved["drake"]
    assert kernel.success and drake.success
    assert kernel.cost == pytest.approx(drake.cost, rel=1e-6)
    np.testing.assert_allclose(kernel.X, drake.X, atol=1e-4)
    np.testing.assert_allclose(kernel.h, drake.h, atol=1e-6)


def test_a_plant_the_kernel_cannot_read_keeps_drakes_constraints():
    plant = MultibodyPlant(0.0)
    body = plant.AddRigidBody(
        "rod",
        SpatialInertia.MakeFromCentralInertia(1.0, [0, 0, -0.5], RotationalInertia(0.1, 0.1, 0.01)),
    )
    joint = plant.AddJoint(RevoluteJoint("tilted", plant.world_frame(), body.body_frame(),
                                         [1, 0, 0]))  # fmt: skip
    plant.get_mutable_joint_actuator(plant.AddJointActuator("motor", joint, 2.0).index())
    plant.Finalize()
    with pytest.raises(NotPlanarChainError):
        KernelDefect(plant)
    dc = collocation(plant, samples=4, duration=(0.5, 2.0))
    assert len(dynamics_bindings(dc)) == 3
    with pytest.raises(NotPlanarChainError):
        use_kernel_dynamics(dc, plant)
    assert len(dynamics_bindings(dc)) == 3  # left unchanged


def test_unknown_dynamics_name_is_refused():
    plant = model("PAPAP")[0]
    with pytest.raises(ValueError, match="dynamics must be one of kernel, drake"):
        collocation(plant, samples=4, duration=(0.5, 2.0), dynamics="numpy")
    with pytest.raises(ValueError, match="dynamics must be one of"):
        solve_collocation(plant, np.zeros(10), (np.zeros(10), np.zeros(10)), None, None,
                          samples=4, duration=(0.5, 2.0), time_weight=None,
                          dynamics="x")  # fmt: skip


def test_polish_refuses_an_unknown_dynamics_before_any_work(saved_plan):
    from tspfl_drake.planning.polish import check_polish_options, polish_plan

    plan = saved_plan("swingup_AAAAA")
    with pytest.raises(ValueError, match="dynamics must be one of kernel, drake, got 'x'"):
        polish_plan(plan.make_plant(), plan, dynamics="x")
    with pytest.raises(ValueError, match="dynamics must be one of kernel, drake, got 'x'"):
        check_polish_options({"dynamics": "x"})
    assert check_polish_options({"dynamics": "drake"}) == {"dynamics": "drake"}


def test_non_positive_interval_is_refused():
    kernel = KernelDefect(model("PAPAP")[0])
    z = np.zeros(kernel.size)
    with pytest.raises(ValueError, match="h must be positive"):
        kernel(InitializeAutoDiff(z))
    with pytest.raises(ValueError, match="h must be positive"):
        kernel(z)
