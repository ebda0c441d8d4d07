"""``python -m sim`` as a subprocess on real sockets, flown by real clients: pymavlink, MAVProxy
scripted as a user types, MAVSDK 4 (asyncio), and a minimal lockstep companion.  Positions and
modes are asserted from what the clients receive."""

from __future__ import annotations

import asyncio
import math
import os
import queue
import signal
import subprocess
import threading
import time

import pytest
from pymavlink import mavutil

from companion.core.frames import quat_from_euler
from sim.physics.params import QuadParams
from sim_support import M, PY, REPO, LockstepPeer, SimProcess, free_port, from_vehicle, latest, wait_for

pytestmark = pytest.mark.slow
IRIS = QuadParams()
GUIDED, LOITER, LAND = 4, 5, 9


def mavlink_to(url: str, **kw):
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, **kw)
    conn.wait_heartbeat(timeout=20)
    return conn


def ack_of(conn, command: int, timeout: float = 5.0):
    return wait_for(conn, "COMMAND_ACK", lambda m: m.command == command, timeout)


# --- pymavlink ------------------------------------------------------------------------------------


def test_pymavlink_arm_guided_takeoff_hold_land_over_tcp():
    port = free_port(socket_kind_tcp())
    with SimProcess("--listen", f"tcpin:127.0.0.1:{port}", "--speed", "8", "--gps-delay", "1") as sim:
        conn = mavlink_to(f"tcp:127.0.0.1:{port}")
        assert conn.flightmode == "STABILIZE"
        conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100000, 0, 0, 0, 0, 0)
        ack_of(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL)
        wait_for(conn, "GPS_RAW_INT", lambda m: m.fix_type >= 3, 10)
        conn.set_mode("GUIDED")
        assert ack_of(conn, M.MAV_CMD_DO_SET_MODE).result == 0
        wait_for(conn, "HEARTBEAT", lambda m: m.custom_mode == GUIDED)
        conn.arducopter_arm()
        assert ack_of(conn, M.MAV_CMD_COMPONENT_ARM_DISARM).result == 0
        conn.motors_armed_wait()
        conn.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10.0)
        assert ack_of(conn, M.MAV_CMD_NAV_TAKEOFF).result == 0
        wait_for(conn, "LOCAL_POSITION_NED", lambda m: m.z < -9.9, 20)
        t0 = conn.messages["LOCAL_POSITION_NED"].time_boot_ms
        held = []
        while not held or held[-1].time_boot_ms - t0 < 3000:  # hold 3 s of simulated time
            held.append(wait_for(conn, "LOCAL_POSITION_NED"))
        assert all(abs(m.z + 10.0) < 0.15 and math.hypot(m.x, m.y) < 0.1 for m in held)
        assert conn.flightmode == "GUIDED" and conn.motors_armed()
        conn.set_mode("LAND")
        wait_for(conn, "HEARTBEAT", lambda m: m.custom_mode == LAND)
        wait_for(conn, "HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 20)
        last = wait_for(conn, "LOCAL_POSITION_NED")
        assert abs(last.z) < 0.05 and math.hypot(last.x, last.y) < 0.3
        conn.close()
        rc, err = sim.stop()
    assert rc == 0


def socket_kind_tcp() -> int:
    import socket

    return socket.SOCK_STREAM


# --- MAVProxy, typed as a user would -----------------------------------------------------------------


def test_mavproxy_scripted_mode_arm_takeoff(tmp_path):
    tcp = free_port(socket_kind_tcp())
    watch = free_port()
    with SimProcess("--listen", f"tcpin:127.0.0.1:{tcp}", "--listen", f"udpout:127.0.0.1:{watch}",
                    "--speed", "4", "--gps-delay", "1"):
        observer = mavlink_to(f"udpin:127.0.0.1:{watch}")
        mp = subprocess.Popen([os.path.join(os.path.dirname(PY), "mavproxy.py"), f"--master=tcp:127.0.0.1:{tcp}",
                               "--no-state", "--default-modules=cmdlong,mode,arm,param,wp,fence,rally,misc,link"],
                              cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [lines.put(l.rstrip()) for l in mp.stdout], daemon=True).start()
        seen: list[str] = []

        def expect(text: str, timeout: float = 20.0) -> None:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                try:
                    line = lines.get(timeout=0.2)
                except queue.Empty:
                    continue
                seen.append(line)
                if text in line:
                    return
            raise AssertionError(f"MAVProxy never said {text!r}; it said:\n" + "\n".join(seen[-30:]))

        def type_(command: str) -> None:
            mp.stdin.write(command + "\n")
            mp.stdin.flush()

        try:
            expect("Received")  # the parameter download
            expect("GPS lock") if not any("GPS lock" in s for s in seen) else None
            type_("mode guided")
            expect("Mode GUIDED")
            type_("arm throttle")
            expect("ARMED")
            type_("takeoff 10")
            expect("NAV_TAKEOFF: ACCEPTED")
            top = wait_for(observer, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9800, 30)
            # the vehicle's own heartbeat: MAVProxy's reach the observer too (routed, as ArduPilot does)
            hb = wait_for(observer, "HEARTBEAT", from_vehicle)
            assert hb.custom_mode == GUIDED and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert top.relative_alt < 10300
            type_("mode land")
            expect("Mode LAND")
            wait_for(observer, "HEARTBEAT", lambda m: from_vehicle(m) and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 30)
        finally:
            mp.stdin.close()
            mp.terminate()
            mp.wait(10)
        assert any("ArduCopter" in s for s in seen)  # the banner after the parameter request


# --- MAVSDK 4 (asyncio, the native binding) ------------------------------------------------------------


async def _mavsdk_flight(url: str, px4: bool) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    out: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=20.0)
        assert system is not None
        tel, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        out["autopilot"] = str(await system.autopilot_type())

        async def until(gen, pred, timeout=30.0):
            async def loop():
                async for v in gen:
                    if pred(v):
                        return v
            return await asyncio.wait_for(loop(), timeout)

        await until(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok)
        home = await tel.home()
        out["home"] = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        await action.set_takeoff_altitude(5.0)
        await action.arm()
        await until(tel.subscribe_armed(), lambda a: a)
        await action.takeoff()
        top = await until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 4.8)
        out["takeoff_alt"] = top.relative_altitude_m
        before = await tel.position_velocity_ned()
        # offboard attitude: 5 deg nose down at yaw 0 flies north; the thrust holds the altitude
        # (ArduPilot: climb-rate thrust, 0.5 = hold; PX4: normalised thrust, 0.49 hovers as on
        # PX4 SIH, while MPC_THR_HOVER reads 0.5)
        sp = Attitude(0.0, -5.0, 0.0, 0.49 if px4 else 0.5)
        await offboard.set_attitude(sp)
        await asyncio.sleep(0.4)
        await offboard.start()
        out["offboard_mode"] = await tel.flight_mode()
        for _ in range(15):  # 1.5 s wall
            await offboard.set_attitude(sp)
            await asyncio.sleep(0.1)
        att = await tel.attitude_euler()
        out["pitch_deg"] = att.pitch_deg
        after = await tel.position_velocity_ned()
        out["moved_north_m"] = after.position.north_m - before.position.north_m
        out["moved_east_m"] = after.position.east_m - before.position.east_m
        out["alt_change_m"] = -(after.position.down_m - before.position.down_m)
        await offboard.stop()
        # the mode Offboard.stop() selected, once a heartbeat has shown it (flight_mode() right
        # after the acknowledgement can still be the last heartbeat's OFFBOARD on a loaded machine)
        out["after_stop_mode"] = await until(tel.subscribe_flight_mode(), lambda m: m != FlightMode.OFFBOARD, 10.0)
        await action.land()
        await until(tel.subscribe_armed(), lambda a: not a, 60)
        final = await tel.position()
        out["final_alt"] = final.relative_altitude_m
        out["land_mode"] = await tel.flight_mode()
        out["FlightMode"] = FlightMode
    return out


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_mavsdk_connect_telemetry_arm_takeoff_offboard_attitude_land(autopilot):
    port = free_port(socket_kind_tcp())
    with SimProcess("--listen", f"tcpin:127.0.0.1:{port}", "--autopilot", autopilot, "--speed", "3", "--gps-delay", "1"):
        r = asyncio.run(_mavsdk_flight(f"tcpout://127.0.0.1:{port}", px4=autopilot == "px4"))
    FM = r["FlightMode"]
    assert r["home"][0] == pytest.approx(19.5105, abs=1e-6) and r["home"][2] == pytest.approx(2240.0, abs=0.5)
    assert r["takeoff_alt"] == pytest.approx(5.0, abs=0.3)
    # MAVSDK shows ArduCopter's GUIDED as Offboard; its Offboard.stop() selects BRAKE (ArduCopter)
    # or Hold (PX4 AUTO.LOITER)
    assert r["offboard_mode"] == FM.OFFBOARD
    assert r["pitch_deg"] == pytest.approx(-5.0, abs=0.5)
    assert r["moved_north_m"] > 1.0 and abs(r["moved_east_m"]) < 0.2 * r["moved_north_m"]
    assert abs(r["alt_change_m"]) < 0.5
    assert r["after_stop_mode"] == FM.HOLD if autopilot == "px4" else r["after_stop_mode"] != FM.OFFBOARD
    assert r["land_mode"] == FM.LAND and abs(r["final_alt"]) < 0.2


