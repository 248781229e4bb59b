"""The ``tspfl`` command line: the main job, ``tspfl swingup`` and its outputs, and bad input
reported as one line (exit 2) with nothing written."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tspfl_drake import cli, robots
from tspfl_drake.planning import MAX_SEED, Plan
from tspfl_drake.planning.strategy import OPEN_LOOP_GROWTH_MAX

ROOT = Path(__file__).resolve().parent.parent
TSPFL = Path(sys.executable).with_name("tspfl")
ACROBOT = ROOT / "diagrams" / "acrobot_tip.yaml"


def _write(tmp_path, text, name):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_cli_swingup_writes_plan_report_and_figure(tmp_path, capsys):
    rc = cli.main(["swingup", "PAAAA", "--out", str(tmp_path), "--seed", "0", "--no-progress"])
    assert rc == 0
    said = capsys.readouterr().out
    assert "Drake re-simulation (stabilized by the plan's gains) at accuracies" in said
    assert "amplifies a start-state error" not in said  # G is a few hundred
    rep = json.loads((tmp_path / "report.json").read_text())
    for key in (
        "pattern",
        "seed",
        "success",
        "nodes_simulated",
        "wall_s",
        "duration_s",
        "max_abs_torque",
        "final_com_angle_error",
        "resim",
    ):
        assert key in rep
    for key in ("passed", "max_abs_torque", "max_joint_excursion", "final_com_angle_error"):
        assert key in rep["resim"]
    assert rep["success"] and rep["resim"]["passed"]
    # Verified at three integrator accuracies, each run reported.
    assert set(rep["resim"]["by_accuracy"]) == {"1e-08", "1e-10", "1e-12"}
    assert all(r["passed"] for r in rep["resim"]["by_accuracy"].values())
    assert rep["max_abs_torque"] <= 2.0 and rep["final_com_angle_error"] <= 0.1
    # The plan's open-loop growth of an error, measured for the report (a few hundred).
    assert 1.0 < rep["path_growth"] <= OPEN_LOOP_GROWTH_MAX
    plan = Plan.load(tmp_path / "plan.npz")
    assert plan.meta["seed"] == rep["seed"] and plan.meta["planner"]["pattern"] == "PAAAA"
    assert (tmp_path / "com.png").stat().st_size > 10_000


def test_cli_swingup_with_the_rrt_and_its_progress_bar(tmp_path, capsys):
    """``--preset rrt`` with the progress bar on: the RRT reports iterations and its tree's
    size, not the tree's depths and leaves (a KeyError ended the run before)."""
    out = tmp_path / "rrt"
    assert cli.main(["swingup", "AAAAA", "--preset", "rrt", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["planner"]["algorithm"] == "rrt" and rep["resim"]["passed"]
    assert rep["max_abs_torque"] <= 2.0
    bar = capsys.readouterr().err
    assert "iteration" in bar and "nodes=" in bar and "leaves=" not in bar


def test_a_rerun_replaces_all_outputs_and_a_failed_one_none(tmp_path, capsys):
    """A second run into the same folder replaces plan, figure and report together; a search
    that finds nothing leaves the previous run's three files as they were and says so."""
    out = tmp_path / "o"
    assert cli.main(["swingup", "AAAAA", "--out", str(out), "--no-progress"]) == 0
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(first) == ["com.png", "plan.npz", "report.json"]
    assert cli.main(["swingup", "PAAAA", "--out", str(out), "--no-progress"]) == 0
    second = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(second) == sorted(first)
    assert all(second[k] != first[k] for k in first)  # all three are the new run's
    rep = json.loads(second["report.json"])
    assert Plan.load(out / "plan.npz").pattern == rep["pattern"] == "PAAAA"
    capsys.readouterr()
    failing = ["swingup", "PAAAA", "--out", str(out), "--no-progress", "--config"]
    cfg = _write(tmp_path, "depth_limit: 2\n", "short.yaml")
    assert cli.main(failing + [str(cfg)]) == 1
    said = capsys.readouterr().out
    assert "no plan found for PAAAA" in said and f"nothing was written to {out}" in said
    assert "try other seeds" in said and "three passive joints" not in said
    assert {p.name: p.read_bytes() for p in out.iterdir()} == second
    assert not [p for p in out.iterdir() if p.name.startswith(".staging")]


def test_a_failed_papap_search_says_it_is_the_hard_case(tmp_path, capsys):
    """With three passive joints the failure message points at the known limit, after the
    seeds it tried (the default strategy's eight)."""
    cfg = _write(tmp_path, "depth_limit: 2\n", "short.yaml")
    out = tmp_path / "p"
    args = ["swingup", "PAPAP", "--out", str(out), "--no-progress", "--config", str(cfg)]
    assert cli.main(args) == 1
    said = capsys.readouterr().out
    assert "no plan found for PAPAP (seeds [0, 1, 2, 3, 4, 5, 6, 7])" in said
    assert "try other seeds" in said and "three passive joints" in said
    assert "may need more than 2 steps" in said  # the depth limit the config set
    assert "docs/known_limits.md" in said and not out.exists()


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("pattern: PAAAA\nbogus_key: 3\n", "bogus_key"),
        ("seed: notanumber\n", "field 'seed' must be int"),
        ("alpha: 3.0\n", "alpha is out of range"),
        ("pattern: PAXAA\n", "'X'"),
    ],
)
def test_bad_planner_config_file_names_the_field_and_file(tmp_path, capsys, text, fragment):
    cfg = tmp_path / "planner.yaml"
    cfg.write_text(text)
    rc = cli.main(
        ["swingup", "--config", str(cfg), "--out", str(tmp_path / "out"), "--no-progress"]
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert fragment in err and str(cfg) in err
    assert not (tmp_path / "out" / "plan.npz").exists()


def test_cli_pattern_and_seed_come_from_the_config_unless_given(tmp_path):
    cfg = tmp_path / "planner.yaml"
    cfg.write_text("pattern: AAAAA\nseed: 2\n")
    assert (
        cli.main(["swingup", "--config", str(cfg), "--out", str(tmp_path / "a"), "--no-progress"])
        == 0
    )
    rep = json.loads((tmp_path / "a" / "report.json").read_text())
    assert (rep["pattern"], rep["seed"]) == ("AAAAA", 2)
    assert (
        cli.main(
            [
                "swingup",
                "PAAAA",
                "--seed",
                "1",
                "--config",
                str(cfg),
                "--out",
                str(tmp_path / "b"),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads((tmp_path / "b" / "report.json").read_text())
    assert (rep["pattern"], rep["seed"]) == ("PAAAA", 1)


def test_seed_and_torque_limit_errors_name_the_valid_values(tmp_path, capsys):
    base = ["swingup", "AAAAA", "--no-progress", "--out", str(tmp_path / "x")]
    assert cli.main(base + ["--seed", "-1"]) == 2
    err = capsys.readouterr().err
    assert f"--seed must be an integer from 0 to {MAX_SEED}, got -1" in err
    assert cli.main(base + ["--seed", str(MAX_SEED), "--restarts", "1"]) == 2
    assert "the last seed tried" in capsys.readouterr().err
    wording = "--torque-limit must be a positive finite number of N m, got"
    for bad in ("inf", "-2", "0", "nan"):
        assert cli.main(base + ["--torque-limit", bad]) == 2
        assert wording in capsys.readouterr().err, bad
    assert not (tmp_path / "x").exists()


def test_cli_reports_bad_input_without_a_traceback_or_a_folder(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    bad_yaml = _write(tmp_path, "dt: [1, 2\n", "bad.yaml")
    _write(tmp_path, "goal_angle_tol: .inf\n", "pc.yaml")  # read only when the run builds
    uses_pc = _write(
        tmp_path,
        "name: s\nexperiment: !SwingupExperiment\n  pattern: AAAAA\n  planner_config: pc.yaml\n",
        "s.yaml",
    )
    cases = [
        (["swingup", "PPPPP", "--out", str(tmp_path / "a")], "at least one actuator"),
        (["swingup", "AAAAA", "--seed", "-1", "--out", str(tmp_path / "b")], "seed"),
        (["swingup", "AAAAA", "--restarts", "-3", "--out", str(tmp_path / "c")], "restarts"),
        (
            ["swingup", "AAAAA", "--config", str(bad_yaml), "--out", str(tmp_path / "d")],
            "while parsing a flow sequence",
        ),
        (["swingup", "AAAAA", "--out", str(tmp_path / "afile")], "not a folder"),
        (
            ["swingup", "AAAAA", "--polish-time-weight", "2", "--out", str(tmp_path / "f")],
            "only means something with --polish",
        ),
        (["run", str(ACROBOT), "--out", str(tmp_path / "afile")], "not a folder"),
        (["run", str(uses_pc), "--out", str(tmp_path / "e")], "goal_angle_tol"),
    ]
    for argv, message in cases:
        assert cli.main(argv + (["--no-progress"] if argv[0] == "swingup" else [])) == 2
        err = capsys.readouterr().err
        assert err.startswith("tspfl: error:") and message in err, err
        assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "bad.yaml", "pc.yaml", "s.yaml"]


def test_main_job_with_no_arguments_and_the_models_table(tmp_path, monkeypatch, capsys):
    """The README's main job: `tspfl` alone plans the default PAAAA swing-up (restarts 4)
    into out/swingup_PAAAA and verifies it in Drake; `tspfl models` lists every model."""
    monkeypatch.chdir(tmp_path)
    assert cli.main([]) == 0
    out = tmp_path / "out" / "swingup_PAAAA"
    assert sorted(p.name for p in out.iterdir()) == ["com.png", "plan.npz", "report.json"]
    rep = json.loads((out / "report.json").read_text())
    assert rep["pattern"] == "PAAAA" and rep["success"] and rep["resim"]["passed"]
    assert rep["planner"]["seed"] in range(5)  # seed 0 and up to 4 restarts
    capsys.readouterr()
    assert cli.main(["models"]) == 0
    table = capsys.readouterr().out
    for name in ("pendulum/PA ", "pendulum/PAAAA", "pendulum/PAPAP", "littledog/sagittal"):
        assert name in table, name
    assert "LittleDog (3-D)  floating" in table


def test_ctrl_c_prints_one_line_exits_130_and_leaves_the_outputs(tmp_path):
    """Ctrl-C during a long search: one line on stderr, exit status 130, no traceback, and the
    output folder exactly as a previous run left it."""
    out = tmp_path / "o"
    assert cli.main(["swingup", "AAAAA", "--out", str(out), "--no-progress"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    proc = subprocess.Popen(
        [str(TSPFL), "swingup", "PAPAP", "--preset", "papap", "--restarts", "5", "--out", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        # Ctrl-C's default action in the child, also where this run ignores SIGINT (nohup):
        # Python then installs its KeyboardInterrupt handler, as in a terminal.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    # Wait for the search's progress bar (planning has started), then interrupt.
    seen, deadline = "", time.monotonic() + 120
    while "PAPAP seed 0" not in seen and time.monotonic() < deadline:
        seen += os.read(proc.stderr.fileno(), 4096).decode(errors="replace")
    assert "PAPAP seed 0" in seen, seen
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    lines = [ln for ln in (seen + err).replace("\r", "\n").splitlines() if "tspfl" in ln]
    assert proc.returncode == 130
    assert lines == ["tspfl: interrupted; the output folder is as it was before this run"]
    assert "Traceback" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _processes_with(marker: str) -> list[int]:
    """Pids of the processes whose environment holds ``marker`` (Linux /proc)."""
    pids = []
    for env in Path("/proc").glob("[0-9]*/environ"):
        try:
            if marker.encode() in env.read_bytes():
                pids.append(int(env.parent.name))
        except OSError:
            continue
    return pids


def test_sigterm_ends_the_search_processes_exits_143_and_leaves_the_outputs(tmp_path):
    """SIGTERM during a search in two processes (--jobs 2): one line, exit status 143, the
    output folder as it was, and no search process left behind."""
    out = tmp_path / "o"
    marker = f"TSPFL_TEST_MARKER={os.getpid()}_{time.monotonic_ns()}"
    env = dict(os.environ, **dict([marker.split("=")]))
    proc = subprocess.Popen(
        [str(TSPFL), "swingup", "PAPAP", "--jobs", "2", "--out", str(out), "--no-progress"],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + 120
    while len(_processes_with(marker)) < 3 and time.monotonic() < deadline:  # tspfl + 2 workers
        time.sleep(0.2)
    assert len(_processes_with(marker)) >= 3
    time.sleep(2.0)  # the workers are searching
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "tspfl: terminated; the output folder is as it was before this run" in err
    assert "Traceback" not in err
    assert not out.exists()
    deadline = time.monotonic() + 10  # the resource tracker exits on its own
    while _processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _processes_with(marker) == []


@pytest.mark.slow
def test_ten_link_swingup_with_scaled_torque_verified_by_drake(tmp_path):
    """P + 9A: the paper's search is claimed invariant to the number of links. With the torque
    limit scaled to equal authority, 2 (10/5)² = 8 N m, the "long" preset finds a swing-up that
    Drake's re-simulation of the 10-link plant passes; it needs more than the paper's 2 N m,
    and the plan records the limit it was made for."""
    pattern = "P" + "A" * 9
    argv = ["swingup", pattern, "--preset", "long", "--torque-limit", "8", "--seed", "1"]
    assert cli.main(argv + ["--out", str(tmp_path), "--no-progress"]) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["torque_limit"] == 8.0 and rep["resim"]["passed"]
    assert 2.0 < rep["resim"]["max_abs_torque"] <= 8.0
    assert rep["resim"]["final_com_angle_error"] <= 0.1
    assert rep["resim"]["max_joint_excursion"] <= robots.PAPER_JOINT_LIMIT
    plan = Plan.load(tmp_path / "plan.npz")
    assert plan.pendulum_spec().torque_limit == 8.0 and plan.pattern == pattern
    for bad in ("-1", "inf", "nan"):
        assert cli.main(argv + ["--torque-limit", bad, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_cli_start_state_is_checked_before_planning(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main(["swingup", "PAAAA", "--start", "0", "0", "--out", str(out)]) == 2
    assert "has 2 entries; the PAAAA chain needs 10" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_cli_papap_swingup_says_its_plan_needs_feedback(tmp_path, capsys):
    """The default PAPAP plan (seed 0) passes Drake's stabilized re-simulation, and the summary
    says that open loop it amplifies a start error billions of times, so it needs feedback."""
    assert cli.main(["swingup", "PAPAP", "--out", str(tmp_path), "--no-progress"]) == 0
    said = capsys.readouterr().out
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["resim"]["passed"] and rep["resim"]["feedback"] and rep["path_growth"] > 1e8
    assert "amplifies a start-state error" in said and "mode: gains or tvlqr" in said
