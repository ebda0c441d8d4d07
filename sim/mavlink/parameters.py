"""Parameters: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET and the PARAM_VALUE replies.

The table is :attr:`MavlinkVehicle.params` (a :class:`sim.autopilot.mavparams.ParamTable`, replaced on
every change); values go on the wire C-cast (ArduPilot) or bytewise (PX4) as the personality
says.  A list download is sent :data:`PARAM_BURST` values a frame; a PARAM_SET is answered with
the new value on every link (the value that stays, on the asking link, when it is refused).  An
unknown name or index, or a non-finite value, is counted in ``bad_params``.  Setting an SRn_*
parameter re-schedules that stream group on link n.

Sources: ArduPilot libraries/GCS_MAVLink/GCS_Common.cpp (parameters); PX4 (bytewise parameters).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from sim.mavlink.streams import STREAM_MESSAGES
from sim.autopilot.mavparams import decode_value, encode_value
from sim.autopilot.vehicle import Outcome, Result, Severity

if TYPE_CHECKING:
    from sim.mavlink.endpoint import Link

PARAM_BURST = 20  #: PARAM_VALUEs sent per frame while a list download runs


class ParametersMixin:
    """The parameter protocol of :class:`MavlinkVehicle`.  Uses the endpoint's ``params``,
    ``personality``, ``config``, ``vehicle``, ``links``, ``_send``, ``_broadcast``, ``_for_us``,
    ``statustext`` and (for SRn_*) the stream scheduler's ``_set_group``."""

    def _param_value(self, link: Link, name: str):
        t = self.params.type_of(name)
        wire = encode_value(self.params[name], t, self.personality.param_encoding)
        return link.mav.param_value_encode(name.encode("ascii"), wire, int(t), self.params.count, self.params.index_of(name))

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter as PARAM_SET does (the settings follow at once; the new value is sent
        to every link).  KeyError for an unknown name, ValueError for an impossible value."""
        self.params = self.params.set(name, value)
        self.vehicle.apply_settings(self.personality.settings(self.params, self.config.quad))
        if name.startswith("SR") and "_" in name:
            head, group = name.split("_", 1)
            if head[2:].isdigit() and int(head[2:]) < len(self.links) and group in STREAM_MESSAGES:
                self._set_group(self.links[int(head[2:])], group, self.params[name])
        self._tm = None
        self._broadcast(lambda link: self._param_value(link, name))

    def _send_param_burst(self, link: Link) -> None:
        """The next :data:`PARAM_BURST` values of a running list download (called every frame)."""
        if link.param_queue:
            burst, link.param_queue = link.param_queue[:PARAM_BURST], link.param_queue[PARAM_BURST:]
            for idx in burst:
                self._send(link, self._param_value(link, self.params.name_at(idx)))

    def _h_param_request_list(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        if self.personality.name == "ardupilot":
            self.statustext(Severity.INFO, "ArduCopter V4.5.7 (flowpilot-sim)")
            self.statustext(Severity.INFO, "Frame: QUAD/X")
        link.param_queue = list(range(self.params.count))

    def _h_param_request_read(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        try:
            if msg.param_index >= 0:
                name = self.params.name_at(msg.param_index)
            else:
                name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
                name = name.rstrip("\x00")
                self.params.index_of(name)
        except (IndexError, KeyError):
            link.counters.bad_params += 1
            return
        self._send(link, self._param_value(link, name))

    def _h_param_set(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        name = name.rstrip("\x00")
        if name not in self.params or not math.isfinite(msg.param_value):
            link.counters.bad_params += 1
            return
        value = decode_value(msg.param_value, self.params.type_of(name), self.personality.param_encoding)
        try:
            self.set_param(name, value)
        except ValueError:
            link.counters.bad_params += 1
            self._send(link, self._param_value(link, name))  # tell it the value that stays

    def _cmd_request_param(self, link: Link, index: int) -> Outcome:
        """MAV_CMD_REQUEST_MESSAGE for PARAM_VALUE (param2: the index)."""
        try:
            self._send(link, self._param_value(link, self.params.name_at(index)))
        except IndexError:
            return Outcome(Result.FAILED)
        return Outcome(Result.ACCEPTED)


PARAM_HANDLERS = {
    "PARAM_REQUEST_LIST": ParametersMixin._h_param_request_list,
    "PARAM_REQUEST_READ": ParametersMixin._h_param_request_read,
    "PARAM_SET": ParametersMixin._h_param_set,
}
