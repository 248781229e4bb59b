"""Execution of a rear-up on the 3-D LittleDog (discrete plant, SAP contact, actuator PD), and
the open-loop replay of the plan on the continuous sagittal plant.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import MeshcatVisualizer
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.rear_up.config import RearUpConfig
from tspfl_drake.rear_up.problem import RearUpPlan
from tspfl_drake.rear_up.set_down import FrontFootSetDown, SetDownSettings
from tspfl_drake.rear_up.template import FRONT_THIGH, make_sagittal_plant
from tspfl_drake.robots.littledog import LITTLEDOG_MODEL_NAME, add_step, make_littledog_plant
from tspfl_drake.robots.littledog_poses import (
    sagittal_standing_pose,
    sagittal_to_littledog_joints,
    set_littledog_from_sagittal,
)
from tspfl_drake.robots.littledog_sagittal import check_pivot


@dataclass
class ServoLog:
    """The servos at every plant step, per actuator (plant actuator order).

    Row ``i`` is the step that ends at ``t[i]``: the command the servos were given at its start
    (``q_desired``, ``v_desired``, ``u_feedforward``, issued at ``t[i]`` - h), the actuated
    joints' state at its end (``q``, ``v``) and Drake's ``net_actuation`` output at its end,
    the torque the plant applied over the step. SAP integrates the PD implicitly: over a step
    the servo pulls the joint toward the command issued at the step's start with the state at
    its end, so that is the pairing :meth:`demanded` uses (pairing a command with the state
    of the same instant would count one step of motion, kp h q̇, as demand).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_desired: np.ndarray
    v_desired: np.ndarray
    u_feedforward: np.ndarray
    net_actuation: np.ndarray
    # Per actuator: the PD gains its servo ran with (N m/rad, N m s/rad), its effort limit (N m).
    kp: np.ndarray
    kd: np.ndarray
    effort_limit: np.ndarray
    # Per actuator, the joint's viscous damping (N m s/rad) in the steps that start before
    # ``t_stance_end`` (ExecutionConfig.front_stance_damping), 0 after.
    stance_damping: np.ndarray | None = None
    t_stance_end: float = 0.0

    def stance_damping_torque(self) -> np.ndarray:
        """The joints' damping torque -d v per step (N m; the state at the step's end, as SAP
        integrates it), 0 in the steps from ``t_stance_end`` on."""
        if self.stance_damping is None:
            return np.zeros_like(self.v)
        h = self.t[1] - self.t[0] if len(self.t) > 1 else 0.0
        active = (self.t - h < self.t_stance_end - 1e-9)[:, None]
        return np.where(active, -self.stance_damping * self.v, 0.0)

    def demanded(self) -> np.ndarray:
        """The torque each servo asks of its motor over each step, before the plant clamps it
        at the effort limit: u_ff + kp (q_d - q) + kd (v_d - v), N m (equal to
        ``net_actuation`` wherever it is within the limit)."""
        return (
            self.u_feedforward
            + self.kp * (self.q_desired - self.q)
            + self.kd * (self.v_desired - self.v)
        )


@dataclass
class LittleDogLog:
    """Logged 3-D state: ``x[i]`` = full plant state (positions, then velocities) at ``t[i]``
    (every ``execution.log_period``), and the servos at every plant step (``servo``)."""

    t: np.ndarray
    x: np.ndarray
    position_names: list[str]
    actuator_joint_names: list[str]
    servo: ServoLog


@dataclass
class DesiredMotion:
    """What the 3-D servos are driven by, in plant actuator order: the desired joint path
    ``q_traj`` (its derivative is v_d) until ``t_motion``, then its last pose held; the
    feedforward ``u_traj``; the run ends at ``t_final`` (s). Until ``t_stance_end`` (the
    weight shift's end) the front legs' joints are damped (``front_stance_damping``)."""

    q_traj: PiecewisePolynomial
    t_motion: float
    u_traj: PiecewisePolynomial
    t_final: float
    t_stance_end: float = 0.0


def actuator_gains(
    joint_names: list[str], config: RearUpConfig, pivot: str = "back"
) -> tuple[np.ndarray, np.ndarray]:
    """Per actuator, its PD gains (kp, kd): the lifting legs' hip pitch and knee (the front
    legs' on the back feet, ``pivot="back"``; the back legs' on the front feet) get
    ``execution.front_pd_*``, the others ``execution.pd_*`` (the hip rolls stay stiff: they
    keep the legs under the body; see :class:`~tspfl_drake.rear_up.config.ExecutionConfig`)."""
    e = config.execution
    free = free_leg_mask(joint_names, pivot)
    return np.where(free, e.front_pd_kp, e.pd_kp), np.where(free, e.front_pd_kd, e.pd_kd)


