"""The ``tspfl`` command line.

tspfl                      # the main job: default swing-up (PAAAA), see `tspfl swingup -h`
tspfl models               # load every model, print joints/actuators/masses
tspfl swingup [PATTERN] [--out DIR] [--seed S] [--restarts R] [--config FILE] [--preset P]
             [--torque-limit NM] [--model FILE] [--start X ...] [--jobs N] [--polish]
tspfl run diagrams/NAME.yaml [--meshcat] [--html FILE] [--out DIR] [--duration T]
          [--mass-scale S] [--push T:DV ...]
tspfl diagram diagrams/NAME.yaml --out FILE.svg
tspfl sweep SWEEP.yaml [--scheduler ADDRESS] [--workers N] [--out DIR] [--resume]
tspfl sweep --report DIR
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pydrake.geometry import Meshcat
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake import scenarios
from tspfl_drake.errors import ModelParameterError, SweepError, TspflError
from tspfl_drake.files import Terminated, terminate_as_interrupt
from tspfl_drake.planning.config import PRESETS
from tspfl_drake.rear_up.config import parse_setting
from tspfl_drake.robots import littledog_sagittal
from tspfl_drake.robots.actuation import joint_pattern
from tspfl_drake.robots.littledog import add_littledog
from tspfl_drake.robots.loading import make_pendulum_plant
from tspfl_drake.robots.pendulum import shipped_specs
from tspfl_drake.scenarios import swingup_job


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


def _push(text: str) -> tuple[float, float]:
    """``T:DV`` -> (T, DV): argparse's type for ``--push``."""
    try:
        t, dv = (float(part) for part in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected T:DV (seconds:rad/s), got {text!r}") from None
    return t, dv


def _setting(text: str) -> tuple[str, object]:
    """``PART.FIELD=VALUE`` -> (key, value): argparse's type for ``--set``
    (:func:`~tspfl_drake.rear_up.config.parse_setting`)."""
    try:
        return parse_setting(text)
    except ModelParameterError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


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
        progress=not args.no_progress,
        mass_scale=args.mass_scale,
        pushes=args.push,
        settings=dict(args.set) if args.set else None,
    )
    if args.meshcat and sys.stdin.isatty():
        input("The run is published to Meshcat as an animation; press Enter to quit. ")
    return 0


