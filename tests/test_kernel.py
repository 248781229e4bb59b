"""PlanarChainKernel against MultibodyPlant: every quantity, on seeded random states.

The kernel re-implements the plant's mathematics for planar revolute chains, so every output
is compared with the plant's own (CalcMassMatrix, CalcBiasTerm, ..., EvalTimeDerivatives, the
Simulator) rather than with golden numbers. The COM task of the TS-PFL check is computed here
from Drake's COM Jacobian and bias, and that helper is itself checked by finite differences.
"""

from __future__ import annotations

import ast
import math
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    BallRpyJoint,
    FixedOffsetFrame,
    JacobianWrtVariable,
    PrismaticJoint,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
)
from pydrake.systems.analysis import Simulator

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.dynamics.blocks import _sincos
from tspfl_drake.errors import NotPlanarChainError
from tspfl_drake.robots import (
    PendulumSpec,
    acrobot_spec,
    joint_pattern,
    make_pendulum_plant,
    paper_pendulum,
)
from tspfl_drake.robots.chain import chain_pivot

TOL = 1e-9
SIGMA_TH = 0.05

NONUNIFORM_10 = PendulumSpec(
    pattern="PAAPAAAPAA",
    masses=(0.3, 0.1, 0.25, 0.4, 0.15, 0.2, 0.35, 0.12, 0.22, 0.18),
    lengths=(0.25, 0.15, 0.3, 0.2, 0.1, 0.22, 0.18, 0.27, 0.12, 0.2),
    inertias=(0.004, 0.001, 0.006, 0.003, 0.0008, 0.002, 0.005, 0.0015, 0.001, 0.0025),
    com_fractions=(0.5, 0.3, 0.7, 0.45, 0.9, 0.2, 0.6, 0.55, 0.4, 1.0),
    name="nonuniform_10",
)


def generic_chain(*, unlimited: bool = False, pattern: str = "PAPA", seed: int = 7):
    """A planar chain exercising everything the kernel reads: rotated and offset joint frames,
    a -y axis, off-axis COMs, damping, rotor inertia, tilted gravity, actuators added in
    reverse order (with effort limits unless ``unlimited``), a pivot away from the origin."""
    rng = np.random.default_rng(seed)
    plant = MultibodyPlant(0.0)
    parent = plant.world_frame()
    joints = []
    for i in range(len(pattern)):
        m = rng.uniform(0.2, 1.0)
        inertia = rng.uniform(0.002, 0.02)
        p_com = [rng.uniform(-0.05, 0.05), 0.0, rng.uniform(-0.3, -0.05)]
        body = plant.AddRigidBody(
            f"body_{i}",
            SpatialInertia.MakeFromCentralInertia(
                m, p_com, RotationalInertia(inertia, inertia, 0.1 * inertia)
            ),
        )
        p_F = [0.03, 0.0, 0.02] if i == 0 else [rng.uniform(-0.05, 0.05), 0.0, -0.3]
        F = plant.AddFrame(
            FixedOffsetFrame(
                f"F_{i}",
                parent,
                RigidTransform(RotationMatrix.MakeYRotation(rng.uniform(-1, 1)), p_F),
            )
        )
        M = plant.AddFrame(
            FixedOffsetFrame(
                f"M_{i}",
                body.body_frame(),
                RigidTransform(
                    RotationMatrix.MakeYRotation(rng.uniform(-1, 1)),
                    [rng.uniform(-0.02, 0.02), 0.0, rng.uniform(-0.02, 0.02)],
                ),
            )
        )
        axis = [0.0, -1.0 if i % 3 == 1 else 1.0, 0.0]
        joints.append(
            plant.AddJoint(RevoluteJoint(f"joint_{i}", F, M, axis, damping=rng.uniform(0.0, 0.1)))
        )
        parent = body.body_frame()
    for i in reversed(range(len(pattern))):
        if pattern[i] == "A":
            limit = rng.uniform(1, 3)
            a = plant.AddJointActuator(
                f"act_{i}", joints[i], effort_limit=math.inf if unlimited else limit
            )
            a.set_default_rotor_inertia(rng.uniform(1e-4, 1e-3))
            a.set_default_gear_ratio(rng.uniform(1.0, 5.0))
    plant.mutable_gravity_field().set_gravity_vector([1.5, 0.0, -9.0])
    plant.Finalize()
    return plant


def _pendulum(spec):
    def make(*, unlimited=False):
        return make_pendulum_plant(replace(spec, torque_limit=math.inf) if unlimited else spec)

    return make


def _drake_model(url, limit):
    """One of Drake's own example models (package://drake/...), with ``limit`` on its actuators
    unless unlimited."""

    def make(*, unlimited=False):
        plant = MultibodyPlant(0.0)
        Parser(plant).AddModels(url=url)
        if not unlimited:
            for a in plant.GetJointActuatorIndices():
                plant.get_joint_actuator(a).set_effort_limit(limit)
        plant.Finalize()
        return plant

    return make


