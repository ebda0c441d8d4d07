"""Offline flights of the shipped missions (companion.app.simulate): the paper's figures reproduced,
the stagnation hazard of the published field and how the default field avoids it, and the
``companion`` command end to end.

Measured on this machine (paper fidelity unless said; the asserted bounds are the issue's):

=========================  =========  ==========  ===========  ==========  ==============
flight                     v settled  within 0.5  final speed  humps       min clearance
=========================  =========  ==========  ===========  ==========  ==============
paper_circle, 3 sat.       6.08 s     24.92 s     2.0012 m/s   0.0097      -
paper_circle, 4 sat.       10.56 s    24.70 s     2.0004 m/s   0.0100      -
paper_circle, autopilot    22.56 s    24.92 s     2.0007 m/s   0.0116      -
paper_obstacles            6.18 s(*)  25.76 s     2.0012 m/s   0.0456      2.068 m
paper_experiment           7.02 s(*)  12.38 s     2.0058 m/s   0.043       0.834 m
paper_experiment, autop.   5.12 s(*)  12.50 s     2.0047 m/s   0.306       0.823 m
=========================  =========  ==========  ===========  ==========  ==============

(*) t_velocity_converged_s, the first settling (the paper's "velocity error vanishes").
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.core.control import DEFAULT_RATE_MAX_FRD_RAD_S
from companion.core.field import FieldOptions, LinePath, Obstacle
from companion.app.flightlog import read_flight_log
from companion.app.simulate import SimulationSetup, simulate, time_cap_s
from companion.core.field import CirclePath
from companion.mission import EndCondition, Mission, MissionError, load_mission
from companion.mission.model import Fence, Limits
from conftest import shipped_mission

REPO = Path(__file__).resolve().parent.parent
ANGLE_MAX_DEG = 30.0


# --- Sec. 6.1: the circle ------------------------------------------------------------------------


@pytest.mark.parametrize("saturators", [
    3,
    4,
])
def test_paper_circle_reproduces_section_6_1(flights, saturators):
    rep = flights("paper_circle", saturators=saturators).report
    assert rep["completed"] and rep["saturators"] == saturators
    assert rep["t_velocity_settled_s"] is not None and rep["t_velocity_settled_s"] <= 7.0
    assert rep["t_path_within_0_5m_s"] is not None and rep["t_path_within_0_5m_s"] <= 26.0
    assert rep["final_speed_m_s"] == pytest.approx(2.0, abs=0.01)


def test_paper_circle_four_saturators_reach_the_circle_as_three_do(flights):
    three = flights("paper_circle", saturators=3).report
    four = flights("paper_circle", saturators=4).report
    assert four["t_velocity_settled_s"] is not None and four["t_velocity_settled_s"] <= 7.0  # 6.92 s with k1 = 2
    assert four["t_path_within_0_5m_s"] <= 26.0 and four["final_speed_m_s"] == pytest.approx(2.0, abs=0.01)
    assert abs(four["t_path_within_0_5m_s"] - three["t_path_within_0_5m_s"]) < 1.0
    assert four["t_path_settled_s"] is not None and three["t_path_settled_s"] is not None  # both within 5 cm


def test_paper_circle_stays_on_the_circle_at_speed(flights):
    """After the approach the vehicle flies the circle: within 5 cm from about 30 s, at 2 m/s,
    counter-clockwise, level to within a few degrees."""
    result = flights("paper_circle", saturators=3)
    rep, cols = result.report, result.columns
    assert rep["t_path_settled_s"] is not None and rep["t_path_settled_s"] <= 32.0  # 30.52 s
    late = cols["t_s"] >= 35.0
    assert cols["path_error_m"][late].max() < 0.05
    speed = np.hypot(cols["vel_east_m_s"][late], cols["vel_north_m_s"][late])
    assert np.abs(speed - 2.0).max() < 0.01
    # counter-clockwise about the centre (40, 30): positive angular momentum
    rx, ry = cols["east_m"][late] - 40.0, cols["north_m"][late] - 30.0
    assert np.all(rx * cols["vel_north_m_s"][late] - ry * cols["vel_east_m_s"][late] > 0)
    assert rep["max_tilt_deg"] < 5.0  # 3.87 deg
    assert np.all(np.abs(cols["up_m"] - 10.0) < 0.01)  # the altitude law holds 10 m


def test_paper_circle_autopilot_fidelity_settles(flights):
    rep = flights("paper_circle", fidelity="autopilot").report
    assert rep["completed"]
    assert rep["t_velocity_settled_s"] is not None  # 22.56 s
    assert rep["t_path_within_0_5m_s"] is not None and rep["t_path_within_0_5m_s"] <= 26.0  # 24.92 s
    assert rep["final_speed_m_s"] == pytest.approx(2.0, abs=0.01)
    assert rep["max_tilt_deg"] <= ANGLE_MAX_DEG


# --- Sec. 6.2 and 6.3: obstacles ---------------------------------------------------------------


def test_paper_obstacles_reproduces_section_6_2(flights):
    rep = flights("paper_obstacles").report
    assert rep["completed"] and not rep["collided"]
    assert rep["t_velocity_converged_s"] is not None and rep["t_velocity_converged_s"] <= 7.0
    # 28.4 s: the default field's braking beside the obstacles and its 1 m margin cost 2.6 s
    # against the published field's 25.4 s (the paper's ~25 s; README, Sec. 6.2 table)
    assert rep["t_path_within_0_5m_s"] is not None and rep["t_path_within_0_5m_s"] <= 30.0
    # humps of 0.16 m/s where the braking and the upstream circulation change the speed and the
    # direction beside the obstacles (the published field: 0.02 m/s, below)
    assert rep["max_speed_error_after_settled_m_s"] <= 0.2
    assert rep["min_clearance_m"] > 1.0
    assert rep["final_speed_m_s"] == pytest.approx(2.0, abs=0.01)
    # the published field gives the paper's figures: on the circle at ~25 s, humps <= 0.03 m/s
    published = flights("paper_obstacles", field_options=FieldOptions.published()).report
    assert published["completed"] and not published["collided"]
    assert published["t_path_within_0_5m_s"] is not None and published["t_path_within_0_5m_s"] <= 26.0
    assert published["max_speed_error_after_settled_m_s"] <= 0.03


@pytest.mark.parametrize("fidelity", ["paper", "autopilot"])
def test_paper_experiment_gets_round_the_head_on_obstacle(flights, fidelity):
    """Sec. 6.3: the straight approach from (0, 0) to the circle about (12, 12) runs through the
    obstacle's centre (4, 4); the default field goes round it and flies the two laps."""
    rep = flights("paper_experiment", fidelity=fidelity).report
    assert rep["completed"] and rep["status"] == "completed"
    assert not rep["collided"] and rep["min_clearance_m"] > 0.5  # 0.83 m in both fidelities
    assert rep["laps"] >= 2.0
    assert rep["t_path_within_0_5m_s"] is not None and rep["t_path_within_0_5m_s"] <= 20.0  # 18.5 s (braking round it)
    assert rep["max_tilt_deg"] <= ANGLE_MAX_DEG


