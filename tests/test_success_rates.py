"""Success over a window of seeds, against a floor (slow: the planner's statistics, not one
seed's luck). Each plan counted must pass Drake's re-simulation at 1e-8, 1e-10 and 1e-12
(verify: stabilized by the plan's own gains). The measured rates are on
docs/results.md (benchmarks/bench_planner.py); the floors here are what must not regress."""

import pytest

from tspfl_drake import robots
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import (
    PlannerConfig,
    default_portfolio,
    plan_from_search,
    plan_swingup,
    swingup_meta,
    verify,
)

pytestmark = pytest.mark.slow

#: (preset, pattern, torque limit N m or None for the paper's, seeds, floor of verified plans)
WINDOWS = [
    ("tuned", "AAAAA", None, range(10), 9),
    ("tuned", "PAAAA", None, range(10), 7),
    ("diverse", "PAPAA", None, range(10), 9),
    ("papap", "PAPAP", None, range(10), 2),
    ("long", "PAAAAAA", 2 * (7 / 5) ** 2, range(5), 4),
]


def verified(preset, pattern, torque_limit, seeds, configs=None) -> list[int]:
    """The seeds whose plan (the preset's, or ``configs(seed)``'s) Drake verifies."""
    spec = robots.paper_pendulum(pattern, torque_limit)
    plant = robots.make_pendulum_plant(spec)
    good = []
    for seed in seeds:
        if configs is None:
            cfg = PlannerConfig.preset(preset, pattern=pattern, seed=seed)
        else:
            cfg = configs(seed)
        try:
            result = plan_swingup(plant, cfg)
        except NoPathFoundError:
            continue
        plan = plan_from_search(plant, result, meta=swingup_meta(cfg, result, spec))
        if verify(plant, plan).passed:
            good.append(seed)
    return good


@pytest.mark.parametrize(
    "preset, pattern, torque_limit, seeds, floor", WINDOWS, ids=lambda x: str(x)
)
def test_verified_swingups_over_a_window_of_seeds(preset, pattern, torque_limit, seeds, floor):
    good = verified(preset, pattern, torque_limit, seeds)
    assert len(good) >= floor, f"{preset} {pattern}: verified for seeds {good}"


def test_the_default_strategys_first_papap_attempt_verifies_for_most_seeds():
    """The default strategy's PAPAP config (the papap preset searched to depth 110, its leaves
    re-integrated with 25 sub-steps) gives a plan Drake verifies at the first attempt for every
    one of seeds 0-4 (bench_default: 10 of 0-9)."""
    good = verified(
        "papap", "PAPAP", None, range(5), lambda s: default_portfolio("PAPAP", s, attempts=1)[0]
    )
    assert len(good) >= 4, f"verified for seeds {good}"


def test_diversity_pruning_beats_the_tuned_tree_on_papaa():
    """Without the task-state cells the kept leaves soon descend from one early node; with them
    (and the wider, re-integrated tree) PAPAA succeeds on more seeds of the same window."""
    seeds = range(10)
    assert len(verified("diverse", "PAPAA", None, seeds)) > len(
        verified("tuned", "PAPAA", None, seeds)
    )
