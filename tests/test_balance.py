"""The catch at the top (tspfl_drake.control.balance, execution.catch): the upright LQR, its
controllability through passive joints, and what it can and cannot hold."""

import math

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.control import balance
from tspfl_drake.errors import NonFiniteStateError
from tspfl_drake.execution import build_plan_tracking, simulate_balance, simulate_plan_tracking
from tspfl_drake.planning import resimulate


@pytest.mark.parametrize("pattern", ["AAAAA", "PAAAA", "PAPAA", "PAPAP", "PPPPA", "P" + "A" * 9])
def test_upright_linearization_is_controllable(pattern):
    plant = robots.make_pendulum_plant(pattern)
    lqr = balance.upright_lqr(plant)
    # Drake's linearization at the upright straight pose: an unstable equilibrium ...
    assert np.max(np.linalg.eigvals(lqr.A).real) > 1.0
    # ... controllable even through passive joints (all 2n directions; the Krylov matrix's
    # numerical rank is 18 of 20 at 10 links) ...
    assert lqr.controllability_rank == 2 * plant.num_positions() and lqr.controllable
    # ... and stabilized by the LQR gain.
    assert np.max(lqr.closed_loop_poles.real) < 0


def test_controllability_rank_finds_uncontrollable_modes():
    """The rank against systems whose controllable subspace is known."""
    rank = balance.controllability_rank
    A = np.diag([1.0, 2.0, -3.0])
    assert rank(A, np.array([[1.0], [1.0], [1.0]])) == 3
    assert rank(A, np.array([[1.0], [0.0], [1.0]])) == 2
    assert rank(A, np.zeros((3, 1))) == 0
    assert rank(np.zeros((3, 3)), np.zeros((3, 1))) == 0
    # Two decoupled identical modes and one input: only one direction is reachable.
    assert rank(np.eye(2), np.array([[1.0], [1.0]])) == 1
    # Jordan blocks: driven through the velocity, a double integrator is controllable; through
    # the position only that direction is reached.
    assert rank(np.array([[0.0, 1.0], [0.0, 0.0]]), [[0.0], [1.0]]) == 2
    assert rank(np.array([[0.0, 1.0], [0.0, 0.0]]), [[1.0], [0.0]]) == 1
    # Complex eigenvalues (an oscillator) and a decoupled third state.
    osc = np.array([[0.0, 1.0, 0.0], [-4.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    assert rank(osc, [[1.0], [0.0], [0.0]]) == 2
    # Agrees with Drake's Krylov matrix where that is well conditioned (5 links) ...
    from pydrake.systems.primitives import ControllabilityMatrix, LinearSystem

    lqr = balance.upright_lqr(robots.make_pendulum_plant("PAPAA"))
    krylov = ControllabilityMatrix(LinearSystem(lqr.A, lqr.B, np.eye(10), np.zeros((10, 3))))
    assert rank(lqr.A, lqr.B) == np.linalg.matrix_rank(krylov) == 10
    # ... and has margin at 10 links, where the Krylov matrix's numerical rank is 18.
    lqr = balance.upright_lqr(robots.make_pendulum_plant("P" + "A" * 9))
    assert rank(lqr.A, lqr.B, tol=1e-4) == 20


def test_balance_controller_clamps_and_wraps():
    plant = robots.make_pendulum_plant("PAAAA")
    lqr = balance.upright_lqr(plant)
    ctrl = balance.BalanceController(lqr)
    ctx = ctrl.CreateDefaultContext()
    x = lqr.x_star.copy()
    x[1] = 0.5  # far from upright: the LQR asks for more than 2 N m
    ctrl.get_input_port().FixValue(ctx, x)
    u = ctrl.get_output_port().Eval(ctx)
    assert np.max(np.abs(u)) == pytest.approx(2.0) and np.all(np.abs(u) <= 2.0)
    # Upright modulo 2π is the same upright: zero torque at q1 = π + 2π and q1 = -π.
    for q1 in (3 * math.pi, -math.pi):
        x = lqr.x_star.copy()
        x[0] = q1
        ctrl.get_input_port().FixValue(ctx, x)
        np.testing.assert_allclose(ctrl.get_output_port().Eval(ctx), 0.0, atol=1e-9)
    # A NaN or inf in the state is an error naming the entry, not a NaN or saturated torque.
    for bad in (math.nan, math.inf):
        x = lqr.x_star.copy()
        x[3] = bad
        ctrl.get_input_port().FixValue(ctx, x)
        with pytest.raises(NonFiniteStateError, match=r"non-finite entries at indices \[3\]"):
            ctrl.get_output_port().Eval(ctx)


def test_lqr_catches_the_aaaaa_plan_and_holds_it_up(saved_plan):
    """AAAAA: from the plan's actual end state (Drake re-simulation), the switch to LQR keeps
    the COM within 0.1 rad of upright for the full 10 s, within the torque limit."""
    plan = saved_plan("swingup_AAAAA")  # the catch preset's plan of that scenario
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    systems = build_plan_tracking(plan=plan, mode="joint", balance=True)
    run = simulate_plan_tracking(systems, plan.duration + 10.0)
    s = run.summary([2.0] * 5, plan.duration)
    assert s["upright_hold_s"] == pytest.approx(10.0, abs=0.02)
    assert s["final_com_angle_error"] < 1e-3
    # The chain ends straight and at rest.
    n = plant.num_positions()
    err = balance.wrapped_error(run.x[-1], balance.upright_state(plant), n)
    assert np.max(np.abs(err)) < 1e-3


def test_lqr_holds_states_inside_its_region_and_drops_those_outside():
    """The catch's mechanism: the upright LQR's cost-to-go x̃ᵀSx̃ estimates its region of
    attraction under 2 N m. A PAAAA state near upright (low cost) is held for 5 s; the same
    pose with the COM turning at 2.5 rad/s, as a plan can reach the goal, costs far more and
    falls within a second."""
    plant = robots.make_pendulum_plant("PAAAA")
    lqr = balance.upright_lqr(plant)
    near = balance.upright_state(plant)
    near[:3] += [0.05, 0.05, -0.05]
    fast = balance.upright_state(plant)
    fast[5] = 2.5
    cost = {}
    for name, x0 in (("near", near), ("fast", fast)):
        e = balance.wrapped_error(x0, lqr.x_star, 5)
        cost[name] = float(e @ lqr.S @ e)
    assert cost["near"] < 12.0 < cost["fast"], cost
    t, x, u = simulate_balance("PAAAA", near, 5.0, lqr=lqr)
    err = balance.com_angle_error(plant, x)
    assert balance.hold_time(t, err) == pytest.approx(5.0, abs=0.02)
    assert err[-1] < 1e-4 and np.max(np.abs(u)) <= 2.0
    t, x, u = simulate_balance("PAAAA", fast, 3.0, lqr=lqr)
    assert balance.hold_time(t, balance.com_angle_error(plant, x)) < 1.0
    assert np.max(np.abs(u)) <= 2.0  # it tried at the limit


def test_catch_preset_plan_is_held_up_by_lqr(saved_plan):
    """PAAAA with the "catch" preset (diagrams/swingup_PAAAA.yaml: a goal inside the LQR's
    region of attraction): the plan passes Drake's re-simulation, ends with LQR cost-to-go
    <= 12, and TS-PFL tracking followed by the LQR keeps the COM within 0.1 rad of upright for
    10 s within the 2 N m limit."""
    plan = saved_plan("swingup_PAAAA")
    plant = robots.make_pendulum_plant(plan.pendulum_spec())
    assert plan.meta["planner"]["goal_lqr_cost_max"] == 12.0
    rs = resimulate(plant, plan)
    assert rs.passed
    lqr = balance.upright_lqr(plant)
    e = balance.wrapped_error(rs.x[-1], lqr.x_star, 5)
    assert e @ lqr.S @ e <= 12.0 + 1e-6
    systems = build_plan_tracking(plan=plan, mode="task", balance=True)
    run = simulate_plan_tracking(systems, plan.duration + 10.0)
    s = run.summary([2.0] * 4, plan.duration)
    assert s["upright_hold_s"] == pytest.approx(10.0, abs=0.02)
    assert s["final_com_angle_error"] < 1e-3
    assert s["max_abs_torque"] <= 2.0
