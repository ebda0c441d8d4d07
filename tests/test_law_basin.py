"""The law's basin: from random states in a stated envelope the law returns to tracking with no
sustained oscillation, and the measured tilt keeps the lean limit.

Envelope (every state drawn at random, seeded): tilt 0 to the lean limit (30 deg) toward any
azimuth, body rates of any direction up to 3 rad/s, a velocity up to 5 m/s off the field's
(Kv V at the start), level altitude; on the approach of ``paper_circle``, 65 m from the circle,
where the field is nearly uniform, at the mission's heading.  Flown in paper fidelity (the law's torque
into the rigid body) and in autopilot fidelity (the law's attitude setpoints into the emulated
ArduCopter and PX4 attitude controllers, which fly the setpoint's tilt as sent, as the real ones do).

The tilt bound.  A vehicle that starts tilting outward cannot stop at once: with angular
acceleration at most ``a`` its tilt passes the starting one by ``w^2 / (2 a)`` at least (``w`` the
outward tilt rate).  So the bound for each state is the lean limit, or, where the state itself
makes that impossible, its tilt plus that braking distance; in paper fidelity ``a`` is the law's
angular-acceleration limit (the IRIS+'s ATC_ACCEL_R/P_MAX, 18.85 rad/s^2).  In autopilot fidelity
the autopilot brakes the initial rate with its own rate loop, not time-optimally, and its attitude
loop overshoots a target (the calibrated steps: none for ArduCopter, 11 % for PX4): the bound adds
10 % of the lean limit (3 deg) for that, and the braking distance at half the vehicle's angular
acceleration limit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.core import frames
from companion.core.control import LawState, VehicleModel, VehicleState, control_step
from conftest import shipped_mission
from sim.autopilot.attitude import AttitudeControllerParams, AttitudeControllerState, AttitudeTarget
from sim.autopilot.attitude import fly as fly_attitude
from sim.physics.params import QuadParams
from sim.physics.plant import PlantState, WrenchCommand, step_many

LEAN_LIMIT_DEG = 30.0
RATE_MAX_RAD_S = 3.0
SPEED_ERROR_MAX_M_S = 5.0
FLIGHT_S = 14.0
TAIL_S = 3.0  # the last seconds, where tracking must hold
PLANT_HZ = 400.0
ACCEL_MAX_RAD_S2 = 18.85  # VehicleModel.angular_accel_max_rad_s2 (roll, pitch)
AUTOPILOT_OVERSHOOT_DEG = 0.1 * LEAN_LIMIT_DEG
STATES_PER_CASE = 40
# 25 m behind paper_circle's start on its line of approach, 65 m from the circle: the flights end
# before the field turns onto the circle
ENGAGE_ENU_M = (-20.0, -15.0)
TICK_DEG = 0.01  # the lean brake is continuous in time, the command held for a tick


@dataclasses.dataclass(frozen=True)
class Flight:
    t_s: np.ndarray
    tilt_deg: np.ndarray
    speed_error_m_s: np.ndarray
    tilt_error_deg: np.ndarray  # |t - t_des| of the law (its tilt against the feasible reference)
    tilt_bound_deg: float

    def tail(self) -> np.ndarray:
        return self.t_s >= self.t_s[-1] - TAIL_S

    @property
    def recovery_s(self) -> float:
        """From when on the speed error stays below 0.1 m/s (inf: never)."""
        bad = np.nonzero(self.speed_error_m_s >= 0.1)[0]
        if len(bad) == 0:
            return 0.0
        return math.inf if bad[-1] == len(self.t_s) - 1 else float(self.t_s[bad[-1] + 1])


def _setup(fidelity: str, autopilot: str, recovery_tilt_share: float | None, limited: bool):
    mission = shipped_mission("paper_circle")
    quad = QuadParams.paper() if fidelity == "paper" else (QuadParams.px4_sih() if autopilot == "px4" else QuadParams())
    att = AttitudeControllerParams.for_autopilot(autopilot, angle_max_rad=math.radians(LEAN_LIMIT_DEG))
    if limited:
        att = att.replace(setpoint_tilt_limited=True)
    drag = (0.0, 0.0) if fidelity == "paper" else (mission.vehicle.drag_per_s, mission.vehicle.drag_quadratic_per_m)
    vehicle = VehicleModel(quad.mass_kg, tuple(quad.inertia_frd_kg_m2), *drag)
    config = mission.controller_config(
        output="torque" if fidelity == "paper" else "attitude",
        hover_thrust_norm=quad.hover_thrust_norm,
        vehicle=vehicle,
        tilt_compensated_thrust=fidelity == "paper" or not att.angle_boost,
    )
    if recovery_tilt_share is not None:
        config = dataclasses.replace(config, recovery_tilt_share=recovery_tilt_share)
    return mission, quad, att, config


def random_states(seed: int, n: int, quad: QuadParams, config, mission):
    """n plant states of the envelope, and for each the tilt bound's braking part (tilt + w^2/2a, deg)."""
    rng = np.random.default_rng(seed)
    pos_enu = np.array([*ENGAGE_ENU_M, mission.altitude_m])
    yaw = math.radians(mission.yaw_deg)
    probe = VehicleState(pos_enu, np.zeros(3), np.eye(3), np.zeros(3))
    out, _ = control_step(config, LawState.engage(probe), probe, 0.02)
    vel_des = np.asarray(out.vel_des_enu_m_s)
    states = []
    for _ in range(n):
        tilt = math.radians(LEAN_LIMIT_DEG) * rng.uniform(0.0, 1.0)
        azimuth = rng.uniform(-math.pi, math.pi)
        rate = rng.normal(size=3)
        rate *= RATE_MAX_RAD_S * rng.uniform(0.0, 1.0) / np.linalg.norm(rate)
        heading = rng.uniform(-math.pi, math.pi)
        dv = SPEED_ERROR_MAX_M_S * rng.uniform(0.0, 1.0) * np.array([math.cos(heading), math.sin(heading)])
        # body z tilted by `tilt` toward `azimuth` (body axes), then the mission's heading
        q = frames.quat_from_euler(tilt * math.sin(azimuth), tilt * math.cos(azimuth), yaw)
        plant = PlantState(
            pos_ned_m=frames.ned_from_enu(pos_enu),
            vel_ned_m_s=frames.ned_from_enu([*(vel_des + dv), 0.0]),
            quat_ned_frd=q,
            rate_frd_rad_s=rate,
            rotor_rad_s=np.full(4, quad.hover_rotor_rad_s),
        )
        states.append(plant)
    return states


