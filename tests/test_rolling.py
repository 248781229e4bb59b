"""The rolling back feet: the kernel's rolling chain against Drake's terms of the sagittal
LittleDog on a slider (x = r q0), TS-PFL on it, and the bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from test_kernel import _rk4_row_by_row, cart_pendulum  # noqa: E402  (tests/ is on the path)

from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.rear_up.rolling import RollingTemplate

_V = JacobianWrtVariable.kV
REFERENCE = 0.3  # the pivot's reference angle: the foot centre at the joint origin there


@pytest.fixture(scope="module")
def template():
    return RollingTemplate()


@pytest.fixture(scope="module")
def kernels(template):
    rolling = PlanarChainKernel.from_plant(
        template.pinned, rolling_radius=template.radius, rolling_reference=REFERENCE
    )
    return rolling, PlanarChainKernel.from_plant(template.pinned)


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(7)
    return rng.uniform(-1.0, 1.0, (6, 5)), rng.uniform(-3.0, 3.0, (6, 5))


def _slider_state(template, q, v):
    """The slider plant's state of a rolling-chain state, the slider at r (q0 - REFERENCE)."""
    T = template.T
    qs, vs = T @ q, T @ v
    qs[np.flatnonzero(T[:, 0] == template.radius)] -= template.radius * REFERENCE
    return np.concatenate([qs, vs])


def test_rolling_kernel_terms_equal_drakes_slider_plant(template, kernels, states):
    """M, C v - τ_g, the COM, its Jacobian and bias of the kernel's rolling chain equal the
    terms of Drake's plant with the pivot on a slider, reduced by x = r (q0 - q0_ref)."""
    rolling, _ = kernels
    q, v = states
    M, b, g = rolling.mass_matrix(q), rolling.bias(q, v), rolling.gravity(q)
    com, Jc, cb = rolling.com(q), rolling.com_jacobian(q), rolling.com_bias(q, v)
    plant, context = template.plant, template.plant.CreateDefaultContext()
    T = template.T
    for i in range(len(q)):
        M_r, h_r = template.terms(q[i], v[i])
        np.testing.assert_allclose(M[i], M_r, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b[i] - g[i], h_r, rtol=0, atol=1e-12)
        plant.SetPositionsAndVelocities(context, _slider_state(template, q[i], v[i]))
        np.testing.assert_allclose(
            com[i], plant.CalcCenterOfMassPositionInWorld(context)[[0, 2]], rtol=0, atol=1e-12
        )
        J_s = plant.CalcJacobianCenterOfMassTranslationalVelocity(
            context, _V, plant.world_frame(), plant.world_frame()
        )
        np.testing.assert_allclose(Jc[i], (J_s @ T)[[0, 2]], rtol=0, atol=1e-12)
        a_s = plant.CalcBiasCenterOfMassTranslationalAcceleration(
            context, _V, plant.world_frame(), plant.world_frame()
        )
        np.testing.assert_allclose(cb[i], a_s[[0, 2]], rtol=0, atol=1e-12)


