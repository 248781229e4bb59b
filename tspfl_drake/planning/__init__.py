"""Planning in the task space: settings, Algorithms 1 and 2 over any
:class:`~tspfl_drake.planning.problem.PlanningProblem`, the pendulum swing-up problem, the
batched dynamics kernel and its rollouts, the Plan record with Drake's re-simulation, the plan as
a reference to track, the DirectCollocation finish into the upright equilibrium, and the
polish of a whole plan by DirectCollocation from the plan itself.
Imports ``control`` and ``robots`` below it.
"""

from tspfl_drake.planning.bridge import BridgeInfeasibleError, UprightBridge, bridge_to_upright
from tspfl_drake.planning.config import MAX_SEED, PRESETS, PlannerConfig, SearchConfig, SwingupGoal
from tspfl_drake.planning.plan import FORMAT_VERSION, Plan, plan_from_search
from tspfl_drake.planning.polish import (
    PlanCost,
    PolishResult,
    polish_plan,
    polish_reference,
    polish_tvlqr,
)
from tspfl_drake.planning.polish_check import PieceCheck, verify_pieces
from tspfl_drake.planning.problem import PlanningProblem, SearchResult
from tspfl_drake.planning.reference import PlanReference, plan_reference
from tspfl_drake.planning.resim import (
    VERIFY_ACCURACIES,
    Resimulation,
    Verification,
    check_plant_matches,
    resimulate,
    verify,
)
from tspfl_drake.planning.restarts import (
    check_restarts,
    plan_swingup_portfolio,
    plan_swingup_with_restarts,
)
from tspfl_drake.planning.rollout import KernelRollout, PlantRollout, RolloutModel
from tspfl_drake.planning.search import plan
from tspfl_drake.planning.strategy import default_portfolio, default_preset
from tspfl_drake.planning.swingup import ChainProblem, plan_swingup, swingup_meta, swingup_task

__all__ = [
    "FORMAT_VERSION",
    "MAX_SEED",
    "PRESETS",
    "BridgeInfeasibleError",
    "ChainProblem",
    "KernelRollout",
    "Plan",
    "PieceCheck",
    "PlanCost",
    "PlanReference",
    "PlannerConfig",
    "PlanningProblem",
    "PlantRollout",
    "PolishResult",
    "Resimulation",
    "RolloutModel",
    "SearchConfig",
    "SearchResult",
    "SwingupGoal",
    "UprightBridge",
    "bridge_to_upright",
    "check_plant_matches",
    "check_restarts",
    "default_portfolio",
    "default_preset",
    "plan",
    "plan_from_search",
    "plan_reference",
    "plan_swingup",
    "plan_swingup_portfolio",
    "plan_swingup_with_restarts",
    "polish_plan",
    "polish_reference",
    "polish_tvlqr",
    "resimulate",
    "verify",
    "verify_pieces",
    "VERIFY_ACCURACIES",
    "Verification",
    "swingup_meta",
    "swingup_task",
]
