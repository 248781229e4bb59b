"""Plan tracking: the diagram that executes a :class:`~tspfl_drake.planning.plan.Plan`, and its
simulation. :func:`build_plan_tracking` follows the plan in one of four modes,

  - ``"task"``: ``TrajectorySource`` of the plan's y_d (with ẏ_d, ÿ_d) → :class:`TaskSpacePD`
    → :class:`TaskSpacePFL` → plant, the plan's joint motion as Theorem 2's null-space task;
  - ``"joint"``: the plan's actuated-joint trajectory → Drake's ``PidController`` (PD) on the
    actuated joints, plus the plan's feedforward torque (position-controlled robots);
  - ``"open_loop"``: replay of the plan's ``u``;
  - ``"tvlqr"``: time-varying LQR along the plan (:mod:`tspfl_drake.control.tvlqr`, Drake's
    ``FiniteHorizonLinearQuadraticRegulator``), the plan's torque plus K(t) times the state
    error;
  - ``"gains"``: the plan's own discrete time-varying LQR sampled every ``gains_period``
    (:func:`~tspfl_drake.planning.gains.design_plan_gains` on the planner's kernel, designed in
    milliseconds; :class:`~tspfl_drake.control.sampled_lqr.SampledTvlqrController`), for a
    plan with a knot at every torque break (a search plan): it holds chaotic plans (PAPAP)
    that open loop and task PD lose;
  - ``"replan"``: the ``"task"`` mode's controllers fed by a
    :class:`~tspfl_drake.execution.replan.Replanner`, which replans from the measured state
    when it leaves a tube around the plan and decides when the upright LQR takes over; with
    ``ReplanSettings(tracking="tvlqr")`` a
    :class:`~tspfl_drake.execution.tvlqr_replan.TvlqrReplanner` instead, which tracks the plan
    with its time-varying LQR and re-optimizes from the measured state (give it a caught plan:
    :func:`~tspfl_drake.execution.catch.catch_plan`);

optionally switching to the LQR :class:`~tspfl_drake.control.balance.BalanceController` when
the plan ends, with Gaussian state-measurement noise, and with a simulated plant that differs
from the controller's model (robustness studies). :func:`simulate_plan_tracking` runs it in
Drake's Simulator and returns the logs (:class:`TrackingRun`).

Library code never starts Meshcat: pass one in (``meshcat=Meshcat()``) to visualize.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.geometry import Meshcat
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import BodyIndex, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    Adder,
    LogVectorOutput,
    Saturation,
    TrajectorySource,
    VectorLogSink,
)

from tspfl_drake.control.balance import BalanceController, TimeSwitch, hold_time, upright_lqr
from tspfl_drake.control.estimation import EstimatorSettings
from tspfl_drake.control.pd import PosturePD, PostureTrackingPD, TaskSpacePD
from tspfl_drake.control.pfl import TaskSpacePFL
from tspfl_drake.control.sampled_lqr import SampledTvlqrController
from tspfl_drake.control.scalars import check_finite
from tspfl_drake.control.task_space import (
    ActuatedJoints,
    ComAngleLength,
    PassiveJoints,
    TaskOutput,
    TaskSpace,
)
from tspfl_drake.control.tvlqr import TvlqrController, plan_tvlqr
from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.execution.replan import (
    FlagSwitch,
    Replanner,
    ReplanOutcome,
    ReplanSettings,
    planner_of,
)
from tspfl_drake.execution.sensing import StateNoise, add_measured_state
from tspfl_drake.execution.task_tracking import add_visualizer
from tspfl_drake.execution.tvlqr_replan import TvlqrReplanner
from tspfl_drake.planning.config import PlannerConfig
from tspfl_drake.planning.gains import NoKnotsError, PlanGains, design_plan_gains, divides
from tspfl_drake.planning.plan import Plan
from tspfl_drake.planning.reference import PlanReference, plan_reference
from tspfl_drake.planning.resim import check_plant_matches
from tspfl_drake.robots.actuation import actuated_velocity_mask, joint_pattern
from tspfl_drake.robots.chain import read_planar_chain
from tspfl_drake.robots.model_file import ModelFile, add_source, plant_for
from tspfl_drake.robots.pendulum import PendulumSpec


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
    replanner: Replanner | None = None  # "replan" mode: its records are the run's searches
    mass_scale: float = 1.0  # the simulated plant's bodies, scaled in the simulation's context
    gains: PlanGains | None = None  # "gains" mode: the sampled controller's design
    estimator: object | None = None  # the ExtendedKalmanFilter the controllers read, if any

    @property
    def gains_design_s(self) -> float:
        """``"gains"`` mode: wall seconds of the gains' design (0 in other modes)."""
        return self.gains.design_s if self.gains is not None else 0.0

    @property
    def gains_period(self) -> float | None:
        """``"gains"`` mode: the sampling period used (s)."""
        return self.gains.period if self.gains is not None else None

    @property
    def gains_weights(self) -> tuple | None:
        """``"gains"`` mode: the design's (q_weight, r_weight, final_weight)."""
        return self.gains.weights if self.gains is not None else None


