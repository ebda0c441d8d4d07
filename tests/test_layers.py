"""The layers of the tree, checked from the imports of every module.

    flowpilot/          what the companion and the simulator both use (transition tables, the
                        connection-URL grammar, the compile cache): imports neither
    companion/core/     the guidance core (frames, jets, field, control): pure, no I/O
    companion/mission/  the mission format (loading, progress, report): the core, no I/O edge
    companion/mavlink/  the MAVLink edge (session, transports, backends, tlog): the core at most
    companion/app/      the application (flight, phases, logs, CLI, offline simulation)
    sim/                the simulator: the companion's core at most, never its mission format,
                        MAVLink edge or application

A rule names, for the modules under a package, the imports they must not make (a prefix matches
the package and everything under it).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

IO = ("asyncio", "socket", "selectors", "subprocess", "threading", "serial", "signal")
WIRE = ("pymavlink", "mavsdk")

RULES: dict[str, tuple[str, ...]] = {
    "flowpilot": ("companion", "sim", *WIRE, "asyncio", "numpy"),
    "companion.core": (*IO, *WIRE, "yaml", "matplotlib", "companion.mission", "companion.mavlink",
                       "companion.app", "sim"),
    "companion.mission": (*IO, *WIRE, "matplotlib", "companion.mavlink", "companion.app", "sim"),
    "companion.mavlink": ("yaml", "matplotlib", "companion.mission", "companion.app", "sim"),
    "companion.app": ("sim.mavlink", "sim.runner", "sim.__main__"),
    "sim": ("companion.mission", "companion.mavlink", "companion.app", "companion.cli"),
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(source: str, module: str) -> list[tuple[int, str]]:
    """(line, imported module) for every import of a module's source, relative ones resolved."""
    out = []
    package = module.split(".")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + (1 if module.endswith("__init__") else 0)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
            out += [(node.lineno, f"{name}.{a.name}") for a in node.names]
    return out


def _matches(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def violations(module: str, source: str) -> list[str]:
    found = []
    for package, forbidden in RULES.items():
        if not _matches(module, package):
            continue
        for line, name in imports_of(source, module):
            for prefix in forbidden:
                if _matches(name, prefix):
                    found.append(f"{module}:{line} imports {name} ({package} must not import {prefix})")
    return sorted(set(found))


def all_modules() -> list[tuple[str, Path]]:
    return [(module_name(p), p) for top in ("flowpilot", "companion", "sim") for p in sorted((ROOT / top).rglob("*.py"))]


def test_every_module_keeps_to_its_layer():
    problems = [v for name, path in all_modules() for v in violations(name, path.read_text())]
    assert not problems, "\n".join(problems)


def test_every_module_belongs_to_a_layer():
    stray = [name for name, _ in all_modules()
             if not any(_matches(name, p) for p in RULES) and name not in ("companion", "companion.__main__")]
    assert not stray, f"modules outside the layers: {stray}"


@pytest.mark.parametrize("module, source", [
    ("companion.core.field", "import asyncio\n"),
    ("companion.core.control", "from pymavlink import mavutil\n"),
    ("companion.core.control", "from companion.app import flight\n"),
    ("companion.mission.build", "from ..mavlink import session\n"),
    ("sim.plant", "from companion.app.flight import Flight\n"),
    ("sim.mavlink.endpoint", "import companion.mavlink.session\n"),
    ("flowpilot.statemachine", "from sim import runner\n"),
])
def test_a_forbidden_import_is_reported_with_its_line(module, source):
    found = violations(module, "x = 1\n" + source)
    assert found and all(":2 imports" in f for f in found), found


def test_allowed_imports_are_not_reported():
    assert violations("sim.physics.plant", "from companion.core import frames\nimport numba\n") == []
    assert violations("companion.app.flight", "import asyncio\nfrom companion.mavlink import backends\n") == []
