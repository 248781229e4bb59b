"""LittleDog: the 3-D robot, its effort limits and stance, and the sagittal PAAAA model."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, PdControllerGains
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from tspfl_drake.errors import MissingDependencyError, ModelParameterError
from tspfl_drake.robots import joint_pattern
from tspfl_drake.robots.littledog import (
    JOINT_TYPES,
    LEGS,
    LITTLEDOG_EFFORT_LIMITS,
    LITTLEDOG_MODEL_NAME,
    add_littledog,
    littledog_joint_type,
    make_littledog_plant,
)
from tspfl_drake.robots.littledog_poses import (
    littledog_standing_height,
    littledog_standing_joint_angles,
    sagittal_from_littledog_joints,
    sagittal_standing_pose,
    sagittal_to_littledog_joints,
    set_littledog_from_sagittal,
    set_littledog_standing_pose,
)
from tspfl_drake.robots.littledog_sagittal import (
    FRONT_PIVOT_JOINT_NAMES,
    FRONT_PIVOT_LINK_NAMES,
    SAGITTAL_JOINT_NAMES,
    SAGITTAL_LINK_NAMES,
    add_littledog_sagittal,
    make_littledog_sagittal_plant,
    sagittal_parameters,
    sagittal_urdf,
    sagittal_urdf_path,
)


@pytest.fixture(scope="module")
def dog():
    """A continuous 3-D LittleDog without ground (kinematics and energies only)."""
    plant = MultibodyPlant(0.0)
    instance = add_littledog(plant, ground=False)
    plant.Finalize()
    return plant, instance


@pytest.fixture(scope="module")
def sag():
    return make_littledog_sagittal_plant()


def _xz(p):
    return np.asarray(p)[[0, 2]]


def _random_sagittal_q(rng, sag_plant):
    """A configuration inside the joint limits, knees and hips anywhere in their range."""
    lo, hi = sag_plant.GetPositionLowerLimits(), sag_plant.GetPositionUpperLimits()
    lo, hi = np.where(np.isfinite(lo), lo, -math.pi), np.where(np.isfinite(hi), hi, math.pi)
    return rng.uniform(lo, hi)


# --- 3-D model --------------------------------------------------------------------------------


def test_littledog_sizes_and_effort_limits():
    builder, plant, scene_graph = make_littledog_plant(time_step=1e-3)
    instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    assert (plant.num_positions(), plant.num_velocities(), plant.num_actuators()) == (19, 18, 12)
    assert plant.time_step() == 1e-3  # discrete
    assert len(plant.GetFloatingBaseBodies()) == 1
    seen = set()
    for a in plant.GetJointActuatorIndices(instance):
        actuator = plant.get_joint_actuator(a)
        joint_type = littledog_joint_type(actuator.joint().name())
        assert actuator.effort_limit() == LITTLEDOG_EFFORT_LIMITS[joint_type]
        seen.add(actuator.joint().name())
    assert seen == {f"{leg}_{t}" for leg in LEGS for t in JOINT_TYPES}
    assert LITTLEDOG_EFFORT_LIMITS == {"hip_roll": 2.0, "hip_pitch": 3.0, "knee": 3.0}
    # The ground is a world collision geometry with friction 1.
    inspector = scene_graph.model_inspector()
    (ground,) = plant.GetCollisionGeometriesForBody(plant.world_body())
    mu = inspector.GetProximityProperties(ground).GetProperty("material", "coulomb_friction")
    assert mu.static_friction() == mu.dynamic_friction() == 1.0


def test_effort_limits_are_enforced(dog):
    """MultibodyPlant clamps actuation: 100 N m on every joint acts like the limit itself."""
    plant, _ = dog
    context = plant.CreateDefaultContext()
    set_littledog_standing_pose(plant, context)
    limits = np.array(
        [
            LITTLEDOG_EFFORT_LIMITS[
                littledog_joint_type(plant.get_joint_actuator(a).joint().name())
            ]
            for a in plant.GetJointActuatorIndices()
        ]
    )
    port = plant.get_actuation_input_port()
    port.FixValue(context, 100.0 * np.ones(12))
    xdot_big = plant.EvalTimeDerivatives(context).CopyToVector()
    port.FixValue(context, limits)
    xdot_limit = plant.EvalTimeDerivatives(context).CopyToVector()
    np.testing.assert_allclose(xdot_big, xdot_limit, rtol=0, atol=1e-9)


def test_effort_limits_hold_two_leg_stance_with_margin(dog):
    """Half the weight on one foot in the nominal stance needs < 1/2 of every limit.

    Statics of a leg with the body held: u = -J_vᵀ f - (gravity on the leg), f = (0, 0, W/2).
    """
    plant, instance = dog
    context = plant.CreateDefaultContext()
    set_littledog_standing_pose(plant, context)
    weight = plant.CalcTotalMass(context) * -plant.gravity_field().gravity_vector()[2]  # N
    tau_g = plant.CalcGravityGeneralizedForces(context)
    for leg in LEGS:
        foot = plant.GetFrameByName(f"{leg}_foot_center", instance)
        J_v = plant.CalcJacobianTranslationalVelocity(
            context,
            JacobianWrtVariable.kV,
            foot,
            np.zeros(3),
            plant.world_frame(),
            plant.world_frame(),
        )
        u = -J_v.T @ np.array([0.0, 0.0, weight / 2]) - tau_g
        for t in JOINT_TYPES:
            i = plant.GetJointByName(f"{leg}_{t}", instance).velocity_start()
            assert abs(u[i]) <= 0.5 * LITTLEDOG_EFFORT_LIMITS[t], (leg, t, u[i])
        knee = plant.GetJointByName(f"{leg}_knee", instance).velocity_start()
        assert abs(u[knee]) > 0.5  # the knee does carry the load (N m): not a vacuous check


def test_standing_pose_puts_feet_under_hips_on_the_ground(dog):
    plant, instance = dog
    context = plant.CreateDefaultContext()
    set_littledog_standing_pose(plant, context, p_WB_xy=(0.3, -0.2))
    radius = sagittal_parameters().foot_radius
    X_WB = plant.GetFreeBodyPose(context, plant.GetBodyByName("body", instance))
    assert X_WB.rotation().IsExactlyIdentity()
    np.testing.assert_allclose(X_WB.translation(), [0.3, -0.2, littledog_standing_height()])
    for leg in LEGS:
        p_foot = plant.GetFrameByName(f"{leg}_foot_center", instance).CalcPoseInWorld(context)
        p_hip = plant.GetFrameByName(f"{leg}_upper_leg", instance).CalcPoseInWorld(context)
        assert abs(p_foot.translation()[0] - p_hip.translation()[0]) < 1e-12
        assert abs(p_foot.translation()[2] - radius) < 1e-12  # sphere bottom at z = 0
    angles = littledog_standing_joint_angles()
    for name, angle in angles.items():
        assert plant.GetJointByName(name, instance).get_angle(context) == angle
        lo = plant.GetJointByName(name, instance).position_lower_limits()[0]
        hi = plant.GetJointByName(name, instance).position_upper_limits()[0]
        assert lo < angle < hi


def _simulate_stance(kp: float, kd: float, duration: float = 1.0):
    """Drops LittleDog from 5 mm above the stance with joint PD (gains in N m/rad, N m s/rad)."""
    builder, plant, _ = make_littledog_plant(time_step=1e-3, finalize=False)
    instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    if kp > 0:
        for a in plant.GetJointActuatorIndices():
            plant.get_joint_actuator(a).set_controller_gains(PdControllerGains(p=kp, d=kd))
    plant.Finalize()
    simulator = Simulator(builder.Build())
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    set_littledog_standing_pose(plant, context)
    body = plant.GetBodyByName("body", instance)
    h0 = littledog_standing_height()
    plant.SetFreeBodyPose(context, body, RigidTransform([0.0, 0.0, h0 + 0.005]))
    angles = littledog_standing_joint_angles()
    q_d = [
        angles[plant.get_joint_actuator(a).joint().name()]
        for a in plant.GetJointActuatorIndices(instance)
    ]
    x_d = np.concatenate([q_d, np.zeros(len(q_d))])  # [q_d, v_d] in actuator order
    plant.get_desired_state_input_port(instance).FixValue(context, x_d)
    plant.get_actuation_input_port(instance).FixValue(context, np.zeros(len(q_d)))
    heights = []
    for t in np.linspace(duration / 20, duration, 20):
        simulator.AdvanceTo(t)
        heights.append(plant.GetFreeBodyPose(context, body).translation()[2])
    return plant, instance, context, np.array(heights), h0


def test_pd_held_stance_settles_on_the_ground():
    """Discrete plant (1 ms, SAP), joint PD at the stance, actuation clamped at the effort
    limits: over 1 s the robot lands, settles and stays standing."""
    plant, instance, context, heights, h0 = _simulate_stance(kp=20.0, kd=0.5)
    X_WB = plant.GetFreeBodyPose(context, plant.GetBodyByName("body", instance))
    # Sane band: no fall-through (the passive robot ends near 0.05 m, see below), no explosion.
    assert np.all(heights > h0 - 0.03) and np.all(heights < h0 + 0.01), heights
    assert abs(heights[-1] - h0) < 0.01  # PD sag only
    assert np.linalg.norm(X_WB.translation()[:2]) < 0.01  # no sliding away
    assert X_WB.rotation().ToAngleAxis().angle() < 0.05  # body stays level
    v = plant.GetVelocities(context, instance)
    assert np.max(np.abs(v)) < 0.05, v  # settled (m/s, rad/s)
    radius = sagittal_parameters().foot_radius
    for leg in LEGS:
        p_foot = plant.GetFrameByName(f"{leg}_foot_center", instance).CalcPoseInWorld(context)
        assert abs(p_foot.translation()[2] - radius) < 2e-3, leg  # on the ground, not in it


def test_unpowered_robot_collapses():
    """The control case: without PD the same drop folds the legs (the band above is not vacuous)."""
    *_, heights, h0 = _simulate_stance(kp=0.0, kd=0.0, duration=0.5)
    assert heights[-1] < h0 - 0.05, heights
    assert heights[-1] > 0.0  # resting on its legs/shins, not through the ground


def test_missing_underactuated_raises_with_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "underactuated", None)  # `import underactuated` now fails
    with pytest.raises(MissingDependencyError, match="pip install underactuated"):
        add_littledog(MultibodyPlant(0.0), ground=False)
    with pytest.raises(MissingDependencyError, match="pip install underactuated"):
        make_littledog_plant()
    with pytest.raises(ImportError):  # MissingDependencyError is an ImportError too
        make_littledog_plant()
    # The shipped sagittal model needs nothing but tspfl_drake.
    assert make_littledog_sagittal_plant().num_positions() == 5


# --- sagittal model -----------------------------------------------------------------------------


def test_shipped_sagittal_urdf_is_generated():
    assert sagittal_urdf_path().read_text() == sagittal_urdf()


def test_sagittal_structure_mass_and_limits(sag, dog):
    plant, instance = dog
    assert sag.num_positions() == 5 and sag.num_velocities() == 5
    assert sag.num_actuators() == 4
    assert joint_pattern(sag) == "PAAAA"
    for i, name in enumerate(SAGITTAL_JOINT_NAMES):
        assert sag.GetJointByName(name).position_start() == i
    for name in SAGITTAL_LINK_NAMES:
        sag.GetBodyByName(name)
    m3 = plant.CalcTotalMass(plant.CreateDefaultContext())
    assert abs(sag.CalcTotalMass(sag.CreateDefaultContext()) - m3) < 1e-9
    assert abs(m3 - 2.7464) < 1e-12  # 1.8 + 4 (0.0623 + 0.1279 + 0.0464)
    # Limits: the front pitch/knee limits as is; the back ones negated and swapped because the
    # chain runs through the back leg from the foot up.
    expected = {
        "back_knee": (-3.1, 1.0, "back_left_knee", -1),
        "back_hip": (-3.5, 2.4, "back_left_hip_pitch", -1),
        "front_hip": (-3.5, 2.4, "front_left_hip_pitch", 1),
        "front_knee": (-3.1, 1.0, "front_left_knee", 1),
    }
    for name, (lo, hi, ld_name, sign) in expected.items():
        j = sag.GetJointByName(name)
        assert (j.position_lower_limits()[0], j.position_upper_limits()[0]) == (lo, hi)
        ld = plant.GetJointByName(ld_name, instance)
        ld_lo, ld_hi = ld.position_lower_limits()[0], ld.position_upper_limits()[0]
        assert (lo, hi) == ((ld_lo, ld_hi) if sign > 0 else (-ld_hi, -ld_lo))
        actuator = sag.GetJointActuatorByName(name)
        assert actuator.effort_limit() == 2 * LITTLEDOG_EFFORT_LIMITS[littledog_joint_type(ld_name)]
    foot = sag.GetJointByName("back_foot")
    assert np.isinf(foot.position_lower_limits()[0]) and np.isinf(foot.position_upper_limits()[0])


def test_joint_map_mirrors_legs_and_inverts(sag):
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = _random_sagittal_q(rng, sag)
        angles = sagittal_to_littledog_joints(q)
        assert len(angles) == 12
        for end in ("front", "back"):
            for t in JOINT_TYPES:
                assert angles[f"{end}_left_{t}"] == angles[f"{end}_right_{t}"]
            assert angles[f"{end}_left_hip_roll"] == 0.0
        body_pitch = q[0] + q[1] + q[2]
        np.testing.assert_allclose(
            sagittal_from_littledog_joints(angles, body_pitch), q, atol=1e-14
        )


#: (sagittal frame, LittleDog frames at the same point), per chain.
FK_PAIRS = {
    "back": [
        ("back_foot_center", ("back_left_foot_center", "back_right_foot_center")),
        ("back_thigh", ("back_left_lower_leg", "back_right_lower_leg")),  # back knees
        ("body", ("back_left_upper_leg", "back_right_upper_leg")),  # back hips
        ("body_center", ("body",)),
        ("front_thigh", ("front_left_upper_leg", "front_right_upper_leg")),  # front hips
        ("front_shank", ("front_left_lower_leg", "front_right_lower_leg")),  # front knees
        ("front_foot_center", ("front_left_foot_center", "front_right_foot_center")),
    ],
    "front": [
        ("front_foot_center", ("front_left_foot_center", "front_right_foot_center")),
        ("front_thigh", ("front_left_lower_leg", "front_right_lower_leg")),  # front knees
        ("body", ("front_left_upper_leg", "front_right_upper_leg")),  # front hips
        ("body_center", ("body",)),
        ("back_thigh", ("back_left_upper_leg", "back_right_upper_leg")),  # back hips
        ("back_shank", ("back_left_lower_leg", "back_right_lower_leg")),  # back knees
        ("back_foot_center", ("back_left_foot_center", "back_right_foot_center")),
    ],
}


def _compare_fk(plant, instance, context, sag, sag_context, tol, pivot="back"):
    """x-z of LittleDog's hips, knees and feet equal the sagittal model's joints and feet."""
    for sag_name, names in FK_PAIRS[pivot]:
        p_s = _xz(sag.GetFrameByName(sag_name).CalcPoseInWorld(sag_context).translation())
        for name in names:
            p_3 = _xz(plant.GetFrameByName(name, instance).CalcPoseInWorld(context).translation())
            np.testing.assert_allclose(p_3, p_s, rtol=0, atol=tol, err_msg=f"{sag_name}/{name}")


def test_sagittal_forward_kinematics_matches_littledog(dog, sag):
    """Joint map + body pose from the sagittal body link: every foot lands where the sagittal
    model says (x-z, to 1e-9 m), for random poses and the stance."""
    plant, instance = dog
    context = plant.CreateDefaultContext()
    sag_context = sag.CreateDefaultContext()
    body = plant.GetBodyByName("body", instance)
    rng = np.random.default_rng(1)
    poses = [sagittal_standing_pose()] + [_random_sagittal_q(rng, sag) for _ in range(5)]
    for q in poses:
        sag.SetPositions(sag_context, q)
        for name, angle in sagittal_to_littledog_joints(q).items():
            plant.GetJointByName(name, instance).set_angle(context, angle)
        # Body orientation from the sagittal body link; then slide the robot so its back feet
        # sit on the sagittal pivot (the world origin).
        R_WS = sag.GetBodyByName("body").body_frame().CalcPoseInWorld(sag_context).rotation()
        plant.SetFreeBodyPose(context, body, RigidTransform(R_WS, [0.0, 0.0, 0.0]))
        p_back = plant.GetFrameByName("back_left_foot_center", instance).CalcPoseInWorld(context)
        shift = -p_back.translation()
        shift[1] = 0.0  # the y-offset of the legs aside
        plant.SetFreeBodyPose(context, body, RigidTransform(R_WS, shift))
        _compare_fk(plant, instance, context, sag, sag_context, tol=1e-9)
        # The library's own placement agrees (pivot at the origin, body on y = 0).
        context2 = plant.CreateDefaultContext()
        set_littledog_from_sagittal(plant, context2, q, p_W_pivot=(0.0, 0.0, 0.0))
        _compare_fk(plant, instance, context2, sag, sag_context, tol=1e-9)


def test_sagittal_dynamics_match_littledog_energies_and_com(dog, sag):
    """The lumping is exact for mirrored legs: same COM (x-z), kinetic and potential energy."""
    plant, instance = dog
    context = plant.CreateDefaultContext()
    sag_context = sag.CreateDefaultContext()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = _random_sagittal_q(rng, sag)
        v = rng.normal(scale=2.0, size=5)
        sag.SetPositions(sag_context, q)
        sag.SetVelocities(sag_context, v)
        set_littledog_from_sagittal(plant, context, q, v, p_W_pivot=(0.0, 0.0, 0.0))
        _compare_dynamics(plant, instance, context, sag, sag_context, "back")


def _compare_dynamics(plant, instance, context, sag, sag_context, pivot):
    """The same kinetic and potential energy and COM (x-z) in both models, and the 3-D robot's
    ``pivot`` feet at rest (its body pose and velocity follow the sagittal body)."""
    ke_s, ke_3 = sag.CalcKineticEnergy(sag_context), plant.CalcKineticEnergy(context)
    pe_s, pe_3 = sag.CalcPotentialEnergy(sag_context), plant.CalcPotentialEnergy(context)
    assert ke_s > 1e-3  # moving
    assert abs(ke_s - ke_3) < 1e-9 * ke_s, (ke_s, ke_3)
    assert abs(pe_s - pe_3) < 1e-9, (pe_s, pe_3)
    np.testing.assert_allclose(
        _xz(sag.CalcCenterOfMassPositionInWorld(sag_context)),
        _xz(plant.CalcCenterOfMassPositionInWorld(context)),
        rtol=0,
        atol=1e-12,
    )
    V_feet = [
        plant.GetFrameByName(f, instance).CalcSpatialVelocityInWorld(context).translational()
        for f in (f"{pivot}_left_foot_center", f"{pivot}_right_foot_center")
    ]
    np.testing.assert_allclose(V_feet, np.zeros((2, 3)), atol=1e-12)


def test_sagittal_standing_pose_matches_3d_stance(sag):
    q = sagittal_standing_pose()
    assert sagittal_to_littledog_joints(q) == pytest.approx(littledog_standing_joint_angles())
    context = sag.CreateDefaultContext()
    sag.SetPositions(context, q)
    R_WS = sag.GetBodyByName("body").body_frame().CalcPoseInWorld(context).rotation()
    assert R_WS.IsNearlyIdentity(1e-14)  # body level
    p_front = sag.GetFrameByName("front_foot_center").CalcPoseInWorld(context).translation()
    assert abs(p_front[2]) < 1e-12  # both feet at the pivot's height: on the same ground
    p_body = sag.GetFrameByName("body_center").CalcPoseInWorld(context).translation()
    radius = sagittal_parameters().foot_radius
    assert abs(p_body[2] + radius - littledog_standing_height()) < 1e-12
    lo, hi = sag.GetPositionLowerLimits(), sag.GetPositionUpperLimits()
    assert np.all(lo < q) and np.all(q < hi)


def test_sagittal_links_have_visuals():
    """Every link shows in Meshcat: a rod/box plus a joint ball (and the feet)."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.0)
    add_littledog_sagittal(plant)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    for name in SAGITTAL_LINK_NAMES:
        frame_id = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(name).index())
        n_visual = len(inspector.GetGeometries(frame_id, Role.kIllustration))
        assert n_visual >= (3 if name.endswith("shank") else 2), name