def cart_pendulum(*, unlimited=False):
    """A cart on a tilted rail in the x-z plane carrying a 3-link pendulum: a prismatic joint
    first (with damping and a geared rotor), links joined by revolute joints about ±y, a body
    welded to the second link at an offset (lumped into it), a base welded to the world away from
    the origin, joint frames rotated about y and shifted along y (which planar motion ignores)."""
    rng = np.random.default_rng(3)
    plant = MultibodyPlant(0.0)
    base = plant.AddRigidBody("base", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    plant.WeldFrames(plant.world_frame(), base.body_frame(), RigidTransform([0.2, 0.3, 0.1]))
    cart = plant.AddRigidBody(
        "cart",
        SpatialInertia.MakeFromCentralInertia(
            2.0, [0.02, 0.0, 0.01], RotationalInertia(0.01, 0.02, 0.01)
        ),
    )
    rail = plant.AddFrame(
        FixedOffsetFrame(
            "rail", base.body_frame(), RigidTransform(RotationMatrix.MakeYRotation(0.2), [0, 0, 0])
        )
    )
    slide = plant.AddJoint(
        PrismaticJoint("slide", rail, cart.body_frame(), [1.0, 0.0, 0.0], damping=0.3)
    )
    parent, joints = cart.body_frame(), [slide]
    for i in range(3):
        m = rng.uniform(0.2, 0.6)
        body = plant.AddRigidBody(
            f"link_{i}",
            SpatialInertia.MakeFromCentralInertia(
                m, [rng.uniform(-0.03, 0.03), 0.05, -0.15], RotationalInertia(0.01, 0.004, 0.01)
            ),
        )
        F = plant.AddFrame(
            FixedOffsetFrame(
                f"F_{i}",
                parent,
                RigidTransform(
                    RotationMatrix.MakeYRotation(rng.uniform(-0.5, 0.5)),
                    [0.01, 0.04 * i, -0.25 if i else 0.0],
                ),
            )
        )
        axis = [0.0, -1.0 if i == 1 else 1.0, 0.0]
        joints.append(
            plant.AddJoint(RevoluteJoint(f"hinge_{i}", F, body.body_frame(), axis, damping=0.02))
        )
        if i == 1:
            extra = plant.AddRigidBody("extra", SpatialInertia.SolidSphereWithMass(0.3, 0.03))
            plant.WeldFrames(
                body.body_frame(),
                extra.body_frame(),
                RigidTransform(RotationMatrix.MakeYRotation(0.4), [0.05, 0.0, -0.1]),
            )
        parent = body.body_frame()
    for j in (joints[0], joints[2]):
        a = plant.AddJointActuator(
            f"act_{j.name()}", j, effort_limit=math.inf if unlimited else 5.0
        )
        a.set_default_rotor_inertia(2e-4)
        a.set_default_gear_ratio(3.0)
    plant.Finalize()
    return plant


def _littledog_sagittal(*, unlimited=False):
    """LittleDog's sagittal PAAAA model: links lumped from the 3-D robot, offset COMs, frames
    at the joints with non-collinear link vectors (the rear-up planner's model)."""
    from tspfl_drake.rear_up import make_sagittal_plant

    return make_sagittal_plant(unlimited=unlimited)


MODELS = {
    "littledog_sagittal": _littledog_sagittal,
    "PA": _pendulum(paper_pendulum("PA")),
    "AAAAA": _pendulum(paper_pendulum("AAAAA")),
    "PAAAA": _pendulum(paper_pendulum("PAAAA")),
    "PAPAA": _pendulum(paper_pendulum("PAPAA")),
    "PAPAP": _pendulum(paper_pendulum("PAPAP")),
    "nonuniform10": _pendulum(NONUNIFORM_10),
    "acrobot": _pendulum(acrobot_spec()),
    "generic": generic_chain,
    "drake_acrobot": _drake_model("package://drake/examples/acrobot/Acrobot.urdf", 8.0),
    "drake_cart_pole": _drake_model(
        "package://drake/examples/multibody/cart_pole/cart_pole.sdf", 30.0
    ),
    "cart_pendulum": cart_pendulum,
}

_CACHE: dict = {}


def model(name, *, unlimited=False):
    """(plant, kernel); ``unlimited`` drops the effort limits, which the plant would clamp to
    (the TS-PFL checks apply unclamped torques)."""
    key = (name, unlimited)
    if key not in _CACHE:
        plant = MODELS[name](unlimited=unlimited)
        _CACHE[key] = (plant, PlanarChainKernel.from_plant(plant))
    return _CACHE[key]


def random_states(kernel, B, seed, *, q_scale=math.pi, v_scale=3.0, u_scale=2.0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-q_scale, q_scale, (B, kernel.n))
    v = rng.uniform(-v_scale, v_scale, (B, kernel.n))
    u = rng.uniform(-u_scale, u_scale, (B, kernel.num_actuators))
    return q, v, u


def assert_close(actual, desired, tol=TOL, what=""):
    actual = np.asarray(actual)
    desired = np.asarray(desired)
    scale = max(1.0, float(np.abs(desired).max(initial=0.0)))
    err = float(np.abs(actual - desired).max(initial=0.0))
    assert err <= tol * scale, f"{what}: max error {err:.3g} > {tol:.1g} x {scale:.3g}"


def set_state(plant, ctx, q, v):
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)


def chain_com(plant, ctx, kernel):
    """(x, z) of the moving chain's COM, its Jacobian and its bias, from Drake's COM of the whole
    plant: bodies welded to the world do not move, so they shift the position only."""
    W = plant.world_frame()
    total = plant.CalcTotalMass(ctx)
    fixed = total - float(kernel.params.mass.sum())
    p = plant.CalcCenterOfMassPositionInWorld(ctx)
    J = plant.CalcJacobianCenterOfMassTranslationalVelocity(ctx, JacobianWrtVariable.kV, W, W)
    a = plant.CalcBiasCenterOfMassTranslationalAcceleration(ctx, JacobianWrtVariable.kV, W, W)
    p_fixed = np.zeros(3)
    if fixed > 1e-12:
        bodies = [plant.GetBodyByName(b).index() for b in kernel.params.world_bodies]
        p_fixed = plant.CalcSpatialInertia(ctx, W, bodies).get_com()
    scale = total / (total - fixed)
    p_chain = (total * p - fixed * p_fixed) / (total - fixed)
    return p_chain[[0, 2]], scale * J[[0, 2]], scale * a[[0, 2]]


