"""The pendulum swing-up of Sec. VI (tspfl_drake.planning.swingup): its goal, metric and task
state against the plant, and swing-ups that Drake's own Simulator verifies."""

import math

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import NoActuatorsError, NoPathFoundError, PlanModelMismatchError
from tspfl_drake.planning import (
    ChainProblem,
    KernelRollout,
    Plan,
    PlannerConfig,
    plan_from_search,
    plan_swingup,
    plan_swingup_with_restarts,
    resimulate,
)
from tspfl_drake.planning.swingup import _energy_and_com, com_angular_rate
from tspfl_drake.robots import ModelFile, load_model
from tspfl_drake.task_space import ComAngleLength


@pytest.fixture(scope="module")
def plants():
    return {p: robots.make_pendulum_plant(p) for p in ("AAAAA", "PAAAA", "PAPAA")}


@pytest.mark.parametrize("pattern", ["AAAAA", "PAAAA", "PAPAA"])
def test_swingup_found_and_verified_by_drake(plants, pattern, tmp_path):
    """The tuned preset with restarts over seeds 0-4 finds a swing-up, and Drake's Simulator
    (the judge) passes it: torques within 2 N m, joint limits kept, the goal reached."""
    plant = plants[pattern]
    cfg = PlannerConfig.preset("tuned", pattern=pattern, seed=0)
    result, used, _ = plan_swingup_with_restarts(plant, cfg, 4)
    assert result is not None and result.success
    plan = plan_from_search(plant, result, meta={"seed": used.seed})
    rs = resimulate(plant, plan)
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


def test_angle_only_goal_is_gamed_by_folding(plants):
    """Without the distance test the goal is 'reached' by folding the chain, its COM next to
    the pivot: the reason the goal also asks for 0.9 of the straight chain's distance."""
    cfg = PlannerConfig.preset("tuned", pattern="PAAAA", goal_distance_fraction=0.0)
    res = plan_swingup(plants["PAAAA"], cfg)
    plan = plan_from_search(plants["PAAAA"], res, meta={})
    assert plan.y[-1, 1] < 0.45  # COM pulled in, well short of the 0.45 m the real goal needs


def test_metric_energy_and_com_match_the_plant(plants):
    plant = plants["PAPAA"]
    kern = KernelRollout(plant, dt=0.15, substeps=1).kernel
    rng = np.random.default_rng(11)
    q, v = rng.uniform(-2, 2, (6, 5)), rng.uniform(-2, 2, (6, 5))
    energy, angle, r, _ = _energy_and_com(kern, q, v)
    ctx = plant.CreateDefaultContext()
    task = ComAngleLength(plant)
    for i in range(6):
        plant.SetPositionsAndVelocities(ctx, np.concatenate([q[i], v[i]]))
        e = plant.CalcKineticEnergy(ctx) + plant.CalcPotentialEnergy(ctx)
        y = task.EvalY(plant, ctx)
        assert energy[i] == pytest.approx(e, abs=1e-12)
        assert angle[i] == pytest.approx((y[0] + np.pi) % (2 * np.pi) - np.pi, abs=1e-12)
        assert r[i] == pytest.approx(y[1], abs=1e-12)


def test_task_state_matches_the_plants_com_task(plants):
    """The diversity bins use [θ, r, θ̇, ṙ]: equal to ComAngleLength's y and J v on the plant."""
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


def test_com_angular_rate_matches_the_plant():
    plant = robots.make_pendulum_plant("PAPAA")
    kern = PlanarChainKernel.from_plant(plant)
    rng = np.random.default_rng(7)
    q, v = rng.uniform(-2, 2, (20, 5)), rng.uniform(-3, 3, (20, 5))
    rate = com_angular_rate(kern, q, v)
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    for i in range(20):
        plant.SetPositionsAndVelocities(ctx, np.r_[q[i], v[i]])
        _, J, _ = task.Eval(plant, ctx)
        assert rate[i] == pytest.approx((J @ v[i])[0], abs=1e-9)


