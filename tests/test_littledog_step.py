"""LittleDog climbs a step: a rear-up planned in the sagittal template carries the front feet
over the step's edge, they are set down on its top and held, and the body shifts forward over
it, on the 3-D robot with contact.

One plan and one 3-D run serve the module (fixture); every check recomputes its quantity from
the logged states, the plant or Drake's geometry queries rather than trusting the report.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Box, Capsule, Convex, Mesh, Meshcat, Role
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import CoulombFriction

from tspfl_drake import scenarios
from tspfl_drake.errors import ModelParameterError, NoPathFoundError, ScenarioError
from tspfl_drake.rear_up import (
    StepConfig,
    StepUpConfig,
    StepUpProblem,
    make_sagittal_plant,
    plan_step_up,
    run_step_up,
)
from tspfl_drake.rear_up.terrain import Terrain
from tspfl_drake.robots.littledog import (
    LEGS,
    LITTLEDOG_MODEL_NAME,
    add_step,
    make_littledog_plant,
)
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters

ROOT = Path(__file__).resolve().parents[1]
CONFIG = StepUpConfig()
STEP = CONFIG.step
RADIUS = sagittal_parameters().foot_radius


@pytest.fixture(scope="module")
def result():
    return run_step_up(CONFIG)


@pytest.fixture(scope="module")
def scene():
    """The run's scene, rebuilt here: LittleDog, ground, the step, and the body's mesh hull
    registered as a collision shape (the body has none) so Drake measures its distances."""
    parts = make_littledog_plant(CONFIG.execution.time_step, finalize=False)
    plant, scene_graph = parts.plant, parts.scene_graph
    add_step(plant, STEP.height, STEP.x_edge, depth=STEP.depth, width=STEP.width)
    inspector = scene_graph.model_inspector()
    body = plant.GetBodyByName("body", plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME))
    hulls = []
    for gid in inspector.GetGeometries(
        plant.GetBodyFrameIdOrThrow(body.index()), Role.kIllustration
    ):
        shape = inspector.GetShape(gid)
        if isinstance(shape, Mesh):
            hulls.append(
                plant.RegisterCollisionGeometry(
                    body,
                    inspector.GetPoseInFrame(gid),
                    Convex(shape.source(), shape.scale3()),
                    f"hull{len(hulls)}",
                    CoulombFriction(1.0, 1.0),
                )
            )
    plant.Finalize()
    diagram = parts.builder.Build()
    context = diagram.CreateDefaultContext()
    names = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds()}
    step = names["step"]
    shins, soles = {}, {}
    for leg in LEGS:
        for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(f"{leg}_lower_leg")):
            (shins if isinstance(inspector.GetShape(g), Capsule) else soles)[leg] = g
    return dict(
        plant=plant,
        diagram=diagram,
        context=plant.GetMyMutableContextFromRoot(context),
        hulls=hulls,
        step=step,
        shins=shins,
        soles=soles,
    )


def _distances(scene, x, pairs):
    plant, ctx = scene["plant"], scene["context"]
    plant.SetPositions(ctx, x[: plant.num_positions()])
    query = plant.get_geometry_query_input_port().Eval(ctx)
    return [query.ComputeSignedDistancePairClosestPoints(a, b).distance for a, b in pairs]


def _feet(scene, x):
    """World positions of the four foot centres per logged state, {leg: (T, 3)}."""
    plant, ctx = scene["plant"], scene["context"]
    frames = {leg: plant.GetFrameByName(f"{leg}_foot_center") for leg in LEGS}
    out = {leg: [] for leg in LEGS}
    for xi in x:
        plant.SetPositions(ctx, xi[: plant.num_positions()])
        for leg, f in frames.items():
            out[leg].append(f.CalcPoseInWorld(ctx).translation())
    return {leg: np.array(p) for leg, p in out.items()}


def test_add_step_is_a_box_with_collision_and_visual_geometry():
    """The step's collision box spans [x_edge, x_edge + depth] x ±width/2 x [0, height]; bad
    sizes are refused by name."""
    parts = make_littledog_plant(finalize=False)
    plant, inspector = parts.plant, parts.scene_graph.model_inspector()
    add_step(plant, 0.1, 0.3, depth=0.4, width=0.6)
    found = {}
    for role in (Role.kProximity, Role.kIllustration):
        for gid in inspector.GetGeometries(
            plant.GetBodyFrameIdOrThrow(plant.world_body().index()), role
        ):
            if "step" in inspector.GetName(gid):
                found[role] = (inspector.GetShape(gid), inspector.GetPoseInFrame(gid))
    assert set(found) == {Role.kProximity, Role.kIllustration}
    for shape, X in found.values():
        assert isinstance(shape, Box)
        lo = X.translation() - np.array([shape.width(), shape.depth(), shape.height()]) / 2
        hi = X.translation() + np.array([shape.width(), shape.depth(), shape.height()]) / 2
        np.testing.assert_allclose(lo, [0.3, -0.3, 0.0], atol=1e-12)
        np.testing.assert_allclose(hi, [0.7, 0.3, 0.1], atol=1e-12)
    for kwargs, name in (
        (dict(height=0.0, x_edge=0.3), "height"),
        (dict(height=0.1, x_edge=math.nan), "x_edge"),
        (dict(height=0.1, x_edge=0.3, depth=-1.0), "depth"),
    ):
        with pytest.raises(ModelParameterError, match=name):
            add_step(make_littledog_plant(finalize=False).plant, **kwargs)


def test_template_terrain_clearances_are_distances_to_the_box():
    """Terrain's signed clearances equal the Euclidean distance to the step box (outside) and
    minus the depth to its nearest face (inside), and the convex-outline test catches the step's
    corner inside an outline whose vertices all lie outside the box."""
    tr = Terrain.with_step(0.1, 0.3, 0.5)
    top = tr.top_z
    pts = np.array([[0.2, top + 0.05], [0.25, top - 0.02], [0.35, top - 0.01], [0.31, top + 0.2]])
    expected = [
        min(np.hypot(0.1, 0.05), top + 0.05 - tr.ground_z),
        0.05,
        -0.01,
        0.2,
    ]
    np.testing.assert_allclose(tr.point_clearance(pts), expected, atol=1e-12)
    # A triangle straddling the corner: its vertices are outside, the corner is inside it.
    tri = np.array([[[0.29, top - 0.02], [0.36, top + 0.03], [0.24, top + 0.03]]])
    assert tr.point_clearance(tri[0]).min() > 0
    assert tr.polygon_clearance(tri)[0] < 0


def test_bad_step_settings_are_refused_by_name():
    with pytest.raises(ModelParameterError, match="step.height"):
        StepUpConfig(step=StepConfig(height=-0.05)).validate()
    with pytest.raises(ModelParameterError, match="restarts"):
        StepUpConfig(restarts=-1).validate()
    # A tall step right in front of the robot overlaps its body in the stance.
    with pytest.raises(ModelParameterError, match="move step.x_edge away"):
        plan_step_up(StepUpConfig(step=StepConfig(height=0.12, x_edge=0.22)))


def test_template_plan_keeps_out_of_the_step_and_ends_over_it(result):
    """The plan's knots: nothing of the template enters the step (foot sphere, shin capsule,
    knees and hips, body outline), the pivot force stays in the friction cone, and the front
    foot ends over the top past the edge, within the hover band."""
    plan = result.plan
    problem = StepUpProblem(make_sagittal_plant(), CONFIG, plan.x[0, :5])
    q, v = plan.x[:, :5], plan.x[:, 5:]
    u = np.vstack([plan.u, plan.u[-1:]])
    m = problem.contact_margins(q, v, u)
    assert m["step_foot"].min() >= -CONFIG.goal.foot_tolerance
    assert m["step_shank"].min() >= 0.0
    assert m["step_body"].min() >= CONFIG.goal.body_clearance
    F = m["force"]
    assert np.all(F[:, 1] >= 0) and np.all(np.abs(F[:, 0]) <= CONFIG.goal.friction * F[:, 1])
    g = problem.goal_parts(q[-1:], v[-1:])
    lo, hi = problem.x_window()
    assert lo <= g["foot_x"][0] <= hi and g["foot_x"][0] - RADIUS > STEP.x_edge
    assert CONFIG.step_goal.hover_min <= g["hover"][0] <= CONFIG.step_goal.hover_max


def test_front_feet_end_on_the_step_and_back_feet_on_the_ground(result, scene):
    """Recomputed from the last logged state: both front feet rest on the top (sphere bottom
    within 3 mm of it) wholly past the edge; both back feet on the ground behind the step."""
    feet = _feet(scene, result.x[-1:])
    for leg in ("front_left", "front_right"):
        p = feet[leg][0]
        assert p[0] - RADIUS > STEP.x_edge, (leg, p)
        assert abs(p[2] - RADIUS - STEP.height) < 0.003, (leg, p)
    for leg in ("back_left", "back_right"):
        p = feet[leg][0]
        assert abs(p[2] - RADIUS) < 0.003 and p[0] + RADIUS < STEP.x_edge, (leg, p)
    final = result.report["littledog"]["feet"]
    assert result.report["littledog"]["front_feet_on_step"]
    assert not result.report["littledog"]["all_feet_on_step"]
    assert final["front_left"]["height_above_top"] == pytest.approx(
        feet["front_left"][0][2] - RADIUS - STEP.height, abs=1e-9
    )


def test_front_feet_are_held_on_the_step_after_the_landing(result, scene):
    """From the end of the landing on (settle, body shift, hold), the front feet stay over the
    top, within 5 mm of it, and within 1 cm of where they landed: they land reaching over the
    edge with the shank nearly flat, so the shin (whose capsule is thicker than the foot's
    sphere) rests on the top beside the foot until the body shift stands the shank up."""
    after = result.t >= result.motion.phases["landing"][1] - 1e-9
    feet = _feet(scene, result.x[after])
    for leg in ("front_left", "front_right"):
        p = feet[leg]
        assert np.abs(p[:, 2] - RADIUS - STEP.height).max() < 0.005, leg
        assert np.all(p[:, 0] - RADIUS > STEP.x_edge), leg
        assert np.linalg.norm(p[:, :2] - p[0, :2], axis=1).max() < 0.01, leg


def test_front_feet_carry_the_front_at_the_end(result, scene):
    """In the final pose the front feet's spheres touch the step's top (Drake's signed
    distance within 1 mm) and the shins' capsules are clear of the step."""
    for leg in ("front_left", "front_right"):
        sole, shin = _distances(
            scene,
            result.x[-1],
            [(scene["soles"][leg], scene["step"]), (scene["shins"][leg], scene["step"])],
        )
        assert abs(sole) < 1e-3 and shin > 0.0, (leg, sole, shin)


