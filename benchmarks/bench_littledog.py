"""LittleDog's rear-up and step-up (prints figures; nothing asserted on time): the sagittal plan,
the 3-D run on the full robot with contact, the gap between them, and the step-up per step
height. Writes the ``bench_littledog/rear_up`` and ``bench_littledog/rear_up/step`` sections of
``docs/results.md``.

    python benchmarks/bench_littledog.py [--seed 0] [--section rear_up|step|all]
        [--steps 0.06:0.24,0.08:0.24,0.10:0.24,0.12:0.26]
    python benchmarks/bench_littledog.py --section step --steps 0.12:0.26 --seeds 0,1,2,3,4 \
        --set step_goal.goal_com_rate=3 --set step_goal.land_offset=0.08 \
        --set body_shift.shin_clearance=-0.005 --tag tall   # littledog_step_tall.yaml's settings
    python benchmarks/bench_littledog.py --section step --steps 0.08:0.24 --seeds 0,1,2 \
        --vary execution.front_pd_kd=0.03,0.05,0.1,0.2   # one plan, run with each value
    python benchmarks/bench_littledog.py --seeds 0,1,2 --set goal.rolling_feet=true \
        --set execution.pd_kd=1.5 --set drop.reach=0.1 --tag rolling   # any config field
    python benchmarks/bench_littledog.py --section bound --seeds 0,1,2,3,4 [--strides 3] \
        [--reach 0.02] [--shift-speed 0.12] [--com-inset 0.006]   # the rocking bound
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import time

import numpy as np
import results

from tspfl_drake.errors import ModelParameterError, NoPathFoundError, TspflError
from tspfl_drake.rear_up import (
    BoundConfig,
    RearUpConfig,
    StepUpConfig,
    apply_settings,
    build_littledog_execution,
    parse_setting,
    plan_step_up,
    run_bound,
    run_rear_up,
    run_step_up,
)
from tspfl_drake.rear_up.rolling import passive_acceleration_errors, sagittal_state_of_littledog

SECTION = "bench_littledog/rear_up"
STEP_SECTION = "bench_littledog/rear_up/step"
BOUND_SECTION = "bench_littledog/bound"
PHASES = ("weight_shift", "rear_up", "landing", "body_shift", "hold")


def parse_overrides(pairs: list[str]) -> dict[str, object]:
    """``part.field=value`` pairs (``rear_up.parse_setting``), each checked against
    :class:`StepUpConfig` (the rear-up's config has the parts it shares) by
    ``rear_up.apply_settings``."""
    try:
        out = dict(parse_setting(pair) for pair in pairs)
        apply_settings(StepUpConfig(), out)
    except ModelParameterError as e:
        raise SystemExit(f"--set: {e}") from None
    return out


def settings_text(overrides: dict[str, object]) -> str:
    return (
        "Settings changed from the defaults: "
        + ", ".join(f"`{k} = {v}`" for k, v in overrides.items())
        + ". "
        if overrides
        else ""
    )


def step_config(height: float, x_edge: float, seed: int, restarts: int | None):
    base = StepUpConfig()
    config = dataclasses.replace(
        base,
        step=dataclasses.replace(base.step, height=height, x_edge=x_edge),
        planner=dataclasses.replace(base.planner, seed=seed),
    )
    if restarts is not None:
        config.restarts = restarts
    return config


def model_errors(result, config) -> dict[str, np.ndarray]:
    """The templates' passive-acceleration errors on a rear-up's 3-D run."""
    plant = build_littledog_execution(result.plan, config).plant
    return passive_acceleration_errors(plant, result.log, result.plan)


def rear_up_seeds_section(seeds: list[int], overrides: dict[str, object]) -> str:
    """One row per seed: the plan, the 3-D run's gap to the template, the servos' demand."""
    rows = []
    for seed in seeds:
        base = RearUpConfig()
        config = dataclasses.replace(base, planner=dataclasses.replace(base.planner, seed=seed))
        apply_settings(config, overrides, strict=False)
        t0 = time.perf_counter()
        try:
            result = run_rear_up(config)
        except (NoPathFoundError, TspflError) as e:
            rows.append([str(seed), f"no rear-up: {str(e)[:120]}"] + [""] * 8)
            continue
        wall = time.perf_counter() - t0
        rep = result.report
        err = model_errors(result, config)
        plan, dog, gap = rep["plan"], rep["littledog"], rep["gap"]
        phases = dog["phases"]
        rows.append(
            [
                str(seed),
                f"{plan['wall_s']:.1f} s, {plan['duration']:.2f} s long",
                f"{dog['max_front_foot_height']:.3f}",
                f"{gap['body_pitch_at_plan_end (3-D minus sagittal)']:+.4f}",
                f"{gap['front_foot_height_at_plan_end (3-D minus sagittal)']:+.4f}",
                *(f"{phases[p]['max_torque_ratio']:.2f}" for p in ("weight_shift", "rear_up")),
                f"{phases['after']['max_torque_ratio']:.2f}",
                f"{np.median(err['pinned']):.3f} / {np.median(err['rolling']):.3f}",
                f"{dog['fell']} ({wall:.0f} s)",
            ]
        )
    applied = apply_settings(RearUpConfig(), overrides, strict=False)
    return (
        settings_text(applied)
        + "Per seed: the plan (search wall, motion), the 3-D run's highest front foot, its gap to "
        "the template's own re-simulation at the plan's end (body pitch, rad; front-foot "
        "height, m), the servos' largest demand against the limit per phase (the command of "
        "each plant step's start against the state at its end; 'after' is the landing and "
        "hold), and how well each template model predicts the 3-D robot's passive acceleration "
        "(median relative error over 8 instants of the rear-up, pinned / rolling back feet; "
        "`rear_up.rolling.passive_acceleration_errors`).\n\n"
        + results.table(
            [
                "seed",
                "plan",
                "max front foot, m",
                "pitch gap",
                "foot gap",
                "weight shift",
                "rear up",
                "after",
                "model error pinned / rolling",
                "fell (wall)",
            ],
            rows,
        )
    )


def rear_up_section(seed: int, overrides: dict[str, object] | None = None) -> str:
    base = RearUpConfig()
    config = dataclasses.replace(base, planner=dataclasses.replace(base.planner, seed=seed))
    applied = apply_settings(config, overrides or {}, strict=False)
    t0 = time.perf_counter()
    result = run_rear_up(config)
    wall = time.perf_counter() - t0
    err = model_errors(result, config)
    rep = result.report
    plan, dog, sag = rep["plan"], rep["littledog"], rep["sagittal"]
    rows = [
        ["search", f"{plan['wall_s']:.2f} s wall, {plan['nodes_simulated']} nodes", ""],
        ["rear-up motion (plan)", f"{plan['duration']:.2f} s", ""],
        [
            "max front-foot height, m",
            f"{dog['max_front_foot_height']:.3f}",
            f"{sag['max_front_foot_height']:.3f}",
        ],
        [
            "max body pitch nose-up, rad",
            f"{dog['max_body_pitch']:.3f}",
            f"{sag['max_body_pitch']:.3f}",
        ],
        [
            "max back-foot slip (centre), m",
            f"{dog['max_back_foot_slip']:.4f}",
            f"{sag['max_back_foot_slip']:.4f}"
            + (" (pinned)" if sag["back_foot_pinned"] else " (rolling)"),
        ],
        ["of which sliding, m", f"{dog['max_back_foot_sliding']:.4f}", ""],
        ["lowest point of the body mesh, m", f"{dog['min_body_geometry_height']:.3f}", ""],
        ["fell", str(dog["fell"]), str(sag["fell"])],
        [
            "passive-acceleration error of the template model (median), pinned / rolling",
            "",
            f"{np.median(err['pinned']):.3f} / {np.median(err['rolling']):.3f}",
        ],
        ["whole pipeline wall, s", f"{wall:.1f}", ""],
    ]
    phases = [
        [
            name,
            f"{p['max_joint_torque']:.2f}",
            f"{p['max_torque_ratio']:.2f}",
            f"{p['time_fraction_saturated']:.3f}",
        ]
        for name, p in dog["phases"].items()
    ]
    return (
        settings_text(applied)
        + f"Seed {seed}; the 3-D robot (discrete plant, SAP contact, actuator PD + the plan's "
        "feedforward) against the sagittal template's open-loop re-simulation.\n\n"
        + results.table(["", "3-D robot", "sagittal template"], rows)
        + "\n\nThe servos' demanded torque per phase (PD + feedforward, before the plant clamps "
        "it at the effort limit, at every plant step: the command of the step's start against "
        "the state at its end, as SAP applies the PD; 'after' is the landing and hold):\n\n"
        + results.table(["phase", "max N m", "max / limit", "share of samples saturated"], phases)
    )


def step_section(
    seeds: list[int],
    steps: list[tuple[float, float]],
    overrides: dict[str, object] | None = None,
) -> str:
    rows, demand = [], []
    one_seed = len(seeds) == 1
    for (height, x_edge), seed in ((hx, s) for hx in steps for s in seeds):
        # One seed: the next ones are tried if it finds no plan; several: each on its own.
        config = step_config(height, x_edge, seed, None if one_seed else 0)
        apply_settings(config, overrides or {}, strict=False)
        t0 = time.perf_counter()
        try:
            result = run_step_up(config)
        except (NoPathFoundError, TspflError) as e:
            rows.append(
                [f"{height:.2f}", f"{x_edge:.2f}", f"no step-up: {str(e)[:160]}"] + [""] * 7
            )
            continue
        wall = time.perf_counter() - t0
        dog, plan = result.report["littledog"], result.report["plan"]
        front = [dog["feet"][leg] for leg in ("front_left", "front_right")]
        gap = passive_gap(result)
        rows.append(
            [
                f"{height:.2f}",
                f"{x_edge:.2f}",
                f"seed {plan['seed']}, {plan['wall_s']:.1f} s, {plan['depth']} steps",
                f"{min(f['past_edge'] for f in front):.3f}",
                f"{max(abs(f['height_above_top']) for f in front):.4f}",
                "yes" if dog["front_feet_on_step"] else "no",
                f"{gap:+.3f}",
                f"{dog['min_body_step_clearance']:.3f}",
                str(dog["fell"]),
                f"{wall:.1f}",
            ]
        )
        demand.append(
            [f"{height:.2f}", str(plan["seed"])]
            + [f"{dog['phases'][p]['max_demand_ratio']:.2f}" for p in PHASES if p in dog["phases"]]
        )
    which = (
        f"Seed {seeds[0]} (then the next seeds if it finds no plan)"
        if one_seed
        else f"Seeds {', '.join(map(str, seeds))}, each on its own (no restarts)"
    )
    return (
        settings_text(overrides or {}) + f"{which}; the step's near face x_edge m "
        "ahead of the back feet. Front feet: their spheres' least distance past the edge and "
        "largest distance from the top at the end; passive gap: the 3-D robot's passive angle "
        "(back-foot joint, seen as the template's) at the plan's end minus the plan's; body: the "
        "least signed distance (Drake) of the body mesh's hull to the step over the run.\n\n"
        + results.table(
            [
                "height, m",
                "x_edge, m",
                "plan",
                "front feet past edge, m",
                "front feet off the top, m",
                "front feet on step",
                "passive gap at plan end, rad",
                "body to step, m",
                "fell",
                "wall, s",
            ],
            rows,
        )
        + "\n\nThe servos' largest demanded torque against the effort limit, per phase (every "
        "plant step: the command of the step's start against the state at its end, as SAP "
        "applies the PD; equal to Drake's net actuation wherever within the limit):\n\n"
        + results.table(["height, m", "seed", *[p.replace("_", " ") for p in PHASES]], demand)
    )


#: Parts of the step-up's config that only the 3-D run reads (the search does not depend on
#: them), so ``--vary`` can run one plan with each value. plan_step_up's acceptance of a plan
#: (its landing and body shift exist) reads ``execution.stop_time`` and ``drop.settle``, so a
#: varied value of those can leave a row without a run.
RUN_ONLY_PARTS = ("execution", "drop")


def parse_vary(text: str) -> tuple[str, list[float]]:
    """``part.field=v1,v2,...`` of a run-only part (:data:`RUN_ONLY_PARTS`)."""
    key, _, values = text.partition("=")
    if key.split(".")[0] not in RUN_ONLY_PARTS or not values:
        raise SystemExit(f"--vary wants part.field=v1,v2,... of {RUN_ONLY_PARTS}, got {text!r}")
    try:
        out = [float(v) for v in values.split(",")]
    except ValueError:
        raise SystemExit(f"--vary wants numbers after '=', got {text!r}") from None
    for v in out:
        parse_overrides([f"{key}={v}"])  # refuses a field the config lacks or a bad value
    return key, out


def passive_gap(result) -> float:
    """A step-up run's passive angle (the 3-D state seen as the template's) at the plan's end,
    minus the plan's own, rad."""
    t_end = result.motion.phases["rear_up"][1]
    k = int(np.argmin(np.abs(result.t - t_end)))
    return sagittal_state_of_littledog(result.plant, result.x[k])[0] - result.plan.x[-1, 0]


