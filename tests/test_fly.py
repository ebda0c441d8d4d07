"""``companion fly`` end to end: the simulator and the companion as subprocesses on loopback UDP.

The companion is the pymavlink backend; the vehicle is the built-in simulator's ArduCopter with
GUID_OPTIONS = 8 (thrust read as normalised thrust, the paper's altitude law), faster than real
time.  What is asserted is what a user would check: the report, the modes the vehicle went
through, and what the tlog says was sent.
"""

from __future__ import annotations

import json
import signal
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app.flightlog import read_flight_log
from companion.mission import load_mission
from companion.app.simulate import SimulationSetup, simulate
from tests.harness import ROOT, companion, fly, free_port, short_mission, simulator, stop, wait_for

MISSIONS = ROOT / "missions"
SPEED = "6"
GUIDED, LOITER = 4, 5
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def kernels_compiled():
    """Both sides' kernels compiled into the on-disk cache once, here, so that each simulator and
    companion process below loads them in about a second instead of compiling for a minute within
    the time limits of the tests (a cold cache after a change of a numba module)."""
    from companion.app import warmup
    from sim.mavlink import SimConfig
    from sim.autopilot.personality import PERSONALITIES
    from sim.runner import warm_up

    for autopilot in ("ardupilot", "px4"):
        warm_up(SimConfig(personality=PERSONALITIES[autopilot]))
    for name in ("paper_circle", "paper_obstacles", "paper_experiment"):
        warmup.flight_path(load_mission(MISSIONS / f"{name}.yaml"))


def read_tlog(path: Path) -> list:
    """(wall time, direction, message) for every packet of a tlog; direction "out" for the
    companion's own (source component 191)."""
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while True:
        msg = conn.recv_match()
        if msg is None:
            break
        if msg.get_type() == "BAD_DATA":
            continue
        direction = "out" if msg.get_srcComponent() == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER else "in"
        out.append((msg._timestamp, direction, msg))
    return out


def only_tlog(tmp: Path) -> Path:
    logs = sorted((tmp / "logs").glob("*.tlog"))
    assert logs, "no tlog written"
    return logs[-1]


def gcs(port: int):
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    conn.wait_heartbeat(timeout=20)
    return conn


def gcs_set_mode(conn, custom_mode: int) -> None:
    conn.mav.command_long_send(conn.target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                               mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, 0, 0, 0, 0, 0)


def output_has(path: Path, text: str) -> bool:
    return path.exists() and text in path.read_text()


@contextmanager
def following(tmp: Path, mission: Path, speed: str = "3", *sim_args: str):
    """The simulator with a companion link and a ground-station link, the companion flying
    `mission` (--arm --takeoff) on the first, a pymavlink GCS on the second; yields once the
    companion follows: (simulator process, companion process, GCS connection, companion output)."""
    p_companion, p_gcs = free_port(), free_port()
    out = tmp / "companion.out"
    pacing = ["--lockstep"] if speed == "lockstep" else ["--speed", speed]
    with simulator("--listen", f"udpout:127.0.0.1:{p_companion}", "--listen", f"udpout:127.0.0.1:{p_gcs}",
                   *pacing, "--param", "GUID_OPTIONS=8", *sim_args) as sim:
        proc = companion("fly", str(mission), "--connect", f"udpin:127.0.0.1:{p_companion}", "--arm", "--takeoff",
                         "--log-dir", str(tmp / "logs"), "--report", str(tmp / "r.json"), "-q", log_path=out)
        try:
            ground = gcs(p_gcs)
            assert wait_for(lambda: output_has(out, "-> follow"), 60), out.read_text()
            yield sim, proc, ground, out
        finally:
            stop(proc)


# the lockstep flights' frames without a lockstep peer (connecting, a take-off driven by commands)
# at 3 times real time (flowpilot-sim --lockstep --speed 3), to keep CI within its time; the
# flights with link faults keep real time there, so that an outage lasts as long for both sides,
# and so do the PX4 ones: PX4's offboard-loss timer runs in simulated time, and on a loaded
# machine a companion late by a grace period at 3x read as lost (telemetry failsafe, one run)
FREE_SPEED = "3"


