"""A user's robot from a URDF or SDF file (or a ``package://`` URL), as the planner and the
executors load it: one place that parses the file, applies a torque limit where asked, and
fingerprints the file so that a plan made for it is never run on another model.

The swing-up needs the file's zero configuration to hang straight down at rest (as Drake's
``Acrobot.urdf`` and ``cart_pole.sdf`` do); :func:`load_model` does not check that, the swing-up
problem does.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake.errors import ModelFileError, NoActuatorsError
from tspfl_drake.robots.chain import read_planar_chain
from tspfl_drake.robots.loading import ConfigureParser, add_pendulum, make_pendulum_plant
from tspfl_drake.values import is_real_number


@dataclass(frozen=True)
class ModelFile:
    """A robot model file.

    Attributes:
      file: a path or a ``package://`` URL (Drake's own package ``drake`` and ours,
        ``tspfl_drake``, are known; relative paths are taken from the current folder).
      torque_limit: effort limit of every actuator (N m, or N for a prismatic one); None keeps
        the file's limits, which then must exist.
    """

    file: str
    torque_limit: float | None = None

    def __post_init__(self):
        if not isinstance(self.file, str) or not self.file:
            raise ModelFileError(
                f"a model file must be a path or a package:// URL, got {self.file!r}"
            )
        t = self.torque_limit
        if t is not None:
            if not (is_real_number(t) and math.isfinite(t) and t > 0):
                raise ModelFileError(
                    f"the torque limit must be a positive finite number, got {t!r}"
                )
            object.__setattr__(self, "torque_limit", float(t))

    def same_as(self, other) -> bool:
        """True if ``other`` is a ModelFile of the same file and torque limit, however each
        spells the file (``a/../b.urdf``, a relative path, or a ``package://`` URL of it)."""
        if not isinstance(other, ModelFile) or other.torque_limit != self.torque_limit:
            return False
        if other.file == self.file:
            return True
        try:
            return resolve(self.file).resolve() == resolve(other.file).resolve()
        except ModelFileError:
            return False

    @property
    def name(self) -> str:
        """The file's stem (``Acrobot`` for ``.../Acrobot.urdf``)."""
        return Path(self.file.split("://", 1)[-1]).stem


def resolve(file: str) -> Path:
    """The path of ``file`` (``package://`` URLs through the parser's package map).

    Raises:
      ModelFileError: the URL's package is unknown or the file does not exist.
    """
    if "://" in file:
        if not file.startswith("package://"):
            raise ModelFileError(f"{file}: only package:// URLs and paths are supported")
        package_map = ConfigureParser(Parser(MultibodyPlant(0.0))).package_map()
        try:
            path = Path(package_map.ResolveUrl(file))
        except RuntimeError as e:
            raise ModelFileError(f"{file}: {e}") from None
    else:
        path = Path(file)
    if not path.is_file():
        raise ModelFileError(f"{file}: no such model file")
    return path


def recorded_file(file: str) -> str:
    """How plans and reports record a model file: a ``package://`` URL as given, a path made
    absolute."""
    return file if "://" in file else str(Path(file).resolve())


def sha256(file: str) -> str:
    """SHA-256 (hex) of the model file's bytes."""
    return hashlib.sha256(resolve(file).read_bytes()).hexdigest()


def add_model_file(plant: MultibodyPlant, model: ModelFile):
    """Parses ``model`` into an unfinalized plant and applies its torque limit; returns the
    model instances.

    Raises:
      ModelFileError: the file does not exist or does not parse.
    """
    path = resolve(model.file)
    _check_mass_properties(model, path)
    parser = ConfigureParser(Parser(plant))
    try:
        instances = _add(parser, model, path)
    except RuntimeError as e:
        raise ModelFileError(f"{model.file} does not parse: {str(e).strip()}") from None
    if model.torque_limit is not None:
        for a in plant.GetJointActuatorIndices():
            plant.get_joint_actuator(a).set_effort_limit(model.torque_limit)
    return instances


def _add(parser: Parser, model: ModelFile, path):
    if model.file.startswith("package://"):
        return parser.AddModels(url=model.file)
    return parser.AddModels(str(path))


def _check_mass_properties(model: ModelFile, path) -> None:
    """Raises ModelFileError if a link's mass properties in the file are not physical: a
    negative mass, a zero mass with a rotational inertia, or a rotational inertia with a
    negative principal moment or moments breaking the triangle inequality. Drake's parser
    replaces those with defaults and only logs a warning, so the robot planned for would not
    be the file's. (A strict Drake parse would refuse them too, but it also refuses benign
    warnings of users' files.)"""
    try:
        root = ElementTree.parse(path).getroot()
    except (ElementTree.ParseError, OSError):
        return  # Drake's parser reports it
    for link in root.iter("link"):
        inertial = link.find("inertial")
        where = f"{model.file}: link {link.get('name')!r}"
        if inertial is None and root.tag == "sdf" and link.get("name") != "world":
            raise ModelFileError(
                f"{where} has no <inertial>: SDFormat then gives it a mass of 1 kg and a "
                "rotational inertia of 1 kg m², which is rarely what a frame-only link means; "
                "give it an <inertial> (<mass>0</mass> for a massless link) or make it a <frame>"
            )
        if inertial is None or link.get("name") == "world":
            continue
        m = inertial.find("mass")
        mass = None
        if m is not None:
            text = m.get("value", m.text)
            try:
                mass = float(text)
            except (TypeError, ValueError):
                continue  # Drake's parser reports it
            if not (math.isfinite(mass) and mass >= 0):
                raise ModelFileError(f"{where} has mass {text}: it must not be negative")
        inertia = inertial.find("inertia")
        if inertia is None:
            continue
        names = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
        try:  # URDF: attributes; SDF: child elements
            values = {
                k: float(inertia.get(k) if inertia.get(k) is not None else inertia.findtext(k, "0"))
                for k in names
            }
        except ValueError:
            continue
        I = np.array(
            [
                [values["ixx"], values["ixy"], values["ixz"]],
                [values["ixy"], values["iyy"], values["iyz"]],
                [values["ixz"], values["iyz"], values["izz"]],
            ]
        )
        if mass == 0 and np.any(I != 0):
            raise ModelFileError(
                f"{where} has mass 0 but a rotational inertia: a massless link has none (Drake "
                "would replace the mass with 1)"
            )
        moments = np.linalg.eigvalsh(I)
        scale = max(1e-12, float(np.abs(moments).max()))
        tol = 1e-9 * scale
        if moments.min() < -tol or 2 * moments.max() > moments.sum() + tol:
            raise ModelFileError(
                f"{where} has a rotational inertia with principal moments "
                f"{np.round(moments, 9).tolist()}: they must be non-negative and each at most "
                "the sum of the other two (Drake would replace it)"
            )


def load_model(model: ModelFile, *, time_step: float = 0.0, planar: bool = True):
    """A finalized continuous (by default) MultibodyPlant holding the file's robot.

    Args:
      model: the file and its torque limit.
      planar: check that it is a planar serial chain the planner can represent
        (:func:`~tspfl_drake.robots.chain.read_planar_chain`).
    Raises:
      ModelFileError: the file is missing or does not parse, or an actuator has no effort limit
        and ``model.torque_limit`` is None (a limit is needed to plan within it).
      NoActuatorsError: the model has no actuators.
      NotPlanarChainError: ``planar`` and the model is not a planar serial chain (the message
        names the joint or body).
    """
    plant = MultibodyPlant(time_step)
    add_model_file(plant, model)
    plant.Finalize()
    if plant.num_actuators() == 0:
        unpowered = [
            j.name()
            for j in map(plant.get_joint, plant.GetJointIndices())
            if j.num_velocities() == 1 and _has_zero_effort_transmission(model, j.name())
        ]
        hint = f" (an effort limit of 0 makes {unpowered} passive)" if unpowered else ""
        raise NoActuatorsError(f"{model.file} has no actuators: there is nothing to control{hint}")
    limits = [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    if not all(math.isfinite(x) for x in limits):
        names = [
            plant.get_joint_actuator(a).name()
            for a, x in zip(plant.GetJointActuatorIndices(), limits)
            if not math.isfinite(x)
        ]
        raise ModelFileError(
            f"{model.file} gives the actuators {names} no effort limit: give a torque limit "
            "(tspfl swingup --torque-limit NM, or model: {torque_limit: ...} in a scenario)"
        )
    _check_mass_matrix(plant, model)
    if planar:
        read_planar_chain(plant)
    return plant


def _check_mass_matrix(plant: MultibodyPlant, model: ModelFile) -> None:
    """Raises ModelFileError if the mass matrix at the zero configuration is singular (a joint
    that moves no mass or rotational inertia, e.g. a massless last link): Drake's Simulator
    would stop at its first step, and the planner would see only non-finite states."""
    M = plant.CalcMassMatrix(plant.CreateDefaultContext())
    if M.size == 0:
        return
    scale = max(float(np.abs(np.diag(M)).max()), 1e-300)
    if np.linalg.eigvalsh(M).min() > 1e-12 * scale:
        return
    moving = [
        j
        for j in map(plant.get_joint, plant.GetJointIndices())
        if j.num_velocities() == 1 and M[j.velocity_start(), j.velocity_start()] <= 1e-12 * scale
    ]
    which = (
        "; ".join(
            f"joint {j.name()!r} moves nothing (body {j.child_body().name()!r} and the "
            "bodies beyond it)"
            for j in moving
        )
        or "its joints move the same masses"
    )
    raise ModelFileError(
        f"{model.file}: the mass matrix is singular at the zero configuration: {which}; give "
        "the link a mass and rotational inertia, or weld it to its parent"
    )


def _has_zero_effort_transmission(model: ModelFile, joint: str) -> bool:
    """Whether the file gives ``joint`` an effort limit of 0 and would otherwise drive it (a
    URDF ``<transmission>`` on it with ``<limit effort="0">``; SDF ``<effort>0</effort>``):
    Drake then adds no actuator."""
    try:
        root = ElementTree.parse(resolve(model.file)).getroot()
    except (ElementTree.ParseError, OSError, ModelFileError):
        return False
    if root.tag == "robot":
        driven = {
            t.find("joint").get("name")
            for t in root.iter("transmission")
            if t.find("joint") is not None
        }
        if joint not in driven:
            return False
    for element in root.iter("joint"):
        if element.get("name") != joint:
            continue
        limit = element.find("limit")
        text = limit.get("effort") if limit is not None else None
        if text is None:
            text = element.findtext("axis/limit/effort")
        try:
            return text is not None and float(text) == 0.0
        except ValueError:
            return False
    return False


def add_source(plant: MultibodyPlant, source) -> list:
    """Adds a robot to an unfinalized plant: a :class:`ModelFile`, a
    :class:`~tspfl_drake.robots.pendulum.PendulumSpec` or a pattern string (the paper's
    pendulum); returns its model instances."""
    if isinstance(source, ModelFile):
        return add_model_file(plant, source)
    return [add_pendulum(plant, source)]


def plant_for(source, *, time_step: float = 0.0) -> MultibodyPlant:
    """A finalized plant of ``source`` (see :func:`add_source`); a model file is checked as
    :func:`load_model` does."""
    if isinstance(source, ModelFile):
        return load_model(source, time_step=time_step)
    return make_pendulum_plant(source, time_step=time_step)
