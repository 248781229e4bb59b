"""Success over a window of seeds, against a floor (slow: the planner's statistics, not one
seed's luck). Each plan counted must pass Drake's re-simulation. The measured rates are on
docs/results.md (benchmarks/bench_planner.py); the floors here are what must not regress."""

import pytest

from tspfl_drake import robots
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import PlannerConfig, plan_from_search, plan_swingup, resimulate

pytestmark = pytest.mark.slow

#: (preset, pattern, torque limit N m or None for the paper's, seeds, floor of verified plans)
WINDOWS = [
    ("tuned", "AAAAA", None, range(10), 9),
    ("tuned", "PAAAA", None, range(10), 7),
    ("diverse", "PAPAA", None, range(10), 9),
    ("papap", "PAPAP", None, range(10), 2),
    ("long", "PAAAAAA", 2 * (7 / 5) ** 2, range(5), 4),
]


def verified(preset, pattern, torque_limit, seeds) -> list[int]:
    plant = robots.make_pendulum_plant(robots.paper_pendulum(pattern, torque_limit))
    good = []
    for seed in seeds:
        cfg = PlannerConfig.preset(preset, pattern=pattern, seed=seed)
        try:
            result = plan_swingup(plant, cfg)
        except NoPathFoundError:
            continue
        if resimulate(plant, plan_from_search(plant, result, meta={})).passed:
            good.append(seed)
    return good


@pytest.mark.parametrize(
    "preset, pattern, torque_limit, seeds, floor", WINDOWS, ids=lambda x: str(x)
)
def test_verified_swingups_over_a_window_of_seeds(preset, pattern, torque_limit, seeds, floor):
    good = verified(preset, pattern, torque_limit, seeds)
    assert len(good) >= floor, f"{preset} {pattern}: verified for seeds {good}"


def test_diversity_pruning_beats_the_tuned_tree_on_papaa():
    """Without the task-state cells the kept leaves soon descend from one early node; with them
    (and the wider, re-integrated tree) PAPAA succeeds on more seeds of the same window."""
    seeds = range(10)
    assert len(verified("diverse", "PAPAA", None, seeds)) > len(
        verified("tuned", "PAPAA", None, seeds)
    )
