"""Loading and checking scenario files and planner config files (YAML).

Unknown keys, wrong types, non-finite numbers, meaningless values and missing files raise
:class:`~tspfl_drake.errors.ScenarioError` naming the field (``experiment.kp[1]``) and the file,
before anything is planned or written. Relative file names inside a scenario (``plan_file``,
``planner_config``) are relative to the scenario file's folder.
"""

import dataclasses
import math
import re
import types
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load, yaml_load_typed

from tspfl_drake.errors import ModelParameterError, ScenarioError, TspflError
from tspfl_drake.execution.plan_tracking import MODES, check_pushes
from tspfl_drake.planning.config import PRESETS
from tspfl_drake.planning.plan import Plan
from tspfl_drake.planning.polish import check_polish_options
from tspfl_drake.planning.swingup import check_start
from tspfl_drake.rear_up.bound import BoundConfig
from tspfl_drake.rear_up.config import RearUpConfig, apply_settings
from tspfl_drake.rear_up.step_config import STEP_HEIGHT_RANGE, StepUpConfig
from tspfl_drake.robots.actuation import joint_pattern
from tspfl_drake.robots.loading import make_pendulum_plant
from tspfl_drake.robots.model_file import ModelFile, load_model
from tspfl_drake.robots.pendulum import validate_pattern
from tspfl_drake.scenarios.schema import (
    LittleDogBoundExperiment,
    LittleDogRearUpExperiment,
    LittleDogStepExperiment,
    Scenario,
    SwingupExperiment,
    TaskTrackingExperiment,
)
from tspfl_drake.values import is_int_like

#: Every file a run (``tspfl run``, ``tspfl swingup``) may write into its output folder: what
#: one run does not write is removed as stale when its outputs move in.
RUN_OUTPUTS = (
    "log.npz",
    "plan.npz",
    "polished_plan.npz",
    "com.png",
    "tracking.png",
    "rear_up.png",
    "step_up.png",
    "bound.png",
    "report.json",
)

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
    if origin is dict:
        if not isinstance(value, dict):
            return f"field '{where}' must be a mapping, got {_describe(value)}"
        for key, item in value.items():
            if not isinstance(key, str):
                return f"field '{where}' has a key {key!r} that is not a name"
            msg = _check_value(item, args[1], f"{where}.{key}")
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


def duplicate_key(path: Path) -> str | None:
    """The first key that a mapping of the YAML file ``path`` repeats, as a message; None if
    there is none (or the file does not parse, which the parser reports). PyYAML, and so
    Drake's ``yaml_load``, keep the last of two equal keys without a word."""
    try:
        with open(path, encoding="utf-8") as f:
            root = yaml.compose(f, Loader=yaml.SafeLoader)  # nodes only: any tag is fine
    except (yaml.YAMLError, UnicodeDecodeError):
        return None

    def walk(node, where: str) -> str | None:
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key, value in node.value:
                name = key.value if isinstance(key, yaml.ScalarNode) else None
                field = f"{where}.{name}" if where else str(name)
                if name is not None and name in seen:
                    return (
                        f"field {field!r} appears twice (lines {seen[name]} and "
                        f"{key.start_mark.line + 1}): give it once"
                    )
                seen[name] = key.start_mark.line + 1
                found = walk(value, field)
                if found:
                    return found
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                found = walk(item, f"{where}[{i}]")
                if found:
                    return found
        return None

    return walk(root, "")


def check_yaml_fields(path: Path, schema) -> str | None:
    """The first repeated, unknown or mistyped field of the YAML file ``path`` against
    ``schema``."""
    try:
        raw = yaml_load(filename=str(path))
    except Exception as e:  # noqa: BLE001 - report the parser's own message
        return f"not valid YAML: {e}"
    repeated = duplicate_key(path)
    if repeated:
        return repeated
    if not isinstance(raw, dict):
        return f"expected a mapping of {schema.__name__} fields, got {type(raw).__name__}"
    return _check_fields(raw, schema, "")


def load(path) -> Scenario:
    """Reads and validates a scenario file (see the module docstring)."""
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


