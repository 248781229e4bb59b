"""Algorithms 1 + 2 (tspfl_drake.planning.search): reproducibility, pruning, diagnostics and the
search's improvements beyond the paper, each checked on its mechanism."""

import math

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import (
    ChainProblem,
    KernelRollout,
    PlannerConfig,
    plan,
    plan_from_search,
    plan_swingup,
    plan_swingup_with_restarts,
    resimulate,
)
from tspfl_drake.planning.paths import _finite_rows, goal_between_nodes
from tspfl_drake.planning.search import _one_per_cell_first, _within_limits


@pytest.fixture(scope="module")
def plants():
    return {p: robots.make_pendulum_plant(p) for p in ("AAAAA", "PAAAA", "PAPAA")}


def test_same_seed_same_plan_bit_for_bit(plants):
    cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=0)
    first, used, _ = plan_swingup_with_restarts(plants["PAAAA"], cfg, 4)
    again = plan_swingup(plants["PAAAA"], used)
    assert first is not None
    for key in ("x", "u", "v", "durations"):
        assert np.array_equal(getattr(first, key), getattr(again, key)), key


def test_diversity_pruning_is_reproducible(plants):
    def run():
        cfg = PlannerConfig.preset("diverse", pattern="PAPAA", seed=4, depth_limit=12)
        with pytest.raises(NoPathFoundError) as e:
            plan_swingup(plants["PAPAA"], cfg)
        st = e.value.stats
        return st["nodes_simulated"], st["best_metric_cost"], st["leaves_per_depth"]

    assert run() == run()


def test_different_seed_prunes_differently(plants):
    def run(seed):
        cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=seed, depth_limit=8)
        with pytest.raises(NoPathFoundError) as e:
            plan_swingup(plants["PAAAA"], cfg)
        return e.value.stats

    a, b = run(0), run(1)
    assert (
        a["nodes_simulated"] != b["nodes_simulated"]
        or a["best_metric_cost"] != b["best_metric_cost"]
    )


def test_no_path_found_carries_diagnostics(plants):
    # A tenth of the torque: nothing but tiny commands is feasible, the depth limit is hit.
    cfg = PlannerConfig(pattern="PAAAA", depth_limit=6, torque_limit_scale=0.1)
    with pytest.raises(NoPathFoundError, match="depth limit 6") as e:
        plan_swingup(plants["PAAAA"], cfg)
    st = e.value.stats
    assert st["depth_reached"] == 6
    assert st["rejected_torque"] > 0 and st["nodes_simulated"] > 0
    assert math.isfinite(st["best_metric_cost"]) and st["min_angle_error"] > 2.5
    assert st["upright_distance_fraction"] == 0.0  # never inside the goal's angle window
    # No feasible action at all: every command needs more than 1 % of the torque limit.
    cfg = PlannerConfig(pattern="PAAAA", torque_limit_scale=0.01)
    actions = np.array([[5.0, 0.0], [-5.0, 0.0]])
    with pytest.raises(NoPathFoundError, match="exceeds the torque limits") as e:
        plan_swingup(plants["PAAAA"], cfg, actions=actions)
    assert e.value.stats["rejected_torque"] == 2 and e.value.stats["nodes_simulated"] == 0
    # A node budget stops the search with its own message.
    cfg = PlannerConfig(pattern="PAAAA", max_nodes=1000)
    with pytest.raises(NoPathFoundError, match="node budget 1000") as e:
        plan_swingup(plants["PAAAA"], cfg)
    assert e.value.stats["nodes_simulated"] > 1000


def test_diversity_pruning_puts_each_cells_best_first():

    order = np.array([4, 0, 3, 1, 2, 5])  # children, best score first
    cell = np.array([7, 7, 8, 7, 8, 9])  # cell of child 0..5
    # The best child of cell 8 is 4, of cell 7 is 0, of cell 9 is 5; then 3, 1, 2 in order.
    assert _one_per_cell_first(order, cell).tolist() == [4, 0, 5, 3, 1, 2]


def test_diversity_pruning_config_errors(plants):
    with pytest.raises(ValueError, match="diversity_resolution"):
        PlannerConfig(diversity_resolution=[0.1, 0.0, 0.1, 0.1]).validate()
    cfg = PlannerConfig.preset("diverse", pattern="PAAAA", diversity_resolution=[0.1, 0.1])
    with pytest.raises(ValueError, match="has 2 entries.*has 4"):
        plan_swingup(plants["PAAAA"], cfg)


class _FromState(ChainProblem):
    """The swing-up problem from a given state instead of hanging at rest."""

    def __init__(self, plant, config, x0):
        super().__init__(plant, config)
        self._x0 = np.asarray(x0, dtype=float)

    def start(self):
        return self._x0[: self.n].copy(), self._x0[self.n :].copy()


