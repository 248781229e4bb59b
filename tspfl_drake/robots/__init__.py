"""Robots: N-link planar pendula from a P/A pattern, the Acrobot, and LittleDog (3-D and its
sagittal 5-link model), loaded into Drake's MultibodyPlant.

The lowest layer of the toolkit: it imports nothing of ours but ``errors``, ``files`` and
``values``.
"""

from tspfl_drake.robots.actuation import actuated_velocity_mask, joint_pattern, require_actuators
from tspfl_drake.robots.loading import (
    PACKAGE_NAME,
    ConfigureParser,
    add_pendulum,
    make_pendulum_plant,
    model_dir,
    pendulum_url,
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
    "MAX_LINKS",
    "PACKAGE_NAME",
    "PAPER_INERTIA",
    "PAPER_JOINT_LIMIT",
    "PAPER_LENGTH",
    "PAPER_MASS",
    "PAPER_PATTERNS",
    "PAPER_TORQUE_LIMIT",
    "ConfigureParser",
    "PendulumSpec",
    "acrobot_spec",
    "actuated_velocity_mask",
    "add_pendulum",
    "joint_pattern",
    "make_pendulum_plant",
    "model_dir",
    "paper_pendulum",
    "pendulum_url",
    "pendulum_urdf",
    "require_actuators",
    "shipped_specs",
    "validate_pattern",
]
