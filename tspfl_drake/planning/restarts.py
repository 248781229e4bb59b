"""Restarts: a search with the next seeds until one is accepted, serially or in processes.

:func:`plan_swingup_with_restarts` tries ``config.seed``, then the next ``restarts`` seeds;
``accept`` (Drake's verdict, e.g.) judges each plan found, and the lowest accepted seed wins
whether the seeds run one after another or in a pool of processes, so the outcome never
depends on timing.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context

import numba

from tspfl_drake.errors import NoPathFoundError
from tspfl_drake.planning.config import PlannerConfig
from tspfl_drake.planning.plan import plan_from_search
from tspfl_drake.planning.problem import SearchResult
from tspfl_drake.planning.resim import verify
from tspfl_drake.planning.swingup import plan_swingup, swingup_meta
from tspfl_drake.values import is_int_like

#: Diagnostics kept per failed attempt of :func:`plan_swingup_with_restarts`.
FAILURE_KEYS = (
    "depth_reached",
    "nodes_simulated",
    "rejected_torque",
    "rejected_joint_limit",
    "min_angle_error",
    "upright_distance_fraction",
    "growth_rejected",
)


def check_restarts(restarts) -> int:
    """``restarts`` as an int; raises ``ValueError`` unless it is a non-negative integer."""
    if not is_int_like(restarts) or restarts < 0:
        raise ValueError(f"restarts must be a non-negative integer, got {restarts!r}")
    return int(restarts)


def drake_accept(plant, *, spec=None, model=None, start=None, meta=None):
    """An ``accept`` for :func:`plan_swingup_portfolio` that takes a plan only if Drake's
    re-simulation passes it at every accuracy of ``VERIFY_ACCURACIES``, with the goal the plan
    records (:func:`~tspfl_drake.planning.resim.verify`), and says why it rejects one.

    Args:
      plant: the plant searched on.
      spec, model, start: what :func:`~tspfl_drake.planning.swingup.swingup_meta` records:
        the pendulum ``spec``, or the model file ``model``; the start if not hanging at rest.
      meta: more entries for each plan's meta (e.g. the preset).
    Returns:
      ``(accept, judged)``: ``judged[seed]`` is ``(plan, verification)`` of every plan found.
    """
    judged = {}

    def accept(c, result):
        if model is None:
            plan_meta = swingup_meta(c, result, spec, start=start)
        else:
            plan_meta = swingup_meta(c, result, model=model, plant=plant, start=start)
        plan = plan_from_search(plant, result, meta={**plan_meta, **(meta or {})})
        verdict = verify(plant, plan)
        judged[c.seed] = plan, verdict
        return True if verdict.passed else f"Drake's re-simulation {verdict.failure_reason()}"

    return accept, judged


def plan_swingup_with_restarts(
    plant,
    config: PlannerConfig,
    restarts: int,
    **options,
):
    """:func:`plan_swingup` with ``config.seed``, then the next ``restarts`` seeds
    (:func:`plan_swingup_portfolio` over those configs; ``options`` are its keywords).

    Returns:
      ``(result, config_used, failures)``: ``result`` is None if every seed failed; each
      failure is a dict with ``seed``, ``message`` and the :data:`FAILURE_KEYS` statistics.
    """
    restarts = check_restarts(restarts)
    configs = [replace(config, seed=config.seed + a) for a in range(restarts + 1)]
    return plan_swingup_portfolio(plant, configs, **options)


def plan_swingup_portfolio(
    plant,
    configs,
    *,
    progress_for: Callable[[PlannerConfig], Callable | None] | None = None,
    on_failure: Callable[[PlannerConfig, NoPathFoundError], None] | None = None,
    accept: Callable[[PlannerConfig, SearchResult], bool] | None = None,
    jobs: int = 1,
    make_plant: Callable[[], object] | None = None,
    start=None,
):
    """:func:`plan_swingup` with each config of ``configs`` in turn (seeds, algorithms or
    presets: a portfolio), until one's plan is accepted; the first accepted in list order wins.

    Args:
      progress_for: called with each attempt's config; returns its ``progress`` callback
        (serial runs only: a search in another process reports nothing until it ends).
      on_failure: called with the config and the error of each failed attempt.
      accept: judges a plan found (e.g. Drake's re-simulation passes it): True accepts it;
        False, or a string saying why, rejects it. A rejected plan is a failure (listed in
        ``failures``) and the next config is tried. If none is accepted, the first plan found
        is returned all the same (None only if no config found one), its rejection still
        among the failures.
      start: the state every attempt plans from (:func:`plan_swingup`'s ``start``).
      jobs: processes to search in. With more than one, the configs are searched at once in a
        ``concurrent.futures.ProcessPoolExecutor`` (spawned, one thread each, in list order),
        each process building its own plant with ``make_plant`` (picklable, e.g.
        ``functools.partial(make_pendulum_plant, spec)``: nothing from pydrake crosses a
        process). The outcome is the serial one, whatever the timing: results are judged in
        list order (``accept`` and ``on_failure`` run here), the first accepted wins, and the
        processes still searching later configs are stopped.
    Returns:
      ``(result, config_used, failures)``: ``result`` is None if every config failed; each
      failure is a dict with ``seed``, ``algorithm``, ``message`` and the :data:`FAILURE_KEYS`
      statistics.
    """
    if not is_int_like(jobs) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    configs = list(configs)
    if not configs:
        raise ValueError("plan_swingup_portfolio needs at least one config")
    pool = None
    if jobs > 1 and len(configs) > 1:
        if make_plant is None:
            raise ValueError("jobs > 1 needs make_plant: each process builds its own plant")
        # Spawned, not forked: the parent's pydrake and numba threads do not survive a fork.
        pool = ProcessPoolExecutor(int(min(jobs, len(configs))), mp_context=get_context("spawn"))
        futures = [pool.submit(_search_in_process, make_plant, c, start) for c in configs]
        outcomes = (f.result() for f in futures)
    else:
        outcomes = (
            _search_seed(plant, c, progress_for(c) if progress_for else None, start)
            for c in configs
        )
    failures, fallback = [], None
    try:
        for i, (c, (result, message, stats)) in enumerate(zip(configs, outcomes)):
            verdict = True if result is None or accept is None else accept(c, result)
            if result is not None and not isinstance(verdict, str) and bool(verdict):
                return result, c, failures
            if result is not None:
                message = "the plan found was not accepted"
                if isinstance(verdict, str) and verdict:
                    message += f": {verdict}"
                fallback = fallback or (result, c)
            failures.append(
                dict(
                    seed=c.seed,
                    algorithm=getattr(c, "algorithm", "tree"),
                    message=message,
                    **{k: stats.get(k) for k in FAILURE_KEYS},
                )
            )
            rest = configs[i + 1 :]
            # Every child of the start broke a limit: the seed only orders pruning, which never
            # came, so the other seeds of this config fail the same way.
            stuck = bool(rest) and _stuck_at_the_start(message, stats)
            stuck = stuck and all(replace(d, seed=c.seed) == c for d in rest)
            if stuck:
                message += (
                    f"; that does not depend on the seed, so seeds {rest[0].seed}.."
                    f"{rest[-1].seed} were not tried"
                )
                failures[-1]["message"] = message
            if on_failure:
                on_failure(c, NoPathFoundError(message, stats))
            if stuck:
                break
    finally:
        if pool is not None:
            _stop(pool, futures)
    if fallback is not None:
        return (*fallback, failures)
    return None, configs[0], failures


def _stuck_at_the_start(message, stats) -> bool:
    """The tree failed at depth 1 because every child of the start broke a limit."""
    return stats.get("depth_reached") == 1 and "every child at depth 1" in str(message)


def _search_seed(plant, config, progress=None, start=None):
    """One attempt as plain data: ``(result, None, stats)`` or ``(None, message, stats)``."""
    try:
        result = plan_swingup(plant, config, progress=progress, start=start)
    except NoPathFoundError as e:  # its stats do not survive pickling: sent as data
        return None, str(e), e.stats
    return result, None, result.stats


def _search_in_process(make_plant, config, start=None):
    """:func:`_search_seed` in a pool process, on one thread: the pool's processes are the
    parallelism (the kernel's results do not depend on its thread count)."""
    numba.set_num_threads(1)
    return _search_seed(make_plant(), config, start=start)


def _stop(pool: ProcessPoolExecutor, futures) -> None:
    """Cancels the queued searches and ends the running ones (no public API before Python
    3.14's ``terminate_workers``; a search holds no resource worth a clean exit)."""
    for f in futures:
        f.cancel()
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)
