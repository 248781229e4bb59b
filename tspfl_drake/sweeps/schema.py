"""The sweep file: the dataclasses ``yaml_load_typed`` reads a sweep into, its checks, and the
tasks it stands for.

A sweep file (``tspfl sweep FILE``, e.g. ``diagrams/sweeps/seeds_PAAAA.yaml``)::

    name: seeds_PAAAA
    patterns: [PAAAA]
    seeds: [0, 1, 2, 3]
    planner: {preset: tuned, depth_limit: 65}   # PlannerConfig fields over a preset
    grid:                                       # optional: planner fields swept, all products
      - {parameter: branching, values: [2, 4]}
    torque_limits: [2.0]                        # optional, N m (default: the paper's 2)
    execution:                                  # optional: run each verified plan closed loop
      mode: task
      catch: lqr
      hold: 3.0
      mass_scales: [1.0, 1.05]

Its tasks are every combination of pattern, grid point, torque limit, mass scale and seed
(:func:`expand`), each a plain dict of plain values: it pickles without pydrake, and the worker
that runs it builds its own plant (:func:`tspfl_drake.sweeps.task.run_task`). A bad field is
named with the file (:class:`~tspfl_drake.errors.SweepError`) before anything runs.
"""

# No ``from __future__ import annotations`` here: yaml_load_typed reads the dataclass fields'
# types at run time.

import dataclasses
import itertools
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_load, yaml_load_typed

from tspfl_drake.errors import PatternError, SweepError
from tspfl_drake.execution.plan_tracking import MODES
from tspfl_drake.planning.config import MAX_SEED, PRESETS, PlannerConfig
from tspfl_drake.robots.pendulum import paper_pendulum, validate_pattern
from tspfl_drake.scenarios.checks import check_yaml_fields
from tspfl_drake.scenarios.schema import BridgeSettings
from tspfl_drake.values import is_int_like, is_real_number

#: How a verified plan is caught at the top in the execution block: ``none`` (tracking only,
#: judged at the plan's end), ``lqr`` (switch to the upright LQR when the plan ends) or
#: ``bridge`` (the tail re-optimized into the upright equilibrium, TVLQR, then the LQR).
CATCHES = ("none", "lqr", "bridge")

#: The mode column of a sweep without an execution block: plan and Drake's re-simulation only.
PLAN_ONLY = "plan"


@dataclass
class SweepPlanner(PlannerConfig):
    """The ``planner`` block: PlannerConfig fields over the preset ``preset``.

    In a file, the fields not given are the preset's (:func:`load` resolves them); in code, use
    :meth:`from_preset`. ``pattern`` and ``seed`` come from the sweep, never from here.

    Attributes:
      preset: the planner preset the fields start from (``tuned`` unless given, like
        ``tspfl swingup``).
      name: the label of the results' planner column (default: the preset's name).
    """

    preset: str = "tuned"
    name: str = ""

    @classmethod
    def from_preset(cls, preset: str = "tuned", *, name: str = "", **fields) -> "SweepPlanner":
        """The preset's settings with ``fields`` (PlannerConfig fields) over them."""
        base = PlannerConfig.preset(preset, **fields)
        values = {f.name: getattr(base, f.name) for f in dataclasses.fields(PlannerConfig)}
        return cls(**values, preset=preset, name=name)

    @property
    def label(self) -> str:
        return self.name or self.preset


@dataclass
class GridAxis:
    """One swept planner field: every value is combined with every value of the other axes."""

    parameter: str = ""
    values: list[float] = field(default_factory=list)


@dataclass
class SweepExecution:
    """The optional ``execution`` block: each verified plan run in closed loop.

    Attributes:
      mode: tracking mode (``task``, ``joint``, ``open_loop`` or ``tvlqr``,
        :func:`~tspfl_drake.execution.plan_tracking.build_plan_tracking`).
      catch: ``none``, ``lqr`` or ``bridge`` (:data:`CATCHES`; ``bridge`` needs ``tvlqr``).
      hold: simulated time after the plan (or the bridge's tail) ends, s; with a catch the task
        succeeds if the COM stays within 0.1 rad of upright all that time.
      mass_scales: the simulated plant's link masses and inertias scaled (the controllers keep
        the nominal model); several are swept.
      noise_q_std, noise_v_std: Gaussian state-measurement noise, rad and rad/s (0 = none),
        seeded by the task's seed.
      bridge: the bridge's settings when ``catch: bridge``.
    """

    mode: str = "task"
    catch: str = "lqr"
    hold: float = 3.0
    mass_scales: list[float] = field(default_factory=lambda: [1.0])
    noise_q_std: float = 0.0
    noise_v_std: float = 0.0
    bridge: BridgeSettings = field(default_factory=BridgeSettings)