def test_paper_experiment_with_the_published_field_shows_the_hazard(flights):
    """The published field leads the head-on approach into the upstream stagnation point: the
    vehicle passes 0.055 m (paper fidelity) and 0.068 m (emulated autopilot) from the wall, against
    0.84 m with the default field.  The law's feasible reference keeps the tilt inside the lean
    limit there (26.8 and 28.7 deg), so the vehicle no longer tips over and leaves the fence, as
    it did when the field's derivatives went to the law unbounded (diverged at 9.4 s)."""
    published = FieldOptions.published()
    paper = flights("paper_experiment", field_options=published).report
    assert paper["min_clearance_m"] < 0.2
    assert paper["max_tilt_deg"] <= ANGLE_MAX_DEG
    auto = flights("paper_experiment", fidelity="autopilot", field_options=published).report
    default = flights("paper_experiment", fidelity="autopilot").report
    assert auto["min_clearance_m"] < 0.2 < default["min_clearance_m"]


# --- a hand take-off: engaged where the mission does not start ------------------------------------


def setpoint_steps_and_rates(cols) -> tuple[np.ndarray, np.ndarray]:
    """Per tick: the attitude setpoint's rotation from the previous one (rad, largest body axis)
    and its largest body-rate feed-forward (rad/s)."""
    q = np.stack([cols["sp_qw"], cols["sp_qx"], cols["sp_qy"], cols["sp_qz"]], axis=1)
    steps = 2.0 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0.0, 1.0))
    rates = np.abs(np.stack([cols["sp_roll_rate_rad_s"], cols["sp_pitch_rate_rad_s"], cols["sp_yaw_rate_rad_s"]], axis=1))
    return steps, rates.max(axis=1)


