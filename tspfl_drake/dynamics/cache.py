"""numba's disk cache for the kernel, invalidated by a change to any of the kernel's modules.

numba keys a cached function on its own bytecode and marks a cache file stale when the source
file that defines the function changes, but not when a function it calls or inlines from
another file does: after an edit of ``blocks.py`` alone (or an upgrade that changes only it),
the row workers of ``rows.py`` would load machine code built from the old blocks, silently, or
with a changed workspace layout, out of bounds. :func:`install` makes every cache entry of the
kernel's modules carry one stamp, a digest of all of their sources together
(:data:`KERNEL_MODULES`), so a change to any of them recompiles each function that is used.

It adds locator classes in front of numba's own (they answer only for the kernel's files and
otherwise behave as numba's: ``NUMBA_CACHE_DIR``, then ``__pycache__`` beside the sources,
then the user-wide cache). This uses numba's ``caching`` module, which has no public API for
it; if that changes, :func:`install` leaves numba's per-file stamps in place
(:data:`INSTALLED` is then False, and a test fails).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

#: The modules whose compiled functions call one another (in this directory).
KERNEL_MODULES = ("blocks.py", "blocked.py", "rows.py", "general.py", "law.py")

_DIR = Path(__file__).resolve().parent


def sources_digest() -> str:
    """SHA-256 of the kernel modules' names and contents, in a fixed order."""
    h = hashlib.sha256()
    for name in KERNEL_MODULES:
        h.update(name.encode())
        h.update((_DIR / name).read_bytes())
    return h.hexdigest()


def _is_kernel_file(py_file) -> bool:
    try:
        p = Path(py_file).resolve()
    except (OSError, TypeError, ValueError):
        return False
    return p.parent == _DIR and p.name in KERNEL_MODULES


class _KernelStamp:
    """Locator mixin: a kernel module's functions carry the kernel's common stamp."""

    stamp = ""

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _is_kernel_file(py_file):
            return None
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return ("tspfl_drake kernel sources", _KernelStamp.stamp)


INSTALLED = False


def install() -> bool:
    """Puts the kernel's locators in front of numba's (once); returns whether they are there."""
    global INSTALLED
    if INSTALLED:
        return True
    try:
        from numba.core import caching

        bases = (
            caching.UserProvidedCacheLocator,
            caching.InTreeCacheLocator,
            caching.UserWideCacheLocator,
        )
        classes = caching.CacheImpl._locator_classes
    except (ImportError, AttributeError):
        return False
    _KernelStamp.stamp = sources_digest()
    ours = [type(f"Kernel{b.__name__}", (_KernelStamp, b), {"__module__": __name__}) for b in bases]
    classes[:0] = ours
    INSTALLED = True
    return True


__all__ = ["INSTALLED", "KERNEL_MODULES", "install", "sources_digest"]
