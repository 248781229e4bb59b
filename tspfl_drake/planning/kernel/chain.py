"""What the kernel computes with: the planar chain read from the plant
(:func:`tspfl_drake.robots.chain.read_planar_chain`), every number taken from the plant and
proved equal to it in the tests."""

from __future__ import annotations

from tspfl_drake.errors import NotPlanarChainError
from tspfl_drake.robots.chain import PRISMATIC, REVOLUTE, PlanarChain, read_planar_chain

#: The kernel's parameters are the planar chain read from the plant.
ChainParameters = PlanarChain

__all__ = [
    "PRISMATIC",
    "REVOLUTE",
    "ChainParameters",
    "NotPlanarChainError",
    "read_planar_chain",
]
