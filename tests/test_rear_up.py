"""LittleDog rear-up: planned in the sagittal template, executed on the 3-D robot with contact.

One plan and one 3-D run serve the module (fixture); every check recomputes its physical
quantity from the logged states or the plant rather than trusting the report.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pydrake.geometry import Mesh, Role
from pydrake.math import RollPitchYaw

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.rear_up import (
    FootPlacement,
    RearUpConfig,
    RearUpProblem,
    build_littledog_execution,
    chain_points,
    make_sagittal_plant,
    null_space_comparison,
    pivot_force,
    plan_rear_up,
    rear_up_search_config,
    run_rear_up,
)
from tspfl_drake.robots.littledog import (
    GROUND_FRICTION,
    LEGS,
    LITTLEDOG_MODEL_NAME,
    make_littledog_plant,
)
from tspfl_drake.robots.littledog_sagittal import SAGITTAL_JOINT_NAMES, sagittal_parameters

CONFIG = RearUpConfig()


@pytest.fixture(scope="module")
def result():
    return run_rear_up(CONFIG)


@pytest.fixture(scope="module")
def dog_plant():
    _, plant, _ = make_littledog_plant(CONFIG.execution.time_step)
    return plant


def _feet(plant, x):
    """World positions of the four foot centres per logged state, {leg: (T, 3)}."""
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    frames = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    out = {leg: [] for leg in LEGS}
    for xi in x:
        plant.SetPositions(ctx, xi[: plant.num_positions()])
        for leg, f in frames.items():
            out[leg].append(f.CalcPoseInWorld(ctx).translation())
    return {leg: np.array(p) for leg, p in out.items()}


def test_template_kinematics_and_pivot_force_match_the_plant():
    """chain_points and pivot_force (used by the planner's goal and contact checks) equal the
    plant's frame poses and its reaction force at the back-foot joint."""
    plant = make_sagittal_plant()
    problem = RearUpProblem(plant, CONFIG)
    k = problem.kernel
    rng = np.random.default_rng(0)
    ctx = plant.CreateDefaultContext()
    joint = plant.GetJointByName(SAGITTAL_JOINT_NAMES[0])
    for _ in range(4):
        q = problem.q0 + rng.uniform(-0.5, 0.5, 5)
        v = rng.uniform(-3, 3, 5)
        u = rng.uniform(-3, 3, 4)
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        plant.get_actuation_input_port().FixValue(ctx, u)
        pts = chain_points(k, q[None], problem.points)[0]
        for i, name in (
            (0, "front_foot_center"),
            (1, "front_shank"),
            (2, "front_thigh"),
            (3, "body"),
            (4, "back_thigh"),
            (5, "body_center"),
        ):
            p = plant.GetFrameByName(name).CalcPoseInWorld(ctx).translation()[[0, 2]]
            np.testing.assert_allclose(pts[i], p, rtol=0, atol=1e-12, err_msg=name)
        # Drake's reaction force: the world's force on the back shank at the joint frame.
        F_Jc = plant.get_reaction_forces_output_port().Eval(ctx)[int(joint.index())]
        R_WJc = joint.frame_on_child().CalcPoseInWorld(ctx).rotation()
        F_W = (R_WJc @ F_Jc.translational())[[0, 2]]
        np.testing.assert_allclose(
            pivot_force(k, q[None], v[None], u[None])[0], F_W, rtol=0, atol=1e-9
        )


def test_sagittal_plan_reaches_the_goal_within_limits_and_contact(result):
    """Drake's re-simulation of the plan (open loop) on the sagittal plant: front foot >= 0.10 m
    up and ahead of the front hip, body pitched up, torques and joint limits kept, and the back
    foot never pulled or slid (pivot force inside the friction cone)."""
    plant = make_sagittal_plant()
    problem = RearUpProblem(plant, CONFIG)
    x, u = result.sagittal["x"], result.sagittal["u"]
    n = plant.num_positions()
    g = problem.goal_parts(x[-1:, :n], x[-1:, n:])
    assert g["foot_clearance"][0] >= CONFIG.goal.foot_clearance
    assert g["foot_ahead"][0] > 0.0
    assert g["body_pitch"][0] >= CONFIG.goal.min_body_pitch
    # ... and it ends slowly, as the goal asks (joint speeds and the COM's rate, in Drake).
    assert g["joint_speed"][0] <= CONFIG.goal.goal_joint_speed
    assert abs(g["com_rate"][0]) <= CONFIG.goal.goal_com_rate
    assert np.all(np.abs(u) <= 6.0)  # 2 x 3 N m, the lumped left + right actuators
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    assert np.all(x[:, :n] >= lo) and np.all(x[:, :n] <= hi)
    F = pivot_force(problem.kernel, x[:, :n], x[:, n:], u)
    assert np.all(F[:, 1] > 0.0)
    assert np.all(np.abs(F[:, 0]) <= GROUND_FRICTION * F[:, 1] + 1e-9)
    # The planner's refined rollout is what Drake integrates.
    knots = np.searchsorted(result.sagittal["t"], result.plan.t - 1e-12)
    np.testing.assert_allclose(x[knots], result.plan.x, rtol=0, atol=1e-6)


def test_littledog_rears_up_without_slipping_or_touching_the_ground(result, dog_plant):
    """The 3-D run: both front feet clear 0.10 m, the back feet hold (< 1 cm) while the robot
    rears up, the body mesh stays above the ground and the robot does not fall."""
    radius = sagittal_parameters().foot_radius
    feet = _feet(dog_plant, result.x)
    clearance = np.minimum(feet["front_left"][:, 2], feet["front_right"][:, 2]) - radius
    assert clearance.max() > 0.10
    # Phases 1 (weight shift) and 2 (the plan): from the stance to the plan's end.
    t_end = result.plan.weight_shift.end_time + result.plan.duration
    during = result.t <= t_end + 1e-9
    for leg in ("back_left", "back_right"):
        slip = np.linalg.norm(feet[leg][:, :2] - feet[leg][0, :2], axis=1)
        assert slip[during].max() < 0.01, (leg, slip[during].max())
    # Phase 1 keeps all four feet down.
    shift = result.t < result.plan.weight_shift.end_time
    assert clearance[shift].max() < 0.005
    # The body, recomputed from the logged states: its pose through the plant, its lowest point
    # from the convex hull of its mesh (it has no collision geometry).
    parts = make_littledog_plant(CONFIG.execution.time_step)
    plant = parts.plant
    body = plant.GetBodyByName("body", plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME))
    inspector = parts.scene_graph.model_inspector()
    hull = []
    frame = plant.GetBodyFrameIdOrThrow(body.index())
    for gid in inspector.GetGeometries(frame, Role.kIllustration):
        if isinstance(shape := inspector.GetShape(gid), Mesh):
            h = shape.GetConvexHull()
            V = np.array([h.vertex(i) for i in range(h.num_vertices())])
            X = inspector.GetPoseInFrame(gid)
            hull.append((X.rotation().matrix() @ V.T).T + X.translation())
    hull = np.vstack(hull)
    ctx = plant.CreateDefaultContext()
    lowest, height, rpy = [], [], []
    for xi in result.x:
        plant.SetPositions(ctx, xi[: plant.num_positions()])
        X_WB = plant.EvalBodyPoseInWorld(ctx, body)
        lowest.append((X_WB.rotation().matrix() @ hull.T)[2].min() + X_WB.translation()[2])
        height.append(X_WB.translation()[2])
        rpy.append(RollPitchYaw(X_WB.rotation()).vector())
    rpy = np.abs(np.array(rpy))
    assert min(lowest) > 0.0  # the body never reaches the ground (z = 0)
    # The robot does not fall (the report's criteria, RearUpConfig.fall).
    assert min(height) > CONFIG.fall.height
    assert rpy[:, 0].max() < CONFIG.fall.roll and rpy[:, 1].max() < CONFIG.fall.pitch
    assert result.report["littledog"]["min_body_geometry_height"] == pytest.approx(min(lowest))
    # Legs mirrored: left and right feet move alike (hip roll held at 0).
    np.testing.assert_allclose(
        feet["front_left"][:, [0, 2]], feet["front_right"][:, [0, 2]], atol=5e-3
    )