def stance_damping(joint_names: list[str], config: RearUpConfig, pivot: str = "back") -> np.ndarray:
    """Per actuator, its joint's damping during the weight shift (N m s/rad):
    ``execution.front_stance_damping`` on the lifting legs' hip pitch and knee, 0 elsewhere."""
    return np.where(free_leg_mask(joint_names, pivot), config.execution.front_stance_damping, 0.0)


def lifting_end(pivot: str) -> str:
    """The legs that lift (``"front"`` or ``"back"``) when ``pivot``'s feet are the pivot."""
    return {"back": "front", "front": "back"}[check_pivot(pivot)]


def free_leg_mask(joint_names: list[str], pivot: str = "back") -> np.ndarray:
    """Per joint name, whether it is a hip pitch or knee of the legs that lift
    (:func:`lifting_end`)."""
    free = lifting_end(pivot) + "_"
    return np.array([j.startswith(free) and not j.endswith("_roll") for j in joint_names])


def joint_map(joint_names: list[str], pivot: str = "back") -> Callable[[np.ndarray], list[float]]:
    """Template vector (positions or rates) -> the 3-D actuated joints' values in the order of
    ``joint_names`` (:func:`sagittal_to_littledog_joints`: legs mirrored, hip roll 0).

    The template is the back-pivot chain. With ``pivot="front"`` it holds a motion on the front
    feet planned in the mirrored frame (LittleDog is symmetric front to back in the plane): the
    front-pivot chain's vector is its negative."""
    sign = 1.0 if check_pivot(pivot) == "back" else -1.0

    def mapped(vec):
        m = sagittal_to_littledog_joints(sign * np.asarray(vec, dtype=float), pivot=pivot)
        return [m[j] for j in joint_names]

    return mapped


def plan_knots(rear_up_plan: RearUpPlan, joint_names: list[str], pivot: str = "back"):
    """The weight shift's samples (if any) and the plan's knots as Hermite knots of the 3-D
    actuated joints: lists ``(t, Q, V)`` (phase 2 starts at the weight shift's end)."""
    n = len(sagittal_standing_pose())
    mapped = joint_map(joint_names, pivot)
    ws = rear_up_plan.weight_shift
    t1 = ws.end_time if ws is not None else 0.0  # phase 2 starts here
    t = list(rear_up_plan.t + t1)
    Q = [mapped(x[:n]) for x in rear_up_plan.x]
    V = [mapped(x[n:]) for x in rear_up_plan.x]
    if ws is not None:  # phase 1's samples; its last one is the plan's start (both at rest)
        t = list(ws.t[:-1]) + t
        Q = [mapped(q) for q in ws.q[:-1]] + Q
        V = [mapped(v) for v in ws.v[:-1]] + V
    return t, Q, V


def stop_pose(x_end: np.ndarray, stop_time: float) -> np.ndarray:
    """Sagittal pose reached by decelerating uniformly from the state ``x_end`` to rest in
    ``stop_time`` (a sudden stop would jerk the body and make the back feet slide), within the
    sagittal joint limits."""
    n = len(x_end) // 2
    plant = make_sagittal_plant()
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    return np.clip(x_end[:n] + 0.5 * stop_time * x_end[n:], lo, hi)


