"""A path's growth of a start-state error (SearchConfig.growth_max, planning/growth.py): it is
the largest singular value of Drake's own transition matrix of the plan, the search returns no
plan beyond a budget, and on PAPAP it tells the plan Drake's open-loop replay rejects."""

from dataclasses import replace

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import PlannerConfig, plan_from_search, verify
from tspfl_drake.planning.growth import path_growth
from tspfl_drake.planning.resim import replay
from tspfl_drake.planning.strategy import OPEN_LOOP_GROWTH_MAX, default_portfolio
from tspfl_drake.planning.swingup import plan_swingup


@pytest.fixture(scope="module")
def paaaa():
    plant = robots.make_pendulum_plant("PAAAA")
    cfg = default_portfolio("PAAAA", 0, attempts=1, growth_max=OPEN_LOOP_GROWTH_MAX)[0]
    return plant, cfg, plan_swingup(plant, cfg)


def _growth(plant, x, u, durations, dt=0.15, **kw):
    return path_growth(PlanarChainKernel.from_plant(plant), x, u, durations, dt, **kw)


def test_growth_is_the_largest_singular_value_of_drakes_transition_matrix(paaaa):
    """Drake's Simulator replays the plan from the start and from the start moved 1e-6 along
    each state coordinate (accuracy 1e-12); the largest singular value of those end-state
    differences is the kernel's G to 1 %. 20 RK4 steps per interval give 200 steps' G to 1e-4."""
    plant, cfg, res = paaaa
    plan = plan_from_search(plant, res, meta={})
    g = _growth(plant, res.x, res.u, res.durations)
    end = replay(plant, plan, 1e-12, 10)[1][-1]
    delta, cols = 1e-6, []
    for e in np.eye(len(plan.x[0])):
        moved = replace(plan, x=np.vstack([plan.x[0] + delta * e, plan.x[1:]]))
        cols.append((replay(plant, moved, 1e-12, 10)[1][-1] - end) / delta)
    drake = np.linalg.norm(np.column_stack(cols), 2)
    assert 10 < g and abs(drake / g - 1) < 0.01, (g, drake)
    fine = _growth(plant, res.x, res.u, res.durations, substeps=200)
    assert abs(fine / g - 1) < 1e-4
    assert res.stats["path_growth"] == pytest.approx(g, rel=1e-6)


def test_growth_composes_over_split_intervals_and_refuses_bad_shapes(paaaa):
    """Each interval cut in two (the midpoint from a fine rollout) gives the same G: the basis
    carried across a knot loses nothing. Shapes that are not one path are refused."""
    plant, _, res = paaaa
    kernel = PlanarChainKernel.from_plant(plant)
    n = plant.num_positions()
    xs, us, ds = [res.x[0]], [], []
    for k, (uk, d) in enumerate(zip(res.u, res.durations)):
        q, v, _ = kernel.integrate(res.x[k : k + 1, :n], res.x[k : k + 1, n:], uk[None], d / 2, 100)
        xs += [np.concatenate([q[0], v[0]]), res.x[k + 1]]
        us += [uk, uk]
        ds += [d / 2, d / 2]
    split = _growth(plant, np.array(xs), np.array(us), np.array(ds))
    assert split == pytest.approx(_growth(plant, res.x, res.u, res.durations), rel=1e-4)
    with pytest.raises(ValueError, match="do not make one path"):
        _growth(plant, res.x[:-1], res.u, res.durations)
    with pytest.raises(ValueError, match="needs x"):
        _growth(plant, res.x[:, :3], res.u, res.durations)


def test_the_search_returns_no_plan_beyond_the_budget(paaaa):
    """Below the found plan's growth the same search rejects that goal path and either finds
    one within the budget or fails saying so; with the budget off it returns the same plan."""
    plant, cfg, res = paaaa
    g = res.stats["path_growth"]
    assert g <= cfg.growth_max
    off = plan_swingup(plant, replace(cfg, growth_max=0.0))
    assert np.array_equal(off.x, res.x) and np.array_equal(off.u, res.u)
    assert "path_growth" not in off.stats
    # A few depths past the first goal path keep the test short.
    tight = replace(cfg, growth_max=g / 2, depth_limit=len(res.u) + 3)
    try:
        other = plan_swingup(plant, tight)
    except NoPathFoundError as e:
        assert e.stats["growth_rejected"] >= 1 and e.stats["growth_rejected_min"] > g / 2
        assert "amplify an error in the start state more than growth_max" in str(e)
    else:
        assert other.stats["growth_rejected"] >= 1
        assert other.stats["path_growth"] <= g / 2
    # The RRT applies the same budget to its goal paths.
    rrt = PlannerConfig.preset("rrt", pattern="PAAAA", seed=0, growth_max=OPEN_LOOP_GROWTH_MAX)
    found = plan_swingup(plant, rrt)
    assert found.stats["path_growth"] == pytest.approx(
        _growth(plant, found.x, found.u, found.durations), rel=1e-6
    )


@pytest.mark.parametrize(
    "changes",
    [dict(growth_max=v) for v in (-1.0, 0.5, 1.0, float("nan"), float("inf"))]
    + [dict(growth_max=1e6, torque_mode="pfl")],
)
def test_growth_max_must_be_off_or_a_factor_above_one_on_held_torques(changes):
    with pytest.raises(ValueError, match="growth_max is out of range.*0 .off. or above 1"):
        PlannerConfig.preset("tuned", **changes).validate()
    PlannerConfig.preset("tuned", growth_max=1.5).validate()


def test_papap_knife_edge_plan_grows_a_start_error_a_billionfold(saved_plan):
    """The saved PAPAP plan (9.6 s), which Drake's replays at 1e-8 and 1e-12 end far apart on
    (tests/test_swingup.py), has G > 1e8: the open-loop budget rejects it."""
    plan = saved_plan("swingup_PAPAP")
    plant = plan.make_plant()
    g = _growth(plant, plan.x, plan.u, np.diff(plan.t))
    verdict = verify(plant, plan, accuracies=(1e-8,), feedback=False)
    assert g > 1e8 > OPEN_LOOP_GROWTH_MAX and not verdict.passed
    assert verdict.runs[1e-8].max_state_deviation > 1.0
