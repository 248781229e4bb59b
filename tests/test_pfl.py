"""The TaskSpacePFL controller: Theorems 1 and 2 checked on the plant, its special cases, its
rank policy and its refusal of bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from tspfl_drake import robots, task_space
from tspfl_drake.control import PlantTerms, TaskSpacePFL, solve_tspfl
from tspfl_drake.errors import NoActuatorsError, NonFiniteStateError, RankLossError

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


def closed_loop(plant_spec, make_task, **options):
    """Diagram plant + TaskSpacePFL with the controller's actuation into the plant."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    robots.add_pendulum(plant, plant_spec)
    plant.Finalize()
    task = make_task(plant)
    ctrl = builder.AddSystem(TaskSpacePFL(plant, task, **options))
    builder.Connect(plant.get_state_output_port(), ctrl.GetInputPort("state"))
    builder.Connect(ctrl.GetOutputPort("actuation"), plant.get_actuation_input_port())
    builder.ExportInput(ctrl.GetInputPort("v_desired"), "v_desired")
    builder.ExportInput(ctrl.GetInputPort("q2dd_ref"), "q2dd_ref")
    diagram = builder.Build()
    return diagram, plant, ctrl, task


def achieved_task_acceleration(diagram, plant, task, x, v_des, q2dd_ref=None):
    ctx = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(ctx, v_des)
    if q2dd_ref is not None:
        diagram.get_input_port(1).FixValue(ctx, q2dd_ref)
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositionsAndVelocities(pctx, x)
    xdot = diagram.EvalTimeDerivatives(ctx).get_vector().CopyToVector()
    vdot = xdot[plant.num_positions() :]
    _, J, Jdv = task.Eval(plant, pctx)
    return J @ vdot + Jdv, vdot, ctx


# ---------------------------------------------------------------------------------------------
# Jacobians of every task space against finite differences.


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


# ---------------------------------------------------------------------------------------------
# Theorem 1: ÿ = v in closed loop; Theorem 2: the null-space term leaves ÿ unchanged.


@pytest.mark.parametrize("pattern", PATTERNS)
def test_closed_loop_task_acceleration_equals_command(pattern):
    make = task_space.TipAngle if pattern == "PA" else task_space.ComAngleLength
    assert ydd_matches_command(pattern, make, seed=2, states=60) >= 50


def ydd_matches_command(pattern, make, *, seed: int, states: int) -> int:
    """Asserts ÿ = v to 1e-8 through the closed loop (the plant's EvalTimeDerivatives) at
    random states where σ_min(J̄) >= 1e-2; returns how many states were checked."""
    diagram, plant, ctrl, task = closed_loop(unlimited(pattern), make)
    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(states):
        x = random_state(rng, plant)
        v_des = rng.uniform(-5.0, 5.0, task.p)
        ydd, _, ctx = achieved_task_acceleration(diagram, plant, task, x, v_des)
        sigma = ctrl.GetOutputPort("sigma_min").Eval(ctrl.GetMyContextFromRoot(ctx))[0]
        if sigma < 1e-2:
            continue
        checked += 1
        assert np.max(np.abs(ydd - v_des)) <= 1e-8 * max(1.0, np.max(np.abs(v_des))), (x, ydd)
    return checked


@pytest.mark.parametrize("pattern", ["AAAAA", "PAAAA", "PAPAA"])
def test_theorem2_null_space_changes_q2dd_not_ydd(pattern):
    diagram, plant, ctrl, task = closed_loop(unlimited(pattern), task_space.ComAngleLength)
    rng = np.random.default_rng(3)
    l_ = plant.num_actuators()
    for _ in range(20):
        x = random_state(rng, plant)
        v_des = rng.uniform(-5.0, 5.0, 2)
        ydd0, vdot0, _ = achieved_task_acceleration(diagram, plant, task, x, v_des, np.zeros(l_))
        ref = rng.uniform(-20.0, 20.0, l_)
        ydd1, vdot1, ctx = achieved_task_acceleration(diagram, plant, task, x, v_des, ref)
        if ctrl.GetOutputPort("sigma_min").Eval(ctrl.GetMyContextFromRoot(ctx))[0] < 1e-2:
            continue
        assert np.max(np.abs(ydd1 - ydd0)) < 1e-8 * 20.0
        assert np.max(np.abs(vdot1 - vdot0)) > 1e-3  # the secondary task does act


