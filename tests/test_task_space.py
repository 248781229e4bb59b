"""Task spaces y = f(q) (tspfl_drake.control.task_space): J and J̇v against finite differences
on the plant, the angle conventions, and the plant a task was built on."""

import math

import numpy as np
import pytest

import tspfl_drake
from tspfl_drake import TaskSpacePFL, robots, task_space
from tspfl_drake.control import pfl
from tspfl_drake.control import task_space as control_task_space

PATTERNS = ["PA", "AAAAA", "PAAAA", "PAPAA", "PAPAP"]


def unlimited(pattern: str) -> robots.PendulumSpec:
    """The paper's pendulum without torque limit: Drake would clamp, hiding the identity."""
    base = robots.acrobot_spec() if pattern == "PA" else robots.paper_pendulum(pattern)
    return robots.PendulumSpec(
        pattern=pattern,
        masses=base.masses,
        lengths=base.lengths,
        inertias=base.inertias,
        torque_limit=math.inf,
        joint_limit=base.joint_limit,
    )


def random_state(rng, plant):
    n = plant.num_positions()
    q = rng.uniform(-2.5, 2.5, n)
    q[0] = rng.uniform(-math.pi, math.pi)
    return np.concatenate([q, rng.uniform(-2.0, 2.0, n)])


def _task_makers(pattern):
    makers = {
        "com_angle_length": task_space.ComAngleLength,
        "com_angle": task_space.ComAngle,
        "tip_angle": task_space.TipAngle,
        "frame_point": lambda p: task_space.FramePoint(p, "link_2", [0.0, 0.0, -0.1]),
        "actuated": task_space.ActuatedJoints,
    }
    if "P" in pattern:
        makers["passive"] = task_space.PassiveJoints
    makers["stack"] = lambda p: task_space.StackedTaskSpace(
        [task_space.ComAngle(p), task_space.TipAngle(p, zero="up")]
    )
    return makers


@pytest.mark.parametrize("pattern", PATTERNS)
def test_task_jacobians_and_bias_match_finite_differences(pattern):
    plant = robots.make_pendulum_plant(unlimited(pattern))
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(1)
    for name, make in _task_makers(pattern).items():
        task = make(plant)
        for _ in range(5):
            x = random_state(rng, plant)
            q, v = x[: plant.num_positions()], x[plant.num_positions() :]
            plant.SetPositionsAndVelocities(ctx, x)
            y, J, Jdv = task.Eval(plant, ctx)
            eps = 1e-6

            def at(qq, task=task):
                plant.SetPositions(ctx, qq)
                return task.Eval(plant, ctx)

            J_fd = np.column_stack(
                [(at(q + eps * e)[0] - at(q - eps * e)[0]) / (2 * eps) for e in np.eye(len(q))]
            )
            # J̇v = d/dt (J(q(t))) v along q̇ = v.
            Jdv_fd = (at(q + eps * v)[1] - at(q - eps * v)[1]) @ v / (2 * eps)
            scale = 1.0 + np.max(np.abs(J))
            assert np.max(np.abs(J - J_fd)) < 1e-6 * scale, (name, J, J_fd)
            assert np.max(np.abs(Jdv - Jdv_fd)) < 1e-6 * (1.0 + np.max(np.abs(Jdv))), name
            plant.SetPositionsAndVelocities(ctx, x)


def test_com_angle_convention_and_continuity():
    plant = robots.make_pendulum_plant("PAAAA")
    ctx = plant.CreateDefaultContext()
    task = task_space.ComAngleLength(plant)
    y, _, _ = task.Eval(plant, ctx)
    assert y == pytest.approx([-math.pi, 0.5])  # hanging: -π, COM at mid-chain (0.5 m)
    # Rotate the straight chain through a full swing-up and beyond: y is continuous.
    prev = None
    for a in np.linspace(0.0, 2.5 * math.pi, 400):
        plant.SetPositions(ctx, [a, 0.3 * math.sin(a), 0.0, -0.2, 0.1])
        th = task.Eval(plant, ctx)[0][0]
        if prev is not None:
            assert abs(th - prev) < 0.1
        prev = th
    plant.SetPositions(ctx, [math.pi, 0, 0, 0, 0])
    assert task.Eval(plant, ctx)[0][0] == pytest.approx(0.0)  # upright is 0


