"""The sans-I/O MAVLink endpoint with pymavlink clients wired to it in memory (no sockets):
streams and rates per link, parameters, commands, modes seen by every link, mission/fence
transfers, and bad input of every kind."""

from __future__ import annotations

import math
import struct

import pytest

from companion.core.frames import GeodeticPoint, geodetic_from_ned, quat_from_euler
from sim.autopilot.mavparams import ParamType, decode_value, encode_value, parse_param_file
from sim.autopilot.personality import PX4, px4_mode
from sim.mavlink import MavlinkVehicle, SimConfig
from sim_support import M, MemClient, run_frames

HOME = GeodeticPoint(19.5105, -99.1290, 2240.0)


def make(**kw) -> MavlinkVehicle:
    return MavlinkVehicle(SimConfig(gps_fix_delay_s=kw.pop("gps_fix_delay_s", 1.0), **kw))


def guided_hover(sim: MavlinkVehicle, c: MemClient, alt: float = 10.0) -> None:
    run_frames(sim, 1.2, c)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt).result == M.MAV_RESULT_ACCEPTED
    run_frames(sim, 14.0, c)
    c.inbox.clear()


def test_heartbeat_once_a_second_with_arducopter_fields():
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 3.0, c)
    hb = c.take("HEARTBEAT")
    assert len(hb) == 3
    h = hb[-1]
    assert (h.type, h.autopilot, h.custom_mode) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)
    assert h.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert h.get_srcSystem() == 1 and h.get_srcComponent() == 1


def test_message_intervals_are_exact_per_link_and_samples_share_their_timestamp():
    sim = make()
    a, b = MemClient(sim, "companion"), MemClient(sim, "gcs")
    run_frames(sim, 1.2, a, b)
    assert a.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 10000).result == 0
    assert a.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000).result == 0
    assert a.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20000).result == 0
    assert b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1).result == 0
    assert sim.frame_s == pytest.approx(0.01)  # a link wants more than 50 Hz
    a.inbox.clear()
    b.inbox.clear()
    run_frames(sim, 2.0, a, b)
    q = a.take("ATTITUDE_QUATERNION")
    lp = a.take("LOCAL_POSITION_NED")
    att = a.take("ATTITUDE")
    assert (len(q), len(lp), len(att)) == (200, 100, 100)
    assert {m.time_boot_ms for m in lp} == {m.time_boot_ms for m in att} <= {m.time_boot_ms for m in q}
    assert sorted({m2.time_boot_ms - m1.time_boot_ms for m1, m2 in zip(lp, lp[1:])}) == [20]
    assert b.take("ATTITUDE") == [] and len(b.take("LOCAL_POSITION_NED")) == 4  # SR1_POSITION 2 Hz
    ack = a.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert ack.result == 0 and a.take("MESSAGE_INTERVAL")[0].interval_us == 20000


def test_request_data_stream_sets_the_link_group_and_its_sr_parameter():
    sim = make()
    a, b = MemClient(sim), MemClient(sim)
    a.send(a.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 10, 1))
    assert sim.params["SR0_EXTRA1"] == 10 and sim.params["SR1_EXTRA1"] == 4
    run_frames(sim, 2.0, a, b)
    assert len(a.take("ATTITUDE")) == 20 and len(b.take("ATTITUDE")) == 8
    a.send(a.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0))
    a.inbox.clear()
    run_frames(sim, 2.0, a)
    assert [m.get_type() for m in a.inbox if m.get_type() != "STATUSTEXT"] == ["HEARTBEAT", "HEARTBEAT"]


