"""Signed flights end to end: ``flowpilot-sim --signing-key`` and ``companion fly --signing-key`` as
subprocesses on loopback UDP, and a pymavlink attacker on the same links.

The attacker has the vehicle's second link (a ground station's) and the companion's UDP port.
What it sends (unsigned setpoints and commands, the same signed with a wrong key, the companion's
own signed packets replayed from its tlog, heartbeats claiming to be the autopilot) must change
nothing the user sees: the mission completes, and each packet is counted where it was refused.
"""

from __future__ import annotations

import ast
import json
import os
import re
import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from flowpilot.signing import new_key_file
from tests.harness import companion, fly, free_port, short_mission, simulator, stop, wait_for
from tests.test_fly import MISSIONS, SPEED, kernels_compiled, only_tlog, output_has, read_tlog  # noqa: F401

pytestmark = pytest.mark.slow
GUIDED, LOITER = 4, 5


def sim_link_counters(log_path: Path) -> dict[int, dict]:
    """The per-link counters the simulator logs at exit, by link index."""
    out = {}
    for m in re.finditer(r"link (\d+) \S+: (\{.*\})$", log_path.read_text(), re.M):
        out[int(m.group(1))] = ast.literal_eval(m.group(2))
    return out


def attacker_mav(system: int = 255, component: int = 190, key: bytes | None = None) -> M.MAVLink:
    m = M.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.link_id = 9
        m.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return m


def packed(m: M.MAVLink, msg) -> bytes:
    data = bytes(msg.pack(m))
    m.seq = (m.seq + 1) % 256
    return data


def test_a_signed_flight_completes_with_nothing_refused_and_every_packet_signed(tmp_path):
    key = tmp_path / "fleet.key"
    new_key_file(key)
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 20\n  action: hold")
    port = free_port()
    sim_log = tmp_path / "sim.out"
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", SPEED, "--param", "GUID_OPTIONS=8",
                   "--signing-key", str(key), log_path=sim_log):
        rc, report, out = fly(mission, f"udpin:127.0.0.1:{port}", tmp_path, "--arm", "--takeoff",
                              "--signing-key", str(key), "--handback-timeout", "0")
    assert rc == 0 and report["status"] == "completed", out[-3000:]
    assert report["signed"] is True and report["failsafes"] == []
    assert report["t_velocity_converged_s"] is not None and report["collided"] is False
    link = report["link"]
    assert link["unsigned_refused"] == link["bad_signature"] == link["replayed"] == link["stale_signature"] == 0
    assert link["received"] > 1000
    counters = sim_link_counters(sim_log)[0]
    assert counters["unsigned_refused"] == counters["bad_signature"] == counters["replayed"] == 0, counters
    assert counters["stale_signature"] == 0 and counters["packets"] > 500
    packets = read_tlog(only_tlog(tmp_path))
    unsigned = [m.get_type() for _, d, m in packets if not m._header.incompat_flags & 1]
    assert unsigned == [], unsigned[:10]
    print("signed flight:", {k: report.get(k) for k in ("t_path_within_0_5m_s", "final_speed_m_s", "laps")},
          "link", link, "quality", report["link_quality"], "sim", counters)


def test_a_mismatched_key_is_refused_by_name_before_anything_is_sent(tmp_path):
    vehicle_key, our_key = tmp_path / "vehicle.key", tmp_path / "ours.key"
    new_key_file(vehicle_key)
    new_key_file(our_key)
    port = free_port()
    sim_log = tmp_path / "sim.out"
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", SPEED, "--signing-key", str(vehicle_key),
                   log_path=sim_log):
        started = time.monotonic()
        rc, report, out = fly(MISSIONS / "paper_circle.yaml", f"udpin:127.0.0.1:{port}", tmp_path, "--arm",
                              "--takeoff", "--signing-key", str(our_key), "--timeout", "60")
        took_s = time.monotonic() - started
        # and a companion without a key is told the vehicle signs
        (tmp_path / "nokey").mkdir()
        rc2, report2, out2 = fly(MISSIONS / "paper_circle.yaml", f"udpin:127.0.0.1:{port}", tmp_path / "nokey",
                                 "--arm", "--takeoff", "--timeout", "60")
    assert rc == 3 and report["status"] == "refused", out[-2000:]
    assert "signed with another key" in report["refused"] and "--signing-key" in report["refused"]
    assert report["link"]["bad_signature"] > 0 and report["link"]["received"] == 0
    assert took_s < 30.0  # refused within seconds of the first packets, not at the 60 s timeout
    assert rc2 == 3 and "the autopilot signs its messages" in report2["refused"], out2[-2000:]
    counters = sim_link_counters(sim_log)[0]
    # neither sent the vehicle anything: the one with the wrong key had no confirmed peer to send to,
    # the one without a key refused at the first heartbeat, before its own first heartbeat went out
    assert counters["bytes"] == 0 and counters["packets"] == 0, counters
    print("mismatched key:", report["refused"], "| no key:", report2["refused"], "| sim", counters, f"| {took_s:.1f} s")


