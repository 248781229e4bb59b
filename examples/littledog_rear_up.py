"""LittleDog rears up (the paper's Sec. VII-C): sagittal-template plan, 3-D execution with contact.

Plans the rear-up on the sagittal PAAAA model with the COM angle + length template and the
front-foot task in the null space, executes it on the 3-D LittleDog (discrete plant, ground
contact, JointActuator PD + the plan's feedforward), re-simulates it on the sagittal plant and
writes, to --out:

* ``log.npz`` and ``report.json`` (see :meth:`tspfl_drake.rear_up.RearUpResult.save`);
* ``rear_up.png``: front-foot clearance, body pitch and back-foot slip of the 3-D robot and of
  the sagittal model over time, and the front-foot path with and without the null-space task
  next to the (identical) COM paths.

    python examples/littledog_rear_up.py --out out/littledog_rear_up [--seed 0]
    python examples/littledog_rear_up.py --out /tmp/rear_up --quick   # no Theorem 2 panel

``--quick`` runs the same plan and 3-D execution but skips the null-space comparison (the
figure's last panel), which re-integrates the template twice at tight accuracy: a smoke run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RollPitchYaw

from tspfl_drake.execution import recording
from tspfl_drake.files import save_figure
from tspfl_drake.rear_up import (
    RearUpConfig,
    RearUpProblem,
    RearUpResult,
    make_sagittal_plant,
    null_space_comparison,
    rear_up_search_config,
    run_rear_up,
)
from tspfl_drake.robots.littledog import LEGS, LITTLEDOG_MODEL_NAME, make_littledog_plant
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters

#: The 3-D report's figures echoed on the console.
SUMMARY_KEYS = (
    "max_front_foot_height",
    "max_body_pitch",
    "max_back_foot_slip",
    "max_back_foot_slip_during_plan",
    "min_body_geometry_height",
    "fell",
    "max_joint_torque",
    "max_torque_ratio",
)


def littledog_curves(result, config: RearUpConfig) -> dict[str, np.ndarray]:
    """Front-foot clearance (min of the two), nose-up pitch and back-foot slip per log sample."""
    _, plant, _ = make_littledog_plant(config.execution.time_step)
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    body = plant.GetBodyByName("body", inst)
    frames = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    r = sagittal_parameters().foot_radius
    clear, pitch, back = [], [], []
    for x in result.x:
        plant.SetPositions(ctx, x[: plant.num_positions()])
        p = {leg: f.CalcPoseInWorld(ctx).translation() for leg, f in frames.items()}
        clear.append(min(p["front_left"][2], p["front_right"][2]) - r)
        pitch.append(-RollPitchYaw(plant.EvalBodyPoseInWorld(ctx, body).rotation()).pitch_angle())
        back.append([p["back_left"][:2], p["back_right"][:2]])
    back = np.array(back)
    slip = np.linalg.norm(back - back[0], axis=2).max(axis=1)
    return dict(t=result.t, clearance=np.array(clear), pitch=np.array(pitch), slip=slip)


def sagittal_curves(result, config: RearUpConfig) -> dict[str, np.ndarray]:
    """The sagittal re-simulation's front-foot clearance and body pitch."""
    problem = RearUpProblem(make_sagittal_plant(), config)
    n = 5
    g = problem.goal_parts(result.sagittal["x"][:, :n])
    return dict(t=result.sagittal["t"], clearance=g["foot_clearance"], pitch=g["body_pitch"])