def test_request_message_answers_once_and_refuses_what_it_cannot_send():
    sim = make(gps_fix_delay_s=3.0)
    c = MemClient(sim)
    ack = c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    v = c.take("AUTOPILOT_VERSION")
    assert ack.result == M.MAV_RESULT_ACCEPTED and len(v) == 1
    assert v[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert v[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == M.MAV_RESULT_FAILED  # no fix yet
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, 65000).result == M.MAV_RESULT_FAILED
    run_frames(sim, 3.1, c)
    c.inbox.clear()
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == 0
    h = c.take("HOME_POSITION")[0]
    assert (h.latitude, h.longitude, h.altitude) == (195105000, -991290000, 2240000)


def test_parameters_list_read_set_and_echo_to_every_link():
    sim = make()
    a, b = MemClient(sim), MemClient(sim)
    a.send(a.mav.param_request_list_encode(1, 1))
    run_frames(sim, 1.0, a, b)
    values = a.take("PARAM_VALUE")
    count = sim.params.count
    assert len(values) == count and {v.param_count for v in values} == {count}
    assert sorted(v.param_index for v in values) == list(range(count))
    names = {v.param_id: v for v in values}
    for name in ("GUID_OPTIONS", "GUID_TIMEOUT", "ANGLE_MAX", "MOT_THST_HOVER", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN",
                 "LAND_SPEED", "RTL_ALT", "SYSID_THISMAV", "FENCE_ENABLE", "FENCE_TYPE", "FENCE_RADIUS",
                 "FENCE_ALT_MAX", "FENCE_ACTION", "SR0_EXTRA1", "SR1_POSITION"):
        assert name in names, name
    assert names["GUID_OPTIONS"].param_value == 0 and names["GUID_OPTIONS"].param_type == M.MAV_PARAM_TYPE_INT32
    assert names["MOT_THST_HOVER"].param_value == pytest.approx(0.52, abs=0.01)
    assert not b.take("PARAM_VALUE")  # the list went to the link that asked
    a.send(a.mav.param_set_encode(1, 1, b"GUID_OPTIONS", 8.0, M.MAV_PARAM_TYPE_INT32))
    for client in (a, b):
        echo = client.take("PARAM_VALUE")
        assert [(e.param_id, e.param_value) for e in echo] == [("GUID_OPTIONS", 8.0)]
    assert sim.vehicle.settings.thrust_is_thrust
    a.send(a.mav.param_request_read_encode(1, 1, b"", sim.params.index_of("ANGLE_MAX")))
    assert a.take("PARAM_VALUE")[0].param_value == 3000
    a.send(a.mav.param_request_read_encode(1, 1, b"WPNAV_SPEED_UP", -1))
    assert a.take("PARAM_VALUE")[0].param_value == 250
    a.send(a.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    a.send(a.mav.param_set_encode(1, 1, b"ANGLE_MAX", float("nan"), M.MAV_PARAM_TYPE_INT16))
    assert sim.links[a.link].counters.bad_params == 2 and sim.params["ANGLE_MAX"] == 3000


def test_parameter_file_format_and_encodings(tmp_path):
    f = tmp_path / "vehicle.parm"
    f.write_text("# comment\nGUID_OPTIONS 8\nGUID_TIMEOUT,1.5\n\nWHATEVER_PARAM\t3\n")
    sim = make(params_file=str(f))
    assert sim.params["GUID_OPTIONS"] == 8 and sim.vehicle.settings.guided_timeout_s == 1.5
    assert sim.params["WHATEVER_PARAM"] == 3  # kept, listed, no effect
    with pytest.raises(ValueError, match=r"x\.parm:2: expected 'NAME VALUE'"):
        parse_param_file("A 1\nB\n", "x.parm")
    with pytest.raises(ValueError, match=r"x\.parm:1: A: value 'one'"):
        parse_param_file("A one\n", "x.parm")
    # PX4 sends integers bytewise, ArduPilot as the number
    wire = encode_value(5.0, ParamType.INT32, "bytewise")
    assert struct.pack("<f", wire) == struct.pack("<i", 5)
    assert decode_value(wire, ParamType.INT32, "bytewise") == 5.0
    assert encode_value(5.0, ParamType.INT32, "cast") == 5.0


def test_arming_refused_before_the_gps_fix_with_a_prearm_text():
    sim = make(gps_fix_delay_s=3.0)
    c = MemClient(sim)
    run_frames(sim, 0.5, c)
    c.texts()
    ack = c.command(M.MAV_CMD_DO_SET_MODE, 1, 4)
    assert ack.result == M.MAV_RESULT_FAILED
    assert c.texts() == ["Mode change to GUIDED failed: requires position"]
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 9).result == 0  # LAND
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_FAILED
    assert c.texts() == ["PreArm: Mode not armable"]
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 5).result == M.MAV_RESULT_FAILED  # LOITER needs position
    run_frames(sim, 3.0, c)
    assert "EKF3 IMU0 is using GPS" in c.texts()
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == 0
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert c.take("HEARTBEAT")[-1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 3).result == M.MAV_RESULT_FAILED  # AUTO: not flown here
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 99).result == M.MAV_RESULT_FAILED  # no such mode


