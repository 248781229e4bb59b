"""Scalar conversion of the control systems: closed loops holding TaskSpacePFL linearized by
Drake (Linearize, FirstOrderTaylorApproximation, ToAutoDiffXd) against finite differences and
against the exact structure of collocated PFL; what a converted copy is built on; Symbolic
where the laws have a symbolic form, and a clear refusal where they do not."""

import math

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.plant import MultibodyPlant, MultibodyPlant_
from pydrake.symbolic import Expression, Polynomial, Variable
from pydrake.systems.framework import DiagramBuilder, InputPortSelection, OutputPortSelection
from pydrake.systems.primitives import (
    ConstantVectorSource,
    FirstOrderTaylorApproximation,
    Linearize,
)
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake import robots, task_space
from tspfl_drake.control import (
    BalanceController,
    PosturePD,
    PostureTrackingPD,
    TaskSpacePD,
    TaskSpacePFL,
    TimeSwitch,
    TvlqrController,
    balance,
    design_tvlqr,
)
from tspfl_drake.control.task_space import TaskOutput

KP, KD = 25.0, 10.0


def spec_of(pattern: str) -> robots.PendulumSpec:
    """The paper's pendulum (the Acrobot for PA) without torque limit: Drake's clamp would
    hide the linear terms."""
    base = robots.acrobot_spec() if pattern == "PA" else robots.paper_pendulum(pattern)
    return robots.PendulumSpec(
        pattern=pattern,
        masses=base.masses,
        lengths=base.lengths,
        inertias=base.inertias,
        torque_limit=math.inf,
        joint_limit=base.joint_limit,
    )


def upright(n: int) -> np.ndarray:
    x = np.zeros(2 * n)
    x[0] = math.pi
    return x


def closed_loop(pattern, make_task, *, kp=KP, kd=KD, y_desired_at=None, export_v=False):
    """plant + TaskSpacePFL + TaskSpacePD holding y_d = y(y_desired_at) (or v_desired exported
    as the diagram's input, no PD)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    robots.add_pendulum(plant, spec_of(pattern))
    plant.Finalize()
    task = make_task(plant)
    ctrl = builder.AddNamedSystem("tspfl", TaskSpacePFL(plant, task))
    builder.Connect(plant.get_state_output_port(), ctrl.GetInputPort("state"))
    builder.Connect(ctrl.GetOutputPort("actuation"), plant.get_actuation_input_port())
    if export_v:
        builder.ExportInput(ctrl.GetInputPort("v_desired"), "v_desired")
    else:
        pd = builder.AddSystem(TaskSpacePD(task.p, kp=kp, kd=kd))
        ctx = plant.CreateDefaultContext()
        plant.SetPositionsAndVelocities(ctx, y_desired_at)
        y_d = task.Eval(plant, ctx)[0]
        src = builder.AddSystem(ConstantVectorSource(np.r_[y_d, np.zeros(2 * task.p)]))
        builder.Connect(ctrl.GetOutputPort("y"), pd.GetInputPort("y"))
        builder.Connect(ctrl.GetOutputPort("ydot"), pd.GetInputPort("ydot"))
        builder.Connect(src.get_output_port(), pd.GetInputPort("desired"))
        builder.Connect(pd.GetOutputPort("v_desired"), ctrl.GetInputPort("v_desired"))
    builder.ExportOutput(ctrl.GetOutputPort("y"), "y")
    return builder.Build(), plant, ctrl


def xdot(diagram, x, u=None):
    ctx = diagram.CreateDefaultContext()
    ctx.SetContinuousState(x)
    if u is not None:
        diagram.get_input_port(0).FixValue(ctx, u)
    return diagram.EvalTimeDerivatives(ctx).CopyToVector()


def central_difference(f, z, eps=1e-6):
    return np.column_stack([(f(z + eps * e) - f(z - eps * e)) / (2 * eps) for e in np.eye(len(z))])


def linearize_closed_loop(diagram, x):
    ctx = diagram.CreateDefaultContext()
    ctx.SetContinuousState(x)
    return Linearize(
        diagram,
        ctx,
        input_port_index=InputPortSelection.kNoInput,
        output_port_index=OutputPortSelection.kNoOutput,
        equilibrium_check_tolerance=1e-9,
    ).A()


@pytest.mark.parametrize(
    "pattern, make_task",
    [
        ("PA", task_space.TipAngle),
        ("PA", task_space.PassiveJoints),
        ("PAAAA", task_space.ComAngle),
        ("PAPAA", task_space.ComAngle),
    ],
    ids=["acrobot_tip", "acrobot_noncollocated", "PAAAA_com_angle", "PAPAA_com_angle"],
)
def test_closed_loop_linearization_at_upright_matches_finite_differences(pattern, make_task):
    """Drake's Linearize of plant + TS-PFL + task PD at the upright equilibrium (its check
    passes at 1e-9) equals central differences of the double diagram's time derivatives."""
    n = len(pattern)
    x_eq = upright(n)
    diagram, _, _ = closed_loop(pattern, make_task, y_desired_at=x_eq)
    A = linearize_closed_loop(diagram, x_eq)
    A_fd = central_difference(lambda x: xdot(diagram, x), x_eq)
    assert np.max(np.abs(A - A_fd)) < 1e-6 * np.max(np.abs(A))
    assert np.array_equal(A[:n], np.hstack([np.zeros((n, n)), np.eye(n)]))  # q̇ = v


