"""Shared fixtures: offline flights, each flown once per test session.

numba compiles (or loads from its cache) the plant, the field and the law on first use, and a
60 s mission takes about half a second to fly afterwards; tests that look at the same flight share
it through :func:`flights` instead of flying it again."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.mission import Mission, load_mission
from companion.app.simulate import SimulationResult, SimulationSetup, simulate

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def shipped_mission(name: str) -> Mission:
    """One of the missions in missions/, by file stem."""
    return load_mission(MISSIONS / f"{name}.yaml")


@pytest.fixture(scope="session")
def flights():
    """``flights(mission, **setup)`` -> :class:`SimulationResult`, flown once per session.

    ``mission`` is a shipped mission's name or a :class:`Mission`; ``setup`` are the keyword
    arguments of :class:`SimulationSetup`."""
    cache: dict = {}

    def fly(mission: str | Mission, **setup) -> SimulationResult:
        key = (mission, tuple(sorted(setup.items())))
        if key not in cache:
            m = shipped_mission(mission) if isinstance(mission, str) else mission
            cache[key] = simulate(m, SimulationSetup(**setup))
        return cache[key]

    return fly


# ./test.sh runs two pytest-xdist workers (--dist loadgroup).  The flights against the simulator
# and the SITLs over real sockets keep wall-clock time (timeouts, speed-ups, setpoint delays), so
# they run one after another in one worker, the group below, while the other worker takes the
# offline tests (the math, the loader, offline flights, the first-run demo in a fresh copy).
_ON_THE_WIRE = {"test_fly.py", "test_fly_mavsdk.py", "test_load.py", "test_sitl_ardupilot.py", "test_sitl_px4.py"}


_SIMULATOR_LINKS = {"test_sim_endtoend.py"}  # the simulator's own links: one after another too


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in _ON_THE_WIRE:
            item.add_marker(pytest.mark.xdist_group("wire"))
        elif item.path.name in _SIMULATOR_LINKS:
            item.add_marker(pytest.mark.xdist_group("simulator"))
