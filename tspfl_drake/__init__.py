"""tspfl_drake: task-space partial feedback linearization (TS-PFL) on Drake.

Implements Shkolnik & Tedrake, "High-Dimensional Underactuated Motion Planning via Task Space
Control" (IROS 2008): a TS-PFL controller (Theorems 1 and 2) as a Drake LeafSystem, task-space
planners (Algorithms 1 and 2) and the robot models of the paper.

Layers, each importing only those below it (an import-linter contract in ``pyproject.toml``
keeps it so): ``robots`` < ``dynamics`` < ``control`` < ``planning`` < ``execution`` |
``rear_up`` < ``scenarios`` < ``sweeps`` < ``cli`` < ``launch``; ``errors``, ``files`` and
``values`` are shared by all. Every exception of :mod:`tspfl_drake.errors` is exported here.
"""

import importlib

from tspfl_drake.errors import (
    BrowserNotFoundError,
    MissingDependencyError,
    ModelFileError,
    ModelParameterError,
    NoActuatorsError,
    NonFiniteStateError,
    NonFiniteTaskError,
    NonFiniteTorqueError,
    NoPathFoundError,
    NotPlanarChainError,
    OutputPathError,
    PatternError,
    PlanFileError,
    PlanModelMismatchError,
    RankLossError,
    RecordingError,
    ScenarioError,
    ScreenshotError,
    StartStateError,
    SweepError,
    TspflError,
    TvlqrDesignError,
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
    "BrowserNotFoundError",
    "MissingDependencyError",
    "ModelFileError",
    "ModelParameterError",
    "NoActuatorsError",
    "NoPathFoundError",
    "NonFiniteStateError",
    "NonFiniteTaskError",
    "NonFiniteTorqueError",
    "NotPlanarChainError",
    "OutputPathError",
    "PatternError",
    "PlanFileError",
    "PlanModelMismatchError",
    "RankLossError",
    "RecordingError",
    "ScenarioError",
    "ScreenshotError",
    "StartStateError",
    "SweepError",
    "TaskSpacePFL",
    "TspflError",
    "TvlqrDesignError",
    "__version__",
    "task_space",
]