@pytest.mark.parametrize("pattern", ["PA", "PAAAA", "PAPAP"])
def test_collocated_closed_loop_has_the_task_double_integrator_structure(pattern):
    """With y = q2, ÿ = v = −Kp (q2 − q2*) − Kd q̇2 exactly: the actuated rows of the
    linearized closed loop are [−Kp, −Kd] on (q2, v2) and zero elsewhere, to round-off, for
    per-joint gains; the passive rows are the zero dynamics (checked against differences)."""
    n = len(pattern)
    x_eq = upright(n)
    act = np.flatnonzero([c == "A" for c in pattern])
    kp = np.linspace(16.0, 36.0, len(act))
    kd = np.linspace(8.0, 12.0, len(act))
    diagram, _, _ = closed_loop(pattern, task_space.ActuatedJoints, kp=kp, kd=kd, y_desired_at=x_eq)
    A = linearize_closed_loop(diagram, x_eq)
    want = np.zeros((len(act), 2 * n))
    want[:, act] = -np.diag(kp)
    want[:, n + act] = -np.diag(kd)
    assert np.max(np.abs(A[n + act] - want)) < 1e-12 * np.max(np.abs(kp))
    assert np.array_equal(A[:n], np.hstack([np.zeros((n, n)), np.eye(n)]))
    passive = np.flatnonzero([c == "P" for c in pattern])
    A_fd = central_difference(lambda x: xdot(diagram, x), x_eq)
    assert np.max(np.abs(A[n + passive] - A_fd[n + passive])) < 1e-6 * np.max(np.abs(A))


def _state_with(plant, task, *, damped: bool, seed0: int = 0):
    """A deterministic state where TS-PFL's damping is on (or off), σ_min away from 0."""
    ctrl = TaskSpacePFL(plant, task)
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("v_desired").FixValue(ctx, np.zeros(task.p))
    for seed in range(seed0, seed0 + 2000):
        x = np.random.default_rng(seed).uniform(-2.0, 2.0, plant.num_multibody_states())
        ctrl.GetInputPort("state").FixValue(ctx, x)
        sigma = ctrl.GetOutputPort("sigma_min").Eval(ctx)[0]
        if (2e-3 < sigma < 8e-3) if damped else (sigma > 0.05):
            return x
    raise AssertionError("no such state")


