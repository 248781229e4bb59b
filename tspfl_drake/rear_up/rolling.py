"""The back feet roll: the sagittal template with a rolling pivot, in Drake's terms, and the
3-D robot's state seen as the template's.

The template pins the back feet's centre to the world, but LittleDog's feet are spheres (radius
r) that roll on the ground: turning the back shank by Δq0 moves the foot centre by r Δq0 along
x. That is holonomic, x = r q0, so the rolling template is the pinned chain on a slider whose
coordinate is r q0: with T the constant map from the chain's q to the slider plant's
[r q0; q], M = Tᵀ M_s T and h = Tᵀ h_s, from Drake's terms of the slider plant
(:class:`RollingTemplate`). The rolling adds about 2 r m |c| to the passive joint's inertia
(|c| the COM's distance from the pivot, 0.1-0.2 m): 10-20 % more, which is what the 3-D robot
shows: on the flat rear-up's 3-D runs the pinned template mispredicts its passive acceleration
by 15-17 %, the rolling one by 0.2-0.5 % (medians, :func:`passive_acceleration_errors`;
checked in ``tests/test_rear_up.py``; the kernel's rolling chain is held to this template in
``tests/test_rolling.py``).

The planner's kernel rolls the same way (``PlanarChainKernel.from_plant(...,
rolling_radius=...)``, ``RearUpGoal.rolling_feet``); :class:`RollingTemplate` is the reference
the tests hold it to, and :func:`simulate_rolling` replays a plan's torques on it (the
rolling counterpart of :func:`~tspfl_drake.rear_up.execution.simulate_sagittal`).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.rear_up.execution import replay_torques
from tspfl_drake.rear_up.problem import RearUpPlan
from tspfl_drake.rear_up.template import make_sagittal_plant
from tspfl_drake.robots.littledog import LITTLEDOG_MODEL_NAME
from tspfl_drake.robots.littledog_sagittal import (
    BODY_INDEX,
    SAGITTAL_CHAIN,
    sagittal_parameters,
    sagittal_urdf_path,
)

_PIVOT_JOINT = '<joint name="back_foot" type="continuous">\n    <parent link="world"/>'


def _rolling_urdf(text: str) -> str:
    """The sagittal URDF with its pivot joint on a massless slider along world x."""
    if text.count(_PIVOT_JOINT) != 1:
        raise ModelParameterError("the sagittal URDF's pivot joint is not where it was expected")
    text = text.replace(_PIVOT_JOINT, _PIVOT_JOINT.replace('"world"', '"rolling_contact"'))
    slider = (
        '  <link name="rolling_contact"/>\n'
        '  <joint name="rolling_x" type="prismatic">\n'
        '    <parent link="world"/>\n    <child link="rolling_contact"/>\n'
        '    <axis xyz="1 0 0"/>\n    <limit effort="0" lower="-10" upper="10"/>\n'
        "  </joint>\n</robot>"
    )
    return text.replace("</robot>", slider)


class RollingTemplate:
    """The sagittal template whose pivot rolls on a foot of radius ``radius`` (default: the
    3-D feet's): dynamics terms in the pinned template's coordinates (module docstring).

    ``pinned`` is the pinned template (effort limits off): its task and actuation are the
    rolling template's, since the rolling changes neither the joints nor the COM relative to
    the back foot.
    """

    def __init__(self, radius: float | None = None):
        self.radius = float(sagittal_parameters().foot_radius if radius is None else radius)
        self.pinned = make_sagittal_plant(unlimited=True)
        self.plant = MultibodyPlant(0.0)
        Parser(self.plant).AddModelsFromString(
            _rolling_urdf(sagittal_urdf_path().read_text()), "urdf"
        )
        self.plant.Finalize()
        self._context = self.plant.CreateDefaultContext()
        n = self.pinned.num_positions()
        names = [self.pinned.get_joint(j).name() for j in self.pinned.GetJointIndices()]
        names = [m for m in names if self.pinned.GetJointByName(m).num_positions() == 1]
        self.T = np.zeros((n + 1, n))
        slider = self.plant.GetJointByName("rolling_x").position_start()
        for name in names:
            jp = self.pinned.GetJointByName(name).position_start()
            self.T[self.plant.GetJointByName(name).position_start(), jp] = 1.0
        pivot = self.pinned.GetJointByName("back_foot").position_start()
        # Rolling without slip about +y: the foot centre moves by +r per radian.
        self.T[slider, pivot] = self.radius
        B_s = self.plant.MakeActuationMatrix()
        self.B = self.T.T @ B_s
        if not np.allclose(self.B, self.pinned.MakeActuationMatrix()):
            raise ModelParameterError("the rolling template's actuators differ from the pinned")

    def terms(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, h) at (q, v), M v̇ + h = B u, in the pinned template's coordinates."""
        T = self.T
        self.plant.SetPositionsAndVelocities(self._context, np.concatenate([T @ q, T @ v]))
        M = self.plant.CalcMassMatrix(self._context)
        h = self.plant.CalcBiasTerm(self._context) - self.plant.CalcGravityGeneralizedForces(
            self._context
        )
        return T.T @ M @ T, T.T @ h

    def forward_dynamics(self, q, v, u) -> np.ndarray:
        """v̇ under the actuator inputs u (N m, unclamped)."""
        M, h = self.terms(np.asarray(q, float), np.asarray(v, float))
        return np.linalg.solve(M, self.B @ np.asarray(u, float) - h)


class RollingPlant(LeafSystem):
    """The rolling template as a Drake system: continuous state [q; q̇] (the pinned template's
    coordinates), ``actuation`` in, ẋ = [q̇; v̇] from :meth:`RollingTemplate.forward_dynamics`
    (unclamped).

    .. pydrake_system::

        name: RollingPlant
        input_ports:
        - actuation
    """

    def __init__(self, template: RollingTemplate | None = None):
        super().__init__()
        self.template = template or RollingTemplate()
        self._n = self.template.pinned.num_positions()
        self._u = self.DeclareVectorInputPort("actuation", self.template.B.shape[1])
        self.DeclareContinuousState(self._n, self._n, 0)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        n = self._n
        vdot = self.template.forward_dynamics(x[:n], x[n:], self._u.Eval(context))
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([x[n:], vdot]))


