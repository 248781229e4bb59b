"""Atomic file output: every file the toolkit writes goes through :func:`atomic_write`.

The data is written to a temporary file in the target's folder, flushed and fsynced, then
moved over the target with :func:`os.replace` (atomic on POSIX and Windows). An error or a
Ctrl-C at any point leaves the previous file (if any) untouched and no temporary file behind.
The file gets the permissions a plain write would give it (the existing file's, else 0666
less the umask), not the temporary file's private 0600. A run with several outputs prepares them
in a staging folder and moves them in together with :func:`publish`; a folder, device or FIFO
where a file should go is refused (:class:`~tspfl_drake.errors.OutputPathError`), never replaced.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.metadata
import json
import os
import platform
import signal
import subprocess
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from tspfl_drake.errors import OutputPathError


def check_output_dir(path: str | os.PathLike) -> Path:
    """``path`` as a Path if :func:`output_dir` could create it (it is a folder, or its nearest
    existing ancestor is); creates nothing.

    Raises:
      OutputPathError: ``path`` or that ancestor is not a folder.
    """
    path = Path(path)
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise OutputPathError(
            f"output folder {str(path)!r}: {str(probe)!r} exists and is not a folder"
        )
    if probe != path or not os.access(path, os.W_OK):
        # The folder would be made in (or written into) probe: try it (and undo it), since
        # permissions alone do not tell (root, or a file system such as /proc).
        try:
            os.rmdir(tempfile.mkdtemp(dir=probe, prefix=".tspfl-probe-"))
        except OSError as e:
            raise OutputPathError(
                f"output folder {str(path)!r}: cannot write in {str(probe)!r} ({e.strerror})"
            ) from None
    return path


def output_dir(path: str | os.PathLike) -> Path:
    """Creates the output folder ``path`` (and its parents) if needed and returns it.

    Raises:
      OutputPathError: ``path`` or one of its parents exists and is not a folder.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputPathError(
            f"output folder {str(path)!r}: it (or a parent) exists and is not a folder"
        ) from None
    except OSError as e:
        raise OutputPathError(
            f"output folder {str(path)!r}: cannot create it ({e.strerror})"
        ) from None
    return path


def atomic_write(path: str | os.PathLike, data: bytes | str | Callable[[BinaryIO], None]) -> Path:
    """Writes ``data`` (bytes, text as UTF-8, or a callable writing to a binary file object) to
    ``path`` atomically; creates the parent folder. Returns the path.

    Raises:
      OutputPathError: ``path`` exists and is not a regular file (a folder, a device such as
        ``/dev/null``, a socket: replacing it would destroy it), or a parent is not a folder.
      OSError: the write itself failed (the target is then unchanged).
    """
    path = Path(path)
    require_replaceable(path)
    output_dir(path.parent)
    tmp: str | None = None
    try:
        mode = _file_mode(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)  # mkstemp's 0600 would make every output private
            if callable(data):
                data(f)
            else:
                f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
    finally:  # also on KeyboardInterrupt
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return path


def require_replaceable(path: Path) -> None:
    """Raises :class:`OutputPathError` if ``path`` exists and is not a regular file (replacing
    a folder, a device such as ``/dev/null`` or a FIFO would destroy it); nothing is written."""
    if path.exists() and not path.is_file():
        raise OutputPathError(
            f"cannot write {str(path)!r}: it exists and is not a regular file; nothing was replaced"
        )


def _file_mode(path: Path) -> int:
    """The mode a plain ``open(path, "w")`` would leave: the existing file's, else 0666 less
    the umask."""
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        return 0o666 & ~_umask()


def _umask() -> int:
    """The process umask. Read from ``/proc/self/status`` where Linux has it, which leaves the
    mask alone; elsewhere set and restored (not atomic against other threads)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def publish(
    stage: str | os.PathLike, out: str | os.PathLike, names: list[str], stale=()
) -> list[Path]:
    """Moves the files ``names`` from the folder ``stage`` into ``out`` (same file system), in
    that order; returns their new paths. The files ``stale`` (outputs an earlier run may have
    written and this one does not) are removed from ``out`` before the last file moves in, so
    the folder never holds one run's files beside another's.

    Every target is checked first, so a target that cannot be replaced (a folder, a device)
    raises :class:`OutputPathError` before any file has moved: a run's outputs are prepared
    in full in ``stage`` and then replace the previous run's together, never a mix of the
    two because one output failed half-way. Put the file that marks a finished run (e.g.
    ``report.json``) last. A Ctrl-C during the moves is held until they are done (in the main
    thread), so an interrupt cannot split them either.
    """
    stage, out = Path(stage), output_dir(out)
    stale = [name for name in stale if name not in names]
    for name in [*names, *stale]:
        require_replaceable(out / name)
    moved = []
    with _sigint_deferred():
        for k, name in enumerate(names):
            if k == len(names) - 1:
                for old in stale:
                    (out / old).unlink(missing_ok=True)
            os.replace(stage / name, out / name)
            moved.append(out / name)
    return moved


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as an interrupt (:func:`terminate_as_interrupt`),
    so that the clean-up of a Ctrl-C (staging folders removed, search processes ended) runs
    for it too."""


def terminate_as_interrupt() -> None:
    """From now on SIGTERM raises :class:`Terminated` in the main thread (the command line
    installs it; a no-op outside the main thread)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)


def _raise_terminated(signum, frame):
    raise Terminated


@contextlib.contextmanager
def _sigint_deferred():
    """Holds SIGINT (Ctrl-C) and SIGTERM inside the block and raises KeyboardInterrupt (or
    :class:`Terminated`) after it, if one came; a no-op outside the main thread, where Python
    cannot install signal handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = {
        sig: signal.signal(sig, lambda signum, frame: received.append(signum))
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if received:
        raise Terminated if signal.SIGTERM in received else KeyboardInterrupt


def save_figure(fig, path: str | os.PathLike, *, dpi: int = 100) -> Path:
    """A matplotlib figure saved atomically (format from the suffix, e.g. ``.png``)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    return atomic_write(path, lambda f: fig.savefig(f, format=fmt, dpi=dpi))


def write_json(path: str | os.PathLike, data) -> Path:
    """``data`` as indented JSON (numpy scalars via ``float``), atomically."""
    return atomic_write(path, json.dumps(data, indent=2, default=float) + "\n")


def save_npz(path: str | os.PathLike, **arrays) -> Path:
    """``numpy.savez`` of ``arrays``, atomically."""
    return atomic_write(path, lambda f: np.savez(f, **arrays))


@functools.lru_cache(maxsize=1)
def software() -> dict:
    """What made a file (JSON-ready), for saved plans and reports: the versions of tspfl_drake,
    Drake, numpy, numba and Python, and, in a git checkout, the commit (``+dirty`` with
    uncommitted changes to tracked files; None outside a checkout). A seed and the parameters
    give the same plan only with the same code: searches change between commits."""

    def version(dist: str) -> str | None:
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            return None

    return dict(
        tspfl_drake=version("tspfl_drake"),
        commit=_commit(),
        drake=version("drake"),
        numpy=np.__version__,
        numba=version("numba"),
        python=platform.python_version(),
    )


def _commit() -> str | None:
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None
    try:

        def git(*args):
            done = subprocess.run(
                ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10
            )
            return done.stdout.strip() if done.returncode == 0 else None

        sha = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    if not sha:
        return None
    return sha + ("+dirty" if dirty else "")