@pytest.mark.parametrize("damped", [False, True], ids=["full_rank", "damped"])
def test_first_order_taylor_of_the_loop_matches_finite_differences(damped):
    """FirstOrderTaylorApproximation of plant + TS-PFL (COM angle and length, v_desired as the
    input) at a moving state: A, B and f0 against central differences, with the damped
    pseudo-inverse switched off and on (σ_min's own derivative enters λ² there)."""
    diagram, plant, _ = closed_loop("PAAAA", task_space.ComAngleLength, export_v=True)
    x0 = _state_with(plant, task_space.ComAngleLength(plant), damped=damped)
    v0 = np.array([0.7, -1.3])
    ctx = diagram.CreateDefaultContext()
    ctx.SetContinuousState(x0)
    diagram.get_input_port(0).FixValue(ctx, v0)
    lin = FirstOrderTaylorApproximation(
        diagram,
        ctx,
        input_port_index=diagram.get_input_port(0).get_index(),
        output_port_index=OutputPortSelection.kNoOutput,
    )
    A_fd = central_difference(lambda x: xdot(diagram, x, v0), x0)
    B_fd = central_difference(lambda v: xdot(diagram, x0, v), v0)
    scale = np.max(np.abs(lin.A()))
    assert np.max(np.abs(lin.A() - A_fd)) < 1e-6 * scale
    assert np.max(np.abs(lin.B() - B_fd)) < 1e-6 * np.max(np.abs(lin.B()))
    affine = lin.A() @ x0 + lin.B() @ v0 + lin.f0()  # ẋ ≈ A x + B u + f0, exact at (x0, v0)
    assert np.max(np.abs(affine - xdot(diagram, x0, v0))) < 1e-12 * scale * np.max(np.abs(x0))


def test_converted_controller_is_built_on_the_plants_own_conversion():
    """diagram.ToAutoDiffXd(): the converted TaskSpacePFL evaluates an AutoDiffXd plant made by
    the plant's own scalar conversion, with its task rebuilt on that plant; it has the same
    model as the converted diagram's plant, the double controller's values, and derivatives
    equal to differences of the double controller."""
    diagram, plant, ctrl = closed_loop("PAPAA", task_space.ComAngleLength, export_v=True)
    converted = diagram.ToAutoDiffXd()
    ctrl_ad = converted.GetSubsystemByName("tspfl")
    assert isinstance(ctrl_ad.plant, MultibodyPlant_[AutoDiffXd])
    assert type(ctrl_ad.task) is task_space.ComAngleLength and ctrl_ad.task.plant is ctrl_ad.plant
    plant_ad = converted.GetSystems()[0]
    assert isinstance(plant_ad, MultibodyPlant_[AutoDiffXd])

    x = np.random.default_rng(5).uniform(-2.0, 2.0, 10)

    def mass_matrix(p):
        c = p.CreateDefaultContext()
        p.SetPositionsAndVelocities(c, InitializeAutoDiff(x).ravel())
        return p.CalcMassMatrix(c).ravel()

    M_ctrl, M = mass_matrix(ctrl_ad.plant), mass_matrix(plant_ad)  # the same model
    assert np.array_equal(ExtractValue(M_ctrl), ExtractValue(M))
    assert np.array_equal(ExtractGradient(M_ctrl), ExtractGradient(M))

    v = np.array([0.4, -0.9])
    ctx, ctx_ad = ctrl.CreateDefaultContext(), ctrl_ad.CreateDefaultContext()

    def torque(z):
        ctrl.GetInputPort("state").FixValue(ctx, z[:10])
        ctrl.GetInputPort("v_desired").FixValue(ctx, z[10:])
        return ctrl.GetOutputPort("actuation").Eval(ctx).copy()

    z = np.r_[x, v]
    z_ad = InitializeAutoDiff(z).ravel()
    ctrl_ad.GetInputPort("state").FixValue(ctx_ad, z_ad[:10])
    ctrl_ad.GetInputPort("v_desired").FixValue(ctx_ad, z_ad[10:])
    u_ad = ctrl_ad.GetOutputPort("actuation").Eval(ctx_ad)
    u = torque(z)
    assert np.max(np.abs(ExtractValue(u_ad).ravel() - u)) < 1e-12 * (1.0 + np.max(np.abs(u)))
    G_fd = central_difference(torque, z)
    G = ExtractGradient(u_ad)
    assert np.max(np.abs(G - G_fd)) < 1e-6 * np.max(np.abs(G))
    # And back: the double copy of the AutoDiffXd controller gives the same torques.
    back = ctrl_ad.ToScalarType[float]()
    ctx_b = back.CreateDefaultContext()
    back.GetInputPort("state").FixValue(ctx_b, x)
    back.GetInputPort("v_desired").FixValue(ctx_b, v)
    assert np.array_equal(back.GetOutputPort("actuation").Eval(ctx_b), u)


