"""The benchmark scripts' own bookkeeping (their figures are printed and written to the results
page, never asserted): the shared results page, the timing history, and that every benchmark
and example script loads and parses its options."""

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"
SCRIPTS = sorted(BENCHMARKS.glob("bench_*.py")) + sorted((ROOT / "examples").glob("*.py"))


def _load(path: Path):
    """Imports a script as a module (main() not run); the benchmarks import ``results`` from
    their own folder, as they do when run as scripts."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def results():
    return _load(BENCHMARKS / "results.py")


def _blocks(text: str) -> dict[str, str]:
    """Each section's block, markers included, found independently of results.py."""
    pattern = r"^<!-- BEGIN (\S+) -->$.*?^<!-- END \1 -->$"
    return {
        m.group(1): m.group(0) for m in re.finditer(pattern, text, flags=re.MULTILINE | re.DOTALL)
    }


# ---------------------------------------------------------------------------------------------
# benchmarks/results.py
# ---------------------------------------------------------------------------------------------


def test_section_written_into_a_page_keeps_the_others_byte_for_byte(results, tmp_path):
    page = tmp_path / "results.md"
    results.write_section(
        page, "bench_kernel/rollout", "Kernel", "| a |\n|---|\n| 1 |", command="k"
    )
    results.write_section(page, "bench_catch/bridge/PAPAA-diverse", "Catch", "catch", command="c")
    before = _blocks(page.read_text())
    results.write_section(page, "bench_pfl/cost", "PFL", "pfl body", command="p")
    text = page.read_text()
    after = _blocks(text)
    assert list(after) == [  # page order of results.SECTIONS, whatever the write order
        "bench_kernel/rollout",
        "bench_pfl/cost",
        "bench_catch/bridge/PAPAA-diverse",
    ]
    for name, block in before.items():
        assert after[name] == block
    assert "### PFL" in after["bench_pfl/cost"] and "pfl body" in after["bench_pfl/cost"]
    assert text.splitlines()[0] == results.HEADER_MARKER
    assert "do not edit it by hand" in text
    for command in ("`k`", "`c`", "`p`"):  # the header names each section's command
        assert command in text.split("<!-- BEGIN")[0]


def test_rewriting_a_section_replaces_only_it(results, tmp_path):
    page = tmp_path / "results.md"
    for name in ("bench_kernel/rollout", "bench_planner/seeds/tuned", "bench_balance/lqr/tuned"):
        results.write_section(page, name, name, f"first {name}", command="x")
    before = _blocks(page.read_text())
    results.write_section(page, "bench_planner/seeds/tuned", "Seeds", "second", command="y")
    text = page.read_text()
    after = _blocks(text)
    assert list(after) == list(before)
    assert after["bench_kernel/rollout"] == before["bench_kernel/rollout"]
    assert after["bench_balance/lqr/tuned"] == before["bench_balance/lqr/tuned"]
    seeds = after["bench_planner/seeds/tuned"]
    assert "second" in seeds and "first" not in seeds and "command `y`" in seeds
    assert text.count("<!-- BEGIN bench_planner/seeds/tuned -->") == 1
    assert results.read_page(page) == after


def test_provenance_names_commit_drake_and_cores(results, tmp_path):
    page = tmp_path / "results.md"
    results.write_section(page, "bench_pfl/cost", "PFL", "body", command="python bench_pfl.py")
    line = next(
        ln for ln in _blocks(page.read_text())["bench_pfl/cost"].splitlines() if "Drake" in ln
    )
    commit = "unknown"
    if shutil.which("git"):
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        )
        commit = head.stdout.strip() if head.returncode == 0 else commit
    assert f"commit `{commit}`" in line
    assert f"Drake {version('drake')}" in line
    assert f"{os.cpu_count()} cores" in line
    assert re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", line)
    assert line.endswith("command `python bench_pfl.py`")


def test_a_file_that_is_not_a_results_page_is_refused_untouched(results, tmp_path):
    page = tmp_path / "notes.md"
    page.write_text("# My notes\n\n<!-- BEGIN bench_pfl/cost -->\nx\n<!-- END bench_pfl/cost -->\n")
    before = page.read_bytes()
    with pytest.raises(results.ResultsPageError, match="not a results page"):
        results.write_section(page, "bench_pfl/cost", "PFL", "body", command="c")
    assert page.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["notes.md"]  # no temporary file left
    with pytest.raises(results.ResultsPageError, match="not a results page"):
        results.check_page(page)


