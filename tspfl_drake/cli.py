"""The ``tspfl`` command line.

tspfl                      # the main job: default swing-up (PAAAA), see `tspfl swingup -h`
tspfl models               # load every model, print joints/actuators/masses
tspfl swingup [PATTERN] [--out DIR] [--seed S] [--restarts R] [--config FILE]
tspfl run diagrams/NAME.yaml [--meshcat] [--html FILE] [--out DIR] [--duration T]
tspfl diagram diagrams/NAME.yaml --out FILE.svg
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict, replace

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.multibody.plant import MultibodyPlant
from tqdm import tqdm

from tspfl_drake import scenarios
from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.errors import ModelParameterError, TspflError
from tspfl_drake.execution import figures
from tspfl_drake.files import output_dir, write_json
from tspfl_drake.planning.config import PRESETS, PlannerConfig
from tspfl_drake.planning.plan import plan_from_search, swingup_meta
from tspfl_drake.planning.resim import resimulate
from tspfl_drake.planning.swingup import check_restarts, plan_swingup_with_restarts
from tspfl_drake.robots import littledog_sagittal
from tspfl_drake.robots.actuation import joint_pattern, require_actuators
from tspfl_drake.robots.littledog import add_littledog
from tspfl_drake.robots.loading import make_pendulum_plant
from tspfl_drake.robots.pendulum import paper_pendulum, shipped_specs
from tspfl_drake.scenarios.checks import load_planner_config


def models_table(out=None) -> list[dict]:
    """Loads every shipped model and prints a summary table (to ``out``, default the current
    ``sys.stdout``); returns its rows."""
    out = sys.stdout if out is None else out
    rows = []

    def row(name, plant):
        ctx = plant.CreateDefaultContext()
        mass = plant.CalcTotalMass(ctx)
        limits = sorted(
            {plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()}
        )
        rows.append(
            dict(
                model=name,
                pattern=joint_pattern(plant)
                if plant.num_positions() == plant.num_velocities()
                else "floating",
                positions=plant.num_positions(),
                velocities=plant.num_velocities(),
                actuators=plant.num_actuators(),
                mass_kg=round(mass, 6),
                effort_limits=",".join(f"{v:g}" for v in limits) or "-",
            )
        )

    for stem, spec in shipped_specs().items():
        row(f"pendulum/{stem}", make_pendulum_plant(spec))
    try:
        row("littledog/sagittal", littledog_sagittal.make_littledog_sagittal_plant())
        plant = MultibodyPlant(1e-3)
        add_littledog(plant, ground=False)
        plant.Finalize()
        row("littledog/LittleDog (3-D)", plant)
    except ImportError as e:  # pragma: no cover - reported, not fatal, for the table
        print(f"(LittleDog skipped: {e})", file=out)
    keys = list(rows[0])
    widths = {k: max(len(k), *(len(str(r[k])) for r in rows)) for k in keys}
    print("  ".join(k.ljust(widths[k]) for k in keys), file=out)
    for r in rows:
        print("  ".join(str(r[k]).ljust(widths[k]) for k in keys), file=out)
    return rows


def swingup(
    pattern=None,
    *,
    out=None,
    seed=None,
    restarts=0,
    config=None,
    preset="tuned",
    torque_limit=None,
    progress=True,
    stream=None,
) -> dict:
    """Plans a swing-up, verifies it in Drake's Simulator, writes plan.npz/report.json/com.png.

    Returns the report. ``restarts`` retries with the next seeds until a plan is found.
    ``pattern`` and ``seed`` override the config file when given; the config file overrides the
    preset. ``out`` defaults to ``out/swingup_<PATTERN>``. ``torque_limit`` (N m, every
    actuated joint) replaces the paper's 2 N m, e.g. 2 (n/5)² N m for an n-link chain; it is
    recorded in the plan's problem and used by Drake's verification.
    """
    stream = sys.stdout if stream is None else stream
    cfg = PlannerConfig.preset(preset)
    if config:
        cfg = load_planner_config(config, cfg)
    explicit = {k: v for k, v in (("pattern", pattern), ("seed", seed)) if v is not None}
    cfg = replace(cfg, **explicit).validate()
    if torque_limit is not None and not math.isfinite(torque_limit):
        raise ModelParameterError(
            f"--torque-limit must be a finite number of N m, got {torque_limit}"
        )
    check_restarts(restarts)  # before any folder is made
    spec = paper_pendulum(cfg.pattern, torque_limit)  # PendulumSpec validates the sign
    plant = make_pendulum_plant(spec)
    require_actuators(plant, "the swing-up planner")
    # Only now, with every input checked, the output folder (a failed start leaves none).
    out = output_dir(out if out is not None else f"out/swingup_{cfg.pattern}")
    t0 = time.perf_counter()
    bars = []

    def progress_for(c):
        bar = tqdm(
            total=c.depth_limit,
            desc=f"{c.pattern} seed {c.seed}",
            unit="depth",
            disable=not progress,
            file=sys.stderr,
            leave=False,
        )
        bars.append(bar)

        def tick(depth, st):
            bar.update(depth - bar.n)
            bar.set_postfix(
                best=f"{st['best_metric_cost']:.3f}",
                leaves=st["leaves_per_depth"][-1] if st["leaves_per_depth"] else 0,
                rejT=st["rejected_torque"],
                rejJ=st["rejected_joint_limit"],
            )

        return tick

    def on_failure(c, e):
        print(f"seed {c.seed}: {e}", file=stream)

    result, cfg, failures = plan_swingup_with_restarts(
        plant, cfg, restarts, progress_for=progress_for, on_failure=on_failure
    )
    for bar in bars:
        bar.close()
    tried = [f["seed"] for f in failures] + ([cfg.seed] if result is not None else [])
    wall = time.perf_counter() - t0
    report = dict(
        pattern=cfg.pattern,
        torque_limit=spec.torque_limit,
        seed=cfg.seed,
        seeds_tried=tried,
        success=result is not None,
        wall_s=wall,
        failures=failures,
        planner=asdict(cfg),
    )
    if result is None:
        report.update(
            nodes_simulated=int(sum(f["nodes_simulated"] for f in failures)),
            duration_s=0.0,
            max_abs_torque=None,
            final_com_angle_error=None,
            resim=None,
        )
        write_json(out / "report.json", report)
        print(
            f"no plan found for {cfg.pattern} (seeds {tried}); see {out / 'report.json'}",
            file=stream,
        )
        return report
    plan = plan_from_search(plant, result, meta=swingup_meta(cfg, result, spec))
    plan.save(out / "plan.npz")
    rs = resimulate(
        plant,
        plan,
        goal_angle_tol=cfg.goal_angle_tol,
        goal_distance_fraction=cfg.goal_distance_fraction,
    )
    yw = (plan.y[:, 0] + np.pi) % (2 * np.pi) - np.pi
    report.update(
        nodes_simulated=int(
            result.stats["nodes_simulated"] + sum(f["nodes_simulated"] for f in failures)
        ),
        planner_wall_s=float(result.stats["wall_s"]),
        depth=len(plan.u),
        duration_s=plan.duration,
        max_abs_torque=float(np.max(np.abs(plan.u))),
        final_com_angle_error=float(abs(yw[-1])),
        final_com_distance=float(plan.y[-1, 1]),
        resim=rs.summary(),
    )
    write_json(out / "report.json", report)
    # COM angle and length over time, planned vs Drake's re-simulation (like Fig. 4).
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    y_rs = []
    for x in rs.x:
        plant.SetPositionsAndVelocities(ctx, x)
        y_rs.append(task.EvalY(plant, ctx))
    figures.plot_com(
        [
            (f"{cfg.pattern} planned", plan.t, plan.y),
            (f"{cfg.pattern} Drake re-simulation", rs.t, np.array(y_rs)),
        ],
        out / "com.png",
        title=f"{cfg.pattern} swing-up (seed {cfg.seed})",
    )
    print(
        f"{cfg.pattern}: plan found (seed {cfg.seed}, depth {len(plan.u)}, "
        f"{plan.duration:.2f} s of motion, {report['nodes_simulated']} nodes, "
        f"{wall:.2f} s wall); Drake re-simulation "
        f"{'PASSED' if rs.passed else 'FAILED'} (final COM angle error "
        f"{rs.final_com_angle_error:.3f} rad, max |tau| {rs.max_abs_torque:.3f} N m)",
        file=stream,
    )
    print(f"wrote {out / 'plan.npz'}, {out / 'report.json'}, {out / 'com.png'}", file=stream)
    return report


def run_scenario(args) -> int:
    """``tspfl run``: runs a scenario; with ``--meshcat`` live at real time, then waits."""
    meshcat = None
    if args.meshcat or args.html:
        meshcat = Meshcat()
        if args.meshcat:
            print(f"Meshcat: {meshcat.web_url()}", flush=True)
    scenarios.run(
        args.scenario,
        out=args.out,
        meshcat=meshcat,
        html=args.html,
        duration=args.duration,
        realtime=1.0 if args.meshcat else 0.0,
    )
    if args.meshcat and sys.stdin.isatty():
        input("The run is published to Meshcat as an animation; press Enter to quit. ")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="tspfl",
        description="Task-space PFL on Drake. With no "
        "command: plan and verify the default PAAAA swing-up.",
    )
    sub = ap.add_subparsers(dest="command")
    sub.add_parser("models", help="load every model and print a summary table")
    sw = sub.add_parser("swingup", help="plan a swing-up (Algorithms 1+2), verify it in Drake")
    sw.add_argument(
        "pattern",
        nargs="?",
        default=None,
        help="joint pattern (default: the config file's, else PAAAA)",
    )
    sw.add_argument("--out", default=None, help="output folder (default out/swingup_PATTERN)")
    sw.add_argument("--seed", type=int, default=None, help="(default: the config's, else 0)")
    sw.add_argument("--restarts", type=int, default=0, help="retry with the next seeds")
    sw.add_argument("--config", default=None, help="PlannerConfig YAML (yaml_load_typed)")
    sw.add_argument("--preset", default="tuned", choices=sorted(PRESETS))
    sw.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="effort limit of every actuated joint, N m (default: the paper's 2)",
    )
    sw.add_argument("--no-progress", action="store_true")
    rn = sub.add_parser("run", help="run a scenario file (diagrams/*.yaml)")
    rn.add_argument("scenario", help="scenario YAML file")
    rn.add_argument("--out", default=None, help="output folder (default out/<scenario name>)")
    rn.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat")
    rn.add_argument("--html", default=None, help="save a self-contained HTML recording")
    rn.add_argument("--duration", type=float, default=None, help="override simulated time, s")
    dg = sub.add_parser("diagram", help="render a scenario's Drake diagram (GraphViz SVG)")
    dg.add_argument("scenario", help="scenario YAML file")
    dg.add_argument("--out", required=True, help="SVG file to write")
    args = ap.parse_args(argv)
    try:
        if args.command == "models":
            models_table()
            return 0
        if args.command is None:
            rep = swingup("PAAAA", out="out/swingup_PAAAA", restarts=4)
            return 0 if rep["success"] and rep["resim"]["passed"] else 1
        if args.command == "swingup":
            rep = swingup(
                args.pattern,
                out=args.out,
                seed=args.seed,
                restarts=args.restarts,
                config=args.config,
                preset=args.preset,
                torque_limit=args.torque_limit,
                progress=not args.no_progress,
            )
            return 0 if rep["success"] and rep["resim"]["passed"] else 1
        if args.command == "run":
            return run_scenario(args)
        if args.command == "diagram":
            path = scenarios.render_diagram(args.scenario, args.out)
            print(f"wrote {path}")
            return 0
    except (TspflError, ValueError, OSError) as e:
        # Every bad input is one of these (the toolkit's own errors derive from ValueError or
        # OSError where they mean that); a message, not a traceback, and exit status 2.
        print(f"tspfl: error: {e}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    sys.exit(main())
