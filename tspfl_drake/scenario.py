"""Declarative experiments: the YAML files in ``diagrams/`` and the code that runs them.

A scenario file is read with ``pydrake.common.yaml.yaml_load_typed`` into :class:`Scenario`;
its ``experiment`` is one of the tagged variants below (YAML tag ``!ClassName``)::

    name: swingup_PAAAA
    description: Fig. 6 - plan, track with TS-PFL, catch with LQR.
    experiment: !SwingupExperiment
      pattern: PAAAA
      mode: task
      balance: true
    record: {publish_period: 0.01}

Relative file names inside a scenario (``plan_file``, ``planner_config``) are relative to the
scenario file's folder. Unknown keys, wrong types and missing files raise
:class:`~tspfl_drake.errors.ScenarioError` naming the field (``experiment.kp[1]``) and the file.

``tspfl run FILE [--meshcat] [--html FILE] [--out DIR]`` runs one (:func:`run`);
``tspfl diagram FILE --out FILE.svg`` draws its Drake diagram (:func:`render_diagram`).
"""

import dataclasses
import math
import re
import sys
import tempfile
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tspfl_drake.errors import ScenarioError
from tspfl_drake.files import (
    atomic_write,
    check_output_dir,
    output_dir,
    publish,
    save_figure,
    save_npz,
    write_json,
)

# No ``from __future__ import annotations`` here: yaml_load_typed reads the dataclass fields'
# types at run time.


@dataclass
class Setpoint:
    """y_d(t) = offset + amplitude · sin(frequency · t) (rad, rad, rad/s)."""

    offset: float = 1.0
    amplitude: float = 0.0
    frequency: float = 0.0


@dataclass
class TaskTrackingExperiment:
    """TS-PFL tracking of a given task trajectory, no planning (the Acrobot of Fig. 2).

    Attributes:
      model: ``"acrobot"`` or a pendulum pattern (the paper's link parameters).
      task: ``"tip_angle"`` (base pivot to the tip, 0 hanging down) or ``"com_angle"``.
      setpoint: the desired task output.
      kp, kd: task-space PD gains.
      initial_state: [q, v] at t = 0.
      torque_limit: 0 keeps the model's limit (the Acrobot has none).
      duration: simulated time, s.
    """

    model: str = "acrobot"
    task: str = "tip_angle"
    setpoint: Setpoint = field(default_factory=Setpoint)
    kp: float = 25.0
    kd: float = 10.0
    initial_state: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.0, 0.0])
    duration: float = 10.0


@dataclass
class BridgeSettings:
    """How ``finish: bridge`` re-optimizes the plan's tail (:func:`tspfl_drake.bridge.
    bridge_to_upright`; the defaults are its own, enough for PAPAA and 10 links).

    Attributes:
      lead_steps: plan intervals before the end at which the tail may start, tried in order.
      duration: [min, max] length of the tail, s.
      samples: collocation knots on the tail.
      torque_fraction: the tail's torques stay within this fraction of the limits.
    """

    lead_steps: list[int] = field(default_factory=lambda: [7, 14, 21])
    duration: list[float] = field(default_factory=lambda: [1.5, 5.0])
    samples: int = 31
    torque_fraction: float = 0.9


@dataclass
class SwingupExperiment:
    """Plan (or load) a swing-up, execute it, optionally catch it at the top with LQR.

    Attributes:
      pattern: pendulum pattern (the paper's link parameters).
      torque_limit: effort limit of every actuated joint when planning, N m (0 = the paper's
        2 N m); a loaded plan brings its own (see ``Plan.pendulum_spec``).
      plan_file: a saved plan.npz to load instead of planning ("" = plan).
      preset: planner preset (``planner.PRESETS``: ``tuned``, ``diverse``, ``catch``, ``long``,
        ``papap`` or ``paper``) when planning; ``catch`` ends the plan inside the upright
        LQR's region of attraction.
      planner_config: optional PlannerConfig YAML overriding the preset ("" = none).
      seed, restarts: the first seed and how many next seeds to try.
      mode: ``task`` (TS-PFL + task PD + the plan's posture in the null space), ``joint``
        (PD on the actuated joints + feedforward), ``open_loop`` or ``tvlqr`` (time-varying
        LQR along the plan, Drake's FiniteHorizonLinearQuadraticRegulator).
      kp, kd: PD gains (empty = the mode's defaults, see diagrams.build_plan_tracking).
      balance: switch to the upright LQR when the plan ends.
      hold: simulated time after the plan ends, s.
      finish: ``none``, or ``bridge``: re-optimize the plan's tail into the upright equilibrium
        at rest (DirectCollocation, :mod:`tspfl_drake.bridge`) and track plan + tail with the
        time-varying LQR (needs ``mode: tvlqr``), so the upright LQR can take over there.
      bridge: the bridge's settings (:class:`BridgeSettings`).
    """

    pattern: str = "PAAAA"
    torque_limit: float = 0.0
    plan_file: str = ""
    preset: str = "tuned"
    planner_config: str = ""
    seed: int = 0
    restarts: int = 4
    mode: str = "task"
    kp: list[float] = field(default_factory=list)
    kd: list[float] = field(default_factory=list)
    balance: bool = True
    hold: float = 3.0
    finish: str = "none"
    bridge: BridgeSettings = field(default_factory=BridgeSettings)