def test_public_names_are_the_control_layers():
    """tspfl_drake.TaskSpacePFL and tspfl_drake.task_space.* are the classes of the control
    layer, under the names users import them by."""
    assert TaskSpacePFL is pfl.TaskSpacePFL is tspfl_drake.TaskSpacePFL
    for name in task_space.__all__:
        assert getattr(task_space, name) is getattr(control_task_space, name), name
    from tspfl_drake.task_space import ComAngleLength  # the module path users write

    assert ComAngleLength is control_task_space.ComAngleLength


def test_a_task_built_on_another_plant_is_refused_when_the_controller_is_built():
    """The same model loaded twice is two plants: the task's frames and bodies belong to the
    first, so the controller refuses it at construction with a message, not a matmul error at
    the first evaluation. A user task of the wrong size is refused the same way."""
    a = robots.make_pendulum_plant("PAAAA")
    b = robots.make_pendulum_plant("PAAAA")
    for make in (task_space.ComAngleLength, task_space.TipAngle, task_space.ActuatedJoints):
        with pytest.raises(ValueError, match="built on another MultibodyPlant"):
            TaskSpacePFL(b, make(a))
        with pytest.raises(ValueError, match="built on another MultibodyPlant"):
            task_space.TaskOutput(b, make(a))
        TaskSpacePFL(a, make(a))  # its own plant: fine
    with pytest.raises(ValueError, match="different plants"):
        task_space.StackedTaskSpace([task_space.ComAngle(a), task_space.TipAngle(b)])
    wrong = task_space.UserTaskSpace(
        2, lambda p, c: [0.0, 0.0], lambda p, c: np.zeros((2, 3)), lambda p, c: [0.0, 0.0]
    )
    with pytest.raises(ValueError, match="does not fit the plant"):
        TaskSpacePFL(b, wrong)
    right = task_space.UserTaskSpace(
        1,
        lambda p, c: [p.GetPositions(c)[1]],
        lambda p, c: np.eye(5)[1:2],
        lambda p, c: [0.0],
    )
    TaskSpacePFL(b, right)  # any plant with 5 velocities


@pytest.mark.parametrize("pattern", ["PA", "PAPAA"])
def test_tasks_rebuilt_on_the_autodiff_plant_differentiate_to_their_own_jacobians(pattern):
    """task.ForPlant(plant.ToAutoDiffXd()), evaluated with derivatives with respect to the
    state, gives the double task's values, ∂y/∂q = J, ∂y/∂v = 0 and (∂(J v)/∂q) v = J̇v:
    a check of J and J̇v without differences. The list evaluation equals the array one."""
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

    plant = robots.make_pendulum_plant(unlimited(pattern))
    plant_ad = plant.ToAutoDiffXd()
    ctx, ctx_ad = plant.CreateDefaultContext(), plant_ad.CreateDefaultContext()
    n = plant.num_positions()
    rng = np.random.default_rng(4)
    for name, make in _task_makers(pattern).items():
        task = make(plant)
        task_ad = task.ForPlant(plant_ad)
        assert task.plant is plant and task_ad.plant is plant_ad and type(task_ad) is type(task)
        for _ in range(3):
            x = random_state(rng, plant)
            plant.SetPositionsAndVelocities(ctx, x)
            y, J, Jdv = task.Eval(plant, ctx)
            lists = task.EvalLists(plant, ctx, x[:n].tolist(), x[n:].tolist())
            for a, b in zip((y, J, Jdv), lists, strict=True):
                assert np.array_equal(a, np.array(b)), name
            x_ad = InitializeAutoDiff(x).ravel()
            plant_ad.SetPositionsAndVelocities(ctx_ad, x_ad)
            y_ad, J_ad, Jdv_ad = task_ad.Eval(plant_ad, ctx_ad)
            scale = 1.0 + np.max(np.abs(J))
            assert np.max(np.abs(ExtractValue(y_ad).ravel() - y)) < 1e-12 * (1 + np.abs(y).max())
            dy = ExtractGradient(np.asarray(y_ad, dtype=object))
            assert np.max(np.abs(dy[:, :n] - J)) < 1e-12 * scale, name
            assert np.max(np.abs(dy[:, n:])) < 1e-12 * scale, name
            ydot_ad = np.asarray(J_ad, dtype=object) @ x_ad[n:]
            if np.asarray(J_ad).dtype != object:  # a constant Jacobian: J̇v = 0
                assert np.array_equal(Jdv, np.zeros(task.p)), name
                continue
            Jdv_ad_from_d = ExtractGradient(ydot_ad)[:, :n] @ x[n:]
            assert np.max(np.abs(Jdv_ad_from_d - Jdv)) < 1e-10 * (1 + np.abs(Jdv).max()), name
            assert np.max(np.abs(ExtractValue(Jdv_ad).ravel() - Jdv)) < 1e-12 * (
                1 + np.abs(Jdv).max()
            )


