"""The scenario schema: dataclasses that ``yaml_load_typed`` reads a scenario file into.

A scenario file (``diagrams/*.yaml``) is a :class:`Scenario`; its ``experiment`` is one of the
tagged variants (YAML tag ``!ClassName``): :class:`TaskTrackingExperiment`,
:class:`SwingupExperiment`, :class:`LittleDogRearUpExperiment`,
:class:`LittleDogStepExperiment`, :class:`LittleDogBoundExperiment`.
"""

from dataclasses import dataclass, field

from tspfl_drake.control.estimation import EstimatorSettings
from tspfl_drake.execution.replan import ReplanSettings

# No ``from __future__ import annotations`` here: yaml_load_typed reads the dataclass fields'
# types at run time.


@dataclass
class Setpoint:
    """y_d(t) = offset + amplitude · sin(frequency · t) (rad, rad, rad/s)."""

    offset: float = 1.0
    amplitude: float = 0.0
    frequency: float = 0.0


@dataclass
class TaskTrackingExperiment:
    """TS-PFL tracking of a given task trajectory, no planning (the Acrobot of Fig. 2).

    Attributes:
      model: ``"acrobot"`` or a pendulum pattern (the paper's link parameters).
      task: ``"tip_angle"`` (base pivot to the tip, 0 hanging down) or ``"com_angle"``.
      setpoint: the desired task output.
      kp, kd: task-space PD gains.
      initial_state: [q, v] at t = 0.
      torque_limit: 0 keeps the model's limit (the Acrobot has none).
      duration: simulated time, s.
    """

    model: str = "acrobot"
    task: str = "tip_angle"
    setpoint: Setpoint = field(default_factory=Setpoint)
    kp: float = 25.0
    kd: float = 10.0
    initial_state: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.0, 0.0])
    duration: float = 10.0


@dataclass
class BridgeSettings:
    """How ``finish: bridge`` re-optimizes the plan's tail (:func:`tspfl_drake.bridge.
    bridge_to_upright`; the defaults are its own, enough for PAPAA and 10 links).

    Attributes:
      lead_steps: plan intervals before the end at which the tail may start, tried in order.
      duration: [min, max] length of the tail, s.
      samples: collocation knots on the tail.
      torque_fraction: the tail's torques stay within this fraction of the limits.
    """

    lead_steps: list[int] = field(default_factory=lambda: [7, 14, 21])
    duration: list[float] = field(default_factory=lambda: [1.5, 5.0])
    samples: int = 31
    torque_fraction: float = 0.9


@dataclass
class PolishSettings:
    """The ``polish:`` block: re-optimize the whole plan with DirectCollocation + SNOPT from the
    plan itself (:func:`tspfl_drake.planning.polish.polish_plan`, whose defaults these are),
    then track the polished plan with the time-varying LQR along the collocation (needs
    ``mode: tvlqr``). If the polish fails or does not verify, the search plan is tracked and
    the report's ``polish`` block says why.

    Attributes:
      enabled: polish the plan.
      time_weight: weight of the duration T in the cost ∫ u'u dt + time_weight · T.
      knot_spacing: the stages' knot intervals, s, coarse to fine; unset (the default): chosen
        from the plan (``polish.polish_defaults``: 0.45 then 0.1, or 0.3 then 0.1 for a plan
        that needs feedback to execute, like PAPAP's).
      tail_s: the initial guess's line from the plan's end into the upright pose, s; unset:
        chosen from the plan (0.5, or 2.0 for a plan like PAPAP's).
      finish: ``feasible`` (the last stage only restores feasibility) or ``optimal``.
      torque_fraction: the torques stay within this fraction of the effort limits.
      joint_margin: the knots keep this much (rad) inside the joint limits.
      defect_tol: the interval-by-interval verification's tolerance, rad.
      major_iterations_limit: SNOPT's major iterations limit per stage.
    """

    enabled: bool = False
    time_weight: float = 1.0
    knot_spacing: list[float] | None = None
    tail_s: float | None = None
    finish: str = "feasible"
    torque_fraction: float = 1.0
    joint_margin: float = 0.05
    defect_tol: float = 0.05
    major_iterations_limit: int = 1000

    def options(self) -> dict:
        """The keyword arguments of ``polish_plan``."""
        out = {k: v for k, v in self.__dict__.items() if k != "enabled"}
        if out["knot_spacing"] is not None:
            out["knot_spacing"] = tuple(out["knot_spacing"])
        return out


@dataclass
class Push:
    """At simulated time ``t`` (s) every joint velocity of the simulated plant jumps by ``dv``
    (rad/s)."""

    t: float = 0.0
    dv: float = 0.0


