"""Loading models into a MultibodyPlant: the ``tspfl_drake`` package and the shipped pendula.

Every model ships as a URDF inside the installed package (the data package
``tspfl_drake.model_files``, which is the repository's top-level ``models/`` folder) and is
loaded through ``package://tspfl_drake/...`` after :func:`ConfigureParser` registered the
package. ``python -m tspfl_drake.robots`` rewrites the shipped model files.
"""

from __future__ import annotations

import importlib.resources
import importlib.util
from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake.files import atomic_write
from tspfl_drake.robots.pendulum import PendulumSpec, paper_pendulum, pendulum_urdf, shipped_specs

#: The package name used in ``package://`` URLs.
PACKAGE_NAME = "tspfl_drake"


def model_dir() -> Path:
    """The installed ``models/`` folder (contains ``package.xml``)."""
    return Path(str(importlib.resources.files("tspfl_drake.model_files")))


def underactuated_package_xml() -> Path | None:
    """``package.xml`` of the installed ``underactuated`` package (LittleDog's URDF and meshes),
    found without importing it (its import loads all of pydrake); None if not installed."""
    spec = importlib.util.find_spec("underactuated")
    if spec is None or not spec.submodule_search_locations:
        return None
    xml = Path(list(spec.submodule_search_locations)[0]) / "package.xml"
    return xml if xml.exists() else None


def ConfigureParser(parser: Parser) -> Parser:
    """Registers the ``tspfl_drake`` package (and ``underactuated``, if installed) with a parser."""
    pm = parser.package_map()
    if not pm.Contains(PACKAGE_NAME):
        pm.AddPackageXml(str(model_dir() / "package.xml"))
    ua_xml = underactuated_package_xml()
    if ua_xml is not None and not pm.Contains("underactuated"):
        pm.AddPackageXml(str(ua_xml))
    return parser


def pendulum_url(stem: str) -> str:
    """``package://`` URL of a shipped pendulum URDF (``"PAAAA"``, ``"PA"`` for the Acrobot)."""
    return f"package://{PACKAGE_NAME}/pendulum/{stem}.urdf"


def add_pendulum(plant: MultibodyPlant, spec: PendulumSpec | str = "PAAAA"):
    """Adds a pendulum to an unfinalized plant; returns its ModelInstanceIndex.

    A pattern string gets the paper's parameters (``"PA"`` is the Acrobot of Fig. 2). Shipped
    models load from their package URL; any other spec is generated and parsed from a string.
    """
    if not isinstance(spec, PendulumSpec | str):
        raise TypeError(
            f"a pendulum is a PendulumSpec or a pattern string such as 'PAAAA', got {spec!r}"
        )
    parser = ConfigureParser(Parser(plant))
    shipped = shipped_specs()
    if isinstance(spec, str):
        spec = shipped.get(spec) or paper_pendulum(spec)
    stem = next((k for k, v in shipped.items() if v == spec), None)
    if stem is not None:
        (instance,) = parser.AddModels(url=pendulum_url(stem))
    else:
        (instance,) = parser.AddModelsFromString(pendulum_urdf(spec), "urdf")
    return instance


def make_pendulum_plant(spec: PendulumSpec | str = "PAAAA", *, time_step: float = 0.0):
    """A finalized continuous (by default) MultibodyPlant holding one pendulum."""
    plant = MultibodyPlant(time_step)
    add_pendulum(plant, spec)
    plant.Finalize()
    return plant


def write_shipped_pendula(folder: Path | None = None) -> list[Path]:
    """(Re)writes the shipped pendulum URDFs; ``python -m tspfl_drake.robots`` calls
    this."""
    folder = Path(folder) if folder is not None else model_dir() / "pendulum"
    return [
        atomic_write(folder / f"{stem}.urdf", pendulum_urdf(spec))
        for stem, spec in shipped_specs().items()
    ]