def com_task(plant, ctx):
    """(y, J, J̇v) of y = [COM angle from up, COM distance] of the moving chain about its pivot,
    from Drake's COM kinematics (:func:`chain_com`)."""
    kernel = PlanarChainKernel.from_plant(plant)
    p, Jc, ac = chain_com(plant, ctx, kernel)
    p = p - chain_pivot(plant)[[0, 2]]
    x, z = p
    r = math.hypot(x, z)
    pd = Jc @ plant.GetVelocities(ctx)
    G = np.array([[z / r**2, -x / r**2], [x / r, z / r]])
    cross, dot = z * pd[0] - x * pd[1], x * pd[0] + z * pd[1]
    second = np.array([-2.0 * cross * dot / r**4, cross**2 / r**3])
    y = np.array([math.atan2(-x, -z) - math.pi, r])
    return y, G @ Jc, G @ ac + second


def tspfl_reference(plant, ctx, V, sigma_th):
    """Theorem 1 with numpy from the plant's M, C v, τ_g (damping and all: EvalTimeDerivatives
    residual) and the COM task; returns (u (A, na), σ_min)."""
    n = plant.num_velocities()
    M = plant.CalcMassMatrix(ctx)
    plant.get_actuation_input_port().FixValue(ctx, np.zeros(plant.num_actuators()))
    vdot0 = plant.EvalTimeDerivatives(ctx).CopyToVector()[n:]
    h = -M @ vdot0  # = C v - τ_g + D v: the plant's own residual at u = 0
    _, J, Jdv = com_task(plant, ctx)
    B = plant.MakeActuationMatrix()
    act = np.any(B != 0, axis=1)
    i1, i2 = np.flatnonzero(~act), np.flatnonzero(act)
    M11, M12 = M[np.ix_(i1, i1)], M[np.ix_(i1, i2)]
    X12 = np.linalg.solve(M11, M12) if len(i1) else np.zeros((0, len(i2)))
    Xh = np.linalg.solve(M11, h[i1]) if len(i1) else np.zeros(0)
    Jbar = J[:, i2] - J[:, i1] @ X12
    s = np.linalg.svd(Jbar, compute_uv=False)
    smin = s[1] if len(i2) >= 2 else 0.0
    lam2 = 0.0 if smin >= sigma_th else sigma_th**2 * (1 - (smin / sigma_th) ** 2)
    Jp = Jbar.T @ np.linalg.pinv(Jbar @ Jbar.T + lam2 * np.eye(2))
    us = []
    for Va in V:
        q2dd = Jp @ (Va - Jdv + J[:, i1] @ Xh)
        q1dd = -(X12 @ q2dd + Xh)
        qdd = np.zeros(n)
        qdd[i1], qdd[i2] = q1dd, q2dd
        tau2 = M[i2] @ qdd + h[i2]
        us.append(np.linalg.lstsq(B[i2], tau2, rcond=None)[0])
    return np.array(us), smin


# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(MODELS))
def test_dynamics_terms_match_plant(name):
    plant, k = model(name)
    q, v, u = random_states(k, 12, seed=list(MODELS).index(name))
    M, cv, tg = k.mass_matrix(q), k.bias(q, v), k.gravity(q)
    com, Jc, ac = k.com(q), k.com_jacobian(q), k.com_bias(q, v)
    vdot = k.forward_dynamics(q, v, u)
    energy, com2, comv = k.energy_and_com(q, v)
    ctx = plant.CreateDefaultContext()
    for b in range(q.shape[0]):
        set_state(plant, ctx, q[b], v[b])
        assert_close(M[b], plant.CalcMassMatrix(ctx), what="M")
        # ½ vᵀ M v: CalcKineticEnergy leaves out the rotors' reflected inertia, M includes it.
        e = 0.5 * v[b] @ plant.CalcMassMatrix(ctx) @ v[b] + plant.CalcPotentialEnergy(ctx)
        assert_close(energy[b], e, what="energy")
        p_com, Jv, a_com = chain_com(plant, ctx, k)
        assert_close(com2[b], p_com, what="com")
        assert_close(comv[b], Jv @ v[b], what="com velocity")
        assert_close(cv[b], plant.CalcBiasTerm(ctx), what="C v")
        assert_close(tg[b], plant.CalcGravityGeneralizedForces(ctx), what="tau_g")
        assert_close(com[b], p_com, what="com")
        assert_close(Jc[b], Jv, what="com Jacobian")
        assert_close(ac[b], a_com, what="com bias")
        plant.get_actuation_input_port().FixValue(ctx, u[b])
        assert_close(vdot[b], plant.EvalTimeDerivatives(ctx).CopyToVector()[k.n :], what="vdot")