def _dynamics(plant, x):
    terms = PlantTerms(plant, task_space.ActuatedJoints(plant))
    terms.Set(x)
    M, h = terms.Dynamics()
    return M, h, terms.actuated


@pytest.mark.parametrize("pattern", ["PA", "PAAAA", "PAPAP"])
def test_collocated_task_reproduces_collocated_pfl_torque(pattern):
    diagram, plant, ctrl, task = closed_loop(unlimited(pattern), task_space.ActuatedJoints)
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = random_state(rng, plant)
        v = rng.uniform(-5.0, 5.0, task.p)
        ctx = diagram.CreateDefaultContext()
        diagram.get_input_port(0).FixValue(ctx, v)
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), x)
        tau = ctrl.GetOutputPort("actuation").Eval(ctrl.GetMyContextFromRoot(ctx))
        M, h, a = _dynamics(plant, x)
        p_ = ~a
        M11, M12, M21, M22 = M[np.ix_(p_, p_)], M[np.ix_(p_, a)], M[np.ix_(a, p_)], M[np.ix_(a, a)]
        # Sec. III-A: τ = −M21 M11⁻¹(M12 v + h1) + M22 v + h2.
        tau_ref = -M21 @ np.linalg.solve(M11, M12 @ v + h[p_]) + M22 @ v + h[a]
        assert np.allclose(tau, tau_ref, rtol=1e-10, atol=1e-10)
        assert ctrl.GetOutputPort("sigma_min").Eval(ctrl.GetMyContextFromRoot(ctx))[0] == (
            pytest.approx(1.0)
        )


@pytest.mark.parametrize("pattern", ["PA", "PAPA"])
def test_noncollocated_task_reproduces_eq10_and_strong_inertial_coupling(pattern):
    diagram, plant, ctrl, task = closed_loop(unlimited(pattern), task_space.PassiveJoints)
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = random_state(rng, plant)
        v = rng.uniform(-3.0, 3.0, task.p)
        ctx = diagram.CreateDefaultContext()
        diagram.get_input_port(0).FixValue(ctx, v)
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), x)
        cctx = ctrl.GetMyContextFromRoot(ctx)
        q2dd = ctrl.GetOutputPort("q2dd").Eval(cctx)
        M, h, a = _dynamics(plant, x)
        p_ = ~a
        M11, M12 = M[np.ix_(p_, p_)], M[np.ix_(p_, a)]
        q2dd_ref = -np.linalg.pinv(M12) @ (M11 @ v + h[p_])  # eq. (10)
        assert np.allclose(q2dd, q2dd_ref, rtol=1e-9, atol=1e-9)
        # Rank condition (5) for y = q1 is rank(M12) = l: σ_min(J̄) = σ_min(M11⁻¹ M12).
        s = np.linalg.svd(np.linalg.solve(M11, M12), compute_uv=False)[-1]
        assert ctrl.GetOutputPort("sigma_min").Eval(cctx)[0] == pytest.approx(s, rel=1e-9)


def test_rank_loss_is_flagged_with_finite_outputs_or_raises():
    # Hanging straight down, the COM distance is stationary: J̄ loses rank.
    diagram, plant, ctrl, task = closed_loop(unlimited("PAAAA"), task_space.ComAngleLength)
    ctx = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(ctx, [1.0, 1.0])
    cctx = ctrl.GetMyContextFromRoot(ctx)
    for name in ("actuation", "q2dd", "sigma_min", "effort_ratio", "y", "ydot"):
        assert np.all(np.isfinite(ctrl.GetOutputPort(name).Eval(cctx))), name
    assert ctrl.GetOutputPort("sigma_min").Eval(cctx)[0] < 1e-12
    assert ctrl.GetOutputPort("rank_deficient").Eval(cctx)[0] == 1.0
    # Away from the singular pose the flag is down.
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), [0.3, 0.5, -0.4, 0.3, 0.2])
    assert ctrl.GetOutputPort("rank_deficient").Eval(cctx)[0] == 0.0

    diagram, plant, ctrl, _ = closed_loop(
        unlimited("PAAAA"), task_space.ComAngleLength, rank_policy="raise"
    )
    ctx = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(ctx, [1.0, 1.0])
    with pytest.raises(RankLossError, match="σ_min"):
        ctrl.GetOutputPort("actuation").Eval(ctrl.GetMyContextFromRoot(ctx))