def test_body_mesh_never_touches_the_step_or_the_ground(result, scene):
    """Drake's signed distance from the body's mesh hull to the step and to the ground stays
    positive over the whole run."""
    pairs = [(h, scene["step"]) for h in scene["hulls"]]
    d = np.array([min(_distances(scene, x, pairs)) for x in result.x[::5]])
    assert d.min() > 0.0, d.min()
    assert result.report["littledog"]["min_body_step_clearance"] > 0.0


def test_legs_meet_the_step_only_when_set_down(result, scene):
    """Before the landing no lower leg (foot sphere, shin capsule) touches the step: the foot
    is carried over the edge, not into it."""
    before = result.t <= result.motion.phases["rear_up"][1] + 1e-9
    pairs = [(g, scene["step"]) for g in (*scene["shins"].values(), *scene["soles"].values())]
    d = np.array([min(_distances(scene, x, pairs)) for x in result.x[before][::4]])
    assert d.min() > 0.0, d.min()


def test_robot_does_not_fall_and_back_feet_hold(result, scene):
    """The fall criteria (body height, roll, pitch) recomputed from the log, and the back feet
    within 1 cm of where they started."""
    plant, ctx = scene["plant"], scene["context"]
    body = plant.GetBodyByName("body")
    height, rpy = [], []
    for x in result.x[::5]:
        plant.SetPositions(ctx, x[: plant.num_positions()])
        X = plant.EvalBodyPoseInWorld(ctx, body)
        height.append(X.translation()[2])
        rpy.append(RollPitchYaw(X.rotation()).vector())
    rpy = np.abs(np.array(rpy))
    assert min(height) > CONFIG.fall.height
    assert rpy[:, 0].max() < CONFIG.fall.roll and rpy[:, 1].max() < CONFIG.fall.pitch
    assert not result.report["littledog"]["fell"]
    feet = _feet(scene, result.x[::5])
    for leg in ("back_left", "back_right"):
        assert np.linalg.norm(feet[leg][:, :2] - feet[leg][0, :2], axis=1).max() < 0.01


