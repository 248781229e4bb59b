"""Robots: N-link planar pendula from a P/A pattern, the Acrobot, LittleDog (3-D and its
sagittal 5-link model), and a user's planar chain from a URDF or SDF file, loaded into Drake's
MultibodyPlant.

The lowest layer of the toolkit: it imports nothing of ours but ``errors``, ``files`` and
``values``.
"""

from tspfl_drake.robots.actuation import actuated_velocity_mask, joint_pattern, require_actuators
from tspfl_drake.robots.chain import PlanarChain, chain_pivot, read_planar_chain
from tspfl_drake.robots.loading import (
    PACKAGE_NAME,
    ConfigureParser,
    add_pendulum,
    make_pendulum_plant,
    model_dir,
    pendulum_url,
)
from tspfl_drake.robots.model_file import (
    ModelFile,
    add_model_file,
    add_source,
    load_model,
    plant_for,
)
from tspfl_drake.robots.pendulum import (
    ACROBOT,
    MAX_LINKS,
    PAPER_INERTIA,
    PAPER_JOINT_LIMIT,
    PAPER_LENGTH,
    PAPER_MASS,
    PAPER_PATTERNS,
    PAPER_TORQUE_LIMIT,
    PendulumSpec,
    acrobot_spec,
    paper_pendulum,
    pendulum_urdf,
    shipped_specs,
    validate_pattern,
)

__all__ = [
    "ACROBOT",
    "ConfigureParser",
    "MAX_LINKS",
    "ModelFile",
    "PACKAGE_NAME",
    "PAPER_INERTIA",
    "PAPER_JOINT_LIMIT",
    "PAPER_LENGTH",
    "PAPER_MASS",
    "PAPER_PATTERNS",
    "PAPER_TORQUE_LIMIT",
    "PendulumSpec",
    "PlanarChain",
    "acrobot_spec",
    "actuated_velocity_mask",
    "add_model_file",
    "add_pendulum",
    "add_source",
    "chain_pivot",
    "joint_pattern",
    "load_model",
    "make_pendulum_plant",
    "model_dir",
    "paper_pendulum",
    "pendulum_urdf",
    "pendulum_url",
    "plant_for",
    "read_planar_chain",
    "require_actuators",
    "shipped_specs",
    "validate_pattern",
]