# --- lockstep: the 5 degree setpoints, determinism ------------------------------------------------------


def lockstep_flight(args: tuple[str, ...], attitude_deg: tuple[float, float], hover_s: float = 3.0,
                    linger_s: float = 0.0):
    """Fly with a minimal lockstep companion: GUIDED, arm, take off to 10 m, then stream a fixed
    attitude (roll, pitch deg, thrust 0.5) for ``hover_s``; then stay silent for ``linger_s``
    (wall).  Returns the LOCAL_POSITION_NED and ATTITUDE messages of the setpoint phase (and of
    the silence), the whole LOCAL_POSITION_NED series, and the exit code and stderr of the
    simulator."""
    port = free_port()
    sim = SimProcess("--listen", f"udpout:127.0.0.1:{port}", "--lockstep", "--lockstep-link", "0", *args)
    peer = LockstepPeer(port)
    with sim:
        peer.first_contact(
            peer.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
            peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20000),
            peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000),
        )
        stage, lpn_all, phase = "wait_fix", [], []
        q = quat_from_euler(math.radians(attitude_deg[0]), math.radians(attitude_deg[1]), 0.0)
        t_start = None
        while stage != "done":
            msgs = peer.frame()
            lpn = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
            att = [m for m in msgs if m.get_type() == "ATTITUDE"]
            lpn_all.extend((m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz) for m in lpn)
            reply = []
            if stage == "wait_fix" and lpn:
                reply, stage = [peer.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)], "arm"
            elif stage == "arm":
                reply, stage = [peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)], "takeoff"
            elif stage == "takeoff":
                reply, stage = [peer.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0)], "climb"
            elif stage == "climb" and lpn and lpn[-1].z < -9.98 and abs(lpn[-1].vz) < 0.02:
                stage = "setpoints"
                t_start = att[-1].time_boot_ms
            if stage == "setpoints":
                phase.extend(lpn + att)
                reply = [peer.mav.set_attitude_target_encode(att[-1].time_boot_ms, 1, 1, 7, list(q), 0, 0, 0, 0.5)]
                if att[-1].time_boot_ms - t_start >= hover_s * 1000:
                    stage = "done"
            peer.answer(*reply)
        silent_until = time.monotonic() + linger_s
        while time.monotonic() < silent_until:
            phase.extend(m for m in peer.frame() if m.get_type() == "ATTITUDE")
        rc, err = sim.stop()
    peer.close()
    return phase, lpn_all, rc, err