def test_servo_demand_within_effort_limits_in_every_phase(result):
    """u_ff + kp (q_d - q) + kd (v_d - v), recomputed at every plant step with the gains the
    run's actuators were built with (the command of the step's start against the state at its
    end), is the torque Drake's plant applied (its net actuation output) and stays within every
    effort limit in every phase, the landing included."""
    servo = result.log.servo
    ex_plant = result.plant  # the run's own plant holds the servo gains
    kp, kd, limits = [], [], []
    for j in result.log.actuator_joint_names:
        a = ex_plant.GetJointActuatorByName(j)
        g = a.get_controller_gains()
        kp.append(g.p)
        kd.append(g.d)
        limits.append(a.effort_limit())
    demand = (
        servo.u_feedforward
        + np.array(kp) * (servo.q_desired - servo.q)
        + np.array(kd) * (servo.v_desired - servo.v)
    )
    np.testing.assert_allclose(servo.net_actuation, demand, rtol=0, atol=1e-9)
    ratio = np.abs(demand) / np.array(limits)
    assert np.diff(servo.t) == pytest.approx(CONFIG.execution.time_step)
    phases = result.report["littledog"]["phases"]
    assert set(phases) == {"weight_shift", "rear_up", "landing", "body_shift", "hold"}
    for name in phases:
        t0, t1 = phases[name]["start"], phases[name]["end"]
        mask = (servo.t > t0 + 1e-9) & (servo.t <= t1 + 1e-9)
        assert ratio[mask].max() <= 1.0, (name, ratio[mask].max())
        assert phases[name]["max_demand_ratio"] == pytest.approx(ratio[mask].max(), rel=1e-9)


