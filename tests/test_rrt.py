"""The task-space RRT (tspfl_drake.planning.rrt): reproducible for a seed on any thread count, its
plans pass Drake's re-simulation within the limits, its reachable sets predict the simulated
children, its settings are checked, and the tree (Algorithm 1 + 2) is untouched by it."""

import math

import numba
import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import (
    ChainProblem,
    KernelRollout,
    PlannerConfig,
    PlanningProblem,
    plan,
    plan_from_search,
    plan_swingup,
    resimulate,
    swingup_meta,
)
from tspfl_drake.planning.rrt import _Grower
from tspfl_drake.planning.rrt_space import k_nearest, task_box


@pytest.fixture(scope="module")
def plant():
    return robots.make_pendulum_plant("PAAAA")


@pytest.fixture(scope="module")
def found(plant):
    """The rrt preset's PAAAA plan of seed 0 (planned once for the module)."""
    cfg = PlannerConfig.preset("rrt", pattern="PAAAA", seed=0)
    return cfg, plan_swingup(plant, cfg)


@pytest.mark.slow  # an RRT search (~17 s) and its repeat on 1 and 2 threads
def test_same_seed_same_plan_on_any_thread_count(plant, found):
    cfg, first = found
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        again = plan_swingup(plant, cfg)
    finally:
        numba.set_num_threads(threads)
    for key in ("x", "u", "v", "durations"):
        assert np.array_equal(getattr(first, key), getattr(again, key)), key
    same = {k: v for k, v in first.stats.items() if k != "wall_s"}
    assert same == {k: v for k, v in again.stats.items() if k != "wall_s"}


@pytest.mark.slow  # shares the search above
def test_a_found_plan_passes_drakes_resimulation_within_the_limits(plant, found):
    cfg, res = found
    limits = np.asarray(plant.GetEffortUpperLimits())
    assert np.all(np.abs(res.u) < limits)  # every step's torque, as the search tested it
    assert res.stats["depth_reached"] == len(res.u) <= cfg.depth_limit
    assert res.stats["nodes_simulated"] >= res.stats["tree_nodes"] - 1
    p = plan_from_search(plant, res, meta=swingup_meta(cfg, res))
    assert p.meta["planner"]["algorithm"] == "rrt"
    for accuracy in (1e-8, 1e-12):
        rs = resimulate(plant, p, accuracy=accuracy)
        assert rs.passed and rs.torque_within_limits and rs.joint_limits_ok, rs.summary()


def test_a_different_seed_grows_another_tree(plant):
    def stats(seed):
        cfg = PlannerConfig.preset("rrt", pattern="PAAAA", seed=seed, rrt_max_tree=300)
        with pytest.raises(NoPathFoundError, match="the tree is full") as e:
            plan_swingup(plant, cfg)
        return e.value.stats

    a, b = stats(0), stats(1)
    assert (a["nodes_simulated"], a["best_metric_cost"]) != (
        b["nodes_simulated"],
        b["best_metric_cost"],
    )
    # The failure carries the tree's diagnostics.
    for key in ("nodes_simulated", "rejected_torque", "rejected_joint_limit", "wall_s"):
        assert key in a
    assert a["tree_nodes"] >= 300 and a["iterations"] > 0 and a["depth_reached"] > 0
    assert math.isfinite(a["best_metric_cost"]) and a["min_angle_error"] < math.pi


def test_node_budget_stops_the_rrt(plant):
    cfg = PlannerConfig.preset("rrt", pattern="PAAAA", max_nodes=200)
    with pytest.raises(NoPathFoundError, match="node budget 200") as e:
        plan_swingup(plant, cfg)
    assert e.value.stats["nodes_simulated"] > 200


def _reach_error(plant, reach, **overrides):
    """Max over the open actions of 4 random PAAAA nodes, per task-state coordinate, of the
    reachable set's error against the simulated children, and of how far the children move."""
    cfg = PlannerConfig.preset("rrt", pattern="PAAAA", rrt_reach=reach, **overrides)
    rollout = KernelRollout(plant, dt=cfg.dt, substeps=cfg.substeps, sigma_threshold=0.003)
    problem = ChainProblem(plant, cfg)
    box = task_box(problem, rollout.kernel, cfg)
    V = cfg.actions()
    stats = dict(nodes_simulated=0, rejected_torque=0, rejected_joint_limit=0)
    limits = rollout.effort_limits * cfg.torque_limit_scale
    grow = _Grower(rollout, rollout.kernel, problem, cfg, V, np.abs(V).max(0), limits, box, stats)
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.5, 0.5, (4, 5))
    q[:, 0] += math.pi / 2
    v = rng.uniform(-1, 1, (4, 5))
    nodes = grow.add(q, v, np.full(4, -1), np.full(4, -1), np.zeros((4, 4)))
    reach_ts = grow.reach(nodes)  # (4, A, 4)
    tau = rollout.torques(q, v, V)[0]
    qc, vc, _ = rollout.step(np.repeat(q, len(V), 0), np.repeat(v, len(V), 0), tau.reshape(-1, 4))
    child = problem.task_state(rollout.kernel, qc, vc).reshape(4, len(V), 4)
    ok = grow.tree["open"][nodes]
    assert ok.sum() > 20
    err = np.abs(box.diff(reach_ts, child))[ok]
    moved = np.abs(box.diff(child, grow.tree["ts"][nodes][:, None]))[ok]
    return err.max(axis=0), moved.max(axis=0)