def test_a_mode_change_on_one_link_reaches_every_link_at_once():
    sim = make()
    gcs, companion = MemClient(sim, "gcs"), MemClient(sim, "companion", sysid=1, compid=191)
    guided_hover(sim, gcs)
    q = quat_from_euler(0.0, math.radians(2.0), 0.0)
    companion.send(companion.mav.set_attitude_target_encode(0, 1, 1, 7, list(q), 0, 0, 0, 0.5))
    gcs.inbox.clear()
    companion.inbox.clear()
    gcs.send(gcs.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5))  # LOITER by SET_MODE
    ack = gcs.take("COMMAND_ACK")
    assert [(a.command, a.result) for a in ack] == [(M.MAVLINK_MSG_ID_SET_MODE, 0)]  # as ArduPilot
    for client in (gcs, companion):  # before any further frame
        assert [h.custom_mode for h in client.take("HEARTBEAT")] == [5]
    assert sim.lockstep_peer == companion.link  # the link that sent setpoints
    companion.send(companion.mav.set_attitude_target_encode(0, 1, 1, 7, list(q), 0, 0, 0, 0.5))
    assert sim.links[companion.link].counters.ignored_setpoints == 1  # LOITER ignores them


def test_takeoff_hold_and_land_reported_in_telemetry():
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 1.2, c)
    c.command(M.MAV_CMD_DO_SET_MODE, 1, 4)
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10).result == 0
    c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 100000)
    run_frames(sim, 2.0, c)
    assert c.take("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_TAKEOFF
    run_frames(sim, 13.0, c)
    lp = c.take("LOCAL_POSITION_NED")[-1]
    gp = c.take("GLOBAL_POSITION_INT")[-1]
    assert lp.z == pytest.approx(-10.0, abs=0.1) and abs(lp.x) < 0.05 and abs(lp.y) < 0.05
    assert gp.relative_alt == pytest.approx(10000, abs=100) and gp.alt == pytest.approx(2250000, abs=100)
    assert c.take("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert c.take("HEARTBEAT")[-1].system_status == M.MAV_STATE_ACTIVE
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_FAILED  # not while flying
    assert c.command(M.MAV_CMD_NAV_LAND).result == 0
    run_frames(sim, 30.0, c)
    hb = c.take("HEARTBEAT")[-1]
    assert hb.custom_mode == 9 and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.take("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_unknown_commands_are_unsupported_and_counted():
    sim = make()
    c = MemClient(sim)
    for cmd in (31000, M.MAV_CMD_DO_DIGICAM_CONTROL):
        assert c.command(cmd, 1, 2, 3).result == M.MAV_RESULT_UNSUPPORTED
    assert sim.links[c.link].counters.unknown_commands == 2


def _frame(c: MemClient, msg) -> bytes:
    return msg.pack(c.mav)


def test_bad_input_of_every_kind_is_counted_and_never_moves_the_vehicle():
    sim = make()
    c = MemClient(sim)
    guided_hover(sim, c)
    level = list(quat_from_euler(0.0, 0.0, 0.0))
    c.send(c.mav.set_attitude_target_encode(0, 1, 1, 7, level, 0, 0, 0, 0.5))
    run_frames(sim, 1.0, c)
    p0 = sim.vehicle.plant.pos_ned_m.copy()
    counters = sim.links[c.link].counters
    good = _frame(c, c.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    tilt = list(quat_from_euler(math.radians(25.0), 0.0, 0.0))
    inputs = [
        bytes(range(40)) * 3,  # junk without a start byte... and with one (0xFD/0xFE are not in 0..39)
        b"\xfd\x09\x00\x00\x00\xff\x00\x00\x00",  # a header only: truncated datagram
        good[:-1] + bytes([good[-1] ^ 0x55]),  # wrong CRC
        good[:10] + good,  # truncated packet followed by a good one in the same datagram
        # an unknown message id (valid framing; pymavlink does not know id 0xABCDE)
        bytes([0xFD, 1, 0, 0, 0, 255, 190, 0xDE, 0xBC, 0x0A, 0x42, 0x12, 0x34]),
    ]
    for data in inputs:
        c.send_raw(data)
    bad_sp = [
        c.mav.set_attitude_target_encode(0, 1, 1, 7, [float("nan"), 0, 0, 0], 0, 0, 0, 0.5),
        c.mav.set_attitude_target_encode(0, 1, 1, 7, [x * 1.3 for x in tilt], 0, 0, 0, 0.5),  # |q| = 1.3
        c.mav.set_attitude_target_encode(0, 1, 1, 3, tilt, 0, 0, 0.5, 0.5),  # rates partly ignored
        c.mav.set_attitude_target_encode(0, 1, 1, 7 | 64, tilt, 0, 0, 0, 0.5),  # throttle ignored
        c.mav.set_attitude_target_encode(0, 1, 1, 7, tilt, 0, 0, 0, float("inf")),
        c.mav.set_attitude_target_encode(0, 1, 1, 128, level, float("nan"), 0, 0, 0.5),
        c.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                    float("nan"), 0, -10, 0, 0, 0, 0, 0, 0, 0, 0),
        c.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_MISSION, 0b110111111000,
                                                    50, 0, -10, 0, 0, 0, 0, 0, 0, 0, 0),
    ]
    for m in bad_sp:
        c.send(m)
    c.send(c.mav.set_attitude_target_encode(0, 7, 1, 7, tilt, 0, 0, 0, 0.5))  # for system 7
    assert counters.junk_bytes >= 120
    assert counters.truncated == 1
    assert counters.bad_crc >= 2
    assert counters.unknown_messages == 1
    assert counters.rejected_setpoints == len(bad_sp)
    assert counters.wrong_target == 1
    assert len(c.take("AUTOPILOT_VERSION")) == 1  # the good packet behind the truncated one was read
    run_frames(sim, 2.0, c)
    s = sim.vehicle.plant
    assert abs(s.pos_ned_m - p0).max() < 0.05 and sim.vehicle.mode.name == "GUIDED"
    sys_status = c.take("SYS_STATUS")[-1]
    assert sys_status.errors_comm == counters.bad_packets and sys_status.drop_rate_comm > 0
    assert "bad" in sim.status_line()


def test_fence_upload_download_and_refusals_like_qgroundcontrol_sends_them():
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 1.2, c)

    def item(seq, cmd, lat, lon, p1):
        return c.mav.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_GLOBAL, cmd, 0, 1, p1, 0, 0, 0,
                                             int(lat * 1e7), int(lon * 1e7), 0, M.MAV_MISSION_TYPE_FENCE)

    north = geodetic_from_ned((40.0, 0.0, 0.0), HOME)
    items = [
        item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, HOME.lat_deg, HOME.lon_deg, 100.0),
        item(1, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, north.lat_deg, north.lon_deg, 10.0),
    ] + [item(2 + k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, HOME.lat_deg + dlat, HOME.lon_deg + dlon, 3.0)
         for k, (dlat, dlon) in enumerate([(-0.0003, -0.0003), (-0.0003, -0.0001), (-0.0001, -0.0002)])]
    c.send(c.mav.mission_count_encode(1, 1, len(items), M.MAV_MISSION_TYPE_FENCE))
    for it in items:
        req = c.take("MISSION_REQUEST")  # ArduPilot asks with MISSION_REQUEST
        assert [r.seq for r in req] == [it.seq]
        c.send(it)
    ack = c.take("MISSION_ACK")
    assert [(a.type, a.mission_type) for a in ack] == [(M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_FENCE)]
    zones = sim.vehicle.fence_zones
    assert len(zones.circles) == 2 and len(zones.polygons) == 1
    assert zones.circles[1].center_n_m == pytest.approx(40.0, abs=0.01) and not zones.circles[1].inclusion
    # download
    c.send(c.mav.mission_request_list_encode(1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert c.take("MISSION_COUNT")[0].count == len(items)
    for k in range(len(items)):
        c.send(c.mav.mission_request_int_encode(1, 1, k, M.MAV_MISSION_TYPE_FENCE))
        got = c.take("MISSION_ITEM_INT")[0]
        assert (got.command, got.x, got.y, got.param1) == (items[k].command, items[k].x, items[k].y, items[k].param1)
    c.send(c.mav.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_FENCE))
    # refusals: a zero radius, an item out of sequence, an item with no upload going on
    c.send(c.mav.mission_count_encode(1, 1, 2, M.MAV_MISSION_TYPE_FENCE))
    c.send(item(1, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, HOME.lat_deg, HOME.lon_deg, 10.0))
    assert c.take("MISSION_ACK")[0].type == M.MAV_MISSION_INVALID_SEQUENCE
    c.send(item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, HOME.lat_deg, HOME.lon_deg, 0.0))
    assert c.take("MISSION_ACK")[0].type == M.MAV_MISSION_INVALID_PARAM1
    c.send(item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, HOME.lat_deg, HOME.lon_deg, 10.0))
    assert c.take("MISSION_ACK")[0].type == M.MAV_MISSION_ERROR
    assert sim.links[c.link].counters.protocol_errors == 2
    assert len(sim.vehicle.fence_zones.circles) == 2  # the failed upload changed nothing


