"""N-link planar pendula from a P/A pattern, and the Acrobot: their parameters and URDF text.

Geometry of a pendulum (see ``models/README.md``): the chain hangs from a fixed pivot at the
world origin; links move in the x-z plane; every joint is a revolute joint about +y. Joint
``joint_i`` sits at the top of ``link_i``; with all joint angles zero the chain hangs straight
down (-z). A positive joint angle rotates the child link's -z axis towards -x, so a single link
at absolute angle φ has its tip at ``(-L sin φ, -L cos φ)`` in (x, z).

The shipped pendulum URDFs (``models/pendulum/``) are exactly what :func:`pendulum_urdf`
generates (a test compares them), so a pattern or parameter set that is not shipped loads the
same way from a string (:func:`tspfl_drake.robots.loading.add_pendulum`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from tspfl_drake.errors import ModelParameterError, PatternError
from tspfl_drake.values import is_real_number

#: Longest pattern the generator accepts.
MAX_LINKS = 20
#: The paper's link parameters (Sec. VI-A), and our choices where it is silent (models/README.md).
PAPER_MASS = 0.2  # kg
PAPER_LENGTH = 0.2  # m
PAPER_INERTIA = 0.05  # kg m^2, about the link COM, axis normal to the plane
PAPER_TORQUE_LIMIT = 2.0  # N m, every actuated joint
PAPER_JOINT_LIMIT = 2.6  # rad, relative joints 2..N (base joint unlimited)
#: Patterns of the paper whose URDFs ship in models/pendulum/.
PAPER_PATTERNS = ("AAAAA", "PAAAA", "PAPAA", "PAPAP")
#: File stem of the Acrobot of Fig. 2.
ACROBOT = "PA"


def validate_pattern(pattern: object) -> str:
    """Returns ``pattern`` if it is a valid joint pattern, else raises :class:`PatternError`.

    A pattern is a string of 1..20 characters, each ``P`` (passive) or ``A`` (actuated), base
    joint first.
    """
    if not isinstance(pattern, str):
        raise PatternError(f"joint pattern must be a string of P/A, got {pattern!r}")
    if len(pattern) == 0:
        raise PatternError("joint pattern is empty: give 1 to 20 characters of P/A, e.g. 'PAAAA'")
    if len(pattern) > MAX_LINKS:
        raise PatternError(
            f"joint pattern {pattern!r} has {len(pattern)} links; at most {MAX_LINKS} are supported"
        )
    bad = sorted({c for c in pattern if c not in "PA"})
    if bad:
        raise PatternError(
            f"joint pattern {pattern!r} has character(s) {bad} other than 'P' (passive) and "
            "'A' (actuated)"
        )
    return pattern


def _per_link(name: str, value: float | Sequence[float], n: int, *, positive: bool) -> tuple:
    if is_real_number(value):
        values = (float(value),) * n
    else:
        if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
            raise ModelParameterError(
                f"{name} must be a number or a sequence of {n} numbers, got {value!r}"
            )
        if not all(is_real_number(v) for v in value):
            raise ModelParameterError(f"{name} must hold numbers only, got {value!r}")
        values = tuple(float(v) for v in value)
        if len(values) != n:
            raise ModelParameterError(f"{name} has {len(values)} entries for {n} links: {value!r}")
    for i, v in enumerate(values):
        if not math.isfinite(v) or (positive and v <= 0.0):
            raise ModelParameterError(
                f"{name} of link {i + 1} must be a finite {'positive ' if positive else ''}"
                f"number, got {v!r}"
            )
    return values


@dataclass(frozen=True)
class PendulumSpec:
    """Parameters of a planar N-link pendulum; per-link values may be scalars or sequences.

    Attributes:
      pattern: joint pattern, base joint first (``"PAAAA"``).
      masses: link masses, in kg.
      lengths: link lengths (joint to joint), in m.
      inertias: rotational inertia about each link's COM, axis normal to the plane, in kg m^2.
      com_fractions: COM position along each link as a fraction of its length from its joint
        (0.5 = mid-link).
      torque_limit: effort limit of every actuated joint in N m; ``math.inf`` for none.
      joint_limit: symmetric limit of the relative joints 2..N in rad; ``math.inf`` for none.
      name: model name; defaults to ``pendulum_<pattern>``.
    """

    pattern: str
    masses: float | Sequence[float] = PAPER_MASS
    lengths: float | Sequence[float] = PAPER_LENGTH
    inertias: float | Sequence[float] = PAPER_INERTIA
    com_fractions: float | Sequence[float] = 0.5
    torque_limit: float = PAPER_TORQUE_LIMIT
    joint_limit: float = PAPER_JOINT_LIMIT
    name: str | None = None
    _resolved: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        n = len(validate_pattern(self.pattern))
        r = self._resolved
        r["masses"] = _per_link("mass", self.masses, n, positive=True)
        r["lengths"] = _per_link("length", self.lengths, n, positive=True)
        r["inertias"] = _per_link("inertia", self.inertias, n, positive=True)
        r["com_fractions"] = _per_link("com_fraction", self.com_fractions, n, positive=False)
        for i, c in enumerate(r["com_fractions"]):
            if not 0.0 <= c <= 1.0:
                raise ModelParameterError(
                    f"com_fraction of link {i + 1} must be in [0, 1], got {c}"
                )
        for label, v in (("torque_limit", self.torque_limit), ("joint_limit", self.joint_limit)):
            if not (is_real_number(v) and v > 0.0) or math.isnan(v):
                raise ModelParameterError(f"{label} must be a positive number or inf, got {v!r}")
            object.__setattr__(self, label, float(v))  # numpy scalars would not go to JSON
        if self.name is not None and not re.fullmatch(r"[A-Za-z0-9_.-]+", str(self.name)):
            # It becomes the URDF's robot name and Drake's model-instance name.
            raise ModelParameterError(
                f"name must be letters, digits, '_', '.' or '-', got {self.name!r}"
            )

    @property
    def n(self) -> int:
        return len(self.pattern)

    def link(self, key: str) -> tuple[float, ...]:
        """Per-link tuple of ``masses``, ``lengths``, ``inertias`` or ``com_fractions``."""
        return self._resolved[key]

    @property
    def model_name(self) -> str:
        return self.name or f"pendulum_{self.pattern}"


def paper_pendulum(pattern: str, torque_limit: float | None = None) -> PendulumSpec:
    """The paper's 5-link (or any-length) pendulum: 0.2 kg, 0.2 m, 0.05 kg m^2, 2 N m.

    ``torque_limit`` (N m) replaces the 2 N m, e.g. 2 (n/5)² N m gives an n-link chain the
    5-link chain's authority (``benchmarks/bench_planner.py --section invariance``)."""
    if torque_limit is None:
        return PendulumSpec(pattern=pattern)
    return PendulumSpec(pattern=pattern, torque_limit=torque_limit)


