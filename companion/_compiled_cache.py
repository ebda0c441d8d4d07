"""Where numba keeps the compiled kernels of flowpilot.

numba's on-disk cache is keyed by the source file of each compiled function only, so a kernel
that inlines a kernel of another module (the control tick inlines the field, the attitude
controller inlines the plant) would keep running stale code after that other module changed.
flowpilot therefore puts its cache in a directory named by a hash of all its modules that use
numba: any change to any of them starts a fresh cache.  A ``NUMBA_CACHE_DIR`` set by the user wins.

Imported (for its effect) by ``companion/__init__.py`` and ``sim/__init__.py`` before numba.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PACKAGES = ("companion", "sim")


def _sources_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for package in _PACKAGES:
        for path in sorted((root / package).glob("*.py")):
            source = path.read_bytes()
            if b"numba" in source and path.name != "_compiled_cache.py":  # the compiled modules
                h.update(path.name.encode())
                h.update(source)
    return h.hexdigest()[:16]


def is_warm() -> bool:
    """Whether compiled kernels for this checkout's sources are already on disk.

    numba files the kernels of a source file under a folder named by that file's directory (its
    absolute path, hashed), so another checkout of the same sources (a fresh clone) is cold even
    where the digest of the sources matches."""
    d = Path(os.environ.get("NUMBA_CACHE_DIR", ""))
    if not d.is_dir():
        return False
    try:
        from numba.core.caching import _CacheLocator
    except ImportError:  # another numba: any index at all
        return any(d.rglob("*.nbi"))
    root = Path(__file__).resolve().parent.parent
    for package in _PACKAGES:
        sub = d / _CacheLocator.get_suitable_cache_subpath(str(root / package / "__init__.py"))
        if not (sub.is_dir() and any(sub.glob("*.nbi"))):
            return False
    return True


def configure() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(base / "flowpilot-numba" / _sources_digest())


configure()
