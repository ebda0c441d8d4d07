"""How fast the MAVLink simulator runs, and how exact its telemetry rates are.

Run:  python bench/sim_bench.py            (prints the JSON of :func:`run`)

``sim_realtime_factor.lockstep``  simulated seconds per wall second of ``python -m sim --lockstep``
    flown by a minimal companion over loopback UDP: the companion asks ATTITUDE and
    LOCAL_POSITION_NED at 50 Hz (the frame rate), parses every frame's datagram with pymavlink and
    answers it with one SET_ATTITUDE_TARGET (hovering in GUIDED after a take-off).  Measured over
    the hover only, start-up excluded; the two processes share one CPU (see ``_pin_together``).
    Target >= 100.
``sim_realtime_factor.max_speed`` the same vehicle hovering under ``--speed max`` (free running),
    with a ground station receiving the 50 Hz telemetry.
``telemetry_rate_error_pct``      real time (``--speed 1``): ATTITUDE at 100 Hz, LOCAL_POSITION_NED
    at 50 Hz, GLOBAL_POSITION_INT at 10 Hz and SYS_STATUS at 2 Hz requested with
    MAV_CMD_SET_MESSAGE_INTERVAL; the achieved rate of each is (n - 1) / (t_last - t_first) of the
    wall-clock arrival times over 4 s; the number is the worst |achieved / requested - 1| in
    percent.  Target <= 5.

Both processes share this machine's CPUs; the numbers depend on it (and on what else runs).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

M = mavlink2
ROOT = Path(__file__).resolve().parent.parent


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "sim", "-q", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    n = args.count("--listen")
    seen = 0
    while seen < n:  # the link lines say it is up
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("the simulator did not start")
        seen += line.startswith("link ")
    return proc


def _pin_together(proc: subprocess.Popen) -> set[int] | None:
    """Run this process and the simulator on one CPU; returns this process's previous CPU set
    (to restore).  In lockstep they take turns anyway; on separate CPUs every turn costs a
    cross-CPU wake-up, which on a virtual machine (this one: Firecracker, vCPUs that halt at once
    when idle) costs about as much as a frame's work."""
    try:
        before = os.sched_getaffinity(0)
        cpu = min(before)
        os.sched_setaffinity(0, {cpu})
        os.sched_setaffinity(proc.pid, {cpu})
        return before
    except (AttributeError, OSError):
        return None