def plan_feedforward(
    rear_up_plan: RearUpPlan,
    joint_names: list[str],
    config: RearUpConfig,
    t_final: float,
    pivot: str = "back",
) -> PiecewisePolynomial:
    """The feedforward of the 3-D actuators until ``t_final``: on [t_k, t_k+1) the plan's
    torque u_k, each sagittal actuator's torque split equally over the two joints it lumps;
    zero during the weight shift's motion, ramped in over its settle, zero after the plan."""
    n = len(sagittal_standing_pose())
    K = len(rear_up_plan.t)
    mapped = joint_map(joint_names, pivot)
    ws = rear_up_plan.weight_shift
    t1 = ws.end_time if ws is not None else 0.0
    # Feedforward: equal power, τ_i q̇_i = Σ_{left, right} τ_j φ̇_j with φ_j = s q_i, gives
    # τ_j = s τ_i / 2: the angle map applied to the torque, halved.
    U = np.zeros((len(joint_names), K))
    if config.execution.feedforward:
        for k, u in enumerate(rear_up_plan.u):
            tau = np.zeros(n)
            tau[1:] = u  # the actuated sagittal joints 2..5, in actuator order
            U[:, k] = 0.5 * np.array(mapped(tau))
    knots = np.append(rear_up_plan.t + t1, t_final)
    values = np.column_stack([U[:, :-1], np.zeros((len(U), 2))])
    if ws is not None and config.execution.feedforward and ws.settle > 0:
        # Phase 1: no feedforward while the body moves (the four-foot load split is the PD's);
        # during the settle the plan's first torque is ramped in, moving the load onto the
        # back legs before the front feet lift.
        ramp = np.linspace(t1 - ws.settle, t1, 11)
        ramp_values = np.column_stack(
            [np.zeros((len(U), 1)), np.outer(U[:, 0], (ramp - ramp[0]) / ws.settle)]
        )
        u_traj = PiecewisePolynomial.FirstOrderHold(np.concatenate([[0.0], ramp]), ramp_values)
        # From the plan's start the torques are held on their intervals, as planned.
        u_traj.ConcatenateInTime(PiecewisePolynomial.ZeroOrderHold(knots, values))
        return u_traj
    if ws is not None:
        knots = np.concatenate([[0.0], knots])
        values = np.column_stack([np.zeros((len(U), 1)), values])
    return PiecewisePolynomial.ZeroOrderHold(knots, values)


def _desired_littledog(rear_up_plan: RearUpPlan, joint_names: list[str], config: RearUpConfig):
    """Desired joint trajectory and feedforward of the 3-D actuators (plant actuator order).

    The weight shift's samples (if any) and the plan's knots are joined by cubic Hermite
    segments (q and v at both ends, so v_d is the derivative of q_d), mapped through
    :func:`sagittal_to_littledog_joints` (legs mirrored, hip roll 0). After the plan one more
    Hermite segment ends at rest: with a weight shift and ``execution.land_time`` > 0 the
    landing (front hip and knee back to their weight-shift angles), else, if
    ``execution.stop_time`` > 0, a uniform deceleration from the final rates; then that pose is
    held until ``t_final``. The feedforward is :func:`plan_feedforward`'s.

    Returns ``(q_traj, t_motion_end, u_traj, t_plan_end, t_final)``.
    """
    n = len(sagittal_standing_pose())
    mapped = joint_map(joint_names)
    ws = rear_up_plan.weight_shift
    t, Q, Vd = plan_knots(rear_up_plan, joint_names)
    t_plan = float(t[-1])
    if ws is not None and config.execution.land_time > 0:
        # Landing: one Hermite segment from the plan's end (its rates included) back to the
        # weight-shift pose, all four feet on the ground, at rest: the front feet are put
        # down before the forward drift lands the robot on them.
        q_land = rear_up_plan.x[-1][:n].copy()
        q_land[FRONT_THIGH:] = ws.q[-1][FRONT_THIGH:]  # front hip and knee as in phase 1
        t.append(t_plan + config.execution.land_time)
        Q.append(mapped(q_land))
        Vd.append([0.0] * len(joint_names))
    elif config.execution.stop_time > 0:
        t.append(t_plan + config.execution.stop_time)
        Q.append(mapped(stop_pose(rear_up_plan.x[-1], config.execution.stop_time)))
        Vd.append([0.0] * len(joint_names))
    q_traj = PiecewisePolynomial.CubicHermite(np.array(t), np.array(Q).T, np.array(Vd).T)
    t_motion = float(t[-1])
    t_final = t_motion + max(config.execution.hold, config.execution.time_step)
    u_traj = plan_feedforward(rear_up_plan, joint_names, config, t_final)
    return q_traj, t_motion, u_traj, t_plan, t_final


