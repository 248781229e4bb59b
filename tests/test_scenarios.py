"""Scenario files (diagrams/*.yaml): every one smoke-runs; broken ones name field and file;
runs stage their outputs, show progress and refuse what cannot fit."""

import json
import shutil
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from tspfl_drake import cli, robots, scenarios
from tspfl_drake.errors import MissingDependencyError, OutputPathError, ScenarioError
from tspfl_drake.execution import recording
from tspfl_drake.planning import (
    Plan,
    PlannerConfig,
    plan_from_search,
    plan_swingup_with_restarts,
    resimulate,
)
from tspfl_drake.scenarios import builders

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
SCENARIOS = sorted((ROOT / "diagrams").glob("*.yaml"))


def test_there_is_a_scenario_per_experiment():
    names = {p.stem for p in SCENARIOS}
    assert {"acrobot_tip", "acrobot_tip_sine", "acrobot_com"} <= names
    assert {f"swingup_{p}" for p in ("AAAAA", "PAAAA", "PAPAA", "PAPAP")} <= names
    assert "littledog_rear" in names
    assert {"drake_acrobot", "drake_cart_pole"} <= names


#: Scenarios whose setup takes over a minute (planning, SNOPT, Riccati design): run with -m slow,
#: in full (they are the catches the README reports).
SLOW_SCENARIOS = {
    "swingup_10link_tvlqr",
    "swingup_PAPAP_tvlqr",
    "swingup_PAPAA_tvlqr",
    "swingup_PAPAP_polish",
}
#: Catches run in full in the default run: Drake's own Acrobot and cart-pole, the proof that a
#: user's model file goes end to end (plan, bridge, TVLQR, 10 s held upright).
FULL_SCENARIOS = SLOW_SCENARIOS | {"drake_acrobot", "drake_cart_pole"}
PLANNED = ("swingup_", "drake_", "replan_")


def _with_saved_plan(path: Path, tmp_path: Path) -> Path:
    """A copy of the swing-up scenario ``path`` that replays its saved plan instead of planning
    (tests/data; tests/test_saved_plans.py checks they are the planner's)."""
    saved = DATA / f"{path.stem}.plan.npz"
    text = path.read_text()
    tag = "experiment: !SwingupExperiment\n"
    assert tag in text and saved.is_file()
    copy = tmp_path / path.name
    copy.write_text(text.replace(tag, f"{tag}  plan_file: {saved}\n"))
    return copy


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_SCENARIOS else p for p in SCENARIOS],
    ids=lambda p: p.stem,
)
def test_every_scenario_smoke_runs(path, tmp_path):
    sc = scenarios.load(path)
    planned = path.stem.startswith(PLANNED)
    if planned:
        path = _with_saved_plan(path, tmp_path)
    if path.stem in FULL_SCENARIOS:
        # The catches (bridge + TVLQR + LQR): run in full, the chain must stay up for the
        # whole hold and end at the upright equilibrium.
        rep = scenarios.run(path, out=tmp_path / "out")
        assert rep["plan_completed"]
        assert rep["upright_hold_s"] == pytest.approx(sc.experiment.hold, abs=0.02)
        assert rep["final_com_angle_error"] < 1e-3
        duration = rep["duration_s"]
    else:
        duration = 0.3
        rep = scenarios.run(path, out=tmp_path / "out", duration=duration)
    if planned:
        assert rep["plan"]["source"] == str(DATA / f"{path.stem}.plan.npz")
        # The plan block is the plan loaded (what plan.npz keeps); a polished one executed
        # instead is named apart.
        saved = Plan.load(DATA / f"{path.stem}.plan.npz")
        assert rep["plan"]["depth"] == len(saved.u)
        if (rep.get("polish") or {}).get("status") == "polished":
            assert rep["executed_plan"]["kind"] == "polished"
            assert rep["executed_plan"]["depth"] != len(saved.u)
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert data["scenario"] == sc.name and rep["duration_s"] == pytest.approx(duration)
    if planned and sc.experiment.perturbation.pushes:  # a push after the run's end is named
        late = [[p.t, p.dv] for p in sc.experiment.perturbation.pushes if p.t >= duration]
        assert data["perturbation"]["pushes_not_applied"] == late
    log = np.load(tmp_path / "out" / "log.npz")
    # The log samples every publish_period, so its last sample is within one of the end.
    assert log["t"][-1] == pytest.approx(duration, abs=sc.record.publish_period)
    assert np.all(np.isfinite(log["x"]))
    assert (tmp_path / "out" / Path(data["figure"]).name).is_file()