def figure(result, config: RearUpConfig, comparison: dict | None, path: Path) -> Path:
    """The four-panel figure (clearance, pitch, slip, Theorem 2's paths), saved to ``path``;
    with ``comparison`` None the Theorem 2 panel says it was skipped."""
    dog, sag = littledog_curves(result, config), sagittal_curves(result, config)
    T = result.plan.duration
    t0 = float(result.report["littledog"].get("plan_start_time", 0.0))  # after the weight shift
    sag["t"] = sag["t"] + t0
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.8))
    ax[0].plot(dog["t"], 100 * dog["clearance"], label="3-D LittleDog")
    ax[0].plot(sag["t"], 100 * sag["clearance"], "--", label="sagittal model")
    ax[0].axhline(100 * config.goal.foot_clearance, color="k", lw=0.8, ls=":", label="goal")
    ax[0].set(xlabel="t (s)", ylabel="front-foot clearance (cm)", title="front feet")
    ax[1].plot(dog["t"], np.degrees(dog["pitch"]), label="3-D LittleDog")
    ax[1].plot(sag["t"], np.degrees(sag["pitch"]), "--", label="sagittal model")
    ax[1].set(xlabel="t (s)", ylabel="body pitch, nose up (deg)", title="body pitch")
    ax[2].plot(dog["t"], 1000 * dog["slip"], label="3-D back feet")
    ax[2].axhline(10, color="k", lw=0.8, ls=":", label="1 cm")
    ax[2].set(xlabel="t (s)", ylabel="horizontal displacement (mm)", title="back-foot slip")
    for a in ax[:3]:
        a.axvspan(t0, t0 + T, color="0.9", zorder=0)
        a.legend(fontsize=8)
    ax[3].set(xlabel="x (cm)", ylabel="z (cm)", title="Theorem 2: same COM, other foot path")
    if comparison is None:
        ax[3].text(0.5, 0.5, "skipped (--quick)", ha="center", va="center")
    else:
        for label, style in (("minimum_norm", "-"), ("null_space", "--")):
            c = comparison[label]
            name = "min-norm" if label == "minimum_norm" else "null-space foot task"
            ax[3].plot(100 * c["foot"][:, 0], 100 * c["foot"][:, 1], style, label=f"foot, {name}")
            ax[3].plot(100 * c["com"][:, 0], 100 * c["com"][:, 1], style, label=f"COM, {name}")
        ax[3].set_aspect("equal", adjustable="datalim")
        ax[3].legend(fontsize=7)
    fig.suptitle(
        "LittleDog: weight shift, rear-up planned in the sagittal template (grey band), landing"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def rear_up_example(
    out: Path,
    *,
    seed: int = 0,
    meshcat: bool = False,
    html: Path | None = None,
    quick: bool = False,
) -> tuple[RearUpResult, dict, Path]:
    """Plans, executes and reports the rear-up; writes ``log.npz``, ``report.json`` and
    ``rear_up.png`` to ``out`` (and a Meshcat HTML recording to ``html``); ``quick`` skips the
    null-space comparison. Returns ``(result, console summary, figure path)``."""
    config = RearUpConfig(planner=rear_up_search_config(seed=seed))
    if meshcat or html:
        viewer = Meshcat()
        print("Meshcat:", viewer.web_url())
        if html:
            html.parent.mkdir(parents=True, exist_ok=True)
        recording.set_planar_camera(viewer, xlim=(-0.38, 0.38), zlim=(-0.02, 0.42))
        with recording.record_html(viewer, None, html):
            result = run_rear_up(config, meshcat=viewer)
    else:
        result = run_rear_up(config)
    result.save(out)
    # The comparison integrates the template twice at tight accuracy: the slow part of a run.
    comparison = None if quick else null_space_comparison(result.plan, config, samples=4)
    png = figure(result, config, comparison, out / "rear_up.png")
    summary = {k: result.report[k] for k in ("plan", "gap")}
    summary["littledog"] = {k: result.report["littledog"][k] for k in SUMMARY_KEYS}
    return result, summary, png


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/littledog_rear_up"))
    ap.add_argument("--seed", type=int, default=0, help="planner seed")
    ap.add_argument("--meshcat", action="store_true", help="show the 3-D run in Meshcat")
    ap.add_argument("--html", type=Path, default=None, help="save a Meshcat HTML recording")
    ap.add_argument(
        "--quick", action="store_true", help="skip the null-space comparison (a smoke run)"
    )
    args = ap.parse_args(argv)
    _, summary, png = rear_up_example(
        args.out, seed=args.seed, meshcat=args.meshcat, html=args.html, quick=args.quick
    )
    print(json.dumps(summary, indent=2))
    print("wrote", args.out / "log.npz", args.out / "report.json", png, args.html or "")


if __name__ == "__main__":
    main()
