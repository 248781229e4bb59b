"""How much flight LittleDog's servos allow: a vertical jump on the 3-D robot (prints figures;
asserts nothing).

The rocking bound (``rear_up.run_bound``) keeps a pair of feet on the ground because its template
has no floating base. Whether a flight phase is within the servos' torque at all is a question
about the robot, not the template, and this measures it: LittleDog stands crouched (knee bend
``crouch`` rad, the nominal stance's feet under the hips), then every joint is driven towards
the stance of knee bend ``extend`` with a stiff PD saturated at the URDF's effort limits for
``push`` s, then back to the crouch. Reported: how long all four feet are off the ground (foot
spheres more than 0.5 mm up), the lowest foot's highest clearance, the body's rise, and the
fastest joint rate, since the URDF gives no velocity limits and real servos have them.

The table goes to ``bench_littledog/jump`` in ``docs/results.md``.

Run: ``python benchmarks/bench_littledog_jump.py [--cases 1.2:0.4:0.15,1.2:0.9:0.05]``.
"""

from __future__ import annotations

import argparse

import numpy as np
import results
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import VectorLogSink

from tspfl_drake.robots.littledog import LEGS, LITTLEDOG_MODEL_NAME, make_littledog_plant
from tspfl_drake.robots.littledog_poses import (
    littledog_standing_joint_angles,
    set_littledog_standing_pose,
)
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters

SECTION = "bench_littledog/jump"
#: Settle in the crouch, then push; the run ends ``T_END`` s after the start.
T_SETTLE, T_END = 0.5, 1.5
#: A foot counts as off the ground above this clearance (m).
AIRBORNE = 5e-4


class JumpServo(LeafSystem):
    """State -> actuation: PD to the crouch, to the extended stance during the push, then to the
    crouch again, clipped to the effort limits."""

    def __init__(self, plant, crouch: float, extend: float, push: float):
        super().__init__()
        acts = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices()]
        self._q = [a.joint().position_start() for a in acts]
        self._v = [plant.num_positions() + a.joint().velocity_start() for a in acts]
        #: The actuated joints' rates in the plant's state vector.
        self.rate_rows = list(self._v)
        self._limit = np.array([a.effort_limit() for a in acts])

        def pose(bend):
            angles = littledog_standing_joint_angles(bend)
            return np.array([angles[a.joint().name()] for a in acts])

        self._crouch, self._extend, self._push = pose(crouch), pose(extend), push
        n = plant.num_positions() + plant.num_velocities()
        self.DeclareVectorInputPort("x", n)
        self.DeclareVectorOutputPort("u", len(acts), self._calc)

    def _calc(self, context, out):
        x = self.get_input_port().Eval(context)
        t = context.get_time()
        pushing = T_SETTLE <= t < T_SETTLE + self._push
        target, kp = (self._extend, 200.0) if pushing else (self._crouch, 20.0)
        u = kp * (target - x[self._q]) - 0.5 * x[self._v]
        out.SetFromVector(np.clip(u, -self._limit, self._limit))


def jump(crouch: float, extend: float, push: float) -> dict:
    parts = make_littledog_plant(5e-4)
    builder, plant = parts.builder, parts.plant
    servo = builder.AddSystem(JumpServo(plant, crouch, extend, push))
    builder.Connect(plant.get_state_output_port(), servo.get_input_port())
    builder.Connect(servo.get_output_port(), plant.get_actuation_input_port())
    n = plant.num_positions() + plant.num_velocities()
    log = builder.AddSystem(VectorLogSink(n, 1e-3))
    builder.Connect(plant.get_state_output_port(), log.get_input_port())
    sim = Simulator(builder.Build())
    set_littledog_standing_pose(
        plant, plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), knee_bend=crouch
    )
    sim.AdvanceTo(T_END)
    data = log.FindLog(sim.get_context())
    t, X = data.sample_times(), data.data().T
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    feet = [plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS]
    body = plant.GetBodyByName("body", inst)
    ctx = plant.CreateDefaultContext()
    radius = sagittal_parameters().foot_radius
    clearance, height = [], []
    for x in X:
        plant.SetPositions(ctx, x[: plant.num_positions()])
        clearance.append(min(f.CalcPoseInWorld(ctx).translation()[2] for f in feet) - radius)
        height.append(body.EvalPoseInWorld(ctx).translation()[2])
    clearance, height = np.array(clearance), np.array(height)
    stand = height[np.searchsorted(t, T_SETTLE) - 1]
    rates = X[:, servo.rate_rows]  # the actuated joints' rates
    push_rows = (t >= T_SETTLE) & (t <= T_SETTLE + push)
    return dict(
        airborne_s=float(np.count_nonzero(clearance > AIRBORNE) * 1e-3),
        clearance_mm=float(1000 * clearance.max()),
        rise_cm=float(100 * (height.max() - stand)),
        max_rate=float(np.abs(rates[push_rows]).max()),
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--cases",
        default="1.2:0.4:0.15,1.2:0.9:0.05,1.2:1.1:0.03",
        help="comma-separated crouch:extend:push (knee bends in rad, push in s)",
    )
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows = []
    for case in args.cases.split(","):
        crouch, extend, push = (float(v) for v in case.split(":"))
        r = jump(crouch, extend, push)
        print(case, r, flush=True)
        rows.append(
            [
                f"{crouch}",
                f"{extend}",
                f"{1000 * push:.0f}",
                f"{r['airborne_s']:.3f}",
                f"{r['clearance_mm']:.1f}",
                f"{r['rise_cm']:.1f}",
                f"{r['max_rate']:.1f}",
            ]
        )
    body = (
        "A vertical jump on the 3-D LittleDog (discrete plant, contact): crouched at knee bend "
        "`crouch`, every joint driven towards the stance of knee bend `extend` by a PD clipped "
        "to the URDF's effort limits (hip roll 2 N m, hip pitch and knee 3 N m) for `push` ms, "
        "then back. Off the ground: all four foot spheres more than 0.5 mm up. The URDF has no "
        "velocity limits, so nothing here slows a joint but its inertia and damping; the fastest "
        "joint rate during the push is what a real servo would have to reach.\n\n"
        + results.table(
            [
                "crouch, rad",
                "extend, rad",
                "push, ms",
                "all feet off the ground, s (bounces included)",
                "lowest foot's top clearance, mm",
                "body rise, cm",
                "fastest joint during the push, rad/s",
            ],
            rows,
        )
    )
    print(body)
    results.write_section(page, SECTION, "LittleDog's servos and a flight phase: a jump", body)


if __name__ == "__main__":
    main()
