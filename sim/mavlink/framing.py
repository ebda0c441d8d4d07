"""Bytes in: a MAVLink 1/2 packet splitter and the counters of what a link received.

* **Bad input** never raises: bytes that are not part of a packet are counted (``junk_bytes``),
  packets with a wrong CRC or length (``bad_crc``; the parser then resynchronises one byte later,
  so a good packet after a damaged one is still read), an incomplete packet at the end of a
  datagram (``truncated``).  The endpoint counts the rest (unknown message ids, wrong targets,
  protocol errors, bad parameters; see :class:`LinkCounters`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class Counters:
    """A record of counts whose snapshot is a plain dict (what the logs and the status print)."""

    def snapshot(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class LinkCounters(Counters):
    """What a link received (a plain record; :meth:`snapshot` gives a frozen copy as a dict)."""

    packets: int = 0
    bytes: int = 0
    junk_bytes: int = 0
    bad_crc: int = 0
    truncated: int = 0
    unknown_messages: int = 0
    unknown_commands: int = 0
    rejected_setpoints: int = 0
    ignored_setpoints: int = 0
    wrong_target: int = 0
    protocol_errors: int = 0
    bad_params: int = 0
    handler_errors: int = 0
    sent_packets: int = 0
    forwarded: int = 0  # messages of other links' senders routed out through this link (sim.mavlink.routing)
    # with a signing key (flowpilot.signing): what the rules refused, by kind; the refused
    # commands and setpoints among them; SETUP_SIGNING taken (a trusted link) and refused
    unsigned_refused: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale_signature: int = 0
    refused_commands: int = 0
    setup_signing_accepted: int = 0
    setup_signing_refused: int = 0

    @property
    def bad_packets(self) -> int:
        return self.bad_crc + self.truncated + self.unknown_messages

    @property
    def signing_refused(self) -> int:
        return self.unsigned_refused + self.bad_signature + self.replayed + self.stale_signature


class MavlinkFramer:
    """Splits a byte stream into MAVLink 1/2 packets and decodes them with pymavlink's
    ``MAVLink.decode`` (CRC and length checked).  A packet that fails is dropped and the search
    for the next start byte resumes one byte after the failed one's start, so a truncated or
    corrupted packet costs only itself.  Signatures are not checked here (the endpoint checks them)."""

    def __init__(self, mav: mavlink2.MAVLink, counters: LinkCounters) -> None:
        self._mav = mav
        self._buf = bytearray()
        self._c = counters

    def feed(self, data: bytes, datagram: bool = False) -> list:
        """Decoded messages (pymavlink objects, MAVLink_unknown included) in ``data``.  With
        ``datagram`` the data is a whole UDP datagram: an incomplete packet at its end is
        counted as truncated and dropped instead of waiting for more bytes."""
        buf = self._buf
        buf += data
        self._c.bytes += len(data)
        out = []
        i = 0
        n = len(buf)
        while i < n:
            j2 = buf.find(0xFD, i)
            j1 = buf.find(0xFE, i)
            j = j2 if j1 < 0 else (j1 if j2 < 0 else min(j1, j2))
            if j < 0:
                self._c.junk_bytes += n - i
                i = n
                break
            if j > i:
                self._c.junk_bytes += j - i
                i = j
            if buf[i] == 0xFD:
                if n - i < 3:
                    break
                total = 12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0)
            else:
                if n - i < 2:
                    break
                total = 8 + buf[i + 1]
            if n - i < total:
                break
            frame = buf[i : i + total]
            try:
                msg = self._mav.decode(frame)
            except Exception:  # pymavlink's MAVError, and anything its decoding trips over
                self._c.bad_crc += 1
                i += 1
                continue
            out.append(msg)
            i += total
        if datagram and i < n:
            self._c.truncated += 1
            i = n
        del buf[:i]
        return out
