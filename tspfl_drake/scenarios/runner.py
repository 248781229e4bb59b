"""Running a scenario (``tspfl run``) and drawing its diagram (``tspfl diagram``)."""

import dataclasses
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from pydrake.systems.framework import EventStatus
from tqdm import tqdm

from tspfl_drake.errors import MissingDependencyError, OutputPathError, ScenarioError
from tspfl_drake.execution import recording
from tspfl_drake.files import (
    atomic_write,
    check_output_dir,
    output_dir,
    publish,
    require_replaceable,
    save_npz,
    software,
    write_json,
)
from tspfl_drake.scenarios.builders import build
from tspfl_drake.scenarios.checks import (
    LITTLEDOG_EXPERIMENTS,
    RUN_OUTPUTS,
    check_log_fits,
    check_perturbation,
    load,
    validate_settings,
)
from tspfl_drake.scenarios.plots import plot
from tspfl_drake.scenarios.schema import (
    LittleDogBoundExperiment,
    LittleDogRearUpExperiment,
    Push,
    SwingupExperiment,
)
from tspfl_drake.values import is_real_number


def run(
    path,
    *,
    out=None,
    meshcat=None,
    html=None,
    duration=None,
    realtime: float = 0.0,
    progress: bool = True,
    stream=None,
    mass_scale=None,
    pushes=None,
    settings=None,
) -> dict:
    """Runs the scenario file ``path``; writes DIR/report.json, DIR/log.npz (+ figure, HTML).

    Args:
      out: output folder (default ``out/<scenario name>``).
      meshcat: a Meshcat to draw into while simulating (the library never starts one; the CLI
        does); the run is also published to it as a replayable animation.
      html: write a self-contained HTML recording of the run there.
      duration: override the simulated time (smoke tests).
      realtime: Simulator target real-time rate (0 = as fast as possible).
      progress: show the simulated time against the duration while it runs (stderr).
      mass_scale, pushes: override a swing-up's ``perturbation`` (the simulated plant's link
        masses; ``(t, dv)`` velocity jumps), e.g. from ``tspfl run --mass-scale --push``.
      settings: a LittleDog scenario's ``settings`` over the file's (``{"part.field": value}``,
        e.g. from ``tspfl run --set``), checked as the file's are.
    Returns the report dict.
    Raises:
      ScenarioError: a bad scenario file or override, or a duration whose log cannot fit in
        memory; nothing is written then.
    """
    stream = sys.stdout if stream is None else stream
    path = Path(path)
    sc = load(path)
    if mass_scale is not None or pushes is not None:
        sc = _perturbed(sc, path, mass_scale, pushes)
    if settings:
        sc = _with_settings(sc, path, settings)
    if duration is not None and not (
        is_real_number(duration) and math.isfinite(duration) and duration > 0
    ):
        raise ScenarioError(
            f"{path}: the duration override must be a positive number of seconds, got {duration!r}"
        )
    if html is not None and meshcat is None:
        raise ValueError("an HTML recording needs a Meshcat: run(..., meshcat=Meshcat(), html=...)")
    # Checked now, created once the run has succeeded: a refused or failed run makes no folder,
    # and a file in the way is reported before minutes of planning, not after.
    out = check_output_dir(out if out is not None else Path("out") / (sc.name or path.stem))
    for name in RUN_OUTPUTS:  # a folder or device in the way is refused before the run
        require_replaceable(out / name)
    if html is not None:  # before the run, so a long simulation is not lost at the end
        try:
            check_output_dir(Path(html).parent)
            require_replaceable(Path(html))
        except OutputPathError as e:
            raise OutputPathError(f"--html {html}: {e}") from None
    if duration is not None and not isinstance(sc.experiment, LittleDogRearUpExperiment):
        check_log_fits(duration, sc.record.publish_period, _positions(sc), "--duration")
    b = build(sc, path, meshcat=meshcat, stream=stream)
    T = float(duration) if duration is not None else b.duration
    T = None if math.isinf(T) else T  # runs to its own end (LittleDog)
    if T is not None and b.plant is not None:
        check_log_fits(T, sc.record.publish_period, b.plant.num_positions(), f"{path}: the run")
    bar = tqdm(
        total=T,
        desc=sc.name or path.stem,
        unit="s",
        unit_scale=False,
        bar_format=(
            "{desc}: {n:.2f}/{total:.2f} s simulated [{elapsed}<{remaining}]"
            if T is not None
            else "{desc}: {n:.2f} s simulated [{elapsed}]"  # runs to its own end
        ),
        disable=not progress,
        file=sys.stderr,
        leave=False,
        mininterval=0.5,
    )

    def monitor(context):
        bar.update(context.get_time() - bar.n)
        return EventStatus.Succeeded()

    def on_simulator(sim):
        if realtime > 0:
            sim.set_target_realtime_rate(realtime)
        if not bar.disable:
            sim.set_monitor(monitor)

    if meshcat is not None:
        ext = b.extent
        if isinstance(sc.experiment, LittleDogBoundExperiment):  # it walks ahead, along +x
            recording.set_planar_camera(meshcat, xlim=(-0.25, 0.6), zlim=(-0.02, 0.42))
        elif b.plant is None:  # LittleDog: side view of the robot around the back feet
            recording.set_planar_camera(meshcat, xlim=(-0.38, 0.38), zlim=(-0.02, 0.42))
        else:
            recording.set_planar_camera(meshcat, xlim=(-ext, ext), zlim=(-ext, ext))
        vis = (
            None
            if callable(b.diagram)  # LittleDog: its visualizer lives in the run's own diagram
            else next(
                (s for s in b.diagram.GetSystems() if type(s).__name__.startswith("MeshcatVis")),
                None,
            )
        )
        # The recording is published to Meshcat here and saved as HTML only once the run's
        # other outputs are in place (below): a run that fails leaves no new HTML beside them.
        with bar, recording.record_html(meshcat, vis, None):
            report, arrays = b.run(T, on_simulator)
    else:
        with bar:
            report, arrays = b.run(T, on_simulator)
    plan = arrays.pop("_plan", None)
    planned = arrays.pop("_planned", None)
    report = dict(scenario=sc.name or path.stem, file=str(path), **report, software=software())
    if html is not None:
        report["html"] = str(html)
    report["warnings"] = run_warnings(sc, report)
    # Every output is prepared in a staging folder inside ``out`` and then moved in together,
    # report.json last: a failure while writing leaves the previous run's files as they were.
    output_dir(out)
    with tempfile.TemporaryDirectory(dir=out, prefix=".staging-") as tmp:
        stage = Path(tmp)
        save_npz(stage / "log.npz", **arrays)
        names = ["log.npz"]
        if planned is not None:  # the planner's plan (before any bridge), for plan_file
            planned.save(stage / "plan.npz")
            names.append("plan.npz")
            report["plan"] = {**report["plan"], "file": str(out / "plan.npz")}
        if sc.record.plots:
            figure = plot(sc, stage, arrays, plan)
            names.append(figure.name)
            report["figure"] = str(out / figure.name)
        write_json(stage / "report.json", report)
        # Outputs of an earlier run that this one does not write go (another scenario's figure,
        # a plan.npz), so the folder holds one run's files only.
        written = publish(stage, out, names + ["report.json"], stale=RUN_OUTPUTS)
    if html is not None:
        try:
            output_dir(Path(html).parent)
            recording.save_html(meshcat, html)
        except OSError as e:
            raise OutputPathError(
                f"--html {html}: {e}; the run's other outputs are in {out}"
            ) from None
    print(_one_line(report), file=stream)
    for text in report["warnings"]:
        print(f"warning: {text}", file=sys.stderr)
    print("wrote " + ", ".join(str(w) for w in written + ([html] if html else [])), file=stream)
    return report