@dataclass
class Sweep:
    """A sweep over seeds, patterns and settings (see the module docstring).

    Attributes:
      name: a plain name; the default output folder is ``out/sweep_<name>``.
      patterns: pendulum joint patterns, each with at least one actuated joint.
      seeds: planner seeds (integers from 0 to MAX_SEED).
      planner: the planner (:class:`SweepPlanner`).
      grid: planner fields swept (:class:`GridAxis`); empty = none.
      torque_limits: effort limits of every actuated joint, N m; empty = the paper's 2 N m.
      execution: the closed-loop run of each verified plan (:class:`SweepExecution`); None =
        plan and Drake's re-simulation (verify) only.
    """

    name: str = ""
    description: str = ""
    patterns: list[str] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    planner: SweepPlanner = field(default_factory=SweepPlanner)
    grid: list[GridAxis] = field(default_factory=list)
    torque_limits: list[float] = field(default_factory=list)
    execution: SweepExecution | None = None


#: PlannerConfig fields a sweep sets itself, per task.
_PER_TASK = ("pattern", "seed")


def load(path) -> Sweep:
    """Reads and checks a sweep file; the planner block's fields are resolved over its preset.

    Raises:
      SweepError: the file is missing or not YAML, a field is unknown, mistyped or out of
        range (named, with the file).
    """
    path = Path(path)
    if not path.is_file():
        raise SweepError(f"{path}: no such sweep file")
    problem = check_yaml_fields(path, Sweep)
    if problem:
        raise SweepError(f"{path}: {problem}")
    raw = yaml_load(filename=str(path))
    for key in ("patterns", "seeds", "planner"):
        if key not in raw:
            raise SweepError(f"{path}: field '{key}' is required (see docs/sweeps.md)")
    given = raw["planner"] if isinstance(raw["planner"], dict) else {}
    for key in _PER_TASK:
        if key in given:
            raise SweepError(
                f"{path}: field 'planner.{key}' is set by the sweep ({key}s), not the planner"
            )
    try:
        sweep = yaml_load_typed(schema=Sweep, filename=str(path))
    except (RuntimeError, ValueError, TypeError) as e:
        raise SweepError(f"{path}: {e}") from None
    preset = sweep.planner.preset
    if preset not in PRESETS:
        raise SweepError(
            f"{path}: field 'planner.preset' must be one of {sorted(PRESETS)}, got {preset!r}"
        )
    explicit = {k: getattr(sweep.planner, k) for k in given if k not in ("preset", "name")}
    try:
        sweep.planner = SweepPlanner.from_preset(preset, name=sweep.planner.name, **explicit)
    except (TypeError, ValueError) as e:
        raise SweepError(f"{path}: field 'planner': {e}") from None
    return check(sweep, str(path))


