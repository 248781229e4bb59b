"""The plan record (plan.npz): round trips, the pendulum it records, and every way a file can
be wrong: each refused with a PlanFileError that names the problem, nothing half-written."""

from dataclasses import replace

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.errors import PlanFileError, PlanModelMismatchError
from tspfl_drake.planning import (
    FORMAT_VERSION,
    Plan,
    PlannerConfig,
    SearchResult,
    resimulate,
    swingup_meta,
)


def _small_plan() -> Plan:
    rng = np.random.default_rng(0)
    t = np.arange(4) * 0.15
    return Plan(
        pattern="PAAAA",
        t_u=t.copy(),
        u=rng.uniform(-1, 1, (3, 4)),
        t=t,
        x=rng.uniform(-1, 1, (4, 10)),
        y=rng.uniform(-1, 1, (4, 2)),
        v=rng.uniform(-1, 1, (3, 2)),
        meta={"format_version": FORMAT_VERSION, "seed": 0},
    )


def test_plan_roundtrip_and_meta(tmp_path):
    p = _small_plan().save(tmp_path / "p.npz")
    back = Plan.load(p)
    assert back.meta["seed"] == 0 and back.pattern == "PAAAA"
    assert np.array_equal(back.u, _small_plan().u)


def test_plan_carries_its_pendulum(tmp_path):
    """swingup_meta records the pendulum; Plan.pendulum_spec reads it back after a save, falls
    back to the paper's pendulum without one, and rejects a problem for another pattern."""
    spec = robots.PendulumSpec(
        pattern="PAAAA",
        masses=(0.2, 0.3, 0.2, 0.3, 0.1),
        lengths=(0.2, 0.25, 0.2, 0.15, 0.2),
        inertias=(0.05, 0.04, 0.03, 0.02, 0.01),
        com_fractions=(0.5, 0.4, 0.6, 0.5, 0.7),
        torque_limit=3.5,
        joint_limit=1.2,
        name="custom",
    )
    cfg = PlannerConfig.preset("tuned")
    result = SearchResult(True, np.zeros((2, 10)), np.zeros((1, 4)), np.zeros((1, 2)), 0.15)
    plan = _small_plan()
    plan.meta.update(swingup_meta(cfg, result, spec))
    plan.x[0] = 0.0  # it starts hanging at rest, as it records
    back = Plan.load(plan.save(tmp_path / "p.npz")).pendulum_spec()
    assert back == spec  # every per-link tuple, both limits and the name
    # Judging it on another plant is refused, not reported as saturation.
    with pytest.raises(PlanModelMismatchError, match="made for a 3.5 N m pendulum"):
        resimulate(robots.make_pendulum_plant("PAAAA"), plan)
    # Another pattern of as many joints and limits: refused by name, not by Drake's port check.
    with pytest.raises(PlanModelMismatchError, match="PAAAA chain .4 actuators., the plant is"):
        resimulate(robots.make_pendulum_plant("AAAAA"), _small_plan())
    assert _small_plan().pendulum_spec() == robots.paper_pendulum("PAAAA")
    with pytest.raises(ValueError, match="spec is for PAPAA"):
        swingup_meta(cfg, result, robots.paper_pendulum("PAPAA"))
    plan.meta["problem"]["pattern"] = "PAPAA"
    with pytest.raises(PlanFileError, match="problem is for 'PAPAA'"):
        plan.pendulum_spec()
    plan.meta["problem"].update(pattern="PAAAA", torque_limit=-1.0)
    with pytest.raises(PlanFileError, match="bad problem parameters"):
        plan.pendulum_spec()
    plan.meta["problem"] = {"torque_limit": 8.0}  # a partial problem is not the paper's
    with pytest.raises(PlanFileError, match="lacks"):
        plan.pendulum_spec()


