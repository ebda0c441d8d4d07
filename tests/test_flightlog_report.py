"""The flight log (companion.app.flightlog) and the report's figures of merit (companion.mission.report).

A log written and read back is what was written, also after a crash mid-row; the report's
definitions hold on synthetic series whose answers are known by construction."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from companion.app.flightlog import COLUMNS, MAGIC, FlightLogWriter, columns_from_rows, read_flight_log
from companion.mission.report import Status, first_time_below, flight_report, settled_time

REPO = Path(__file__).resolve().parent.parent


def assert_columns_equal(a: dict, b: dict) -> None:
    assert list(a) == list(b) == list(COLUMNS)
    for name in COLUMNS:
        if name == "phase":
            assert list(a[name]) == list(b[name])
        else:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)  # NaN == NaN here


# --- write, read back --------------------------------------------------------------------------


@pytest.mark.parametrize("mission", ["paper_obstacles", "paper_circle"])  # with and without obstacles
def test_log_read_back_is_what_was_written(flights, tmp_path, mission):
    result = flights(mission, duration_s=3.0)
    path = tmp_path / "log.csv"
    with FlightLogWriter(path, result.meta) as w:
        for row in result.rows:
            w.append(row)
    assert w.rows == len(result.rows)
    log = read_flight_log(path)
    assert log.meta == result.meta
    assert len(log) == len(result.rows) == 151
    assert_columns_equal(log.columns, columns_from_rows(result.rows))
    # the report from the log alone is the report of the flight
    again = flight_report(log.columns, result.report["status"])
    for key, value in again.items():
        assert result.report[key] == value, key


def test_awkward_values_round_trip_exactly(tmp_path):
    values = [0.0, -0.0, 1e-300, -2.5e308, math.inf, -math.inf, math.nan, 0.1, 1 / 3, 123456789.123456789]
    rows = []
    for i, v in enumerate(values):
        row = [float(i), "follow"] + [v] * (len(COLUMNS) - 2)
        row[COLUMNS.index("nearest_obstacle")] = -1
        rows.append(row)
    path = tmp_path / "log.csv"
    with FlightLogWriter(path, {"mission": "x"}) as w:
        for row in rows:
            w.append(row)
    log = read_flight_log(path)
    assert_columns_equal(log.columns, columns_from_rows(rows))
    assert math.copysign(1.0, log.columns["east_m"][1]) == -1.0  # -0.0 keeps its sign


def test_not_a_log_is_refused(tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("t_s,east_m\n0,1\n")
    with pytest.raises(ValueError, match="not a flowpilot log"):
        read_flight_log(path)


# --- crashes -----------------------------------------------------------------------------------


def written_log(tmp_path, flights) -> tuple[Path, list]:
    result = flights("paper_obstacles", duration_s=3.0)
    path = tmp_path / "full.csv"
    with FlightLogWriter(path, result.meta) as w:
        for row in result.rows[:4]:
            w.append(row)
    return path, result.rows[:4]


def test_a_file_cut_anywhere_in_its_last_rows_reads_back_every_complete_row(tmp_path, flights):
    path, rows = written_log(tmp_path, flights)
    data = path.read_bytes()
    ends = [i + 1 for i, byte in enumerate(data) if byte == ord("\n")]  # end of each line, header lines first
    row_ends = ends[2:]  # after the metadata line and the header
    assert len(row_ends) == len(rows)
    cut_path = tmp_path / "cut.csv"
    compared = set()
    for cut in range(ends[1] - 1, len(data) + 1):  # from inside the header row to the end
        cut_path.write_bytes(data[:cut])
        log = read_flight_log(cut_path)
        # a row is complete once its last field is terminated (csv ends rows with \r\n; a cut
        # between the two still ends the row), else it is dropped: its last number may be cut
        complete = sum(1 for e in row_ends if e - 1 <= cut)
        assert len(log) == complete, cut
        if complete not in compared:
            assert_columns_equal(log.columns, columns_from_rows(rows[:complete]))
            compared.add(complete)
    assert compared == set(range(len(rows) + 1))


def test_a_writer_killed_with_sigkill_leaves_a_readable_log(tmp_path):
    """A child process writes rows (row i has t_s = i) until it is killed with SIGKILL; the rows
    read back are a gap-free prefix, and at most about the last flush period of rows is lost."""
    path = tmp_path / "killed.csv"
    child = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(REPO)!r})
        from companion.app.flightlog import COLUMNS, FlightLogWriter
        w = FlightLogWriter({str(path)!r}, {{"mission": "crash"}}, flush_period_s=0.2)
        i = 0
        while True:
            row = [float(i), "follow"] + [i * 0.001] * (len(COLUMNS) - 2)
            w.append(row)
            i += 1
            if i % 50 == 0:
                time.sleep(0.001)
    """)
    proc = subprocess.Popen([sys.executable, "-c", child])
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not (path.exists() and path.stat().st_size > 500_000):
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    data = path.read_bytes()
    log = read_flight_log(path)
    n = len(log)
    assert n > 500
    np.testing.assert_array_equal(log.columns["t_s"], np.arange(n, dtype=float))  # no gaps, in order
    np.testing.assert_allclose(log.columns["east_m"], np.arange(n) * 0.001)
    assert set(log.columns["phase"]) == {"follow"}
    # everything on disk came back: every row whose last field was terminated, and nothing but
    # the one row the kill cut short is missing
    done = data.count(b"\n") - 2  # minus the metadata line and the header
    tail = data[data.rfind(b"\n") + 1 :]
    assert n == done + (1 if tail.endswith(b"\r") else 0)
    last_row = data[data.rfind(b"\n", 0, data.rfind(b"\n")) + 1 : data.rfind(b"\n") + 1]
    assert len(tail) < len(last_row) + 16


