"""Polishing a search plan with DirectCollocation + SNOPT from the plan itself: never worse in
the cost it minimizes, verified interval by interval in Drake's Simulator, a fallback to the
search plan when the optimizer fails, and a polished plan held upright closed loop."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tspfl_drake import scenarios
from tspfl_drake.errors import ScenarioError
from tspfl_drake.execution import build_plan_tracking, catch_plan, evaluate, simulate_plan_tracking
from tspfl_drake.execution.catch import RETRY_JOINT_MARGIN, RETRY_TORQUE_FRACTION
from tspfl_drake.planning import (
    PlanCost,
    PlannerConfig,
    plan_from_search,
    plan_swingup,
    polish_plan,
    polish_reference,
    polish_tvlqr,
    resimulate,
    swingup_meta,
    verify_pieces,
)
from tspfl_drake.planning.polish import (
    CHAOTIC_SPACING,
    CHAOTIC_TAIL_S,
    SPACING,
    TAIL_S,
    polish_defaults,
)
from tspfl_drake.planning.polish_check import _interval
from tspfl_drake.planning.resim import VERIFY_ACCURACIES, verify
from tspfl_drake.planning.strategy import DEFAULT_PAPAP_DEPTH, OPEN_LOOP_GROWTH_MAX
from tspfl_drake.robots import make_pendulum_plant
from tspfl_drake.robots.pendulum import paper_pendulum
from tspfl_drake.scenarios.swingup_job import swingup

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paaaa(saved_plan):
    """The tuned PAAAA search plan of diagrams/swingup_PAAAA.yaml (saved) and its plant."""
    plan = saved_plan("swingup_PAAAA")
    return plan.make_plant(), plan


@pytest.fixture(scope="module")
def polished(paaaa):
    model, plan = paaaa
    return polish_plan(model, plan)


def effort_and_cost(plan, time_weight):
    """∫ u'u dt for torques held on [t_u[i], t_u[i+1]), and J = effort + w T, from scratch."""
    effort = sum(
        (plan.t_u[i + 1] - plan.t_u[i]) * float(plan.u[i] @ plan.u[i]) for i in range(len(plan.u))
    )
    return effort, effort + time_weight * (plan.t_u[-1] - plan.t_u[0])


def test_polished_plan_is_cheaper_in_its_own_cost(paaaa, polished):
    model, plan = paaaa
    assert polished.status == "polished", polished.reason
    w = polished.time_weight
    e_search, j_search = effort_and_cost(plan, w)
    e_pol, j_pol = effort_and_cost(polished.plan, w)
    assert polished.search.cost == pytest.approx(j_search, rel=1e-12)
    assert polished.candidate.cost == pytest.approx(j_pol, rel=1e-12)
    assert j_pol < j_search
    # Within the same limits as the search: the effort limit of every actuator.
    limit = model.GetEffortUpperLimits()
    assert np.all(np.abs(polished.plan.u) <= limit + 1e-9)
    assert polished.candidate.max_abs_torque == pytest.approx(np.max(np.abs(polished.plan.u)))
    assert polished.snopt_status == "kSolutionFound"


def test_polished_plan_goes_from_the_start_to_upright_at_rest(paaaa, polished):
    _, plan = paaaa
    x = polished.plan.x
    assert np.array_equal(x[0], plan.x[0])
    assert math.cos(x[-1, 0]) == pytest.approx(-1.0, abs=1e-9)  # base joint at π + 2πk
    assert np.allclose(x[-1, 1:], 0.0, atol=1e-9)  # straight and at rest
    assert polished.x.end_time() == pytest.approx(polished.plan.duration)


def test_polished_plan_verifies_interval_by_interval(paaaa, polished):
    """Every knot interval, replayed from its knot state in Drake's Simulator under the held
    torques, ends near the next knot; the open-loop replay from the start, by contrast, is
    reported but not required (the upright end is unstable)."""
    model, _ = paaaa
    check = polished.check
    assert check.passed and polished.verified, check.why()
    assert check.max_defect <= check.defect_tol and check.joint_limits_ok and check.goal_reached
    assert check.open_loop_max_deviation is not None
    # Re-check one interval independently: the worst one ends within the tolerance.
    k = check.worst_interval
    rs = resimulate(model, _interval(polished.plan, k))
    nq = model.num_positions()
    gap = np.max(np.abs(rs.x[-1][:nq] - polished.plan.x[k + 1][:nq]))
    assert gap == pytest.approx(check.max_defect, abs=1e-6)
    # The same verification with a tolerance below the defect rejects the plan, naming why.
    strict = verify_pieces(model, polished.plan, defect_tol=0.5 * check.max_defect, open_loop=False)
    assert not strict.passed and f"interval {k}" in strict.why()


