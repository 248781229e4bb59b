"""The benchmark scripts' own bookkeeping (their figures are printed, never asserted)."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _bench_planner():
    spec = importlib.util.spec_from_file_location(
        "bench_planner", ROOT / "benchmarks" / "bench_planner.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_timing_history_appends_and_compares(tmp_path, capsys):
    """--csv keeps every earlier row, adds one per pattern, and prints the wall-time ratio
    against the newest earlier row of the same preset, pattern and seed window."""
    bp = _bench_planner()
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


def test_timing_history_refuses_another_file(tmp_path):
    bp = _bench_planner()
    path = tmp_path / "other.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a bench_planner timing history"):
        bp.append_history(path, {}, "tuned", 0, 1)
    assert path.read_text() == "a,b\n1,2\n"  # left as it was