# --- report definitions -----------------------------------------------------------------------


T = np.round(np.arange(0.0, 20.0001, 0.1), 10)


def test_settled_time_and_first_time_below_on_an_exponential():
    err = np.exp(-T)  # below 0.01 from t > ln 100 = 4.605
    assert settled_time(T, err, 0.01) == pytest.approx(4.7)
    assert first_time_below(T, err, 0.01) == pytest.approx(4.7)


def test_a_hump_after_first_settling():
    """Below at 5 s, a hump of 0.03 around 12 s, below again after: converged at 5 s, settled after
    the hump, and the largest error after converging is the hump."""
    err = 0.05 * np.exp(-(T - 0.0)) + 0.03 * np.exp(-((T - 12.0) / 0.4) ** 2)
    t_conv = first_time_below(T, err, 0.01)
    t_settle = settled_time(T, err, 0.01)
    assert t_conv == pytest.approx(1.7)  # 0.05 e^-t < 0.01 from t > ln 5 = 1.609
    hump = T[(T > 5) & (err >= 0.01)]
    assert t_settle == pytest.approx(hump[-1] + 0.1)
    cols = synthetic_columns(speed_error=err)
    rep = flight_report(cols, Status.COMPLETED)
    assert rep["t_velocity_converged_s"] == pytest.approx(1.7)
    assert rep["t_velocity_settled_s"] == pytest.approx(hump[-1] + 0.1)
    assert rep["max_speed_error_after_settled_m_s"] == pytest.approx(0.03, abs=1e-4)


def test_settled_time_edge_cases():
    assert settled_time(T, np.full_like(T, 0.001), 0.01) == 0.0  # always below: from the start
    assert settled_time(T, np.full_like(T, 0.5), 0.01) is None  # never below
    err = np.full_like(T, 0.001)
    err[-1] = 0.02
    assert settled_time(T, err, 0.01) is None  # not below at the end
    assert first_time_below(T, np.full_like(T, 0.5), 0.01) is None
    err = np.full_like(T, 0.001)
    err[50] = math.nan  # a NaN is not "below"
    assert settled_time(T, err, 0.01) == pytest.approx(T[51])
    assert settled_time(np.array([]), np.array([]), 0.01) is None
    assert settled_time(T, np.full_like(T, 0.01), 0.01) is None  # strictly below