def simulate_rolling(
    plan: RearUpPlan, *, samples_per_interval: int = 10, template: RollingTemplate | None = None
) -> dict:
    """Replays the plan's torques open loop on the rolling template (:class:`RollingPlant`,
    no clamp: the plan's torques are within the limits), as
    :func:`~tspfl_drake.rear_up.execution.simulate_sagittal` does on the pinned one."""
    system = RollingPlant(template)
    return replay_torques(
        system, system.get_input_port(), plan, samples_per_interval=samples_per_interval
    )


def sagittal_state_of_littledog(plant: MultibodyPlant, x: np.ndarray) -> np.ndarray:
    """The template's state [q; q̇] (10) of a 3-D LittleDog state ``x`` (the plant's positions
    then velocities), as its encoders and IMU give it: each sagittal joint the mean of its left
    and right joints (signs of :func:`~tspfl_drake.robots.littledog_poses.
    sagittal_to_littledog_joints`), the passive angle the body's pitch about world +y less the
    back leg's angles (the chain's absolute angles add up), and its rate from the body's
    angular velocity."""
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, x)
    nq = plant.num_positions()
    n = len(SAGITTAL_CHAIN)
    q, v = np.zeros(n), np.zeros(n)
    for i, entry in enumerate(SAGITTAL_CHAIN):
        joints = [plant.GetJointByName(j, inst) for j in entry.littledog_joints]
        if joints:
            q[i] = entry.sign * np.mean([x[j.position_start()] for j in joints])
            v[i] = entry.sign * np.mean([x[nq + j.velocity_start()] for j in joints])
    body = plant.GetBodyByName("body", inst)
    X = plant.EvalBodyPoseInWorld(context, body)
    w = plant.EvalBodySpatialVelocityInWorld(context, body).rotational()
    q[0] = RollPitchYaw(X.rotation()).pitch_angle() - q[1 : BODY_INDEX + 1].sum()
    v[0] = w[1] - v[1 : BODY_INDEX + 1].sum()
    return np.concatenate([q, v])


def passive_acceleration_errors(
    plant: MultibodyPlant, log, plan: RearUpPlan, *, samples: int = 8
) -> dict[str, np.ndarray]:
    """How well each template predicts the 3-D robot's passive acceleration in the rear-up.

    At ``samples`` instants of the plan (the weight shift's end + 0.02 s to the plan's end -
    0.02 s), the passive acceleration is finite-differenced (±2 log samples) from the 3-D
    state seen as the template's (:func:`sagittal_state_of_littledog`) and predicted by each
    template's forward dynamics under the torque Drake applied over the next plant step
    (``log.servo.net_actuation``, left and right summed with the joint map's signs).

    Returns ``{"rolling": ..., "pinned": ...}``: per instant, |predicted - measured| over
    max(|measured|, 1 rad/s²).
    """
    servo, names = log.servo, log.actuator_joint_names
    to_sagittal = np.zeros((len(SAGITTAL_CHAIN) - 1, len(names)))
    for i, entry in enumerate(SAGITTAL_CHAIN[1:]):
        for j in entry.littledog_joints:
            to_sagittal[i, names.index(j)] = entry.sign
    models = {"rolling": RollingTemplate(), "pinned": RollingTemplate(radius=0.0)}
    t1 = plan.weight_shift.end_time if plan.weight_shift is not None else 0.0
    errors = {name: [] for name in models}
    for tt in t1 + np.linspace(0.02, plan.duration - 0.02, samples):
        k = int(np.argmin(np.abs(log.t - tt)))
        before, now, after = (
            sagittal_state_of_littledog(plant, log.x[i]) for i in (k - 2, k, k + 2)
        )
        measured = (after[5] - before[5]) / (log.t[k + 2] - log.t[k - 2])
        i = int(np.argmin(np.abs(servo.t - log.t[k])))
        tau = to_sagittal @ servo.net_actuation[i + 1]  # the step from log.t[k]
        for name, model in models.items():
            predicted = model.forward_dynamics(now[:5], now[5:], tau)[0]
            errors[name].append(abs(predicted - measured) / max(abs(measured), 1.0))
    return {name: np.array(e) for name, e in errors.items()}
