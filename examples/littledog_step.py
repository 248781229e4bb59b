"""LittleDog climbs a step: a rear-up planned in the sagittal template carries the front feet
over the step's edge, they are set down on its top and held, and the body shifts forward over
it, on the 3-D robot with contact. Writes, to --out:

* ``log.npz`` and ``report.json`` (see :meth:`tspfl_drake.rear_up.StepUpResult.save`);
* ``littledog_step.png``: side-view snapshots of the 3-D robot at the phases' ends, the front
  feet's heights against the step's top, the body mesh's clearance to the step, and the
  servos' largest demanded torque per phase against their effort limits.

    python examples/littledog_step.py --out out/littledog_step [--height 0.08] [--x-edge 0.24]
    python examples/littledog_step.py --out out/littledog_step --html out/step.html
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.geometry import Meshcat  # noqa: E402

from tspfl_drake.errors import TspflError  # noqa: E402
from tspfl_drake.execution import recording  # noqa: E402
from tspfl_drake.files import save_figure  # noqa: E402
from tspfl_drake.rear_up import StepUpConfig, StepUpResult, body_outline, run_step_up  # noqa: E402
from tspfl_drake.rear_up.step_report import BodyClearance  # noqa: E402
from tspfl_drake.robots.littledog import LEGS, LITTLEDOG_MODEL_NAME  # noqa: E402
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters  # noqa: E402

PHASE_COLOURS = ("0.93", "#fde9d9", "#e3f0dc", "#dde7f5", "0.97")


def side_view(result: StepUpResult, config: StepUpConfig, times) -> list[dict]:
    """Per time: the 3-D robot's left legs (hip, knee, foot x-z) and body outline in the world."""
    clearance = BodyClearance(config)
    plant = clearance.plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    body = plant.GetBodyByName("body", inst)
    outline = np.column_stack(
        [body_outline()[:, 0], np.zeros(len(body_outline())), body_outline()[:, 1]]
    )
    frames = {
        leg: [
            plant.GetFrameByName(f"{leg}_{f}", inst)
            for f in ("upper_leg", "lower_leg", "foot_center")
        ]
        for leg in ("front_left", "back_left")
    }
    out = []
    for t in times:
        i = int(np.argmin(np.abs(result.t - t)))
        plant.SetPositions(ctx, result.x[i, : plant.num_positions()])
        X = plant.EvalBodyPoseInWorld(ctx, body)
        snap = dict(
            t=float(result.t[i]), body=(X.rotation().matrix() @ outline.T).T + X.translation()
        )
        for leg, fs in frames.items():
            snap[leg] = np.array([f.CalcPoseInWorld(ctx).translation() for f in fs])
        out.append(snap)
    return out


