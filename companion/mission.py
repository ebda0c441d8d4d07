"""Missions: what to fly, as frozen data built once from YAML and validated then.

:func:`load_mission` reads a mission file, :func:`load_obstacles` an obstacle file.  Every problem
found in a file is collected and raised together as one :class:`MissionError`, each problem naming
the file, the line (1-based) and the field (``path.circle.radius_m``, ``obstacles[2].centre``);
``str(err)`` lists them one per line as ``FILE:LINE: FIELD: message``.  Bad input never escapes as
a bare ``KeyError``/``TypeError`` or a YAML traceback.

Frames and units
----------------
Positions are local ENU metres relative to the home point (x east, y north), or geodetic WGS-84
latitude/longitude converted to local ENU through the home point (:mod:`companion.frames`).
Altitudes are metres above home.  Headings and yaw are MAVLink's: degrees clockwise from north.

Mission file
------------
Required: ``start``, ``altitude_m`` and ``path``.  The other values shown are the defaults, except
``name``, ``description``, ``home`` and ``obstacles``, which are examples.
::

    name: paper_circle              # default: the file name without .yaml
    description: "..."              # free text
    home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}
                                    # WGS-84; alt_m optional (0).  Required when any position in
                                    # the mission or its obstacle file is geodetic.
    start: {east_m: 0, north_m: 0}  # POSITION where the vehicle starts following
    altitude_m: 10                  # above home, > 0, below limits.fence.alt_max_m
    yaw_deg: 90                     # heading held while following, MAVLink (0 north, 90 east);
                                    # 90 is the paper's x axis
    path:                           # exactly one of circle / line
      circle: {centre: POSITION, radius_m: 10, direction: counter-clockwise}
                                    # radius_m > 0; direction counter-clockwise (default, the
                                    # paper's) or clockwise, seen from above
      # line: {point: POSITION, heading_deg: 45}
                                    # travelled along heading_deg, MAVLink (clockwise from north)
    field:
      gamma_per_m: 0.4              # eq. (36) gamma, > 0
      speed_m_s: 2.0                # Kv of eq. (37), > 0, <= limits.speed_max_m_s
      variant: default              # default (FieldOptions.default()) | published
                                    # (FieldOptions.published(), the field exactly as in the paper)
      vortex: 1.5                   # overrides of the variant's options (values shown: those of
      margin_m: 0.5                 #   default): 0 <= vortex < 2 (at 2 or more the stagnation
      smooth_blend: false           #   points leave the wall); margin_m >= 0; true | false
    obstacles: obstacles_fig4.yaml  # an OBSTACLE FILE, relative to this file, or an inline list
    # obstacles:
    #   - {name: A, centre: POSITION, radius_m: 2, sense: counter-clockwise}
    #                               # name optional (unique when given); radius_m > 0; sense
    #                               # optional: counter-clockwise | clockwise, default: the path's
    control:                        # defaults: SaturationGains (Table 1), HoldGains, ReferenceLimits
      saturators: 3                 # 3 | 4
      k1_per_s: 2                   # k1..k4 > 0 (1/s); k1, b1 used with 4 saturators only
      k2_per_s: 2
      k3_per_s: 2
      k4_per_s: 2
      b1_rad_s2: 0.08               # b1..b4 > 0 (rad/s^2)
      b2_rad_s2: 0.2
      b3_rad_s2: 0.4
      b4_rad_s2: 0.8
      kp_z_per_s2: 4                # altitude and yaw PD gains, eqs. (7)-(8), > 0
      kv_z_per_s: 4
      kp_yaw_per_s2: 4
      kv_yaw_per_s: 4
      climb_rate_max_m_s: 2.5       # > 0
      tilt_rate_max_rad_s: 10       # feed-forward guards (ReferenceLimits), > 0
      tilt_accel_max_rad_s2: 100
      observer_bandwidth_rad_s: 3   # disturbance observer, >= 0; 0 = the law exactly as published
      rate_hz: 50                   # control rate, 5..400
    vehicle:                        # what the law knows of the vehicle (VehicleModel)
      mass_kg: 1.5                  # > 0; with inertia_kg_m2, used by the torque output only
      inertia_kg_m2: [0.029125, 0.029125, 0.055225]
      drag_per_s: 0.0               # linear horizontal drag D >= 0: D = g tan(tilt) / speed in a
      drag_quadratic_per_m: 0.0     #   steady flight; quadratic body drag C >= 0
    limits:
      angle_max_deg: 30             # lean limit (ArduCopter ANGLE_MAX), 5..80
      speed_max_m_s: 5              # > 0
      min_clearance_m: 0.0          # failsafe distance to an obstacle's real wall, >= 0
      telemetry_timeout_s: 0.5      # > 0
      fence: {radius_m: 150, alt_max_m: 60}   # inclusion cylinder around home, both > 0
    end:                            # default when absent: {time_s: 60, action: hold}
      laps: 2                       # laps of the circle, > 0 (circle paths only), and/or
      time_s: 60                    # seconds of following, > 0; at least one of the two, and
                                    # with both the first reached ends the mission
      action: hold                  # hold (default) | land | return

``POSITION`` is ``{east_m: .., north_m: ..}`` (local ENU metres relative to home) or
``{lat_deg: .., lon_deg: ..}`` (WGS-84 degrees, lat in [-90, 90], lon in [-180, 180]; needs
``home``), never a mix.  Plain YAML is accepted, including anchors, aliases and ``<<`` merges;
numbers must not be quoted.

Obstacle file
-------------
::

    description: "..."              # optional
    home: {lat_deg: .., lon_deg: ..}   # optional; the frame of its local positions and the home
                                    # of its geodetic ones when loaded alone
    obstacles:
      - {name: A, centre: POSITION, radius_m: 2}

Loaded from a mission, geodetic obstacle positions are converted through the mission's home; local
ones are relative to the obstacle file's home when it has one (re-expressed through WGS-84 when the
two homes differ, which needs the mission to have a home too), else to the mission's.

Checks made when loading
------------------------
Syntax, types, ranges and enumerations of every field, unknown keys (with the closest known key
suggested) and duplicate keys; then, on the whole mission, with ``keep-out = radius_m +
max(field.margin_m, limits.min_clearance_m)``:

* the start lies outside every obstacle's keep-out and not at the circle's centre;
* the path passes no closer than the keep-out to any obstacle centre;
* no two obstacles' field discs (``radius_m + field.margin_m``) intersect;
* ``field.speed_m_s <= limits.speed_max_m_s``;
* the lean limit leaves room to turn: ``Kv^2 / R <= 0.5 g tan(angle_max)`` for R the circle's
  radius and each obstacle's ``radius_m + margin_m`` (half the lateral acceleration the lean limit
  allows, the other half left for correcting tracking errors);
* the start, the circle (or the stretch of line flown in ``end.time_s``) and every obstacle lie
  inside the fence, and the altitude below its ceiling;
* ``end`` gives ``laps`` or ``time_s``, and ``laps`` only with a circle.

Each problem is reported where a user would edit: a cross-check at the item to change (the start,
the obstacle, ``field.speed_m_s``), naming the other item's file and line in the message.
"""

