"""The README and docs/ as a new user meets them: every Python block runs on its own, every
relative link resolves, the README stays a front door, and .ci/run runs its test command."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.M | re.S)


#: Written on the line before a block whose run takes tens of seconds (a whole plan + catch):
#: it runs with the slow checks (``-m slow``), not in the default run.
SLOW_BLOCK = "<!-- test: slow -->"


def _blocks():
    for page in PAGES:
        text = page.read_text()
        for i, m in enumerate(BLOCK.finditer(text)):
            line = text[: m.start()].count("\n") + 1
            slow = text[: m.start()].rstrip("\n").endswith(SLOW_BLOCK)
            marks = [pytest.mark.slow] if slow else []
            yield pytest.param(m.group(1), id=f"{page.relative_to(ROOT)}:{line}", marks=marks), i


BLOCKS = [p for p, _ in _blocks()]


def test_there_are_python_blocks_to_check():
    assert len(BLOCKS) >= 5


@pytest.mark.parametrize("code", BLOCKS)
def test_python_block_runs_on_its_own(code, tmp_path):
    """In a fresh interpreter, in an empty folder: nothing from an earlier block or the
    checkout's working directory is there to lean on."""
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]


def test_relative_links_resolve():
    link = re.compile(r"\]\(([^)#\s]+)(#[^)]*)?\)")
    for page in PAGES + [ROOT / "models" / "README.md"]:
        for target, _ in link.findall(page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(ROOT)}: {target}"


def test_readme_is_a_front_door_and_ci_runs_its_test_command():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    quick = readme[readme.index("## Quickstart") :]
    commands = re.search(r"```bash\n(.*?)\n(.*?)\n```", quick, re.S)
    install, tests = commands.group(1), commands.group(2)
    assert install.endswith(".venv/bin/tspfl") and "pip install -e '.[test]'" in install
    ci = (ROOT / ".ci" / "run").read_text()
    assert tests in ci, f"{tests!r} is not what .ci/run runs"
    for package in ("chromium", "graphviz"):
        assert package in readme and package in ci