def test_sincos_matches_libm():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            rng.uniform(-40, 40, 3000),
            np.arange(-64, 65) * (math.pi / 4),
            [0.0, -0.0, 1e-300, 9.9e4, -2e5, 1e12],
        ]
    )
    sc = np.array([_sincos(float(t)) for t in x])
    np.testing.assert_allclose(sc[:, 0], np.sin(x), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(sc[:, 1], np.cos(x), rtol=0, atol=2.3e-16)
    assert all(np.isnan(_sincos(t)).all() for t in (math.nan, math.inf, -math.inf))


def test_reads_plant_metadata():
    plant, k = model("generic")
    assert k.pattern == joint_pattern(plant) == "PAPA"
    assert k.num_actuators == plant.num_actuators()
    np.testing.assert_array_equal(k.params.actuation_matrix, plant.MakeActuationMatrix())
    np.testing.assert_array_equal(k.params.effort_limit, plant.GetEffortUpperLimits())
    plant5, k5 = model("PAPAA")
    np.testing.assert_array_equal(k5.params.position_lower, plant5.GetPositionLowerLimits())
    np.testing.assert_array_equal(k5.params.position_upper, plant5.GetPositionUpperLimits())
    assert k5.joint_names == tuple(f"joint_{i}" for i in range(1, 6))


def test_parameters_come_from_the_context():
    plant = make_pendulum_plant("PAAAA")
    ctx = plant.CreateDefaultContext()
    plant.GetBodyByName("link_3").SetMass(ctx, 0.7)
    plant.GetJointByName("joint_2").SetDamping(ctx, 0.3)
    k = PlanarChainKernel.from_plant(plant, ctx)
    q, v, u = random_states(k, 3, seed=5)
    vdot = k.forward_dynamics(q, v, u)
    for b in range(3):
        set_state(plant, ctx, q[b], v[b])
        assert_close(k.mass_matrix(q[b : b + 1])[0], plant.CalcMassMatrix(ctx), what="M")
        plant.get_actuation_input_port().FixValue(ctx, u[b])
        assert_close(vdot[b], plant.EvalTimeDerivatives(ctx).CopyToVector()[5:], what="vdot")


def test_com_task_helper_matches_finite_differences():
    plant, _ = model("generic")
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)
    q, v = rng.uniform(-2, 2, plant.num_positions()), rng.uniform(-2, 2, plant.num_velocities())
    eps = 1e-5

    def y_and_ydot(t):  # along q(t) = q + t v with v held (v̇ = 0): ÿ = J̇ v
        set_state(plant, ctx, q + t * v, v)
        y, J, _ = com_task(plant, ctx)
        return y, J @ v

    (yp, ydp), (ym, ydm) = y_and_ydot(eps), y_and_ydot(-eps)
    set_state(plant, ctx, q, v)
    _, J, Jdv = com_task(plant, ctx)
    dy = yp - ym
    dy[0] = (dy[0] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(J @ v, dy / (2 * eps), atol=1e-6)
    np.testing.assert_allclose(Jdv, (ydp - ydm) / (2 * eps), atol=1e-6)


@pytest.mark.parametrize("name", list(MODELS))
def test_pfl_com_task_linearizes_the_task(name):
    plant, k = model(name, unlimited=True)
    q, v, _ = random_states(k, 8, seed=100 + len(name), q_scale=2.0, v_scale=2.0)
    V = np.random.default_rng(3).uniform(-3, 3, (5, 2))
    ctx = plant.CreateDefaultContext()
    linearized = 0
    # σ_min scales with the model; the small threshold leaves most states undamped.
    for sigma_th in (SIGMA_TH, 1e-3):
        tau, sig = k.pfl_com_task(q, v, V, sigma_th)
        assert tau.shape == (8, 5, k.num_actuators) and sig.shape == (8,)
        for b in range(q.shape[0]):
            set_state(plant, ctx, q[b], v[b])
            u_ref, s_ref = tspfl_reference(plant, ctx, V, sigma_th)
            assert abs(sig[b] - s_ref) <= TOL * max(1.0, s_ref), (sig[b], s_ref)
            assert_close(tau[b], u_ref, what="tau vs numpy Theorem 1")
            if not sig[b] > sigma_th:
                continue
            _, J, Jdv = com_task(plant, ctx)
            for a in range(V.shape[0]):
                plant.get_actuation_input_port().FixValue(ctx, tau[b, a])
                vdot = plant.EvalTimeDerivatives(ctx).CopyToVector()[k.n :]
                np.testing.assert_allclose(J @ vdot + Jdv, V[a], rtol=0, atol=1e-8)
                linearized += 1
    if k.pattern.count("A") >= 2:
        assert linearized >= 5 * 4, "too few states had sigma_min above the threshold"
    else:
        assert np.all(sig == 0.0)  # one actuator cannot control a 2-D task


@pytest.mark.parametrize("name", ["littledog_sagittal", "PAPAA", "AAAAA"])
def test_null_space_reference_matches_theorem_2(name):
    """q2dd_ref adds (I - J̄⁺J̄) q̈2_ref: torques equal solve_tspfl's (through the plant), and
    where σ_min is above the threshold the task acceleration is still V."""
    from tspfl_drake.planning import PlantRollout

    plant, k = model(name, unlimited=True)
    # σ_min of these states is 0.008-0.047 for the sagittal LittleDog and PAPAA: a threshold
    # below them leaves J̄ undamped, so the ÿ = V half of the check runs on every model.
    th = 1e-3
    ref_rollout = PlantRollout(plant, dt=0.1, substeps=1, sigma_threshold=th)
    q, v, _ = random_states(k, 4, seed=12, q_scale=1.0, v_scale=1.0)
    V = np.random.default_rng(3).uniform(-2, 2, (3, 2))
    R = np.random.default_rng(5).uniform(-20, 20, (4, len(k.actuated_indices)))
    tau, sig = k.pfl_com_task(q, v, V, th, R)
    tau_ref, _ = ref_rollout.torques(q, v, V, q2dd_ref=R)
    assert_close(tau, tau_ref, what="tau with q2dd_ref vs solve_tspfl")
    tau0, _ = k.pfl_com_task(q, v, V, th)
    assert np.abs(tau - tau0).max() > 1e-3  # the reference changes the torques ...
    ctx = plant.CreateDefaultContext()
    assert np.count_nonzero(sig > th) >= 3, sig
    for b in np.flatnonzero(sig > th):
        set_state(plant, ctx, q[b], v[b])
        _, J, Jdv = com_task(plant, ctx)
        for a in range(len(V)):
            plant.get_actuation_input_port().FixValue(ctx, tau[b, a])
            vdot = plant.EvalTimeDerivatives(ctx).CopyToVector()[k.n :]
            np.testing.assert_allclose(J @ vdot + Jdv, V[a], rtol=0, atol=1e-8)  # ... not ÿ


def test_pfl_com_task_is_finite_at_the_singular_pivot():
    # Two links; folding the second one up puts the COM exactly on the pivot (r = 0).
    spec = PendulumSpec(
        pattern="AA", lengths=(0.2, 0.4), com_fractions=(0.5, 0.75), joint_limit=math.inf
    )
    k = PlanarChainKernel.from_plant(make_pendulum_plant(spec))
    q = np.array([[0.0, math.pi], [0.3, 2.0]])
    v = np.array([[0.5, -1.0], [0.0, 0.0]])
    assert np.hypot(*k.com(q)[0]) < 1e-15
    V = np.array([[1.0, 0.0], [0.0, 1.0]])
    for sigma_th in (SIGMA_TH, 1e-12):  # σ_min = 0 is below any positive threshold
        tau, sig = k.pfl_com_task(q, v, V, sigma_th)
        assert np.all(np.isfinite(tau)) and sig[0] == 0.0 and sig[1] > 0.0
        q2, v2, ok, ratio = k.pfl_com_task_integrate(q, v, V, 0.05, 2, sigma_th)
        assert np.all(np.isfinite(q2[0])) and ok[0]


def test_pfl_com_task_integrate_matches_stagewise_plant_rk4():
    _, k = model("PAPAA")  # limits for the effort ratio
    plant, _ = model("PAPAA", unlimited=True)  # the plant would clamp the TS-PFL torque
    q, v, _ = random_states(k, 4, seed=21, q_scale=1.0, v_scale=1.0)
    Vsel = np.random.default_rng(4).uniform(-2, 2, (4, 2))
    dt, substeps = 0.1, 3
    qk, vk, ok, ratio = k.pfl_com_task_integrate(q, v, Vsel, dt, substeps, SIGMA_TH)
    ctx = plant.CreateDefaultContext()
    lim = k.params.effort_limit

    def f(qs, vs, Va):  # TS-PFL torque from the kernel, dynamics from the plant
        tau, _ = k.pfl_com_task(qs[None], vs[None], Va[None], SIGMA_TH)
        set_state(plant, ctx, qs, vs)
        plant.get_actuation_input_port().FixValue(ctx, tau[0, 0])
        return plant.EvalTimeDerivatives(ctx).CopyToVector()[k.n :], np.max(np.abs(tau) / lim)

    h = dt / substeps
    for b in range(q.shape[0]):
        qb, vb, rmax = q[b].copy(), v[b].copy(), 0.0
        for _ in range(substeps):
            a1, r1 = f(qb, vb, Vsel[b])
            a2, r2 = f(qb + h / 2 * vb, vb + h / 2 * a1, Vsel[b])
            v2 = vb + h / 2 * a1
            a3, r3 = f(qb + h / 2 * v2, vb + h / 2 * a2, Vsel[b])
            v3 = vb + h / 2 * a2
            a4, r4 = f(qb + h * v3, vb + h * a3, Vsel[b])
            v4 = vb + h * a3
            qb = qb + h / 6 * (vb + 2 * v2 + 2 * v3 + v4)
            vb = vb + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            rmax = max(rmax, r1, r2, r3, r4)
        assert ok[b]
        assert_close(qk[b], qb, what="q")
        assert_close(vk[b], vb, what="v")
        assert abs(ratio[b] - rmax) <= TOL * max(1.0, rmax)


def simulate_drake(plant, q, v, u, duration):
    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    set_state(plant, ctx, q, v)
    plant.get_actuation_input_port().FixValue(ctx, u)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    sim.AdvanceTo(duration)
    return plant.GetPositions(ctx), plant.GetVelocities(ctx)


@pytest.mark.parametrize("name", ["PAAAA", "PAPAP", "acrobot", "nonuniform10"])
def test_integrate_matches_drake_simulator(name):
    plant, k = model(name)
    q, v, u = random_states(k, 3, seed=31, q_scale=0.8, v_scale=1.0, u_scale=0.5)
    ref = [simulate_drake(plant, q[b], v[b], u[b], 0.15) for b in range(3)]
    q_ref = np.array([r[0] for r in ref])
    errors = {}
    for substeps in (3, 5, 10, 15, 30):
        qk, _, ok = k.integrate(q, v, u, 0.15, substeps)
        assert ok.all()
        errors[substeps] = float(np.abs(qk - q_ref).max())
    print(f"{name}: max |q - q_Drake| after 0.15 s by substeps: {errors}")
    if name == "nonuniform10":
        # Light short links make this chain stiff: RK4 needs ~60 substeps for 1e-6 here, so
        # check 4th-order convergence to Drake's answer instead.
        assert errors[30] <= errors[15] / 8 and errors[30] < 2e-4
    else:
        assert errors[15] <= 1e-6
    assert errors[30] < errors[15] < errors[10] < errors[5] < errors[3]


def test_integrate_flags_limits_and_non_finite_states():
    plant, k = model("PAAAA")  # joints 2..5 limited to ±2.6 rad, joint 1 unlimited
    q = np.zeros((4, 5))
    v = np.zeros((4, 5))
    q[1, 2], v[1, 2] = 2.55, 4.0  # runs through +2.6 within 0.15 s
    q[2, 0], v[2, 0] = 100.0, 50.0  # the base joint has no limit
    v[3, 1] = 1e200  # finite, but its square overflows: the rollout goes non-finite
    qn, vn, ok = k.integrate(q, v, np.zeros((4, 4)), 0.15, 10)
    assert ok.tolist() == [True, False, True, False]
    assert qn[1, 2] > 2.6
    _, _, ok2, _ = k.pfl_com_task_integrate(q, v, np.zeros((4, 2)), 0.15, 10, SIGMA_TH)
    assert not ok2[3]


def _rk4_row_by_row(k, q, v, u, hh, substeps):
    """RK4 as the rollout states it, on the row-by-row forward dynamics (the row worker of
    blocks._vdot, called directly: it takes non-finite states as they come): numpy's
    element-wise operations round each row exactly as the compiled loops do. A row stops at the
    first substep end that leaves a limit or is not finite."""
    from tspfl_drake.dynamics.rows import _forward_dynamics_rows

    def vdot(qs, vs, ur):
        out = np.empty_like(qs)
        _forward_dynamics_rows(0, len(qs), qs, vs, ur, k._prm, k._sc, k._bmat, k._elim, out)
        return out

    qo, vo = q.copy(), v.copy()
    ok = np.ones(len(q), dtype=bool)
    for _ in range(substeps):
        r = np.flatnonzero(ok)
        q0, v0, ur = qo[r], vo[r], u[r]
        qs, vs = q0.copy(), v0.copy()
        sq, sv = np.zeros_like(q0), np.zeros_like(v0)
        with np.errstate(all="ignore"):  # the overflowing row
            for st in range(4):
                a = vdot(qs, vs, ur)
                wt = 2.0 if st in (1, 2) else 1.0
                c = hh if st == 2 else 0.5 * hh
                sq += wt * vs
                sv += wt * a
                qs, vs = q0 + c * vs, v0 + c * a
            qo[r] = q0 + hh / 6.0 * sq
            vo[r] = v0 + hh / 6.0 * sv
        finite = np.isfinite(qo[r]).all(axis=1) & np.isfinite(vo[r]).all(axis=1)
        with np.errstate(invalid="ignore"):
            within = np.all((qo[r] >= k._qlo) & (qo[r] <= k._qhi), axis=1)
        ok[r] = finite & within
    return qo, vo, ok


@pytest.mark.parametrize("pattern", ["PAAAA", "PAPAP", "AAA", "PAAAAAAAAA", "PA" * 8])
def test_blocked_rollout_equals_the_row_by_row_dynamics_to_the_bit(pattern):
    """The rollout integrates blocks of rows at once, link-major (dynamics/blocked.py); every
    row must get exactly the arithmetic of RK4 on the row-by-row forward dynamics: equal to the
    bit for a batch that is not a multiple of the block, with rows that leave a joint limit
    (and stop there while their block goes on), a row that overflows to non-finite values,
    rows whose base angle is beyond the reduced sin/cos's range, and a chain (16 links) longer
    than the block workspace's accumulator rows."""
    plant = make_pendulum_plant(paper_pendulum(pattern))
    k = PlanarChainKernel.from_plant(plant)
    rng = np.random.default_rng(7)
    nb = 3 * 64 + 37
    q = rng.uniform(-2.5, 2.5, size=(nb, k.n))
    v = rng.normal(scale=3.0, size=(nb, k.n))
    u = rng.uniform(-3.0, 3.0, size=(nb, k.num_actuators))
    v[11, 1] = 1e200  # finite, but its square overflows: the row goes non-finite and stops
    q[64, 0], q[65, 0] = 2.0e5, -3.0e7  # the base joint is unlimited: libm's sin and cos
    qn, vn, ok = k.integrate(q, v, u, 0.15, 10)
    qr, vr, okr = _rk4_row_by_row(k, q, v, u, 0.015, 10)
    assert 0 < ok.sum() < nb and np.array_equal(ok, okr) and not ok[11]
    assert not np.isfinite(np.r_[qn[11], vn[11]]).all()
    np.testing.assert_array_equal(qn, qr)
    np.testing.assert_array_equal(vn, vr)


def test_kernel_refuses_non_finite_and_complex_input():
    """NaN in, NaN out would be silent: every batch entry point raises instead."""
    from tspfl_drake.errors import NonFiniteStateError

    _, k = model("PAAAA")
    q, v = np.zeros((3, 5)), np.zeros((3, 5))
    bad = q.copy()
    bad[2, 4] = np.nan
    calls = [
        lambda: k.mass_matrix(bad),
        lambda: k.bias(q, np.where(bad == bad, v, np.inf)),
        lambda: k.energy_and_com(bad, v),
        lambda: k.forward_dynamics(q, v, np.full((3, 4), np.nan)),
        lambda: k.integrate(bad, v, np.zeros((3, 4)), 0.15, 10),
        lambda: k.pfl_com_task(q, v, np.array([[np.nan, 0.0]]), SIGMA_TH),
        lambda: k.pfl_com_task_integrate(q, bad, np.zeros((3, 2)), 0.15, 10, SIGMA_TH),
    ]
    for call in calls:
        with pytest.raises(NonFiniteStateError, match="non-finite entries in rows"):
            call()
    with pytest.raises(NonFiniteStateError):
        k.mass_matrix(np.array([[None] * 5]))
    with pytest.raises(ValueError, match="must be real"):
        k.com(q + 1j)


def test_effort_ratio_uses_plant_limits():
    _, k = model("acrobot")  # no effort limit: ratio 0
    q, v, _ = random_states(k, 5, seed=8, q_scale=1.0, v_scale=1.0)
    *_, ratio = k.pfl_com_task_integrate(q, v, np.ones((5, 2)), 0.05, 2, SIGMA_TH)
    assert np.all(ratio == 0.0)
    _, k5 = model("PAAAA")  # 2 N m limits
    q, v, _ = random_states(k5, 5, seed=8, q_scale=1.0, v_scale=1.0)
    tau, _ = k5.pfl_com_task(q, v, np.ones((1, 2)), SIGMA_TH)
    *_, ratio = k5.pfl_com_task_integrate(q, v, np.ones((5, 2)), 0.05, 1, SIGMA_TH)
    assert np.all(ratio >= np.abs(tau[:, 0]).max(axis=1) / 2.0 - 1e-12)


def test_results_do_not_depend_on_thread_count():
    _, k = model("PAPAP")
    q, v, u = random_states(k, 200, seed=2)
    V = np.random.default_rng(1).uniform(-1, 1, (7, 2))
    before = numba.get_num_threads()
    outs = []
    try:
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            outs.append(
                (
                    *k.integrate(q, v, u, 0.15, 5),
                    *k.pfl_com_task(q, v, V, SIGMA_TH),
                    *k.pfl_com_task_integrate(q, v, V[:1].repeat(200, 0), 0.1, 3, SIGMA_TH),
                )
            )
    finally:
        numba.set_num_threads(before)
    for a, b in zip(outs[0], outs[-1], strict=True):
        np.testing.assert_array_equal(a, b)


def test_bad_arguments_raise():
    _, k = model("PAAAA")
    q = np.zeros((2, 5))
    with pytest.raises(ValueError, match=r"shape \(B, 5\)"):
        k.mass_matrix(np.zeros(5))
    with pytest.raises(ValueError, match="batch size"):
        k.integrate(q, q, np.zeros((3, 4)), 0.1, 2)
    with pytest.raises(ValueError, match="substeps"):
        k.integrate(q, q, np.zeros((2, 4)), 0.1, 0)
    with pytest.raises(ValueError, match="dt"):
        k.integrate(q, q, np.zeros((2, 4)), -0.1, 2)
    for bad in (-1.0, 0.0, np.nan):
        with pytest.raises(ValueError, match="sigma_threshold"):
            k.pfl_com_task(q, q, np.zeros((1, 2)), bad)
    with pytest.raises(ValueError, match="actuator"):
        PlanarChainKernel.from_plant(make_pendulum_plant("PP")).pfl_com_task(
            np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), 0.1
        )


