"""A user's robot from a URDF/SDF file (robots.model_file): loading, the refusals naming the
culprit, the swing-up planned and verified on Drake's own Acrobot and cart-pole, and a plan
that records its file (SHA-256, limits) so that it is never judged on another model."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from tspfl_drake import scenarios
from tspfl_drake.cli import main
from tspfl_drake.errors import (
    ModelFileError,
    ModelParameterError,
    NoActuatorsError,
    NoPathFoundError,
    NotPlanarChainError,
    PlanModelMismatchError,
    StartStateError,
)
from tspfl_drake.planning import (
    Plan,
    PlannerConfig,
    plan_from_search,
    plan_swingup,
    resimulate,
    swingup_meta,
)
from tspfl_drake.planning.bridge import upright_bounds
from tspfl_drake.planning.resim import pendulum_polar
from tspfl_drake.planning.swingup import ChainProblem
from tspfl_drake.robots import ModelFile, joint_pattern, load_model, read_planar_chain
from tspfl_drake.robots.model_file import resolve

DATA = Path(__file__).resolve().parent / "data"

ACROBOT = "package://drake/examples/acrobot/Acrobot.urdf"
CART_POLE = "package://drake/examples/multibody/cart_pole/cart_pole.sdf"


def _link(name, mass="1"):
    return (
        f'<link name="{name}"><inertial><mass value="{mass}"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )


def _joint(name, parent, child, axis="0 1 0", kind="revolute", z="-0.5"):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0 0 {z}"/><axis xyz="{axis}"/>'
        '<limit effort="2" lower="-3" upper="3" velocity="100"/></joint>'
    )


def _actuator(joint):
    return (
        f'<transmission type="SimpleTransmission" name="{joint}_tr">'
        f'<actuator name="{joint}_motor"/><joint name="{joint}"/>'
        "<mechanicalReduction>1</mechanicalReduction></transmission>"
    )


def _urdf(tmp_path, body: str, name="robot") -> str:
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<?xml version="1.0"?><robot name="{name}">{body}</robot>')
    return str(path)


def _two_link(axis="0 1 0", actuate=True):
    return (
        _link("world")
        + _link("a")
        + _link("b")
        + _joint("j1", "world", "a")
        + _joint("j2", "a", "b", axis=axis)
        + (_actuator("j2") if actuate else "")
    )


def test_drake_models_load_with_their_structure(tmp_path):
    acrobot = load_model(ModelFile(ACROBOT, 8.0))
    assert joint_pattern(acrobot) == "PA"
    assert np.allclose(acrobot.GetEffortUpperLimits(), 8.0)
    chain = read_planar_chain(acrobot)
    assert chain.world_bodies == ("base_link",) and np.allclose(chain.damping, 0.1)
    cart = load_model(ModelFile(CART_POLE, 30.0))
    assert joint_pattern(cart) == "AP"
    assert list(read_planar_chain(cart).joint_type) == [1, 0]  # slider, then hinge
    # The file's own limits are kept when no torque limit is given.
    own = load_model(ModelFile(_urdf(tmp_path, _two_link(), "own_limits")))
    assert own.GetEffortUpperLimits().tolist() == [2.0]


def test_bad_model_files_name_the_culprit(tmp_path):
    with pytest.raises(ModelFileError, match="no such model file"):
        load_model(ModelFile(str(tmp_path / "missing.urdf")))
    garbage = tmp_path / "garbage.urdf"
    garbage.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ModelFileError, match="does not parse"):
        load_model(ModelFile(str(garbage)))
    with pytest.raises(ModelFileError, match="package"):
        load_model(ModelFile("package://no_such_package/x.urdf"))
    with pytest.raises(ModelFileError, match="cart_pole.sdf gives the actuators .* no effort"):
        load_model(ModelFile(CART_POLE))  # the SDF's effort is 0: --torque-limit is needed
    for bad in (0.0, -1.0, math.nan, math.inf, "8"):
        with pytest.raises(ModelFileError, match="torque limit"):
            ModelFile(ACROBOT, bad)
    with pytest.raises(NoActuatorsError, match="no actuators"):
        load_model(ModelFile(_urdf(tmp_path, _two_link(actuate=False), "passive")))
    with pytest.raises(NotPlanarChainError, match="rotates about"):
        load_model(ModelFile(_urdf(tmp_path, _two_link(axis="1 0 0"), "tilted")))
    branched = (
        _link("world")
        + _link("a")
        + _link("b")
        + _link("c")
        + _joint("j1", "world", "a")
        + _joint("j2", "a", "b")
        + _joint("j3", "a", "c")
        + _actuator("j2")
    )
    with pytest.raises(NotPlanarChainError, match="no branches"):
        load_model(ModelFile(_urdf(tmp_path, branched, "branched")))
    floating = _link("a") + _link("b") + _joint("j", "a", "b") + _actuator("j")
    with pytest.raises(NotPlanarChainError, match="floating base"):
        load_model(ModelFile(_urdf(tmp_path, floating, "floating")))


def test_a_model_that_does_not_hang_at_rest_inside_its_limits_is_refused(tmp_path):
    """The swing-up starts hanging straight down at rest at the zero configuration: a chain
    whose links point up there, or whose limits exclude 0, is refused before the search (the
    upright one used to "swing up" at depth 1)."""
    upright = (
        _link("world")
        + _link("a")
        + _link("b")
        + _joint("j1", "world", "a")
        + _joint("j2", "a", "b", z="0.5")
        + _actuator("j2")
    )
    plant = load_model(ModelFile(_urdf(tmp_path, upright, "upright")))
    cfg = PlannerConfig.preset("model", pattern=joint_pattern(plant))
    with pytest.raises(ModelParameterError, match="must hang straight down.* 0 rad from upright"):
        plan_swingup(plant, cfg)
    narrow = _two_link().replace('lower="-3" upper="3"', 'lower="0.5" upper="1"', 1)  # j1's
    plant = load_model(ModelFile(_urdf(tmp_path, narrow, "narrow")))
    cfg = PlannerConfig.preset("model", pattern=joint_pattern(plant))
    with pytest.raises(StartStateError, match=r"joint 'j1'\) has joint limits \[0.5, 1\]"):
        plan_swingup(plant, cfg)
    # A start inside the limits is accepted: the problem is set up from it.
    start = np.array([0.7, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.r_[ChainProblem(plant, cfg, start=start).start()], start)


def test_cli_refuses_a_model_without_limits_before_planning(tmp_path, capsys):
    code = main(["swingup", "--model", CART_POLE, "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert "no effort limit" in err and "--torque-limit" in err
    assert not (tmp_path / "o").exists()
    assert main(["swingup", "AAA", "--model", ACROBOT, "--torque-limit", "8"]) == 2
    assert "PA" in capsys.readouterr().err


def _plan(file, limit, seed=0, **overrides):
    model = ModelFile(file, limit)
    plant = load_model(model)
    cfg = PlannerConfig.preset("model", pattern=joint_pattern(plant), seed=seed, **overrides)
    result = plan_swingup(plant, cfg)
    meta = swingup_meta(cfg, result, model=model, plant=plant)
    return plant, cfg, plan_from_search(plant, result, meta=meta)


@pytest.fixture(scope="module")
def acrobot_plan():
    return _plan(ACROBOT, 8.0)


@pytest.fixture(scope="module")
def cart_pole_plan():
    return _plan(CART_POLE, 30.0)


def test_acrobot_swing_up_passes_drakes_resimulation(acrobot_plan):
    plant, cfg, plan = acrobot_plan
    rs = resimulate(plant, plan)
    assert rs.passed, rs.summary()
    assert rs.max_abs_torque <= 8.0 and rs.final_com_angle_error <= cfg.goal_angle_tol
    # The collocated task (y = the elbow) was commanded: the plan's y is q2 at the knots.
    assert np.array_equal(plan.task_matrix(), [[0.0, 1.0]])
    assert np.allclose(plan.y[:, 0], plan.x[:, 1])
    # The goal is the pendulum's own COM about the shoulder (the welded base_link excluded).
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, rs.x[-1])
    angle, r = pendulum_polar(plant, ctx)
    assert abs(angle) == pytest.approx(rs.final_com_angle_error)
    assert r >= cfg.goal_distance_fraction * pendulum_polar(plant, plant.CreateDefaultContext())[1]


def test_cart_pole_swing_up_keeps_the_cart_in_its_box(cart_pole_plan):
    plant, cfg, plan = cart_pole_plan
    rs = resimulate(plant, plan)
    assert rs.passed, rs.summary()
    assert rs.max_abs_torque <= 30.0
    assert np.max(np.abs(rs.x[-1, 0])) <= cfg.cart_box
    assert plan.meta["problem"]["goal"]["cart_box"] == cfg.cart_box
    # The planner measured the pendulum as Drake does: the pole's COM about the moving hinge.
    problem = ChainProblem(plant, cfg)
    ctx = plant.CreateDefaultContext()
    for x in plan.x[::7]:
        plant.SetPositionsAndVelocities(ctx, x)
        a, r, _, _ = problem.pendulum_state(x[None, :2], x[None, 2:])
        want = pendulum_polar(plant, ctx)
        assert a[0] == pytest.approx(want[0], abs=1e-12) and r[0] == pytest.approx(want[1])


def test_automatic_command_range_is_what_the_actuator_delivers_at_rest():
    plant = load_model(ModelFile(CART_POLE, 30.0))
    cfg = PlannerConfig.preset("model", pattern="AP")
    # Collocated PFL of the cart: u = (m_cart + m_pole sin²θ) ẍ + ..., at the hanging rest
    # 10 kg (the pole's point mass swings freely): 30 N / 10 kg.
    (span,) = ChainProblem(plant, cfg).action_spans(1)
    assert span == pytest.approx(30.0 / 10.0, rel=1e-9)
    fixed = ChainProblem(plant, PlannerConfig.preset("model", pattern="AP", task_accel_max=1.5))
    assert fixed.action_spans(1).tolist() == [1.5]


def test_same_seed_same_plan_for_a_model_file(cart_pole_plan):
    _, _, plan = cart_pole_plan
    _, _, again = _plan(CART_POLE, 30.0)
    assert np.array_equal(plan.u, again.u) and np.array_equal(plan.x, again.x)


def test_plan_records_its_model_and_is_refused_on_another(tmp_path, acrobot_plan):
    plant, _, plan = acrobot_plan
    path = plan.save(tmp_path / "plan.npz")
    loaded = Plan.load(path)
    problem = loaded.meta["problem"]
    assert problem["model"]["file"] == ACROBOT and problem["effort_limits"] == [8.0]
    assert len(problem["model"]["sha256"]) == 64
    assert loaded.model_source() == ModelFile(ACROBOT, 8.0)
    with pytest.raises(Exception, match="model_source"):
        loaded.pendulum_spec()
    assert resimulate(loaded.make_plant(), loaded).passed
    # Another torque limit: refused, not judged.
    with pytest.raises(PlanModelMismatchError, match="effort limits"):
        resimulate(load_model(ModelFile(ACROBOT, 5.0)), loaded)
    # The same plan recorded against a copy of the file that then changes: refused.
    copy = tmp_path / "Acrobot.urdf"
    shutil.copy(resolve(ACROBOT), copy)
    loaded.meta["problem"]["model"]["file"] = str(copy)
    loaded.make_plant()  # identical bytes: accepted
    copy.write_text(copy.read_text().replace('value="1"', 'value="1.5"', 1))
    with pytest.raises(PlanModelMismatchError, match="changed since"):
        loaded.make_plant()


def test_a_scenario_runs_a_saved_plan_on_its_model_however_the_path_is_spelled(tmp_path):
    """A model-file plan replayed from a scenario: ``model.file`` spelled through ``..`` is the
    file the plan records, and a scenario naming no model runs the plan on its own."""
    shutil.copy(resolve(CART_POLE), tmp_path / "cart_pole.sdf")
    plant, _, plan = _plan(str(tmp_path / "cart_pole.sdf"), 30.0)
    plan.save(tmp_path / "plan.npz")
    (tmp_path / "scen").mkdir()
    tail = "  mode: open_loop\n  balance: false\n  hold: 0.0\nrecord: {plots: false}\n"
    texts = {
        "dotdot": "  model: {file: ../cart_pole.sdf, torque_limit: 30.0}\n",
        "none": "",
    }
    want = resimulate(plant, plan).final_com_angle_error
    for name, model in texts.items():
        path = tmp_path / "scen" / f"{name}.yaml"
        path.write_text(
            f"name: {name}\nexperiment: !SwingupExperiment\n{model}  plan_file: ../plan.npz\n"
            + tail
        )
        rep = scenarios.run(path, out=tmp_path / name, duration=plan.duration + 0.01)
        assert rep["com_angle_error_at_plan_end"] == pytest.approx(want, abs=1e-4), name
    # Another file with the same name is still another model.
    (tmp_path / "other").mkdir()
    shutil.copy(resolve(CART_POLE), tmp_path / "other" / "cart_pole.sdf")
    path = tmp_path / "scen" / "other.yaml"
    path.write_text(
        "name: other\nexperiment: !SwingupExperiment\n"
        "  model: {file: ../other/cart_pole.sdf, torque_limit: 30.0}\n  plan_file: ../plan.npz\n"
        + tail
    )
    with pytest.raises(Exception, match="holds a plan for"):
        scenarios.run(path, out=tmp_path / "o", duration=0.1)


def test_upright_target_of_a_cart_pole_leaves_the_cart_in_its_box():
    plant = load_model(ModelFile(CART_POLE, 30.0))
    lo, hi = upright_bounds(plant, np.array([0.4, 3.0 + 2 * math.pi, 0.0, 0.0]), 1.0)
    assert lo[1] == hi[1] == pytest.approx(3 * math.pi)  # the nearest upright of the pole
    assert (lo[0], hi[0]) == (-1.0, 1.0) and not lo[2:].any() and not hi[2:].any()


def test_cli_plans_a_model_file_end_to_end(tmp_path):
    out = tmp_path / "cp"
    code = main(
        ["swingup", "--model", CART_POLE, "--torque-limit", "30", "--out", str(out)]
        + ["--no-progress"]
    )
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert report["model"] == CART_POLE and report["pattern"] == "AP"
    assert report["planner"]["task"] == "auto" and report["resim"]["passed"]
    assert report["final_com_angle_error"] <= 0.1 and report["max_abs_torque"] <= 30.0
    plan = Plan.load(out / "plan.npz")
    assert plan.model_source() == ModelFile(CART_POLE, 30.0) and (out / "com.png").is_file()


def test_a_model_file_plan_is_perturbed_by_mass_scale_in_the_simulation_only(cart_pole_plan):
    """``mass_scale`` on a model file's plan: the simulated plant's bodies are 10 % heavier in
    the simulation's context (Drake's body parameters), the controller's model is not, the
    open-loop replay ends elsewhere than at nominal masses, and at scale 1 it is the unscaled
    replay to the bit; the robustness study runs on it."""
    from tspfl_drake.execution.plan_tracking import build_plan_tracking, simulate_plan_tracking
    from tspfl_drake.execution.robustness import evaluate

    plan = cart_pole_plan[2]
    runs, masses = {}, {}
    for scale in (None, 1.0, 1.1):
        extra = {} if scale is None else dict(mass_scale=scale)
        systems = build_plan_tracking(plan=plan, mode="open_loop", **extra)
        seen = {}

        def grab(sim, systems=systems, seen=seen):
            ctx = systems.plant.GetMyContextFromRoot(sim.get_context())
            seen["mass"] = systems.plant.CalcTotalMass(ctx)

        runs[scale] = simulate_plan_tracking(systems, plan.duration, on_simulator=grab)
        masses[scale] = seen["mass"]
        model_mass = systems.model.CalcTotalMass(systems.model.CreateDefaultContext())
        assert model_mass == pytest.approx(masses[None], rel=1e-15)  # controllers: nominal
    assert masses[1.1] == pytest.approx(1.1 * masses[None], rel=1e-12)
    np.testing.assert_array_equal(runs[1.0].x, runs[None].x)
    assert np.max(np.abs(runs[1.1].x[-1] - runs[None].x[-1])) > 1e-3
    out = evaluate(plan, "open_loop", mass_scale=1.05)
    assert out["mass_scale"] == 1.05 and np.isfinite(out["final_com_angle_error"])
    with pytest.raises(ValueError, match="mass_scale"):
        build_plan_tracking(plan=plan, mode="open_loop", mass_scale=0.0)


@pytest.mark.parametrize("name", ["drake_acrobot", "drake_cart_pole"])
def test_task_space_tracking_follows_a_model_file_plan(name):
    """TS-PFL in the plan's own task (the elbow, the cart) with the plan's posture: in closed
    loop on Drake's Simulator the task follows the reference and the pendulum arrives."""
    from tspfl_drake.execution.plan_tracking import build_plan_tracking, simulate_plan_tracking

    plan = Plan.load(DATA / f"{name}.plan.npz")
    systems = build_plan_tracking(plan=plan, mode="task", balance=False)
    run = simulate_plan_tracking(systems, plan.duration)
    ref = systems.reference
    C = plan.task_matrix()
    y = run.x[:, : C.shape[1]] @ C.T
    assert np.max(np.abs(np.interp(run.t, ref.t, ref.y[:, 0]) - y[:, 0])) < 1e-2
    assert run.com_angle_error[-1] <= 0.1
    limits = systems.plant.GetEffortUpperLimits()
    assert np.all(np.abs(run.u_demanded) <= limits * (1 + 1e-9))