def test_corrupt_or_mismatched_plan_files_raise(tmp_path):
    good = _small_plan().save(tmp_path / "good.npz")
    data = good.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(PlanFileError, match="not a readable plan file"):
        Plan.load(tmp_path / "trunc.npz")
    (tmp_path / "junk.npz").write_text("hello")  # numpy would take it for a pickle
    with pytest.raises(PlanFileError, match="not a plan archive.*starts with b'hell'"):
        Plan.load(tmp_path / "junk.npz")
    with pytest.raises(PlanFileError, match="no such plan file"):
        Plan.load(tmp_path / "missing.npz")
    plan = _small_plan()
    np.savez(tmp_path / "nokey.npz", pattern=plan.pattern, u=plan.u)
    with pytest.raises(PlanFileError, match="missing keys"):
        Plan.load(tmp_path / "nokey.npz")
    bad = _small_plan()
    bad.meta["format_version"] = 99
    with pytest.raises(PlanFileError, match="format version 99"):
        bad.save(tmp_path / "v99.npz")
    bad = _small_plan()
    bad.u = bad.u[:, :3]
    with pytest.raises(PlanFileError, match="'u' has shape"):
        bad.save(tmp_path / "shape.npz")
    arrays = dict(np.load(good))
    arrays["meta"] = np.array("{not json")
    np.savez(tmp_path / "meta.npz", **arrays)
    with pytest.raises(PlanFileError, match="'meta' is not valid JSON"):
        Plan.load(tmp_path / "meta.npz")


def test_plan_save_is_atomic(tmp_path, monkeypatch):
    path = _small_plan().save(tmp_path / "plan.npz")
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise KeyboardInterrupt  # an interrupt in the middle of writing

    monkeypatch.setattr(np, "savez", boom)
    other = _small_plan()
    other.u = other.u + 1.0
    with pytest.raises(KeyboardInterrupt):
        other.save(path)
    assert path.read_bytes() == before  # the old plan is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.npz"]  # no temp file left


def _with(plan: Plan, **changes) -> Plan:
    return replace(plan, **changes)


def test_inconsistent_or_mistyped_plans_are_refused(tmp_path):
    good = _small_plan()
    cases = {
        "'meta' must be a JSON object": _with(good, meta=[1, 2]),
        "'u' must be a real numeric array": _with(good, u=good.u > 0),
        "'u' must be 2-D": _with(good, u=np.array(1.0)),
        "at least one torque interval and two knots": _with(
            good, t=good.t[:1], x=good.x[:1], y=good.y[:1]
        ),
        "the knots 't' span": _with(good, t=good.t[:3], x=good.x[:3], y=good.y[:3]),
        "format version True": _with(good, meta={"format_version": True}),
    }
    for message, plan in cases.items():
        with pytest.raises(PlanFileError, match=message.replace("(", r"\(")):
            plan.validate()
        with pytest.raises(PlanFileError):
            plan.save(tmp_path / "never.npz")
    assert not (tmp_path / "never.npz").exists()
    # A single .npy array named like a plan, and complex torques in an archive.
    np.save(tmp_path / "array.npy", np.zeros(3))
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    with pytest.raises(PlanFileError, match="not a plan archive"):
        Plan.load(tmp_path / "array.npz")
    path = good.save(tmp_path / "p.npz")
    with np.load(path) as z:
        data = dict(z)
    data["u"] = data["u"] + 1j
    np.savez(tmp_path / "complex.npz", **data)
    with pytest.raises(PlanFileError, match="'u' must be a real numeric array"):
        Plan.load(tmp_path / "complex.npz")


def test_a_plan_whose_first_state_is_not_its_recorded_start_is_refused(tmp_path):
    """A hand-edited first state (or a start record that does not match it) is refused on
    load, naming the entry."""
    cfg = PlannerConfig.preset("tuned")
    result = SearchResult(True, np.zeros((2, 10)), np.zeros((1, 4)), np.zeros((1, 2)), 0.15)
    plan = _small_plan()
    plan.meta.update(swingup_meta(cfg, result))
    plan.x[0] = 0.0
    plan.x[0, 0] = 0.3
    with pytest.raises(PlanFileError, match="entry 0 is 0.3, not 0"):
        Plan.load(plan.save(tmp_path / "edited.npz"))
    plan.meta["problem"]["start"] = plan.x[0].tolist()  # a plan from that state loads
    assert Plan.load(plan.save(tmp_path / "from_there.npz")).x[0, 0] == 0.3
    plan.meta["problem"]["start"] = [0.0, 1.0]
    with pytest.raises(PlanFileError, match="start has 2 entries, the states 10"):
        Plan.load(plan.save(tmp_path / "short.npz"))
    plan.meta["problem"] = "PAAAA"  # not silently the paper's pendulum
    with pytest.raises(PlanFileError, match="meta 'problem' must be a JSON object, got str"):
        plan.save(tmp_path / "string.npz")