@dataclass
class LittleDogRearUpExperiment:
    """Sec. VII-C: a rear-up planned on the sagittal template, executed on the 3-D LittleDog
    (:mod:`tspfl_drake.rear_up`).

    Attributes:
      seed: planner seed.
      foot_clearance: required front-foot height above the ground, m.
      hold: simulated time after the motion, s.
    """

    seed: int = 0
    foot_clearance: float = 0.10
    hold: float = 0.5


@dataclass
class Record:
    """What to record: log period (s) and whether to draw figures."""

    publish_period: float = 0.01
    plots: bool = True


@dataclass
class Scenario:
    """One experiment of the paper as data (see the module docstring)."""

    name: str = ""
    description: str = ""
    experiment: TaskTrackingExperiment | SwingupExperiment | LittleDogRearUpExperiment = field(
        default_factory=SwingupExperiment
    )
    record: Record = field(default_factory=Record)


_VARIANTS = (TaskTrackingExperiment, SwingupExperiment, LittleDogRearUpExperiment)


# --------------------------------------------------------------------------------------------
# Loading and validation


#: Exponent-notation numbers that YAML 1.1 leaves as strings (1e3, 5e-1, -2E+2).
_FLOAT_TEXT = re.compile(r"[-+]?(\d+(\.\d*)?|\.\d+)[eE][-+]?\d+")