MODES = ("task", "joint", "open_loop", "tvlqr", "gains", "replan")
#: ``"gains"`` mode's design weights (q_weight, r_weight, final_weight). The final weight is
#: ten times that of the verification's design (which only has to absorb integration error):
#: through ±10 % link mass it keeps the plan's end nearer where the plan put it (PAAAA within
#: 0.014 rad instead of 0.049; docs/execution.md, results.md
#: ``bench_robustness/table/gains_weights``).
GAINS_WEIGHTS = (1.0, 1.0, 1000.0)
#: ``"gains"`` mode's default sampling period: Δt / 5 of the swing-up's 0.15 s.
GAINS_PERIOD = 0.03


def gains_period_for(plan: Plan, period: float | None = None) -> float:
    """``"gains"`` mode's sampling period for ``plan``: ``period`` if given, else
    :data:`GAINS_PERIOD` if it divides the plan's torque breaks, else the plan's shortest
    torque piece divided into pieces of at most :data:`GAINS_PERIOD` (0.025 s for Δt = 0.1,
    0.02 for 0.04) if that divides them, else :data:`GAINS_PERIOD` (and the error of
    :func:`~tspfl_drake.planning.gains.design_plan_gains` names the pieces)."""
    if period is not None:
        return period
    shortest = float(np.min(np.diff(plan.t_u)))
    for candidate in (GAINS_PERIOD, shortest / math.ceil(shortest / GAINS_PERIOD - 1e-9)):
        if divides(candidate, plan.t_u):
            return candidate
    return GAINS_PERIOD


def plan_task(plant, plan: Plan) -> TaskSpace:
    """The task space ``plan``'s search commanded, on ``plant``: ComAngleLength, or the
    actuated or passive joints of a linear task (``meta["problem"]["task"]``)."""
    C = plan.task_matrix()
    if C is None:
        return ComAngleLength(plant)
    for task in (ActuatedJoints(plant), PassiveJoints(plant)):
        J = task.Eval(plant, plant.CreateDefaultContext())[1]
        if J.shape == C.shape and np.array_equal(J, C):
            return task
    raise ValueError(
        f"the plan's task y = C q (C = {C.tolist()}) is neither the actuated nor the passive "
        "joints of the plant: track it in another mode (joint, tvlqr)"
    )


