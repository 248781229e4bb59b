"""Sweeps over seeds, patterns and settings on Dask (``tspfl sweep``): the sweep file and its
tasks, the task a worker runs, results.csv appended row by row, the runner (a local cluster of
one process per core, or any scheduler) and the report. Imports every layer below it.

The names below are loaded from their modules on first use (PEP 562), not when the package is
imported: a worker process that unpickles a task function imports this package first, and needs
neither the report's plotting, the sweep file's scenario checks nor the runner's client code to
run one task.
"""

import importlib

#: Each public name and the module of this package that defines it.
_EXPORTS = {
    "COLUMNS": "task",
    "GridAxis": "schema",
    "Sweep": "schema",
    "SweepExecution": "schema",
    "SweepPlanner": "schema",
    "SweepRun": "runner",
    "default_out": "runner",
    "expand": "schema",
    "load": "schema",
    "probe_scheduler": "runner",
    "read_rows": "results_file",
    "run_sweep": "runner",
    "run_task": "task",
    "summarize": "report",
    "summary_markdown": "report",
    "sweep_client": "runner",
    "wilson_interval": "report",
    "write_report": "report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