class _DesiredState(LeafSystem):
    """Time -> [q_d; v_d] of the actuated joints: the Hermite curve, then the final pose held.

    .. pydrake_system::

        name: _DesiredState
        output_ports:
        - desired_state
    """

    def __init__(self, q_traj, t_end: float):
        super().__init__()
        self._q, self._qd, self._t_end = q_traj, q_traj.derivative(1), t_end
        self.DeclareVectorOutputPort("desired_state", 2 * q_traj.rows(), self._calc)

    def value(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if t < self._t_end:
            return self._q.value(t).ravel(), self._qd.value(t).ravel()
        return self._q.value(self._t_end).ravel(), np.zeros(self._q.rows())

    def _calc(self, context, output):
        q, v = self.value(context.get_time())
        output.SetFromVector(np.concatenate([q, v]))


@dataclass
class LittleDogExecution:
    """The assembled 3-D execution diagram (:func:`build_execution`)."""

    diagram: object
    plant: MultibodyPlant
    desired: object  # _DesiredState: q_d(t), v_d(t) for the actuator PD
    logger: VectorLogSink
    u_traj: PiecewisePolynomial  # feedforward torque
    joint_names: list[str]
    t_final: float
    kp: np.ndarray  # per actuator, N m/rad
    kd: np.ndarray  # per actuator, N m s/rad
    command_log: VectorLogSink  # the desired state the servos were given, every plant step
    servo_state_log: VectorLogSink  # the plant state, every plant step
    actuation_log: VectorLogSink  # Drake's net actuation of the robot, every plant step
    feedforward_log: VectorLogSink  # the feedforward the servos were given, every plant step
    stance_damping: np.ndarray | None = None  # per actuator, its joint's damping (N m s/rad)
    t_stance_end: float = 0.0  # ... until this time (s), then 0


def build_execution(
    desired: Callable[[list[str]], DesiredMotion],
    config: RearUpConfig,
    *,
    meshcat=None,
    step=None,
    set_down: SetDownSettings | None = None,
    name: str = "littledog_rear_up",
    pivot: str = "back",
) -> LittleDogExecution:
    """The discrete 3-D LittleDog (ground, and ``step`` if given) with its actuator PD driven by
    ``desired(actuator joint names)``: desired state and feedforward sources, a state logger,
    an optional Meshcat.

    Args:
      desired: maps the plant's actuator joint names (its actuator order) to the motion.
      config: plant step, PD gains per leg (:func:`actuator_gains`), log period.
      meshcat: an optional Meshcat (a MeshcatVisualizer is added; never started here).
      step: an object with ``height``, ``x_edge``, ``depth``, ``width`` and ``friction``
        (:class:`~tspfl_drake.rear_up.step_config.StepConfig`), added by
        :func:`~tspfl_drake.robots.littledog.add_step`; None for flat ground.
      set_down: if given, a :class:`~tspfl_drake.rear_up.set_down.FrontFootSetDown` between
        the desired path and the servos sets the lifting feet down from its ``t_start``.
      pivot: the feet the motion pivots on (``"front"``: a motion on the front feet, planned in
        the mirrored template; :func:`joint_map`); the other legs get the compliant gains.
    """
    config.validate()
    builder, plant, scene_graph = make_littledog_plant(config.execution.time_step, finalize=False)
    if step is not None:
        add_step(
            plant,
            step.height,
            step.x_edge,
            depth=step.depth,
            width=step.width,
            friction=step.friction,
        )
    instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    indices = list(plant.GetJointActuatorIndices())
    names = [plant.get_joint_actuator(a).joint().name() for a in indices]
    kp_all, kd_all = actuator_gains(names, config, pivot)
    for a, kp, kd in zip(indices, kp_all, kd_all, strict=True):
        plant.get_joint_actuator(a).set_controller_gains(PdControllerGains(p=kp, d=kd))
    plant.Finalize()
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(instance)]
    joint_names = [a.joint().name() for a in actuators]
    kp, kd = actuator_gains(joint_names, config, pivot)
    motion = desired(joint_names)
    source = builder.AddNamedSystem(
        "desired_joint_state", _DesiredState(motion.q_traj, motion.t_motion)
    )
    command = source.get_output_port()
    ff = builder.AddNamedSystem("feedforward", TrajectorySource(motion.u_traj))
    feedforward = ff.get_output_port()
    if set_down is not None:
        end = lifting_end(pivot)
        servo = builder.AddNamedSystem(
            f"{end}_foot_set_down",
            FrontFootSetDown(plant, joint_names, set_down, config.execution.time_step, end=end),
        )
        builder.Connect(command, servo.GetInputPort("base_desired"))
        builder.Connect(plant.get_state_output_port(), servo.GetInputPort("state"))
        command = servo.GetOutputPort("desired_state")
    builder.Connect(command, plant.get_desired_state_input_port(instance))
    h = config.execution.time_step
    command_log = builder.AddNamedSystem("desired_log", VectorLogSink(2 * len(joint_names), h))
    builder.Connect(command, command_log.get_input_port())
    servo_state_log = builder.AddNamedSystem(
        "servo_state_log", VectorLogSink(plant.num_multibody_states(), h)
    )
    builder.Connect(plant.get_state_output_port(), servo_state_log.get_input_port())
    actuation_log = builder.AddNamedSystem(
        "actuation_log", VectorLogSink(plant.num_actuated_dofs(instance), h)
    )
    builder.Connect(plant.get_net_actuation_output_port(instance), actuation_log.get_input_port())
    builder.Connect(feedforward, plant.get_actuation_input_port(instance))
    feedforward_log = builder.AddNamedSystem("feedforward_log", VectorLogSink(len(joint_names), h))
    builder.Connect(feedforward, feedforward_log.get_input_port())
    logger = builder.AddNamedSystem(
        "state_log", VectorLogSink(plant.num_multibody_states(), config.execution.log_period)
    )
    builder.Connect(plant.get_state_output_port(), logger.get_input_port())
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name(name)
    return LittleDogExecution(
        diagram,
        plant,
        source,
        logger,
        motion.u_traj,
        joint_names,
        motion.t_final,
        kp,
        kd,
        command_log,
        servo_state_log,
        actuation_log,
        feedforward_log,
        stance_damping(joint_names, config, pivot),
        motion.t_stance_end,
    )