def stop_process(proc: subprocess.Popen) -> None:
    """SIGINT (the simulator and the companion shut down cleanly on it), then kill after 10 s."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class _Peer:
    def __init__(self, port: int, sysid: int = 1, compid: int = 191) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(10.0)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.addr = None

    def recv(self) -> list:
        data, self.addr = self.sock.recvfrom(65536)
        return self.mav.parse_buffer(data) or []

    def send(self, *msgs) -> None:
        self.sock.sendto(b"".join(m.pack(self.mav) for m in msgs), self.addr)

    def cmd(self, command: int, *p: float):
        p = list(p) + [0.0] * (7 - len(p))
        return self.mav.command_long_encode(1, 1, command, 0, *p)

    def close(self) -> None:
        self.sock.close()


def _fly_and_hover(peer: _Peer, hover_frames: int, answer: bool) -> tuple[float, float]:
    """Take off to 5 m in GUIDED (commands in the answers), then hover ``hover_frames`` frames.
    Returns (simulated seconds, wall seconds) of the hover."""
    peer.recv()
    peer.send(peer.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
              peer.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20000),
              peer.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000))
    stage, n, t0_sim, t0_wall = "fix", 0, 0, 0.0
    level = [1.0, 0.0, 0.0, 0.0]
    while True:
        msgs = peer.recv()
        att = [m for m in msgs if m.get_type() == "ATTITUDE"]
        if not att:
            continue  # a COMMAND_ACK between frames
        lpn = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
        reply = []
        if stage == "fix" and lpn:
            reply, stage = [peer.cmd(M.MAV_CMD_DO_SET_MODE, 1, 4)], "arm"
        elif stage == "arm":
            reply, stage = [peer.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)], "takeoff"
        elif stage == "takeoff":
            reply, stage = [peer.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)], "climb"
        elif stage == "climb" and lpn and lpn[-1].z < -4.95:
            stage, t0_sim, t0_wall = "hover", att[-1].time_boot_ms, time.perf_counter()
        if stage == "hover":
            reply = [peer.mav.set_attitude_target_encode(att[-1].time_boot_ms, 1, 1, 7, level, 0, 0, 0, 0.5)]
            n += 1
            if n >= hover_frames:
                return (att[-1].time_boot_ms - t0_sim) / 1000.0, time.perf_counter() - t0_wall
        if answer or reply or stage != "hover":
            peer.send(*(reply or [peer.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)]))


def lockstep_factor(hover_frames: int = 3000) -> float:
    port = free_udp_port()
    proc = _start("--listen", f"udpout:127.0.0.1:{port}", "--lockstep", "--lockstep-link", "0", "--gps-delay", "1")
    before = _pin_together(proc)
    peer = _Peer(port)
    try:
        sim_s, wall_s = _fly_and_hover(peer, hover_frames, answer=True)
    finally:
        peer.close()
        stop_process(proc)
        if before:
            os.sched_setaffinity(0, before)
    return sim_s / wall_s


def max_speed_factor(hover_s: float = 60.0) -> float:
    """Free running: a companion takes off, then streams nothing more (GUIDED holds); a ground
    station link receives the 50 Hz telemetry; the factor is measured over ``hover_s`` simulated."""
    port = free_udp_port()
    proc = _start("--listen", f"udpout:127.0.0.1:{port}", "--speed", "max", "--gps-delay", "1",
                  "--param", "DISARM_DELAY=0")
    peer = _Peer(port)
    try:
        peer.recv()
        peer.send(peer.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20000),
                  peer.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000),
                  peer.cmd(M.MAV_CMD_DO_SET_MODE, 1, 4))
        armed = False
        t0 = None
        while True:
            msgs = peer.recv()
            for m in msgs:
                if m.get_type() == "GPS_RAW_INT" and m.fix_type >= 3 and not armed:
                    peer.send(peer.cmd(M.MAV_CMD_DO_SET_MODE, 1, 4), peer.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                              peer.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0))
                    armed = True
                if m.get_type() == "ATTITUDE" and armed:
                    if t0 is None:
                        t0 = (m.time_boot_ms, time.perf_counter())
                    elif m.time_boot_ms - t0[0] >= hover_s * 1000:
                        return (m.time_boot_ms - t0[0]) / 1000.0 / (time.perf_counter() - t0[1])
    finally:
        peer.close()
        stop_process(proc)


def telemetry_rate_error_pct(seconds: float = 4.0) -> tuple[float, dict]:
    port = free_udp_port()
    proc = _start("--listen", f"udpout:127.0.0.1:{port}", "--speed", "1", "--gps-delay", "0")
    peer = _Peer(port)
    wanted = {M.MAVLINK_MSG_ID_ATTITUDE: 100.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
              M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0, M.MAVLINK_MSG_ID_SYS_STATUS: 2.0}
    names = {M.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE", M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
             M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS"}
    try:
        peer.recv()
        peer.send(*[peer.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / hz) for mid, hz in wanted.items()])
        settle = time.perf_counter() + 0.5
        while time.perf_counter() < settle:
            peer.recv()
        arrivals: dict[str, list[float]] = {n: [] for n in names.values()}
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            msgs = peer.recv()
            t = time.perf_counter()
            for m in msgs:
                if m.get_type() in arrivals:
                    arrivals[m.get_type()].append(t)
    finally:
        peer.close()
        stop_process(proc)
    achieved = {}
    worst = 0.0
    for mid, hz in wanted.items():
        ts = arrivals[names[mid]]
        rate = (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 else 0.0
        achieved[names[mid]] = round(rate, 3)
        worst = max(worst, abs(rate / hz - 1.0) * 100.0)
    return worst, achieved


def run(quick: bool = False) -> dict:
    """{"sim_realtime_factor": {"lockstep": X, "max_speed": Y}, "telemetry_rate_error_pct": Z}
    (plus the achieved rates, for the record); ``quick``: shorter runs (a smoke test)."""
    lock = lockstep_factor(1000 if quick else 3000)
    free = max_speed_factor(20.0 if quick else 60.0)
    err, rates = telemetry_rate_error_pct(2.0 if quick else 4.0)
    return {
        "sim_realtime_factor": {"lockstep": round(lock, 1), "max_speed": round(free, 1)},
        "telemetry_rate_error_pct": round(err, 3),
        "telemetry_rates_hz": rates,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
