"""Shared fixtures: offline flights, each flown once per test session.

numba compiles (or loads from its cache) the plant, the field and the law on first use, and a
60 s mission takes about half a second to fly afterwards; tests that look at the same flight share
it through :func:`flights` instead of flying it again."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from companion.mission import Mission, load_mission
from companion.app.simulate import SimulationResult, SimulationSetup, simulate

MISSIONS = Path(__file__).resolve().parent.parent / "missions"

# The fuzz tests (tests/test_fuzz_*.py): a modest number of examples in the normal suite (the
# whole set in well under a minute); bench/fuzz.py runs them for a long budget.  An example that
# takes longer than the deadline fails as a hang would (pytest-timeout catches one that never ends).
# FLOWPILOT_FUZZ_PROFILE selects another profile, e.g. "long" for a few thousand examples per test.
settings.register_profile("ci", max_examples=75, deadline=10_000, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("long", parent=settings.get_profile("ci"), max_examples=5000)
settings.load_profile(os.environ.get("FLOWPILOT_FUZZ_PROFILE", "ci"))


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
# offline tests (the math, the loader, offline flights, the first-run demo in a fresh copy).  The
# flights in lockstep (the simulator waits for each setpoint) are indifferent to the load beside
# them but make a lot of it (two processes handing frames back and forth as fast as they can): beside
# a SITL flight at 2x they starved PX4 of CPU (it lagged its setpoints and flew into an obstacle), so
# they run in the same worker, one after another with the others.
_ON_THE_WIRE = {"test_fence_endtoend.py", "test_fly.py", "test_fly_mavsdk.py", "test_fly_moving.py", "test_live_flight.py",
                "test_load.py", "test_signing_endtoend.py", "test_sim_endtoend.py", "test_sitl_ardupilot.py",
                "test_sitl_px4.py"}


def pytest_configure(config):
    """Before xdist starts its workers (in the controlling process only): compile every kernel
    the tests' flights call, once, into the on-disk cache, so that the workers and the processes
    they start load them instead of compiling the same kernels side by side (on a cold cache,
    two compiles at once on two cores ran past the tests' time limits)."""
    if hasattr(config, "workerinput") or config.getoption("numprocesses", None) in (None, 0):
        return
    from companion.app import warmup
    from sim.autopilot.personality import PERSONALITIES
    from sim.mavlink import SimConfig
    from sim.runner import warm_up

    for autopilot in ("ardupilot", "px4"):
        warm_up(SimConfig(personality=PERSONALITIES[autopilot]))
    for name in ("paper_circle", "paper_obstacles", "paper_experiment"):
        warmup.flight_path(shipped_mission(name))
    simulate(shipped_mission("paper_obstacles"), SimulationSetup(fidelity="autopilot", duration_s=1.0, record_rows=False))
    simulate(shipped_mission("paper_obstacles"), SimulationSetup(fidelity="paper", duration_s=1.0, record_rows=False))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in _ON_THE_WIRE:
            item.add_marker(pytest.mark.xdist_group("wire"))