def _drake_model(name):
    from tspfl_drake.robots import ModelFile, load_model

    files = {
        "acrobot": "package://drake/examples/acrobot/Acrobot.urdf",
        "cart_pole": "package://drake/examples/multibody/cart_pole/cart_pole.sdf",
    }
    return load_model(ModelFile(files[name], 10.0))


@pytest.mark.parametrize("name", ["acrobot", "cart_pole"])
def test_polar_tasks_on_drakes_welded_acrobot_and_cart_pole(name):
    """The pendulum's COM about its first revolute joint: Drake's Acrobot welds a massive
    base_link to the world (not part of the pendulum), the cart-pole's hinge rides the cart.
    y matches the resimulation's measure from body poses; J and J̇v match finite differences."""
    from tspfl_drake.planning.resim import pendulum_polar

    plant = _drake_model(name)
    ctx = plant.CreateDefaultContext()
    tasks = [task_space.ComAngleLength(plant), task_space.ComAngle(plant)]
    y0 = tasks[0].Eval(plant, ctx)[0]
    assert y0[0] == pytest.approx(-math.pi)  # hanging at rest
    rng = np.random.default_rng(3)
    n = plant.num_positions()
    for _ in range(6):
        x = rng.uniform(-2.0, 2.0, 2 * n)
        q, v = x[:n], x[n:]
        plant.SetPositionsAndVelocities(ctx, x)
        angle, r = pendulum_polar(plant, ctx)
        for task in tasks:
            y, J, Jdv = task.Eval(plant, ctx)
            assert (y[0] - angle + math.pi) % (2 * math.pi) == pytest.approx(math.pi, abs=1e-12)
            if task.p == 2:
                assert y[1] == pytest.approx(r, rel=1e-12)

            def at(qq, task=task):
                plant.SetPositions(ctx, qq)
                return task.Eval(plant, ctx)

            eps = 1e-6
            J_fd = np.column_stack(
                [(at(q + eps * e)[0] - at(q - eps * e)[0]) / (2 * eps) for e in np.eye(n)]
            )
            Jdv_fd = (at(q + eps * v)[1] - at(q - eps * v)[1]) @ v / (2 * eps)
            assert np.max(np.abs(J - J_fd)) < 1e-6 * (1 + np.max(np.abs(J)))
            assert np.max(np.abs(Jdv - Jdv_fd)) < 1e-6 * (1 + np.max(np.abs(Jdv)))
            plant.SetPositionsAndVelocities(ctx, x)
    if name == "cart_pole":  # a point mass on a 0.5 m pole: the angle is the pole's, r = 0.5
        sign = robots.read_planar_chain(plant).axis_sign[1]  # the SDF's pole turns about -y
        plant.SetPositions(ctx, [0.7, 0.4])
        y, J, _ = tasks[0].Eval(plant, ctx)
        assert y == pytest.approx([sign * 0.4 - math.pi, 0.5])
        assert np.allclose(J, [[0.0, sign], [0.0, 0.0]], atol=1e-12)


