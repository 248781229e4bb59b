"""Self-contained Meshcat HTML recordings, and screenshots of them in a headless browser.

The library never starts Meshcat: callers pass a :class:`pydrake.geometry.Meshcat` (and,
usually, the :class:`~pydrake.geometry.MeshcatVisualizer` that draws into it)::

    meshcat = Meshcat()
    ...  # build a diagram with execution.add_visualizer(builder, scene_graph, meshcat)
    set_planar_camera(meshcat, xlim=(-1.2, 1.2), zlim=(-1.2, 1.2))
    with record_html(meshcat, visualizer, "swing.html"):
        simulator.AdvanceTo(2.0)
    screenshot_html("swing.html", "swing.png", width=800, height=600)

The HTML comes from ``Meshcat.StaticHtml()``: the meshcat JavaScript, the scene and the recorded
animation, all inlined, so the file opens offline in any browser with WebGL. Files are written
atomically (a temporary file in the target's folder, then :func:`os.replace`), so an error or a
Ctrl-C never leaves a half-written recording or screenshot behind.

Screenshots use Chromium's own ``--headless=new --screenshot`` mode (no Selenium/Playwright). In a
container without a GPU, WebGL works through ANGLE's SwiftShader backend
(``--use-angle=swiftshader --enable-unsafe-swiftshader``); current Chromium does not support
the ``--use-gl=swiftshader`` flag and leaves the page blank with it.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatAnimation
from pydrake.math import RigidTransform

from tspfl_drake.errors import BrowserNotFoundError, RecordingError, ScreenshotError
from tspfl_drake.files import atomic_write

__all__ = [
    "BROWSER_CANDIDATES",
    "BROWSER_ENV_VAR",
    "CHROMIUM_FLAGS",
    "PlanarView",
    "find_browser",
    "record_html",
    "save_html",
    "screenshot_html",
    "set_planar_camera",
]

#: Environment variable naming the browser executable (overrides the search of PATH).
BROWSER_ENV_VAR = "TSPFL_BROWSER"

#: Executables tried, in order, when no browser is given.
BROWSER_CANDIDATES = (
    "chromium",
    "chromium-browser",
    "google-chrome",
    "google-chrome-stable",
    "chrome",
)

#: Flags passed to Chromium for a screenshot. ``--no-sandbox`` is needed when running as root
#: (containers, CI); it is acceptable here because the browser only opens a local file we wrote.
#: SwiftShader through ANGLE gives a deterministic, GPU-less WebGL.
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
    "--mute-audio",
)


# --------------------------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlanarView:
    """The world rectangle of the x-z plane an orthographic side view shows (metres).

    The view looks along +y (from -y), with world +x to the right and world +z up.
    """

    xmin: float
    xmax: float
    zmin: float
    zmax: float

    @property
    def aspect(self) -> float:
        return (self.xmax - self.xmin) / (self.zmax - self.zmin)

    def to_pixel(self, x: float, z: float, width: int, height: int) -> tuple[float, float]:
        """(column, row) of the world point (x, ·, z) in a ``width`` x ``height`` image.

        Exact only if ``width / height`` equals the ``aspect`` the view was made for.
        """
        col = (x - self.xmin) / (self.xmax - self.xmin) * width
        row = (self.zmax - z) / (self.zmax - self.zmin) * height
        return col, row


def set_planar_camera(
    meshcat: Meshcat,
    *,
    xlim: tuple[float, float] = (-1.2, 1.2),
    zlim: tuple[float, float] = (-1.2, 1.2),
    aspect: float = 4.0 / 3.0,
    distance: float = 5.0,
) -> PlanarView:
    """Orthographic side view of the x-z plane (planar pendula, LittleDog walking along x).

    Uses ``Meshcat.Set2dRenderMode`` (which also hides the background, grid and axes, so the
    page background is plain white); it is part of the scene, so it survives into
    :meth:`Meshcat.StaticHtml`. The rectangle ``xlim`` x ``zlim`` is centred and enlarged along
    one axis to match ``aspect`` = width / height of the browser window: meshcat keeps the
    camera's left edge and vertical extent and recomputes the right edge from the window size,
    so passing the real aspect is what keeps the view centred.

    Args:
      meshcat: the Meshcat to configure.
      xlim, zlim: world x and z ranges that must be visible, in m.
      aspect: width / height of the window the scene will be viewed in.
      distance: the camera sits at y = -distance, looking along +y.

    Returns:
      The :class:`PlanarView` actually shown (to map world points to pixels).
    """
    x0, x1 = float(xlim[0]), float(xlim[1])
    z0, z1 = float(zlim[0]), float(zlim[1])
    if not (x1 > x0 and z1 > z0):
        raise ValueError(f"xlim and zlim must be increasing, got xlim={xlim}, zlim={zlim}")
    if not aspect > 0.0:
        raise ValueError(f"aspect must be positive, got {aspect}")
    height = max(z1 - z0, (x1 - x0) / aspect)
    width = height * aspect
    cx, cz = 0.5 * (x0 + x1), 0.5 * (z0 + z1)
    view = PlanarView(cx - 0.5 * width, cx + 0.5 * width, cz - 0.5 * height, cz + 0.5 * height)
    # Set2dRenderMode: the camera looks down +Cy with +Cz up; at identity rotation world +x is
    # to the right. Its x/y bounds are relative to the camera, i.e. world x/z minus the centre.
    meshcat.Set2dRenderMode(
        X_WC=RigidTransform([cx, -float(distance), cz]),
        xmin=view.xmin - cx,
        xmax=view.xmax - cx,
        ymin=view.zmin - cz,
        ymax=view.zmax - cz,
    )
    # X_WC's translation alone does not move the rendered view (meshcat's orbit controls keep
    # looking at the origin), so an off-centre view would be drawn centred on the origin.
    # SetCameraPose moves the camera and its target; it too survives StaticHtml.
    meshcat.SetCameraPose([cx, -float(distance), cz], [cx, 0.0, cz])
    return view


# --------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------


def _atomic_write(path: str | os.PathLike, data: bytes | str, *, what: str) -> Path:
    """:func:`tspfl_drake.files.atomic_write`, its errors as :class:`RecordingError`."""
    path = Path(path)
    if not path.parent.is_dir():  # a recording never creates folders
        raise RecordingError(f"cannot write {what} to {str(path)!r}: no folder {path.parent}")
    try:
        return atomic_write(path, data)
    except OSError as e:
        raise RecordingError(f"cannot write {what} to {str(path)!r}: {e}") from e


def save_html(meshcat: Meshcat, path: str | os.PathLike) -> Path:
    """Saves ``meshcat.StaticHtml()`` (scene + any published recording) to ``path``, atomically.

    Returns the path. Raises :class:`RecordingError` (an ``OSError``) if it cannot be written;
    an existing file at ``path`` is then left untouched and no temporary file remains.
    """
    return _atomic_write(path, meshcat.StaticHtml(), what="Meshcat HTML")


@contextmanager
def record_html(
    meshcat: Meshcat,
    visualizer=None,
    path: str | os.PathLike | None = None,
    *,
    frames_per_second: float | None = None,
    loop: bool = False,
    reset: bool = True,
) -> Iterator[MeshcatAnimation]:
    """Records what is drawn into ``meshcat`` inside the block; saves it as HTML on exit.

    ::

        with record_html(meshcat, visualizer, "out.html"):
            simulator.AdvanceTo(T)

    On a normal exit the recording is stopped, published to Meshcat as an animation and, if
    ``path`` is given, saved with :func:`save_html`. If the block raises, the recording is
    stopped and nothing is written.

    Args:
      meshcat: the Meshcat the visualizer draws into.
      visualizer: the MeshcatVisualizer; if given, its ``StartRecording`` is used, so frames
        follow its publish period. ``None`` records with ``Meshcat.StartRecording``.
      path: HTML file to write; ``None`` only publishes the animation.
      frames_per_second: for ``visualizer=None`` only (default 64).
      loop: ``False`` plays the animation once and holds the last frame (so a viewer or a
        screenshot sees the final state); ``True`` repeats it (practically) forever.
      reset: delete any earlier recording first (otherwise frames are merged into it).

    Yields:
      The MeshcatAnimation being recorded (its options may be changed in the block).
    """
    if visualizer is not None and frames_per_second is not None:
        raise ValueError("frames_per_second applies only without a visualizer")
    if reset:
        meshcat.DeleteRecording()
    if visualizer is not None:
        visualizer.StartRecording()
    else:
        meshcat.StartRecording(frames_per_second=frames_per_second or 64.0)
    animation = meshcat.get_mutable_recording()
    try:
        yield animation
    finally:
        (visualizer or meshcat).StopRecording()
    if loop:
        animation.set_loop_mode(MeshcatAnimation.LoopMode.kLoopRepeat)
        animation.set_repetitions(1_000_000)
    else:
        animation.set_loop_mode(MeshcatAnimation.LoopMode.kLoopOnce)
        animation.set_clamp_when_finished(True)
    (visualizer or meshcat).PublishRecording()
    if path is not None:
        save_html(meshcat, path)


# --------------------------------------------------------------------------------------------
# Screenshots
# --------------------------------------------------------------------------------------------


def find_browser(browser: str | os.PathLike | None = None) -> str:
    """Path of a Chromium-family executable.

    ``browser`` (a path or a name on PATH), else ``$TSPFL_BROWSER``, else the first of
    :data:`BROWSER_CANDIDATES` on PATH. Raises :class:`BrowserNotFoundError` if none is found.
    """
    requested = browser if browser is not None else os.environ.get(BROWSER_ENV_VAR) or None
    names = (os.fspath(requested),) if requested is not None else BROWSER_CANDIDATES
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    hint = f"{BROWSER_ENV_VAR}={requested!r}" if browser is None and requested else "tried"
    raise BrowserNotFoundError(
        f"no Chromium-family browser found ({hint}: {', '.join(names)}); install one "
        f"(Debian: apt-get install chromium) or set {BROWSER_ENV_VAR} to its path"
    )


def _stderr_tail(text: str, lines: int = 15) -> str:
    noise = ("dbus", "Fontconfig", "unexpected operator")
    kept = [ln for ln in text.splitlines() if ln.strip() and not any(n in ln for n in noise)]
    return "\n".join(kept[-lines:])


def screenshot_html(
    html_path: str | os.PathLike,
    png_path: str | os.PathLike,
    *,
    width: int = 800,
    height: int = 600,
    wait_ms: int = 3000,
    browser: str | os.PathLike | None = None,
    timeout: float = 60.0,
    extra_flags: Sequence[str] = (),
) -> Path:
    """Opens ``html_path`` in headless Chromium and saves a ``width`` x ``height`` PNG.

    ``wait_ms`` is Chromium's ``--virtual-time-budget``: virtual (not wall-clock) time the
    page gets before the screenshot, so animations advance deterministically and quickly. For a
    :func:`record_html` recording with ``loop=False``, any budget longer than the animation
    shows its last frame.

    The PNG is written atomically. Returns its path.

    Raises:
      BrowserNotFoundError: no browser (see :func:`find_browser`).
      FileNotFoundError: ``html_path`` does not exist.
      ScreenshotError: the browser failed, timed out or wrote no image.
    """
    exe = find_browser(browser)
    html_path, png_path = Path(html_path).resolve(), Path(png_path)
    if not html_path.is_file():
        raise FileNotFoundError(f"no HTML file at {str(html_path)!r}")
    if int(width) <= 0 or int(height) <= 0 or int(wait_ms) < 0:
        raise ValueError(f"bad screenshot size/wait: {width}x{height}, wait_ms={wait_ms}")
    if not png_path.parent.is_dir():
        raise ScreenshotError(f"folder of {str(png_path)!r} does not exist")
    tmp_png = png_path.parent / f".{png_path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp.png"
    with tempfile.TemporaryDirectory(prefix="tspfl-chromium-", ignore_cleanup_errors=True) as prof:
        cmd = [
            exe,
            *CHROMIUM_FLAGS,
            *extra_flags,
            f"--user-data-dir={prof}",
            f"--window-size={int(width)},{int(height)}",
            f"--virtual-time-budget={int(wait_ms)}",
            f"--screenshot={tmp_png}",
            html_path.as_uri(),
        ]
        # Own session, so a timeout can kill the browser and all its helper processes.
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            try:
                out, err = proc.communicate(timeout=timeout)
            except BaseException:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                proc.communicate()
                raise
            ok = proc.returncode == 0 and tmp_png.is_file() and tmp_png.stat().st_size > 0
            if not ok:
                raise ScreenshotError(
                    f"{Path(exe).name} exited with {proc.returncode} and "
                    f"{'an empty' if tmp_png.is_file() else 'no'} screenshot of "
                    f"{str(html_path)!r}:\n{_stderr_tail(err + out)}"
                )
            os.replace(tmp_png, png_path)
        except subprocess.TimeoutExpired as e:
            raise ScreenshotError(
                f"{Path(exe).name} took longer than {timeout} s to screenshot {str(html_path)!r}"
            ) from e
        finally:
            tmp_png.unlink(missing_ok=True)
    return png_path
