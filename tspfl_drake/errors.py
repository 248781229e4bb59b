"""Domain exceptions of tspfl_drake.

Every bad input the toolkit can meet has its own exception type with a message that names the
bad value, so a user (or a test) can tell a malformed pattern from a singular Jacobian without
parsing strings. All of them derive from :class:`TspflError`.
"""

from __future__ import annotations


class TspflError(Exception):
    """Base class of every exception raised by tspfl_drake."""


class PatternError(TspflError, ValueError):
    """A joint pattern string (e.g. ``"PAPAA"``) is empty, too long or has a bad character."""


class ModelParameterError(TspflError, ValueError):
    """A link parameter (mass, length, inertia, ...) is non-positive, non-finite or mis-sized."""


class NotPlanarChainError(TspflError, ValueError):
    """A plant is not a planar serial chain (revolute joints about ±y, prismatic joints in the
    x-z plane, welds), which the planner's kernel and the polar task spaces need; the message
    names the joint or body."""


class ModelFileError(TspflError, ValueError):
    """A robot model file is missing, does not parse, or lacks what the request needs (an
    effort limit to plan within)."""


class NoActuatorsError(TspflError, ValueError):
    """A plant has no actuators where a controller or planner needs at least one."""


class MissingDependencyError(TspflError, ImportError):
    """An optional package the request needs (e.g. ``underactuated``) is not installed."""


class NonFiniteStateError(TspflError, ValueError):
    """A state or command contains NaN or inf."""


class StartStateError(TspflError, ValueError):
    """A planning start state of the wrong size, with NaN or inf, or outside the joint limits."""


class TvlqrDesignError(TspflError, ValueError):
    """A nominal x0(t), u0(t) that the time-varying LQR cannot be designed along: NaN or inf in
    it, or torques beyond the effort limits that cannot be moved onto them (Drake's
    FiniteHorizonLinearQuadraticRegulator would crash the process on them, see
    docs/drake_bug_tvlqr.md). Raised before Drake is called."""


class NonFiniteTorqueError(TspflError, ArithmeticError):
    """TS-PFL's terms or solution overflowed to NaN/inf (e.g. a finite but huge state, or a
    user task returning NaN): raised instead of putting a non-finite torque on a port."""


class NonFiniteTaskError(NonFiniteTorqueError):
    """The task space returned NaN or inf (y, J or J̇v) at a finite state: raised before the
    ``y`` or ``ydot`` port, or the torque solved from it, carries it (a user task's bug, or a
    point where its formula is undefined)."""


class RankLossError(TspflError, ArithmeticError):
    """J̄ lost rank (σ_min below the threshold) and the rank policy is ``"raise"``."""


class NoPathFoundError(TspflError, RuntimeError):
    """The planner exhausted its search; carries diagnostics (see ``.stats``)."""

    def __init__(self, message: str, stats: dict | None = None):
        super().__init__(message)
        self.stats = dict(stats or {})


class PlanFileError(TspflError, ValueError):
    """A plan file is missing keys, has wrong shapes, a wrong version, or is corrupt."""


class PlanModelMismatchError(TspflError, ValueError):
    """A plan is used with a plant other than the pendulum it records (e.g. another torque
    limit), which would judge or execute it against the wrong limits."""


class ScenarioError(TspflError, ValueError):
    """A scenario YAML file has an unknown key, a wrong type, or names a missing file."""


class SweepError(TspflError, ValueError):
    """A sweep cannot run or be reported: a bad sweep file (the field is named), a results
    folder of another sweep, a Dask scheduler that does not answer, workers that cannot import
    the package. Raised before any row is written."""


class BrowserNotFoundError(MissingDependencyError):
    """No Chromium-family browser to screenshot a Meshcat HTML recording (see ``recording``)."""


class RecordingError(TspflError, OSError):
    """A Meshcat recording (HTML) could not be written; no partial file is left behind."""


class OutputPathError(TspflError, OSError):
    """An output path cannot take the output: a file where a folder is needed, or a folder,
    device or other non-regular file where a file would be written (nothing is written)."""


class ScreenshotError(TspflError, RuntimeError):
    """The headless browser failed, timed out or wrote no image."""