def _non_finite(obj, where: str = "") -> str | None:
    """The first float field (dataclasses and lists, recursively) that is NaN or inf."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            found = _non_finite(getattr(obj, f.name), f"{where}.{f.name}" if where else f.name)
            if found:
                return found
    elif isinstance(obj, list):
        for i, item in enumerate(obj):
            found = _non_finite(item, f"{where}[{i}]")
            if found:
                return found
    elif isinstance(obj, float) and not math.isfinite(obj):
        return where
    return None


def _describe(v) -> str:
    return f"{v!r} ({type(v).__name__})"


def _check_value(value, typ, where: str) -> str | None:
    origin, args = typing.get_origin(typ), typing.get_args(typ)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        classes = [a for a in args if dataclasses.is_dataclass(a)]
        if classes and isinstance(value, dict):
            tag = value.get("_tag")
            names = [f"!{c.__name__}" for c in classes]
            if tag is None:
                return _check_fields(value, classes[0], where)
            if tag not in names:
                return f"field '{where}' has tag {tag}; expected one of {', '.join(names)}"
            return _check_fields(value, classes[names.index(tag)], where)
        errors = [_check_value(value, a, where) for a in args if a is not type(None)]
        return None if any(e is None for e in errors) else errors[0]
    if origin in (list, list):
        if not isinstance(value, list):
            return f"field '{where}' must be a list, got {_describe(value)}"
        for i, item in enumerate(value):
            msg = _check_value(item, args[0], f"{where}[{i}]")
            if msg:
                return msg
        return None
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            return f"field '{where}' must be a mapping of {typ.__name__} fields, got {value!r}"
        return _check_fields(value, typ, where)
    if typ is float:
        # PyYAML (YAML 1.1) reads 5e-1 as a string where yaml_load_typed reads 0.5: accept it.
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)) or (
            isinstance(value, str) and _FLOAT_TEXT.fullmatch(value.strip()) is not None
        )
    elif typ is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, typ)
    return None if ok else f"field '{where}' must be {typ.__name__}, got {_describe(value)}"


def _check_fields(raw: dict, schema, where: str) -> str | None:
    hints = typing.get_type_hints(schema)
    names = [f.name for f in dataclasses.fields(schema)]
    prefix = f"{where}." if where else ""
    for key, value in raw.items():
        if key == "_tag":
            continue
        if key not in names:
            return f"unknown field '{prefix}{key}' ({schema.__name__} has: {', '.join(names)})"
        msg = _check_value(value, hints[key], f"{prefix}{key}")
        if msg:
            return msg
    return None


def check_yaml_fields(path: Path, schema) -> str | None:
    """The first unknown or mistyped field of the YAML file ``path`` against ``schema``."""
    from pydrake.common.yaml import yaml_load

    try:
        raw = yaml_load(filename=str(path))
    except Exception as e:  # noqa: BLE001 - report the parser's own message
        return f"not valid YAML: {e}"
    if not isinstance(raw, dict):
        return f"expected a mapping of {schema.__name__} fields, got {type(raw).__name__}"
    return _check_fields(raw, schema, "")


def load(path) -> Scenario:
    """Reads and validates a scenario file (see the module docstring)."""
    from pydrake.common.yaml import yaml_load_typed

    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    problem = check_yaml_fields(path, Scenario)
    if problem:
        raise ScenarioError(f"{path}: {problem}")
    try:
        sc = yaml_load_typed(schema=Scenario, filename=str(path))
    except (RuntimeError, ValueError, TypeError) as e:
        raise ScenarioError(f"{path}: {e}") from None
    _validate(sc, path)
    return sc


def _field(obj, where: str):
    """The value at a dotted/indexed path such as ``experiment.kp[1]``."""
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", where):
        obj = obj[int(part[1:-1])] if part.startswith("[") else getattr(obj, part)
    return obj


def _resolve(path: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else path.parent / p


def _validate(sc: Scenario, path: Path) -> None:
    from tspfl_drake.models import validate_pattern

    def bad(field_name, msg):
        raise ScenarioError(f"{path}: field '{field_name}' {msg}")

    e = sc.experiment
    where = _non_finite(sc)
    if where:
        bad(where, f"must be a finite number, got {_field(sc, where)}")
    if sc.name and (
        not re.fullmatch(r"[A-Za-z0-9_.-]+", sc.name) or sc.name.strip(".") == ""
    ):  # the default output folder is out/<name>: a plain folder name, not a path
        bad("name", f"must be a plain name (letters, digits, _ . -), got {sc.name!r}")
    if sc.record.publish_period <= 0:
        bad("record.publish_period", f"must be positive, got {sc.record.publish_period}")
    if isinstance(e, TaskTrackingExperiment):
        if e.model != "acrobot":
            try:
                validate_pattern(e.model)
            except Exception as err:  # noqa: BLE001
                bad("experiment.model", f"is not 'acrobot' or a joint pattern: {err}")
        if e.task not in ("tip_angle", "com_angle"):
            bad("experiment.task", f"must be 'tip_angle' or 'com_angle', got {e.task!r}")
        if e.duration <= 0:
            bad("experiment.duration", f"must be positive, got {e.duration}")
        if e.kp < 0 or e.kd < 0:
            bad("experiment.kp/kd", f"must not be negative, got {e.kp}, {e.kd}")
    elif isinstance(e, SwingupExperiment):
        try:
            validate_pattern(e.pattern)
        except Exception as err:  # noqa: BLE001
            bad("experiment.pattern", str(err))
        from tspfl_drake.diagrams import MODES

        if e.mode not in MODES:
            bad("experiment.mode", f"must be one of {', '.join(MODES)}, got {e.mode!r}")
        if e.finish not in ("none", "bridge"):
            bad("experiment.finish", f"must be none or bridge, got {e.finish!r}")
        elif e.finish == "bridge" and e.mode != "tvlqr":
            bad("experiment.finish", f"bridge needs mode: tvlqr, got mode: {e.mode}")
        from tspfl_drake.planner import PRESETS

        if e.preset not in PRESETS:
            bad("experiment.preset", f"must be one of {sorted(PRESETS)}, got {e.preset!r}")
        for name in ("plan_file", "planner_config"):
            value = getattr(e, name)
            if value and not _resolve(path, value).is_file():
                bad(f"experiment.{name}", f"names a missing file: {_resolve(path, value)}")
        if e.hold < 0 or e.restarts < 0 or e.seed < 0:
            bad("experiment.hold/restarts/seed", "must not be negative")
        if any(k < 0 for k in e.kp) or any(k < 0 for k in e.kd):
            bad("experiment.kp/kd", f"must not be negative, got {e.kp}, {e.kd}")
        bs = e.bridge
        if not bs.lead_steps or min(bs.lead_steps) < 1:
            bad("experiment.bridge.lead_steps", f"must be positive steps, got {bs.lead_steps}")
        if len(bs.duration) != 2 or not 0 < bs.duration[0] <= bs.duration[1]:
            bad("experiment.bridge.duration", f"must be [min, max] > 0 s, got {bs.duration}")
        if bs.samples < 3:
            bad("experiment.bridge.samples", f"must be at least 3, got {bs.samples}")
        if not 0 < bs.torque_fraction <= 1:
            bad("experiment.bridge.torque_fraction", f"must be in (0, 1], got {bs.torque_fraction}")
        if not e.torque_limit >= 0:  # also rejects NaN
            bad(
                "experiment.torque_limit",
                f"must be 0 (the paper's) or positive, got {e.torque_limit}",
            )


# --------------------------------------------------------------------------------------------
# Running


@dataclass
class Built:
    """A scenario's assembled diagram plus what is needed to run it."""

    diagram: object  # a Diagram, or a callable that plans and assembles one
    plant: object
    duration: float
    run: typing.Callable  # (duration, on_simulator) -> dict of results
    extent: float  # half-size of the picture, m
    report: dict = field(default_factory=dict)


