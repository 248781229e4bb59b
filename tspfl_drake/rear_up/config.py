"""Settings of the rear-up, one dataclass per part: the weight shift, the rear-up problem (its goal
and contact constraints), the front-foot task in the null space, the search, the 3-D execution
and the fall criteria of the report. Lengths in m, angles in rad, times in s."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.planning.config import SearchConfig
from tspfl_drake.robots.littledog import GROUND_FRICTION

#: Search settings of the rear-up (the search itself is the paper's Algorithms 1 + 2). The
#: template moves fast -- the light legs reach their targets in a few hundredths of a second
#: and the unsupported chain falls forward quickly -- so the step is short and the command grid
#: wide; de-duplication and refinement as in the swing-up's "tuned" preset.
REAR_UP_SEARCH = dict(
    angle_accel_max=8.0,
    distance_accel_max=2.0,
    dt=0.04,
    depth_limit=30,
    substeps=10,
    dedup_resolution=1e-6,
    refine_substeps=100,
)


def rear_up_search_config(**overrides) -> SearchConfig:
    """:data:`REAR_UP_SEARCH` with ``overrides`` (any :class:`SearchConfig` field)."""
    return SearchConfig(**{**REAR_UP_SEARCH, **overrides})


@dataclass
class WeightShiftConfig:
    """Phase 1, four feet on the ground: the body moves back and pitches nose-up.

    The end pose's COM is at most ``com_x`` ahead of the back feet, with pitch up to
    ``max_pitch``, a joint-limit margin ``joint_margin`` and knees bent at least ``min_knee``
    (the goal's ``knee_clearance`` and ``body_clearance`` hold too). ``enabled=False`` starts
    the rear-up from the nominal stance, where the COM is far ahead of the back feet.
    """

    enabled: bool = True
    duration: float = 1.5  # motion time, s
    settle: float = 0.3  # rest at the final pose before the rear-up, s
    sample: float = 0.01  # sample period of the path, s
    com_x: float = 0.004
    max_pitch: float = 0.6
    joint_margin: float = 0.15
    min_knee: float = 0.4


@dataclass
class RearUpGoal:
    """Phase 2's goal and the template's contact constraints (see :mod:`tspfl_drake.rear_up`)."""

    # Goal: front-foot clearance above the ground, body pitch nose-up.
    foot_clearance: float = 0.10
    min_body_pitch: float = 0.1
    # The robot nearly at rest at the goal: every actuated joint slower than goal_joint_speed
    # (rad/s) and the COM angle about the back feet turning slower than goal_com_rate (rad/s),
    # so it is not already falling hard when the plan ends.
    goal_joint_speed: float = 5.0
    goal_com_rate: float = 1.5
    # The pivot force stays within friction_margin times the ground's friction cone. (The
    # template's own forward fall already uses most of the cone, so small margins find no plan.)
    friction: float = GROUND_FRICTION
    friction_margin: float = 1.0
    # Nothing enters the ground: the front foot centre above -foot_tolerance, the knees above
    # knee_clearance, the hips and body centre above hip_clearance, the body's outline above
    # body_clearance.
    foot_tolerance: float = 5e-4
    knee_clearance: float = 0.02
    hip_clearance: float = 0.04
    body_clearance: float = 0.015
    # Joint-speed cap of the actuated joints (rad/s): a motion the 3-D robot's position servos,
    # limited to their effort limits, can follow.
    max_joint_speed: float = 25.0
    # The template's back feet roll (spheres of the 3-D feet's radius on the ground) instead of
    # pivoting about their centre (tspfl_drake.rear_up.rolling): the 3-D robot's feet roll, and
    # the pinned template mispredicts its passive acceleration by 15-17 % (median; rolling 0.2-0.5).
    rolling_feet: bool = False


@dataclass
class FootPlacement:
    """Theorem 2's null-space task of the rear-up: the front foot toward ``target`` (relative to
    the front hip, body axes: x forward, z up) with gains ``kp``, ``kd`` (1/s², 1/s), the back
    leg toward the stance with ``posture_kp``, ``posture_kd``, each joint's reference
    acceleration bounded by ``accel_max`` (rad/s²). ``enabled=False`` plans with the
    minimum-norm solution only."""

    enabled: bool = True
    target: tuple[float, float] = (0.10, 0.03)
    kp: float = 64.0
    kd: float = 16.0
    posture_kp: float = 36.0
    posture_kd: float = 12.0
    accel_max: float = 80.0


@dataclass
class ExecutionConfig:
    """The 3-D run: plant step (s), actuator PD gains (N m/rad, N m s/rad), feedforward on/off,
    the time to bring the joints to rest after the plan (``stop_time``), the landing time
    (``land_time``: put the front feet back down, returning to the weight-shift pose; 0 = stop
    and hold instead), how long the final pose is then held, and the log period.

    ``pd_kp``, ``pd_kd`` are the back legs' gains (and every leg's unless overridden):
    stiff, because the back feet are the pivot the plan balances on and the template assumes
    its joints follow the plan. ``front_pd_kp``, ``front_pd_kd`` are the front legs': they
    touch down, and a stiff servo meets a touchdown with a demand far beyond its effort limit
    (at kp = 300 N m/rad a 0.01 rad error already asks for the 3 N m limit), so they are
    compliant; in the air they follow the plan with its feedforward. (``front_*`` name the
    lifting legs: in a motion on the front feet, ``build_execution(..., pivot="front")``, they
    are the back legs' settings.)

    ``front_pd_kd`` is sized for the touchdown. The foot strikes at up to about 1.4 m/s (the
    0.12 m step), and in the plant step of the strike the knee's rate jumps to 20-30 rad/s
    while the command still says what it said before the contact, so the servo is asked for
    kp e + kd ω. Within the 3 N m limit that leaves kd below about 0.1 N m s/rad; 0.05 keeps
    the impact term near 1.5 N m. kp = 40 holds the front's share of the weight without
    folding (at kp = 20 the front legs collapse onto the step and the back hips saturate).

    ``front_stance_damping`` (N m s/rad) is viscous damping on the front hips and knees during
    the weight shift, removed at the plan's start. The damping the touchdown needs is too
    little for the settle: as the load moves onto the back legs the unloading front legs let
    the body tip, and the plan starts off its first knot (docs/littledog.md, "The settle":
    rolling step-ups then end 0.22-0.24 rad off the plan's passive angle, with 0.15 here
    0.011-0.017).
    Drake 1.51's Python API cannot change a PD gain during a run, so the damping is the
    joints' own (a context parameter that SAP integrates implicitly, as it does the PD); a
    servo would add it to its kd. Its torque is not in the servo's demand; the report gives
    its peak (``stance_damping_peak_torque``).
    """

    time_step: float = 1e-3
    pd_kp: float = 300.0
    pd_kd: float = 3.0
    front_pd_kp: float = 40.0
    front_pd_kd: float = 0.05
    front_stance_damping: float = 0.15
    feedforward: bool = True
    stop_time: float = 0.1
    land_time: float = 0.12
    hold: float = 0.5
    log_period: float = 1e-3


@dataclass
class FallCriteria:
    """The report's "fell": the body frame below ``height`` (m), or |roll| / |pitch| beyond
    ``roll`` / ``pitch`` (rad)."""

    height: float = 0.06
    roll: float = 0.6
    pitch: float = 1.2


@dataclass
class RearUpConfig:
    """Everything the rear-up pipeline reads, by part (seed in ``planner.seed``)."""

    goal: RearUpGoal = field(default_factory=RearUpGoal)
    foot_placement: FootPlacement = field(default_factory=FootPlacement)
    weight_shift: WeightShiftConfig = field(default_factory=WeightShiftConfig)
    planner: SearchConfig = field(default_factory=rear_up_search_config)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    fall: FallCriteria = field(default_factory=FallCriteria)

    def validate(self) -> RearUpConfig:
        """Returns self; raises :class:`ModelParameterError` naming the first bad field."""
        g, e = self.goal, self.execution
        checks = [
            ("goal.foot_clearance", g.foot_clearance > 0),
            ("goal.goal_joint_speed", g.goal_joint_speed > 0),
            ("goal.goal_com_rate", g.goal_com_rate > 0),
            ("goal.friction", g.friction > 0),
            ("goal.friction_margin", 0 < g.friction_margin <= 1),
            ("goal.foot_tolerance", g.foot_tolerance >= 0),
            ("goal.max_joint_speed", g.max_joint_speed > 0),
            ("foot_placement.kp", self.foot_placement.kp >= 0),
            ("foot_placement.kd", self.foot_placement.kd >= 0),
            ("foot_placement.posture_kp", self.foot_placement.posture_kp >= 0),
            ("foot_placement.posture_kd", self.foot_placement.posture_kd >= 0),
            ("foot_placement.accel_max", self.foot_placement.accel_max > 0),
            ("execution.time_step", e.time_step > 0),
            ("execution.hold", e.hold >= 0),
            ("execution.log_period", e.log_period > 0),
            ("execution.pd_kp", e.pd_kp > 0),
            ("execution.pd_kd", e.pd_kd >= 0),
            ("execution.front_pd_kp", e.front_pd_kp > 0),
            ("execution.front_pd_kd", e.front_pd_kd >= 0),
            ("execution.front_stance_damping", e.front_stance_damping >= 0),
            ("weight_shift.duration", self.weight_shift.duration > 0),
            ("weight_shift.settle", self.weight_shift.settle >= 0),
            ("weight_shift.sample", self.weight_shift.sample > 0),
            ("weight_shift.joint_margin", self.weight_shift.joint_margin >= 0),
        ]
        for name, ok in checks:
            if not ok:
                part, attr = name.split(".")
                value = getattr(getattr(self, part), attr)
                raise ModelParameterError(
                    f"{type(self).__name__}.{name} is out of range: {value!r}"
                )
        if not isinstance(g.rolling_feet, bool):
            raise ModelParameterError(
                f"{type(self).__name__}.goal.rolling_feet must be True or False: {g.rolling_feet!r}"
            )
        self.planner.validate()
        return self


def apply_settings(config: RearUpConfig, settings, *, strict: bool = True) -> dict:
    """Sets ``part.field`` of ``config`` to each value of ``settings`` (a mapping such as
    ``{"execution.front_pd_kd": 0.05}``; the ``--set`` of ``bench_littledog`` and the
    ``settings:`` of a LittleDog scenario), validates the config and returns the settings it
    took. A value is converted to the field's type: a number for a float field, a whole number
    for an int field; a bool field takes only True or False.

    With ``strict=False`` a part the config does not have (a step-only part such as ``drop`` on
    the rear-up's config) is skipped instead of refused.

    Raises:
      ModelParameterError: a key that is not ``part.field``, a part or field the config does
        not have, a value of the wrong kind, or a value the config's validation refuses.
    """
    applied = {}
    for key, value in dict(settings).items():
        part_name, _, attr = str(key).partition(".")
        if not part_name or not attr or "." in attr:
            raise ModelParameterError(f"a setting is named part.field, got {key!r}")
        part = getattr(config, part_name, None)
        if part is None or not hasattr(part, "__dataclass_fields__"):
            if strict:
                raise ModelParameterError(
                    f"setting {key!r}: {type(config).__name__} has no part {part_name!r}"
                )
            continue
        if attr not in part.__dataclass_fields__:
            raise ModelParameterError(
                f"setting {key!r}: {type(part).__name__} has no field {attr!r} (it has "
                f"{', '.join(part.__dataclass_fields__)})"
            )
        setattr(part, attr, _converted(key, getattr(part, attr), value))
        applied[key] = getattr(part, attr)
    try:
        config.validate()
    except ModelParameterError:
        raise
    except ValueError as exc:  # the planner's own validation (SearchConfig) raises ValueError
        raise ModelParameterError(f"settings {applied}: {exc}") from exc
    return applied


def parse_setting(text: str) -> tuple[str, object]:
    """``"part.field=value"`` -> ``("part.field", value)``, the value true/false or a number (the
    command lines' ``--set``; :func:`apply_settings` then checks the field, its type and range).

    Raises:
      ModelParameterError: no ``=``, no name, or a value that is neither.
    """
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ModelParameterError(f"a setting is part.field=value, got {text!r}")
    if value.lower() in ("true", "false"):
        return key, value.lower() == "true"
    try:
        return key, float(value)
    except ValueError:
        raise ModelParameterError(
            f"setting {key!r} takes a number or true/false, got {value!r}"
        ) from None


def _converted(key: str, current, value):
    """``value`` as the type of the field's ``current`` value (see :func:`apply_settings`)."""
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ModelParameterError(f"setting {key!r} takes true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ModelParameterError(f"setting {key!r} takes a number, got {value!r}")
    if not math.isfinite(value):
        raise ModelParameterError(f"setting {key!r} takes a finite number, got {value!r}")
    if isinstance(current, int):
        if float(value) != int(value):
            raise ModelParameterError(f"setting {key!r} takes a whole number, got {value!r}")
        return int(value)
    if isinstance(current, float):
        return float(value)
    raise ModelParameterError(
        f"setting {key!r}: the field holds {type(current).__name__}, which settings do not set"
    )
