"""Offline flight of a mission's follow phase: the guidance core closing the loop on the plant.

The loop owns time.  At the mission's control rate it measures the plant (with seeded sensor noise
when asked: :func:`sim.physics.environment.measure`, the noise ``flowpilot-sim --sensor-noise``
adds), runs :func:`companion.core.control.control_step`, and holds the command while the plant
integrates at ``plant_rate_hz`` in the wind of that tick (steady plus seeded gusts,
:class:`sim.physics.environment.Wind`, held over the tick: the gusts' fastest component,
30 / tau rad/s, is slow against the 50 Hz tick):

``paper``      the law's torque and thrust go straight into the rigid body
               (:class:`sim.physics.plant.WrenchCommand`), as in the paper's simulations; drag-free
               airframe (:meth:`sim.physics.params.QuadParams.paper`).
``autopilot``  the law's attitude setpoint (quaternion, body-rate feed-forward, normalised thrust)
               goes to the emulated ArduCopter (or, with ``autopilot``, PX4) attitude controller
               (:mod:`sim.autopilot.attitude`, calibrated against the autopilots' SITL), run at
               ``plant_rate_hz`` (400 Hz like ArduCopter's fast loop), which drives the rotors
               through the mixer and the motor lag; the IRIS airframe with drag (PX4: SIH's
               airframe; ``quad=QuadParams.arducopter_sitl()`` gives ArduCopter SITL's drag).

The vehicle starts holding station at the mission's start point and altitude, at the mission's
heading, as an autopilot holds it before it hands over: motionless over the ground, level in calm
air, tilted into the wind of the first tick (:func:`sim.physics.plant.trimmed_hover`); the follow
phase is engaged from the first tick.  End actions (hold, land, return) need
an autopilot's flight modes and are flown by ``companion fly`` against the MAVLink simulator.

Every flight ends: at the end condition (laps or time, or ``duration_s``), when it diverges (left
the fence, hit the ground, a non-finite command), or at the time cap, :func:`time_cap_s`:
``TIME_CAP_FACTOR`` x the nominal duration + ``TIME_CAP_MARGIN_S``, the nominal duration being
the distance from the start to the path plus the laps' length, flown at the mission's speed (a
flight with ``end.time_s`` or ``duration_s`` ends at that time first).  The status says what
happened (:func:`companion.mission.report.end_status`): ``completed``, ``never_reached`` (never
within 0.5 m of the path), ``laps_not_flown`` (the cap came before the laps), ``collided``,
``diverged``, ``failsafe`` (the wind check at engagement, :func:`companion.app.phases.check_wind`:
holding station took ``limits.wind_hold_share_max`` of the lean limit or more; ``companion fly``
would land the vehicle there, and the flight ends at once).

The report is computed from the true state of each tick (position, velocity, tilt, clearance: a
noisy measurement does not hide a collision) and the speed error the law computed; the same
whether or not the per-tick log rows are kept (``record_rows``: a campaign keeps none).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field as dataclass_field, replace
from typing import Callable

import numpy as np

import numba

from companion.core import frames
from companion.core.control import (L_SIZE, LawState, VehicleModel, VehicleState, _tick_kernel, control_step, engaged_config,
                                    pack_config, wind_hold_exceeded)
from companion.core.field import FieldOptions
from companion.core.frames import rotation_from_quat_kernel, swap_attitude_frames_kernel
from companion.app.flightlog import columns_from_rows, field_meta, record_row
from companion.mission import Mission
from companion.mission.progress import Progress, end_reached, track
from companion.app.phases import check_wind
from companion.mission.report import PATH_NEAR_M, Status, end_status, flight_report
from sim.autopilot.attitude import M_QUAT_RATES, AttitudeControllerParams, AttitudeControllerState
from sim.autopilot.attitude import _fly_kernel
from sim.physics.environment import SensorNoise, Wind
from sim.physics.params import QuadParams
from sim.physics.plant import MODE_WRENCH, S_POS, S_Q, S_VEL, S_W, PlantState, _quat_from_rotvec, _quat_mul, trimmed_hover
from sim.physics.plant import _steps_kernel

FIDELITIES = ("paper", "autopilot")
AUTOPILOTS = ("ardupilot", "px4", "legacy")
TIME_CAP_FACTOR = 2.0
TIME_CAP_MARGIN_S = 30.0
# compact per-tick record behind the report (columns of SimulationResult.flown)
FLOWN_COLUMNS = ("t_s", "east_m", "north_m", "vel_east_m_s", "vel_north_m_s", "speed_error_m_s", "path_error_m",
                 "clearance_m", "tilt_deg", "speed_share", "hold_share")


# the law's additions to the published one, each off (SimulationSetup's overrides)
_PUBLISHED_LAW = {"observer_bandwidth_rad_s": 0.0, "recovery_tilt_share": 0.0, "lean_reserve_share": 0.0}
LAWS = ("default", "published")


def law_overrides(law: str | None) -> dict:
    """The :class:`SimulationSetup` overrides of a law: ``published`` turns the disturbance observer,
    the recovery bounds and the lean reserve off (the paper's law exactly); ``default`` or None
    keeps the mission's."""
    if law not in (*LAWS, None):
        raise ValueError(f"law must be one of {LAWS}, got {law!r}")
    return dict(_PUBLISHED_LAW) if law == "published" else {k: None for k in _PUBLISHED_LAW}


@dataclass(frozen=True)
class SimulationSetup:
    """How to fly a mission offline.  ``duration_s`` replaces the mission's end condition;
    ``saturators``, ``field_options``, ``observer_bandwidth_rad_s``, ``recovery_tilt_share`` and
    ``lean_reserve_share`` (0 all three: the law as published, :func:`law_overrides`) override the
    mission's; ``start_enu_m`` (east, north; metres from home) replaces the mission's start point,
    as when a pilot takes off by hand and hands over somewhere else.

    The world: ``wind_ned_m_s`` steady wind (NED m/s, toward), ``gust_std_m_s`` and
    ``gust_time_constant_s`` its gusts, ``sensor_noise`` the standard deviations (position m,
    velocity m/s, attitude rad, body rate rad/s) of the noise on what the law measures, ``seed``
    the gusts' and the noise's realisation (as ``flowpilot-sim --seed``).  ``time_cap_s`` replaces
    the cap :func:`time_cap_s` derives; ``record_rows`` False keeps no per-tick log rows (the
    report is the same).  :meth:`from_mission` starts from a mission file's ``simulation:``
    section."""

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
    recovery_tilt_share: float | None = None
    lean_reserve_share: float | None = None
    start_enu_m: tuple[float, float] | None = None
    gust_std_m_s: float = 0.0
    gust_time_constant_s: float = 3.0
    sensor_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0
    time_cap_s: float | None = None
    record_rows: bool = True

    def __post_init__(self) -> None:
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {FIDELITIES}, got {self.fidelity!r}")
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {AUTOPILOTS}, got {self.autopilot!r}")
        SensorNoise(*self.sensor_noise)  # validates
        Wind(tuple(self.wind_ned_m_s), self.gust_std_m_s, self.gust_time_constant_s, n_components=1)
        if self.time_cap_s is not None and not self.time_cap_s > 0.0:
            raise ValueError(f"time_cap_s must be > 0, got {self.time_cap_s}")

    @classmethod
    def from_mission(cls, mission: Mission, **overrides) -> "SimulationSetup":
        """The setup a mission file's ``simulation:`` section describes (the defaults without one),
        with ``overrides`` (any field of this class) applied."""
        env = mission.simulation
        base = {}
        if env is not None:
            base = dict(fidelity=env.fidelity, autopilot=env.autopilot, wind_ned_m_s=tuple(env.wind_ned_m_s),
                        gust_std_m_s=env.gust_std_m_s, gust_time_constant_s=env.gust_time_constant_s,
                        sensor_noise=tuple(env.sensor_noise), seed=env.seed)
        return cls(**{**base, **overrides})


@dataclass(frozen=True)
class SimulationResult:
    """``meta`` (what was flown), ``rows`` (log rows, empty without ``record_rows``), ``report``
    (:func:`companion.mission.report.flight_report`) and ``flown``: the compact per-tick record
    the report is computed from (``FLOWN_COLUMNS``, numpy arrays, true state)."""

    meta: dict
    rows: list
    report: dict
    flown: dict = dataclass_field(default_factory=dict, repr=False)

    @property
    def columns(self) -> dict:
        return columns_from_rows(self.rows)


def nominal_duration_s(mission: Mission, start_enu_m: tuple[float, float] | None = None) -> float:
    """How long the follow phase takes if all goes to plan, s: ``end.time_s`` when given alone;
    for laps, the distance from the start to the (closed) path plus the laps' length at the mission's
    speed, each lengthened by the whole wall of every body it crosses (the field flies round a
    body, the long way if its vortex says so); the smaller of the two when both are given."""
    end = mission.end
    start = mission.start_enu_m if start_enu_m is None else start_enu_m
    laps_s = math.inf
    if end.laps is not None and mission.path.closed:
        path = mission.path
        here = np.asarray(start, dtype=float)[:2]
        approach = abs(path.signed_distance_m(here))
        lap_points = path.points_enu_m(360)
        approach_points = here + np.linspace(0.0, 1.0, 100)[:, None] * (path.closest_point_enu_m(here) - here)
        lap_detour = approach_detour = 0.0
        for body in mission.bodies:
            if body.clearances_m(lap_points).min() < 0.0:
                lap_detour += body.perimeter_m()
            if body.clearances_m(approach_points).min() < 0.0:
                approach_detour += body.perimeter_m()
        path_m = approach + approach_detour + end.laps * (path.length_m() + lap_detour)
        laps_s = path_m / mission.speed_m_s
    time_s = end.time_s if end.time_s is not None else math.inf
    nominal = min(laps_s, time_s)
    return nominal if math.isfinite(nominal) else 60.0


def time_cap_s(mission: Mission, start_enu_m: tuple[float, float] | None = None) -> float:
    """The longest an offline flight of the mission runs, s: ``TIME_CAP_FACTOR`` (2) x
    :func:`nominal_duration_s` + ``TIME_CAP_MARGIN_S`` (30 s)."""
    return TIME_CAP_FACTOR * nominal_duration_s(mission, start_enu_m) + TIME_CAP_MARGIN_S


def _airframe(setup: SimulationSetup) -> QuadParams:
    if setup.quad is not None:
        return setup.quad
    if setup.fidelity == "paper":
        return QuadParams.paper()
    return QuadParams.px4_sih() if setup.autopilot == "px4" else QuadParams()


def initial_state(mission: Mission, quad: QuadParams, start_enu_m: tuple[float, float] | None = None,
                  wind_ned_m_s=(0.0, 0.0, 0.0)) -> PlantState:
    """Holding station at the start point (the mission's unless given), mission altitude and
    heading, as the autopilot holds it before the follow phase engages: motionless, level in calm
    air, tilted into a wind (:func:`sim.physics.plant.trimmed_hover`)."""
    east, north = mission.start_enu_m if start_enu_m is None else start_enu_m
    pos_ned = frames.ned_from_enu([east, north, mission.altitude_m])
    return trimmed_hover(quad, pos_ned, math.radians(mission.yaw_deg), wind_ned_m_s)


# what the loop records a tick; the report's columns (FLOWN_COLUMNS) are computed from it at the end
_TICK = ("t_s", "east_m", "north_m", "vel_east_m_s", "vel_north_m_s", "e_east", "e_north", "qw", "qx", "qy", "qz",
         "speed_share", "hold_share")


def _flown_columns(ticks: np.ndarray, path, obstacles) -> dict:
    """FLOWN_COLUMNS from the per-tick record (rows of ``_TICK``), vectorised: the speed error
    |e| the law computed, the distance to the path, the clearance to the
    nearest real wall (NaN without obstacles), the tilt of the body z axis."""
    c = {name: ticks[:, i] for i, name in enumerate(_TICK)}
    east, north = c["east_m"], c["north_m"]
    path_error = np.abs(path.signed_distances_m(np.column_stack((east, north))))
    clearance = np.full(len(east), np.nan)
    for o in obstacles:
        cx = o.centre_enu_m[0] + o.velocity_enu_m_s[0] * (c["t_s"] - o.t0_s)  # where it is at each tick
        cy = o.centre_enu_m[1] + o.velocity_enu_m_s[1] * (c["t_s"] - o.t0_s)
        clearance = np.fmin(clearance, np.hypot(east - cx, north - cy) - o.radius_m)
    qw, qx, qy, qz = c["qw"], c["qx"], c["qy"], c["qz"]
    tilt_cos = 1.0 - 2.0 * (qx * qx + qy * qy) / (qw * qw + qx * qx + qy * qy + qz * qz)
    return {
        "t_s": c["t_s"], "east_m": east, "north_m": north, "vel_east_m_s": c["vel_east_m_s"],
        "vel_north_m_s": c["vel_north_m_s"], "speed_error_m_s": np.hypot(c["e_east"], c["e_north"]),
        "path_error_m": path_error, "clearance_m": clearance,
        "tilt_deg": np.degrees(np.arccos(np.clip(tilt_cos, -1.0, 1.0))), "speed_share": c["speed_share"],
        "hold_share": c["hold_share"],
    }


def _gusts(wind: Wind, t_s: np.ndarray) -> np.ndarray:
    """``wind.at(t)`` for every t of ``t_s`` (n,), as an (n, 3) array: the same sum of sinusoids,
    evaluated once for the whole flight instead of once a tick."""
    series = _GustSeries(wind, t_s)
    series.fill(len(t_s))
    return series.values


def _ahead(needed: int, done: int, total: int, step: int) -> int:
    """How far to compute a per-tick series that is done up to ``done`` and now needed up to
    ``needed``: a step of ``step`` rows at least, and the whole rest where under half a step
    would be left."""
    return total if total - needed < step // 2 else min(total, max(needed, done + step))


_BUFFERS = threading.local()


def _cos_buffers(rows: int, columns: int) -> list[np.ndarray]:
    """Three (rows, columns) arrays for :class:`_GustSeries`, views of buffers this thread keeps
    from flight to flight (a fresh array of some megabytes costs more in page faults than its
    sinusoids).  What a previous flight left in them does not matter: a row of the product
    depends on that row alone."""
    kept = getattr(_BUFFERS, "cos", None)
    if kept is None or kept[0].shape[0] < rows or kept[0].shape[1] != columns:
        kept = _BUFFERS.cos = [np.zeros((rows, columns)) for _ in range(3)]
    return [b[:rows] for b in kept]


class _GustSeries:
    """:func:`_gusts` of a flight's tick times, filled as the flight gets there (:meth:`fill`): a
    flight that ends before its time cap does not pay for the sinusoids of the ticks it never
    flies.  Each row is the one :func:`_gusts` gives for the whole series, bit for bit: the
    sinusoids of a row are computed alone (elementwise), and their weighted sum is always the
    product of the whole (n, components) matrix (rows not reached yet: whatever the buffer
    holds) with the amplitudes, as the BLAS product's summation order depends on where the row
    sits in it."""

    _STEP = 1024  # rows computed at a time

    def __init__(self, wind: Wind, t_s: np.ndarray):
        self._wind = wind
        self._t = t_s
        self._cos = _cos_buffers(len(t_s), wind._omega.shape[1])
        self.values = np.empty((len(t_s), 3))
        self.filled = 0

    def fill(self, k: int) -> np.ndarray:
        """Rows up to ``k`` (exclusive, at least) computed; returns :attr:`values`."""
        n = len(self._t)
        if k > self.filled:
            hi = _ahead(k, self.filled, n, self._STEP)
            w = self._wind
            t = self._t[self.filled : hi]
            for axis in range(3):
                block = self._cos[axis][self.filled : hi]  # cos(omega t + phase), in place
                np.multiply.outer(t, w._omega[axis], out=block)
                block += w._phase[axis]
                np.cos(block, out=block)
                self.values[:, axis] = w._steady[axis] + self._cos[axis] @ w._amp[axis]
            self.filled = hi
        return self.values


# The loop's per-tick work in one compiled kernel, for a chunk of ticks at a time (the progress
# along the path and the end condition are checked by the caller between chunks, in
# companion.mission.progress).  What each tick stores for the report (``_TICK``) and, with
# ``keep_inputs``, what the law saw (``_INPUT_*``: its state, the measured state) and the true
# state, from which the log rows are rebuilt by control_step afterwards (a pure function: the
# same outputs as the kernel's).
_INPUT_LAW = 0
_INPUT_MEASURED = L_SIZE  # pos ENU (3), vel ENU (3), R ENU<-FLU (9, row-major), rate FLU (3)
_INPUT_TRUE = L_SIZE + 18  # the plant's packed pos, vel, quat, rate (13, NED / FRD)
_INPUT_SIZE = L_SIZE + 31
_ENDED_NO, _ENDED_CAP, _ENDED_DIVERGED, _ENDED_FAILSAFE = 0, 1, 2, 3


@numba.njit(cache=True)
def _flight_kernel(cfg, fa, law, y, att_p, quad_p, att_y, paper, n_sub, plant_dt, ctrl_dt, k0, k1, cap_s,
                   gusts, wind_steady, normals, noise, limits, ticks, keep_inputs, inputs):
    """Ticks ``k0`` .. ``k1 - 1``: measure (``normals[k]`` times ``noise``: pos, vel, att, rate
    standard deviations; no noise when ``normals`` has no rows), :func:`_tick_kernel`, record,
    stop at the time cap, on divergence (``limits``: the fence's radius and ceiling) or at the
    wind check of the first tick (``limits[2]``), then ``n_sub`` plant steps under the command (the law's
    wrench in paper fidelity, else the emulated autopilot's fast loop) in that tick's wind
    (``gusts[k]``, or ``wind_steady`` when ``gusts`` has no rows).  Returns the last tick flown,
    why it stopped (``_ENDED_*``) and the law's, the plant's and the autopilot's states after it."""
    noisy = normals.shape[0] > 0
    k = k0
    for k in range(k0, k1):
        t = k * ctrl_dt
        pos_ned = y[S_POS:S_POS + 3].copy()
        vel_ned = y[S_VEL:S_VEL + 3].copy()
        q = y[S_Q:S_Q + 4].copy()
        rate_frd = y[S_W:S_W + 3].copy()
        if noisy:
            z = normals[k]
            if noise[2] > 0.0:
                q = _quat_mul(q, _quat_from_rotvec(noise[2] * z[6:9]))
            pos_ned = pos_ned + noise[0] * z[0:3]
            vel_ned = vel_ned + noise[1] * z[3:6]
            rate_frd = rate_frd + noise[3] * z[9:12]
        pos = np.array([pos_ned[1], pos_ned[0], -pos_ned[2]])
        vel = np.array([vel_ned[1], vel_ned[0], -vel_ned[2]])
        r = swap_attitude_frames_kernel(rotation_from_quat_kernel(q))
        rate_flu = np.array([rate_frd[0], -rate_frd[1], -rate_frd[2]])
        if keep_inputs:
            inputs[k, _INPUT_LAW:_INPUT_LAW + L_SIZE] = law
            inputs[k, _INPUT_MEASURED:_INPUT_MEASURED + 3] = pos
            inputs[k, _INPUT_MEASURED + 3:_INPUT_MEASURED + 6] = vel
            for i in range(3):
                for j in range(3):
                    inputs[k, _INPUT_MEASURED + 6 + 3 * i + j] = r[i, j]
            inputs[k, _INPUT_MEASURED + 15:_INPUT_MEASURED + 18] = rate_flu
            inputs[k, _INPUT_TRUE:_INPUT_TRUE + 13] = y[0:13]
        fa_t = (fa[0], fa[1], fa[2], fa[3], fa[4], fa[5], fa[6], fa[7], fa[8], fa[9], fa[10], t)
        new, scalars, torque, quat, w_frd, _, _, e_v, _, _, _, _, _, _ = _tick_kernel(
            cfg, fa_t, law, pos, vel, r, rate_flu, ctrl_dt)
        # the true state: a noisy measurement does not hide a collision
        p0, p1, p2 = y[S_POS + 1], y[S_POS], -y[S_POS + 2]
        row = ticks[k]
        row[0], row[1], row[2], row[3], row[4] = t, p0, p1, y[S_VEL + 1], y[S_VEL]
        row[5], row[6] = e_v[0], e_v[1]
        row[7], row[8], row[9], row[10] = y[S_Q], y[S_Q + 1], y[S_Q + 2], y[S_Q + 3]
        row[11] = scalars[3]
        row[12] = scalars[4]
        if t >= cap_s - 1e-9:
            return k, _ENDED_CAP, law, y, att_y
        if k == 0 and wind_hold_exceeded(scalars[4], limits[2]):  # the wind check at engagement (phases.check_wind)
            return k, _ENDED_FAILSAFE, law, y, att_y
        law = new
        # a NaN or an infinity anywhere makes the sum non-finite
        total = torque[0] + torque[1] + torque[2] + quat[0] + quat[1] + quat[2] + quat[3] + p0 + p1 + p2
        if not math.isfinite(total) or math.hypot(p0, p1) > limits[0] or p2 > limits[1] or p2 < 0.0:
            return k, _ENDED_DIVERGED, law, y, att_y  # left the fence, hit the ground, or a non-finite command
        wind = gusts[k] if gusts.shape[0] > 0 else wind_steady
        if paper:
            cmd = np.array([scalars[0], torque[0], -torque[1], -torque[2]])  # thrust, torque FRD
            y = _steps_kernel(quad_p, y, cmd, MODE_WRENCH, plant_dt, n_sub, wind)
        else:
            # sim.autopilot.attitude.fly's kernel: one setpoint message (quaternion normalised as
            # AttitudeTarget does) and n_sub fast-loop cycles
            norm = math.sqrt(quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3])
            thrust = min(1.0, max(0.0, scalars[1]))
            y, att_y = _fly_kernel(att_p, quad_p, att_y, y, True, M_QUAT_RATES, quat / norm, w_frd, thrust,
                                   plant_dt, n_sub, wind)
    return k, _ENDED_NO, law, y, att_y