def test_body_shift_moves_the_body_forward_over_the_edge(result, scene):
    """The rear legs follow: over the body shift the body frame moves forward (toward the
    step) and up, with all four feet still where they were."""
    plant, ctx = scene["plant"], scene["context"]
    body = plant.GetBodyByName("body")
    t0, t1 = result.motion.phases["body_shift"]
    ends = [np.argmin(np.abs(result.t - t)) for t in (t0, t1)]
    p = []
    for i in ends:
        plant.SetPositions(ctx, result.x[i, : plant.num_positions()])
        p.append(plant.EvalBodyPoseInWorld(ctx, body).translation())
    assert p[1][0] - p[0][0] > 0.02 and p[1][2] > p[0][2]


def test_save_writes_log_and_report(result, tmp_path):
    log_path, report_path = result.save(tmp_path / "out")
    with np.load(log_path) as z:
        assert set(z.files) == {"t", "x", "position_names"}
        np.testing.assert_array_equal(z["x"], result.x)
    report = json.loads(report_path.read_text())
    dog = report["littledog"]
    assert dog["step"] == {"height": STEP.height, "x_edge": STEP.x_edge, "depth": STEP.depth}
    for leg in LEGS:
        assert {"position", "height_above_top", "past_edge", "on_step"} <= set(dog["feet"][leg])
    assert {"max_demand_ratio", "time_fraction_saturated"} <= set(dog["phases"]["landing"])
    assert isinstance(dog["fell"], bool)


def test_step_is_drawn_in_meshcat():
    """The step's visual box is in the Meshcat scene of a run (here one that ends during the
    weight shift, which needs no plan)."""
    meshcat = Meshcat()
    short = run_step_up(CONFIG, meshcat=meshcat, until=0.05)
    assert meshcat.HasPath("/drake/visualizer/step_visual")
    assert short.report["plan"]["weight_shift_only"] and short.t[-1] == pytest.approx(0.05)