def _tilt_deg(plant: PlantState) -> float:
    r = frames.rotation_from_quat(plant.quat_ned_frd)
    return math.degrees(math.acos(min(1.0, max(-1.0, r[2, 2]))))


def _outward_tilt_rate(plant: PlantState) -> float:
    """d(tilt)/dt of the state (rad/s; > 0 tilting further)."""
    r = frames.rotation_from_quat(plant.quat_ned_frd)
    w_ned = r @ np.asarray(plant.rate_frd_rad_s)
    down = r[:, 2]  # body z (down) in NED
    down_dot = np.cross(w_ned, down)
    s = math.sqrt(max(1e-12, 1.0 - down[2] ** 2))
    return float(-down_dot[2] / s)


def tilt_bound_deg(plant: PlantState, fidelity: str) -> float:
    w = max(0.0, _outward_tilt_rate(plant))
    if fidelity == "paper":
        braking = _tilt_deg(plant) + math.degrees(w * w / (2.0 * ACCEL_MAX_RAD_S2))
        return max(LEAN_LIMIT_DEG, braking)
    braking = _tilt_deg(plant) + math.degrees(w * w / ACCEL_MAX_RAD_S2)
    return max(LEAN_LIMIT_DEG, braking) + AUTOPILOT_OVERSHOOT_DEG


def fly_from(plant: PlantState, fidelity: str, quad, att, config, mission, seconds: float = FLIGHT_S) -> Flight:
    """The offline loop of companion.app.simulate, engaged at `plant`."""
    dt = 1.0 / mission.control_rate_hz
    n_sub = max(1, int(round(PLANT_HZ * dt)))
    bound = tilt_bound_deg(plant, fidelity)
    state = VehicleState.from_ned(plant.pos_ned_m, plant.vel_ned_m_s, plant.quat_ned_frd, plant.rate_frd_rad_s)
    law = LawState.engage(state)
    att_state = AttitudeControllerState()
    wind = np.zeros(3)
    t, tilt, ev, et = [], [], [], []
    for k in range(int(round(seconds / dt))):
        state = VehicleState.from_ned(plant.pos_ned_m, plant.vel_ned_m_s, plant.quat_ned_frd, plant.rate_frd_rad_s)
        out, law = control_step(config, law, state, dt)
        t.append(k * dt)
        tilt.append(_tilt_deg(plant))
        ev.append(float(np.hypot(*out.vel_error_enu_m_s)))
        et.append(math.degrees(math.atan(float(np.hypot(*(out.tilt - out.tilt_des))))))
        if fidelity == "paper":
            cmd = WrenchCommand(out.thrust_n, frames.frd_from_flu(out.torque_flu_n_m))
            plant = step_many(quad, plant, cmd, dt / n_sub, n_sub, wind)
        else:
            target = AttitudeTarget(out.quat_ned_frd, out.rate_frd_rad_s, out.thrust_norm)
            plant, att_state = fly_attitude(att, quad, att_state, plant, target, dt / n_sub, n_sub, wind)
        if not np.all(np.isfinite(plant.pos_ned_m)):
            break
    return Flight(np.array(t), np.array(tilt), np.array(ev), np.array(et), bound)