def test_polar_tasks_refuse_what_is_not_one_planar_chain():
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RevoluteJoint, SpatialInertia

    from tspfl_drake.errors import NotPlanarChainError

    plant = MultibodyPlant(0.0)
    for i in range(2):  # two separate pendula hanging from the world
        body = plant.AddRigidBody(f"b{i}", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
        plant.AddJoint(RevoluteJoint(f"j{i}", plant.world_frame(), body.body_frame(), [0, 1, 0]))
    plant.Finalize()
    with pytest.raises(NotPlanarChainError, match="no branches, no second chain"):
        task_space.ComAngleLength(plant)


def test_angle_outputs_are_listed_and_their_jumps_never_reach_the_controller():
    """The COM angle is a function of q only up to 2π: a tip link turning full circles makes
    ComAngleLength's y jump. A plan's task outputs are unwrapped along the motion, tasks list
    their angle outputs, and TaskSpacePD with them sees y and y + 2π as the same."""
    from tspfl_drake.control.pd import TaskSpacePD
    from tspfl_drake.planning.plan import task_outputs

    plant = robots.make_pendulum_plant("PAA")
    com = task_space.ComAngleLength(plant)
    assert com.angles == (0,) and task_space.ComAngle(plant).angles == (0,)
    assert task_space.TipAngle(plant).angles == (0,)
    assert task_space.ActuatedJoints(plant).angles == ()
    stacked = task_space.StackedTaskSpace(
        [task_space.ActuatedJoints(plant), task_space.ComAngleLength(plant)]
    )
    assert stacked.angles == (2,)
    s = np.linspace(0.0, 6 * math.pi, 601)  # the tip turns three times
    X = np.zeros((len(s), 6))
    X[:, 2] = s
    ctx = plant.CreateDefaultContext()
    raw = []
    for x in X:
        plant.SetPositionsAndVelocities(ctx, x)
        raw.append(com.EvalY(plant, ctx)[0])
    assert np.max(np.abs(np.diff(raw))) > 6.0  # the jump
    y = task_outputs(plant, X, {})
    assert np.max(np.abs(np.diff(y[:, 0]))) < 0.1
    assert abs(y[0, 0] + math.pi) < 1e-12  # hanging at rest: -π
    pd = TaskSpacePD(2, kp=25.0, kd=10.0, wrap_angles=com.angles)
    context = pd.CreateDefaultContext()
    desired = np.array([-2.8, 0.5, 1.0, 0.0, 0.0, 0.0])
    pd.get_input_port(1).FixValue(context, np.zeros(2))
    pd.get_input_port(2).FixValue(context, desired)
    out = []
    for shift in (0.0, -2 * math.pi, 2 * math.pi):
        pd.get_input_port(0).FixValue(context, np.array([-2.79 + shift, 0.49]))
        out.append(pd.get_output_port(0).Eval(context))
    np.testing.assert_allclose(out[1], out[0], atol=1e-9)
    np.testing.assert_allclose(out[2], out[0], atol=1e-9)


def test_a_task_frame_that_is_not_the_plants_is_refused_by_name():
    """TipAngle and FramePoint take a frame name or a Frame: an unknown name is refused with
    the plant's frames listed, anything else with a TypeError."""
    from tspfl_drake.errors import ModelParameterError

    plant = robots.make_pendulum_plant("PAAAA")
    for make in (
        lambda f: task_space.TipAngle(plant, frame=f),
        lambda f: task_space.FramePoint(plant, f),
    ):
        with pytest.raises(ModelParameterError, match=r"no frame 'nope'; its frames: .*'tip'"):
            make("nope")
        with pytest.raises(TypeError, match="a frame must be a name or a Frame, got int"):
            make(3)
    assert task_space.FramePoint(plant, plant.GetFrameByName("tip")) is not None
