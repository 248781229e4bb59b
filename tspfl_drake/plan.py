"""The Plan record (``plan.npz``) and its verification by Drake's own Simulator.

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
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tspfl_drake.errors import PlanFileError, PlanModelMismatchError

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
        from tspfl_drake.models import validate_pattern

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
        version = self.meta.get("format_version")
        if type(version) is not int or version != FORMAT_VERSION:
            raise PlanFileError(
                f"{source}: format version {version!r}, this tspfl_drake reads {FORMAT_VERSION}"
            )
        return self

    @property
    def duration(self) -> float:
        return float(self.t_u[-1] - self.t_u[0])

    def pendulum_spec(self):
        """The pendulum the plan was made for, from ``meta["problem"]`` (masses, lengths,
        inertias, COM fractions, torque and joint limits, name, as :func:`swingup_meta` writes
        them), else (no problem recorded) the paper's pendulum of ``pattern``.

        Raises:
          PlanFileError: the recorded problem is for another pattern, lacks some of those
            values or has invalid ones.
        """
        from tspfl_drake.models import PendulumSpec, paper_pendulum

        problem = self.meta.get("problem")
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
        from tspfl_drake.files import save_npz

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
        return cls(pattern=str(data["pattern"]), meta=meta, **arrays).validate(str(path))


def plan_from_search(plant, result, *, meta: dict) -> Plan:
    """Builds a Plan from a :class:`~tspfl_drake.planner.SearchResult` (y from the plant)."""
    from tspfl_drake.models import joint_pattern
    from tspfl_drake.task_space import ComAngleLength

    task = ComAngleLength(plant)
    ctx = plant.CreateDefaultContext()
    ys = []
    for x in result.x:
        plant.SetPositionsAndVelocities(ctx, x)
        ys.append(task.EvalY(plant, ctx))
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


def swingup_meta(config, result, spec=None) -> dict:
    """``meta`` of a swing-up plan: the problem (the pendulum ``spec``, by default the paper's
    of ``config.pattern``; start, goal), the planner parameters, the seed and the search
    statistics (JSON-ready). :meth:`Plan.pendulum_spec` reads the pendulum back."""
    from dataclasses import asdict

    from tspfl_drake.models import paper_pendulum

    spec = spec if spec is not None else paper_pendulum(config.pattern)
    if spec.pattern != config.pattern:
        raise ValueError(f"spec is for {spec.pattern}, the planner for {config.pattern}")
    meta = dict(
        problem=dict(
            pattern=config.pattern,
            masses=spec.link("masses"),
            lengths=spec.link("lengths"),
            inertias=spec.link("inertias"),
            com_fractions=spec.link("com_fractions"),
            name=spec.name,
            torque_limit=spec.torque_limit,
            joint_limit=spec.joint_limit,
            start="hanging at rest",
            goal=dict(
                angle_tol=config.goal_angle_tol, distance_fraction=config.goal_distance_fraction
            ),
        ),
        planner=asdict(config),
        seed=config.seed,
        stats={k: v for k, v in result.stats.items() if k != "leaves_per_depth"},
    )
    return json.loads(json.dumps(meta))


@dataclass
class Resimulation:
    """Drake's verdict on a plan (open-loop replay of ``u`` on the MultibodyPlant)."""

    passed: bool
    max_abs_torque: float
    torque_within_limits: bool
    max_joint_excursion: float  # max |q_i| over relative joints (rad)
    joint_limits_ok: bool
    final_com_angle_error: float  # wrapped, rad
    final_com_distance: float  # m
    goal_reached: bool
    max_state_deviation: float  # max |q_resim - q_plan| at the knots (rad)
    t: np.ndarray
    x: np.ndarray

    def summary(self) -> dict:
        return {
            k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
            for k, v in self.__dict__.items()
            if k not in ("t", "x")
        }


