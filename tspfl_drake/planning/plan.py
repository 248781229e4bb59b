"""The Plan record (``plan.npz``): an open-loop plan, its file format and its metadata.

Keys of ``plan.npz`` (format version :data:`FORMAT_VERSION`):

============  ===============  ==============================================================
key           shape            meaning
============  ===============  ==============================================================
``pattern``   () str           joint pattern of the pendulum, base joint first
``t_u``       (M+1,)           break times, s; ``u[i]`` is held on ``[t_u[i], t_u[i+1])``
``u``         (M, nu)          actuator inputs, N m, in the plant's actuator order
``t``         (K+1,)           knot times, s
``x``         (K+1, 2n)        full states [q, v] at the knots (the planner's own rollout)
``y``         (K+1, p)         task outputs at the knots (COM angle from up, COM distance)
``v``         (M, p)           task commands that produced ``u``
``meta``      () str           JSON: problem parameters, planner parameters, seed, format
                               version, planner stats
============  ===============  ==============================================================

A plan is written atomically (a temporary file in the same folder, then ``os.replace``), so an
interrupted save never leaves a half-written file. Loading validates keys, shapes, finiteness and
version and raises :class:`~tspfl_drake.errors.PlanFileError` otherwise.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.errors import PlanFileError, PlanModelMismatchError
from tspfl_drake.files import save_npz
from tspfl_drake.robots.actuation import joint_pattern
from tspfl_drake.robots.model_file import ModelFile, plant_for
from tspfl_drake.robots.model_file import sha256 as model_sha256
from tspfl_drake.robots.pendulum import PendulumSpec, paper_pendulum, validate_pattern

FORMAT_VERSION = 1
_KEYS = ("pattern", "t_u", "u", "t", "x", "y", "v", "meta")


@dataclass
class Plan:
    """An open-loop plan: piecewise-constant torques plus the states the planner predicted."""

    pattern: str
    t_u: np.ndarray
    u: np.ndarray
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    v: np.ndarray
    meta: dict = field(default_factory=dict)

    def validate(self, source: str = "plan") -> Plan:
        try:
            validate_pattern(self.pattern)
        except Exception as e:
            raise PlanFileError(f"{source}: bad pattern: {e}") from None
        if not isinstance(self.meta, dict):
            raise PlanFileError(
                f"{source}: 'meta' must be a JSON object, got {type(self.meta).__name__}"
            )
        for key in ("t_u", "u", "t", "x", "y", "v"):
            arr = getattr(self, key)
            if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
                kind = arr.dtype if isinstance(arr, np.ndarray) else type(arr).__name__
                raise PlanFileError(f"{source}: '{key}' must be a real numeric array, got {kind}")
        n = len(self.pattern)
        nu = self.pattern.count("A")
        if self.u.ndim != 2 or self.t.ndim != 1:
            raise PlanFileError(
                f"{source}: 'u' must be 2-D and 't' 1-D, got shapes {self.u.shape}, {self.t.shape}"
            )
        M = len(self.u)
        if M < 1 or len(self.t) < 2:
            raise PlanFileError(
                f"{source}: a plan needs at least one torque interval and two knots, got "
                f"{M} and {len(self.t)}"
            )
        expect = {
            "t_u": (M + 1,),
            "u": (M, nu),
            "t": (len(self.t),),
            "x": (len(self.t), 2 * n),
            "y": (len(self.t), self.y.shape[1] if self.y.ndim == 2 else -1),
            "v": (M, self.v.shape[1] if self.v.ndim == 2 else -1),
        }
        for key, shape in expect.items():
            arr = getattr(self, key)
            if arr.shape != shape:
                raise PlanFileError(f"{source}: '{key}' has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise PlanFileError(f"{source}: '{key}' has non-finite entries")
        for key in ("t_u", "t"):
            if np.any(np.diff(getattr(self, key)) <= 0):
                raise PlanFileError(f"{source}: '{key}' is not strictly increasing")
        tol = 1e-9 * max(1.0, abs(float(self.t_u[-1])))
        if abs(self.t[0] - self.t_u[0]) > tol or abs(self.t[-1] - self.t_u[-1]) > tol:
            raise PlanFileError(
                f"{source}: the knots 't' span [{self.t[0]:.6g}, {self.t[-1]:.6g}] s but the "
                f"torques 't_u' [{self.t_u[0]:.6g}, {self.t_u[-1]:.6g}] s"
            )
        problem = self.meta.get("problem")
        if problem is not None and not isinstance(problem, dict):
            raise PlanFileError(
                f"{source}: meta 'problem' must be a JSON object, got {type(problem).__name__}"
            )
        version = self.meta.get("format_version")
        if type(version) is not int or version != FORMAT_VERSION:
            raise PlanFileError(
                f"{source}: format version {version!r}, this tspfl_drake reads {FORMAT_VERSION}"
            )
        return self

    def _check_start(self, source: str) -> Plan:
        """Returns self if the first knot is the start the problem records
        (``meta["problem"]["start"]``: "hanging at rest", the zero state, or the state itself),
        to 1e-6 (an optimizer's feasibility tolerance); a saved plan is whole, while a piece of
        one in memory (a bridge's tail) keeps its parent's problem."""
        problem = self.meta.get("problem")
        start = problem.get("start") if isinstance(problem, dict) else None
        if start is None:
            return self
        if start == "hanging at rest":
            want = np.zeros(self.x.shape[1])
        else:
            try:
                want = np.asarray(start, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise PlanFileError(
                    f"{source}: meta problem.start is not a state: {start!r}"
                ) from None
        if want.shape != self.x[0].shape:
            raise PlanFileError(
                f"{source}: meta problem.start has {want.size} entries, the states "
                f"{self.x.shape[1]}"
            )
        off = np.abs(self.x[0] - want)
        if not np.all(off <= 1e-6):
            i = int(np.argmax(off))
            raise PlanFileError(
                f"{source}: the first state is not the start the plan records ({start!r}): "
                f"entry {i} is {self.x[0, i]:.6g}, not {want[i]:.6g}"
            )
        return self

    @property
    def duration(self) -> float:
        return float(self.t_u[-1] - self.t_u[0])

    def model_source(self) -> PendulumSpec | ModelFile:
        """What to build the plan's plant from: the model file it records
        (``meta["problem"]["model"]``), else its pendulum (:meth:`pendulum_spec`)."""
        problem = self.meta.get("problem")
        if isinstance(problem, dict) and "model" in problem:
            model = problem["model"]
            try:
                return ModelFile(model["file"], model.get("torque_limit"))
            except (KeyError, TypeError, ValueError) as e:
                raise PlanFileError(f"plan meta: bad model record {model!r}: {e}") from None
        return self.pendulum_spec()

    def make_plant(self, *, time_step: float = 0.0):
        """A finalized plant of the model the plan was made for (:meth:`model_source`).

        Raises:
          PlanModelMismatchError: the plan records a model file whose bytes changed since it
            was planned (its SHA-256 differs): the plan would be judged on another robot.
        """
        source = self.model_source()
        if isinstance(source, ModelFile):
            check_model_file(self)
        return plant_for(source, time_step=time_step)

    def com_y(self) -> np.ndarray:
        """[COM angle from up, COM distance] at the knots (ComAngleLength's y of the plan's
        pendulum): ``y`` itself where the search commanded the COM task, else evaluated on
        :meth:`make_plant`."""
        if self.task_matrix() is None:
            return self.y
        return task_outputs(self.make_plant(), self.x, {})

    def task_matrix(self) -> np.ndarray | None:
        """C of the linear task y = C q the plan's search commanded, or None (the COM task)."""
        return _task_matrix(self.meta.get("problem"), len(self.pattern))

    def pendulum_spec(self):
        """The pendulum the plan was made for, from ``meta["problem"]`` (masses, lengths,
        inertias, COM fractions, torque and joint limits, name, as :func:`swingup_meta` writes
        them), else (no problem recorded) the paper's pendulum of ``pattern``.

        Raises:
          PlanFileError: the recorded problem is for another pattern, lacks some of those
            values or has invalid ones.
        """
        problem = self.meta.get("problem")
        if isinstance(problem, dict) and "model" in problem:
            raise PlanFileError(
                f"the plan was made for the model file {problem['model'].get('file')!r}, not a "
                "generated pendulum: use Plan.model_source()"
            )
        keys = ("masses", "lengths", "inertias", "torque_limit", "joint_limit")
        if not isinstance(problem, dict) or not any(k in problem for k in keys):
            return paper_pendulum(self.pattern)
        missing = [k for k in keys if k not in problem]
        if missing:
            raise PlanFileError(f"plan meta: the problem lacks {missing}")
        if problem.get("pattern", self.pattern) != self.pattern:
            raise PlanFileError(
                f"plan meta: the problem is for {problem.get('pattern')!r}, the plan for "
                f"{self.pattern!r}"
            )
        try:
            return PendulumSpec(
                pattern=self.pattern,
                masses=tuple(problem["masses"]),
                lengths=tuple(problem["lengths"]),
                inertias=tuple(problem["inertias"]),
                com_fractions=tuple(problem.get("com_fractions", (0.5,) * len(self.pattern))),
                torque_limit=float(problem["torque_limit"]),
                joint_limit=float(problem["joint_limit"]),
                name=problem.get("name"),
            )
        except (TypeError, ValueError) as e:
            raise PlanFileError(f"plan meta: bad problem parameters: {e}") from None

    def save(self, path: str | Path) -> Path:
        """Writes ``path`` atomically (validates first)."""
        self.validate("plan to save")
        save_npz(
            path,
            pattern=np.array(self.pattern),
            t_u=self.t_u,
            u=self.u,
            t=self.t,
            x=self.x,
            y=self.y,
            v=self.v,
            meta=np.array(json.dumps(self.meta)),
        )
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> Plan:
        path = Path(path)
        if not path.is_file():
            raise PlanFileError(f"{path}: no such plan file")
        with open(path, "rb") as f:
            head = f.read(4)
        if head[:2] != b"PK":  # np.load would take it for a pickle and say so
            raise PlanFileError(
                f"{path}: not a plan archive (a plan.npz is a zip archive written by Plan.save; "
                f"this file starts with {head!r})"
            )
        try:
            z = np.load(path, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise PlanFileError(f"{path}: not a plan archive (a single {type(z).__name__})")
            with z:
                missing = [k for k in _KEYS if k not in z.files]
                if missing:
                    raise PlanFileError(f"{path}: missing keys {missing} (has {sorted(z.files)})")
                data = {k: z[k] for k in _KEYS}
        except PlanFileError:
            raise
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise PlanFileError(
                f"{path}: not a readable plan file ({type(e).__name__}: {e})"
            ) from None
        try:
            meta = json.loads(str(data["meta"]))
        except json.JSONDecodeError as e:
            raise PlanFileError(f"{path}: 'meta' is not valid JSON: {e}") from None
        arrays = {}
        for k in ("t_u", "u", "t", "x", "y", "v"):
            if data[k].dtype.kind not in "fiu":  # bool, complex or text would be coerced
                raise PlanFileError(
                    f"{path}: '{k}' must be a real numeric array, got {data[k].dtype}"
                )
            arrays[k] = np.asarray(data[k], dtype=float)
        plan = cls(pattern=str(data["pattern"]), meta=meta, **arrays).validate(str(path))
        return plan._check_start(str(path))


def plan_from_search(plant, result, *, meta: dict) -> Plan:
    """Builds a Plan from a :class:`~tspfl_drake.planning.problem.SearchResult`: y is the
    task the search commanded (``meta["problem"]["task"]``, by default the COM angle + distance
    of ComAngleLength), evaluated on the plant at the knots."""
    ys = task_outputs(plant, result.x, meta)
    t = np.concatenate([[0.0], np.cumsum(result.durations)])
    meta = dict(meta)
    meta["format_version"] = FORMAT_VERSION
    return Plan(
        pattern=joint_pattern(plant),
        t_u=t.copy(),
        u=np.asarray(result.u, float),
        t=t,
        x=np.asarray(result.x, float),
        y=np.array(ys),
        v=np.asarray(result.v, float),
        meta=meta,
    ).validate("new plan")


def task_outputs(plant, X, meta: dict) -> np.ndarray:
    """y (T, p) at the states ``X`` of the task a plan's search commanded
    (``meta["problem"]["task"]``): y = C q for a linear task, else ComAngleLength's, its
    angle unwrapped along the states (``np.unwrap``: X must be a motion sampled finely enough
    that the COM turns less than π between samples)."""
    C = _task_matrix(meta.get("problem"), plant.num_positions())
    X = np.asarray(X, dtype=float)
    if C is not None:
        return X[:, : plant.num_positions()] @ C.T
    task = ComAngleLength(plant)
    ctx = plant.CreateDefaultContext()
    ys = []
    for xk in X:
        plant.SetPositionsAndVelocities(ctx, xk)
        ys.append(task.EvalY(plant, ctx))
    ys = np.array(ys)
    # Continuous along the knots: the task's angle jumps by 2π where the chain folds far.
    ys[:, 0] = np.unwrap(ys[:, 0])
    return ys


def _task_matrix(problem, n: int) -> np.ndarray | None:
    """The C of a problem record's linear task, or None (no record, or the COM task)."""
    task = problem.get("task") if isinstance(problem, dict) else None
    if not isinstance(task, dict) or task.get("C") is None:
        return None
    try:
        C = np.array(task["C"], dtype=float, ndmin=2)
    except (TypeError, ValueError) as e:
        raise PlanFileError(f"plan meta: bad task matrix {task['C']!r}: {e}") from None
    if C.shape[1] != n or not 1 <= C.shape[0] <= 2 or not np.all(np.isfinite(C)):
        raise PlanFileError(f"plan meta: task matrix of shape {C.shape} for {n} positions")
    return C


def check_model_file(plan: Plan) -> None:
    """Raises :class:`PlanModelMismatchError` if the plan's model file (``meta["problem"]
    ["model"]``) no longer has the SHA-256 recorded when it was planned."""
    model = plan.meta["problem"]["model"]
    source = plan.model_source()
    want, have = model.get("sha256"), model_sha256(source.file)
    if want != have:
        raise PlanModelMismatchError(
            f"{source.file} changed since the {plan.pattern} plan was made for it (SHA-256 "
            f"{str(want)[:12]}..., now {have[:12]}...): re-plan for the model as it is now"
        )
