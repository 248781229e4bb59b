"""Settings of the step-up, one dataclass per part: the step itself, the plan's goal over it and
the front foot's path there, the drop onto it, and the body shift that follows. Lengths in m,
angles in rad, times in s; world x is measured from the back feet's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.planning.config import SearchConfig
from tspfl_drake.rear_up.config import RearUpConfig, rear_up_search_config
from tspfl_drake.robots.littledog import GROUND_FRICTION

#: Step heights the step-up is made for and tested at (m): from a curb LittleDog steps onto to
#: the highest its front feet clear when it rears up.
STEP_HEIGHT_RANGE = (0.06, 0.12)


@dataclass
class StepConfig:
    """The step: a box on the ground, x in [``x_edge``, ``x_edge`` + ``depth``], y in
    ±``width``/2, z in [0, ``height``] (world), with friction ``friction``.

    ``x_edge`` is the near face's distance ahead of the back feet's start (the front feet stand
    a body length ahead of them). A step taller than the underside of the body's nose must
    start ahead of the nose; :func:`~tspfl_drake.rear_up.step.plan_step_up` refuses a step
    that overlaps the robot's stance or weight shift.
    """

    height: float = 0.08
    x_edge: float = 0.24
    depth: float = 0.5
    width: float = 0.8
    friction: float = GROUND_FRICTION


@dataclass
class StepGoal:
    """Phase 2's goal, planned in the template: the front foot hovering over the step's top.

    The foot's sphere ends between ``hover_min`` and ``hover_max`` above the top, its centre
    within ``x_tolerance`` of the landing point ``land_offset`` past the edge and its sphere at
    least ``edge_margin`` past it, moving down slower than ``max_drop_speed`` (m/s); every
    joint slower than ``goal_joint_speed`` (rad/s), the COM angle slower than
    ``goal_com_rate`` (rad/s) -- the robot then falls the last centimetres onto its front
    feet. On the way (Theorem 2's null space, :meth:`StepUpProblem.foot_target`) the foot
    rises straight up while it is behind the edge, until its sphere is ``lift`` above the top,
    then goes forward to the landing point and down.
    """

    land_offset: float = 0.04
    x_tolerance: float = 0.03
    edge_margin: float = 0.015
    hover_min: float = 0.0
    hover_max: float = 0.04
    max_drop_speed: float = 1.0
    goal_joint_speed: float = 5.0
    goal_com_rate: float = 2.0
    lift: float = 0.02


@dataclass
class DropConfig:
    """Phase 3, the landing: after the plan the joints come to rest in
    ``execution.stop_time`` (uniform deceleration) and the front feet are set down onto the
    top: with ``servo`` by :class:`~tspfl_drake.rear_up.set_down.FrontFootSetDown`, from where
    the 3-D robot is, within ``reach`` s, aimed ``clearance`` above it; without, to the
    template's set-down pose, open loop. The robot tips onto them, and the pose is held
    ``settle`` s before the body shift.
    """

    servo: bool = True
    reach: float = 0.05
    clearance: float = 0.008
    settle: float = 0.4


@dataclass
class BodyShiftConfig:
    """Phase 4, the rear legs follow: with all four feet where they landed, the body moves
    forward and up, quasi-statically by leg IK (like the weight shift), until the whole robot's
    COM is ``com_fraction`` of the way from the back feet to the front feet and the front shins
    are ``shin_clearance`` clear of the step, as level and then as high as the margins allow
    (``weight_shift``'s joint margin and knee bend, the goal's clearances, to the ground and to
    the step). The shins' capsules are thicker than the feet's spheres, so a shank lying nearly
    flat -- as it lands, reaching over the edge -- rests on the top beside its foot; at the
    target the feet carry the front. ``enabled=False`` ends with the landing."""

    enabled: bool = True
    duration: float = 1.5
    sample: float = 0.01
    com_fraction: float = 0.5
    com_tolerance: float = 0.005
    shin_clearance: float = 0.002
    hold: float = 0.5


@dataclass
class StepUpConfig(RearUpConfig):
    """Everything the step-up reads: the rear-up's parts (weight shift, contact constraints in
    ``goal`` -- its foot clearance and pitch are not read --, the foot task's gains in
    ``foot_placement``, planner, execution, fall criteria) and the step's."""

    step: StepConfig = field(default_factory=StepConfig)
    step_goal: StepGoal = field(default_factory=StepGoal)
    # The rear-up's search, with the goal also tested between nodes: the foot may cross the
    # hover band within one interval.
    planner: SearchConfig = field(default_factory=lambda: rear_up_search_config(goal_substeps=4))
    # Seeds tried after ``planner.seed`` if it finds no plan.
    restarts: int = 3
    drop: DropConfig = field(default_factory=DropConfig)
    body_shift: BodyShiftConfig = field(default_factory=BodyShiftConfig)

    def validate(self) -> StepUpConfig:
        """Returns self; raises :class:`ModelParameterError` naming the first bad field."""
        super().validate()
        s, g, b = self.step, self.step_goal, self.body_shift
        checks = [
            ("step.height", 0.0 < s.height <= 0.2),
            ("step.depth", s.depth > 0.1),
            ("step.width", s.width > 0.3),
            ("step.x_edge", 0.0 < s.x_edge < 1.0),
            ("step.friction", s.friction > 0),
            ("step_goal.land_offset", g.land_offset > 0),
            ("step_goal.x_tolerance", g.x_tolerance > 0),
            ("step_goal.edge_margin", g.edge_margin >= 0),
            ("step_goal.hover_min", g.hover_min >= 0),
            ("step_goal.hover_max", g.hover_max > g.hover_min),
            ("step_goal.max_drop_speed", g.max_drop_speed > 0),
            ("step_goal.goal_joint_speed", g.goal_joint_speed > 0),
            ("step_goal.goal_com_rate", g.goal_com_rate > 0),
            ("step_goal.lift", g.lift >= 0),
            ("drop.settle", self.drop.settle >= 0),
            ("drop.reach", self.drop.reach > 0),
            ("drop.clearance", self.drop.clearance >= 0),
            ("body_shift.duration", b.duration > 0),
            ("body_shift.sample", b.sample > 0),
            ("body_shift.com_fraction", 0.0 <= b.com_fraction <= 1.0),
            ("body_shift.com_tolerance", b.com_tolerance > 0),
            ("body_shift.hold", b.hold >= 0),
        ]
        if not (isinstance(self.restarts, int) and self.restarts >= 0):
            raise ModelParameterError(
                f"{type(self).__name__}.restarts must be >= 0: {self.restarts!r}"
            )
        for name, ok in checks:
            part, attr = name.split(".")
            value = getattr(getattr(self, part), attr)
            if not ok or (isinstance(value, float) and not math.isfinite(value)):
                raise ModelParameterError(
                    f"{type(self).__name__}.{name} is out of range: {value!r}"
                )
        return self
