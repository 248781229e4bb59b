"""TaskSpacePFL cost (prints figures; nothing asserted on time).

1. Wall time to simulate PAAAA under TaskSpacePFL + task-space PD in Drake's Simulator (torque
   unconstrained, COM angle+length task tracking the y(t) of a planned swing-up, up to
   ``--duration`` s), against the target "faster than real time".
2. Microseconds per controller evaluation (the `actuation` output, cache invalidated by a new
   state each time, ``--evals`` of them), for every pattern of the paper and the Acrobot.

The tables go to the ``bench_pfl/cost`` section of ``docs/results.md`` (see
``benchmarks/results.py``).

    python benchmarks/bench_pfl.py [--duration 10]      # quick check: --duration 0.5 --evals 200
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import results
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control.pfl import TaskSpacePFL
from tspfl_drake.control.task_space import ComAngleLength, TipAngle
from tspfl_drake.execution.task_tracking import build_task_tracking
from tspfl_drake.planning import PlannerConfig, plan_from_search, plan_swingup
from tspfl_drake.robots import PendulumSpec, make_pendulum_plant

SECTION = "bench_pfl/cost"
PATTERNS = ("PA", "AAAAA", "PAAAA", "PAPAA", "PAPAP")


def unlimited(pattern):
    return PendulumSpec(pattern=pattern, torque_limit=math.inf)


def simulate_tracking(duration: float):
    """Tracks the task trajectory y(t) of a planned PAAAA swing-up (seed 0) with TS-PFL + PD.

    Unconstrained torque: the paper notes that free TS-PFL on a swinging chain demands large
    torques and spins links; a planned y(t) is a trajectory the chain can follow. Simulates
    min(duration, plan duration) seconds. Returns ``(simulated s, wall s, tracking RMS,
    integrator steps)``.
    """
    plant = make_pendulum_plant("PAAAA")
    plan = plan_from_search(plant, plan_swingup(plant, PlannerConfig.preset("tuned")), meta={})
    yd = PiecewisePolynomial.CubicShapePreserving(
        plan.t, plan.y.T, zero_end_point_derivatives=False
    )
    sys = build_task_tracking(
        spec=unlimited("PAAAA"),
        task_factory=ComAngleLength,
        y_desired=yd,
        kp=25.0,
        kd=10.0,
        wrap_angles=(0,),
    )
    sim = Simulator(sys.diagram)
    ctx = sim.get_mutable_context()
    sys.plant.SetPositionsAndVelocities(sys.plant.GetMyMutableContextFromRoot(ctx), plan.x[0])
    sim.get_mutable_integrator().set_target_accuracy(1e-4)
    sim.Initialize()
    T = min(duration, float(plan.t[-1]))
    t0 = time.perf_counter()
    sim.AdvanceTo(T)
    wall = time.perf_counter() - t0
    log = sys.y_log.FindLog(ctx)
    err = log.data() - np.array([yd.value(ti).ravel() for ti in log.sample_times()]).T
    steps = sim.get_integrator().get_num_steps_taken()
    return T, wall, float(np.sqrt(np.mean(err**2))), steps


def per_eval_us(pattern: str, reps: int = 2000) -> float:
    """Microseconds per evaluation of the controller's ``actuation`` output (COM angle + length
    task; the tip angle for the two-link Acrobot)."""
    plant = make_pendulum_plant(unlimited(pattern))
    task = ComAngleLength(plant) if pattern != "PA" else TipAngle(plant)
    ctrl = TaskSpacePFL(plant, task)
    ctx = ctrl.CreateDefaultContext()
    rng = np.random.default_rng(0)
    n = plant.num_positions()
    states = rng.uniform(-1.0, 1.0, (reps, 2 * n))
    ctrl.GetInputPort("v_desired").FixValue(ctx, np.ones(task.p))
    port = ctrl.GetInputPort("state")
    out = ctrl.GetOutputPort("actuation")
    t0 = time.perf_counter()
    for x in states:
        port.FixValue(ctx, x)
        out.Eval(ctx)
    return 1e6 * (time.perf_counter() - t0) / reps


def markdown(tracking, evals: dict, reps: int) -> str:
    """The results page's tables."""
    T, wall, rms, steps = tracking
    return "\n".join(
        [
            "PAAAA under TaskSpacePFL + TaskSpacePD (torque unconstrained) tracking the COM "
            "task trajectory of a planned swing-up (tuned preset, seed 0) in Drake's Simulator "
            "(target accuracy 1e-4):",
            "",
            results.table(
                (
                    "simulated s",
                    "wall s",
                    "real-time factor",
                    "integrator steps",
                    "tracking RMS",
                ),
                [(f"{T:.2f}", f"{wall:.2f}", f"{T / wall:.2f}x", steps, f"{rms:.2e}")],
            ),
            "",
            f"Controller cost per evaluation (the `actuation` output on a new state, mean of "
            f"{reps}; COM angle + length task, tip angle for PA):",
            "",
            results.table(
                ("pattern", "us per evaluation"),
                [(p, f"{us:.1f}") for p, us in evals.items()],
            ),
        ]
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s (at most the plan)")
    ap.add_argument("--evals", type=int, default=2000, help="controller evaluations per pattern")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    tracking = simulate_tracking(args.duration)
    T, wall, rms, steps = tracking
    print(
        f"PAAAA TaskSpacePFL + TaskSpacePD tracking a planned swing-up, {T:.2f} s simulated: "
        f"{wall:.2f} s wall (real-time factor {T / wall:.2f}x; target > 1x), {steps} "
        f"integrator steps, tracking RMS {rms:.2e}"
    )
    evals = {}
    for pattern in PATTERNS:
        evals[pattern] = per_eval_us(pattern, args.evals)
        print(f"{pattern:6} controller evaluation: {evals[pattern]:7.1f} µs")
    results.write_section(
        page,
        SECTION,
        "TaskSpacePFL: cost per evaluation and real-time factor",
        markdown(tracking, evals, args.evals),
    )


if __name__ == "__main__":
    main()
