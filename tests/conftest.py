"""Shared test fixtures."""

from pathlib import Path

import pytest

from tspfl_drake.dynamics.warmup import KERNELS, compile_kernels
from tspfl_drake.planning import Plan

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def saved_plan():
    """``saved_plan("swingup_PAPAP")``: the plan that scenario's planner makes, saved in
    tests/data (tests/test_saved_plans.py checks they are the planner's, bit for bit)."""

    def load(name: str) -> Plan:
        return Plan.load(DATA / f"{name}.plan.npz")

    return load


def pytest_configure(config):
    """Compiles every dynamics kernel into numba's cache once, in helper processes, before the
    test workers start (pytest-xdist starts them after this hook): otherwise each worker on a
    fresh checkout compiles the same kernels itself. Workers and a run whose cache is warm
    skip it (the cache check takes about 0.1 s)."""
    if hasattr(config, "workerinput"):
        return
    report = compile_kernels(tuple(KERNELS))
    if report.error:
        print(f"conftest: kernels compile on first use instead: {report.error}")
