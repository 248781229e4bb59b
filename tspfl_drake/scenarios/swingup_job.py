"""The swing-up job behind ``tspfl swingup`` (and ``tspfl`` with no arguments): plan, verify in
Drake's Simulator, write ``plan.npz``, ``com.png`` and ``report.json`` into one folder.

Every input is checked before anything is planned or written. The outputs are prepared in a
staging folder and moved in together, ``report.json`` last (:func:`tspfl_drake.files.publish`),
so a folder never holds one run's plan beside another run's report: an interrupted run, or one
that fails while writing, leaves the previous run's files as they were. A search that finds
nothing writes nothing (the failure is printed and returned).
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from dataclasses import asdict, replace
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from tspfl_drake.control.task_space import ComAngleLength
from tspfl_drake.dynamics import threads
from tspfl_drake.dynamics.warmup import start_compiling
from tspfl_drake.errors import ModelParameterError
from tspfl_drake.execution.figures import plot_com
from tspfl_drake.files import (
    check_output_dir,
    output_dir,
    publish,
    require_replaceable,
    software,
    write_json,
)
from tspfl_drake.planning.config import MAX_SEED, PlannerConfig
from tspfl_drake.planning.growth import plan_growth
from tspfl_drake.planning.polish import check_polish_options, polish_plan
from tspfl_drake.planning.resim import pendulum_polar
from tspfl_drake.planning.restarts import (
    check_restarts,
    drake_accept,
    plan_swingup_with_restarts,
)
from tspfl_drake.planning.strategy import (
    DEFAULT_ATTEMPTS,
    OPEN_LOOP_GROWTH_MAX,
    default_portfolio,
    default_preset,
)
from tspfl_drake.planning.swingup import check_start
from tspfl_drake.robots.actuation import joint_pattern, require_actuators
from tspfl_drake.robots.chain import read_planar_chain
from tspfl_drake.robots.loading import make_pendulum_plant
from tspfl_drake.robots.model_file import ModelFile, load_model, recorded_file
from tspfl_drake.robots.pendulum import paper_pendulum, validate_pattern
from tspfl_drake.scenarios.checks import RUN_OUTPUTS, load_planner_config
from tspfl_drake.values import is_int_like, is_real_number

#: What a successful run writes, in the order it is moved into the output folder.
OUTPUTS = ("plan.npz", "com.png", "report.json")

#: With ``polish=True``, the polished plan (written before report.json only if it verified;
#: report.json's ``polish.plan_file`` names it, or is null).
POLISHED = "polished_plan.npz"


def check_seed(seed, what: str = "seed") -> int:
    """``seed`` as an int; raises ``ValueError`` naming the valid range otherwise."""
    if not is_int_like(seed) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"{what} must be an integer from 0 to {MAX_SEED}, got {seed!r}")
    return int(seed)


def check_torque_limit(torque_limit, what: str = "torque limit") -> float:
    """``torque_limit`` (N m) as a float; raises :class:`ModelParameterError` unless it is a
    positive finite number."""
    if not (is_real_number(torque_limit) and math.isfinite(torque_limit) and torque_limit > 0):
        raise ModelParameterError(
            f"{what} must be a positive finite number of N m, got {torque_limit!r}"
        )
    return float(torque_limit)


def swingup(
    pattern=None,
    *,
    out=None,
    seed=None,
    restarts=None,
    jobs=1,
    config=None,
    preset=None,
    torque_limit=None,
    model=None,
    start=None,
    polish=False,
    polish_options=None,
    progress=True,
    stream=None,
) -> dict:
    """Plans a swing-up, verifies it in Drake's Simulator, writes plan.npz/com.png/report.json.

    Args:
      pattern, seed: override the config file when given; the config file (PlannerConfig
        YAML) overrides the preset.
      restarts: retry with the next seeds until a verified plan is found (default: none
        with a preset; with the default strategy, DEFAULT_ATTEMPTS - 1).
      jobs: search the seeds in this many processes at once; the lowest seed whose plan Drake
        verifies wins, serially and in parallel alike, so the result does not depend on timing.
      out: output folder, default ``out/swingup_<PATTERN>``.
      preset: a planner preset for experts; default: the default strategy
        (:mod:`tspfl_drake.planning.strategy`: the preset the chain's shape calls for, with
        restarts).
      torque_limit: effort limit of every actuated joint (N m), replacing the paper's 2 N m,
        e.g. 2 (n/5)² N m for an n-link chain, or a model file's own limits; recorded in the
        plan's problem and used by Drake's verification.
      model: a URDF/SDF path or ``package://`` URL of the user's planar chain to swing up
        instead of a pendulum (its pattern is read from the file; a given ``pattern`` must
        match it); the file must give effort limits unless ``torque_limit`` does.
      start: the state [q, v] to plan from (default: hanging at rest).
      polish: re-optimize the verified plan with DirectCollocation + SNOPT from the plan itself
        (:func:`~tspfl_drake.planning.polish.polish_plan`); ``report["polish"]`` holds its
        figures, ``polished_plan.npz`` the polished plan if it verified, and com.png overlays
        its COM path on the search plan's. plan.npz stays the search plan.
      polish_options: keyword arguments of ``polish_plan`` (e.g. ``time_weight``), checked
        before the search.
      progress: show a progress bar per seed (stderr).
      stream: where the summary lines go (default: the current ``sys.stdout``).
    Returns:
      The report (also ``out/report.json`` when a plan was found).
    Raises:
      ValueError, ScenarioError, ModelParameterError, OutputPathError: a bad input, before
        anything is planned or written.
    """
    stream = sys.stdout if stream is None else stream
    if torque_limit is not None:
        torque_limit = check_torque_limit(torque_limit, "--torque-limit")
    source = plant = None
    if model is not None:
        source = model if isinstance(model, ModelFile) else ModelFile(model, torque_limit)
        plant = load_model(source)  # a bad file fails here, before the config is read
        if pattern is not None and validate_pattern(pattern) != joint_pattern(plant):
            raise ValueError(
                f"the pattern {pattern!r} is not {source.file}'s ({joint_pattern(plant)}): "
                "leave it out, the model file gives it"
            )
        pattern = joint_pattern(plant)
    if preset is None:  # the default strategy: the chain's preset, with restarts
        chain = pattern
        if chain is None:  # the config file's pattern, else PAAAA
            chain = load_planner_config(config, PlannerConfig()).pattern if config else "PAAAA"
        cfg = default_portfolio(chain, attempts=1, model_file=source is not None)[0]
        restarts = DEFAULT_ATTEMPTS - 1 if restarts is None else restarts
        preset_used = f"{default_preset(chain, model_file=source is not None)} (default strategy)"
    else:
        cfg = PlannerConfig.preset(preset)
        restarts = 0 if restarts is None else restarts
        preset_used = preset
    if config:
        cfg = load_planner_config(config, cfg)
    if seed is not None:
        seed = check_seed(seed, "--seed")
    explicit = {k: v for k, v in (("pattern", pattern), ("seed", seed)) if v is not None}
    cfg = replace(cfg, **explicit).validate()
    restarts = check_restarts(restarts)
    if not is_int_like(jobs) or jobs < 1:
        raise ValueError(f"--jobs must be a positive integer, got {jobs!r}")
    check_seed(cfg.seed + restarts, f"the last seed tried (seed {cfg.seed} + restarts)")
    if source is None:
        spec = paper_pendulum(cfg.pattern, torque_limit)
        plant = make_pendulum_plant(spec)
        require_actuators(plant, "the swing-up planner")
    if start is not None:
        start = check_start(plant, start)
    if not isinstance(polish, bool):
        raise ValueError(f"--polish must be true or false, got {polish!r}")
    polish_options = check_polish_options(polish_options) if polish else None
    stem = cfg.pattern if source is None else source.name
    out = check_output_dir(out if out is not None else f"out/swingup_{stem}")
    for name in RUN_OUTPUTS:  # a folder or device in the way is refused before minutes of search
        require_replaceable(out / name)
    t0 = time.perf_counter()
    compiled = _compile(stream)
    t_search = time.perf_counter()
    preset_label = preset_used + (f" + {config}" if config else "")
    # The first plan Drake passes wins; judged[seed] = (plan, verdict) of every plan found.
    recorded = {"preset": preset_label}
    if source is None:
        verified, judged = drake_accept(plant, spec=spec, start=start, meta=recorded)
    else:
        verified, judged = drake_accept(plant, model=source, start=start, meta=recorded)

    # What a process of --jobs builds its own plant from (nothing from pydrake is pickled).
    make_plant = partial(load_model, source) if source else partial(make_pendulum_plant, spec)
    result, cfg, failures = _search(
        plant,
        cfg,
        restarts,
        progress,
        stream,
        accept=verified,
        jobs=jobs,
        make_plant=make_plant,
        start=start,
    )
    # A plan none accepted is returned all the same (written, FAILED); its seed is a failure.
    passed = result is not None and judged[cfg.seed][1].passed
    tried = [f["seed"] for f in failures] + ([cfg.seed] if passed else [])
    limits = sorted({float(x) for x in plant.GetEffortUpperLimits()})
    report = dict(
        pattern=cfg.pattern,
        model=recorded_file(source.file) if source is not None else None,  # as plan.npz has it
        torque_limit=spec.torque_limit if source is None else limits[-1],
        seed=cfg.seed,
        seeds_tried=tried,
        success=passed,
        wall_s=time.perf_counter() - t0,
        # wall_s = compile_s (waiting for the kernel's first compilation; 0 once numba's cache
        # holds it) + search_s (the searches and Drake's verifications).
        compile_s=compiled.waited,
        search_s=time.perf_counter() - t_search,
        kernels_compiled=list(compiled.compiled),
        failures=failures,
        preset=preset_label,
        start=None if start is None else start.tolist(),
        planner=asdict(cfg),
        software=software(),
    )
    if result is None:
        report.update(
            nodes_simulated=int(sum(f["nodes_simulated"] for f in failures)),
            duration_s=0.0,
            max_abs_torque=None,
            final_com_angle_error=None,
            resim=None,
            **({"polish": None} if polish else {}),
        )
        hint = "try other seeds (--seed S, or --restarts N for more of them)"
        if cfg.pattern.count("P") >= 3:  # e.g. PAPAP, the known hard case
            hint += (
                f"; with three passive joints a search may need more than {cfg.depth_limit} "
                "steps (PAPAP: 2 of seeds 0-9 find no path within 110; see "
                "docs/known_limits.md)"
            )
        print(
            f"no plan found for {cfg.pattern} (seeds {tried}); nothing was written to {out}; "
            f"{hint}",
            file=stream,
        )
        return report
    plan, verdict = judged[cfg.seed]
    rs = verdict.deciding  # for a plan that failed, a run that failed
    y_plan = com_polar(plant, plan.x)
    yw = (y_plan[:, 0] + np.pi) % (2 * np.pi) - np.pi
    report.update(
        # A plan none accepted is among the failures already.
        nodes_simulated=int(
            (result.stats["nodes_simulated"] if passed else 0)
            + sum(f["nodes_simulated"] or 0 for f in failures)
        ),
        planner_wall_s=float(result.stats["wall_s"]),
        depth=len(plan.u),
        # How much the plan amplifies a start-state error open loop (planning/growth.py): the
        # search's figure if it had a budget, else measured here (tens of ms).
        path_growth=plan_growth(plant, plan, cfg.dt, result.stats.get("path_growth")),
        duration_s=plan.duration,
        max_abs_torque=float(np.max(np.abs(plan.u))),
        final_com_angle_error=float(abs(yw[-1])),
        final_com_distance=float(y_plan[-1, 1]),
        resim=verdict.summary(),
    )
    polished = None
    if polish:
        print(f"polishing the seed {cfg.seed} plan (DirectCollocation + SNOPT) ...", file=stream)
        polished = polish_plan(plant, plan, **polish_options)
        report["polish"] = dict(
            polished.report(), plan_file=POLISHED if polished.polished else None
        )
        report["wall_s"] = time.perf_counter() - t0  # now with the polish (polish.wall_s)
    names = [*OUTPUTS[:-1], POLISHED, OUTPUTS[-1]] if polished and polished.polished else OUTPUTS
    output_dir(out)
    with tempfile.TemporaryDirectory(dir=out, prefix=".staging-") as tmp:
        stage = Path(tmp)
        plan.save(stage / "plan.npz")
        extra = []
        if polished is not None and polished.polished:
            polished.plan.save(stage / POLISHED)
            extra = [(f"{cfg.pattern} polished", *_sampled_com(plant, polished))]
        _plot(plant, plan, rs, cfg, stage / "com.png", y_plan, extra)
        write_json(stage / "report.json", report)
        written = publish(stage, out, list(names), stale=RUN_OUTPUTS)
    print(
        f"{stem}: plan found (seed {cfg.seed}, depth {len(plan.u)}, "
        f"{plan.duration:.2f} s of motion, {report['nodes_simulated']} nodes, "
        f"{report['wall_s']:.2f} s wall); Drake re-simulation"
        + (" (stabilized by the plan's gains)" if verdict.feedback else " (open loop)")
        + f" at accuracies {', '.join(f'{a:g}' for a in sorted(verdict.runs, reverse=True))} "
        + (
            f"PASSED (final COM angle error {rs.final_com_angle_error:.3f} rad, max |tau| "
            f"{rs.max_abs_torque:.3f} N m)"
            if verdict.passed
            else f"FAILED {verdict.failure_reason()}"
        ),
        file=stream,
    )
    growth = report["path_growth"]
    if verdict.passed and growth is not None and growth > OPEN_LOOP_GROWTH_MAX:
        print(
            f"  open loop this plan amplifies a start-state error {growth:.1e}-fold: execute it "
            "with feedback along it (a scenario with mode: gains or tvlqr)",
            file=stream,
        )
    if polished is not None:
        p = report["polish"]
        print(
            f"polish: {p['status']} in {p['wall_s']:.2f} s (SNOPT {p['snopt_status'] or '-'})"
            + (
                f": {p['duration_s']:.2f} s of motion, effort {p['effort']:.3f} (search "
                f"{p['search']['effort']:.3f}), max |tau| {p['max_abs_torque']:.3f} N m"
                if polished.polished
                else f"; {p['reason']}"
            ),
            file=stream,
        )
    print("wrote " + ", ".join(str(w) for w in written), file=stream)
    return report


def _compile(stream):
    """Waits until the planner's kernels are compiled (in numba's cache), saying so on
    ``stream`` if that takes a compilation; returns the :class:`CompileReport`. Reuses the job
    ``tspfl`` started before loading Drake (:mod:`tspfl_drake.launch`), else starts one."""
    job = threads.pending or start_compiling()
    return job.wait(notify=lambda message: print(f"{message} ...", file=stream, flush=True))


def _search(plant, cfg, restarts, progress, stream, **parallel):
    """:func:`plan_swingup_with_restarts` with a progress bar per seed (closed on any exit);
    ``parallel``: its ``accept``, ``jobs`` and ``make_plant``."""
    bars = []

    def progress_for(c):
        # The tree reports (depth, stats) once per depth, up to depth_limit; the RRT reports
        # (iteration, stats) once per batch of samples, with no known end, and its tree's size.
        rrt = c.algorithm == "rrt"
        bar = tqdm(
            total=None if rrt else c.depth_limit,
            desc=f"{c.pattern} seed {c.seed}",
            unit="iteration" if rrt else "depth",
            disable=not progress,
            file=sys.stderr,
            leave=False,
        )
        bars.append(bar)

        def tick(step, st):
            bar.update(step - bar.n)
            if rrt:
                size = dict(nodes=st["tree_nodes"])
            else:
                size = dict(leaves=st["leaves_per_depth"][-1] if st["leaves_per_depth"] else 0)
            bar.set_postfix(
                best=f"{st['best_metric_cost']:.3f}",
                **size,
                rejT=st["rejected_torque"],
                rejJ=st["rejected_joint_limit"],
            )

        return tick

    def on_failure(c, e):
        print(f"seed {c.seed}: {e}", file=stream)

    if parallel.get("jobs", 1) > 1 and restarts > 0:  # no per-depth bars from other processes
        print(
            f"searching seeds {cfg.seed}..{cfg.seed + restarts} in {parallel['jobs']} processes",
            file=stream,
        )
    try:
        return plan_swingup_with_restarts(
            plant, cfg, restarts, progress_for=progress_for, on_failure=on_failure, **parallel
        )
    finally:
        for bar in bars:
            bar.close()


def com_polar(plant, X) -> np.ndarray:
    """[COM angle (from up, unwrapped, 0 upright), COM distance] (T, 2) over the states ``X``:
    ComAngleLength's y for a pendulum; for another chain its pendulum's COM about the first
    revolute joint (:func:`~tspfl_drake.planning.resim.pendulum_polar`), unwrapped."""
    ctx = plant.CreateDefaultContext()
    chain = read_planar_chain(plant)
    pendulum = bool(np.all(chain.revolute)) and not chain.world_bodies
    task = ComAngleLength(plant) if pendulum else None
    ys = []
    for x in np.asarray(X, float):
        plant.SetPositionsAndVelocities(ctx, x)
        ys.append(task.EvalY(plant, ctx) if task else pendulum_polar(plant, ctx, chain))
    y = np.array(ys, dtype=float)
    y[:, 0] = np.unwrap(y[:, 0])  # ComAngleLength's angle too can jump by 2π (folded far)
    return y


def _sampled_com(plant, polished, per_knot: int = 10):
    """(t, COM polar) of a polished plan along the collocation's state trajectory, sampled
    ``per_knot`` times per knot interval."""
    h = polished.plan.t
    t = np.unique(np.concatenate([np.linspace(a, b, per_knot + 1) for a, b in zip(h, h[1:])]))
    return t, com_polar(plant, np.array([polished.x.value(float(tk)).ravel() for tk in t]))


def _plot(plant, plan, rs, cfg, path: Path, y_plan, extra=()) -> Path:
    """COM angle and length over time, planned vs Drake's re-simulation (like Fig. 4), and
    ``extra`` curves (label, t, y), e.g. the polished plan's."""
    return plot_com(
        [
            (f"{cfg.pattern} planned", plan.t, y_plan),
            (f"{cfg.pattern} Drake re-simulation", rs.t, com_polar(plant, rs.x)),
            *extra,
        ],
        path,
        title=f"{cfg.pattern} swing-up (seed {cfg.seed})",
    )
