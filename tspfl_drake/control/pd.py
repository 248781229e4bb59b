"""Task-space PD: v = ÿd + Kd (ẏd − ẏ) + Kp (yd − y) (the paper, after Theorem 1).

The systems here are templated over the scalar type (``TaskSpacePD_[T]`` etc.; the plain names
are the double instantiations), for double, AutoDiffXd and Expression: their laws are affine
in the inputs. Wrapping an angle error is e − 2π ⌊(e + π) / 2π⌋ outside double: the floor is a
constant under AutoDiffXd (the error's derivatives pass unchanged) and Drake's symbolic floor
under Expression. Drake evaluates the Expression instantiations when a diagram holding them is
built, to find which inputs feed through, so they must evaluate for any symbolic input.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from pydrake.math import floor
from pydrake.symbolic import Expression
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from tspfl_drake.control.scalars import default_instantiation
from tspfl_drake.robots.actuation import actuated_velocity_mask

#: This module, for TemplateSystem.define: without it pydrake looks the module up through
#: inspect.stack(), which took most of the package's import time.
_MODULE = sys.modules[__name__]

_TWO_PI = 2.0 * math.pi


def _gain(k, p: int, name: str) -> np.ndarray:
    K = np.asarray(k, dtype=float)
    if K.ndim == 0:
        K = np.full(p, float(K))
    if K.ndim == 1:
        if K.shape != (p,):
            raise ValueError(f"{name} has {K.shape[0]} entries for a task of dimension {p}")
        K = np.diag(K)
    if K.shape != (p, p) or not np.all(np.isfinite(K)):
        raise ValueError(f"{name} must be a scalar, ({p},) or ({p},{p}) finite array, got {k!r}")
    if np.any(np.linalg.eigvalsh(0.5 * (K + K.T)) < 0.0):
        raise ValueError(f"{name} must be positive semi-definite, got {k!r}")
    return K


def _symbolic_safe(calc):
    """``calc`` under ``np.errstate(invalid="ignore")`` for the Expression instantiation: Drake
    evaluates it with symbolic inputs when a diagram is built (to find the direct
    feedthroughs), and numpy's object-array loops would report floating-point flags left set by
    that evaluation as spurious warnings."""

    def wrapped(self, context, output):
        with np.errstate(invalid="ignore"):
            calc(self, context, output)

    return wrapped


def _wrapped(e):
    """An angle error (AutoDiffXd or Expression) wrapped to [-π, π)."""
    return e - _TWO_PI * floor((e + math.pi) / _TWO_PI)


@TemplateSystem.define("TaskSpacePD_", scope=_MODULE)
def TaskSpacePD_(T):
    class Impl(LeafSystem_[T]):
        """Task-space PD with acceleration feedforward.

        The ``desired`` input stacks [y_d; ẏ_d; ÿ_d] (3p), which is exactly the output of
        ``TrajectorySource(PiecewisePolynomial, output_derivative_order=2)``. With ÿ = v
        (Theorem 1) the error e = y_d − y obeys ë + Kd ė + Kp e = 0, converging for Kp, Kd > 0
        provided the internal (zero) dynamics stay bounded.

        .. pydrake_system::

            name: TaskSpacePD
            input_ports:
            - y
            - ydot
            - desired
            output_ports:
            - v_desired

        Args:
          p: task dimension.
          kp, kd: gains (scalar, diagonal (p,) or full (p, p)), in 1/s² and 1/s.
          wrap_angles: indices of outputs that are angles: their error is wrapped to [-π, π) so
            a target given modulo 2π is approached the short way.
        """

        def _construct(self, p: int, *, kp, kd, wrap_angles=(), converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            if isinstance(p, bool) or int(p) != p or p < 1:
                raise ValueError(f"the task dimension p must be a positive integer, got {p!r}")
            self._p = int(p)
            self._Kp = _gain(kp, self._p, "kp")
            self._Kd = _gain(kd, self._p, "kd")
            self._wrap = np.array(sorted(wrap_angles), dtype=int)
            self._y = self.DeclareVectorInputPort("y", self._p)
            self._ydot = self.DeclareVectorInputPort("ydot", self._p)
            self._desired = self.DeclareVectorInputPort("desired", 3 * self._p)
            self.DeclareVectorOutputPort("v_desired", self._p, self._calc_v)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._p,
                kp=other._Kp,
                kd=other._Kd,
                wrap_angles=other._wrap.tolist(),
                converter=converter,
            )

        def _calc_v(self, context, output):
            p = self._p
            d = self._desired.Eval(context)
            e = d[:p] - self._y.Eval(context)
            if T is float:
                if len(self._wrap):
                    e[self._wrap] = (e[self._wrap] + np.pi) % (2 * np.pi) - np.pi
            else:
                for i in self._wrap:
                    e[i] = _wrapped(e[i])
            edot = d[p : 2 * p] - self._ydot.Eval(context)
            output.SetFromVector(d[2 * p :] + self._Kd @ edot + self._Kp @ e)

    if T is Expression:
        Impl._calc_v = _symbolic_safe(Impl._calc_v)
    return Impl


TaskSpacePD = default_instantiation(TaskSpacePD_)


@TemplateSystem.define("PosturePD_", scope=_MODULE)
def PosturePD_(T):
    class Impl(LeafSystem_[T]):
        """Secondary task of Theorem 2: q̈2_ref = Kp (q2* − q2) − Kd q̇2 on the actuated joints.

        Connect ``q2dd_ref`` to TaskSpacePFL's ``q2dd_ref`` input: the term acts only in the
        null space of J̄, so the task ÿ = v is unchanged while the remaining (internal) motion
        is pulled toward the posture q2* instead of drifting (the minimum-norm solution has no
        such pull).

        .. pydrake_system::

            name: PosturePD
            input_ports:
            - state
            output_ports:
            - q2dd_ref

        Args:
          plant: the plant (its actuation matrix selects the actuated coordinates).
          q2_nominal: the posture q2*, in rad (actuated coordinates in velocity order).
          kp, kd: scalar gains, in 1/s² and 1/s.
        """

        def _construct(self, plant, q2_nominal, *, kp: float, kd: float, converter=None):
            idx = np.flatnonzero(actuated_velocity_mask(plant))
            sizes = (plant.num_positions(), plant.num_multibody_states())
            Impl._setup(self, idx, sizes, q2_nominal, kp, kd, converter=converter)

        def _setup(self, idx, sizes, q2_nominal, kp, kd, converter):
            LeafSystem_[T].__init__(self, converter=converter)
            self._idx, self._sizes = idx, sizes
            self._nq = sizes[0]
            self._q2 = np.asarray(q2_nominal, dtype=float).reshape(len(idx))
            self._kp, self._kd = float(kp), float(kd)
            self._state = self.DeclareVectorInputPort("state", sizes[1])
            self.DeclareVectorOutputPort("q2dd_ref", len(idx), self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._setup(
                self, other._idx, other._sizes, other._q2, other._kp, other._kd, converter=converter
            )

        def _calc(self, context, output):
            x = self._state.Eval(context)
            q2 = x[: self._nq][self._idx]
            v2 = x[self._nq :][self._idx]
            output.SetFromVector(self._kp * (self._q2 - q2) - self._kd * v2)

    if T is Expression:
        Impl._calc = _symbolic_safe(Impl._calc)
    return Impl


PosturePD = default_instantiation(PosturePD_)


@TemplateSystem.define("PostureTrackingPD_", scope=_MODULE)
def PostureTrackingPD_(T):
    class Impl(LeafSystem_[T]):
        """Secondary task of Theorem 2 along a trajectory:
        q̈2_ref = q̈2d + Kd (q̇2d − q̇2) + Kp (q2d − q2).

        With the plan's own actuated-joint trajectory as q2d(t), TS-PFL tracks the plan's task
        output y_d(t) exactly (the primary task) and, in J̄'s null space, also the plan's
        internal motion, which the minimum-norm solution would otherwise replace by a different
        one (with different, often saturating, torques).

        .. pydrake_system::

            name: PostureTrackingPD
            input_ports:
            - state
            - desired
            output_ports:
            - q2dd_ref

        The ``desired`` input stacks [q2d; q̇2d; q̈2d] (3 × actuated joints), the output of
        ``TrajectorySource(PiecewisePolynomial, output_derivative_order=2)``.
        """

        def _construct(self, plant, *, kp: float, kd: float, converter=None):
            idx = np.flatnonzero(actuated_velocity_mask(plant))
            sizes = (plant.num_positions(), plant.num_multibody_states())
            Impl._setup(self, idx, sizes, kp, kd, converter=converter)

        def _setup(self, idx, sizes, kp, kd, converter):
            LeafSystem_[T].__init__(self, converter=converter)
            self._idx, self._sizes = idx, sizes
            self._nq = sizes[0]
            self._kp, self._kd = float(kp), float(kd)
            na = len(idx)
            self._state = self.DeclareVectorInputPort("state", sizes[1])
            self._desired = self.DeclareVectorInputPort("desired", 3 * na)
            self.DeclareVectorOutputPort("q2dd_ref", na, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._setup(self, other._idx, other._sizes, other._kp, other._kd, converter=converter)

        def _calc(self, context, output):
            x = self._state.Eval(context)
            d = self._desired.Eval(context)
            na = len(self._idx)
            q2 = x[: self._nq][self._idx]
            v2 = x[self._nq :][self._idx]
            output.SetFromVector(
                d[2 * na :] + self._kd * (d[na : 2 * na] - v2) + self._kp * (d[:na] - q2)
            )

    if T is Expression:
        Impl._calc = _symbolic_safe(Impl._calc)
    return Impl


PostureTrackingPD = default_instantiation(PostureTrackingPD_)
