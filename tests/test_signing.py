"""MAVLink 2 signing without sockets: the key file, the acceptance rules, agreement with
pymavlink's signing both ways, the companion's session and the simulator's endpoint with a
pymavlink attacker wired to them in memory."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from companion.mavlink.session import Heartbeat, MavlinkSession, Sample
from flowpilot.signing import (EPOCH_2015_UNIX_S, MAX_AGE_TICKS, KeyFileError, SigningState, Verdict, load_key_file,
                               new_key_file, sign_frame, timestamp_from_unix)
from sim.mavlink import MavlinkVehicle, SimConfig
from sim_support import MemClient, run_frames

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
NOW_UNIX_S = 1_766_000_000.0  # December 2025
NOW = timestamp_from_unix(NOW_UNIX_S)


def pymav(system: int = 1, component: int = 1, key: bytes | None = None, timestamp: int = NOW) -> M.MAVLink:
    """A pymavlink endpoint; with a key it signs what it packs (pymavlink's own signing)."""
    m = M.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.timestamp = timestamp
        m.signing.link_id = 3
    return m


def pack(m: M.MAVLink, msg) -> bytes:
    data = bytes(msg.pack(m))
    m.seq = (m.seq + 1) % 256
    return data


def heartbeat(m: M.MAVLink, custom_mode: int = 4) -> bytes:
    return pack(m, m.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                      M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, M.MAV_STATE_ACTIVE))


# --- the key file ------------------------------------------------------------------------------------


def test_a_new_key_file_is_private_one_line_of_hex_and_never_overwritten(tmp_path):
    path = tmp_path / "fleet.key"
    key = new_key_file(path)
    assert len(key) == 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert path.read_text() == key.hex() + "\n"
    assert load_key_file(path) == key
    with pytest.raises(KeyFileError, match="exists"):
        new_key_file(path)
    assert load_key_file(path) == key  # untouched
    assert new_key_file(tmp_path / "other.key") != key


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o620, 0o602, 0o644])
def test_a_key_file_group_or_others_may_read_or_write_is_refused_naming_file_and_mode(tmp_path, mode):
    path = tmp_path / "k"
    path.write_text(KEY.hex() + "\n")
    os.chmod(path, mode)
    with pytest.raises(KeyFileError) as e:
        load_key_file(path)
    assert str(path) in str(e.value) and f"{mode:04o}" in str(e.value) and "chmod 600" in str(e.value)


@pytest.mark.parametrize("text", ["", KEY.hex()[:-2] + "\n", KEY.hex() + "00\n", KEY.hex()[:-1] + "g\n",
                                  KEY.hex()[:32] + "\n" + KEY.hex()[32:] + "\n", KEY.hex() + "\n\n",
                                  " " + KEY.hex() + "\n"])
def test_a_malformed_key_file_is_refused(tmp_path, text):
    path = tmp_path / "k"
    path.write_text(text)
    os.chmod(path, 0o600)
    with pytest.raises(KeyFileError, match="64 hex digits"):
        load_key_file(path)


def test_a_missing_key_file_says_how_to_make_one(tmp_path):
    with pytest.raises(KeyFileError, match="signing-key new"):
        load_key_file(tmp_path / "nope.key")


def test_the_timestamp_counts_10_us_since_2015():
    assert timestamp_from_unix(EPOCH_2015_UNIX_S) == 0
    assert timestamp_from_unix(EPOCH_2015_UNIX_S + 1.5) == 150_000
    assert MAX_AGE_TICKS == 6_000_000


# --- the rules, and pymavlink agreeing ------------------------------------------------------------------