def fly_envelope(fidelity: str, autopilot: str = "ardupilot", n: int = STATES_PER_CASE, seed: int = 8,
                 recovery_tilt_share: float | None = None, limited: bool = False) -> list[Flight]:
    mission, quad, att, config = _setup(fidelity, autopilot, recovery_tilt_share, limited)
    return [fly_from(p, fidelity, quad, att, config, mission) for p in random_states(seed, n, quad, config, mission)]


CASES = [("paper", "ardupilot"), ("autopilot", "ardupilot"), ("autopilot", "px4")]


@pytest.fixture(scope="module")
def envelope_flights():
    return {case: fly_envelope(*case, seed=8 + i) for i, case in enumerate(CASES)}


@pytest.mark.parametrize("case", CASES, ids=["paper", "ardupilot", "px4"])
def test_from_any_state_in_the_envelope_the_law_returns_to_tracking(envelope_flights, case):
    """Over the last 3 s of a 14 s flight: speed error below 0.05 m/s and the law's tilt within
    0.5 deg of its reference (no oscillation left: a 1.5 m loop at 2 m/s is metres per second of
    speed error); the tilt itself still follows the field, which turns as the vehicle nears the
    circle."""
    for i, f in enumerate(envelope_flights[case]):
        tail = f.tail()
        assert f.speed_error_m_s[tail].max() < 0.05, (case, i, f.speed_error_m_s[tail].max())
        assert f.tilt_error_deg[tail].max() < 0.5, (case, i, f.tilt_error_deg[tail].max())
        assert f.recovery_s <= FLIGHT_S - TAIL_S, (case, i, f.recovery_s)


@pytest.mark.parametrize("case", CASES, ids=["paper", "ardupilot", "px4"])
def test_from_any_state_in_the_envelope_the_tilt_keeps_the_lean_limit(envelope_flights, case):
    """The measured tilt never exceeds the lean limit, but for the state's own braking distance
    and, in autopilot fidelity, the attitude loop's overshoot (module docstring).  0.01 deg: the
    command is held for a 20 ms tick while the lean brake is continuous in time."""
    for i, f in enumerate(envelope_flights[case]):
        assert f.tilt_deg.max() <= f.tilt_bound_deg + TICK_DEG, (case, i, f.tilt_deg.max(), f.tilt_bound_deg)
    # after the first second (the initial rate is braked by then) the lean limit itself holds
    late = [f.tilt_deg[f.t_s >= 1.0].max() for f in envelope_flights[case]]
    slack = TICK_DEG if case[0] == "paper" else AUTOPILOT_OVERSHOOT_DEG
    assert max(late) <= LEAN_LIMIT_DEG + slack, (case, max(late))


def test_paper_circle_started_pitching_at_2_rad_s_recovers():
    """paper_circle in paper fidelity engaged while pitching at 1-2 rad/s: the published bounds
    (recovery_tilt_share 0) reached 15 m/s and left the 150 m fence; the law recovers in seconds."""
    mission, quad, att, config = _setup("paper", "ardupilot", None, False)
    yaw = math.radians(mission.yaw_deg)
    for rate in (1.0, 2.0):
        plant = PlantState(
            pos_ned_m=frames.ned_from_enu([*mission.start_enu_m, mission.altitude_m]),
            quat_ned_frd=frames.quat_from_euler(0.0, 0.0, yaw),
            rate_frd_rad_s=np.array([0.0, rate, 0.0]),
            rotor_rad_s=np.full(4, quad.hover_rotor_rad_s),
        )
        f = fly_from(plant, "paper", quad, att, config, mission, seconds=10.0)
        assert f.recovery_s < 6.0, (rate, f.recovery_s)
        assert f.tilt_deg.max() <= LEAN_LIMIT_DEG + TICK_DEG