def test_nan_state_or_command_raises():
    # Fed straight to the controller: Drake's own SetPositions would abort on NaN.
    plant = robots.make_pendulum_plant("PAAAA")
    ctrl = TaskSpacePFL(plant, task_space.ComAngleLength(plant))
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx, [0.1, np.nan, 0, 0, 0, 0, 0, 0, 0, 0])
    ctrl.GetInputPort("v_desired").FixValue(ctx, [1.0, 1.0])
    with pytest.raises(NonFiniteStateError, match=r"indices \[1\]"):
        ctrl.GetOutputPort("actuation").Eval(ctx)
    with pytest.raises(NonFiniteStateError):
        ctrl.GetOutputPort("y").Eval(ctx)
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx, np.zeros(10))
    ctrl.GetInputPort("v_desired").FixValue(ctx, [np.inf, 1.0])
    with pytest.raises(NonFiniteStateError, match="v_desired"):
        ctrl.GetOutputPort("actuation").Eval(ctx)


def test_effort_ratio_reports_demand_beyond_the_limit():
    # The shipped PAAAA has a 2 N m limit (Drake clamps); the controller still reports demand.
    plant = robots.make_pendulum_plant("PAAAA")
    ctrl = TaskSpacePFL(plant, task_space.ComAngleLength(plant))
    ctx = ctrl.CreateDefaultContext()
    x = np.array([0.4, 0.3, 0.2, 0.1, 0.1, 0, 0, 0, 0, 0])
    ctrl.GetInputPort("state").FixValue(ctx, x)
    ctrl.GetInputPort("v_desired").FixValue(ctx, [200.0, 0.0])
    tau = ctrl.GetOutputPort("actuation").Eval(ctx)
    ratio = ctrl.GetOutputPort("effort_ratio").Eval(ctx)[0]
    assert ratio == pytest.approx(np.max(np.abs(tau)) / 2.0)
    assert ratio > 1.0


def test_no_actuators_rejected():
    plant = robots.make_pendulum_plant(robots.PendulumSpec(pattern="PP"))
    with pytest.raises(NoActuatorsError):
        TaskSpacePFL(plant, task_space.ComAngle(plant))


def _user_tip_height(plant):
    """A UserTaskSpace from callables: the tip's height (world z), built from Drake's frame
    kinematics, as a user outside the library would write it."""
    from pydrake.multibody.tree import JacobianWrtVariable

    tip = plant.GetFrameByName("tip")
    world = plant.world_frame()

    def f(plant, ctx):
        return [tip.CalcPoseInWorld(ctx).translation()[2]]

    def jac(plant, ctx):
        J = plant.CalcJacobianTranslationalVelocity(
            ctx, JacobianWrtVariable.kV, tip, np.zeros(3), world, world
        )
        return J[2:3]

    def jdv(plant, ctx):
        a = plant.CalcBiasTranslationalAcceleration(
            ctx, JacobianWrtVariable.kV, tip, np.zeros(3), world, world
        )
        return [a[2, 0]]

    return task_space.UserTaskSpace(1, f, jac, jdv, names=["tip_z"])