def build(sc: Scenario, path: Path, *, meshcat=None, stream=None) -> Built:
    """Assembles the scenario's diagram (planning first if it needs a plan)."""
    stream = sys.stdout if stream is None else stream
    e = sc.experiment
    if isinstance(e, TaskTrackingExperiment):
        return _build_task_tracking(sc, e, meshcat)
    if isinstance(e, SwingupExperiment):
        return _build_swingup(sc, e, path, meshcat, stream)
    return _build_littledog(sc, e, meshcat)


def _build_task_tracking(sc, e: TaskTrackingExperiment, meshcat) -> Built:
    from pydrake.systems.analysis import Simulator
    from pydrake.trajectories import PiecewisePolynomial

    from tspfl_drake import models, task_space
    from tspfl_drake.diagrams import build_task_tracking

    spec = models.acrobot_spec() if e.model == "acrobot" else models.paper_pendulum(e.model)
    make = {
        "tip_angle": task_space.TipAngle,
        "com_angle": lambda p: task_space.ComAngle(p, zero="down"),
    }[e.task]
    T = e.duration
    t = np.linspace(0.0, T, int(200 * T) + 1)
    s = e.setpoint
    y = s.offset + s.amplitude * np.sin(s.frequency * t)
    yd = s.amplitude * s.frequency * np.cos(s.frequency * t)
    traj = PiecewisePolynomial.CubicHermite(t, y.reshape(1, -1), yd.reshape(1, -1))
    sys_ = build_task_tracking(
        spec=spec,
        task_factory=make,
        y_desired=traj,
        kp=e.kp,
        kd=e.kd,
        meshcat=meshcat,
        publish_period=sc.record.publish_period,
    )
    x0 = np.asarray(e.initial_state, float)
    if x0.shape != (sys_.plant.num_multibody_states(),):
        raise ScenarioError(
            f"field 'experiment.initial_state' needs {sys_.plant.num_multibody_states()} "
            f"values for {spec.pattern}, got {x0.size}"
        )

    def run(duration, on_simulator=None):
        import time

        sim = Simulator(sys_.diagram)
        ctx = sim.get_mutable_context()
        sys_.plant.SetPositionsAndVelocities(sys_.plant.GetMyMutableContextFromRoot(ctx), x0)
        sim.get_mutable_integrator().set_target_accuracy(1e-6)
        sim.Initialize()
        if on_simulator:
            on_simulator(sim)
        t0 = time.perf_counter()
        sim.AdvanceTo(duration)
        wall = time.perf_counter() - t0
        ylog, slog = sys_.y_log.FindLog(ctx), sys_.state_log.FindLog(ctx)
        ulog = sys_.actuation_log.FindLog(ctx)
        ty = ylog.sample_times()
        err = ylog.data()[0] - traj.vector_values(np.clip(ty, 0, T))[0]
        tail = ty >= max(0.0, duration - 5.0)
        report = dict(
            model=spec.model_name,
            task=e.task,
            duration_s=float(duration),
            wall_s=wall,
            tracking_rms_last_5s=float(np.sqrt(np.mean(err[tail] ** 2))),
            max_abs_torque=float(np.max(np.abs(ulog.data()))),
            max_abs_joint_position=float(np.max(np.abs(slog.data()[: spec.n]))),
        )
        arrays = dict(t=slog.sample_times(), x=slog.data().T, u=ulog.data().T, y=ylog.data().T)
        return report, arrays

    return Built(sys_.diagram, sys_.plant, T, run, extent=1.05 * sum(spec.link("lengths")))