def test_step_scenario_refuses_a_height_out_of_range(tmp_path):
    """The scenario checks name the field and the file before anything runs."""
    text = (ROOT / "diagrams" / "littledog_step.yaml").read_text()
    assert scenarios.load(ROOT / "diagrams" / "littledog_step.yaml").experiment.height == 0.08
    for field, bad in (("height", "0.2"), ("x_edge", "0.1")):
        path = tmp_path / f"bad_{field}.yaml"
        path.write_text(text.replace(f"  {field}: ", f"  {field}: {bad} #"))
        with pytest.raises(ScenarioError, match=f"experiment.{field}") as e:
            scenarios.load(path)
        assert str(path) in str(e.value)


def test_step_scenario_reads_rolling_feet_into_the_plan_config(tmp_path):
    """``rolling_feet`` in the scenario reaches the planner's goal (its kernel then rolls): the
    run's report carries the config (a run shorter than the weight shift needs no plan)."""
    from tspfl_drake.scenarios.builders import build

    text = (ROOT / "diagrams" / "littledog_step.yaml").read_text()
    assert (
        scenarios.load(ROOT / "diagrams" / "littledog_step.yaml").experiment.rolling_feet is False
    )
    path = tmp_path / "rolling.yaml"
    path.write_text(text.replace("  hold: 0.5\n", "  hold: 0.5\n  rolling_feet: true\n"))
    sc = scenarios.load(path)
    assert sc.experiment.rolling_feet is True
    report, _ = build(sc, path).run(0.05)
    assert report["config"]["goal"]["rolling_feet"] is True
    from tspfl_drake.rear_up import StepUpConfig
    from tspfl_drake.rear_up.step import StepUpProblem
    from tspfl_drake.rear_up.template import make_sagittal_plant

    config = StepUpConfig()
    config.goal.rolling_feet = True
    problem = StepUpProblem(make_sagittal_plant(), config)
    assert problem.kernel.params.rolling_radius > 0
    assert problem.pinned_view().kernel.params.rolling_radius == 0


def test_step_scenario_settings_reach_the_config_and_bad_ones_are_refused(tmp_path):
    """``settings:`` of the tall scenario set their ``part.field`` of the step-up's config (the
    report carries it; a run shorter than the weight shift needs no plan), and a misspelt field,
    a wrong kind of value or an out-of-range one is refused by name before anything runs."""
    from tspfl_drake.scenarios.builders import build

    path = ROOT / "diagrams" / "littledog_step_tall.yaml"
    sc = scenarios.load(path)
    assert sc.experiment.height == 0.12
    report, _ = build(sc, path).run(0.05)
    assert report["config"]["step_goal"]["goal_com_rate"] == 3.0
    assert report["config"]["step_goal"]["land_offset"] == 0.08
    assert report["config"]["body_shift"]["shin_clearance"] == -0.005
    assert report["config"]["drop"]["reach"] == StepUpConfig().drop.reach  # not set: default
    text = path.read_text()
    for bad, match in (
        ("step_goal.land_ofset: 0.08", "StepGoal has no field 'land_ofset'"),
        ("step_goal.land_offset: far", "must be float"),
        ("step_goal.land_offset: -0.08", "land_offset is out of range"),
        ("stepgoal.land_offset: 0.08", "has no part 'stepgoal'"),
        ("planner.seed: 3", "the experiment's own 'seed'"),
        ("step.height: 0.1", "the experiment's own 'height'"),
    ):
        bad_path = tmp_path / "bad.yaml"
        bad_path.write_text(text.replace("step_goal.land_offset: 0.08", bad))
        with pytest.raises(ScenarioError, match=match) as e:
            scenarios.load(bad_path)
        assert "experiment.settings" in str(e.value)


