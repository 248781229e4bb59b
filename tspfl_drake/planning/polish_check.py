"""Verifying a polished plan knot interval by knot interval (:func:`verify_pieces`).

Why not the replay that judges a search plan (:func:`~tspfl_drake.planning.resim.verify`, the
whole plan open loop from its start)? A polished plan ends at the upright equilibrium at rest,
which is unstable, and a collocation solution is a trajectory of the plant only up to the
collocation's discretization error (and the held-torque conversion's). Replayed open loop from
the start, that error grows with the chain's unstable modes, and on a 5-link chain the replay
is radians off the plan by the end: it would reject every polished plan for an error that any
feedback corrects. So each knot interval is replayed from its own knot state instead, and must
end close to the next knot. That bounds the *local* error of the plan, the quantity a tracking
controller has to absorb per interval; it does not show that the plan can be executed open
loop (it cannot). The open-loop replay from the start is still run and reported, for
information (``open_loop_*``). Execute a polished plan with feedback (``mode="tvlqr"`` along
the collocation, :func:`~tspfl_drake.planning.polish.polish_tvlqr`).

Each interval lasts one knot interval (about 0.1 s), far too short for the chaos that makes
the search's verification repeat at three integrator accuracies, so one accuracy (1e-12, the
strictest of :data:`~tspfl_drake.planning.resim.VERIFY_ACCURACIES`) is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tspfl_drake.planning.plan import Plan
from tspfl_drake.planning.resim import (
    VERIFY_ACCURACIES,
    in_threads,
    replay,
    resimulate,
    torques_within_limits,
)
from tspfl_drake.values import is_real_number


@dataclass
class PieceCheck:
    """:func:`verify_pieces`' verdict on a plan, interval by interval.

    Attributes:
      passed: every criterion below holds.
      max_defect: max over the knot intervals of max |q_replay − q_knot| at the interval's end
        (rad; positions), the replay starting from the interval's own knot state.
      worst_interval: the interval of that maximum.
      defect_tol: the tolerance it was held to.
      torque_within_limits, joint_limits_ok: over every interval's replay (joint limits sampled
        at ``samples_per_step`` points per held torque).
      goal_reached: resim's goal test on the replay of the last interval.
      final_com_angle_error, final_com_distance: of that replay (rad, m).
      open_loop_goal_reached, open_loop_final_com_angle_error, open_loop_max_deviation: the
        open-loop replay of the whole plan from its start (information; None if not run).
    """

    passed: bool
    max_defect: float
    worst_interval: int
    defect_tol: float
    torque_within_limits: bool
    joint_limits_ok: bool
    goal_reached: bool
    final_com_angle_error: float
    final_com_distance: float
    open_loop_goal_reached: bool | None = None
    open_loop_final_com_angle_error: float | None = None
    open_loop_max_deviation: float | None = None

    def why(self) -> str:
        """The first criterion that failed ("" if it passed)."""
        if not self.torque_within_limits:
            return "a torque exceeds the effort limits"
        if not self.joint_limits_ok:
            return "a joint leaves its limits in Drake's replay of a knot interval"
        if self.max_defect > self.defect_tol:
            return (
                f"the replay of knot interval {self.worst_interval} ends {self.max_defect:.3g} "
                f"rad from its next knot (tolerance {self.defect_tol:g})"
            )
        if not self.goal_reached:
            return (
                f"the end misses the goal (COM {self.final_com_angle_error:.3g} rad from upright, "
                f"{self.final_com_distance:.3g} m from the pivot)"
            )
        return ""

    def summary(self) -> dict:
        return dict(self.__dict__)


def verify_pieces(
    model,
    plan: Plan,
    *,
    defect_tol: float = 0.05,
    goal_angle_tol: float = 0.1,
    goal_distance_fraction: float = 0.9,
    samples_per_step: int = 2,
    open_loop: bool = True,
    workers: int | None = None,
) -> PieceCheck:
    """Judges ``plan`` knot interval by knot interval with
    :func:`~tspfl_drake.planning.resim.resimulate` (see the module docstring): each interval
    is replayed from its own knot state under the plan's held torques, must keep the torque and
    joint limits and end within ``defect_tol`` (rad, every position) of the next knot; the last
    one's end must pass resim's goal test (``goal_angle_tol`` rad, ``goal_distance_fraction``).

    The replays are independent (each has its own Simulator) and run in ``workers`` threads
    (:func:`~tspfl_drake.planning.resim.in_threads`; default one per core); the verdict and
    its numbers are those of ``workers=1``.

    Raises:
      ValueError: ``defect_tol`` is not a positive number, or ``workers`` not a positive
        integer.
    """
    if not (is_real_number(defect_tol) and defect_tol > 0):
        raise ValueError(f"defect_tol must be a positive number, got {defect_tol!r}")
    nq = model.num_positions()
    judge = dict(
        samples_per_step=samples_per_step,
        goal_angle_tol=goal_angle_tol,
        goal_distance_fraction=goal_distance_fraction,
    )
    last_k = len(plan.t) - 2
    accuracy = min(VERIFY_ACCURACIES)  # the strictest (see the module docstring)

    def run(job):
        if job == "open_loop":
            return resimulate(model, plan, accuracy=accuracy, **judge)
        if job == last_k:  # the last interval's end is judged against the goal
            rs = resimulate(model, _interval(plan, job), accuracy=accuracy, **judge)
            return rs.x[-1], rs.joint_limits_ok, rs
        _, X, joint_ok, _, _ = replay(model, _interval(plan, job), accuracy, samples_per_step)
        return X[-1], joint_ok, None

    # Independent replays, each with its own Simulator: in threads (the open-loop replay, the
    # longest, first); the verdict is that of the serial loop.
    jobs = (["open_loop"] if open_loop else []) + list(range(last_k + 1))
    done = in_threads(run, jobs, workers)
    whole = done.pop(0) if open_loop else None
    ends = np.array([x_end[:nq] for x_end, _, _ in done])
    defects = np.max(np.abs(ends - plan.x[1:, :nq]), axis=1)
    last = done[-1][2]
    worst = int(np.argmax(defects))
    check = PieceCheck(
        passed=False,
        max_defect=float(defects[worst]),
        worst_interval=worst,
        defect_tol=float(defect_tol),
        torque_within_limits=torques_within_limits(model, plan.u),
        joint_limits_ok=all(ok for _, ok, _ in done),
        goal_reached=bool(last.goal_reached),
        final_com_angle_error=float(last.final_com_angle_error),
        final_com_distance=float(last.final_com_distance),
    )
    check.passed = check.why() == ""
    if whole is not None:
        check.open_loop_goal_reached = bool(whole.goal_reached)
        check.open_loop_final_com_angle_error = float(whole.final_com_angle_error)
        check.open_loop_max_deviation = float(whole.max_state_deviation)
    return check


def _interval(plan: Plan, k: int) -> Plan:
    """Knot interval k of ``plan`` as a plan of its own, from its knot state, starting at 0 s
    (the Simulator starts at zero)."""
    t0, t1 = float(plan.t[k]), float(plan.t[k + 1])
    tol = 1e-9 * max(1.0, abs(t1))
    sel = np.flatnonzero((plan.t_u[:-1] >= t0 - tol) & (plan.t_u[:-1] < t1 - tol))
    t_u = np.r_[plan.t_u[sel], t1] - t0
    return Plan(
        pattern=plan.pattern,
        t_u=t_u,
        u=plan.u[sel],
        t=np.array([0.0, t1 - t0]),
        x=plan.x[k : k + 2],
        y=plan.y[k : k + 2],
        v=plan.v[sel],
        meta=plan.meta,
    )
