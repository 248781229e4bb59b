"""Planner (Algorithms 1 + 2), rollouts, the plan file and Drake's verdict on plans."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.errors import NoPathFoundError, PlanFileError
from tspfl_drake.planning import (
    FORMAT_VERSION,
    KernelRollout,
    Plan,
    PlannerConfig,
    PlantRollout,
    plan_from_search,
    plan_swingup,
    resimulate,
)


@pytest.fixture(scope="module")
def plants():
    return {p: robots.make_pendulum_plant(p) for p in ("AAAAA", "PAAAA", "PAPAA", "PAPAP")}


@pytest.mark.parametrize("pattern", ["PAAAA", "PAPAA"])
def test_kernel_rollout_equals_plant_rollout(plants, pattern):
    plant = plants[pattern]
    fast = KernelRollout(plant, dt=0.15, substeps=5)
    ref = PlantRollout(plant, dt=0.15, substeps=5)
    rng = np.random.default_rng(7)
    n = plant.num_positions()
    q = rng.uniform(-1.0, 1.0, (4, n))
    v = rng.uniform(-1.0, 1.0, (4, n))
    V = PlannerConfig().actions()[::17]
    tau_f, sig_f = fast.torques(q, v, V)
    tau_r, sig_r = ref.torques(q, v, V)
    assert np.allclose(tau_f, tau_r, rtol=1e-9, atol=1e-9)
    assert np.allclose(sig_f, sig_r, rtol=1e-9, atol=1e-12)
    u = np.clip(tau_r[:, 3], -2.0, 2.0)
    for a, b in zip(fast.step(q, v, u), ref.step(q, v, u)):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9)
    Vsel = V[:4] * 0.1
    for a, b in zip(fast.step_pfl(q, v, Vsel), ref.step_pfl(q, v, Vsel)):
        assert np.allclose(a, b, rtol=1e-8, atol=1e-9)


TUNED_SEEDS = {"AAAAA": 0, "PAAAA": 0, "PAPAA": 0}


@pytest.fixture(scope="module")
def found(plants):
    out = {}
    for pattern, seed in TUNED_SEEDS.items():
        cfg = PlannerConfig.preset("tuned", pattern=pattern, seed=seed)
        out[pattern] = (cfg, plan_swingup(plants[pattern], cfg))
    return out


@pytest.mark.parametrize("pattern", list(TUNED_SEEDS))
def test_swingup_found_and_verified_by_drake(plants, found, pattern, tmp_path):
    plant = plants[pattern]
    cfg, result = found[pattern]
    assert result.success
    plan = plan_from_search(plant, result, meta={"seed": cfg.seed})
    rs = resimulate(plant, plan)
    # Drake's Simulator is the judge: torques within 2 N m, joint limits kept, goal reached.
    assert rs.torque_within_limits and rs.max_abs_torque <= 2.0
    assert rs.joint_limits_ok and rs.max_joint_excursion <= robots.PAPER_JOINT_LIMIT
    assert rs.goal_reached, rs.summary()
    assert rs.final_com_angle_error <= 0.1
    assert rs.final_com_distance >= 0.9 * 0.5
    assert rs.passed
    # The planner's RK4 rollout agrees with Drake's error-controlled integration.
    assert rs.max_state_deviation < 1e-3, rs.max_state_deviation
    # ... and a saved plan reloads to the same arrays.
    back = Plan.load(plan.save(tmp_path / "plan.npz"))
    for key in ("t_u", "u", "t", "x", "y", "v"):
        assert np.array_equal(getattr(back, key), getattr(plan, key))


def test_same_seed_same_plan_bit_for_bit(plants, found):
    cfg, first = found["PAAAA"]
    again = plan_swingup(plants["PAAAA"], cfg)
    assert np.array_equal(first.x, again.x) and np.array_equal(first.u, again.u)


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


def test_angle_only_goal_is_gamed_by_folding(plants):
    """PROBLEM.md's known fact: without the distance test the goal is 'reached' by folding."""
    cfg = PlannerConfig.preset("tuned", pattern="PAAAA", goal_distance_fraction=0.0)
    res = plan_swingup(plants["PAAAA"], cfg)
    plan = plan_from_search(plants["PAAAA"], res, meta={})
    assert plan.y[-1, 1] < 0.45  # COM pulled in, well short of the 0.45 m the real goal needs


