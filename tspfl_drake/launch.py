"""The ``tspfl`` command's entry point: starts compiling the dynamics kernel, then loads Drake.

A fresh install has an empty numba cache, so the first swing-up compiles the kernel (seconds of
LLVM). :func:`main` starts that compilation in helper processes
(:func:`tspfl_drake.dynamics.warmup.start_compiling`) before it imports :mod:`tspfl_drake.cli`,
which loads pydrake and builds the plant: the two overlap instead of adding up. On later runs the
cache holds the kernel and no helper starts (the check costs about 0.1 s).

It imports the CLI inside a function, on purpose: importing it at module level would load Drake
before the compilation could start.
"""

from __future__ import annotations

import importlib
import sys

from tspfl_drake.dynamics.warmup import start_compiling

#: Commands whose work starts with the swing-up planner (None: the main job).
PLANNING_COMMANDS = (None, "swingup")


def _command(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names (the first word that is not an option), else None."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    help_only = any(a in ("-h", "--help") for a in argv)
    if _command(argv) in PLANNING_COMMANDS and not help_only:
        start_compiling()
    cli = importlib.import_module("tspfl_drake.cli")
    return cli.main(argv)


if __name__ == "__main__":
    sys.exit(main())