def run_sweep_command(args) -> int:
    """``tspfl sweep``: runs a sweep file on Dask and prints its summary, or (``--report DIR``)
    rewrites a results folder's report. Exit status 0 once every task has its row."""
    # Imported here, not at the top: Dask's scheduler stack is the slowest import of the
    # command line, and only this command needs it.
    from tspfl_drake import sweeps

    if args.report is not None:
        if args.sweep or args.scheduler or args.workers is not None or args.resume or args.out:
            raise SweepError("--report DIR reads a sweep's results: give it alone")
        paths = sweeps.write_report(args.report)
        rows = sweeps.read_rows(Path(args.report) / "results.csv")
        print(sweeps.summary_markdown(sweeps.summarize(rows)))
        print("wrote " + ", ".join(str(p) for p in paths))
        return 0
    if args.sweep is None:
        raise SweepError("give a sweep file (tspfl sweep SWEEP.yaml) or --report DIR")
    sweep = sweeps.load(args.sweep)
    out = Path(args.out) if args.out else sweeps.default_out(sweep)
    try:
        run = sweeps.run_sweep(
            sweep,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            resume=args.resume,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt as e:
        what = "terminated" if isinstance(e, Terminated) else "interrupted"
        print(
            f"tspfl: {what}; {out / 'results.csv'} holds every task that finished: "
            "--resume runs the others",
            file=sys.stderr,
        )
        return 143 if isinstance(e, Terminated) else 130
    print(sweeps.summary_markdown(sweeps.summarize(sweeps.read_rows(run.results))))
    return 1 if run.lost else 0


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
        help="joint pattern (default: the config file's, else PAAAA; with --model, the file's)",
    )
    sw.add_argument(
        "--out",
        default=None,
        help="output folder (default out/swingup_PATTERN; with --model, out/swingup_STEM)",
    )
    sw.add_argument("--seed", type=int, default=None, help="(default: the config's, else 0)")
    sw.add_argument(
        "--restarts",
        type=int,
        default=None,
        help="retry with the next seeds (default: 0 with --preset; the default strategy's "
        "own otherwise)",
    )
    sw.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="search the seeds in N processes at once (default 1); the lowest verified seed "
        "wins, as serially",
    )
    sw.add_argument("--config", default=None, help="PlannerConfig YAML (yaml_load_typed)")
    sw.add_argument(
        "--preset",
        default=None,
        choices=sorted(PRESETS),
        help="planner preset, for experts (default: the default strategy picks the preset "
        "for the chain and retries seeds until Drake verifies a plan)",
    )
    sw.add_argument(
        "--model",
        default=None,
        metavar="FILE",
        help="swing up your own planar chain: a URDF/SDF path or package:// URL (e.g. "
        "package://drake/examples/acrobot/Acrobot.urdf); the pattern comes from the file",
    )
    sw.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="effort limit of every actuator, N m (N for a prismatic one; default: the "
        "paper's 2, or the model file's limits, which --model needs if the file has none)",
    )
    sw.add_argument(
        "--start",
        type=float,
        nargs="+",
        default=None,
        metavar="X",
        help="plan from this state: the n joint positions, then the n velocities "
        "(default: hanging at rest)",
    )
    sw.add_argument(
        "--polish",
        action="store_true",
        help="re-optimize the verified plan with DirectCollocation + SNOPT from the plan itself "
        "(report.json's polish block, polished_plan.npz if it verifies, overlay in com.png)",
    )
    sw.add_argument(
        "--polish-time-weight",
        type=float,
        default=None,
        metavar="W",
        help="with --polish: the cost is the effort (integral of u^2) + W x the duration "
        "(default 1)",
    )
    sw.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    rn = sub.add_parser("run", help="run a scenario file (diagrams/*.yaml)")
    rn.add_argument("scenario", help="scenario YAML file")
    rn.add_argument("--out", default=None, help="output folder (default out/<scenario name>)")
    rn.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat")
    rn.add_argument("--html", default=None, help="save a self-contained HTML recording")
    rn.add_argument("--duration", type=float, default=None, help="override simulated time, s")
    rn.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    rn.add_argument(
        "--mass-scale",
        type=float,
        default=None,
        metavar="S",
        help="a swing-up's simulated plant only (a model file's too): every body's mass and "
        "inertia times S",
    )
    rn.add_argument(
        "--push",
        action="append",
        default=None,
        type=_push,
        metavar="T:DV",
        help="at simulated time T add DV rad/s to every joint velocity (repeatable)",
    )
    rn.add_argument(
        "--set",
        action="append",
        default=None,
        type=_setting,
        metavar="PART.FIELD=VALUE",
        help="a LittleDog scenario's setting over the file's (repeatable), e.g. "
        "step_goal.lift=0.04",
    )
    dg = sub.add_parser("diagram", help="render a scenario's Drake diagram (GraphViz SVG)")
    dg.add_argument("scenario", help="scenario YAML file")
    dg.add_argument("--out", required=True, help="SVG file to write")
    sp = sub.add_parser("sweep", help="run a sweep over seeds, patterns and settings on Dask")
    sp.add_argument("sweep", nargs="?", default=None, help="sweep YAML file (docs/sweeps.md)")
    sp.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler, tcp://HOST:PORT, whose workers have tspfl_drake installed "
        "(default: a local cluster)",
    )
    sp.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="processes of the local cluster (default: one per core; 0: this process, no Dask)",
    )
    sp.add_argument("--out", default=None, help="results folder (default out/sweep_NAME)")
    sp.add_argument("--resume", action="store_true", help="skip the tasks results.csv holds")
    sp.add_argument("--report", default=None, metavar="DIR", help="only (re)write DIR's report")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = ap.parse_args(argv)
    terminate_as_interrupt()  # SIGTERM cleans up as Ctrl-C does
    try:
        if args.command == "models":
            models_table()
            return 0
        if args.command is None:
            rep = swingup_job.swingup("PAAAA", out="out/swingup_PAAAA")
            return 0 if rep["success"] and rep["resim"]["passed"] else 1
        if args.command == "swingup":
            weight = args.polish_time_weight
            if weight is not None and not args.polish:
                raise ValueError("--polish-time-weight only means something with --polish")
            rep = swingup_job.swingup(
                args.pattern,
                out=args.out,
                seed=args.seed,
                restarts=args.restarts,
                jobs=args.jobs,
                config=args.config,
                preset=args.preset,
                torque_limit=args.torque_limit,
                model=args.model,
                start=args.start,
                polish=args.polish,
                polish_options={} if weight is None else {"time_weight": weight},
                progress=not args.no_progress,
            )
            return 0 if rep["success"] and rep["resim"]["passed"] else 1
        if args.command == "run":
            return run_scenario(args)
        if args.command == "sweep":
            return run_sweep_command(args)
        if args.command == "diagram":
            path = scenarios.render_diagram(args.scenario, args.out)
            print(f"wrote {path}")
            return 0
    except (TspflError, ValueError, OSError) as e:
        # Every bad input is one of these (the toolkit's own errors derive from ValueError or
        # OSError where they mean that); a message, not a traceback, and exit status 2.
        print(f"tspfl: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        # Outputs are staged and moved in together, so an interrupt leaves them as they were.
        what = "terminated" if isinstance(e, Terminated) else "interrupted"
        print(f"tspfl: {what}; the output folder is as it was before this run", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