def synthetic_columns(speed_error=None, path_error=None, clearance=None, phase=None, speed=2.0, tilt=None) -> dict:
    n = len(T)
    cols = {name: np.zeros(n) for name in COLUMNS}
    cols["t_s"] = T + 100.0  # a log's clock need not start at 0
    cols["phase"] = np.array(["follow"] * n if phase is None else phase, dtype=object)
    cols["speed_error_m_s"] = np.zeros(n) if speed_error is None else speed_error
    cols["path_error_m"] = np.zeros(n) if path_error is None else path_error
    cols["clearance_m"] = np.full(n, math.nan) if clearance is None else clearance
    cols["vel_east_m_s"] = np.full(n, speed * 0.6)
    cols["vel_north_m_s"] = np.full(n, speed * 0.8)
    cols["tilt_deg"] = np.zeros(n) if tilt is None else tilt
    return cols


def test_report_times_count_from_the_first_follow_tick():
    phase = ["takeoff"] * 30 + ["follow"] * (len(T) - 30)
    path_err = np.where(T < 10.0, 3.0, np.where(T < 15.0, 0.3, 0.01))
    rep = flight_report(synthetic_columns(path_error=path_err, phase=phase, speed=2.0), "completed")
    assert rep["t_path_within_0_5m_s"] == pytest.approx(10.0 - 3.0)
    assert rep["t_path_settled_s"] == pytest.approx(15.0 - 3.0)
    assert rep["duration_s"] == pytest.approx(20.0 - 3.0)
    assert rep["final_speed_m_s"] == pytest.approx(2.0)
    assert rep["ticks"] == len(T) - 30
    assert rep["min_clearance_m"] is None and rep["collided"] is False
    assert rep["completed"] is True and rep["status"] == "completed"


def test_report_clearance_collision_and_tilt():
    clearance = 2.0 - 0.3 * T  # crosses zero at 6.67 s, ends at -4
    tilt = 5 + 30 * np.exp(-((T - 8) ** 2))
    rep = flight_report(synthetic_columns(clearance=clearance, tilt=tilt), Status.COMPLETED, {"mission": "m"})
    assert rep["min_clearance_m"] == pytest.approx(-4.0)
    assert rep["collided"] is True
    # a completed flight that entered an obstacle is reported as collided, not completed
    assert rep["status"] == "collided" and rep["completed"] is False
    assert rep["max_tilt_deg"] == pytest.approx(35.0)
    assert rep["mission"] == "m"
    rep = flight_report(synthetic_columns(clearance=np.full(len(T), 0.25)), Status.COMPLETED)
    assert rep["collided"] is False and rep["min_clearance_m"] == pytest.approx(0.25)


def test_the_field_a_plot_draws_from_a_log_is_the_field_flown(flights):
    """The log's metadata holds every field option and the wind margin the flight engaged with, so
    ``plots.field_from_meta`` rebuilds the field that was flown: the default variant's merging,
    braking and upstream circulation included (a plot once drew the field without them).
    ``paper_obstacles`` on the emulated PX4 in 4.5 m/s of wind, where holding station takes more
    than 0.7 of the lean limit."""
    import dataclasses

    from companion.app.plots import field_from_meta
    from conftest import shipped_mission

    result = flights("paper_obstacles", fidelity="autopilot", autopilot="px4", wind_ned_m_s=(0.0, -4.5, 0.0), duration_s=2.0)
    m = shipped_mission("paper_obstacles")
    windward = tuple(result.report["windward_m"])
    assert windward[0] > 0.1  # upwind: east (the wind blows toward the west)
    flown = dataclasses.replace(m.velocity_field(), windward_m=windward)
    drawn = field_from_meta(result.meta)
    assert drawn.options == m.field_options and drawn.options.merge_gap_m is not None
    assert drawn.windward_m == windward
    rng = np.random.default_rng(3)
    for p in rng.uniform([-5.0, -5.0], [45.0, 40.0], size=(200, 2)):
        np.testing.assert_allclose(drawn.velocity_at(p), flown.velocity_at(p), atol=1e-12)


def test_magic_line_names_the_format(tmp_path):
    path = tmp_path / "m.csv"
    with FlightLogWriter(path, {"mission": "x"}):
        pass
    first = path.read_text().splitlines()[0]
    assert first.startswith(MAGIC) and '"mission": "x"' in first
    assert len(read_flight_log(path)) == 0