def _plant_with(build):
    plant = MultibodyPlant(0.0)
    build(plant)
    plant.Finalize()
    return plant


def _rod(plant, name):
    return plant.AddRigidBody(name, SpatialInertia.SolidCylinderWithMass(0.2, 0.01, 0.2, [0, 0, 1]))


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda p: _rod(p, "free"), "floating base"),
        (
            lambda p: p.AddJoint(
                PrismaticJoint("slide", p.world_frame(), _rod(p, "b").body_frame(), [0, 1, 0])
            ),
            "slides along",
        ),
        (
            lambda p: p.AddJoint(BallRpyJoint("ball", p.world_frame(), _rod(p, "b").body_frame())),
            "is a ball_rpy joint",
        ),
        (
            lambda p: p.AddJoint(
                RevoluteJoint("rx", p.world_frame(), _rod(p, "b").body_frame(), [1, 0, 0])
            ),
            "about",
        ),
        (
            lambda p: [
                p.AddJoint(
                    RevoluteJoint(
                        f"j{i}", p.world_frame(), _rod(p, f"b{i}").body_frame(), [0, 1, 0]
                    )
                )
                for i in range(2)
            ],
            "no branches",
        ),
        (
            lambda p: p.AddJoint(
                RevoluteJoint(
                    "tilted",
                    p.AddFrame(
                        FixedOffsetFrame(
                            "F",
                            p.world_frame(),
                            RigidTransform(RotationMatrix.MakeXRotation(0.3), [0, 0, 0]),
                        )
                    ),
                    _rod(p, "b").body_frame(),
                    [0, 1, 0],
                )
            ),
            "out of the x-z plane",
        ),
        (  # a welded body carrying two moving joints is a branch too
            lambda p: [
                p.WeldFrames(p.world_frame(), _rod(p, "base").body_frame()),
                [
                    p.AddJoint(
                        RevoluteJoint(
                            f"j{i}",
                            p.GetBodyByName("base").body_frame(),
                            _rod(p, f"b{i}").body_frame(),
                            [0, 1, 0],
                        )
                    )
                    for i in range(2)
                ],
            ],
            "'base' carries the moving joints",
        ),
    ],
)
def test_rejects_non_planar_chains(build, match):
    with pytest.raises(NotPlanarChainError, match=match):
        PlanarChainKernel.from_plant(_plant_with(build))