def test_frames_signed_here_pass_pymavlinks_check_and_pymavlinks_pass_here():
    ours = SigningState(KEY, link_id=7)
    plain = pymav(1, 1)
    frame = ours.sign(pack(plain, plain.attitude_quaternion_encode(5, 1, 0, 0, 0, 0, 0, 0)),
                      M.MAVLink_attitude_quaternion_message.crc_extra, NOW)
    assert frame[2] & 1 and frame[-13] == 7 and int.from_bytes(frame[-12:-6], "little") == NOW + 1
    reader = pymav(255, 190, key=KEY, timestamp=NOW)
    msg = reader.decode(bytearray(frame))  # raises on a bad CRC or signature
    assert msg.get_type() == "ATTITUDE_QUATERNION" and msg.get_signed()
    # and pymavlink's signing passes our check
    signer = pymav(255, 190, key=KEY, timestamp=NOW + 10)
    theirs = SigningState(KEY)
    assert theirs.check(pack(signer, signer.heartbeat_encode(6, 8, 0, 0, 4)), now=NOW) is Verdict.ACCEPTED


def test_each_refusal_by_its_rule():
    state = SigningState(KEY)
    good = pymav(1, 1, key=KEY)
    wrong = pymav(1, 1, key=OTHER_KEY)
    plain = pymav(1, 1)
    f1 = heartbeat(good)
    assert state.check(f1, now=NOW) is Verdict.ACCEPTED
    assert state.check(f1, now=NOW) is Verdict.REPLAYED  # the same frame again
    assert state.check(heartbeat(plain), now=NOW) is Verdict.UNSIGNED
    radio = pack(plain, plain.radio_status_encode(200, 180, 90, 10, 20, 0, 0))
    assert state.check(radio, allow_unsigned=True, now=NOW) is Verdict.ALLOWED_UNSIGNED
    assert state.check(heartbeat(wrong), now=NOW) is Verdict.BAD_SIGNATURE
    tampered = bytearray(heartbeat(good))
    tampered[-1] ^= 1
    assert state.check(bytes(tampered), now=NOW) is Verdict.BAD_SIGNATURE
    # a forged frame with a far-future timestamp does not move the stream: the real one still passes
    future = pymav(1, 1, key=OTHER_KEY, timestamp=NOW + 10**9)
    assert state.check(heartbeat(future), now=NOW) is Verdict.BAD_SIGNATURE
    assert state.check(heartbeat(good), now=NOW) is Verdict.ACCEPTED
    # a new stream (another component) recorded more than a minute ago
    old = pymav(1, 154, key=KEY, timestamp=NOW - MAX_AGE_TICKS - 10)
    assert state.check(heartbeat(old), now=NOW) is Verdict.STALE
    fresh = pymav(1, 155, key=KEY, timestamp=NOW - MAX_AGE_TICKS + 100)
    assert state.check(heartbeat(fresh), now=NOW) is Verdict.ACCEPTED
    # timestamps must strictly increase per stream: an older frame of the same stream is a replay
    s2 = SigningState(KEY)
    a, b = heartbeat(good), heartbeat(good)
    assert s2.check(b, now=NOW) is Verdict.ACCEPTED and s2.check(a, now=NOW) is Verdict.REPLAYED
    assert state.counts[Verdict.REPLAYED] == 1 and state.counts[Verdict.BAD_SIGNATURE] == 3
    assert state.counts[Verdict.UNSIGNED] == 1 and state.counts[Verdict.STALE] == 1


def test_streams_are_system_component_and_link_id():
    state = SigningState(KEY)
    a = pymav(1, 1, key=KEY)
    f = heartbeat(a)
    a.signing.link_id = 4
    a.signing.timestamp -= 1  # the same timestamp on another link id: another stream
    assert state.check(f, now=NOW) is Verdict.ACCEPTED
    assert state.check(heartbeat(a), now=NOW) is Verdict.ACCEPTED


def test_sent_timestamps_strictly_increase_and_follow_the_newest_seen():
    state = SigningState(KEY)
    plain = pymav(1, 1)
    stamps = [int.from_bytes(state.sign(heartbeat(plain), M.MAVLink_heartbeat_message.crc_extra, NOW)[-12:-6], "little")
              for _ in range(5)]
    assert stamps == [NOW + 1 + k for k in range(5)]  # many within one 10-us tick: still increasing
    ahead = pymav(1, 1, key=KEY, timestamp=NOW + 5_000_000)
    assert state.check(heartbeat(ahead), now=NOW) is Verdict.ACCEPTED
    nxt = state.sign(heartbeat(plain), M.MAVLink_heartbeat_message.crc_extra, NOW)
    assert int.from_bytes(nxt[-12:-6], "little") > NOW + 5_000_000
    with pytest.raises(ValueError):
        sign_frame(nxt, 50, KEY, 0, 1)  # already signed


