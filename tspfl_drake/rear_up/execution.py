"""Execution of a rear-up on the 3-D LittleDog (discrete plant, SAP contact, actuator PD), and
the open-loop replay of the plan on the continuous sagittal plant.
"""

from __future__ import annotations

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
from tspfl_drake.rear_up.template import FRONT_THIGH, make_sagittal_plant
from tspfl_drake.robots.littledog import LITTLEDOG_MODEL_NAME, make_littledog_plant
from tspfl_drake.robots.littledog_poses import (
    sagittal_standing_pose,
    sagittal_to_littledog_joints,
    set_littledog_from_sagittal,
)


@dataclass
class LittleDogLog:
    """Logged 3-D state: ``x[i]`` = full plant state (positions, then velocities) at ``t[i]``."""

    t: np.ndarray
    x: np.ndarray
    position_names: list[str]
    # Per log sample, per actuator (plant actuator order): commanded (q_d, v_d, u_ff).
    q_desired: np.ndarray
    v_desired: np.ndarray
    u_feedforward: np.ndarray
    actuator_joint_names: list[str]


def _desired_littledog(rear_up_plan: RearUpPlan, joint_names: list[str], config: RearUpConfig):
    """Desired joint trajectory and feedforward of the 3-D actuators (plant actuator order).

    The weight shift's samples (if any) and the plan's knots are joined by cubic Hermite
    segments (q and v at both ends, so v_d is the derivative of q_d), mapped through
    :func:`sagittal_to_littledog_joints` (legs mirrored, hip roll 0). After the plan one more
    Hermite segment ends at rest: with a weight shift and ``execution.land_time`` > 0 the
    landing (front hip and knee back to their weight-shift angles), else, if
    ``execution.stop_time`` > 0, a uniform deceleration from the final rates; then that pose is
    held until ``t_final``.
    The feedforward on [t_k, t_k+1) is the plan's torque u_k, each sagittal actuator's torque
    split equally over the two joints it lumps, and zero after the plan.

    Returns ``(q_traj, t_motion_end, u_traj, t_plan_end, t_final)``.
    """
    n = len(sagittal_standing_pose())
    K = len(rear_up_plan.t)

    def mapped(vec):
        m = sagittal_to_littledog_joints(vec)
        return [m[j] for j in joint_names]

    ws = rear_up_plan.weight_shift
    t1 = ws.end_time if ws is not None else 0.0  # phase 2 starts here
    t = list(rear_up_plan.t + t1)
    Q = [mapped(x[:n]) for x in rear_up_plan.x]
    Vd = [mapped(x[n:]) for x in rear_up_plan.x]
    if ws is not None:  # phase 1's samples; its last one is the plan's start (both at rest)
        t = list(ws.t[:-1]) + t
        Q = [mapped(q) for q in ws.q[:-1]] + Q
        Vd = [mapped(v) for v in ws.v[:-1]] + Vd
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
        # Uniform deceleration from the plan's final joint rates to rest: a sudden stop would
        # jerk the body and make the back feet slide. Sagittal joint limits keep it in range.
        x_end = rear_up_plan.x[-1]
        plant = make_sagittal_plant()
        lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        q_stop = np.clip(x_end[:n] + 0.5 * config.execution.stop_time * x_end[n:], lo, hi)
        t.append(t_plan + config.execution.stop_time)
        Q.append(mapped(q_stop))
        Vd.append([0.0] * len(joint_names))
    q_traj = PiecewisePolynomial.CubicHermite(np.array(t), np.array(Q).T, np.array(Vd).T)
    t_motion = float(t[-1])
    t_final = t_motion + max(config.execution.hold, config.execution.time_step)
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
        return q_traj, t_motion, u_traj, t_plan, t_final
    if ws is not None:
        knots = np.concatenate([[0.0], knots])
        values = np.column_stack([np.zeros((len(U), 1)), values])
    u_traj = PiecewisePolynomial.ZeroOrderHold(knots, values)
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
    """The assembled 3-D execution diagram of a rear-up (:func:`build_littledog_execution`)."""

    diagram: object
    plant: MultibodyPlant
    desired: object  # _DesiredState: q_d(t), v_d(t) for the actuator PD
    logger: VectorLogSink
    u_traj: PiecewisePolynomial  # feedforward torque
    joint_names: list[str]
    t_final: float