@pytest.mark.parametrize("roll_deg, pitch_deg, axis, sign", [(0.0, 5.0, 0, -1.0), (5.0, 0.0, 1, +1.0)],
                         ids=["pitch_up_flies_south", "roll_right_flies_east"])
def test_guided_5_degree_setpoint_over_udp_moves_as_the_plant_says(roll_deg, pitch_deg, axis, sign):
    phase, _, rc, _ = lockstep_flight(("--gps-delay", "1"), (roll_deg, pitch_deg), hover_s=3.0)
    assert rc == 0
    lpn = [m for m in phase if m.get_type() == "LOCAL_POSITION_NED"]
    att = [m for m in phase if m.get_type() == "ATTITUDE"]
    first, last = lpn[0], lpn[-1]
    p0 = (first.x, first.y, first.z)
    p1 = (last.x, last.y, last.z)
    v1 = (last.vx, last.vy)
    assert math.degrees(att[-1].roll) == pytest.approx(roll_deg, abs=0.3)
    assert math.degrees(att[-1].pitch) == pytest.approx(pitch_deg, abs=0.3)
    moved = (p1[0] - p0[0], p1[1] - p0[1])
    assert sign * moved[axis] > 2.0 and abs(moved[1 - axis]) < 0.1 * abs(moved[axis])
    a = IRIS.gravity_m_s2 * math.tan(math.radians(5.0))
    k = IRIS.linear_drag_per_s
    t = (last.time_boot_ms - first.time_boot_ms) / 1000.0 - 0.2
    assert sign * v1[axis] == pytest.approx(a / k * (1.0 - math.exp(-k * t)), rel=0.12)
    assert abs(p1[2] - p0[2]) < 0.15


