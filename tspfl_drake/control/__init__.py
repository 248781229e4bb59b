"""Control: task spaces y = f(q), the TS-PFL controller (Theorems 1 and 2), task-space and
posture PD, the upright LQR balance and the time-varying LQR. Imports only ``robots`` below it.
"""

from tspfl_drake.control.balance import (
    BalanceController,
    TimeSwitch,
    UprightLqr,
    controllability_rank,
    upright_lqr,
)
from tspfl_drake.control.pd import PosturePD, PostureTrackingPD, TaskSpacePD
from tspfl_drake.control.pfl import PlantTerms, TaskSpacePFL, solve_tspfl
from tspfl_drake.control.tvlqr import PlanTvlqr, TvlqrController, design_tvlqr, plan_tvlqr

__all__ = [
    "BalanceController",
    "PlanTvlqr",
    "PlantTerms",
    "PosturePD",
    "PostureTrackingPD",
    "TaskSpacePD",
    "TaskSpacePFL",
    "TimeSwitch",
    "TvlqrController",
    "UprightLqr",
    "controllability_rank",
    "design_tvlqr",
    "plan_tvlqr",
    "solve_tspfl",
    "upright_lqr",
]
