"""The task spaces, under the name users import them by: ``tspfl_drake.task_space.ComAngleLength``.

They live in :mod:`tspfl_drake.control.task_space`; this module re-exports them so that
``from tspfl_drake.task_space import ComAngleLength`` and ``tspfl_drake.task_space.TipAngle``
keep working (a test checks both names give the same classes).
"""

from tspfl_drake.control.task_space import (
    ActuatedJoints,
    ComAngle,
    ComAngleLength,
    FramePoint,
    PassiveJoints,
    StackedTaskSpace,
    TaskOutput,
    TaskSpace,
    TipAngle,
    UserTaskSpace,
)

__all__ = [
    "ActuatedJoints",
    "ComAngle",
    "ComAngleLength",
    "FramePoint",
    "PassiveJoints",
    "StackedTaskSpace",
    "TaskOutput",
    "TaskSpace",
    "TipAngle",
    "UserTaskSpace",
]