def figure(result: StepUpResult, config: StepUpConfig, path: Path) -> Path:
    s = config.step
    phases = result.motion.phases
    ends = [v[1] for v in phases.values()]
    snaps = side_view(result, config, [0.0, *ends])
    clearance = BodyClearance(config)
    plant = clearance.plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    r = sagittal_parameters().foot_radius
    z_front, d_step = [], []
    for x in result.x[::4]:
        q = x[: plant.num_positions()]
        plant.SetPositions(ctx, q)
        z_front.append(min(feet[leg].CalcPoseInWorld(ctx).translation()[2] for leg in LEGS[:2]))
        d_step.append(clearance(q)[0])
    t = result.t[::4]

    fig = plt.figure(figsize=(16, 7.5))
    grid = fig.add_gridspec(2, len(snaps) * 2, height_ratios=[1.0, 1.1])
    for k, snap in enumerate(snaps):
        ax = fig.add_subplot(grid[0, 2 * k : 2 * k + 2])
        ax.add_patch(plt.Rectangle((s.x_edge, 0.0), s.depth, s.height, color="0.65", zorder=0))
        ax.axhline(0.0, color="0.3", lw=1)
        b = snap["body"]
        ax.fill(b[:, 0], b[:, 2], color="tab:blue", alpha=0.35)
        for leg, colour in (("front_left", "tab:red"), ("back_left", "tab:green")):
            p = snap[leg]
            ax.plot(p[:, 0], p[:, 2], "-o", color=colour, ms=2.5, lw=1.5)
        label = "start" if k == 0 else list(phases)[k - 1].replace("_", " ") + " end"
        ax.set_aspect("equal")
        ax.set(xlim=(-0.2, 0.42), ylim=(-0.01, 0.36), title=f"{label}, t = {snap['t']:.2f} s")
        ax.tick_params(labelsize=7)
        ax.title.set_fontsize(9)

    def shade(a):
        for (name, (t0, t1)), colour in zip(phases.items(), PHASE_COLOURS, strict=False):
            a.axvspan(t0, t1, color=colour, zorder=0, label=name.replace("_", " "))

    third = len(snaps) * 2 // 3
    a1 = fig.add_subplot(grid[1, :third])
    shade(a1)
    a1.plot(t, 100 * (np.array(z_front) - r), label="lower front foot")
    a1.axhline(100 * s.height, color="k", ls=":", lw=0.8, label="step top")
    a1.set(xlabel="t (s)", ylabel="foot sphere bottom (cm)", title="front feet")
    a1.legend(fontsize=7, loc="upper left")
    a2 = fig.add_subplot(grid[1, third : 2 * third])
    shade(a2)
    a2.plot(t, 100 * np.array(d_step))
    a2.axhline(0.0, color="k", lw=0.8)
    a2.set(xlabel="t (s)", ylabel="clearance (cm)", title="body mesh to the step (Drake)")
    a3 = fig.add_subplot(grid[1, 2 * third :])
    rep = result.report["littledog"]["phases"]
    names = list(rep)
    a3.bar(
        range(len(names)),
        [rep[n]["max_demand_ratio"] for n in names],
        color=PHASE_COLOURS[: len(names)],
        edgecolor="k",
    )
    a3.axhline(1.0, color="r", lw=1, label="effort limit")
    a3.set_xticks(range(len(names)), [n.replace("_", "\n") for n in names], fontsize=8)
    a3.set(ylabel="max |demanded torque| / limit", title="servos' demand per phase", ylim=(0, 1.2))
    a3.legend(fontsize=7)
    fig.suptitle(
        f"LittleDog climbs a {100 * s.height:.0f} cm step (edge {100 * s.x_edge:.0f} cm ahead of "
        "the back feet): left legs and body mesh outline at the end of each phase"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def step_example(out: Path, *, height: float, x_edge: float, html: Path | None = None):
    base = StepUpConfig()
    config = dataclasses.replace(
        base, step=dataclasses.replace(base.step, height=height, x_edge=x_edge)
    )
    if html:
        viewer = Meshcat()
        html.parent.mkdir(parents=True, exist_ok=True)
        recording.set_planar_camera(viewer, xlim=(-0.3, 0.6), zlim=(-0.02, 0.42))
        with recording.record_html(viewer, None, html):
            result = run_step_up(config, meshcat=viewer)
    else:
        result = run_step_up(config)
    result.save(out)
    png = figure(result, config, out / "littledog_step.png")
    return result, png


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/littledog_step"))
    ap.add_argument("--height", type=float, default=StepUpConfig().step.height, help="m")
    ap.add_argument("--x-edge", type=float, default=StepUpConfig().step.x_edge, help="m")
    ap.add_argument("--html", type=Path, default=None, help="save a Meshcat HTML recording")
    args = ap.parse_args(argv)
    try:
        result, png = step_example(args.out, height=args.height, x_edge=args.x_edge, html=args.html)
    except TspflError as e:  # a bad height or edge, or no step-up found: a message, exit 2
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    dog = result.report["littledog"]
    summary = {k: dog[k] for k in ("front_feet_on_step", "min_body_step_clearance", "fell")}
    summary["max_demand_ratio"] = {k: v["max_demand_ratio"] for k, v in dog["phases"].items()}
    print(json.dumps(summary, indent=2))
    print("wrote", args.out / "log.npz", args.out / "report.json", png, args.html or "")


if __name__ == "__main__":
    main()
