"""TaskSpacePFL's fast path (the compiled law on a planar chain) against its plant path: the
same torques and diagnostics to 1e-12 on every model and task it takes, near rank loss with
damping too; the same errors; and the plant path wherever the fast path does not apply."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from tspfl_drake import robots, task_space
from tspfl_drake.control import TaskSpacePD, TaskSpacePFL
from tspfl_drake.errors import NonFiniteStateError, NonFiniteTorqueError, RankLossError

TOL = 1e-12
PORTS = ("actuation", "y", "ydot", "q2dd", "sigma_min", "effort_ratio", "rank_deficient")


def unlimited(pattern):
    base = robots.acrobot_spec() if pattern == "PA" else robots.paper_pendulum(pattern)
    return robots.PendulumSpec(
        pattern=pattern,
        masses=base.masses,
        lengths=base.lengths,
        inertias=base.inertias,
        torque_limit=math.inf,
    )


def _pendulum(pattern, limited=False):
    spec = robots.acrobot_spec() if pattern == "PA" else robots.paper_pendulum(pattern)
    return lambda: robots.make_pendulum_plant(spec if limited else unlimited(pattern))


def _cart_pole():
    """Drake's cart-pole: a prismatic joint, so the law runs the kernel's general path."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(url="package://drake/examples/multibody/cart_pole/cart_pole.sdf")
    plant.Finalize()
    return plant


def _generic():
    """A chain with rotated joint frames, a -y axis, damping, geared rotors and tilted gravity
    (the kernel tests' generic chain)."""
    from test_kernel import generic_chain

    return generic_chain(unlimited=True)


#: (name, plant factory, task factories): every task the fast path takes.
CASES = [
    ("PA", _pendulum("PA"), [task_space.ActuatedJoints, task_space.PassiveJoints,
                             task_space.ComAngle, task_space.ComAngleLength]),
    ("PAAAA", _pendulum("PAAAA", limited=True), [task_space.ComAngleLength,
                                                 task_space.ComAngle, task_space.PassiveJoints]),
    ("PAPAA", _pendulum("PAPAA"), [task_space.ComAngleLength, task_space.PassiveJoints,
                                   lambda p: task_space.ComAngleLength(p, zero="down")]),
    ("AAAAA", _pendulum("AAAAA"), [task_space.ComAngleLength]),
    ("PAPAP", _pendulum("PAPAP"), [task_space.ComAngleLength]),
    ("generic", _generic, [task_space.ComAngleLength, task_space.ActuatedJoints]),
    ("cart_pole", _cart_pole, [task_space.ActuatedJoints, task_space.PassiveJoints]),
]  # fmt: skip


def _evaluate(ctrl, x, v_des, ref=None):
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx, x)
    ctrl.GetInputPort("v_desired").FixValue(ctx, v_des)
    if ref is not None:
        ctrl.GetInputPort("q2dd_ref").FixValue(ctx, ref)
    return {name: ctrl.GetOutputPort(name).Eval(ctx).copy() for name in PORTS}


def _assert_same(fast, ref, what):
    for name in PORTS:
        a, b = fast[name], ref[name]
        scale = max(1.0, float(np.max(np.abs(b))))
        err = float(np.max(np.abs(a - b)))
        assert err <= TOL * scale, f"{what}, {name}: {a} vs {b} (error {err:.2g})"


def _pair(plant, task, **options):
    fast = TaskSpacePFL(plant, task, **options)
    ref = TaskSpacePFL(plant, task, fast_path=False, **options)
    assert fast.uses_fast_path and not ref.uses_fast_path
    return fast, ref


@pytest.mark.parametrize("name, make_plant, makers", CASES, ids=[c[0] for c in CASES])
def test_fast_path_matches_the_plant_path(name, make_plant, makers):
    """Random states, commands and null-space references, with the default threshold and one
    that damps most states: every port to 1e-12 (relative to the port's scale)."""
    plant = make_plant()
    rng = np.random.default_rng(len(name))
    nx = plant.num_multibody_states()
    for make in makers:
        task = make(plant)
        for options in ({}, {"sigma_threshold": 2.0, "alpha": 0.7}):
            fast, ref = _pair(plant, task, **options)
            l_ = fast.GetInputPort("q2dd_ref").size()
            damped = 0
            for i in range(12):
                x = rng.uniform(-2.0, 2.0, nx)
                v_des = rng.uniform(-3.0, 3.0, task.p)
                q2dd_ref = rng.uniform(-2.0, 2.0, l_) if i % 2 else None
                out = _evaluate(fast, x, v_des, q2dd_ref)
                _assert_same(out, _evaluate(ref, x, v_des, q2dd_ref), f"{name} {options} {x}")
                damped += out["rank_deficient"][0] == 1.0
            if options:
                assert damped >= 1, "the large threshold should damp some states"