def test_fence_breach_is_reported_in_fence_status_sys_status_and_text():
    sim = make(param_overrides=(("FENCE_ENABLE", 1), ("FENCE_TYPE", 2), ("FENCE_RADIUS", 12), ("FENCE_ACTION", 2)))
    c = MemClient(sim)
    guided_hover(sim, c, 6.0)
    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTENDED_STATUS, 5, 1))
    for _ in range(60):
        c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111000111,
                                                          0, 0, 0, 0, 4.0, 0, 0, 0, 0, 0, 0))
        run_frames(sim, 0.1, c)
    fs = c.take("FENCE_STATUS")
    assert fs[0].breach_status == 0 and fs[-1].breach_status == 1 and fs[-1].breach_type == M.FENCE_BREACH_BOUNDARY
    assert any(t.startswith("Fence Breached") for t in c.texts())
    st = c.take("SYS_STATUS")[-1]
    assert st.onboard_control_sensors_enabled & M.MAV_SYS_STATUS_GEOFENCE
    assert not st.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert c.take("HEARTBEAT")[-1].custom_mode == 9  # FENCE_ACTION 2: LAND


def test_px4_face_heartbeat_modes_offboard_and_bytewise_params():
    sim = MavlinkVehicle(SimConfig(personality=PX4, gps_fix_delay_s=1.0))
    c = MemClient(sim)
    run_frames(sim, 1.2, c)
    hb = c.take("HEARTBEAT")[-1]
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.custom_mode == px4_mode(4, 3)  # AUTO.LOITER
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, float("nan")).result == 0  # PX4 style NaN params
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7).result == 0  # MIS_TAKEOFF_ALT
    run_frames(sim, 6.0, c)
    assert -sim.vehicle.plant.pos_ned_m[2] == pytest.approx(2.5, abs=0.3)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == M.MAV_RESULT_DENIED  # no setpoint stream
    level = list(quat_from_euler(0.0, 0.0, 0.0))
    for _ in range(3):
        c.send(c.mav.set_attitude_target_encode(0, 1, 1, 7, level, 0, 0, 0, 0.5))
        run_frames(sim, 0.1, c)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == 0
    assert c.take("HEARTBEAT")[-1].custom_mode == px4_mode(6)
    run_frames(sim, 1.5, c)  # the stream stopped: COM_OF_LOSS_T 1 s
    assert c.take("HEARTBEAT")[-1].custom_mode == px4_mode(3)  # POSCTL
    c.send(c.mav.param_request_read_encode(1, 1, b"COM_OBL_RC_ACT", -1))
    pv = c.take("PARAM_VALUE")[0]
    assert pv.param_type == M.MAV_PARAM_TYPE_INT32 and struct.pack("<f", pv.param_value) == struct.pack("<i", 0)