def _broken(tmp_path, text, name="broken.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, field",
    [
        ("name: x\nexperiment: !SwingupExperiment\n  patern: PAAAA\n", "experiment.patern"),
        ("name: x\nexperiment: !SwingupExperiment\n  hold: lots\n", "experiment.hold"),
        (  # PyYAML would keep the second silently
            "name: x\nexperiment: !SwingupExperiment\n  seed: 0\n  hold: 1.0\n  seed: 3\n",
            "experiment.seed",
        ),
        ("name: x\nexperiment: !SwingupExperiment\n  start: [0.0, 1.0]\n", "experiment.start"),
        ("name: x\nexperiment: !SwingupExperiment\n  kp: [1.0, fast]\n", "experiment.kp[1]"),
        (  # task mode: one gain or one per COM output (2)
            "name: x\nexperiment: !SwingupExperiment\n  kp: [1.0, 2.0, 3.0]\n",
            "experiment.kp",
        ),
        (  # joint mode on PAAAA: one gain or one per actuated joint (4)
            "name: x\nexperiment: !SwingupExperiment\n  mode: joint\n  kd: [1.0, 2.0]\n",
            "experiment.kd",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  pattern: PAAAA\n"
            f"  plan_file: {DATA / 'swingup_PAAAA.plan.npz'}\n"
            "  start: [0.1, 0, 0, 0, 0, 0, 0, 0, 0, 0]\n",
            "experiment.start",
        ),
        ("name: x\nexperiment: !SwingupExperiment\n  mode: telepathy\n", "experiment.mode"),
        ("name: x\nexperiment: !SwingupExperiment\n  pattern: PAXAA\n", "experiment.pattern"),
        (
            "name: x\nexperiment: !SwingupExperiment\n  plan_file: nowhere/plan.npz\n",
            "experiment.plan_file",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  torque_limit: -2.0\n",
            "experiment.torque_limit",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  bridge: {duration: [3.0, 1.0]}\n",
            "experiment.bridge.duration",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  bridge: {knots: 5}\n",
            "experiment.bridge.knots",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  replan: {tube_angle: 0.0}\n",
            "experiment.replan.tube_angle",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  perturbation: {mass_scale: -1.0}\n",
            "experiment.perturbation.mass_scale",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  perturbation:\n"
            "    pushes: [{t: -1.0, dv: 0.5}]\n",
            "experiment.perturbation.pushes",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  estimator: {accel_std: -1.0}\n",
            "experiment.estimator.accel_std",
        ),
        (
            "name: x\nexperiment: !SwingupExperiment\n  estimator: {enabled: true, rate: 5}\n",
            "experiment.estimator.rate",
        ),
        ("name: x\nexperiment: !Teleport {}\n", "experiment"),
        ("name: x\nrecord: {publish_period: -1}\n", "record.publish_period"),
        ("name: x\nbogus: 1\n", "bogus"),
        ("name: x\nexperiment: !TaskTrackingExperiment\n  task: tip\n", "experiment.task"),
    ],
)
def test_broken_scenario_names_field_and_file(tmp_path, text, field):
    p = _broken(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        scenarios.load(p)
    assert str(p) in str(e.value) and f"'{field}'" in str(e.value)


def test_cli_reports_broken_scenario_and_missing_file(tmp_path, capsys):
    p = _broken(tmp_path, "name: x\nexperiment: !SwingupExperiment\n  patern: PAAAA\n")
    assert cli.main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert "experiment.patern" in err and str(p) in err
    assert cli.main(["run", str(tmp_path / "absent.yaml")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_cli_run_perturbation_options_are_checked_before_anything_runs(tmp_path, capsys):
    """--mass-scale and --push are checked like the file's fields (exit 2, nothing written);
    they apply to swing-up scenarios only."""
    out = tmp_path / "out"
    scenario = str(ROOT / "diagrams" / "replan_PAAAA.yaml")
    assert cli.main(["run", scenario, "--mass-scale", "-1", "--out", str(out)]) == 2
    assert "--mass-scale: must be a positive number" in capsys.readouterr().err
    assert cli.main(["run", scenario, "--push=-2:0.5", "--out", str(out)]) == 2
    assert "--push" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: not T:DV
        cli.main(["run", scenario, "--push", "soon"])
    assert "expected T:DV" in capsys.readouterr().err
    tip = str(ROOT / "diagrams" / "acrobot_tip.yaml")
    assert cli.main(["run", tip, "--mass-scale", "1.1", "--out", str(out)]) == 2
    assert "apply to swing-up scenarios" in capsys.readouterr().err
    assert not out.exists()


def test_cli_run_set_overrides_a_littledog_setting_and_refuses_bad_ones(tmp_path, capsys):
    """``tspfl run FILE --set part.field=value``: the value reaches the run's config (a run
    shorter than the weight shift needs no plan); a field the experiment sets itself, an
    unknown one, a value out of range, a malformed option or a swing-up scenario are refused
    before anything runs (exit 2, nothing written)."""
    step = str(ROOT / "diagrams" / "littledog_step.yaml")
    out = tmp_path / "out"
    args = ["run", step, "--duration", "0.05", "--no-progress", "--out", str(out)]
    assert cli.main(args + ["--set", "step_goal.lift=0.04", "--set", "drop.servo=false"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["config"]["step_goal"]["lift"] == 0.04
    assert report["config"]["drop"]["servo"] is False
    capsys.readouterr()
    bad_out = tmp_path / "bad"
    bad = ["run", step, "--out", str(bad_out), "--set"]
    for setting, message in (
        ("step.height=0.1", "the experiment's own 'height'"),
        ("step_goal.lfit=0.04", "has no field 'lfit'"),
        ("step_goal.lift=-1", "lift is out of range"),
    ):
        assert cli.main(bad + [setting]) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: not PART.FIELD=VALUE
        cli.main(bad + ["step_goal.lift"])
    assert "a setting is part.field=value" in capsys.readouterr().err
    swingup = str(ROOT / "diagrams" / "replan_PAAAA.yaml")
    assert cli.main(["run", swingup, "--out", str(bad_out), "--set", "planner.seed=1"]) == 2
    assert "--set applies to LittleDog scenarios" in capsys.readouterr().err
    assert not bad_out.exists()


def test_wrong_initial_state_length_is_named(tmp_path):
    p = _broken(
        tmp_path,
        "name: x\nexperiment: !TaskTrackingExperiment\n  initial_state: [0.1, 0.2]\n",
    )
    with pytest.raises(ScenarioError, match="experiment.initial_state"):
        scenarios.run(p, out=tmp_path / "o", duration=0.1)


def test_plan_file_scenario_loads_the_plan(tmp_path):
    """A scenario with plan_file replays that plan (no planning): same result as the plan's
    own open-loop Drake re-simulation at the plan's end."""
    plant = robots.make_pendulum_plant("AAAAA")
    cfg = PlannerConfig.preset("tuned", pattern="AAAAA", seed=0)
    res, used, _ = plan_swingup_with_restarts(plant, cfg, 4)
    plan = plan_from_search(plant, res, meta=dict(seed=used.seed))
    plan.save(tmp_path / "plan.npz")
    p = _broken(
        tmp_path,
        "name: replay\nexperiment: !SwingupExperiment\n  pattern: AAAAA\n"
        "  plan_file: plan.npz\n  mode: open_loop\n  balance: false\n  hold: 0.0\n"
        "record: {plots: false}\n",
        "replay.yaml",
    )
    rep = scenarios.run(p, out=tmp_path / "o", duration=plan.duration + 0.01)
    assert rep["plan"]["source"].endswith("plan.npz")
    rs = resimulate(plant, plan)
    assert rep["com_angle_error_at_plan_end"] == pytest.approx(rs.final_com_angle_error, abs=1e-4)
    wrong = _broken(
        tmp_path,
        "name: w\nexperiment: !SwingupExperiment\n  pattern: PAAAA\n  plan_file: plan.npz\n",
        "wrong.yaml",
    )
    with pytest.raises(ScenarioError, match="AAAAA plan"):
        scenarios.run(wrong, out=tmp_path / "o2", duration=0.1)
    # Neither a pattern nor a model: the plan's own pendulum (it used to be taken for PAAAA).
    own = _broken(
        tmp_path,
        "name: own\nexperiment: !SwingupExperiment\n  plan_file: plan.npz\n  mode: open_loop\n"
        "  balance: false\n  hold: 0.0\nrecord: {plots: false}\n",
        "own.yaml",
    )
    rep = scenarios.run(own, out=tmp_path / "o4", duration=plan.duration + 0.01)
    assert rep["com_angle_error_at_plan_end"] == pytest.approx(rs.final_com_angle_error, abs=1e-4)
    # The plan carries no problem, so it is for the paper's 2 N m pendulum.
    wrong_limit = _broken(
        tmp_path,
        "name: w\nexperiment: !SwingupExperiment\n  pattern: AAAAA\n  plan_file: plan.npz\n"
        "  torque_limit: 8.0\n",
        "wrong_limit.yaml",
    )
    with pytest.raises(ScenarioError, match="plan for 2.0 N m"):
        scenarios.run(wrong_limit, out=tmp_path / "o3", duration=0.1)


def test_scenario_plans_with_its_torque_limit(tmp_path):
    """experiment.torque_limit: a 3-link chain planned at equal authority, 2 (3/5)² = 0.72 N m;
    the plan records the limit and the open-loop replay in Drake stays within it."""
    p = _broken(
        tmp_path,
        "name: short\nexperiment: !SwingupExperiment\n  pattern: PAA\n  torque_limit: 0.72\n"
        "  preset: long\n  mode: open_loop\n  balance: false\n  hold: 0.0\n"
        "record: {plots: false}\n",
        "short.yaml",
    )
    rep = scenarios.run(p, out=tmp_path / "o")
    assert rep["plan"]["source"] == "planned" and rep["plan_completed"]
    # Chosen as `tspfl swingup` chooses: Drake's re-simulation passed it at every accuracy.
    assert rep["plan"]["verified"] is True and rep["plan"]["resim"]["passed"] is True
    assert len(rep["plan"]["resim"]["by_accuracy"]) == 3 and rep["executed_plan"] is None
    assert 0.5 < rep["max_abs_torque"] <= 0.72
    assert rep["max_demand_ratio"] <= 1.0 + 1e-9 and rep["saturated_fraction"] == 0.0
    assert rep["com_angle_error_at_plan_end"] <= 0.1
    assert rep["torque_limit"] == 0.72
    plan = Plan.load(rep["plan"]["file"])
    assert plan.pendulum_spec().torque_limit == 0.72


@pytest.mark.skipif(shutil.which("dot") is None, reason="GraphViz dot (CI installs graphviz)")
def test_diagram_renders_to_svg(tmp_path):
    out = tmp_path / "d.svg"
    assert (
        cli.main(["diagram", str(ROOT / "diagrams" / "acrobot_tip.yaml"), "--out", str(out)]) == 0
    )
    svg = out.read_text()
    assert svg.lstrip().startswith("<?xml") or "<svg" in svg[:500]
    for system in ("tspfl", "task_pd", "y_desired", "plant"):
        assert system in svg


def test_swingup_scenario_html_shows_the_swingup_in_chromium(tmp_path):
    """``tspfl run diagrams/swingup_PAAAA.yaml --html`` (its saved plan): track, record; the
    recording's last frame (the plan's end, hold: 0) drawn by real headless Chromium shows the
    chain up:
    robot pixels at every joint of the logged final state, mostly above the pivot.

    BROWSER TEST: fails (does not skip) without Chromium; .ci/run installs Debian's chromium.
    """
    path = _with_saved_plan(ROOT / "diagrams" / "swingup_PAAAA.yaml", tmp_path)
    text = path.read_text().replace("hold: 3.0", "hold: 0.0")
    assert "hold: 0.0" in text
    path.write_text(text)
    html = tmp_path / "out.html"
    assert cli.main(["run", str(path), "--html", str(html), "--out", str(tmp_path / "o")]) == 0
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["com_angle_error_at_plan_end"] < 0.1 and rep["html"] == str(html)
    try:
        browser = recording.find_browser()
    except Exception as e:  # noqa: BLE001
        pytest.fail(f"BROWSER TEST needs Chromium: {e}")
    W, H = 800, 600
    # The animation plays in (virtual) real time: wait past its end, so its last frame shows.
    wait = int(1000 * rep["duration_s"]) + 2000
    png = recording.screenshot_html(
        html, tmp_path / "shot.png", width=W, height=H, browser=browser, wait_ms=wait
    )
    rgb = matplotlib.image.imread(png)[..., :3].astype(float)
    rgb[:32] = 1.0  # meshcat's controls bar
    robot = np.abs(rgb - 1.0).max(axis=-1) > 0.15
    rows, cols = np.nonzero(robot)
    assert robot.sum() > 1000, robot.sum()
    # The view run() sets: the chain's reach (1.05 m) each way, aspect 4:3.
    view = recording.PlanarView(-1.05 * 4 / 3, 1.05 * 4 / 3, -1.05, 1.05)
    plant = robots.make_pendulum_plant("PAAAA")
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, np.load(tmp_path / "o" / "log.npz")["x"][-1])
    for k in range(1, 6):
        p = plant.GetFrameByName(f"link_{k}").CalcPoseInWorld(ctx).translation()
        col, row = view.to_pixel(p[0], p[2], W, H)
        assert np.hypot(cols - col, rows - row).min() < 8.0, f"nothing drawn at joint {k}"
    _, pivot_row = view.to_pixel(0.0, 0.0, W, H)
    assert (rows < pivot_row).mean() > 0.8  # swung up: most of the robot above the pivot


def test_littledog_diagram_renders(tmp_path):
    assert shutil.which("dot"), "GraphViz 'dot' is not installed"
    out = tmp_path / "dog.svg"
    src = str(ROOT / "diagrams" / "littledog_rear.yaml")
    assert cli.main(["diagram", src, "--out", str(out)]) == 0
    svg = out.read_text()
    for system in ("desired_joint_state", "feedforward", "state_log"):
        assert system in svg


ACROBOT = ROOT / "diagrams" / "acrobot_tip.yaml"


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("name: acrobot_tip", "name: ../../escape", "field 'name' must be a plain name"),
        ("kp: 25.0", "kp: .nan", "field 'experiment.kp' must be a finite number"),
        ("kp: 25.0", "kp: -25.0", "must not be negative"),
        ("initial_state: [0.1", "initial_state: [.inf", r"'experiment.initial_state\[0\]'"),
    ],
)
def test_scenario_refuses_meaningless_values(tmp_path, old, new, message):
    text = ACROBOT.read_text()
    assert old in text
    p = _broken(tmp_path, text.replace(old, new))
    with pytest.raises(ScenarioError, match=message):
        scenarios.load(p)


def test_scenario_reads_exponent_floats_and_checks_the_duration_override(tmp_path):
    p = _broken(tmp_path, ACROBOT.read_text().replace("duration: 10.0", "duration: 5e-1"))
    assert scenarios.load(p).experiment.duration == 0.5  # YAML 1.1 leaves 5e-1 a string
    for bad in (float("nan"), -1.0, float("inf")):
        with pytest.raises(ScenarioError, match="duration override"):
            scenarios.run(p, out=tmp_path / "never", duration=bad)
    assert not (tmp_path / "never").exists()


def test_a_failed_rerun_leaves_the_previous_outputs_together(tmp_path):
    """Outputs are staged and moved in together: a figure path that cannot be replaced fails the
    rerun before log.npz or report.json change, and no staging folder is left behind."""
    out = tmp_path / "o"
    scenarios.run(ACROBOT, out=out, duration=0.5)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == {"log.npz", "report.json", "tracking.png"}
    (out / "tracking.png").unlink()
    (out / "tracking.png").mkdir()
    with pytest.raises(OutputPathError, match="tracking.png"):
        scenarios.run(ACROBOT, out=out, duration=0.2)
    assert (out / "log.npz").read_bytes() == before["log.npz"]
    assert (out / "report.json").read_bytes() == before["report.json"]
    assert np.load(out / "log.npz")["t"][-1] == pytest.approx(0.5)
    assert sorted(p.name for p in out.iterdir()) == ["log.npz", "report.json", "tracking.png"]


def test_a_duration_whose_log_cannot_fit_is_refused(tmp_path, capsys):
    """duration: 1e12 in the file, or --duration 1e12: a clear error before anything is built,
    no MemoryError hours later and no folder."""
    p = _broken(tmp_path, ACROBOT.read_text().replace("duration: 10.0", "duration: 1e12"))
    with pytest.raises(ScenarioError, match=r"field 'experiment.duration'.*log samples.*free"):
        scenarios.load(p)
    with pytest.raises(ScenarioError, match=r"--duration: 1e\+12 s.*PiB"):
        scenarios.run(ACROBOT, out=tmp_path / "o", duration=1e12)
    hold = _broken(tmp_path, "name: h\nexperiment: !SwingupExperiment\n  hold: 1e15\n", "hold.yaml")
    with pytest.raises(ScenarioError, match="experiment.hold"):
        scenarios.load(hold)
    assert cli.main(["run", str(ACROBOT), "--duration", "1e12", "--out", str(tmp_path / "c")]) == 2
    assert "cannot fit" not in capsys.readouterr().err  # the message says what to do instead
    assert not (tmp_path / "o").exists() and not (tmp_path / "c").exists()


def test_a_run_shows_simulated_time_against_the_duration(tmp_path, capsys):
    scenarios.run(ACROBOT, out=tmp_path / "o", duration=0.5)
    err = capsys.readouterr().err
    assert "acrobot_tip:" in err and "/0.50 s simulated" in err
    scenarios.run(ACROBOT, out=tmp_path / "o", duration=0.5, progress=False)
    assert "simulated" not in capsys.readouterr().err


def test_diagram_checks_dot_and_the_output_before_it_plans(tmp_path, monkeypatch):
    def no_planning(*args, **kwargs):
        raise AssertionError("planned before checking the output")

    monkeypatch.setattr(builders, "plan_for", no_planning)
    swingup = ROOT / "diagrams" / "swingup_PAAAA.yaml"
    (tmp_path / "taken.svg").mkdir()
    with pytest.raises(OutputPathError, match="taken.svg"):
        scenarios.render_diagram(swingup, tmp_path / "taken.svg")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputPathError, match="not a folder"):
        scenarios.render_diagram(swingup, tmp_path / "afile" / "d.svg")
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(MissingDependencyError, match="graphviz"):
        scenarios.render_diagram(swingup, tmp_path / "d.svg")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "taken.svg"]


