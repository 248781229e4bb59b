"""Assembling a scenario's diagram: task tracking, a swing-up (planned or loaded, optionally
polished or bridged to upright) or LittleDog's rear-up; each with the function that runs it."""

import dataclasses
import math
import sys
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from tspfl_drake import rear_up
from tspfl_drake.control import task_space
from tspfl_drake.errors import NoPathFoundError, ScenarioError, StartStateError
from tspfl_drake.execution.catch import bridged_tvlqr
from tspfl_drake.execution.plan_tracking import (
    StateNoise,
    build_plan_tracking,
    simulate_plan_tracking,
)
from tspfl_drake.execution.task_tracking import SinusoidSetpoint, build_task_tracking
from tspfl_drake.planning.config import PlannerConfig
from tspfl_drake.planning.plan import Plan, check_model_file
from tspfl_drake.planning.polish import polish_plan, polish_reference, polish_tvlqr
from tspfl_drake.planning.restarts import drake_accept, plan_swingup_with_restarts
from tspfl_drake.planning.swingup import check_start
from tspfl_drake.rear_up.bound import bound_lift_execution, plan_half
from tspfl_drake.robots.chain import read_planar_chain
from tspfl_drake.robots.loading import make_pendulum_plant
from tspfl_drake.robots.model_file import ModelFile, load_model
from tspfl_drake.robots.pendulum import acrobot_spec, paper_pendulum
from tspfl_drake.scenarios.checks import (
    gains_misfit,
    load_planner_config,
    model_source,
    resolve,
)
from tspfl_drake.scenarios.schema import (
    LittleDogBoundExperiment,
    LittleDogRearUpExperiment,
    LittleDogStepExperiment,
    Scenario,
    SwingupExperiment,
    TaskTrackingExperiment,
)


@dataclass
class Built:
    """A scenario's assembled diagram plus what is needed to run it."""

    diagram: object  # a Diagram, or a callable that plans and assembles one
    plant: object
    duration: float
    run: typing.Callable  # (duration, on_simulator) -> dict of results
    extent: float  # half-size of the picture, m
    report: dict = field(default_factory=dict)


def build(sc: Scenario, path: Path, *, meshcat=None, stream=None) -> Built:
    """Assembles the scenario's diagram (planning first if it needs a plan)."""
    stream = sys.stdout if stream is None else stream
    e = sc.experiment
    if isinstance(e, TaskTrackingExperiment):
        return _build_task_tracking(sc, e, meshcat)
    if isinstance(e, SwingupExperiment):
        return _build_swingup(sc, e, path, meshcat, stream)
    if isinstance(e, LittleDogStepExperiment):
        return _build_littledog_step(sc, e, meshcat)
    if isinstance(e, LittleDogBoundExperiment):
        return _build_littledog_bound(sc, e, meshcat)
    return _build_littledog(sc, e, meshcat)


def _build_task_tracking(sc, e: TaskTrackingExperiment, meshcat) -> Built:
    spec = acrobot_spec() if e.model == "acrobot" else paper_pendulum(e.model)
    make = {
        "tip_angle": task_space.TipAngle,
        "com_angle": lambda p: task_space.ComAngle(p, zero="down"),
    }[e.task]
    T = e.duration
    s = e.setpoint
    setpoint = SinusoidSetpoint(1, offset=s.offset, amplitude=s.amplitude, frequency=s.frequency)
    sys_ = build_task_tracking(
        spec=spec,
        task_factory=make,
        y_desired=setpoint,
        kp=e.kp,
        kd=e.kd,
        meshcat=meshcat,
        publish_period=sc.record.publish_period,
    )
    x0 = np.asarray(e.initial_state, float)
    if x0.shape != (sys_.plant.num_multibody_states(),):
        raise ScenarioError(
            f"field 'experiment.initial_state' needs {sys_.plant.num_multibody_states()} "
            f"values for {spec.pattern}, got {x0.size}"
        )

    def run(duration, on_simulator=None):
        sim = Simulator(sys_.diagram)
        ctx = sim.get_mutable_context()
        sys_.plant.SetPositionsAndVelocities(sys_.plant.GetMyMutableContextFromRoot(ctx), x0)
        sim.get_mutable_integrator().set_target_accuracy(1e-6)
        sim.Initialize()
        if on_simulator:
            on_simulator(sim)
        t0 = time.perf_counter()
        sim.AdvanceTo(duration)
        wall = time.perf_counter() - t0
        ylog, slog = sys_.y_log.FindLog(ctx), sys_.state_log.FindLog(ctx)
        ulog = sys_.actuation_log.FindLog(ctx)
        ty = ylog.sample_times()
        err = ylog.data()[0] - setpoint.value(ty)
        tail = ty >= max(0.0, duration - 5.0)
        report = dict(
            model=spec.model_name,
            task=e.task,
            duration_s=float(duration),
            wall_s=wall,
            tracking_rms_last_5s=float(np.sqrt(np.mean(err[tail] ** 2))),
            max_abs_torque=float(np.max(np.abs(ulog.data()))),
            max_abs_joint_position=float(np.max(np.abs(slog.data()[: spec.n]))),
        )
        arrays = dict(t=slog.sample_times(), x=slog.data().T, u=ulog.data().T, y=ylog.data().T)
        return report, arrays

    return Built(sys_.diagram, sys_.plant, T, run, extent=1.05 * sum(spec.link("lengths")))