def build_plan_tracking(
    *,
    plan: Plan,
    mode: str = "task",
    spec: PendulumSpec | ModelFile | str | None = None,
    simulated_spec: PendulumSpec | ModelFile | str | None = None,
    kp=None,
    kd=None,
    posture="plan",
    posture_gains: tuple = (25.0, 10.0),
    balance: bool = False,
    balance_weights: tuple = (10.0, 1.0, 1.0),
    noise: StateNoise | None = None,
    estimator: EstimatorSettings | None = None,
    reference: PlanReference | None = None,
    controller_options: dict | None = None,
    tvlqr=None,
    tvlqr_weights: tuple = (10.0, 1.0, 1.0),
    meshcat: Meshcat | None = None,
    publish_period: float = 0.01,
    planner: PlannerConfig | None = None,
    replan: ReplanSettings | None = None,
    mass_scale: float = 1.0,
    gains_period: float | None = None,
    gains_weights: tuple = GAINS_WEIGHTS,
) -> PlanTracking:
    """Tracks ``plan`` (see the module docstring for the modes).

    Args:
      plan: the plan (its recorded pendulum or model file, :meth:`Plan.model_source`, is used
        unless ``spec`` is given).
      mode: ``"task"``, ``"joint"``, ``"open_loop"``, ``"tvlqr"``, ``"gains"`` or
        ``"replan"``.
      spec: the controller's model (default: the plan's own); its effort limits must be the
        plan's (:class:`~tspfl_drake.errors.PlanModelMismatchError` otherwise).
      simulated_spec: the simulated plant (default: ``spec``); e.g. with perturbed masses.
      mass_scale: every body of the simulated plant gets this times its mass and rotational
        inertia (its center of mass stays), in the simulation's context
        (:func:`scale_body_masses`, applied by :func:`simulate_plan_tracking`); for any plant,
        a model file's included, and on top of ``simulated_spec`` if both are given. The
        controllers keep the nominal model.
      The task mode tracks the task the plan's search commanded (:func:`plan_task`).
      kp, kd: PD gains: task space (p entries) in ``"task"`` mode, per actuated joint in
        ``"joint"`` mode; defaults 25/10 (task) and 50/5 (joint).
      posture: Theorem 2's null-space task in ``"task"`` mode: ``"plan"`` (default) tracks the
        plan's actuated-joint trajectory (:class:`PostureTrackingPD`), an array holds a fixed
        posture q2* (:class:`PosturePD`), ``None`` keeps the minimum-norm solution.
      posture_gains: ``(kp, kd)`` of that secondary task.
      balance: switch to the upright LQR (:mod:`tspfl_drake.control.balance`) when the plan
        ends.
      balance_weights: ``(q_weight, v_weight, r_weight)`` of that LQR.
      noise: Gaussian state-measurement noise seen by every controller (not by the logs); seed
        it through ``diagram.SetRandomContext`` (see :func:`simulate_plan_tracking`).
      estimator: every controller (and replanner) reads the estimate of an
        :class:`~tspfl_drake.control.estimation.ExtendedKalmanFilter` on the controller's model
        with these settings instead of the measured state.
      reference: a precomputed :func:`plan_reference` (it costs one re-simulation).
      controller_options: keyword options of :class:`TaskSpacePFL`.
      tvlqr: a precomputed :func:`~tspfl_drake.control.tvlqr.plan_tvlqr` design for
        ``"tvlqr"`` mode and ``"replan"`` mode's tvlqr tracking (designing one integrates the
        Riccati equation over the whole plan, so pass it in to reuse it across runs).
      tvlqr_weights: ``(q_weight, v_weight, r_weight)`` of that design when it is computed here.
      gains_period: ``"gains"`` mode's sampling period (s), a divisor of the plan's torque
        breaks; None: :func:`gains_period_for`.
      gains_weights: ``(q_weight, r_weight, final_weight)`` of ``"gains"`` mode's design
        (:func:`~tspfl_drake.planning.gains.design_plan_gains`); see :data:`GAINS_WEIGHTS`.
      meshcat: if given, a MeshcatVisualizer is added.
      publish_period: logging period, in s.
      planner: ``"replan"`` mode: the planner settings of every replan (default: the preset
        and settings recorded in the plan's meta, with its seed).
      replan: ``"replan"`` mode: :class:`~tspfl_drake.execution.replan.ReplanSettings`; the
        balance LQR (``balance_weights``) always follows, the Replanner decides when; its
        ``tracking`` picks the Replanner (``"task"``) or the TvlqrReplanner (``"tvlqr"``).
    Every controller's output passes a ``Saturation`` at the actuators' effort limits before the
    plant, so ``actuation_log`` is what the robot can apply; ``demanded_log`` is the demand.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    mass_scale = check_mass_scale(mass_scale)
    if spec is None:
        model = plan.make_plant()  # refuses a model file changed since planning
        spec = plan.model_source()
    else:
        model = plant_for(spec)
    simulated_spec = simulated_spec if simulated_spec is not None else spec
    if joint_pattern(model) != plan.pattern:
        raise ValueError(f"plan is for {plan.pattern}, model is {joint_pattern(model)}")
    check_plant_matches(model, plan)  # an explicit spec with other limits would only saturate
    reference = reference or plan_reference(model, plan)
    sampled = None  # "gains" mode's design
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_source(plant, simulated_spec)
    plant.Finalize()
    nx, nu = plant.num_multibody_states(), plant.num_actuators()
    n = plant.num_positions()
    limits = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    measured, ekf = add_measured_state(builder, plant, model, noise, estimator)
    ctrl = replanner = lqr = None
    replan = (replan or ReplanSettings()).validate() if mode == "replan" else replan
    if mode == "replan" and replan.tracking == "tvlqr":
        qw, vw, rw = balance_weights
        lqr = upright_lqr(model, q_weight=qw, v_weight=vw, r_weight=rw)
        if tvlqr is None:
            qw, vw, rw = tvlqr_weights
            tvlqr = plan_tvlqr(model, reference, q_weight=qw, v_weight=vw, r_weight=rw)
        replanner = ctrl = builder.AddNamedSystem(
            "tvlqr_replanner", TvlqrReplanner(model, tvlqr, lqr, replan)
        )
        builder.Connect(measured, replanner.GetInputPort("state"))
        command = replanner.GetOutputPort("actuation")
    elif mode == "replan":
        qw, vw, rw = balance_weights
        lqr = upright_lqr(model, q_weight=qw, v_weight=vw, r_weight=rw)
        replanner = builder.AddNamedSystem(
            "replanner",
            Replanner(
                model,
                plan,
                planner or planner_of(plan),
                lqr,
                replan,
                spec=spec,
                reference=reference,
            ),  # fmt: skip
        )
        builder.Connect(measured, replanner.GetInputPort("state"))
    if isinstance(replanner, TvlqrReplanner):
        pass  # the TvlqrReplanner is the controller
    elif mode in ("task", "replan"):
        task = plan_task(model, plan)
        ctrl = builder.AddNamedSystem(
            "tspfl", TaskSpacePFL(model, task, **(controller_options or {}))
        )
        pd = builder.AddNamedSystem(
            "task_pd",
            TaskSpacePD(
                task.p,
                kp=25.0 if kp is None else kp,
                kd=10.0 if kd is None else kd,
                wrap_angles=task.angles,
            ),
        )
        if replanner is None:
            y_desired = builder.AddNamedSystem(
                "y_desired",
                TrajectorySource(reference.y_trajectory(), output_derivative_order=2),
            ).get_output_port()
        else:
            y_desired = replanner.GetOutputPort("y_desired")
        builder.Connect(measured, ctrl.GetInputPort("state"))
        builder.Connect(ctrl.GetOutputPort("y"), pd.GetInputPort("y"))
        builder.Connect(ctrl.GetOutputPort("ydot"), pd.GetInputPort("ydot"))
        builder.Connect(y_desired, pd.GetInputPort("desired"))
        builder.Connect(pd.GetOutputPort("v_desired"), ctrl.GetInputPort("v_desired"))
        if posture == "plan":
            act = np.flatnonzero(actuated_velocity_mask(model))
            post = builder.AddNamedSystem(
                "posture", PostureTrackingPD(model, kp=posture_gains[0], kd=posture_gains[1])
            )
            if replanner is None:
                q2_desired = builder.AddNamedSystem(
                    "q2_desired",
                    TrajectorySource(reference.joint_trajectory(act), output_derivative_order=2),
                ).get_output_port()
            else:
                q2_desired = replanner.GetOutputPort("q2_desired")
            builder.Connect(measured, post.GetInputPort("state"))
            builder.Connect(q2_desired, post.GetInputPort("desired"))
            builder.Connect(post.GetOutputPort("q2dd_ref"), ctrl.GetInputPort("q2dd_ref"))
        elif posture is not None:
            post = builder.AddNamedSystem(
                "posture", PosturePD(model, posture, kp=posture_gains[0], kd=posture_gains[1])
            )
            builder.Connect(measured, post.GetInputPort("state"))
            builder.Connect(post.GetOutputPort("q2dd_ref"), ctrl.GetInputPort("q2dd_ref"))
        command = ctrl.GetOutputPort("actuation")
    elif mode == "gains":
        if not isinstance(gains_weights, tuple | list) or len(gains_weights) != 3:
            raise ValueError(
                f"gains_weights must be (q_weight, r_weight, final_weight), got {gains_weights!r}"
            )
        qw, rw, fw = gains_weights
        try:
            sampled = design_plan_gains(
                PlanarChainKernel.from_plant(model),
                plan,
                q_weight=qw,
                r_weight=rw,
                final_weight=fw,
                period=gains_period_for(plan, gains_period),
            )
        except NoKnotsError as e:
            raise ValueError(
                f"mode 'gains' needs a plan with a knot at every torque break (a search "
                f"plan): {e}; track a polished or bridged plan in mode 'tvlqr'"
            ) from e
        ctrl = builder.AddNamedSystem(
            "sampled_tvlqr",
            SampledTvlqrController(sampled.t, sampled.x_nom, sampled.u, sampled.K),
        )
        builder.Connect(measured, ctrl.get_input_port())
        command = ctrl.get_output_port()
    elif mode == "tvlqr":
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
            act = np.flatnonzero(actuated_velocity_mask(model))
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
    t_switch = None
    if replanner is not None:
        bc = builder.AddNamedSystem("balance_lqr", BalanceController(lqr))
        sw = builder.AddNamedSystem("replan_then_balance", FlagSwitch(nu))
        builder.Connect(measured, bc.get_input_port())
        builder.Connect(command, sw.GetInputPort("before"))
        builder.Connect(bc.get_output_port(), sw.GetInputPort("after"))
        builder.Connect(replanner.GetOutputPort("balance"), sw.GetInputPort("flag"))
        command = sw.get_output_port()
    elif balance:
        qw, vw, rw = balance_weights
        lqr = upright_lqr(model, q_weight=qw, v_weight=vw, r_weight=rw)
        t_switch = float(plan.t_u[-1])
        bc = builder.AddNamedSystem("balance_lqr", BalanceController(lqr))
        sw = builder.AddNamedSystem("plan_then_balance", TimeSwitch(nu, t_switch))
        builder.Connect(measured, bc.get_input_port())
        builder.Connect(command, sw.GetInputPort("before"))
        builder.Connect(bc.get_output_port(), sw.GetInputPort("after"))
        command = sw.get_output_port()
    sat = builder.AddNamedSystem("effort_limits", Saturation(-limits, limits))
    builder.Connect(command, sat.get_input_port())
    builder.Connect(sat.get_output_port(), plant.get_actuation_input_port())
    if ekf is not None:
        builder.Connect(sat.get_output_port(), ekf.GetInputPort("actuation"))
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
        replanner=replanner,
        mass_scale=mass_scale,
        gains=sampled,
        estimator=ekf,
        **logs,
    )


def check_mass_scale(mass_scale) -> float:
    """``mass_scale`` as a float; ``ValueError`` unless it is a finite positive number (a bool
    or a string is not one)."""
    if isinstance(mass_scale, bool) or not isinstance(mass_scale, numbers.Real):
        raise ValueError(f"mass_scale must be a positive number, got {mass_scale!r}")
    s = float(mass_scale)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"mass_scale must be a finite positive number, got {mass_scale!r}")
    return s


def scale_body_masses(plant: MultibodyPlant, context, mass_scale: float) -> None:
    """Multiplies the mass and the rotational inertia of every body of ``plant`` by
    ``mass_scale`` in ``context`` (the plant's own): Drake's body parameters
    (``RigidBody.SetSpatialInertiaInBodyFrame``), the center of mass and the unit inertia kept,
    so a body keeps its shape and gets a different density. Works on any plant, one parsed from
    a model file included; the world and massless bodies are left alone. It scales what the
    context holds, so calling it twice on one context scales twice; :func:`simulate_plan_tracking`
    calls it once, after ``SetRandomContext`` has reset the parameters. A Simulator of your own
    on a :class:`PlanTracking` diagram gets the nominal masses unless you call it on its
    context (``plant.GetMyMutableContextFromRoot(root)``, ``systems.mass_scale``)."""
    s = check_mass_scale(mass_scale)
    if s == 1.0:
        return
    for i in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(i))
        M = body.CalcSpatialInertiaInBodyFrame(context)
        if M.get_mass() > 0:
            scaled = SpatialInertia(s * M.get_mass(), M.get_com(), M.get_unit_inertia())
            body.SetSpatialInertiaInBodyFrame(context, scaled)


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
    # Position indices of the relative joints: the revolute joints after the pendulum's base
    # joint (None: every joint but the first).
    relative: np.ndarray | None = None
    # "replan" mode: the run's searches and the balance handover.
    replans: ReplanOutcome | None = None
    # With a state estimator: how often it restarted from the measurement.
    estimator_restarts: int | None = None

    def summary(self, effort_limits, t_plan_end: float) -> dict:
        """Figures over the plan window [0, t_plan_end] and the whole run.

        Keys: ``com_angle_error_at_plan_end``; over the plan window ``max_abs_torque`` (applied),
        ``max_abs_torque_demanded`` and ``max_joint_excursion`` (max |q_i|, relative joints);
        over the whole run ``final_com_angle_error``, ``max_demand_ratio`` (max |demanded| /
        limit: above 1 the ``Saturation`` clamped), ``saturated_fraction`` (share of log samples
        with some actuator clamped) and ``upright_hold_s`` (time after the plan until the COM
        angle first leaves 0.1 rad) and ``final_hold_s`` (how long the run ends within 0.1 rad
        of upright: the hold after a replan or a late catch counts too). The applied torque is
        within the limits by construction (the diagram saturates it), so the demand is what
        says whether the controller needed more than the actuators have.
        """
        n = self.x.shape[1] // 2
        k = int(np.argmin(np.abs(self.t - t_plan_end)))  # the log sample at the plan's end
        win = self.t < t_plan_end - 1e-9  # inputs beyond the plan's end belong to what follows
        rel = self.x[win, 1:n] if self.relative is None else self.x[win][:, self.relative]
        after = self.t >= self.t[k] - 1e-12
        ratio = np.abs(self.u_demanded) / np.asarray(effort_limits, dtype=float)
        out = dict(
            com_angle_error_at_plan_end=float(self.com_angle_error[k]),
            max_abs_torque=float(np.max(np.abs(self.u[win]))),
            max_abs_torque_demanded=float(np.max(np.abs(self.u_demanded[win]))),
            max_joint_excursion=float(np.max(np.abs(rel))) if rel.size else 0.0,
            final_com_angle_error=float(self.com_angle_error[-1]),
            max_demand_ratio=float(np.max(ratio)),
            saturated_fraction=float(np.mean(np.any(ratio > 1.0 + 1e-9, axis=1))),
            upright_hold_s=hold_time(self.t[after], self.com_angle_error[after]),
            final_hold_s=final_hold_time(self.t, self.com_angle_error),
            wall_s=self.wall_s,
        )
        if self.replans is not None:
            out.update(self.replans.summary())
        if self.estimator_restarts is not None:
            out["estimator_restarts"] = self.estimator_restarts
        return out


def simulate_plan_tracking(
    systems: PlanTracking,
    duration: float,
    *,
    x0=None,
    seed: int = 0,
    accuracy: float | None = None,
    on_simulator=None,
    pushes=(),
) -> TrackingRun:
    """Simulates a :func:`build_plan_tracking` diagram from the plan's start (or ``x0``).

    ``accuracy`` is the integrator's target (default 1e-8 open loop, where the chain's chaos
    amplifies integration error, and 1e-6 in closed loop, where the feedback corrects that error
    so the cheaper target suffices).
    ``seed`` fixes the measurement noise (``Diagram.SetRandomContext``); ``on_simulator`` is
    called with the Simulator before it advances (e.g. to start a Meshcat recording).
    ``pushes``: ``(t, dv)`` pairs; at simulated time t every joint velocity of the simulated
    plant jumps by dv (rad/s, m/s for a slider), a push the controllers only see through the
    measured state. A push at or after ``duration`` is not applied (the scenario runner reports
    it as ``pushes_not_applied``).
    """
    if not (isinstance(duration, numbers.Real) and math.isfinite(duration) and duration > 0):
        # Drake's Simulator would end the process's Python (SystemExit) on a negative one.
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    pushes = check_pushes(pushes)
    sim = Simulator(systems.diagram)
    ctx = sim.get_mutable_context()
    systems.diagram.SetRandomContext(ctx, RandomGenerator(int(seed)))
    scale_body_masses(
        systems.plant, systems.plant.GetMyMutableContextFromRoot(ctx), systems.mass_scale
    )
    start = systems.reference.plan.x[0] if x0 is None else np.asarray(x0, float)
    if start.shape != (systems.plant.num_multibody_states(),):
        raise ValueError(
            f"x0 must be a state [q, v] of {systems.plant.num_multibody_states()} entries, got "
            f"shape {start.shape}"
        )
    check_finite(start, "x0")  # Drake's own check would end the process (SystemExit)
    systems.plant.SetPositionsAndVelocities(systems.plant.GetMyMutableContextFromRoot(ctx), start)
    if accuracy is None:
        accuracy = 1e-8 if systems.mode == "open_loop" else 1e-6
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.Initialize()
    if on_simulator is not None:
        on_simulator(sim)
    t0 = time.perf_counter()
    plant_ctx = systems.plant.GetMyMutableContextFromRoot(ctx)
    for t_push, dv in pushes:
        if t_push >= duration:
            break
        sim.AdvanceTo(t_push)
        v = systems.plant.GetVelocities(plant_ctx)
        systems.plant.SetVelocities(plant_ctx, v + dv)
    sim.AdvanceTo(float(duration))
    wall = time.perf_counter() - t0
    # The logs sample periodically; a duration off the period's grid (a plan's duration is a
    # float sum, 3.5999999999999988 for 3.6) would leave the last sample up to a period early,
    # so each log gets the final state too.
    for sink in (systems.state_log, systems.y_log, systems.actuation_log, systems.demanded_log):
        sink_ctx = sink.GetMyContextFromRoot(ctx)
        times = sink.FindLog(ctx).sample_times()
        if len(times) == 0 or times[-1] < ctx.get_time() - 1e-12:
            sink.ForcedPublish(sink_ctx)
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
        relative=relative_joints(systems.plant),
        estimator_restarts=None
        if systems.estimator is None
        else int(
            systems.estimator.GetOutputPort("restarts").Eval(
                systems.estimator.GetMyContextFromRoot(ctx)
            )[0]
        ),
        replans=None
        if systems.replanner is None
        else ReplanOutcome(
            records=systems.replanner.records(ctx),
            handover_t=systems.replanner.handover_time(ctx),
        ),
    )


def final_hold_time(t: np.ndarray, error: np.ndarray, tol: float = 0.1) -> float:
    """Seconds from the last time ``error`` exceeded ``tol`` to the end of the log (0 if the
    log ends outside; the whole log if it never left)."""
    out = np.flatnonzero(np.asarray(error) > tol)
    if out.size == 0:
        return float(t[-1] - t[0])
    if out[-1] == len(t) - 1:
        return 0.0
    return float(t[-1] - t[out[-1] + 1])


def check_pushes(pushes) -> list[tuple[float, float]]:
    """``pushes`` as sorted ``(t, dv)`` float pairs; ``ValueError`` naming a bad one (t must be
    a non-negative number, dv a finite one)."""
    out = []
    for item in pushes or ():
        try:
            t, dv = (float(a) for a in item)
        except (TypeError, ValueError):
            raise ValueError(f"a push is a (time, velocity change) pair, got {item!r}") from None
        if not (np.isfinite(t) and t >= 0 and np.isfinite(dv)):
            raise ValueError(
                f"a push needs a time >= 0 and a finite velocity change, got ({t!r}, {dv!r})"
            )
        out.append((t, dv))
    return sorted(out)


def relative_joints(plant) -> np.ndarray:
    """Position indices of the revolute joints after the pendulum's base joint (the first
    revolute joint): the joints whose excursion a swing-up reports."""
    revolute = np.flatnonzero(read_planar_chain(plant).revolute)
    return revolute[1:]
