"""Drake's own answer to the Acrobot swing-up beside ours, at the same 8 N m on the elbow.

Both run on the same MultibodyPlant (``drake/examples/acrobot/Acrobot.urdf``, damping 0.1) from
the same hanging start, simulated by Drake's Simulator for ``--horizon`` s:

- **Spong**: ``pydrake.examples.AcrobotSpongController`` (energy shaping + collocated PD, LQR
  near the top; the underactuated course's controller) with its output through a
  ``Saturation`` at ±8 N m. At the exact hanging rest its law commands nothing (the bottom is
  an equilibrium of the energy-shaping loop), so it is also run from small nudges of the
  shoulder (``--nudges``).
- **ours**: the swing-up planned in the collocated task space (``model`` preset, seeds from 0
  with restarts), its tail bridged into the upright equilibrium (DirectCollocation + SNOPT),
  the time-varying LQR along plan + tail, then the upright LQR
  (``diagrams/drake_acrobot.yaml``'s pipeline).

Per run: the time until the pendulum's COM is within 0.1 rad of upright and stays there to the
end of the horizon, max |u|, the control effort ∫u² dt, and the wall time (planning, bridge
and design included for ours). The table goes to the ``bench_drake_acrobot/spong`` section
of ``docs/results.md`` (see ``benchmarks/results.py``).

    python benchmarks/bench_drake_acrobot.py [--seeds 5] [--horizon 30] [--nudges 0 1e-3 0.1]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import results
from pydrake.examples import AcrobotSpongController
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Saturation

from tspfl_drake.control.task_space import ComAngleLength, TaskOutput
from tspfl_drake.execution import bridged_tvlqr
from tspfl_drake.execution.plan_tracking import build_plan_tracking, simulate_plan_tracking
from tspfl_drake.planning import (
    PlannerConfig,
    plan_from_search,
    plan_swingup_with_restarts,
    swingup_meta,
)
from tspfl_drake.robots import ModelFile, add_model_file, joint_pattern, load_model

ACROBOT = "package://drake/examples/acrobot/Acrobot.urdf"
LIMIT = 8.0
TOL = 0.1


def upright_from(t: np.ndarray, error: np.ndarray, tol: float = TOL) -> float | None:
    """The time from which ``error`` stays within ``tol`` to the end (None if it ends outside)."""
    out = np.flatnonzero(np.asarray(error) > tol)
    if out.size == 0:
        return float(t[0])
    if out[-1] == len(t) - 1:
        return None
    return float(t[out[-1] + 1])


def effort(t: np.ndarray, u: np.ndarray) -> float:
    """∫u² dt of the logged (held) torques."""
    u = np.asarray(u, dtype=float).reshape(len(t), -1)
    return float(np.sum(np.sum(u[:-1] ** 2, axis=1) * np.diff(t)))


def spong(x0, horizon: float) -> dict:
    """Drake's AcrobotSpongController, saturated at ±LIMIT, on the URDF's plant from ``x0``."""
    t0 = time.perf_counter()
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_model_file(plant, ModelFile(ACROBOT, LIMIT))
    plant.Finalize()
    ctrl = builder.AddSystem(AcrobotSpongController())
    sat = builder.AddSystem(Saturation([-LIMIT], [LIMIT]))
    builder.Connect(plant.get_state_output_port(), ctrl.get_input_port(0))
    builder.Connect(ctrl.get_output_port(0), sat.get_input_port())
    builder.Connect(sat.get_output_port(), plant.get_actuation_input_port())
    y = builder.AddSystem(TaskOutput(plant, ComAngleLength(plant)))
    builder.Connect(plant.get_state_output_port(), y.get_input_port())
    ylog = LogVectorOutput(y.GetOutputPort("y"), builder, 0.01)
    ulog = LogVectorOutput(sat.get_output_port(), builder, 0.01)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), x0)
    sim.get_mutable_integrator().set_target_accuracy(1e-8)
    sim.AdvanceTo(horizon)
    yl, ul = ylog.FindLog(ctx), ulog.FindLog(ctx)
    t = yl.sample_times()
    err = np.abs((yl.data()[0] + math.pi) % (2 * math.pi) - math.pi)
    u = ul.data().T
    return dict(
        upright_s=upright_from(t, err),
        max_abs_u=float(np.max(np.abs(u))),
        effort=effort(t, u),
        wall_s=time.perf_counter() - t0,
    )


def ours(seed: int, horizon: float, restarts: int) -> dict:
    """Plan + bridge + TVLQR + LQR catch from the hanging rest (seeds ``seed``.. with
    restarts), on the same URDF."""
    t0 = time.perf_counter()
    source = ModelFile(ACROBOT, LIMIT)
    plant = load_model(source)
    cfg = PlannerConfig.preset("model", pattern=joint_pattern(plant), seed=seed)
    result, used, failures = plan_swingup_with_restarts(plant, cfg, restarts)
    if result is None:
        return dict(seed=seed, outcome=f"no plan (seeds {seed}..{seed + restarts})")
    plan = plan_from_search(
        plant, result, meta=swingup_meta(used, result, model=source, plant=plant)
    )
    t_plan = time.perf_counter() - t0
    br, design = bridged_tvlqr(plant, plan)
    systems = build_plan_tracking(plan=br.plan, mode="tvlqr", tvlqr=design, balance=True)
    run = simulate_plan_tracking(systems, horizon)
    return dict(
        seed=used.seed,
        plan_s=plan.duration,
        bridge_end_s=br.t_end,
        upright_s=upright_from(run.t, run.com_angle_error),
        max_abs_u=float(np.max(np.abs(run.u))),
        effort=effort(run.t, run.u),
        planning_wall_s=t_plan,
        wall_s=time.perf_counter() - t0,
    )


def _s(x, fmt=".2f") -> str:
    return "never" if x is None else format(x, fmt)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="our planner's first seeds 0..N-1")
    ap.add_argument("--restarts", type=int, default=4, help="next seeds tried on a failure")
    ap.add_argument("--horizon", type=float, default=30.0, help="simulated time, s")
    ap.add_argument(
        "--nudges",
        type=float,
        nargs="+",
        default=[0.0, 1e-3, 1e-2, 0.05, 0.1],
        help="initial shoulder angles (rad) for Spong's controller",
    )
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows = []
    print("controller, start, upright from (s), max|u| (N m), ∫u² dt (N² m² s), wall (s)")
    for nudge in args.nudges:
        r = spong(np.array([nudge, 0.0, 0.0, 0.0]), args.horizon)
        start = "hanging at rest" if nudge == 0 else f"shoulder at {nudge:g} rad"
        row = [
            "Spong (AcrobotSpongController, saturated)",
            start,
            _s(r["upright_s"]),
            f"{r['max_abs_u']:.2f}",
            f"{r['effort']:.0f}",
            f"{r['wall_s']:.2f}",
        ]
        print(", ".join(row), flush=True)
        rows.append(row)
    for seed in range(args.seeds):
        r = ours(seed, args.horizon, args.restarts)
        if "outcome" in r:
            row = [f"ours, seed {seed}", "hanging at rest", r["outcome"], "", "", ""]
        else:
            row = [
                f"ours: plan + bridge + TVLQR + LQR (seed {r['seed']}; plan {r['plan_s']:.2f} s, "
                f"bridge to {r['bridge_end_s']:.2f} s)",
                "hanging at rest",
                _s(r["upright_s"]),
                f"{r['max_abs_u']:.2f}",
                f"{r['effort']:.0f}",
                f"{r['wall_s']:.2f} (planning {r['planning_wall_s']:.2f})",
            ]
        print(", ".join(row), flush=True)
        rows.append(row)
    body = (
        f"Drake's `Acrobot.urdf` at ±{LIMIT:g} N m on the elbow, {args.horizon:g} s simulated. "
        "'upright from' is the time after which the pendulum's COM stays within 0.1 rad of "
        "upright to the end ('never': it ends outside). Effort is ∫u² dt.\n\n"
        + results.table(
            [
                "controller",
                "start",
                "upright from (s)",
                "max abs u (N m)",
                "effort (N² m² s)",
                "wall (s)",
            ],
            rows,
        )
    )
    results.write_section(
        page,
        "bench_drake_acrobot/spong",
        "Drake's Acrobot: Spong's energy-shaping controller vs plan + catch",
        body,
    )


if __name__ == "__main__":
    main()
