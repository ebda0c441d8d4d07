"""MAVLink 2 message signing, sans-I/O: the key file, signing a frame, and the acceptance rules.

Both sides use it: the companion (:mod:`companion.mavlink.session`) and the simulator
(:mod:`sim.mavlink.endpoint`).  Nothing here opens a socket or reads a clock: the caller passes
the time as a signing timestamp (:func:`timestamp_from_unix`).

The key file
------------
The 32-byte secret as 64 hex digits on one line (a trailing newline allowed).  :func:`new_key_file`
writes one with mode 0600 and never overwrites a file; :func:`load_key_file` refuses a file that
group or others may read or write (naming the file and its mode) and anything but 64 hex digits.

The wire (the MAVLink 2 signing specification, mavlink.io "Message signing")
-----------------------------------------------------------------------------
A signed frame has bit 0 of ``incompat_flags`` set (the CRC covers the header, so it is computed
with the flag set) and 13 bytes after the CRC: ``link_id`` (1 byte), ``timestamp`` (6 bytes,
little-endian, units of 10 us since 2015-01-01 00:00:00 UTC) and ``signature``, the first 6 bytes
of SHA-256(secret_key + header + payload + CRC + link_id + timestamp).

The acceptance rules (:meth:`SigningState.check`), in this order:

1. an unsigned frame (MAVLink 1 cannot be signed) is refused (``UNSIGNED``) unless the caller
   allows that message unsigned (``ALLOWED_UNSIGNED``; the specification's RADIO_STATUS, which
   radios inject into the stream without a key);
2. a signature that does not match the key is refused (``BAD_SIGNATURE``): checked before any
   timestamp, so a forged frame cannot move a stream's timestamp forward and block the real one;
3. a timestamp not newer than the last one accepted from the same stream, (system id, component
   id, link id), is refused (``REPLAYED``): a captured frame sent again, or one arriving late;
4. a timestamp more than one minute (6,000,000 units) older than the local timestamp, the newest
   of the local clock and every timestamp accepted or sent, is refused (``STALE``): a frame
   recorded earlier and played into a new stream;
5. otherwise the frame is ``ACCEPTED``: the stream's timestamp becomes its own, and the local
   timestamp becomes at least it.

Outgoing frames (:meth:`SigningState.sign`) carry the local timestamp plus one at least, so the
timestamps of a stream strictly increase even when many frames leave within 10 us.  pymavlink's
``MAVLink.check_signature`` applies rules 3 and 4 (the latter to new streams only), but records a
stream's timestamp before it compares the signature; hence this module's own check.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import os
import re
import stat
import struct
from pathlib import Path

EPOCH_2015_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  # the timestamp counts 10 us
MAX_AGE_TICKS = 60 * TICKS_PER_S  # rule 4: one minute
KEY_BYTES = 32
SIGNATURE_BYTES = 13  # link id, timestamp, signature
TIMESTAMP_LIMIT = 1 << 48  # the timestamp is 6 bytes on the wire: 89 years of 10 us from 2015
IFLAG_SIGNED = 0x01
MAGIC_V2 = 0xFD
_HEADER_V2 = 10


class KeyFileError(ValueError):
    """A key file that cannot be used; the message names the file and what is wrong."""


def timestamp_from_unix(unix_s: float) -> int:
    """The signing timestamp (10 us units since 2015-01-01 UTC) of a Unix time in seconds."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S))


# --- the key file ---------------------------------------------------------------------------------


def new_key_file(path: str | Path) -> bytes:
    """Create ``path`` holding a new random key (mode 0600); returns the key.  Raises
    KeyFileError when the file exists (a key is never overwritten) or cannot be created."""
    path = Path(path)
    key = os.urandom(KEY_BYTES)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{path}: exists; a signing key is never overwritten (remove it first to replace it)") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot create: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)  # whatever the umask
        f.write(key.hex() + "\n")
    return key


def load_key_file(path: str | Path) -> bytes:
    """The 32-byte key in ``path``.  Raises KeyFileError when the file is missing, readable or
    writable by group or others (mode shown), or holds anything but 64 hex digits on one line."""
    path = Path(path)
    try:
        st = path.stat()
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no such key file (create one: companion signing-key new {path})") from None
    except UnicodeDecodeError:
        raise KeyFileError(f"{path}: not a key file: expected 64 hex digits on one line") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise KeyFileError(f"{path}: mode {mode:04o} lets group or others read or write the signing key; "
                           f"make it private: chmod 600 {path}")
    body = text[:-1] if text.endswith("\n") else text
    if not re.fullmatch(r"[0-9a-fA-F]{64}", body):
        raise KeyFileError(f"{path}: not a key file: expected 64 hex digits on one line, "
                           f"got {len(body)} characters{' on several lines' if chr(10) in body else ''}")
    return bytes.fromhex(body)


# --- frames -----------------------------------------------------------------------------------------


def x25_crc(data: bytes, crc: int = 0xFFFF) -> int:
    """MAVLink's CRC-16/MCRF4XX (X.25) of ``data``, continuing from ``crc``."""
    for b in data:
        t = (b ^ crc) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


