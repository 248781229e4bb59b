"""Figures: task trajectories and snapshot strips of planar chains (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tspfl_drake.files import save_figure  # noqa: E402
from tspfl_drake.robots.actuation import joint_pattern  # noqa: E402


def chain_points(plant, context) -> np.ndarray:
    """(x, z) of the pivot, every joint and the ``tip`` frame, in chain order, in m."""
    pts = []
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        if joint.num_velocities() == 0:
            continue
        X_WF = joint.frame_on_child().CalcPoseInWorld(context)
        pts.append(X_WF.translation()[[0, 2]])
    if plant.HasFrameNamed("tip"):
        pts.append(plant.GetFrameByName("tip").CalcPoseInWorld(context).translation()[[0, 2]])
    return np.array(pts)


def snapshot_strip(
    plant, times, states, path, *, count: int = 8, title: str = "", extra=None
) -> Path:
    """Draws ``count`` snapshots of the chain side by side (like the paper's Figs. 2, 6, 7).

    Args:
      times, states: sample times (K,) and full states (K, nx).
      extra: optional callable ``(ax, k)`` drawing more on snapshot k (e.g. a commanded angle).
    Passive joints are drawn white, actuated ones red (the paper's Fig. 1 convention).
    """
    ctx = plant.CreateDefaultContext()
    nq = plant.num_positions()
    idx = np.linspace(0, len(times) - 1, count).round().astype(int)
    pattern = joint_pattern(plant)
    fig, axes = plt.subplots(1, count, figsize=(1.6 * count, 2.2), squeeze=False)
    reach = None
    for ax, k in zip(axes[0], idx):
        plant.SetPositions(ctx, states[k, :nq])
        pts = chain_points(plant, ctx)
        if reach is None:
            reach = 1.1 * np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
        ax.plot(pts[:, 0], pts[:, 1], "-", color="#3050c0", lw=2.5)
        for i, c in enumerate(pattern):
            ax.plot(*pts[i], "o", ms=5, mec="k", mfc="white" if c == "P" else "#d03010")
        com = plant.CalcCenterOfMassPositionInWorld(ctx)[[0, 2]]
        ax.plot(*com, "x", color="k", ms=6)
        if extra is not None:
            extra(ax, k)
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"t={times[k]:.2f}s", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _continuous(y) -> np.ndarray:
    """y with its angle unwrapped along time and starting in [-π, π) (hanging at rest is -π):
    a measured angle can jump by 2π where the chain folds far (control.task_space)."""
    y = np.array(y, dtype=float)
    if len(y):
        y[:, 0] = np.unwrap(y[:, 0])
        y[:, 0] -= 2 * np.pi * np.floor((y[0, 0] + np.pi) / (2 * np.pi))
    return y


def plot_com(curves, path, *, title: str = "COM trajectories") -> Path:
    """COM angle (from upright) and distance over time for one or more runs (Fig. 4 analog).

    Args:
      curves: list of ``(label, t, y)`` with y of shape (K, 2) = [angle, distance]; each
        angle is drawn unwrapped along its samples, starting in [-π, π).
    """
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    curves = [(label, t, _continuous(y)) for label, t, y in curves]
    for label, t, y in curves:
        a0.plot(t, y[:, 0], label=label)
        a1.plot(t, y[:, 1], label=label)
    lo = min(float(np.min(y[:, 0])) for _, _, y in curves)
    hi = max(float(np.max(y[:, 0])) for _, _, y in curves)
    for k in range(int(np.floor(lo / (2 * np.pi))), int(np.ceil(hi / (2 * np.pi))) + 1):
        a0.axhline(2 * np.pi * k, color="k", lw=0.5)  # upright (the angle is unwrapped)
    a0.set_ylabel("COM angle from upright [rad]")
    a1.set_ylabel("COM distance [m]")
    a1.set_xlabel("t [s]")
    a0.legend(fontsize=8)
    a0.set_title(title)
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path