def test_over_limit_rear_up_is_rejected_by_the_planner(result):
    """Below the torque the rear-up needs, the planner raises its diagnostic error instead of
    returning a plan: at 2 % of the effort limits every first command is over the limit (nothing
    is even simulated); at a fifth of the limits the search runs dry."""
    config = RearUpConfig(planner=rear_up_search_config(torque_limit_scale=0.02))
    with pytest.raises(NoPathFoundError, match="exceeds the torque limits") as e:
        plan_rear_up(config)
    assert e.value.stats["nodes_simulated"] == 0
    assert e.value.stats["rejected_torque"] == config.planner.n_values**2
    scale = 0.2  # 1.2 N m per sagittal joint: less than holding the weight shift needs
    assert np.abs(result.plan.u).max() > scale * 6.0
    with pytest.raises(NoPathFoundError, match="no path found") as e:
        plan_rear_up(RearUpConfig(planner=rear_up_search_config(torque_limit_scale=scale)))
    assert e.value.stats["best_foot_clearance"] < CONFIG.goal.foot_clearance


@pytest.mark.slow  # a whole failed search (~10 s)
def test_minimum_norm_solution_alone_cannot_rear_up():
    """Without the null-space foot task the minimum-norm solution leaves the light front leg to
    gravity: the search never lifts the foot to 0.10 m before the template falls forward."""
    with pytest.raises(NoPathFoundError) as e:
        plan_rear_up(RearUpConfig(foot_placement=FootPlacement(enabled=False)))
    st = e.value.stats
    assert st["best_foot_clearance"] < CONFIG.goal.foot_clearance


