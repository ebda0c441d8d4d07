"""Offline flight of a mission's follow phase: the guidance core closing the loop on the plant.

The loop owns time.  At the mission's control rate it measures the plant (optionally with seeded
sensor noise), runs :func:`companion.core.control.control_step`, and holds the command while the plant
integrates at ``plant_rate_hz``:

``paper``      the law's torque and thrust go straight into the rigid body
               (:class:`sim.physics.plant.WrenchCommand`), as in the paper's simulations; drag-free
               airframe (:meth:`sim.physics.params.QuadParams.paper`).
``autopilot``  the law's attitude setpoint (quaternion, body-rate feed-forward, normalised thrust)
               goes to the emulated ArduCopter (or, with ``autopilot``, PX4) attitude controller
               (:mod:`sim.autopilot.attitude`, calibrated against the autopilots' SITL), run at
               ``plant_rate_hz`` (400 Hz like ArduCopter's fast loop), which drives the rotors
               through the mixer and the motor lag; the IRIS airframe with drag (PX4: SIH's
               airframe; ``quad=QuadParams.arducopter_sitl()`` gives ArduCopter SITL's drag).

The vehicle starts hovering at the mission's start point and altitude, level, at the mission's
heading; the follow phase is engaged from the first tick.  End actions (hold, land, return) need
an autopilot's flight modes and are flown by ``companion fly`` against the MAVLink simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from companion.core import frames
from companion.core.control import LawState, VehicleModel, VehicleState, control_step
from companion.core.field import FieldOptions
from companion.app.flightlog import columns_from_rows, field_meta, record_row
from companion.mission import Mission
from companion.mission.progress import Progress, advance, end_reached, nominal_duration_s
from companion.mission.report import Status, flight_report
from sim.autopilot.attitude import AttitudeControllerParams, AttitudeControllerState, AttitudeTarget
from sim.autopilot.attitude import fly as fly_attitude
from sim.physics.params import QuadParams
from sim.physics.plant import PlantState, WrenchCommand, step_many

FIDELITIES = ("paper", "autopilot")
AUTOPILOTS = ("ardupilot", "px4", "legacy")


@dataclass(frozen=True)
class SimulationSetup:
    """How to fly a mission offline.  ``duration_s`` replaces the mission's end condition;
    ``saturators``, ``field_options`` and ``observer_bandwidth_rad_s`` (0: the law as published)
    override the mission's; ``start_enu_m`` (east, north; metres from home) replaces the mission's start
    point, as when a pilot takes off by hand and hands over somewhere else."""

    fidelity: str = "paper"
    autopilot: str = "ardupilot"  # autopilot fidelity: the emulated "ardupilot", "px4" or "legacy"
    saturators: int | None = None
    duration_s: float | None = None
    field_options: FieldOptions | None = None
    plant_rate_hz: float = 400.0
    quad: QuadParams | None = None
    attitude: AttitudeControllerParams | None = None
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    observer_bandwidth_rad_s: float | None = None
    start_enu_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {FIDELITIES}, got {self.fidelity!r}")
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {AUTOPILOTS}, got {self.autopilot!r}")


@dataclass(frozen=True)
class SimulationResult:
    meta: dict
    rows: list
    report: dict

    @property
    def columns(self) -> dict:
        return columns_from_rows(self.rows)


def _airframe(setup: SimulationSetup) -> QuadParams:
    if setup.quad is not None:
        return setup.quad
    if setup.fidelity == "paper":
        return QuadParams.paper()
    return QuadParams.px4_sih() if setup.autopilot == "px4" else QuadParams()


def initial_state(mission: Mission, quad: QuadParams, start_enu_m: tuple[float, float] | None = None) -> PlantState:
    """Hovering at the start point (the mission's unless given), mission altitude and heading, level."""
    east, north = mission.start_enu_m if start_enu_m is None else start_enu_m
    pos_ned = frames.ned_from_enu([east, north, mission.altitude_m])
    quat = frames.quat_from_euler(0.0, 0.0, math.radians(mission.yaw_deg))
    return PlantState.hovering(quad, pos_ned, quat)


def simulate(
    mission: Mission, setup: SimulationSetup = SimulationSetup(), progress: Callable[[float, float], None] | None = None
) -> SimulationResult:
    """Fly the mission's follow phase offline; `progress(t_s, total_s)` is called about once a
    simulated second."""
    quad = _airframe(setup)
    output = "torque" if setup.fidelity == "paper" else "attitude"
    # The torque output needs the plant's own mass and inertia; the drag model is the mission's,
    # except in paper fidelity, whose drag-free model (the paper's) must be matched by none.
    model = mission.vehicle
    att_params = setup.attitude or AttitudeControllerParams.for_autopilot(
        setup.autopilot, angle_max_rad=math.radians(mission.limits.angle_max_deg))
    vehicle = VehicleModel(
        quad.mass_kg,
        tuple(quad.inertia_frd_kg_m2),
        0.0 if setup.fidelity == "paper" else model.drag_per_s,
        0.0 if setup.fidelity == "paper" else model.drag_quadratic_per_m,
    )
    config = mission.controller_config(
        output=output,
        hover_thrust_norm=quad.hover_thrust_norm,
        vehicle=vehicle,
        saturators=setup.saturators,
        field_options=setup.field_options,
        tilt_compensated_thrust=setup.fidelity == "paper" or not att_params.angle_boost,
    )
    if setup.observer_bandwidth_rad_s is not None:
        config = replace(config, observer_bandwidth_rad_s=setup.observer_bandwidth_rad_s)
    field = config.field
    ctrl_dt = 1.0 / mission.control_rate_hz
    n_sub = max(1, int(round(setup.plant_rate_hz * ctrl_dt)))
    plant_dt = ctrl_dt / n_sub
    att_state = AttitudeControllerState()
    wind = np.asarray(setup.wind_ned_m_s, dtype=float)
    start = mission.start_enu_m if setup.start_enu_m is None else setup.start_enu_m
    total = setup.duration_s or nominal_duration_s(mission.end, mission.path, mission.speed_m_s, start)
    fence = mission.limits.fence

    plant = initial_state(mission, quad, setup.start_enu_m)
    state = VehicleState.from_ned(plant.pos_ned_m, plant.vel_ned_m_s, plant.quat_ned_frd, plant.rate_frd_rad_s)
    law = LawState.engage(state)
    prog = Progress()
    rows: list = []
    status = Status.INCOMPLETE
    k = 0
    next_progress = 0.0
    while True:
        t = k * ctrl_dt
        state = VehicleState.from_ned(plant.pos_ned_m, plant.vel_ned_m_s, plant.quat_ned_frd, plant.rate_frd_rad_s)
        out, law = control_step(config, law, state, ctrl_dt)
        rows.append(record_row(t, "follow", state, out, field))
        if progress is not None and t >= next_progress:
            progress(t, total)
            next_progress += 1.0
        if end_reached(mission.end, prog, setup.duration_s):
            status = Status.COMPLETED
            break
        p = state.pos_enu_m
        command_finite = np.all(np.isfinite(out.torque_flu_n_m)) and np.all(np.isfinite(out.quat_ned_frd))
        if (
            not command_finite
            or not np.all(np.isfinite(p))
            or math.hypot(p[0], p[1]) > fence.radius_m
            or p[2] > fence.alt_max_m
            or p[2] < 0.0
        ):
            status = Status.DIVERGED  # left the fence, hit the ground, or the command stopped being finite
            break
        if setup.fidelity == "paper":
            cmd = WrenchCommand(out.thrust_n, frames.frd_from_flu(out.torque_flu_n_m))
            plant = step_many(quad, plant, cmd, plant_dt, n_sub, wind)
        else:
            target = AttitudeTarget(out.quat_ned_frd, out.rate_frd_rad_s, out.thrust_norm)
            plant, att_state = fly_attitude(att_params, quad, att_state, plant, target, plant_dt, n_sub, wind)
        prog = advance(prog, mission.path, plant_pos_enu(plant), ctrl_dt)
        k += 1
    meta = {
        "mission": mission.name,
        "source": mission.source,
        "mode": "simulate",
        "fidelity": setup.fidelity,
        "saturators": config.gains.saturators,
        "control_rate_hz": mission.control_rate_hz,
        "plant_rate_hz": setup.plant_rate_hz,
        **field_meta(field),
    }
    extra = {
        "mission": mission.name,
        "fidelity": setup.fidelity,
        "saturators": config.gains.saturators,
        "field_options": meta["options"],
        "laps": round(prog.laps, 3),
    }
    report = flight_report(columns_from_rows(rows), status, extra)
    return SimulationResult(meta, rows, report)


def plant_pos_enu(plant: PlantState) -> np.ndarray:
    return frames.enu_from_ned(plant.pos_ned_m)