_CHUNK_TICKS = 50  # ticks per kernel call: the progress callback's granularity
_NORMALS_STEP = 1024  # ticks of sensor-noise normals drawn at a time


def simulate(
    mission: Mission, setup: SimulationSetup = SimulationSetup(), progress: Callable[[float, float], None] | None = None
) -> SimulationResult:
    """Fly the mission's follow phase offline (see the module docstring); `progress(t_s, total_s)` is
    called about once a simulated second."""
    if setup.start_enu_m is not None and tuple(setup.start_enu_m) != tuple(mission.start_enu_m):
        # the mission from that start: its field's senses are those of the route from there
        mission = replace(mission, start_enu_m=(float(setup.start_enu_m[0]), float(setup.start_enu_m[1])))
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
    if setup.recovery_tilt_share is not None:
        config = replace(config, recovery_tilt_share=setup.recovery_tilt_share)
    if setup.lean_reserve_share is not None:
        config = replace(config, lean_reserve_share=setup.lean_reserve_share)
    ctrl_dt = 1.0 / mission.control_rate_hz
    n_sub = max(1, int(round(setup.plant_rate_hz * ctrl_dt)))
    plant_dt = ctrl_dt / n_sub
    start = mission.start_enu_m if setup.start_enu_m is None else setup.start_enu_m
    if setup.duration_s is not None:
        cap = setup.duration_s
    else:
        cap = setup.time_cap_s if setup.time_cap_s is not None else time_cap_s(mission, start)
    total = min(cap, setup.duration_s or nominal_duration_s(mission, start))
    fence = mission.limits.fence
    wind = Wind(tuple(setup.wind_ned_m_s), setup.gust_std_m_s, setup.gust_time_constant_s, seed=setup.seed)
    n_ticks = int(math.ceil(cap / ctrl_dt)) + 2
    gust_series = _GustSeries(wind, np.arange(n_ticks) * ctrl_dt) if setup.gust_std_m_s > 0.0 else None
    gusts = None if gust_series is None else gust_series.fill(1)
    wind_now = np.array(setup.wind_ned_m_s, dtype=float)
    noise = SensorNoise(*setup.sensor_noise)
    noisy = any(x > 0.0 for x in setup.sensor_noise)
    # the noise's normals, drawn as the flight gets there: the same stream, row after row, as
    # standard_normal((n_ticks, 12)) in one call
    noise_rng = np.random.default_rng(setup.seed) if noisy else None
    normals = np.empty((n_ticks, 12)) if noisy else None
    drawn = 0
    plant = initial_state(mission, quad, setup.start_enu_m, wind_now if gusts is None else gusts[0])
    hold_tilt_deg = math.degrees(frames.tilt_rad(frames.rotation_from_quat(plant.quat_ned_frd)))
    state = VehicleState.from_ned(plant.pos_ned_m, plant.vel_ned_m_s, plant.quat_ned_frd, plant.rate_frd_rad_s)
    config = engaged_config(config, state)  # the wind margin, measured holding station
    field = config.field
    cfg = config._packed if hasattr(config, "_packed") else pack_config(config)
    fa = field.kernel_args(0.0)  # (moving obstacles: t0 = 0, the start)
    law = LawState.engage(state, config).packed()  # holding station: unaccelerated
    y = plant.packed.copy()
    att_y = AttitudeControllerState().packed
    no_rows = np.empty((0, 3))
    gusts = no_rows if gusts is None else gusts
    normals = np.empty((0, 12)) if normals is None else normals
    noise_std = np.array([noise.pos_std_m, noise.vel_std_m_s, noise.att_std_rad, noise.rate_std_rad_s])
    # the kernel's limits: the fence's radius and ceiling (m), the wind check's hold share
    limits = np.array([fence.radius_m, fence.alt_max_m, mission.limits.wind_hold_share_max])
    ticks = np.full((n_ticks, len(_TICK)), np.nan)
    inputs = np.empty((n_ticks if setup.record_rows else 0, _INPUT_SIZE))
    prog = Progress()
    met = diverged = failsafe = False
    k = 0
    while True:
        if progress is not None:
            progress(k * ctrl_dt, total)
        k1 = min(k + _CHUNK_TICKS, n_ticks)
        if gust_series is not None:
            gust_series.fill(k1)
        if noise_rng is not None and drawn < k1:
            hi = _ahead(k1, drawn, n_ticks, _NORMALS_STEP)
            noise_rng.standard_normal(out=normals[drawn:hi])
            drawn = hi
        last, ended, law, y, att_y = _flight_kernel(
            cfg, fa, law, y, att_params.packed, quad.packed, att_y, setup.fidelity == "paper", n_sub, plant_dt,
            ctrl_dt, k, k1, cap, gusts, wind_now, normals, noise_std, limits, ticks, setup.record_rows, inputs)
        # the end condition at each tick of the chunk, on the progress up to that tick's position
        # (tick 0's is the progress before any)
        if k == 0 and end_reached(mission.end, prog, setup.duration_s):
            met, last = True, 0
        else:
            first = max(k, 1)
            prog, at = track(prog, mission.path, ticks[first : last + 1, 1:3], ctrl_dt, mission.end, setup.duration_s)
            if at >= 0:
                met, last = True, first + at
        if not met and ended == _ENDED_NO and last + 1 >= n_ticks:
            ended = _ENDED_CAP  # (the cap stops the kernel first: n_ticks leaves room past it)
        if met or ended != _ENDED_NO:
            diverged = not met and ended == _ENDED_DIVERGED
            failsafe = not met and ended == _ENDED_FAILSAFE
            k = last
            break
        k = last + 1
    rows = [] if not setup.record_rows else _log_rows(config, field, inputs[: k + 1], ctrl_dt)
    columns = _flown_columns(ticks[: k + 1], mission.path, field.obstacles)
    reached = bool(np.any(columns["path_error_m"] < PATH_NEAR_M))
    # a flight that hit a wall before the failsafe landed it collided (flight_report says so)
    hit = bool(np.any(columns["clearance_m"] < 0.0))
    status = end_status(met, reached, diverged, failsafe and not hit)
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
        "autopilot": setup.autopilot if setup.fidelity == "autopilot" else None,
        "saturators": config.gains.saturators,
        "field_options": meta["options"],
        "laps": round(prog.laps, 3),
        "laps_asked": mission.end.laps if setup.duration_s is None else None,
        "time_cap_s": round(cap, 3),
        "wind_ned_m_s": [float(x) for x in setup.wind_ned_m_s],
        # what holding station in the first tick's wind takes of the lean limit: near 1, the
        # airframe has little tilt left to brake or turn with downwind
        "hold_lean_share": round(hold_tilt_deg / mission.limits.angle_max_deg, 3),
        "windward_m": meta["windward_m"],  # the field's wind margin, measured holding station
        "gust_std_m_s": setup.gust_std_m_s,
        "sensor_noise": list(setup.sensor_noise),
        "seed": setup.seed,
    }
    if status is Status.FAILSAFE:
        extra["failsafe"] = check_wind(float(columns["hold_share"][0]), mission.limits.wind_hold_share_max).reason
    report = flight_report(columns, status, extra)
    return SimulationResult(meta, rows, report, columns)


def _log_rows(config, field, inputs: np.ndarray, ctrl_dt: float) -> list:
    """The log rows of the ticks whose inputs :func:`_flight_kernel` kept: each tick's law state and
    measured state through :func:`control_step` again (pure, so the same outputs the flight had),
    with the true state beside them."""
    rows = []
    m = _INPUT_MEASURED
    for k, x in enumerate(inputs):
        t = k * ctrl_dt
        measured = VehicleState(x[m : m + 3].copy(), x[m + 3 : m + 6].copy(), x[m + 6 : m + 15].reshape(3, 3).copy(),
                                x[m + 15 : m + 18].copy())
        out, _ = control_step(config, LawState.unpack(x[_INPUT_LAW : _INPUT_LAW + L_SIZE].copy()), measured, ctrl_dt, t)
        y = x[_INPUT_TRUE : _INPUT_TRUE + 13]
        truth = VehicleState.from_ned(y[S_POS : S_POS + 3], y[S_VEL : S_VEL + 3], y[S_Q : S_Q + 4], y[S_W : S_W + 3])
        rows.append(record_row(t, "follow", truth, out, field))
    return rows


def plant_pos_enu(plant: PlantState) -> np.ndarray:
    return frames.enu_from_ned(plant.pos_ned_m)