def chain_extent(plant, plan=None) -> float:
    """How far the chain reaches from its first joint (m): the links' lengths (the last
    link's to twice its COM) plus, with a plan, the farthest its sliders went."""
    chain = read_planar_chain(plant)
    reach = float(np.linalg.norm(chain.link_vector, axis=1).sum())
    reach += 2.0 * float(np.linalg.norm(chain.com_vector[-1]))
    slide = np.flatnonzero(~chain.revolute)
    if plan is not None and slide.size:
        reach += float(np.max(np.abs(plan.x[:, slide])))
    return reach


def plan_for(e: SwingupExperiment, path: Path, stream):
    """The experiment's plan: loaded from plan_file, or planned (with restarts)."""
    source = model_source(e, path)
    if e.plan_file:
        plan = Plan.load(resolve(path, e.plan_file))
        if plan.pattern != e.pattern:
            raise ScenarioError(
                f"{path}: field 'experiment.plan_file' holds a {plan.pattern} plan, "
                f"but experiment.pattern is {e.pattern}"
            )
        recorded = plan.model_source()
        if source is not None or isinstance(recorded, ModelFile):
            if not (isinstance(recorded, ModelFile) and recorded.same_as(source)):
                raise ScenarioError(
                    f"{path}: field 'experiment.plan_file' holds a plan for {recorded}, but "
                    f"the experiment's model is {source or 'a pendulum'}"
                )
            check_model_file(plan)
            return plan, _loaded(plan, resolve(path, e.plan_file))
        limit = recorded.torque_limit
        if e.torque_limit > 0 and e.torque_limit != limit:
            raise ScenarioError(
                f"{path}: field 'experiment.plan_file' holds a plan for {limit} N m, but "
                f"experiment.torque_limit is {e.torque_limit}"
            )
        return plan, _loaded(plan, resolve(path, e.plan_file))
    cfg = PlannerConfig.preset(e.preset or ("tuned" if source is None else "model"))
    if e.planner_config:
        cfg = load_planner_config(resolve(path, e.planner_config), cfg)
    if source is None:
        spec = paper_pendulum(e.pattern, e.torque_limit or None)
        plant = make_pendulum_plant(spec)
    else:
        plant = load_model(source)
    cfg = dataclasses.replace(cfg, pattern=e.pattern, seed=e.seed)
    start = None
    if e.start:
        try:
            start = check_start(plant, e.start)
        except StartStateError as err:
            raise ScenarioError(f"{path}: field 'experiment.start' {err}") from None
    # As `tspfl swingup` chooses: the first plan Drake's re-simulation passes.
    if source is None:
        verified, judged = drake_accept(plant, spec=spec, start=start)
    else:
        verified, judged = drake_accept(plant, model=source, start=start)

    result, used, failures = plan_swingup_with_restarts(
        plant,
        cfg,
        e.restarts,
        start=start,
        accept=verified,
        on_failure=lambda c, err: print(f"{e.pattern} seed {c.seed}: {err}", file=stream),
    )
    if result is None:
        raise NoPathFoundError(
            f"no {e.pattern} swing-up found with seeds {e.seed}..{e.seed + e.restarts}",
            stats=dict(failures=failures),
        )
    plan, verdict = judged[used.seed]
    if not verdict.passed and stream:
        print(
            f"{e.pattern}: no plan passed Drake's re-simulation; running seed {used.seed}'s, "
            "which did not",
            file=stream,
        )
    info = dict(source="planned", seed=used.seed, failures=failures, **plan.meta["stats"])
    return plan, dict(info, verified=bool(verdict.passed), resim=verdict.summary())


def _loaded(plan: Plan, file: Path) -> dict:
    """The report's ``plan`` block of a plan read from ``file``: what its meta records of how it
    was made (seed, search statistics, preset, software)."""
    meta = plan.meta if isinstance(plan.meta, dict) else {}
    keys = ("seed", "preset", "stats", "software")
    return dict(source=str(file), **{k: meta.get(k) for k in keys})