@pytest.mark.parametrize("fidelity, autopilot", [("paper", "ardupilot"), ("autopilot", "ardupilot"), ("autopilot", "px4")])
def test_paper_obstacles_engaged_at_12_16_goes_round_obstacle_c_and_completes(flights, fidelity, autopilot):
    """Engaged at (12, 16), as after a take-off by hand, the approach meets obstacle C (22, 20)
    nearly head-on at full speed, where the field asks far more tilt rate and acceleration than a
    vehicle has (up to 300 rad/s^2).  Measured: nearest wall 0.80 m (paper), 0.85 m (emulated
    ArduCopter), 0.51 m (emulated PX4), speed at most 2.10 m/s, setpoint feed-forward at most
    2.4 rad/s, setpoint steps at most 2.9 deg a tick.  Before the feasible reference the vehicle hit
    the obstacle in all three (-0.47 m, diverged at 13 m/s; -1.96 m and -0.73 m, with 2430 and
    2517 rad/s of feed-forward and 60 deg setpoint steps)."""
    m = shipped_mission("paper_obstacles")
    result = flights("paper_obstacles", fidelity=fidelity, autopilot=autopilot, start_enu_m=(12.0, 16.0))
    rep = result.report
    assert rep["completed"] and rep["status"] == "completed" and not rep["collided"]
    assert rep["min_clearance_m"] > max(m.limits.min_clearance_m, 0.25)  # no failsafe, with room to spare
    assert rep["max_speed_m_s"] < m.limits.speed_max_m_s
    assert rep["t_path_within_0_5m_s"] is not None and rep["t_path_within_0_5m_s"] <= 26.0
    if fidelity == "autopilot":
        steps, rates = setpoint_steps_and_rates(result.columns)
        rate_max = min(DEFAULT_RATE_MAX_FRD_RAD_S)
        assert rates.max() <= rate_max
        assert steps.max() <= rate_max * 0.02 * 1.02
        tilts = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (result.columns["sp_qx"] ** 2 + result.columns["sp_qy"] ** 2), -1, 1)))
        assert tilts.max() <= ANGLE_MAX_DEG + 1e-9


# --- stagnation: an exactly symmetric head-on approach -------------------------------------------


def head_on_mission() -> Mission:
    """From (0, 0) north to the line y = 60 m (travelled east) with an obstacle of radius 2 m
    centred on the straight approach at (0, 20).  The attractive field is north with a sideways
    part F2 ~ 1e-10 at the start (8e-11) and 4e-9 at the obstacle: symmetric to rounding."""
    return Mission(
        name="head_on",
        source="<test_simulate>",
        path=LinePath((0.0, 60.0), 0.0),
        obstacles=(Obstacle((0.0, 20.0), 2.0, "on-axis"),),
        start_enu_m=(0.0, 0.0),
        altitude_m=10.0,
        end=EndCondition(laps=None, time_s=60.0),
    )


def test_head_on_approach_with_the_default_field_goes_round_and_reaches_the_path(flights):
    m = head_on_mission()
    # without the vortex the approach is symmetric to rounding: no sideways push at all
    assert abs(m.velocity_field(FieldOptions.published()).unit_at((0.0, 0.0))[0]) < 1e-9
    rep = flights(m).report
    assert rep["completed"] and not rep["collided"]
    assert rep["min_clearance_m"] > 0.5  # 0.93 m
    assert rep["t_path_within_0_5m_s"] is not None and rep["t_path_within_0_5m_s"] <= 45.0  # 40.5 s
    assert rep["final_path_error_m"] < 0.05 and rep["final_speed_m_s"] == pytest.approx(2.0, abs=0.01)
    assert rep["max_tilt_deg"] <= ANGLE_MAX_DEG  # 10.9 deg


