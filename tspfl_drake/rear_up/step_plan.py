"""The step-up planned in the sagittal template: phase 2 searched (Algorithms 1 + 2 on
:class:`~tspfl_drake.rear_up.step.StepUpProblem`), phases 3 and 4 derived from its end (the
joints brought to rest, the feet set down on the top, the body shifted over the edge). A plan
is kept only when all of them exist, so a seed whose landing leaves no body shift is retried
like one that found no path.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from tspfl_drake.errors import ModelParameterError, NoPathFoundError
from tspfl_drake.planning.problem import SearchResult
from tspfl_drake.planning.search import plan
from tspfl_drake.rear_up.body_shift import body_shift_trajectory, landed_pose, set_down_pose
from tspfl_drake.rear_up.execution import stop_pose
from tspfl_drake.rear_up.problem import RearUpPlan
from tspfl_drake.rear_up.step import StepUpProblem, check_step_clearance
from tspfl_drake.rear_up.step_config import StepUpConfig
from tspfl_drake.rear_up.template import make_sagittal_plant
from tspfl_drake.rear_up.weight_shift import WeightShift, weight_shift_trajectory


@dataclass
class StepUpMotion:
    """The step-up's template poses after the plan and the phase times (s, from the start).

    Attributes:
      q_stop: where the joints come to rest after the plan (the passive angle as planned).
      q_land: ``q_stop`` tipped onto the front feet (the same joints).
      shift: phase 4's stance path from ``q_land`` (None if disabled).
      phases: name -> (start, end) in s.
    """

    q_stop: np.ndarray
    q_land: np.ndarray
    shift: WeightShift | None
    phases: dict[str, tuple[float, float]]

    @property
    def t_final(self) -> float:
        return max(end for _, end in self.phases.values())


def step_up_motion(step_plan: RearUpPlan, config: StepUpConfig) -> StepUpMotion:
    """Phases 3 and 4 of the step-up in the template, and the phase times."""
    plant = make_sagittal_plant()
    problem = StepUpProblem(plant, config, step_plan.x[0, :5])
    q_stop = set_down_pose(problem, stop_pose(step_plan.x[-1], config.execution.stop_time))
    q_land = landed_pose(problem, q_stop)
    t1 = step_plan.weight_shift.end_time
    t2 = t1 + step_plan.duration
    t3 = t2 + config.execution.stop_time + config.drop.settle
    phases = {"weight_shift": (0.0, t1), "rear_up": (t1, t2), "landing": (t2, t3)}
    shift = None
    if config.body_shift.enabled:
        shift = body_shift_trajectory(problem, q_land, config, plant)
        phases["body_shift"] = (t3, t3 + shift.duration)
        phases["hold"] = (t3 + shift.duration, t3 + shift.end_time)
    return StepUpMotion(q_stop, q_land, shift, phases)


def plan_step_up(config: StepUpConfig | None = None, *, plant=None) -> RearUpPlan:
    """Plans the step-up's phases 1 and 2 (weight shift, then the template plan to the hover
    over the step); the plan's ``weight_shift`` holds phase 1. The search runs from
    ``planner.seed``, and on failure with the next ``restarts`` seeds; ``stats["seed"]`` is the
    one that found the plan. A plan counts only if the template's phases 3 and 4 exist after
    it (:func:`step_up_motion`: the feet set down on the top, and, if enabled, a body shift
    reachable by a straight path); otherwise the next seed is tried.

    Raises:
      ModelParameterError: the step overlaps the robot's stance or weight shift.
      NoPathFoundError: no seed found a plan within the planner's limits (the message says
        how far the foot got with the last one).
    """
    return planned_step_up(config, plant=plant)[0]


def planned_step_up(
    config: StepUpConfig | None = None, *, plant=None
) -> tuple[RearUpPlan, StepUpMotion]:
    """:func:`plan_step_up`, with the :func:`step_up_motion` that accepted the plan (so that a
    run with the same config need not derive it again)."""
    config = (config or StepUpConfig()).validate()
    plant = plant or make_sagittal_plant()
    shift = weight_shift_trajectory(config)
    problem = StepUpProblem(plant, config, shift.q[-1])
    check_step_clearance(problem, shift.q, "in its stance or weight shift")
    t0 = time.perf_counter()
    seeds = range(config.planner.seed, config.planner.seed + config.restarts + 1)
    failures = []
    for seed in seeds:
        try:
            search = dataclasses.replace(config.planner, seed=seed)
            result: SearchResult = plan(
                plant, problem, search, rollout=problem.rollout(plant, search)
            )
        except NoPathFoundError as e:
            failures.append(e)
            continue
        t = np.concatenate([[0.0], np.cumsum(result.durations)])
        candidate = RearUpPlan(
            t=t,
            x=result.x,
            u=result.u,
            v=result.v,
            stats={**result.stats, "seed": seed, "failed_seeds": len(failures)},
            wall_s=time.perf_counter() - t0,
            weight_shift=shift,
        )
        try:
            motion = step_up_motion(candidate, config)
        except ModelParameterError as e:
            failures.append(
                NoPathFoundError(f"seed {seed}'s plan has no landing and body shift: {e}")
            )
            continue
        candidate.wall_s = time.perf_counter() - t0
        return candidate, motion
    raise NoPathFoundError(
        f"no step-up found with seeds {seeds.start}..{seeds.stop - 1}: {failures[-1]}",
        stats=getattr(failures[-1], "stats", {}),
    )
