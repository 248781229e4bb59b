"""The paper's Fig. 2: task-space PFL on the Acrobot (PA), without planning.

Tip-angle task (angle from the base pivot to the end effector, 0 hanging down), torque
unconstrained, ``--duration`` s, for θ_d(t) = 1 and θ_d(t) = 1 + 0.5 sin(4t); then the COM-angle
task for ``--com-duration`` s, which the paper reports makes the actuated joint spin with
excessive torques. Writes ``acrobot_tracking.png`` (desired and actual tip angle),
``acrobot_snapshots.png`` (the sinusoid run, Fig. 2 bottom) and ``summary.json`` (tracking
RMS over the last half, largest torque, the actuated joint's travel) to ``--out``.

    python examples/acrobot_tracking.py --out out/acrobot [--duration 10]
    python examples/acrobot_tracking.py --out /tmp/acrobot --duration 1 --com-duration 0.5

With θ_d = 1 the first link oscillates, as in the paper's Fig. 2; with the sinusoid the links
spin while the tip angle is still tracked, so the sine run's integrator takes many small steps
and is the slow one. The COM-angle task spins the actuated joint up with huge torques: the
paper's "excessive torques and the actuated joint spins". The task itself is lost there: the
COM angle leaves its target within a second and winds away (summary.json's ``rms_last_half``
is tens of radians), which is the paper's point about this output.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control.task_space import ComAngle, TipAngle
from tspfl_drake.execution.figures import snapshot_strip
from tspfl_drake.execution.task_tracking import build_task_tracking
from tspfl_drake.files import save_figure, write_json
from tspfl_drake.robots import acrobot_spec

#: PD gains: ωn = 5 rad/s, critically damped (e(t) decays like e^{-5t}: < 1e-10 after 5 s).
KP, KD = 25.0, 10.0


def desired_trajectory(kind: str, duration: float) -> PiecewisePolynomial:
    """θ_d(t) as a cubic spline sampled finely enough for ẏ_d, ÿ_d to be accurate."""
    t = np.linspace(0.0, duration, int(200 * duration) + 1)
    if kind == "constant":
        y = np.ones_like(t)
    elif kind == "sine":
        y = 1.0 + 0.5 * np.sin(4.0 * t)
    else:
        raise ValueError(f"trajectory must be 'constant' or 'sine', got {kind!r}")
    if kind == "sine":  # exact derivatives at the ends avoid spline end effects
        return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            t, y.reshape(1, -1), np.array([[2.0]]), np.array([[2.0 * np.cos(4 * duration)]])
        )
    return PiecewisePolynomial.FirstOrderHold(t, y.reshape(1, -1))


def simulate(
    task: str = "tip",
    trajectory: str = "sine",
    duration: float = 10.0,
    meshcat=None,
    x0=None,
    spec=None,
) -> dict:
    """Runs one experiment; returns times, desired and actual y, torques and states."""
    make = {"tip": TipAngle, "com": lambda p: ComAngle(p, zero="down")}[task]
    yd = desired_trajectory(trajectory, duration)
    sys = build_task_tracking(
        spec=spec or acrobot_spec(),
        task_factory=make,
        y_desired=yd,
        kp=KP,
        kd=KD,
        meshcat=meshcat,
    )
    sim = Simulator(sys.diagram)
    ctx = sim.get_mutable_context()
    plant_ctx = sys.plant.GetMyMutableContextFromRoot(ctx)
    # Start hanging at rest, slightly off straight so that the COM angle is well defined.
    sys.plant.SetPositionsAndVelocities(plant_ctx, x0 if x0 is not None else [0.1, 0.1, 0, 0])
    sim.get_mutable_integrator().set_target_accuracy(1e-6)
    if meshcat is not None:
        sys.visualizer.StartRecording()
    sim.AdvanceTo(duration)
    if meshcat is not None:
        sys.visualizer.StopRecording()
        sys.visualizer.PublishRecording()
    ylog = sys.y_log.FindLog(ctx)
    t = ylog.sample_times()
    y = ylog.data()[0]
    y_des = np.array([yd.value(ti)[0, 0] for ti in t])
    return dict(
        t=t,
        y=y,
        y_des=y_des,
        u=sys.actuation_log.FindLog(ctx).data()[0],
        x=sys.state_log.FindLog(ctx).data().T,
        plant=sys.plant,
    )


def rms_last(result: dict, seconds: float) -> float:
    mask = result["t"] >= result["t"][-1] - seconds
    return float(np.sqrt(np.mean((result["y"][mask] - result["y_des"][mask]) ** 2)))


def figure(results: dict, out: Path) -> list[Path]:
    """The tip-angle plots and the sinusoid run's snapshot strip; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(len(results), 1, figsize=(7, 2.4 * len(results)), squeeze=False)
    for ax, (name, r) in zip(axes[:, 0], results.items()):
        ax.plot(r["t"], r["y_des"], "b-", label="desired")
        ax.plot(r["t"], r["y"], "r--", label="actual")
        ax.set_ylabel(f"{name}\nangle [rad]")
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Acrobot (PA) task-space PFL: tip angle from the base (Fig. 2, top)")
    fig.tight_layout()
    paths.append(out / "acrobot_tracking.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)
    r = results["tip_sine"]

    def commanded(ax, i):  # magenta line: the commanded tip angle (Fig. 2 bottom)
        th = r["y_des"][i]
        ax.plot([0, -1.6 * np.sin(th)], [0, -1.6 * np.cos(th)], "m-", lw=1)

    paths.append(
        snapshot_strip(
            r["plant"],
            r["t"],
            r["x"],
            out / "acrobot_snapshots.png",
            count=8,
            title="tip angle 1 + 0.5 sin(4t) (Fig. 2, bottom)",
            extra=commanded,
        )
    )
    return paths


def acrobot_tracking(
    out: Path, duration: float = 10.0, com_duration: float = 2.0
) -> tuple[dict, list[Path]]:
    """Runs the three experiments, writes the figures and ``summary.json`` to ``out`` and
    returns ``(summary, paths written)``. Figures are drawn headless (Agg, set by
    :mod:`tspfl_drake.execution.figures`)."""
    results = {f"tip_{k}": simulate("tip", k, duration) for k in ("constant", "sine")}
    summary = {}
    for name, r in results.items():
        summary[name] = dict(
            rms_last_half=rms_last(r, duration / 2),
            max_abs_torque=float(np.max(np.abs(r["u"]))),
        )
    com = simulate("com", "sine", com_duration)
    q2 = com["x"][:, 1]
    summary["com_sine"] = dict(
        duration_s=com_duration,
        rms_last_half=rms_last(com, com_duration / 2),
        max_abs_torque=float(np.max(np.abs(com["u"]))),
        q2_excursion_rad=float(np.max(q2) - np.min(q2)),
        q2_revolutions=float((np.max(q2) - np.min(q2)) / (2 * np.pi)),
    )
    for name in ("tip_constant", "tip_sine"):
        r = results[name]
        summary[name]["q2_excursion_rad"] = float(np.ptp(r["x"][:, 1]))
    paths = figure(results, out)
    paths.append(write_json(out / "summary.json", summary))
    return summary, paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/acrobot"))
    ap.add_argument("--duration", type=float, default=10.0, help="tip-angle runs, s")
    ap.add_argument(
        "--com-duration",
        type=float,
        default=2.0,
        help="COM-angle task run time, s (it spins up; longer runs crawl)",
    )
    args = ap.parse_args(argv)
    summary, paths = acrobot_tracking(args.out, args.duration, args.com_duration)
    print(json.dumps(summary, indent=2))
    for p in paths:
        print("wrote", p)


if __name__ == "__main__":
    main()
