"""LittleDog rears up: planned in the sagittal template, executed on the 3-D robot (Sec. VII-C).

The paper's motivating application: LittleDog modelled in the sagittal plane as the 5-link
PAAAA chain of :mod:`tspfl_drake.robots.littledog_sagittal` (the back feet are the passive
pivot), planned with the COM angle + length template
(:class:`~tspfl_drake.control.task_space.ComAngleLength`) and the task-space planner
(:func:`tspfl_drake.planning.search.plan`), with the null space of J̄ used for foot placement
(Theorem 2).

The motion has three parts, as a quadruped rears up:

1. **Weight shift** (:func:`weight_shift_trajectory`, four feet on the ground, quasi-static,
   ``weight_shift.duration`` s plus a ``weight_shift.settle``): the body moves back and pitches
   nose-up until the whole-robot COM is just ahead of the back feet (at most
   ``weight_shift.com_x``), solved by analytic two-link leg IK (:func:`leg_ik`) with both feet
   fixed, within joint-limit margins. From the nominal stance the COM is far ahead of the back
   feet, so a template pinned there would start falling forward at once; after the shift
   gravity's moment about the back feet is small.
2. **Rear-up** (:class:`RearUpProblem`, the paper's template): from the weight-shift pose at
   rest, Algorithms 1 + 2 on the sagittal chain plan until the front foot's sphere is at least
   ``goal.foot_clearance`` above the ground, its centre ahead of the front hip ("in front of the
   body"), the body pitched nose-up by at least ``goal.min_body_pitch``, every joint slower than
   ``goal.goal_joint_speed`` and the COM turning slower than ``goal.goal_com_rate`` about the
   back feet. The sagittal pivot is the back foot's centre, so the ground is at
   z = -foot_radius and the front foot's clearance equals its centre's z. The template ignores
   contact, so the problem adds, on every interval (at its start and end, with the held torque):

   * the ground only pushes on the back feet: with the COM acceleration a = J_c v̇ + J̇_c v, the
     pivot force is F = m (a - g) and must satisfy F_z >= 0 and |F_x| <= μ F_z (μ the ground's
     friction, :data:`~tspfl_drake.robots.littledog.GROUND_FRICTION`);
   * nothing enters the ground: the front foot centre stays above z = -``goal.foot_tolerance``,
     the knees above ``goal.knee_clearance``, the hips and body centre above
     ``goal.hip_clearance`` and the body's outline (:func:`body_outline`) above
     ``goal.body_clearance``.

   The minimum-norm TS-PFL solution leaves the light front leg to gravity (its foot sinks into
   the ground for every template command), so the null space does the foot placement: a PD law
   on the front foot's position relative to the front hip (target ahead of the hip, its
   acceleration capped at ``foot_placement.accel_max``) and a weak posture PD on the back leg
   give q̈2_ref, which enters as α (I - J̄⁺J̄) q̈2_ref and leaves the COM motion untouched
   (:func:`null_space_comparison` shows it).
3. **Landing** (``execution.land_time`` s): the front hip and knee return to their
   weight-shift angles (back legs held as the plan ends), putting the front feet down before the
   forward drift lands the robot on them; then the pose is held for ``execution.hold`` s. The
   front legs' servos are compliant (``execution.front_pd_*``), so the touchdown asks them for
   no more than their effort limits.

**Execution** (:func:`simulate_littledog`): the discrete 3-D plant (SAP contact, ground box) with
LittleDog's joints position-controlled by MultibodyPlant's own JointActuator PD gains; the
desired state is the plan mapped to the 12 joints (legs mirrored, hip roll 0) and the feedforward
is the plan's torque split equally between left and right. We use the actuator PD rather than a
PD LeafSystem because SAP integrates the PD forces implicitly (stiff gains stay stable at 1 ms,
no algebraic loop through a controller) and clamps PD + feedforward together at the effort limit,
as a position-controlled servo does. :func:`run_rear_up` plans, executes, re-simulates the plan
on the sagittal plant and reports the metrics of both (:class:`RearUpResult`).

The package follows the seams of that pipeline: :mod:`~tspfl_drake.rear_up.config` (one settings
class per part), :mod:`~tspfl_drake.rear_up.template` (the template's kinematics),
:mod:`~tspfl_drake.rear_up.weight_shift`, :mod:`~tspfl_drake.rear_up.problem` (phase 2 and its
plan), :mod:`~tspfl_drake.rear_up.null_space` (Theorem 2 on the sagittal plant),
:mod:`~tspfl_drake.rear_up.execution` (3-D run and sagittal replay),
:mod:`~tspfl_drake.rear_up.report` and :mod:`~tspfl_drake.rear_up.run`.

**Climbing a step** reuses the pipeline in front of a box (:mod:`~tspfl_drake.rear_up.step_run`):
the template's constraints against the ground and the step (:mod:`~tspfl_drake.rear_up.terrain`),
the rear-up over the edge (:mod:`~tspfl_drake.rear_up.step`), the front feet set down on the top
from the measured state (:mod:`~tspfl_drake.rear_up.set_down`), the body shifted forward on four
feet (:mod:`~tspfl_drake.rear_up.body_shift`) and its report
(:mod:`~tspfl_drake.rear_up.step_report`); settings in :mod:`~tspfl_drake.rear_up.step_config`.

**The bound** (:mod:`~tspfl_drake.rear_up.bound`, as far as it goes: a rocking gait with no
flight phase) alternates such lifts on flat ground on the back feet and, planned in the mirrored
template, on the front feet, each from a weight shift that starts where the 3-D robot stands
(:mod:`~tspfl_drake.rear_up.stride_shift`).
"""

