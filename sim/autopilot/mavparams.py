"""The emulated autopilot's parameter table: what PARAM_REQUEST_LIST / READ / SET see.

A :class:`ParamTable` is an immutable mapping from parameter name to value, built from the
personality's :class:`ParamSpec` list and optionally overridden from a parameter file.  Setting a
parameter returns a new table.  Names are kept in sorted order; ``param_index`` is the position in
that order and ``param_count`` the number of parameters (unknown names loaded from a file are
kept, listed and settable, but have no effect on the vehicle).

Values travel over MAVLink as PARAM_VALUE.param_value (a float32) with a MAV_PARAM_TYPE.  Two
encodings exist and the personality picks one:

``cast``      ArduPilot: the float holds the numeric value of the integer (C cast).
``bytewise``  PX4: the float's four bytes are the int32's four bytes.

File format (``load_param_file``): MAVProxy ``.parm`` / Mission Planner ``.param`` files: one
``NAME VALUE`` (or ``NAME,VALUE``, or tab-separated) pair a line; ``#`` starts a comment; blank
lines are skipped.  Errors name the file and the line.

Sources
-------
[ACP]  ArduPilot ArduCopter/Parameters.cpp and the libraries' var_info tables (names, units and
       defaults of the ArduCopter parameters listed in :data:`ARDUPILOT_PARAMS`).
[PX4]  PX4-Autopilot module ``*_params.c`` files (COM_OF_LOSS_T, COM_OBL_RC_ACT, MPC_*, MIS_*,
       RTL_*, GF_*): names and defaults of :data:`PX4_PARAMS`.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from types import MappingProxyType
from typing import Iterable, Mapping

from sim.physics.params import QuadParams

log = logging.getLogger(__name__)


class ParamType(IntEnum):
    """MAV_PARAM_TYPE values used here."""

    UINT8 = 1
    INT8 = 2
    INT16 = 4
    INT32 = 6
    REAL32 = 9

    @property
    def is_integer(self) -> bool:
        return self is not ParamType.REAL32


_INT_RANGE = {
    ParamType.UINT8: (0, 255),
    ParamType.INT8: (-128, 127),
    ParamType.INT16: (-32768, 32767),
    ParamType.INT32: (-(2**31), 2**31 - 1),
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (at most 16 characters), default value, MAVLink type, unit and a
    one-line meaning."""

    name: str
    default: float
    type: ParamType = ParamType.REAL32
    unit: str = ""
    doc: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"parameter name must be 1..16 ASCII characters, got {self.name!r}")


def _coerce(spec_type: ParamType, name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"parameter {name}: value must be finite, got {value!r}")
    if spec_type.is_integer:
        lo, hi = _INT_RANGE[spec_type]
        iv = int(round(v))
        if not lo <= iv <= hi:
            raise ValueError(f"parameter {name}: {value!r} outside the {spec_type.name} range {lo}..{hi}")
        return float(iv)
    return float(struct.unpack("<f", struct.pack("<f", v))[0])  # what a float32 can hold


