"""Rollout models: "children of these states under these task commands", as arrays.

The planner never evaluates dynamics itself; it asks a :class:`RolloutModel` for

* ``torques(q, v, V, q2dd_ref=None)``: the TS-PFL actuator inputs of every node (B) under every
  discrete task command (A), shape (B, A, nu), and σ_min of J̄ per node; ``q2dd_ref`` (B, l) is
  an optional null-space reference per node (Theorem 2, α folded in);
* ``step(q, v, u)``: the children after Δt with the torque held (Algorithm 1, lines 6-8);
* ``step_pfl(q, v, Vsel)``: the children after Δt with TS-PFL re-evaluated at every integration
  stage and the task command held (the other reading of Algorithm 1);

each returning the child states and a validity flag (joint limits at every sub-step, finite).
:class:`KernelRollout` is the fast one (numba, :mod:`tspfl_drake.dynamics`);
:class:`PlantRollout` evaluates everything through the MultibodyPlant itself and serves as the
reference in tests. Both integrate with classic RK4 in ``substeps`` equal steps per Δt; the
tests check that the two agree and compare them with Drake's Simulator.
"""

from __future__ import annotations

import numpy as np

from tspfl_drake.control.pfl import DEFAULT_SIGMA_THRESHOLD, PlantTerms, solve_tspfl
from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.dynamics import PlanarChainKernel


class RolloutModel:
    """Interface of the planner's dynamics (see the module docstring)."""

    n: int
    num_actuators: int
    effort_limits: np.ndarray
    position_lower: np.ndarray
    position_upper: np.ndarray

    def torques(self, q, v, V, q2dd_ref=None):  # pragma: no cover - interface
        raise NotImplementedError

    def step(self, q, v, u):  # pragma: no cover - interface
        raise NotImplementedError

    def step_pfl(self, q, v, Vsel):  # pragma: no cover - interface
        raise NotImplementedError


