"""Bytes out, fast: MAVLink 2 packets for the messages sent at every frame, without pymavlink's
per-message object (ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED; up to 100 Hz each)."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

# payloads in wire order (MAVLink sorts the base fields by type size; extensions follow)
_ATTITUDE = struct.Struct("<Iffffff")
_LOCAL_POSITION_NED = struct.Struct("<Iffffff")
_ATTITUDE_QUATERNION = struct.Struct("<I" + "f" * 11)  # ..., repr_offset_q[4] (an extension)
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def pack_v2(mav, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """A MAVLink 2 packet (unsigned) as pymavlink's ``MAVLink_message.pack`` builds it, for a
    payload already in wire order: trailing zero bytes trimmed, header with ``mav``'s sequence
    number and ids, X.25 CRC with the message's CRC extra.  Byte-identical to pymavlink (tested);
    used for the messages sent at every frame.  The caller advances ``mav.seq``."""
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    head = _HEADER_V2.pack(0xFD, n, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16)
    body = head + payload[:n]
    crc = mavlink2.x25crc(body[1:])
    crc.accumulate(bytes((crc_extra,)))
    return body + _CRC.pack(crc.crc)
