"""A path's growth of a state error (SearchConfig.growth_max, planning/growth.py): it is Drake's
own sensitivity of the plan, the search returns no plan beyond the budget, and on PAPAP it tells
the plans Drake rejects from those it confirms."""

from dataclasses import replace

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import PlannerConfig, plan_from_search, verify
from tspfl_drake.planning.growth import DIRECTIONS, path_growth, unit_offsets
from tspfl_drake.planning.resim import replay
from tspfl_drake.planning.swingup import plan_swingup


@pytest.fixture(scope="module")
def paaaa():
    plant = robots.make_pendulum_plant("PAAAA")
    cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=0)
    return plant, cfg, plan_swingup(plant, cfg)


def _growth(plant, res, cfg, directions=DIRECTIONS):
    kernel = PlanarChainKernel.from_plant(plant)
    return path_growth(kernel, res.x, res.u, res.durations, cfg.dt, cfg.refine_substeps, directions)


def test_growth_is_drakes_own_sensitivity_of_the_plan(paaaa):
    """The kernel's renormalized shadow gives the growth Drake's Simulator shows when the plan
    is replayed from a start moved along the same direction (1e-6), to 1 %."""
    plant, cfg, res = paaaa
    plan = plan_from_search(plant, res, meta={})
    g1 = _growth(plant, res, cfg, directions=1)
    d = unit_offsets(1, plant.num_positions())[0]
    delta = 1e-6
    moved = replace(plan, x=np.vstack([plan.x[0] + delta * d, plan.x[1:]]))
    end = replay(plant, plan, 1e-12, 10)[1][-1]
    end_moved = replay(plant, moved, 1e-12, 10)[1][-1]
    drake = np.linalg.norm(end_moved - end) / delta
    assert 10 < g1 and abs(drake / g1 - 1) < 0.01, (g1, drake)
    # More directions can only find a larger growth; the search reports that one.
    assert _growth(plant, res, cfg) >= g1
    assert res.stats["path_growth"] == pytest.approx(_growth(plant, res, cfg), rel=1e-5)


def test_the_search_returns_no_plan_beyond_the_budget(paaaa):
    """Below the found plan's growth the same search rejects that goal path and either finds
    one within the budget or fails saying so; the budget above it changes nothing."""
    plant, cfg, res = paaaa
    g = res.stats["path_growth"]
    assert cfg.growth_max > 0 and g <= cfg.growth_max
    off = plan_swingup(plant, replace(cfg, growth_max=0.0))
    assert np.array_equal(off.x, res.x) and np.array_equal(off.u, res.u)
    assert "path_growth" not in off.stats
    # A few depths past the first goal path keep the test short.
    tight = replace(cfg, growth_max=g / 2, depth_limit=len(res.u) + 3)
    try:
        other = plan_swingup(plant, tight)
    except NoPathFoundError as e:
        assert e.stats["growth_rejected"] >= 1 and e.stats["growth_rejected_min"] > g / 2
        assert "amplify a state error more than growth_max" in str(e)
    else:
        assert other.stats["growth_rejected"] >= 1
        assert other.stats["path_growth"] <= g / 2 == tight.growth_max
        assert other.stats["path_growth"] == pytest.approx(_growth(plant, other, tight), rel=1e-5)


@pytest.mark.parametrize("value", [-1.0, 0.5, 1.0, float("nan"), float("inf")])
def test_growth_max_must_be_off_or_a_factor_above_one(value):
    with pytest.raises(ValueError, match="growth_max is out of range.*factor above 1"):
        PlannerConfig.preset("tuned", growth_max=value).validate()


def test_papap_growth_tells_the_plans_drake_rejects():
    """PAPAP seed 0 without the budget: the 9.6 s plan the search returns grows a state error
    ~1e9-fold, and Drake's replays at 1e-8 and 1e-12 end far apart, so it fails verification;
    with the budget (the preset's) the search does not return that plan."""
    plant = robots.make_pendulum_plant("PAPAP")
    cfg = PlannerConfig.preset("papap", pattern="PAPAP", seed=0)
    res = plan_swingup(plant, replace(cfg, growth_max=0.0))
    g = _growth(plant, res, cfg)
    verdict = verify(plant, plan_from_search(plant, res, meta={}))
    assert g > 1e8 and not verdict.passed
    assert verdict.runs[1e-8].max_state_deviation > 1.0
    try:
        budgeted = plan_swingup(plant, replace(cfg, depth_limit=len(res.u) + 2))
    except NoPathFoundError as e:
        assert e.stats["growth_rejected"] >= 1 and e.stats["growth_rejected_min"] > 1e8
        assert f"more than growth_max = {cfg.growth_max:g}-fold" in str(e)
    else:
        assert budgeted.stats["path_growth"] <= cfg.growth_max