def _build_swingup(sc, e: SwingupExperiment, path: Path, meshcat, stream) -> Built:
    plan, plan_info = plan_for(e, path, stream)
    model = plan.make_plant()  # the bridge keeps the plan's meta, so also the bridged plan's
    planned = plan  # what plan.npz keeps: replayable by this scenario with plan_file
    design, bridge_info, polish_info, reference = None, None, None, None
    polished_used = False
    if e.plan_file and "polish" in plan.meta and e.mode in ("tvlqr", "replan"):
        # A polished_plan.npz: only its knots and held torques are in the file, so the
        # tracking linearizes along its open-loop replay, which drifts from the collocation.
        note = (
            "a polished plan read from its file is tracked along its open-loop replay, which "
            "drifts from the collocation (docs/planner.md); to track the collocation itself, "
            "replay the search plan (plan.npz) with polish: {enabled: true}"
        )
        plan_info = dict(plan_info, note=note)
        if stream:
            print(f"tspfl: note: {note}", file=stream)
    if e.polish.enabled:
        if stream:
            print("polishing the plan (DirectCollocation + SNOPT from the plan) ...", file=stream)
        polished = polish_plan(model, plan, **e.polish.options())
        polish_info = polished.report()
        if polished.polished:
            plan, polished_used = polished.plan, True
            design = polish_tvlqr(model, polished)
            reference = polish_reference(model, polished)
            polish_info["tvlqr_design_s"] = design.wall_s
            polish_info["tvlqr_method"] = design.method
        elif stream:
            print(f"polish: {polished.reason}", file=stream)
    if e.finish == "bridge":
        if stream:
            print("re-optimizing the plan's tail into the upright equilibrium ...", file=stream)
        bs = e.bridge
        br, design = bridged_tvlqr(
            model,
            plan,
            lead_steps=tuple(bs.lead_steps),
            duration=tuple(bs.duration),
            samples=bs.samples,
            torque_fraction=bs.torque_fraction,
        )
        plan = br.plan
        bridge_info = dict(
            lead_steps=br.lead_steps,
            t_start=br.t_start,
            t_end=br.t_end,
            max_abs_torque=br.max_abs_torque,
            solve_s=br.solve_s,
            tvlqr_design_s=design.wall_s,
            attempts=br.attempts,
        )
    pt = e.perturbation
    source = plan.model_source()
    # A planner_config's task may have another size than the COM task's two: checked here.
    misfit = gains_misfit(e, plan.u.shape[1] if e.mode == "joint" else plan.y.shape[1])
    if misfit:
        raise ScenarioError(f"{path}: field '{misfit[0]}' {misfit[1]}")
    systems = build_plan_tracking(
        plan=plan,
        mode=e.mode,
        kp=e.kp or None,
        kd=e.kd or None,
        balance=e.balance,
        tvlqr=design,
        reference=reference,
        meshcat=meshcat,
        publish_period=sc.record.publish_period,
        mass_scale=pt.mass_scale,
        noise=StateNoise() if pt.noise else None,
        estimator=e.estimator.settings(),
        replan=e.replan,
    )
    pushes = [(p.t, p.dv) for p in pt.pushes]
    limits = [float(x) for x in model.GetEffortUpperLimits()]
    lqr = systems.balance
    report = dict(
        pattern=e.pattern,
        model=source.file if isinstance(source, ModelFile) else None,
        torque_limit=max(limits),
        mode=e.mode,
        # "gains" mode: its design's wall seconds, sampling period and weights (plan_tracking).
        **(
            {
                "gains_design_s": systems.gains_design_s,
                "gains_period_s": systems.gains_period,
                "gains_weights": list(systems.gains_weights),
            }
            if e.mode == "gains"
            else {}
        ),
        # The plan planned or loaded (what plan.npz keeps), and, if the scenario polished or
        # bridged it, the one executed.
        plan=dict(duration_s=planned.duration, depth=len(planned.u), **plan_info),
        executed_plan=None
        if plan is planned
        else dict(
            kind=" + ".join(
                k for k, done in (("polished", polished_used), ("bridged", bridge_info)) if done
            ),
            duration_s=plan.duration,
            depth=len(plan.u),
        ),
        bridge=bridge_info,
        polish=polish_info,
        perturbation=dict(
            mass_scale=pt.mass_scale,
            noise=pt.noise,
            noise_seed=int(pt.noise_seed) if pt.noise else None,
            pushes=pushes,
        ),
        estimator=None
        if systems.estimator is None
        else dataclasses.asdict(systems.estimator.settings),
        balance=None
        if lqr is None
        else dict(
            controllability_rank=lqr.controllability_rank,
            controllable=lqr.controllable,
            slowest_closed_loop_pole=float(np.max(lqr.closed_loop_poles.real)),
        ),
    )

    def run(duration, on_simulator=None):
        r = simulate_plan_tracking(
            systems, duration, on_simulator=on_simulator, pushes=pushes, seed=pt.noise_seed
        )
        out = dict(report)
        late = [list(p) for p in pushes if p[0] >= duration]
        if late:  # e.g. --push beyond the plan and hold, or a shortened --duration
            print(
                f"tspfl: note: the push(es) {late} come at or after the run's end "
                f"({duration:.3g} s) and are not applied",
                file=stream,
            )
        out["perturbation"] = dict(report["perturbation"], pushes_not_applied=late)
        out.update(duration_s=float(duration), plan_completed=bool(duration >= plan.duration))
        out.update(r.summary(limits, plan.duration))
        arrays = dict(
            t=r.t, x=r.x, u=r.u, u_demanded=r.u_demanded, y=r.y, com_error=r.com_angle_error
        )
        arrays["_plan"] = plan
        arrays["_planned"] = planned
        return out, arrays

    return Built(
        systems.diagram,
        systems.plant,
        plan.duration + e.hold,
        run,
        extent=1.05 * chain_extent(model, plan),
        report=report,
    )


