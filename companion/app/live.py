"""Live edits of the obstacles in flight (``companion fly --watch-obstacles``): pure pieces.

The mission file and its obstacle file are polled (:class:`FileWatch`: size, modification time
and a SHA-256 of the content, every ``POLL_S``).  A change is taken once the files have stayed
the same over one more poll, so an editor writing in place is not read half-written; an editor
that replaces the file (writes a copy and renames it over the old one) is seen the same way, the
path being looked up again at every poll, and a file missing for a moment (between the two) is
a load error like any other.  The files are then loaded again by the mission loader itself
(:func:`companion.mission.load_mission`, every check of a preflight): a file that does not load
is refused with its problems (file:line: field: message), the obstacles flown are kept, and the
next change is tried again.  Of a mission file only ``obstacles:`` may change in flight: a change
to anything else (:func:`mission_difference`) is refused, naming what changed, and nothing of
it is applied.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

from companion.mission import Mission

POLL_S = 0.25
# what a live edit may change: the obstacles (and the file they are read from); everything else
# of a mission file is what preflight checked against the vehicle
_LIVE_FIELDS = {"obstacles", "obstacle_source"}


def signature(paths: list[str]) -> tuple:
    """(size, mtime_ns, sha256) of each file, None for one that cannot be read."""
    out = []
    for p in paths:
        try:
            data = Path(p).read_bytes()
            st = os.stat(p)
        except OSError:
            out.append(None)
            continue
        out.append((st.st_size, st.st_mtime_ns, hashlib.sha256(data).hexdigest()))
    return tuple(out)


class FileWatch:
    """Polls files; :meth:`poll` is True once, when they changed and then stayed the same over one poll."""

    def __init__(self, paths: list[str]) -> None:
        self.paths = list(paths)
        self._taken = signature(self.paths)  # what was last handed on (or the start)
        self._seen = self._taken

    def watch(self, paths: list[str]) -> None:
        """Watch these files from now on (an edit pointed the mission at another obstacle file)."""
        self.paths = list(paths)
        self._taken = self._seen = signature(self.paths)

    def changed_files(self, before: tuple, after: tuple) -> list[str]:
        return [p for p, a, b in zip(self.paths, before, after) if a != b]

    def poll(self) -> list[str]:
        """The files that changed and have settled since the last change handed on (empty: none)."""
        now = signature(self.paths)
        settled = now == self._seen
        self._seen = now
        if not settled or now == self._taken:
            return []
        changed = self.changed_files(self._taken, now)
        self._taken = now
        return changed


def mission_difference(old: Mission, new: Mission) -> list[str]:
    """The mission's fields that differ, other than those a live edit may change."""
    return [f.name for f in dataclasses.fields(Mission)
            if f.name not in _LIVE_FIELDS and getattr(old, f.name) != getattr(new, f.name)]


def _label(o, i: int) -> str:
    return o.name or f"#{i + 1}"


def obstacles_difference(old: tuple, new: tuple) -> str:
    """What changed between two sets of obstacles, in words ("" when nothing did); obstacles
    with a name are matched by name, the others by their place in the list."""
    def keyed(obs):
        return {(o.name or f"#{i + 1}"): o for i, o in enumerate(obs)}

    a, b = keyed(old), keyed(new)
    parts = []
    for k in a:
        if k not in b:
            parts.append(f"{k} removed")
        elif a[k] != b[k]:
            o, n = a[k], b[k]
            bits = []
            if o.centre_enu_m != n.centre_enu_m:
                bits.append(f"centre ({o.centre_enu_m[0]:g}, {o.centre_enu_m[1]:g}) -> "
                            f"({n.centre_enu_m[0]:g}, {n.centre_enu_m[1]:g})")
            if o.radius_m != n.radius_m:
                bits.append(f"radius {o.radius_m:g} -> {n.radius_m:g} m")
            if o.sense != n.sense:
                bits.append(f"sense {o.sense:g} -> {n.sense:g}")
            parts.append(f"{k} " + ", ".join(bits or ["changed"]))
    for k in b:
        if k not in a:
            n = b[k]
            parts.append(f"{k} added at ({n.centre_enu_m[0]:g}, {n.centre_enu_m[1]:g}), radius {n.radius_m:g} m")
    return "; ".join(parts)
