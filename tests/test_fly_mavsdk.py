"""The MAVSDK backend: its setpoint filter, sample pairing and tlog re-encoding in memory, and
``companion fly --backend mavsdk`` end to end (``slow``): the simulator and the companion as
subprocesses on loopback UDP, with a relay in between that records what reaches the vehicle.

MAVSDK's offboard plugin resends the last setpoint every 50 ms by itself; the end-to-end tests
check at the vehicle's side of the link that the MAVSDK backend lets nothing through but the
app's own setpoints (one per telemetry sample answered, none after a stand-down or after Ctrl-C),
on PX4 and on ArduCopter, and that the flights fly the paper's circle.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import select
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import quat_from_euler
from companion.mavlink.session import Sample
from companion.mavlink.mavsdk_backend import ADMIT_MAX_AGE_S, MavsdkBackend, _Admit, _Reencoder, mavsdk_url
from tests.harness import ROOT, companion, free_port, short_mission, simulator, stop, wait_for

SPEED = 3.0  # (at 5 a loaded two-core machine starved the MAVSDK backend once: 3,632 samples skipped)
PERIOD_WALL_S = 0.02 / SPEED  # one control period (50 Hz) of simulated time, in wall seconds
SETPOINTS = ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT")
GUIDED, LOITER = 4, 5  # ArduCopter custom modes
PX4_LOITER = (4 << 16) | (3 << 24)  # AUTO.LOITER
COMPANION = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


class WireTap:
    """A UDP relay between the companion and one simulator link that records, with the wall time
    it crossed, every setpoint and command the companion sent and every mode the vehicle reported.

    The simulator's link is ``udpout:127.0.0.1:{tap.vehicle_port}``; the companion listens on
    ``udpin:127.0.0.1:{companion_port}`` and answers the relay."""

    def __init__(self, companion_port: int) -> None:
        self.vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_sock.bind(("127.0.0.1", 0))
        self.vehicle_port = self.vehicle_sock.getsockname()[1]
        self.companion_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.companion_sock.bind(("127.0.0.1", 0))
        self.companion_addr = ("127.0.0.1", companion_port)
        self.vehicle_addr = None
        self._from_companion = mavlink.MAVLink(None)
        self._from_vehicle = mavlink.MAVLink(None)
        for mav in (self._from_companion, self._from_vehicle):
            mav.robust_parsing = True
        self.setpoints: list[tuple[float, str]] = []
        self.commands: list[tuple[float, object]] = []
        self.modes: list[tuple[float, int]] = []  # (time, custom_mode) at each change
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="wiretap", daemon=True)

    def __enter__(self) -> "WireTap":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5)
        self.vehicle_sock.close()
        self.companion_sock.close()

    def _run(self) -> None:
        socks = [self.vehicle_sock, self.companion_sock]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                now = time.monotonic()
                if s is self.vehicle_sock:
                    self.vehicle_addr = addr
                    self._relay(self.companion_sock, data, self.companion_addr)
                    for frame in heartbeat_frames(data):  # decoding only these keeps the relay light
                        for msg in self._from_vehicle.parse_buffer(frame) or []:
                            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                                if not self.modes or self.modes[-1][1] != msg.custom_mode:
                                    self.modes.append((now, msg.custom_mode))
                else:
                    if self.vehicle_addr is not None:
                        self._relay(self.vehicle_sock, data, self.vehicle_addr)
                    for msg in self._from_companion.parse_buffer(data) or []:
                        kind = msg.get_type()
                        if kind in SETPOINTS:
                            self.setpoints.append((now, kind))
                        elif kind == "COMMAND_LONG":
                            self.commands.append((now, msg))

    @staticmethod
    def _relay(sock: socket.socket, data: bytes, addr) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:
            pass  # the other side is not there (yet, or any more)

    def mode_time(self, custom_mode: int, after: float = 0.0) -> float | None:
        return next((t for t, m in self.modes if m == custom_mode and t >= after), None)

    def setpoints_between(self, t0: float, t1: float = math.inf, kind: str | None = None) -> list[float]:
        return [t for t, k in self.setpoints if t0 <= t < t1 and (kind is None or k == kind)]

    def set_mode_commands(self, after: float = 0.0) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.commands if m.command == mavlink.MAV_CMD_DO_SET_MODE and t >= after]


def heartbeat_frames(data: bytes):
    """The HEARTBEAT packets (message id 0) of a datagram of MAVLink 1/2 packets, by their headers."""
    i = 0
    while i + 8 <= len(data):
        if data[i] == 0xFD and i + 10 <= len(data):
            length = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif data[i] == 0xFE:
            length, msgid = 8 + data[i + 1], data[i + 5]
        else:
            i += 1
            continue
        if msgid == 0:
            yield data[i:i + length]
        i += length


def output_has(path: Path, text: str) -> bool:
    return path.exists() and text in path.read_text()


def numbers(value):
    """Every number in a JSON value."""
    if isinstance(value, dict):
        for v in value.values():
            yield from numbers(v)
    elif isinstance(value, list):
        for v in value:
            yield from numbers(v)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield value


def tlog_setpoints(tmp: Path) -> list:
    tlog = sorted((tmp / "logs").glob("*.tlog"))[-1]
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    out = []
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() in SETPOINTS and msg.get_srcComponent() == COMPANION:
            out.append(msg)
    return out


def fly_through_tap(tmp: Path, autopilot: str, *sim_args: str) -> tuple[int, dict, str, WireTap]:
    mission = short_mission(tmp, ROOT / "missions" / "paper_circle.yaml", end="end:\n  time_s: 35\n  action: hold")
    p_companion = free_port()
    out = tmp / "companion.out"
    report = tmp / "r.json"
    with WireTap(p_companion) as tap, simulator("--listen", f"udpout:127.0.0.1:{tap.vehicle_port}", "--speed",
                                                f"{SPEED:g}", "--autopilot", autopilot, *sim_args,
                                                log_path=tmp / "sim.out"):
        proc = companion("fly", str(mission), "--connect", f"udpin:127.0.0.1:{p_companion}", "--backend", "mavsdk",
                         "--arm", "--takeoff", "--report", str(report), "--log-dir", str(tmp / "logs"), "-q",
                         log_path=out)
        try:
            proc.wait(90)
        except subprocess.TimeoutExpired:
            pytest.fail(f"companion fly did not finish in 90 s; its output:\n{out.read_text()[-4000:]}\n"
                        f"simulator:\n{(tmp / 'sim.out').read_text()[-2000:]}")
        finally:
            stop(proc)
        time.sleep(0.3)  # anything MAVSDK would still send would cross the tap now
    return proc.returncode, json.loads(report.read_text()) if report.exists() else {}, out.read_text(), tap


def check_circle_flight(report: dict, output: str) -> None:
    assert report.get("status") == "completed", output[-3000:]
    assert report["backend"] == "mavsdk"
    assert all(math.isfinite(x) for x in numbers(report)), "NaN or infinity in the report"
    # the speed error converges (offline autopilot fidelity: 6.1 s) and the circle is reached
    assert report["t_velocity_converged_s"] is not None and report["t_velocity_converged_s"] < 10.0
    assert report["t_path_within_0_5m_s"] is not None and report["t_path_within_0_5m_s"] < 30.0
    assert report["final_path_error_m"] < 0.5
    assert report["final_speed_m_s"] == pytest.approx(2.0, abs=0.05)
    assert report["max_tilt_deg"] < 30.0


def check_only_the_apps_setpoints(tap: WireTap, report: dict, tmp: Path, holds: int) -> None:
    """One SET_ATTITUDE_TARGET per sample answered (ticks), the app's holds, nothing after the
    end: MAVSDK's own resends never reached the vehicle."""
    ticks = report["ticks"]
    attitude = tap.setpoints_between(0.0, kind="SET_ATTITUDE_TARGET")
    # never more than one per sample; fewer only if MAVSDK could not send one within 0.1 s
    assert 0.99 * ticks <= len(attitude) <= ticks, (len(attitude), ticks)
    assert len(tap.setpoints_between(0.0, kind="SET_POSITION_TARGET_LOCAL_NED")) == holds
    t_end = tap.set_mode_commands()[-1][0]  # the end action (hold): the companion's last mode request
    assert tap.setpoints_between(t_end) == [], "setpoints reached the vehicle after the end of the mission"
    # the tlog holds what left, and only that
    logged = [m for m in tlog_setpoints(tmp) if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(logged) == len(attitude)
    assert all(m.type_mask == 7 for m in logged)  # attitude + thrust; the body rates cannot travel


# --- in memory ----------------------------------------------------------------------------------------


def test_connection_urls_are_translated_to_mavsdks():
    assert mavsdk_url("udpin:0.0.0.0:14550") == "udpin://0.0.0.0:14550"
    assert mavsdk_url("udp:127.0.0.1:14550") == "udpin://127.0.0.1:14550"
    assert mavsdk_url("udpout:10.0.0.2:14555") == "udpout://10.0.0.2:14555"
    assert mavsdk_url("tcp:127.0.0.1:5760") == "tcpout://127.0.0.1:5760"
    assert mavsdk_url("tcpin:0.0.0.0:5760") == "tcpin://0.0.0.0:5760"
    assert mavsdk_url("/dev/ttyAMA0,921600") == "serial:///dev/ttyAMA0:921600"
    assert mavsdk_url("serial:/dev/ttyUSB0:57600") == "serial:///dev/ttyUSB0:57600"


class FakeOffboard:
    """Stands for MAVSDK's Offboard plugin: records the calls."""

    def __init__(self) -> None:
        self.calls = []
        self.destroyed = False

    def set_attitude(self, attitude) -> None:
        self.calls.append(attitude)

    def set_velocity_ned(self, velocity) -> None:
        self.calls.append(velocity)

    def destroy(self) -> None:
        self.destroyed = True


def mavsdk_message(name: str, fields: dict, system_id: int = 1, component_id: int = 1):
    """What MAVSDK's message interception hands over (a mavsdk_message_t)."""
    return SimpleNamespace(message_name=name.encode(), fields_json=json.dumps(fields).encode(),
                           system_id=system_id, component_id=component_id)


def attitude_on_the_wire(call) -> dict:
    """The SET_ATTITUDE_TARGET MAVSDK makes of an Offboard.set_attitude call (its Z-Y-X quaternion
    of the float32 degrees)."""
    r, p, y = (math.radians(float(np.float32(getattr(call, k)))) for k in ("roll_deg", "pitch_deg", "yaw_deg"))
    return {"q": [float(np.float32(v)) for v in quat_from_euler(r, p, y)], "thrust": float(np.float32(call.thrust_value)),
            "type_mask": 7, "time_boot_ms": 123}


def backend_with_fake_offboard() -> tuple[MavsdkBackend, FakeOffboard]:
    backend = MavsdkBackend()
    offboard = FakeOffboard()
    backend._offboard = offboard
    backend._system = object()  # attached
    return backend, offboard


def test_one_message_per_setpoint_call_leaves_and_mavsdks_resends_do_not():
    backend, offboard = backend_with_fake_offboard()
    out = backend._on_outgoing
    q1, q2 = quat_from_euler(0.05, -0.02, 1.2), quat_from_euler(0.06, -0.01, 1.25)
    backend.send_attitude(0, q1, np.zeros(3), 0.55)
    first = attitude_on_the_wire(offboard.calls[-1])
    assert out(mavsdk_message("SET_ATTITUDE_TARGET", first), None) == 1  # the call's own message
    assert out(mavsdk_message("SET_ATTITUDE_TARGET", first), None) == 0  # MAVSDK's copy / resend
    backend.send_attitude(0, q2, np.zeros(3), 0.56)
    second = attitude_on_the_wire(offboard.calls[-1])
    assert out(mavsdk_message("SET_ATTITUDE_TARGET", first), None) == 0  # an older setpoint
    assert out(mavsdk_message("SET_ATTITUDE_TARGET", second), None) == 1
    assert out(mavsdk_message("HEARTBEAT", {"type": 18}), None) == 1  # everything else goes
    # a call MAVSDK could not send in time is not sent late
    backend.send_attitude(0, q1, np.zeros(3), 0.55)
    backend._admits[-1] = dataclasses.replace(backend._admits[-1], at_s=time.perf_counter() - ADMIT_MAX_AGE_S - 0.01)
    assert out(mavsdk_message("SET_ATTITUDE_TARGET", attitude_on_the_wire(offboard.calls[-1])), None) == 0
    # the zero-velocity hold keeps the heading
    backend._yaw_rad = 2.0
    backend.send_hold(0)
    hold = {"vx": 0.0, "vy": 0.0, "vz": 0.0, "yaw": float(np.float32(2.0)), "type_mask": 2503}
    assert offboard.calls[-1].yaw_deg == pytest.approx(math.degrees(2.0))
    assert out(mavsdk_message("SET_POSITION_TARGET_LOCAL_NED", hold), None) == 1
    assert out(mavsdk_message("SET_POSITION_TARGET_LOCAL_NED", hold), None) == 0
    # stop: the plugin (and its resend timer) goes; nothing pending may leave
    backend.send_attitude(0, q2, np.zeros(3), 0.56)
    pending = attitude_on_the_wire(offboard.calls[-1])
    asyncio.run(backend.stop_setpoints())
    assert offboard.destroyed and backend._offboard is None
    assert out(mavsdk_message("SET_ATTITUDE_TARGET", pending), None) == 0
    assert backend.counters.sent == 4 and backend.counters.resends_dropped == 5


def test_samples_pair_position_and_attitude_of_one_instant_whatever_the_callback_order():
    backend = MavsdkBackend()
    backend._on_incoming(mavsdk_message("HEARTBEAT", {"type": 2, "autopilot": 12, "base_mode": 0}), None)

    def instant(t_ms: int, start_with_attitude: bool):
        north = t_ms / 1000.0
        backend._on_incoming(mavsdk_message("LOCAL_POSITION_NED", {"time_boot_ms": t_ms, "x": north, "y": 0.5, "z": -10.0,
                                                                    "vx": 2.0, "vy": 0.0, "vz": 0.0}), None)
        backend._on_incoming(mavsdk_message("ATTITUDE_QUATERNION", {"time_boot_ms": t_ms}), None)
        position = SimpleNamespace(position=SimpleNamespace(north_m=north, east_m=0.5, down_m=-10.0),
                                   velocity=SimpleNamespace(north_m_s=2.0, east_m_s=0.0, down_m_s=0.0))
        quat = SimpleNamespace(w=1.0, x=0.0, y=0.0, z=0.0, timestamp_us=t_ms * 1000)
        rates = SimpleNamespace(roll_rad_s=0.0, pitch_rad_s=0.0, yaw_rad_s=t_ms / 1e4)
        order = [(backend._on_quaternion, quat), (backend._on_rates, rates), (backend._on_position, position)]
        if not start_with_attitude:
            order = order[2:] + order[:2]
        for fn, arg in order:
            fn(arg)
        backend._on_rates(SimpleNamespace(roll_rad_s=9.0, pitch_rad_s=9.0, yaw_rad_s=9.0))  # ATTITUDE's: not used

    # the first callback seen is an attitude whose position came before MAVSDK was listening
    backend._on_quaternion(SimpleNamespace(w=1.0, x=0.0, y=0.0, z=0.0, timestamp_us=980_000))
    backend._on_rates(SimpleNamespace(roll_rad_s=0.0, pitch_rad_s=0.0, yaw_rad_s=0.098))
    samples = []

    def take():
        while not backend._events.empty():
            e = backend._events.get_nowait()
            if isinstance(e, Sample):
                samples.append(e)

    for i, t in enumerate(range(1000, 1100, 20)):
        instant(t, start_with_attitude=i % 2 == 1)
        take()  # the app takes each sample before the next instant
    assert [s.time_boot_ms for s in samples] == [1000, 1020, 1040, 1060, 1080]
    for s in samples:  # position, attitude and rates all of the sample's own instant
        assert s.pos_ned_m[0] == pytest.approx(s.time_boot_ms / 1000.0)
        assert s.rate_frd_rad_s[2] == pytest.approx(s.time_boot_ms / 1e4)
        assert s.received_s > 0.0
    assert backend.counters.samples == 5 and backend.counters.received == 11
    # an app that falls behind gets the newest sample, not the backlog
    instant(1100, start_with_attitude=False)
    instant(1120, start_with_attitude=True)
    take()
    assert [s.time_boot_ms for s in samples[5:]] == [1120]
    assert backend.counters.samples_skipped == 1 and backend.newest_sample_ms == 1120


def test_the_tlog_reencodes_mavsdks_json_as_mavlink():
    enc = _Reencoder()
    parse = mavlink.MAVLink(None)
    cmd = enc.encode("COMMAND_LONG", 1, 191, json.dumps({
        "command": 22, "confirmation": 0, "param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": None,
        "param5": None, "param6": None, "param7": 2250.0, "target_component": 1, "target_system": 1}))
    text = enc.encode("STATUSTEXT", 1, 1, json.dumps({"severity": 6, "text": "Arming motors", "id": 0, "chunk_seq": 0}))
    att = enc.encode("SET_ATTITUDE_TARGET", 1, 191, json.dumps({
        "time_boot_ms": 5, "target_system": 1, "target_component": 1, "type_mask": 7, "q": [0.5, 0.5, 0.5, 0.5],
        "body_roll_rate": 0.0, "body_pitch_rate": 0.0, "body_yaw_rate": 0.0, "thrust": 0.52,
        "thrust_body": [0.0, 0.0, 0.0]}))
    m1, m2, m3 = (parse.parse_buffer(b)[0] for b in (cmd, text, att))
    assert (m1.command, m1.param7, m1.get_srcComponent()) == (22, 2250.0, 191) and math.isnan(m1.param4)
    assert m2.text == "Arming motors" and m2.severity == 6
    assert list(m3.q) == [0.5, 0.5, 0.5, 0.5] and m3.thrust == pytest.approx(0.52) and m3.type_mask == 7
    assert enc.encode("NO_SUCH_MESSAGE", 1, 1, "{}") is None


# --- the paper's circle on both autopilots ----------------------------------------------------------


@pytest.mark.slow
def test_px4_flies_the_circle_and_only_the_apps_setpoints_reach_the_vehicle(tmp_path):
    rc, report, output, tap = fly_through_tap(tmp_path, "px4")
    check_circle_flight(report, output)
    assert rc == 0
    check_only_the_apps_setpoints(tap, report, tmp_path, holds=20)  # the stream PX4 needs before OFFBOARD
    assert tap.mode_time(PX4_LOITER, after=tap.set_mode_commands()[-1][0]) is not None  # holding at the end


@pytest.mark.slow
def test_ardupilot_flies_the_circle_and_only_the_apps_setpoints_reach_the_vehicle(tmp_path):
    rc, report, output, tap = fly_through_tap(tmp_path, "ardupilot", "--param", "GUID_OPTIONS=8")
    check_circle_flight(report, output)
    assert rc == 0
    check_only_the_apps_setpoints(tap, report, tmp_path, holds=0)
    assert tap.mode_time(LOITER, after=tap.set_mode_commands()[-1][0]) is not None


# --- the pilot takes over, hands back, and Ctrl-C ------------------------------------------------------


@pytest.mark.slow
def test_takeover_hand_back_and_ctrl_c_leave_no_setpoint_being_resent(tmp_path):
    mission = short_mission(tmp_path, ROOT / "missions" / "paper_circle.yaml", end="end:\n  time_s: 120\n  action: hold")
    p_companion, p_gcs = free_port(), free_port()
    out = tmp_path / "companion.out"
    with WireTap(p_companion) as tap, simulator("--listen", f"udpout:127.0.0.1:{tap.vehicle_port}", "--listen",
                                                f"udpout:127.0.0.1:{p_gcs}", "--speed", f"{SPEED:g}", "--param",
                                                "GUID_OPTIONS=8", log_path=tmp_path / "sim.out"):
        proc = companion("fly", str(mission), "--connect", f"udpin:127.0.0.1:{p_companion}", "--backend", "mavsdk",
                         "--arm", "--takeoff", "--report", str(tmp_path / "r.json"), "--log-dir",
                         str(tmp_path / "logs"), "-q", log_path=out)
        ground = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_gcs}", source_system=255, source_component=190)
        try:
            ground.wait_heartbeat(timeout=20)

            def gcs_mode(custom_mode: int) -> None:
                ground.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, 0, 0, 0, 0, 0)

            assert wait_for(lambda: output_has(out, "-> follow"), 60), out.read_text()
            time.sleep(1.0)
            gcs_mode(LOITER)  # the pilot takes over
            assert wait_for(lambda: output_has(out, "the pilot took control (mode LOITER)"), 5), out.read_text()
            time.sleep(2.0)  # MAVSDK alone would resend the last setpoint ~40 times in here
            gcs_mode(GUIDED)  # ... and hands back
            assert wait_for(lambda: output_has(out, "stood_down -> follow"), 5), out.read_text()
            time.sleep(1.0)
            proc.send_signal(signal.SIGINT)  # Ctrl-C: hold, then exit
            proc.wait(20)
            time.sleep(1.0)
        finally:
            stop(proc)
            ground.close()
    text = out.read_text()
    assert proc.returncode == 1, text[-3000:]  # exited by itself after Ctrl-C, the mission not completed
    assert "handing the vehicle to LOITER" in text
    t_loiter = tap.mode_time(LOITER)
    t_guided = tap.mode_time(GUIDED, after=t_loiter)
    assert t_loiter is not None and t_guided is not None
    # stood down within two periods: MAVSDK delivers the samples (Telemetry) and the heartbeat
    # (MavlinkDirect) on separate streams, so a sample read after the heartbeat on the wire may
    # still reach the app before it (seen once in five runs beside another test); none later
    late = tap.setpoints_between(t_loiter, t_guided)
    assert len(late) <= 2 and all(t - t_loiter <= 2 * PERIOD_WALL_S + 0.01 for t in late), late
    assert tap.set_mode_commands(after=t_loiter)[0][0] > t_guided, "the companion changed the mode while stood down"
    # engaged again when handed back: the offboard plugin made afresh
    t_ctrl_c, hold = tap.set_mode_commands(after=t_guided)[0]
    assert hold.param2 == LOITER
    assert len(tap.setpoints_between(t_guided, t_ctrl_c)) > 100
    # Ctrl-C: nothing after the hand-back to LOITER
    assert tap.setpoints_between(t_ctrl_c) == [], "setpoints reached the vehicle after Ctrl-C"
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["status"] == "interrupted"


def test_the_outgoing_filter_lets_a_climb_through_only_as_the_climb_asked_for():
    """send_hold's setpoint leaves MAVSDK only with the velocity the call asked for: a hold (zero)
    or a take-off's climb straight up (vz = -climb in NED); the other is MAVSDK's resend of an
    earlier call, dropped."""
    hold = _Admit("SET_POSITION_TARGET_LOCAL_NED", 0.0, yaw_rad=0.5)
    climb = _Admit("SET_POSITION_TARGET_LOCAL_NED", 0.0, yaw_rad=0.5, down_m_s=float(np.float32(-1.0)))
    at_rest = {"vx": 0.0, "vy": 0.0, "vz": -0.0, "yaw": 0.5}
    rising = dict(at_rest, vz=-1.0)
    assert hold.matches("SET_POSITION_TARGET_LOCAL_NED", at_rest) and not hold.matches("SET_POSITION_TARGET_LOCAL_NED", rising)
    assert climb.matches("SET_POSITION_TARGET_LOCAL_NED", rising) and not climb.matches("SET_POSITION_TARGET_LOCAL_NED", at_rest)
    assert not climb.matches("SET_ATTITUDE_TARGET", rising)