@dataclass
class Perturbation:
    """What the simulated plant meets and the controllers' model does not.

    Attributes:
      mass_scale: every body's mass and rotational inertia times this, in the simulated
        plant only (a pendulum's links or a model file's bodies alike).
      noise: Gaussian noise on the measured state (σ_q 1e-3 rad, σ_v 1e-2 rad/s at 200 Hz).
      noise_seed: the noise's seed (the same seed, the same noise).
      pushes: velocity jumps (:class:`Push`).
    """

    mass_scale: float = 1.0
    noise: bool = False
    noise_seed: int = 0
    pushes: list[Push] = field(default_factory=list)


@dataclass
class EstimatorBlock:
    """The ``estimator:`` block: the controllers read an extended Kalman filter's estimate
    instead of the measured state (:class:`~tspfl_drake.control.estimation.
    ExtendedKalmanFilter`, whose settings these are; for a planar chain the kernel reads).

    Attributes:
      enabled: estimate the state.
      period: seconds between corrections (the noise's 200 Hz by default).
      accel_std: the process noise, a white acceleration on every rate (rad/s²).
      q_std, v_std: the measurement noise the filter assumes (rad, rad/s).
    """

    enabled: bool = False
    period: float = EstimatorSettings.period
    accel_std: float = EstimatorSettings.accel_std
    q_std: float = EstimatorSettings.q_std
    v_std: float = EstimatorSettings.v_std

    def filter_settings(self) -> EstimatorSettings:
        """These settings as :class:`~tspfl_drake.control.estimation.EstimatorSettings`."""
        return EstimatorSettings(self.period, self.accel_std, self.q_std, self.v_std)

    def settings(self) -> EstimatorSettings | None:
        """:meth:`filter_settings` if enabled, else None."""
        return self.filter_settings() if self.enabled else None


@dataclass
class ModelFileSettings:
    """A user's planar chain for the swing-up (:class:`~tspfl_drake.robots.model_file.
    ModelFile`).

    Attributes:
      file: URDF or SDF path (relative to the scenario file) or ``package://`` URL; "" = the
        pendulum of ``pattern``.
      torque_limit: effort limit of every actuator, N m (N for a slider); 0 = the file's own
        limits (then the file must have them).
    """

    file: str = ""
    torque_limit: float = 0.0


@dataclass
class SwingupExperiment:
    """Plan (or load) a swing-up, execute it, optionally catch it at the top with LQR.

    Attributes:
      pattern: pendulum pattern (the paper's link parameters); "" = PAAAA, or with
        ``model.file`` the file's (if given, it must be the file's).
      model: a user's model file to swing up instead of a pendulum (:class:`ModelFileSettings`).
      torque_limit: effort limit of every actuated joint of the pendulum when planning, N m
        (0 = the paper's 2 N m); a loaded plan brings its own (see ``Plan.model_source``).
      plan_file: a saved plan.npz to load instead of planning ("" = plan).
      preset: planner preset (``planner.PRESETS``: ``tuned``, ``diverse``, ``catch``, ``long``,
        ``papap``, ``model`` or ``paper``) when planning; "" = ``tuned`` for a pendulum,
        ``model`` for a model file; ``catch`` ends the plan inside the upright LQR's region of
        attraction.
      planner_config: optional PlannerConfig YAML overriding the preset ("" = none).
      seed, restarts: the first seed and how many next seeds to try.
      start: the state [q, v] to plan from (empty = hanging at rest).
      mode: ``task`` (TS-PFL + task PD + the plan's posture in the null space), ``joint``
        (PD on the actuated joints + feedforward), ``open_loop``, ``tvlqr`` (time-varying
        LQR along the plan, Drake's FiniteHorizonLinearQuadraticRegulator), ``gains`` (the
        plan's own discrete TVLQR sampled every 0.03 s, for a search plan; see
        execution.plan_tracking) or ``replan`` (``task`` fed by a Replanner that replans from
        the measured state, then the LQR).
      kp, kd: PD gains (empty = the mode's defaults, see diagrams.build_plan_tracking).
      balance: switch to the upright LQR when the plan ends.
      hold: simulated time after the plan ends, s.
      finish: ``none``, or ``bridge``: re-optimize the plan's tail into the upright equilibrium
        at rest (DirectCollocation, :mod:`tspfl_drake.bridge`) and track plan + tail with the
        time-varying LQR (needs ``mode: tvlqr``), so the upright LQR can take over there.
      bridge: the bridge's settings (:class:`BridgeSettings`).
      polish: re-optimize the whole plan first (:class:`PolishSettings`; needs ``mode:
        tvlqr`` and ``finish: none``, the polished plan already ends upright at rest).
      replan: ``mode: replan``'s settings
        (:class:`tspfl_drake.execution.replan.ReplanSettings`, read as they are); ``tracking:
        tvlqr`` tracks the polished plan with its TVLQR and re-optimizes from the measured
        state (needs ``polish: {enabled: true}``).
      perturbation: mass error, noise and pushes on the simulated plant (:class:`Perturbation`;
        ``tspfl run --mass-scale S --push T:DV`` override it).
      estimator: the controllers read a state estimate (:class:`EstimatorBlock`).
    """

    pattern: str = ""
    model: ModelFileSettings = field(default_factory=ModelFileSettings)
    torque_limit: float = 0.0
    plan_file: str = ""
    preset: str = ""
    planner_config: str = ""
    seed: int = 0
    restarts: int = 4
    start: list[float] = field(default_factory=list)
    mode: str = "task"
    kp: list[float] = field(default_factory=list)
    kd: list[float] = field(default_factory=list)
    balance: bool = True
    hold: float = 3.0
    finish: str = "none"
    bridge: BridgeSettings = field(default_factory=BridgeSettings)
    polish: PolishSettings = field(default_factory=PolishSettings)
    replan: ReplanSettings = field(default_factory=ReplanSettings)
    perturbation: Perturbation = field(default_factory=Perturbation)
    estimator: EstimatorBlock = field(default_factory=EstimatorBlock)