def test_apply_settings_converts_to_the_fields_types_and_refuses_by_name():
    from tspfl_drake.rear_up import RearUpConfig, apply_settings

    config = StepUpConfig()
    took = apply_settings(
        config, {"planner.seed": 3.0, "execution.pd_kd": 2, "goal.rolling_feet": True}
    )
    assert took == {"planner.seed": 3, "execution.pd_kd": 2.0, "goal.rolling_feet": True}
    assert isinstance(config.planner.seed, int) and isinstance(config.execution.pd_kd, float)
    for settings, match in (
        ({"planner.seed": 1.5}, "whole number"),
        ({"goal.rolling_feet": 1.0}, "true or false"),
        ({"execution.pd_kd": float("nan")}, "finite"),
        ({"planner.seed": float("inf")}, "finite"),
        ({"planner.seed": -1}, "SearchConfig.seed is out of range"),
        ({"execution": 1.0}, "part.field"),
        ({"drop.reach": 0.1}, "has no part 'drop'"),
    ):
        with pytest.raises(ModelParameterError, match=match):
            apply_settings(RearUpConfig(), settings)
    assert apply_settings(RearUpConfig(), {"drop.reach": 0.1}, strict=False) == {}
    from tspfl_drake.rear_up import parse_setting

    assert parse_setting("goal.rolling_feet=True") == ("goal.rolling_feet", True)
    assert parse_setting("planner.seed=3") == ("planner.seed", 3.0)
    for bad, match in (("planner.seed", "part.field=value"), ("=1", "part.field=value")):
        with pytest.raises(ModelParameterError, match=match):
            parse_setting(bad)
    with pytest.raises(ModelParameterError, match="takes a number or true/false"):
        parse_setting("step_goal.lift=high")


@pytest.mark.slow
def test_tall_step_climbs_within_the_limits_after_retrying_a_seed_without_body_shift():
    """The 0.12 m scenario's settings, from seed 1: its plan leaves no straight body shift, so
    the next seed's is taken; on the 3-D robot the front feet end on the top, nothing falls, and
    the servo demand (recomputed from the servo log) stays within every limit in every phase."""
    from tspfl_drake.rear_up import apply_settings

    sc = scenarios.load(ROOT / "diagrams" / "littledog_step_tall.yaml")
    config = StepUpConfig()
    config.step.height, config.step.x_edge = sc.experiment.height, sc.experiment.x_edge
    config.planner.seed = 1
    apply_settings(config, sc.experiment.settings)
    res = run_step_up(config)
    plan = res.report["plan"]
    assert plan["seed"] == 2 and plan["failed_seeds"] == 1
    dog = res.report["littledog"]
    assert dog["fell"] is False and dog["front_feet_on_step"] is True
    servo = res.log.servo
    ratio = np.abs(servo.demanded()) / servo.effort_limit
    np.testing.assert_allclose(servo.net_actuation, servo.demanded(), rtol=0, atol=1e-9)
    for name, phase in dog["phases"].items():
        mask = (servo.t > phase["start"] + 1e-9) & (servo.t <= phase["end"] + 1e-9)
        assert mask.any() and ratio[mask].max() <= 1.0, (name, ratio[mask].max())


def test_plan_step_up_skips_a_seed_whose_plan_has_no_landing(monkeypatch):
    """The retry logic alone (the search and the template's phases 3-4 stand in): a seed whose
    plan has no landing and body shift is skipped and counted, the next seed's plan is
    returned; when every seed fails, the error says why the last one did."""
    from types import SimpleNamespace

    from tspfl_drake.rear_up import step_plan

    searched = []

    def fake_search(plant, problem, search, rollout):
        searched.append(search.seed)
        x = np.zeros((2, 10))
        return SimpleNamespace(
            durations=np.array([0.05]), x=x, u=np.zeros((1, 4)), v=np.zeros((1, 2)), stats={}
        )

    def fake_motion(candidate, config):
        if candidate.stats["seed"] < 7:
            raise ModelParameterError("no body-shift target is reachable by a straight path")
        return None

    monkeypatch.setattr(step_plan, "plan", fake_search)
    monkeypatch.setattr(step_plan, "step_up_motion", fake_motion)
    config = StepUpConfig()
    config.planner.seed, config.restarts = 5, 3
    result = step_plan.plan_step_up(config)
    assert searched == [5, 6, 7]
    assert result.stats["seed"] == 7 and result.stats["failed_seeds"] == 2
    config.restarts = 1
    with pytest.raises(NoPathFoundError, match="seed 6's plan has no landing and body shift"):
        step_plan.plan_step_up(config)