def test_null_space_term_and_outputs_carry_derivatives():
    """Theorem 2's α (I − J̄⁺J̄) q̈2_ref under AutoDiffXd: d u / d q̈2_ref and the derivative of
    σ_min against differences of the double controller."""
    plant = robots.make_pendulum_plant(spec_of("PAAAA"))
    ctrl = TaskSpacePFL(plant, task_space.ComAngleLength(plant), alpha=0.5)
    ctrl_ad = ctrl.ToAutoDiffXd()
    x = _state_with(plant, ctrl.task, damped=False, seed0=7)
    ref = np.array([1.0, -2.0, 0.5, 3.0])
    ctx, ctx_ad = ctrl.CreateDefaultContext(), ctrl_ad.CreateDefaultContext()

    def outputs(z):
        ctrl.GetInputPort("state").FixValue(ctx, z[:10])
        ctrl.GetInputPort("v_desired").FixValue(ctx, [1.0, 0.5])
        ctrl.GetInputPort("q2dd_ref").FixValue(ctx, z[10:])
        u = ctrl.GetOutputPort("actuation").Eval(ctx)
        return np.r_[u, ctrl.GetOutputPort("sigma_min").Eval(ctx)]

    z = np.r_[x, ref]
    z_ad = InitializeAutoDiff(z).ravel()
    ctrl_ad.GetInputPort("state").FixValue(ctx_ad, z_ad[:10])
    ctrl_ad.GetInputPort("v_desired").FixValue(ctx_ad, [AutoDiffXd(1.0), AutoDiffXd(0.5)])
    ctrl_ad.GetInputPort("q2dd_ref").FixValue(ctx_ad, z_ad[10:])
    out_ad = np.r_[
        ctrl_ad.GetOutputPort("actuation").Eval(ctx_ad),
        ctrl_ad.GetOutputPort("sigma_min").Eval(ctx_ad),
    ]
    G = ExtractGradient(out_ad)
    G_fd = central_difference(outputs, z)
    assert np.max(np.abs(G - G_fd)) < 1e-6 * np.max(np.abs(G))
    assert np.max(np.abs(G[:4, 10:])) > 1e-3  # the null-space term does move the torque


