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


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