def test_verification_in_threads_is_the_serial_verdict_bit_for_bit(paaaa, polished):
    """The replays of verify (three accuracies) and verify_pieces (every interval and the
    open-loop replay) run in threads; each has its own Simulator, so every number equals the
    serial run's exactly."""
    model, plan = paaaa
    serial, threaded = verify(model, plan, workers=1), verify(model, plan, workers=3)
    assert serial.passed == threaded.passed and serial.summary() == threaded.summary()
    for a in VERIFY_ACCURACIES:
        assert np.array_equal(serial.runs[a].x, threaded.runs[a].x)
    one = verify_pieces(model, polished.plan, workers=1)
    two = verify_pieces(model, polished.plan, workers=2)
    assert one.summary() == two.summary() and one.passed
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        verify(model, plan, workers=0)


def test_polish_time_limit_stops_snopt_mid_solve_and_keeps_the_search_plan(paaaa, polished):
    """time_limit_s stops SNOPT mid-solve (a callback on every evaluation): the search plan
    is kept with the reason; a limit the solve does not reach changes nothing, to the bit."""
    model, plan = paaaa
    short = polish_plan(model, plan, time_limit_s=1e-3, open_loop=False)
    assert short.status == "solver_failed" and short.plan is plan
    assert short.snopt_status == "kTimeLimit" and "time limit of 0.001 s" in short.reason
    assert [s["status"] for s in short.stages] == ["kTimeLimit"]
    assert short.wall_s < polished.wall_s
    roomy = polish_plan(model, plan, time_limit_s=3600.0)
    assert roomy.status == "polished"
    assert np.array_equal(roomy.plan.x, polished.plan.x)
    assert np.array_equal(roomy.plan.u, polished.plan.u)
    with pytest.raises(ValueError, match="time_limit_s"):
        polish_plan(model, plan, time_limit_s=0.0)


def test_report_block_is_json_with_the_issue_fields(polished):
    block = json.loads(json.dumps(polished.report()))
    for key in ("duration_s", "effort", "max_abs_torque", "snopt_status", "wall_s"):
        assert block[key] is not None, key
    assert block["kept"] == "polished" and block["verified"] is True
    assert block["effort"] == pytest.approx(polished.candidate.effort)
    assert block["search"]["effort"] > block["effort"]
    assert polished.plan.meta["polish"]["cost"]["cost"] == pytest.approx(polished.candidate.cost)
    assert block["knot_spacing"] == list(SPACING) == polished.plan.meta["polish"]["knot_spacing"]
    assert block["tail_s"] == TAIL_S and 1 < block["path_growth"] < OPEN_LOOP_GROWTH_MAX


def test_polish_defaults_follow_the_plans_growth(paaaa, saved_plan):
    """The polish's coarse knots are finer and its tail longer for a plan that needs feedback
    to execute (PAPAP's saved plan, G about 3e9) than for one that does not (PAAAA's); a plan
    whose growth cannot be measured (no planner settings) gets the plain settings."""
    model, plan = paaaa
    spacing, tail, growth = polish_defaults(model, plan)
    assert (spacing, tail) == (SPACING, TAIL_S) and 1 < growth < OPEN_LOOP_GROWTH_MAX
    papap = saved_plan("swingup_PAPAP")
    spacing, tail, growth = polish_defaults(papap.make_plant(), papap)
    assert (spacing, tail) == (CHAOTIC_SPACING, CHAOTIC_TAIL_S)
    assert growth > 100 * OPEN_LOOP_GROWTH_MAX
    bare = replace(plan, meta={k: v for k, v in plan.meta.items() if k != "planner"})
    assert polish_defaults(model, bare) == (SPACING, TAIL_S, None)
    odd = replace(plan, meta={**plan.meta, "planner": "not a dict"})
    assert polish_defaults(model, odd) == (SPACING, TAIL_S, None)
    # A polished plan's knots are collocation points: its recorded G decides (an infinite G,
    # a path along a joint limit, is no measure of chaos).
    again = replace(plan, meta={**plan.meta, "polish": {"path_growth": 1e9}})
    assert polish_defaults(model, again) == (CHAOTIC_SPACING, CHAOTIC_TAIL_S, 1e9)
    along = replace(plan, meta={**plan.meta, "polish": {"path_growth": math.inf}})
    assert polish_defaults(model, along) == (SPACING, TAIL_S, None)


