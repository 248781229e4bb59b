"""Meshcat HTML recordings (tspfl_drake.recording), checked in a real headless browser.

BROWSER TEST: ``test_screenshot_draws_the_robot`` opens the saved HTML in headless Chromium and
reads the robot back from the screenshot's pixels. It FAILS (it does not skip) when no
Chromium-family browser is found: CI installs Debian's ``chromium``; elsewhere install one or
point ``$TSPFL_BROWSER`` at it.
"""

from __future__ import annotations

import os

import matplotlib.image
import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from tspfl_drake import robots
from tspfl_drake.errors import (
    BrowserNotFoundError,
    MissingDependencyError,
    RecordingError,
    TspflError,
)
from tspfl_drake.execution import add_visualizer, recording

WIDTH, HEIGHT = 640, 480
T_FINAL = 0.5
XLIM, ZLIM = (-1.0, 0.4), (-1.05, 0.25)
Q0 = [np.pi / 2, 0.0, 0.0, 0.0, 0.0]  # PAAAA stretched horizontally along -x, then it falls.


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()  # Drake picks a free port.


@pytest.fixture(scope="module")
def recorded(meshcat, tmp_path_factory):
    """A 0.5 s swing of PAAAA recorded to HTML, plus the final joint/tip positions (x, z)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    robots.add_pendulum(plant, "PAAAA")
    plant.Finalize()
    visualizer = add_visualizer(builder, scene_graph, meshcat)
    diagram = builder.Build()
    # Off-centre on purpose: the final pose lies in x in [-0.6, 0], z in [-0.8, 0].
    view = recording.set_planar_camera(meshcat, xlim=XLIM, zlim=ZLIM, aspect=WIDTH / HEIGHT)
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(context, Q0)
    html = tmp_path_factory.mktemp("recording") / "swing.html"
    with recording.record_html(meshcat, visualizer, html) as animation:
        simulator.AdvanceTo(T_FINAL)
    assert animation.frame(T_FINAL) > 10  # frames were recorded (64 fps)
    points = [
        plant.GetFrameByName(f"link_{k}").CalcPoseInWorld(context).translation()
        for k in range(1, 6)
    ]
    points.append(plant.GetFrameByName("tip").CalcPoseInWorld(context).translation())
    assert all(abs(p[1]) < 1e-12 for p in points)  # planar: y = 0
    return html, view, np.array([(p[0], p[2]) for p in points])


def test_html_is_self_contained(recorded, meshcat):
    html, _, _ = recorded
    text = html.read_text(encoding="utf-8")
    assert len(text) > 500_000  # the meshcat JS bundle and the scene are inlined
    assert text.lstrip().lower().startswith("<!doctype html") or "<html" in text[:2000].lower()
    for live in (
        "http://localhost",
        "ws://localhost",
        "//127.0.0.1",
        meshcat.web_url(),
        meshcat.ws_url(),
        f"localhost:{meshcat.port()}",
    ):
        assert live not in text, f"HTML refers to the live server ({live!r})"
    lowered = text.lower()
    assert "<script src=" not in lowered and "<link " not in lowered  # nothing loaded externally
    # No temporary file left next to it.
    assert [p.name for p in html.parent.iterdir()] == [html.name]


def _browser_or_fail() -> str:
    try:
        return recording.find_browser()
    except BrowserNotFoundError as e:
        pytest.fail(f"BROWSER TEST needs Chromium (CI installs it; or set $TSPFL_BROWSER): {e}")


def _robot_mask(png) -> np.ndarray:
    """Pixels that differ from the white background, meshcat's "Open Controls" bar masked."""
    image = matplotlib.image.imread(png)  # float in [0, 1]
    assert image.shape[:2] == (HEIGHT, WIDTH)
    rgb = image[..., :3].astype(float)
    rgb[:32] = 1.0  # the bar (top right)
    # 2-D render mode: white background; a blank page (e.g. WebGL failed) is all background.
    background = np.median(rgb.reshape(-1, 3), axis=0)
    np.testing.assert_allclose(background, 1.0, atol=0.02)
    return rgb, np.abs(rgb - background).max(axis=-1) > 0.15


