"""Writes the saved plans the fast tests use instead of a full search: one per swing-up scenario
of ``diagrams/``, planned exactly as the scenario plans it (its preset, seed and restarts).

    .venv/bin/python tests/data/make_plans.py

The slow test ``tests/test_saved_plans.py`` re-plans each and checks the saved arrays are
bit-for-bit what the planner produces, so the fixtures cannot drift from the code.
"""

import io
import sys
from pathlib import Path

from tspfl_drake.scenarios.builders import plan_for
from tspfl_drake.scenarios.checks import load

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def scenario_files() -> list[Path]:
    """The swing-up scenarios that plan (no plan_file of their own): the pendula's and those
    of Drake's own models."""
    return [
        *sorted(ROOT.glob("diagrams/swingup_*.yaml")),
        *sorted(ROOT.glob("diagrams/drake_*.yaml")),
        *sorted(ROOT.glob("diagrams/replan_*.yaml")),
    ]


def plan_scenario(path: Path):
    """The plan ``path``'s scenario makes (its planner, seed and restarts)."""
    sc = load(path)
    plan, _ = plan_for(sc.experiment, path, io.StringIO())
    return plan


def saved_plan_path(path: Path) -> Path:
    return HERE / f"{path.stem}.plan.npz"


if __name__ == "__main__":
    for path in scenario_files():
        if len(sys.argv) > 1 and path.stem not in sys.argv[1:]:
            continue
        out = plan_scenario(path).save(saved_plan_path(path))
        print("wrote", out)