@pytest.mark.parametrize("pattern", ["PAAAA", "PAPAA", "AAAAA"])
def test_fast_path_matches_near_rank_loss(pattern):
    """Along a line through the straight-down pose, where σ_min of J̄ goes to 0: below the
    threshold (damped), through it and above it, the two paths agree to 1e-12."""
    plant = robots.make_pendulum_plant(unlimited(pattern))
    task = task_space.ComAngleLength(plant)
    fast, ref = _pair(plant, task)
    n = plant.num_positions()
    direction = np.random.default_rng(1).uniform(-1.0, 1.0, n)
    seen = set()
    for s in (0.0, 1e-9, 1e-6, 1e-4, 1e-3, 1e-2, 0.03, 0.1, 0.3, 0.6, 1.0):
        x = np.r_[s * direction, 0.5 * direction]
        out = _evaluate(fast, x, np.array([1.0, -1.0]))
        _assert_same(out, _evaluate(ref, x, np.array([1.0, -1.0])), f"{pattern} s={s}")
        seen.add(bool(out["rank_deficient"][0]))
    assert seen == {True, False}


def test_fast_path_in_a_closed_loop_matches():
    """Plant + TS-PFL + task PD: the time derivatives with either path are the same."""
    derivatives = []
    for fast_path in (True, False):
        builder = DiagramBuilder()
        plant = builder.AddSystem(MultibodyPlant(0.0))
        robots.add_pendulum(plant, unlimited("PAAAA"))
        plant.Finalize()
        task = task_space.ComAngleLength(plant)
        ctrl = builder.AddSystem(TaskSpacePFL(plant, task, fast_path=fast_path))
        pd = builder.AddSystem(TaskSpacePD(2, kp=25.0, kd=10.0, wrap_angles=(0,)))
        builder.Connect(plant.get_state_output_port(), ctrl.GetInputPort("state"))
        builder.Connect(ctrl.GetOutputPort("y"), pd.GetInputPort("y"))
        builder.Connect(ctrl.GetOutputPort("ydot"), pd.GetInputPort("ydot"))
        builder.Connect(pd.GetOutputPort("v_desired"), ctrl.GetInputPort("v_desired"))
        builder.Connect(ctrl.GetOutputPort("actuation"), plant.get_actuation_input_port())
        builder.ExportInput(pd.GetInputPort("desired"), "desired")
        diagram = builder.Build()
        ctx = diagram.CreateDefaultContext()
        diagram.get_input_port(0).FixValue(ctx, [0.3, 0.8, 0.1, -0.2, 0.0, 0.5])
        plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), [2.0, 0.4, -0.3, 0.2, 0.1])
        derivatives.append(diagram.EvalTimeDerivatives(ctx).CopyToVector())
    np.testing.assert_allclose(derivatives[0], derivatives[1], rtol=0, atol=1e-10)


def test_fast_path_raises_as_the_plant_path():
    """A non-finite state, command or reference, an overflow and rank loss under "raise": the
    fast path hands the state to the plant's path, which raises its own error."""
    plant = robots.make_pendulum_plant("PAAAA")
    task = task_space.ComAngleLength(plant)
    ctrl = TaskSpacePFL(plant, task)
    assert ctrl.uses_fast_path

    def actuation(x, v_des, ref=None, c=ctrl):
        ctx = c.CreateDefaultContext()
        c.GetInputPort("state").FixValue(ctx, x)
        c.GetInputPort("v_desired").FixValue(ctx, v_des)
        if ref is not None:
            c.GetInputPort("q2dd_ref").FixValue(ctx, ref)
        return c.GetOutputPort("actuation").Eval(ctx), ctx

    x = np.r_[0.3 * np.ones(5), np.zeros(5)]
    with pytest.raises(NonFiniteStateError, match=r"indices \[1\]"):
        actuation(np.r_[0.1, np.nan, np.zeros(8)], [1.0, 1.0])
    with pytest.raises(NonFiniteStateError, match="v_desired"):
        actuation(x, [np.inf, 1.0])
    with pytest.raises(NonFiniteStateError, match="q2dd_ref"):
        actuation(x, [1.0, 1.0], [0.0, np.nan, 0.0, 0.0])
    with pytest.raises(NonFiniteTorqueError):
        actuation(np.r_[0.3 * np.ones(5), 1e200 * np.ones(5)], [1.0, 0.0])
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx, np.r_[0.1, np.nan, np.zeros(8)])
    with pytest.raises(NonFiniteStateError):
        ctrl.GetOutputPort("y").Eval(ctx)
    strict = TaskSpacePFL(plant, task, rank_policy="raise")
    assert strict.uses_fast_path
    with pytest.raises(RankLossError, match="σ_min"):
        actuation(np.zeros(10), [1.0, 1.0], c=strict)
    u, _ = actuation(x, [1.0, 1.0], c=strict)  # full rank: no error
    assert np.all(np.isfinite(u))