def test_unphysical_mass_properties_are_refused_not_replaced(tmp_path):
    """Drake's parser replaces a negative mass, or an inertia breaking the triangle
    inequality, with defaults and only logs a warning; the toolkit refuses such a file, naming
    the link, so the robot planned for is the file's. A massless link is allowed."""
    body = _link("world") + _link("a", mass="-1") + _link("b") + _joint("j1", "world", "a")
    body += _joint("j2", "a", "b") + _actuator("j2")
    with pytest.raises(ModelFileError, match="link 'a' has mass -1: it must not be negative"):
        load_model(ModelFile(_urdf(tmp_path, body, "negative")))
    bad_inertia = _two_link().replace(
        '<link name="b"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01"',
        '<link name="b"><inertial><mass value="1"/><inertia ixx="0.01" iyy="5"',
    )
    assert bad_inertia != _two_link()
    with pytest.raises(ModelFileError, match="link 'b' has a rotational inertia .* sum of"):
        load_model(ModelFile(_urdf(tmp_path, bad_inertia, "triangle")))
    sdf = tmp_path / "bad.sdf"
    sdf.write_text(
        '<?xml version="1.0"?><sdf version="1.7"><model name="m"><link name="a"><inertial>'
        "<mass>2</mass><inertia><ixx>-1</ixx><iyy>1</iyy><izz>1</izz></inertia></inertial>"
        "</link></model></sdf>"
    )
    with pytest.raises(ModelFileError, match="link 'a' has a rotational inertia"):
        load_model(ModelFile(str(sdf)))
    zero = _two_link().replace(
        '<link name="a"><inertial><mass value="1"/>', '<link name="a"><inertial><mass value="0"/>'
    )
    assert zero != _two_link()  # mass 0 with an inertia: Drake would make the mass 1
    with pytest.raises(ModelFileError, match="link 'a' has mass 0 but a rotational inertia"):
        load_model(ModelFile(_urdf(tmp_path, zero, "zero_mass")))
    massless = zero.replace(
        '<mass value="0"/><inertia ixx="0.01" iyy="0.01" izz="0.01"',
        '<mass value="0"/><inertia ixx="0" iyy="0" izz="0"',
        1,
    )
    assert massless != zero
    plant = load_model(ModelFile(_urdf(tmp_path, massless, "massless")))
    assert plant.GetBodyByName("a").default_mass() == 0.0