@dataclass
class LittleDogRearUpExperiment:
    """Sec. VII-C: a rear-up planned on the sagittal template, executed on the 3-D LittleDog
    (:mod:`tspfl_drake.rear_up`).

    Attributes:
      seed: planner seed.
      foot_clearance: required front-foot height above the ground, m.
      hold: simulated time after the motion, s.
      rolling_feet: plan with the back feet rolling (``RearUpGoal.rolling_feet``).
      settings: any other number of :class:`~tspfl_drake.rear_up.RearUpConfig` by
        ``part.field`` (``{execution.front_pd_kd: 0.05}``; ``rear_up.apply_settings``),
        applied after the fields above (a field above cannot be set here).
    """

    seed: int = 0
    foot_clearance: float = 0.10
    hold: float = 0.5
    rolling_feet: bool = False
    settings: dict[str, float] = field(default_factory=dict)


@dataclass
class LittleDogStepExperiment:
    """LittleDog climbs a step: weight shift, a rear-up planned in the sagittal template with
    the front feet carried over the step's edge, set down on its top, then the body shifted
    forward over it (:mod:`tspfl_drake.rear_up.step_run`); the 3-D robot with contact.

    Attributes:
      seed: planner seed.
      height: the step's height, m (0.06 to 0.12).
      x_edge: its near face's distance ahead of the back feet, m.
      body_shift: shift the body forward over the step after the landing.
      hold: simulated time the final pose is held, s.
      rolling_feet: plan with the back feet rolling (``RearUpGoal.rolling_feet``).
      settings: any other number of :class:`~tspfl_drake.rear_up.StepUpConfig` by
        ``part.field`` (``{step_goal.land_offset: 0.08}``; ``rear_up.apply_settings``),
        applied after the fields above (a field above cannot be set here).
    """

    seed: int = 0
    height: float = 0.08
    x_edge: float = 0.24
    body_shift: bool = True
    hold: float = 0.5
    rolling_feet: bool = False
    settings: dict[str, float] = field(default_factory=dict)


@dataclass
class LittleDogBoundExperiment:
    """LittleDog's bound, as far as the template takes it: a rocking gait on flat ground, a
    lift on the back feet, then one on the front feet (the mirrored template), with no flight
    phase (:mod:`tspfl_drake.rear_up.bound`); the 3-D robot with contact.

    Attributes:
      seed: planner seed of the first half-stride (half k starts at seed + 10 k).
      strides: how many strides (a half on the back feet and one on the front feet each).
      reach: how far (m) each lift carries the free feet ahead of where they stood.
      shift_speed: the weight shifts' pace after the first (m/s).
      com_inset: how far (m) inside the new pivot feet the later weight shifts put the COM.
      settings: any other number of :class:`~tspfl_drake.rear_up.BoundConfig` by
        ``part.field`` (``rear_up.apply_settings``; not ``step`` or ``body_shift``, which the
        bound does not use), applied after the fields above.
    """

    seed: int = 0
    strides: int = 3
    reach: float = 0.02
    shift_speed: float = 0.12
    com_inset: float = 0.006
    settings: dict[str, float] = field(default_factory=dict)


@dataclass
class Record:
    """What to record: log period (s) and whether to draw figures."""

    publish_period: float = 0.01
    plots: bool = True


@dataclass
class Scenario:
    """One experiment of the paper as data (see the module docstring)."""

    name: str = ""
    description: str = ""
    experiment: (
        TaskTrackingExperiment
        | SwingupExperiment
        | LittleDogRearUpExperiment
        | LittleDogStepExperiment
        | LittleDogBoundExperiment
    ) = field(default_factory=SwingupExperiment)
    record: Record = field(default_factory=Record)


_VARIANTS = (
    TaskTrackingExperiment,
    SwingupExperiment,
    LittleDogRearUpExperiment,
    LittleDogStepExperiment,
    LittleDogBoundExperiment,
)