# --- the chain pinned at the front feet (a bound's front stance) ---------------------------------


@pytest.fixture(scope="module")
def front():
    return make_littledog_sagittal_plant(pivot="front")


def test_shipped_front_pivot_urdf_is_generated():
    text = sagittal_urdf(sagittal_parameters("front"))
    assert sagittal_urdf_path("front").read_text() == text
    assert text != sagittal_urdf()


def test_front_pivot_structure_mass_and_limits(front, dog):
    plant, instance = dog
    assert joint_pattern(front) == "PAAAA"
    for i, name in enumerate(FRONT_PIVOT_JOINT_NAMES):
        assert front.GetJointByName(name).position_start() == i
    for name in FRONT_PIVOT_LINK_NAMES:
        front.GetBodyByName(name)
    m3 = plant.CalcTotalMass(plant.CreateDefaultContext())
    assert abs(front.CalcTotalMass(front.CreateDefaultContext()) - m3) < 1e-9
    # Now the chain runs up the front leg (those limits negated and swapped), down the back one.
    expected = {
        "front_knee": ("front_left_knee", -1),
        "front_hip": ("front_left_hip_pitch", -1),
        "back_hip": ("back_left_hip_pitch", 1),
        "back_knee": ("back_left_knee", 1),
    }
    for name, (ld_name, sign) in expected.items():
        j = front.GetJointByName(name)
        ld = plant.GetJointByName(ld_name, instance)
        ld_lo, ld_hi = ld.position_lower_limits()[0], ld.position_upper_limits()[0]
        lo, hi = j.position_lower_limits()[0], j.position_upper_limits()[0]
        assert (lo, hi) == ((ld_lo, ld_hi) if sign > 0 else (-ld_hi, -ld_lo))
        limit = 2 * LITTLEDOG_EFFORT_LIMITS[littledog_joint_type(ld_name)]
        assert front.GetJointActuatorByName(name).effort_limit() == limit


