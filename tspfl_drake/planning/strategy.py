"""The default strategy: what ``tspfl swingup PATTERN`` runs when no preset is chosen.

A user should not have to know which preset suits which chain. :func:`default_portfolio` picks
the settings from the chain's shape (links, passive joints, a model file) and returns a
*portfolio*: the configs to try in order (:func:`~tspfl_drake.planning.restarts.
plan_swingup_portfolio`), seeds ``seed``, ``seed + 1``, ... of that preset. The first config
whose plan Drake verifies wins, in list order, whether the configs run one after another or on
all cores at once, so the result depends on the seed only, never on timing. Presets stay for
experts (``--preset``).
"""

from __future__ import annotations

from dataclasses import replace

from tspfl_drake.planning.config import PlannerConfig
from tspfl_drake.robots.pendulum import validate_pattern

#: Configs in the default portfolio (seeds ``seed`` .. ``seed + DEFAULT_ATTEMPTS - 1``).
DEFAULT_ATTEMPTS = 8
#: A budget on a plan's growth of a start-state error (SearchConfig.growth_max) for plans that
#: must pass Drake's *open-loop* replay: Drake's open-loop verdict on PAPAP plans with G above
#: about 1e7 is decided by rounding (results.md ``bench_growth``). The default strategy does not
#: apply it: its plans are verified stabilized by their own gains (resim.verify), which G does
#: not decide, and the budget rejected most PAPAP goal paths.
OPEN_LOOP_GROWTH_MAX = 5e6
#: The default strategy's depth limit with three or more passive joints (16.5 s of motion): of
#: PAPAP seeds 0-9 the ``papap`` preset's 65 find a goal path for 2, 110 for 8.
DEFAULT_PAPAP_DEPTH = 110
#: The default strategy's integration with two passive joints (``diverse``), with three or
#: more (``papap``) and for 7 links or more (``long``), over the presets': the kept leaves and a
#: found path re-integrated with 25 RK4 sub-steps per Δt (the presets' 50 or 200, and 200) and
#: children screened with 3, 5 and 5 (their 5, 10 and 10). The presets' re-integration dates
#: from when Drake replayed plans open loop, where a chaotic plan's knots had to be exact to the
#: integrator's rounding; verify replays a plan stabilized by its own gains, and at 25 sub-steps
#: the largest correction it asks of PAPAP seeds 0-9's plans is 2e-6 N m (PAPAA's 1.4e-6, 10
#: links' 8e-6 of a bound of 8e-4), against a bound of 2e-4 (10 sub-steps: 4.5e-5). Measured on
#: seeds 0-9: all verified, PAPAP and PAPAA every seed at the first attempt (two PAPAP seeds
#: took the next seed before), in less time (with the goal screen of
#: ``ChainProblem.near_goal_interval``; wall times on docs/results.md,
#: ``bench_default/seeds/session39``).
DEFAULT_INTEGRATION = {
    "diverse": dict(leaf_substeps=25, refine_substeps=25, substeps=3),
    "papap": dict(leaf_substeps=25, refine_substeps=25, substeps=5),
    "long": dict(leaf_substeps=25, refine_substeps=25, substeps=5),
}


def default_preset(pattern: str, *, model_file: bool = False) -> str:
    """The preset for a chain of this pattern: ``model`` for a user's model file, ``long`` for
    7 links or more, ``papap`` with three or more passive joints, ``diverse`` with two, else
    ``tuned`` (the settings each was tuned for; see docs/planner.md)."""
    if model_file:
        return "model"
    pattern = validate_pattern(pattern)
    passive = pattern.count("P")
    if len(pattern) >= 7:
        return "long"
    if passive >= 3:
        return "papap"
    if passive == 2:
        return "diverse"
    return "tuned"


def default_portfolio(
    pattern: str,
    seed: int = 0,
    *,
    attempts: int = DEFAULT_ATTEMPTS,
    model_file: bool = False,
    **overrides,
) -> list[PlannerConfig]:
    """The default strategy's configs for ``pattern``, in the order they are judged.

    Args:
      seed: the first seed; the portfolio tries ``seed`` .. ``seed + attempts - 1``.
      attempts: how many configs (at least 1).
      model_file: the chain comes from a user's model file (the ``model`` preset).
      overrides: PlannerConfig fields over the chosen preset (e.g. from a config file); with
        the ``papap`` preset ``depth_limit`` defaults to :data:`DEFAULT_PAPAP_DEPTH`, and with
        it, ``diverse`` and ``long`` the sub-steps to :data:`DEFAULT_INTEGRATION`'s.
    Raises:
      ValueError: ``attempts`` below 1; PatternError: a bad pattern.
    """
    if not isinstance(attempts, int) or attempts < 1:
        raise ValueError(f"attempts must be a positive integer, got {attempts!r}")
    preset = default_preset(pattern, model_file=model_file)
    overrides = {**DEFAULT_INTEGRATION.get(preset, {}), **overrides}
    if preset == "papap":
        overrides = {"depth_limit": DEFAULT_PAPAP_DEPTH, **overrides}
    overrides = {**overrides, "pattern": pattern, "seed": seed}
    base = PlannerConfig.preset(preset, **overrides)
    base.validate()
    return [replace(base, seed=seed + k) for k in range(attempts)]