def run_warnings(sc, report: dict) -> list[str]:
    """What a run that went to its end did not do that the scenario asked for: a swing-up
    whose chain left upright during the hold, a LittleDog that fell. A run is still a result
    (the exit status stays 0); the summary prints these and report.json keeps them."""
    e, out = sc.experiment, []
    if isinstance(e, SwingupExperiment) and e.balance and report.get("plan_completed"):
        held = report.get("upright_hold_s")
        if isinstance(held, (int, float)) and held < 0.99 * e.hold:
            ratio = report.get("max_demand_ratio", math.nan)
            out.append(
                f"the chain left upright (COM more than 0.1 rad off) {held:.2f} s into the "
                f"{e.hold:g} s hold; max_demand_ratio {ratio:.3g}"
            )
    dog = report.get("littledog")
    if isinstance(dog, dict) and dog.get("fell"):
        out.append("LittleDog fell (report littledog.fell)")
    return out


def _one_line(r: dict) -> str:
    keys = (
        "com_angle_error_at_plan_end",
        "upright_hold_s",
        "max_abs_torque",
        "tracking_rms_last_5s",
        "final_com_angle_error",
    )
    parts = [f"{k}={r[k]:.4g}" for k in keys if isinstance(r.get(k), (int, float))]
    dog = r.get("littledog")
    if isinstance(dog, dict):
        keys = ("max_front_foot_height", "max_back_foot_slip", "max_body_pitch", "fell")
        if "front_feet_on_step" in dog:  # a step-up
            keys = ("front_feet_on_step", "max_demand_ratio", "min_body_step_clearance", "fell")
        if "strides" in dog:  # the bound
            keys = ("strides", "distance_m", "speed_body_lengths_per_s", "max_demand_ratio", "fell")
        for k in keys:
            if k in dog:
                v = dog[k]
                parts.append(f"3-D {k}={v:.4g}" if isinstance(v, float) else f"3-D {k}={v}")
    return f"{r['scenario']}: " + ", ".join(parts)