def test_lockstep_same_seed_same_flight_and_a_silent_peer_does_not_stall_it():
    args = ("--gps-delay", "1", "--seed", "7", "--wind", "1.0,-0.5,0,0.8", "--sensor-noise", "0.01,0.01,0.001,0.001")
    phase_a, all_a, rc_a, err = lockstep_flight(args, (3.0, -2.0), hover_s=2.0, linger_s=1.5)
    phase_b, all_b, rc_b, _ = lockstep_flight(args, (3.0, -2.0), hover_s=2.0)
    phase_c, all_c, _, _ = lockstep_flight(args[:3] + ("8",) + args[4:], (3.0, -2.0), hover_s=2.0)
    assert rc_a == rc_b == 0
    n = len(all_b)
    assert n > 500 and all_a[:n] == all_b  # bit for bit
    assert all_c != all_a  # another seed, another gust and noise history
    # the peer went silent at the end (it stopped answering): the simulator ran on in real time
    assert "lockstep -> peer silent: real time" in err
    t_end = phase_a[-1].time_boot_ms
    t_last_answer = [m for m in phase_a if m.get_type() == "LOCAL_POSITION_NED"][-1].time_boot_ms
    assert 0.6 <= (t_end - t_last_answer) / 1000.0 <= 1.5


def test_lockstep_is_not_paced_to_real_time():
    """In lockstep the frames follow the peer's answers, not the clock: faster than real time
    whatever the machine's load (3.3x to 4.4x measured here on a busy machine, start-up included);
    bench/run.py measures the steady rate (sim_realtime_factor.lockstep)."""
    t0 = time.monotonic()
    phase, all_lpn, rc, _ = lockstep_flight(("--gps-delay", "1"), (0.0, 0.0), hover_s=5.0)
    wall = time.monotonic() - t0
    sim_s = (all_lpn[-1][0] - all_lpn[0][0]) / 1000.0
    assert rc == 0 and sim_s > 12.0
    assert sim_s / wall > 1.5