def test_broken_markers_are_refused_untouched(results, tmp_path):
    page = tmp_path / "results.md"
    results.write_section(page, "bench_pfl/cost", "PFL", "body", command="c")
    broken = page.read_text().replace("<!-- END bench_pfl/cost -->", "")
    page.write_text(broken)
    with pytest.raises(results.ResultsPageError, match="unmatched"):
        results.write_section(page, "bench_kernel/rollout", "Kernel", "body", command="c")
    assert page.read_text() == broken


def test_no_results_writes_nothing_and_the_command_is_repository_relative(results, tmp_path):
    assert results.write_section(None, "bench_pfl/cost", "PFL", "body") is None
    cmd = results.command_line([str(BENCHMARKS / "bench_pfl.py"), "--duration", "0.5 s"])
    assert cmd == "python benchmarks/bench_pfl.py --duration '0.5 s'"
    with pytest.raises(ValueError, match="invalid section name"):
        results.write_section(tmp_path / "r.md", "bad name", "t", "b", command="c")


# ---------------------------------------------------------------------------------------------
# bench_planner.py --csv
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bench_planner():
    return _load(BENCHMARKS / "bench_planner.py")


def test_timing_history_appends_and_compares(bench_planner, tmp_path, capsys):
    """--csv keeps every earlier row, adds one per pattern, and prints the wall-time ratio
    against the newest earlier row of the same preset, pattern and seed window."""
    bp = bench_planner
    path = tmp_path / "history.csv"
    rows = {"AAAAA": dict(success=2, verified=2, nodes=[10, 30], wall=[0.2, 0.4])}
    bp.append_history(path, rows, "tuned", 0, 2)
    rows["AAAAA"]["wall"] = [0.6, 0.6]
    bp.append_history(path, rows, "tuned", 0, 2)
    bp.append_history(path, rows, "diverse", 0, 2)  # another preset: nothing to compare
    history = bp.read_history(path)
    assert [r["preset"] for r in history] == ["tuned", "tuned", "diverse"]
    assert [float(r["median_wall_s"]) for r in history] == [0.3, 0.6, 0.6]
    assert history[0]["median_nodes"] == "20" and history[0]["verified"] == "2"
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-4].endswith("0.30 s -> 2.00x")  # the second tuned row against the first
    assert "->" not in out[-1]


def test_timing_history_refuses_another_file(bench_planner, tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a bench_planner timing history"):
        bench_planner.append_history(path, {}, "tuned", 0, 1)
    assert path.read_text() == "a,b\n1,2\n"  # left as it was


def test_seeds_table_matches_the_printed_figures(bench_planner, results):
    rows = {
        "PAAAA": dict(
            success=2,
            verified=1,
            nodes=[10, 30],
            wall=[0.2, 0.4],
            duration=[3.0, 3.3],
            failures=["2:0.50"],
        )
    }
    md = bench_planner.seeds_markdown(rows, 3)
    assert "| PAAAA | 2/3 | 1/3 | 20 | 0.30 | 3.15 | 2:0.50 |" in md


# ---------------------------------------------------------------------------------------------
# Every script loads on the current layout and parses its options
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_script_loads_and_has_a_help(path, capsys):
    module = _load(path)
    with pytest.raises(SystemExit) as e:
        module.main(["--help"])
    assert e.value.code == 0
    usage = capsys.readouterr().out
    if path.parent == BENCHMARKS:
        assert "--results" in usage and "--no-results" in usage


def test_bench_littledog_options_are_checked_against_the_config():
    """``--set`` and ``--vary`` name fields of the step-up's config (``rear_up.apply_settings``
    checks them); ``--vary`` only takes a field the plan does not read, so one plan serves every
    value."""
    bench = _load(BENCHMARKS / "bench_littledog.py")
    assert bench.parse_overrides(["execution.front_pd_kd=0.1", "goal.rolling_feet=true"]) == {
        "execution.front_pd_kd": 0.1,
        "goal.rolling_feet": True,
    }
    assert bench.parse_vary("execution.front_pd_kd=0.05,0.2") == (
        "execution.front_pd_kd",
        [0.05, 0.2],
    )
    for bad in ("step_goal.land_offset=0.1,0.2", "execution.front_pd_kdd=0.1", "drop.reach="):
        with pytest.raises(SystemExit):
            bench.parse_vary(bad)
    with pytest.raises(SystemExit, match="no field"):
        bench.parse_overrides(["drop.reech=0.1"])