def test_a_model_file_scenario_takes_a_mass_scale(tmp_path):
    """Model error applies to a model file's plant too (its bodies are scaled in the
    simulation's context): the perturbation block is accepted, and --mass-scale overrides it."""
    text = (ROOT / "diagrams" / "drake_cart_pole.yaml").read_text()
    assert "  hold: 10.0\n" in text
    p = tmp_path / "heavy_cart_pole.yaml"
    p.write_text(
        text.replace("  hold: 10.0\n", "  hold: 10.0\n  perturbation: {mass_scale: 1.05}\n")
    )
    sc = scenarios.load(p)
    assert sc.experiment.perturbation.mass_scale == 1.05
    assert sc.experiment.model.file.endswith("cart_pole.sdf")


def test_a_polished_plan_file_tracked_by_tvlqr_is_told_what_it_tracks(tmp_path, saved_plan):
    """A polished plan read from its file holds knots and held torques only, so its TVLQR is
    designed along the open-loop replay, not the collocation: the report and the console say
    so, and how to track the collocation instead."""
    plan = saved_plan("swingup_PAAAA")
    plan.meta["polish"] = dict(status="polished")
    plan.save(tmp_path / "polished_plan.npz")
    p = _broken(
        tmp_path,
        "name: p\nexperiment: !SwingupExperiment\n  pattern: PAAAA\n"
        "  plan_file: polished_plan.npz\n  mode: tvlqr\n  hold: 0.0\nrecord: {plots: false}\n",
        "p.yaml",
    )
    rep = scenarios.run(p, out=tmp_path / "o", duration=0.05)
    assert "tracked along its open-loop replay" in rep["plan"]["note"]
    assert "polish: {enabled: true}" in rep["plan"]["note"]