def test_the_interval_screen_keeps_every_child_whose_interval_enters_the_goal(saved_plan):
    """near_goal_interval screens the goal tests between nodes by a cubic Hermite of the COM
    angle and distance from both ends of each interval. Children of the saved PAPAP swing-up's
    upper knots under random torques, against a goal window widened to 0.3 rad and 0.8 of the
    straight chain (so that many intervals enter it): the tests between nodes find exactly the
    same hits among the screened children as among all near ones, and of the near children
    whose interval misses the window the screen passes at most a fifth."""
    saved = saved_plan("swingup_PAPAP")
    plant = saved.make_plant()
    cfg = PlannerConfig.preset(
        "papap", pattern="PAPAP", goal_angle_tol=0.3, goal_distance_fraction=0.8, substeps=5
    )
    problem = ChainProblem(plant, cfg)
    kernel = KernelRollout(plant, dt=cfg.dt, substeps=cfg.substeps).kernel
    n = kernel.n
    wrapped = (saved.y[:, 0] + math.pi) % (2 * math.pi) - math.pi  # the COM angle from up
    upper = saved.x[np.abs(wrapped) < 1.2]
    rng = np.random.default_rng(7)
    per = 1000
    q = np.repeat(upper[:, :n], per, axis=0)
    v = np.repeat(upper[:, n:], per, axis=0) + rng.normal(0.0, 1.0, (len(upper) * per, n))
    u = rng.uniform(-2.0, 2.0, (len(q), 2))
    qc, vc, ok = kernel.integrate(q, v, u, cfg.dt, cfg.substeps)
    keep = np.flatnonzero(ok)
    parents = dict(q=q[keep], v=v[keep])
    level = dict(
        parent=np.arange(len(keep)), action=np.zeros(len(keep), dtype=int), u=u[keep],
        q=qc[keep], v=vc[keep],
    )  # fmt: skip
    _, info = problem.assess(kernel, level["q"], level["v"])
    near = problem.near_goal(info)
    screened = problem.near_goal_interval(kernel, parents, level, info)
    assert not (screened & ~near).any()

    def hits(mask):
        return sorted(int(one["parent"][0]) for one, _ in
                      goal_between_nodes(kernel, problem, cfg, parents, level, mask))  # fmt: skip

    every = hits(near)
    print(f"{near.sum()} near children, {screened.sum()} screened in, {len(every)} hits")
    assert len(every) >= 30
    assert hits(screened) == every
    assert screened.sum() - len(every) <= (near.sum() - len(every)) / 5


def test_goal_between_nodes_catches_a_crossing_inside_one_step(plants):
    """A straight AAAAA chain 0.3 rad before upright, turning at 4 rad/s, with the one command
    ÿ = 0: one Δt = 0.15 s carries its COM from -0.3 rad to about +0.3 rad, across the
    ±0.1 rad goal window, so the goal test at the nodes misses it and only the test between
    nodes (goal_substeps) sees it. The plan it returns ends inside the window with a shortened
    last interval, and Drake's re-simulation of that interval reaches the goal."""
    plant = plants["AAAAA"]
    x0 = np.zeros(10)
    x0[0], x0[5] = math.pi - 0.3, 4.0
    actions = np.zeros((1, 2))
    cfg = PlannerConfig.preset("tuned", pattern="AAAAA", depth_limit=1)
    without = PlannerConfig.preset("tuned", pattern="AAAAA", depth_limit=1, goal_substeps=0)
    with pytest.raises(NoPathFoundError, match="depth limit 1") as e:
        plan(plant, _FromState(plant, without, x0), without, actions=actions)
    assert e.value.stats["min_angle_error"] > 0.1  # the child is past the window
    res = plan(plant, _FromState(plant, cfg, x0), cfg, actions=actions)
    assert len(res.u) == 1 and 0 < res.durations[0] < cfg.dt
    p = plan_from_search(plant, res, meta={})
    assert p.t_u[-1] == pytest.approx(res.durations[0])
    assert abs(p.y[-1, 0]) <= 0.1  # the knot at the hit is inside the window
    rs = resimulate(plant, p)
    assert rs.goal_reached and rs.max_state_deviation < 1e-6, rs.summary()


def test_leaf_reintegration_makes_the_tree_accurate(plants):
    """leaf_substeps: the kept leaves are re-integrated from their parents with 200 sub-steps,
    so a found path's states agree with an accurate re-integration of its torques from the
    start far better than the search integrator's (only the last, screened interval is
    coarse)."""
    dev = {}
    for ls in (0, 200):
        cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=0, leaf_substeps=ls)
        res, _, _ = plan_swingup_with_restarts(plants["PAAAA"], cfg, 4)
        dev[ls] = res.stats["refine_max_deviation"]
        if ls:
            assert res.stats["leaf_reintegration_dropped"] == 0
            assert 0 < res.stats["leaf_reintegration_max_change"] < 1e-4
    assert dev[200] < 1e-6 < dev[0], dev
    with pytest.raises(ValueError, match="leaf_substeps"):
        PlannerConfig(leaf_substeps=-1).validate()
    with pytest.raises(ValueError, match="leaf_substeps"):  # re-integrates held torques only
        PlannerConfig(leaf_substeps=50, torque_mode="pfl").validate()