@dataclass(frozen=True)
class ParamTable:
    """An immutable parameter table.  Build with :meth:`from_specs`; change with :meth:`set`."""

    specs: Mapping[str, ParamSpec]
    values: Mapping[str, float]
    names: tuple[str, ...] = field(default=())
    _index: Mapping[str, int] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_specs(cls, specs: Iterable[ParamSpec]) -> "ParamTable":
        by_name: dict[str, ParamSpec] = {}
        for s in specs:
            if s.name in by_name:
                raise ValueError(f"parameter {s.name} defined twice")
            by_name[s.name] = s
        values = {n: _coerce(s.type, n, s.default) for n, s in by_name.items()}
        return cls._make(by_name, values)

    @classmethod
    def _make(cls, specs: dict[str, ParamSpec], values: dict[str, float]) -> "ParamTable":
        names = tuple(sorted(values))
        return cls(
            MappingProxyType(specs), MappingProxyType(values), names, MappingProxyType({n: i for i, n in enumerate(names)})
        )

    @property
    def count(self) -> int:
        """param_count."""
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self.values

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def get(self, name: str, default: float | None = None) -> float | None:
        return self.values.get(name, default)

    def type_of(self, name: str) -> ParamType:
        spec = self.specs.get(name)
        return spec.type if spec is not None else ParamType.REAL32

    def index_of(self, name: str) -> int:
        """param_index of a name (KeyError if unknown)."""
        return self._index[name]

    def name_at(self, index: int) -> str:
        """Name at a param_index (IndexError if out of range)."""
        if not 0 <= index < len(self.names):
            raise IndexError(f"param_index {index} outside 0..{len(self.names) - 1}")
        return self.names[index]

    def set(self, name: str, value: float, *, create: bool = False) -> "ParamTable":
        """A table with ``name`` set to ``value`` (rounded to its type).  Unknown names raise
        KeyError unless ``create`` (then it becomes a REAL32 parameter without effect)."""
        specs = dict(self.specs)
        if name not in specs:
            if not create:
                raise KeyError(name)
            specs[name] = ParamSpec(name, float(value), ParamType.REAL32, doc="loaded from a file; no effect")
        values = dict(self.values)
        values[name] = _coerce(specs[name].type, name, value)
        return ParamTable._make(specs, values)

    def updated(self, changes: Mapping[str, float], *, create: bool = False) -> "ParamTable":
        table = self
        for n, v in changes.items():
            table = table.set(n, v, create=create)
        return table


# --- wire encodings -----------------------------------------------------------------------------


def encode_value(value: float, ptype: ParamType, encoding: str) -> float:
    """The float32 to put in PARAM_VALUE.param_value for ``value`` of type ``ptype``."""
    if encoding == "bytewise" and ptype.is_integer:
        iv = int(value)
        fmt = "<B" if ptype is ParamType.UINT8 else ("<b" if ptype is ParamType.INT8 else ("<h" if ptype is ParamType.INT16 else "<i"))
        raw = struct.pack(fmt, iv).ljust(4, b"\x00")
        return struct.unpack("<f", raw)[0]
    return float(value)


def decode_value(wire: float, ptype: ParamType, encoding: str) -> float:
    """Inverse of :func:`encode_value` for a PARAM_SET's param_value."""
    if encoding == "bytewise" and ptype.is_integer:
        raw = struct.pack("<f", wire)
        fmt = "<B" if ptype is ParamType.UINT8 else ("<b" if ptype is ParamType.INT8 else ("<h" if ptype is ParamType.INT16 else "<i"))
        return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])
    return float(wire)


# --- files -----------------------------------------------------------------------------------------