def _welded_ballast(plant_spec):
    """A pendulum with a massive body welded to the world beside it: Drake's COM counts it,
    the chain's does not."""
    plant = MultibodyPlant(0.0)
    robots.add_pendulum(plant, plant_spec)
    ballast = plant.AddRigidBody(
        "ballast", plant.AddModelInstance("ballast"), SpatialInertia.SolidSphereWithMass(2.0, 0.1)
    )
    plant.WeldFrames(plant.world_frame(), ballast.body_frame(), RigidTransform([0.5, 0, 0]))
    plant.Finalize()
    return plant


def _two_arms():
    """Two links hanging from the world side by side, one driven: a branch, not a chain."""
    plant = MultibodyPlant(0.0)
    joints = []
    for name in ("left", "right"):
        body = plant.AddRigidBody(name, SpatialInertia.SolidSphereWithMass(1.0, 0.1))
        joints.append(
            plant.AddJoint(
                RevoluteJoint(f"{name}_joint", plant.world_frame(), body.body_frame(), [0, 1, 0])
            )
        )
    plant.AddJointActuator("drive", joints[1])
    plant.Finalize()
    return plant


def test_fast_path_applies_only_where_it_computes_the_same_task():
    """Other tasks, subclasses, too many outputs, a world-welded mass in the COM, a
    non-chain plant and the AutoDiffXd copy keep the plant's path; a linear task on the same
    ballasted plant (whose COM does not enter) still takes the fast path."""
    plant = robots.make_pendulum_plant(unlimited("PAPAA"))

    class MyCom(task_space.ComAngleLength):
        pass

    others = [
        task_space.TipAngle(plant),
        task_space.FramePoint(plant, "link_2"),
        task_space.StackedTaskSpace([task_space.ComAngle(plant), task_space.TipAngle(plant)]),
        task_space.ActuatedJoints(plant),  # 3 outputs
        MyCom(plant),
    ]
    for task in others:
        assert not TaskSpacePFL(plant, task).uses_fast_path, type(task).__name__
    ballasted = _welded_ballast(unlimited("PAAAA"))
    assert not TaskSpacePFL(ballasted, task_space.ComAngleLength(ballasted)).uses_fast_path
    assert TaskSpacePFL(ballasted, task_space.PassiveJoints(ballasted)).uses_fast_path
    ctrl = TaskSpacePFL(plant, task_space.ComAngleLength(plant))
    assert ctrl.uses_fast_path
    assert not ctrl.ToAutoDiffXd().uses_fast_path
    two_arms = _two_arms()
    assert not TaskSpacePFL(two_arms, task_space.PassiveJoints(two_arms)).uses_fast_path


def test_both_paths_use_the_parameters_of_the_scratch_context():
    """Both paths evaluate the plant's default parameters as they were when the controller was
    built (the plant path's scratch context); a mass changed in a diagram's context is seen by
    neither, so the two stay equal."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    robots.add_pendulum(plant, unlimited("PAAAA"))
    plant.Finalize()
    task = task_space.ComAngleLength(plant)
    fast = builder.AddSystem(TaskSpacePFL(plant, task))
    ref = builder.AddSystem(TaskSpacePFL(plant, task, fast_path=False))
    for c in (fast, ref):
        builder.Connect(plant.get_state_output_port(), c.GetInputPort("state"))
        builder.ExportInput(c.GetInputPort("v_desired"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositions(pctx, [0.4, 0.3, -0.2, 0.5, 0.1])
    for i in range(2):
        diagram.get_input_port(i).FixValue(ctx, [0.5, 0.2])
    u0 = fast.GetOutputPort("actuation").Eval(fast.GetMyContextFromRoot(ctx)).copy()
    plant.GetBodyByName("link_3").SetMass(pctx, 5.0)
    outs = [c.GetOutputPort("actuation").Eval(c.GetMyContextFromRoot(ctx)) for c in (fast, ref)]
    np.testing.assert_allclose(outs[0], outs[1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(outs[0], u0)