def test_rejects_unfinalized_plant():
    with pytest.raises(NotPlanarChainError, match="not finalized"):
        PlanarChainKernel.from_plant(MultibodyPlant(0.0))


#: Linear tasks y = C q per model: collocated (the actuated coordinates), non-collocated (the
#: passive ones), and a fixed combination (a pole's absolute angle on a cart).
LINEAR_TASKS = [
    ("PAAAA", np.eye(5)[[1, 3]]),
    ("PAPAA", np.eye(5)[[0]]),
    ("drake_acrobot", np.eye(2)[[1]]),
    ("drake_acrobot", np.eye(2)[[0]]),
    ("drake_cart_pole", np.eye(2)[[0]]),
    ("drake_cart_pole", np.eye(2)[[1]]),
    ("cart_pendulum", np.array([[0.0, 1.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])),
]


@pytest.mark.parametrize("name, C", LINEAR_TASKS, ids=lambda x: x if isinstance(x, str) else "")
def test_pfl_linear_task_gives_the_commanded_acceleration(name, C):
    """Theorem 1 for y = C q: the plant under the kernel's torque has C v̇ = v wherever σ_min of
    J̄ is above the threshold; Theorem 2's null-space term changes the torque, not C v̇."""
    plant, k = model(name, unlimited=True)
    q, v, _ = random_states(k, 6, seed=5, q_scale=1.2, v_scale=1.5)
    p = C.shape[0]
    V = np.random.default_rng(8).uniform(-2, 2, (3, p))
    ref = np.random.default_rng(9).uniform(-1, 1, (6, len(k.actuated_indices)))
    tau, sig = k.pfl_linear_task(q, v, V, C, 1e-3)
    tau_ns, sig_ns = k.pfl_linear_task(q, v, V, C, 1e-3, q2dd_ref=ref)
    np.testing.assert_array_equal(sig, sig_ns)
    ctx = plant.CreateDefaultContext()
    checked = 0
    for b in range(len(q)):
        if not sig[b] > 1e-3:
            continue
        checked += 1
        for a in range(len(V)):
            for t in (tau, tau_ns):
                set_state(plant, ctx, q[b], v[b])
                plant.get_actuation_input_port().FixValue(ctx, t[b, a])
                vdot = plant.EvalTimeDerivatives(ctx).CopyToVector()[k.n :]
                assert_close(C @ vdot, V[a], tol=1e-8, what=f"{name}: C vdot = v")
    assert checked >= 3
    if len(k.actuated_indices) > p:
        assert np.max(np.abs(tau - tau_ns)) > 1e-6  # the null space is used


def test_pfl_linear_task_integrate_matches_the_plant_under_the_same_law():
    """The re-evaluated TS-PFL rollout of a cart-pole (non-collocated: the pole) is the plant's
    own RK4 under TS-PFL at every stage (PlantRollout with the same task)."""
    from tspfl_drake.control.task_space import UserTaskSpace
    from tspfl_drake.planning.rollout import PlantRollout

    plant, k = model("drake_cart_pole", unlimited=True)
    C = np.eye(2)[[1]]
    task = UserTaskSpace(
        1, lambda p, c: C @ p.GetPositions(c), lambda p, c: C, lambda p, c: np.zeros(1)
    )
    ref = PlantRollout(plant, dt=0.1, substeps=4, sigma_threshold=1e-3, task=task)
    q, v, _ = random_states(k, 3, seed=12, q_scale=1.0, v_scale=1.0)
    Vsel = np.array([[0.5], [-1.0], [2.0]])
    fast = k.pfl_linear_task_integrate(q, v, Vsel, C, 0.1, 4, 1e-3)
    slow = ref.step_pfl(q, v, Vsel)
    for a, b in zip(fast[:3], slow[:3]):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


_NUMBA_DECORATORS = {"jit", "jit_entry", "jit_inline"}


def _jit_names(tree: ast.Module) -> set[str]:
    """Functions of a kernel module compiled with ``jit`` (no Python wrapper): decorated with
    it, or assigned ``name = jit(f)``."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and any(
            isinstance(d, ast.Name) and d.id == "jit" for d in node.decorator_list
        ):
            names.add(node.name)
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            f = node.value.func
            if isinstance(f, ast.Name) and f.id == "jit":
                names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return names


def _python_calls(tree: ast.Module) -> set[str]:
    """Names called outside compiled functions (module level, plain functions, classes)."""
    called = set()

    def visit(node):
        if isinstance(node, ast.FunctionDef) and any(
            (isinstance(d, ast.Name) and d.id in _NUMBA_DECORATORS)
            or (isinstance(d, ast.Call) and getattr(d.func, "id", "") in ("njit", "jit"))
            for d in node.decorator_list
        ):
            return  # compiled: its calls are compiled calls
        if isinstance(node, ast.Call):
            f = node.func
            called.add(f.id if isinstance(f, ast.Name) else getattr(f, "attr", ""))
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return called


def test_no_python_code_calls_a_kernel_function_compiled_without_its_wrapper():
    """``blocks.jit`` compiles callees without a Python wrapper; a call from Python would crash
    the interpreter. Every such function is called only from compiled code (package, tests,
    benchmarks, examples)."""
    root = Path(__file__).resolve().parent.parent
    dynamics = root / "tspfl_drake" / "dynamics"
    wrapperless = set()
    for f in dynamics.glob("*.py"):
        wrapperless |= _jit_names(ast.parse(f.read_text()))
    assert {"_pfl_solve", "_pfl_terms", "_vdot_block", "_kinematics"} <= wrapperless
    sources = [
        *root.joinpath("tspfl_drake").rglob("*.py"),
        *root.joinpath("tests").rglob("*.py"),
        *root.joinpath("benchmarks").rglob("*.py"),
        *root.joinpath("examples").rglob("*.py"),
    ]
    offenders = {
        str(f.relative_to(root)): sorted(_python_calls(ast.parse(f.read_text())) & wrapperless)
        for f in sources
    }
    assert {f: c for f, c in offenders.items() if c} == {}