def parse_param_file(text: str, source: str = "<string>") -> dict[str, float]:
    """Name -> value pairs of a MAVProxy/Mission Planner parameter file, in file order.

    Raises ValueError naming ``source`` and the line for a malformed line or a repeated name."""
    out: dict[str, float] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        if len(parts) != 2:
            raise ValueError(f"{source}:{lineno}: expected 'NAME VALUE', got {raw.strip()!r}")
        name, value_text = parts
        if not 0 < len(name) <= 16 or not name.isascii():
            raise ValueError(f"{source}:{lineno}: parameter name must be 1..16 ASCII characters, got {name!r}")
        try:
            value = float(value_text)
        except ValueError:
            raise ValueError(f"{source}:{lineno}: {name}: value {value_text!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"{source}:{lineno}: {name}: value must be finite, got {value_text!r}")
        if name in out:
            raise ValueError(f"{source}:{lineno}: {name} given twice")
        out[name] = value
    return out


def load_param_file(table: ParamTable, path: str | Path) -> ParamTable:
    """``table`` with the values of a parameter file applied (see the module docstring).

    Names the personality does not know are kept (listed, no effect) and logged; a value out of
    its type's range raises ValueError naming the file."""
    p = Path(path)
    pairs = parse_param_file(p.read_text(), str(p))
    unknown = [n for n in pairs if n not in table]
    if unknown:
        log.warning("%s: %d parameter(s) this simulator does not model, kept without effect: %s",
                    p, len(unknown), ", ".join(unknown[:10]) + (" ..." if len(unknown) > 10 else ""))
    try:
        return table.updated(pairs, create=True)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


# --- the personalities' parameter lists ----------------------------------------------------------

_I8, _I16, _I32, _F = ParamType.INT8, ParamType.INT16, ParamType.INT32, ParamType.REAL32

#: ArduPilot's per-link stream-rate groups (SRn_<group>, Hz) and the MAV_DATA_STREAM id of each.
STREAM_GROUPS: tuple[tuple[str, int], ...] = (
    ("RAW_SENS", 1), ("EXT_STAT", 2), ("RC_CHAN", 3), ("RAW_CTRL", 4), ("POSITION", 6),
    ("EXTRA1", 10), ("EXTRA2", 11), ("EXTRA3", 12), ("PARAMS", 0), ("ADSB", 0),
)
#: Default stream rates, Hz, for every link (ArduPilot SITL's telemetry ports send these when no
#: ground station asks for anything; a client's REQUEST_DATA_STREAM or SET_MESSAGE_INTERVAL
#: overrides them per link).
DEFAULT_STREAM_HZ = {"RAW_SENS": 0, "EXT_STAT": 2, "RC_CHAN": 0, "RAW_CTRL": 0, "POSITION": 2,
                     "EXTRA1": 4, "EXTRA2": 4, "EXTRA3": 2, "PARAMS": 10, "ADSB": 0}
#: Number of links with their own SRn_ parameters (ArduPilot has SR0..SR6).
N_STREAM_PARAM_LINKS = 7


def _hover_default() -> float:
    # MOT_THST_HOVER is learnt by ArduCopter; start it where the simulated airframe hovers
    return round(QuadParams().hover_thrust_norm, 3)


def _stream_specs() -> list[ParamSpec]:
    return [ParamSpec(f"SR{i}_{g}", DEFAULT_STREAM_HZ[g], _I16, "Hz", f"link {i} stream rate of the {g} group")
            for i in range(N_STREAM_PARAM_LINKS) for g, _ in STREAM_GROUPS]


ARDUPILOT_PARAMS: tuple[ParamSpec, ...] = tuple([
    ParamSpec("SYSID_THISMAV", 1, _I16, "", "MAVLink system id of this vehicle (read at start)"),
    ParamSpec("SYSID_MYGCS", 255, _I16, "", "system id of the ground station"),
    ParamSpec("FRAME_CLASS", 1, _I8, "", "1 = quad"),
    ParamSpec("FRAME_TYPE", 1, _I8, "", "1 = X"),
    ParamSpec("ARMING_CHECK", 1, _I32, "", "pre-arm checks: 0 none, 1 all"),
    ParamSpec("DISARM_DELAY", 10, _I8, "s", "auto-disarm delay once landed with the throttle low (0 = off)"),
    ParamSpec("ANGLE_MAX", 3000, _I16, "cdeg", "maximum lean angle"),
    ParamSpec("ATC_ANGLE_BOOST", 1, _I8, "", "divide the throttle by the cosine of the tilt"),
    # the body-rate limits a companion reads (0 = none, as in the SITL's parameters); informative:
    # the emulated attitude loop keeps its calibration's (sim.autopilot.attitude)
    ParamSpec("ATC_RATE_R_MAX", 0, _F, "deg/s", "roll rate limit (0 = none)"),
    ParamSpec("ATC_RATE_P_MAX", 0, _F, "deg/s", "pitch rate limit (0 = none)"),
    ParamSpec("ATC_RATE_Y_MAX", 0, _F, "deg/s", "yaw rate limit (0 = none)"),
    ParamSpec("MOT_THST_HOVER", _hover_default(), _F, "", "throttle (0..1) that hovers"),
    ParamSpec("MOT_SPIN_ARM", 0.10, _F, "", "throttle of armed idle motors (informative)"),
    ParamSpec("MOT_SPIN_MIN", 0.15, _F, "", "lowest flying throttle (informative)"),
    ParamSpec("GUID_OPTIONS", 0, _I32, "", "bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, not climb rate"),
    ParamSpec("GUID_TIMEOUT", 3.0, _F, "s", "GUIDED setpoint timeout"),
    ParamSpec("WPNAV_SPEED", 500, _F, "cm/s", "horizontal speed of GUIDED position targets and RTL"),
    ParamSpec("WPNAV_SPEED_UP", 250, _F, "cm/s", "climb speed (GUIDED take-off, climb-rate thrust 1)"),
    ParamSpec("WPNAV_SPEED_DN", 150, _F, "cm/s", "descent speed (climb-rate thrust 0)"),
    ParamSpec("WPNAV_ACCEL", 250, _F, "cm/s/s", "horizontal acceleration"),
    ParamSpec("WPNAV_ACCEL_Z", 100, _F, "cm/s/s", "vertical acceleration"),
    ParamSpec("PILOT_SPEED_UP", 250, _I16, "cm/s", "pilot climb speed (user take-off in LOITER/ALT_HOLD)"),
    ParamSpec("PILOT_SPEED_DN", 0, _I16, "cm/s", "pilot descent speed (0 = PILOT_SPEED_UP)"),
    ParamSpec("LOIT_SPEED", 1250, _F, "cm/s", "LOITER maximum speed"),
    ParamSpec("LAND_SPEED", 50, _I16, "cm/s", "final descent speed"),
    ParamSpec("LAND_SPEED_HIGH", 0, _I16, "cm/s", "descent speed above LAND_ALT_LOW (0 = WPNAV_SPEED_DN)"),
    ParamSpec("LAND_ALT_LOW", 1000, _I16, "cm", "altitude where the final descent starts"),
    ParamSpec("RTL_ALT", 1500, _I32, "cm", "RTL return altitude (0 = current)"),
    ParamSpec("RTL_ALT_FINAL", 0, _I16, "cm", "RTL final altitude (0 = land)"),
    ParamSpec("RTL_CLIMB_MIN", 0, _I16, "cm", "RTL minimum initial climb"),
    ParamSpec("RTL_SPEED", 0, _I16, "cm/s", "RTL speed (0 = WPNAV_SPEED)"),
    ParamSpec("RTL_LOIT_TIME", 5000, _I32, "ms", "RTL loiter time above home before descending"),
    ParamSpec("FENCE_ENABLE", 0, _I8, "", "geofence on"),
    ParamSpec("FENCE_TYPE", 7, _I8, "", "bitmask: 1 max altitude, 2 circle, 4 polygon/uploaded zones, 8 min altitude"),
    ParamSpec("FENCE_ACTION", 1, _I8, "", "breach action: 0 report, 1 RTL or land, 2 land, 3 SmartRTL or RTL or land, 4 brake or land, 5 SmartRTL or land"),
    ParamSpec("FENCE_ALT_MAX", 100, _F, "m", "fence maximum altitude above home"),
    ParamSpec("FENCE_ALT_MIN", -10, _F, "m", "fence minimum altitude"),
    ParamSpec("FENCE_RADIUS", 300, _F, "m", "circular fence radius around home"),
    ParamSpec("FENCE_MARGIN", 2, _F, "m", "fence margin"),
    ParamSpec("BATT_CAPACITY", 5100, _I32, "mAh", "battery capacity"),
    ParamSpec("BATT_LOW_VOLT", 10.5, _F, "V", "low battery voltage"),
    ParamSpec("BATT_FS_LOW_ACT", 0, _I8, "", "low battery action: 0 none, 1 land, 2 RTL"),
    ParamSpec("PSC_POSZ_P", 1.0, _F, "1/s", "vertical position gain"),
    ParamSpec("PSC_VELZ_P", 5.0, _F, "1/s", "vertical velocity gain"),
    ParamSpec("PSC_ACCZ_P", 0.5, _F, "", "vertical acceleration P (throttle per 1000 cm/s/s)"),
    ParamSpec("PSC_ACCZ_I", 1.0, _F, "", "vertical acceleration I"),
    ParamSpec("PSC_ACCZ_IMAX", 800, _F, "d%", "vertical acceleration I limit (throttle * 1000)"),
    ParamSpec("PSC_POSXY_P", 1.0, _F, "1/s", "horizontal position gain"),
    ParamSpec("PSC_VELXY_P", 2.0, _F, "1/s", "horizontal velocity P"),
    ParamSpec("PSC_VELXY_I", 1.0, _F, "1/s/s", "horizontal velocity I"),
    ParamSpec("PSC_VELXY_D", 0.5, _F, "", "horizontal velocity D"),
] + _stream_specs())


PX4_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("MAV_SYS_ID", 1, _I32, "", "MAVLink system id (read at start)"),
    ParamSpec("MAV_TYPE", 2, _I32, "", "MAV_TYPE_QUADROTOR"),
    ParamSpec("SYS_AUTOSTART", 10015, _I32, "", "airframe: Iris"),
    ParamSpec("COM_OF_LOSS_T", 1.0, _F, "s", "offboard signal loss timeout"),
    ParamSpec("COM_OBL_RC_ACT", 0, _I32, "", "offboard loss action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    ParamSpec("COM_DISARM_LAND", 2.0, _F, "s", "auto-disarm after landing"),
    ParamSpec("COM_DISARM_PRFLT", 10.0, _F, "s", "auto-disarm if no take-off after arming"),
    ParamSpec("MPC_THR_HOVER", 0.5, _F, "", "normalised thrust that hovers"),
    ParamSpec("MPC_TILTMAX_AIR", 45.0, _F, "deg", "maximum tilt"),
    ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, _F, "m/s", "maximum climb speed"),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, _F, "m/s", "maximum descent speed"),
    ParamSpec("MPC_TKO_SPEED", 1.5, _F, "m/s", "take-off climb speed"),
    ParamSpec("MPC_XY_CRUISE", 5.0, _F, "m/s", "horizontal speed in auto modes"),
    ParamSpec("MPC_XY_VEL_MAX", 12.0, _F, "m/s", "maximum horizontal speed"),
    ParamSpec("MPC_ACC_HOR", 3.0, _F, "m/s^2", "horizontal acceleration"),
    ParamSpec("MPC_ACC_UP_MAX", 4.0, _F, "m/s^2", "maximum upward acceleration"),
    ParamSpec("MPC_LAND_SPEED", 0.7, _F, "m/s", "landing descent speed"),
    ParamSpec("MPC_LAND_ALT1", 10.0, _F, "m", "altitude where slowing down for landing starts"),
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, _F, "m", "default take-off altitude"),
    ParamSpec("RTL_RETURN_ALT", 60.0, _F, "m", "return altitude"),
    ParamSpec("RTL_DESCEND_ALT", 30.0, _F, "m", "altitude of the loiter above home before landing"),
    ParamSpec("RTL_LAND_DELAY", 0.0, _F, "s", "loiter time above home before landing"),
    ParamSpec("GF_ACTION", 2, _I32, "", "geofence action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land"),
    ParamSpec("GF_MAX_HOR_DIST", 0.0, _F, "m", "maximum horizontal distance from home (0 = off)"),
    ParamSpec("GF_MAX_VER_DIST", 0.0, _F, "m", "maximum altitude above home (0 = off)"),
    ParamSpec("BAT1_CAPACITY", 5100.0, _F, "mAh", "battery capacity"),
    ParamSpec("BAT1_N_CELLS", 3, _I32, "", "battery cells"),
)
