"""Telemetry log (.tlog): every MAVLink packet sent and received, as MAVProxy writes them.

Each record is an 8-byte big-endian timestamp (microseconds since the Unix epoch) followed by
the packet's bytes, so MAVExplorer, ``mavlogdump.py`` and pymavlink's ``mavutil.mavlink_connection``
read it.  The writer flushes at least once a second of wall time: a crash loses at most the last
second (a packet cut short at the end is skipped by those readers).
"""

from __future__ import annotations

import struct
import time
from pathlib import Path


class FlushedLog:
    """An append-only file flushed to the OS at least every `flush_period_s` of wall time (on a
    write, and whenever :meth:`flush` is called, e.g. once a second by the app): a crash loses at
    most that much.  Both the tlog and the CSV log are one."""

    def __init__(self, path: str | Path, mode: str, flush_period_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, mode, **({} if "b" in mode else {"newline": "", "encoding": "utf-8"}))
        self._flush_period_s = flush_period_s
        self._last_flush = time.monotonic()

    def _wrote(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_period_s:
            self.flush()

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TlogWriter(FlushedLog):
    def __init__(self, path: str | Path, flush_period_s: float = 1.0) -> None:
        super().__init__(path, "wb", flush_period_s)
        self.packets = 0

    def write(self, packet: bytes, time_us: int | None = None) -> None:
        t = int(time.time() * 1e6) if time_us is None else int(time_us)
        self._file.write(struct.pack(">Q", t) + packet)
        self.packets += 1
        self._wrote()
