"""Shared test fixtures."""

from pathlib import Path

import pytest

from tspfl_drake.planning import Plan

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def saved_plan():
    """``saved_plan("swingup_PAPAP")``: the plan that scenario's planner makes, saved in
    tests/data (tests/test_saved_plans.py checks they are the planner's, bit for bit)."""

    def load(name: str) -> Plan:
        return Plan.load(DATA / f"{name}.plan.npz")

    return load