def resolve(path: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else path.parent / p


def available_memory() -> int:
    """Bytes of memory available to a new allocation (Linux's MemAvailable), or 8 GiB where
    /proc/meminfo cannot tell."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 8 << 30


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def check_log_fits(duration: float, publish_period: float, positions: int, what: str) -> None:
    """Raises :class:`ScenarioError` if logging ``duration`` s every ``publish_period`` s of a
    plant with ``positions`` joints cannot fit in half the free memory.

    A run keeps its logs (state, applied and demanded torque, task output and their times) in
    memory until it ends, so a duration of 1e12 s would fail with a MemoryError after hours,
    or never end; it is refused before anything is built.
    """
    samples = duration / publish_period + 1.0
    need = samples * 8.0 * (4 * positions + 8)
    free = available_memory()
    if need > free / 2:
        raise ScenarioError(
            f"{what}: {duration:g} s logged every {publish_period:g} s is {samples:.3g} log "
            f"samples, about {_bytes(need)} in memory, but {_bytes(free)} are free: shorten the "
            "duration or raise record.publish_period"
        )


def _validate(sc: Scenario, path: Path) -> None:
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
    if isinstance(e, LittleDogStepExperiment):
        _validate_step(e, bad)
    if isinstance(e, LittleDogBoundExperiment):
        _validate_bound(e, bad)
    if isinstance(e, LITTLEDOG_EXPERIMENTS):
        validate_settings(e, bad)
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
        n = 2 if e.model == "acrobot" else len(e.model)
        check_log_fits(
            e.duration, sc.record.publish_period, n, f"{path}: field 'experiment.duration'"
        )
    elif isinstance(e, SwingupExperiment):
        if e.pattern:
            try:
                validate_pattern(e.pattern)
            except Exception as err:  # noqa: BLE001
                bad("experiment.pattern", str(err))
        if e.plan_file and not (e.model.file or e.pattern):
            adopt_plan_model(e, path, bad)
        if e.model.file:
            if e.torque_limit:
                bad("experiment.torque_limit", "is the pendulum's; give model.torque_limit")
            if not e.model.torque_limit >= 0:
                bad(
                    "experiment.model.torque_limit",
                    f"must be 0 (the file's) or positive, got {e.model.torque_limit}",
                )
            try:
                plant = load_model(model_source(e, path))
            except TspflError as err:
                bad("experiment.model.file", f"{e.model.file!r}: {err}")
            if e.pattern and e.pattern != joint_pattern(plant):
                bad(
                    "experiment.pattern",
                    f"is {e.pattern} but {e.model.file} is {joint_pattern(plant)}: leave it out",
                )
            e.pattern = joint_pattern(plant)
        e.pattern = e.pattern or "PAAAA"
        if e.start:
            try:
                plant = load_model(model_source(e, path)) if e.model.file else None
                check_start(plant or make_pendulum_plant(e.pattern), e.start)
            except (TspflError, ValueError) as err:
                bad("experiment.start", str(err))
        if e.mode not in MODES:
            bad("experiment.mode", f"must be one of {', '.join(MODES)}, got {e.mode!r}")
        if e.finish not in ("none", "bridge"):
            bad("experiment.finish", f"must be none or bridge, got {e.finish!r}")
        elif e.finish == "bridge" and e.mode != "tvlqr":
            bad("experiment.finish", f"bridge needs mode: tvlqr, got mode: {e.mode}")
        if e.preset and e.preset not in PRESETS:
            bad("experiment.preset", f"must be one of {sorted(PRESETS)}, got {e.preset!r}")
        for name in ("plan_file", "planner_config"):
            value = getattr(e, name)
            if value and not resolve(path, value).is_file():
                bad(f"experiment.{name}", f"names a missing file: {resolve(path, value)}")
        for name in ("hold", "restarts", "seed"):
            if getattr(e, name) < 0:
                bad(f"experiment.{name}", f"must not be negative, got {getattr(e, name)}")
        check_log_fits(
            e.hold, sc.record.publish_period, len(e.pattern), f"{path}: field 'experiment.hold'"
        )
        if any(k < 0 for k in e.kp) or any(k < 0 for k in e.kd):
            bad("experiment.kp/kd", f"must not be negative, got {e.kp}, {e.kd}")
        # A config file may command a task of another size: checked once the plan exists.
        size = e.pattern.count("A") if e.mode == "joint" else None if e.planner_config else 2
        misfit = gains_misfit(e, size)
        if misfit:
            bad(*misfit)
        if e.start and e.plan_file:
            bad(
                "experiment.start",
                "is where the planner starts; a plan_file is replayed from its own start "
                "(leave one of them out)",
            )
        bs = e.bridge
        if not bs.lead_steps or min(bs.lead_steps) < 1:
            bad("experiment.bridge.lead_steps", f"must be positive steps, got {bs.lead_steps}")
        if len(bs.duration) != 2 or not 0 < bs.duration[0] <= bs.duration[1]:
            bad("experiment.bridge.duration", f"must be [min, max] > 0 s, got {bs.duration}")
        if bs.samples < 3:
            bad("experiment.bridge.samples", f"must be at least 3, got {bs.samples}")
        if not 0 < bs.torque_fraction <= 1:
            bad("experiment.bridge.torque_fraction", f"must be in (0, 1], got {bs.torque_fraction}")
        tvlqr_replan = e.mode == "replan" and e.replan.tracking == "tvlqr"
        if e.polish.enabled:
            if e.mode != "tvlqr" and not tvlqr_replan:
                bad(
                    "experiment.polish",
                    f"needs mode: tvlqr (or replan with tracking: tvlqr), got mode: {e.mode}",
                )
            if e.finish != "none":
                bad("experiment.polish", "ends upright at rest already: needs finish: none")
        try:
            check_polish_options(e.polish.options())
        except ValueError as err:
            name = str(err).split(" ", 1)[0]
            bad(f"experiment.polish.{name}", str(err).split(" ", 1)[1])
        if tvlqr_replan and not e.polish.enabled:
            bad(
                "experiment.replan.tracking",
                "tvlqr tracks a plan that ends upright at rest: enable experiment.polish",
            )
        try:
            e.replan.validate()
        except ValueError as err:
            name = str(err).split(" ", 1)[0].rsplit(".", 1)[-1]
            bad(f"experiment.replan.{name}", str(err))
        check_perturbation(e, bad)
        try:
            e.estimator.filter_settings().validate()
        except ValueError as err:
            name = str(err).split(" ", 1)[0].rsplit(".", 1)[-1]
            bad(f"experiment.estimator.{name}", str(err))
        if not e.torque_limit >= 0:  # also rejects NaN
            bad(
                "experiment.torque_limit",
                f"must be 0 (the paper's) or positive, got {e.torque_limit}",
            )


def _validate_step(e: LittleDogStepExperiment, bad) -> None:
    """The step-up's fields: a height in the range it is made for, a step ahead of the robot."""
    lo, hi = STEP_HEIGHT_RANGE
    if not lo <= e.height <= hi:
        bad("experiment.height", f"must be within [{lo}, {hi}] m, got {e.height}")
    if not 0.2 < e.x_edge <= 0.4:
        bad("experiment.x_edge", f"must be in (0.2, 0.4] m ahead of the back feet, got {e.x_edge}")
    for name in ("hold", "seed"):
        if getattr(e, name) < 0:
            bad(f"experiment.{name}", f"must not be negative, got {getattr(e, name)}")


def _validate_bound(e: LittleDogBoundExperiment, bad) -> None:
    """The bound's fields: whole strides, a reach the stance shifts can follow."""
    if not (isinstance(e.strides, int) and 1 <= e.strides <= 50):
        bad("experiment.strides", f"must be a whole number from 1 to 50, got {e.strides}")
    if not 0.0 < e.reach <= 0.06:
        bad("experiment.reach", f"must be in (0, 0.06] m, got {e.reach}")
    if not 0.0 < e.shift_speed <= 1.0:
        bad("experiment.shift_speed", f"must be in (0, 1] m/s, got {e.shift_speed}")
    if not 0.0 < e.com_inset <= 0.03:
        bad("experiment.com_inset", f"must be in (0, 0.03] m, got {e.com_inset}")
    if e.seed < 0:
        bad("experiment.seed", f"must not be negative, got {e.seed}")


#: The LittleDog experiments (their ``settings`` are config fields by ``part.field``).
LITTLEDOG_EXPERIMENTS = (
    LittleDogRearUpExperiment,
    LittleDogStepExperiment,
    LittleDogBoundExperiment,
)

#: Config fields a LittleDog experiment sets by its own keys: ``settings`` may not set them too
#: (one of the two would be silently ignored).
_EXPERIMENT_FIELDS = {
    "planner.seed": "seed",
    "goal.rolling_feet": "rolling_feet",
    "goal.foot_clearance": "foot_clearance",
    "execution.hold": "hold",
}
_STEP_FIELDS = {
    "planner.seed": "seed",
    "goal.rolling_feet": "rolling_feet",
    "step.height": "height",
    "step.x_edge": "x_edge",
    "body_shift.enabled": "body_shift",
    "body_shift.hold": "hold",
}


_BOUND_FIELDS = {"planner.seed": "seed"}
#: The step-up's parts the bound's config carries but does not read.
_BOUND_UNUSED = ("step", "body_shift")


def validate_settings(e, bad) -> None:
    """A LittleDog scenario's ``settings``: each a field of its config, of the right kind, in
    range (tried on a default config; ``rear_up.apply_settings`` says what is wrong), and none
    that the experiment sets by its own key."""
    if not e.settings:
        return
    step = isinstance(e, LittleDogStepExperiment)
    bound = isinstance(e, LittleDogBoundExperiment)
    own = _STEP_FIELDS if step else _BOUND_FIELDS if bound else _EXPERIMENT_FIELDS
    for key in e.settings:
        if str(key) in own:
            field = own[str(key)]
            bad("experiment.settings", f"{key!r} is the experiment's own {field!r}: set that")
            return
        if bound and str(key).split(".")[0] in _BOUND_UNUSED:
            bad("experiment.settings", f"{key!r}: the bound does not use the step-up's {key!r}")
            return
    probe = StepUpConfig() if step else BoundConfig() if bound else RearUpConfig()
    try:
        apply_settings(probe, e.settings)
    except ModelParameterError as err:
        bad("experiment.settings", str(err))


def gains_misfit(e: SwingupExperiment, size: int | None) -> tuple[str, str] | None:
    """``(field, message)`` if ``kp`` or ``kd`` does not fit the tracking PD of ``size``
    entries: one per actuated joint in joint mode, per task output in task and replan modes
    (the COM task has two); a single value is broadcast. None if they fit, if the mode has
    no such PD, or if ``size`` is None (not known yet)."""
    if size is None or e.mode not in ("joint", "task", "replan"):
        return None
    for name in ("kp", "kd"):
        gains = getattr(e, name)
        if gains and len(gains) not in (1, size):
            what = "actuated joint" if e.mode == "joint" else "task output"
            return (
                f"experiment.{name}",
                f"has {len(gains)} entries; {e.mode} mode takes 1 or one per {what} ({size})",
            )
    return None


def adopt_plan_model(e: SwingupExperiment, path: Path, bad) -> None:
    """A swing-up that loads a plan and names neither a model nor a pattern runs the plan on
    the model it records: its model file (``experiment.model``) or its pendulum's pattern."""
    file = resolve(path, e.plan_file)
    if not file.is_file():
        return  # reported with the other missing files
    try:
        recorded = Plan.load(file).model_source()
    except TspflError as err:
        bad("experiment.plan_file", str(err))
        return
    if isinstance(recorded, ModelFile):
        e.model.file = recorded.file
        e.model.torque_limit = recorded.torque_limit or 0.0
    else:
        e.pattern = recorded.pattern


def model_source(e: SwingupExperiment, path: Path) -> ModelFile | None:
    """The experiment's model file (a path relative to the scenario file's folder, or a
    ``package://`` URL), or None for a pendulum."""
    if not e.model.file:
        return None
    file = e.model.file if "://" in e.model.file else str(resolve(path, e.model.file))
    return ModelFile(file, e.model.torque_limit or None)


def load_planner_config(path, defaults):
    """A :class:`~tspfl_drake.planning.config.PlannerConfig` (or any config dataclass) from YAML,
    its fields over ``defaults``, validated.

    Raises:
      ScenarioError: the file is missing or not YAML, has an unknown or mistyped field (named,
        with the file) or a value out of range.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such planner config file")
    schema = type(defaults)
    problem = check_yaml_fields(path, schema)
    if problem:
        raise ScenarioError(f"{path}: {problem}")
    try:
        cfg = yaml_load_typed(schema=schema, filename=str(path), defaults=defaults)
    except (RuntimeError, ValueError, TypeError, yaml.YAMLError) as e:
        raise ScenarioError(f"{path}: {e}") from None
    try:
        return cfg.validate()
    except ValueError as e:
        raise ScenarioError(f"{path}: {e}") from None


def check_perturbation(e, bad) -> None:
    """A swing-up's ``perturbation`` block (``bad(field, message)`` reports a problem)."""
    pt = e.perturbation
    scale = pt.mass_scale
    if not (isinstance(scale, int | float) and math.isfinite(scale) and scale > 0):
        bad("experiment.perturbation.mass_scale", f"must be a positive number, got {scale!r}")
    seed = pt.noise_seed  # Drake's RandomGenerator takes a 32-bit seed
    if not is_int_like(seed) or not 0 <= seed < 2**32:
        bad("experiment.perturbation.noise_seed", f"must be a whole number 0..2^32-1, got {seed!r}")
    try:
        check_pushes([(p.t, p.dv) for p in pt.pushes])
    except ValueError as err:
        bad("experiment.perturbation.pushes", str(err))
