"""Companion benchmarks: the app flying against the simulator over loopback UDP.

    python bench/companion_bench.py        # prints the JSON section bench/run.py merges

``latency_ms``                  per backend ("pymavlink", "mavsdk"): median and p99 of the time
                                from a telemetry sample's last byte read by the companion to its
                                setpoint handed to the socket (measured inside the companion, one
                                value per control tick of a 20 s follow phase, simulator at 4x)
``closed_loop_realtime_factor`` simulated seconds per wall second while following, in a
                                ``--lockstep`` flight of paper_obstacles (the simulator waits for
                                each setpoint before the next 20 ms frame)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.harness import fly, free_port, short_mission, simulator  # noqa: E402


def _flight(mission: Path, backend: str, sim_args: tuple[str, ...], tmp: Path) -> dict:
    port = free_port()
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--param", "GUID_OPTIONS=8", *sim_args):
        rc, report, out = fly(mission, f"udpin:127.0.0.1:{port}", tmp, "--arm", "--takeoff", "--backend", backend)
    if report.get("status") != "completed":
        raise RuntimeError(f"{backend} flight did not complete: {report.get('status')}\n{out[-2000:]}")
    return report


def _follow_wall_s(tlog: Path) -> float:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    times = []
    while True:
        msg = conn.recv_match(type="SET_ATTITUDE_TARGET")
        if msg is None:
            break
        times.append(msg._timestamp)
    return times[-1] - times[0]


def run(quick: bool = False) -> dict:
    out: dict = {"latency_ms": {}}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        follow_s = 10 if quick else 20
        mission = short_mission(tmp, ROOT / "missions" / "paper_circle.yaml", end=f"end:\n  time_s: {follow_s}\n  action: hold")
        for backend in ("pymavlink", "mavsdk"):
            run_dir = tmp / backend
            run_dir.mkdir()
            try:
                report = _flight(mission, backend, ("--speed", "4"), run_dir)
                out["latency_ms"][backend] = {k: report["latency_ms"][k] for k in ("median", "p99")}
            except (RuntimeError, KeyError, TypeError, subprocess.SubprocessError) as e:
                out["latency_ms"][backend] = {"error": str(e).splitlines()[0]}
        lock_dir = tmp / "lockstep"
        lock_dir.mkdir()
        obstacles = ROOT / "missions" / "paper_obstacles.yaml"
        mission = short_mission(lock_dir, obstacles, end="end:\n  time_s: 30\n  action: hold") if quick else obstacles
        report = _flight(mission, "pymavlink", ("--lockstep",), lock_dir)
        out["closed_loop_realtime_factor"] = round(report["duration_s"] / _follow_wall_s(Path(report["tlog"])), 1)
    return out


if __name__ == "__main__":
    started = time.perf_counter()
    result = run("--quick" in sys.argv)
    result["wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result, indent=2))