def vary_section(
    seeds: list[int],
    steps: list[tuple[float, float]],
    key: str,
    values: list[float],
    overrides: dict[str, object] | None = None,
) -> str:
    """One plan per step and seed, run on the 3-D robot once per value of ``key``."""
    rows = []
    for (height, x_edge), seed in ((hx, s) for hx in steps for s in seeds):
        config = step_config(height, x_edge, seed, 0)
        apply_settings(config, overrides or {}, strict=False)
        try:
            plan = plan_step_up(config)
        except (NoPathFoundError, TspflError) as e:
            rows.append([f"{height:.2f}", str(seed), f"no step-up: {str(e)[:120]}"] + [""] * 6)
            continue
        for value in values:
            run_config = copy.deepcopy(config)
            apply_settings(run_config, {key: value})
            try:
                result = run_step_up(run_config, step_plan=plan)
            except TspflError as e:
                rows.append([f"{height:.2f}", str(seed), f"{value:g}", f"no run: {e}"] + [""] * 5)
                continue
            dog = result.report["littledog"]
            ph = dog["phases"]
            worst = max(ph, key=lambda p: ph[p]["max_demand_ratio"])
            rows.append(
                [
                    f"{height:.2f}",
                    str(seed),
                    f"{value:g}",
                    f"{ph['landing']['max_demand_ratio']:.2f}",
                    f"{ph[worst]['max_demand_ratio']:.2f} ({worst.replace('_', ' ')})",
                    f"{passive_gap(result):+.3f}",
                    "yes" if dog["front_feet_on_step"] else "no",
                    f"{dog['min_body_step_clearance']:.3f}",
                    str(dog["fell"]),
                ]
            )
    return (
        settings_text(overrides or {})
        + f"One plan per step and seed (no restarts), run on the 3-D robot with each value of "
        f"`{key}` (a setting the plan does not read). Demand: the servos' largest demanded "
        "torque against the effort limit (every plant step, as SAP applies the PD); passive gap: "
        "the 3-D robot's passive angle at the plan's end minus the plan's.\n\n"
        + results.table(
            [
                "height, m",
                "seed",
                key,
                "landing demand",
                "largest demand (phase)",
                "passive gap at plan end, rad",
                "front feet on step",
                "body to step, m",
                "fell",
            ],
            rows,
        )
    )