def test_a_diverging_child_is_rejected_not_fatal(plants):
    """A rollout may return a child that diverged (NaN state, flagged invalid). The search
    rejects it and goes on: the kernel refuses NaN input, so nothing downstream (the goal test
    between nodes, the next piece) may be handed it."""
    plant = plants["AAAAA"]
    cfg = PlannerConfig.preset("tuned", pattern="AAAAA", seed=0)
    assert cfg.goal_substeps > 0  # the between-node goal test integrates pieces itself
    rollout = KernelRollout(
        plant, dt=cfg.dt, substeps=cfg.substeps, sigma_threshold=cfg.sigma_threshold
    )
    integrate = rollout.kernel.integrate
    blown = [0]

    def diverging(q, v, u, dt, substeps):
        qc, vc, ok = integrate(q, v, u, dt, substeps)
        # Every 7th row of the search's batches (hundreds of children) blows up; the found
        # path's checks are spared (its 1-row re-integration and its growth's few rows).
        if len(qc) > 64:
            qc[3::7], vc[3::7], ok[3::7] = np.nan, np.inf, False
            blown[0] += len(qc[3::7])
        return qc, vc, ok

    rollout.kernel.integrate = diverging
    res, used, _ = plan_swingup_with_restarts(plant, cfg, 4, progress_for=None)
    assert used.seed == 0  # the diverging rollout is only used below, with this seed
    res = plan_swingup(plant, used, rollout=rollout)
    assert blown[0] > 1000 and np.all(np.isfinite(res.x))
    assert resimulate(plant, plan_from_search(plant, res, meta={})).passed


def test_goal_paths_refined_together_are_refined_as_alone(plants):
    """The tree refines a depth's goal hits in chunks (paths.first_robust): each path gets the
    states, verdict and deviation it gets alone, and the first kept path and the rejection
    counts are those of judging the paths one by one."""
    from dataclasses import replace

    from tspfl_drake.dynamics import PlanarChainKernel
    from tspfl_drake.planning.paths import first_robust, refine, refine_all
    from tspfl_drake.planning.problem import SearchResult

    plant = plants["PAAAA"]
    cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=0)
    found = plan_swingup(plant, cfg)
    kernel = PlanarChainKernel.from_plant(plant)
    problem = ChainProblem(plant, cfg)
    rng = np.random.default_rng(0)
    paths = []
    for k in range(9):  # the plan and torque-perturbed copies: some miss the goal
        u = np.clip(found.u + (k > 0) * 0.05 * k * rng.standard_normal(found.u.shape), -2, 2)
        durations = found.durations.copy()
        durations[-1] *= 1.0 - 0.05 * (k % 3)  # shortened last intervals, as between nodes
        paths.append(
            SearchResult(
                success=True, x=found.x, u=u, v=found.v, dt=cfg.dt, stats={}, durations=durations
            )
        )
    together = refine_all(kernel, problem, paths, cfg)
    alone = [refine(kernel, problem, p, cfg) for p in paths]
    assert [a is None for a in alone] == [t is None for t in together]
    assert 0 < sum(a is None for a in alone) < len(paths)
    for a, t in zip(alone, together):
        if a is not None:
            np.testing.assert_array_equal(a.x, t.x)
            assert a.stats["refine_max_deviation"] == t.stats["refine_max_deviation"]
    for growth_max in (0.0, 1e3, 1e9):
        c = replace(cfg, growth_max=growth_max)
        stats_together, stats_alone = {}, {}
        kept = first_robust(kernel, problem, paths[1:] + paths[:1], c, stats_together)
        serial = None
        for p in paths[1:] + paths[:1]:
            serial = first_robust(kernel, problem, [p], c, stats_alone)
            if serial is not None:
                break
        assert stats_together == stats_alone
        assert (kept is None) == (serial is None)
        if kept is not None:
            np.testing.assert_array_equal(kept.u, serial.u)
            np.testing.assert_array_equal(kept.x, serial.x)


@pytest.mark.parametrize("nu", [1, 2, 4])
def test_the_column_at_a_time_tests_are_numpys(nu):
    """The expansion's torque test and the diverged-row test run one column at a time; they
    answer what np.all over the last axis answers, NaN and inf included."""
    rng = np.random.default_rng(nu)
    tau = rng.uniform(-3, 3, (40, 9, nu))
    tau[rng.random(tau.shape) < 0.05] = np.nan
    tau[0, 0, 0] = np.inf
    limits = rng.uniform(1, 2, nu)
    assert np.array_equal(_within_limits(tau, limits), np.all(np.abs(tau) < limits, axis=2))
    x = rng.normal(size=(60, nu + 3))
    x[rng.random(x.shape) < 0.03] = np.nan
    x[1, -1], x[2, 0] = np.inf, -np.inf
    assert np.array_equal(_finite_rows(x), np.isfinite(x).all(axis=1))
