"""The figure a scenario run writes: task or COM trajectories, or LittleDog's feet and pitch."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.math import RollPitchYaw  # noqa: E402

from tspfl_drake.execution.figures import plot_com  # noqa: E402
from tspfl_drake.files import save_figure  # noqa: E402
from tspfl_drake.rear_up.step_config import StepConfig, StepUpConfig  # noqa: E402
from tspfl_drake.rear_up.step_report import BodyClearance  # noqa: E402
from tspfl_drake.robots.littledog import (  # noqa: E402
    LEGS,
    LITTLEDOG_MODEL_NAME,
    make_littledog_plant,
)
from tspfl_drake.robots.littledog_sagittal import sagittal_parameters  # noqa: E402
from tspfl_drake.scenarios.schema import (  # noqa: E402
    LittleDogBoundExperiment,
    LittleDogStepExperiment,
    Scenario,
)


def plot(sc: Scenario, out: Path, arrays: dict, plan) -> Path:
    if isinstance(sc.experiment, LittleDogStepExperiment):
        return _plot_littledog_step(sc, out, arrays)
    if isinstance(sc.experiment, LittleDogBoundExperiment):
        return _plot_littledog_bound(sc, out, arrays)
    if "position_names" in arrays:
        return _plot_littledog(sc, out, arrays)
    if plan is not None:
        return plot_com(
            [("plan", plan.t, plan.com_y()), ("executed", arrays["t"], arrays["y"])],
            out / "com.png",
            title=f"{sc.name}: COM angle and length",
        )
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(arrays["t"], arrays["y"][:, 0])
    ax[0].set_ylabel("task output y (rad)")
    ax[1].plot(arrays["t"], arrays["x"][:, : arrays["x"].shape[1] // 2])
    ax[1].set_ylabel("joint angles (rad)")
    ax[1].set_xlabel("t (s)")
    fig.suptitle(sc.name)
    fig.tight_layout()
    path = out / "tracking.png"
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def _plot_littledog(sc: Scenario, out: Path, arrays: dict) -> Path:
    """Foot heights (sphere centres) and body pitch of the 3-D run."""
    _, plant, _ = make_littledog_plant(1e-3)
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    body = plant.GetBodyByName("body", inst)
    z, pitch = {leg: [] for leg in LEGS}, []
    for x in arrays["x"]:
        plant.SetPositions(ctx, x[: plant.num_positions()])
        for leg, f in feet.items():
            z[leg].append(f.CalcPoseInWorld(ctx).translation()[2])
        # Nose-up positive, as report.json's max_body_pitch (Drake's pitch about +y is nose-down).
        pitch.append(-RollPitchYaw(body.EvalPoseInWorld(ctx).rotation()).pitch_angle())
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for leg in LEGS:
        ax[0].plot(arrays["t"], z[leg], label=leg)
    ax[0].set_ylabel("foot centre height (m)")
    ax[0].legend(fontsize=8)
    ax[1].plot(arrays["t"], pitch)
    ax[1].set_ylabel("body pitch, nose up (rad)")
    ax[1].set_xlabel("t (s)")
    fig.suptitle(sc.name)
    fig.tight_layout()
    path = out / "rear_up.png"
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def _plot_littledog_step(sc: Scenario, out: Path, arrays: dict) -> Path:
    """The step-up's physical facts from the logged states: the feet's heights against the
    step's top and their x against its edge, the body mesh's clearance to the step and the
    ground, and the body pitch."""
    e = sc.experiment
    config = StepUpConfig(step=StepConfig(height=e.height, x_edge=e.x_edge))
    clearance = BodyClearance(config)
    plant = clearance.plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    body = plant.GetBodyByName("body", inst)
    p = {leg: [] for leg in LEGS}
    pitch, d_step, d_ground = [], [], []
    for x in arrays["x"]:
        q = x[: plant.num_positions()]
        plant.SetPositions(ctx, q)
        for leg, f in feet.items():
            p[leg].append(f.CalcPoseInWorld(ctx).translation())
        pitch.append(-RollPitchYaw(body.EvalPoseInWorld(ctx).rotation()).pitch_angle())
        a, b = clearance(q)
        d_step.append(a)
        d_ground.append(b)
    t = arrays["t"]
    radius = sagittal_parameters().foot_radius
    fig, ax = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    for leg in LEGS:
        xyz = np.array(p[leg])
        ax[0].plot(t, 100 * (xyz[:, 2] - radius), label=leg)  # the sphere's bottom: 0 on ground
        ax[1].plot(t, 100 * xyz[:, 0], label=leg)
    ax[0].axhline(100 * e.height, color="k", ls=":", lw=0.8, label="step top")
    ax[0].set_ylabel("foot bottom z (cm)")
    ax[0].legend(fontsize=7, ncol=2)
    ax[1].axhline(100 * e.x_edge, color="k", ls=":", lw=0.8, label="step edge")
    ax[1].set_ylabel("foot centre x (cm)")
    ax[1].legend(handles=ax[1].get_lines()[-1:], fontsize=7)
    ax[2].plot(t, 100 * np.array(d_step), label="to the step")
    ax[2].plot(t, 100 * np.array(d_ground), label="to the ground")
    ax[2].axhline(0.0, color="k", lw=0.8)
    ax[2].set_ylabel("body mesh clearance (cm)")
    ax[2].legend(fontsize=7)
    ax[3].plot(t, np.degrees(pitch))
    ax[3].set_ylabel("body pitch, nose up (deg)")
    ax[3].set_xlabel("t (s)")
    fig.suptitle(
        f"{sc.name}: step {100 * e.height:.0f} cm high, edge {100 * e.x_edge:.0f} cm ahead"
    )
    fig.tight_layout()
    path = out / "step_up.png"
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def _plot_littledog_bound(sc: Scenario, out: Path, arrays: dict) -> Path:
    """The gait's physical facts from the logged states: each foot's height (the pairs lift in
    turn) and x (they advance in turn), and the body's x and pitch."""
    plant = make_littledog_plant().plant
    inst = plant.GetModelInstanceByName(LITTLEDOG_MODEL_NAME)
    ctx = plant.CreateDefaultContext()
    feet = {leg: plant.GetFrameByName(f"{leg}_foot_center", inst) for leg in LEGS}
    body = plant.GetBodyByName("body", inst)
    p = {leg: [] for leg in LEGS}
    body_x, pitch = [], []
    for x in arrays["x"]:
        plant.SetPositions(ctx, x[: plant.num_positions()])
        for leg, f in feet.items():
            p[leg].append(f.CalcPoseInWorld(ctx).translation())
        X_WB = body.EvalPoseInWorld(ctx)
        body_x.append(X_WB.translation()[0])
        pitch.append(-RollPitchYaw(X_WB.rotation()).pitch_angle())
    t = arrays["t"]
    radius = sagittal_parameters().foot_radius
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for leg in LEGS:
        xyz = np.array(p[leg])
        ax[0].plot(t, 100 * (xyz[:, 2] - radius), label=leg)
        ax[1].plot(t, 100 * (xyz[:, 0] - xyz[0, 0]), label=leg)
    ax[1].plot(t, 100 * (np.array(body_x) - body_x[0]), "k--", lw=0.8, label="body")
    ax[0].set_ylabel("foot bottom z (cm)")
    ax[0].legend(fontsize=7, ncol=2)
    ax[1].set_ylabel("x from the start (cm)")
    ax[1].legend(fontsize=7, ncol=3)
    ax[2].plot(t, np.degrees(pitch))
    ax[2].set_ylabel("body pitch, nose up (deg)")
    ax[2].set_xlabel("t (s)")
    e = sc.experiment
    fig.suptitle(f"{sc.name}: {e.strides} strides (back feet, then front feet), reach {e.reach} m")
    fig.tight_layout()
    path = out / "bound.png"
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path