def bound_section(
    seeds, strides: int, reach: float, overrides, *, shift_speed=None, com_inset=None
) -> str:
    """The rocking bound per seed: strides done, fell, distance and speed, the servos' largest
    demand per phase over all halves, the lowest lift, planning and run wall time."""
    rows = [
        "| seed | strides | fell | distance, cm | stepped, cm | strides' time, s | speed, mm/s "
        "| body lengths/s | demand: shift, lift, landing | lowest lift, mm | plan wall, s "
        "| run wall, s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for seed in seeds:
        config = BoundConfig(strides=strides, reach=reach)
        if shift_speed is not None:
            config.shift_speed = shift_speed
        if com_inset is not None:
            config.com_inset = com_inset
        config.planner = dataclasses.replace(config.planner, seed=seed)
        apply_settings(config, overrides)
        start = time.perf_counter()
        try:
            r = run_bound(config).report
        except TspflError as e:
            rows.append(f"| {seed} | failed: {str(e)[:120]} | | | | | | | | | | |")
            continue
        wall = time.perf_counter() - start
        demand = [
            max(h["max_demand_ratio"][p] for h in r["halves"])
            for p in ("weight_shift", "lift", "landing")
        ]
        lift = min(h["lifted_feet_max_height"] for h in r["halves"])
        if r["strides"]:
            walked = (
                f"{100 * r['distance_m']:.1f} | {100 * r['stepped_m']:.1f} | "
                f"{r['strides_duration_s']:.1f} | {1000 * r['speed_m_per_s']:.2f} | "
                f"{r['speed_body_lengths_per_s']:.4f}"
            )
        else:
            walked = "- | - | - | - | -"
        rows.append(
            f"| {seed} | {r['strides']} | {r['fell']} | {walked} | "
            + ", ".join(f"{d:.2f}" for d in demand)
            + f" | {1000 * lift:.1f} | {r['planning_wall_s']:.2f} | {wall:.1f} |"
        )
    defaults = BoundConfig()
    speed = defaults.shift_speed if shift_speed is None else shift_speed
    inset = defaults.com_inset if com_inset is None else com_inset
    head = (
        f"{strides} strides of the rocking bound (no flight phase), reach {reach} m, "
        f"shift_speed {speed} m/s, com_inset {inset} m. "
        f"{settings_text(overrides)}Distance: the four feet's mean advance over the strides "
        "completed before any fall, of it stepped: while off the ground (the rest rolled or "
        "slid); body lengths from the body mesh's outline; demand: the servos' largest over "
        "all halves, a fall included.\n\n"
    )
    return head + "\n".join(rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="planner seed")
    ap.add_argument("--section", choices=("rear_up", "step", "bound", "all"), default="all")
    ap.add_argument("--strides", type=int, default=3, help="bound section: strides")
    ap.add_argument("--reach", type=float, default=0.02, help="bound section: reach, m")
    ap.add_argument("--shift-speed", type=float, help="bound section: shift_speed, m/s")
    ap.add_argument("--com-inset", type=float, help="bound section: com_inset, m")
    ap.add_argument(
        "--steps",
        default="0.06:0.24,0.08:0.24,0.10:0.24,0.12:0.26",
        help="step height:x_edge pairs, m",
    )
    ap.add_argument("--seeds", help="comma-separated seeds, each run on its own")
    ap.add_argument(
        "--set", action="append", default=[], metavar="PART.FIELD=VALUE", help="config override"
    )
    ap.add_argument("--tag", help="appended to the sections' names")
    ap.add_argument(
        "--vary",
        metavar="PART.FIELD=V1,V2",
        help="step section: one plan per step and seed, run with each value of a run-only field",
    )
    results.add_arguments(ap)
    args = ap.parse_args(argv)
    page = results.page_from_args(ap, args)
    overrides = parse_overrides(args.set)
    if args.vary and args.section != "step":
        raise SystemExit("--vary is for --section step")
    vary = parse_vary(args.vary) if args.vary else None
    seeds = [int(v) for v in args.seeds.split(",")] if args.seeds else [args.seed]
    suffix = f"/{args.tag}" if args.tag else ""
    if args.section == "bound":
        body = bound_section(
            seeds,
            args.strides,
            args.reach,
            overrides,
            shift_speed=args.shift_speed,
            com_inset=args.com_inset,
        )
        print(body)
        title = "LittleDog's rocking bound" + (f" ({args.tag})" if args.tag else "")
        results.write_section(page, BOUND_SECTION + suffix, title, body)
        return
    if args.section in ("rear_up", "all"):
        if len(seeds) == 1:
            body = rear_up_section(seeds[0], overrides)
        else:
            body = rear_up_seeds_section(seeds, overrides)
        print(body)
        title = "LittleDog rears up" + (f" ({args.tag})" if args.tag else "")
        results.write_section(page, SECTION + suffix, title, body)
    if vary:
        key, values = vary
        steps = [tuple(float(v) for v in s.split(":")) for s in args.steps.split(",")]
        body = vary_section(seeds, steps, key, values, overrides)
        print(body)
        title = f"LittleDog climbs a step: one plan, several {key}" + (
            f" ({args.tag})" if args.tag else ""
        )
        results.write_section(page, SECTION + "/step/vary" + suffix, title, body)
        return
    if args.section in ("step", "all"):
        steps = [tuple(float(v) for v in s.split(":")) for s in args.steps.split(",")]
        body = step_section(seeds, steps, overrides=overrides)
        print(body)
        name = STEP_SECTION + suffix
        title = "LittleDog climbs a step" + (f" ({args.tag})" if args.tag else "")
        results.write_section(page, name, title, body)


if __name__ == "__main__":
    main()