@pytest.mark.parametrize(
    "pattern, make",
    [
        ("PAPAA", task_space.ActuatedJoints),  # collocated PFL (J̄ = I)
        ("PAAAA", task_space.PassiveJoints),  # non-collocated PFL, eq. (10)
        ("PAPAA", task_space.PassiveJoints),  # two passive joints driven by three actuators
        ("PAAAA", _user_tip_height),  # a user task from callables
        ("PAAAA", lambda p: task_space.FramePoint(p, "link_3", [0.0, 0.0, -0.1])),
        (
            "PAPAA",
            lambda p: task_space.StackedTaskSpace(
                [task_space.ComAngle(p), task_space.TipAngle(p, zero="up")]
            ),
        ),
    ],
    ids=[
        "collocated",
        "noncollocated_PAAAA",
        "noncollocated_PAPAA",
        "user_task",
        "frame_point",
        "stacked",
    ],
)
def test_closed_loop_special_cases_achieve_the_command(pattern, make):
    """ÿ = v through the plant (EvalTimeDerivatives of the closed-loop diagram), to 1e-8, for
    the collocated and non-collocated special cases, a user-defined task, a point on a link
    and a stack of two tasks."""
    checked = ydd_matches_command(pattern, make, seed=7, states=40)
    assert checked >= 20, checked


def test_bad_gains_and_overflow_raise_instead_of_nan_torques():
    from tspfl_drake.errors import NonFiniteTorqueError

    plant = robots.make_pendulum_plant("PAAAA")
    task = task_space.ComAngleLength(plant)
    for bad in (dict(sigma_threshold=np.nan), dict(sigma_threshold=0.0), dict(alpha=np.inf)):
        with pytest.raises(ValueError, match="alpha|sigma_threshold"):
            TaskSpacePFL(plant, task, **bad)
    ctrl = TaskSpacePFL(plant, task)
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx, np.r_[0.3 * np.ones(5), 1e200 * np.ones(5)])
    ctrl.GetInputPort("v_desired").FixValue(ctx, [1.0, 0.0])
    with pytest.raises(NonFiniteTorqueError):
        ctrl.GetOutputPort("actuation").Eval(ctx)
    nan_task = task_space.UserTaskSpace(
        1,
        lambda p, c: [0.0],
        lambda p, c: np.ones((1, 5)),
        lambda p, c: [np.nan],
    )
    ctrl = TaskSpacePFL(plant, nan_task)
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("state").FixValue(ctx, np.r_[0.3 * np.ones(5), np.zeros(5)])
    ctrl.GetInputPort("v_desired").FixValue(ctx, [1.0])
    with pytest.raises(NonFiniteTorqueError, match="Jdotv"):
        ctrl.GetOutputPort("actuation").Eval(ctx)


def test_no_port_carries_a_task_that_returns_nan():
    """A user task returning NaN in y or J past q0 = 0.5: TaskSpacePFL's y, ydot and actuation
    and TaskOutput's y and ydot raise NonFiniteTaskError naming what is not finite (they used
    to put NaN on y or ydot, and a PD law fed by them blamed its own output); below it, the
    ports are finite."""
    from tspfl_drake.control.task_space import TaskOutput
    from tspfl_drake.errors import NonFiniteTaskError

    plant = robots.make_pendulum_plant("PAAAA")

    def past(p, c):
        return p.GetPositions(c)[0] > 0.5

    tasks = {
        "y": task_space.UserTaskSpace(
            1,
            lambda p, c: [np.nan if past(p, c) else p.GetPositions(c)[1]],
            lambda p, c: np.eye(5)[1:2],
            lambda p, c: [0.0],
        ),
        "J": task_space.UserTaskSpace(
            1,
            lambda p, c: [p.GetPositions(c)[1]],
            lambda p, c: np.eye(5)[1:2] * (np.nan if past(p, c) else 1.0),
            lambda p, c: [0.0],
        ),
    }
    for bad, task in tasks.items():
        ctrl, out = TaskSpacePFL(plant, task), TaskOutput(plant, task)
        ctx, octx = ctrl.CreateDefaultContext(), out.CreateDefaultContext()
        ctrl.GetInputPort("v_desired").FixValue(ctx, [0.0])
        for q0, fine in ((0.4, True), (0.6, False)):
            x = np.r_[q0, 0.2, 0, 0, 0, 0.1, 0.3, 0, 0, 0]
            ctrl.GetInputPort("state").FixValue(ctx, x)
            out.get_input_port(0).FixValue(octx, x)
            for system, context, port in (
                (ctrl, ctx, "y"),
                (ctrl, ctx, "ydot"),
                (ctrl, ctx, "actuation"),
                (out, octx, "y"),
                (out, octx, "ydot"),
            ):
                if fine:
                    assert np.all(np.isfinite(system.GetOutputPort(port).Eval(context)))
                else:
                    with pytest.raises(NonFiniteTaskError, match=bad if system is ctrl else "y"):
                        system.GetOutputPort(port).Eval(context)


