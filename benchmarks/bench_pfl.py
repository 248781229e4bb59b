"""TaskSpacePFL cost (prints figures; nothing asserted on time).

1. Wall time to simulate PAAAA under TaskSpacePFL + task-space PD in Drake's Simulator (torque
   unconstrained, COM angle+length task tracking the y(t) of a planned swing-up, up to
   ``--duration`` s): the real-time factor of the closed loop.
2. Microseconds per controller evaluation (the `actuation` output on a new state, ``--evals``
   of them) beside a hand-written closed form of the same law, in the same run, with the
   largest torque difference between the two: the Acrobot's joint task (collocated PFL, Spong's
   closed form) and the 5-link chain's COM angle+length task (the planar chain's terms and the
   TS-PFL block formula in numpy).
3. The same cost for every pattern of the paper and the Acrobot's tip angle.

A new state is written into the `state` input's fixed value in place, which invalidates
everything that depends on it, as a new plant state does in a simulation (fixing a new value
each time would add the allocation of a fixed input to every evaluation). Each figure is the
best of ``--rounds`` passes over the same states.

The tables go to the ``bench_pfl/cost`` section of ``docs/results.md`` (see
``benchmarks/results.py``).

    python benchmarks/bench_pfl.py [--duration 10]      # quick check: --duration 0.5 --evals 200
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import results
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.control.pfl import DEFAULT_SIGMA_THRESHOLD, TaskSpacePFL
from tspfl_drake.control.task_space import ActuatedJoints, ComAngleLength, TipAngle
from tspfl_drake.execution.task_tracking import build_task_tracking
from tspfl_drake.planning import PlannerConfig, plan_from_search, plan_swingup
from tspfl_drake.robots import PendulumSpec, acrobot_spec, make_pendulum_plant

SECTION = "bench_pfl/cost"
PATTERNS = ("PA", "AAAAA", "PAAAA", "PAPAA", "PAPAP")
#: Drake's default gravity, m/s².
GRAVITY = 9.81


def unlimited(pattern):
    return PendulumSpec(pattern=pattern, torque_limit=math.inf)


def simulate_tracking(duration: float):
    """Tracks the task trajectory y(t) of a planned PAAAA swing-up (seed 0) with TS-PFL + PD.

    Unconstrained torque: the paper notes that free TS-PFL on a swinging chain demands large
    torques and spins links; a planned y(t) is a trajectory the chain can follow. Simulates
    min(duration, plan duration) seconds. Returns ``(simulated s, wall s, tracking RMS,
    integrator steps)``.
    """
    plant = make_pendulum_plant("PAAAA")
    plan = plan_from_search(plant, plan_swingup(plant, PlannerConfig.preset("tuned")), meta={})
    yd = PiecewisePolynomial.CubicShapePreserving(
        plan.t, plan.y.T, zero_end_point_derivatives=False
    )
    sys = build_task_tracking(
        spec=unlimited("PAAAA"),
        task_factory=ComAngleLength,
        y_desired=yd,
        kp=25.0,
        kd=10.0,
        wrap_angles=(0,),
    )
    sim = Simulator(sys.diagram)
    ctx = sim.get_mutable_context()
    sys.plant.SetPositionsAndVelocities(sys.plant.GetMyMutableContextFromRoot(ctx), plan.x[0])
    sim.get_mutable_integrator().set_target_accuracy(1e-4)
    sim.Initialize()
    T = min(duration, float(plan.t[-1]))
    t0 = time.perf_counter()
    sim.AdvanceTo(T)
    wall = time.perf_counter() - t0
    log = sys.y_log.FindLog(ctx)
    err = log.data() - np.array([yd.value(ti).ravel() for ti in log.sample_times()]).T
    steps = sim.get_integrator().get_num_steps_taken()
    return T, wall, float(np.sqrt(np.mean(err**2))), steps


# ---------------------------------------------------------------------------------------------
# Hand-written closed forms of the same laws, from the pendulum's parameters.


def acrobot_collocated(spec: PendulumSpec):
    """Collocated PFL of a two-link chain (Spong): τ = (M22 − M21 M11⁻¹ M12) v + h2 −
    M21 M11⁻¹ h1, with the two-link M and h written out (angles from down, COM at a fraction
    of each link). Returns f(x, v) -> τ (floats)."""
    (m1, m2), (l1, l2) = spec.link("masses"), spec.link("lengths")
    (i1, i2), (f1, f2) = spec.link("inertias"), spec.link("com_fractions")
    lc1, lc2 = f1 * l1, f2 * l2
    a = i1 + i2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2)
    b, d = m2 * l1 * lc2, i2 + m2 * lc2**2
    g1, g2 = GRAVITY * (m1 * lc1 + m2 * l1), GRAVITY * m2 * lc2
    sin, cos = math.sin, math.cos

    def torque(x, v):
        q1, q2, w1, w2 = x.tolist()
        s, c, s12 = sin(q2), cos(q2), sin(q1 + q2)
        m11, m12 = a + 2.0 * b * c, d + b * c
        h1 = -b * s * (2.0 * w1 * w2 + w2 * w2) + g1 * sin(q1) + g2 * s12
        h2 = b * s * w1 * w1 + g2 * s12
        return [(d - m12 * m12 / m11) * v[0] + h2 - m12 * h1 / m11]

    return torque


def chain_com_block(spec: PendulumSpec, sigma_threshold: float = DEFAULT_SIGMA_THRESHOLD):
    """TS-PFL of an n-link chain with a passive base joint and the COM angle+length task, in
    numpy: the planar chain's terms in absolute angles θ = T q (T lower-triangular ones),
    M = Tᵀ (A ∘ cos(θ_j − θ_k) + diag I) T and h = Tᵀ (A ∘ sin(θ_j − θ_k) θ̇² + g b ∘ sin θ)
    with A_jk = Σ_i m_i a_ij a_ik and b_j = Σ_i m_i a_ij (a_ij the lever of angle j on COM i),
    the COM (x, z) = −(b · sin θ, b · cos θ) / m, and the block formula of Theorem 1 with the
    damped pseudo-inverse. Returns f(x, v) -> τ."""
    m = np.array(spec.link("masses"))
    L = np.array(spec.link("lengths"))
    lever = np.array(spec.link("com_fractions")) * L
    n = len(m)
    a = np.tril(np.tile(L, (n, 1)), -1) + np.diag(lever)
    A = np.einsum("i,ij,ik->jk", m, a, a)
    b = m @ a
    Tq = np.tril(np.ones((n, n)))
    I_abs = np.diag(spec.link("inertias"))
    mtot, th2 = float(m.sum()), sigma_threshold**2

    def torque(x, v):
        q, w = x[:n], x[n:]
        th, thd = Tq @ q, Tq @ w
        s, c = np.sin(th), np.cos(th)
        D = th[:, None] - th[None, :]
        M = Tq.T @ (A * np.cos(D) + I_abs) @ Tq
        h = Tq.T @ ((A * np.sin(D)) @ (thd * thd) + GRAVITY * b * s)
        bs, bc = b * s, b * c
        px, pz = -bs.sum() / mtot, -bc.sum() / mtot
        Jx, Jz = (-bc / mtot) @ Tq, (bs / mtot) @ Tq
        ax, az = (bs @ (thd * thd)) / mtot, (bc @ (thd * thd)) / mtot
        r2 = px * px + pz * pz
        r = math.sqrt(r2)
        J = np.vstack([(pz * Jx - px * Jz) / r2, (px * Jx + pz * Jz) / r])
        tdot, rdot = J @ w
        Jdv = np.array(
            [
                (pz * ax - px * az) / r2 - 2.0 * tdot * rdot / r,
                (px * ax + pz * az) / r + r * tdot * tdot,
            ]
        )
        M11, M12, M22 = M[0, 0], M[0, 1:], M[1:, 1:]
        Jbar = J[:, 1:] - np.outer(J[:, 0], M12) / M11
        rhs = v - Jdv + J[:, 0] * h[0] / M11
        G = Jbar @ Jbar.T
        tr, det = G[0, 0] + G[1, 1], G[0, 0] * G[1, 1] - G[0, 1] ** 2
        lmax = 0.5 * (tr + math.sqrt(max(tr * tr - 4.0 * det, 0.0)))
        sigma = math.sqrt(max(det / lmax, 0.0))
        if sigma < sigma_threshold:
            G = G + th2 * (1.0 - sigma * sigma / th2) * np.eye(2)
        q2dd = Jbar.T @ np.linalg.solve(G, rhs)
        q1dd = -(M12 @ q2dd + h[0]) / M11
        return M12 * q1dd + M22 @ q2dd + h[1:]

    return torque


# ---------------------------------------------------------------------------------------------


def _controller_eval(ctrl, states, v):
    """f(i): writes state i into the `state` input in place and evaluates `actuation`."""
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("v_desired").FixValue(ctx, v)
    fixed = ctrl.GetInputPort("state").FixValue(ctx, states[0])
    out = ctrl.GetOutputPort("actuation")

    def f(i):
        fixed.GetMutableData().get_mutable_value().SetFromVector(states[i])
        return out.Eval(ctx)

    return f


def best_us(fns: dict, reps: int, rounds: int) -> dict:
    """Best over ``rounds`` interleaved passes of the mean µs per call of each f(i)."""
    out = dict.fromkeys(fns, math.inf)
    for _ in range(rounds):
        for name, f in fns.items():
            t0 = time.perf_counter()
            for i in range(reps):
                f(i)
            out[name] = min(out[name], 1e6 * (time.perf_counter() - t0) / reps)
    return out


def closed_form_comparison(reps: int, rounds: int):
    """Rows (case, TaskSpacePFL µs, closed form µs, max |Δτ| N m, max |τ| N m, reference path
    µs, max |Δτ| of the reference path N m): TaskSpacePFL as built (its compiled fast path where
    it applies) and with ``fast_path=False`` (the plant's terms and the law in Python)."""
    cases = [
        ("Acrobot, joint task (collocated)", acrobot_spec(), ActuatedJoints, acrobot_collocated),
        ("PAAAA, COM angle + length", unlimited("PAAAA"), ComAngleLength, chain_com_block),
    ]
    rows = []
    for label, spec, make_task, closed_form in cases:
        plant = make_pendulum_plant(spec)
        task = make_task(plant)
        ctrl = TaskSpacePFL(plant, task)
        ref = TaskSpacePFL(plant, task, fast_path=False)
        rng = np.random.default_rng(0)
        states = rng.uniform(-1.0, 1.0, (reps, plant.num_multibody_states()))
        v = np.ones(task.p)
        f_ctrl, f_cf = _controller_eval(ctrl, states, v), closed_form(spec)
        f_ref = _controller_eval(ref, states, v)
        diff = big = diff_ref = 0.0
        for i in range(reps):
            u, u_cf = np.array(f_ctrl(i)), np.array(f_cf(states[i], v))
            diff, big = max(diff, float(np.max(np.abs(u - u_cf)))), max(big, np.abs(u).max())
            diff_ref = max(diff_ref, float(np.max(np.abs(np.array(f_ref(i)) - u_cf))))
        us = best_us(
            {"ctrl": f_ctrl, "cf": lambda i, f=f_cf, s=states, v=v: f(s[i], v), "ref": f_ref},
            reps,
            rounds,
        )
        rows.append((label, us["ctrl"], us["cf"], diff, float(big), us["ref"], diff_ref))
    return rows


def per_eval_us(pattern: str, reps: int, rounds: int) -> float:
    """Microseconds per evaluation of the controller's ``actuation`` output (COM angle + length
    task; the tip angle for the two-link Acrobot)."""
    plant = make_pendulum_plant(unlimited(pattern))
    task = ComAngleLength(plant) if pattern != "PA" else TipAngle(plant)
    states = np.random.default_rng(0).uniform(-1.0, 1.0, (reps, plant.num_multibody_states()))
    f = _controller_eval(TaskSpacePFL(plant, task), states, np.ones(task.p))
    return best_us({"ctrl": f}, reps, rounds)["ctrl"]


def markdown(tracking, comparison, evals: dict, reps: int, rounds: int) -> str:
    """The results page's tables."""
    T, wall, rms, steps = tracking
    return "\n".join(
        [
            "PAAAA under TaskSpacePFL + TaskSpacePD (torque unconstrained) tracking the COM "
            "task trajectory of a planned swing-up (tuned preset, seed 0) in Drake's Simulator "
            "(target accuracy 1e-4):",
            "",
            results.table(
                (
                    "simulated s",
                    "wall s",
                    "real-time factor",
                    "integrator steps",
                    "tracking RMS",
                ),
                [(f"{T:.2f}", f"{wall:.2f}", f"{T / wall:.2f}x", steps, f"{rms:.2e}")],
            ),
            "",
            f"Controller cost per evaluation (the `actuation` output on a new state, best of "
            f"{rounds} passes over {reps} states) beside a hand-written closed form of the same "
            "law in the same run, and the largest torque difference between the two:",
            "",
            results.table(
                (
                    "case",
                    "TaskSpacePFL us",
                    "closed form us",
                    "max abs diff N m",
                    "max torque",
                    "fast_path=False us",
                    "its max abs diff N m",
                ),
                [
                    (
                        label,
                        f"{a:.1f}",
                        f"{b:.1f}",
                        f"{d:.1e}",
                        f"{big:.3g}",
                        f"{r:.1f}",
                        f"{dr:.1e}",
                    )
                    for label, a, b, d, big, r, dr in comparison
                ],
            ),
            "",
            "Per pattern (COM angle + length task, tip angle for PA):",
            "",
            results.table(
                ("pattern", "us per evaluation"),
                [(p, f"{us:.1f}") for p, us in evals.items()],
            ),
        ]
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s (at most the plan)")
    ap.add_argument("--evals", type=int, default=2000, help="controller evaluations per pass")
    ap.add_argument("--rounds", type=int, default=5, help="passes; the best one counts")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    comparison = closed_form_comparison(args.evals, args.rounds)
    for label, a, b, d, big, r, dr in comparison:
        print(
            f"{label}: TaskSpacePFL {a:7.1f} µs, closed form {b:7.1f} µs, "
            f"max |Δτ| {d:.1e} N m (torques up to {big:.3g} N m); fast_path=False {r:7.1f} µs "
            f"(max |Δτ| {dr:.1e} N m)"
        )
    evals = {}
    for pattern in PATTERNS:
        evals[pattern] = per_eval_us(pattern, args.evals, args.rounds)
        print(f"{pattern:6} controller evaluation: {evals[pattern]:7.1f} µs")
    tracking = simulate_tracking(args.duration)
    T, wall, rms, steps = tracking
    print(
        f"PAAAA TaskSpacePFL + TaskSpacePD tracking a planned swing-up, {T:.2f} s simulated: "
        f"{wall:.2f} s wall (real-time factor {T / wall:.2f}x; target > 1x), {steps} "
        f"integrator steps, tracking RMS {rms:.2e}"
    )
    results.write_section(
        page,
        SECTION,
        "TaskSpacePFL: cost per evaluation and real-time factor",
        markdown(tracking, comparison, evals, args.evals, args.rounds),
    )


if __name__ == "__main__":
    main()
