"""Live edits of the obstacle file and DO_ORBIT from a ground station, end to end: the simulator
(lockstep, a companion link and a ground-station link, routing between them), ``companion fly``
and a pymavlink ground station, on loopback UDP."""

from __future__ import annotations

import json
import math
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app.flightlog import read_flight_log
from companion.core.frames import geodetic_from_ned, ned_from_enu
from sim.mavlink import SimConfig
from tests.harness import companion, free_port, simulator, stop, wait_for

pytestmark = pytest.mark.slow

MISSION = """\
name: live
start: {east_m: 0, north_m: 0}
altitude_m: 10
yaw_deg: 90
path:
  circle: {centre: {east_m: 0, north_m: 8}, radius_m: 6, direction: counter-clockwise}
field: {gamma_per_m: 0.4, speed_m_s: 2.0, variant: default}
obstacles: obst.yaml
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
limits: {angle_max_deg: 30, speed_max_m_s: 5, fence: {radius_m: 150, alt_max_m: 60}}
end: {time_s: 45, action: hold}
"""
FAR = "obstacles:\n  - {name: A, centre: {east_m: -30, north_m: -30}, radius_m: 2}\n"
CENTRE = np.array([0.0, 8.0])


def text(path: Path) -> str:
    return path.read_text() if path.exists() else ""


@contextmanager
def flying(tmp: Path, *extra: str, links: tuple[str, ...] = (), started=lambda: None):
    (tmp / "live.yaml").write_text(MISSION)
    (tmp / "obst.yaml").write_text(FAR)
    p_companion, p_gcs = free_port(), free_port()
    out = tmp / "companion.out"
    more = [a for url in links for a in ("--listen", url)]
    with simulator("--listen", f"udpout:127.0.0.1:{p_companion}", "--listen", f"udpout:127.0.0.1:{p_gcs}", *more,
                   "--lockstep", "--speed", "3", "--param", "GUID_OPTIONS=8",
                   log_path=tmp / "sim.out"):  # --speed: the take-off (no lockstep peer yet) at 3x
        proc = companion("fly", str(tmp / "live.yaml"), "--connect", f"udpin:127.0.0.1:{p_companion}", "--arm",
                         "--takeoff", "--log-dir", str(tmp / "logs"), "--report", str(tmp / "r.json"), "-q", *extra,
                         log_path=out)
        try:
            gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_gcs}", source_system=255, source_component=190)
            gcs.wait_heartbeat(timeout=30)  # (a udpin connection answers whoever it last heard)
            started()  # (the simulator is up: other clients start beside the take-off)
            assert wait_for(lambda: "-> follow" in text(out), 90), text(out)
            yield proc, gcs, out
            proc.wait(120)
        finally:
            stop(proc)
    assert (tmp / "r.json").exists(), text(out)[-3000:]


def report_of(tmp: Path) -> dict:
    return json.loads((tmp / "r.json").read_text())


def enu_now(gcs) -> np.ndarray:
    m = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
    while (n := gcs.recv_match(type="LOCAL_POSITION_NED", blocking=False)) is not None:
        m = n
    return np.array([m.y, m.x])


def test_an_obstacle_moved_onto_the_path_in_flight_is_flown_round_and_bad_edits_are_refused(tmp_path):
    obst = tmp_path / "obst.yaml"
    with flying(tmp_path, "--watch-obstacles") as (proc, gcs, out):
        assert wait_for(lambda: "for obstacle changes" in text(out), 10)

        def refusals() -> int:
            return text(out).count("refused")

        # the obstacle onto the circle, a third of a turn ahead of the vehicle (first: the lockstep
        # simulator flies faster than the wall clock, and the edits below each take a poll or two)
        rel = enu_now(gcs) - CENTRE
        ahead = math.atan2(rel[1], rel[0]) + 2 * math.pi / 3
        e, n = CENTRE + 6.0 * np.array([math.cos(ahead), math.sin(ahead)])
        moved = f"obstacles:\n  - {{name: A, centre: {{east_m: {e:.2f}, north_m: {n:.2f}}}, radius_m: 1}}\n"
        obst.write_text(moved)
        assert wait_for(lambda: "mission changed" in text(out), 20), text(out)[-2000:]
        # then edits that are refused, the moved obstacle kept
        obst.write_text(moved.replace("radius_m: 1}", "radius_m: 1"))  # YAML error
        assert wait_for(lambda: refusals() >= 1, 20), text(out)[-2000:]
        obst.write_text(moved.replace("radius_m: 1}", "radius_m: 0.05}"))
        assert wait_for(lambda: refusals() >= 2, 20), text(out)[-2000:]
        obst.write_text(moved)  # back as it was: loads, nothing to change
        assert wait_for(lambda: "no change to the obstacles" in text(out), 20), text(out)[-2000:]
        (tmp_path / "live.yaml").write_text(MISSION.replace("altitude_m: 10", "altitude_m: 12"))
        assert wait_for(lambda: refusals() >= 3, 20), text(out)[-2000:]
        (tmp_path / "live.yaml").write_text(MISSION)
    r = report_of(tmp_path)
    output = text(out)
    assert r["status"] == "completed", output[-3000:]
    refused = [c for c in r["changes"] if not c["accepted"]]
    accepted = [c for c in r["changes"] if c["accepted"]]
    assert len(refused) == 3 and len(accepted) == 1, r["changes"]
    assert f"{obst}:3:" in refused[0]["what"]  # the YAML error, with file and line
    assert f"{obst}:2: obstacles[0].radius_m" in refused[1]["what"]
    assert "altitude_m changed in flight" in refused[2]["what"]
    assert "A centre (-30, -30) -> " in accepted[0]["what"] and accepted[0]["applied_t_s"] is not None
    assert f"{obst}:2: obstacles[0].radius_m" in output and "watching" in output
    # after the change the log's clearance is to the new obstacle: flown round, close by, never inside
    log = read_flight_log(r["log"])
    after = log.columns["t_s"] >= accepted[0]["applied_t_s"]
    clearance = log.columns["clearance_m"][after]
    assert 0.0 < clearance.min() < 1.5, clearance.min()
    assert log.columns["path_error_m"][after].max() > 0.5  # it left the circle to go round
    assert r["min_clearance_m"] > 0 and r["collided"] is False


