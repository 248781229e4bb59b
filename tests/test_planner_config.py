"""Planner settings: validation, YAML, presets, and the split into search and goal."""

import math
from dataclasses import fields

import pytest
from pydrake.common.yaml import yaml_load_typed

from tspfl_drake.planning import PRESETS, PlannerConfig, SearchConfig, SwingupGoal
from tspfl_drake.rear_up import RearUpConfig


def test_config_validation_and_yaml(tmp_path):
    with pytest.raises(ValueError, match="alpha"):
        PlannerConfig(alpha=1.5).validate()
    with pytest.raises(ValueError, match="preset"):
        PlannerConfig.preset("nope")
    f = tmp_path / "cfg.yaml"
    f.write_text("pattern: PAPAA\nseed: 3\ndt: 0.1\ndiversity_resolution: [0.1, 0.02, 1, 0.1]\n")
    cfg = yaml_load_typed(schema=PlannerConfig, filename=str(f), defaults=PlannerConfig())
    assert (cfg.pattern, cfg.seed, cfg.dt, cfg.n_values) == ("PAPAA", 3, 0.1, 11)
    assert cfg.diversity_resolution == [0.1, 0.02, 1.0, 0.1]
    assert PlannerConfig().leaves == 242 and len(PlannerConfig().actions()) == 121


@pytest.mark.parametrize(
    "field, value",
    [
        ("goal_angle_tol", math.inf),  # any angle would be the goal
        ("goal_distance_fraction", -5.0),  # any folded chain would be the goal
        ("goal_distance_fraction", math.nan),
        ("straight_weight", math.nan),  # a NaN metric finds nothing, silently
        ("angle_accel_max", math.inf),
        ("sigma_threshold", -1.0),
        ("dt", math.inf),
        ("max_nodes", -1),
        ("leaf_limit", -1),
        ("dedup_resolution", math.nan),
        ("seed", -1),
        # A typo, not a search: memory or time no run could have.
        ("n_values", 100_000),
        ("dt", 1e308),
        ("depth_limit", 10**9),
        ("substeps", 10**7),
        ("leaf_limit", 10**7),
    ],
)
def test_config_rejects_meaningless_values(field, value):
    with pytest.raises(ValueError, match=f"PlannerConfig.{field} is out of range"):
        PlannerConfig.preset("tuned", **{field: value}).validate()


def test_paper_preset_is_the_published_algorithm():
    """'paper' = Algorithms 1 + 2 as published: every improvement of this project is off."""
    cfg = PlannerConfig.preset("paper")
    assert cfg == PlannerConfig()  # the class defaults
    off = dict(
        dedup_resolution=0.0,
        refine_substeps=0,
        goal_substeps=0,
        leaf_substeps=0,
        height_weight=0.0,
        goal_rate_max=0.0,
        goal_lqr_cost_max=0.0,
        posture_kp=0.0,
        posture_kd=0.0,
        diversity_resolution=[],
        max_nodes=0,
        growth_max=0.0,
        torque_mode="hold",  # Algorithm 1, lines 6-8
    )
    assert {k: getattr(cfg, k) for k in off} == off
    # The paper's numbers (Sec. VI-B): N = 11, K = 2, B = K N^p, D = 65, dt = 0.15 s.
    assert (cfg.n_values, cfg.branching, cfg.leaves, cfg.depth_limit, cfg.dt) == (
        11,
        2,
        2 * 11**2,
        65,
        0.15,
    )
    assert {f.name for f in fields(cfg)} >= set(off)


def test_search_settings_and_swingup_goal_are_separate():
    """PlannerConfig is SearchConfig + SwingupGoal in one flat mapping; each part stands alone,
    and the rear-up's planner settings are a SearchConfig: no pattern, no swing-up goal."""
    search = {f.name for f in fields(SearchConfig)}
    goal = {f.name for f in fields(SwingupGoal)}
    assert not search & goal
    assert {f.name for f in fields(PlannerConfig)} == search | goal
    assert "pattern" in goal and "seed" in search and "goal_angle_tol" in goal
    cfg = PlannerConfig.preset("diverse", pattern="PAPAA", seed=7)
    assert cfg.search() == SearchConfig(**{k: getattr(cfg, k) for k in search})
    assert cfg.goal() == SwingupGoal(**{k: getattr(cfg, k) for k in goal})
    assert PlannerConfig(**vars(cfg.search()), **vars(cfg.goal())) == cfg
    planner = RearUpConfig().planner
    assert type(planner) is SearchConfig and not hasattr(planner, "pattern")
    with pytest.raises(ValueError, match="SwingupGoal.goal_angle_tol"):
        SwingupGoal(goal_angle_tol=math.inf).validate()
    with pytest.raises(ValueError, match="SearchConfig.dt"):
        SearchConfig(dt=-1.0).validate()


def test_every_preset_is_valid():
    for name in PRESETS:
        PlannerConfig.preset(name).validate()
