"""tspfl_drake: task-space partial feedback linearization (TS-PFL) on Drake.

Implements Shkolnik & Tedrake, "High-Dimensional Underactuated Motion Planning via Task Space
Control" (IROS 2008): a TS-PFL controller (Theorems 1 and 2) as a Drake LeafSystem, task-space
planners (Algorithms 1 and 2) and the robot models of the paper.

Layers, each importing only those below it (an import-linter contract in ``pyproject.toml``
keeps it so): ``robots`` < ``control`` < ``planning`` < ``execution`` | ``rear_up`` <
``scenarios`` < ``cli``; ``errors``, ``files`` and ``values`` are shared by all.
"""

from tspfl_drake import task_space
from tspfl_drake.control.pfl import TaskSpacePFL
from tspfl_drake.errors import (
    MissingDependencyError,
    ModelParameterError,
    NoActuatorsError,
    NonFiniteStateError,
    NonFiniteTorqueError,
    NoPathFoundError,
    PatternError,
    PlanFileError,
    PlanModelMismatchError,
    RankLossError,
    ScenarioError,
    TspflError,
)

__version__ = "0.1.0"

__all__ = [
    "MissingDependencyError",
    "ModelParameterError",
    "NoActuatorsError",
    "NonFiniteStateError",
    "NonFiniteTorqueError",
    "NoPathFoundError",
    "PatternError",
    "PlanFileError",
    "PlanModelMismatchError",
    "RankLossError",
    "ScenarioError",
    "TaskSpacePFL",
    "TspflError",
    "__version__",
    "task_space",
]