def render_diagram(path, out_svg, *, stream=None) -> Path:
    """Writes the scenario's assembled Drake diagram as SVG (GraphViz ``dot``)."""
    stream = sys.stdout if stream is None else stream
    path, out_svg = Path(path), Path(out_svg)
    sc = load(path)
    # Everything that can refuse the output is checked before the scenario plans.
    dot = shutil.which("dot")
    if dot is None:
        raise MissingDependencyError(
            "GraphViz 'dot' is needed to render diagrams (Debian: apt-get install graphviz)"
        )
    check_output_dir(out_svg.parent)
    require_replaceable(out_svg)
    b = build(sc, path, stream=stream)
    diagram = b.diagram() if callable(b.diagram) else b.diagram
    src = diagram.GetGraphvizString(max_depth=1)
    res = subprocess.run([dot, "-Tsvg"], input=src.encode(), capture_output=True, check=False)
    if res.returncode != 0 or not res.stdout:
        raise RuntimeError(f"dot failed: {res.stderr.decode(errors='replace')[-500:]}")
    return atomic_write(out_svg, res.stdout)


def _positions(sc) -> int:
    """Joints of the scenario's model (for the log-size check before it is built)."""
    e = sc.experiment
    model = getattr(e, "model", None)
    if isinstance(model, str):  # a task-tracking experiment's model: acrobot or a pattern
        return 2 if model == "acrobot" else len(model)
    return len(getattr(e, "pattern", "") or "")  # a swing-up's (its checks resolved it)


def _perturbed(sc, path: Path, mass_scale, pushes):
    """``sc`` with its swing-up's perturbation overridden (checked as the file's would be)."""
    e = sc.experiment
    if not isinstance(e, SwingupExperiment):
        raise ScenarioError(
            f"{path}: --mass-scale and --push apply to swing-up scenarios, not to "
            f"{type(e).__name__}"
        )
    pt = e.perturbation
    if mass_scale is not None:
        pt = dataclasses.replace(pt, mass_scale=mass_scale)
    if pushes is not None:
        pt = dataclasses.replace(pt, pushes=[Push(t=t, dv=dv) for t, dv in pushes])
    e = dataclasses.replace(e, perturbation=pt)
    problems = []
    check_perturbation(e, lambda field, msg: problems.append(f"{field}: {msg}"))
    if problems:
        text = "; ".join(problems)
        text = text.replace("experiment.perturbation.mass_scale", "--mass-scale")
        raise ScenarioError(f"{path}: " + text.replace("experiment.perturbation.pushes", "--push"))
    return dataclasses.replace(sc, experiment=e)


def _with_settings(sc, path: Path, settings: dict):
    """``sc`` with ``settings`` over its LittleDog experiment's (checked as the file's are)."""
    e = sc.experiment
    if not isinstance(e, LITTLEDOG_EXPERIMENTS):
        raise ScenarioError(
            f"{path}: --set applies to LittleDog scenarios, not to {type(e).__name__}"
        )
    e = dataclasses.replace(e, settings={**e.settings, **dict(settings)})
    problems = []
    validate_settings(e, lambda field, msg: problems.append(msg))
    if problems:
        raise ScenarioError(f"{path}: --set: " + "; ".join(problems))
    return dataclasses.replace(sc, experiment=e)