def test_polish_of_the_wrong_plant_is_a_model_mismatch(paaaa, saved_plan):
    """Also with the settings left to the plan (the growth is measured on the plant)."""
    from tspfl_drake.errors import PlanModelMismatchError

    model, _ = paaaa
    with pytest.raises(PlanModelMismatchError):
        polish_plan(model, saved_plan("drake_acrobot"))
    with pytest.raises(PlanModelMismatchError):
        polish_defaults(model, saved_plan("drake_acrobot"))


def test_optimizer_failure_keeps_the_search_plan(paaaa):
    model, plan = paaaa
    result = polish_plan(model, plan, major_iterations_limit=1)
    assert result.status == "solver_failed" and not result.polished
    assert result.plan is plan  # unchanged
    assert "SNOPT ended with" in result.reason and "search plan is kept" in result.reason
    assert result.snopt_status not in ("", "kSolutionFound")
    assert result.report()["kept"] == "search" and result.report()["effort"] is None
    with pytest.raises(ValueError, match="no polished plan"):
        polish_tvlqr(model, result)


@pytest.mark.parametrize(
    "argument, value",
    [
        ("time_weight", -1.0),
        ("time_weight", math.nan),
        ("knot_spacing", ()),
        ("knot_spacing", (0.3, -0.1)),
        ("finish", "best"),
        ("duration", (3.0, 1.0)),
        ("torque_fraction", 1.5),
        ("joint_margin", -0.1),
        ("tail_s", 0.0),
        ("zoh", 0),
        ("defect_tol", 0.0),
        ("major_iterations_limit", 0),
    ],
)
def test_bad_arguments_are_named(paaaa, argument, value):
    model, plan = paaaa
    with pytest.raises(ValueError, match=argument):
        polish_plan(model, plan, **{argument: value})


def test_plan_cost_of_held_torques():
    """The effort of held torques is exact: 2 N m for 0.5 s, then -1 N m for 1.5 s."""
    plan = type("P", (), {})()
    plan.t_u, plan.u, plan.duration = np.array([0.0, 0.5, 2.0]), np.array([[2.0], [-1.0]]), 2.0
    c = PlanCost.of(plan, time_weight=0.5)
    assert c.effort == pytest.approx(4 * 0.5 + 1 * 1.5) and c.cost == pytest.approx(3.5 + 1.0)
    assert c.max_abs_torque == 2.0


@pytest.mark.slow  # a TVLQR design and 8 s of closed loop per mass; the default run tracks a
# caught (polished) PAAAA plan with its TVLQR in tests/test_replan.py
@pytest.mark.parametrize("mass_scale", [1.0, 1.05])
def test_polished_plan_tracked_by_tvlqr_holds_upright(paaaa, polished, mass_scale):
    """The time-varying LQR along the collocation, then the upright LQR, holds the polished
    plan's end upright (also with every link 5 % heavier, slow)."""
    model, _ = paaaa
    plan = polished.plan
    spec = plan.pendulum_spec()
    heavier = replace(spec, masses=tuple(mass_scale * m for m in spec.masses))
    systems = build_plan_tracking(
        plan=plan,
        mode="tvlqr",
        tvlqr=polish_tvlqr(model, polished),
        reference=polish_reference(model, polished),
        balance=True,
        simulated_spec=heavier,
    )
    hold = 3.0
    run = simulate_plan_tracking(systems, plan.duration + hold)
    summary = run.summary(model.GetEffortUpperLimits(), plan.duration)
    assert summary["upright_hold_s"] >= hold - 0.02
    assert summary["final_com_angle_error"] < 0.01
    assert summary["max_demand_ratio"] <= 1.0  # never asked for more than the actuators have