def test_attackers_on_both_links_are_ignored_and_counted_while_a_signed_flight_completes(tmp_path):
    key = tmp_path / "fleet.key"
    new_key_file(key)
    wrong = os.urandom(32)
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 30\n  action: hold")
    p_companion, p_gcs = free_port(), free_port()
    out = tmp_path / "companion.out"
    sim_log = tmp_path / "sim.out"
    sent = {"unsigned": 0, "wrong_key": 0, "replayed": 0, "spoofed_heartbeats": 0}
    with simulator("--listen", f"udpout:127.0.0.1:{p_companion}", "--listen", f"udpout:127.0.0.1:{p_gcs}",
                   "--speed", "3", "--param", "GUID_OPTIONS=8", "--signing-key", str(key), log_path=sim_log):
        proc = companion("fly", str(mission), "--connect", f"udpin:127.0.0.1:{p_companion}", "--arm", "--takeoff",
                         "--signing-key", str(key), "--log-dir", str(tmp_path / "logs"), "--report",
                         str(tmp_path / "r.json"), "--handback-timeout", "0", "-q", log_path=out)
        try:
            ground = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_gcs}", source_system=255, source_component=190)
            assert ground.wait_heartbeat(timeout=30) is not None
            assert wait_for(lambda: output_has(out, "-> follow"), 60), out.read_text()
            to_companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            plain, forged = attacker_mav(42, 190), attacker_mav(42, 190, key=wrong)
            spoof, spoof_forged = attacker_mav(1, 1), attacker_mav(1, 1, key=wrong)
            for k in range(40):
                for m, kind in ((plain, "unsigned"), (forged, "wrong_key")):
                    # a flip, LOITER, disarm: each would end the flight if taken
                    ground.write(packed(m, m.set_attitude_target_encode(0, 1, 1, 7, [0.0, 1.0, 0.0, 0.0], 0, 0, 0, 0.0)))
                    ground.write(packed(m, m.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, LOITER, 0, 0, 0, 0, 0)))
                    ground.write(packed(m, m.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)))
                    sent[kind] += 3
                # heartbeats claiming the autopilot switched to LOITER: a stand-down if believed
                for m in (spoof, spoof_forged):
                    to_companion.sendto(packed(m, m.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                                     M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
                                                                     LOITER, M.MAV_STATE_ACTIVE)), ("127.0.0.1", p_companion))
                    sent["spoofed_heartbeats"] += 1
                time.sleep(0.05)
            # the companion's own signed packets, captured (from its tlog) and replayed to the vehicle
            time.sleep(1.0)  # the tlog is flushed every 0.5 s
            captured = [m for _, d, m in read_tlog(only_tlog(tmp_path))
                        if d == "out" and m.get_type() in ("SET_ATTITUDE_TARGET", "COMMAND_LONG")]
            assert len(captured) > 20
            for m in captured[:20] + captured[-20:]:
                ground.write(bytes(m.get_msgbuf()))
                sent["replayed"] += 1
            assert proc.wait(120) == 0, out.read_text()[-3000:]
        finally:
            stop(proc)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["status"] == "completed" and report["failsafes"] == [], out.read_text()[-3000:]
    assert "the pilot took control" not in out.read_text()
    link = report["link"]
    assert link["spoofed_heartbeats"] == sent["spoofed_heartbeats"], (link, sent)
    assert link["unsigned_refused"] == link["bad_signature"] == sent["spoofed_heartbeats"] // 2
    counters = sim_link_counters(sim_log)
    attacked = counters[1]
    assert attacked["unsigned_refused"] == sent["unsigned"], (attacked, sent)
    assert attacked["bad_signature"] == sent["wrong_key"], (attacked, sent)
    assert attacked["replayed"] == sent["replayed"], (attacked, sent)
    assert attacked["refused_commands"] == sent["unsigned"] + sent["wrong_key"] + sent["replayed"]
    assert counters[0]["unsigned_refused"] == counters[0]["bad_signature"] == counters[0]["replayed"] == 0
    # the vehicle stayed in GUIDED from the first setpoint to the last (then the end action's LOITER)
    packets = read_tlog(only_tlog(tmp_path))
    setpoints = [t for t, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET"]
    modes = {m.custom_mode for t, d, m in packets
             if d == "in" and m.get_type() == "HEARTBEAT" and setpoints[0] < t < setpoints[-1]}
    assert modes == {GUIDED}, modes
    print("attack:", sent, "| companion refused", {k: link[k] for k in ("unsigned_refused", "bad_signature",
          "spoofed_heartbeats")}, "| vehicle link 1 refused", {k: attacked[k] for k in (
          "unsigned_refused", "bad_signature", "replayed", "refused_commands")})


MAVPROXY = Path(__import__("sys").executable).parent / "mavproxy.py"


def mavproxy(tmp: Path, master: str, commands: str, name: str):
    """MAVProxy (non-interactive) on `master`, running `commands` at start."""
    import subprocess

    log = tmp / f"{name}.out"
    proc = subprocess.Popen([str(MAVPROXY), "--master", master, "--non-interactive",
                             "--cmd", commands], cwd=tmp, stdout=open(log, "w"), stderr=subprocess.STDOUT)
    return proc, log


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is not installed in this environment")
def test_mavproxy_signs_with_the_simulators_key_and_sets_one_up_with_setup_signing(tmp_path):
    """MAVProxy's ``signing key PASSPHRASE`` uses SHA-256(passphrase) as the key: the key file holds
    its hex, and MAVProxy downloads the parameters over the signed link; without the key its
    requests are refused.  ``signing setup PASSPHRASE`` on a simulator without a key sends
    SETUP_SIGNING (an unsigned link is trusted while no key is set) and both sides sign from then on.
    (MAVProxy runs --cmd before it has heard the vehicle, so for ``setup`` it sends to the
    simulator's udpin link: a udpin MAVProxy has nowhere to send yet and drops SETUP_SIGNING.)"""
    import hashlib

    key = tmp_path / "mavproxy.key"
    fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    os.write(fd, (hashlib.sha256(b"flowpilot-test").hexdigest() + "\n").encode())
    os.close(fd)
    results = {}
    for name, sim_key, commands in (("keyed", True, "signing key flowpilot-test"),
                                    ("unkeyed", True, "status"),
                                    ("setup", False, "signing setup flowpilot-test")):
        port = free_port()
        sim_log = tmp_path / f"sim-{name}.out"
        work = tmp_path / name
        work.mkdir()
        sim_url, master = ((f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}") if name == "setup"
                           else (f"udpout:127.0.0.1:{port}", f"udpin:127.0.0.1:{port}"))
        with simulator("--listen", sim_url, *(("--signing-key", str(key)) if sim_key else ()), log_path=sim_log):
            assert wait_for(lambda: "link 0:" in sim_log.read_text(), 60), sim_log.read_text()
            proc, log = mavproxy(work, master, commands, name)
            try:
                got = wait_for(lambda: re.search(r"Received (\d+) parameters", log.read_text()), 20 if name != "unkeyed" else 12)
            finally:
                proc.terminate()
                try:
                    proc.wait(10)
                except Exception:
                    proc.kill()
        results[name] = (got, sim_link_counters(sim_log)[0], log.read_text())
    got, c, out = results["keyed"]
    assert got and int(got.group(1)) > 100, out[-2000:]
    assert c["unsigned_refused"] == c["bad_signature"] == c["replayed"] == 0 and c["packets"] > 0, c
    got, c, out = results["unkeyed"]
    assert got is None and c["unsigned_refused"] > 0 and c["packets"] == 0, c
    got, c, out = results["setup"]
    assert got and c["setup_signing_accepted"] == 1 and c["unsigned_refused"] == 0, (c, out[-2000:])
    print("MAVProxy:", {k: (bool(v[0]), {x: v[1][x] for x in ("packets", "unsigned_refused", "bad_signature",
                                                              "setup_signing_accepted")}) for k, v in results.items()})


def test_a_refused_datagram_does_not_take_over_the_simulators_udpin_link(tmp_path):
    """A udpin link answers its last sender; with signing on, not a sender whose datagrams were
    all refused: the keyed peer keeps its telemetry, the attacker gets none once it stops."""
    key_path = tmp_path / "fleet.key"
    key = new_key_file(key_path)
    port = free_port()
    sim_log = tmp_path / "sim.out"
    owner, attacker = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (owner, attacker):
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.05)

    def drain(sock: socket.socket, seconds: float) -> int:
        n, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                sock.recvfrom(65536)
                n += 1
            except socket.timeout:
                pass
        return n

    keyed, plain, forged = attacker_mav(255, 190, key=key), attacker_mav(255, 190), attacker_mav(255, 190, key=os.urandom(32))
    hb = lambda m: packed(m, m.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE))
    with simulator("--listen", f"udpin:127.0.0.1:{port}", "--signing-key", str(key_path), log_path=sim_log):
        assert wait_for(lambda: "link 0:" in sim_log.read_text(), 60), sim_log.read_text()
        owner.sendto(hb(keyed), ("127.0.0.1", port))
        assert drain(owner, 1.5) >= 1  # the link answers the keyed peer
        for _ in range(5):
            attacker.sendto(hb(plain), ("127.0.0.1", port))
            attacker.sendto(hb(forged), ("127.0.0.1", port))
            time.sleep(0.05)
        drain(attacker, 0.2)  # (what was flushed while its datagrams were being handled)
        after_owner, after_attacker = drain(owner, 2.5), drain(attacker, 0.1)
    counters = sim_link_counters(sim_log)[0]
    assert counters["unsigned_refused"] == 5 and counters["bad_signature"] == 5, counters
    assert after_owner >= 2 and after_attacker == 0, (after_owner, after_attacker)
