"""Execution: diagrams that track a plan or a task trajectory (task-space TS-PFL, joint PD,
open loop, time-varying LQR, replanning from the measured state) and catch it at the top,
robustness studies, Meshcat recordings and figures. Imports ``planning``, ``control`` and
``robots`` below it.
"""

from tspfl_drake.execution.catch import Catch, bridged_tvlqr, catch_plan, simulate_balance
from tspfl_drake.execution.plan_tracking import (
    MODES,
    PlanTracking,
    TrackingRun,
    build_plan_tracking,
    simulate_plan_tracking,
)
from tspfl_drake.execution.replan import FlagSwitch, Replanner, ReplanRecord, ReplanSettings
from tspfl_drake.execution.robustness import evaluate, scaled_masses
from tspfl_drake.execution.sensing import StateNoise, add_measured_state
from tspfl_drake.execution.task_tracking import (
    TrackingSystems,
    add_visualizer,
    build_task_tracking,
)

__all__ = [
    "Catch",
    "FlagSwitch",
    "MODES",
    "PlanTracking",
    "ReplanRecord",
    "ReplanSettings",
    "Replanner",
    "StateNoise",
    "TrackingRun",
    "TrackingSystems",
    "add_measured_state",
    "add_visualizer",
    "bridged_tvlqr",
    "build_plan_tracking",
    "build_task_tracking",
    "catch_plan",
    "evaluate",
    "scaled_masses",
    "simulate_balance",
    "simulate_plan_tracking",
]
