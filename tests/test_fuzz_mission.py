"""Fuzzing the mission and obstacle loader: random YAML documents of random structure, random text
and bytes, and the shipped missions (missions/) mutated at random (values of the wrong type,
NaN and infinities, negatives, huge numbers, keys removed, unknown keys added, units written into
the numbers, anchors merged many times over).

What a user relies on, whatever the file holds: :func:`load_mission` (and
:func:`load_obstacles`) either returns a mission whose every number is finite, or raises a
:class:`MissionError` whose every problem names the file, a line of it and the field; never
another exception, and never a load that takes seconds (the settings profile's deadline)."""

from __future__ import annotations

import copy
import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np
import yaml
from hypothesis import given, strategies as st

from companion.mission import Mission, MissionError, load_mission, load_obstacles
from companion.mission import schema
from companion.mission.simulation import NOISE_KEYS, SIMULATION_KEYS

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
SHIPPED = tuple(sorted(p.name for p in MISSIONS.glob("*.yaml") if not p.name.startswith("campaign")))
OBSTACLE_FILE = "obstacles_fig4.yaml"

#: every key the mission format knows, so random structures reach the readers behind them
KEYS = tuple(sorted({k for name in dir(schema) if name.endswith("_KEYS") for k in getattr(schema, name)}
                    | set(SIMULATION_KEYS) | set(NOISE_KEYS)))

_numbers = st.one_of(
    st.sampled_from((math.nan, math.inf, -math.inf, 0, -0.0, -1, 1e308, -1e308, 10**400, -(10**400), 5e-324, 2**63)),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
)
_words = st.one_of(st.sampled_from(KEYS), st.text(max_size=12))
_scalars = st.one_of(
    _numbers,
    _words,
    st.booleans(),
    st.none(),
    st.sampled_from(("counter-clockwise", "clockwise", "default", "published", "hold", "land", "return",
                     "10 m", "30deg", "2 m/s", "1e3", "0x10", ".inf", "~", "obstacles_fig4.yaml", "")),
)
#: any YAML value: scalars, lists and mappings nested a few levels, keyed mostly by the format's keys
values = st.recursive(
    _scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(_words, inner, max_size=6)),
    max_leaves=30,
)


# --- the property ------------------------------------------------------------------------------------------


def _finite_numbers(obj, where: str = "mission"):
    """(where, value) of every number in a built mission (dataclasses, tuples, arrays) that is not finite."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return
    if isinstance(obj, (int, float, np.number)):
        if not math.isfinite(float(obj)):
            yield where, obj
    elif isinstance(obj, np.ndarray):
        if obj.dtype.kind in "fc" and not np.all(np.isfinite(obj)):
            yield where, obj
    elif dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _finite_numbers(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, (tuple, list)):
        for i, item in enumerate(obj):
            yield from _finite_numbers(item, f"{where}[{i}]")


def _line_count(path: Path) -> int:
    """Lines as YAML counts them (a lone CR breaks a line too), plus one for a problem at the end."""
    try:
        return len(path.read_bytes().decode("utf-8", "replace").splitlines()) + 1
    except OSError:
        return 1


def assert_mission_or_mission_error(path: Path, loader=load_mission, files: tuple[Path, ...] = ()) -> object:
    """Load ``path``: a result with every number finite, or a MissionError whose every problem
    names one of the files read (``path`` or ``files``), a line inside it and a field."""
    try:
        result = loader(path)
    except MissionError as err:
        assert err.problems, "a MissionError without problems"
        known = {str(p): p for p in (path, *files)}
        for problem in err.problems:
            assert problem.file in known, f"{problem} names a file that was not read"
            assert 1 <= problem.line <= _line_count(known[problem.file]), f"{problem}: no such line"
            assert problem.field.strip() and problem.message.strip(), f"{problem!r}: no field or message"
            assert "\n" not in str(problem), f"{problem!r} spans lines"
        assert str(err).splitlines() == [str(p) for p in err.problems]  # one FILE:LINE: FIELD: message a line
        return err
    bad = list(_finite_numbers(result))
    assert not bad, f"loaded with non-finite numbers: {bad}"
    if isinstance(result, Mission):
        result.velocity_field()  # what the loader built must also build its field
    return result


def _dump(document) -> str:
    return yaml.safe_dump(document, sort_keys=False, allow_unicode=True)


# --- random documents ---------------------------------------------------------------------------------------


@given(document=values)
def test_a_random_yaml_document_gives_a_mission_or_a_mission_error(document):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "random.yaml"
        path.write_text(_dump(document))
        assert_mission_or_mission_error(path)
        assert_mission_or_mission_error(path, load_obstacles)


@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode),
                     st.lists(st.sampled_from(("start:", " ", "\n", "\t", "-", "[", "]", "{", "}", ":", ",", "&a",
                                               "*a", "<<: *a", "!!float", "'", '"', "#", "east_m: 1", "\ufeff",
                                               "---", "...", "?", "|", ">", "%YAML 1.1", "\x00")),
                              max_size=40).map(lambda parts: "".join(parts).encode())))
def test_random_text_gives_a_mission_or_a_mission_error(raw):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "text.yaml"
        path.write_bytes(raw)
        assert_mission_or_mission_error(path)
        assert_mission_or_mission_error(path, load_obstacles)


# --- the shipped missions mutated ------------------------------------------------------------------------------

_NASTY = st.one_of(
    st.sampled_from((math.nan, math.inf, -math.inf, -1, -10.0, 0, 1e308, 10**400, 1e-300, "ten", "10 m", "30 deg",
                     "", None, True, [], {}, [1, 2, 3], {"east_m": 1, "north_m": 2}, {"lat_deg": 95, "lon_deg": 0},
                     "clockwise", "published", 2**31)).map(copy.deepcopy),  # later mutations must not change them
    values,
)


def _paths(node, prefix=()):
    """Every place in a parsed document: the key paths of mappings and the indices of lists."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _parent(doc, path):
    for step in path[:-1]:
        doc = doc[step]
    return doc