def heartbeat_in(ground, custom_mode: int, timeout_s: float):
    """The first HEARTBEAT showing `custom_mode` within the time, or None."""
    return wait_for(lambda: (lambda m: m if m is not None and m.custom_mode == custom_mode else None)(
        ground.recv_match(type="HEARTBEAT", blocking=True, timeout=1)), timeout_s)


# --- the paper's missions ------------------------------------------------------------------------

# fly against the MAVLink simulator vs offline autopilot fidelity: the flight starts after a real
# take-off (a few cm below the altitude, climbing slowly) and runs on the wire's float32 values
TOLERANCE = {
    "t_velocity_converged_s": 1.5,
    "t_path_within_0_5m_s": 1.5,
    "final_speed_m_s": 0.02,
    "min_clearance_m": 0.3,
}


@pytest.mark.parametrize("name", ["paper_circle", "paper_obstacles", "paper_experiment"])
def test_paper_missions_over_udp_agree_with_offline_autopilot_fidelity(tmp_path, name):
    """Flown in lockstep (the simulator waits for each setpoint before its next frame), so the
    figures compared with the offline flight do not depend on how busy the machine is."""
    port = free_port()
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--lockstep", "--speed", FREE_SPEED, "--param",
                   "GUID_OPTIONS=8", log_path=tmp_path / "sim.out"):
        rc, report, out = fly(MISSIONS / f"{name}.yaml", f"udpin:127.0.0.1:{port}", tmp_path, "--arm", "--takeoff")
    assert report.get("status") == "completed", out[-3000:]
    assert rc == 0
    offline = simulate(load_mission(MISSIONS / f"{name}.yaml"), SimulationSetup(fidelity="autopilot")).report
    for key, tol in TOLERANCE.items():
        if offline[key] is None:
            assert report[key] is None, key
        else:
            assert report[key] == pytest.approx(offline[key], abs=tol), (key, report[key], offline[key])
    assert report["collided"] is False
    assert report["max_tilt_deg"] < 30.0
    # the log holds the flight and opens for the plots
    log = read_flight_log(report["log"])
    assert len(log) == report["ticks"]
    # the tlog holds every packet: the companion's setpoints and the vehicle's telemetry
    packets = read_tlog(Path(report["tlog"]))
    sent = [m for _, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET"]
    samples = [m for _, d, m in packets if d == "in" and m.get_type() == "LOCAL_POSITION_NED"]
    assert len(sent) == report["ticks"]
    assert len(samples) >= len(sent)
    assert all(abs(m.thrust - 0.52) < 0.2 for m in sent)  # normalised thrust around the hover thrust


# --- the pilot takes over ---------------------------------------------------------------------------


def test_pilot_takeover_stands_down_within_one_period_and_never_reengages_by_itself(tmp_path):
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 40\n  action: hold")
    with following(tmp_path, mission) as (sim, proc, ground, out):
        time.sleep(2.0)
        gcs_set_mode(ground, LOITER)
        assert wait_for(lambda: output_has(out, "the pilot took control (mode LOITER)"), 5), out.read_text()
        time.sleep(2.0)  # stood down: the companion must not select GUIDED again by itself
        gcs_set_mode(ground, GUIDED)
        assert wait_for(lambda: output_has(out, "stood_down -> follow"), 5), out.read_text()
        proc.wait(60)
    packets = read_tlog(only_tlog(tmp_path))
    t_loiter = next(t for t, d, m in packets if d == "in" and m.get_type() == "HEARTBEAT" and m.custom_mode == LOITER)
    t_guided = next(t for t, d, m in packets if d == "in" and m.get_type() == "HEARTBEAT" and t > t_loiter and m.custom_mode == GUIDED)
    between = [(t, m) for t, d, m in packets if d == "out" and t_loiter <= t < t_guided]
    setpoints = [t for t, m in between if m.get_type() == "SET_ATTITUDE_TARGET"]
    # at most the setpoint of a sample that arrived with the heartbeat, none after one period
    period_wall_s = 0.02 / 3
    assert len(setpoints) <= 1 and all(t - t_loiter <= period_wall_s + 0.01 for t in setpoints), setpoints
    commands = [m for _, m in between if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert commands == [], "the companion changed the mode while stood down"
    resumed = [t for t, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET" and t > t_guided]
    assert len(resumed) > 100  # engaged again once the pilot handed back


# --- failsafes and interruptions --------------------------------------------------------------------


def test_telemetry_loss_trips_the_failsafe_and_hands_the_vehicle_to_loiter(tmp_path):
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 60\n  action: hold")
    with following(tmp_path, mission) as (sim, proc, ground, out):
        time.sleep(1.0)
        sim.send_signal(signal.SIGSTOP)  # the vehicle falls silent
        assert wait_for(lambda: output_has(out, "FAILSAFE: telemetry stale"), 3), out.read_text()
        time.sleep(1.0)
        sim.send_signal(signal.SIGCONT)
        assert heartbeat_in(ground, LOITER, 10), "the vehicle did not reach LOITER"
        proc.send_signal(signal.SIGINT)
        proc.wait(20)
    text = out.read_text()
    assert "handing the vehicle to LOITER" in text
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["status"] == "failsafe" and "telemetry stale" in report["failsafe"]
    packets = read_tlog(only_tlog(tmp_path))
    t_fail = next(t for t, d, m in packets if d == "out" and m.get_type() == "COMMAND_LONG"
                  and m.command == mavlink.MAV_CMD_DO_SET_MODE and m.param2 == LOITER)
    late = [t for t, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET" and t > t_fail]
    assert late == [], "setpoints sent after the failsafe"


def test_a_wind_the_airframe_cannot_hold_station_in_is_not_followed_and_the_vehicle_is_landed(tmp_path):
    """In 4 m/s of wind the simulator's IRIS holds station at about 10.6 deg, a third of its 30 deg
    lean limit: with ``limits.wind_hold_share_max`` at 0.3 the companion does not follow (no
    attitude setpoint is ever sent), hands the vehicle to LAND naming the wind, and exits once it
    is landed and disarmed."""
    limits = "limits:\n  angle_max_deg: 30\n  wind_hold_share_max: 0.3\n  fence: {radius_m: 150, alt_max_m: 60}"
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", limits=limits)
    port = free_port()
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", SPEED, "--wind", "0,4,0"):
        rc, report, out = fly(mission, f"udpin:127.0.0.1:{port}", tmp_path, "--arm", "--takeoff")
    assert report.get("status") == "failsafe" and "wind: holding station takes" in report["failsafe"], out[-3000:]
    assert "handing the vehicle to LAND" in out
    packets = read_tlog(Path(report["tlog"]))
    assert any(d == "out" and m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE
               and int(m.param2) == 9 for _, d, m in packets)  # ArduCopter's LAND
    assert not [m for _, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET"]
    assert rc != 0


def test_engaging_in_a_strong_wind_the_companion_measures_the_wind_margin_and_flies_with_it(tmp_path):
    """In 4 m/s of wind (toward the east) the simulator's IRIS holds station at about 10.6 deg; with
    a 13 deg lean limit that is about 0.8 of it, so at engagement the companion gives the field a
    wind margin pointing upwind (west) of wind_margin_m (1 m) x (share - 0.7) / 0.3, says so, and
    flies the mission with it: the report carries the margin."""
    limits = "limits:\n  angle_max_deg: 13\n  fence: {radius_m: 150, alt_max_m: 60}"
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", limits=limits, end="end:\n  time_s: 8\n  action: hold")
    port = free_port()
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", SPEED, "--wind", "0,4,0"):
        rc, report, out = fly(mission, f"udpin:127.0.0.1:{port}", tmp_path, "--arm", "--takeoff")
    assert rc == 0 and report.get("status") == "completed", out[-3000:]
    east, north = report["windward_m"]
    assert 0.15 < -east < 0.6 and abs(north) < 0.1 * -east, report["windward_m"]
    assert "more off the windward walls" in out
    assert not report["failsafes"]


@pytest.mark.parametrize("blackout_s", [0.3, 5.0])  # (1 s trips the same failsafe as 5 s: kept out of CI's time)
def test_a_link_blackout_longer_than_the_telemetry_timeout_trips_the_failsafe_and_nothing_follows(tmp_path, blackout_s):
    """flowpilot-sim --lockstep --fault 0:blackout=S@30: the companion's link carries nothing
    either way for S s of vehicle time from 30 s, in lockstep (the frames the companion cannot
    answer last their own 20 ms of wall time, so the outage lasts as long for its clocks).  0.3 s,
    shorter than limits.telemetry_timeout_s (0.5 s): no failsafe, the mission completes.  5 s: the
    telemetry failsafe trips 0.5 s (wall) after the last packet, no setpoint follows it,
    and the LOITER it commands reaches the vehicle once the link is back (resent every second)."""
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 40\n  action: hold")
    with following(tmp_path, mission, "lockstep", "--fault", f"0:blackout={blackout_s}@30") as (sim, proc, ground, out):
        if blackout_s < 0.5:
            assert proc.wait(120) == 0, out.read_text()[-3000:]
        else:
            assert wait_for(lambda: output_has(out, "FAILSAFE: telemetry stale"), 60), out.read_text()
            assert heartbeat_in(ground, LOITER, 15), "the vehicle did not reach LOITER"
            proc.send_signal(signal.SIGINT)
            proc.wait(20)
    report = json.loads((tmp_path / "r.json").read_text())
    packets = read_tlog(only_tlog(tmp_path))
    if blackout_s < 0.5:
        assert report["status"] == "completed" and report["failsafes"] == [], report
        return
    assert report["status"] == "failsafe" and "telemetry stale" in report["failsafe"]
    t_fail = next(t for t, d, m in packets if d == "out" and m.get_type() == "COMMAND_LONG"
                  and m.command == mavlink.MAV_CMD_DO_SET_MODE and m.param2 == LOITER)
    t_last = max(t for t, d, m in packets if d == "in" and t < t_fail)
    last_position = [m for t, d, m in packets if d == "in" and t <= t_last and m.get_type() == "LOCAL_POSITION_NED"][-1]
    assert 29.9 <= last_position.time_boot_ms / 1000.0 <= 30.0  # the blackout began at 30 s of vehicle time
    assert 0.45 <= t_fail - t_last <= 0.8, t_fail - t_last
    late = [t for t, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET" and t > t_fail]
    assert late == [], "setpoints sent after the failsafe"


def test_a_lossy_link_still_flies_the_mission(tmp_path):
    """20 % of the packets lost each way on the companion's link, in lockstep: the mission
    completes, no failsafe, the report's sequence gaps of the autopilot's packets say 20 % lost,
    and while following the companion answers nearly every frame that reaches it (each stream's
    period is not lengthened by the losses)."""
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 25\n  action: hold")
    with following(tmp_path, mission, "lockstep", "--fault", "0:loss=20") as (sim, proc, ground, out):
        assert proc.wait(90) == 0, out.read_text()[-3000:]
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["status"] == "completed" and report["failsafes"] == [], report
    # the sequence gaps of the autopilot's packets measure the loss the link was given
    quality = report["link_quality"]["1:1"]
    assert quality["loss_pct"] == pytest.approx(20.0, abs=3.0), quality
    assert quality["received"] > 2000 and quality["duplicates"] == 0
    packets = read_tlog(only_tlog(tmp_path))
    sent = [t for t, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET"]
    received = [t for t, d, m in packets if d == "in" and m.get_type() == "LOCAL_POSITION_NED" and sent[0] <= t <= sent[-1]]
    # (the first setpoint answers a position received just before it: +1)
    assert 0.95 * len(received) <= len(sent) <= len(received) + 1, (len(sent), len(received))


def test_sigterm_in_flight_hands_back_to_loiter_and_exits(tmp_path):
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 60\n  action: hold")
    with following(tmp_path, mission) as (sim, proc, ground, out):
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
        hb = heartbeat_in(ground, LOITER, 5)
    assert hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # holding, still flying
    assert "SIGTERM received" in out.read_text() and "handing the vehicle to LOITER" in out.read_text()


def test_kill_9_loses_at_most_a_second_of_logs_and_a_restart_resumes_the_mission(tmp_path):
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 30\n  action: hold")
    port = free_port()
    speed = 3.0
    out1 = tmp_path / "first.out"
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", str(speed), "--param", "GUID_OPTIONS=8"):
        first = companion("fly", str(mission), "--connect", f"udpin:127.0.0.1:{port}", "--arm", "--takeoff",
                          "--log-dir", str(tmp_path / "logs"), "-q", log_path=out1)
        try:
            assert wait_for(lambda: output_has(out1, "-> follow"), 60), out1.read_text()
            time.sleep(3.0)
            first.send_signal(signal.SIGKILL)
            first.wait(5)
            killed_at = time.time()
        finally:
            stop(first)
        csv_path = sorted((tmp_path / "logs").glob("*.csv"))[-1]
        tlog_path = sorted((tmp_path / "logs").glob("*.tlog"))[-1]
        # both logs read back to within a second of the kill
        packets = read_tlog(tlog_path)
        assert packets and killed_at - packets[-1][0] < 1.0 + 0.2
        log = read_flight_log(csv_path)
        last_sample_ms = max(m.time_boot_ms for _, d, m in packets if d == "in" and m.get_type() == "LOCAL_POSITION_NED")
        assert last_sample_ms / 1000.0 - log.columns["t_s"][-1] < speed * 1.0 + 0.1
        flown_before = float(log.columns["t_s"][-1] - log.columns["t_s"][0])
        # a restart (no --arm --takeoff: the vehicle is already flying in GUIDED) resumes
        time.sleep(1.0)
        rc, report, out2 = fly(mission, f"udpin:127.0.0.1:{port}", tmp_path)
    # engaged without commanding anything: at once, or at the next sample once the heartbeat
    # showing GUIDED is read
    assert "resuming paper_circle" in out2 and ("already flying in GUIDED" in out2 or
                                                "waiting -> follow: armed, airborne, GUIDED" in out2), out2[-2000:]
    assert "arming" not in out2 and "taking off" not in out2
    assert report["status"] == "completed"
    flown_after = report["duration_s"]
    assert flown_before + flown_after == pytest.approx(30.0, abs=2.5)
    assert report["t_path_within_0_5m_s"] is not None or report["final_path_error_m"] < 5.0


def test_px4_takeoff_streams_setpoints_before_offboard_then_follows(tmp_path):
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 20\n  action: land")
    port = free_port()
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", SPEED, "--autopilot", "px4"):
        rc, report, out = fly(mission, f"udpin:127.0.0.1:{port}", tmp_path, "--arm", "--takeoff")
    assert report.get("status") == "completed", out[-3000:]
    assert "stood_down" not in out  # no spurious stand-down around the switch to OFFBOARD
    packets = read_tlog(Path(report["tlog"]))
    t_offboard = next(t for t, d, m in packets if d == "out" and m.get_type() == "COMMAND_LONG"
                      and m.command == mavlink.MAV_CMD_DO_SET_MODE and int(m.param2) == 6)
    stream = [t for t, d, m in packets if d == "out" and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and t < t_offboard]
    assert len(stream) >= 10 and t_offboard - stream[0] >= 0.5  # >= 2 Hz for a while before the switch
    assert report["t_velocity_converged_s"] is not None and report["final_speed_m_s"] == pytest.approx(2.0, abs=0.02)


# --- nothing compiles in flight -----------------------------------------------------------------------


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_warm_ups_compile_every_kernel_a_flight_calls(tmp_path, autopilot):
    """The simulator and the companion in one process (so that one numba registry holds both
    sides' kernels): after their warm-ups, a flight (take-off, following among obstacles, the
    end action) compiles no new signature of any kernel."""
    import asyncio

    from companion.app import warmup
    from companion.app.flight import Flight, FlyOptions
    from sim.autopilot.personality import PERSONALITIES
    from sim.mavlink import MavlinkVehicle, SimConfig
    from sim.runner import Pacing, SimRunner, warm_up
    from sim.mavlink.transports import parse_url

    mission = load_mission(short_mission(tmp_path, MISSIONS / "paper_obstacles.yaml",
                                         end="end:\n  time_s: 15\n  action: land"))
    config = SimConfig(personality=PERSONALITIES[autopilot], param_overrides=(("GUID_OPTIONS", 8.0),))
    warm_up(config)
    warmup.flight_path(mission)
    before = warmup.signatures()
    assert before["companion.core.control._tick_kernel"]  # the warm-ups compiled (or loaded) the kernels

    async def both() -> dict:
        port = free_port()
        runner = SimRunner(MavlinkVehicle(config), [parse_url(f"udpout:127.0.0.1:{port}")], Pacing(speed=4.0))
        await runner.start()
        sim_task = asyncio.create_task(runner.run())
        try:
            flight = Flight(mission, FlyOptions(connect=f"udpin:127.0.0.1:{port}", arm=True, takeoff=True,
                                                log_dir=tmp_path / "logs", status_line=False, handback_timeout_s=0.0))
            return await asyncio.wait_for(flight.run(), 120)
        finally:
            runner.stop()
            await sim_task

    report = asyncio.run(both())
    # it flew: completed, and answered at least a third of the 750 samples of 15 s (both sides
    # share one process at 4x, so a loaded machine skips some: 470-487 in two clean-clone runs)
    assert report["status"] == "completed" and report["ticks"] > 250, report
    assert warmup.compiled_since(before, warmup.signatures()) == {}


# --- every paper mission in both personalities, taken off by the companion or by a pilot ---------


SHORT_END = {  # the take-off, OFFBOARD, the approach (past the obstacles) and the arrival on the path
    "paper_circle": "end:\n  time_s: 20\n  action: hold",
    "paper_obstacles": "end:\n  time_s: 20\n  action: hold",
    "paper_experiment": "end:\n  time_s: 15\n  action: hold",  # the dodge is over after about 8 s
}


# paper_circle's take-off is the same as the others'; tests/test_sitl_px4.py flies all three on PX4 SITL
@pytest.mark.parametrize("name", ["paper_obstacles", "paper_experiment"])
def test_px4_paper_missions_with_arm_and_takeoff(tmp_path, name):
    """Each paper mission, shortened (the whole missions fly against PX4 SITL in test_sitl_px4.py)."""
    mission = short_mission(tmp_path, MISSIONS / f"{name}.yaml", end=SHORT_END[name])
    port = free_port()
    # lockstep: the simulated PX4's offboard-loss timer (COM_OF_LOSS_T) runs in simulated time, so
    # at N times speed a busy machine would read as a lost companion
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--lockstep", "--autopilot", "px4",
                   log_path=tmp_path / "sim.out"):
        rc, report, out = fly(mission, f"udpin:127.0.0.1:{port}", tmp_path, "--arm", "--takeoff",
                              "--handback-timeout", "0")
    assert report.get("status") == "completed", out[-3000:]
    assert rc == 0 and report["failsafes"] == [] and report["collided"] is False
    assert report["max_tilt_deg"] < 35.0  # the lean limit (30 deg) and the emulated PX4's overshoot


def gcs_command(conn, command: int, *params: float, timeout_s: float = 5.0):
    """COMMAND_LONG from the ground station; its COMMAND_ACK result, or None (what queued up on the
    ground station's socket before is read away first)."""
    while conn.recv_match(blocking=False) is not None:
        pass
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, command, 0, *p)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if ack is not None and ack.command == command:
            return ack.result
    return None


def pilot_takes_off(conn, autopilot: str, alt_m: float = 10.0, home_alt_m: float = 2240.0) -> None:
    """What a pilot does from a ground station: ArduCopter: GUIDED, arm, take off; PX4: arm, take
    off (AUTO.TAKEOFF, altitude above sea level, NaN: here), then OFFBOARD once up."""
    nan = float("nan")
    if autopilot == "ardupilot":
        assert wait_for(lambda: gcs_command(conn, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                            GUIDED) == 0, 15, poll_s=0.5), "GUIDED refused"
    armed = wait_for(lambda: gcs_command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0, 30, poll_s=0.5)
    assert armed, "the vehicle did not arm"
    if autopilot == "ardupilot":
        assert gcs_command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == 0
        return
    assert gcs_command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, home_alt_m + alt_m) == 0
    up = wait_for(lambda: (lambda m: m is not None and m.relative_alt > 0.95 * alt_m * 1000)(
        conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)), 60)
    assert up, "the take-off did not climb"
    assert wait_for(lambda: gcs_command(conn, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                        6, 0) == 0, 10, poll_s=0.5), "OFFBOARD refused"


# each mission once, paper_experiment's head-on dodge on both personalities (CI's time)
@pytest.mark.parametrize("name, autopilot", [
    ("paper_circle", "px4"), ("paper_obstacles", "ardupilot"), ("paper_experiment", "ardupilot"), ("paper_experiment", "px4"),
])
def test_paper_missions_after_a_pilot_takes_off_by_hand(tmp_path, name, autopilot):
    mission = short_mission(tmp_path, MISSIONS / f"{name}.yaml", end="end:\n  time_s: 12\n  action: hold")
    p_companion, p_gcs = free_port(), free_port()
    out = tmp_path / "companion.out"
    extra = ("--param", "GUID_OPTIONS=8") if autopilot == "ardupilot" else ()
    with simulator("--listen", f"udpout:127.0.0.1:{p_companion}", "--listen", f"udpout:127.0.0.1:{p_gcs}",
                   "--lockstep", "--lockstep-link", "0", "--speed", FREE_SPEED if autopilot == "ardupilot" else "1",
                   "--autopilot", autopilot, *extra, log_path=tmp_path / "sim.out"):
        proc = companion("fly", str(mission), "--connect", f"udpin:127.0.0.1:{p_companion}", "--log-dir",
                         str(tmp_path / "logs"), "--report", str(tmp_path / "r.json"), "-q", "--handback-timeout", "0",
                         log_path=out)
        try:
            ground = gcs(p_gcs)
            assert wait_for(lambda: output_has(out, "-> waiting"), 120), out.read_text()
            pilot_takes_off(ground, autopilot, alt_m=load_mission(mission).altitude_m)  # to the mission's altitude
            proc.wait(120)
        finally:
            stop(proc)
    text = out.read_text()
    report = json.loads((tmp_path / "r.json").read_text())
    control = "GUIDED" if autopilot == "ardupilot" else "OFFBOARD"
    assert f"waiting -> follow: armed, airborne, {control}" in text, text[-3000:]
    assert report["status"] == "completed" and report["failsafes"] == [] and report["collided"] is False, text[-3000:]
    assert proc.returncode == 0
    # the companion armed nothing, took off nothing and selected no mode before it engaged
    packets = read_tlog(only_tlog(tmp_path))
    commands = [m.command for _, d, m in packets if d == "out" and m.get_type() == "COMMAND_LONG"]
    assert mavlink.MAV_CMD_COMPONENT_ARM_DISARM not in commands and mavlink.MAV_CMD_NAV_TAKEOFF not in commands
    assert commands.count(mavlink.MAV_CMD_DO_SET_MODE) == 1  # the end action (hold) only