@pytest.mark.slow  # a second polish and a TVLQR design; the default run's catch_plan takes the
# polish path in tests/test_replan.py (its `caught` fixture asserts method "polish")
def test_catch_uses_the_polish_when_it_verifies(paaaa, polished):
    model, plan = paaaa
    catch = catch_plan(model, plan)
    assert catch.method == "polish" and catch.reason == "" and catch.bridge is None
    assert catch.polish.verified and catch.bridge_s == 0.0
    # The same polish as polish_plan's (deterministic), tracked along the collocation's states.
    np.testing.assert_array_equal(catch.plan.u, polished.plan.u)
    kw = catch.tracking()
    assert kw["mode"] == "tvlqr" and kw["balance"] and kw["plan"] is catch.plan
    np.testing.assert_allclose(kw["reference"].x[-1], polished.x.value(polished.plan.t[-1]).ravel())


def test_catch_polishes_again_with_more_room_when_a_joint_left_its_limits(
    paaaa, polished, monkeypatch
):
    """A polished plan whose Drake replay leaves a joint limit between knots (as PAPAP seed 3's
    did with the 0.05 rad margin) is polished again with RETRY_JOINT_MARGIN; a caller's own
    joint_margin is kept as given."""
    import tspfl_drake.execution.catch as catch_module

    model, plan = paaaa
    left = replace(polished.check, joint_limits_ok=False, passed=False)
    failed = replace(polished, plan=plan, status="not_verified", check=left, reason="left")
    margins = []

    def fake_polish(model, plan, **options):
        margins.append(options.get("joint_margin"))
        return polished if options.get("joint_margin") == RETRY_JOINT_MARGIN else failed

    monkeypatch.setattr(catch_module, "polish_plan", fake_polish)
    catch = catch_plan(model, plan)
    assert margins == [None, RETRY_JOINT_MARGIN]
    assert catch.method == "polish" and catch.polish is polished
    assert "default joint_margin not verified: a joint leaves its limits" in catch.reason
    assert catch.polish_s == pytest.approx(failed.wall_s + polished.wall_s)
    margins.clear()
    catch = catch_plan(model, plan, polish=dict(joint_margin=0.05),
                       bridge=dict(lead_steps=(1,), torque_fraction=0.001))  # fmt: skip
    assert margins == [0.05] and catch.method == "none"


def test_catch_polishes_again_when_a_dearer_polish_left_a_limit(paaaa, polished, monkeypatch):
    """A polish dearer than the search plan (not_better) whose plan the catch's own check finds
    leaving a joint limit between knots (PAPAP seed 0's default plan, 2026-12-25) is polished
    again with RETRY_JOINT_MARGIN, as a not_verified one is; one with a torque over its limit
    (seed 6's) with RETRY_TORQUE_FRACTION; a check that fails otherwise is not retried."""
    import tspfl_drake.execution.catch as catch_module

    model, plan = paaaa
    dearer = replace(polished, plan=plan, status="not_better", check=None, reason="dearer: J")
    calls, checked = [], []

    def fake_polish(model, plan, **options):
        calls.append(options)
        return polished if options.get("joint_margin") == RETRY_JOINT_MARGIN else dearer

    def fake_check(model, candidate, **goal):
        checked.append(candidate)
        return failing

    monkeypatch.setattr(catch_module, "polish_plan", fake_polish)
    monkeypatch.setattr(catch_module, "verify_pieces", fake_check)
    failing = replace(polished.check, joint_limits_ok=False, passed=False)
    catch = catch_plan(model, plan)
    assert calls == [{}, {"joint_margin": RETRY_JOINT_MARGIN}]
    assert len(checked) == 1 and checked[0] is dearer.candidate_plan
    assert catch.method == "polish" and catch.polish is polished
    assert "default joint_margin not verified: a joint leaves its limits" in catch.reason
    no_bridge = dict(lead_steps=(1,), torque_fraction=0.001)
    for check, again in (
        (dict(torque_within_limits=False), [{"torque_fraction": RETRY_TORQUE_FRACTION}]),
        (dict(max_defect=1.0, defect_tol=0.05), []),
    ):
        calls.clear()
        failing = replace(polished.check, passed=False, **check)
        catch = catch_plan(model, plan, bridge=no_bridge)
        assert calls == [{}, *again] and catch.method == "none"
        assert "polish not_better and not verified" in catch.reason


