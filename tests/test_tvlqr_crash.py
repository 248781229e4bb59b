"""The time-varying LQR design never ends the process (issue 16, item 5).

Drake 1.51's FiniteHorizonLinearQuadraticRegulator segfaulted on PAPAP seed 12's 91-knot catch
bridge: the bridge's last knot is 2.8e-14 beyond the 2 N m limit on both actuators, the plant
clamps such a torque to a constant without derivatives, B(t_f) comes out with no columns and
Drake's K = R⁻¹ (N + S B)ᵀ reads out of bounds (docs/drake_bug_tvlqr.md). design_tvlqr now moves
u0 onto the effort limits first. Every design that could crash runs in a child process here,
whose return code is checked (-11 is SIGSEGV), so a regression fails the test, not the run.
"""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control import TvlqrController, design_tvlqr
from tspfl_drake.control.balance import wrapped_error
from tspfl_drake.control.tvlqr import _within_effort_limits
from tspfl_drake.errors import TvlqrDesignError
from tspfl_drake.planning import Plan
from tspfl_drake.robots.loading import add_pendulum

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location(
    "make_papap_seed12_bridge", HERE / "data" / "make_papap_seed12_bridge.py"
)
fixture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fixture)


def one_link(limit: float = 1.0) -> MultibodyPlant:
    """A continuous 1-dof pendulum with an effort limit (the bug report's plant)."""
    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia.SolidSphereWithMass(1.0, 0.1).Shift([0.0, 0.0, 0.5])
    body = plant.AddRigidBody("link", inertia)
    joint = plant.AddJoint(RevoluteJoint("pin", plant.world_frame(), body.body_frame(), [0, 1, 0]))
    plant.AddJointActuator("motor", joint, effort_limit=limit)
    plant.Finalize()
    return plant


def seed12():
    """The controller's model, the bridged plan and its nominal (x, u, t_start, t_end)."""
    plan = Plan.load(fixture.PLAN)
    return plan.make_plant(), plan, fixture.load_nominal()


def last_second(nominal: dict, seconds: float = 1.0):
    """x, u of the bridge's last ``seconds`` (the instant that crashed Drake is its end)."""
    out = []
    for p in (nominal["x"], nominal["u"]):
        i = p.get_segment_index(nominal["t_end"] - seconds)
        out.append(p.slice(i, p.get_number_of_segments() - i))
    return out


def closed_loop(plan: Plan, design, t0: float, tf: float):
    """The pendulum under TvlqrController(design) from the nominal's state at t0 (the plant
    clamps the torque to its limit); returns the logged states and the largest wrapped error
    from the nominal."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_pendulum(plant, plan.pendulum_spec())
    plant.Finalize()
    ctrl = builder.AddSystem(TvlqrController(design))
    builder.Connect(plant.get_state_output_port(), ctrl.get_input_port())
    builder.Connect(ctrl.get_output_port(), plant.get_actuation_input_port())
    log = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
    sim = Simulator(builder.Build())
    ctx = sim.get_mutable_context()
    ctx.SetTime(t0)
    x0 = design.result.x0
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), x0.value(t0).ravel())
    sim.get_mutable_integrator().set_target_accuracy(1e-8)
    sim.AdvanceTo(tf)
    data = log.FindLog(ctx)
    t, X = data.sample_times(), data.data().T
    err = max(
        float(np.max(np.abs(wrapped_error(x, x0.value(s).ravel(), design.angles))))
        for s, x in zip(t, X)
    )
    return X, err


def _child(case: str) -> None:
    """Runs one case and prints its figures as JSON (called in a child process)."""
    if case == "one_link":
        plant = one_link()
        x0 = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.zeros((2, 2)))
        u0 = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.array([[0.5, 1.0 + 1e-13]]))
        design = design_tvlqr(plant, x0, u0, final_cost="running")
        print(json.dumps(dict(K=design.gain(1.0).tolist())))
        return
    model, plan, nominal = seed12()
    x, u = last_second(nominal) if case == "tail" else (nominal["x"], nominal["u"])
    design = design_tvlqr(model, x, u)
    X, err = closed_loop(plan, design, design.t0, design.tf)
    K = [design.gain(t) for t in np.linspace(design.t0, design.tf, 200)]
    print(
        json.dumps(
            dict(
                t0=design.t0,
                tf=design.tf,
                wall_s=design.wall_s,
                K_finite=bool(np.all(np.isfinite(K))),
                K_max=float(np.max(np.abs(K))),
                x_finite=bool(np.all(np.isfinite(X))),
                max_error=err,
                end_error=float(np.max(np.abs(X[-1] - x.value(design.tf).ravel()))),
                u_max=float(
                    np.max(
                        np.abs(
                            design.result.u0.vector_values(np.linspace(design.t0, design.tf, 2001))
                        )
                    )
                ),
            )
        )
    )


def run_child(case: str, timeout: float) -> dict:
    done = subprocess.run(
        [sys.executable, __file__, case], capture_output=True, text=True, timeout=timeout
    )
    signal = f" (signal {-done.returncode})" if done.returncode < 0 else ""
    assert done.returncode == 0, (
        f"the {case} design ended its process with {done.returncode}{signal}:\n"
        f"{done.stderr[-3000:]}"
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_one_link_nominal_beyond_its_limit_designs():
    """u0 1e-13 beyond the only actuator's limit at t_f: Drake alone segfaults."""
    r = run_child("one_link", timeout=120)
    assert np.all(np.isfinite(r["K"]))


