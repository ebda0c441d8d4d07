"""The controller's log: one CSV row per control tick, the same format offline and in flight.

The first line is ``# flowpilot-log 2 {json}``: what the flight was (mission name, path and
obstacle geometry, speed, fidelity or backend), so that :mod:`companion.app.plots` and
:mod:`companion.mission.report` work from the log alone.  Then a header row and one row per tick.
Positions and velocities are local ENU (east, north, up) metres and m/s; angles in degrees; the
field's derivatives in 1/s^k; ``z*`` and ``sat*`` are the nested-saturation variables and whether
each saturator clipped, by axis (east, north); ``speed_share`` the share of the field's speed
the law's speed governor asked for (:mod:`companion.core.control`, "Speed in a wind") and
``hold_share`` what holding the vehicle takes of the lean limit (the wind failsafe's measure).
Version 1 logs (the same without these two) are read too.

:class:`FlightLogWriter` flushes at least once a second of wall time, so a crash loses at most
the last second; :func:`read_flight_log` drops a last row cut short by a crash.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.core import frames
from companion.core.control import ControlOutput, VehicleState
from companion.core.field import VelocityField
from companion.mavlink.tlog import FlushedLog

MAGIC = "# flowpilot-log 2 "
_MAGIC_PREFIX = "# flowpilot-log "

COLUMNS: tuple[str, ...] = (
    "t_s",
    "phase",
    "east_m",
    "north_m",
    "up_m",
    "vel_east_m_s",
    "vel_north_m_s",
    "vel_up_m_s",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "tilt_deg",
    "v_east",
    "v_north",
    "dv_east_per_s",
    "dv_north_per_s",
    "d2v_east_per_s2",
    "d2v_north_per_s2",
    "d3v_east_per_s3",
    "d3v_north_per_s3",
    "vel_des_east_m_s",
    "vel_des_north_m_s",
    "speed_error_m_s",
    "path_signed_distance_m",
    "path_error_m",
    "tilt_east",
    "tilt_north",
    "tilt_des_east",
    "tilt_des_north",
    "tilt_accel_cmd_east_per_s2",
    "tilt_accel_cmd_north_per_s2",
    "z1_east",
    "z1_north",
    "z2_east",
    "z2_north",
    "z3_east",
    "z3_north",
    "z4_east",
    "z4_north",
    "sat1_east",
    "sat1_north",
    "sat2_east",
    "sat2_north",
    "sat3_east",
    "sat3_north",
    "sat4_east",
    "sat4_north",
    "clearance_m",
    "nearest_obstacle",
    "sp_qw",
    "sp_qx",
    "sp_qy",
    "sp_qz",
    "sp_roll_rate_rad_s",
    "sp_pitch_rate_rad_s",
    "sp_yaw_rate_rad_s",
    "thrust_norm",
    "climb_rate_m_s",
    "speed_share",
    "hold_share",
)
_TEXT_COLUMNS = {"phase"}
# the columns of each version this reader reads: version 1 had no speed_share and hold_share
_VERSION_COLUMNS = {"1": COLUMNS[:-2], "2": COLUMNS}


def field_meta(field: VelocityField) -> dict:
    """The geometry a plot needs, as plain data."""
    path = field.path
    meta: dict = {"speed_m_s": field.speed_m_s, "gamma_per_m": field.gamma_per_m}
    meta["path"] = path.meta()
    meta["obstacles"] = [
        {"name": o.name, "centre_enu_m": list(o.centre_enu_m), "radius_m": o.radius_m, "sense": o.sense,
         "velocity_enu_m_s": list(o.velocity_enu_m_s), "t0_s": o.t0_s}
        for o in field.obstacles
    ]
    meta["options"] = dataclasses.asdict(field.options)  # every option, so a plot rebuilds the field flown
    meta["windward_m"] = [round(float(x), 4) for x in field.windward_m]  # the wind margin flown with
    return meta


def record_row(t_s: float, phase: str, state: VehicleState, out: ControlOutput, field: VelocityField) -> list:
    """One log row (in COLUMNS order) for a control tick."""
    r_ned_frd = frames.r_ned_frd_from_r_enu_flu(state.r_enu_flu)
    roll, pitch, yaw = frames.euler_from_quat(frames.quat_from_rotation(r_ned_frd))
    d = out.sample.unit_derivs
    s = field.path.signed_distance_m(state.pos_enu_m)
    clearance, nearest = field.nearest_clearance_m(state.pos_enu_m, t_s)
    p, v = state.pos_enu_m, state.vel_enu_m_s
    row = [
        t_s,
        phase,
        p[0],
        p[1],
        p[2],
        v[0],
        v[1],
        v[2],
        math.degrees(roll),
        math.degrees(pitch),
        math.degrees(yaw),
        math.degrees(frames.tilt_rad(r_ned_frd)),
        *d.ravel(),
        *out.vel_des_enu_m_s,
        float(np.hypot(*out.vel_error_enu_m_s)),
        s,
        abs(s),
        *out.tilt,
        *out.tilt_des,
        *out.tilt_accel_cmd,
        *out.z.ravel(),
        *out.saturated.astype(float).ravel(),
        clearance if math.isfinite(clearance) else float("nan"),
        nearest,
        *out.quat_ned_frd,
        *out.rate_frd_rad_s,
        out.thrust_norm,
        out.climb_rate_m_s,
        out.speed_share,
        out.hold_share,
    ]
    return row


class FlightLogWriter(FlushedLog):
    """Append-only CSV writer, flushed at least every `flush_period_s` of wall time."""

    def __init__(self, path: str | Path, meta: dict, flush_period_s: float = 1.0) -> None:
        super().__init__(path, "w", flush_period_s)
        self._file.write(MAGIC + json.dumps(meta) + "\n")
        self._csv = csv.writer(self._file)
        self._csv.writerow(COLUMNS)
        self.flush()
        self.rows = 0

    def append(self, row: list) -> None:
        self._csv.writerow(_format(x) for x in row)
        self.rows += 1
        self._wrote()


def _format(x) -> str:
    if isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return "1" if x else "0"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return repr(float(x))


@dataclass(frozen=True)
class FlightLog:
    """A log read back: its metadata and one numpy array per column (``phase`` as strings)."""

    meta: dict
    columns: dict

    def __len__(self) -> int:
        return len(self.columns["t_s"])


def columns_from_rows(rows: list[list], columns: tuple[str, ...] = COLUMNS) -> dict:
    """Column arrays from rows in ``columns`` order (COLUMNS: what the writer writes, kept in memory)."""
    cols = {}
    for i, name in enumerate(columns):
        values = [r[i] for r in rows]
        cols[name] = np.array(values, dtype=object if name in _TEXT_COLUMNS else float)
    return cols


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a log; a last row cut short (a crash mid-write) is dropped."""
    text = Path(path).read_text(encoding="utf-8")
    first, _, rest = text.partition("\n")
    version, _, meta_text = first[len(_MAGIC_PREFIX):].partition(" ")
    if not first.startswith(_MAGIC_PREFIX) or version not in _VERSION_COLUMNS:
        raise ValueError(f"{path}: not a flowpilot log (first line must start with {MAGIC.strip()!r}; "
                         f"this reader knows versions {', '.join(_VERSION_COLUMNS)})")
    meta = json.loads(meta_text)
    columns = _VERSION_COLUMNS[version]
    if rest and not rest.endswith("\n"):
        rest = rest[: rest.rfind("\n") + 1]  # the last row was cut short
    reader = csv.reader(io.StringIO(rest))
    header = next(reader)
    if tuple(header) != columns:
        raise ValueError(f"{path}: unexpected columns for flowpilot-log {version}")
    rows = []
    for row in reader:
        if len(row) != len(columns):
            continue
        try:
            rows.append([row[i] if name in _TEXT_COLUMNS else float(row[i]) for i, name in enumerate(columns)])
        except ValueError:
            continue
    return FlightLog(meta, columns_from_rows(rows, columns))