def test_config_validation_and_yaml(tmp_path):
    from pydrake.common.yaml import yaml_load_typed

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


# ---------------------------------------------------------------------------------------------
# Plan file: validation, corruption, atomic writes.


def _small_plan() -> Plan:
    rng = np.random.default_rng(0)
    t = np.arange(4) * 0.15
    return Plan(
        pattern="PAAAA",
        t_u=t.copy(),
        u=rng.uniform(-1, 1, (3, 4)),
        t=t,
        x=rng.uniform(-1, 1, (4, 10)),
        y=rng.uniform(-1, 1, (4, 2)),
        v=rng.uniform(-1, 1, (3, 2)),
        meta={"format_version": FORMAT_VERSION, "seed": 0},
    )


def test_plan_roundtrip_and_meta(tmp_path):
    p = _small_plan().save(tmp_path / "p.npz")
    back = Plan.load(p)
    assert back.meta["seed"] == 0 and back.pattern == "PAAAA"
    assert np.array_equal(back.u, _small_plan().u)


def test_plan_carries_its_pendulum(tmp_path):
    """swingup_meta records the pendulum; Plan.pendulum_spec reads it back after a save, falls
    back to the paper's pendulum without one, and rejects a problem for another pattern."""
    from tspfl_drake.planning import SearchResult, swingup_meta

    spec = robots.PendulumSpec(
        pattern="PAAAA",
        masses=(0.2, 0.3, 0.2, 0.3, 0.1),
        lengths=(0.2, 0.25, 0.2, 0.15, 0.2),
        inertias=(0.05, 0.04, 0.03, 0.02, 0.01),
        com_fractions=(0.5, 0.4, 0.6, 0.5, 0.7),
        torque_limit=3.5,
        joint_limit=1.2,
        name="custom",
    )
    cfg = PlannerConfig.preset("tuned")
    result = SearchResult(True, np.zeros((2, 10)), np.zeros((1, 4)), np.zeros((1, 2)), 0.15)
    plan = _small_plan()
    plan.meta.update(swingup_meta(cfg, result, spec))
    back = Plan.load(plan.save(tmp_path / "p.npz")).pendulum_spec()
    assert back == spec  # every per-link tuple, both limits and the name
    # Judging it on another plant is refused, not reported as saturation.
    from tspfl_drake.errors import PlanModelMismatchError

    with pytest.raises(PlanModelMismatchError, match="made for a 3.5 N m pendulum"):
        resimulate(robots.make_pendulum_plant("PAAAA"), plan)
    assert _small_plan().pendulum_spec() == robots.paper_pendulum("PAAAA")
    with pytest.raises(ValueError, match="spec is for PAPAA"):
        swingup_meta(cfg, result, robots.paper_pendulum("PAPAA"))
    plan.meta["problem"]["pattern"] = "PAPAA"
    with pytest.raises(PlanFileError, match="problem is for 'PAPAA'"):
        plan.pendulum_spec()
    plan.meta["problem"].update(pattern="PAAAA", torque_limit=-1.0)
    with pytest.raises(PlanFileError, match="bad problem parameters"):
        plan.pendulum_spec()
    plan.meta["problem"] = {"torque_limit": 8.0}  # a partial problem is not the paper's
    with pytest.raises(PlanFileError, match="lacks"):
        plan.pendulum_spec()


def test_too_weak_a_chain_is_told_why():
    """10 links at the paper's 2 N m cannot start the swing (PROBLEM.md); the error says so and
    names the equal-authority limit instead of only "no path found"."""
    plant = robots.make_pendulum_plant("P" + "A" * 9)
    with pytest.raises(NoPathFoundError, match="never left the hanging rest") as e:
        plan_swingup(plant, PlannerConfig.preset("tuned", pattern="P" + "A" * 9))
    assert "8 N m" in str(e.value) and "--torque-limit" in str(e.value)
    assert e.value.stats["rejected_torque"] > 5 * e.value.stats["nodes_simulated"]