def test_head_on_approach_with_the_published_field_runs_into_the_stagnation_point(flights):
    """Measured: the vehicle stays on the axis (|east| < 1e-5 m) until 0.13 m from the wall and runs
    into the obstacle before it recovers and reaches the line: the field gives no sideways direction
    before the wall itself.  It no longer flips over there (27.7 deg of tilt; 152 deg when the
    field's derivatives near the stagnation point went to the law unbounded)."""
    result = flights(head_on_mission(), field_options=FieldOptions.published())
    rep, cols = result.report, result.columns
    approach = cols["clearance_m"] > 0.2
    first_close = int(np.argmin(approach))
    assert first_close > 0 and np.all(approach[:first_close])
    assert np.abs(cols["east_m"][:first_close]).max() < 1e-5  # led straight at the stagnation point
    assert rep["collided"] and rep["min_clearance_m"] < 0.0
    assert rep["max_tilt_deg"] < 45.0


# --- the disturbance observer in a flight --------------------------------------------------------


def test_observer_keeps_the_autopilot_flight_on_the_circle_in_a_steady_wind(flights):
    """A 3 m/s wind from the south: the rotor drag on the air-relative velocity is an unmodelled
    ~1.1 m/s^2, more than the saturated law can hold without the observer (it needs a tilt offset
    of 0.11 rad and s3 saturates at b3 / (k3 k4) = 0.1 rad); with the observer the flight stays
    within 2.5 cm of the circle."""
    wind = (3.0, 0.0, 0.0)
    with_obs = flights("paper_circle", fidelity="autopilot", wind_ned_m_s=wind)
    late = with_obs.columns["t_s"] >= 40.0
    assert with_obs.report["completed"]
    assert with_obs.columns["path_error_m"][late].max() < 0.05
    assert with_obs.report["final_speed_m_s"] == pytest.approx(2.0, abs=0.01)
    without = flights("paper_circle", fidelity="autopilot", wind_ned_m_s=wind, observer_bandwidth_rad_s=0.0).report
    assert without["t_path_within_0_5m_s"] is None
    # the report says what holding station in that wind took of the 30 deg lean limit: the start's tilt
    share = with_obs.report["hold_lean_share"]
    assert 0.05 < share < 0.5 and share == pytest.approx(with_obs.columns["tilt_deg"][0] / 30.0, abs=2e-3)
    assert flights("paper_circle", fidelity="autopilot").report["hold_lean_share"] == 0.0


# --- the command ------------------------------------------------------------------------------


def companion(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.app.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=240)


REPORT_KEYS = {
    "t_velocity_settled_s", "t_path_settled_s", "t_path_within_0_5m_s", "final_speed_m_s",
    "max_speed_error_after_settled_m_s", "min_clearance_m", "collided", "max_tilt_deg", "completed",
}
FIGURES = {"field.png", "trajectory.png", "errors.png", "control.png"}


