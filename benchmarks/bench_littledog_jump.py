"""How much flight LittleDog's servos allow: a vertical jump on the 3-D robot (prints figures;
asserts nothing).

The rocking bound (``rear_up.run_bound``) keeps a pair of feet on the ground because its template
has no floating base. Whether a flight phase is within the servos' torque at all is a question
about the robot, not the template, and this measures it at the effort limits this project
assumes (``robots.littledog.LITTLEDOG_EFFORT_LIMITS``: estimates, since the URDF carries no
torque data). LittleDog stands crouched (knee bend ``crouch`` rad, the nominal stance's feet
under the hips); then every joint is driven towards the stance of knee bend ``extend`` by a
stiff PD clipped at the limits for ``drive`` s, then back to the crouch. Reported: when the feet
leave the ground, the first flight (all four foot spheres more than 0.5 mm up) and all flights
with the bounces, the body's rise, and the fastest joint rate while a foot still touches the
ground, since the URDF gives no velocity limits and real servos have them.

The table goes to ``bench_littledog/jump`` in ``docs/results.md``.

Run: ``python benchmarks/bench_littledog_jump.py [--cases 1.2:0.4:0.15,1.2:0.9:0.05]``
(crouch:extend:drive).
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
#: Settle in the crouch, then the drive; the run ends ``T_END`` s after the start.
T_SETTLE, T_END = 0.5, 1.5
#: A foot counts as off the ground above this clearance (m).
AIRBORNE = 5e-4


class JumpServo(LeafSystem):
    """State -> actuation: PD to the crouch, to the extended stance during the drive, then to the
    crouch again, clipped to the effort limits."""

    def __init__(self, plant, crouch: float, extend: float, drive: float):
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

        self._crouch, self._extend, self._drive = pose(crouch), pose(extend), drive
        n = plant.num_positions() + plant.num_velocities()
        self.DeclareVectorInputPort("x", n)
        self.DeclareVectorOutputPort("u", len(acts), self._calc)

    def _calc(self, context, out):
        x = self.get_input_port().Eval(context)
        t = context.get_time()
        driving = T_SETTLE <= t < T_SETTLE + self._drive
        target, kp = (self._extend, 200.0) if driving else (self._crouch, 20.0)
        u = kp * (target - x[self._q]) - 0.5 * x[self._v]
        out.SetFromVector(np.clip(u, -self._limit, self._limit))


def jump(crouch: float, extend: float, drive: float) -> dict:
    parts = make_littledog_plant(5e-4)
    builder, plant = parts.builder, parts.plant
    servo = builder.AddSystem(JumpServo(plant, crouch, extend, drive))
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
    rates = np.abs(X[:, servo.rate_rows])  # the actuated joints' rates
    up = clearance > AIRBORNE
    if not up.any():
        return dict(lift_off_ms=None, first_flight_s=0.0, flights_s=0.0, rise_cm=0.0,
                    max_contact_rate=float(rates[t >= T_SETTLE].max()))  # fmt: skip
    first = int(np.argmax(up))
    down = np.flatnonzero(~up[first:])
    last = first + (int(down[0]) if down.size else len(up) - first)
    in_contact = (t >= T_SETTLE) & (np.arange(len(t)) < first)
    return dict(
        lift_off_ms=float(1000 * (t[first] - T_SETTLE)),
        first_flight_s=float(t[last - 1] - t[first] + 1e-3),
        flights_s=float(np.count_nonzero(up) * 1e-3),
        rise_cm=float(100 * (height.max() - stand)),
        max_contact_rate=float(rates[in_contact].max()),
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--cases",
        default="1.2:0.4:0.15,1.2:0.9:0.05,1.2:1.1:0.03",
        help="comma-separated crouch:extend:drive (knee bends in rad, drive in s)",
    )
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    rows = []
    for case in args.cases.split(","):
        crouch, extend, drive = (float(v) for v in case.split(":"))
        r = jump(crouch, extend, drive)
        print(case, r, flush=True)
        lift_off = "-" if r["lift_off_ms"] is None else f"{r['lift_off_ms']:.0f}"
        rows.append(
            [
                f"{crouch}",
                f"{extend}",
                f"{1000 * drive:.0f}",
                lift_off,
                f"{r['first_flight_s']:.3f}",
                f"{r['flights_s']:.3f}",
                f"{r['rise_cm']:.1f}",
                f"{r['max_contact_rate']:.0f}",
            ]
        )
    body = (
        "A vertical jump on the 3-D LittleDog (discrete plant, contact): crouched at knee bend "
        "`crouch`, every joint driven towards the stance of knee bend `extend` by a PD clipped "
        "to the effort limits this project assumes (hip roll 2 N m, hip pitch and knee 3 N m; "
        "estimates, the URDF has no torque data) for `drive` ms, then back to the crouch. Off "
        "the ground: all four foot spheres more than 0.5 mm up; the first flight, and all "
        "flights with the bounces after it. The URDF has no velocity limits: the fastest joint "
        "rate while a foot still touches the ground is what a real servo would have to reach.\n\n"
        + results.table(
            [
                "crouch, rad",
                "extend, rad",
                "drive, ms",
                "lift-off after the drive starts, ms",
                "first flight, s",
                "all flights, s",
                "body rise, cm",
                "fastest joint in contact, rad/s",
            ],
            rows,
        )
    )
    print(body)
    results.write_section(page, SECTION, "LittleDog's servos and a flight phase: a jump", body)


if __name__ == "__main__":
    main()