def run_execution(
    ex: LittleDogExecution,
    q0: np.ndarray,
    v0: np.ndarray,
    *,
    on_simulator=None,
    until: float | None = None,
) -> LittleDogLog:
    """Runs an assembled execution from the sagittal state (q0, v0) (legs mirrored, back feet at
    the world origin) to its ``t_final`` (or ``until``, if earlier) and returns the log."""
    diagram, plant, logger = ex.diagram, ex.plant, ex.logger
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    set_littledog_from_sagittal(plant, ctx, q0, v0)
    damped = _set_stance_damping(ex, ctx, on=True)
    sim.Initialize()
    if on_simulator is not None:
        on_simulator(sim)
    t_end = ex.t_final if until is None else min(until, ex.t_final)
    if damped and ex.t_stance_end < t_end:
        # The joints' damping is a context parameter: the run stops at the stance's end,
        # clears it and goes on (the steps from t_stance_end on are undamped).
        sim.AdvanceTo(ex.t_stance_end)
        _set_stance_damping(ex, ctx, on=False)
    sim.AdvanceTo(t_end)
    log = logger.FindLog(sim.get_context())
    return LittleDogLog(
        t=np.array(log.sample_times()),
        x=np.array(log.data()).T,
        position_names=list(plant.GetPositionNames()),
        actuator_joint_names=ex.joint_names,
        servo=servo_log(ex, sim.get_context()),
    )


def _set_stance_damping(ex: LittleDogExecution, plant_context, *, on: bool) -> bool:
    """Sets (``on``) or clears the joints' stance damping in the plant's context; returns
    whether any joint is damped."""
    if ex.stance_damping is None or not np.any(ex.stance_damping > 0) or ex.t_stance_end <= 0:
        return False
    inst = ex.plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    for name, d in zip(ex.joint_names, ex.stance_damping, strict=True):
        if d > 0:
            joint = ex.plant.GetJointByName(name, inst)
            joint.SetDampingVector(plant_context, [float(d) if on else 0.0])
    return True


def servo_log(ex: LittleDogExecution, root_context) -> ServoLog:
    """The per-step servo record of a finished run (see :class:`ServoLog`)."""
    plant = ex.plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    states = ex.servo_state_log.FindLog(root_context)
    t_all = np.array(states.sample_times())
    x = np.array(states.data()).T
    command = np.array(ex.command_log.FindLog(root_context).data()).T
    actuation = np.array(ex.actuation_log.FindLog(root_context).data()).T
    uff = np.array(ex.feedforward_log.FindLog(root_context).data()).T
    if not (len(t_all) == len(command) == len(actuation) == len(uff)):  # one period
        raise RuntimeError("the servo loggers disagree on the plant steps")
    joints = [plant.GetJointByName(j, inst) for j in ex.joint_names]
    nq, n = plant.num_positions(), len(ex.joint_names)
    q = x[:, [j.position_start() for j in joints]]
    v = x[:, [nq + j.velocity_start() for j in joints]]
    limits = np.array(
        [plant.GetJointActuatorByName(j, inst).effort_limit() for j in ex.joint_names]
    )
    return ServoLog(
        t=t_all[1:],
        q=q[1:],
        v=v[1:],
        q_desired=command[:-1, :n],
        v_desired=command[:-1, n:],
        u_feedforward=uff[:-1],
        net_actuation=actuation[1:],
        kp=ex.kp,
        kd=ex.kd,
        effort_limit=limits,
        stance_damping=ex.stance_damping,
        t_stance_end=ex.t_stance_end,
    )