@pytest.mark.slow  # a bridge (SNOPT), a TVLQR design and a 3 s hold: ~26 s on 2 cores; the
# bridge itself stays in the default run (tests/test_bridge.py)
def test_catch_falls_back_to_the_bridge_when_the_polish_fails_and_holds(paaaa):
    """catch_plan: a polish that fails (SNOPT's iteration limit) hands over to the bridge of the
    plan's tail; the bridged plan tracked by its TVLQR, then the upright LQR, holds upright."""
    model, plan = paaaa
    catch = catch_plan(model, plan, polish=dict(major_iterations_limit=1))
    assert catch.method == "bridge" and catch.caught
    assert catch.reason.startswith("polish solver_failed") and "kIterationLimit" in catch.reason
    assert catch.polish.plan is plan and "bridge" in catch.plan.meta
    assert catch.wall_s == pytest.approx(catch.polish_s + catch.bridge_s + catch.design_s)
    assert catch.bridge_s > 0 and catch.design_s > 0
    hold = 3.0
    summary = evaluate(extra_time=hold, **catch.tracking())
    assert summary["upright_hold_s"] >= hold - 0.02
    assert summary["final_com_angle_error"] < 0.01
    assert json.loads(json.dumps(catch.summary()))["method"] == "bridge"


def test_catch_that_fails_says_why_and_cannot_be_executed(paaaa):
    model, plan = paaaa
    catch = catch_plan(
        model,
        plan,
        polish=dict(major_iterations_limit=1),
        bridge=dict(lead_steps=(1,), torque_fraction=0.001),
    )
    assert catch.method == "none" and not catch.caught and catch.tvlqr is None
    assert "polish solver_failed" in catch.reason and "bridge: no collocated tail" in catch.reason
    assert catch.plan is plan
    with pytest.raises(ValueError, match="no catch to execute"):
        catch.tracking()


@pytest.mark.parametrize(
    "block, field",
    [
        ("  mode: task\n  polish: {enabled: true}\n", "experiment.polish"),
        ("  mode: replan\n  polish: {enabled: true}\n", "experiment.polish"),
        ("  mode: replan\n  replan: {tracking: tvlqr}\n", "experiment.replan.tracking"),
        ("  mode: replan\n  replan: {tracking: search}\n", "experiment.replan.tracking"),
        (
            "  mode: tvlqr\n  finish: bridge\n  polish: {enabled: true}\n",
            "experiment.polish",
        ),
        ("  polish: {defect_tol: 0.0}\n", "experiment.polish.defect_tol"),
        ("  polish: {knot_spacing: [0.3, -0.1]}\n", "experiment.polish.knot_spacing"),
        ("  polish: {tail_s: 0}\n", "experiment.polish.tail_s"),
        ("  polish: {tail_s: [1]}\n", "experiment.polish.tail_s"),
        ("  polish: {finish: best}\n", "experiment.polish.finish"),
        ("  polish: {knots: 5}\n", "experiment.polish.knots"),
    ],
)
def test_bad_polish_block_names_its_field(tmp_path, block, field):
    path = tmp_path / "broken.yaml"
    path.write_text(f"name: x\nexperiment: !SwingupExperiment\n{block}")
    with pytest.raises(ScenarioError) as err:
        scenarios.load(path)
    assert f"'{field}'" in str(err.value) or field in str(err.value)


def test_polish_block_leaves_knots_and_tail_to_the_plan_unless_given(tmp_path):
    options = scenarios.load(ROOT / "diagrams" / "swingup_PAPAP_polish.yaml").experiment.polish
    assert options.options()["knot_spacing"] is None and options.options()["tail_s"] is None
    path = tmp_path / "given.yaml"
    path.write_text(
        "name: x\nexperiment: !SwingupExperiment\n  mode: tvlqr\n"
        "  polish: {enabled: true, knot_spacing: [0.3, 0.1], tail_s: 1.5}\n"
    )
    given = scenarios.load(path).experiment.polish.options()
    assert given["knot_spacing"] == (0.3, 0.1) and given["tail_s"] == 1.5


def test_swingup_job_refuses_bad_polish_options_before_searching(tmp_path):
    with pytest.raises(ValueError, match="time_weight"):
        swingup("PAAAA", out=tmp_path / "out", polish=True, polish_options={"time_weight": -1})
    with pytest.raises(ValueError, match="unknown polish option"):
        swingup("PAAAA", out=tmp_path / "out", polish=True, polish_options={"weight": 1})
    assert not (tmp_path / "out").exists()  # nothing was searched or written