def test_rolling_forward_dynamics_and_rollouts_equal_drakes_and_the_general_paths(
    template, kernels, states
):
    """The rolling chain's O(n) recursions (blocks._vdot, blocked._vdot_block, with the rolling
    joint's motion subspace (1, r, 0)) against Drake's slider plant: v̇ to 1e-9 relative (the
    effort limits do not clamp these inputs); and against the general path's M⁻¹ (B u - h),
    which the kernel ran before: forward dynamics, energy and RK4 rollouts to 1e-11, TS-PFL
    torques and rollouts to 1e-9."""
    rolling, _ = kernels
    q, v = states
    rng = np.random.default_rng(3)
    u = rng.uniform(-1.0, 1.0, (len(q), rolling.num_actuators))
    assert not rolling.general
    vdot = rolling.forward_dynamics(q, v, u)
    for i in range(len(q)):
        ref = template.forward_dynamics(q[i], v[i], u[i])
        np.testing.assert_allclose(vdot[i], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    general = PlanarChainKernel.from_plant(
        template.pinned, rolling_radius=template.radius, rolling_reference=REFERENCE
    )
    general.general = True  # the general path (M and its Cholesky factor)
    np.testing.assert_allclose(vdot, general.forward_dynamics(q, v, u), rtol=1e-11, atol=1e-11)
    for a, b in zip(rolling.energy_and_com(q, v), general.energy_and_com(q, v), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # A batch split over the threads (the bit-for-bit block test is below).
    lo = np.maximum(template.pinned.GetPositionLowerLimits(), -2.0)
    hi = np.minimum(template.pinned.GetPositionUpperLimits(), 2.0)
    qb = lo + (hi - lo) * rng.uniform(0.2, 0.8, (150, 5))
    vb = rng.uniform(-1.0, 1.0, (150, 5))
    ub = rng.uniform(-1.0, 1.0, (150, rolling.num_actuators))
    q1, v1, ok1 = rolling.integrate(qb, vb, ub, 0.02, 5)
    q2, v2, ok2 = general.integrate(qb, vb, ub, 0.02, 5)
    np.testing.assert_array_equal(ok1, ok2)
    assert ok1.sum() > 80  # most rows stay within the joint limits
    np.testing.assert_allclose(q1[ok1], q2[ok1], rtol=0, atol=1e-11)
    np.testing.assert_allclose(v1[ok1], v2[ok1], rtol=0, atol=1e-11)
    # TS-PFL: the recursions' torques and rollouts under the held command are the general
    # path's (ÿ = v itself is checked against Drake's rolling dynamics below).
    V = np.array([[3.0, -1.0], [0.5, 0.2], [-6.0, 1.5]])
    ref = rng.uniform(-2.0, 2.0, (len(q), len(rolling.actuated_indices)))
    for q2dd_ref in (None, ref):
        tau1, sig1 = rolling.pfl_com_task(q, v, V, 1e-3, q2dd_ref)
        tau2, sig2 = general.pfl_com_task(q, v, V, 1e-3, q2dd_ref)
        np.testing.assert_allclose(sig1, sig2, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(tau1, tau2, rtol=1e-9, atol=1e-9)
    Vsel = rng.uniform(-2.0, 2.0, (len(qb), 2))
    out1 = rolling.pfl_com_task_integrate(qb, vb, Vsel, 0.02, 5, 1e-3)
    out2 = general.pfl_com_task_integrate(qb, vb, Vsel, 0.02, 5, 1e-3)
    np.testing.assert_array_equal(out1[2], out2[2])
    for a, b in zip(out1[:2], out2[:2], strict=True):
        np.testing.assert_allclose(a[out1[2]], b[out1[2]], rtol=0, atol=1e-9)
    np.testing.assert_allclose(out1[3], out2[3], rtol=1e-8, atol=1e-9)


def test_rolling_blocked_rollout_equals_the_row_by_row_dynamics_to_the_bit(template, kernels):
    """The rolling chain's rollout (blocked._vdot_block, whole blocks of 64 rows and a part
    block, on one thread and on all) gets exactly the arithmetic of RK4 on the row-by-row
    blocks._vdot, to the bit, rows that leave a joint limit included."""
    import numba

    rolling, _ = kernels
    rng = np.random.default_rng(11)
    nb = 3 * 64 + 37
    lo = np.maximum(template.pinned.GetPositionLowerLimits(), -2.0)
    hi = np.minimum(template.pinned.GetPositionUpperLimits(), 2.0)
    q = lo + (hi - lo) * rng.uniform(0.1, 0.9, (nb, 5))
    v = rng.normal(scale=1.0, size=(nb, 5))
    u = rng.uniform(-2.0, 2.0, (nb, rolling.num_actuators))
    qr, vr, okr = _rk4_row_by_row(rolling, q, v, u, 0.004, 5)
    threads = numba.get_num_threads()
    try:
        for n in sorted({1, threads}):
            numba.set_num_threads(n)
            qn, vn, ok = rolling.integrate(q, v, u, 0.02, 5)
            assert 0 < ok.sum() < nb and np.array_equal(ok, okr)
            np.testing.assert_array_equal(qn, qr)
            np.testing.assert_array_equal(vn, vr)
    finally:
        numba.set_num_threads(threads)


def test_rolling_changes_the_dynamics_and_radius_zero_does_not(template, kernels, states):
    """The rolling adds to the passive joint's inertia (about 2 r m |c|: more than 2 % at every
    state drawn here, not rounding), and a kernel with radius 0 is the pinned kernel."""
    rolling, pinned = kernels
    q, v = states
    dM = rolling.mass_matrix(q)[:, 0, 0] - pinned.mass_matrix(q)[:, 0, 0]
    assert np.all(np.abs(dM) / pinned.mass_matrix(q)[:, 0, 0] > 0.02)
    zero = PlanarChainKernel.from_plant(template.pinned, rolling_radius=0.0)
    np.testing.assert_array_equal(zero.mass_matrix(q), pinned.mass_matrix(q))


def test_tspfl_on_the_rolling_chain_gives_the_commanded_com_acceleration(template, kernels, states):
    """Theorem 1 on the rolling chain: the kernel's TS-PFL torques, applied to Drake's rolling
    dynamics, give ÿ = v for the COM angle and distance about the rolling foot centre (the
    pinned plant's ComAngleLength at the same joint angles: the rolling moves the pivot and the
    COM together)."""
    rolling, _ = kernels
    q, v = states
    V = np.array([[3.0, -1.0], [0.5, 0.2], [-6.0, 1.5]])
    tau, sigma = rolling.pfl_com_task(q, v, V, 1e-3)
    plant, task = template.pinned, ComAngleLength(template.pinned)
    context = plant.CreateDefaultContext()
    checked = 0
    for i in range(len(q)):
        if sigma[i] < 1e-2:  # damped near singular poses: ÿ = v is not exact there
            continue
        plant.SetPositionsAndVelocities(context, np.concatenate([q[i], v[i]]))
        _, J, Jdv = task.EvalAt(plant, context, q[i], v[i])
        for a in range(len(V)):
            vdot = template.forward_dynamics(q[i], v[i], tau[i, a])
            np.testing.assert_allclose(np.asarray(J) @ vdot + Jdv, V[a], rtol=0, atol=1e-8)
            checked += 1
    assert checked >= 9


def test_bad_rolling_settings_are_refused(template):
    with pytest.raises(ValueError, match="rolling_radius"):
        PlanarChainKernel.from_plant(template.pinned, rolling_radius=-0.01)
    with pytest.raises(ValueError, match="rolling_radius"):
        PlanarChainKernel.from_plant(template.pinned, rolling_radius=float("nan"))
    with pytest.raises(ValueError, match="revolute"):  # its first joint slides
        PlanarChainKernel.from_plant(cart_pendulum(), rolling_radius=0.01)


def test_a_rollout_refuses_another_plants_kernel_and_the_config_a_non_bool(template):
    from tspfl_drake.errors import ModelParameterError
    from tspfl_drake.planning.rollout import KernelRollout
    from tspfl_drake.rear_up import RearUpConfig

    with pytest.raises(ValueError, match="not the plant's"):
        KernelRollout(
            template.pinned,
            dt=0.04,
            substeps=1,
            kernel=PlanarChainKernel.from_plant(cart_pendulum()),
        )
    config = RearUpConfig()
    config.goal.rolling_feet = "yes"
    with pytest.raises(ModelParameterError, match="rolling_feet"):
        config.validate()


def test_the_compiled_controller_law_refuses_a_rolling_kernel(kernels):
    from tspfl_drake.dynamics.law import COM_ANGLE_LENGTH, TspflLaw

    rolling, _ = kernels
    with pytest.raises(ValueError, match="rolling"):
        TspflLaw(
            rolling,
            kind=COM_ANGLE_LENGTH,
            alpha=1.0,
            sigma_threshold=1e-2,
            raise_on_rank_loss=False,
        )


def test_rolling_replay_with_radius_zero_is_the_pinned_plants_and_rolling_differs():
    """The rolling template's open-loop replay (a Drake system of Drake's slider-plant terms)
    with radius 0 is the pinned MultibodyPlant's replay (simulate_sagittal) to integration
    accuracy; with the feet's radius the same torques turn the passive joint less far (the
    rolling's extra inertia)."""
    from tspfl_drake.rear_up.execution import simulate_sagittal
    from tspfl_drake.rear_up.problem import RearUpPlan
    from tspfl_drake.rear_up.rolling import simulate_rolling
    from tspfl_drake.robots.littledog_poses import sagittal_standing_pose

    q0 = sagittal_standing_pose()
    plan = RearUpPlan(
        t=np.array([0.0, 0.05, 0.1]),
        x=np.concatenate([q0, np.zeros(5)])[None],
        u=np.array([[-1.0, -2.5, 0.1, 0.0], [-0.5, -2.0, 0.0, 0.05]]),
        v=np.zeros((2, 2)),
        stats={},
        wall_s=0.0,
    )
    pinned = simulate_sagittal(plan, samples_per_interval=5)
    zero = simulate_rolling(plan, samples_per_interval=5, template=RollingTemplate(radius=0.0))
    rolling = simulate_rolling(plan, samples_per_interval=5)
    np.testing.assert_array_equal(zero["t"], pinned["t"])
    np.testing.assert_allclose(zero["x"], pinned["x"], rtol=1e-7, atol=1e-8)
    turned_pinned = abs(pinned["x"][-1, 0] - q0[0])
    turned_rolling = abs(rolling["x"][-1, 0] - q0[0])
    assert turned_pinned > 1e-3
    assert 0.5 * turned_pinned < turned_rolling < 0.98 * turned_pinned


def test_com_terms_are_the_com_its_jacobian_and_bias_at_once(kernels, states):
    """kernel.com_terms (one evaluation, as the rear-up's constraints use it) gives exactly
    what com, com_jacobian and com_bias give one by one, on the rolling and the pinned chain."""
    q, v = states
    for kernel in kernels:
        com, Jc, bias = kernel.com_terms(q, v)
        np.testing.assert_array_equal(com, kernel.com(q))
        np.testing.assert_array_equal(Jc, kernel.com_jacobian(q))
        np.testing.assert_array_equal(bias, kernel.com_bias(q, v))