from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from companion.control import (
    G_M_S2,
    ControllerConfig,
    HoldGains,
    ReferenceLimits,
    SaturationGains,
    VehicleModel,
)
from companion.field import CirclePath, FieldOptions, LinePath, Obstacle, VelocityField
from companion.frames import (
    GeodeticPoint,
    enu_from_ned,
    geodetic_from_ned,
    heading_enu_from_yaw_ned,
    ned_from_enu,
    ned_from_geodetic,
)


# The disturbance observer's default bandwidth: simulation against the emulated autopilot shows it
# stable up to about 5 rad/s, so 3 leaves a margin (the README has the numbers).
DEFAULT_OBSERVER_BANDWIDTH_RAD_S = 3.0


@dataclass(frozen=True)
class Fence:
    """Inclusion cylinder around home (radius, ceiling) and the circular exclusion zones a
    vehicle's fence may also hold; the mission must lie inside it."""

    radius_m: float = 150.0
    alt_max_m: float = 60.0


@dataclass(frozen=True)
class Limits:
    """Envelope respected by the controller and checked by the failsafes."""

    angle_max_deg: float = 30.0
    speed_max_m_s: float = 5.0
    min_clearance_m: float = 0.0
    telemetry_timeout_s: float = 0.5
    fence: Fence = field(default_factory=Fence)


@dataclass(frozen=True)
class EndCondition:
    """When the follow phase ends (laps of the path, or time, whichever is given; both: the first
    reached) and what the vehicle does then: ``hold``, ``land`` or ``return``."""

    laps: float | None = None
    time_s: float | None = 60.0
    action: str = "hold"


@dataclass(frozen=True)
class Mission:
    """A validated mission (see the module docstring for the YAML it is read from).

    ``source`` is the file it was loaded from; ``start_enu_m`` is (east, north) metres relative to
    home; ``altitude_m`` is above home; ``yaw_deg`` is MAVLink's (clockwise from north);
    ``gamma_per_m`` and ``speed_m_s`` are the gamma of eq. (36) and the Kv of eq. (37)."""

    name: str
    source: str
    path: CirclePath | LinePath
    obstacles: tuple[Obstacle, ...]
    start_enu_m: tuple[float, float]
    altitude_m: float
    yaw_deg: float = 90.0
    gamma_per_m: float = 0.4
    speed_m_s: float = 2.0
    field_options: FieldOptions = field(default_factory=FieldOptions.default)
    gains: SaturationGains = field(default_factory=SaturationGains)
    hold: HoldGains = field(default_factory=HoldGains)
    reference_limits: ReferenceLimits = field(default_factory=ReferenceLimits)
    observer_bandwidth_rad_s: float = DEFAULT_OBSERVER_BANDWIDTH_RAD_S
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    control_rate_hz: float = 50.0
    limits: Limits = field(default_factory=Limits)
    end: EndCondition = field(default_factory=EndCondition)
    home: GeodeticPoint | None = None
    description: str = ""

    def velocity_field(self, options: FieldOptions | None = None) -> VelocityField:
        return VelocityField(
            path=self.path,
            obstacles=self.obstacles,
            gamma_per_m=self.gamma_per_m,
            speed_m_s=self.speed_m_s,
            options=self.field_options if options is None else options,
        )

    def controller_config(
        self,
        output: str,
        hover_thrust_norm: float = 0.5,
        vehicle: VehicleModel | None = None,
        saturators: int | None = None,
        field_options: FieldOptions | None = None,
        tilt_compensated_thrust: bool = True,
    ) -> ControllerConfig:
        gains = self.gains
        if saturators is not None and saturators != gains.saturators:
            gains = SaturationGains(**{**gains.__dict__, "saturators": saturators})
        return ControllerConfig(
            field=self.velocity_field(field_options),
            altitude_m=self.altitude_m,
            heading_enu_rad=heading_enu_from_yaw_ned(np.radians(self.yaw_deg)),
            gains=gains,
            hold=self.hold,
            angle_max_rad=float(np.radians(self.limits.angle_max_deg)),
            limits=self.reference_limits,
            hover_thrust_norm=hover_thrust_norm,
            output=output,
            vehicle=vehicle if vehicle is not None else self.vehicle,
            observer_bandwidth_rad_s=self.observer_bandwidth_rad_s,
            tilt_compensated_thrust=tilt_compensated_thrust,
        )


# --- errors ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionProblem:
    """One thing wrong in a mission or obstacle file: where (file, 1-based line, field path) and a
    message saying what is wrong and what is allowed.  Problems about a whole file (it cannot be
    read, it is empty) are on line 1 with the field ``(file)`` or ``(top level)``."""

    file: str
    line: int
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.field}: {self.message}"