def test_links_that_would_silently_change_the_robot_are_refused(tmp_path):
    """An SDF link without <inertial> gets SDFormat's 1 kg and 1 kg m², a massless last link
    makes the mass matrix singular, and transmissions on joints with effort 0 leave no
    actuator: each is refused with the link or joints named, not planned on."""
    sdf = tmp_path / "tip.sdf"
    sdf.write_text(
        '<?xml version="1.0"?><sdf version="1.7"><model name="m"><link name="a"><inertial>'
        "<mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz></inertia>"
        '</inertial></link><link name="tip"/><joint name="j1" type="revolute"><parent>world'
        "</parent><child>a</child><axis><xyz>0 1 0</xyz><limit><effort>2</effort></limit></axis>"
        '</joint><joint name="w" type="fixed"><parent>a</parent><child>tip</child></joint>'
        "</model></sdf>"
    )
    with pytest.raises(ModelFileError, match="link 'tip' has no <inertial>: SDFormat .* 1 kg"):
        load_model(ModelFile(str(sdf)))
    massless_end = _two_link().replace(
        '<link name="b"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"',
        '<link name="b"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0"',
    )
    assert massless_end != _two_link()
    with pytest.raises(ModelFileError, match="mass matrix is singular .* joint 'j2' moves nothing"):
        load_model(ModelFile(_urdf(tmp_path, massless_end, "massless_end")))
    unpowered = _two_link().replace('effort="2"', 'effort="0"')
    with pytest.raises(NoActuatorsError, match=r"an effort limit of 0 makes \['j2'\] passive"):
        load_model(ModelFile(_urdf(tmp_path, unpowered, "unpowered")))


