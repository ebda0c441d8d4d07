"""Helpers for the simulator tests: an in-memory MAVLink client wired to a sans-I/O
:class:`sim.mavlink.MavlinkVehicle` (as h11's tests pair two endpoints), and a subprocess
runner for ``python -m sim`` on real sockets."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.mavlink import MavlinkVehicle
from tests.harness import free_port  # noqa: F401  (the simulator tests import it from here)

M = mavlink2
REPO = Path(__file__).resolve().parents[1]
PY = sys.executable


class MemClient:
    """A pymavlink MAVLink endpoint (its own parser and encoder, no I/O) on one link."""

    def __init__(self, sim: MavlinkVehicle, name: str = "mem", sysid: int = 255, compid: int = 190,
                 datagram: bool = True) -> None:
        self.sim = sim
        self.link = sim.add_link(name, datagram=datagram)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.inbox: list = []

    def collect(self) -> None:
        for chunk in self.sim.data_to_send(self.link):
            self.inbox.extend(self.mav.parse_buffer(chunk) or [])

    def send(self, msg) -> None:
        self.send_raw(msg.pack(self.mav))

    def send_raw(self, data: bytes) -> None:
        self.sim.receive(self.link, data)
        self.collect()

    def take(self, mtype: str) -> list:
        """The received messages of one type (removed from the inbox), after collecting what
        the simulator queued for this link."""
        self.collect()
        out = [m for m in self.inbox if m.get_type() == mtype]
        self.inbox = [m for m in self.inbox if m.get_type() != mtype]
        return out

    def command(self, command: int, *params: float, target_system: int = 1):
        """COMMAND_LONG; returns its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.inbox.clear()
        self.send(self.mav.command_long_encode(target_system, 1, command, 0, *p))
        acks = [m for m in self.take("COMMAND_ACK") if m.command == command]
        assert len(acks) == 1, f"expected one COMMAND_ACK for {command}, got {acks}"
        return acks[0]

    def texts(self) -> list[str]:
        return [m.text for m in self.take("STATUSTEXT")]


def run_frames(sim: MavlinkVehicle, seconds: float, *clients: MemClient) -> None:
    """Advance ``seconds`` of simulated time frame by frame, collecting every client's output."""
    end = sim.vehicle.time_s + seconds - 1e-9
    while sim.vehicle.time_s < end:
        sim.step_frame()
        for c in clients:
            c.collect()


class SimProcess:
    """``python -m sim ARGS`` as a subprocess; stops it with SIGINT on exit and checks it
    exited cleanly."""

    def __init__(self, *args: str, env: dict | None = None) -> None:
        self.args = [PY, "-m", "sim", *args]
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
        self.proc: subprocess.Popen | None = None
        self.stdout_lines: list[str] = []

    def __enter__(self) -> "SimProcess":
        self.proc = subprocess.Popen(self.args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=self.env)
        # wait for the link lines
        n_links = max(1, self.args.count("--listen"))
        deadline = time.monotonic() + 30.0
        while sum(1 for l in self.stdout_lines if l.startswith("link ")) < n_links:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError(f"simulator did not start: {self.proc.poll()} {self.stderr_tail()}")
            line = self.proc.stdout.readline()
            if line:
                self.stdout_lines.append(line.rstrip("\n"))
        return self

    def stderr_tail(self) -> str:
        return ""

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> tuple[int, str]:
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=timeout)
        self.stdout_lines.extend(out.splitlines())
        self.stderr = err
        return self.proc.returncode, err

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.stop()
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()


def from_vehicle(m) -> bool:
    """Whether a message is the simulated vehicle's own (system 1, the autopilot component), not
    one the simulator routed from a client on another link."""
    return m.get_srcSystem() == 1 and m.get_srcComponent() == 1


def wait_for(conn, mtype: str, cond=lambda m: True, timeout: float = 10.0):
    """The first message of ``mtype`` from a pymavlink connection satisfying ``cond``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=mtype, blocking=True, timeout=0.2)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {mtype} satisfying the condition within {timeout} s")


class LockstepPeer:
    """A minimal companion on a UDP socket for a ``--lockstep`` simulator: it answers every
    frame (each datagram that carries an ATTITUDE, which the peer asks at 50 Hz, the frame rate)
    with exactly one datagram, which keeps the run deterministic."""

    def __init__(self, port: int, sysid: int = 1, compid: int = 191) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(10.0)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.sim_addr = None
        self.received: list = []

    def first_contact(self, *msgs) -> None:
        """Wait for the simulator's first heartbeat, then send the first message(s)."""
        while self.sim_addr is None:
            data, addr = self.sock.recvfrom(65536)
            self.sim_addr = addr
        self.answer(*msgs)

    def frame(self) -> list:
        """The messages up to and including the next frame's telemetry (an ATTITUDE)."""
        out = []
        while True:
            data, addr = self.sock.recvfrom(65536)
            msgs = self.mav.parse_buffer(data) or []
            out.extend(msgs)
            if any(m.get_type() == "ATTITUDE" for m in msgs):
                self.received.extend(out)
                return out

    def answer(self, *msgs) -> None:
        if not msgs:
            msgs = (self.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),)
        self.sock.sendto(b"".join(m.pack(self.mav) for m in msgs), self.sim_addr)

    def command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        return self.mav.command_long_encode(1, 1, command, 0, *p)

    def close(self) -> None:
        self.sock.close()


def latest(conn, mtype: str, timeout: float = 5.0):
    """The newest message of ``mtype`` a pymavlink connection has (what is queued is skipped)."""
    m = wait_for(conn, mtype, timeout=timeout)
    while (n := conn.recv_match(type=mtype, blocking=False)) is not None:
        m = n
    return m