def test_balance_controller_closes_the_upright_loop_exactly():
    """plant + BalanceController converted and linearized at the upright pose: A − B K of
    the LQR design (the clamp is inactive at the equilibrium)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(robots.make_pendulum_plant("PAAAA"))
    lqr = balance.upright_lqr(plant)
    ctrl = builder.AddSystem(BalanceController(lqr))
    builder.Connect(plant.get_state_output_port(), ctrl.get_input_port())
    builder.Connect(ctrl.get_output_port(), plant.get_actuation_input_port())
    A = linearize_closed_loop(builder.Build(), lqr.x_star)
    want = lqr.A - lqr.B @ lqr.K
    assert np.max(np.abs(A - want)) < 1e-10 * np.max(np.abs(want))


def _constant_trajectory(value, duration: float) -> PiecewisePolynomial:
    v = np.asarray(value, float).reshape(-1, 1)
    return PiecewisePolynomial.FirstOrderHold([0.0, duration], np.hstack([v, v]))


def test_tvlqr_controller_and_time_switch_pass_derivatives():
    """TvlqrController_[AutoDiffXd]: d u / d x = −K(t); TimeSwitch_[AutoDiffXd] passes the
    derivatives of the input it selects."""
    plant = robots.make_pendulum_plant("AAAAA")
    n = 5
    x_star = upright(n)
    x0 = _constant_trajectory(x_star, 1.0)
    u0 = _constant_trajectory(np.zeros(n), 1.0)
    design = design_tvlqr(plant, x0, u0, final_cost="running")
    ctrl = TvlqrController(design).ToAutoDiffXd()
    ctx = ctrl.CreateDefaultContext()
    ctx.SetTime(0.5)
    x = x_star + np.random.default_rng(1).uniform(-0.1, 0.1, 2 * n)
    ctrl.get_input_port().FixValue(ctx, InitializeAutoDiff(x).ravel())
    G = ExtractGradient(ctrl.get_output_port().Eval(ctx))
    assert np.max(np.abs(G + design.gain(0.5))) < 1e-12 * np.max(np.abs(G))

    switch = TimeSwitch(2, 1.0).ToAutoDiffXd()
    sctx = switch.CreateDefaultContext()
    a, b = InitializeAutoDiff(np.array([1.0, 2.0, 3.0, 4.0])).ravel().reshape(2, 2)
    switch.GetInputPort("before").FixValue(sctx, a)
    switch.GetInputPort("after").FixValue(sctx, b)
    for t, want in ((0.5, a), (1.5, b)):
        sctx.SetTime(t)
        out = switch.get_output_port().Eval(sctx)
        assert np.array_equal(ExtractGradient(out), ExtractGradient(want))


def test_pd_laws_are_symbolic():
    """TaskSpacePD, PosturePD and PostureTrackingPD under Expression: their outputs are the
    affine laws in the symbolic inputs, equal to the double systems at any numbers; a wrapped
    angle error is Drake's symbolic floor, equal to the double wrap at errors beyond ±π."""
    plant = robots.make_pendulum_plant("PAPAA")
    rng = np.random.default_rng(2)
    cases = [
        (TaskSpacePD(2, kp=[25.0, 9.0], kd=[[10.0, 1.0], [1.0, 6.0]]), "v_desired"),
        (PosturePD(plant, [0.1, -0.2, 0.3], kp=4.0, kd=2.0), "q2dd_ref"),
        (PostureTrackingPD(plant, kp=4.0, kd=2.0), "q2dd_ref"),
        (TaskSpacePD(2, kp=25.0, kd=10.0, wrap_angles=(0,)), "v_desired"),
    ]
    for system, out_name in cases:
        wraps = out_name == "v_desired" and len(system._wrap) > 0
        sym = system.ToSymbolic()
        ctx, sctx = system.CreateDefaultContext(), sym.CreateDefaultContext()
        env = {}
        for i in range(system.num_input_ports()):
            port = system.get_input_port(i)
            xs = [Variable(f"{port.get_name()}_{k}") for k in range(port.size())]
            vals = rng.uniform(-1.0, 1.0, port.size()) * (20.0 if wraps else 1.0)
            env.update(zip(xs, vals, strict=True))
            sym.get_input_port(i).FixValue(sctx, [Expression(v) for v in xs])
            port.FixValue(ctx, vals)
        out = sym.GetOutputPort(out_name).Eval(sctx)
        got = np.array([e.Evaluate(env) for e in out])
        assert np.max(np.abs(got - system.GetOutputPort(out_name).Eval(ctx))) < 1e-14
        if wraps:
            assert "floor" in str(out[0]) and Polynomial(out[1]).TotalDegree() == 1
        else:
            assert all(Polynomial(e).TotalDegree() == 1 for e in out)