# --- two links, bad input, pty, exit -------------------------------------------------------------------


def test_a_ground_station_changes_the_mode_while_the_companion_streams_and_both_see_it():
    p_comp, p_gcs = free_port(), free_port()
    with SimProcess("--listen", f"udpout:127.0.0.1:{p_comp}", "--listen", f"udpout:127.0.0.1:{p_gcs}",
                    "--speed", "4", "--gps-delay", "1"):
        comp = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_comp}", source_system=1, source_component=191)
        comp.wait_heartbeat(timeout=20)
        gcs = mavlink_to(f"udpin:127.0.0.1:{p_gcs}")
        wait_for(comp, "GPS_RAW_INT", lambda m: m.fix_type >= 3, 10)
        comp.set_mode("GUIDED")
        ack_of(comp, M.MAV_CMD_DO_SET_MODE)
        comp.arducopter_arm()
        ack_of(comp, M.MAV_CMD_COMPONENT_ARM_DISARM)
        comp.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 5.0)
        ack_of(comp, M.MAV_CMD_NAV_TAKEOFF)
        wait_for(comp, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4900, 20)
        stop = threading.Event()
        q = list(quat_from_euler(0.0, math.radians(-4.0), 0.0))

        def stream() -> None:
            while not stop.is_set():
                comp.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, 0.5)
                time.sleep(0.02)

        th = threading.Thread(target=stream, daemon=True)
        th.start()
        try:
            time.sleep(1.0)
            gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER, 0, 0, 0, 0, 0)
            sent = time.monotonic()
            assert ack_of(gcs, M.MAV_CMD_DO_SET_MODE).result == 0
            hb_gcs = wait_for(gcs, "HEARTBEAT", lambda m: m.custom_mode == LOITER, 2)
            hb_comp = wait_for(comp, "HEARTBEAT", lambda m: m.custom_mode == LOITER, 2)
            assert time.monotonic() - sent < 1.0 / 4  # less than one (simulated) heartbeat period
            assert hb_gcs.base_mode & hb_comp.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            time.sleep(1.5)  # LOITER brakes and holds although the setpoints keep coming
            v = latest(gcs, "LOCAL_POSITION_NED")
            assert math.hypot(v.vx, v.vy) < 0.5
        finally:
            stop.set()
            th.join()


def test_bad_input_over_udp_is_counted_and_leaves_the_vehicle_alone():
    port = free_port()
    with SimProcess("--listen", f"udpin:127.0.0.1:{port}", "--speed", "4", "--gps-delay", "1") as sim:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        conn.wait_heartbeat(timeout=20)
        raw = conn.port
        addr = ("127.0.0.1", port)
        good = conn.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                            0, 0, 0, 0, 0, 0).pack(conn.mav)
        for data in (os.urandom(300).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00"), good[:7],
                     good[:-2] + b"\x00\x00", bytes([0xFD, 1, 0, 0, 0, 255, 190, 0xDE, 0xBC, 0x0A, 0x42, 0x12, 0x34])):
            raw.sendto(data, addr)
        conn.mav.command_long_send(1, 1, 42999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert ack_of(conn, 42999).result == M.MAV_RESULT_UNSUPPORTED
        conn.mav.set_attitude_target_send(0, 1, 1, 7, [float("nan"), 0, 0, 0], 0, 0, 0, 0.9)
        conn.mav.set_attitude_target_send(0, 1, 1, 7, [0.5, 0.5, 0.5, 0.9], 0, 0, 0, 0.9)
        conn.mav.set_attitude_target_send(0, 1, 1, 1, [1, 0, 0, 0], 1.0, 0, 0, 0.9)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, float("nan"), 0, 0, 0, 0, 0, 0)
        st = wait_for(conn, "SYS_STATUS", lambda m: m.errors_comm >= 3 and m.errors_count1 >= 3, 10)
        hb = wait_for(conn, "HEARTBEAT")
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert wait_for(conn, "GLOBAL_POSITION_INT").relative_alt == 0
        rc, err = sim.stop()
    assert rc == 0
    assert "'bad_crc': 1" in err and "'truncated': 1" in err and "'unknown_messages': 1" in err
    assert "'rejected_setpoints': 3" in err and "'unknown_commands': 1" in err
    assert st.errors_comm == 3  # SYS_STATUS shows them too: bad CRC + truncated + unknown


