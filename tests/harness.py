"""Processes for end-to-end tests: the simulator and the companion, on real loopback sockets."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable


_PORTS_PER_WORKER = 800


def _ephemeral_range() -> tuple[int, int]:
    try:
        low, high = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(low), int(high)
    except (OSError, ValueError):
        return 32768, 60999  # Linux's default


def _worker_index() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(worker[2:]) if worker[2:].isdigit() else 0


def _port_block() -> range:
    """This test process's own ports: outside the kernel's ephemeral range, one block per xdist worker.

    A port the kernel hands out for ``bind(("", 0))`` and that is then released can be handed to another
    process (a client socket of a test running beside this one) before the test's simulator or MAVProxy
    binds it. Ports below the ephemeral range are never handed out that way, and each worker keeps to its
    own block, so two tests never pick the same port.
    """
    low, _ = _ephemeral_range()
    base = 10000 if low > 10000 + 8 * _PORTS_PER_WORKER else 1024
    start = base + (_worker_index() % 8) * _PORTS_PER_WORKER
    return range(start, start + _PORTS_PER_WORKER)


_next_port = iter(())


def _bindable(port: int) -> bool:
    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port free for both UDP and TCP, from this worker's block (``kind`` is kept for callers)."""
    global _next_port
    for _ in range(2 * _PORTS_PER_WORKER):
        port = next(_next_port, None)
        if port is None:
            _next_port = iter(_port_block())
            continue
        if _bindable(port):
            return port
    raise RuntimeError(f"no free loopback port in {_port_block()}")


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@contextmanager
def simulator(*args: str, log_path: Path | None = None):
    """``python -m sim ARGS`` for the duration of the block; stopped with SIGINT, then killed."""
    out = open(log_path, "w") if log_path else subprocess.DEVNULL
    proc = subprocess.Popen([PYTHON, "-m", "sim", *args], cwd=ROOT, env=_env(), stdout=out, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        stop(proc)
        if log_path:
            out.close()


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def companion(*args: str, log_path: Path | None = None) -> subprocess.Popen:
    """``python -m companion.app.cli ARGS`` started (not waited for)."""
    out = open(log_path, "w") if log_path else subprocess.PIPE
    return subprocess.Popen([PYTHON, "-m", "companion.app.cli", *args], cwd=ROOT, env=_env(), stdout=out, stderr=subprocess.STDOUT, text=True)


def fly(mission: Path | str, connect: str, tmp: Path, *extra: str, timeout_s: float = 240.0) -> tuple[int, dict, str]:
    """Run ``companion fly`` to the end; returns (exit code, report, output)."""
    report = tmp / "report.json"
    log_path = tmp / "companion.out"
    proc = companion("fly", str(mission), "--connect", connect, "--report", str(report), "--log-dir", str(tmp / "logs"),
                     "-q", *extra, log_path=log_path)
    try:
        proc.wait(timeout_s)
    finally:
        stop(proc)
    output = log_path.read_text()
    data = json.loads(report.read_text()) if report.exists() else {}
    return proc.returncode, data, output


def wait_for(predicate, timeout_s: float, poll_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    return predicate()


def short_mission(tmp: Path, source: Path, **replace: str) -> Path:
    """A copy of a shipped mission with some top-level YAML blocks replaced (e.g. end), its obstacle
    file path made absolute."""
    text = source.read_text()
    text = text.replace("obstacles: obstacles_fig4.yaml", f"obstacles: {source.parent / 'obstacles_fig4.yaml'}")
    lines = text.splitlines()
    for key, block in replace.items():
        start = next(i for i, l in enumerate(lines) if l.startswith(f"{key}:"))
        end = start + 1
        while end < len(lines) and (lines[end].startswith(" ") or not lines[end].strip()):
            end += 1
        lines[start:end] = block.splitlines()
    out = tmp / source.name
    out.write_text("\n".join(lines) + "\n")
    return out


def session_with_autopilot(custom_mode: int = 4):
    """A companion MavlinkSession that has heard an ArduCopter's heartbeat (system 1, component
    1, ``custom_mode``), and that autopilot's encoder, for tests that feed the session messages."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from companion.mavlink.session import MavlinkSession

    session = MavlinkSession()
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    session.receive(ap.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0,
                                        custom_mode, 4).pack(ap))
    return session, ap