def test_timesync_is_answered_in_simulated_nanoseconds():
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 0.5, c)
    c.send(c.mav.timesync_encode(0, 123456789))
    ts = c.take("TIMESYNC")[0]
    assert ts.ts1 == 123456789 and ts.tc1 == sim.vehicle.time_usec * 1000


def test_fast_packed_messages_match_pymavlink_and_sequence_numbers_count():
    from sim.mavlink.packing import _ATTITUDE, _ATTITUDE_QUATERNION, _LOCAL_POSITION_NED, pack_v2

    ref = M.MAVLink(None, srcSystem=1, srcComponent=1)
    mine = M.MAVLink(None, srcSystem=1, srcComponent=1)
    cases = [
        (ref.attitude_encode(7, 0.1, -0.2, 3.0, 0.0, 0.0, 0.0), M.MAVLINK_MSG_ID_ATTITUDE,
         M.MAVLink_attitude_message.crc_extra, _ATTITUDE.pack(7, 0.1, -0.2, 3.0, 0.0, 0.0, 0.0)),
        (ref.local_position_ned_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
         M.MAVLink_local_position_ned_message.crc_extra, _LOCAL_POSITION_NED.pack(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        (ref.attitude_quaternion_encode(9, 1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0), M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
         M.MAVLink_attitude_quaternion_message.crc_extra, _ATTITUDE_QUATERNION.pack(9, 1.0, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0)),
    ]
    for msg, mid, extra, payload in cases:
        ref.seq = mine.seq = 42
        assert msg.pack(ref) == pack_v2(mine, mid, extra, payload)
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 2.0, c)
    seqs = [m.get_seq() for m in c.inbox]
    assert len(seqs) > 20 and all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))  # no gaps, no repeats


