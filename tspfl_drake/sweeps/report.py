"""A sweep's report, from its results.csv alone (``tspfl sweep --report DIR``): the success rate
of each configuration with its Wilson score interval, the median and 90th-percentile wall time;
a figure of the success rate against the swept parameter and one of the wall times.

A configuration is the rows that share :data:`~tspfl_drake.sweeps.task.CONFIG_COLUMNS` (all but
the seed). Its success rate counts every row: a killed or failed task is a failure. Wall times
are those of the tasks that ran to the end (status ``done``), found a plan or not. The Wilson
interval is used because success rates near 0 or 1 over a few seeds are the rule here, where the
normal approximation's interval leaves [0, 1] or collapses to a point.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from tspfl_drake.errors import SweepError  # noqa: E402
from tspfl_drake.files import atomic_write, save_figure  # noqa: E402
from tspfl_drake.sweeps.results_file import read_rows  # noqa: E402
from tspfl_drake.sweeps.task import CONFIG_COLUMNS  # noqa: E402

#: The two-sided 95 % normal quantile.
Z95 = 1.959963984540054

#: What the report writes into the results folder.
REPORT_FILES = ("report.md", "success.png", "wall_times.png")

#: Configuration columns that hold numbers (the figure's x axis when they are swept).
_NUMERIC = ("torque_limit", "mass_scale")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate ``successes / n`` (95 % by default);
    ``(0, 1)`` for ``n = 0``."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be within 0..{n}, got {successes}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _float(text: str) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def params_of(text: str) -> dict[str, str]:
    """The params column (``"branching=4;alpha=0.8"``) as a dict of strings."""
    return dict(item.split("=", 1) for item in text.split(";") if "=" in item)


def _sort_key(config: tuple[str, ...]):
    return tuple((0, v, "") if (v := _float(c)) is not None else (1, 0.0, c) for c in config)


def summarize(rows: list[dict]) -> list[dict]:
    """One dict per configuration, in a fixed order (not the order tasks finished): the
    configuration's columns, ``tasks``, ``successes``, ``rate``, ``low``/``high`` (the Wilson
    95 % interval), ``verified``, ``found``, ``failed_runs`` (killed or error),
    ``median_wall_s`` and ``p90_wall_s`` (None without a finished task)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[c] for c in CONFIG_COLUMNS), []).append(r)
    summary = []
    for config in sorted(groups, key=_sort_key):
        rs = groups[config]
        n, k = len(rs), sum(r["success"] == "True" for r in rs)
        low, high = wilson_interval(k, n)
        walls = [w for r in rs if r["status"] == "done" and (w := _float(r["wall_s"])) is not None]
        summary.append(
            dict(
                zip(CONFIG_COLUMNS, config),
                tasks=n,
                successes=k,
                rate=k / n,
                low=low,
                high=high,
                verified=sum(r["verified"] == "True" for r in rs),
                found=sum(r["found"] == "True" for r in rs),
                failed_runs=sum(r["status"] in ("killed", "error") for r in rs),
                median_wall_s=float(np.median(walls)) if walls else None,
                p90_wall_s=float(np.percentile(walls, 90)) if walls else None,
            )
        )
    return summary


def swept(summary: list[dict]) -> list[str]:
    """The configuration columns, and the grid's parameters (``params:NAME``), that take more
    than one value."""
    names = [c for c in CONFIG_COLUMNS if c != "params" and len({s[c] for s in summary}) > 1]
    keys = dict.fromkeys(k for s in summary for k in params_of(s["params"]))
    names += [
        f"params:{k}" for k in keys if len({params_of(s["params"]).get(k) for s in summary}) > 1
    ]
    return names


def _value(s: dict, name: str) -> str:
    if name.startswith("params:"):
        return params_of(s["params"]).get(name[7:], "")
    return s[name]


def _shown(summary: list[dict]) -> list[str]:
    """Columns of the table: pattern and planner, and whatever else varies."""
    return ["pattern", "planner"] + [c for c in swept(summary) if c not in ("pattern", "planner")]


def _fmt(x, spec="{:.2f}") -> str:
    return "-" if x is None else spec.format(x)