# --- the companion's session ----------------------------------------------------------------------------


def session(key: bytes = KEY) -> MavlinkSession:
    return MavlinkSession(signing=SigningState(key), clock_unix_s=lambda: NOW_UNIX_S)


def test_the_session_signs_what_it_sends_and_refuses_unsigned_telemetry_and_spoofed_heartbeats():
    s = session()
    vehicle = pymav(1, 1, key=KEY)
    spoofer = pymav(1, 1)  # unsigned, claiming to be the autopilot
    assert s.receive(heartbeat(spoofer)) == []
    assert s.target_system is None and s.counters.spoofed_heartbeats == 1  # no autopilot yet: any claim
    events = s.receive(heartbeat(vehicle, custom_mode=4))
    assert [e.mode for e in events if isinstance(e, Heartbeat)] == ["GUIDED"]
    # a spoofed heartbeat showing LOITER (the companion would stand down): no event, counted
    assert s.receive(heartbeat(spoofer, custom_mode=5)) == []
    assert s.receive(heartbeat(pymav(1, 1, key=OTHER_KEY), custom_mode=5)) == []
    captured = heartbeat(vehicle, custom_mode=5)
    assert [e.mode for e in s.receive(captured)] == ["LOITER"]
    assert s.receive(captured) == []  # replayed
    assert s.receive(pack(spoofer, spoofer.local_position_ned_encode(10, 0, 0, -5, 0, 0, 0))
                     + pack(spoofer, spoofer.attitude_quaternion_encode(10, 1, 0, 0, 0, 0, 0, 0))) == []
    c = s.counters
    assert (c.unsigned_refused, c.bad_signature, c.replayed, c.spoofed_heartbeats) == (4, 1, 1, 4)
    assert c.received == 2 and s.link_quality()["1:1"]["received"] == 2  # refused packets are not the autopilot's
    # what it sends is signed with the key: pymavlink with the key reads it, one without a key sees the flag
    reader = pymav(255, 190, key=KEY)
    for data in (s.encode_heartbeat(), s.encode_arm(True), s.encode_attitude_target(5, (1, 0, 0, 0), (0, 0, 0), 0.5)):
        assert data[2] & 1
        assert reader.decode(bytearray(data)).get_signed()


def test_signed_telemetry_makes_samples():
    s = session()
    v = pymav(1, 1, key=KEY)
    s.receive(heartbeat(v))
    events = s.receive(pack(v, v.local_position_ned_encode(100, 1, 2, -3, 0, 0, 0))
                       + pack(v, v.attitude_quaternion_encode(100, 1, 0, 0, 0, 0, 0, 0)))
    assert [e.time_boot_ms for e in events if isinstance(e, Sample)] == [100]
    assert s.counters.signing_refused == 0


# --- the simulator's endpoint ---------------------------------------------------------------------------


class SignedClient(MemClient):
    """A MemClient whose pymavlink signs with `key` (None: unsigned), link id 2."""

    def __init__(self, sim, name, key, sysid=255, compid=190, timestamp=None):
        super().__init__(sim, name, sysid=sysid, compid=compid)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 2
            self.mav.signing.timestamp = sim.signing_now() if timestamp is None else timestamp


def signed_sim(**kw) -> MavlinkVehicle:
    return MavlinkVehicle(SimConfig(gps_fix_delay_s=1.0, signing_key=KEY, **kw))