# ---------------------------------------------------------------------------------------------
# The solver's paths (the unrolled double ones and the general one) against the formula in
# numpy, for every split, task dimension and rank state.


def _numpy_tspfl(M, h, actuated, B_act, J, Jdv, v, ref, alpha, threshold):
    """The docstring's formula with numpy's SVD and solves."""
    a, p_ = actuated, ~actuated
    M11, M12 = M[np.ix_(p_, p_)], M[np.ix_(p_, a)]
    M21, M22 = M[np.ix_(a, p_)], M[np.ix_(a, a)]
    X = np.linalg.solve(M11, np.column_stack([M12, h[p_]])) if p_.any() else np.zeros((0, 1))
    X12, y1 = X[:, :-1], X[:, -1]
    Jbar = J[:, a] - J[:, p_] @ X12 if p_.any() else J[:, a]
    rhs = v - Jdv + (J[:, p_] @ y1 if p_.any() else 0.0)
    p, l_ = Jbar.shape
    sigma = np.linalg.svd(Jbar, compute_uv=False)[p - 1] if l_ >= p else 0.0
    lam2 = 0.0 if sigma >= threshold else threshold**2 * (1 - (sigma / threshold) ** 2)
    pinv = Jbar.T @ np.linalg.inv(Jbar @ Jbar.T + lam2 * np.eye(p))
    q2dd = pinv @ rhs + alpha * (np.eye(l_) - pinv @ Jbar) @ ref
    q1dd = -(X12 @ q2dd + y1) if p_.any() else np.zeros(0)
    return np.linalg.solve(B_act, M21 @ q1dd + M22 @ q2dd + h[a]), q2dd, sigma, lam2


@pytest.mark.parametrize("split", ["PA", "AA", "PAAAA", "AAAAA", "PAPAA", "APAA", "PPPAAA"])
@pytest.mark.parametrize("p", [1, 2, 3])
@pytest.mark.parametrize("rank", ["full", "damped"])
def test_solver_paths_match_the_numpy_formula(split, p, rank):
    """The list solver (its scalar, unrolled and general paths, chosen by the split and p)
    gives the formula's torque, q̈2, σ_min, λ² and effort ratio, damped or not, with the
    null-space term and a non-unit actuation matrix."""
    actuated = np.array([c == "A" for c in split])
    nv, l_ = len(split), int(actuated.sum())
    rng = np.random.default_rng([ord(c) for c in f"{split}{p}{rank}"])
    B_act = np.diag(rng.uniform(0.5, 2.0, l_)) if split == "PPPAAA" else np.eye(l_)
    damped = 0
    for _ in range(20):
        R = rng.normal(size=(nv, nv))
        M = R @ R.T + nv * np.eye(nv)
        h, J = rng.normal(size=nv), rng.normal(size=(p, nv))
        if rank == "damped":  # J̄ nearly rank deficient: its last row nearly a combination
            J[-1] = J[:-1].sum(axis=0) + 1e-3 * rng.normal(size=nv) if p > 1 else 3e-3 * J[0]
        Jdv, v, ref = rng.normal(size=p), rng.normal(size=p), rng.normal(size=l_)
        r = solve_tspfl(
            M,
            h,
            actuated,
            B_act,
            J,
            Jdv,
            v,
            q2dd_ref=ref,
            alpha=0.7,
            effort_limits=np.full(l_, 3.0),
        )
        u, q2dd, sigma, lam2, ratio = r.u, r.q2dd, r.sigma_min, r.damping**2, r.effort_ratio
        u_np, q2dd_np, sigma_np, lam2_np = _numpy_tspfl(
            M, h, actuated, B_act, J, Jdv, v, ref, 0.7, 1e-2
        )
        scale = 1.0 + np.max(np.abs(u_np))
        assert np.max(np.abs(np.array(u) - u_np)) < 1e-9 * scale
        assert np.max(np.abs(np.array(q2dd) - q2dd_np)) < 1e-9 * (1 + np.max(np.abs(q2dd_np)))
        assert sigma == pytest.approx(sigma_np, rel=1e-9, abs=1e-14)
        assert lam2 == pytest.approx(lam2_np, rel=1e-7, abs=1e-16)
        assert ratio == pytest.approx(np.max(np.abs(u_np)) / 3.0, rel=1e-9)
        damped += lam2 > 0.0
    if rank == "damped" or l_ < p:  # (l < p: J̄ cannot have rank p)
        assert damped >= 15
    else:
        assert damped <= 2


