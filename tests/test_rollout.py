"""Rollout models: the fast kernel rollout equals the MultibodyPlant reference rollout."""

import numpy as np
import pytest

from tspfl_drake import robots
from tspfl_drake.planning import KernelRollout, PlannerConfig, PlantRollout


@pytest.fixture(scope="module")
def plants():
    return {p: robots.make_pendulum_plant(p) for p in ("PAAAA", "PAPAA")}


@pytest.mark.parametrize("pattern", ["PAAAA", "PAPAA"])
def test_kernel_rollout_equals_plant_rollout(plants, pattern):
    plant = plants[pattern]
    fast = KernelRollout(plant, dt=0.15, substeps=5)
    ref = PlantRollout(plant, dt=0.15, substeps=5)
    rng = np.random.default_rng(7)
    n = plant.num_positions()
    q = rng.uniform(-1.0, 1.0, (4, n))
    v = rng.uniform(-1.0, 1.0, (4, n))
    V = PlannerConfig().actions()[::17]
    tau_f, sig_f = fast.torques(q, v, V)
    tau_r, sig_r = ref.torques(q, v, V)
    assert np.allclose(tau_f, tau_r, rtol=1e-9, atol=1e-9)
    assert np.allclose(sig_f, sig_r, rtol=1e-9, atol=1e-12)
    u = np.clip(tau_r[:, 3], -2.0, 2.0)
    for a, b in zip(fast.step(q, v, u), ref.step(q, v, u)):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9)
    Vsel = V[:4] * 0.1
    for a, b in zip(fast.step_pfl(q, v, Vsel), ref.step_pfl(q, v, Vsel)):
        assert np.allclose(a, b, rtol=1e-8, atol=1e-9)