def test_front_pivot_kinematics_energies_and_com_match_littledog(dog, front):
    """Placed by the front-pivot chain, the 3-D robot's joints, body and feet are where the
    chain says (x-z, 1e-9 m), with the same COM, kinetic and potential energy, and its front
    feet at rest: the lumping is exact for this chain too."""
    plant, instance = dog
    context = plant.CreateDefaultContext()
    fctx = front.CreateDefaultContext()
    rng = np.random.default_rng(11)
    poses = [sagittal_standing_pose(pivot="front")] + [
        _random_sagittal_q(rng, front) for _ in range(5)
    ]
    for q in poses:
        v = rng.normal(scale=2.0, size=5)
        front.SetPositions(fctx, q)
        front.SetVelocities(fctx, v)
        set_littledog_from_sagittal(plant, context, q, v, p_W_pivot=(0.0, 0.0, 0.0), pivot="front")
        _compare_fk(plant, instance, context, front, fctx, 1e-9, pivot="front")
        _compare_dynamics(plant, instance, context, front, fctx, "front")


def test_both_chains_describe_the_same_pose(dog, sag):
    """A pose of the back-pivot chain, re-expressed in the front-pivot chain from the 3-D joint
    angles and body pitch and pinned where the 3-D front feet are, puts every body where it was;
    the stance is level and on the ground in both."""
    plant, instance = dog
    c_back, c_front = plant.CreateDefaultContext(), plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for q in [sagittal_standing_pose()] + [_random_sagittal_q(rng, sag) for _ in range(4)]:
        set_littledog_from_sagittal(plant, c_back, q, p_W_pivot=(0.1, 0.0, 0.2))
        angles = sagittal_to_littledog_joints(q)
        pitch = float(q[:3].sum())
        q_front = sagittal_from_littledog_joints(angles, pitch, pivot="front")
        assert sagittal_to_littledog_joints(q_front, pivot="front") == pytest.approx(angles)
        foot = plant.GetFrameByName("front_left_foot_center", instance)
        p_foot = foot.CalcPoseInWorld(c_back).translation()
        set_littledog_from_sagittal(
            plant, c_front, q_front, p_W_pivot=(p_foot[0], 0.0, p_foot[2]), pivot="front"
        )
        for body in plant.GetBodyIndices(instance):
            b = plant.get_body(body)
            X1, X2 = b.EvalPoseInWorld(c_back), b.EvalPoseInWorld(c_front)
            np.testing.assert_allclose(X2.GetAsMatrix34(), X1.GetAsMatrix34(), atol=1e-12)
    # The stance in the front chain: body level, the back feet on the pivot's ground.
    fplant = make_littledog_sagittal_plant(pivot="front")
    ctx = fplant.CreateDefaultContext()
    fplant.SetPositions(ctx, sagittal_standing_pose(pivot="front"))
    R = fplant.GetBodyByName("body").body_frame().CalcPoseInWorld(ctx).rotation()
    assert R.IsNearlyIdentity(1e-14)
    p_back = fplant.GetFrameByName("back_foot_center").CalcPoseInWorld(ctx).translation()
    assert abs(p_back[2]) < 1e-12 and p_back[0] < -0.15


