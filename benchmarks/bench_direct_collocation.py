"""Task-space planner vs. Drake's DirectCollocation + SNOPT on the same swing-up (prints).

The alternative a Drake user would pick for the swing-up is trajectory optimization:
``pydrake.planning.DirectCollocation`` on the same MultibodyPlant, solved with SNOPT. Both
methods are judged by the same Drake re-simulation
(:func:`tspfl_drake.planning.resim.verify`: the plan's piecewise-constant torques replayed
open loop in Drake's Simulator at accuracies 1e-8, 1e-10 and 1e-12; torque limits, joint
limits and the goal: wrapped COM angle from upright within 0.1 rad and COM distance at least
0.9 of the straight chain's). The figure
of merit is the wall time to a *verified* plan.

1. Task-space planner (tuned preset), one run per start seed; a seed that fails (no path, or
   a plan that fails the re-simulation) is followed by the next seeds, as ``tspfl swingup
   --restarts`` would, and their time is counted. Time = planning + building the plan +
   re-simulation. The numba kernels are compiled once beforehand (warm-up, reported).
2. DirectCollocation (Hermite-Simpson, first-order-hold inputs) with SNOPT, for each
   ``--samples`` setting in turn, each in a child process that is killed when the overall
   ``--timeout`` runs out (SNOPT cannot be interrupted from Python). Constraints at every
   sample: |u| <= the actuators' effort limits, relative joints within their limits less
   ``--joint-margin`` (default 0.05 rad: DC constrains the knots only, and without a margin
   a replay can cross ±2.6 rad between knots); initial state hanging at rest; equal time
   steps with the duration in ``--duration``; cost ∫ u'u dt + ``--time-weight`` · T.
   Terminal constraint (``--terminal``):

   * ``com`` (default): the COM straight above the pivot (x_com = 0) and z_com >=
     ``--dc-distance-fraction`` · 0.5 m, velocities free. This is the planner's own goal
     (which allows 0.1 rad of COM angle and 0.9 · 0.5 m) made slightly stricter so that a
     small drift of the open-loop replay still lands inside it; requiring the straight
     upright pose at rest would ask DC for more than the planner is asked for.
   * ``upright``: the straight upright pose q = [π, 0, 0, 0, 0] at rest (stricter).

   The initial guess interpolates the state linearly from hanging to upright over the middle
   of the duration range, with zero torque. The solution becomes a :class:`Plan` with
   piecewise-constant torques: the first-order-hold input sampled at the midpoints of
   ``--zoh`` equal sub-intervals per knot interval (a finer setting is tried if the replay
   fails); time = setup + SNOPT + conversion + re-simulation(s).
3. A table and the ratio (DC time to a verified plan) / (planner median time to a verified
   plan); if DC never passes, the ratio is printed as a lower bound (timeout / planner time).

The table and the ratio go to the ``bench_direct_collocation/comparison`` section of
``docs/results.md`` (see ``benchmarks/results.py``).

Run: ``python benchmarks/bench_direct_collocation.py`` (several minutes; see ``-h``). Quick
check: ``--seeds 0 --restarts 0 --samples 11 --timeout 60``.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import statistics
import time

import numpy as np
import results
from pydrake.solvers import SnoptSolver, SolverOptions
from pydrake.trajectories import PiecewisePolynomial

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning import PlannerConfig, plan_from_search, plan_swingup, verify
from tspfl_drake.planning.bridge import collocation, collocation_plan
from tspfl_drake.robots import make_pendulum_plant

SECTION = "bench_direct_collocation/comparison"

# ---------------------------------------------------------------------------------------------
# Task-space planner
# ---------------------------------------------------------------------------------------------


def _planner_seed(plant, pattern: str, seed: int) -> dict:
    """One seed of the task-space planner: wall time to a plan and its re-simulation."""
    cfg = PlannerConfig.preset("tuned", pattern=pattern, seed=seed)
    t0 = time.perf_counter()
    try:
        result = plan_swingup(plant, cfg)
    except NoPathFoundError:
        return dict(seed=seed, wall_s=time.perf_counter() - t0, found=False, passed=False)
    plan_s = time.perf_counter() - t0
    plan = plan_from_search(plant, result, meta=dict(seed=seed))
    rs = verify(  # as `tspfl swingup` verifies: at every accuracy of VERIFY_ACCURACIES
        plant,
        plan,
        goal_angle_tol=cfg.goal_angle_tol,
        goal_distance_fraction=cfg.goal_distance_fraction,
    ).deciding
    return dict(
        seed=seed,
        wall_s=time.perf_counter() - t0,
        plan_s=plan_s,
        found=True,
        passed=rs.passed,
        angle_err=rs.final_com_angle_error,
        max_u=rs.max_abs_torque,
        duration=plan.duration,
        steps=len(plan.u),
    )


def run_planner(plant, pattern: str, seeds: list[int], restarts: int) -> dict:
    """Median over start seeds of the wall time to a verified plan (restarts counted)."""
    t0 = time.perf_counter()  # numba compilation (cached on disk after the first run)
    try:
        plan_swingup(plant, PlannerConfig.preset("tuned", pattern=pattern, depth_limit=1))
    except NoPathFoundError:
        pass
    warmup_s = time.perf_counter() - t0
    cache: dict[int, dict] = {}
    runs = []
    for s in seeds:
        total, tried, verified = 0.0, [], None
        for seed in range(s, s + restarts + 1):
            if seed not in cache:
                cache[seed] = _planner_seed(plant, pattern, seed)
            r = cache[seed]
            total += r["wall_s"]
            tried.append(seed)
            if r["passed"]:
                verified = r
                break
        runs.append(dict(start_seed=s, tried=tried, wall_s=total, verified=verified))
    ok = [r["wall_s"] for r in runs if r["verified"]]
    return dict(
        warmup_s=warmup_s,
        runs=runs,
        seeds=cache,
        median_s=statistics.median(ok) if ok else math.inf,
    )


# ---------------------------------------------------------------------------------------------
# DirectCollocation + SNOPT
# ---------------------------------------------------------------------------------------------


def solve_dc(setting: dict) -> dict:
    """Sets up DirectCollocation for one setting, solves it with SNOPT, re-simulates."""
    pattern, N = setting["pattern"], setting["samples"]
    T_lo, T_hi = setting["duration"]
    plant = make_pendulum_plant(pattern)
    context = plant.CreateDefaultContext()
    nq = plant.num_positions()
    t0 = time.perf_counter()
    # DC constrains the knots only, the replay checks between: hence the joint margin.
    dc = collocation(plant, samples=N, duration=(T_lo, T_hi), joint_margin=setting["joint_margin"])
    prog = dc.prog()
    effort = np.array(
        [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    )
    x0 = np.zeros(2 * nq)  # hanging at rest
    prog.AddBoundingBoxConstraint(x0, x0, dc.initial_state())
    x_up = np.zeros(2 * nq)
    x_up[0] = math.pi
    r_max = float(np.linalg.norm(plant.CalcCenterOfMassPositionInWorld(context)))
    if setting["terminal"] == "upright":
        prog.AddBoundingBoxConstraint(x_up, x_up, dc.final_state())
    else:
        plant_ad = plant.ToAutoDiffXd()
        ctx_ad, ctx_f = plant_ad.CreateDefaultContext(), plant.CreateDefaultContext()

        def com_xz(q):
            p, c = (plant_ad, ctx_ad) if q.dtype == object else (plant, ctx_f)
            p.SetPositions(c, q)
            com = p.CalcCenterOfMassPositionInWorld(c)
            return np.array([com[0], com[2]])

        prog.AddConstraint(
            com_xz,
            [0.0, setting["distance_fraction"] * r_max],
            [0.0, np.inf],
            dc.final_state()[:nq],
        )
    u = dc.input()
    dc.AddRunningCost(u.dot(u))
    if setting["time_weight"] > 0:
        dc.AddFinalCost(setting["time_weight"] * dc.time())
    T_guess = 0.5 * (T_lo + T_hi)
    dc.SetInitialTrajectory(
        PiecewisePolynomial.FirstOrderHold([0.0, T_guess], np.zeros((len(effort), 2))),
        PiecewisePolynomial.FirstOrderHold([0.0, T_guess], np.column_stack([x0, x_up])),
    )
    evaluations = [0]  # SNOPT's print file stays empty in Drake's build: count evaluations

    def count(_):
        evaluations[0] += 1

    prog.AddVisualizationCallback(count, prog.decision_variables()[:1])
    solver = SnoptSolver()
    options = SolverOptions()
    options.SetOption(solver.solver_id(), "Iterations limit", setting["iterations_limit"])
    options.SetOption(
        solver.solver_id(), "Major iterations limit", setting["major_iterations_limit"]
    )
    t1 = time.perf_counter()
    result = solver.Solve(prog, None, options)
    t2 = time.perf_counter()
    out = dict(
        setting,
        setup_s=t1 - t0,
        solve_s=t2 - t1,
        success=result.is_success(),
        status=result.get_solution_result().name,
        snopt_info=int(result.get_solver_details().info),
        infeasible=len(result.GetInfeasibleConstraintNames(prog, 1e-6)),
        evaluations=evaluations[0],
    )
    h = dc.GetSampleTimes(result)
    X = dc.GetStateSamples(result).T
    utraj = dc.ReconstructInputTrajectory(result)
    out.update(T=float(h[-1]), dc_max_u=float(np.max(np.abs(dc.GetInputSamples(result)))))
    attempts = []
    for zoh in setting["zoh"]:
        plan = collocation_plan(
            plant, h, X, utraj, zoh, dict(method="DirectCollocation", samples=N, zoh=zoh)
        )
        rs = verify(plant, plan, samples_per_step=max(1, 10 // zoh)).deciding
        attempts.append(
            dict(
                zoh=zoh,
                passed=rs.passed,
                angle_err=rs.final_com_angle_error,
                com_distance=rs.final_com_distance,
                max_u=rs.max_abs_torque,
                joint_ok=rs.joint_limits_ok,
                excursion=rs.max_joint_excursion,
                deviation=rs.max_state_deviation,
            )
        )
        if rs.passed:
            break
    out.update(resims=attempts, wall_s=time.perf_counter() - t0)
    return out


def _child(conn, solve, setting: dict) -> None:
    try:
        conn.send(solve(setting))
    except Exception as e:  # reported in the table, not fatal for the benchmark
        conn.send(dict(setting, error=f"{type(e).__name__}: {e}"))
    conn.close()


def run_in_child(solve, setting: dict, budget_s: float) -> dict:
    """``solve(setting)`` (a module-level function) in a spawned child process, killed after
    ``budget_s``: a solve that hangs or crashes in native code costs that setting only."""
    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, solve, setting), daemon=True)
    t0 = time.perf_counter()
    proc.start()
    send.close()
    out = recv.recv() if recv.poll(max(budget_s, 0.0)) else None
    if out is None:
        proc.terminate()
    proc.join(5.0)
    if proc.is_alive():
        proc.kill()
        proc.join()
    return out or dict(setting, timed_out=True, wall_s=time.perf_counter() - t0)


def run_dc_setting(setting: dict, budget_s: float) -> dict:
    """``solve_dc`` in a child process (:func:`run_in_child`)."""
    return run_in_child(solve_dc, setting, budget_s)


def _f(x, fmt="{:.3f}") -> str:
    return "-" if x is None else fmt.format(x)


def table_rows(planner: dict, dc_runs: list[dict]) -> tuple[tuple, list[tuple]]:
    """The comparison table: its head and one row per planner start seed and DC setting."""
    rows = []
    for r in planner["runs"]:
        v = r["verified"]
        rows.append(
            (
                "task-space (tuned)",
                f"start seed {r['start_seed']}, seeds tried "
                f"{r['tried']}" + (f", {v['steps']} x 0.15 s" if v else ""),
                _f(r["wall_s"], "{:.2f}"),
                "yes" if v else "no",
                _f(v and v["angle_err"]),
                _f(v and v["max_u"]),
                "-",
            )
        )
    for d in dc_runs:
        s = (
            f"N={d['samples']}, T in {d['duration'][0]:g}-{d['duration'][1]:g} s, "
            f"terminal {d['terminal']}"
        )
        if d.get("timed_out"):
            rows.append(
                ("DirectCollocation", s, f">{d['wall_s']:.1f}", "timeout", "-", "-", "killed")
            )
            continue
        if "error" in d:
            rows.append(("DirectCollocation", s, "-", "error", "-", "-", d["error"][:40]))
            continue
        last = d["resims"][-1]
        s += f", T={d['T']:.2f} s, zoh {last['zoh']}"
        status = (
            f"{d['status']} (info {d['snopt_info']}, {d['evaluations']} evals, "
            f"{d['infeasible']} infeasible, {d['solve_s']:.1f} s)"
        )
        rows.append(
            (
                "DirectCollocation",
                s,
                _f(d["wall_s"], "{:.2f}"),
                "yes" if last["passed"] else "no",
                _f(last["angle_err"]),
                _f(last["max_u"]),
                status,
            )
        )
    head = (
        "method",
        "settings",
        "wall s to solution",
        "resim passed",
        "final COM angle err (rad)",
        "max |u| (N m)",
        "SNOPT",
    )
    return head, rows


def print_table(planner: dict, dc_runs: list[dict]) -> None:
    head, rows = table_rows(planner, dc_runs)
    widths = [max(len(head[i]), *(len(r[i]) for r in rows)) for i in range(len(head))]
    for r in (head, *rows):
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pattern", default="PAAAA")
    ap.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[0, 1, 2, 3, 4],
        help="start seeds of the task-space planner runs",
    )
    ap.add_argument(
        "--restarts", type=int, default=4, help="next seeds tried when a planner seed fails"
    )
    ap.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        help="overall wall limit (s) of all DirectCollocation runs",
    )
    ap.add_argument(
        "--samples",
        type=int,
        nargs="+",
        default=[31, 51, 81],
        help="DirectCollocation num_time_samples settings, tried in order",
    )
    ap.add_argument(
        "--all-samples",
        action="store_true",
        help="keep trying the remaining settings after one passes",
    )
    ap.add_argument("--terminal", choices=["com", "upright"], default="com")
    ap.add_argument(
        "--dc-distance-fraction",
        type=float,
        default=0.94,
        help="terminal z_com >= this x straight-chain COM distance (terminal com)",
    )
    ap.add_argument(
        "--joint-margin",
        type=float,
        default=0.05,
        help="DC keeps the knots this far (rad) inside the joint limits",
    )
    ap.add_argument(
        "--duration", type=float, nargs=2, default=[2.0, 10.0], metavar=("T_MIN", "T_MAX")
    )
    ap.add_argument(
        "--time-weight",
        type=float,
        default=1.0,
        help="weight of the duration T in DC's cost (0: effort only)",
    )
    ap.add_argument(
        "--zoh",
        type=int,
        nargs="+",
        default=[10, 40],
        help="ZOH sub-intervals per DC knot interval, finer ones tried on failure",
    )
    ap.add_argument(
        "--iterations-limit", type=int, default=1_000_000, help="SNOPT minor iterations limit"
    )
    ap.add_argument("--major-iterations-limit", type=int, default=3000)
    ap.add_argument("--skip-planner", action="store_true", help="DC only (ratio not printed)")
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)

    print(f"{args.pattern} swing-up: task-space planner vs DirectCollocation + SNOPT")
    planner = None
    if not args.skip_planner:
        plant = make_pendulum_plant(args.pattern)
        planner = run_planner(plant, args.pattern, args.seeds, args.restarts)
        print(f"task-space planner: numba warm-up {planner['warmup_s']:.2f} s (not counted)")
        for seed, r in sorted(planner["seeds"].items()):
            print(
                f"  seed {seed}: {'plan' if r['found'] else 'no plan'} "
                f"{r['wall_s']:.2f} s"
                + (
                    f" (search {r['plan_s']:.2f} s), resim {'PASSED' if r['passed'] else 'FAILED'}"
                    if r["found"]
                    else ""
                )
            )

    deadline = time.perf_counter() + args.timeout
    dc_runs, dc_elapsed, dc_verified_s = [], 0.0, None
    for n in args.samples:
        budget = deadline - time.perf_counter()
        if budget <= 0:
            break
        setting = dict(
            pattern=args.pattern,
            samples=n,
            duration=tuple(args.duration),
            terminal=args.terminal,
            joint_margin=args.joint_margin,
            distance_fraction=args.dc_distance_fraction,
            time_weight=args.time_weight,
            zoh=args.zoh,
            iterations_limit=args.iterations_limit,
            major_iterations_limit=args.major_iterations_limit,
        )
        print(f"DirectCollocation N={n}: solving (budget {budget:.0f} s) ...", flush=True)
        d = run_dc_setting(setting, budget)
        dc_runs.append(d)
        dc_elapsed += d["wall_s"]
        passed = bool(d.get("resims")) and d["resims"][-1]["passed"]
        if d.get("resims"):
            for a in d["resims"]:
                print(
                    f"  zoh {a['zoh']}: resim {'PASSED' if a['passed'] else 'FAILED'}, "
                    f"final COM angle err {a['angle_err']:.3f} rad, COM distance "
                    f"{a['com_distance']:.3f} m, joint limits "
                    f"{'ok' if a['joint_ok'] else 'VIOLATED'} (max |q_rel| "
                    f"{a['excursion']:.3f}), max knot deviation "
                    f"{a['deviation']:.3g} rad"
                )
        if passed and dc_verified_s is None:
            dc_verified_s = dc_elapsed
            if not args.all_samples:
                break

    print()
    print_table(planner if planner is not None else dict(runs=[]), dc_runs)
    print()
    lines = summary_lines(args, planner, dc_runs, dc_elapsed, dc_verified_s)
    for line in lines:
        print(line)
    head, rows = table_rows(planner if planner is not None else dict(runs=[]), dc_runs)
    results.write_section(
        page,
        SECTION,
        f"{args.pattern} swing-up: task-space planner vs DirectCollocation + SNOPT",
        "\n".join(
            [
                "Wall time to a plan that passes Drake's re-simulation, planning + conversion + "
                f"re-simulation(s); DC terminal constraint `{args.terminal}`, joint margin "
                f"{args.joint_margin:g} rad, time weight {args.time_weight:g}, overall DC "
                f"timeout {args.timeout:g} s.",
                "",
                results.table(head, rows),
                *([""] + [f"- {line}" for line in lines] if lines else []),
            ]
        ),
    )
    return 0


def summary_lines(args, planner, dc_runs, dc_elapsed: float, dc_verified_s) -> list[str]:
    """The planner's median, DC's time to a verified plan and their ratio (none without the
    planner)."""
    if planner is None:
        return []
    tp = planner["median_s"]
    lines = [
        f"task-space planner: median wall time to a verified plan {tp:.2f} s "
        f"(start seeds {args.seeds}, restarts {args.restarts})"
    ]
    if dc_verified_s is not None:
        best = min(d["wall_s"] for d in dc_runs if d.get("resims") and d["resims"][-1]["passed"])
        lines += [
            f"DirectCollocation: {dc_verified_s:.2f} s to the first verified plan, settings "
            f"tried in order {args.samples[: len(dc_runs)]} (fastest verified setting alone: "
            f"{best:.2f} s)",
            f"ratio DC / task-space = {dc_verified_s / tp:.1f}x "
            f"(fastest DC setting alone: {best / tp:.1f}x)",
        ]
    else:
        hit = any(d.get("timed_out") for d in dc_runs) or len(dc_runs) < len(args.samples)
        bound = args.timeout if hit else dc_elapsed
        lines += [
            f"DirectCollocation: no verified plan within {args.timeout:.0f} s "
            f"({dc_elapsed:.1f} s used; "
            f"{'timeout reached' if hit else 'every setting finished and failed'})",
            f"ratio DC / task-space >= {bound:.0f} / {tp:.2f} = {bound / tp:.1f}x",
        ]
    return lines


if __name__ == "__main__":
    raise SystemExit(main())
