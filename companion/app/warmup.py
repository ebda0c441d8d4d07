"""Compile ahead: every numba kernel the flight path calls runs once before the link is opened.

numba compiles a kernel on its first call (or loads it from the on-disk cache,
:mod:`flowpilot.compiled`).  A kernel first called in flight would stall the control loop
for as long as it compiles (tens of seconds on a fresh install: no setpoints, no heartbeat, the
link failsafes trip).  So ``companion fly`` and ``companion check`` run :func:`flight_path` before
they open the link, and the simulator runs its own warm-up (:func:`sim.runner.warm_up`) before
it serves links: after that, nothing the flight calls compiles.

Why before the link and not in a thread beside it: numba's compiler is Python code that holds the
interpreter lock most of the time, so an event loop beside it would answer late anyway; before the
link is open there is nothing to answer and nothing to trip (the autopilot has not seen the
companion yet, and preflight then waits for the vehicle to be ready).

:func:`flight_path` calls the kernels the way :class:`companion.app.flight.Flight` does, on the mission
being flown (its field, obstacles and path), with both saturator orders, both thrust
conventions, with and without body-rate limits, at states near the start, fast, tilted, near each
obstacle and inside one.  :func:`dispatchers` and :func:`signatures` list what is compiled, so a
test can check that a flight compiled nothing new.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import replace

import numpy as np

log = logging.getLogger("companion.warmup")

MESSAGE = "compiling the guidance kernels (first run after install/update, a minute or two)..."


def _states(mission) -> list:
    """Vehicle states (ENU, the mission's frame) the flight may see, built from NED arrays as the
    telemetry session builds them."""
    from companion.core import frames
    from companion.core.control import VehicleState

    alt = float(mission.altitude_m)
    start = np.asarray(mission.start_enu_m, dtype=float)[:2]
    points = [start, start + 3.0, np.array([0.0, 0.0])]
    for o in mission.obstacles:
        c = np.asarray(o.centre_enu_m, dtype=float)
        points += [c + np.array([o.radius_m + 0.6, 0.0]), c + np.array([0.0, 0.5 * o.radius_m])]
    states = []
    for k, p in enumerate(points):
        tilt = 0.05 * (k % 3)
        quat = frames.quat_from_euler(tilt, -tilt, 0.3 * k)
        pos_ned = np.array([float(p[1]), float(p[0]), -alt + 0.2 * (k % 2)])
        vel_ned = np.array([0.5 * (k % 4), 1.5 - 0.3 * k, 0.1])
        rate = np.array([0.01 * k, -0.02, 0.03])
        states.append(VehicleState.from_ned(pos_ned, vel_ned, np.array([float(q) for q in quat]), rate))
    return states


def _configs(mission) -> list:
    """The controller configurations a flight of this mission may use (attitude output)."""
    from companion.core.field import Obstacle

    variants = [mission]
    if mission.obstacles:
        variants.append(replace(mission, obstacles=()))
    else:
        variants.append(replace(mission, obstacles=(Obstacle((4.0, 8.0), 2.0, "warm-up"),)))
    configs = []
    for m in variants:
        for saturators in (3, 4):
            for tilt_compensated in (True, False):
                for rates in (None, (3.84, 3.84, None)):
                    try:
                        configs.append(m.controller_config(
                            output="attitude", hover_thrust_norm=0.5, saturators=saturators,
                            tilt_compensated_thrust=tilt_compensated, rate_max_frd_rad_s=rates))
                    except TypeError:  # a law without body-rate limits
                        configs.append(m.controller_config(
                            output="attitude", hover_thrust_norm=0.5, saturators=saturators,
                            tilt_compensated_thrust=tilt_compensated))
    return configs


def flight_path(mission) -> int:
    """Call every kernel ``companion fly`` calls while following ``mission`` (see the module
    docstring); returns the number of control ticks computed."""
    from companion.core.control import LawState, control_step
    from companion.app.flightlog import record_row
    from companion.app.phases import check_wind
    from companion.mission.progress import Progress, advance

    states = _states(mission)
    ticks = 0
    for config in _configs(mission):
        law = LawState.engage(states[0], config)  # as the flight engages: with the hold it starts from
        progress = Progress()
        for k, state in enumerate(states):
            for dt in (0.02, 0.005):
                out, law = control_step(config, law, state, dt)
                if ticks == 0:  # the wind check on the engaging tick
                    check_wind(out.hold_share, mission.limits.wind_hold_share_max)
                record_row(0.02 * ticks, "follow", state, out, config.field)
                progress = advance(progress, mission.path, state.pos_enu_m, dt)
                ticks += 1
            for o in mission.obstacles:
                o.clearance_m(state.pos_enu_m)
    return ticks


def dispatchers(packages: tuple[str, ...] = ("companion", "sim")) -> dict:
    """Every numba dispatcher defined in the loaded modules of ``packages``: {"module.name": d}."""
    from numba.core.registry import CPUDispatcher

    found = {}
    for name, module in list(sys.modules.items()):
        if module is None or name.split(".")[0] not in packages:
            continue
        for attr, value in list(vars(module).items()):
            if isinstance(value, CPUDispatcher) and getattr(value.py_func, "__module__", None) == name:
                found[f"{name}.{attr}"] = value
    return found


def signatures(found: dict | None = None) -> dict[str, frozenset]:
    """The signatures each dispatcher has compiled (or loaded from the cache) so far."""
    found = dispatchers() if found is None else found
    return {name: frozenset(d.signatures) for name, d in found.items()}


def compiled_since(before: dict[str, frozenset], after: dict[str, frozenset]) -> dict[str, list]:
    """The signatures in ``after`` that ``before`` lacks, by dispatcher."""
    new = {}
    for name, sigs in after.items():
        extra = sigs - before.get(name, frozenset())
        if extra:
            new[name] = sorted(str(s) for s in extra)
    return new