def _plan_for(e: SwingupExperiment, path: Path, stream):
    """The experiment's plan: loaded from plan_file, or planned (with restarts)."""
    from tspfl_drake import models
    from tspfl_drake.cli import load_planner_config
    from tspfl_drake.errors import NoPathFoundError
    from tspfl_drake.plan import Plan, plan_from_search, swingup_meta
    from tspfl_drake.planner import PlannerConfig, plan_swingup_with_restarts

    if e.plan_file:
        plan = Plan.load(_resolve(path, e.plan_file))
        if plan.pattern != e.pattern:
            raise ScenarioError(
                f"{path}: field 'experiment.plan_file' holds a {plan.pattern} plan, "
                f"but experiment.pattern is {e.pattern}"
            )
        limit = plan.pendulum_spec().torque_limit
        if e.torque_limit > 0 and e.torque_limit != limit:
            raise ScenarioError(
                f"{path}: field 'experiment.plan_file' holds a plan for {limit} N m, but "
                f"experiment.torque_limit is {e.torque_limit}"
            )
        return plan, dict(source=str(_resolve(path, e.plan_file)))
    cfg = PlannerConfig.preset(e.preset)
    if e.planner_config:
        cfg = load_planner_config(_resolve(path, e.planner_config), cfg)
    spec = models.paper_pendulum(e.pattern, e.torque_limit or None)
    plant = models.make_pendulum_plant(spec)
    cfg = dataclasses.replace(cfg, pattern=e.pattern, seed=e.seed)
    result, used, failures = plan_swingup_with_restarts(
        plant,
        cfg,
        e.restarts,
        on_failure=lambda c, err: print(f"{e.pattern} seed {c.seed}: {err}", file=stream),
    )
    if result is None:
        raise NoPathFoundError(
            f"no {e.pattern} swing-up found with seeds {e.seed}..{e.seed + e.restarts}",
            stats=dict(failures=failures),
        )
    meta = swingup_meta(used, result, spec)
    plan = plan_from_search(plant, result, meta=meta)
    return plan, dict(source="planned", seed=used.seed, failures=failures, **meta["stats"])