def check_plant_matches(plant, plan: Plan) -> None:
    """Raises :class:`PlanModelMismatchError` if ``plan`` records its pendulum and ``plant``'s
    effort limits differ from its torque limit (judging or tracking an 8 N m plan on a 2 N m
    plant would only report saturation)."""
    if not isinstance(plan.meta.get("problem"), dict):
        return
    want = plan.pendulum_spec().torque_limit
    have = np.asarray(plant.GetEffortUpperLimits(), dtype=float)
    if have.size and not np.allclose(have, want, rtol=1e-12, atol=0.0):
        raise PlanModelMismatchError(
            f"the {plan.pattern} plan was made for a {want:g} N m pendulum, but the plant's "
            f"effort limits are {np.unique(have).tolist()} N m: build the plant from "
            "plan.pendulum_spec()"
        )


def resimulate(
    plant,
    plan: Plan,
    *,
    accuracy: float = 1e-12,
    samples_per_step: int = 10,
    goal_angle_tol: float = 0.1,
    goal_distance_fraction: float = 0.9,
) -> Resimulation:
    """Replays the plan's torques open loop in Drake's Simulator and judges it.

    The plant must be continuous. ``u[i]`` is fixed on the actuation port over each interval and
    the Simulator (error-controlled, ``accuracy``) advances to the next break, so the
    piecewise-constant input is exact. Joint limits are checked at ``samples_per_step`` points
    per interval (a continuous MultibodyPlant does not enforce them), torques against the
    actuators' effort limits, the goal on the final state.

    Raises:
      PlanModelMismatchError: the plan records its pendulum (``meta["problem"]``) and the
        plant's effort limits are not that pendulum's.
    """
    check_plant_matches(plant, plan)
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    from tspfl_drake.task_space import ComAngleLength

    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(ctx, plan.x[0])
    # Error-controlled 5th-order Runge-Kutta at 1e-12: it matches RK3 at 1e-10 (both agree
    # with the planner's refined RK4 rollout to ~1e-9 rad on PAAAA) in about a sixth of the time.
    ResetIntegratorFromFlags(sim, "runge_kutta5", 0.01)
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.Initialize()
    port = plant.get_actuation_input_port()
    limits = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    ts, xs = [plan.t_u[0]], [plan.x[0].copy()]
    joint_ok = True
    knots = {round(float(tk), 9): k for k, tk in enumerate(plan.t)}
    dev = 0.0
    nq = plant.num_positions()
    for i in range(len(plan.u)):
        port.FixValue(ctx, plan.u[i])
        for tt in np.linspace(plan.t_u[i], plan.t_u[i + 1], samples_per_step + 1)[1:]:
            sim.AdvanceTo(float(tt))
            x = plant.GetPositionsAndVelocities(ctx)
            q = x[:nq]
            joint_ok &= bool(np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9))
            ts.append(float(tt))
            xs.append(x.copy())
        k = knots.get(round(float(plan.t_u[i + 1]), 9))
        if k is not None:
            dev = max(dev, float(np.max(np.abs(xs[-1][:nq] - plan.x[k][:nq]))))
    task = ComAngleLength(plant)
    y = task.EvalY(plant, ctx)
    ang = float(abs((y[0] + math.pi) % (2 * math.pi) - math.pi))
    c0 = plant.CreateDefaultContext()
    r_max = float(np.linalg.norm(plant.CalcCenterOfMassPositionInWorld(c0)))
    goal = ang <= goal_angle_tol and y[1] >= goal_distance_fraction * r_max
    max_tau = float(np.max(np.abs(plan.u))) if plan.u.size else 0.0
    torque_ok = bool(np.all(np.abs(plan.u) <= limits))
    X = np.array(xs)
    limited = np.isfinite(hi)  # relative joints (the base joint is unlimited)
    exc = float(np.max(np.abs(X[:, :nq][:, limited]))) if limited.any() else 0.0
    return Resimulation(
        passed=bool(goal and torque_ok and joint_ok),
        max_abs_torque=max_tau,
        torque_within_limits=torque_ok,
        max_joint_excursion=exc,
        joint_limits_ok=joint_ok,
        final_com_angle_error=ang,
        final_com_distance=float(y[1]),
        goal_reached=bool(goal),
        max_state_deviation=dev,
        t=np.array(ts),
        x=X,
    )