def _rear_up_motion(rear_up_plan: RearUpPlan, config: RearUpConfig):
    def desired(joint_names):
        q_traj, t_motion, u_traj, _, t_final = _desired_littledog(rear_up_plan, joint_names, config)
        ws = rear_up_plan.weight_shift
        t1 = ws.end_time if ws is not None else 0.0  # the plan's start
        return DesiredMotion(q_traj, t_motion, u_traj, t_final, t_stance_end=t1)

    return desired


def build_littledog_execution(
    rear_up_plan: RearUpPlan, config: RearUpConfig | None = None, *, meshcat=None
) -> LittleDogExecution:
    """The discrete 3-D LittleDog with its actuator PD driven by the plan (see
    :mod:`tspfl_drake.rear_up`): desired state and feedforward sources, a state logger, an
    optional Meshcat."""
    config = (config or RearUpConfig()).validate()
    return build_execution(_rear_up_motion(rear_up_plan, config), config, meshcat=meshcat)


def simulate_littledog(
    rear_up_plan: RearUpPlan,
    config: RearUpConfig | None = None,
    *,
    meshcat=None,
    on_simulator=None,
    until: float | None = None,
) -> LittleDogLog:
    """Executes the plan on the discrete 3-D LittleDog (see :mod:`tspfl_drake.rear_up`) and
    logs it (to the motion's end, or to ``until`` s if that is earlier).

    Args:
      rear_up_plan: from :func:`plan_rear_up`.
      config: settings (PD gains, time step, hold time, feedforward, log period).
      meshcat: an optional ``pydrake.geometry.Meshcat``; a MeshcatVisualizer is added if given
        (this function never starts a Meshcat server itself).
      on_simulator: called with the Simulator before it advances (a progress monitor).
    """
    config = (config or RearUpConfig()).validate()
    ex = build_littledog_execution(rear_up_plan, config, meshcat=meshcat)
    n = len(sagittal_standing_pose())
    ws = rear_up_plan.weight_shift
    # Phase 1 starts from the nominal stance at rest, else the plan's start.
    q0, v0 = (
        (ws.q[0], ws.v[0]) if ws is not None else (rear_up_plan.x[0][:n], rear_up_plan.x[0][n:])
    )
    return run_execution(ex, q0, v0, on_simulator=on_simulator, until=until)


def simulate_sagittal(rear_up_plan: RearUpPlan, *, samples_per_interval: int = 10) -> dict:
    """Replays the plan's torques open loop on the continuous sagittal plant (Drake Simulator).

    Returns the sampled times ``t`` and states ``x`` (positions then velocities).
    """
    plant = make_sagittal_plant()
    return replay_torques(
        plant,
        plant.get_actuation_input_port(),
        rear_up_plan,
        samples_per_interval=samples_per_interval,
    )


def replay_torques(system, port, rear_up_plan: RearUpPlan, *, samples_per_interval: int) -> dict:
    """Drake's Simulator on ``system`` (a continuous plant or leaf system whose continuous
    state is [q; q̇]) from the plan's start, each torque fixed on ``port`` over its interval:
    RK5 at accuracy 1e-10. Returns the sampled times ``t``, states ``x`` and torques ``u``."""
    sim = Simulator(system)
    ctx = sim.get_mutable_context()
    ctx.SetContinuousState(rear_up_plan.x[0])
    ResetIntegratorFromFlags(sim, "runge_kutta5", 1e-3)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    port.FixValue(ctx, rear_up_plan.u[0])
    sim.Initialize()
    ts, xs, us = [0.0], [rear_up_plan.x[0].copy()], [rear_up_plan.u[0]]
    for k, u in enumerate(rear_up_plan.u):
        port.FixValue(ctx, u)
        t_a, t_b = rear_up_plan.t[k], rear_up_plan.t[k + 1]
        for tt in np.linspace(t_a, t_b, samples_per_interval + 1)[1:]:
            sim.AdvanceTo(float(tt))
            ts.append(float(tt))
            xs.append(ctx.get_continuous_state_vector().CopyToVector())
            us.append(u)
    return dict(t=np.array(ts), x=np.array(xs), u=np.array(us))