class KernelRollout(RolloutModel):
    """Fast batched rollouts of a planar chain (parameters read from the plant).

    ``task`` is the TS-PFL task of :meth:`torques` and :meth:`step_pfl`: None for the COM angle
    + distance about the pivot (p = 2), or a matrix C (p x n, p = 1 or 2) for y = C q.
    """

    def __init__(
        self,
        plant,
        *,
        dt: float,
        substeps: int,
        sigma_threshold: float = DEFAULT_SIGMA_THRESHOLD,
        task=None,
        kernel: PlanarChainKernel | None = None,
    ):
        # A caller's kernel of the same plant (e.g. one whose first joint rolls).
        if kernel is not None and (
            kernel.n != plant.num_positions() or kernel.num_actuators != plant.num_actuators()
        ):
            raise ValueError(
                f"the kernel ({kernel.n} joints, {kernel.num_actuators} actuators) is not the "
                f"plant's ({plant.num_positions()} positions, {plant.num_actuators()} actuators)"
            )
        self.kernel = kernel if kernel is not None else PlanarChainKernel.from_plant(plant)
        self.task = None if task is None else self.kernel._task_matrix(task)
        #: Task dimension p: the width of the commands V.
        self.p = 2 if self.task is None else self.task.shape[0]
        self.dt, self.substeps, self.sigma_threshold = float(dt), int(substeps), sigma_threshold
        self.n = plant.num_positions()
        self.num_actuators = plant.num_actuators()
        self.effort_limits = np.array(
            [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
        )
        self.position_lower = plant.GetPositionLowerLimits()
        self.position_upper = plant.GetPositionUpperLimits()

    def torques(self, q, v, V, q2dd_ref=None):
        if self.task is not None:
            return self.kernel.pfl_linear_task(q, v, V, self.task, self.sigma_threshold, q2dd_ref)
        return self.kernel.pfl_com_task(q, v, V, self.sigma_threshold, q2dd_ref)

    def step(self, q, v, u):
        return self.kernel.integrate(q, v, u, self.dt, self.substeps)

    def step_pfl(self, q, v, Vsel):
        if self.task is not None:
            return self.kernel.pfl_linear_task_integrate(
                q, v, Vsel, self.task, self.dt, self.substeps, self.sigma_threshold
            )
        return self.kernel.pfl_com_task_integrate(
            q, v, Vsel, self.dt, self.substeps, self.sigma_threshold
        )


class PlantRollout(RolloutModel):
    """Reference rollouts through the MultibodyPlant (slow: one context call per evaluation);
    ``task`` is any TaskSpace (default: ComAngleLength)."""

    def __init__(
        self,
        plant,
        *,
        dt: float,
        substeps: int,
        sigma_threshold: float = DEFAULT_SIGMA_THRESHOLD,
        task=None,
    ):
        self.plant = plant
        self.terms = PlantTerms(plant, task if task is not None else ComAngleLength(plant))
        self.dt, self.substeps, self.sigma_threshold = float(dt), int(substeps), sigma_threshold
        self.n = plant.num_positions()
        self.num_actuators = plant.num_actuators()
        self.effort_limits = self.terms.effort_limits
        self.position_lower = plant.GetPositionLowerLimits()
        self.position_upper = plant.GetPositionUpperLimits()
        self._B = plant.MakeActuationMatrix()

    def _solve(self, q, v, V, q2dd_ref=None):
        t = self.terms
        t.Set(np.concatenate([q, v]))
        _, J, Jdv = t.task.Eval(t.plant, t.context)
        M, h = t.Dynamics()
        return solve_tspfl(
            M,
            h,
            t.actuated,
            t.B_act,
            J,
            Jdv,
            V,
            q2dd_ref=q2dd_ref,
            sigma_threshold=self.sigma_threshold,
            effort_limits=t.effort_limits,
        )

    def torques(self, q, v, V, q2dd_ref=None):
        q, v, V = np.atleast_2d(q), np.atleast_2d(v), np.atleast_2d(V)
        tau = np.empty((len(q), len(V), self.num_actuators))
        sig = np.empty(len(q))
        for b in range(len(q)):
            ref = None if q2dd_ref is None else np.asarray(q2dd_ref[b], dtype=float)
            for a in range(len(V)):
                r = self._solve(q[b], v[b], V[a], ref)
                tau[b, a] = r.u
            sig[b] = r.sigma_min
        return tau, sig

    def _vdot(self, q, v, u):
        t = self.terms
        t.Set(np.concatenate([q, v]))
        M, h = t.Dynamics()
        u = np.clip(u, -self.effort_limits, self.effort_limits)  # as the plant does
        return np.linalg.solve(M, self._B @ u - h)

    def _rk4(self, q, v, accel):
        h = self.dt / self.substeps
        ok = True
        for _ in range(self.substeps):
            k1q, k1v = v, accel(q, v)
            k2q, k2v = v + 0.5 * h * k1v, accel(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
            k3q, k3v = v + 0.5 * h * k2v, accel(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
            k4q, k4v = v + h * k3v, accel(q + h * k3q, v + h * k3v)
            q = q + h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                return q, v, False
            ok = ok and bool(np.all(q >= self.position_lower) and np.all(q <= self.position_upper))
        return q, v, ok

    def step(self, q, v, u):
        out = [
            self._rk4(q[b], v[b], lambda qq, vv, b=b: self._vdot(qq, vv, u[b]))
            for b in range(len(q))
        ]
        return (
            np.array([o[0] for o in out]),
            np.array([o[1] for o in out]),
            np.array([o[2] for o in out]),
        )

    def step_pfl(self, q, v, Vsel):
        qs, vs, oks, ratios = [], [], [], []
        for b in range(len(q)):
            worst = [0.0]

            def accel(qq, vv, b=b, worst=worst):
                r = self._solve(qq, vv, Vsel[b])
                worst[0] = max(worst[0], r.effort_ratio)
                out = np.empty(self.n)
                out[self.terms.actuated] = r.q2dd
                out[~self.terms.actuated] = r.q1dd
                return out

            qq, vv, ok = self._rk4(q[b], v[b], accel)
            qs.append(qq), vs.append(vv), oks.append(ok), ratios.append(worst[0])
        return np.array(qs), np.array(vs), np.array(oks), np.array(ratios)
