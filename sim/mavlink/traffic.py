"""Other traffic: a second vehicle on a straight line at constant velocity (``--traffic``).

:class:`TrafficVehicle` is where the second vehicle is, as data: its start position relative to
home (east, north metres, and a height above home), its velocity (east, north m/s), the
simulated time it starts moving (``start_s``; before it, it holds its start position), its own
MAVLink system id and its ICAO address.  :class:`TrafficMixin` reports it at ``rate_hz`` of
simulated time on every link, both ways a real installation sees such a vehicle:

* ADSB_VEHICLE from the autopilot's own system id, as ArduPilot's AP_ADSB relays a receiver's
  traffic (lat/lon degE7, altitude mm ASL, course over ground cdeg clockwise from north,
  horizontal speed cm/s, flags VALID_COORDS | VALID_ALTITUDE | VALID_HEADING | VALID_VELOCITY,
  tslc 0, emitter type UAV);
* GLOBAL_POSITION_INT from the vehicle's own system id (lat/lon degE7, NED velocity cm/s), as
  another MAVLink vehicle on the same network sends its own position.

Both are built from the same instant of simulated time, so a lockstep run is as deterministic
with traffic as without.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import geodetic_from_ned

if TYPE_CHECKING:
    from sim.mavlink.endpoint import Link

M = mavlink2
_ADSB_FLAGS = (M.ADSB_FLAGS_VALID_COORDS | M.ADSB_FLAGS_VALID_ALTITUDE | M.ADSB_FLAGS_VALID_HEADING
               | M.ADSB_FLAGS_VALID_VELOCITY)
_SPEC_KEYS = ("east_m", "north_m", "vel_east_m_s", "vel_north_m_s", "start_s", "alt_m", "system_id", "icao", "rate_hz")


@dataclass(frozen=True)
class TrafficVehicle:
    """A second vehicle on a straight line (see the module docstring)."""

    east_m: float
    north_m: float
    vel_east_m_s: float = 0.0
    vel_north_m_s: float = 0.0
    start_s: float = 0.0
    alt_m: float = 10.0  # above home
    system_id: int = 2
    icao: int = 0xC0FFEE
    rate_hz: float = 4.0

    def position_enu_m(self, t_s: float) -> tuple[float, float]:
        """(east, north) metres from home at simulated time ``t_s``."""
        moved = max(0.0, t_s - self.start_s)
        return self.east_m + self.vel_east_m_s * moved, self.north_m + self.vel_north_m_s * moved

    def velocity_enu_m_s(self, t_s: float) -> tuple[float, float]:
        return (self.vel_east_m_s, self.vel_north_m_s) if t_s >= self.start_s else (0.0, 0.0)

    @classmethod
    def parse(cls, text: str) -> "TrafficVehicle":
        """``KEY=VALUE,...`` with the keys of the fields (east_m and north_m required; icao in hex
        with 0x or decimal).  ValueError naming the key on bad input."""
        values: dict[str, float | int] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            key, sep, value = item.partition("=")
            if not sep or key not in _SPEC_KEYS:
                raise ValueError(f"--traffic {text!r}: {item!r} is not KEY=VALUE with KEY one of {', '.join(_SPEC_KEYS)}")
            try:
                number = int(value, 0) if key in ("system_id", "icao") else float(value)
            except ValueError:
                raise ValueError(f"--traffic {text!r}: {key} must be a number, got {value!r}") from None
            if isinstance(number, float) and not math.isfinite(number):
                raise ValueError(f"--traffic {text!r}: {key} must be finite")
            values[key] = number
        missing = [k for k in ("east_m", "north_m") if k not in values]
        if missing:
            raise ValueError(f"--traffic {text!r}: {' and '.join(missing)} required")
        if not 1 <= int(values.get("system_id", 2)) <= 255:
            raise ValueError(f"--traffic {text!r}: system_id must be 1..255")
        if not 0 <= int(values.get("icao", 0xC0FFEE)) <= 0xFFFFFF:
            raise ValueError(f"--traffic {text!r}: icao must be a 24-bit address")
        if not 0.0 < float(values.get("rate_hz", 4.0)) <= 50.0:
            raise ValueError(f"--traffic {text!r}: rate_hz must be in (0, 50]")
        return cls(**values)


class TrafficMixin:
    """The traffic reports of :class:`MavlinkVehicle`.  Uses the endpoint's ``config`` (its
    ``traffic`` and ``home``), ``links``, ``vehicle`` (its tick count) and ``_send``."""

    def _send_traffic(self) -> None:
        traffic = self.config.traffic
        if not traffic:
            return
        now = self.vehicle.ticks
        due = self._traffic_due
        for i, tv in enumerate(traffic):
            if now < due.get(i, 0.0):
                continue
            step = 400.0 / tv.rate_hz  # ticks of 2.5 ms
            due[i] = max(due.get(i, 0.0) + step, now + 1.0) if i in due else now + step
            t_s = now * 0.0025
            east, north = tv.position_enu_m(t_s)
            ve, vn = tv.velocity_enu_m_s(t_s)
            g = geodetic_from_ned(np.array([north, east, -tv.alt_m]), self.config.home)
            lat, lon, alt_mm = int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)), int(round(g.alt_m * 1000))
            course = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000
            speed = int(round(math.hypot(ve, vn) * 100))
            for link in self.links:
                self._send(link, link.mav.adsb_vehicle_encode(
                    tv.icao, lat, lon, M.ADSB_ALTITUDE_TYPE_GEOMETRIC, alt_mm, course, speed, 0,
                    b"TRAFFIC", M.ADSB_EMITTER_TYPE_UAV, 0, _ADSB_FLAGS, 0))
                self._send_as(link, tv.system_id, link.mav.global_position_int_encode(
                    int(round(t_s * 1000)), lat, lon, alt_mm, int(round(tv.alt_m * 1000)),
                    int(round(vn * 100)), int(round(ve * 100)), 0, course))

    def _send_as(self, link: Link, system_id: int, msg) -> None:
        """Queue ``msg`` on ``link`` as sent by another system (its own sequence numbers)."""
        mav = link.traffic_mav.get(system_id)
        if mav is None:
            mav = link.traffic_mav[system_id] = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        data = msg.pack(mav)
        if self.signing is not None:
            data = self.signing.sign(data, msg.crc_extra, self.signing_now(), link_id=link.index)
        link.outbox.append(data)
        mav.seq = (mav.seq + 1) % 256
        link.counters.sent_packets += 1