def test_output_paths_are_refused_before_the_run_and_stale_files_go(tmp_path, capsys):
    """A folder where report.json goes, an --html that is a folder, an --out where nothing can
    be made: refused before anything is planned or simulated, nothing written. A second
    scenario run into a folder removes what the first wrote and it does not (its plan.npz and
    figure), so the folder holds one run's files."""
    scenario = str(ROOT / "diagrams" / "acrobot_tip.yaml")
    blocked = tmp_path / "blocked"
    (blocked / "report.json").mkdir(parents=True)
    assert cli.main(["run", scenario, "--out", str(blocked), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "report.json" in err and "is not a regular file" in err
    html_dir = tmp_path / "html_dir"
    html_dir.mkdir()
    args = ["run", scenario, "--out", str(tmp_path / "h"), "--html", str(html_dir)]
    assert cli.main(args + ["--no-progress"]) == 2
    assert "--html" in capsys.readouterr().err and not (tmp_path / "h").exists()
    assert cli.main(["run", scenario, "--out", "/proc/tspfl_x", "--no-progress"]) == 2
    assert "cannot write in '/proc'" in capsys.readouterr().err
    # Stale outputs: a plan replay (plan.npz, com.png), then the Acrobot (tracking.png).
    mixed = tmp_path / "mixed"
    replay = _with_saved_plan(ROOT / "diagrams" / "swingup_AAAAA.yaml", tmp_path)
    scenarios.run(replay, out=mixed, duration=0.1, progress=False)
    assert {"plan.npz", "com.png"} <= {p.name for p in mixed.iterdir()}
    (mixed / "polished_plan.npz").write_text("a tspfl swingup --polish output")
    scenarios.run(scenario, out=mixed, duration=0.1, progress=False)
    assert sorted(p.name for p in mixed.iterdir()) == ["log.npz", "report.json", "tracking.png"]
    # ... and tspfl swingup into that folder removes the scenario's log and figure.
    assert cli.main(["swingup", "AAAAA", "--out", str(mixed), "--no-progress"]) == 0
    assert sorted(p.name for p in mixed.iterdir()) == ["com.png", "plan.npz", "report.json"]


def test_gains_of_the_wrong_size_with_a_planner_config_are_refused_once_planned(tmp_path):
    """With a planner_config the task (and so the gains' size) is known only once the plan
    exists: the same refusal, naming the field and the file, before anything is simulated."""
    (tmp_path / "pc.yaml").write_text("seed: 0\n")
    p = _broken(
        tmp_path,
        "name: late\nexperiment: !SwingupExperiment\n  pattern: AAAAA\n"
        "  planner_config: pc.yaml\n  kp: [1.0, 2.0, 3.0]\nrecord: {plots: false}\n",
        "late.yaml",
    )
    with pytest.raises(ScenarioError, match=r"late.yaml: field 'experiment.kp' has 3 entries"):
        scenarios.run(p, out=tmp_path / "o", duration=0.05)
    assert not (tmp_path / "o").exists()


def test_a_run_that_does_not_hold_upright_says_so(tmp_path, capsys):
    """A swing-up replayed open loop on a plant 20 % heavier leaves upright in its hold: the
    run still writes its outputs (exit status 0) and its summary and report.json warn, naming
    how long it held; the nominal run with feedback does not warn."""
    path = _with_saved_plan(ROOT / "diagrams" / "swingup_PAAAA.yaml", tmp_path)
    path.write_text(path.read_text().replace("mode: task", "mode: open_loop"))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o"), "--mass-scale", "1.2"]) == 0
    data = json.loads((tmp_path / "o" / "report.json").read_text())
    assert data["plan_completed"] and data["upright_hold_s"] < 2.97
    assert len(data["warnings"]) == 1 and "left upright" in data["warnings"][0]
    assert f"{data['upright_hold_s']:.2f} s into the 3 s hold" in capsys.readouterr().err
    (tmp_path / "h").mkdir()
    held = _with_saved_plan(ROOT / "diagrams" / "swingup_PAAAA.yaml", tmp_path / "h")
    assert cli.main(["run", str(held), "--out", str(tmp_path / "h" / "o")]) == 0
    assert json.loads((tmp_path / "h" / "o" / "report.json").read_text())["warnings"] == []


def test_the_papap_gains_scenario_tracks_its_plan_through_5_percent_mass_error(tmp_path):
    """diagrams/swingup_PAPAP_gains.yaml in full: the plan's sampled TVLQR brings the 5 %
    heavier chain to the COM goal (0.1 rad) at the plan's end, through the 2 N m actuators."""
    path = _with_saved_plan(ROOT / "diagrams" / "swingup_PAPAP_gains.yaml", tmp_path)
    rep = scenarios.run(path, out=tmp_path / "out")
    assert rep["mode"] == "gains" and rep["perturbation"]["mass_scale"] == 1.05
    assert rep["plan_completed"] and rep["com_angle_error_at_plan_end"] < 0.1
    assert rep["max_demand_ratio"] < 1.25 and 0 < rep["gains_design_s"] < 5.0
    assert rep["gains_period_s"] == 0.03 and rep["gains_weights"] == [1.0, 1.0, 1000.0]


def test_a_scenario_with_noise_can_track_through_the_state_estimator(tmp_path):
    """``estimator: {enabled: true}``: the controllers read the extended Kalman filter's
    estimate; report.json says so (its settings, no restarts), and the noisy PAAAA swing-up is
    still tracked to the top. Its torques chatter less than on the raw measurement (mean change
    between 10 ms log samples, measured: 0.079 against 0.119 N m)."""
    reports = {}
    for enabled in (False, True):
        p = _broken(
            tmp_path,
            "name: noisy\nexperiment: !SwingupExperiment\n"
            f"  plan_file: {DATA / 'swingup_PAAAA.plan.npz'}\n  mode: task\n  hold: 0.5\n"
            "  perturbation: {noise: true}\n"
            f"  estimator: {{enabled: {str(enabled).lower()}, accel_std: 0.1}}\n"
            "record: {plots: false}\n",
            f"noisy_{enabled}.yaml",
        )
        reports[enabled] = scenarios.run(p, out=tmp_path / f"o{enabled}")
    raw, est = reports[False], reports[True]
    assert raw["estimator"] is None and "estimator_restarts" not in raw
    assert est["estimator"]["accel_std"] == 0.1 and est["estimator"]["period"] == 0.005
    assert est["estimator_restarts"] == 0
    assert est["com_angle_error_at_plan_end"] < 0.1
    chatter = {
        k: np.abs(np.diff(np.load(tmp_path / f"o{k}" / "log.npz")["u"], axis=0)).mean()
        for k in (False, True)
    }
    assert chatter[True] < 0.8 * chatter[False], chatter