def summary_markdown(summary: list[dict]) -> str:
    """The summary table (markdown)."""
    shown = _shown(summary)
    head = [
        *(c.replace("params:", "") for c in shown),
        "tasks",
        "success",
        "rate [95 % Wilson]",
        "verified",
        "found",
        "killed/error",
        "median wall s",
        "p90 wall s",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary:
        cells = [
            *(_value(s, c) or "-" for c in shown),
            s["tasks"],
            f"{s['successes']}/{s['tasks']}",
            f"{s['rate']:.2f} [{s['low']:.2f}, {s['high']:.2f}]",
            s["verified"],
            s["found"],
            s["failed_runs"],
            _fmt(s["median_wall_s"]),
            _fmt(s["p90_wall_s"]),
        ]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def plot_success(summary: list[dict], path) -> Path:
    """Success rate with its Wilson interval against the first swept numeric parameter (a line
    per combination of the others), else one bar per configuration."""
    names = swept(summary)
    numeric = [
        n
        for n in names
        if (n in _NUMERIC or n.startswith("params:"))
        and all(_float(_value(s, n)) is not None for s in summary)
    ]
    fig, ax = plt.subplots(figsize=(7, 4))
    if not summary:
        ax.text(0.5, 0.5, "no rows yet", ha="center", va="center", transform=ax.transAxes)
    elif numeric:
        x_name = numeric[0]
        others = [n for n in names if n != x_name]
        lines: dict[tuple, list[dict]] = {}
        for s in summary:
            lines.setdefault(tuple(_value(s, n) for n in others), []).append(s)
        for label, ss in lines.items():
            ss = sorted(ss, key=lambda s: _float(_value(s, x_name)))
            x = [_float(_value(s, x_name)) for s in ss]
            rate = np.array([s["rate"] for s in ss])
            err = [rate - [s["low"] for s in ss], [s["high"] for s in ss] - rate]
            text = ", ".join(f"{n.replace('params:', '')} {v}" for n, v in zip(others, label))
            ax.errorbar(x, rate, yerr=err, marker="o", capsize=3, label=text or None)
        ax.set_xlabel(x_name.replace("params:", ""))
        if all(float(_value(s, x_name)).is_integer() for s in summary):
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if others:
            ax.legend(fontsize=8)
    else:
        shown = [n for n in _shown(summary) if len({_value(s, n) for s in summary}) > 1]
        shown = shown or ["pattern", "planner"]
        labels = ["\n".join(_value(s, n) for n in shown) for s in summary]
        rate = np.array([s["rate"] for s in summary])
        err = [rate - [s["low"] for s in summary], [s["high"] for s in summary] - rate]
        ax.bar(range(len(summary)), rate, yerr=err, capsize=4, color="tab:blue", alpha=0.8)
        ax.set_xticks(range(len(summary)), labels, fontsize=8)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("success rate (95 % Wilson interval)")
    ax.set_title(f"success over {sum(s['tasks'] for s in summary)} tasks")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_wall_times(rows: list[dict], path) -> Path:
    """Histogram of the finished tasks' wall times, stacked by success, with median and p90."""
    done = [r for r in rows if r["status"] == "done" and _float(r["wall_s"]) is not None]
    ok = [_float(r["wall_s"]) for r in done if r["success"] == "True"]
    bad = [_float(r["wall_s"]) for r in done if r["success"] != "True"]
    fig, ax = plt.subplots(figsize=(7, 4))
    if done:
        walls = ok + bad
        bins = np.linspace(0.0, max(walls) * 1.02 + 1e-9, min(40, max(5, len(walls) // 2)) + 1)
        ax.hist(
            [ok, bad],
            bins=bins,
            stacked=True,
            label=["success", "failure"],
            color=["tab:green", "tab:red"],
        )
        for q, style in ((50, "-"), (90, "--")):
            v = float(np.percentile(walls, q))
            ax.axvline(
                v, color="k", ls=style, lw=1, label=f"{'median' if q == 50 else 'p90'} {v:.2f} s"
            )
        ax.legend(fontsize=8)
    else:
        ax.text(
            0.5, 0.5, "no task ran to the end", ha="center", va="center", transform=ax.transAxes
        )
    ax.set_xlabel("task wall time [s]")
    ax.set_ylabel("tasks")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"wall time of {len(done)} finished tasks")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def write_report(out) -> list[Path]:
    """Reads ``out/results.csv`` and writes :data:`REPORT_FILES` into ``out`` (each atomically);
    returns their paths.

    Raises:
      SweepError: ``out`` holds no results.csv, or it is not a sweep's.
    """
    out = Path(out)
    results = out / "results.csv"
    if not results.is_file():
        raise SweepError(f"{out} holds no results.csv: run `tspfl sweep FILE --out {out}` first")
    rows = read_rows(results)
    summary = summarize(rows)
    text = "\n".join(
        [
            f"# Sweep report: {out.name}",
            "",
            f"{len(rows)} tasks from `{results.name}`; success = Drake verified the plan (and "
            "the closed-loop run caught it, with an execution block); killed and failed tasks "
            "count as failures. Wall times are those of the tasks that ran to the end.",
            "",
            summary_markdown(summary) if summary else "(no rows yet)",
            "",
            "![success rate](success.png)",
            "",
            "![wall times](wall_times.png)",
            "",
        ]
    )
    paths = [atomic_write(out / "report.md", text)]
    paths.append(plot_success(summary, out / "success.png"))
    paths.append(plot_wall_times(rows, out / "wall_times.png"))
    return paths