def test_a_mavlink1_client_is_understood():
    from pymavlink.dialects.v10 import ardupilotmega as mavlink1

    sim = make()
    c = MemClient(sim)
    v1 = mavlink1.MAVLink(None, srcSystem=255, srcComponent=190)
    c.send_raw(v1.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0).pack(v1))
    assert [a.result for a in c.take("COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    assert len(c.take("AUTOPILOT_VERSION")) == 1


# --- values a fuzzer sent (tests/test_fuzz_sim.py): refused, never a handler's exception ----------------


def test_stream_requests_with_impossible_numbers_are_refused_and_change_nothing():
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 1.2, c)
    counters = sim.links[c.link].counters
    before = (sim.params["SR0_EXTRA1"], dict(sim.links[c.link].intervals_us))
    # a rate the SRn parameters (INT16) cannot hold: refused before the schedule changes
    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 65535, 1))
    assert (sim.params["SR0_EXTRA1"], dict(sim.links[c.link].intervals_us)) == before
    assert counters.bad_params == 1
    inf, nan = float("inf"), float("nan")
    for command, params in [
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (inf, 20000)),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (nan, 20000)),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, 3e38)),  # MESSAGE_INTERVAL is int32 us
        (M.MAV_CMD_GET_MESSAGE_INTERVAL, (-inf,)),
        (M.MAV_CMD_GET_MESSAGE_INTERVAL, (70000,)),  # MESSAGE_INTERVAL's message_id is 16 bits
        (M.MAV_CMD_REQUEST_MESSAGE, (nan,)),
        (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_PARAM_VALUE, inf)),
    ]:
        assert c.command(command, *params).result == M.MAV_RESULT_FAILED, (command, params)
    assert dict(sim.links[c.link].intervals_us) == before[1]
    assert counters.handler_errors == 0


def test_a_home_too_high_for_home_position_is_refused():
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 1.2, c)
    for alt in (3e38, -3e6):  # HOME_POSITION carries millimetres in an int32: +-2147 km
        c.inbox.clear()
        sim.receive(c.link, c.mav.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0,
                                                     int(HOME.lat_deg * 1e7), int(HOME.lon_deg * 1e7), alt).pack(c.mav))
        assert [a.result for a in c.take("COMMAND_ACK")] == [M.MAV_RESULT_FAILED]
    assert sim.vehicle.home == HOME
    assert sim.links[c.link].counters.handler_errors == 0
    run_frames(sim, 1.0, c)
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED


def test_a_mission_item_with_a_non_finite_position_is_refused():
    sim = make()
    c = MemClient(sim)
    run_frames(sim, 1.2, c)
    for x, y, result in [(float("nan"), HOME.lon_deg, M.MAV_MISSION_INVALID_PARAM5_X),
                         (HOME.lat_deg, float("inf"), M.MAV_MISSION_INVALID_PARAM6_Y)]:
        c.send(c.mav.mission_count_encode(1, 1, 1, M.MAV_MISSION_TYPE_FENCE))
        c.take("MISSION_REQUEST")
        c.send(c.mav.mission_item_encode(1, 1, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 1,
                                         100.0, 0, 0, 0, x, y, 0, M.MAV_MISSION_TYPE_FENCE))
        assert [a.type for a in c.take("MISSION_ACK")] == [result]
    assert sim.vehicle.fence_zones.circles == () and sim.links[c.link].counters.handler_errors == 0