def test_pty_link_serves_a_serial_client_with_parameters_from_a_file(tmp_path):
    parm = tmp_path / "iris.parm"
    parm.write_text("# MAVProxy param file\nGUID_OPTIONS 8\nGUID_TIMEOUT 1.5\n")
    with SimProcess("--listen", "pty", "--speed", "2", "--params", str(parm), "--param", "ANGLE_MAX=2500") as sim:
        path = next(l for l in sim.stdout_lines if l.startswith("link 0:")).split()[-1]
        assert path.startswith("/dev/")
        conn = mavutil.mavlink_connection(path, baud=57600, source_system=255)
        conn.wait_heartbeat(timeout=10)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        assert ack_of(conn, M.MAV_CMD_REQUEST_MESSAGE).result == 0
        got = {}
        for name in ("GUID_OPTIONS", "GUID_TIMEOUT", "ANGLE_MAX"):
            conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            got[name] = wait_for(conn, "PARAM_VALUE", lambda m, n=name: m.param_id == n).param_value
        assert got == {"GUID_OPTIONS": 8.0, "GUID_TIMEOUT": 1.5, "ANGLE_MAX": 2500.0}
        conn.close()


@pytest.mark.parametrize("pacing", [(), ("--lockstep",)], ids=["speed", "lockstep-without-a-peer"])
def test_speed_n_runs_n_times_faster_and_the_status_line_says_so(pacing):
    """--speed 4: four times real time; with --lockstep, the frames without a lockstep peer (a
    ground station is none) go at that pace too."""
    port = free_port()
    with SimProcess("--listen", f"udpout:127.0.0.1:{port}", "--speed", "4", *pacing, "--status-interval", "0.5") as sim:
        conn = mavlink_to(f"udpin:127.0.0.1:{port}")
        conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_SYSTEM_TIME, 100000, 0, 0, 0, 0, 0)
        first, t0 = latest(conn, "SYSTEM_TIME"), time.monotonic()
        time.sleep(2.0)
        last, t1 = latest(conn, "SYSTEM_TIME"), time.monotonic()
        factor = (last.time_boot_ms - first.time_boot_ms) / 1000.0 / (t1 - t0)
        rc, err = sim.stop()
    assert factor == pytest.approx(4.0, rel=0.1)
    if pacing:
        return
    status = [l for l in err.splitlines() if "STABILIZE" in l and " alt " in l]
    assert status and "rx " in status[-1] and "bad " in status[-1] and "x  4.0" in status[-1]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_exits_cleanly_and_logs_the_counters(sig):
    port = free_port()
    with SimProcess("--listen", f"udpout:127.0.0.1:{port}") as sim:
        time.sleep(1.0)
        t0 = time.monotonic()
        rc, err = sim.stop(sig)
    assert rc == 0 and time.monotonic() - t0 < 3.0
    assert "link 0 udpout" in err and "'packets': 0" in err
    assert "Traceback" not in err


def test_help_defines_lockstep_and_the_console_script_exists():
    out = subprocess.run([PY, "-m", "sim", "--help"], cwd=REPO, capture_output=True, text=True, timeout=30).stdout
    assert "--lockstep" in out and "lockstep peer" in out and "grace" in out
    script = os.path.join(os.path.dirname(PY), "flowpilot-sim")
    assert os.path.exists(script)
    out2 = subprocess.run([script, "--help"], capture_output=True, text=True, timeout=30).stdout
    assert out2 == out.replace("__main__.py", "flowpilot-sim") or "flowpilot-sim" in out2
