"""Phase 2 of the step-up, planned in the sagittal template: a rear-up that carries the front
foot up, over the step's edge and down to just above its top (Theorem 2's null space places the
foot), with nothing of the template entering the step.

It is the rear-up's problem (:class:`~tspfl_drake.rear_up.problem.RearUpProblem`: the same
start after the weight shift, pivot-force and clearance constraints, now against the ground and
the step) with another goal and another foot task. The goal is the foot hovering over the
landing point rather than resting on it: the template cannot slow its forward fall once the COM
is ahead of the back feet, so a plan to the touchdown itself would end falling faster; from
a few centimetres the robot tips onto its front feet about the back feet with its joints
held, which a stiff-backed, compliant-fronted LittleDog absorbs within its servos' limits.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.rear_up.problem import RearUpProblem
from tspfl_drake.rear_up.step_config import StepUpConfig
from tspfl_drake.rear_up.template import chain_points
from tspfl_drake.rear_up.terrain import Terrain


def step_terrain(config: StepUpConfig) -> Terrain:
    """The ground and the step in the template's frame."""
    s = config.step
    return Terrain.with_step(s.height, s.x_edge, s.depth)


def landing_x(config: StepUpConfig) -> float:
    """Where the front foot's centre is to land: ``step_goal.land_offset`` past the edge."""
    return config.step.x_edge + config.step_goal.land_offset


