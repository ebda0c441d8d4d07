"""The companion's sans-I/O MAVLink session, its connection URLs, phase table and failsafes.

A second pymavlink MAVLink object plays the vehicle (and a ground station) in memory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink  # ardupilotmega + CURRENT_MODE

from companion.mavlink.link import Endpoint, LinkError, parse_url
from companion.mavlink.session import CommandAck, Heartbeat, MavlinkSession, PrearmStatus, Sample, VehicleStatus
from companion.app.phases import PHASES, Ev, Failsafe, IllegalTransition, Phase, check_position


def peer(system: int = 1, component: int = 1) -> mavlink.MAVLink:
    m = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return m


def packed(m: mavlink.MAVLink, msg) -> bytes:
    data = bytes(msg.pack(m))
    m.seq = (m.seq + 1) % 256
    return data


def heartbeat(m, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mav_type=mavlink.MAV_TYPE_QUADROTOR, custom_mode=4, armed=True):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return packed(m, m.heartbeat_encode(mav_type, autopilot, base, custom_mode, mavlink.MAV_STATE_ACTIVE))


def position(m, t_ms, x=1.0, y=2.0, z=-10.0, vx=0.5, vy=0.0, vz=0.0):
    return packed(m, m.local_position_ned_encode(t_ms, x, y, z, vx, vy, vz))


def attitude(m, t_ms, q=(1.0, 0.0, 0.0, 0.0), rates=(0.01, 0.02, 0.03)):
    return packed(m, m.attitude_quaternion_encode(t_ms, *q, *rates))


# --- URLs -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "url, expected",
    [
        ("udpin:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14551", Endpoint("udpin", "127.0.0.1", 14551)),
        ("udpout:192.168.1.5:14550", Endpoint("udpout", "192.168.1.5", 14550)),
        ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5762", Endpoint("tcpin", "0.0.0.0", 5762)),
        ("/dev/ttyAMA0,921600", Endpoint("serial", device="/dev/ttyAMA0", baud=921600)),
        ("/dev/ttyUSB0", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
        ("serial:/dev/ttyS1:115200", Endpoint("serial", device="/dev/ttyS1", baud=115200)),
    ],
)
def test_connection_urls_as_mavproxy_users_write_them(url, expected):
    assert parse_url(url) == expected


@pytest.mark.parametrize("url", ["udpin:14550", "tcp:localhost", "udpin:0.0.0.0:99999", "http://x:80", "14550"])
def test_bad_connection_urls_say_what_is_allowed(url):
    with pytest.raises(LinkError) as e:
        parse_url(url)
    assert url in str(e.value)
    assert "udpin:HOST:PORT" in str(e.value) or "HOST:PORT" in str(e.value)


# --- the session ----------------------------------------------------------------------------------


def test_autopilot_found_by_heartbeat_ignoring_ground_stations_and_other_systems():
    s = MavlinkSession()
    gcs = peer(255, 190)
    assert s.receive(heartbeat(gcs, mavlink.MAV_AUTOPILOT_INVALID, mavlink.MAV_TYPE_GCS)) == []
    vehicle = peer(7, 1)
    events = s.receive(heartbeat(vehicle))
    assert s.target_system == 7 and s.firmware == "ardupilot"
    assert events == [Heartbeat("ardupilot", "GUIDED", True, mavlink.MAV_STATE_ACTIVE, 4, events[0].base_mode)]
    other = peer(8, 1)
    assert s.receive(heartbeat(other, custom_mode=5)) == []
    camera = peer(7, 100)
    assert s.receive(position(camera, 10)) == []
    assert s.counters.ignored == 3
    # the companion takes the vehicle's system id, as a companion on the same vehicle does
    hb = mavlink.MAVLink(None).parse_buffer(s.encode_heartbeat())[0]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (7, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER


def test_px4_modes_are_named():
    s = MavlinkSession()
    v = peer()
    offboard = (6 << 16)
    hb = s.receive(heartbeat(v, mavlink.MAV_AUTOPILOT_PX4, custom_mode=offboard))[0]
    assert s.firmware == "px4" and hb.mode == "OFFBOARD"


def test_one_sample_per_instant_from_position_and_attitude():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    assert s.receive(position(v, 1000)) == []
    events = s.receive(attitude(v, 1000))
    assert len(events) == 1 and isinstance(events[0], Sample)
    sample = events[0]
    np.testing.assert_allclose(sample.pos_ned_m, [1, 2, -10])
    np.testing.assert_allclose(sample.vel_ned_m_s, [0.5, 0, 0])
    np.testing.assert_allclose(sample.rate_frd_rad_s, [0.01, 0.02, 0.03], rtol=1e-6)
    # the same instant again (a duplicate) is not a new sample; the next instant is
    assert s.receive(position(v, 1000)) == []
    assert s.receive(attitude(v, 1020)) == []  # attitude first this time
    assert len(s.receive(position(v, 1020))) == 1
    # messages 100 ms apart do not pair (a gap in the attitude stream)
    assert s.receive(position(v, 1200)) == []
    assert s.receive(attitude(v, 1100)) == []
    assert s.receive(attitude(v, 1300)) == []
    # half a period apart they do: one stream 10 ms behind the other is the same instant
    assert [(e.time_boot_ms, e.attitude_time_boot_ms) for e in s.receive(position(v, 1310))] == [(1310, 1300)]
    assert s.counters.samples == 3


def test_bad_packets_are_dropped_and_counted():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    good = position(v, 100)
    corrupt = bytearray(position(v, 120))
    corrupt[12] ^= 0xFF  # payload byte: the CRC no longer matches
    s.receive(bytes(corrupt))
    s.receive(b"\x00\x01garbage\xfd\x09")
    s.receive(good[:7])  # truncated
    s.receive(good[7:])
    assert s.counters.bad_packets >= 2
    # the parser resynchronises: good packets after the damage are read
    events = s.receive(position(v, 140) + attitude(v, 140))
    assert [e.time_boot_ms for e in events if isinstance(e, Sample)] == [140]


def test_a_datagram_with_a_damaged_length_costs_only_itself():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    damaged = bytearray(position(v, 100))
    damaged[1] |= 0x40  # the length byte now claims 64 more bytes than the datagram holds
    assert s.receive(bytes(damaged), datagram=True) == []
    assert s.counters.bad_packets == 1
    events = s.receive(position(v, 120), datagram=True) + s.receive(attitude(v, 120), datagram=True)
    assert [e.time_boot_ms for e in events if isinstance(e, Sample)] == [120]  # the next datagrams are read whole


def test_non_unit_or_non_finite_telemetry_is_not_a_sample():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    s.receive(position(v, 100))
    assert s.receive(attitude(v, 100, q=(0.5, 0.0, 0.0, 0.0))) == []
    assert s.receive(position(v, 120, x=float("nan"))) == []
    assert s.counters.bad_packets == 2


def test_a_non_finite_home_or_parameter_is_dropped_and_counted():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    nan = float("nan")
    bad = [
        v.home_position_encode(195105000, -991290000, 2240000, nan, 0.0, 0.0, [1, 0, 0, 0], 0, 0, 0),
        v.home_position_encode(-2147483648, 0, 0, 0.0, 0.0, 0.0, [1, 0, 0, 0], 0, 0, 0),  # latitude -214 deg
        v.param_value_encode(b"WPNAV_SPEED_UP", nan, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0),
    ]
    for msg in bad:
        assert s.receive(packed(v, msg)) == []
    assert s.counters.bad_packets == len(bad)
    home = s.receive(packed(v, v.home_position_encode(195105000, -991290000, 2240000, 1.0, 2.0, -0.5, [1, 0, 0, 0],
                                                      0, 0, 0)))
    assert len(home) == 1 and list(home[0].pos_ned_m) == [1.0, 2.0, -0.5]


def test_setpoint_and_commands_encode_what_the_autopilot_reads():
    s = MavlinkSession()
    v = peer(3, 1)
    s.receive(heartbeat(v))
    decoder = mavlink.MAVLink(None)
    sp = decoder.parse_buffer(s.encode_attitude_target(1234, (0.9, 0.1, 0.2, 0.3), (0.1, -0.2, 0.3), 0.55))[0]
    assert sp.get_type() == "SET_ATTITUDE_TARGET"
    assert (sp.target_system, sp.target_component, sp.type_mask) == (3, 1, 0)  # ArduCopter: rates as feed-forward
    assert sp.time_boot_ms == 1234 and sp.thrust == pytest.approx(0.55)
    assert sp.body_pitch_rate == pytest.approx(-0.2)
    mode = decoder.parse_buffer(s.encode_set_mode("LOITER"))[0]
    assert mode.command == mavlink.MAV_CMD_DO_SET_MODE and mode.param2 == 5
    interval = decoder.parse_buffer(s.encode_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0))[0]
    assert interval.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    assert (interval.param1, interval.param2) == (32, pytest.approx(20000.0))
    ack = s.receive(packed(v, v.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED)))[0]
    assert ack == CommandAck(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED) and ack.accepted


# --- phases and failsafes -------------------------------------------------------------------------


def test_phase_table_flies_a_mission_and_refuses_illegal_moves():
    phase = Phase.CONNECTING
    for ev in (Ev.CONNECTED, Ev.PREFLIGHT_OK, Ev.PILOT_ENGAGED, Ev.MODE_LOST, Ev.HANDED_BACK, Ev.END_REACHED, Ev.END_DONE):
        phase = PHASES.next(phase, ev)
    assert phase is Phase.DONE
    with pytest.raises(IllegalTransition) as e:
        PHASES.next(Phase.WAITING, Ev.END_REACHED)
    assert "WAITING" in str(e.value) and "END_REACHED" in str(e.value)
    # a stood-down companion never engages by itself: only the pilot's hand-back does
    assert not PHASES.allows(Phase.STOOD_DOWN, Ev.PILOT_ENGAGED)
    assert not PHASES.allows(Phase.STOOD_DOWN, Ev.AUTO_TAKEOFF)


def test_failsafe_predicates():
    ok = dict(fence_radius_m=100, fence_alt_max_m=50, speed_max_m_s=3, clearances_m=[("A", 1.0)], min_clearance_m=0.2)
    assert check_position((10, 10, 10), 2.0, **ok) is None
    assert "fence" in check_position((90, 50, 10), 2.0, **ok).reason
    assert "ceiling" in check_position((0, 0, 51), 2.0, **ok).reason
    assert "speed" in check_position((0, 0, 10), 3.5, **ok).reason
    near = check_position((0, 0, 10), 2.0, **{**ok, "clearances_m": [("A", 0.1)]})
    assert "obstacle 'A'" in near.reason and near.hand_to == "hold"
    lost = check_position((math.nan, 0, 10), 2.0, **ok)
    assert lost == Failsafe("position estimate is not finite", hand_to="land")


# --- pairing the two streams whatever their offset ------------------------------------------------


def _pairing_flight(offset_ms: int, seed: int, n: int = 250, jitter_ms: int = 2, reorder: float = 0.1):
    """n periods of 50 Hz telemetry: positions at 20 k ms (+ jitter), attitudes `offset_ms` later
    (+ jitter), each message's arrival a little after its stamp, some neighbours swapped on the way;
    returns (positions sent, samples the session made of them)."""
    rng = np.random.default_rng(seed)
    v = peer()
    s = MavlinkSession()
    s.receive(heartbeat(v))
    wire = []  # (arrival ms, stamp ms, packet)
    positions = []
    for k in range(n):
        t_pos = 1000 + 20 * k + int(rng.integers(-jitter_ms, jitter_ms + 1))
        t_att = 1000 + 20 * k + offset_ms + int(rng.integers(-jitter_ms, jitter_ms + 1))
        positions.append(t_pos)
        # the position carries its own stamp in x, the attitude its stamp in the yaw rate
        wire.append((t_pos + rng.uniform(0.1, 1.0), position(v, t_pos, x=t_pos / 1000.0)))
        wire.append((t_att + rng.uniform(0.1, 1.0), attitude(v, t_att, rates=(0.0, 0.0, t_att / 1e4))))
    wire.sort(key=lambda w: w[0])
    swaps = 0
    for i in range(len(wire) - 1):  # reordering: a neighbour overtakes
        if rng.random() < reorder:
            wire[i], wire[i + 1] = wire[i + 1], wire[i]
            swaps += 1
    samples = [e for _, packet in wire for e in s.receive(packet) if isinstance(e, Sample)]
    return positions, samples, s, swaps


@pytest.mark.parametrize("offset_ms", range(0, 20))
def test_one_sample_per_position_whatever_the_offset_between_the_streams(offset_ms):
    positions, samples, s, swaps = _pairing_flight(offset_ms, seed=offset_ms)
    times = [x.time_boot_ms for x in samples]
    # never an instant twice, never backwards in time
    assert all(b > a for a, b in zip(times, times[1:]))
    # the control rate is the telemetry rate: one sample per position message, except that a
    # message overtaken on the way can cost one (a position arriving after a newer one is too late)
    assert len(positions) - swaps <= len(samples) <= len(positions)
    gaps = []
    for x in samples:
        # each sample carries its own position and an attitude near it: never more than 0.75 of a
        # period away (the nearest one, unless the nearest arrived too late to wait for)
        assert x.pos_ned_m[0] == pytest.approx(x.time_boot_ms / 1000.0)
        assert x.rate_frd_rad_s[2] == pytest.approx(x.attitude_time_boot_ms / 1e4, abs=1e-6)
        gaps.append(abs(x.attitude_time_boot_ms - x.time_boot_ms))
    assert max(gaps) <= 15 and np.median(gaps) <= 10 + 2
    assert s.counters.samples == len(samples)


@pytest.mark.parametrize("offset_ms", [0, 3, 8, 10, 12, 17, 19])
def test_in_order_streams_lose_no_sample_at_any_offset(offset_ms):
    positions, samples, _, _ = _pairing_flight(offset_ms, seed=100 + offset_ms, reorder=0.0, jitter_ms=1)
    # 50 Hz in, 50 Hz out (the first position may come before any attitude near it)
    times = [x.time_boot_ms for x in samples]
    assert len(times) >= len(positions) - 1 and times == positions[-len(times):]
    assert max(abs(x.attitude_time_boot_ms - x.time_boot_ms) for x in samples) <= 10 + 2  # half a period + jitter


def test_no_pairing_across_a_gap_in_the_attitude_stream():
    v = peer()
    s = MavlinkSession()
    s.receive(heartbeat(v))
    got = []
    for k in range(10):
        got += s.receive(attitude(v, 1000 + 20 * k) + position(v, 1000 + 20 * k))
    assert len(got) == 10
    # the attitudes stop: positions go on, and no sample is made of an old attitude
    for k in range(10, 20):
        got += s.receive(position(v, 1000 + 20 * k))
    assert len(got) == 10
    # they come back: samples again, each of its own instant
    got += s.receive(attitude(v, 1400) + position(v, 1400))
    assert [(x.time_boot_ms, x.attitude_time_boot_ms) for x in got[10:]] == [(1400, 1400)]


# --- take-off, setpoint type_mask and mode signals per firmware -------------------------------------


def test_takeoff_climbs_from_here_on_px4_and_arducopter():
    for firmware, autopilot in (("px4", mavlink.MAV_AUTOPILOT_PX4), ("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)):
        s = MavlinkSession()
        s.receive(heartbeat(peer(), autopilot))
        cmd = mavlink.MAVLink(None).parse_buffer(s.encode_takeoff(594.0))[0]
        assert cmd.command == mavlink.MAV_CMD_NAV_TAKEOFF and cmd.param7 == pytest.approx(594.0)
        if firmware == "px4":  # NaN latitude/longitude: "here" (0, 0 is the point 0 N 0 E)
            assert math.isnan(cmd.param5) and math.isnan(cmd.param6) and math.isnan(cmd.param4)
        else:  # ArduCopter reads only the altitude; 0 survives its COMMAND_INT conversion
            assert (cmd.param3, cmd.param4, cmd.param5, cmd.param6) == (0, 0, 0, 0)


def test_attitude_setpoint_type_mask_per_firmware():
    decoder = mavlink.MAVLink(None)
    rates = (0.1, -0.2, 0.3)
    px4 = MavlinkSession()
    px4.receive(heartbeat(peer(), mavlink.MAV_AUTOPILOT_PX4))
    sp = decoder.parse_buffer(px4.encode_attitude_target(10, (1, 0, 0, 0), rates, 0.5))[0]
    # PX4 would publish roll and pitch rates as rate setpoints, replacing its attitude controller
    assert sp.type_mask == 7 and (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == (0, 0, 0)
    ardu = MavlinkSession()
    ardu.receive(heartbeat(peer()))
    sp = decoder.parse_buffer(ardu.encode_attitude_target(10, (1, 0, 0, 0), rates, 0.5))[0]
    assert sp.type_mask == 0 and sp.body_yaw_rate == pytest.approx(0.3)  # ArduCopter: feed-forward
    sp = decoder.parse_buffer(ardu.encode_attitude_target(10, (1, 0, 0, 0), rates, 0.5, with_rates=False))[0]
    assert sp.type_mask == 7


def test_px4_current_mode_reports_a_mode_change_before_the_next_heartbeat():
    v = peer()
    s = MavlinkSession()
    offboard, loiter = 6 << 16, (4 << 16) | (3 << 24)
    assert s.receive(packed(v, v.current_mode_encode(0, offboard, offboard))) == []  # no heartbeat yet: ignored
    s.receive(heartbeat(v, mavlink.MAV_AUTOPILOT_PX4, custom_mode=offboard))
    assert s.receive(packed(v, v.current_mode_encode(0, offboard, offboard))) == []  # same mode: nothing new
    events = s.receive(packed(v, v.current_mode_encode(0, loiter, loiter)))
    assert [(e.mode, e.armed, e.source) for e in events] == [("LOITER", True, "CURRENT_MODE")]
    assert s.receive(packed(v, v.current_mode_encode(0, loiter, loiter))) == []
    status = VehicleStatus()
    status.apply(events[0])
    assert status.mode == "LOITER"
    # ArduCopter's heartbeat is the signal there; a CURRENT_MODE is never taken from it
    a = MavlinkSession()
    a.receive(heartbeat(v))
    assert a.receive(packed(v, v.current_mode_encode(0, 5, 5))) == []


def test_statustext_errors_are_counted_as_alerts():
    v = peer()
    s = MavlinkSession()
    s.receive(heartbeat(v))
    status = VehicleStatus()
    for severity, text in ((mavlink.MAV_SEVERITY_INFO, "Takeoff detected"), (mavlink.MAV_SEVERITY_CRITICAL, "Takeoff denied")):
        for e in s.receive(packed(v, v.statustext_encode(severity, text.encode()))):
            status.apply(e)
    assert status.alerts == 1 and status.last_alert == "Takeoff denied"



def test_sys_status_pre_arm_bit_is_the_pre_arm_status_where_reported():
    v = peer()
    s = MavlinkSession()
    s.receive(heartbeat(v))
    bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    gyro = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO

    def sys_status(present, health):
        msg = v.sys_status_encode(present, present, health, 0, 12000, 0, 100, 0, 0, 0, 0, 0, 0)
        return s.receive(packed(v, msg))

    status = VehicleStatus()
    assert not status.sys_status_seen
    for present, health, expected in ((bit | gyro, gyro, False), (bit | gyro, bit | gyro, True), (gyro, gyro, None)):
        events = sys_status(present, health)
        assert events == [PrearmStatus(expected)]
        status.apply(events[0])
        assert status.prearm_ok is expected and status.sys_status_seen

# --- the take-off ends at once on a disarm or an error text ---------------------------------------


def _takeoff_flight(tmp_path, trouble):
    """``companion fly --arm --takeoff`` against test_app's scripted backend: the vehicle on the
    ground, the take-off accepted, then `trouble` (events) instead of a climb."""
    import asyncio

    from tests.test_app import ScriptedBackend, circle, fly, heartbeat as app_heartbeat, sample
    from companion.mavlink.session import GpsStatus, HomePosition, LandedState, PrearmStatus

    async def feed(q):
        q.put_nowait(app_heartbeat("STABILIZE", armed=False))
        q.put_nowait(PrearmStatus(True))
        q.put_nowait(HomePosition(19.5105, -99.1290, 2240.0, np.zeros(3)))
        q.put_nowait(GpsStatus(3, 12))
        q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_ON_GROUND))
        q.put_nowait(sample(1000, up=0.0))
        await asyncio.sleep(1.0)  # preflight, GUIDED, arm, NAV_TAKEOFF accepted
        q.put_nowait(app_heartbeat("GUIDED", armed=True))
        q.put_nowait(sample(1020, up=0.0))
        for event in trouble:
            q.put_nowait(event)

    return asyncio.run(fly(circle(), ScriptedBackend(), feed, tmp_path, arm=True, takeoff=True))


def test_a_disarm_during_the_takeoff_ends_it_at_once(tmp_path):
    from tests.test_app import heartbeat as app_heartbeat

    # (PX4 given 0, 0 for latitude and longitude selects TAKEOFF, never climbs and disarms itself)
    flight, report = _takeoff_flight(tmp_path, [app_heartbeat("GUIDED", armed=False)])
    assert report["phase"] == "aborted" and report["status"] == "refused"
    assert report["refused"] == "take-off failed: the vehicle disarmed during the take-off"
    assert not flight.rows  # nothing was flown


def test_an_error_text_during_the_takeoff_ends_it_at_once(tmp_path):
    from companion.mavlink.session import StatusText

    flight, report = _takeoff_flight(tmp_path, [StatusText(mavlink.MAV_SEVERITY_CRITICAL, "Takeoff denied, disarm and re-try")])
    assert "Takeoff denied, disarm and re-try" in report["refused"]
    assert report["phase"] == "aborted" and not flight.rows


@pytest.mark.parametrize("loss, own_attitude_share", [(0.2, 1.0), (0.5, 0.95)])
def test_a_lossy_stream_gives_a_sample_for_every_frame_that_arrives(loss, own_attitude_share):
    """Whole frames lost at random (position and attitude together, as one datagram), 3,000 frames
    at 50 Hz: every frame that arrives gives its sample (a frame unanswered stalls a lockstep
    simulator and, on a vehicle, costs a control period), nearly always with the attitude stamped
    with its position (sent after it).  The period taken as the median interval (40 ms once
    enough were lost) gave up 18 of 2,373 frames at 20 % loss and 91 of 1,474 at 50 %."""
    from companion.mavlink.session import StreamPairer

    rng = np.random.default_rng(7)
    pairer = StreamPairer()
    samples, arrived = [], 0
    for k in range(3000):
        if rng.random() < loss:
            continue
        arrived += 1
        t = 1000 + 20 * k
        samples += pairer.push_position(t, (0.0,) * 6, 0.0)
        samples += pairer.push_attitude(t, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    assert len(samples) == arrived
    own = sum(s.time_boot_ms == s.attitude_time_boot_ms for s in samples)
    assert own >= own_attitude_share * arrived, (own, arrived)


# --- sequence gaps --------------------------------------------------------------------------------


def seq_packet(m: mavlink.MAVLink, seq: int, t_ms: int = 0) -> bytes:
    """A SYSTEM_TIME with header sequence number `seq`."""
    m.seq = seq % 256
    return bytes(m.system_time_encode(0, t_ms).pack(m))


def test_sequence_gaps_count_lost_packets_across_the_wrap_at_255():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))  # seq 0
    for seq in list(range(1, 250)) + [252, 253, 254, 255, 0, 1, 5, 6]:  # 250, 251 lost; wrap; 2, 3, 4 lost
        s.receive(seq_packet(v, seq))
    q = s.link_quality()["1:1"]
    assert q["lost"] == 5 and q["duplicates"] == 0 and q["late"] == 0
    assert q["received"] == 1 + 249 + 8
    stats = s.autopilot_quality()
    assert stats.quality == pytest.approx(258 / 263)
    # the recent window (200 packets) holds the same 5 gaps
    assert stats.recent_quality == pytest.approx(200 / 205)


def test_duplicates_and_reordering_are_not_counted_as_huge_gaps():
    s = MavlinkSession()
    v = peer()
    for seq in (10, 11, 11, 13, 12, 14, 14, 15):  # a duplicate, 12 and 13 swapped, a duplicate
        s.receive(seq_packet(v, seq))
    q = s.link_quality()["1:1"]
    assert (q["received"], q["lost"], q["duplicates"], q["late"]) == (6, 0, 2, 1)
    assert q["loss_pct"] == 0.0
    # wrap-around while reordered: 255 arrives after 0
    for seq in range(16, 254):
        s.receive(seq_packet(v, seq))
    s.receive(seq_packet(v, 254) + seq_packet(v, 0) + seq_packet(v, 255) + seq_packet(v, 1))
    q = s.link_quality()["1:1"]
    assert q["lost"] == 0 and q["late"] == 2


def test_sequence_gaps_are_counted_per_system_and_component():
    s = MavlinkSession()
    autopilot, gimbal, gcs = peer(1, 1), peer(1, 154), peer(255, 190)
    s.receive(heartbeat(autopilot))
    for k in range(1, 101):
        if k % 10:  # every tenth lost from the autopilot
            s.receive(seq_packet(autopilot, k))
        s.receive(seq_packet(gimbal, k))  # none lost from the gimbal (its own counter)
        if k % 2:
            s.receive(seq_packet(gcs, k))  # every other one from the ground station
    q = s.link_quality()
    assert q["1:1"]["lost"] == 10 - 1 and q["1:1"]["received"] == 91  # (seq 100 never came: not yet a gap)
    assert q["1:154"]["lost"] == 0 and q["1:154"]["received"] == 100
    assert q["255:190"]["lost"] == 49 and q["255:190"]["loss_pct"] == pytest.approx(100 * 49 / 99, abs=0.01)
    assert s.autopilot_quality() is s.sequences.senders[(1, 1)]
