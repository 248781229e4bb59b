"""Which coordinates of a plant its actuators drive: the paper's split into passive q1 and
actuated q2, read from the actuation matrix."""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.multibody.plant import MultibodyPlant, MultibodyPlant_
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.symbolic import Expression

from tspfl_drake.errors import ModelParameterError, NoActuatorsError


def require_actuators(plant: MultibodyPlant, what: str = "this controller") -> None:
    """Raises :class:`NoActuatorsError` if ``plant`` has no actuators (TypeError if it is not
    a MultibodyPlant)."""
    require_plant(plant, what)
    if plant.num_actuators() == 0:
        raise NoActuatorsError(
            f"{what} needs at least one actuator, but the plant has 0 actuators "
            f"({plant.num_positions()} positions): a pattern of only 'P' cannot be controlled"
        )


def require_plant(plant, what: str = "this function") -> None:
    """TypeError unless ``plant`` is a (finalized) MultibodyPlant of any scalar type."""
    if not isinstance(plant, tuple(MultibodyPlant_[T] for T in (float, AutoDiffXd, Expression))):
        raise TypeError(f"{what} needs a MultibodyPlant, got {type(plant).__name__}: {plant!r}")


def find_frame(plant, frame):
    """``frame`` itself if it is a Frame of ``plant``, else the plant's frame of that name.

    Raises:
      ModelParameterError: no frame has that name (the message lists the plant's frames).
      TypeError: ``frame`` is neither a name nor a Frame.
    """
    if isinstance(frame, str):
        if not plant.HasFrameNamed(frame):
            names = sorted(
                {
                    plant.get_frame(i).name()
                    for m in range(plant.num_model_instances())
                    for i in plant.GetFrameIndices(ModelInstanceIndex(m))
                }
            )
            raise ModelParameterError(f"the plant has no frame {frame!r}; its frames: {names}")
        return plant.GetFrameByName(frame)
    if not hasattr(frame, "CalcPoseInWorld"):
        raise TypeError(f"a frame must be a name or a Frame, got {type(frame).__name__}")
    return frame


def actuated_velocity_mask(plant: MultibodyPlant):
    """Boolean mask (nv,) of the velocities an actuator drives (rows of B = MakeActuationMatrix
    with an entry): the actuated q2 of the paper; the others are the passive q1."""
    return np.any(plant.MakeActuationMatrix() != 0.0, axis=1)


def joint_pattern(plant: MultibodyPlant) -> str:
    """The P/A pattern of a plant's velocities in order (A = driven by an actuator)."""
    return "".join("A" if a else "P" for a in actuated_velocity_mask(plant))
