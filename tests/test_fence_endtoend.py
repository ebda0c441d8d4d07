"""The autopilot's fence end to end, over the simulator's MAVLink on loopback UDP: ``companion fence
upload`` read back and downloaded in both personalities, a fence MAVProxy uploads (its ``fence load``)
read by ``companion check --obstacles-from-fence``, the MAVSDK refusal, and a flight whose obstacles are
the fence, changed in flight by a ground station (applied), then changed to one that cannot be flown
(refused, the old obstacles kept)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from companion.core.frames import GeodeticPoint, geodetic_from_ned
from companion.mission import load_mission
from companion.mission.qgc_plan import read_plan
from tests.harness import ROOT, companion, fly, free_port, short_mission, simulator, stop, wait_for

MISSIONS = ROOT / "missions"
HOME = GeodeticPoint(19.5105, -99.1290, 2240.0)  # the simulator's default home
CLI = [sys.executable, "-m", "companion.app.cli"]
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


def cli(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)


def _lat_lon_e7(east_m: float, north_m: float) -> tuple[int, int]:
    p = geodetic_from_ned((north_m, east_m, 0.0), HOME)
    return int(round(p.lat_deg * 1e7)), int(round(p.lon_deg * 1e7))


def gcs_upload_fence(conn, zones, timeout_s: float = 20.0) -> int:
    """Upload fence items as a ground station does (pymavlink, answering each MISSION_REQUEST(_INT));
    ``zones``: (command, param1, east_m, north_m).  Returns the MISSION_ACK's result."""
    items = [(cmd, p1, *_lat_lon_e7(e, n)) for cmd, p1, e, n in zones]
    conn.mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_FENCE)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=1)
        if msg is None or getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_FENCE:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        cmd, p1, x, y = items[msg.seq]
        conn.mav.mission_item_int_send(1, 1, msg.seq, M.MAV_FRAME_GLOBAL, cmd, 0, 1, p1, 0, 0, 0, x, y, 0,
                                       M.MAV_MISSION_TYPE_FENCE)
    raise AssertionError("no MISSION_ACK for the fence upload")


def test_fence_upload_is_read_back_and_downloads_as_the_missions_obstacles_in_both_personalities(tmp_path):
    """ArduPilot's and PX4's faces side by side (the commands mostly wait for the vehicle)."""
    from contextlib import ExitStack

    mission = load_mission(MISSIONS / "paper_obstacles.yaml")
    ports = {"ardupilot": free_port(), "px4": free_port()}
    with ExitStack() as stack:
        for autopilot, port in ports.items():
            stack.enter_context(simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", "8", "--gps-delay", "1",
                                          "--autopilot", autopilot))

        def both(args) -> dict:
            procs = {a: subprocess.Popen([*CLI, "fence", *args(a)], cwd=ROOT, stdout=subprocess.PIPE,
                                         stderr=subprocess.STDOUT, text=True) for a in ports}
            return {a: (p.wait(60), p.stdout.read()) for a, p in procs.items()}

        up = both(lambda a: ("upload", str(MISSIONS / "paper_obstacles.yaml"), "--connect", f"udpin:127.0.0.1:{ports[a]}"))
        down = both(lambda a: ("download", "--connect", f"udpin:127.0.0.1:{ports[a]}", "-o", str(tmp_path / f"{a}.plan")))
    for autopilot in ports:
        assert up[autopilot][0] == 0, up[autopilot][1]
        assert "fence written and read back: 3 exclusion circle(s), 0 polygon(s), 1 inclusion circle(s)" in up[autopilot][1]
        assert down[autopilot][0] == 0, down[autopilot][1]
        got = read_plan(tmp_path / f"{autopilot}.plan", HOME)  # the mission has no home: HOME_POSITION placed it
        assert len(got.obstacles) == 3
        for a, b in zip(mission.obstacles, got.obstacles):
            assert math.dist(a.centre_enu_m, b.centre_enu_m) < 0.02 and a.radius_m == pytest.approx(b.radius_m)
        assert got.fence.radius_m == pytest.approx(mission.limits.fence.radius_m, abs=0.01)


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is not installed in this environment")
def test_a_fence_mavproxy_uploads_gives_the_obstacles_and_an_inclusion_polygon_the_fence(tmp_path):
    """MAVProxy's ``fence load FILE`` (a QGC WPL 110 file of fence items), typed once it has heard
    the vehicle; then ``companion check --obstacles-from-fence`` reads it from the autopilot."""
    square = [(-90, -90), (-90, 110), (100, 110), (100, -90)]  # (north, east): home 90 m from its nearest edge
    lines = ["QGC WPL 110"]
    for k, (n, e) in enumerate(square):
        p = geodetic_from_ned((n, e, 0.0), HOME)
        lines.append(f"{k}\t0\t0\t5001\t4\t0\t0\t0\t{p.lat_deg:.7f}\t{p.lon_deg:.7f}\t0\t1")
    p = geodetic_from_ned((30.0, 40.0, 0.0), HOME)
    lines.append(f"4\t0\t0\t5004\t3\t0\t0\t0\t{p.lat_deg:.7f}\t{p.lon_deg:.7f}\t0\t1")
    fence_file = tmp_path / "fence.txt"
    fence_file.write_text("\n".join(lines) + "\n")
    p_companion, p_gcs = free_port(), free_port()
    with simulator("--listen", f"udpout:127.0.0.1:{p_companion}", "--listen", f"udpout:127.0.0.1:{p_gcs}", "--speed", "8", "--gps-delay", "1"):
        log = tmp_path / "mavproxy.out"
        mavproxy = subprocess.Popen([str(MAVPROXY), "--master", f"udpin:127.0.0.1:{p_gcs}"], cwd=tmp_path,
                                    stdin=subprocess.PIPE, stdout=open(log, "w"), stderr=subprocess.STDOUT, text=True)
        try:  # a load typed before MAVProxy has met the vehicle is lost when it does: wait for it
            assert wait_for(lambda: "fence present" in log.read_text(errors="replace"), 30), log.read_text()
            mavproxy.stdin.write(f"fence load {fence_file}\n")
            mavproxy.stdin.flush()
            assert wait_for(lambda: "Sent all 5 fence items" in log.read_text(errors="replace"), 20), log.read_text()
            check = cli("check", str(MISSIONS / "paper_circle.yaml"), "--connect", f"udpin:127.0.0.1:{p_companion}",
                        "--obstacles-from-fence", timeout_s=120)
        finally:
            mavproxy.kill()  # (MAVProxy's own threads outlive a SIGTERM)
            mavproxy.wait(10)
    assert check.returncode == 0, check.stdout + check.stderr
    assert "the autopilot's fence gives 1 obstacle(s) and a fence of 90.00 m" in check.stdout, check.stdout
    assert "inclusion polygon of 4 vertices: the fence is the circle around home inside it, radius 90.00 m" in check.stdout


