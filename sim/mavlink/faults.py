"""Link faults: what a radio or serial link does to the packets between the vehicle and its peer.

Sans-I/O and seeded: a :class:`FaultyPipe` takes packets (whole datagrams on UDP, whatever one
write or read carried on TCP and pty) with the simulated time they were sent at and gives back
the ones due at a later simulated time, so a flight is deterministic in lockstep and the faults
are measured in the vehicle's own time.  One pipe per direction per link (:class:`LinkFaults`).

What a :class:`FaultSpec` can do to each packet, in this order:

* ``blackout_s`` from ``blackout_at_s`` (and, with ``blackout_every_s``, again every period):
  everything sent inside the window is lost;
* ``loss_pct``: lost with that probability;
* ``corrupt_per_byte``: each byte's bits flipped (XOR with a random non-zero byte) with that
  probability, so the receiver's CRC check drops the packet (or, rarely, its framing resyncs);
* ``latency_ms`` plus a uniform ``jitter_ms``: delivered that much later; packets keep their
  order unless ``reorder_pct`` holds one back behind the next (by ``REORDER_HOLD_S``);
* ``duplicate_pct``: delivered twice;
* ``bandwidth_bytes_s``: serialised at that rate (a 57600-baud radio carries about 5,760 bytes/s),
  queued behind the packets before it; what would wait more than ``QUEUE_LIMIT_S`` is lost, as a
  radio's buffer overflows.

``--fault [LINK:][in:|out:]SPEC`` on ``flowpilot-sim`` (:func:`parse_fault`): SPEC is
``key=value`` pairs separated by commas, e.g. ``loss=20,latency=200,jitter=50`` or
``blackout=5@30`` (5 s from 30 s) or ``blackout=1@10/20`` (1 s from 10 s, every 20 s);
``in`` is what the vehicle receives, ``out`` what it sends, neither both.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field, replace

import numpy as np

from sim.mavlink.framing import Counters

REORDER_HOLD_S = 0.03  # how long a reordered packet is held back
QUEUE_LIMIT_S = 1.0  # a bandwidth-capped link loses what would wait longer than this


@dataclass(frozen=True)
class FaultSpec:
    """What one direction of a link does to its packets (see the module docstring); all off by default."""

    loss_pct: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate_pct: float = 0.0
    reorder_pct: float = 0.0
    corrupt_per_byte: float = 0.0
    blackout_s: float = 0.0
    blackout_at_s: float = 0.0
    blackout_every_s: float | None = None
    bandwidth_bytes_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("loss_pct", "duplicate_pct", "reorder_pct"):
            if not 0.0 <= getattr(self, name) <= 100.0:
                raise ValueError(f"{name} must be in [0, 100], got {getattr(self, name)}")
        if not 0.0 <= self.corrupt_per_byte <= 1.0:
            raise ValueError(f"corrupt_per_byte must be in [0, 1], got {self.corrupt_per_byte}")
        for name in ("latency_ms", "jitter_ms", "blackout_s", "blackout_at_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if self.blackout_every_s is not None and not (math.isfinite(self.blackout_every_s) and self.blackout_every_s > self.blackout_s):
            raise ValueError(f"blackout_every_s must be longer than blackout_s ({self.blackout_s}), got {self.blackout_every_s}")
        if self.bandwidth_bytes_s is not None and not (math.isfinite(self.bandwidth_bytes_s) and self.bandwidth_bytes_s > 0.0):
            raise ValueError(f"bandwidth_bytes_s must be > 0, got {self.bandwidth_bytes_s}")

    @property
    def active(self) -> bool:
        return self != FaultSpec()

    def blacked_out(self, t_s: float) -> bool:
        if self.blackout_s <= 0.0 or t_s < self.blackout_at_s:
            return False
        since = t_s - self.blackout_at_s
        if self.blackout_every_s is not None:
            since %= self.blackout_every_s
        return since < self.blackout_s


@dataclass
class FaultCounters(Counters):
    """What a pipe did (a plain record)."""

    packets: int = 0
    lost: int = 0
    blacked_out: int = 0
    overflowed: int = 0
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0

    @property
    def spoiled(self) -> int:
        """Packets lost or damaged so far, whatever the cause."""
        return self.lost + self.blacked_out + self.overflowed + self.corrupted


class FaultyPipe:
    """One direction of a faulty link: :meth:`push` what is sent, :meth:`pop_due` what arrives."""

    def __init__(self, spec: FaultSpec, seed: int) -> None:
        self.spec = spec
        self.counters = FaultCounters()
        self._rng = np.random.default_rng(seed)
        self._queue: list[tuple[float, int, bytes]] = []
        self._seq = 0
        self._last_release_s = -math.inf
        self._line_free_s = -math.inf

    def _schedule(self, release_s: float, packet: bytes) -> None:
        heapq.heappush(self._queue, (release_s, self._seq, packet))
        self._seq += 1

    def push(self, packet: bytes, now_s: float) -> None:
        spec, rng, c = self.spec, self._rng, self.counters
        c.packets += 1
        if spec.blacked_out(now_s):
            c.blacked_out += 1
            return
        if spec.loss_pct > 0.0 and rng.uniform() * 100.0 < spec.loss_pct:
            c.lost += 1
            return
        if spec.corrupt_per_byte > 0.0:
            hits = rng.uniform(size=len(packet)) < spec.corrupt_per_byte
            if hits.any():
                data = np.frombuffer(packet, dtype=np.uint8).copy()
                data[hits] ^= rng.integers(1, 256, size=int(hits.sum()), dtype=np.uint8)
                packet = data.tobytes()
                c.corrupted += 1
        send_s = now_s
        if spec.bandwidth_bytes_s is not None:
            start_s = max(now_s, self._line_free_s)
            if start_s - now_s > QUEUE_LIMIT_S:
                c.overflowed += 1
                return
            self._line_free_s = start_s + len(packet) / spec.bandwidth_bytes_s
            send_s = self._line_free_s
        delay_s = 1e-3 * (spec.latency_ms + (rng.uniform() * spec.jitter_ms if spec.jitter_ms > 0.0 else 0.0))
        release_s = max(send_s + delay_s, self._last_release_s)  # jitter does not reorder by itself
        self._last_release_s = release_s
        if spec.reorder_pct > 0.0 and rng.uniform() * 100.0 < spec.reorder_pct:
            release_s += REORDER_HOLD_S
            c.reordered += 1
        self._schedule(release_s, packet)
        if spec.duplicate_pct > 0.0 and rng.uniform() * 100.0 < spec.duplicate_pct:
            c.duplicated += 1
            self._schedule(release_s, packet)

    def pop_due(self, now_s: float) -> list[bytes]:
        out = []
        while self._queue and self._queue[0][0] <= now_s:
            out.append(heapq.heappop(self._queue)[2])
        return out


@dataclass(frozen=True)
class LinkFaults:
    """The faults of one link: ``incoming`` (what the vehicle receives) and ``outgoing``."""

    incoming: FaultSpec = field(default_factory=FaultSpec)
    outgoing: FaultSpec = field(default_factory=FaultSpec)

    def pipes(self, seed: int) -> tuple[FaultyPipe | None, FaultyPipe | None]:
        """(incoming, outgoing) pipes, None for a direction without faults; seeded per direction."""
        seeds = np.random.SeedSequence(seed).spawn(2)
        return tuple(FaultyPipe(spec, int(s.generate_state(1)[0])) if spec.active else None
                     for spec, s in zip((self.incoming, self.outgoing), seeds))


_KEYS = {
    "loss": ("loss_pct", float), "latency": ("latency_ms", float), "jitter": ("jitter_ms", float),
    "dup": ("duplicate_pct", float), "reorder": ("reorder_pct", float), "corrupt": ("corrupt_per_byte", float),
    "bandwidth": ("bandwidth_bytes_s", float),
}


def _spec(text: str, base: FaultSpec) -> FaultSpec:
    values: dict = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"fault {item!r}: expected key=value (keys: {', '.join([*_KEYS, 'blackout'])})")
        key = key.strip()
        try:
            if key == "blackout":  # DURATION@START[/PERIOD]
                duration, _, rest = value.partition("@")
                start, _, period = rest.partition("/")
                values.update(blackout_s=float(duration), blackout_at_s=float(start or 0.0),
                              blackout_every_s=float(period) if period else None)
            elif key in _KEYS:
                name, kind = _KEYS[key]
                values[name] = kind(value)
            else:
                raise ValueError(f"unknown key {key!r} (keys: {', '.join([*_KEYS, 'blackout'])})")
        except ValueError as exc:
            raise ValueError(f"fault {item!r}: {exc}") from None
    return replace(base, **values)


def parse_fault(text: str, faults: dict[int | None, LinkFaults]) -> dict[int | None, LinkFaults]:
    """``[LINK:][in:|out:]SPEC`` added to ``faults`` (keyed by link index, None = every link);
    ValueError with what is wrong."""
    link: int | None = None
    head, sep, rest = text.partition(":")
    if sep and head.strip().isdigit():
        link, text = int(head), rest
    direction, sep, rest = text.partition(":")
    directions = ("incoming", "outgoing")
    if sep and direction.strip() in ("in", "out"):
        directions = ("incoming",) if direction.strip() == "in" else ("outgoing",)
        text = rest
    current = faults.get(link, LinkFaults())
    for name in directions:
        current = replace(current, **{name: _spec(text, getattr(current, name))})
    return {**faults, link: current}