def test_seed12_tail_designs_and_tracks():
    """The last second of PAPAP seed 12's bridge, whose end crashed the design."""
    r = run_child("tail", timeout=300)
    assert r["K_finite"] and r["x_finite"], r
    assert r["u_max"] <= 2.0, r
    # Started on the nominal, the nominal model tracks it to ~1e-2 rad (the collocation's
    # cubic interpolation is not exactly the plant's motion between knots).
    assert r["max_error"] < 0.05 and r["end_error"] < 0.01, r


@pytest.mark.slow
def test_seed12_bridge_designs_and_tracks():
    """The whole 12.6 s bridged PAPAP seed 12 plan (bench_catch's case, 1-2 minutes): the
    design completes and the closed loop along it stays finite. It does not hold the plan: even
    on the nominal model the chain leaves it (about 47 in the largest wrapped state error), as
    most PAPAP catches do (docs/known_limits.md); that is the catch's limit, not this fix's."""
    r = run_child("full", timeout=1200)
    assert r["tf"] == pytest.approx(fixture.load_nominal()["t_end"])
    assert r["K_finite"] and r["x_finite"] and np.isfinite(r["max_error"]), r
    assert r["u_max"] <= 2.0, r


@pytest.mark.slow  # 25-30 s of Drake's integrator shrinking its step before it gives up
def test_plain_riccati_form_that_fails_says_so():
    """The plain Riccati form's S on the bridge grows until Drake's integrator cannot take a
    step: the design raises a TvlqrDesignError that names the square-root form, instead of
    Drake's RuntimeError. Its last 4 s suffice (S grows from the end backward); the default
    square-root form designs the same stretch."""
    model, _, nominal = seed12()
    x, u = last_second(nominal, 4.0)
    with pytest.raises(
        TvlqrDesignError, match="plain Riccati form failed .*step smaller than minimum.*square-root"
    ):
        design_tvlqr(model, x, u, riccati_form="plain")
    design = design_tvlqr(model, x, u)
    assert design.tf == pytest.approx(nominal["t_end"]) and np.all(
        np.isfinite(design.gain(design.t0))
    )


def test_nominal_is_clamped_like_the_plant_clamps_it():
    """The seed-12 bridge's u0 moved onto the 2 N m limits: equal to the plant's clamp of it
    to within the margin; the planner's zero-order-hold torques and a bridge with a torque
    margin are handed to Drake untouched (the same object)."""
    model, plan, nominal = seed12()
    u = nominal["u"]
    v = _within_effort_limits(model, u)
    assert v is not u
    ts = np.r_[np.linspace(u.start_time(), u.end_time(), 5001), u.get_segment_times()]
    raw, new = u.vector_values(ts), v.vector_values(ts)
    assert np.max(np.abs(raw)) > 2.0 and np.max(np.abs(new)) <= 2.0
    np.testing.assert_allclose(new, np.clip(raw, -2.0, 2.0), rtol=0, atol=1e-13)
    held = PiecewisePolynomial.ZeroOrderHold(plan.t_u, np.vstack([plan.u, plan.u[-1:]]).T)
    assert _within_effort_limits(model, held) is held
    inside = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.array([[1.8, -1.8], [0.0, 1.0]]))
    assert _within_effort_limits(model, inside) is inside


def test_linear_piece_crossing_the_limit_is_split_at_the_crossing():
    plant = one_link()
    u = PiecewisePolynomial.FirstOrderHold([0.0, 1.0, 2.0], np.array([[0.5, -3.0, 2.5]]))
    v = _within_effort_limits(plant, u)
    ts = np.linspace(0.0, 2.0, 401)
    np.testing.assert_allclose(
        v.vector_values(ts), np.clip(u.vector_values(ts), -1, 1), rtol=0, atol=1e-13
    )
    assert v.get_segment_times()[1] == pytest.approx(1.5 / 3.5)  # where 0.5 → -3 crosses -1


def test_bad_nominals_raise_before_drake_runs():
    plant = one_link()
    x0 = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.zeros((2, 2)))
    cubic = PiecewisePolynomial.CubicShapePreserving([0.0, 0.5, 1.0], np.array([[0, 1.5, 0]]), True)
    with pytest.raises(TvlqrDesignError, match="degree-3"):
        design_tvlqr(plant, x0, cubic, final_cost="running")
    nan = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.array([[0.0, math.nan], [0, 0]]))
    u0 = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.zeros((1, 2)))
    with pytest.raises(TvlqrDesignError, match="x0 is not finite"):
        design_tvlqr(plant, nan, u0, final_cost="running")


if __name__ == "__main__":
    _child(sys.argv[1])
