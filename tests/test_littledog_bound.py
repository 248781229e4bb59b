"""LittleDog's bound as far as it goes: a rocking gait on flat ground that lifts on the back
feet, then on the front feet (planned in the mirrored template), each half from where the 3-D
robot stands, with contact and the servos' limits.

One 3-stride run serves the module (fixture, about 13 s); the physical checks recompute their
quantities from the logged states rather than trusting the report.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RollPitchYaw

from tspfl_drake import scenarios
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import ModelParameterError, ScenarioError
from tspfl_drake.rear_up import BoundConfig, chain_points, make_sagittal_plant, run_bound
from tspfl_drake.rear_up.execution import free_leg_mask, joint_map
from tspfl_drake.rear_up.stride_shift import chain_state, stance_shift
from tspfl_drake.rear_up.template import FRONT_SHANK
from tspfl_drake.rear_up.weight_shift import StanceKinematics
from tspfl_drake.robots.littledog import LEGS, LITTLEDOG_MODEL_NAME, make_littledog_plant
from tspfl_drake.robots.littledog_poses import (
    sagittal_standing_pose,
    set_littledog_from_sagittal,
)
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters

ROOT = Path(__file__).resolve().parents[1]
RADIUS = sagittal_parameters().foot_radius


@pytest.fixture(scope="module")
def result():
    return run_bound(BoundConfig(strides=3))


@pytest.fixture(scope="module")
def feet(result):
    """Per logged sample: the feet centres (T, 4, 3), body position (T, 3) and roll-pitch-yaw."""
    plant = make_littledog_plant().plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    frames = [plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS]
    body = plant.GetBodyByName("body", inst)
    P, B, rpy = [], [], []
    rows = np.unique(np.r_[np.arange(0, len(result.t), 5), len(result.t) - 1])
    for x in result.x[rows]:
        plant.SetPositions(ctx, x[: plant.num_positions()])
        P.append([f.CalcPoseInWorld(ctx).translation() for f in frames])
        X = body.EvalPoseInWorld(ctx)
        B.append(X.translation())
        rpy.append(RollPitchYaw(X.rotation()).vector())
    return dict(t=result.t[rows], P=np.array(P), B=np.array(B), rpy=np.array(rpy))


def _pair(end):
    return [LEGS.index(f"{end}_left"), LEGS.index(f"{end}_right")]


def test_three_strides_without_falling_within_the_servo_limits(result, feet):
    """Six halves, alternating pivots; the body never drops, rolls, pitches or turns beyond the
    fall criteria; every phase of every half asks the servos for at most their limit."""
    rep = result.report
    assert rep["strides"] == 3 and [h["pivot"] for h in rep["halves"]] == ["back", "front"] * 3
    fall = BoundConfig().fall
    assert feet["B"][:, 2].min() > fall.height
    assert np.abs(feet["rpy"][:, 0]).max() < fall.roll
    assert np.abs(feet["rpy"][:, 1]).max() < fall.pitch
    assert np.abs(feet["rpy"][:, 2]).max() < 0.01  # it goes straight
    assert not rep["fell"]
    for half in rep["halves"]:
        for phase, ratio in half["max_demand_ratio"].items():
            assert ratio <= 1.0, (half["pivot"], phase, ratio)
    assert rep["max_demand_ratio"] <= 1.0


def test_the_pairs_of_feet_lift_in_turn_and_the_pivot_stays_down(result, feet):
    """In a half on the back feet the front feet leave the ground and the back feet stay on it
    (within 3 mm), and the other way round on the front feet."""
    t, P = feet["t"], feet["P"]
    for half in result.report["halves"]:
        span = (t >= half["start_s"]) & (t <= half["end_s"])
        free = "front" if half["pivot"] == "back" else "back"
        lifted = P[span][:, _pair(free), 2].max() - RADIUS
        pivot = P[span][:, _pair(half["pivot"]), 2].max() - RADIUS
        assert lifted > 0.005, (half["pivot"], lifted)
        assert pivot < 0.003, (half["pivot"], pivot)


def test_every_half_ends_on_four_feet_with_the_com_inside_them(result):
    """When a half ends (and the next shift starts), all four feet touch the ground (within
    2 mm) and the COM is at least 5 mm from either pair of feet: the robot has rocked back onto
    the feet it set down (aimed 8 mm above the ground) instead of balancing on the pivot pair.
    With the COM shifted 2 mm inside the pivot feet, seed 3 ended a half with its back feet
    9 mm up and the COM 0.9 mm past the front feet, and fell in the next shift (seed 0 falls
    in its fourth half at this shift_speed)."""
    plant = make_littledog_plant().plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    frames = [plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS]
    for half in result.report["halves"]:
        i = int(np.searchsorted(result.t, half["end_s"] - 1e-9))
        plant.SetPositions(ctx, result.x[i, : plant.num_positions()])
        P = np.array([f.CalcPoseInWorld(ctx).translation() for f in frames])
        assert np.all(np.abs(P[:, 2] - RADIUS) < 0.002), (half["end_s"], P[:, 2] - RADIUS)
        com_x = plant.CalcCenterOfMassPositionInWorld(ctx, [inst])[0]
        back, front = P[_pair("back"), 0].max(), P[_pair("front"), 0].min()
        assert back + 0.005 < com_x < front - 0.005, (half["end_s"], back, com_x, front)


def test_every_foot_and_the_body_move_forward(result, feet):
    """Over the three strides each foot ends at least 3 cm ahead of where it started, and the
    report's distance and speed are the logged ones."""
    P, t = feet["P"], feet["t"]
    moved = P[-1, :, 0] - P[0, :, 0]
    assert moved.min() > 0.03, moved
    rep = result.report
    assert rep["distance_m"] == pytest.approx(moved.mean(), abs=1e-9)
    assert rep["speed_m_per_s"] == pytest.approx(moved.mean() / (t[-1] - t[0]), rel=1e-9)
    assert rep["speed_body_lengths_per_s"] == pytest.approx(
        rep["speed_m_per_s"] / rep["body_length_m"]
    )
    assert 0.2 < rep["body_length_m"] < 0.5 and rep["flight_phase"] is False