class MavProxy:
    """MAVProxy on a TCP link, typed to as a user types (its console lines collected)."""

    def __init__(self, tcp: int, cwd: Path) -> None:
        self.proc = subprocess.Popen([os.path.join(os.path.dirname(sys.executable), "mavproxy.py"),
                                      f"--master=tcp:127.0.0.1:{tcp}", "--source-system=254", "--no-state",
                                      "--default-modules=cmdlong,link"], cwd=cwd, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=lambda: [self.lines.put(l.rstrip()) for l in self.proc.stdout], daemon=True).start()

    def type(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                self.seen.append(self.lines.get(timeout=0.2))
            except queue.Empty:
                continue
            if text in self.seen[-1]:
                return
        raise AssertionError(f"MAVProxy never said {text!r}; it said:\n" + "\n".join(self.seen[-30:]))

    def close(self) -> None:
        self.proc.stdin.close()
        stop(self.proc)


def test_do_orbit_from_a_ground_station_on_the_second_link_is_acknowledged_and_flown(tmp_path):
    home = SimConfig().home
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        tcp = s.getsockname()[1]
    clients: list[MavProxy] = []
    with flying(tmp_path, links=(f"tcpin:127.0.0.1:{tcp}",),
                started=lambda: clients.append(MavProxy(tcp, tmp_path))) as (proc, gcs, out):
        mavproxy = clients[0]
        # MAVProxy on a third link: a DO_ORBIT for the companion, too tight, DENIED by it
        mavproxy.expect("Detected vehicle 1:191")
        mavproxy.type("set target_component 191")
        mavproxy.type("long DO_ORBIT 1.5 4 0 0 nan nan nan")
        mavproxy.expect("Got COMMAND_ACK: DO_ORBIT: DENIED")

        def ack():
            return wait_for(lambda: gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5,
                                                   condition="COMMAND_ACK.command == 34"), 15)

        # too tight for the lean limit at 4 m/s: v^2/R = 10.7 m/s^2 > 0.5 g tan 30 deg
        gcs.mav.command_long_send(1, 191, mavlink.MAV_CMD_DO_ORBIT, 0, 1.5, 4.0, 0, 0, math.nan, math.nan, math.nan)
        a = ack()
        assert a is not None and a.result == mavlink.MAV_RESULT_DENIED and a.get_srcComponent() == 191
        assert (a.target_system, a.target_component) == (255, 190)
        centre = geodetic_from_ned(ned_from_enu(np.array([10.0, 8.0, 0.0])), home)
        gcs.mav.command_int_send(1, 191, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_DO_ORBIT, 0, 0,
                                 5.0, 2.5, 0, 1.25 * 2 * math.pi, round(centre.lat_deg * 1e7),
                                 round(centre.lon_deg * 1e7), 10.0)
        a = ack()
        assert a is not None and a.result == mavlink.MAV_RESULT_ACCEPTED
    for c in clients:
        c.close()
    r = report_of(tmp_path)
    assert r["status"] == "completed", text(out)[-3000:]
    assert [c["accepted"] for c in r["changes"]] == [False, False, True]
    assert r["changes"][0]["source"] == "DO_ORBIT from 254:230"  # MAVProxy's
    assert all("too tight for the lean limit" in c["what"] for c in r["changes"][:2])
    o = r["orbit"]
    print("orbit convergence:", json.dumps(o))
    assert "clockwise" in o["what"] and "1.25 laps, then hold" in o["what"]
    assert o["initial_path_error_m"] > 1.0
    assert o["t_within_0_5m_s"] < o["t_within_0_1m_s"] < 20.0  # seconds from the orbit's start
    assert o["path_error_p50_m"] < 0.06 and o["speed_error_p95_m_s"] < 0.1
    assert r["laps"] == pytest.approx(1.25, abs=0.05)  # the orbit's laps, counted from its start
