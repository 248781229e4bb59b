"""Declarative experiments: the YAML files in ``diagrams/`` and the code that runs them.

A scenario file is read with ``pydrake.common.yaml.yaml_load_typed`` into
:class:`~tspfl_drake.scenarios.schema.Scenario`; its ``experiment`` is one of the tagged
variants (YAML tag ``!ClassName``)::

    name: swingup_PAAAA
    description: Fig. 6 - plan, track with TS-PFL, catch with LQR.
    experiment: !SwingupExperiment
      pattern: PAAAA
      mode: task
      balance: true
    record: {publish_period: 0.01}

``tspfl run FILE [--meshcat] [--html FILE] [--out DIR]`` runs one (:func:`run`);
``tspfl diagram FILE --out FILE.svg`` draws its Drake diagram (:func:`render_diagram`).
"""

from tspfl_drake.scenarios.builders import Built, build
from tspfl_drake.scenarios.checks import check_yaml_fields, load, load_planner_config
from tspfl_drake.scenarios.runner import render_diagram, run
from tspfl_drake.scenarios.schema import (
    BridgeSettings,
    LittleDogRearUpExperiment,
    Record,
    Scenario,
    Setpoint,
    SwingupExperiment,
    TaskTrackingExperiment,
)

__all__ = [
    "BridgeSettings",
    "Built",
    "LittleDogRearUpExperiment",
    "Record",
    "Scenario",
    "Setpoint",
    "SwingupExperiment",
    "TaskTrackingExperiment",
    "build",
    "check_yaml_fields",
    "load",
    "load_planner_config",
    "render_diagram",
    "run",
]
