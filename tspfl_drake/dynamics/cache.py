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
it (both its current names and the older ones with a leading underscore); if that changes, or
``NUMBA_CACHE_LOCATOR_CLASSES`` replaces numba's list, :func:`install` warns and leaves numba's
per-file stamps in place (:data:`INSTALLED` is then False, and a test fails).
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

from numba.core import caching, config

#: The modules whose compiled functions call one another (in this directory).
KERNEL_MODULES = ("blocks.py", "blocked.py", "rows.py", "general.py", "law.py", "collocation.py")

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


def _numba_locators():
    """numba's source-file locator classes (named with a leading underscore before numba 0.6x)
    and its list of locator classes to try."""

    def one(name):
        return getattr(caching, name, None) or getattr(caching, "_" + name)

    names = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    return tuple(one(n) for n in names), impl._locator_classes


def install() -> bool:
    """Puts the kernel's locators in front of numba's (once); returns whether they are there.
    Warns (RuntimeWarning) and leaves numba's per-file stamps if it cannot: a numba without
    these internals, or ``NUMBA_CACHE_LOCATOR_CLASSES`` set (numba then uses that list only)."""
    global INSTALLED
    if INSTALLED:
        return True
    why = None
    if getattr(config, "CACHE_LOCATOR_CLASSES", None):
        why = "NUMBA_CACHE_LOCATOR_CLASSES is set, and numba then tries only those locators"
    else:
        try:
            bases, classes = _numba_locators()
        except (ImportError, AttributeError) as e:
            why = f"this numba's caching module has no locator classes to extend ({e})"
    if why is not None:
        warnings.warn(
            f"tspfl_drake: {why}; a kernel module edited alone may leave its callers' cached "
            "machine code stale (clear the numba cache after changing the kernel)",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    _KernelStamp.stamp = sources_digest()
    ours = [
        type(f"Kernel{b.__name__.lstrip('_')}", (_KernelStamp, b), {"__module__": __name__})
        for b in bases
    ]
    classes[:0] = ours
    INSTALLED = True
    return True


__all__ = ["INSTALLED", "KERNEL_MODULES", "install", "sources_digest"]
