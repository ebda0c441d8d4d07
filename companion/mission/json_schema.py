"""The JSON Schema (draft-07) of mission files and of obstacle files, generated from the rules
the loader reads (:mod:`.schema`, :mod:`.simulation`): the keys of each mapping, the ranges and
units of numbers, the enumerations, the required keys and the dataclasses' defaults.  ``companion
schema`` writes it; editors that read YAML through a JSON Schema (VS Code's YAML extension, by the
``# yaml-language-server: $schema=...`` comment of each file in missions/) complete and check with it.

What the schema cannot say, the loader checks alone: the cross-field rules of
:mod:`.checks` (the start outside the obstacles, the path reachable, the speed and the turn within
the limits, everything inside the fence), a geodetic position needing a home, unique obstacle
names, ``end.laps`` only with a closed path, a polygon that can be rounded, duplicate YAML keys, and what a named obstacle or .plan
file holds.  Numbers written as unquoted text YAML 1.1 reads as text (``1e3``) the loader accepts,
and the editor's YAML 1.2 reads as numbers.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

from companion.mission.schema import (
    _OBSTACLE,
    _OBSTACLE_FILE,
    _OBSTACLE_FILE_REQUIRED,
    _OBSTACLE_REQUIRED,
    _PATH,
    _PATH_TEXT,
    _PLAN,
    _GEODETIC,
    _LOCAL,
    _TOP,
    _TOP_REQUIRED,
)
from companion.mission.yaml_nodes import _REQUIRED, _Bool, _Choice, _Number, _Section, _Special, _Text

MISSION_SCHEMA_FILE = "flowpilot-mission.schema.json"
OBSTACLES_SCHEMA_FILE = "flowpilot-obstacles.schema.json"
# Draft-07: the dialect editors' schema support (yaml-language-server, VS Code's JSON service) reads
# most completely; every keyword used here means the same in later drafts.
_DIALECT = "http://json-schema.org/draft-07/schema#"


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _number(rule: _Number) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "integer" if rule.integer else "number"}
    if rule.lo is not None:
        out["exclusiveMinimum" if rule.lo_open else "minimum"] = rule.lo
    if rule.hi is not None:
        out["exclusiveMaximum" if rule.hi_open else "maximum"] = rule.hi
    return out


def _described(out: dict[str, Any], rule: Any) -> dict[str, Any]:
    text, unit = getattr(rule, "description", ""), getattr(rule, "unit", "")
    if text or unit:
        out["description"] = f"{text} ({unit})" if text and unit else text or unit
    default = getattr(rule, "default", _REQUIRED)
    if default is not _REQUIRED and default is not None:
        out["default"] = _plain(default)
    return out


def _rule(rule: Any) -> dict[str, Any]:
    if isinstance(rule, _Number):
        if rule.count is not None:
            out = {"type": "array", "items": _number(rule), "minItems": rule.count, "maxItems": rule.count}
        else:
            out = _number(rule)
    elif isinstance(rule, _Choice):
        out = {"enum": list(rule.choices)}
    elif isinstance(rule, _Bool):
        out = {"type": "boolean"}
    elif isinstance(rule, _Text):
        out = {"type": "string", **({"minLength": 1} if rule.non_empty else {})}
    elif isinstance(rule, _Section):
        out = _object(rule.keys, rule.required, rule.nullable)
    elif isinstance(rule, _Special):
        out = {"$ref": f"#/definitions/{rule.name}"}
    else:
        raise TypeError(f"no JSON Schema for {rule!r}")
    return _described(out, rule)


def _object(keys: Mapping[str, Any], required: tuple[str, ...] = (), nullable: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {
        "type": ["object", "null"] if nullable and not required else "object",
        "properties": {k: _rule(r) for k, r in keys.items()},
        "additionalProperties": False,
    }
    if required:
        out["required"] = list(required)
    return out


def _defs() -> dict[str, Any]:
    return {
        "position": {
            "description": "local ENU metres from home, or WGS-84 degrees (needs a home), never a mix",
            "oneOf": [_object(_LOCAL, tuple(_LOCAL)), _object(_GEODETIC, tuple(_GEODETIC))],
        },
        "positions": {"type": "array", "items": {"$ref": "#/definitions/position"}, "minItems": 3},
        "obstacle": {**_object(_OBSTACLE, _OBSTACLE_REQUIRED),
                     "anyOf": [{"required": ["centre"]}, {"required": ["follow"]}]},
        "obstacles": {
            "oneOf": [
                {"type": "string", "minLength": 1, "description": "an obstacle file, relative to this file"},
                {"type": "array", "items": {"$ref": "#/definitions/obstacle"}},
                {"type": "null"},
                {**_object(_PLAN, tuple(_PLAN)), "description": "the exclusion circles (and fence) of a QGroundControl plan"},
            ]
        },
        "path": {
            **_object(_PATH),
            "type": "object",
            "oneOf": [{"required": [k]} for k in _PATH],
            "description": _PATH_TEXT,
        },
    }


def mission_schema() -> dict[str, Any]:
    """The JSON Schema of a mission file."""
    top = _object(_TOP, _TOP_REQUIRED)
    top["properties"]["end"]["anyOf"] = [{"required": ["laps"]}, {"required": ["time_s"]}]
    return {
        "$schema": _DIALECT,
        "$id": MISSION_SCHEMA_FILE,
        "title": "flowpilot mission",
        "description": "A mission file of flowpilot's companion (companion.mission); generated by `companion schema`.",
        **top,
        "definitions": _defs(),
    }


def obstacles_schema() -> dict[str, Any]:
    """The JSON Schema of an obstacle file."""
    return {
        "$schema": _DIALECT,
        "$id": OBSTACLES_SCHEMA_FILE,
        "title": "flowpilot obstacle file",
        "description": "An obstacle file of flowpilot's companion (companion.mission); generated by `companion schema --obstacles`.",
        **_object(_OBSTACLE_FILE, _OBSTACLE_FILE_REQUIRED),
        "definitions": _defs(),
    }


def schema_text(obstacles: bool = False) -> str:
    """The schema as the committed file holds it: indented JSON ending in a newline."""
    return json.dumps(obstacles_schema() if obstacles else mission_schema(), indent=2) + "\n"