def test_screenshot_draws_the_robot(recorded, tmp_path):
    """Real headless Chromium renders the recording's last frame where the plant says."""
    browser = _browser_or_fail()
    html, view, points = recorded
    png = recording.screenshot_html(
        html, tmp_path / "shot.png", width=WIDTH, height=HEIGHT, wait_ms=3000, browser=browser
    )
    assert [p.name for p in tmp_path.iterdir()] == ["shot.png"]  # no temporary png left

    rgb, robot = _robot_mask(png)
    n_robot = int(robot.sum())
    # Links are blue (0.2, 0.35, 0.8); actuated joints are red (0.8, 0.2, 0.1) spheres.
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    n_blue = int((robot & (b > r + 0.25) & (b > g + 0.2)).sum())
    n_red = int((robot & (r > g + 0.3) & (r > b + 0.3)).sum())
    print(f"screenshot: robot={n_robot} blue={n_blue} red={n_red} px")
    assert n_robot > 1000, n_robot
    assert n_blue > 700, n_blue
    assert n_red > 50, n_red

    # Where: every joint and the tip of the final state has robot pixels within a few px ...
    rows, cols = np.nonzero(robot)
    pix = np.array([view.to_pixel(x, z, WIDTH, HEIGHT) for x, z in points])  # (col, row)
    for (col, row), (x, z) in zip(pix, points):
        d = np.hypot(cols - col, rows - row).min()
        assert d < 6.0, f"nothing drawn near ({x:.2f}, {z:.2f}) m = pixel ({col:.0f}, {row:.0f})"
    # ... and (almost) nothing is drawn outside the chain's bounding box.
    margin = 15
    inside = (
        (cols > pix[:, 0].min() - margin)
        & (cols < pix[:, 0].max() + margin)
        & (rows > pix[:, 1].min() - margin)
        & (rows < pix[:, 1].max() + margin)
    )
    assert inside.mean() > 0.99, f"{(~inside).sum()} robot px outside the pendulum's box"


def test_screenshot_without_webgl_is_blank(recorded, tmp_path):
    """Negative control: the same page with WebGL disabled shows no robot pixels at all."""
    browser = _browser_or_fail()
    html, _, _ = recorded
    png = recording.screenshot_html(
        html,
        tmp_path / "blank.png",
        width=WIDTH,
        height=HEIGHT,
        wait_ms=500,
        browser=browser,
        extra_flags=("--disable-webgl",),
    )
    _, robot = _robot_mask(png)
    assert robot.sum() == 0


def test_save_html_to_a_directory_raises_cleanly(meshcat, tmp_path):
    target = tmp_path / "taken"
    target.mkdir()
    with pytest.raises(RecordingError, match="taken") as info:
        recording.save_html(meshcat, target)
    assert isinstance(info.value, OSError) and isinstance(info.value, TspflError)
    assert target.is_dir() and not any(target.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]  # no temporary file left


@pytest.mark.parametrize("bad", ["missing_dir/out.html", "a_file/out.html"])
def test_save_html_to_an_impossible_path_raises_cleanly(meshcat, tmp_path, bad):
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(RecordingError):
        recording.save_html(meshcat, tmp_path / bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]
    assert (tmp_path / "a_file").read_text() == "not a folder"


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores folder permissions")
def test_save_html_to_a_read_only_folder_raises_cleanly(meshcat, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(RecordingError):
            recording.save_html(meshcat, folder / "out.html")
        assert not any(folder.iterdir())
    finally:
        folder.chmod(0o700)


def test_interrupted_save_keeps_the_old_file(meshcat, tmp_path, monkeypatch):
    target = tmp_path / "out.html"
    target.write_text("old recording")

    def interrupt(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(recording.os, "replace", interrupt)
    with pytest.raises(KeyboardInterrupt):
        recording.save_html(meshcat, target)
    assert target.read_text() == "old recording"
    assert [p.name for p in tmp_path.iterdir()] == ["out.html"]


def test_record_html_writes_nothing_if_the_block_raises(tmp_path):
    meshcat = Meshcat()
    target = tmp_path / "never.html"
    with pytest.raises(RuntimeError, match="boom"):
        with recording.record_html(meshcat, None, target):
            raise RuntimeError("boom")
    assert not target.exists() and not any(tmp_path.iterdir())


def test_missing_browser_raises_a_specific_error(tmp_path):
    html = tmp_path / "x.html"
    html.write_text("<html></html>")
    with pytest.raises(BrowserNotFoundError, match="no-such-browser-xyz") as info:
        recording.screenshot_html(html, tmp_path / "x.png", browser="no-such-browser-xyz")
    assert isinstance(info.value, MissingDependencyError)
    assert not (tmp_path / "x.png").exists()


def test_planar_view_is_centred_and_keeps_aspect():
    meshcat = Meshcat()
    view = recording.set_planar_camera(meshcat, xlim=(-2.0, 2.0), zlim=(-0.5, 0.5), aspect=2.0)
    assert (view.xmin, view.xmax, view.zmin, view.zmax) == (-2.0, 2.0, -1.0, 1.0)
    assert view.to_pixel(0.0, 0.0, 200, 100) == (100.0, 50.0)
    with pytest.raises(ValueError):
        recording.set_planar_camera(meshcat, xlim=(1.0, -1.0))