def test_too_weak_a_chain_is_told_why():
    """10 links at the paper's 2 N m cannot start the swing; the error says so and
    names the equal-authority limit instead of only "no path found"."""
    plant = robots.make_pendulum_plant("P" + "A" * 9)
    with pytest.raises(NoPathFoundError, match="never left the hanging rest") as e:
        plan_swingup(plant, PlannerConfig.preset("tuned", pattern="P" + "A" * 9))
    assert "8 N m" in str(e.value) and "--torque-limit" in str(e.value)
    assert e.value.stats["rejected_torque"] > 5 * e.value.stats["nodes_simulated"]


def test_planner_posture_task_acts_in_the_null_space_only():
    """posture_kp/kd (Theorem 2's redundancy task in the planner): a PAAAA plan is still found
    and verified in Drake, its torques differ from the minimum-norm plan's, and at the knots
    the plant's COM accelerations under the held torque are the commanded ones."""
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


def test_planner_checks_the_plant_against_its_config(plants):
    with pytest.raises(ValueError, match="PlannerConfig.pattern is 'PAAAA' but the plant"):
        plan_swingup(plants["AAAAA"], PlannerConfig.preset("tuned", pattern="PAAAA"))
    passive = robots.make_pendulum_plant(robots.PendulumSpec(pattern="PPPPP"))
    with pytest.raises(NoActuatorsError):
        plan_swingup(passive, PlannerConfig.preset("tuned", pattern="PPPPP"))
    with pytest.raises(ValueError, match="restarts"):
        plan_swingup_with_restarts(plants["AAAAA"], PlannerConfig(pattern="AAAAA"), -3)


@pytest.mark.parametrize(
    "name, torque_limit",
    [("swingup_PAPAP", 2.0), ("swingup_PAPAA_tvlqr", 2.0), ("swingup_10link_tvlqr", 8.0)],
)
def test_saved_hard_swingups_pass_drakes_re_simulation(saved_plan, name, torque_limit):
    """The PAPAP (three passive joints), diverse PAPAA and 10-link (P + 9A at equal authority,
    2 (10/5)² = 8 N m) plans of the scenarios: Drake's Simulator on their recorded pendulum
    passes them; the 10-link plan needs more than the paper's 2 N m."""
    plan = saved_plan(name)
    spec = plan.pendulum_spec()
    assert spec.torque_limit == torque_limit
    plant = robots.make_pendulum_plant(spec)
    rs = resimulate(plant, plan)
    assert rs.passed, rs.summary()
    assert rs.max_abs_torque <= torque_limit and rs.final_com_angle_error <= 0.1
    assert rs.final_com_distance >= 0.9 * 0.2 * len(plan.pattern) / 2
    assert rs.max_joint_excursion <= robots.PAPER_JOINT_LIMIT
    if torque_limit > 2.0:
        assert rs.max_abs_torque > 2.0
    with pytest.raises(PlanModelMismatchError):  # judged on the wrong pendulum: refused
        resimulate(robots.make_pendulum_plant(robots.paper_pendulum(plan.pattern, 3.0)), plan)


def test_plans_from_perturbed_mid_swing_states(plants, saved_plan):
    """plan_swingup(..., start=x0): from a few perturbed states halfway through a saved PAAAA
    swing-up, the plan starts exactly there and Drake's re-simulation from there verifies it."""
    from tspfl_drake.planning import swingup_meta, verify

    plant = plants["PAAAA"]
    mid = saved_plan("swingup_PAAAA").x[10]
    rng = np.random.default_rng(0)
    for k in range(3):
        x0 = mid + rng.normal(0.0, 0.05, mid.size)
        cfg = PlannerConfig.preset("tuned", pattern="PAAAA", seed=k)
        result, used, _ = plan_swingup_with_restarts(plant, cfg, 4, start=x0)
        assert result is not None
        plan = plan_from_search(plant, result, meta=swingup_meta(used, result, start=x0))
        assert np.array_equal(plan.x[0], x0)
        assert plan.meta["problem"]["start"] == pytest.approx(x0.tolist())
        assert verify(plant, plan).passed


