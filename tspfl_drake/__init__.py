"""tspfl_drake: task-space partial feedback linearization (TS-PFL) on Drake.

Implements Shkolnik & Tedrake, "High-Dimensional Underactuated Motion Planning via Task Space
Control" (IROS 2008): a TS-PFL controller (Theorems 1 and 2) as a Drake LeafSystem, task-space
planners (Algorithms 1 and 2) and the robot models of the paper.

Layers, each importing only those below it (an import-linter contract in ``pyproject.toml``
keeps it so): ``robots`` < ``control`` < ``planning`` < ``execution`` | ``rear_up`` <
``scenarios`` < ``cli``; ``errors``, ``files`` and ``values`` are shared by all.
"""

import importlib

from tspfl_drake.errors import (
    MissingDependencyError,
    ModelParameterError,
    NoActuatorsError,
    NonFiniteStateError,
    NonFiniteTaskError,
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

# Importing the package (or any module of it) does not load Drake: ``TaskSpacePFL`` and
# ``task_space`` are imported on first access (PEP 562), so that a program can start compiling
# the dynamics kernel (tspfl_drake.dynamics.warmup) before it spends seconds loading Drake.
_LAZY = {"TaskSpacePFL": "tspfl_drake.control.pfl", "task_space": "tspfl_drake.task_space"}


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'tspfl_drake' has no attribute {name!r}")
    module = importlib.import_module(_LAZY[name])
    value = module if name == "task_space" else getattr(module, name)
    globals()[name] = value
    return value


__all__ = [
    "MissingDependencyError",
    "ModelParameterError",
    "NoActuatorsError",
    "NonFiniteStateError",
    "NonFiniteTaskError",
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