def test_simulated_reachable_set_is_the_simulated_children(plant):
    assert PlannerConfig().rrt_reach == "simulated"  # the default
    err, _ = _reach_error(plant, "simulated")
    assert err.max() < 1e-12


def test_predicted_reachable_set_is_a_taylor_step_of_the_children(plant):
    """The predicted set is the second-order Taylor step of every action, so its error is the
    step's truncation: at the preset's dt = 0.15 s up to ~30 % of the children's move (measured
    [0.056, 0.14, 0.24, 0.28] per coordinate: angle, distance, their rates; the bound is that
    with margin, the reason "simulated" is the default), and an error O(dt³) against a move
    O(dt): at dt = 0.05 s it is ~1 % (measured [0.003, 0.004, 0.012, 0.012])."""
    err, moved = _reach_error(plant, "predicted")
    assert np.all(err < 0.35 * moved), (err, moved)
    assert np.any(err > 0.15 * moved), (err, moved)  # a poor prediction at this dt, as stated
    err, moved = _reach_error(plant, "predicted", dt=0.05)
    assert np.all(err < 0.03 * moved), (err, moved)


def test_nearest_nodes_by_the_wrapped_weighted_metric():
    ts = np.array([[3.1, 0.0], [-3.1, 0.0], [0.0, 0.0], [2.0, 1.0], [-3.1, 0.0]])
    live = np.array([True, True, True, True, False])
    w, periodic = np.array([1.0, 2.0]), np.array([True, False])
    # -3.13 is 0.03 from -3.1 and, wrapped, 0.05 from 3.1; node 4 is dead.
    out = k_nearest(np.array([[-3.13, 0.0]]), ts, live, w, periodic, 3)
    assert out.tolist() == [[1, 0, 3]]
    # A tie goes to the older node; fewer live nodes than asked for leaves -1.
    out = k_nearest(np.array([[0.0, 0.0]]), np.zeros((3, 2)), np.array([True] * 3), w, periodic, 4)
    assert out.tolist() == [[0, 1, 2, -1]]


@pytest.mark.parametrize(
    "field, value",
    [
        ("algorithm", "rrt-connect"),
        ("rrt_batch", 0),
        ("rrt_goal_bias", 1.5),
        ("rrt_goal_bias", math.nan),
        ("rrt_reach", "exact"),
        ("rrt_candidates", 0),
        ("rrt_extend_steps", 0),
        ("rrt_max_tree", 1),
        ("rrt_weights", [1.0, -1.0, 1.0, 1.0]),
        ("rrt_sample_high", [0.0, 0.0]),  # no rrt_sample_low of that length
        ("rrt_goal_high", [math.inf] * 4),
    ],
)
def test_bad_rrt_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"PlannerConfig.{field} is out of range"):
        PlannerConfig.preset("rrt", **{field: value}).validate()


def test_rrt_setting_errors_that_need_the_problem(plant):
    with pytest.raises(ValueError, match="PlannerConfig.torque_mode"):
        PlannerConfig.preset("rrt", torque_mode="pfl").validate()
    cfg = PlannerConfig.preset("rrt", pattern="PAAAA", rrt_weights=[1.0, 1.0])
    with pytest.raises(ValueError, match="rrt_weights has 2 entries.*has 4"):
        plan_swingup(plant, cfg)
    cfg = PlannerConfig.preset(
        "rrt", pattern="PAAAA", rrt_goal_low=[0.0] * 3, rrt_goal_high=[1.0] * 3
    )
    with pytest.raises(ValueError, match="rrt_goal_low has 3 entries"):
        plan_swingup(plant, cfg)

    class NoTaskState(ChainProblem):
        def task_state(self, kernel, q, v):
            return PlanningProblem.task_state(self, kernel, q, v)

    cfg = PlannerConfig.preset("rrt", pattern="PAAAA")
    with pytest.raises(ValueError, match="defines no task_state"):
        plan(plant, NoTaskState(plant, cfg), cfg)


def test_the_tree_ignores_the_rrt_settings(plant):
    """algorithm "tree" is Algorithm 1 + 2 as before: the rrt_* fields change nothing."""
    base = PlannerConfig.preset("tuned", pattern="PAAAA", seed=3, depth_limit=6)
    odd = PlannerConfig.preset(
        "tuned",
        pattern="PAAAA",
        seed=3,
        depth_limit=6,
        algorithm="tree",
        rrt_batch=7,
        rrt_goal_bias=0.9,
        rrt_reach="none",
        rrt_weights=[1.0, 2.0, 3.0, 4.0],
    )
    assert PlannerConfig().algorithm == "tree"
    outcomes = []
    for cfg in (base, odd):
        with pytest.raises(NoPathFoundError, match="depth limit 6") as e:
            plan_swingup(plant, cfg)
        st = e.value.stats
        outcomes.append((st["nodes_simulated"], st["best_metric_cost"], st["leaves_per_depth"]))
    assert outcomes[0] == outcomes[1]
    assert "iterations" not in e.value.stats  # the tree's statistics, not the RRT's