@pytest.mark.slow
def test_papap_plan_polishes_into_a_cheaper_verified_swing_up(saved_plan):
    """Three passive joints: the saved 9.6 s PAPAP plan, polished with the defaults (0.3 s
    coarse knots for its growth, a 2 s tail), verifies interval by interval and costs less in
    J (measured: effort 21.7 -> 1.5, max |u| 1.98 -> 1.03 N m)."""
    plan = saved_plan("swingup_PAPAP")
    model = plan.make_plant()
    result = polish_plan(model, plan, open_loop=False)
    assert result.status == "polished", result.reason
    assert result.knot_spacing == CHAOTIC_SPACING and result.check.passed
    assert result.plan.meta["polish"]["tail_s"] == CHAOTIC_TAIL_S
    # Polished again, it keeps the settings of its chaos (its recorded G, not its knots').
    assert polish_defaults(model, result.plan)[:2] == (CHAOTIC_SPACING, CHAOTIC_TAIL_S)
    w = result.time_weight
    assert effort_and_cost(result.plan, w)[1] < effort_and_cost(plan, w)[1]
    assert result.candidate.effort < 0.5 * result.search.effort
    assert result.check.goal_reached and result.check.max_defect < result.check.defect_tol


@pytest.mark.slow
def test_sampled_design_holds_a_polished_papap_plan_through_its_defect():
    """PAPAP preset seed 2's verified plan at depth 110 (the default strategy's plan for seeds 1
    and 2 before its PAPAP sub-steps changed), polished, then tracked by the sampled TVLQR
    (polish_tvlqr's default): held upright for 10 s at nominal mass and with links 5 % heavier.
    Without the affine term for the collocation's defect (k0 = 0) the same gains let the chain
    fall (measured: 2.8 and 0.06 rad off at the end, 0 s held), so this checks that term too."""
    cfg = PlannerConfig.preset("papap", pattern="PAPAP", seed=2, depth_limit=DEFAULT_PAPAP_DEPTH)
    spec = paper_pendulum("PAPAP")
    plant = make_pendulum_plant(spec)
    result = plan_swingup(plant, cfg)
    plan = plan_from_search(plant, result, meta=swingup_meta(cfg, result, spec))
    polished = polish_plan(plant, plan, open_loop=False)
    assert polished.status == "polished", polished.reason
    design = polish_tvlqr(plant, polished)
    assert design.method == "sampled"
    assert np.abs(design.result.k0.vector_values(np.linspace(0, design.tf, 50))).max() > 0
    for scale in (1.0, 1.05):
        r = evaluate(polished.plan, "tvlqr", tvlqr=design, reference=polish_reference(
            plant, polished), balance=True, extra_time=10.0, mass_scale=scale)  # fmt: skip
        assert r["final_hold_s"] >= 10.0 - 1e-9, (scale, r["final_com_angle_error"])


@pytest.mark.slow
def test_papap_polish_is_never_worse_than_its_search_plan(saved_plan):
    """Whatever SNOPT finds from the search plan (on the 0.45 s knots after a 0.5 s tail it ends
    in a dearer swing, J 51.7 against 31.3), the plan returned is never worse than the search
    plan in J, and one that is not better is not returned."""
    plan = saved_plan("swingup_PAPAP")
    model = plan.make_plant()
    result = polish_plan(model, plan, knot_spacing=SPACING, tail_s=TAIL_S, open_loop=False)
    w = result.time_weight
    assert effort_and_cost(result.plan, w)[1] <= effort_and_cost(plan, w)[1] + 1e-12
    if result.candidate is not None and result.candidate.cost >= result.search.cost:
        assert result.status == "not_better" and result.plan is plan
        assert "is not below the search plan's" in result.reason
    if result.polished:
        assert result.check.passed


def test_a_polished_plan_is_marked_as_collocation_and_verified_open_loop(paaaa, polished):
    """bridge.collocation_plan marks its knots as collocation points: verify replays the polished
    plan open loop (its held pieces reach the next knot only approximately) and says why."""
    model, _ = paaaa
    assert polished.plan.meta["collocation"]["zoh"] >= 1
    v = verify(model, polished.plan, accuracies=(1e-8,))
    assert not v.feedback and "collocation plan" in v.feedback_note