def acrobot_spec() -> PendulumSpec:
    """The Acrobot (PA) of the paper's Fig. 2, second link substantially longer than the first.

    The paper gives no numbers. We take two uniform rods of equal linear density, the second
    twice as long (0.5 m / 1.0 m, 0.5 kg / 1.0 kg, I = m L^2 / 12), with no torque limit and
    no joint limits: Sec. IV runs this experiment with the torque unconstrained, and the COM
    task there makes the actuated joint spin.
    """
    return PendulumSpec(
        pattern="PA",
        masses=(0.5, 1.0),
        lengths=(0.5, 1.0),
        inertias=(0.5 * 0.5**2 / 12.0, 1.0 * 1.0**2 / 12.0),
        torque_limit=math.inf,
        joint_limit=math.inf,
        name="acrobot",
    )


def shipped_specs() -> dict[str, PendulumSpec]:
    """The pendulum specs whose URDFs ship in ``models/pendulum/``, keyed by file stem."""
    specs = {p: paper_pendulum(p) for p in PAPER_PATTERNS}
    specs[ACROBOT] = acrobot_spec()
    return specs


def _fmt(x: float) -> str:
    return repr(float(x))


def pendulum_urdf(spec: PendulumSpec | str) -> str:
    """Generates the URDF text of a planar pendulum (see the module docstring for geometry).

    Passive joints get no transmission (hence no actuator); actuated joints carry the effort
    limit. The base joint is ``continuous`` (unlimited); relative joints are ``revolute`` with
    ``±joint_limit`` (``continuous`` if the limit is inf).
    """
    if isinstance(spec, str):
        spec = paper_pendulum(spec)
    masses, lengths = spec.link("masses"), spec.link("lengths")
    inertias, coms = spec.link("inertias"), spec.link("com_fractions")
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by tspfl_drake.robots.pendulum.pendulum_urdf; do not edit by hand. -->",
        f'<robot name="{spec.model_name}">',
        '  <material name="passive"><color rgba="0.95 0.95 0.95 1"/></material>',
        '  <material name="actuated"><color rgba="0.8 0.2 0.1 1"/></material>',
        '  <material name="link"><color rgba="0.2 0.35 0.8 1"/></material>',
    ]
    parent = "world"
    for i, kind in enumerate(spec.pattern):
        k = i + 1
        m, L, inertia, c = masses[i], lengths[i], inertias[i], coms[i]
        # Only iyy acts in the plane; ixx = iyy and a small izz keep the 3-D tensor physical
        # (triangle inequality) without affecting planar motion.
        izz = inertia * 1e-3
        joint_mat = "passive" if kind == "P" else "actuated"
        lines += [
            f'  <link name="link_{k}">',
            "    <inertial>",
            f'      <origin xyz="0 0 {_fmt(-c * L)}"/>',
            f'      <mass value="{_fmt(m)}"/>',
            f'      <inertia ixx="{_fmt(inertia)}" ixy="0" ixz="0" iyy="{_fmt(inertia)}" iyz="0"'
            f' izz="{_fmt(izz)}"/>',
            "    </inertial>",
            "    <visual>",
            f'      <origin xyz="0 0 {_fmt(-0.5 * L)}"/>',
            f'      <geometry><cylinder radius="{_fmt(0.05 * min(lengths))}" length="{_fmt(L)}"/>'
            "</geometry>",
            '      <material name="link"/>',
            "    </visual>",
            "    <visual>",
            f'      <geometry><sphere radius="{_fmt(0.09 * min(lengths))}"/></geometry>',
            f'      <material name="{joint_mat}"/>',
            "    </visual>",
            "  </link>",
        ]
        limited = i > 0 and math.isfinite(spec.joint_limit)
        jtype = "revolute" if limited else "continuous"
        origin = "0 0 0" if i == 0 else f"0 0 {_fmt(-lengths[i - 1])}"
        lines += [
            f'  <joint name="joint_{k}" type="{jtype}">',
            f'    <parent link="{parent}"/>',
            f'    <child link="link_{k}"/>',
            f'    <origin xyz="{origin}"/>',
            '    <axis xyz="0 1 0"/>',
        ]
        limit_attrs = []
        if limited:
            limit_attrs += [
                f'lower="{_fmt(-spec.joint_limit)}"',
                f'upper="{_fmt(spec.joint_limit)}"',
            ]
        if kind == "A" and math.isfinite(spec.torque_limit):
            limit_attrs.append(f'effort="{_fmt(spec.torque_limit)}"')
        if limit_attrs:
            lines.append(f"    <limit {' '.join(limit_attrs)}/>")
        lines.append("  </joint>")
        if kind == "A":
            lines += [
                '  <transmission type="SimpleTransmission">',
                f'    <joint name="joint_{k}"/>',
                f'    <actuator name="actuator_{k}"/>',
                "  </transmission>",
            ]
        parent = f"link_{k}"
    # The end effector of Fig. 2 (used by control.task_space.TipAngle).
    lines.append(f'  <frame name="tip" link="link_{spec.n}" xyz="0 0 {_fmt(-lengths[-1])}"/>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