@pytest.mark.parametrize("split, p", [("PA", 1), ("PAAAA", 2), ("PAPAA", 2)])
def test_solver_paths_refuse_nan_and_rank_loss(split, p):
    """Each path (scalar, unrolled, general) names the non-finite term and, under the "raise"
    policy, raises RankLossError on a rank-deficient J̄."""
    from tspfl_drake.errors import NonFiniteTorqueError

    actuated = np.array([c == "A" for c in split])
    nv, l_ = len(split), int(actuated.sum())
    rng = np.random.default_rng(0)
    R = rng.normal(size=(nv, nv))
    terms = dict(M=R @ R.T + nv * np.eye(nv), h=rng.normal(size=nv), J=rng.normal(size=(p, nv)))
    terms["Jdotv"] = rng.normal(size=p)
    for name in terms:
        bad = {k: v.copy() for k, v in terms.items()}
        bad[name].flat[-1] = np.nan
        with pytest.raises(NonFiniteTorqueError, match=rf"{name} has non-finite"):
            solve_tspfl(
                *(bad[k] for k in ("M", "h")),
                actuated,
                np.eye(l_),
                bad["J"],
                bad["Jdotv"],
                np.ones(p),
            )
    singular = {k: v.copy() for k, v in terms.items()}
    singular["J"][:, actuated] = 0.0
    singular["J"][:, ~actuated] = 0.0
    with pytest.raises(RankLossError, match="σ_min"):
        solve_tspfl(
            singular["M"],
            singular["h"],
            actuated,
            np.eye(l_),
            singular["J"],
            singular["Jdotv"],
            np.ones(p),
            rank_policy="raise",
        )


def test_outputs_follow_a_state_written_in_place():
    """Overwriting the fixed state in place invalidates every output: the torque (solved in
    its own port), the diagnostics (from the solution cache entry) and y, ẏ equal those of a
    fresh context at each new state, whichever is read first."""
    plant = robots.make_pendulum_plant(unlimited("PAPAA"))
    ctrl = TaskSpacePFL(plant, task_space.ComAngleLength(plant))
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("v_desired").FixValue(ctx, [0.5, -1.0])
    rng = np.random.default_rng(8)
    fixed = ctrl.GetInputPort("state").FixValue(ctx, random_state(rng, plant))
    names = ("actuation", "q2dd", "sigma_min", "effort_ratio", "y", "ydot")
    for k in range(6):
        x = random_state(rng, plant)
        fixed.GetMutableData().get_mutable_value().SetFromVector(x)
        fresh = ctrl.CreateDefaultContext()
        ctrl.GetInputPort("v_desired").FixValue(fresh, [0.5, -1.0])
        ctrl.GetInputPort("state").FixValue(fresh, x)
        order = names if k % 2 else names[::-1]
        for name in order:
            port = ctrl.GetOutputPort(name)
            assert np.array_equal(port.Eval(ctx), port.Eval(fresh)), name