class StepUpProblem(RearUpProblem):
    """From the weight shift's last pose at rest until the front foot hovers over the step's
    top at the landing point (see :class:`~tspfl_drake.rear_up.step_config.StepGoal`)."""

    def __init__(
        self,
        plant: MultibodyPlant,
        config: StepUpConfig,
        q_start: np.ndarray | None = None,
    ):
        super().__init__(plant, config, q_start, terrain=step_terrain(config))
        self.target_x = landing_x(config)

    def initial_stats(self):
        return dict(best_goal_cost=np.inf, best_foot_x=-np.inf, best_hover=np.inf)

    def foot_state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """Front-foot centre (B, 2) and its velocity (B, 2), m and m/s (template frame); the
        velocity is J(q) v by a central difference along v."""
        h = 1e-6
        pt = [self.points[0]]
        p = chain_points(self.kernel, q, pt)[:, 0]
        ahead = chain_points(self.kernel, q + h * v, pt)[:, 0]
        behind = chain_points(self.kernel, q - h * v, pt)[:, 0]
        return p, (ahead - behind) / (2 * h)

    def goal_parts(self, q, v=None):
        """The rear-up's goal quantities and the foot's: ``foot_x`` (m), ``hover`` (its sphere's
        bottom above the surface under its centre, m), ``foot_vz`` (m/s, up positive)."""
        q = np.atleast_2d(q)
        v = np.zeros_like(q) if v is None else np.atleast_2d(v)
        out = super().goal_parts(q, v)
        p, pdot = self.foot_state(q, v)
        out.update(
            foot_x=p[:, 0],
            hover=p[:, 1] - self._radius - self.terrain.surface_z(p[:, 0]),
            foot_vz=pdot[:, 1],
        )
        return out

    def x_window(self) -> tuple[float, float]:
        """The foot centre's landing window in x: within ``x_tolerance`` of the landing point,
        its sphere at least ``edge_margin`` past the edge."""
        g, tr = self.config.step_goal, self.terrain
        lo = max(self.target_x - g.x_tolerance, tr.x_edge + self._radius + g.edge_margin)
        return lo, self.target_x + g.x_tolerance

    def near_goal(self, info) -> np.ndarray:
        """Children tested between nodes too (``SearchConfig.goal_substeps``): the foot over
        the landing window and at most a step's fall above the hover band (the foot crosses
        the band within one interval when it comes down fast)."""
        lo, hi = self.x_window()
        c = self.config.step_goal
        x = info["foot_x"]
        return (x >= lo - 0.02) & (x <= hi + 0.02) & (info["hover"] <= c.hover_max + 0.04)

    def goal_costs(self, g) -> np.ndarray:
        """How far from the goal, 0 at it: the foot's progress along its path (the climb to
        the cruise height while behind the edge, the way to the landing window, the descent to
        the hover band) plus, near the window, the speeds the goal caps, and elsewhere the COM
        rate beyond its cap (the forward fall is what the landing has to absorb)."""
        c, tr = self.config.step_goal, self.terrain
        lo, hi = self.x_window()
        x, hover = g["foot_x"], g["hover"]
        off_x = (np.maximum(0.0, lo - x) + np.maximum(0.0, x - hi)) / 0.03
        behind = x + self._radius < tr.x_edge + c.edge_margin
        cruise = tr.height + c.lift  # above the ground, where the foot is while behind
        climb = np.maximum(0.0, cruise - hover) / 0.05
        path = np.where(
            behind,
            off_x + climb + cruise / 0.05,
            off_x
            + (np.maximum(0.0, hover - c.hover_max) + np.maximum(0.0, c.hover_min - hover)) / 0.05,
        )
        fall = np.maximum(0.0, np.abs(g["com_rate"]) - c.goal_com_rate) / max(c.goal_com_rate, 0.1)
        near = (
            np.maximum(0.0, -g["foot_vz"] - c.max_drop_speed) / c.max_drop_speed
            + np.maximum(0.0, g["joint_speed"] - c.goal_joint_speed) / max(c.goal_joint_speed, 1)
            + fall
        )
        return path + np.where(off_x <= 1.0, near, fall)

    def assess(self, kernel, q, v):
        g = self.goal_parts(q, v)
        c = self.config.step_goal
        lo, hi = self.x_window()
        goal = (
            (g["hover"] >= c.hover_min)
            & (g["hover"] <= c.hover_max)
            & (g["foot_x"] >= lo)
            & (g["foot_x"] <= hi)
            & (-g["foot_vz"] <= c.max_drop_speed)
            & (g["joint_speed"] <= c.goal_joint_speed)
            & (np.abs(g["com_rate"]) <= c.goal_com_rate)
        )
        return goal, g

    def record(self, stats, info):
        stats["best_goal_cost"] = min(stats["best_goal_cost"], float(self.goal_costs(info).min()))
        stats["best_foot_x"] = max(stats["best_foot_x"], float(info["foot_x"].max()))
        lo, _ = self.x_window()
        past = info["foot_x"] >= lo
        if past.any():
            stats["best_hover"] = min(stats["best_hover"], float(info["hover"][past].min()))

    def failure_summary(self, stats):
        return (
            f"the front foot got to x = {stats['best_foot_x']:.3f} m (landing window from "
            f"{self.x_window()[0]:.3f} m), lowest over the top past it {stats['best_hover']:.3f}"
            f" m, best goal cost {stats['best_goal_cost']:.3f}"
        )

    def foot_target(self, q, v):
        """The foot's target along its world path (relative to the hip, body axes): while its
        sphere is behind the edge (plus ``edge_margin``) it rises straight up to ``lift``
        above the top and then heads for the landing point at that height; past the edge, to
        the middle of the hover band over the landing point."""
        c, tr = self.config.step_goal, self.terrain
        p, _ = self.foot_state(q, v)
        x, z = p[:, 0], p[:, 1]
        behind = x + self._radius < tr.x_edge + c.edge_margin
        cruise = tr.top_z + self._radius + c.lift  # foot centre height, template z
        high = z >= cruise - 0.5 * c.lift
        tx = np.where(behind & ~high, x, self.target_x)
        hover = tr.top_z + self._radius + c.hover_max
        tz = np.where(behind, cruise + 0.5 * c.lift, hover)
        return self.world_to_hip(q, np.stack([tx, tz], axis=1))


def check_step_clearance(problem: StepUpProblem, q: np.ndarray, where: str) -> None:
    """Raises :class:`ModelParameterError` if the template, at poses ``q`` (B, 5), meets the
    step (the body's outline, the front foot or shank): the step is too close or too high for
    the robot to stand (or shift its weight) in front of it."""
    m = problem.contact_margins(q, np.zeros_like(q), np.zeros((len(q), 4)))
    s = problem.config.step
    tol = problem.config.goal.foot_tolerance  # the foot stands on the ground
    for key, name in (("step_body", "body"), ("step_foot", "front foot"), ("step_shank", "shin")):
        if m[key].min() < (-tol if key == "step_foot" else 0.0):
            raise ModelParameterError(
                f"the step (height {s.height} m, x_edge {s.x_edge} m) overlaps LittleDog's "
                f"{name} {where} by {-m[key].min():.3f} m: move step.x_edge away"
            )
