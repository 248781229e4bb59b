"""The PAPAA catch: the plan's tail re-optimized into the upright equilibrium (DirectCollocation),
tracked by a time-varying LQR, then held by the upright LQR."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.errors import PlanModelMismatchError
from tspfl_drake.execution import bridged_tvlqr, evaluate
from tspfl_drake.planning import (
    BridgeInfeasibleError,
    Plan,
    PlannerConfig,
    bridge_to_upright,
    plan_reference,
    swingup_meta,
)


@pytest.fixture(scope="module")
def papaa(saved_plan):
    """The diverse PAPAA plan of diagrams/swingup_PAPAA_tvlqr.yaml (saved)."""
    plan = saved_plan("swingup_PAPAA_tvlqr")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    return plant, plan, plan_reference(plant, plan)


@pytest.fixture(scope="module")
def bridge(papaa):
    plant, plan, ref = papaa
    return bridge_to_upright(plant, plan, ref)


@pytest.fixture(scope="module")
def bridged(papaa):
    """The bridge and the TVLQR design along it (the slow checks': the default run designs and
    tracks along a bridge in tests/test_tvlqr_crash.py)."""
    plant, plan, ref = papaa
    return bridged_tvlqr(plant, plan, ref)


def test_bridge_ends_at_rest_upright_within_limits(papaa, bridge, tmp_path):
    plant, plan, _ = papaa
    br = bridge
    assert br.lead_steps in (7, 14, 21) and br.t_start == pytest.approx(
        plan.t_u[len(plan.u) - br.lead_steps]
    )
    # The nominal is continuous where the tail starts and ends straight up at rest.
    eps = 1e-9
    assert np.allclose(br.x.value(br.t_start - eps), br.x.value(br.t_start + eps), atol=1e-6)
    x_end = br.x.value(br.t_end).ravel()
    assert abs(np.cos(x_end[0]) + 1.0) < 1e-9 and np.allclose(x_end[1:], 0.0, atol=1e-9)
    assert br.max_abs_torque <= 0.9 * 2.0 + 1e-6  # the margin left for feedback
    # Up to the tail the bridged plan is the original; it saves and reloads.
    k = len(plan.u) - br.lead_steps
    assert np.array_equal(br.plan.u[:k], plan.u[:k]) and br.plan.meta["bridge"]["lead_steps"]
    back = Plan.load(br.plan.save(tmp_path / "bridged.npz"))
    assert np.array_equal(back.u, br.plan.u) and back.duration == pytest.approx(br.t_end)


@pytest.mark.slow  # a TVLQR design (5-12 s) and 16 s of closed loop per mass
@pytest.mark.parametrize("mass_scale", [1.0, 1.05])
def test_bridged_tvlqr_then_lqr_holds_papaa_upright(papaa, bridged, mass_scale):
    """Without the bridge the LQR holds the PAPAA plan's end for 0.09 s (scenario
    swingup_PAPAA_tvlqr before this change); with it, 10 s, also with 5 % heavier links."""
    br, design = bridged
    assert design.tf == pytest.approx(br.t_end)
    s = evaluate(
        br.plan, "tvlqr", mass_scale=mass_scale, tvlqr=design, balance=True, extra_time=10.0
    )
    assert s["com_angle_error_at_plan_end"] < 1e-3
    assert s["upright_hold_s"] == pytest.approx(10.0, abs=0.02)
    assert s["final_com_angle_error"] < 1e-6


def test_bridge_bad_input_and_infeasible(papaa):
    plant, plan, ref = papaa
    with pytest.raises(ValueError, match="duration"):
        bridge_to_upright(plant, plan, ref, duration=(2.0, 1.0))
    # A tail of at most 0.2 s cannot stop the swinging chain: every lead is infeasible.
    with pytest.raises(BridgeInfeasibleError, match="lead 7") as e:
        bridge_to_upright(plant, plan, ref, lead_steps=(7,), duration=(0.1, 0.2))
    assert e.value.attempts[0]["success"] is False


def test_bridge_refuses_a_model_with_other_limits(papaa):
    """The plan records a 2 N m pendulum; bridging it on an 8 N m model (even with the plan's
    reference, so no re-simulation would notice) raises before any optimization."""
    _, plan, ref = papaa
    spec = robots.paper_pendulum("PAPAA")
    meta = swingup_meta(
        PlannerConfig.preset("tuned", pattern="PAPAA"), SimpleNamespace(stats={}), spec
    )
    strong = robots.make_pendulum_plant(robots.paper_pendulum("PAPAA", torque_limit=8.0))
    with pytest.raises(PlanModelMismatchError, match="made for a 2 N m pendulum"):
        bridge_to_upright(strong, replace(plan, meta=meta), ref)