def check(sweep: Sweep, where: str = "sweep") -> Sweep:
    """Returns ``sweep`` if every field is in range; raises :class:`SweepError` naming the first
    that is not (with ``where``, e.g. the file)."""

    def bad(name, msg):
        raise SweepError(f"{where}: field '{name}' {msg}")

    if sweep.name and (
        not re.fullmatch(r"[A-Za-z0-9_.-]+", sweep.name) or not sweep.name.strip(".")
    ):
        bad("name", f"must be a plain name (letters, digits, _ . -), got {sweep.name!r}")
    _check_list(sweep.patterns, "patterns", bad)
    for i, pattern in enumerate(sweep.patterns):
        try:
            validate_pattern(pattern)
        except (PatternError, TypeError, ValueError) as e:
            bad(f"patterns[{i}]", str(e))
        if "A" not in pattern:
            bad(f"patterns[{i}]", f"{pattern!r} has no actuated joint (A): nothing to plan with")
    _check_list(sweep.seeds, "seeds", bad)
    for i, seed in enumerate(sweep.seeds):
        if not is_int_like(seed) or not 0 <= seed <= MAX_SEED:
            bad(f"seeds[{i}]", f"must be an integer from 0 to {MAX_SEED}, got {seed!r}")
    if sweep.planner.preset not in PRESETS:
        bad("planner.preset", f"must be one of {sorted(PRESETS)}, got {sweep.planner.preset!r}")
    if sweep.planner.name and not re.fullmatch(r"[A-Za-z0-9_.+-]+", sweep.planner.name):
        bad("planner.name", f"must be a plain label, got {sweep.planner.name!r}")
    _check_grid(sweep.grid, bad)
    for i, limit in enumerate(sweep.torque_limits):
        if not (is_real_number(limit) and math.isfinite(limit) and limit > 0):
            bad(f"torque_limits[{i}]", f"must be a positive finite number of N m, got {limit!r}")
    if len(set(sweep.torque_limits)) != len(sweep.torque_limits):
        bad("torque_limits", f"has duplicates: {sweep.torque_limits}")
    for pattern in sweep.patterns:
        for params in grid_points(sweep.grid):
            try:
                planner_config(sweep.planner, params, pattern, sweep.seeds[0]).validate()
            except (TypeError, ValueError) as e:
                bad("planner" if not params else "grid", f"gives an invalid planner: {e}")
    if sweep.execution is not None:
        _check_execution(sweep.execution, bad)
    return sweep


def _check_list(values, name, bad) -> None:
    if not values:
        bad(name, "must list at least one value")
    if len(set(values)) != len(values):
        bad(name, f"has duplicates: {values}")


def _check_grid(grid, bad) -> None:
    names = [f.name for f in dataclasses.fields(PlannerConfig)]
    hints = typing.get_type_hints(PlannerConfig)
    seen = set()
    for i, axis in enumerate(grid):
        where = f"grid[{i}]"
        if axis.parameter in _PER_TASK or axis.parameter not in names:
            bad(
                f"{where}.parameter",
                f"must name a PlannerConfig field other than pattern and seed, got "
                f"{axis.parameter!r}",
            )
        if hints[axis.parameter] not in (int, float):
            bad(f"{where}.parameter", f"{axis.parameter!r} is not a number field")
        if axis.parameter in seen:
            bad(f"{where}.parameter", f"{axis.parameter!r} is swept twice")
        seen.add(axis.parameter)
        _check_list(axis.values, f"{where}.values", bad)
        for k, v in enumerate(axis.values):
            if not math.isfinite(v):
                bad(f"{where}.values[{k}]", f"must be finite, got {v!r}")
            if hints[axis.parameter] is int and not float(v).is_integer():
                bad(f"{where}.values[{k}]", f"{axis.parameter} is an integer field, got {v!r}")


def _check_execution(e: SweepExecution, bad) -> None:
    if e.mode not in MODES:
        bad("execution.mode", f"must be one of {', '.join(MODES)}, got {e.mode!r}")
    if e.catch not in CATCHES:
        bad("execution.catch", f"must be one of {', '.join(CATCHES)}, got {e.catch!r}")
    if e.catch == "bridge" and e.mode != "tvlqr":
        bad("execution.catch", f"bridge needs mode: tvlqr, got mode: {e.mode}")
    if not (math.isfinite(e.hold) and e.hold >= 0):
        bad("execution.hold", f"must be a finite number of s >= 0, got {e.hold!r}")
    _check_list(e.mass_scales, "execution.mass_scales", bad)
    for i, s in enumerate(e.mass_scales):
        if not (math.isfinite(s) and s > 0):
            bad(f"execution.mass_scales[{i}]", f"must be positive and finite, got {s!r}")
    for name in ("noise_q_std", "noise_v_std"):
        v = getattr(e, name)
        if not (math.isfinite(v) and v >= 0):
            bad(f"execution.{name}", f"must be finite and >= 0, got {v!r}")
    bs = e.bridge
    if not bs.lead_steps or min(bs.lead_steps) < 1:
        bad("execution.bridge.lead_steps", f"must be positive steps, got {bs.lead_steps}")
    if len(bs.duration) != 2 or not 0 < bs.duration[0] <= bs.duration[1]:
        bad("execution.bridge.duration", f"must be [min, max] > 0 s, got {bs.duration}")
    if bs.samples < 3:
        bad("execution.bridge.samples", f"must be at least 3, got {bs.samples}")
    if not 0 < bs.torque_fraction <= 1:
        bad("execution.bridge.torque_fraction", f"must be in (0, 1], got {bs.torque_fraction}")