def test_the_report_splits_stepping_from_rolling_and_sliding(result, feet):
    """``stepped_m`` is the feet's advance while off the ground (recomputed from the log at a
    coarser sampling, to 2 mm); the rest of the distance the feet made on the ground. On the
    back feet the front feet step forward; on the front feet the back feet barely leave the
    ground (the report says how far they slid or rolled)."""
    P = feet["P"]
    up = P[:, :, 2] - RADIUS > 0.002
    dx = np.diff(P[:, :, 0], axis=0)
    stepped = np.where(up[1:] & up[:-1], dx, 0.0).sum(axis=0).mean()
    rep = result.report
    assert rep["stepped_m"] == pytest.approx(stepped, abs=0.002)
    assert 0.0 < rep["stepped_m"] < rep["distance_m"]
    for half in rep["halves"]:
        if half["pivot"] == "back":
            assert half["lifted_feet_airborne_advance_m"] > 0.005
        else:
            assert half["lifted_feet_airborne_advance_m"] < 0.5 * half["lifted_feet_advance_m"]


def test_a_run_stops_at_a_fall_and_counts_only_the_strides_before_it():
    """With the COM shifted only 2 mm inside the pivot feet and the set-down aimed 3 mm up
    instead of 8, seed 0 tips over in its second stride: the run stops after that half,
    reports when, counts one stride and measures the distance and speed over it only."""
    config = BoundConfig(strides=3, com_inset=0.002)
    config.drop = dataclasses.replace(config.drop, clearance=0.003)
    result = run_bound(config)
    rep = result.report
    assert rep["fell"] and rep["fell_at_s"] is not None
    assert rep["strides"] == 1 and len(rep["halves"]) < 6
    assert rep["fell_at_s"] > rep["halves"][1]["end_s"]
    i = int(np.searchsorted(result.t, rep["halves"][1]["end_s"] - 1e-9))
    assert rep["strides_duration_s"] == pytest.approx(result.t[i] - result.t[0])
    assert 0.0 < rep["distance_m"] < 0.04


def test_the_front_pivot_template_maps_the_mirrored_chain():
    """A template pose on the front feet is the back-pivot template mirrored: commanded through
    joint_map(..., "front"), the 3-D robot's back feet sit where the template's free foot is,
    mirrored (behind the front feet by the template's x, at its height), and chain_state reads
    the template pose back; on the back feet the map is the chain's own."""
    rng = np.random.default_rng(0)
    q = sagittal_standing_pose() + 0.1 * rng.standard_normal(5)
    v = rng.standard_normal(5)
    plant = make_littledog_plant().plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    kernel = PlanarChainKernel.from_plant(make_sagittal_plant())
    foot = (FRONT_SHANK, tuple(sagittal_parameters().links[FRONT_SHANK].p_LoNext))
    free_x, free_z = chain_points(kernel, q[None], [foot])[0, 0]
    for pivot, sign in (("back", 1.0), ("front", -1.0)):
        set_littledog_from_sagittal(plant, ctx, sign * q, sign * v, pivot=pivot)
        names = [
            plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices()
        ]
        angles = [plant.GetJointByName(n, inst).get_angle(ctx) for n in names]
        np.testing.assert_allclose(joint_map(names, pivot)(q), angles, atol=1e-12)
        feet = {
            end: plant.GetFrameByName(f"{end}_left_foot_center", inst).CalcPoseInWorld(ctx)
            for end in ("front", "back")
        }
        held, lifted = (
            (feet["back"], feet["front"]) if pivot == "back" else (feet["front"], feet["back"])
        )
        d = lifted.translation() - held.translation()
        np.testing.assert_allclose([sign * d[0], d[2]], [free_x, free_z], atol=1e-9)
        qt, vt = chain_state(plant, plant.GetPositionsAndVelocities(ctx), pivot)
        np.testing.assert_allclose(qt, q, atol=1e-9)
        np.testing.assert_allclose(vt, v, atol=1e-9)
    free = free_leg_mask(["front_left_knee", "back_left_knee", "back_left_hip_roll"], "front")
    assert free.tolist() == [False, True, False]


