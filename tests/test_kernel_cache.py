"""numba's disk cache must not hand out machine code built from an older kernel source.

numba marks a cached function stale only when its own file changes; the kernel's row workers
(rows.py) inline and call functions of blocks.py and blocked.py, so an edit of blocks.py alone
(or an upgrade that changes only it) would leave them stale. dynamics/cache.py stamps every
kernel function with a digest of all the kernel's modules; these tests edit a copy of the
kernel and check that the edit takes effect on the next run.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from tspfl_drake.dynamics import cache, warmup

DYNAMICS = Path(cache.__file__).parent

# The copy is imported without the package's __init__ (which imports pydrake), as the compile
# helpers are (warmup.STUB_PACKAGES): the two packages are stubbed with the copy's paths.
_RUN = (
    warmup.STUB_PACKAGES
    + """
import numpy as np
from tspfl_drake.dynamics import cache, rows
prm = np.zeros((11, 2)); prm[0] = 1.0; prm[2] = 0.2; prm[4] = 0.1; prm[6] = 0.2; prm[8] = 0.05
q = np.array([[0.3, -0.2]]); v = np.array([[1.0, 2.0]]); out = np.zeros((1, 5))
rows._com_state_rows(0, 1, q, v, prm, np.zeros(7), out)
print(json.dumps(dict(energy=out[0, 0], installed=cache.INSTALLED)))
"""
)


def _energy(root: Path, numba_cache: Path) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(numba_cache))
    done = subprocess.run(
        [sys.executable, "-c", _RUN, str(root)], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_kernel_modules_share_one_cache_stamp():
    """Importing the kernel installs the stamp (a numba without the locator API would leave
    numba's per-file stamps, and this fails)."""
    from tspfl_drake.dynamics import blocks, collocation, rows

    assert cache.INSTALLED
    stamps = {
        f._cache._impl.locator.get_source_stamp()
        for f in (
            blocks._kinematics,
            blocks._pfl_solve,
            rows._integrate_rows,
            rows._pfl_rows,
            collocation._hs_defect_rows,
        )
    }
    assert stamps == {("tspfl_drake kernel sources", cache.sources_digest())}


def test_an_edit_of_a_callee_in_another_module_recompiles_its_callers(tmp_path):
    """The energy row worker (rows.py) calls the kinematics of blocks.py. After an edit of
    blocks.py alone that doubles the link rates, the next run's energy must change (numba alone
    would load the cached row worker, built from the old kinematics)."""
    root = tmp_path / "src"
    copy = root / "tspfl_drake" / "dynamics"
    copy.mkdir(parents=True)
    for f in DYNAMICS.glob("*.py"):
        shutil.copy2(f, copy / f.name)
    numba_cache = tmp_path / "numba"
    before = _energy(root, numba_cache)
    assert before["installed"]
    blocks = copy / "blocks.py"
    text = blocks.read_text()
    assert text.count("        w[_OM, i] = om\n") == 1
    blocks.write_text(text.replace("        w[_OM, i] = om\n", "        w[_OM, i] = 2.0 * om\n"))
    after = _energy(root, numba_cache)
    assert not np.isclose(after["energy"], before["energy"])
