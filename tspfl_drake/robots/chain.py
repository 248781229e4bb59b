"""Facts about a plant that is a chain hanging from the world: where it hangs from."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant


def chain_pivot(plant: MultibodyPlant) -> np.ndarray:
    """World position (x, y, z) of the joint that attaches the chain to the world (the
    pendulum's pivot), in m, at the plant's default context.

    Raises:
      ValueError: no moving joint has the world as its parent.
    """
    world = plant.world_body().index()
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        if joint.num_velocities() and joint.parent_body().index() == world:
            return (
                joint.frame_on_parent().CalcPoseInWorld(plant.CreateDefaultContext()).translation()
            )
    raise ValueError("the plant has no joint attached to the world (no pivot)")