def _build_littledog(sc, e: LittleDogRearUpExperiment, meshcat) -> Built:
    base = rear_up.RearUpConfig()
    config = dataclasses.replace(
        base,
        goal=dataclasses.replace(
            base.goal, foot_clearance=e.foot_clearance, rolling_feet=e.rolling_feet
        ),
        execution=dataclasses.replace(base.execution, hold=e.hold),
        planner=dataclasses.replace(base.planner, seed=e.seed),
    )
    rear_up.apply_settings(config, e.settings)

    def diagram():
        """Plans, then assembles the 3-D execution diagram (for ``tspfl diagram``)."""
        return rear_up.build_littledog_execution(rear_up.plan_rear_up(config), config).diagram

    def run(duration, on_simulator=None):
        result = rear_up.run_rear_up(
            config, meshcat=meshcat, on_simulator=on_simulator, until=duration
        )
        keep = result.t <= duration + 1e-9 if duration is not None else slice(None)
        report = dict(result.report)
        report["duration_s"] = float(result.t[keep][-1])
        arrays = dict(
            t=result.t[keep],
            x=result.x[keep],
            position_names=np.array(result.position_names, dtype=str),
        )
        return report, arrays

    return Built(diagram, None, math.inf, run, extent=0.5)


def _build_littledog_step(sc, e: LittleDogStepExperiment, meshcat) -> Built:
    base = rear_up.StepUpConfig()
    config = dataclasses.replace(
        base,
        step=dataclasses.replace(base.step, height=e.height, x_edge=e.x_edge),
        goal=dataclasses.replace(base.goal, rolling_feet=e.rolling_feet),
        body_shift=dataclasses.replace(base.body_shift, enabled=e.body_shift, hold=e.hold),
        planner=dataclasses.replace(base.planner, seed=e.seed),
    )
    rear_up.apply_settings(config, e.settings)

    def diagram():
        """Plans, then assembles the 3-D execution diagram (for ``tspfl diagram``)."""
        plan = rear_up.plan_step_up(config)
        return rear_up.build_step_up_execution(plan, config)[0].diagram

    def run(duration, on_simulator=None):
        result = rear_up.run_step_up(
            config, meshcat=meshcat, on_simulator=on_simulator, until=duration
        )
        report = dict(result.report)
        report["duration_s"] = float(result.t[-1])
        arrays = dict(
            t=result.t, x=result.x, position_names=np.array(result.position_names, dtype=str)
        )
        return report, arrays

    return Built(diagram, None, math.inf, run, extent=0.5)


def _build_littledog_bound(sc, e: LittleDogBoundExperiment, meshcat) -> Built:
    base = rear_up.BoundConfig()
    config = dataclasses.replace(
        base,
        strides=e.strides,
        reach=e.reach,
        shift_speed=e.shift_speed,
        com_inset=e.com_inset,
        planner=dataclasses.replace(base.planner, seed=e.seed),
    )
    rear_up.apply_settings(config, e.settings)

    def diagram():
        """Plans the first half-stride, then assembles its lift's 3-D diagram."""
        half = plan_half(config, None, "back", e.seed, first=True)
        return bound_lift_execution(half, config).diagram

    def run(duration, on_simulator=None):
        result = rear_up.run_bound(
            config, meshcat=meshcat, on_simulator=on_simulator, until=duration
        )
        arrays = dict(
            t=result.t, x=result.x, position_names=np.array(result.position_names, dtype=str)
        )
        return dict(littledog=result.report, duration_s=float(result.t[-1])), arrays

    return Built(diagram, None, math.inf, run, extent=0.5)