def test_bad_start_states_are_refused_by_name(plants):
    from tspfl_drake.errors import StartStateError

    plant = plants["PAAAA"]
    cfg = PlannerConfig.preset("tuned", pattern="PAAAA")
    with pytest.raises(StartStateError, match="has 3 entries; the PAAAA chain needs 10"):
        plan_swingup(plant, cfg, start=[0.0, 0.0, 0.0])
    with pytest.raises(StartStateError, match=r"NaN or inf at entries \[4\]"):
        plan_swingup(plant, cfg, start=[0, 0, 0, 0, math.nan, 0, 0, 0, 0, 0])
    with pytest.raises(StartStateError, match="position 2 is 3, outside its joint limits"):
        plan_swingup(plant, cfg, start=[0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(StartStateError, match="must be numbers"):
        plan_swingup(plant, cfg, start=["up"] * 10)
    with pytest.raises(StartStateError, match=r"must be a flat \[q, v\], got shape \(2, 5\)"):
        plan_swingup(plant, cfg, start=np.zeros((2, 5)))


def test_verification_at_three_accuracies_rejects_a_knife_edge_plan(saved_plan):
    """Replayed open loop, the saved PAPAP plan passes Drake's re-simulation at accuracy 1e-12
    only: at 1e-10 and 1e-8 the same torques end elsewhere (a chaotic plan, whose open-loop end
    rounding decides; tests/test_gains.py shows it passes stabilized). A PAAAA plan passes at
    all three, within 1e-4 rad of itself."""
    from tspfl_drake.planning import VERIFY_ACCURACIES, verify

    papap = saved_plan("swingup_PAPAP")
    v = verify(papap.make_plant(), papap, feedback=False)
    runs = v.summary()["by_accuracy"]
    assert set(runs) == {f"{a:.0e}" for a in VERIFY_ACCURACIES}
    assert runs["1e-12"]["passed"] and not v.passed and not v.feedback
    paaaa = saved_plan("swingup_PAAAA")
    v = verify(paaaa.make_plant(), paaaa)
    ends = [r.final_com_angle_error for r in v.runs.values()]
    assert v.passed and max(ends) - min(ends) < 1e-4
    with pytest.raises(ValueError, match="accuracies"):
        verify(paaaa.make_plant(), paaaa, accuracies=(0.0,))


def test_a_start_no_child_can_leave_is_tried_with_one_seed_only():
    """From a start where every child breaks a joint limit (the tip joint at 40 rad/s) the
    search fails at depth 1 whatever the seed (pruning never comes), so the portfolio stops
    after the first seed and says why; another config after it would still be tried."""
    from dataclasses import replace

    from tspfl_drake.planning import default_portfolio, plan_swingup_portfolio

    plant = robots.make_pendulum_plant("PAAAA")
    start = np.r_[np.zeros(5), 0, 0, 0, 0, 40.0]
    configs = default_portfolio("PAAAA", 0)
    result, _, failures = plan_swingup_portfolio(plant, configs, start=start)
    assert result is None and len(failures) == 1
    assert "does not depend on the seed, so seeds 1..7 were not tried" in failures[0]["message"]
    assert failures[0]["growth_rejected"] == 0  # a count from the search, never missing
    other = [configs[0], replace(configs[1], dt=0.1)]  # not the same config: tried too
    _, _, failures = plan_swingup_portfolio(plant, other, start=start)
    assert [f["seed"] for f in failures] == [0, 1]


def test_a_plan_drake_rejects_is_a_failure_not_a_success(tmp_path, monkeypatch):
    """When no plan passes Drake's re-simulation, the CLI still writes the first one found,
    but report.json says success false, lists every seed tried in order among the failures
    with Drake's reason, and shows the failing run's numbers."""
    import io

    from tspfl_drake.planning import resim, restarts
    from tspfl_drake.scenarios import swingup_job

    strict = lambda plant, plan, **kw: resim.verify(plant, plan, goal_angle_tol=1e-9)  # noqa: E731
    monkeypatch.setattr(restarts, "verify", strict)  # Drake's verdict in drake_accept
    stream = io.StringIO()
    report = swingup_job.swingup(
        "AAAAA", preset="tuned", seed=0, restarts=1, out=tmp_path, progress=False, stream=stream
    )
    assert report["success"] is False and report["resim"]["passed"] is False
    assert report["seeds_tried"] == [0, 1] == [f["seed"] for f in report["failures"]]
    assert report["seed"] == 0  # the plan written is the first found
    assert report["nodes_simulated"] == sum(f["nodes_simulated"] for f in report["failures"])
    for f in report["failures"]:
        assert f["message"].startswith("the plan found was not accepted: Drake's re-simulation")
        assert "goal missed" in f["message"]
    assert report["resim"]["goal_reached"] is False
    text = stream.getvalue()
    assert "seed 0: seed 0" not in text and "FAILED at accuracy 1e-12: goal missed" in text
    assert (tmp_path / "plan.npz").exists()


def test_rejected_plans_are_among_the_failures_and_the_first_is_returned(plants):
    from tspfl_drake.planning import plan_swingup_with_restarts

    cfg = PlannerConfig.preset("tuned", pattern="AAAAA", seed=0)
    result, used, failures = plan_swingup_with_restarts(
        plants["AAAAA"], cfg, 1, accept=lambda c, r: "too slow" if c.seed == 1 else False
    )
    assert result is not None and used.seed == 0
    assert [f["seed"] for f in failures] == [0, 1]
    assert [f["growth_rejected"] for f in failures] == [0, 0]
    assert failures[0]["message"] == "the plan found was not accepted"
    assert failures[1]["message"] == "the plan found was not accepted: too slow"


def test_a_saved_plan_is_judged_against_the_goal_it_records(saved_plan):
    """verify and resimulate read the goal from the plan's meta: a plan recorded with a looser
    angle tolerance is judged by it, unless the caller asks for another."""
    from tspfl_drake.planning import resimulate

    plan = saved_plan("swingup_PAAAA")
    plant = plan.make_plant()
    error = resimulate(plant, plan).final_com_angle_error
    assert 0.0 < error < 0.1
    tight = dict(plan.meta, problem=dict(plan.meta["problem"], goal=dict(angle_tol=error / 2)))
    plan.meta = tight
    assert not resimulate(plant, plan).goal_reached
    assert resimulate(plant, plan, goal_angle_tol=0.1).goal_reached


@pytest.mark.parametrize("which", ["PAPAA", "cart_pole"])
def test_the_task_state_from_the_assessment_is_the_task_state(which):
    """The diversity cells and the goal screen read the task state from assess's info (the
    COM pass it already made); that is the task state, bit for bit, on the kernel's O(n) path
    and on the general one (a cart-pole: a prismatic joint)."""
    if which == "cart_pole":
        plant = load_model(
            ModelFile("package://drake/examples/multibody/cart_pole/cart_pole.sdf", 30.0)
        )
    else:
        plant = robots.make_pendulum_plant(which)
    pattern = robots.joint_pattern(plant)
    problem = ChainProblem(plant, PlannerConfig.preset("diverse", pattern=pattern))
    kern = KernelRollout(plant, dt=0.15, substeps=1).kernel
    rng = np.random.default_rng(3)
    n = kern.n
    q, v = rng.uniform(-0.5, 0.5, (40, n)), rng.uniform(-2, 2, (40, n))
    assert problem.general == (which == "cart_pole")
    _, info = problem.assess(kern, q, v)
    assert np.array_equal(problem.task_state_of(kern, q, v, info), problem.task_state(kern, q, v))
    rows = np.array([3, 7, 31])
    assert np.array_equal(
        problem.task_state_of(kern, q, v, info, rows), problem.task_state(kern, q[rows], v[rows])
    )