def test_the_mavsdk_backend_is_refused_clearly():
    """MAVSDK's geofence plugin has no download (home outside an inclusion polygon and a zone too
    small are refused in the flight below and in tests/test_mission_protocol.py)."""
    run = cli("fly", str(MISSIONS / "paper_circle.yaml"), "--connect", "udpin:127.0.0.1:1", "--backend", "mavsdk",
              "--obstacles-from-fence")
    assert run.returncode == 2 and "--obstacles-from-fence with --backend mavsdk" in run.stderr
    assert "cannot download one" in run.stderr


@pytest.mark.slow
def test_flight_round_the_fences_zone_with_a_change_applied_and_a_bad_one_refused(tmp_path):
    """paper_circle (circle of centre (40, 30) m, radius 10 m) with its obstacle the autopilot's
    exclusion circle on the path at (40, 20) m, uploaded by a ground station before the flight; in
    flight the ground station moves it along the path to (47.07, 22.93) m (applied at the next sample), then uploads an
    inclusion polygon home lies outside (refused, the moved circle kept)."""
    mission = short_mission(tmp_path, MISSIONS / "paper_circle.yaml", end="end:\n  time_s: 38\n  action: hold")
    p_companion, p_gcs = free_port(), free_port()
    out = tmp_path / "companion.out"
    report = tmp_path / "r.json"
    with simulator("--listen", f"udpout:127.0.0.1:{p_companion}", "--listen", f"udpout:127.0.0.1:{p_gcs}",
                   "--lockstep", "--lockstep-link", "0", "--speed", "3", "--param", "GUID_OPTIONS=8",
                   log_path=tmp_path / "sim.out"):  # --speed: the take-off (no lockstep peer yet) at 3x
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_gcs}", source_system=255, source_component=190)
        conn.wait_heartbeat(timeout=20)
        assert gcs_upload_fence(conn, [(5003, 150, 0, 0), (5004, 2.5, 40, 20)]) == M.MAV_MISSION_ACCEPTED
        proc = companion("fly", str(mission), "--connect", f"udpin:127.0.0.1:{p_companion}", "--arm", "--takeoff",
                         "--obstacles-from-fence", "--fence-poll", "1", "--log-dir", str(tmp_path / "logs"),
                         "--report", str(report), "-q", log_path=out)
        try:
            assert wait_for(lambda: out.exists() and "-> follow" in out.read_text(), 90), out.read_text()
            assert "obstacles from the autopilot's fence: 1 exclusion circle(s), 0 polygon(s), 1 inclusion circle(s)" \
                in out.read_text()
            assert gcs_upload_fence(conn, [(5003, 150, 0, 0), (5004, 2.5, 47.07, 22.93)]) == M.MAV_MISSION_ACCEPTED
            assert wait_for(lambda: re.search(r"mission changed( at t = [0-9.]+ s)?: the autopilot's fence changed", out.read_text()), 20), out.read_text()
            away = [(5001, 3, e, n) for e, n in ((200, 200), (300, 200), (250, 300))]
            assert gcs_upload_fence(conn, away) == M.MAV_MISSION_ACCEPTED
            assert wait_for(lambda: "cannot be flown" in out.read_text(), 20), out.read_text()
            proc.wait(180)
        finally:
            stop(proc)
    import json

    r = json.loads(report.read_text())
    text = out.read_text()
    assert r["status"] == "completed", text[-3000:]
    fence_changes = [c for c in r["changes"] if c["source"] == "the autopilot's fence"]
    assert [c["accepted"] for c in fence_changes] == [True, False]
    assert "home lies outside this inclusion polygon" in fence_changes[1]["what"]
    assert "the obstacles flown stay as they were" in text
    assert r["min_clearance_m"] > 0.0  # never inside the (moved) zone
