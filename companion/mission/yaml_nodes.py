"""Reading YAML nodes with the line each came from, reporting problems instead of raising.

:func:`_read_file` parses one file into its root node (an unreadable file, text that is not UTF-8,
a syntax error or several documents reported on their line); :class:`_Map` reads a mapping against
the keys it may hold (unknown keys with the closest known one suggested, duplicate keys, ``<<``
merges) and converts its values (numbers within a range, lists of numbers, booleans, text,
choices, sub-mappings).  Each reader returns the value, the default when the key is absent, or
None when the value is unusable, with a :class:`~companion.mission.errors.MissionProblem` appended
to the shared list of its :class:`_File`; none raises on bad input.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from companion.mission.errors import MissionProblem


_TAG = "tag:yaml.org,2002:"
_CORE_TAGS = tuple(_TAG + t for t in ("str", "int", "float", "bool", "null"))
_REQUIRED = object()


# What a key's value must be: the readers of :class:`_Map` check it, and the JSON Schema generator
# (:mod:`companion.mission.json_schema`) writes the same rule, from the same object.


@dataclass(frozen=True)
class _Number:
    """A finite number (``count``: a list of exactly that many) in a range, with its unit (for
    messages) and default (``_REQUIRED``: the key must be given)."""

    unit: str = ""
    lo: float | None = None
    lo_open: bool = False
    hi: float | None = None
    hi_open: bool = False
    integer: bool = False
    default: Any = _REQUIRED
    count: int | None = None
    description: str = ""

    @property
    def range(self) -> dict[str, Any]:
        return dict(unit=self.unit, lo=self.lo, lo_open=self.lo_open, hi=self.hi, hi_open=self.hi_open,
                    integer=self.integer)


@dataclass(frozen=True)
class _Choice:
    """One of ``choices`` (compared with the type: YAML's ``true`` is not 1)."""

    choices: tuple[Any, ...]
    default: Any = _REQUIRED
    description: str = ""


@dataclass(frozen=True)
class _Bool:
    default: Any = _REQUIRED
    description: str = ""


@dataclass(frozen=True)
class _Text:
    default: Any = _REQUIRED
    non_empty: bool = False
    description: str = ""


@dataclass(frozen=True)
class _Section:
    """A mapping of the keys of ``keys`` (key -> rule, in the order messages list them);
    ``required`` the keys that must be given; ``nullable``: ``key:`` with no value is an empty mapping."""

    keys: Mapping[str, Any]
    required: tuple[str, ...] = ()
    nullable: bool = True
    description: str = ""


@dataclass(frozen=True)
class _Special:
    """A value read by its own code (a position, the path, the obstacles): ``name`` says which, for
    the JSON Schema generator."""

    name: str
    description: str = ""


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
    node = _compose_fast(text)
    if node is not None:
        return node
    loader = None
    try:
        loader = yaml.SafeLoader(text)  # checks every character first (ReaderError)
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
    except yaml.reader.ReaderError as exc:  # a character YAML does not accept
        position = exc.position or 0
        code = ord(exc.character) if isinstance(exc.character, str) else exc.character  # PyYAML gives its code
        what = f"U+{code:04X}" if isinstance(code, int) else repr(code)
        file.report(text[:position].count("\n") + 1, "(syntax)",
                    f"YAML syntax error: the character {what} is not allowed in YAML ({exc.reason})")
    except yaml.YAMLError as exc:
        file.report(1, "(syntax)", f"YAML syntax error: {' '.join(str(exc).split())}")
    except RecursionError:  # PyYAML composes nested collections recursively
        file.report(loader.get_mark().line + 1, "(syntax)",
                    "nested too deeply: lists and mappings inside each other some hundreds of levels down")
    finally:
        if loader is not None:
            loader.dispose()
    return None


# libyaml's composer (yaml.CSafeLoader), where PyYAML has it, composes a plain file's nodes some
# ten times faster than the pure-Python one and gives the same nodes (tags, values, line marks;
# a plain scalar's style is '' there, None here, and is set to None; a block sequence's
# flow_style, which nothing here reads, may be False where it is None).  It is used only where the
# two cannot differ: text without tabs, unusual line breaks, byte order marks or characters YAML
# refuses, without aliases, and neither long nor nested deeply; anything else, and every text
# libyaml refuses, goes through the pure-Python composer, whose messages the problems carry.
_FAST_MAX_CHARS = 65536
_FAST_MAX_BRACKETS = 256  # bounds libyaml's (recursive) composition of flow collections
_FAST_MAX_DEPTH = 64  # far below the depth at which the pure-Python composer runs out of stack
_FAST_REFUSED = ("\t", "\x85", "\u2028", "\u2029", "\ufeff")
_CLoader = getattr(yaml, "CSafeLoader", None)


def _compose_fast(text: str) -> Node | None:
    """The root node of ``text`` composed by libyaml, or None where the pure-Python composer must
    do it (see above)."""
    if (_CLoader is None or len(text) > _FAST_MAX_CHARS
            or text.count("[") + text.count("{") > _FAST_MAX_BRACKETS
            or any(c in text for c in _FAST_REFUSED) or yaml.reader.Reader.NON_PRINTABLE.search(text)):
        return None
    loader = None
    try:
        loader = _CLoader(text)
        root = loader.get_single_node()
    except Exception:  # noqa: BLE001 - the pure-Python composer reports it
        return None
    finally:
        if loader is not None:
            loader.dispose()
    if root is None:
        return None
    seen: set[int] = set()
    stack = [(root, 1)]
    while stack:
        node, depth = stack.pop()
        if id(node) in seen or depth > _FAST_MAX_DEPTH:  # an alias, or deep nesting
            return None
        seen.add(id(node))
        if isinstance(node, ScalarNode):
            if node.style == "":
                node.style = None
        elif isinstance(node, MappingNode):
            for key, value in node.value:
                stack.append((key, depth + 1))
                stack.append((value, depth + 1))
        else:
            stack.extend((child, depth + 1) for child in node.value)
    return root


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

    def __init__(self, file: _File, node: MappingNode, field_path: str, keys: Mapping[str, Any] | Sequence[str], line: int):
        self.file = file
        self.field = field_path
        self.line = line
        self.keys = keys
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
                plain = bool(name.strip()) and name.isprintable()
                shown = name if plain else repr(name)  # '', ' ' and 'a\nb' quoted: a field, on one line
                quoted = f"'{name}'" if plain else shown
                file.report(_line(key_node), _join(self.field, shown), f"unknown key {quoted}; {_suggest(name, keys)}")
            elif name in self.entries:
                first = _line(self.entries[name][0])
                file.report(_line(key_node), _join(self.field, name), f"duplicate key (first given on line {first})")
            else:
                self.entries[name] = (key_node, value_node)

    def _pairs(self, node: MappingNode, depth: int = 0, seen: set[int] | None = None) -> list[tuple[Node, Node]]:
        """The mapping's pairs with ``<<`` merges applied: its own keys win, then the merged
        mappings in the order given; duplicates among its own keys are kept for reporting.

        A mapping merged a second time (through aliases, anywhere below this one) adds nothing
        the first merge did not, so it is skipped: each mapping is expanded once, and anchors that
        merge the one before twice over load in linear time instead of doubling with each level."""
        seen = {id(node)} if seen is None else seen
        own: list[tuple[Node, Node]] = []
        merged: list[tuple[Node, Node]] = []
        for key_node, value_node in node.value:
            if key_node.tag != _TAG + "merge":
                own.append((key_node, value_node))
                continue
            sources = value_node.value if isinstance(value_node, SequenceNode) else [value_node]
            for source in sources:
                if isinstance(source, MappingNode) and id(source) in seen:
                    continue
                if isinstance(source, MappingNode) and depth < 32:
                    seen.add(id(source))
                    merged.extend(self._pairs(source, depth + 1, seen))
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

    def value(self, key: str, rule: Any = None, default: Any = _REQUIRED) -> Any:
        """The value under ``key`` read by its rule (``rule``, else the one of this mapping's keys):
        ``default`` when given overrides the rule's (a field variant's own defaults)."""
        rule = self.keys[key] if rule is None else rule
        default = rule.default if default is _REQUIRED else default
        if isinstance(rule, _Number):
            if rule.count is not None:
                return self.number_list(key, default, rule.count, **rule.range)
            return self.number(key, default, **rule.range)
        if isinstance(rule, _Choice):
            return self.choice(key, rule.choices, default)
        if isinstance(rule, _Bool):
            return self.boolean(key, default)
        if isinstance(rule, _Text):
            return self.text(key, default)
        raise TypeError(f"{self.path(key)}: {type(rule).__name__} is not read by value()")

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
