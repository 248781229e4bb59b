"""Atomic file output (tspfl_drake.files): permissions, refusals, and outputs that replace the
previous run's together or not at all."""

import os
import signal

import numpy as np
import pytest

from tspfl_drake.errors import OutputPathError
from tspfl_drake.files import _umask, atomic_write, output_dir, publish, save_npz, write_json


def test_written_files_get_plain_permissions(tmp_path):
    """Atomic writes go through a private temporary file; the result is readable as a plain
    write's would be (0666 less the umask), and an existing file keeps its mode."""
    old = os.umask(0o022)
    try:
        path = save_npz(tmp_path / "plan.npz", a=np.zeros(3))
        assert path.stat().st_mode & 0o777 == 0o644
        os.chmod(path, 0o640)
        save_npz(path, a=np.ones(3))
        assert path.stat().st_mode & 0o777 == 0o640
        os.umask(0o077)
        assert write_json(tmp_path / "r.json", {}).stat().st_mode & 0o777 == 0o600
        assert _umask() == 0o077
        assert os.umask(0o077) == 0o077  # reading the mask left it as it was
    finally:
        os.umask(old)


def test_atomic_write_refuses_folders_and_devices(tmp_path):
    (tmp_path / "folder").mkdir()
    with pytest.raises(OutputPathError, match="not a regular file"):
        atomic_write(tmp_path / "folder", b"x")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputPathError, match="not a regular file"):
        atomic_write(fifo, b"x")
    assert fifo.is_fifo()  # still the FIFO, not replaced by a file
    (tmp_path / "file").write_text("keep")
    with pytest.raises(OutputPathError, match="not a folder"):
        output_dir(tmp_path / "file" / "sub")
    with pytest.raises(OutputPathError, match="not a folder"):
        atomic_write(tmp_path / "file" / "x.json", b"x")
    assert (tmp_path / "file").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "file", "folder"]


def _stage(tmp_path, **files):
    stage = tmp_path / "stage"
    stage.mkdir(exist_ok=True)
    for name, text in files.items():
        (stage / name).write_text(text)
    return stage


def test_publish_moves_every_output_in_order(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text("old report")
    (out / "plan.npz").write_text("old plan")
    stage = _stage(tmp_path, **{"plan.npz": "new plan", "report.json": "new report"})
    moved = publish(stage, out, ["plan.npz", "report.json"])
    assert [p.name for p in moved] == ["plan.npz", "report.json"]
    assert (out / "plan.npz").read_text() == "new plan"
    assert (out / "report.json").read_text() == "new report"
    assert list(stage.iterdir()) == []


def test_publish_removes_an_earlier_runs_output_this_run_does_not_write(tmp_path):
    """``tspfl swingup --polish`` then a run without it into the same folder: the first run's
    polished plan goes, so it is not left beside the second run's plan and report; a stale
    name this run writes is kept (it is the new file)."""
    out = tmp_path / "out"
    out.mkdir()
    for name in ("plan.npz", "polished_plan.npz", "report.json"):
        (out / name).write_text(f"old {name}")
    stage = _stage(tmp_path, **{"plan.npz": "new plan", "report.json": "new report"})
    publish(stage, out, ["plan.npz", "report.json"], stale=["polished_plan.npz", "plan.npz"])
    assert sorted(p.name for p in out.iterdir()) == ["plan.npz", "report.json"]
    assert (out / "plan.npz").read_text() == "new plan"


def test_publish_refuses_before_it_moves_anything(tmp_path):
    """A target that cannot be replaced (here a folder named like the report) is found before
    the first move: the old plan stays beside the old report, not the new one."""
    out = tmp_path / "out"
    (out / "report.json").mkdir(parents=True)
    (out / "plan.npz").write_text("old plan")
    stage = _stage(tmp_path, **{"plan.npz": "new plan", "report.json": "new report"})
    with pytest.raises(OutputPathError, match="not a regular file"):
        publish(stage, out, ["plan.npz", "report.json"])
    assert (out / "plan.npz").read_text() == "old plan"
    assert (stage / "plan.npz").read_text() == "new plan"


def test_publish_holds_a_ctrl_c_until_its_moves_are_done(tmp_path, monkeypatch):
    """A SIGINT that arrives between two moves is raised only after the last one, so the run's
    outputs are all in place (and the interrupt is not lost)."""
    out = tmp_path / "out"
    stage = _stage(tmp_path, **{"a": "1", "b": "2", "c": "3"})
    real_replace = os.replace
    calls = []

    def replace_then_interrupt(src, dst):
        real_replace(src, dst)
        calls.append(dst)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(os, "replace", replace_then_interrupt)
    # Python's own Ctrl-C handler, also where the run was started with SIGINT ignored (nohup).
    started_with = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            publish(stage, out, ["a", "b", "c"])
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, started_with)
    assert sorted(p.name for p in out.iterdir()) == ["a", "b", "c"]


def test_write_json_and_save_npz_are_atomic(tmp_path, monkeypatch):
    path = write_json(tmp_path / "r.json", {"a": 1})
    monkeypatch.setattr(np, "savez", lambda *a, **k: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError, match="disk full"):
        save_npz(tmp_path / "x.npz", a=np.zeros(2))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]
    assert path.read_text().strip().startswith("{")