def _build_swingup(sc, e: SwingupExperiment, path: Path, meshcat, stream) -> Built:
    from tspfl_drake import models
    from tspfl_drake.diagrams import build_plan_tracking, simulate_plan_tracking

    plan, plan_info = _plan_for(e, path, stream)
    spec = plan.pendulum_spec()  # the bridge keeps the plan's meta, so also the bridged plan's
    planned = plan  # what plan.npz keeps: replayable by this scenario with plan_file
    design, bridge_info = None, None
    if e.finish == "bridge":
        from tspfl_drake.tvlqr import bridged_tvlqr

        if stream:
            print("re-optimizing the plan's tail into the upright equilibrium ...", file=stream)
        bs = e.bridge
        br, design = bridged_tvlqr(
            models.make_pendulum_plant(spec),
            plan,
            lead_steps=tuple(bs.lead_steps),
            duration=tuple(bs.duration),
            samples=bs.samples,
            torque_fraction=bs.torque_fraction,
        )
        plan = br.plan
        bridge_info = dict(
            lead_steps=br.lead_steps,
            t_start=br.t_start,
            t_end=br.t_end,
            max_abs_torque=br.max_abs_torque,
            solve_s=br.solve_s,
            tvlqr_design_s=design.wall_s,
            attempts=br.attempts,
        )
    systems = build_plan_tracking(
        plan=plan,
        mode=e.mode,
        kp=e.kp or None,
        kd=e.kd or None,
        balance=e.balance,
        tvlqr=design,
        meshcat=meshcat,
        publish_period=sc.record.publish_period,
    )
    limits = [spec.torque_limit] * systems.plant.num_actuators()
    lqr = systems.balance
    report = dict(
        pattern=e.pattern,
        torque_limit=spec.torque_limit,
        mode=e.mode,
        plan=dict(duration_s=plan.duration, depth=len(plan.u), **plan_info),
        bridge=bridge_info,
        balance=None
        if lqr is None
        else dict(
            controllability_rank=lqr.controllability_rank,
            controllable=lqr.controllable,
            slowest_closed_loop_pole=float(np.max(lqr.closed_loop_poles.real)),
        ),
    )

    def run(duration, on_simulator=None):
        r = simulate_plan_tracking(systems, duration, on_simulator=on_simulator)
        out = dict(report)
        out.update(duration_s=float(duration), plan_completed=bool(duration >= plan.duration))
        out.update(r.summary(limits, plan.duration))
        arrays = dict(
            t=r.t, x=r.x, u=r.u, u_demanded=r.u_demanded, y=r.y, com_error=r.com_angle_error
        )
        arrays["_plan"] = plan
        arrays["_planned"] = planned
        return out, arrays

    return Built(
        systems.diagram,
        systems.plant,
        plan.duration + e.hold,
        run,
        extent=1.05 * sum(spec.link("lengths")),
        report=report,
    )


def _build_littledog(sc, e: LittleDogRearUpExperiment, meshcat) -> Built:
    from tspfl_drake import rear_up

    base = rear_up.RearUpConfig()
    config = dataclasses.replace(
        base,
        foot_clearance=e.foot_clearance,
        hold=e.hold,
        planner=dataclasses.replace(base.planner, seed=e.seed),
    ).validate()

    def diagram():
        """Plans, then assembles the 3-D execution diagram (for ``tspfl diagram``)."""
        return rear_up.build_littledog_execution(rear_up.plan_rear_up(config), config).diagram

    def run(duration, on_simulator=None):
        result = rear_up.run_rear_up(config, meshcat=meshcat)
        keep = result.t <= duration + 1e-9 if duration is not None else slice(None)
        report = dict(result.report)
        report["duration_s"] = float(result.t[keep][-1])
        arrays = dict(
            t=result.t[keep],
            x=result.x[keep],
            position_names=np.array(result.position_names, dtype=str),
        )
        return report, arrays

    return Built(diagram, None, math.inf, run, extent=0.5)


def run(
    path,
    *,
    out=None,
    meshcat=None,
    html=None,
    duration=None,
    realtime: float = 0.0,
    stream=None,
) -> dict:
    """Runs the scenario file ``path``; writes DIR/report.json, DIR/log.npz (+ figure, HTML).

    Args:
      out: output folder (default ``out/<scenario name>``).
      meshcat: a Meshcat to draw into while simulating (the library never starts one; the CLI
        does); the run is also published to it as a replayable animation.
      html: write a self-contained HTML recording of the run there.
      duration: override the simulated time (smoke tests).
      realtime: Simulator target real-time rate (0 = as fast as possible).
    Returns the report dict.
    """
    stream = sys.stdout if stream is None else stream
    from tspfl_drake import recording

    path = Path(path)
    sc = load(path)
    from tspfl_drake.models import is_real_number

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
    if html is not None:  # before the run, so a long simulation is not lost at the end
        output_dir(Path(html).parent)
    b = build(sc, path, meshcat=meshcat, stream=stream)
    T = float(duration) if duration is not None else b.duration
    T = None if math.isinf(T) else T  # runs to its own end (LittleDog)

    def on_simulator(sim):
        if realtime > 0:
            sim.set_target_realtime_rate(realtime)

    if meshcat is not None:
        ext = b.extent
        if b.plant is None:  # LittleDog: side view of the robot around the back feet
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
        with recording.record_html(meshcat, vis, html):
            report, arrays = b.run(T, on_simulator)
    else:
        report, arrays = b.run(T, on_simulator)
    plan = arrays.pop("_plan", None)
    planned = arrays.pop("_planned", None)
    report = dict(scenario=sc.name or path.stem, file=str(path), **report)
    if html is not None:
        report["html"] = str(html)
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
            figure = _plot(sc, stage, arrays, plan)
            names.append(figure.name)
            report["figure"] = str(out / figure.name)
        write_json(stage / "report.json", report)
        written = publish(stage, out, names + ["report.json"])
    print(_one_line(report), file=stream)
    print("wrote " + ", ".join(str(w) for w in written + ([html] if html else [])), file=stream)
    return report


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
        for k in ("max_front_foot_height", "max_back_foot_slip", "max_body_pitch", "fell"):
            if k in dog:
                v = dog[k]
                parts.append(f"3-D {k}={v:.4g}" if isinstance(v, float) else f"3-D {k}={v}")
    return f"{r['scenario']}: " + ", ".join(parts)


