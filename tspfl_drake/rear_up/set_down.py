"""The set-down servo: when the plan ends, the front legs reach for the surface below the feet
from where the 3-D robot actually is, and then hold.

The rear-up runs open loop on its passive degree of freedom (the body's pitch about the back
feet is gravity's and the plan's; the servos only track joints), so the 3-D robot ends the plan
pitched somewhat differently from the template and its front feet higher or lower over the
surface than planned; dropped from there with the joints held, the robot falls farther onto
its feet than the template says. This system reads the robot's state once, at ``t_start``
(joint angles and body pose and rates: what LittleDog's encoders and IMU give), predicts the
front hips' poses ``reach`` seconds later from their velocities, and solves each front leg
(analytic leg IK in its hip's frame) for the foot's sphere ``clearance`` above the surface
straight below the foot. The leg moves there from its commanded angles over ``reach`` s
(quintic smoothstep), and from then on follows the base trajectory's changes (the body shift)
offset by that correction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.rear_up.weight_shift import leg_ik
from tspfl_drake.robots.littledog import LITTLEDOG_MODEL_NAME
from tspfl_drake.robots.littledog_poses import littledog_leg_geometry
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters


@dataclass(frozen=True)
class SetDownSettings:
    """When the set-down starts (s), the surface's height (m) as a function of world x (m), how
    long the legs take to reach for it (s), and how far above it the feet are aimed (m: the
    body's motion is predicted at constant velocity, and it accelerates as it falls, so a foot
    aimed at the surface itself would arrive before its leg has slowed down)."""

    t_start: float
    surface_z: Callable[[float], float]
    reach: float = 0.05
    clearance: float = 0.0


def _smoothstep(tau: float) -> tuple[float, float]:
    """s(τ) = 10τ³ - 15τ⁴ + 6τ⁵ on [0, 1] and ds/dτ (clamped outside)."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4


class FrontFootSetDown(LeafSystem):
    """``base_desired`` (the open-loop desired state of the actuators) -> ``desired_state``,
    with the front legs' hip pitch and knee set down as the module docstring says (the back
    legs' with ``end="back"``: a motion on the front feet).

    Discrete state: whether the correction is latched, the base's front-leg angles at
    ``t_start`` and the corrected ones (per front leg, hip and knee).

    .. pydrake_system::

        name: FrontFootSetDown
        input_ports:
        - base_desired
        - state
        output_ports:
        - desired_state
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        joint_names: list[str],
        settings: SetDownSettings,
        time_step: float,
        *,
        end: str = "front",
    ):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()  # scratch: kinematics of the input state
        self._settings = settings
        self._n = len(joint_names)
        inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
        self._radius = sagittal_parameters().foot_radius
        if end not in ("front", "back"):
            raise ModelParameterError(f"end must be 'front' or 'back', got {end!r}")
        self._p_HK, self._p_KF = littledog_leg_geometry()[end]
        self._legs = []
        for leg in (f"{end}_left", f"{end}_right"):
            hip = plant.GetJointByName(f"{leg}_hip_pitch", inst)
            self._legs.append(
                dict(
                    hip_frame=hip.frame_on_parent(),
                    foot=plant.GetFrameByName(f"{leg}_foot_center", inst),
                    cols=(
                        joint_names.index(f"{leg}_hip_pitch"),
                        joint_names.index(f"{leg}_knee"),
                    ),
                )
            )
        self._base = self.DeclareVectorInputPort("base_desired", 2 * self._n)
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        # [latched, then per leg: base hip, base knee, corrected hip, corrected knee].
        self.DeclareDiscreteState(np.zeros(1 + 4 * len(self._legs)))
        self.DeclarePeriodicDiscreteUpdateEvent(time_step, 0.0, self._update)
        self.DeclareVectorOutputPort("desired_state", BasicVector(2 * self._n), self._calc)

    def _predicted_hip(self, leg, horizon: float) -> RigidTransform:
        """The hip frame's pose ``horizon`` s ahead at its current spatial velocity."""
        X = leg["hip_frame"].CalcPoseInWorld(self._context)
        V = leg["hip_frame"].CalcSpatialVelocityInWorld(self._context)
        w = V.rotational() * horizon
        angle = float(np.linalg.norm(w))
        R = X.rotation()
        if angle > 1e-12:
            R = RotationMatrix(AngleAxis(angle, w / angle)).multiply(R)
        return RigidTransform(R, X.translation() + V.translational() * horizon)

    def _update(self, context, discrete_state):
        s = self._settings
        d = discrete_state.get_mutable_vector().get_mutable_value()
        if context.get_time() < s.t_start or d[0] == 1.0:
            return
        x = self._state.Eval(context)
        base = self._base.Eval(context)
        self._plant.SetPositionsAndVelocities(self._context, x)
        d[0] = 1.0
        for i, leg in enumerate(self._legs):
            hc, kc = leg["cols"]
            d[1 + 4 * i : 3 + 4 * i] = base[hc], base[kc]
            d[3 + 4 * i : 5 + 4 * i] = base[hc], base[kc]  # kept if the surface is out of reach
            X_WH = self._predicted_hip(leg, s.reach)
            p_WF = leg["foot"].CalcPoseInWorld(self._context).translation()
            z = s.surface_z(p_WF[0]) + self._radius + s.clearance
            target = np.array([p_WF[0], p_WF[1], z])
            p_HF = X_WH.inverse().multiply(target)[[0, 2]]
            hip, knee = leg_ik(p_HF[None], self._p_HK, self._p_KF, base[kc])
            if np.isfinite(hip[0]) and np.isfinite(knee[0]):
                d[3 + 4 * i : 5 + 4 * i] = hip[0], knee[0]

    def _calc(self, context, output):
        out = np.array(self._base.Eval(context))
        d = context.get_discrete_state_vector().get_value()
        if d[0] == 1.0:
            s = self._settings
            sigma, dsigma = _smoothstep((context.get_time() - s.t_start) / s.reach)
            for i, leg in enumerate(self._legs):
                b0, c = d[1 + 4 * i : 3 + 4 * i], d[3 + 4 * i : 5 + 4 * i]
                for j, col in enumerate(leg["cols"]):
                    out[col] += sigma * (c[j] - b0[j])
                    out[self._n + col] += dsigma / s.reach * (c[j] - b0[j])
        output.SetFromVector(out)