def test_cli_simulate_report_figures_log_and_plot(tmp_path):
    mission = REPO / "missions" / "paper_circle.yaml"
    done = companion("simulate", str(mission), "--duration", "30", "--report", "r.json", "--plot", "d", "--log", "l.csv",
                     cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert REPORT_KEYS <= set(report)
    assert report["completed"] is True and report["duration_s"] == pytest.approx(30.0)  # the path reached at 25 s
    assert report["final_speed_m_s"] == pytest.approx(2.0, abs=0.05)
    figures = {p.name for p in (tmp_path / "d").glob("*.png")}
    assert FIGURES <= figures
    assert all((tmp_path / "d" / f).stat().st_size > 10_000 for f in FIGURES)
    log = read_flight_log(tmp_path / "l.csv")
    assert len(log) == 1501 and log.meta["mission"] == "paper_circle"
    assert "final speed" in done.stdout  # the summary
    replot = companion("plot", "l.csv", "--out", "d2", cwd=tmp_path)
    assert replot.returncode == 0, replot.stderr
    assert FIGURES <= {p.name for p in (tmp_path / "d2").glob("*.png")}


def test_cli_check_accepts_the_shipped_missions_and_refuses_a_bad_one(tmp_path):
    for name in ("paper_circle", "paper_obstacles", "paper_experiment"):
        done = companion("check", str(REPO / "missions" / f"{name}.yaml"), cwd=tmp_path)
        assert done.returncode == 0 and "ok" in done.stdout, done.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("start: {east_m: 0, north_m: 0}\naltitude_m: -3\npath:\n  circle: {centre: {east_m: 1, north_m: 1}, radius_m: 5}\n")
    done = companion("check", str(bad), cwd=tmp_path)
    assert done.returncode == 2 and "altitude_m" in done.stderr


# --- simulate tells the truth: the time cap, never reached, laps not flown ----------------------------


def headwind_mission(start_enu_m: tuple[float, float]) -> Mission:
    """Two laps of a circle of radius 5 m about (0, 20) with a lean limit of 5 deg: in autopilot
    fidelity an 8 m/s wind from the north (toward the south) is more than the IRIS can fly against
    at 5 deg of tilt, whatever the field (no obstacle), so it is blown away from the circle.  The
    wind check at engagement would land it at once (holding station takes about five times the
    lean limit's tilt); it is off here (``wind_hold_share_max`` infinite), so the time cap is what
    ends the flight."""
    return Mission(
        name="headwind", source="<test_simulate>", path=CirclePath((0.0, 20.0), 5.0), obstacles=(),
        start_enu_m=start_enu_m, altitude_m=10.0, end=EndCondition(laps=2, time_s=None),
        limits=Limits(angle_max_deg=5.0, wind_hold_share_max=math.inf, fence=Fence(radius_m=2000.0, alt_max_m=60.0)),
    )


HEADWIND = dict(fidelity="autopilot", wind_ned_m_s=(-8.0, 0.0, 0.0))


def test_a_vehicle_that_cannot_reach_the_circle_stops_at_the_time_cap_as_never_reached():
    """Measured: never within 0.5 m of the circle, 0 laps, stopped at 107.84 s, the cap
    2 x (15 m + 2 laps of 31.4 m) / 2 m/s + 30 s = 107.83 s (before: it flew for ever)."""
    m = headwind_mission((0.0, 0.0))
    cap = time_cap_s(m)
    assert cap == pytest.approx(2.0 * (15.0 + 2 * 2 * np.pi * 5.0) / 2.0 + 30.0)
    latest = [0.0]

    def watch(t_s: float, total_s: float) -> None:
        latest[0] = t_s
        assert t_s <= cap + 1.0, "the flight ran past its time cap"

    rep = simulate(m, SimulationSetup(**HEADWIND), progress=watch).report
    assert rep["status"] == "never_reached" and rep["completed"] is False
    assert rep["t_path_reached_s"] is None and rep["laps"] < 2
    assert rep["time_cap_s"] == pytest.approx(cap, abs=1e-3)
    assert cap - 0.1 <= rep["duration_s"] <= cap + 0.05


def test_the_time_cap_counts_the_walls_of_the_bodies_the_route_crosses():
    """A body across the circle lengthens every lap by its whole wall, one across the approach the
    approach by its own; one beside both adds nothing."""
    base = headwind_mission((0.0, 0.0))  # circle of 5 m about (0, 20), approach 15 m, 2 laps
    across_lap = Obstacle((5.0, 20.0), 1.0)  # on the circle
    across_approach = Obstacle((0.0, 7.0), 1.5)  # on the way from (0, 0)
    aside = Obstacle((30.0, -20.0), 2.0)
    plain = time_cap_s(base)
    m = dataclasses.replace(base, obstacles=(across_lap, across_approach, aside))
    bodies = m.velocity_field().bodies
    walls = {round(b.perimeter_m(), 6) for b in bodies}
    margin = m.field_options.margin_m
    lap_wall, approach_wall = 2 * np.pi * (1.0 + margin), 2 * np.pi * (1.5 + margin)
    assert {round(lap_wall, 6), round(approach_wall, 6)} <= walls
    expected = plain + 2.0 * (approach_wall + 2 * lap_wall) / m.speed_m_s
    assert time_cap_s(m) == pytest.approx(expected)


def test_a_vehicle_on_the_circle_that_cannot_fly_its_laps_is_laps_not_flown():
    """Started on the circle (reached at 0 s), the headwind keeps it from going round: 0.0 laps of 2
    when the cap (92.8 s) stops it; before, this flight never ended."""
    m = headwind_mission((0.0, 15.0))
    rep = simulate(m, SimulationSetup(**HEADWIND, record_rows=False)).report
    assert rep["status"] == "laps_not_flown" and rep["completed"] is False
    assert rep["t_path_reached_s"] == 0.0 and rep["laps"] < rep["laps_asked"] == 2
    assert rep["duration_s"] == pytest.approx(time_cap_s(m), abs=0.05)


def test_a_duration_flight_that_never_reached_the_path_is_not_completed():
    """paper_circle first comes within 0.5 m of its circle at about 24 s: a --duration flight that
    ends 3 s before that never reached the path (before: "completed", 0 laps), one 3 s after did."""
    m = shipped_mission("paper_circle")
    reached = simulate(m, SimulationSetup(duration_s=40.0, record_rows=False)).report["t_path_reached_s"]
    assert reached is not None and reached > 10.0
    short = simulate(m, SimulationSetup(duration_s=reached - 3.0, record_rows=False)).report
    assert short["status"] == "never_reached" and short["completed"] is False and short["t_path_reached_s"] is None
    long = simulate(m, SimulationSetup(duration_s=reached + 3.0, record_rows=False)).report
    assert long["status"] == "completed" and long["completed"] is True and long["t_path_reached_s"] == reached


def test_log_rows_or_not_the_report_is_the_same():
    m = shipped_mission("paper_experiment")
    setup = dict(fidelity="autopilot", duration_s=12.0, gust_std_m_s=0.5, sensor_noise=(0.02, 0.02, 0.002, 0.01), seed=4)
    with_rows = simulate(m, SimulationSetup(**setup))
    without = simulate(m, SimulationSetup(**setup, record_rows=False))
    assert len(with_rows.rows) == with_rows.report["ticks"] and without.rows == []
    assert with_rows.report == without.report
    # the rows are rebuilt after the flight from what each tick kept: the same true positions and
    # the same speed errors as the flight's own record
    cols = with_rows.columns
    np.testing.assert_array_equal(cols["east_m"], with_rows.flown["east_m"])
    np.testing.assert_array_equal(cols["north_m"], with_rows.flown["north_m"])
    np.testing.assert_allclose(cols["speed_error_m_s"], with_rows.flown["speed_error_m_s"], rtol=1e-12, atol=1e-12)
    assert np.ptp(cols["speed_error_m_s"]) > 0.01  # (a flight that changes)


# --- gusts and sensor noise --------------------------------------------------------------------


def test_gusts_and_sensor_noise_are_seeded_and_change_the_flight():
    """paper_experiment, 12 s in autopilot fidelity: gusts of 1 m/s and sensor noise change the
    flight; the same seed flies the same flight, another seed another."""
    m = shipped_mission("paper_experiment")
    calm = simulate(m, SimulationSetup(fidelity="autopilot", duration_s=12.0, record_rows=False))
    world = dict(fidelity="autopilot", duration_s=12.0, wind_ned_m_s=(1.0, 0.0, 0.0), gust_std_m_s=1.0,
                 sensor_noise=(0.05, 0.05, 0.005, 0.02), record_rows=False)
    a = simulate(m, SimulationSetup(**world, seed=1))
    again = simulate(m, SimulationSetup(**world, seed=1))
    other = simulate(m, SimulationSetup(**world, seed=2))
    assert np.array_equal(a.flown["east_m"], again.flown["east_m"]) and a.report == again.report
    assert not np.allclose(a.flown["east_m"], other.flown["east_m"], atol=1e-3)
    assert not np.allclose(a.flown["east_m"], calm.flown["east_m"], atol=1e-2)
    assert a.report["gust_std_m_s"] == 1.0 and a.report["sensor_noise"] == [0.05, 0.05, 0.005, 0.02]
    # the noise alone: the law sees it, the report measures the true state
    noisy = simulate(m, SimulationSetup(fidelity="autopilot", duration_s=12.0, sensor_noise=(0.05, 0.0, 0.0, 0.0),
                                        record_rows=False))
    assert not np.allclose(noisy.flown["east_m"], calm.flown["east_m"], atol=1e-4)
    with pytest.raises(ValueError):
        SimulationSetup(sensor_noise=(-1.0, 0.0, 0.0, 0.0))


def test_the_flight_s_gusts_are_flowpilot_sim_s_wind():
    """simulate evaluates the gusts once for the whole flight; they are Wind.at of each tick."""
    from companion.app.simulate import _gusts
    from sim.physics.environment import Wind

    wind = Wind((1.0, -2.0, 0.0), gust_std_m_s=0.8, gust_time_constant_s=2.0, seed=9)
    t = np.arange(0.0, 30.0, 0.02)
    assert np.allclose(_gusts(wind, t), np.array([wind.at(x) for x in t]), rtol=0.0, atol=1e-12)


# --- the mission's simulation: section ----------------------------------------------------------


SIMULATION_SECTION = """
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [1.0, -0.5, 0]
  gust_std_m_s: 0.4
  gust_time_constant_s: 2.5
  sensor_noise: {pos_std_m: 0.01, rate_std_rad_s: 0.02}
  seed: 11
"""


def test_the_simulation_section_is_read_and_a_bad_one_named_with_its_line(tmp_path):
    text = (REPO / "missions" / "paper_experiment.yaml").read_text()
    good = tmp_path / "m.yaml"
    good.write_text(text + SIMULATION_SECTION)
    env = load_mission(good).simulation
    assert (env.fidelity, env.autopilot, env.wind_ned_m_s, env.gust_std_m_s, env.gust_time_constant_s, env.seed) == (
        "autopilot", "px4", (1.0, -0.5, 0.0), 0.4, 2.5, 11)
    assert env.sensor_noise == (0.01, 0.0, 0.0, 0.02)
    assert load_mission(REPO / "missions" / "paper_experiment.yaml").simulation is None
    bad = tmp_path / "bad.yaml"
    bad.write_text(text + SIMULATION_SECTION.replace("px4", "inav").replace("seed: 11", "seed: 1.5"))
    with pytest.raises(MissionError) as err:
        load_mission(bad)
    lines = text.count("\n")
    message = str(err.value)
    assert f"bad.yaml:{lines + 4}: simulation.autopilot" in message and "simulation.seed" in message


def test_cli_simulate_flies_the_file_s_simulation_section_and_its_flags_override_it(tmp_path, capsys):
    from companion.app.cli import main

    mission = tmp_path / "m.yaml"
    mission.write_text((REPO / "missions" / "paper_experiment.yaml").read_text() + SIMULATION_SECTION)
    assert main(["simulate", str(mission), "--duration", "8", "--report", str(tmp_path / "a.json")]) == 0
    a = json.loads((tmp_path / "a.json").read_text())
    assert (a["fidelity"], a["autopilot"], a["seed"], a["gust_std_m_s"]) == ("autopilot", "px4", 11, 0.4)
    assert a["wind_ned_m_s"] == [1.0, -0.5, 0.0] and a["sensor_noise"] == [0.01, 0.0, 0.0, 0.02]
    direct = simulate(load_mission(mission), SimulationSetup.from_mission(load_mission(mission), duration_s=8.0))
    assert {k: a[k] for k in ("min_clearance_m", "max_tilt_deg", "laps")} == {
        k: direct.report[k] for k in ("min_clearance_m", "max_tilt_deg", "laps")}
    assert main(["simulate", str(mission), "--duration", "8", "--fidelity", "paper", "--wind", "0,0,0,0.2",
                 "--sensor-noise", "0,0,0,0", "--seed", "5", "--report", str(tmp_path / "b.json")]) == 0
    b = json.loads((tmp_path / "b.json").read_text())
    assert (b["fidelity"], b["seed"], b["gust_std_m_s"], b["sensor_noise"]) == ("paper", 5, 0.2, [0.0] * 4)
    assert "gusts 0.2 m/s" in capsys.readouterr().out