def test_stance_shift_starts_where_the_robot_is_and_ends_over_the_pivot():
    """The shift's first sample is the measured pose, it ends at rest with the COM just inside
    the pivot feet, and a stance too wide for that is refused with what to change."""
    q0 = sagittal_standing_pose() + np.array([0.0, 0.02, -0.03, 0.01, 0.02])
    config = BoundConfig()
    shift = stance_shift(q0, config)
    np.testing.assert_allclose(shift.q[0], q0, atol=1e-12)
    assert np.all(shift.v[-1] == 0.0)
    inset = config.com_inset
    assert inset <= shift.com[-1, 0] <= inset + config.weight_shift.com_x + 1e-9
    kernel = PlanarChainKernel.from_plant(make_sagittal_plant())
    wide = StanceKinematics(kernel, front_foot=(0.28, 0.0)).q(np.array([[0.14, 0.10, 0.0]]))[0]
    with pytest.raises(ModelParameterError, match="free foot 0.280 m away.*shorter reach"):
        stance_shift(wide, config)


def test_bad_bound_settings_are_refused_by_name(tmp_path):
    for bad, field in (
        (dict(reach=0.2), "BoundConfig.reach"),
        (dict(reach=float("nan")), "BoundConfig.reach"),
        (dict(strides=0), "BoundConfig.strides"),
        (dict(strides=True), "BoundConfig.strides must be a whole number"),
        (dict(shift_speed=-1.0), "BoundConfig.shift_speed"),
        (dict(com_inset=0.05), "BoundConfig.com_inset"),
        (dict(restarts=10), "BoundConfig.restarts must be at most 9"),
    ):
        with pytest.raises(ModelParameterError, match=field):
            BoundConfig(**bad).validate()
    BoundConfig(strides=np.int64(2), reach=np.float32(0.02)).validate()
    for until in (0.0, -1.0, float("nan"), "1"):
        with pytest.raises(ValueError, match="until must be a positive number"):
            run_bound(BoundConfig(strides=1), until=until)
    base = (ROOT / "diagrams" / "littledog_bound.yaml").read_text()
    for old, new, field in (
        ("strides: 3", "strides: 0", "experiment.strides"),
        ("reach: 0.02", "reach: 0.5", "experiment.reach"),
        ("reach: 0.02", "reach: 0.02\n  settings: {planner.seed: 3}", "experiment.settings"),
        ("reach: 0.02", "reach: 0.02\n  settings: {step.height: 0.1}", "does not use"),
        ("reach: 0.02", "reach: 0.02\n  shift_speed: 0", "experiment.shift_speed"),
        ("reach: 0.02", "reach: 0.02\n  com_inset: 0.1", "experiment.com_inset"),
    ):
        path = tmp_path / "b.yaml"
        path.write_text(base.replace(old, new))
        with pytest.raises(ScenarioError, match=field):
            scenarios.load(path)


@pytest.mark.slow
def test_the_scenario_writes_its_log_report_figure_and_recording(tmp_path):
    """`tspfl run diagrams/littledog_bound.yaml`: log.npz (t, x, position_names), report.json
    with the strides, speed and fell, the figure and a Meshcat HTML recording; the same seed
    gives the same log."""
    from pydrake.geometry import Meshcat

    out = tmp_path / "out"
    scenarios.run(
        ROOT / "diagrams" / "littledog_bound.yaml",
        out=out,
        meshcat=Meshcat(),
        html=tmp_path / "bound.html",
        progress=False,
    )
    report = json.loads((out / "report.json").read_text())
    dog = report["littledog"]
    assert dog["strides"] == 3 and not dog["fell"] and dog["speed_body_lengths_per_s"] > 0
    log = np.load(out / "log.npz")
    assert {"t", "x", "position_names"} <= set(log.files)
    again = run_bound(dataclasses.replace(BoundConfig(), strides=3))
    np.testing.assert_array_equal(again.x, log["x"])
    assert (out / "bound.png").stat().st_size > 10_000
    assert (tmp_path / "bound.html").stat().st_size > 100_000


def test_the_result_saves_its_log_and_report(result, tmp_path):
    """BoundResult.save writes log.npz (t, x, position_names) and report.json as run."""
    log_path, report_path = result.save(tmp_path)
    log = np.load(log_path)
    np.testing.assert_array_equal(log["x"], result.x)
    assert list(log["position_names"]) == result.position_names
    assert json.loads(report_path.read_text())["strides"] == result.report["strides"]
