"""Control: task spaces y = f(q), the TS-PFL controller (Theorems 1 and 2), task-space and
posture PD, the upright LQR balance and the time-varying LQR. Imports only ``robots`` below it.

The systems are templated over the scalar type (Drake's ``TemplateSystem``): ``TaskSpacePFL``
is ``TaskSpacePFL_[float]``, and ``TaskSpacePFL_[AutoDiffXd]`` is what ``ToAutoDiffXd()``,
``Linearize`` and ``FirstOrderTaylorApproximation`` make of it.
"""

from tspfl_drake.control.balance import (
    BalanceController,
    BalanceController_,
    TimeSwitch,
    TimeSwitch_,
    UprightLqr,
    controllability_rank,
    upright_lqr,
)
from tspfl_drake.control.estimation import EstimatorSettings, ExtendedKalmanFilter
from tspfl_drake.control.pd import (
    PosturePD,
    PosturePD_,
    PostureTrackingPD,
    PostureTrackingPD_,
    TaskSpacePD,
    TaskSpacePD_,
)
from tspfl_drake.control.pfl import PlantTerms, TaskSpacePFL, TaskSpacePFL_, solve_tspfl
from tspfl_drake.control.task_space import TaskOutput_
from tspfl_drake.control.tvlqr import (
    PlanTvlqr,
    TvlqrController,
    TvlqrController_,
    design_tvlqr,
    plan_tvlqr,
)

__all__ = [
    "EstimatorSettings",
    "ExtendedKalmanFilter",
    "BalanceController",
    "BalanceController_",
    "PlanTvlqr",
    "PlantTerms",
    "PosturePD",
    "PosturePD_",
    "PostureTrackingPD",
    "PostureTrackingPD_",
    "TaskOutput_",
    "TaskSpacePD",
    "TaskSpacePD_",
    "TaskSpacePFL",
    "TaskSpacePFL_",
    "TimeSwitch",
    "TimeSwitch_",
    "TvlqrController",
    "TvlqrController_",
    "UprightLqr",
    "controllability_rank",
    "design_tvlqr",
    "plan_tvlqr",
    "solve_tspfl",
    "upright_lqr",
]
