"""results.csv: one row per finished task, appended as it finishes, never half a row.

The header is written atomically (:func:`tspfl_drake.files.atomic_write`) when the file is
created; every row after it is one complete line handed to a single ``os.write`` on a descriptor
opened with ``O_APPEND``, then fsynced. So an interrupt (Ctrl-C, a killed driver) loses no row
that was written and tears none in the page cache; a machine that loses power mid-write can
leave a last line without its newline, which :func:`read_rows` ignores and :func:`open_rows`
cuts off before appending. Cells never contain a line break (:func:`~tspfl_drake.sweeps.task.
format_value`), so one line is one row.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from tspfl_drake.errors import SweepError
from tspfl_drake.files import atomic_write, require_replaceable
from tspfl_drake.sweeps.task import COLUMNS, format_value


def format_line(row: dict, columns=COLUMNS) -> bytes:
    """One CSV line (newline included) of ``row``'s ``columns``; missing cells are empty."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(format_value(row.get(c)) for c in columns)
    return buf.getvalue().encode("utf-8")


def _split(data: bytes, path: Path) -> tuple[list[str], list[bytes], int]:
    """(header cells, complete row lines, bytes up to the last complete line)."""
    end = data.rfind(b"\n") + 1
    lines = data[:end].split(b"\n")[:-1]
    if not lines:
        raise SweepError(f"{path} has no header line: it is not a sweep's results file")
    header = next(csv.reader([lines[0].decode("utf-8", errors="replace")]))
    return header, lines[1:], end


def read_rows(path, columns=COLUMNS) -> list[dict]:
    """The complete rows of results.csv as ``{column: text}``; a last line without its newline
    (a write cut short) is ignored.

    Raises:
      SweepError: the file's header is not ``columns``, or a line does not parse into them.
    """
    path = Path(path)
    header, lines, _ = _split(path.read_bytes(), path)
    _check_header(header, columns, path)
    rows = []
    for i, line in enumerate(lines, start=2):
        cells = next(csv.reader([line.decode("utf-8", errors="replace")]), [])
        if len(cells) != len(columns):
            raise SweepError(
                f"{path}, line {i}: {len(cells)} cells where the header has {len(columns)}"
            )
        rows.append(dict(zip(columns, cells)))
    return rows


def _check_header(header, columns, path) -> None:
    if tuple(header) != tuple(columns):
        raise SweepError(
            f"{path} is not a results file of this version of tspfl sweep: its header is "
            f"{header}, expected {list(columns)}; use another --out"
        )


class RowWriter:
    """Appends rows to an open results.csv (see the module docstring); a context manager."""

    def __init__(self, path: Path, columns=COLUMNS):
        self.path, self.columns = path, tuple(columns)
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND)

    def append(self, row: dict) -> None:
        """Writes ``row`` as one line and fsyncs it."""
        data = format_line(row, self.columns)
        written = os.write(self._fd, data)
        while written < len(data):  # a regular file takes it whole unless the disk is full
            written += os.write(self._fd, data[written:])
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_rows(path, *, resume: bool, columns=COLUMNS) -> tuple[list[dict], RowWriter]:
    """The rows already in ``path`` and a writer that appends after them.

    A new file gets its header first. An existing one is continued only with ``resume``; a last
    line without its newline is cut off first, so the next row starts on a line of its own.

    Raises:
      SweepError: ``path`` exists and ``resume`` is false, or it is not a results file.
      OutputPathError: ``path`` is a folder or a device.
    """
    path = Path(path)
    require_replaceable(path)
    if not path.exists():
        atomic_write(path, format_line(dict(zip(columns, columns)), columns))
        return [], RowWriter(path, columns)
    if not resume:
        raise SweepError(
            f"{path} exists: pass --resume to run only the tasks it does not hold yet, or "
            "choose another --out"
        )
    rows = read_rows(path, columns)
    size = path.stat().st_size
    _, _, end = _split(path.read_bytes(), path)
    if end < size:
        os.truncate(path, end)
    return rows, RowWriter(path, columns)
