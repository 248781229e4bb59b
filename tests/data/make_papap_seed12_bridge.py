"""Writes the fixture of tests/test_tvlqr_crash.py: PAPAP seed 12's bridged plan, on which Drake's
FiniteHorizonLinearQuadraticRegulator ended the process with a segmentation fault (the catch
bridge's last knot is 2.8e-14 beyond the 2 N m limit on both actuators; docs/drake_bug_tvlqr.md).

    .venv/bin/python tests/data/make_papap_seed12_bridge.py      # about 10 min (plan + SNOPT)

The case is bench_catch's: the ``papap`` preset, seed 12, then the bridge with leads 7-35
intervals, a tail of 1.5-9 s on 91 knots and the full torque limit (the scenario's 61 knots find
no tail for this plan). Two files:

- ``papap_seed12_bridge.plan.npz``: the bridged Plan (``Plan.load``);
- ``papap_seed12_bridge.nominal.npz``: the bridge's nominal x(t), u(t) as Drake's
  PiecewisePolynomials store them (break times and per-piece coefficients in local time), so
  the test designs along exactly the trajectories the bridge returned; :func:`load_nominal`
  rebuilds them.
"""

from pathlib import Path

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

HERE = Path(__file__).resolve().parent
PLAN = HERE / "papap_seed12_bridge.plan.npz"
NOMINAL = HERE / "papap_seed12_bridge.nominal.npz"

#: bench_catch's PAPAP settings (``--leads 7 14 21 28 35 --max-tail 9 --samples 91
#: --torque-fraction 1``).
BRIDGE = dict(lead_steps=(7, 14, 21, 28, 35), duration=(1.5, 9.0), samples=91, torque_fraction=1.0)


def pp_arrays(p: PiecewisePolynomial) -> tuple[np.ndarray, np.ndarray]:
    """(breaks, coefficients[piece, row, power]) of a column PiecewisePolynomial."""
    n = p.get_number_of_segments()
    deg = max(p.getSegmentPolynomialDegree(i) for i in range(n))
    C = np.zeros((n, p.rows(), deg + 1))
    for i in range(n):
        for r in range(p.rows()):
            c = p.getPolynomial(i, r, 0).GetCoefficients()
            C[i, r, : len(c)] = c
    return np.array(p.get_segment_times()), C


def pp_from_arrays(breaks: np.ndarray, C: np.ndarray) -> PiecewisePolynomial:
    """The inverse of :func:`pp_arrays`."""
    mats = [np.array([[Polynomial(C[i, r])] for r in range(C.shape[1])]) for i in range(len(C))]
    return PiecewisePolynomial(mats, [float(b) for b in breaks])


def load_nominal(path: Path = NOMINAL) -> dict:
    """x, u (PiecewisePolynomials), t_start, t_end, lead_steps of the saved bridge."""
    d = np.load(path)
    return dict(
        x=pp_from_arrays(d["x_breaks"], d["x_coeffs"]),
        u=pp_from_arrays(d["u_breaks"], d["u_coeffs"]),
        t_start=float(d["t_start"]),
        t_end=float(d["t_end"]),
        lead_steps=int(d["lead_steps"]),
    )


def write(bridge) -> None:
    """Saves an UprightBridge's plan and nominal."""
    bridge.plan.save(PLAN)
    xb, xC = pp_arrays(bridge.x)
    ub, uC = pp_arrays(bridge.u)
    np.savez_compressed(
        NOMINAL,
        x_breaks=xb,
        x_coeffs=xC,
        u_breaks=ub,
        u_coeffs=uC,
        t_start=bridge.t_start,
        t_end=bridge.t_end,
        lead_steps=bridge.lead_steps,
    )


def main() -> None:
    from tspfl_drake.planning import (
        PlannerConfig,
        bridge_to_upright,
        plan_from_search,
        plan_reference,
        plan_swingup,
        swingup_meta,
    )
    from tspfl_drake.robots import make_pendulum_plant, paper_pendulum

    spec = paper_pendulum("PAPAP")
    model = make_pendulum_plant(spec)
    cfg = PlannerConfig.preset("papap", pattern="PAPAP", seed=12)
    res = plan_swingup(model, cfg)
    plan = plan_from_search(model, res, meta=swingup_meta(cfg, res, spec))
    write(bridge_to_upright(model, plan, plan_reference(model, plan), **BRIDGE))
    print("wrote", PLAN, NOMINAL)


if __name__ == "__main__":
    main()