def test_a_user_chain_too_weak_for_the_command_grid_is_told_why(tmp_path):
    """A user's chain whose limits cannot produce the COM task's smallest command at rest
    never leaves the hanging rest; the error says so and names the settings to change (the
    pendula's equal-authority hint does not apply to a user's file)."""
    body = _link("world") + _link("a") + _link("b") + _link("c") + _joint("j1", "world", "a")
    body += _joint("j2", "a", "b") + _joint("j3", "b", "c") + _actuator("j2") + _actuator("j3")
    model = ModelFile(_urdf(tmp_path, body, "weak"), 0.2)
    plant = load_model(model)
    with pytest.raises(NoPathFoundError, match="never left the hanging rest") as e:
        plan_swingup(plant, PlannerConfig.preset("model", pattern=joint_pattern(plant)))
    assert "angle_accel_max and distance_accel_max" in str(e.value)
    assert "equal" not in str(e.value) and "2·(" not in str(e.value)
    assert e.value.stats["rejected_torque"] > 5 * e.value.stats["nodes_simulated"]


def test_model_files_are_recorded_absolute_or_as_their_url(tmp_path, monkeypatch):
    """Plans and both commands' reports record a model path made absolute (so a report read
    elsewhere names the same file) and a package:// URL as given."""
    from tspfl_drake.robots.model_file import recorded_file

    monkeypatch.chdir(tmp_path)
    assert recorded_file("robot.urdf") == str(tmp_path / "robot.urdf")
    assert recorded_file(ACROBOT) == ACROBOT