@st.composite
def mutated(draw, document):
    """``document`` (a parsed mission) with 1 to 4 random mutations: a value replaced, a key
    removed, an unknown or misspelt key added, a number written with its unit."""
    doc = yaml.safe_load(_dump(document))  # a deep copy
    for _ in range(draw(st.integers(1, 4))):
        places = [p for p in _paths(doc) if p]
        if not places or not isinstance(doc, dict):
            break
        place = draw(st.sampled_from(places))
        parent = _parent(doc, place)
        how = draw(st.sampled_from(("replace", "replace", "remove", "add", "unit", "scale")))
        key = place[-1]
        if how == "replace":
            parent[key] = draw(_NASTY)
        elif how == "remove":
            del parent[key]
        elif how == "add" and isinstance(parent, dict):
            new_key = draw(st.one_of(_words, st.just(f"{key}s"), st.just(str(key)[:-1])))
            parent[new_key] = draw(_NASTY)
        elif how == "unit" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = f"{parent[key]} {draw(st.sampled_from(('m', 'ft', 'deg', 'rad', 'km/h', 'm/s')))}"
        elif how == "scale" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * draw(st.sampled_from((-1, 0, 1e3, 1e6, 1e-6, 1e300)))
    return doc


def _shipped(name: str) -> dict:
    return yaml.safe_load((MISSIONS / name).read_text())


@given(data=st.data(), name=st.sampled_from(SHIPPED))
def test_a_mutated_shipped_mission_gives_a_mission_or_a_mission_error(data, name):
    obstacles_mutated = data.draw(st.booleans())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        obstacles = Path(tmp) / OBSTACLE_FILE
        document = _shipped(OBSTACLE_FILE)
        obstacles.write_text(_dump(data.draw(mutated(document)) if obstacles_mutated else document))
        path.write_text(_dump(data.draw(mutated(_shipped(name)))))
        if name == OBSTACLE_FILE:
            assert_mission_or_mission_error(path, load_obstacles)
        else:
            assert_mission_or_mission_error(path, files=(obstacles,))


@st.composite
def merge_bombs(draw):
    """A position built from ``levels`` anchors, each merging the one before ``fan`` times: a
    mapping with 2 keys that naive merging expands fan**levels times over."""
    levels, fan = draw(st.integers(1, 30)), draw(st.integers(1, 4))
    lines = ["name: bomb", "altitude_m: 10", "path: {circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}}",
             "anchors:", "  - &l0 {east_m: 1, north_m: 2}"]
    for i in range(1, levels + 1):
        lines.append(f"  - &l{i} {{<<: [{', '.join([f'*l{i - 1}'] * fan)}]}}")
    lines.append(f"start: *l{levels}")
    return "\n".join(lines) + "\n"


@given(text=merge_bombs())
def test_anchors_merged_many_times_over_load_at_once(text):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bomb.yaml"
        path.write_text(text)
        err = assert_mission_or_mission_error(path)
        assert isinstance(err, MissionError) and [p.field for p in err.problems] == ["anchors"]  # only the unknown key


# past ~330 levels PyYAML's recursive composer gives up (a second or so, whatever the depth)
@given(depth=st.one_of(st.integers(1, 400), st.just(2000)), opener=st.sampled_from(("[", "{a: ", "- ")))
def test_deeply_nested_documents_give_a_mission_error(depth, opener):
    closer = {"[": "]", "{a: ": "}", "- ": ""}[opener]
    body = opener * depth + "1" + closer * depth  # "- - - 1": block lists nested on one line
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "deep.yaml"
        path.write_text(f"start:\n  {body}\n")
        assert isinstance(assert_mission_or_mission_error(path), MissionError)