def build_littledog_execution(
    rear_up_plan: RearUpPlan, config: RearUpConfig | None = None, *, meshcat=None
) -> LittleDogExecution:
    """The discrete 3-D LittleDog with its actuator PD driven by the plan (see
    :mod:`tspfl_drake.rear_up`): desired state and feedforward sources, a state logger, an
    optional Meshcat."""
    config = (config or RearUpConfig()).validate()
    builder, plant, scene_graph = make_littledog_plant(config.execution.time_step, finalize=False)
    instance = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    gains = PdControllerGains(p=config.execution.pd_kp, d=config.execution.pd_kd)
    for a in plant.GetJointActuatorIndices():
        plant.get_joint_actuator(a).set_controller_gains(gains)
    plant.Finalize()
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(instance)]
    joint_names = [a.joint().name() for a in actuators]
    q_traj, t_motion, u_traj, _, t_final = _desired_littledog(rear_up_plan, joint_names, config)
    desired = builder.AddNamedSystem("desired_joint_state", _DesiredState(q_traj, t_motion))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(instance))
    ff = builder.AddNamedSystem("feedforward", TrajectorySource(u_traj))
    builder.Connect(ff.get_output_port(), plant.get_actuation_input_port(instance))
    logger = builder.AddNamedSystem(
        "state_log", VectorLogSink(plant.num_multibody_states(), config.execution.log_period)
    )
    builder.Connect(plant.get_state_output_port(), logger.get_input_port())
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("littledog_rear_up")
    return LittleDogExecution(diagram, plant, desired, logger, u_traj, joint_names, t_final)


def simulate_littledog(
    rear_up_plan: RearUpPlan,
    config: RearUpConfig | None = None,
    *,
    meshcat=None,
    on_simulator=None,
) -> LittleDogLog:
    """Executes the plan on the discrete 3-D LittleDog (see :mod:`tspfl_drake.rear_up`) and
    logs it.

    Args:
      rear_up_plan: from :func:`plan_rear_up`.
      config: settings (PD gains, time step, hold time, feedforward, log period).
      meshcat: an optional ``pydrake.geometry.Meshcat``; a MeshcatVisualizer is added if given
        (this function never starts a Meshcat server itself).
      on_simulator: called with the Simulator before it advances (a progress monitor).
    """
    ex = build_littledog_execution(rear_up_plan, config, meshcat=meshcat)
    diagram, plant, desired, logger = ex.diagram, ex.plant, ex.desired, ex.logger
    u_traj, joint_names, t_final = ex.u_traj, ex.joint_names, ex.t_final
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    n = len(sagittal_standing_pose())
    ws = rear_up_plan.weight_shift
    if ws is not None:  # phase 1 starts from the nominal stance at rest
        set_littledog_from_sagittal(plant, ctx, ws.q[0], ws.v[0])
    else:
        set_littledog_from_sagittal(plant, ctx, rear_up_plan.x[0][:n], rear_up_plan.x[0][n:])
    sim.Initialize()
    if on_simulator is not None:
        on_simulator(sim)
    sim.AdvanceTo(t_final)
    log = logger.FindLog(sim.get_context())
    t = np.array(log.sample_times())
    x = np.array(log.data()).T
    qv = [desired.value(float(tt)) for tt in t]
    uff = np.array([u_traj.value(min(float(tt), t_final)).ravel() for tt in t])
    return LittleDogLog(
        t=t,
        x=x,
        position_names=list(plant.GetPositionNames()),
        q_desired=np.array([a for a, _ in qv]),
        v_desired=np.array([b for _, b in qv]),
        u_feedforward=uff,
        actuator_joint_names=joint_names,
    )


def simulate_sagittal(rear_up_plan: RearUpPlan, *, samples_per_interval: int = 10) -> dict:
    """Replays the plan's torques open loop on the continuous sagittal plant (Drake Simulator).

    Returns the sampled times ``t`` and states ``x`` (positions then velocities).
    """
    plant = make_sagittal_plant()
    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(ctx, rear_up_plan.x[0])
    ResetIntegratorFromFlags(sim, "runge_kutta5", 1e-3)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    port = plant.get_actuation_input_port()
    port.FixValue(ctx, rear_up_plan.u[0])
    sim.Initialize()
    ts, xs, us = [0.0], [rear_up_plan.x[0].copy()], [rear_up_plan.u[0]]
    for k, u in enumerate(rear_up_plan.u):
        port.FixValue(ctx, u)
        t_a, t_b = rear_up_plan.t[k], rear_up_plan.t[k + 1]
        for tt in np.linspace(t_a, t_b, samples_per_interval + 1)[1:]:
            sim.AdvanceTo(float(tt))
            ts.append(float(tt))
            xs.append(plant.GetPositionsAndVelocities(ctx).copy())
            us.append(u)
    return dict(t=np.array(ts), x=np.array(xs), u=np.array(us))
