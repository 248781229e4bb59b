"""The saved plans the fast tests use (tests/data/*.plan.npz) are what the planner produces now:
each scenario re-plans with its own preset, seed and restarts, bit-for-bit (slow)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from tspfl_drake.planning import Plan

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("make_plans", HERE / "data" / "make_plans.py")
make_plans = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_plans)


def test_every_swingup_scenario_has_a_saved_plan():
    for path in make_plans.scenario_files():
        assert make_plans.saved_plan_path(path).is_file(), path.stem


@pytest.mark.slow
@pytest.mark.parametrize("path", make_plans.scenario_files(), ids=lambda p: p.stem)
def test_saved_plan_is_the_planners(path):
    saved = Plan.load(make_plans.saved_plan_path(path))
    fresh = make_plans.plan_scenario(path)
    for key in ("t_u", "u", "t", "x", "y", "v"):
        assert np.array_equal(getattr(saved, key), getattr(fresh, key)), key
    assert saved.meta["problem"] == fresh.meta["problem"]
    assert saved.meta["planner"] == fresh.meta["planner"]