def test_task_outputs_are_symbolic():
    """TaskOutput under Expression: y = q2 and ẏ = v2 exactly for the actuated joints; for the
    COM angle and length (atan2 unwrapped with Drake's symbolic floor) and the tip angle, the
    expressions evaluate to the double outputs, also a turn and more away from hanging."""
    plant = robots.make_pendulum_plant("PAPAA")
    xs = [Variable(f"x_{i}") for i in range(10)]
    out = TaskOutput(plant, task_space.ActuatedJoints(plant)).ToSymbolic()
    ctx = out.CreateDefaultContext()
    out.get_input_port().FixValue(ctx, [Expression(v) for v in xs])
    y, ydot = out.GetOutputPort("y").Eval(ctx), out.GetOutputPort("ydot").Eval(ctx)
    for e, v in zip(y, [xs[1], xs[3], xs[4]], strict=True):
        assert e.EqualTo(Expression(v))
    for e, v in zip(ydot, [xs[6], xs[8], xs[9]], strict=True):
        assert e.Expand().EqualTo(Expression(v))
    for make in (task_space.ComAngleLength, task_space.TipAngle):
        double = TaskOutput(plant, make(plant))
        sym = double.ToSymbolic()
        ctx, sctx = double.CreateDefaultContext(), sym.CreateDefaultContext()
        sym.get_input_port().FixValue(sctx, [Expression(v) for v in xs])
        y, ydot = sym.GetOutputPort("y").Eval(sctx), sym.GetOutputPort("ydot").Eval(sctx)
        for q0 in (0.3, 2.0 * math.pi + 2.5, -7.0):
            x = np.r_[q0, np.random.default_rng(3).uniform(-1.0, 1.0, 9)]
            env = dict(zip(xs, x, strict=True))
            double.get_input_port().FixValue(ctx, x)
            for port, exprs in (("y", y), ("ydot", ydot)):
                got = np.array([e.Evaluate(env) for e in exprs])
                want = double.GetOutputPort(port).Eval(ctx)
                assert np.max(np.abs(got - want)) < 1e-12 * (1 + np.max(np.abs(want))), port


def test_tspfl_declares_no_symbolic_conversion():
    """TaskSpacePFL's rank policy branches on the value of σ_min: no Expression conversion."""
    plant = robots.make_pendulum_plant("PAPAA")
    ctrl = TaskSpacePFL(plant, task_space.ActuatedJoints(plant))
    assert ctrl.ToSymbolicMaybe() is None
    with pytest.raises(RuntimeError, match="does not support scalar conversion"):
        ctrl.ToSymbolic()


def test_the_default_instantiation_is_pydrake_s_and_leaves_pydrake_as_it_was():
    """default_instantiation gives what ``template[None]`` gives through pydrake's own module
    lookup: the class, its module and its scalar-conversion methods; pydrake's lookup is
    restored afterwards, and a converted copy still works."""
    import sys

    import pydrake.common.cpp_template as cpp_template
    from pydrake.systems.framework import LeafSystem_
    from pydrake.systems.scalar_conversion import TemplateSystem

    from tspfl_drake.control import scalars

    def make(name):
        @TemplateSystem.define(name, scope=sys.modules[__name__])
        def template(T):
            class Impl(LeafSystem_[T]):
                def _construct(self, converter=None):
                    LeafSystem_[T].__init__(self, converter)
                    self.DeclareVectorOutputPort("y", 1, lambda c, out: out.SetAtIndex(0, 2.0))

                def _construct_copy(self, other, converter=None):
                    Impl._construct(self, converter=converter)

            return Impl

        return template

    lookup = cpp_template._get_module_from_stack
    fast, slow = make("FastProbe_"), make("SlowProbe_")
    fast_cls, slow_cls = scalars.default_instantiation(fast), slow[None]
    assert cpp_template._get_module_from_stack is lookup
    assert fast_cls is fast[float] and slow_cls is slow[float]
    for cls in (fast_cls, slow_cls):
        assert cls.__module__ == __name__
        assert cls.ToScalarType._scope is slow_cls.ToScalarType._scope
    system = fast_cls().ToAutoDiffXd()
    context = system.CreateDefaultContext()
    assert system.get_output_port(0).Eval(context)[0].value() == 2.0