def test_unknown_pivot_is_refused():
    with pytest.raises(ModelParameterError, match="pivot must be one of back, front"):
        sagittal_parameters("middle")
    with pytest.raises(ModelParameterError, match="pivot must be one of"):
        sagittal_to_littledog_joints(np.zeros(5), pivot="Front")


def test_front_pivot_chain_is_the_back_pivot_chain_mirrored(sag, front):
    """LittleDog is symmetric front to back in the plane: the front-pivot chain at (-q, -v, -u)
    accelerates exactly as the back-pivot chain at (q, v, u), mirrored, its stance is the
    mirrored stance and its limits the mirrored limits. So a plan on the back feet, negated, is
    a plan on the front feet (a bound's second stance is the first one mirrored)."""
    np.testing.assert_array_equal(sagittal_standing_pose(pivot="front"), -sagittal_standing_pose())
    np.testing.assert_array_equal(front.GetPositionLowerLimits(), -sag.GetPositionUpperLimits())
    np.testing.assert_array_equal(front.GetEffortUpperLimits(), sag.GetEffortUpperLimits())
    cb, cf = sag.CreateDefaultContext(), front.CreateDefaultContext()
    rng = np.random.default_rng(2)
    for _ in range(5):
        q, v, u = _random_sagittal_q(rng, sag), rng.normal(size=5), rng.normal(size=4)
        sag.SetPositions(cb, q)
        sag.SetVelocities(cb, v)
        sag.get_actuation_input_port().FixValue(cb, u)
        front.SetPositions(cf, -q)
        front.SetVelocities(cf, -v)
        front.get_actuation_input_port().FixValue(cf, -u)
        a_back = sag.EvalTimeDerivatives(cb).CopyToVector()[5:]
        a_front = front.EvalTimeDerivatives(cf).CopyToVector()[5:]
        np.testing.assert_allclose(a_front, -a_back, rtol=1e-12, atol=1e-9)
        assert abs(front.CalcPotentialEnergy(cf) - sag.CalcPotentialEnergy(cb)) < 1e-12