def test_a_version_1_log_without_the_governor_columns_is_still_read(tmp_path):
    """Logs written before the speed governor (flowpilot-log 1: no speed_share, no hold_share)
    open for plots and reports; their report has no governor figures.  An unknown version is
    refused, naming the versions read."""
    import csv
    old = COLUMNS[:-2]
    assert "speed_share" not in old and "hold_share" not in old
    path = tmp_path / "v1.csv"
    with open(path, "w", newline="") as f:
        f.write('# flowpilot-log 1 {"mission": "old"}\n')
        w = csv.writer(f)
        w.writerow(old)
        for k in range(3):
            w.writerow(["follow" if name == "phase" else (0.02 * k if name == "t_s" else 0.5) for name in old])
    log = read_flight_log(path)
    assert len(log) == 3 and log.meta["mission"] == "old" and "speed_share" not in log.columns
    rep = flight_report(log.columns, Status.COMPLETED)
    assert rep["min_speed_share"] is None and rep["max_hold_share"] is None
    path.write_text(path.read_text().replace("flowpilot-log 1", "flowpilot-log 7", 1))
    with pytest.raises(ValueError, match="knows versions 1, 2"):
        read_flight_log(path)

# --- a slowdown after the initial acceleration shows wherever it happens ---------------------------


def _slowdown_flight(slow_from_s: float, converge_at_s: float, duration_s: float = 60.0, dt_s: float = 0.02):
    """A follow phase at 1 m/s commanded: the speed error decays from 0.5 m/s within a few
    seconds to 0.02 m/s, falls below 0.01 m/s (the first convergence) at `converge_at_s`, and the
    vehicle slows to 0.88 m/s for 4 s from `slow_from_s`."""
    t = np.arange(0.0, duration_s, dt_s)
    err = np.where(t < converge_at_s, 0.5 * np.exp(-t) + 0.02, 0.005)
    err = np.where((t >= slow_from_s) & (t < slow_from_s + 4.0), 1.0 - 0.88, err)
    n = len(t)
    cols = {name: np.zeros(n) for name in COLUMNS}
    cols["t_s"] = t
    cols["phase"] = np.array(["follow"] * n, dtype=object)
    cols["speed_error_m_s"] = err
    cols["clearance_m"] = np.full(n, math.nan)
    cols["vel_east_m_s"] = 1.0 - err
    return cols


@pytest.mark.parametrize("converge_at_s", [5.0, 30.0])  # first convergence before / after the slowdown
def test_a_four_second_slowdown_to_0_88_m_s_after_settling_is_reported(converge_at_s):
    rep = flight_report(_slowdown_flight(slow_from_s=20.0, converge_at_s=converge_at_s), Status.COMPLETED)
    assert rep["speed_error_max_after_10s_m_s"] == pytest.approx(0.12, abs=1e-6)
    assert rep["speed_error_p95_after_10s_m_s"] == pytest.approx(0.12, abs=1e-6)  # 4 s of 50 s is 8 %
    assert rep["speed_error_p50_after_10s_m_s"] < 0.03
    assert rep["longest_speed_error_above_0_1_after_10s_s"] == pytest.approx(4.0, abs=0.021)
    assert rep["t_longest_speed_error_above_0_1_s"] == pytest.approx(20.0)
    if converge_at_s > 24.0:
        # the old figure starts at the first convergence, after the slowdown: it hides it
        assert rep["max_speed_error_after_settled_m_s"] < 0.1


def test_no_slowdown_no_stretch_and_the_initial_acceleration_is_not_one():
    rep = flight_report(_slowdown_flight(slow_from_s=1e9, converge_at_s=8.0), Status.COMPLETED)
    assert rep["longest_speed_error_above_0_1_after_10s_s"] == 0.0
    assert rep["t_longest_speed_error_above_0_1_s"] is None
    assert rep["speed_error_max_after_10s_m_s"] == pytest.approx(0.005)
    short = flight_report(_slowdown_flight(slow_from_s=1e9, converge_at_s=2.0, duration_s=8.0), Status.COMPLETED)
    assert short["speed_error_p95_after_10s_m_s"] is None and short["longest_speed_error_above_0_1_after_10s_s"] is None