from tspfl_drake.rear_up.bound import BoundConfig, BoundResult, FlatStrideProblem, run_bound
from tspfl_drake.rear_up.config import (
    REAR_UP_SEARCH,
    ExecutionConfig,
    FallCriteria,
    FootPlacement,
    RearUpConfig,
    RearUpGoal,
    WeightShiftConfig,
    apply_settings,
    parse_setting,
    rear_up_search_config,
)
from tspfl_drake.rear_up.execution import (
    LittleDogExecution,
    LittleDogLog,
    build_littledog_execution,
    simulate_littledog,
    simulate_sagittal,
)
from tspfl_drake.rear_up.null_space import null_space_comparison
from tspfl_drake.rear_up.problem import RearUpPlan, RearUpProblem, plan_rear_up
from tspfl_drake.rear_up.report import littledog_report, sagittal_report
from tspfl_drake.rear_up.run import RearUpResult, run_rear_up
from tspfl_drake.rear_up.step import StepUpProblem
from tspfl_drake.rear_up.step_config import (
    STEP_HEIGHT_RANGE,
    BodyShiftConfig,
    DropConfig,
    StepConfig,
    StepGoal,
    StepUpConfig,
)
from tspfl_drake.rear_up.step_plan import plan_step_up
from tspfl_drake.rear_up.step_run import (
    StepUpResult,
    build_step_up_execution,
    run_step_up,
)
from tspfl_drake.rear_up.template import (
    body_outline,
    chain_points,
    link_angles,
    make_sagittal_plant,
    pivot_force,
)
from tspfl_drake.rear_up.weight_shift import (
    WeightShift,
    leg_ik,
    weight_shift_target,
    weight_shift_trajectory,
)

__all__ = [
    "BoundConfig",
    "BoundResult",
    "FlatStrideProblem",
    "run_bound",
    "REAR_UP_SEARCH",
    "apply_settings",
    "parse_setting",
    "STEP_HEIGHT_RANGE",
    "BodyShiftConfig",
    "DropConfig",
    "StepConfig",
    "StepGoal",
    "StepUpConfig",
    "StepUpProblem",
    "StepUpResult",
    "build_step_up_execution",
    "plan_step_up",
    "run_step_up",
    "ExecutionConfig",
    "FallCriteria",
    "FootPlacement",
    "LittleDogExecution",
    "LittleDogLog",
    "RearUpConfig",
    "RearUpGoal",
    "RearUpPlan",
    "RearUpProblem",
    "RearUpResult",
    "WeightShift",
    "WeightShiftConfig",
    "body_outline",
    "build_littledog_execution",
    "chain_points",
    "leg_ik",
    "link_angles",
    "littledog_report",
    "make_sagittal_plant",
    "null_space_comparison",
    "pivot_force",
    "plan_rear_up",
    "rear_up_search_config",
    "run_rear_up",
    "sagittal_report",
    "simulate_littledog",
    "simulate_sagittal",
    "weight_shift_target",
    "weight_shift_trajectory",
]
