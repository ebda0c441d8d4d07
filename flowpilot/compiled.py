"""Where numba keeps the compiled kernels of flowpilot.

numba's on-disk cache is keyed by the source file of each compiled function only, so a kernel
that inlines a kernel of another module (the control tick inlines the field, the attitude
controller inlines the plant) would keep running stale code after that other module changed.
flowpilot therefore puts its cache in a directory named by a hash of all its modules that use
numba: any change to any of them starts a fresh cache.  A ``NUMBA_CACHE_DIR`` set by the user is
where these digest-named folders go.

Imported (for its effect) by ``companion/__init__.py`` and ``sim/__init__.py`` before numba.
Stands in :mod:`flowpilot` because both the companion and the simulator compile with it.
"""

from __future__ import annotations

import gc
import hashlib
import logging
import os
import threading
import time
from pathlib import Path
from typing import Callable

_PACKAGES = ("companion", "sim")
_NOTICE_AFTER_S = 1.0  # a warm cache loads in well under this; longer means compiling


def _compiled_modules() -> list[Path]:
    """The source files with numba kernels, in a fixed order."""
    root = Path(__file__).resolve().parent.parent
    return [path for package in _PACKAGES for path in sorted((root / package).rglob("*.py"))
            if b"import numba" in path.read_bytes()]


def _sources_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for path in _compiled_modules():
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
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
    for folder in sorted({path.parent for path in _compiled_modules()}):
        sub = d / _CacheLocator.get_suitable_cache_subpath(str(folder / "__init__.py"))
        if not (sub.is_dir() and any(sub.glob("*.nbi"))):
            return False
    return True


def configure() -> None:
    """Point numba at the cache folder of these sources: ``<base>/<digest>``, the base being the
    user's ``NUMBA_CACHE_DIR`` or ``~/.cache/flowpilot-numba``.  Also under a folder the user chose,
    each version of the sources has its own: numba alone would load a kernel that inlined another
    module's old code (a new path kind flown as the old default) after an update.  A process
    started by one already configured (its ``NUMBA_CACHE_DIR`` ends in the digest) keeps it."""
    digest = _sources_digest()
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen and Path(chosen).name == digest:
        return
    base = Path(chosen) if chosen else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flowpilot-numba"
    os.environ["NUMBA_CACHE_DIR"] = str(base / digest)


def freeze_heap() -> None:
    """Collect the garbage and move every object left into the collector's permanent generation
    (``gc.freeze``), so that no later full collection walks them.  A cold compile leaves several
    hundred thousand objects behind (numba's types, IR, the kernels' dispatchers); a full
    collection over them took 0.3-0.4 s on an idle 2-core machine, 0.5-0.8 s beside the other
    process, and once it fell 0.5 s after the law engaged: the companion read no telemetry for
    longer than its timeout and stood down.  Called once the kernels are ready, before a link
    opens."""
    gc.collect()
    gc.freeze()


def run_with_notice(work: Callable[[], object], message: str, logger: logging.Logger) -> float:
    """Run ``work()`` (loading or compiling kernels), then :func:`freeze_heap`; return the wall
    time, s.  ``message`` is logged at once when the compiled cache is cold, or as soon as the
    work has run for a second (compiling after all)."""
    said = threading.Event()

    def say() -> None:
        if not said.is_set():
            said.set()
            logger.info("%s", message)
            for h in logging.getLogger().handlers:
                h.flush()

    if not is_warm():
        say()
    timer = threading.Timer(_NOTICE_AFTER_S, say)
    timer.daemon = True
    started = time.monotonic()
    timer.start()
    try:
        work()
    finally:
        timer.cancel()
    freeze_heap()
    wall_s = time.monotonic() - started
    if said.is_set():
        logger.info("compiled in %.1f s", wall_s)
    return wall_s


configure()