def test_null_space_moves_the_foot_not_the_com(result):
    """Theorem 2 on the sagittal plant: the plan's template commands under TaskSpacePFL give the
    same COM path with and without the front-foot task in the null space; the foot path moves
    by centimetres."""
    c = null_space_comparison(result.plan, CONFIG, samples=2, accuracy=1e-8)
    a, b = c["minimum_norm"], c["null_space"]
    assert min(a["sigma_min"].min(), b["sigma_min"].min()) > CONFIG.planner.sigma_threshold
    np.testing.assert_allclose(a["com"], b["com"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a["y"], b["y"], rtol=0, atol=1e-9)
    assert np.abs(a["foot"] - b["foot"]).max() > 0.02
    assert b["foot"][-1, 1] > a["foot"][-1, 1] + 0.02  # the foot task lifts the foot


def test_save_writes_log_and_report(result, dog_plant, tmp_path):
    log_path, report_path = result.save(tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["log.npz", "report.json"]
    with np.load(log_path) as z:
        assert set(z.files) == {"t", "x", "position_names"}
        names = [str(s) for s in z["position_names"]]
        assert names == list(dog_plant.GetPositionNames())
        assert z["x"].shape == (len(z["t"]), dog_plant.num_multibody_states())
        np.testing.assert_array_equal(z["x"], result.x)
    report = json.loads(report_path.read_text())
    for side in ("littledog", "sagittal"):
        for key in (
            "max_front_foot_height",
            "max_body_pitch",
            "max_back_foot_slip",
            "fell",
            "max_joint_torque",
            "max_torque_ratio",
        ):
            assert key in report[side], (side, key)
    assert report["plan"]["nodes_simulated"] > 0 and math.isfinite(report["plan"]["wall_s"])


def test_back_feet_hold_over_the_whole_run(result, dog_plant):
    """Back feet within 1 cm of where they started over the whole run: weight shift, rear-up,
    landing (front feet put back down) and hold; the robot does not fall."""
    feet = _feet(dog_plant, result.x)
    for leg in ("back_left", "back_right"):
        slip = np.linalg.norm(feet[leg][:, :2] - feet[leg][0, :2], axis=1)
        assert slip.max() < 0.01, (leg, slip.max())
    assert not result.report["littledog"]["fell"]
    # Part of that displacement is the spherical foot rolling; what is left is sliding.
    assert result.report["littledog"]["max_back_foot_sliding"] < 0.01
    # Landed: all four feet back near the ground at the end.
    for leg, f in feet.items():
        assert f[-1, 2] < 0.03, (leg, f[-1, 2])


def test_servos_stay_within_their_limits_in_every_phase(result):
    """The servo demand u_ff + kp (q_d - q) + kd (v_d - v), recomputed at every plant step of
    the 3-D run with the gains the execution's plant gives each actuator (the front legs'
    compliant; the command of the step's start against the state at its end, as SAP integrates
    the PD), is the torque Drake's plant applied and stays within every actuator's effort limit
    through the weight shift, the rear-up and the landing: nothing the plant would clamp."""
    servo = result.log.servo
    plant = build_littledog_execution(result.plan, CONFIG).plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    actuators = [plant.GetJointActuatorByName(j, inst) for j in result.log.actuator_joint_names]
    kp = np.array([a.get_controller_gains().p for a in actuators])
    kd = np.array([a.get_controller_gains().d for a in actuators])
    assert set(kp) == {CONFIG.execution.pd_kp, CONFIG.execution.front_pd_kp}
    demand = (
        servo.u_feedforward + kp * (servo.q_desired - servo.q) + kd * (servo.v_desired - servo.v)
    )
    np.testing.assert_allclose(servo.net_actuation, demand, rtol=0, atol=1e-9)
    limits = np.array([a.effort_limit() for a in actuators])
    ratio = np.abs(demand) / limits
    assert np.diff(servo.t) == pytest.approx(CONFIG.execution.time_step)
    t_shift = result.plan.weight_shift.end_time
    t_end = t_shift + result.plan.duration
    # A plant step belongs to the phase its end falls in.
    shift = servo.t <= t_shift + 1e-9
    rear = (servo.t > t_shift + 1e-9) & (servo.t <= t_end + 1e-9)
    landing = servo.t > t_end + 1e-9
    assert ratio[shift].max() < 1.0, ratio[shift].max()
    assert ratio[rear].max() <= 1.0, ratio[rear].max()
    assert ratio[landing].max() <= 1.0, ratio[landing].max()
    phases = result.report["littledog"]["phases"]
    assert phases["rear_up"]["max_torque_ratio"] == pytest.approx(ratio[rear].max(), rel=1e-9)
    assert phases["after"]["max_torque_ratio"] == pytest.approx(ratio[landing].max(), rel=1e-9)
    assert phases["after"]["time_fraction_saturated"] == 0.0


def test_the_3d_robots_back_feet_roll_as_the_rolling_template_says(result):
    """The 3-D robot's passive acceleration during the rear-up, finite-differenced from its
    state seen as the template's (joint angles, body pitch), against the template's forward
    dynamics under the torque Drake applied (left and right summed): the template whose back
    feet roll predicts it within 4 % (median, relative to the measured 17-57 rad/s²), the
    pinned template, which turns them about their centre, is several times farther off (its
    passive joint lacks the rolling's inertia, about 2 r m |c|)."""
    from tspfl_drake.rear_up.rolling import passive_acceleration_errors

    plant = build_littledog_execution(result.plan, CONFIG).plant
    err = passive_acceleration_errors(plant, result.log, result.plan)
    assert len(err["rolling"]) == 8
    assert np.median(err["rolling"]) < 0.04, err
    assert np.median(err["pinned"]) > 3 * np.median(err["rolling"]), err


def test_front_stance_damping_starts_the_plan_from_its_own_state(result, dog_plant):
    """The front legs' stance damping (joint damping during the weight shift, cleared at the
    plan's start) holds the body while the load moves onto the back legs: the 3-D robot's
    passive angle at the plan's start (its state seen as the template's) is within 3 mrad of
    the plan's first knot, and several times closer than the same weight shift without it.
    The damping torque is -d v on the front hips and knees before the plan and 0 from then on,
    and the report's peak is its largest."""
    from tspfl_drake.rear_up.execution import simulate_littledog
    from tspfl_drake.rear_up.rolling import sagittal_state_of_littledog

    t1 = result.plan.weight_shift.end_time
    planned = result.plan.x[0][0]
    k = int(np.argmin(np.abs(result.t - t1)))
    damped = sagittal_state_of_littledog(dog_plant, result.x[k])[0] - planned
    undamped_config = RearUpConfig()
    undamped_config.execution.front_stance_damping = 0.0
    log = simulate_littledog(result.plan, undamped_config, until=t1)
    undamped = sagittal_state_of_littledog(dog_plant, log.x[-1])[0] - planned
    assert log.t[-1] == pytest.approx(t1)
    assert abs(damped) < 0.003, (damped, undamped)
    assert abs(undamped) > 3 * abs(damped), (damped, undamped)

    # The damping is the plant's during the weight shift and cleared at the plan's start.
    seen = {}

    def capture(sim):
        seen["sim"] = sim
        seen["at_start"] = _front_damping(sim)

    simulate_littledog(result.plan, CONFIG, until=t1 + 0.01, on_simulator=capture)
    assert seen["at_start"] == [CONFIG.execution.front_stance_damping] * 4
    assert _front_damping(seen["sim"]) == [0.0] * 4

    servo = result.log.servo
    torque = servo.stance_damping_torque()
    d = CONFIG.execution.front_stance_damping
    names = result.log.actuator_joint_names
    front = np.array([j.startswith("front_") and not j.endswith("_roll") for j in names])
    before = servo.t <= t1 + 1e-9  # steps that start before the plan
    np.testing.assert_allclose(torque[before][:, front], -d * servo.v[before][:, front])
    assert not np.any(torque[before][:, ~front])
    assert not np.any(torque[~before])
    assert np.abs(torque).max() > 0.05
    peak = result.report["littledog"]["stance_damping_peak_torque"]
    assert peak == pytest.approx(np.abs(torque).max())
    # A servo that supplied the damper's torque too would still be within its limits.
    total = np.abs(servo.demanded() + torque)[before] / servo.effort_limit
    assert total.max() < 1.0, total.max()


def _front_damping(sim) -> list[float]:
    """The front hips' and knees' joint damping in a LittleDog run's plant context."""
    plant = sim.get_system().GetSubsystemByName("plant")
    ctx = plant.GetMyContextFromRoot(sim.get_context())
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    names = [
        plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices(inst)
    ]
    joints = [
        plant.GetJointByName(j, inst)
        for j in names
        if j.startswith("front_") and not j.endswith("_roll")
    ]
    return [float(j.GetDampingVector(ctx)[0]) for j in joints]


def test_lowest_z_is_the_lowest_vertex_of_the_rotated_outline():
    """template.lowest_z (the support function: one vertex per configuration, looked up from the
    link's angle) gives the same numbers as the least z over every vertex of the outline in the
    world, to the bit: the body outline, its coarse subset, a shifted copy and a triangle, on
    configurations that turn the body through every angle several times."""
    from tspfl_drake.dynamics import PlanarChainKernel
    from tspfl_drake.rear_up.template import (
        BODY,
        body_outline,
        coarse_body_outline,
        link_points,
        lowest_z,
    )

    kernel = PlanarChainKernel.from_plant(make_sagittal_plant())
    q = np.random.default_rng(5).uniform(-7.0, 7.0, (4000, 5))
    triangle = np.array([[0.0, 0.0], [0.1, 0.0], [0.02, 0.05]])  # counter-clockwise
    for polygon in (body_outline(), coarse_body_outline()[0], body_outline() + 0.03, triangle):
        fast = lowest_z(kernel, q, BODY, polygon)
        every = link_points(kernel, q, BODY, polygon)[:, :, 1].min(axis=1)
        np.testing.assert_array_equal(fast, every)
    # A clockwise or non-convex outline, and a pose of other configurations, are refused.
    from tspfl_drake.errors import ModelParameterError
    from tspfl_drake.rear_up.template import chain_pose

    for bad in (triangle[::-1], np.array([[0.0, 0.0], [0.1, 0.0], [0.05, 0.01], [0.05, 0.05]])):
        with pytest.raises(ModelParameterError, match="counter-clockwise"):
            lowest_z(kernel, q, BODY, bad)
    with pytest.raises(ValueError, match="a pose of 4000 configurations for 10"):
        lowest_z(kernel, q[:10], BODY, triangle, chain_pose(kernel, q))