class MissionError(ValueError):
    """A mission or obstacle file that cannot be flown; ``problems`` lists every problem found."""

    def __init__(self, problems: Sequence[MissionProblem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


# --- schema ---------------------------------------------------------------------------------------

_TOP_KEYS = (
    "name",
    "description",
    "home",
    "start",
    "altitude_m",
    "yaw_deg",
    "path",
    "field",
    "obstacles",
    "control",
    "vehicle",
    "limits",
    "end",
)
_HOME_KEYS = ("lat_deg", "lon_deg", "alt_m")
_LOCAL_KEYS = ("east_m", "north_m")
_GEODETIC_KEYS = ("lat_deg", "lon_deg")
_PATH_KEYS = ("circle", "line")
_CIRCLE_KEYS = ("centre", "radius_m", "direction")
_LINE_KEYS = ("point", "heading_deg")
_FIELD_KEYS = ("gamma_per_m", "speed_m_s", "variant", "vortex", "margin_m", "smooth_blend")
_OBSTACLE_KEYS = ("name", "centre", "radius_m", "sense")
_OBSTACLE_FILE_KEYS = ("description", "home", "obstacles")
_SATURATION_KEYS = (
    "k1_per_s",
    "k2_per_s",
    "k3_per_s",
    "k4_per_s",
    "b1_rad_s2",
    "b2_rad_s2",
    "b3_rad_s2",
    "b4_rad_s2",
)
_HOLD_KEYS = ("kp_z_per_s2", "kv_z_per_s", "kp_yaw_per_s2", "kv_yaw_per_s", "climb_rate_max_m_s")
_REFERENCE_KEYS = ("tilt_rate_max_rad_s", "tilt_accel_max_rad_s2")
_CONTROL_KEYS = ("saturators", *_SATURATION_KEYS, *_HOLD_KEYS, *_REFERENCE_KEYS, "observer_bandwidth_rad_s", "rate_hz")
_VEHICLE_KEYS = ("mass_kg", "inertia_kg_m2", "drag_per_s", "drag_quadratic_per_m")
_LIMITS_KEYS = ("angle_max_deg", "speed_max_m_s", "min_clearance_m", "telemetry_timeout_s", "fence")
_FENCE_KEYS = ("radius_m", "alt_max_m")
_END_KEYS = ("laps", "time_s", "action")

_DIRECTIONS = {"counter-clockwise": False, "clockwise": True}  # -> CirclePath.clockwise
_SENSES = {"counter-clockwise": 1, "clockwise": -1}  # -> Obstacle.sense
_VARIANTS = {"default": FieldOptions.default, "published": FieldOptions.published}
_ACTIONS = ("hold", "land", "return")
_SATURATORS = (3, 4)
_VORTEX_MAX = 2.0  # at 2 and above the stagnation points leave the wall into the open flow
_CENTRE_TOLERANCE_M = 1e-3
_LEAN_SHARE = 0.5  # of g tan(angle_max) a steady turn may use
_ANGLE_MIN_DEG, _ANGLE_MAX_DEG = 5.0, 80.0

_TAG = "tag:yaml.org,2002:"
_CORE_TAGS = tuple(_TAG + t for t in ("str", "int", "float", "bool", "null"))
_REQUIRED = object()


# --- reading YAML nodes ---------------------------------------------------------------------------


class _File:
    """One YAML file being read: the name it is reported under and the shared problem list."""

    def __init__(self, name: str, problems: list[MissionProblem]):
        self.name = name
        self.problems = problems
        self._constructor = yaml.SafeLoader("")

    def report(self, line: int, field_path: str, message: str) -> None:
        self.problems.append(MissionProblem(self.name, line, field_path, message))

    def construct(self, node: ScalarNode) -> Any:
        """The Python value of a scalar of YAML's core types; None for any other tag."""
        if node.tag not in _CORE_TAGS:
            return None
        try:
            return self._constructor.construct_object(node)
        except (yaml.YAMLError, ValueError, OverflowError):
            return None


def _line(node: Node) -> int:
    return node.start_mark.line + 1


def _describe(node: Node) -> str:
    """What a node holds, for messages: 'a mapping', 'a list', "text 'ten'", 'true', ..."""
    if isinstance(node, MappingNode):
        return "a mapping"
    if isinstance(node, SequenceNode):
        return "a list"
    if node.tag == _TAG + "null":
        return "no value"
    if node.tag == _TAG + "bool":
        return f"the boolean {node.value}"
    if node.tag == _TAG + "str":
        return f"the quoted text {node.value!r}" if node.style in ("'", '"') else f"the text {node.value!r}"
    return str(node.value)


def _read_file(
    path: Path, name: str, problems: list[MissionProblem], unreadable: Callable[[str], None] | None = None
) -> Node | None:
    """The root node of a YAML file, or None with the problem reported (unreadable, not UTF-8,
    syntax error, several documents).  ``unreadable(reason)`` reports a file that cannot be read
    where it was named; without it the problem is on the file's line 1."""
    file = _File(name, problems)
    try:
        raw = path.read_bytes()
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the name
        reason = getattr(exc, "strerror", None) or str(exc)
        if unreadable is not None:
            unreadable(reason)
        else:
            file.report(1, "(file)", f"cannot read the file: {reason}")
        return None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        file.report(line, "(file)", f"not UTF-8 text (byte 0x{raw[exc.start]:02x}); save the file as UTF-8")
        return None
    loader = yaml.SafeLoader(text)
    try:
        return loader.get_single_node()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 1
        message = f"YAML syntax error: {exc.problem or exc.context}"
        if exc.context and exc.problem and exc.context_mark is not None:
            message += f" ({exc.context} on line {exc.context_mark.line + 1})"
        if "\\t" in message or "\t" in message:
            message += "; indent with spaces, YAML does not allow tabs"
        file.report(line, "(syntax)", message)
    except yaml.YAMLError as exc:  # ReaderError: a character YAML does not accept
        position = getattr(exc, "position", 0) or 0
        file.report(text[:position].count("\n") + 1, "(syntax)", f"YAML syntax error: {exc}")
    finally:
        loader.dispose()
    return None


def _join(parent: str, key: str) -> str:
    return f"{parent}.{key}" if parent else key


def _suggest(key: str, allowed: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return f"{hint}allowed keys: {', '.join(allowed)}"


class _Map:
    """A YAML mapping being read against the keys it may hold.

    Unknown keys, duplicate keys and keys that are not names are reported when it is built; the
    readers return the converted value, the default when the key is absent, or None (the problem
    reported) when the value is unusable."""

    def __init__(self, file: _File, node: MappingNode, field_path: str, keys: Sequence[str], line: int):
        self.file = file
        self.field = field_path
        self.line = line
        self.entries: dict[str, tuple[Node, Node]] = {}
        for key_node, value_node in self._pairs(node):
            if not (isinstance(key_node, ScalarNode) and key_node.tag == _TAG + "str"):
                file.report(
                    _line(key_node),
                    self.field or "(top level)",
                    f"a key must be a name, got {_describe(key_node)}; {_suggest('', keys)}",
                )
                continue
            name = key_node.value
            if name not in keys:
                file.report(_line(key_node), _join(self.field, name), f"unknown key '{name}'; {_suggest(name, keys)}")
            elif name in self.entries:
                first = _line(self.entries[name][0])
                file.report(_line(key_node), _join(self.field, name), f"duplicate key (first given on line {first})")
            else:
                self.entries[name] = (key_node, value_node)

    def _pairs(self, node: MappingNode, depth: int = 0) -> list[tuple[Node, Node]]:
        """The mapping's pairs with ``<<`` merges applied: its own keys win, then the merged
        mappings in the order given; duplicates among its own keys are kept for reporting."""
        own: list[tuple[Node, Node]] = []
        merged: list[tuple[Node, Node]] = []
        for key_node, value_node in node.value:
            if key_node.tag != _TAG + "merge":
                own.append((key_node, value_node))
                continue
            sources = value_node.value if isinstance(value_node, SequenceNode) else [value_node]
            for source in sources:
                if isinstance(source, MappingNode) and depth < 32:
                    merged.extend(self._pairs(source, depth + 1))
                else:
                    self.file.report(
                        _line(source),
                        self.field or "(top level)",
                        f"'<<' merges a mapping or a list of mappings, got {_describe(source)}",
                    )
        names = {k.value for k, _ in own if isinstance(k, ScalarNode)}
        for key_node, value_node in merged:
            if not (isinstance(key_node, ScalarNode) and key_node.value in names):
                names.add(key_node.value)
                own.append((key_node, value_node))
        return own

    def has(self, key: str) -> bool:
        return key in self.entries

    def node(self, key: str) -> Node | None:
        entry = self.entries.get(key)
        return None if entry is None else entry[1]

    def key_line(self, key: str) -> int:
        entry = self.entries.get(key)
        return self.line if entry is None else _line(entry[0])

    def path(self, key: str) -> str:
        return _join(self.field, key)

    def missing(self, key: str, what: str) -> None:
        self.file.report(self.line, self.path(key), f"required key '{key}' is missing: {what}")

    def _get(self, key: str, default: Any, what: str) -> tuple[Node | None, Any]:
        node = self.node(key)
        if node is None and default is _REQUIRED:
            self.missing(key, what)
            return None, None
        return node, default

    def number(self, key: str, default: Any = _REQUIRED, **spec: Any) -> float | None:
        node, value = self._get(key, default, _range_text(**spec))
        return value if node is None else _number(self.file, node, self.path(key), **spec)

    def number_list(self, key: str, default: Any, count: int, **spec: Any) -> tuple[float, ...] | None:
        """A list of exactly ``count`` numbers, each checked against ``spec``."""
        node, value = self._get(key, default, f"a list of {count} numbers")
        if node is None:
            return value
        if not isinstance(node, SequenceNode) or len(node.value) != count:
            self.file.report(_line(node), self.path(key), f"expected a list of {count} numbers, got {_describe(node)}")
            return None
        values = [_number(self.file, n, f"{self.path(key)}[{i}]", **spec) for i, n in enumerate(node.value)]
        return None if None in values else tuple(values)

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool | None:
        node, value = self._get(key, default, "true or false")
        if node is None:
            return value
        if isinstance(node, ScalarNode) and node.tag == _TAG + "bool":
            return bool(self.file.construct(node))
        self.file.report(_line(node), self.path(key), f"expected true or false, got {_describe(node)}")
        return None

    def text(self, key: str, default: Any = _REQUIRED) -> str | None:
        node, value = self._get(key, default, "text")
        if node is None:
            return value
        if isinstance(node, ScalarNode) and node.tag == _TAG + "str":
            return node.value
        self.file.report(_line(node), self.path(key), f"expected text, got {_describe(node)}")
        return None

    def choice(self, key: str, choices: Sequence[Any], default: Any = _REQUIRED) -> Any:
        allowed = " | ".join(str(c) for c in choices)
        node, value = self._get(key, default, allowed)
        if node is None:
            return value
        got = self.file.construct(node) if isinstance(node, ScalarNode) else None
        for choice in choices:
            # Compare with the type too: YAML's `true` must not match 1.
            if type(got) is type(choice) and got == choice:
                return choice
        self.file.report(_line(node), self.path(key), f"must be one of {allowed}, got {_describe(node)}")
        return None

    def section(self, key: str, keys: Sequence[str]) -> _Map | None:
        """An optional sub-mapping: empty when absent, None when not a mapping (reported)."""
        if not self.has(key):
            return _Map(self.file, MappingNode(_TAG + "map", []), self.path(key), keys, self.line)
        return self.mapping(key, keys)

    def mapping(self, key: str, keys: Sequence[str], required: str | None = None) -> _Map | None:
        """The sub-mapping under ``key``: None when absent (reported if ``required`` says what it
        is) or not a mapping; an absent value (``key:`` with nothing after) is an empty mapping."""
        node = self.node(key)
        if node is None:
            if required is not None:
                self.missing(key, required)
            return None
        return _mapping(self.file, node, self.path(key), keys, self.key_line(key), empty_ok=required is None)


def _mapping(
    file: _File, node: Node, field_path: str, keys: Sequence[str], line: int, empty_ok: bool = True
) -> _Map | None:
    if isinstance(node, ScalarNode) and node.tag == _TAG + "null" and empty_ok:
        return _Map(file, MappingNode(_TAG + "map", []), field_path, keys, line)
    if not isinstance(node, MappingNode):
        file.report(
            line, field_path or "(top level)", f"expected a mapping with keys {', '.join(keys)}, got {_describe(node)}"
        )
        return None
    return _Map(file, node, field_path, keys, line)


def _range_text(
    unit: str = "",
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
    hi_open: bool = False,
    integer: bool = False,
) -> str:
    kind = "a whole number" if integer else "a number"
    if lo is not None and hi is not None:
        kind += f" in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    elif lo is not None:
        kind += f" {'>' if lo_open else '>='} {lo:g}"
    elif hi is not None:
        kind += f" {'<' if hi_open else '<='} {hi:g}"
    return f"{kind} ({unit})" if unit else kind


def _number(file: _File, node: Node, field_path: str, **spec: Any) -> float | None:
    """A finite number within the range ``spec`` gives (see :func:`_range_text`).  Plain (unquoted)
    text that Python reads as a number is accepted: YAML 1.1 reads ``1e3`` as text."""
    allowed = _range_text(**spec)
    value: float | None = None
    if isinstance(node, ScalarNode) and node.tag in (_TAG + "int", _TAG + "float"):
        constructed = file.construct(node)
        try:
            value = float(constructed)
        except (TypeError, OverflowError):  # an integer too large for a float is not finite
            value = math.inf if constructed is not None else None
    elif isinstance(node, ScalarNode) and node.tag == _TAG + "str" and node.style is None:
        try:
            value = float(node.value)
        except ValueError:
            value = None
    if value is None:
        hint = "; write numbers without quotes" if isinstance(node, ScalarNode) and node.style in ("'", '"') else ""
        file.report(_line(node), field_path, f"expected {allowed}, got {_describe(node)}{hint}")
        return None
    if not math.isfinite(value):
        file.report(_line(node), field_path, f"must be finite: expected {allowed}, got {node.value}")
        return None
    if spec.get("integer") and value != int(value):
        file.report(_line(node), field_path, f"expected {allowed}, got {node.value}")
        return None
    lo, hi = spec.get("lo"), spec.get("hi")
    too_low = lo is not None and (value <= lo if spec.get("lo_open") else value < lo)
    too_high = hi is not None and (value >= hi if spec.get("hi_open") else value > hi)
    if too_low or too_high:
        file.report(_line(node), field_path, f"must be {allowed}, got {value:g}")
        return None
    return int(value) if spec.get("integer") else float(value)


# --- positions and obstacles ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Position:
    """A position as written: local (east, north) metres or geodetic (lat, lon) degrees."""

    geodetic: bool
    a: float  # east_m or lat_deg
    b: float  # north_m or lon_deg
    file: _File
    line: int
    field: str


def _position(file: _File, node: Node, field_path: str, line: int) -> _Position | None:
    where = "a position is {east_m, north_m} (metres from home) or {lat_deg, lon_deg} (WGS-84)"
    if not isinstance(node, MappingNode):
        file.report(line, field_path, f"expected a mapping: {where}; got {_describe(node)}")
        return None
    m = _Map(file, node, field_path, (*_LOCAL_KEYS, *_GEODETIC_KEYS), line)
    local = [k for k in _LOCAL_KEYS if m.has(k)]
    geodetic = [k for k in _GEODETIC_KEYS if m.has(k)]
    if local and geodetic:
        file.report(line, field_path, f"mixes {', '.join(local)} with {', '.join(geodetic)}: {where}, not both")
        return None
    if not local and not geodetic:
        file.report(line, field_path, f"no coordinates: {where}")
        return None
    if local:
        east = m.number("east_m", unit="m")
        north = m.number("north_m", unit="m")
        return None if east is None or north is None else _Position(False, east, north, file, line, field_path)
    lat = m.number("lat_deg", unit="deg", lo=-90.0, hi=90.0)
    lon = m.number("lon_deg", unit="deg", lo=-180.0, hi=180.0)
    return None if lat is None or lon is None else _Position(True, lat, lon, file, line, field_path)


def _position_at(m: _Map, key: str, what: str) -> _Position | None:
    node = m.node(key)
    if node is None:
        m.missing(key, what)
        return None
    return _position(m.file, node, m.path(key), m.key_line(key))


def _home(m: _Map) -> GeodeticPoint | None:
    h = m.mapping("home", _HOME_KEYS)
    if h is None:
        return None
    lat = h.number("lat_deg", unit="deg", lo=-90.0, hi=90.0)
    lon = h.number("lon_deg", unit="deg", lo=-180.0, hi=180.0)
    alt = h.number("alt_m", 0.0, unit="m")
    return None if lat is None or lon is None or alt is None else GeodeticPoint(lat, lon, alt)


class _Frame:
    """Turns written positions into ENU metres relative to the target home.

    ``local_home`` is the home the local positions were written relative to, ``target`` the home
    of the result; geodetic positions go through ``target`` (else ``local_home``)."""

    def __init__(self, target: GeodeticPoint | None, local_home: GeodeticPoint | None, hint: str):
        self.target = target
        self.local_home = local_home
        self.hint = hint

    def enu(self, p: _Position) -> tuple[float, float] | None:
        if p.geodetic:
            home = self.target if self.target is not None else self.local_home
            if home is None:
                p.file.report(p.line, p.field, f"a geodetic position needs a home: {self.hint}")
                return None
            return _enu_of_geodetic(GeodeticPoint(p.a, p.b, home.alt_m), home)
        if self.local_home is None or self.target is None or self.local_home == self.target:
            return (p.a, p.b)
        point = geodetic_from_ned(ned_from_enu(np.array([p.a, p.b, 0.0])), self.local_home)
        return _enu_of_geodetic(point, self.target)


def _enu_of_geodetic(point: GeodeticPoint, home: GeodeticPoint) -> tuple[float, float]:
    enu = enu_from_ned(ned_from_geodetic(point, home))
    return (float(enu[0]), float(enu[1]))


@dataclass(frozen=True)
class _Placed:
    """An obstacle with where it was written, for messages."""

    obstacle: Obstacle
    file: _File
    line: int
    field: str
    radius_line: int

    @property
    def label(self) -> str:
        name = f" '{self.obstacle.name}'" if self.obstacle.name else ""
        return f"{self.field}{name} ({self.file.name}:{self.line})"


def _obstacle_list(file: _File, node: Node, field_path: str, frame: _Frame) -> list[_Placed]:
    if isinstance(node, ScalarNode) and node.tag == _TAG + "null":
        return []
    if not isinstance(node, SequenceNode):
        file.report(_line(node), field_path, f"expected a list of obstacles, got {_describe(node)}")
        return []
    placed: list[_Placed] = []
    names: dict[str, int] = {}
    for i, item in enumerate(node.value):
        item_path = f"{field_path}[{i}]"
        m = _mapping(file, item, item_path, _OBSTACLE_KEYS, _line(item), empty_ok=False)
        if m is None:
            continue
        name = m.text("name", "")
        centre = _position_at(m, "centre", "the obstacle's centre, a position")
        radius = m.number("radius_m", unit="m", lo=0.0, lo_open=True)
        sense = m.choice("sense", tuple(_SENSES), None)
        if name:
            if name in names:
                file.report(
                    m.key_line("name"), m.path("name"), f"duplicate obstacle name '{name}' (also on line {names[name]})"
                )
            names[name] = m.key_line("name")
        enu = frame.enu(centre) if centre is not None else None
        if name is None or enu is None or radius is None or (m.has("sense") and sense is None):
            continue
        obstacle = Obstacle(enu, radius, name=name, sense=_SENSES.get(sense, 0))
        placed.append(_Placed(obstacle, file, _line(item), item_path, m.key_line("radius_m")))
    return placed


def _obstacle_file(
    path: Path,
    name: str,
    problems: list[MissionProblem],
    mission_home: GeodeticPoint | None,
    from_mission: bool,
    unreadable: Callable[[str], None] | None = None,
) -> list[_Placed]:
    """The obstacles of an obstacle file, in the mission's frame when ``from_mission``, else in
    the frame of the file's own home."""
    before = len(problems)
    root = _read_file(path, name, problems, unreadable)
    file = _File(name, problems)
    if root is None:
        if len(problems) == before:
            file.report(1, "(top level)", "the file is empty; an obstacle file is a mapping {obstacles: [...]}")
        return []
    top = _mapping(file, root, "", _OBSTACLE_FILE_KEYS, _line(root), empty_ok=False)
    if top is None:
        return []
    top.text("description", "")
    home = _home(top)
    if top.has("home") and home is None:
        return []
    if from_mission:
        if home is not None and mission_home is None:
            file.report(
                top.key_line("home"),
                "home",
                "this obstacle file has its own home but the mission has none: give the mission a "
                "home so that the two frames can be related (the same one if the frames coincide)",
            )
            return []
        frame = _Frame(mission_home, home, "give this file or the mission a home")
    else:
        frame = _Frame(home, home, "give this obstacle file a home")
    node = top.node("obstacles")
    if node is None:
        top.missing("obstacles", "the list of obstacles, each {name, centre, radius_m, sense}")
        return []
    return _obstacle_list(file, node, "obstacles", frame)


# --- the mission ----------------------------------------------------------------------------------


def _display(path: str | os.PathLike) -> str:
    return os.fspath(path)


def load_obstacles(path: str | os.PathLike) -> tuple[Obstacle, ...]:
    """The obstacles of an obstacle file (a mapping ``{obstacles: [...]}``, optionally with its own
    ``home:`` for geodetic positions).  Positions are ENU metres relative to that home.  Checks each
    obstacle and that no two of them intersect.  Raises :class:`MissionError`."""
    problems: list[MissionProblem] = []
    placed = _obstacle_file(Path(path), _display(path), problems, None, from_mission=False)
    if not problems:
        _check_overlaps(placed, 0.0)
    if problems:
        raise MissionError(problems)
    return tuple(p.obstacle for p in placed)


def load_mission(path: str | os.PathLike) -> Mission:
    """The mission of a YAML file (schema in the module docstring), validated.  Raises
    :class:`MissionError` listing every problem found, each with file, line and field."""
    problems: list[MissionProblem] = []
    mission = _build_mission(Path(path), _display(path), problems)
    if problems or mission is None:
        order = {problems[0].file: 0} if problems else {}
        for p in problems:
            order.setdefault(p.file, len(order))
        raise MissionError(sorted(problems, key=lambda p: (order[p.file], p.line)))
    return mission


@dataclass
class _Read:
    """The mappings the parts of a mission were read from, for the whole-mission checks' lines."""

    top: _Map
    circle: _Map | None = None
    line: _Map | None = None
    field_map: _Map | None = None
    end: _Map | None = None


def _read_path(top: _Map, frame: _Frame, read: _Read) -> CirclePath | LinePath | None:
    p = top.mapping("path", _PATH_KEYS, required="circle: {centre, radius_m, direction} or line: {point, heading_deg}")
    if p is None:
        return None
    given = [k for k in _PATH_KEYS if p.has(k)]
    if len(given) != 1:
        what = "both circle and line" if given else "neither circle nor line"
        top.file.report(
            p.line,
            "path",
            f"has {what}: give exactly one, circle: {{centre, radius_m, direction}} or line: {{point, heading_deg}}",
        )
        return None
    if given == ["circle"]:
        read.circle = c = p.mapping("circle", _CIRCLE_KEYS, required="")
        if c is None:
            return None
        centre_pos = _position_at(c, "centre", "the circle's centre, a position")
        centre = frame.enu(centre_pos) if centre_pos is not None else None
        radius = c.number("radius_m", unit="m", lo=0.0, lo_open=True)
        direction = c.choice("direction", tuple(_DIRECTIONS), "counter-clockwise")
        if centre is None or radius is None or direction is None:
            return None
        return CirclePath(centre, radius, clockwise=_DIRECTIONS[direction])
    read.line = ln = p.mapping("line", _LINE_KEYS, required="")
    if ln is None:
        return None
    point_pos = _position_at(ln, "point", "a point of the line, a position")
    point = frame.enu(point_pos) if point_pos is not None else None
    heading = ln.number("heading_deg", unit="deg, clockwise from north")
    if point is None or heading is None:
        return None
    return LinePath(point, heading_enu_from_yaw_ned(math.radians(heading)))


def _read_field(fm: _Map) -> tuple[float | None, float | None, FieldOptions | None]:
    gamma = fm.number("gamma_per_m", 0.4, unit="1/m", lo=0.0, lo_open=True)
    speed = fm.number("speed_m_s", 2.0, unit="m/s", lo=0.0, lo_open=True)
    variant = fm.choice("variant", tuple(_VARIANTS), "default")
    base = _VARIANTS[variant]() if variant is not None else FieldOptions.default()
    vortex = fm.number(
        "vortex",
        base.vortex,
        lo=0.0,
        hi=_VORTEX_MAX,
        hi_open=True,
        unit="at 2 or more the stagnation points leave the wall into the open flow",
    )
    margin = fm.number("margin_m", base.margin_m, unit="m", lo=0.0)
    smooth = fm.boolean("smooth_blend", base.smooth_blend)
    if None in (variant, vortex, margin, smooth):
        return gamma, speed, None
    return gamma, speed, FieldOptions(vortex=vortex, margin_m=margin, smooth_blend=smooth)


def _positive(m: _Map, keys: Sequence[str], defaults: Any) -> dict[str, float | None]:
    return {k: m.number(k, getattr(defaults, k), unit=_unit_of(k), lo=0.0, lo_open=True) for k in keys}


def _read_control(
    cm: _Map,
) -> tuple[SaturationGains | None, HoldGains | None, ReferenceLimits | None, float | None, float | None]:
    saturation = _positive(cm, _SATURATION_KEYS, SaturationGains())
    saturation["saturators"] = cm.choice("saturators", _SATURATORS, SaturationGains().saturators)
    hold = _positive(cm, _HOLD_KEYS, HoldGains())
    reference = _positive(cm, _REFERENCE_KEYS, ReferenceLimits())
    observer = cm.number(
        "observer_bandwidth_rad_s", DEFAULT_OBSERVER_BANDWIDTH_RAD_S, unit="rad/s (0 = off)", lo=0.0, hi=20.0
    )
    rate = cm.number("rate_hz", 50.0, unit="Hz", lo=5.0, hi=400.0)
    return (
        None if None in saturation.values() else SaturationGains(**saturation),
        None if None in hold.values() else HoldGains(**hold),
        None if None in reference.values() else ReferenceLimits(**reference),
        observer,
        rate,
    )


def _read_vehicle(vm: _Map) -> VehicleModel | None:
    d = VehicleModel()
    mass = vm.number("mass_kg", d.mass_kg, unit="kg", lo=0.0, lo_open=True)
    inertia = vm.number_list("inertia_kg_m2", d.inertia_kg_m2, 3, unit="kg m^2 (x, y, z)", lo=0.0, lo_open=True)
    drag = vm.number("drag_per_s", d.drag_per_s, unit="1/s", lo=0.0)
    drag2 = vm.number("drag_quadratic_per_m", d.drag_quadratic_per_m, unit="1/m", lo=0.0)
    parts = (mass, inertia, drag, drag2)
    return None if None in parts else VehicleModel(mass, tuple(inertia), drag, drag2)


def _read_limits(lm: _Map) -> Limits | None:
    d = Limits()
    angle = lm.number("angle_max_deg", d.angle_max_deg, unit="deg", lo=_ANGLE_MIN_DEG, hi=_ANGLE_MAX_DEG)
    speed_max = lm.number("speed_max_m_s", d.speed_max_m_s, unit="m/s", lo=0.0, lo_open=True)
    clearance = lm.number("min_clearance_m", d.min_clearance_m, unit="m", lo=0.0)
    timeout = lm.number("telemetry_timeout_s", d.telemetry_timeout_s, unit="s", lo=0.0, lo_open=True)
    fence = None
    fm = lm.section("fence", _FENCE_KEYS)
    if fm is not None:
        radius = fm.number("radius_m", d.fence.radius_m, unit="m", lo=0.0, lo_open=True)
        ceiling = fm.number("alt_max_m", d.fence.alt_max_m, unit="m above home", lo=0.0, lo_open=True)
        fence = None if None in (radius, ceiling) else Fence(radius, ceiling)
    parts = (angle, speed_max, clearance, timeout, fence)
    return None if None in parts else Limits(*parts)


def _read_end(top: _Map, read: _Read) -> EndCondition | None:
    if not top.has("end"):
        return EndCondition()
    read.end = em = top.mapping("end", _END_KEYS)
    if em is None:
        return None
    laps = em.number("laps", None, unit="laps of the circle", lo=0.0, lo_open=True)
    time_s = em.number("time_s", None, unit="s", lo=0.0, lo_open=True)
    action = em.choice("action", _ACTIONS, "hold")
    if not em.has("laps") and not em.has("time_s"):
        top.file.report(
            em.line,
            "end",
            "gives neither laps nor time_s: give at least one (with both, the first reached ends the mission)",
        )
        return None
    if action is None or (em.has("laps") and laps is None) or (em.has("time_s") and time_s is None):
        return None
    return EndCondition(laps=laps, time_s=time_s, action=action)


def _read_obstacles(top: _Map, path: Path, home: GeodeticPoint | None, frame: _Frame) -> list[_Placed]:
    node = top.node("obstacles")
    if node is None:
        return []
    if not (isinstance(node, ScalarNode) and node.tag == _TAG + "str"):
        return _obstacle_list(top.file, node, "obstacles", frame)
    target = Path(node.value).expanduser()
    target = target if target.is_absolute() else path.parent / target

    def unreadable(reason: str) -> None:
        top.file.report(
            _line(node),
            "obstacles",
            f"cannot read the obstacle file '{_display(target)}': {reason}; give a path "
            "relative to this mission file, or an inline list of obstacles",
        )

    return _obstacle_file(target, _display(target), top.file.problems, home, True, unreadable)


def _build_mission(path: Path, name: str, problems: list[MissionProblem]) -> Mission | None:
    root = _read_file(path, name, problems)
    file = _File(name, problems)
    if root is None:
        if not problems:
            file.report(1, "(top level)", f"the file is empty; a mission is a mapping with keys {', '.join(_TOP_KEYS)}")
        return None
    top = _mapping(file, root, "", _TOP_KEYS, _line(root), empty_ok=False)
    if top is None:
        return None
    read = _Read(top)

    mission_name = top.text("name", path.stem)
    if mission_name == "":
        file.report(top.key_line("name"), "name", "must not be empty (omit it to use the file name)")
    description = top.text("description", "")
    home = _home(top)
    if top.has("home") and home is None:
        return None  # every position depends on it; its own problems are reported
    frame = _Frame(home, home, "add home: {lat_deg, lon_deg, alt_m} to the mission")
    start_pos = _position_at(
        top, "start", "where the vehicle starts following, {east_m, north_m} or {lat_deg, lon_deg}"
    )
    start = frame.enu(start_pos) if start_pos is not None else None
    altitude = top.number("altitude_m", unit="m above home", lo=0.0, lo_open=True)
    yaw = top.number("yaw_deg", 90.0, unit="deg, clockwise from north")
    path_shape = _read_path(top, frame, read)

    fm = read.field_map = top.section("field", _FIELD_KEYS)
    gamma, speed, options = _read_field(fm) if fm is not None else (None, None, None)
    cm = top.section("control", _CONTROL_KEYS)
    gains, hold, reference, observer, rate = _read_control(cm) if cm is not None else (None,) * 5
    vm = top.section("vehicle", _VEHICLE_KEYS)
    vehicle = _read_vehicle(vm) if vm is not None else None
    lm = top.section("limits", _LIMITS_KEYS)
    limits = _read_limits(lm) if lm is not None else None
    end = _read_end(top, read)
    placed = _read_obstacles(top, path, home, frame)
    if problems:
        return None

    mission = Mission(
        name=mission_name,
        source=name,
        path=path_shape,
        obstacles=tuple(p.obstacle for p in placed),
        start_enu_m=start,
        altitude_m=altitude,
        yaw_deg=yaw,
        gamma_per_m=gamma,
        speed_m_s=speed,
        field_options=options,
        gains=gains,
        hold=hold,
        reference_limits=reference,
        observer_bandwidth_rad_s=observer,
        vehicle=vehicle,
        control_rate_hz=rate,
        limits=limits,
        end=end,
        home=home,
        description=description,
    )
    _check_mission(mission, read, placed, file)
    return None if problems else mission


def _unit_of(key: str) -> str:
    for suffix, unit in (
        ("_per_s2", "1/s^2"),
        ("_per_s", "1/s"),
        ("_rad_s2", "rad/s^2"),
        ("_rad_s", "rad/s"),
        ("_m_s", "m/s"),
    ):
        if key.endswith(suffix):
            return unit
    return ""


# --- whole-mission checks -------------------------------------------------------------------------


def _check_overlaps(placed: Sequence[_Placed], margin_m: float) -> None:
    for j, b in enumerate(placed):
        for a in placed[:j]:
            oa, ob = a.obstacle, b.obstacle
            distance = math.dist(oa.centre_enu_m, ob.centre_enu_m)
            reach = oa.radius_m + ob.radius_m + 2.0 * margin_m
            if distance < reach:
                with_margin = f" + 2 x field.margin_m {margin_m:g}" if margin_m > 0 else ""
                b.file.report(
                    b.line,
                    b.field,
                    f"overlaps {a.label}: centres {distance:.3g} m apart, closer than the radii "
                    f"{oa.radius_m:g} + {ob.radius_m:g}{with_margin} = {reach:.3g} m; the field is "
                    "undefined between overlapping obstacles: move them apart or merge them into one",
                )


def _check_mission(mission: Mission, read: _Read, placed: Sequence[_Placed], file: _File) -> None:
    """The checks that relate parts of a mission (see the module docstring)."""
    margin = mission.field_options.margin_m
    keep = max(margin, mission.limits.min_clearance_m)
    keep_source = "field.margin_m" if margin >= mission.limits.min_clearance_m else "limits.min_clearance_m"

    def keep_text(o: Obstacle) -> str:
        return f"radius {o.radius_m:g} m + {keep_source} {keep:g} m" if keep > 0 else f"radius {o.radius_m:g} m"
    start = mission.start_enu_m
    path = mission.path
    circle = path if isinstance(path, CirclePath) else None

    # start
    for p in placed:
        o = p.obstacle
        distance = math.dist(start, o.centre_enu_m)
        if distance < o.radius_m + keep:
            file.report(
                read.top.key_line("start"),
                "start",
                f"is inside {p.label}: {distance:.3g} m from its centre, less than its {keep_text(o)} = "
                f"{o.radius_m + keep:.3g} m; start outside every obstacle",
            )
    if circle is not None and math.dist(start, circle.centre_enu_m) < _CENTRE_TOLERANCE_M:
        file.report(
            read.top.key_line("start"),
            "start",
            "is at the circle's centre, where the direction to the circle is undefined; "
            "start anywhere else (off the centre by more than 1 mm)",
        )

    # path against obstacles
    for p in placed:
        o = p.obstacle
        if circle is not None:
            distance = abs(math.dist(o.centre_enu_m, circle.centre_enu_m) - circle.radius_m)
            path_text = f"the circle path ({file.name}:{read.circle.line})" if read.circle else "the circle path"
        else:
            distance = abs(path.signed_distance_m(o.centre_enu_m))
            path_text = f"the line path ({file.name}:{read.line.line})" if read.line else "the line path"
        if distance < o.radius_m + keep:
            p.file.report(
                p.line,
                p.field,
                f"{path_text} passes {distance:.3g} m from this obstacle's centre, inside its "
                f"{keep_text(o)} = {o.radius_m + keep:.3g} m: the path must stay clear of every "
                "obstacle; move or shrink the obstacle, or move the path",
            )

    _check_overlaps(placed, margin)

    # speed
    speed = mission.speed_m_s
    speed_line = read.field_map.key_line("speed_m_s") if read.field_map else 1
    if speed > mission.limits.speed_max_m_s:
        file.report(
            speed_line,
            "field.speed_m_s",
            f"{speed:g} m/s is above limits.speed_max_m_s = {mission.limits.speed_max_m_s:g} m/s; "
            "lower the speed or raise the limit",
        )

    # lean limit: a steady turn of radius R at speed Kv needs Kv^2/R of lateral acceleration.
    angle = mission.limits.angle_max_deg
    a_max = _LEAN_SHARE * G_M_S2 * math.tan(math.radians(angle))
    formula = f"Kv^2/R <= 0.5 g tan(limits.angle_max_deg) = 0.5 x {G_M_S2:g} x tan({angle:g} deg) = {a_max:.3g} m/s^2"

    def lean_advice(radius: float, what: str) -> str:
        speed_ok = math.sqrt(a_max * radius)
        angle_ok = math.degrees(math.atan(speed * speed / radius / (_LEAN_SHARE * G_M_S2)))
        options = [
            f"lower field.speed_m_s to <= {math.floor(speed_ok * 100) / 100:g} m/s",
            f"make {what} >= {math.ceil(speed * speed / a_max * 100) / 100:g} m",
        ]
        if angle_ok <= _ANGLE_MAX_DEG:
            options.append(f"raise limits.angle_max_deg to >= {math.ceil(angle_ok * 10) / 10:g} deg")
        return ", ".join(options[:-1]) + " or " + options[-1]

    if circle is not None and speed * speed / circle.radius_m > a_max:
        need = speed * speed / circle.radius_m
        line = read.circle.key_line("radius_m") if read.circle else 1
        file.report(
            line,
            "path.circle.radius_m",
            f"too tight for the lean limit at this speed: Kv^2/R = {speed:g}^2/{circle.radius_m:g} = "
            f"{need:.3g} m/s^2, but {formula}; {lean_advice(circle.radius_m, 'radius_m')}",
        )
    for p in placed:
        radius = p.obstacle.radius_m + margin
        if speed * speed / radius > a_max:
            what = "radius_m + field.margin_m" if margin > 0 else "radius_m"
            p.file.report(
                p.radius_line,
                f"{p.field}.radius_m",
                f"too tight to fly around at this speed: Kv^2/R = {speed:g}^2/{radius:g} = "
                f"{speed * speed / radius:.3g} m/s^2 with R = {what}, but {formula}; {lean_advice(radius, what)}",
            )

    # fence
    fence = mission.limits.fence
    fence_text = f"limits.fence.radius_m = {fence.radius_m:g} m"
    if math.hypot(*start) > fence.radius_m:
        file.report(
            read.top.key_line("start"),
            "start",
            f"is {math.hypot(*start):.4g} m from home, outside the fence ({fence_text})",
        )
    if circle is not None:
        reach = math.hypot(*circle.centre_enu_m) + circle.radius_m
        if reach > fence.radius_m:
            file.report(
                read.circle.line if read.circle else 1,
                "path.circle",
                f"reaches {reach:.4g} m from home, outside the fence ({fence_text}); move the circle "
                "closer to home, shrink it, or enlarge the fence",
            )
    elif isinstance(path, LinePath) and read.line is not None:
        _check_line(mission, path, read, file, fence_text)
    for p in placed:
        o = p.obstacle
        reach = math.hypot(*o.centre_enu_m) + o.radius_m
        if reach > fence.radius_m:
            p.file.report(p.line, p.field, f"reaches {reach:.4g} m from home, outside the fence ({fence_text})")
    if mission.altitude_m >= fence.alt_max_m:
        file.report(
            read.top.key_line("altitude_m"),
            "altitude_m",
            f"{mission.altitude_m:g} m is not below the fence ceiling limits.fence.alt_max_m = "
            f"{fence.alt_max_m:g} m; fly lower or raise the ceiling",
        )


def _check_line(mission: Mission, path: LinePath, read: _Read, file: _File, fence_text: str) -> None:
    """A line leaves any fence: it must end by time, and the stretch flown (from the foot of the
    start on the line, ``end.time_s`` at ``speed_m_s``) must lie inside the fence."""
    end = mission.end
    end_line = read.end.line if read.end else 1
    if end.laps is not None:
        file.report(
            read.end.key_line("laps") if read.end else 1,
            "end.laps",
            "laps count turns of a circle; a line path ends by time_s",
        )
    if end.time_s is None:
        file.report(end_line, "end.time_s", "a line path needs time_s: a line leaves any fence")
        return
    direction = np.array([math.cos(path.heading_enu_rad), math.sin(path.heading_enu_rad)])
    foot = path.closest_point_enu_m(np.array(mission.start_enu_m))
    finish = foot + direction * mission.speed_m_s * end.time_s
    radius = mission.limits.fence.radius_m
    if np.hypot(*foot) > radius:
        file.report(
            read.line.line,
            "path.line",
            f"passes {np.hypot(*foot):.4g} m from home at its closest to start, outside the fence ({fence_text})",
        )
    elif np.hypot(*finish) > radius:
        along = float(foot @ direction)
        reach = -along + math.sqrt(along * along - float(foot @ foot) + radius * radius)
        file.report(
            read.end.key_line("time_s") if read.end else 1,
            "end.time_s",
            f"after {end.time_s:g} s at {mission.speed_m_s:g} m/s along the line the vehicle is "
            f"{np.hypot(*finish):.4g} m from home, outside the fence ({fence_text}); "
            f"end by {math.floor(reach / mission.speed_m_s * 10) / 10:g} s",
        )