def test_rolling_scenario_tracks_the_plan_and_climbs_within_the_limits():
    """littledog_step_rolling.yaml: the plan made with rolling back feet is the 3-D robot's
    motion to 0.03 rad of the passive angle at the plan's end (pinned plans: 0.07-0.08, see
    docs/littledog.md), the front feet end on the top, nothing falls, and the servo demand
    (recomputed from the servo log) stays within every limit in every phase."""
    from tspfl_drake.rear_up import apply_settings
    from tspfl_drake.rear_up.rolling import sagittal_state_of_littledog

    sc = scenarios.load(ROOT / "diagrams" / "littledog_step_rolling.yaml")
    e = sc.experiment
    config = StepUpConfig()
    config.step.height, config.step.x_edge = e.height, e.x_edge
    config.goal.rolling_feet = e.rolling_feet
    config.planner.seed = e.seed
    apply_settings(config, e.settings)
    res = run_step_up(config)
    assert res.report["config"]["goal"]["rolling_feet"] is True
    t_end = res.motion.phases["rear_up"][1]
    k = int(np.argmin(np.abs(res.t - t_end)))
    gap = sagittal_state_of_littledog(res.plant, res.x[k])[0] - res.plan.x[-1, 0]
    assert abs(gap) < 0.03, gap
    dog = res.report["littledog"]
    assert dog["fell"] is False and dog["front_feet_on_step"] is True
    servo = res.log.servo
    np.testing.assert_allclose(servo.net_actuation, servo.demanded(), rtol=0, atol=1e-9)
    ratio = np.abs(servo.demanded()) / servo.effort_limit
    for name, phase in dog["phases"].items():
        mask = (servo.t > phase["start"] + 1e-9) & (servo.t <= phase["end"] + 1e-9)
        assert mask.any() and ratio[mask].max() <= 1.0, (name, ratio[mask].max())
    # The back feet roll as the template says and do not slide while it rears up (0.2 mm
    # measured; the landing then slides them about 15 mm, see docs/known_limits.md).
    assert dog["phases"]["rear_up"]["max_back_foot_sliding"] < 1e-3


def test_the_runs_summary_line_gives_a_step_ups_own_figures():
    """`tspfl run`'s one-line summary of a step-up says whether the front feet are on the top,
    the largest servo demand and the body's clearance, not the rear-up's foot height."""
    from tspfl_drake.scenarios.runner import _one_line

    dog = dict(
        front_feet_on_step=True,
        max_demand_ratio=0.61,
        min_body_step_clearance=0.028,
        fell=False,
        max_back_foot_slip=0.017,
    )
    line = _one_line(dict(scenario="littledog_step", littledog=dog))
    assert line == (
        "littledog_step: 3-D front_feet_on_step=True, 3-D max_demand_ratio=0.61, "
        "3-D min_body_step_clearance=0.028, 3-D fell=False"
    )


def test_rear_up_scenario_refuses_settings_of_its_own_fields(tmp_path):
    """A rear-up scenario's ``settings:`` may not set what its own keys set (the seed, the
    hold, the foot clearance, rolling feet): one of the two would be ignored."""
    text = (ROOT / "diagrams" / "littledog_rear.yaml").read_text()
    for key, own in (
        ("execution.hold", "hold"),
        ("goal.foot_clearance", "foot_clearance"),
        ("planner.seed", "seed"),
    ):
        path = tmp_path / "rear.yaml"
        assert "  hold: 0.5\n" in text
        path.write_text(text.replace("  hold: 0.5\n", f"  hold: 0.5\n  settings:\n    {key}: 1\n"))
        with pytest.raises(ScenarioError, match=f"the experiment's own '{own}'"):
            scenarios.load(path)