def _plot(sc: Scenario, out: Path, arrays: dict, plan) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tspfl_drake.viz import plot_com

    if "position_names" in arrays:
        return _plot_littledog(sc, out, arrays)
    if plan is not None:
        return plot_com(
            [("plan", plan.t, plan.y), ("executed", arrays["t"], arrays["y"])],
            out / "com.png",
            title=f"{sc.name}: COM angle and length",
        )
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(arrays["t"], arrays["y"][:, 0])
    ax[0].set_ylabel("task output y (rad)")
    ax[1].plot(arrays["t"], arrays["x"][:, : arrays["x"].shape[1] // 2])
    ax[1].set_ylabel("joint angles (rad)")
    ax[1].set_xlabel("t (s)")
    fig.suptitle(sc.name)
    fig.tight_layout()
    path = out / "tracking.png"
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def _plot_littledog(sc: Scenario, out: Path, arrays: dict) -> Path:
    """Foot heights (sphere centres) and body pitch of the 3-D run."""
    import matplotlib.pyplot as plt
    from pydrake.math import RollPitchYaw

    from tspfl_drake.littledog import LEGS, LITTLEDOG_MODEL_NAME, make_littledog_plant

    _, plant, _ = make_littledog_plant(1e-3)
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    body = plant.GetBodyByName("body", inst)
    z, pitch = {leg: [] for leg in LEGS}, []
    for x in arrays["x"]:
        plant.SetPositions(ctx, x[: plant.num_positions()])
        for leg, f in feet.items():
            z[leg].append(f.CalcPoseInWorld(ctx).translation()[2])
        pitch.append(RollPitchYaw(body.EvalPoseInWorld(ctx).rotation()).pitch_angle())
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for leg in LEGS:
        ax[0].plot(arrays["t"], z[leg], label=leg)
    ax[0].set_ylabel("foot centre height (m)")
    ax[0].legend(fontsize=8)
    ax[1].plot(arrays["t"], pitch)
    ax[1].set_ylabel("body pitch (rad)")
    ax[1].set_xlabel("t (s)")
    fig.suptitle(sc.name)
    fig.tight_layout()
    path = out / "rear_up.png"
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def render_diagram(path, out_svg, *, stream=None) -> Path:
    """Writes the scenario's assembled Drake diagram as SVG (GraphViz ``dot``)."""
    stream = sys.stdout if stream is None else stream
    import shutil
    import subprocess

    from tspfl_drake.errors import MissingDependencyError

    path, out_svg = Path(path), Path(out_svg)
    sc = load(path)
    b = build(sc, path, stream=stream)
    diagram = b.diagram() if callable(b.diagram) else b.diagram
    dot = shutil.which("dot")
    if dot is None:
        raise MissingDependencyError(
            "GraphViz 'dot' is needed to render diagrams (Debian: apt-get install graphviz)"
        )
    src = diagram.GetGraphvizString(max_depth=1)
    res = subprocess.run([dot, "-Tsvg"], input=src.encode(), capture_output=True, check=False)
    if res.returncode != 0 or not res.stdout:
        raise RuntimeError(f"dot failed: {res.stderr.decode(errors='replace')[-500:]}")
    return atomic_write(out_svg, res.stdout)
