"""The simulator's MAVLink 2 side: a sans-I/O endpoint (bytes in, bytes out) and its transports.

=====================  ====================================================================
module                 concern
=====================  ====================================================================
``endpoint``           :class:`MavlinkVehicle` (state, dispatch, output queue, frames),
                       :class:`SimConfig`, :class:`Link`
``framing``            bytes in: :class:`MavlinkFramer`, :class:`LinkCounters`
``packing``            bytes out, fast: :func:`pack_v2` for the messages of every frame
``telemetry``          the per-frame snapshot and what each status message says
``streams``            stream scheduling: groups, message intervals, SRn_* rates, heartbeats
``parameters``         PARAM_* requests and replies
``commands``           COMMAND_LONG / COMMAND_INT / SET_MODE and their COMMAND_ACKs
``setpoints``          SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* parsing, pilot input,
                       the lockstep peer
``transfers``          mission and fence transfers (the transition table), fence zones
``transports``         asyncio transports for the links (the only module with I/O)
=====================  ====================================================================

Each concern's handlers are a mixin of :class:`MavlinkVehicle` (they share the vehicle, the
parameter table and the links); the pure parts (framer, packer, setpoint parsers, transfer
table, fence conversion) are plain functions and classes.
"""

from sim.mavlink.endpoint import COMP_ID, DATAGRAM_MAX, Link, MavlinkVehicle, SimConfig
from sim.mavlink.framing import LinkCounters, MavlinkFramer
from sim.mavlink.packing import pack_v2
from sim.mavlink.setpoints import parse_attitude_target, parse_position_target_global, parse_position_target_local
from sim.mavlink.streams import STREAM_MESSAGES
from sim.mavlink.transfers import (
    MISSION_TRANSFERS, MissionItem, MissionState, Transfer, TransferEvent, fence_zones_from_items,
)
from sim.mavlink.transports import LinkUrl, Transport, make_transport, parse_url

__all__ = [
    "COMP_ID", "DATAGRAM_MAX", "Link", "LinkCounters", "LinkUrl", "MISSION_TRANSFERS", "MavlinkFramer",
    "MavlinkVehicle", "MissionItem", "MissionState", "STREAM_MESSAGES", "SimConfig", "Transfer", "TransferEvent",
    "Transport", "fence_zones_from_items", "make_transport", "pack_v2", "parse_attitude_target",
    "parse_position_target_global", "parse_position_target_local", "parse_url",
]