def grid_points(grid: list[GridAxis]) -> list[dict]:
    """Every combination of the grid's values, ``{parameter: value}`` (one empty dict for no
    grid); integer fields get ints."""
    hints = typing.get_type_hints(PlannerConfig)
    axes = [
        [(a.parameter, int(v) if hints.get(a.parameter) is int else float(v)) for v in a.values]
        for a in grid
    ]
    return [dict(combo) for combo in itertools.product(*axes)]


def format_params(params: dict) -> str:
    """The results' params column: ``"branching=4;alpha=0.8"`` (empty without a grid)."""
    return ";".join(f"{k}={v!r}" for k, v in params.items())


def planner_fields(planner: SweepPlanner, params: dict) -> dict:
    """The PlannerConfig fields of one grid point, less ``pattern`` and ``seed``."""
    values = {
        f.name: getattr(planner, f.name)
        for f in dataclasses.fields(PlannerConfig)
        if f.name not in _PER_TASK
    }
    values.update(params)
    return values


def planner_config(planner: SweepPlanner, params: dict, pattern: str, seed: int) -> PlannerConfig:
    """The PlannerConfig of one task (not validated)."""
    return PlannerConfig(**planner_fields(planner, params), pattern=pattern, seed=int(seed))


def expand(sweep: Sweep) -> list[dict]:
    """The sweep's tasks in order (pattern, grid point, torque limit, mass scale, seed: the seed
    varies fastest), each a plain dict: ``pattern``, ``seed``, ``planner`` (label),
    ``params``, ``torque_limit`` (N m, the paper's when none is given), ``mode``,
    ``mass_scale`` (None without execution), ``config`` (PlannerConfig fields but pattern and
    seed) and ``execution`` (None, or the execution block's settings with this task's
    ``mass_scale``)."""
    tasks = []
    e = sweep.execution
    for pattern in sweep.patterns:
        limits = sweep.torque_limits or [paper_pendulum(pattern).torque_limit]
        for params in grid_points(sweep.grid):
            config = planner_fields(sweep.planner, params)
            for limit in limits:
                for scale in e.mass_scales if e is not None else [None]:
                    execution = None
                    if e is not None:
                        execution = dataclasses.asdict(e)
                        del execution["mass_scales"]
                        execution["mass_scale"] = float(scale)
                    for seed in sweep.seeds:
                        tasks.append(
                            dict(
                                pattern=pattern,
                                seed=int(seed),
                                planner=sweep.planner.label,
                                params=format_params(params),
                                torque_limit=float(limit),
                                mode=PLAN_ONLY if e is None else e.mode,
                                mass_scale=None if scale is None else float(scale),
                                config=dict(config),
                                execution=execution,
                            )
                        )
    return tasks


def definition(sweep: Sweep) -> dict:
    """What a results folder's rows mean, JSON-ready: each planner label's settings and the
    execution settings (sweep.json). Rows of two sweeps can share a results file only if these
    agree (patterns, seeds, grid values, torque limits and mass scales may grow)."""
    execution = None
    if sweep.execution is not None:
        execution = dataclasses.asdict(sweep.execution)
        del execution["mass_scales"]
    base = planner_fields(sweep.planner, {})
    for axis in sweep.grid:
        base.pop(axis.parameter, None)
    return dict(
        name=sweep.name,
        planner=dict(label=sweep.planner.label, preset=sweep.planner.preset, fields=base),
        grid=[a.parameter for a in sweep.grid],
        execution=execution,
    )