def test_the_simulator_signs_everything_and_a_keyed_client_flies_it():
    sim = signed_sim()
    c = SignedClient(sim, "companion", KEY)
    reader = pymav(255, 190, key=KEY, timestamp=sim.signing_now())
    sim.step_frame()
    sim.step_frame()
    frames = sim.data_to_send(c.link)
    assert frames
    msgs = reader.parse_buffer(b"".join(frames))  # raises "Invalid signature" on any unsigned or bad one
    assert msgs and all(m.get_signed() for m in msgs)
    run_frames(sim, 1.2, c)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert sim.vehicle.armed
    assert sim.counters()["unsigned_refused"] == 0 and sim.counters()["bad_signature"] == 0


def test_the_simulator_ignores_and_counts_unsigned_wrongly_signed_replayed_and_foreign_commands():
    sim = signed_sim()
    owner = SignedClient(sim, "companion", KEY, sysid=1, compid=191)
    attacker = SignedClient(sim, "attacker", None, sysid=42)
    forger = SignedClient(sim, "forger", OTHER_KEY, sysid=42)
    run_frames(sim, 1.2, owner, attacker, forger)
    arm = lambda m: m.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    guided = lambda m: m.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
    setpoint = lambda m: m.set_attitude_target_encode(0, 1, 1, 0, [0.9, 0.43, 0, 0], 0, 0, 0, 1.0)
    for client in (attacker, forger):
        client.inbox.clear()
        client.send(guided(client.mav))
        client.send(arm(client.mav))
        client.send(setpoint(client.mav))
        assert client.take("COMMAND_ACK") == []  # not even refused: ignored
    assert not sim.vehicle.armed and sim.vehicle.mode.name == "STABILIZE"
    # the owner's own signed command, captured and replayed on the attacker's link
    owner.inbox.clear()
    captured = bytes(guided(owner.mav).pack(owner.mav))
    owner.send_raw(captured)
    assert [a.result for a in owner.take("COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    assert sim.vehicle.mode.name == "GUIDED"
    attacker.send_raw(captured)
    attacker.send_raw(captured)
    c = {k: sum(l.counters.snapshot()[k] for l in sim.links[1:]) for k in sim.counters()}
    assert c["unsigned_refused"] == 3 and c["bad_signature"] == 3 and c["replayed"] == 2
    assert c["refused_commands"] == 8
    assert sim.links[owner.link].counters.refused_commands == 0
    # RADIO_STATUS passes unsigned, as the specification allows
    before = sim.links[attacker.link].counters.packets
    attacker.send(attacker.mav.radio_status_encode(200, 180, 90, 10, 20, 0, 0))
    assert sim.links[attacker.link].counters.packets == before + 1
    assert "sig-rej 8" in sim.status_line()


def test_setup_signing_from_a_trusted_link_sets_the_key_and_an_untrusted_one_is_ignored():
    sim = MavlinkVehicle(SimConfig(gps_fix_delay_s=1.0))  # no key yet: every link is trusted
    gcs = SignedClient(sim, "gcs", None)
    run_frames(sim, 0.5, gcs)
    gcs.send(gcs.mav.setup_signing_encode(1, 1, list(KEY), sim.signing_now()))
    assert sim.signing is not None and sim.signing.key == KEY
    assert sim.links[gcs.link].counters.setup_signing_accepted == 1
    # from now on the unsigned link is refused: an attacker's SETUP_SIGNING (its own key) is ignored
    gcs.send(gcs.mav.setup_signing_encode(1, 1, list(OTHER_KEY), sim.signing_now()))
    assert sim.signing.key == KEY
    assert sim.links[gcs.link].counters.setup_signing_refused == 1
    # so is one signed with a wrong key
    forger = SignedClient(sim, "forger", OTHER_KEY)
    forger.send(forger.mav.setup_signing_encode(1, 1, list(OTHER_KEY), sim.signing_now()))
    assert sim.signing.key == KEY and sim.links[forger.link].counters.setup_signing_refused == 1
    # a client with the key changes it (a key rotation), then the old key is refused
    owner = SignedClient(sim, "owner", KEY)
    owner.send(owner.mav.setup_signing_encode(1, 1, list(OTHER_KEY), sim.signing_now()))
    assert sim.signing.key == OTHER_KEY
    owner.inbox.clear()
    owner.send(owner.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
    assert owner.take("COMMAND_ACK") == [] and sim.links[owner.link].counters.bad_signature == 1
    # the new key's holder turns signing off with a zero key
    forger.mav.signing.timestamp = sim.signing.timestamp + 1
    forger.send(forger.mav.setup_signing_encode(1, 1, [0] * 32, 0))
    assert sim.signing is None


def test_a_setup_signing_whose_timestamp_does_not_fit_a_signature_is_refused_and_counted():
    """SETUP_SIGNING's initial_timestamp is 8 bytes, a signature's timestamp 6: one at 2^48 or more
    cannot be signed with.  The simulator refuses it, counts it and keeps its state (a random
    message once set 2^64 - 1 and the next frame sent raised in the packing); a SigningState
    refuses such a timestamp too, and so does sign_frame.  One that leaves fewer than 2^32 frames
    before the limit is refused as well."""
    from flowpilot.signing import TIMESTAMP_LIMIT, SigningState, sign_frame
    sim = MavlinkVehicle(SimConfig(gps_fix_delay_s=1.0))
    gcs = SignedClient(sim, "gcs", None)
    run_frames(sim, 0.5, gcs)
    for timestamp in (TIMESTAMP_LIMIT - 1, TIMESTAMP_LIMIT, 2**64 - 1):
        gcs.send(gcs.mav.setup_signing_encode(1, 1, list(KEY), timestamp))
    counters = sim.links[gcs.link].counters
    assert sim.signing is None and counters.setup_signing_refused == 3 and counters.setup_signing_accepted == 0
    run_frames(sim, 0.5, gcs)
    assert gcs.take("HEARTBEAT")  # the simulator still sends
    gcs.send(gcs.mav.setup_signing_encode(1, 1, list(KEY), sim.signing_now()))
    assert sim.signing is not None and sim.signing.key == KEY and counters.setup_signing_accepted == 1
    with pytest.raises(ValueError, match="6 bytes"):
        SigningState(KEY, timestamp=TIMESTAMP_LIMIT)
    frame = gcs.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs.mav)
    with pytest.raises(ValueError, match="6 bytes"):
        sign_frame(frame, 50, KEY, 0, TIMESTAMP_LIMIT)


# --- the command line ------------------------------------------------------------------------------------


def test_companion_signing_key_new_writes_a_private_key_and_refuses_to_overwrite(tmp_path, capsys):
    from companion.app.cli import main

    path = tmp_path / "fleet.key"
    assert main(["signing-key", "new", str(path)]) == 0
    key = load_key_file(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert main(["signing-key", "new", str(path)]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert load_key_file(path) == key


def test_fly_refuses_a_key_with_the_mavsdk_backend_or_a_readable_key_file(tmp_path, capsys):
    from companion.app.cli import main

    path = tmp_path / "fleet.key"
    new_key_file(path)
    mission = str(Path(__file__).resolve().parent.parent / "missions" / "paper_circle.yaml")
    for command in ("fly", "check"):
        assert main([command, mission, "--connect", "udpin:127.0.0.1:14599", "--backend", "mavsdk",
                     "--signing-key", str(path)]) == 2
        err = capsys.readouterr().err
        assert "MAVSDK-Python" in err and "no MAVLink 2 signing" in err and "--backend pymavlink" in err
    os.chmod(path, 0o644)
    assert main(["fly", mission, "--connect", "udpin:127.0.0.1:14599", "--signing-key", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "0644" in err
    from companion.mavlink.backends import make_backend

    with pytest.raises(ValueError, match="no MAVLink 2 signing"):
        make_backend("mavsdk", KEY)


def test_flowpilot_sim_refuses_a_bad_key_file(tmp_path, caplog):
    from sim.__main__ import main

    path = tmp_path / "k"
    path.write_text("not a key\n")
    os.chmod(path, 0o600)
    assert main(["--listen", "udpout:127.0.0.1:14598", "--signing-key", str(path)]) == 2
    assert "64 hex digits" in caplog.text and str(path) in caplog.text
