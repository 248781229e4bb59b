"""Robot models: parsing, parameters, equilibrium, energy conservation, bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from tspfl_drake import robots
from tspfl_drake.errors import ModelParameterError, NoActuatorsError, PatternError

SHIPPED = list(robots.shipped_specs())


def _bodies(plant, n):
    return [plant.GetBodyByName(f"link_{k}") for k in range(1, n + 1)]


@pytest.mark.parametrize("stem", SHIPPED)
def test_shipped_urdf_is_what_the_generator_writes(stem):
    spec = robots.shipped_specs()[stem]
    on_disk = (robots.model_dir() / "pendulum" / f"{stem}.urdf").read_text()
    assert on_disk == robots.pendulum_urdf(spec)


@pytest.mark.parametrize("stem", SHIPPED)
def test_shipped_model_counts_and_parameters(stem):
    spec = robots.shipped_specs()[stem]
    plant = robots.make_pendulum_plant(stem)
    n = spec.n
    assert plant.num_positions() == n
    assert plant.num_velocities() == n
    assert plant.num_actuators() == spec.pattern.count("A")
    assert robots.joint_pattern(plant) == spec.pattern
    ctx = plant.CreateDefaultContext()
    for i, body in enumerate(_bodies(plant, n)):
        assert body.get_mass(ctx) == pytest.approx(spec.link("masses")[i], rel=1e-12)
        M = body.CalcSpatialInertiaInBodyFrame(ctx)
        p_BBcm = M.get_com()
        assert p_BBcm == pytest.approx(
            [0, 0, -spec.link("com_fractions")[i] * spec.link("lengths")[i]]
        )
        I_Bcm = M.CalcRotationalInertia().ShiftToCenterOfMass(M.get_mass(), p_BBcm)
        assert I_Bcm.get_moments()[1] == pytest.approx(spec.link("inertias")[i], rel=1e-12)
    for a in plant.GetJointActuatorIndices():
        assert plant.get_joint_actuator(a).effort_limit() == spec.torque_limit
    for k in range(1, n + 1):
        joint = plant.GetJointByName(f"joint_{k}")
        lim = math.inf if k == 1 else spec.joint_limit
        assert joint.position_lower_limits()[0] == -lim
        assert joint.position_upper_limits()[0] == lim
        if k > 1:  # joint k sits at the tip of link k-1
            X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            assert X_PF.translation() == pytest.approx([0, 0, -spec.link("lengths")[k - 2]])


@pytest.mark.parametrize(
    "spec",
    [
        robots.PendulumSpec(pattern="PPAPAPAPAAPPA", masses=0.3, lengths=0.1),
        robots.PendulumSpec(
            pattern="APA",
            masses=(0.1, 0.2, 0.3),
            lengths=(0.3, 0.2, 0.1),
            inertias=(0.01, 0.02, 0.03),
            com_fractions=(0.2, 0.5, 0.9),
            torque_limit=5.0,
            joint_limit=1.0,
        ),
        robots.PendulumSpec(pattern="A" * 20),
    ],
)
def test_generator_any_pattern_and_parameters(spec):
    plant = MultibodyPlant(0.0)
    robots.add_pendulum(plant, spec)
    plant.Finalize()
    assert robots.joint_pattern(plant) == spec.pattern
    ctx = plant.CreateDefaultContext()
    total = sum(b.get_mass(ctx) for b in _bodies(plant, spec.n))
    assert total == pytest.approx(sum(spec.link("masses")))
    # Straight-down COM depth: sum_i m_i (sum_{j<i} L_j + c_i L_i) / M.
    L, c, m = (np.array(spec.link(k)) for k in ("lengths", "com_fractions", "masses"))
    depth = np.cumsum(np.r_[0.0, L[:-1]]) + c * L
    p_WCm = plant.CalcCenterOfMassPositionInWorld(ctx)
    assert p_WCm == pytest.approx([0.0, 0.0, -(m @ depth) / m.sum()], abs=1e-12)


@pytest.mark.parametrize("stem", SHIPPED)
def test_hanging_straight_down_is_an_equilibrium(stem):
    plant = robots.make_pendulum_plant(stem)
    ctx = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(ctx, np.zeros(plant.num_actuators()))
    xdot = plant.EvalTimeDerivatives(ctx).CopyToVector()
    assert np.max(np.abs(xdot)) < 1e-12
    # ... and a displaced pose is not (gravity pulls it back): the test can fail.
    plant.SetPositions(ctx, np.full(plant.num_positions(), 0.1))
    assert np.max(np.abs(plant.EvalTimeDerivatives(ctx).CopyToVector())) > 1e-2


def test_passive_pendulum_conserves_energy():
    """All-passive 5-link chain from a displaced pose: total energy drift < 1e-6 over 2 s."""
    spec = robots.PendulumSpec(pattern="PPPPP")
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    robots.add_pendulum(plant, spec)
    plant.Finalize()
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    rng = np.random.default_rng(0)
    plant.SetPositions(pctx, rng.uniform(-1.0, 1.0, 5))
    plant.SetVelocities(pctx, rng.uniform(-1.0, 1.0, 5))

    def energy():
        return plant.CalcKineticEnergy(pctx) + plant.CalcPotentialEnergy(pctx)

    e0 = energy()
    integ = sim.get_mutable_integrator()
    integ.set_target_accuracy(1e-10)
    sim.AdvanceTo(2.0)
    drift = abs(energy() - e0) / abs(e0)
    assert drift < 1e-6, drift
    # The motion was real (not a chain at rest).
    assert np.linalg.norm(plant.GetVelocities(pctx)) > 0.1


@pytest.mark.parametrize(
    "pattern, fragment",
    [("", "empty"), ("PAXA", "'X'"), ("A" * 21, "21 links"), (5, "5"), ("paaaa", "'a'")],
)
def test_bad_pattern_raises_with_the_bad_value(pattern, fragment):
    with pytest.raises(PatternError, match=fragment):
        robots.PendulumSpec(pattern=pattern)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"masses": 0.0}, "mass of link 1"),
        ({"masses": (0.2, -1.0, 0.2)}, "mass of link 2.*-1.0"),
        ({"lengths": -0.2}, "length of link 1.*-0.2"),
        ({"inertias": (0.1, 0.1, 0.0)}, "inertia of link 3"),
        ({"inertias": float("nan")}, "inertia of link 1.*nan"),
        ({"lengths": (0.1, 0.2)}, "2 entries for 3 links"),
        ({"torque_limit": 0.0}, "torque_limit.*0.0"),
        ({"com_fractions": 1.5}, "com_fraction of link 1.*1.5"),
    ],
)
def test_bad_link_parameters_raise_with_the_bad_value(kwargs, fragment):
    with pytest.raises(ModelParameterError, match=fragment):
        robots.PendulumSpec(pattern="PAA", **kwargs)


def test_no_actuators_is_reported_where_required():
    plant = robots.make_pendulum_plant(robots.PendulumSpec(pattern="PPP"))
    with pytest.raises(NoActuatorsError, match="0 actuators"):
        robots.require_actuators(plant)
    robots.require_actuators(robots.make_pendulum_plant("PA"))  # does not raise


def test_models_load_from_any_working_directory(tmp_path):
    code = (
        "from tspfl_drake import robots\n"
        "for s in robots.shipped_specs():\n"
        "    p = robots.make_pendulum_plant(s); assert robots.joint_pattern(p) == "
        "robots.shipped_specs()[s].pattern\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_package_url_loads_in_a_scene_graph_diagram():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    robots.add_pendulum(plant, "PAPAA")
    plant.Finalize()
    # Each link has two visuals (rod + joint ball) registered with SceneGraph.
    inspector = scene_graph.model_inspector()
    assert inspector.num_geometries() == 2 * 5


def test_plain_non_editable_install_ships_the_models(tmp_path):
    """`pip install .` (not editable) puts the URDFs inside the package: load them from there.

    Built with this environment's setuptools (no isolated build environment to fill) and without
    the install's kernel compile, which tests/test_install_compile.py covers: only the files
    the wheel ships matter here."""
    import os
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    target = tmp_path / "site"
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(root),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "TSPFL_NO_INSTALL_COMPILE": "1"},
    )
    assert build.returncode == 0, build.stderr[-2000:]
    code = (
        "import tspfl_drake, pathlib\n"
        "from tspfl_drake import robots\n"
        "assert pathlib.Path(tspfl_drake.__file__).is_relative_to(pathlib.Path.cwd()), "
        "tspfl_drake.__file__\n"
        "assert (robots.model_dir() / 'pendulum' / 'PAPAP.urdf').is_file()\n"
        "for s in robots.shipped_specs():\n"
        "    robots.make_pendulum_plant(s)\n"
        "from tspfl_drake.robots import littledog_sagittal\n"
        "littledog_sagittal.make_littledog_sagittal_plant()\n"
        "print('ok')\n"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(target)
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=target, capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


def test_pendulum_spec_refuses_strings_and_unsafe_names_and_takes_numpy_numbers():
    from tspfl_drake.errors import ModelParameterError

    for bad in (dict(masses="12345"), dict(masses="0.2"), dict(masses=(0.2,) * 4 + (True,))):
        with pytest.raises(ModelParameterError, match="mass must"):
            robots.PendulumSpec(pattern="PAAAA", **bad)
    with pytest.raises(ModelParameterError, match="name must be"):
        robots.PendulumSpec(pattern="PAAAA", name='a"b<c')
    spec = robots.PendulumSpec(
        pattern="PAAAA", masses=np.float32(0.25), torque_limit=np.float32(3.0)
    )
    assert spec.link("masses") == (float(np.float32(0.25)),) * 5
    assert type(spec.torque_limit) is float and spec.torque_limit == 3.0
    plant = robots.make_pendulum_plant(spec)
    assert np.allclose(plant.GetEffortUpperLimits(), 3.0)


def test_the_wrong_kind_of_argument_is_a_type_error_naming_it():
    """A Python user's slip (a number for a pendulum, a dict for a config, a string for a
    plant or a task) is a TypeError saying what was expected, not an AttributeError from deep
    inside."""
    from tspfl_drake.control import TaskSpacePFL
    from tspfl_drake.planning import plan_swingup, verify

    plant = robots.make_pendulum_plant("PAAAA")
    cases = [
        (lambda: robots.make_pendulum_plant(5), "a pendulum is a PendulumSpec or a pattern"),
        (lambda: plan_swingup(plant, {"seed": 0}), "config must be a PlannerConfig"),
        (lambda: verify("plant", None), "judging a plan needs a MultibodyPlant, got str"),
        (lambda: TaskSpacePFL(plant, "com"), "TS-PFL needs a TaskSpace"),
    ]
    for call, message in cases:
        with pytest.raises(TypeError, match=message):
            call()
    from tspfl_drake.control import TaskSpacePD

    for p in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="task dimension p must be a positive integer"):
            TaskSpacePD(p, kp=1.0, kd=1.0)
