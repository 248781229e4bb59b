"""Diagram builders: plant + controller + trajectory source (+ balance, noise, Meshcat, logs).

* :func:`build_task_tracking`: any task y = f(q) tracking a given y_d(t) (the Acrobot of Fig. 2).
* :func:`build_plan_tracking`: follow a :class:`~tspfl_drake.plan.Plan` in one of four modes,

  - ``"task"``: ``TrajectorySource`` of the plan's y_d (with ẏ_d, ÿ_d) → :class:`TaskSpacePD`
    → :class:`TaskSpacePFL` → plant;
  - ``"joint"``: the plan's actuated-joint trajectory → Drake's ``PidController`` (PD) on the
    actuated joints, plus the plan's feedforward torque (position-controlled robots);
  - ``"open_loop"``: replay of the plan's ``u``;
  - ``"tvlqr"``: time-varying LQR along the plan (:mod:`tspfl_drake.tvlqr`, Drake's
    ``FiniteHorizonLinearQuadraticRegulator``), the plan's torque plus K(t) times the state
    error;

  optionally switching to the LQR :class:`~tspfl_drake.balance.BalanceController` when the plan
  ends, with Gaussian state-measurement noise, and with a simulated plant that differs from the
  controller's model (robustness studies).

Library code never starts Meshcat: pass one in (``meshcat=Meshcat()``) to visualize.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.geometry import Meshcat
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial, Trajectory

from tspfl_drake import models
from tspfl_drake.pd import PosturePD, PostureTrackingPD, TaskSpacePD
from tspfl_drake.pfl import TaskSpacePFL
from tspfl_drake.plan import Plan, check_plant_matches, resimulate
from tspfl_drake.task_space import TaskOutput, TaskSpace


@dataclass
class TrackingSystems:
    """Handles into a built tracking diagram."""

    diagram: Diagram
    plant: MultibodyPlant
    controller: TaskSpacePFL
    pd: TaskSpacePD
    task: TaskSpace
    state_log: VectorLogSink
    actuation_log: VectorLogSink
    y_log: VectorLogSink
    effort_ratio_log: VectorLogSink
    visualizer: object | None = None


def add_visualizer(builder, scene_graph, meshcat: Meshcat | None):
    """Adds a MeshcatVisualizer if ``meshcat`` is given; returns it (or None)."""
    if meshcat is None:
        return None
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

    params = MeshcatVisualizerParams(role=Role.kIllustration)
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)


def build_task_tracking(
    *,
    spec: models.PendulumSpec | str,
    task_factory: Callable[[MultibodyPlant], TaskSpace],
    y_desired: Trajectory,
    kp,
    kd,
    wrap_angles=(),
    controller_options: dict | None = None,
    posture: tuple | None = None,
    meshcat: Meshcat | None = None,
    publish_period: float = 0.01,
) -> TrackingSystems:
    """TrajectorySource(y_d, ẏ_d, ÿ_d) → TaskSpacePD → TaskSpacePFL → plant, with logs.

    Args:
      spec: the pendulum (pattern string or PendulumSpec).
      task_factory: builds the task space from the finalized plant.
      y_desired: desired task trajectory (p rows); must be twice differentiable.
      kp, kd: PD gains (see :class:`TaskSpacePD`).
      wrap_angles: task outputs whose error is wrapped to [-π, π).
      controller_options: keyword options of :class:`TaskSpacePFL`.
      posture: optional ``(q2_nominal, kp, kd)``: a :class:`PosturePD` secondary task wired to
        the controller's ``q2dd_ref`` (Theorem 2's null space).
      meshcat: if given, a MeshcatVisualizer is added.
      publish_period: logging period, in s.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    models.add_pendulum(plant, spec)
    plant.Finalize()
    task = task_factory(plant)
    ctrl = builder.AddNamedSystem("tspfl", TaskSpacePFL(plant, task, **(controller_options or {})))
    pd = builder.AddNamedSystem(
        "task_pd", TaskSpacePD(task.p, kp=kp, kd=kd, wrap_angles=wrap_angles)
    )
    source = builder.AddNamedSystem(
        "y_desired", TrajectorySource(y_desired, output_derivative_order=2)
    )
    builder.Connect(plant.get_state_output_port(), ctrl.GetInputPort("state"))
    builder.Connect(ctrl.GetOutputPort("actuation"), plant.get_actuation_input_port())
    builder.Connect(ctrl.GetOutputPort("y"), pd.GetInputPort("y"))
    builder.Connect(ctrl.GetOutputPort("ydot"), pd.GetInputPort("ydot"))
    builder.Connect(source.get_output_port(), pd.GetInputPort("desired"))
    builder.Connect(pd.GetOutputPort("v_desired"), ctrl.GetInputPort("v_desired"))
    if posture is not None:
        q2n, pkp, pkd = posture
        post = builder.AddNamedSystem("posture", PosturePD(plant, q2n, kp=pkp, kd=pkd))
        builder.Connect(plant.get_state_output_port(), post.GetInputPort("state"))
        builder.Connect(post.GetOutputPort("q2dd_ref"), ctrl.GetInputPort("q2dd_ref"))
    logs = dict(
        state_log=LogVectorOutput(plant.get_state_output_port(), builder, publish_period),
        actuation_log=LogVectorOutput(ctrl.GetOutputPort("actuation"), builder, publish_period),
        y_log=LogVectorOutput(ctrl.GetOutputPort("y"), builder, publish_period),
        effort_ratio_log=LogVectorOutput(
            ctrl.GetOutputPort("effort_ratio"), builder, publish_period
        ),
    )
    vis = add_visualizer(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("task_space_tracking")
    return TrackingSystems(
        diagram=diagram, plant=plant, controller=ctrl, pd=pd, task=task, visualizer=vis, **logs
    )


# --------------------------------------------------------------------------------------------
# Plan tracking


@dataclass
class PlanReference:
    """A plan sampled densely by Drake's open-loop re-simulation (the reference to track).

    Attributes:
      t: sample times (s), ``samples_per_step`` per plan interval.
      x: states [q, v] at ``t``.
      y, ydot: COM angle+length task output and its rate at ``t``.
      plan: the plan itself (its ``u`` is the feedforward).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    ydot: np.ndarray
    plan: Plan

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def y_trajectory(self) -> PiecewisePolynomial:
        """y_d(t): cubic Hermite through the exact y and ẏ samples (ÿ_d piecewise linear)."""
        return PiecewisePolynomial.CubicHermite(self.t, self.y.T, self.ydot.T)

    def joint_trajectory(self, indices) -> PiecewisePolynomial:
        """q_d(t) of the given position indices: cubic Hermite through q and q̇."""
        n = self.x.shape[1] // 2
        idx = np.asarray(indices, dtype=int)
        return PiecewisePolynomial.CubicHermite(self.t, self.x[:, idx].T, self.x[:, n + idx].T)

    def state_trajectory(self, model, until: float | None = None) -> PiecewisePolynomial:
        """x(t) up to ``until`` (default: the end): cubic Hermite through the sampled states,
        with ``model``'s own time derivatives under the plan's torques at every sample."""
        stop = self.t[-1] if until is None else until
        sel = self.t <= stop + 1e-9
        u = self.u_trajectory()
        ctx = model.CreateDefaultContext()
        xdot = []
        for t, x in zip(self.t[sel], self.x[sel]):
            model.SetPositionsAndVelocities(ctx, x)
            model.get_actuation_input_port().FixValue(ctx, u.value(t).ravel())
            xdot.append(model.EvalTimeDerivatives(ctx).CopyToVector())
        return PiecewisePolynomial.CubicHermite(self.t[sel], self.x[sel].T, np.array(xdot).T)

    def u_trajectory(self) -> PiecewisePolynomial:
        """The plan's torques, held on [t_u[i], t_u[i+1]) (zero-order hold)."""
        u = self.plan.u
        return PiecewisePolynomial.ZeroOrderHold(self.plan.t_u, np.vstack([u, u[-1:]]).T)


def plan_reference(plant, plan: Plan, *, samples_per_step: int = 10) -> PlanReference:
    """Samples ``plan`` by re-simulating it open loop in Drake (:func:`resimulate`)."""
    from tspfl_drake.task_space import ComAngleLength

    rs = resimulate(plant, plan, samples_per_step=samples_per_step)
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    n = plant.num_positions()
    ys, yds = [], []
    for x in rs.x:
        plant.SetPositionsAndVelocities(ctx, x)
        y, J, _ = task.Eval(plant, ctx)
        ys.append(y)
        yds.append(J @ x[n:])
    return PlanReference(t=rs.t, x=rs.x, y=np.array(ys), ydot=np.array(yds), plan=plan)


@dataclass
class StateNoise:
    """Gaussian noise on the measured state, sampled and held at ``rate`` Hz.

    Attributes:
      q_std: standard deviation on every angle (rad).
      v_std: standard deviation on every rate (rad/s).
      rate: sampling rate (Hz).
    """

    q_std: float = 1e-3
    v_std: float = 1e-2
    rate: float = 200.0


@dataclass
class PlanTracking:
    """Handles into a diagram built by :func:`build_plan_tracking`."""

    diagram: Diagram
    plant: MultibodyPlant  # the simulated plant (in the diagram)
    model: MultibodyPlant  # the controller's model (may differ from ``plant``)
    mode: str
    reference: PlanReference
    state_log: VectorLogSink  # true plant state
    actuation_log: VectorLogSink  # torque applied (after the effort-limit clamp)
    demanded_log: VectorLogSink  # torque demanded by the controller (before the clamp)
    y_log: VectorLogSink  # true COM angle and length (from the plant's state)
    controller: object | None = None  # TaskSpacePFL ("task") or TvlqrController ("tvlqr")
    balance: object | None = None  # UprightLqr when a balance phase follows the plan
    visualizer: object | None = None
    t_switch: float | None = None
    tvlqr: object | None = None  # the PlanTvlqr design in "tvlqr" mode (reusable)


MODES = ("task", "joint", "open_loop", "tvlqr")


def build_plan_tracking(
    *,
    plan: Plan,
    mode: str = "task",
    spec: models.PendulumSpec | str | None = None,
    simulated_spec: models.PendulumSpec | str | None = None,
    kp=None,
    kd=None,
    posture="plan",
    posture_gains: tuple = (25.0, 10.0),
    balance: bool = False,
    balance_weights: tuple = (10.0, 1.0, 1.0),
    noise: StateNoise | None = None,
    reference: PlanReference | None = None,
    controller_options: dict | None = None,
    tvlqr=None,
    tvlqr_weights: tuple = (10.0, 1.0, 1.0),
    meshcat: Meshcat | None = None,
    publish_period: float = 0.01,
) -> PlanTracking:
    """Tracks ``plan`` (see the module docstring for the four modes).

    Args:
      plan: the plan (its recorded pendulum, :meth:`Plan.pendulum_spec`, is used unless
        ``spec`` is given).
      mode: ``"task"``, ``"joint"``, ``"open_loop"`` or ``"tvlqr"``.
      spec: the controller's model (default: the plan's own pendulum); its torque limit must be
        the plan's (:class:`~tspfl_drake.errors.PlanModelMismatchError` otherwise).
      simulated_spec: the simulated plant (default: ``spec``); e.g. with perturbed masses.
      kp, kd: PD gains: task space (p entries) in ``"task"`` mode, per actuated joint in
        ``"joint"`` mode; defaults 25/10 (task) and 50/5 (joint).
      posture: Theorem 2's null-space task in ``"task"`` mode: ``"plan"`` (default) tracks the
        plan's actuated-joint trajectory (:class:`PostureTrackingPD`), an array holds a fixed
        posture q2* (:class:`PosturePD`), ``None`` keeps the minimum-norm solution.
      posture_gains: ``(kp, kd)`` of that secondary task.
      balance: switch to the upright LQR (:mod:`tspfl_drake.balance`) when the plan ends.
      balance_weights: ``(q_weight, v_weight, r_weight)`` of that LQR.
      noise: Gaussian state-measurement noise seen by every controller (not by the logs); seed
        it through ``diagram.SetRandomContext`` (see :func:`simulate_plan_tracking`).
      reference: a precomputed :func:`plan_reference` (it costs one re-simulation).
      controller_options: keyword options of :class:`TaskSpacePFL`.
      tvlqr: a precomputed :func:`~tspfl_drake.tvlqr.plan_tvlqr` design for ``"tvlqr"`` mode
        (its Riccati integration costs about 2 s per second of plan).
      tvlqr_weights: ``(q_weight, v_weight, r_weight)`` of that design when it is computed here.
      meshcat: if given, a MeshcatVisualizer is added.
      publish_period: logging period, in s.
    Every controller's output passes a ``Saturation`` at the actuators' effort limits before the
    plant, so ``actuation_log`` is what the robot can apply; ``demanded_log`` is the demand.
    """
    from pydrake.systems.controllers import PidController
    from pydrake.systems.primitives import Adder, Gain, RandomSource, Saturation

    from tspfl_drake import balance as bal
    from tspfl_drake.task_space import ComAngleLength

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    spec = spec if spec is not None else plan.pendulum_spec()
    simulated_spec = simulated_spec if simulated_spec is not None else spec
    model = models.make_pendulum_plant(spec)
    if models.joint_pattern(model) != plan.pattern:
        raise ValueError(f"plan is for {plan.pattern}, model is {models.joint_pattern(model)}")
    check_plant_matches(model, plan)  # an explicit spec with other limits would only saturate
    reference = reference or plan_reference(model, plan)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    models.add_pendulum(plant, simulated_spec)
    plant.Finalize()
    nx, nu = plant.num_multibody_states(), plant.num_actuators()
    n = plant.num_positions()
    limits = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    measured = plant.get_state_output_port()
    if noise is not None:
        src = builder.AddNamedSystem(
            "noise", RandomSource(RandomDistribution.kGaussian, nx, 1.0 / noise.rate)
        )
        scale = builder.AddNamedSystem(
            "noise_std", Gain(np.r_[np.full(n, noise.q_std), np.full(n, noise.v_std)])
        )
        add = builder.AddNamedSystem("measured_state", Adder(2, nx))
        builder.Connect(src.get_output_port(), scale.get_input_port())
        builder.Connect(plant.get_state_output_port(), add.get_input_port(0))
        builder.Connect(scale.get_output_port(), add.get_input_port(1))
        measured = add.get_output_port()
    ctrl = None
    if mode == "task":
        task = ComAngleLength(model)
        ctrl = builder.AddNamedSystem(
            "tspfl", TaskSpacePFL(model, task, **(controller_options or {}))
        )
        pd = builder.AddNamedSystem(
            "task_pd",
            TaskSpacePD(task.p, kp=25.0 if kp is None else kp, kd=10.0 if kd is None else kd),
        )
        source = builder.AddNamedSystem(
            "y_desired", TrajectorySource(reference.y_trajectory(), output_derivative_order=2)
        )
        builder.Connect(measured, ctrl.GetInputPort("state"))
        builder.Connect(ctrl.GetOutputPort("y"), pd.GetInputPort("y"))
        builder.Connect(ctrl.GetOutputPort("ydot"), pd.GetInputPort("ydot"))
        builder.Connect(source.get_output_port(), pd.GetInputPort("desired"))
        builder.Connect(pd.GetOutputPort("v_desired"), ctrl.GetInputPort("v_desired"))
        if posture == "plan":
            act = np.flatnonzero(models.actuated_velocity_mask(model))
            post = builder.AddNamedSystem(
                "posture", PostureTrackingPD(model, kp=posture_gains[0], kd=posture_gains[1])
            )
            q2d = builder.AddNamedSystem(
                "q2_desired",
                TrajectorySource(reference.joint_trajectory(act), output_derivative_order=2),
            )
            builder.Connect(measured, post.GetInputPort("state"))
            builder.Connect(q2d.get_output_port(), post.GetInputPort("desired"))
            builder.Connect(post.GetOutputPort("q2dd_ref"), ctrl.GetInputPort("q2dd_ref"))
        elif posture is not None:
            post = builder.AddNamedSystem(
                "posture", PosturePD(model, posture, kp=posture_gains[0], kd=posture_gains[1])
            )
            builder.Connect(measured, post.GetInputPort("state"))
            builder.Connect(post.GetOutputPort("q2dd_ref"), ctrl.GetInputPort("q2dd_ref"))
        command = ctrl.GetOutputPort("actuation")
    elif mode == "tvlqr":
        from tspfl_drake.tvlqr import TvlqrController, plan_tvlqr

        if tvlqr is None:
            qw, vw, rw = tvlqr_weights
            tvlqr = plan_tvlqr(model, reference, q_weight=qw, v_weight=vw, r_weight=rw)
        ctrl = builder.AddNamedSystem("tvlqr", TvlqrController(tvlqr))
        builder.Connect(measured, ctrl.get_input_port())
        command = ctrl.get_output_port()
    else:
        ff = builder.AddNamedSystem("u_plan", TrajectorySource(reference.u_trajectory()))
        command = ff.get_output_port()
        if mode == "joint":
            act = np.flatnonzero(models.actuated_velocity_mask(model))
            na = act.size
            P = np.zeros((2 * na, nx))
            P[np.arange(na), act] = 1.0
            P[na + np.arange(na), n + act] = 1.0
            gains = [50.0 if kp is None else kp, 5.0 if kd is None else kd]
            kpv, kdv = (np.broadcast_to(np.asarray(g, float), (na,)).copy() for g in gains)
            pid = builder.AddNamedSystem(
                "joint_pd", PidController(P, np.eye(nu), kpv, np.zeros(na), kdv)
            )
            qd = builder.AddNamedSystem(
                "q_desired",
                TrajectorySource(reference.joint_trajectory(act), output_derivative_order=1),
            )
            builder.Connect(measured, pid.get_input_port_estimated_state())
            builder.Connect(qd.get_output_port(), pid.get_input_port_desired_state())
            total = builder.AddNamedSystem("feedforward_plus_pd", Adder(2, nu))
            builder.Connect(ff.get_output_port(), total.get_input_port(0))
            builder.Connect(pid.get_output_port_control(), total.get_input_port(1))
            command = total.get_output_port()
    lqr, t_switch = None, None
    if balance:
        qw, vw, rw = balance_weights
        lqr = bal.upright_lqr(model, q_weight=qw, v_weight=vw, r_weight=rw)
        t_switch = float(plan.t_u[-1])
        bc = builder.AddNamedSystem("balance_lqr", bal.BalanceController(lqr))
        sw = builder.AddNamedSystem("plan_then_balance", bal.TimeSwitch(nu, t_switch))
        builder.Connect(measured, bc.get_input_port())
        builder.Connect(command, sw.GetInputPort("before"))
        builder.Connect(bc.get_output_port(), sw.GetInputPort("after"))
        command = sw.get_output_port()
    sat = builder.AddNamedSystem("effort_limits", Saturation(-limits, limits))
    builder.Connect(command, sat.get_input_port())
    builder.Connect(sat.get_output_port(), plant.get_actuation_input_port())
    true_y = builder.AddNamedSystem("com_task_output", TaskOutput(plant, ComAngleLength(plant)))
    builder.Connect(plant.get_state_output_port(), true_y.get_input_port())
    logs = dict(
        state_log=LogVectorOutput(plant.get_state_output_port(), builder, publish_period),
        actuation_log=LogVectorOutput(sat.get_output_port(), builder, publish_period),
        demanded_log=LogVectorOutput(command, builder, publish_period),
        y_log=LogVectorOutput(true_y.GetOutputPort("y"), builder, publish_period),
    )
    for name, sink in logs.items():
        sink.set_name(name)
    vis = add_visualizer(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name(f"plan_tracking_{mode}")
    return PlanTracking(
        diagram=diagram,
        plant=plant,
        model=model,
        mode=mode,
        reference=reference,
        controller=ctrl,
        balance=lqr,
        visualizer=vis,
        t_switch=t_switch,
        tvlqr=tvlqr,
        **logs,
    )


@dataclass
class TrackingRun:
    """Logged result of :func:`simulate_plan_tracking` (true states, applied/demanded torque)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_demanded: np.ndarray
    y: np.ndarray  # true COM angle (unwrapped, 0 = upright) and length
    com_angle_error: np.ndarray  # wrapped, rad, from the true state
    wall_s: float

    def summary(self, effort_limits, t_plan_end: float) -> dict:
        """Figures over the plan window [0, t_plan_end] and the whole run.

        Keys: ``com_angle_error_at_plan_end``; over the plan window ``max_abs_torque`` (applied),
        ``max_abs_torque_demanded`` and ``max_joint_excursion`` (max |q_i|, relative joints);
        over the whole run ``final_com_angle_error``, ``max_demand_ratio`` (max |demanded| /
        limit: above 1 the ``Saturation`` clamped), ``saturated_fraction`` (share of log samples
        with some actuator clamped) and ``upright_hold_s`` (time after the plan until the COM
        angle first leaves 0.1 rad). The applied torque is within the limits by construction
        (the diagram saturates it), so the demand is what says whether the controller needed
        more than the actuators have.
        """
        from tspfl_drake.balance import hold_time

        n = self.x.shape[1] // 2
        k = int(np.argmin(np.abs(self.t - t_plan_end)))  # the log sample at the plan's end
        win = self.t < t_plan_end - 1e-9  # inputs beyond the plan's end belong to what follows
        rel = self.x[win, 1:n]
        after = self.t >= self.t[k] - 1e-12
        ratio = np.abs(self.u_demanded) / np.asarray(effort_limits, dtype=float)
        return dict(
            com_angle_error_at_plan_end=float(self.com_angle_error[k]),
            max_abs_torque=float(np.max(np.abs(self.u[win]))),
            max_abs_torque_demanded=float(np.max(np.abs(self.u_demanded[win]))),
            max_joint_excursion=float(np.max(np.abs(rel))) if rel.size else 0.0,
            final_com_angle_error=float(self.com_angle_error[-1]),
            max_demand_ratio=float(np.max(ratio)),
            saturated_fraction=float(np.mean(np.any(ratio > 1.0 + 1e-9, axis=1))),
            upright_hold_s=hold_time(self.t[after], self.com_angle_error[after]),
            wall_s=self.wall_s,
        )


def simulate_plan_tracking(
    systems: PlanTracking,
    duration: float,
    *,
    x0=None,
    seed: int = 0,
    accuracy: float | None = None,
    on_simulator=None,
) -> TrackingRun:
    """Simulates a :func:`build_plan_tracking` diagram from the plan's start (or ``x0``).

    ``accuracy`` is the integrator's target (default 1e-8 open loop, where the chain's chaos
    amplifies integration error, and 1e-6 in closed loop, which changes the PAAAA plan's final
    COM angle by < 1e-8 rad against 1e-8 at a quarter of the cost).
    ``seed`` fixes the measurement noise (``Diagram.SetRandomContext``); ``on_simulator`` is
    called with the Simulator before it advances (e.g. to start a Meshcat recording).
    """
    import time

    from pydrake.common import RandomGenerator
    from pydrake.systems.analysis import Simulator

    sim = Simulator(systems.diagram)
    ctx = sim.get_mutable_context()
    systems.diagram.SetRandomContext(ctx, RandomGenerator(int(seed)))
    start = systems.reference.plan.x[0] if x0 is None else np.asarray(x0, float)
    systems.plant.SetPositionsAndVelocities(systems.plant.GetMyMutableContextFromRoot(ctx), start)
    if accuracy is None:
        accuracy = 1e-8 if systems.mode == "open_loop" else 1e-6
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.Initialize()
    if on_simulator is not None:
        on_simulator(sim)
    t0 = time.perf_counter()
    sim.AdvanceTo(float(duration))
    wall = time.perf_counter() - t0
    sl = systems.state_log.FindLog(ctx)
    X = sl.data().T
    y = systems.y_log.FindLog(ctx).data().T.copy()
    return TrackingRun(
        t=sl.sample_times().copy(),
        x=X.copy(),
        u=systems.actuation_log.FindLog(ctx).data().T.copy(),
        u_demanded=systems.demanded_log.FindLog(ctx).data().T.copy(),
        y=y,
        com_angle_error=np.abs((y[:, 0] + np.pi) % (2 * np.pi) - np.pi),
        wall_s=wall,
    )