def test_ten_link_swingup_with_scaled_torque_verified_by_drake(tmp_path):
    """P + 9A: the paper's search is claimed invariant to the number of links. With the torque
    limit scaled to equal authority, 2 (10/5)² = 8 N m, the "long" preset finds a swing-up that
    Drake's re-simulation of the 10-link plant passes; it needs more than the paper's 2 N m,
    and the plan records the limit it was made for."""
    from tspfl_drake.cli import main

    pattern = "P" + "A" * 9
    argv = ["swingup", pattern, "--preset", "long", "--torque-limit", "8", "--seed", "1"]
    assert main(argv + ["--out", str(tmp_path), "--no-progress"]) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["torque_limit"] == 8.0 and rep["resim"]["passed"]
    assert 2.0 < rep["resim"]["max_abs_torque"] <= 8.0
    assert rep["resim"]["final_com_angle_error"] <= 0.1
    assert rep["resim"]["max_joint_excursion"] <= robots.PAPER_JOINT_LIMIT
    plan = Plan.load(tmp_path / "plan.npz")
    assert plan.pendulum_spec().torque_limit == 8.0 and plan.pattern == pattern
    for bad in ("-1", "inf", "nan"):
        assert main(argv + ["--torque-limit", bad, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_corrupt_or_mismatched_plan_files_raise(tmp_path):
    good = _small_plan().save(tmp_path / "good.npz")
    data = good.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(PlanFileError, match="not a readable plan file"):
        Plan.load(tmp_path / "trunc.npz")
    (tmp_path / "junk.npz").write_text("hello")
    with pytest.raises(PlanFileError):
        Plan.load(tmp_path / "junk.npz")
    with pytest.raises(PlanFileError, match="no such plan file"):
        Plan.load(tmp_path / "missing.npz")
    plan = _small_plan()
    np.savez(tmp_path / "nokey.npz", pattern=plan.pattern, u=plan.u)
    with pytest.raises(PlanFileError, match="missing keys"):
        Plan.load(tmp_path / "nokey.npz")
    bad = _small_plan()
    bad.meta["format_version"] = 99
    with pytest.raises(PlanFileError, match="format version 99"):
        bad.save(tmp_path / "v99.npz")
    bad = _small_plan()
    bad.u = bad.u[:, :3]
    with pytest.raises(PlanFileError, match="'u' has shape"):
        bad.save(tmp_path / "shape.npz")
    arrays = dict(np.load(good))
    arrays["meta"] = np.array("{not json")
    np.savez(tmp_path / "meta.npz", **arrays)
    with pytest.raises(PlanFileError, match="'meta' is not valid JSON"):
        Plan.load(tmp_path / "meta.npz")


def test_plan_save_is_atomic(tmp_path, monkeypatch):
    path = _small_plan().save(tmp_path / "plan.npz")
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise KeyboardInterrupt  # an interrupt in the middle of writing

    monkeypatch.setattr(np, "savez", boom)
    other = _small_plan()
    other.u = other.u + 1.0
    with pytest.raises(KeyboardInterrupt):
        other.save(path)
    assert path.read_bytes() == before  # the old plan is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.npz"]  # no temp file left


def test_written_files_get_plain_permissions(tmp_path):
    """Atomic writes go through a private temporary file; the result is readable as a plain
    write's would be (0666 less the umask), and an existing file keeps its mode."""
    import os

    from tspfl_drake.files import _umask, write_json

    old = os.umask(0o022)
    try:
        path = _small_plan().save(tmp_path / "plan.npz")
        assert path.stat().st_mode & 0o777 == 0o644
        os.chmod(path, 0o640)
        _small_plan().save(path)
        assert path.stat().st_mode & 0o777 == 0o640
        os.umask(0o077)
        assert write_json(tmp_path / "r.json", {}).stat().st_mode & 0o777 == 0o600
        assert _umask() == 0o077
        assert os.umask(0o077) == 0o077  # reading the mask left it as it was
    finally:
        os.umask(old)


def test_cli_swingup_writes_plan_report_and_figure(tmp_path):
    from tspfl_drake.cli import main

    rc = main(["swingup", "PAAAA", "--out", str(tmp_path), "--seed", "0", "--no-progress"])
    assert rc == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    for key in (
        "pattern",
        "seed",
        "success",
        "nodes_simulated",
        "wall_s",
        "duration_s",
        "max_abs_torque",
        "final_com_angle_error",
        "resim",
    ):
        assert key in rep
    for key in ("passed", "max_abs_torque", "max_joint_excursion", "final_com_angle_error"):
        assert key in rep["resim"]
    assert rep["success"] and rep["resim"]["passed"]
    assert rep["max_abs_torque"] <= 2.0 and rep["final_com_angle_error"] <= 0.1
    plan = Plan.load(tmp_path / "plan.npz")
    assert plan.meta["seed"] == rep["seed"] and plan.meta["planner"]["pattern"] == "PAAAA"
    assert (tmp_path / "com.png").stat().st_size > 10_000


def test_goal_between_nodes_shortens_the_last_interval(plants):
    """The tuned preset's sub-node goal test: PAAAA seed 9 only succeeds through it, and the
    shortened final interval still replays to the goal in Drake."""
    plant = plants["PAAAA"]
    with pytest.raises(NoPathFoundError):
        plan_swingup(plant, PlannerConfig.preset("tuned", seed=9, goal_substeps=0))
    res = plan_swingup(plant, PlannerConfig.preset("tuned", seed=9))
    assert res.durations[-1] < res.dt and np.allclose(res.durations[:-1], res.dt)
    plan = plan_from_search(plant, res, meta={})
    assert plan.t_u[-1] == pytest.approx(np.sum(res.durations))
    rs = resimulate(plant, plan)
    assert rs.passed and rs.max_state_deviation < 1e-6


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("pattern: PAAAA\nbogus_key: 3\n", "bogus_key"),
        ("seed: notanumber\n", "field 'seed' must be int"),
        ("alpha: 3.0\n", "alpha is out of range"),
        ("pattern: PAXAA\n", "'X'"),
    ],
)
def test_bad_planner_config_file_names_the_field_and_file(tmp_path, capsys, text, fragment):
    from tspfl_drake.cli import main

    cfg = tmp_path / "planner.yaml"
    cfg.write_text(text)
    rc = main(["swingup", "--config", str(cfg), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert fragment in err and str(cfg) in err
    assert not (tmp_path / "out" / "plan.npz").exists()


def test_metric_energy_and_com_match_the_plant(plants):
    from tspfl_drake.planning.swingup import _energy_and_com
    from tspfl_drake.task_space import ComAngleLength

    plant = plants["PAPAA"]
    kern = KernelRollout(plant, dt=0.15, substeps=1).kernel
    rng = np.random.default_rng(11)
    q, v = rng.uniform(-2, 2, (6, 5)), rng.uniform(-2, 2, (6, 5))
    energy, angle, r = _energy_and_com(kern, q, v)
    ctx = plant.CreateDefaultContext()
    task = ComAngleLength(plant)
    for i in range(6):
        plant.SetPositionsAndVelocities(ctx, np.concatenate([q[i], v[i]]))
        e = plant.CalcKineticEnergy(ctx) + plant.CalcPotentialEnergy(ctx)
        y = task.EvalY(plant, ctx)
        assert energy[i] == pytest.approx(e, abs=1e-12)
        assert angle[i] == pytest.approx((y[0] + np.pi) % (2 * np.pi) - np.pi, abs=1e-12)
        assert r[i] == pytest.approx(y[1], abs=1e-12)


def test_cli_pattern_and_seed_come_from_the_config_unless_given(tmp_path):
    from tspfl_drake.cli import main

    cfg = tmp_path / "planner.yaml"
    cfg.write_text("pattern: AAAAA\nseed: 2\n")
    assert (
        main(["swingup", "--config", str(cfg), "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    )
    rep = json.loads((tmp_path / "a" / "report.json").read_text())
    assert (rep["pattern"], rep["seed"]) == ("AAAAA", 2)
    assert (
        main(
            [
                "swingup",
                "PAAAA",
                "--seed",
                "1",
                "--config",
                str(cfg),
                "--out",
                str(tmp_path / "b"),
                "--no-progress",
            ]
        )
        == 0
    )
    rep = json.loads((tmp_path / "b" / "report.json").read_text())
    assert (rep["pattern"], rep["seed"]) == ("PAAAA", 1)


def test_planner_posture_task_acts_in_the_null_space_only():
    """posture_kp/kd (Theorem 2's redundancy task in the planner): a PAAAA plan is still found
    and verified in Drake, its torques differ from the minimum-norm plan's, and at the knots
    the plant's COM accelerations under the held torque are the commanded ones."""
    import numpy as np

    from tspfl_drake import robots
    from tspfl_drake.planning import PlannerConfig, plan_from_search, plan_swingup, resimulate
    from tspfl_drake.task_space import ComAngleLength

    plant = robots.make_pendulum_plant("PAAAA")
    base = PlannerConfig.preset("tuned", pattern="PAAAA", seed=1)
    plain = plan_swingup(plant, base)
    cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=1, posture_kp=4.0, posture_kd=2.0)
    res = plan_swingup(plant, cfg)
    assert resimulate(plant, plan_from_search(plant, res, meta={})).passed
    k = min(len(plain.u), len(res.u))
    assert np.max(np.abs(plain.u[:k] - res.u[:k])) > 1e-3
    # The held torque at a knot reproduces the knot's command: ÿ = v at that instant.
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    n = plant.num_positions()
    for i in range(1, min(6, len(res.u))):
        x = res.x[i]
        plant.SetPositionsAndVelocities(ctx, x)
        plant.get_actuation_input_port().FixValue(ctx, res.u[i])
        vdot = plant.EvalTimeDerivatives(ctx).get_vector().CopyToVector()[n:]
        _, J, Jdv = task.Eval(plant, ctx)
        # Not to 1e-8: the torques were computed at the search integrator's states, the stored
        # states are the accurate re-integration (refine_substeps), which differ by ~1e-6;
        # measured 2.6e-7 to 4.0e-6 here.
        np.testing.assert_allclose(J @ vdot + Jdv, res.v[i], atol=2e-5)


def test_papap_swingup_found_and_verified_by_drake(plants):
    """PAPAP (three passive joints): the "papap" preset (diversity pruning with K = 12, the
    COM-height metric term, accurate re-integration of the kept leaves) finds a swing-up with
    seed 0 that Drake's re-simulation passes; the plain "tuned" preset reaches the goal's angle
    window only folded (COM distance 0.57-0.84 of the straight chain's, 0.9 needed)."""
    assert PlannerConfig().height_weight == 0.0  # off by default, and in the other presets
    assert all(PlannerConfig.preset(p).height_weight == 0.0 for p in ("paper", "tuned", "catch"))
    assert PlannerConfig().leaf_substeps == 0
    plant = plants["PAPAP"]
    cfg = PlannerConfig.preset("papap", seed=0)
    assert cfg.pattern == "PAPAP"
    result = plan_swingup(plant, cfg)
    assert result.success
    rs = resimulate(plant, plan_from_search(plant, result, meta={"seed": cfg.seed}))
    assert rs.torque_within_limits and rs.max_abs_torque <= 2.0
    assert rs.joint_limits_ok and rs.max_joint_excursion <= robots.PAPER_JOINT_LIMIT
    assert rs.final_com_angle_error <= 0.1
    assert rs.final_com_distance >= 0.9 * 0.5
    assert rs.passed, rs.summary()


def test_task_state_matches_the_plants_com_task(plants):
    """The diversity bins use [θ, r, θ̇, ṙ]: equal to ComAngleLength's y and J v on the plant."""
    from tspfl_drake.planning import ChainProblem
    from tspfl_drake.task_space import ComAngleLength

    plant = plants["PAPAA"]
    problem = ChainProblem(plant, PlannerConfig.preset("diverse", pattern="PAPAA"))
    kernel = KernelRollout(plant, dt=0.15, substeps=1).kernel
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    q, v = rng.uniform(-3, 3, (6, 5)), rng.uniform(-5, 5, (6, 5))
    ts = problem.task_state(kernel, q, v)
    for i in range(len(q)):
        plant.SetPositionsAndVelocities(ctx, np.concatenate([q[i], v[i]]))
        y, J, _ = task.Eval(plant, ctx)
        wrapped = (y[0] + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(ts[i], [wrapped, y[1], *(J @ v[i])], rtol=1e-9, atol=1e-9)


def test_diversity_pruning_puts_each_cells_best_first():
    from tspfl_drake.planning.search import _one_per_cell_first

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


def test_diverse_preset_finds_papaa_where_tuned_fails(plants):
    """Seed 2: with "tuned" every PAPAA leaf soon descends from one early node and the tree
    dies at depth 42 (all children rejected); "diverse" (one leaf per task-state cell first,
    K = 6, kept leaves re-integrated accurately) finds a swing-up that Drake's re-simulation
    passes. Over seeds 0-29 the measured rates are 29/30 vs 10/30."""
    plant = plants["PAPAA"]
    with pytest.raises(NoPathFoundError, match="arrived folded") as e:
        plan_swingup(plant, PlannerConfig.preset("tuned", pattern="PAPAA", seed=2))
    # It did reach the angle window, but never straight enough (0.9 of the straight chain).
    assert e.value.stats["min_angle_error"] <= 0.1
    assert 0.5 < e.value.stats["upright_distance_fraction"] < 0.9
    cfg = PlannerConfig.preset("diverse", pattern="PAPAA", seed=2)
    assert PlannerConfig().diversity_resolution == []  # off by default (the paper's pruning)
    result = plan_swingup(plant, cfg)
    rs = resimulate(plant, plan_from_search(plant, result, meta={"seed": 2}))
    assert rs.passed, rs.summary()
    assert rs.max_abs_torque <= 2.0 and rs.final_com_angle_error <= 0.1
    assert rs.final_com_distance >= 0.45


def test_leaf_reintegration_makes_the_tree_accurate(plants):
    """leaf_substeps: the kept leaves are re-integrated from their parents with 200 sub-steps,
    so the found path's states agree with an accurate re-integration of its torques from the
    start to ~1e-7 rad (only the last, screened interval is coarse), against ~2e-5 without."""
    dev = {}
    for ls in (0, 200):
        cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=0, leaf_substeps=ls)
        res = plan_swingup(plants["PAAAA"], cfg)
        dev[ls] = res.stats["refine_max_deviation"]
        if ls:
            assert res.stats["leaf_reintegration_dropped"] == 0
            assert 0 < res.stats["leaf_reintegration_max_change"] < 1e-4
    assert dev[200] < 1e-6 < dev[0], dev
    with pytest.raises(ValueError, match="leaf_substeps"):
        PlannerConfig(leaf_substeps=-1).validate()
    with pytest.raises(ValueError, match="leaf_substeps"):  # re-integrates held torques only
        PlannerConfig(leaf_substeps=50, torque_mode="pfl").validate()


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
    ],
)
def test_config_rejects_meaningless_values(field, value):
    with pytest.raises(ValueError, match=f"PlannerConfig.{field} is out of range"):
        PlannerConfig.preset("tuned", **{field: value}).validate()


def test_planner_checks_the_plant_against_its_config(plants):
    from tspfl_drake.errors import NoActuatorsError
    from tspfl_drake.planning import plan_swingup_with_restarts

    with pytest.raises(ValueError, match="PlannerConfig.pattern is 'PAAAA' but the plant"):
        plan_swingup(plants["AAAAA"], PlannerConfig.preset("tuned", pattern="PAAAA"))
    passive = robots.make_pendulum_plant(robots.PendulumSpec(pattern="PPPPP"))
    with pytest.raises(NoActuatorsError):
        plan_swingup(passive, PlannerConfig.preset("tuned", pattern="PPPPP"))
    with pytest.raises(ValueError, match="restarts"):
        plan_swingup_with_restarts(plants["AAAAA"], PlannerConfig(pattern="AAAAA"), -3)


def _with(plan: Plan, **changes) -> Plan:
    from dataclasses import replace

    return replace(plan, **changes)


def test_inconsistent_or_mistyped_plans_are_refused(tmp_path):
    good = _small_plan()
    cases = {
        "'meta' must be a JSON object": _with(good, meta=[1, 2]),
        "'u' must be a real numeric array": _with(good, u=good.u > 0),
        "'u' must be 2-D": _with(good, u=np.array(1.0)),
        "at least one torque interval and two knots": _with(
            good, t=good.t[:1], x=good.x[:1], y=good.y[:1]
        ),
        "the knots 't' span": _with(good, t=good.t[:3], x=good.x[:3], y=good.y[:3]),
        "format version True": _with(good, meta={"format_version": True}),
    }
    for message, plan in cases.items():
        with pytest.raises(PlanFileError, match=message.replace("(", r"\(")):
            plan.validate()
        with pytest.raises(PlanFileError):
            plan.save(tmp_path / "never.npz")
    assert not (tmp_path / "never.npz").exists()
    # A single .npy array named like a plan, and complex torques in an archive.
    np.save(tmp_path / "array.npy", np.zeros(3))
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    with pytest.raises(PlanFileError, match="not a plan archive"):
        Plan.load(tmp_path / "array.npz")
    path = good.save(tmp_path / "p.npz")
    with np.load(path) as z:
        data = dict(z)
    data["u"] = data["u"] + 1j
    np.savez(tmp_path / "complex.npz", **data)
    with pytest.raises(PlanFileError, match="'u' must be a real numeric array"):
        Plan.load(tmp_path / "complex.npz")


def test_atomic_write_refuses_folders_and_devices(tmp_path):
    import os

    from tspfl_drake.errors import OutputPathError
    from tspfl_drake.files import atomic_write, output_dir

    (tmp_path / "folder").mkdir()
    with pytest.raises(OutputPathError, match="not a regular file"):
        atomic_write(tmp_path / "folder", b"x")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputPathError, match="not a regular file"):
        atomic_write(fifo, b"x")
    assert fifo.is_fifo()  # still the FIFO, not replaced by a file
    (tmp_path / "file").write_text("keep")
    with pytest.raises(OutputPathError, match="not a folder"):
        output_dir(tmp_path / "file" / "sub")
    with pytest.raises(OutputPathError, match="not a folder"):
        atomic_write(tmp_path / "file" / "x.json", b"x")
    assert (tmp_path / "file").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "file", "folder"]


def test_paper_preset_is_the_published_algorithm():
    """'paper' = Algorithms 1 + 2 as published: every improvement of this project is off."""
    from dataclasses import fields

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
        torque_mode="hold",  # Algorithm 1, lines 6-8
    )
    assert {k: getattr(cfg, k) for k in off} == off
    # The paper's numbers (PROBLEM.md): N = 11, K = 2, B = K N^p, D = 65, dt = 0.15 s.
    assert (cfg.n_values, cfg.branching, cfg.leaves, cfg.depth_limit, cfg.dt) == (
        11,
        2,
        2 * 11**2,
        65,
        0.15,
    )
    assert {f.name for f in fields(cfg)} >= set(off)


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
        if len(qc) > 1:  # every 7th row of a batch blows up (the final 1-row check is spared)
            qc[3::7], vc[3::7], ok[3::7] = np.nan, np.inf, False
            blown[0] += len(qc[3::7])
        return qc, vc, ok

    rollout.kernel.integrate = diverging
    res = plan_swingup(plant, cfg, rollout=rollout)
    assert blown[0] > 1000 and np.all(np.isfinite(res.x))
    assert resimulate(plant, plan_from_search(plant, res, meta={})).passed
