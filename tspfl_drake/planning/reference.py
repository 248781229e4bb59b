"""A plan as a reference to track: its dense re-simulation in Drake (open loop, or stabilized by
the plan's own gains where the open-loop replay leaves a chaotic plan's knots), with the task
output, joint and state trajectories that the trackers and the time-varying LQR follow."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.planning.plan import Plan
from tspfl_drake.planning.resim import plan_gains, resimulate

#: The largest distance (rad, at the knots) of the open-loop replay from the plan for which
#: :func:`plan_reference` keeps it; beyond, the stabilized replay follows the plan's knots.
#: The saved PAPAP plan's open-loop replay at 1e-12 stays within 0.009 rad; the 12-16 s PAPAP
#: plans leave theirs by radians.
REFERENCE_DEVIATION_MAX = 0.01


@dataclass
class PlanReference:
    """A plan sampled densely by Drake's re-simulation (the reference to track).

    Attributes:
      t: sample times (s), ``samples_per_step`` per plan interval.
      x: states [q, v] at ``t``.
      y, ydot: the plan's task output (COM angle + length, or the linear task y = C q its
        search commanded) and its rate at ``t``.
      plan: the plan itself (its ``u`` is the feedforward).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    ydot: np.ndarray
    plan: Plan

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def y_trajectory(self) -> PiecewisePolynomial:
        """y_d(t): cubic Hermite through the exact y and ẏ samples (ÿ_d piecewise linear)."""
        return PiecewisePolynomial.CubicHermite(self.t, self.y.T, self.ydot.T)

    def joint_trajectory(self, indices) -> PiecewisePolynomial:
        """q_d(t) of the given position indices: cubic Hermite through q and q̇."""
        n = self.x.shape[1] // 2
        idx = np.asarray(indices, dtype=int)
        return PiecewisePolynomial.CubicHermite(self.t, self.x[:, idx].T, self.x[:, n + idx].T)

    def state_trajectory(self, model, until: float | None = None) -> PiecewisePolynomial:
        """x(t) up to ``until`` (default: the end): cubic Hermite through the sampled states,
        with ``model``'s own time derivatives under the plan's torques at every sample."""
        stop = self.t[-1] if until is None else until
        sel = self.t <= stop + 1e-9
        u = self.u_trajectory()
        ctx = model.CreateDefaultContext()
        xdot = []
        for t, x in zip(self.t[sel], self.x[sel]):
            model.SetPositionsAndVelocities(ctx, x)
            model.get_actuation_input_port().FixValue(ctx, u.value(t).ravel())
            xdot.append(model.EvalTimeDerivatives(ctx).CopyToVector())
        return PiecewisePolynomial.CubicHermite(self.t[sel], self.x[sel].T, np.array(xdot).T)

    def u_trajectory(self) -> PiecewisePolynomial:
        """The plan's torques, held on [t_u[i], t_u[i+1]) (zero-order hold)."""
        u = self.plan.u
        return PiecewisePolynomial.ZeroOrderHold(self.plan.t_u, np.vstack([u, u[-1:]]).T)


def plan_reference(plant, plan: Plan, *, samples_per_step: int = 10) -> PlanReference:
    """Samples ``plan`` by re-simulating it in Drake (:func:`resimulate`, accuracy 1e-12): open
    loop, or, if that replay leaves the plan's knots by more than
    :data:`REFERENCE_DEVIATION_MAX` (a chaotic plan) and the plan can carry gains, stabilized by
    them (:func:`plan_gains`; the corrections are at most CORRECTION_MAX of the effort limit
    for a verified plan, so ``plan.u`` stays the feedforward). ``y`` is the plan's task
    (:meth:`Plan.task_matrix`, else ComAngleLength, its angle unwrapped along the samples)."""
    rs = resimulate(plant, plan, samples_per_step=samples_per_step)
    if rs.max_state_deviation > REFERENCE_DEVIATION_MAX:  # open loop it leaves the plan
        gains = plan_gains(plant, plan)[0]
        if gains is not None:
            rs = resimulate(plant, plan, samples_per_step=samples_per_step, gains=gains)
    n = plant.num_positions()
    C = plan.task_matrix()
    if C is not None:  # a linear task y = C q: ẏ = C v
        return PlanReference(t=rs.t, x=rs.x, y=rs.x[:, :n] @ C.T, ydot=rs.x[:, n:] @ C.T, plan=plan)
    task, ctx = ComAngleLength(plant), plant.CreateDefaultContext()
    ys, yds = [], []
    for x in rs.x:
        plant.SetPositionsAndVelocities(ctx, x)
        y, J, _ = task.Eval(plant, ctx)
        ys.append(y)
        yds.append(J @ x[n:])
    ys = np.array(ys)
    # Continuous in time: the task's angle can jump by 2π where the chain folds far
    # (control.task_space), and a spline through a jump would command a huge acceleration.
    ys[:, 0] = np.unwrap(ys[:, 0])
    return PlanReference(t=rs.t, x=rs.x, y=ys, ydot=np.array(yds), plan=plan)