def is_signed(frame: bytes) -> bool:
    return len(frame) > _HEADER_V2 and frame[0] == MAGIC_V2 and bool(frame[2] & IFLAG_SIGNED)


def message_id(frame: bytes) -> int:
    """The message id of a MAVLink 1 or 2 frame."""
    if frame[0] == MAGIC_V2:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    return frame[5]


def source(frame: bytes) -> tuple[int, int]:
    """(system id, component id) of a MAVLink 1 or 2 frame."""
    return (frame[5], frame[6]) if frame[0] == MAGIC_V2 else (frame[3], frame[4])


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6 signature bytes over header, payload, CRC, link id and timestamp."""
    return hashlib.sha256(key + signed_part).digest()[:6]


def sign_frame(frame: bytes, crc_extra: int, key: bytes, link_id: int, timestamp: int) -> bytes:
    """The unsigned MAVLink 2 ``frame`` signed: the signed flag set, the CRC recomputed over the
    new header (``crc_extra``: the message's CRC_EXTRA byte), the 13 signature bytes appended."""
    if frame[0] != MAGIC_V2 or frame[2] & IFLAG_SIGNED:
        raise ValueError("only an unsigned MAVLink 2 frame can be signed")
    if not 0 <= timestamp < TIMESTAMP_LIMIT:
        raise ValueError(f"a signing timestamp is 6 bytes (below 2^48), got {timestamp}")
    body = bytearray(frame[:-2])
    body[2] |= IFLAG_SIGNED
    crc = x25_crc(bytes([crc_extra]), x25_crc(body[1:]))
    part = bytes(body) + struct.pack("<H", crc) + bytes([link_id & 0xFF]) + struct.pack("<Q", timestamp)[:6]
    return part + signature(key, part)


class Verdict(enum.Enum):
    ACCEPTED = "accepted"
    ALLOWED_UNSIGNED = "allowed_unsigned"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAYED = "replayed"
    STALE = "stale"

    @property
    def ok(self) -> bool:
        return self in (Verdict.ACCEPTED, Verdict.ALLOWED_UNSIGNED)


_REFUSAL_COUNTERS = {Verdict.UNSIGNED: "unsigned_refused", Verdict.BAD_SIGNATURE: "bad_signature",
                     Verdict.REPLAYED: "replayed", Verdict.STALE: "stale_signature"}


def count_refusal(counters, verdict: Verdict) -> None:
    """Add one to the counter of a refusal's kind (the companion's and the simulator's counters
    both have ``unsigned_refused``, ``bad_signature``, ``replayed`` and ``stale_signature``)."""
    name = _REFUSAL_COUNTERS[verdict]
    setattr(counters, name, getattr(counters, name) + 1)


class SigningState:
    """One key's signing state: the local timestamp, every stream's last timestamp, and how many
    frames got each verdict (``counts``).  A vehicle keeps one for all its links (each link
    signs with its own ``link_id``), as ArduPilot does; the companion one for its link."""

    def __init__(self, key: bytes, link_id: int = 0, timestamp: int = 0) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
        if not 0 <= timestamp < TIMESTAMP_LIMIT:
            raise ValueError(f"a signing timestamp is 6 bytes (below 2^48), got {timestamp}")
        self.key = bytes(key)
        self.link_id = link_id
        self.timestamp = timestamp
        self.streams: dict[tuple[int, int, int], int] = {}
        self.counts: dict[Verdict, int] = {v: 0 for v in Verdict}
        self.signed = 0

    def tick(self, now: int | None) -> None:
        """Move the local timestamp up to the clock (never back)."""
        if now is not None and now > self.timestamp:
            self.timestamp = now

    def sign(self, frame: bytes, crc_extra: int, now: int | None = None, link_id: int | None = None) -> bytes:
        """``frame`` signed with the next timestamp: max(clock, local + 1)."""
        self.tick(now)
        self.timestamp += 1
        self.signed += 1
        return sign_frame(frame, crc_extra, self.key, self.link_id if link_id is None else link_id, self.timestamp)

    def check(self, frame: bytes, allow_unsigned: bool = False, now: int | None = None) -> Verdict:
        """The verdict on a received frame (CRC already checked), by the module's rules."""
        v = self._verdict(bytes(frame), allow_unsigned, now)
        self.counts[v] += 1
        return v

    def _verdict(self, frame: bytes, allow_unsigned: bool, now: int | None) -> Verdict:
        self.tick(now)
        if not is_signed(frame):
            return Verdict.ALLOWED_UNSIGNED if allow_unsigned else Verdict.UNSIGNED
        if len(frame) < _HEADER_V2 + 2 + SIGNATURE_BYTES:
            return Verdict.BAD_SIGNATURE
        if not hmac.compare_digest(signature(self.key, frame[:-6]), frame[-6:]):
            return Verdict.BAD_SIGNATURE
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        system, component = source(frame)
        stream = (system, component, link_id)
        last = self.streams.get(stream)
        if last is not None and ts <= last:
            return Verdict.REPLAYED
        if ts + MAX_AGE_TICKS < self.timestamp:
            return Verdict.STALE
        self.streams[stream] = ts
        self.tick(ts)
        return Verdict.ACCEPTED
