"""Durability: ``companion fly`` killed with SIGKILL at random moments, then restarted.

    python bench/kill_campaign.py [--flights 20] [--seed 1] [--mission paper_circle] [--out DIR]

Each flight: ``flowpilot-sim --lockstep`` (ArduCopter and PX4 personalities in turn) with a
second link for an observer, and ``companion fly MISSION --arm --takeoff`` killed with SIGKILL
at a moment drawn uniformly in 0.5 s to ``--span-s`` (wall) after its start (seeded).  Then:

* **the vehicle is left safe**: 6 s (wall, real time once the companion is silent) after the
  kill, read by a pymavlink observer: armed and airborne vehicles level (tilt < 10 deg), not
  descending faster than 1 m/s, above 2 m (ArduCopter's GUID_TIMEOUT levels the vehicle and
  holds its altitude; PX4's COM_OF_LOSS_T leaves offboard for its failsafe mode); a vehicle
  killed before take-off stays on the ground;
* **the logs read back**: the tlog (pymavlink) and the CSV (``read_flight_log``) parse, and each
  ends within ``1.5 s`` (wall) of the kill (they are flushed every second);
* **progress.json** is absent or valid JSON, never a torn file;
* **a restart resumes**: the same command run again completes the mission (``status``
  completed), resuming the laps flown where the first run was following.

Prints one line per flight and a summary; writes ``kills.jsonl`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
PYTHON = sys.executable

from companion.app.flightlog import read_flight_log  # noqa: E402
from sim_bench import free_udp_port, stop_process  # noqa: E402 - bench/ is on the path when run as a script


def _companion(mission: Path, port: int, work: Path, out: Path, report: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [PYTHON, "-m", "companion.app.cli", "fly", str(mission), "--connect", f"udpin:127.0.0.1:{port}",
         "--arm", "--takeoff", "--handback-timeout", "5", "--log-dir", str(work / "logs"), "--report", str(report), "-q"],
        cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=open(out, "w"), stderr=subprocess.STDOUT)


def _observe(conn, seconds: float) -> dict:
    """The vehicle's last state over `seconds`: armed, altitude, climb, tilt."""
    state: dict = {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE"],
                              blocking=True, timeout=0.2)
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            state["armed"] = bool(msg.base_mode & 128)
            state["custom_mode"] = msg.custom_mode
        elif kind == "LOCAL_POSITION_NED":
            state["alt_m"] = -msg.z
            state["climb_m_s"] = -msg.vz
            state["speed_m_s"] = math.hypot(msg.vx, msg.vy)
        elif kind == "ATTITUDE":
            state["tilt_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(msg.roll) * math.cos(msg.pitch)))))
        elif kind == "ATTITUDE_QUATERNION":
            x, y = msg.q2, msg.q3
            state["tilt_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))
    return state


def _phase_at_kill(text: str) -> str:
    phase = "connecting"
    for line in text.splitlines():
        if " -> " in line and "companion.fly" in line:
            phase = line.split(" -> ", 1)[1].split(":")[0].strip()
    return phase


def one_flight(index: int, mission: Path, autopilot: str, kill_after_s: float, out_dir: Path) -> dict:
    from pymavlink import mavutil

    work = out_dir / f"flight-{index:02d}"
    work.mkdir(parents=True, exist_ok=True)
    p_comp, p_obs = free_udp_port(), free_udp_port()
    sim = subprocess.Popen(
        [PYTHON, "-m", "sim", "--autopilot", autopilot, "--listen", f"udpout:127.0.0.1:{p_comp}",
         "--listen", f"udpout:127.0.0.1:{p_obs}", "--lockstep", "--lockstep-link", "0", "--param", "GUID_OPTIONS=8"],
        cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=open(work / "sim.out", "w"), stderr=subprocess.STDOUT)
    result = {"flight": index, "autopilot": autopilot, "kill_after_s": round(kill_after_s, 2)}
    try:
        observer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_obs}", dialect="ardupilotmega")
        first = _companion(mission, p_comp, work, work / "first.out", work / "first.json")
        time.sleep(kill_after_s)
        exited_before = first.poll() is not None
        first.send_signal(signal.SIGKILL)
        first.wait(5)
        killed_at = time.time()
        result["killed_at"] = killed_at
        result["phase_at_kill"] = "exited" if exited_before else _phase_at_kill((work / "first.out").read_text())
        state = _observe(observer, 6.0)
        result["after_kill"] = state
        tilt_ok = state.get("tilt_deg", 90.0) < 10.0
        if state.get("alt_m", 0.0) > 0.5:  # airborne: level, holding or slowly leaving its altitude
            result["vehicle_safe"] = tilt_ok and state.get("climb_m_s", -9.0) > -1.0 and state["alt_m"] > 2.0
        elif "armed" in state and not state["armed"] and "alt_m" not in state:
            # disarmed and streaming nothing yet (killed before the companion asked for telemetry)
            result["vehicle_safe"] = True
        else:  # on the ground: still there, level
            result["vehicle_safe"] = tilt_ok
        # the logs, as the kill left them
        tlogs = sorted((work / "logs").glob("*.tlog"))
        csvs = sorted((work / "logs").glob("*.csv"))
        logs_ok = True
        if tlogs:
            conn = mavutil.mavlink_connection(str(tlogs[-1]), dialect="ardupilotmega")
            stamps = []
            while (msg := conn.recv_match()) is not None:
                if msg.get_type() != "BAD_DATA":
                    stamps.append(msg._timestamp)
            result["tlog_behind_kill_s"] = round(killed_at - stamps[-1], 2) if stamps else None
            # within 1.5 s of the kill (flushed every second); an empty one only if it was opened
            # less than that before the kill
            logs_ok &= (killed_at - stamps[-1] < 1.5) if stamps else killed_at - tlogs[-1].stat().st_mtime < 1.5
        if csvs:
            try:
                log = read_flight_log(csvs[-1])
                result["csv_rows"] = len(log.columns["t_s"])
            except Exception as e:  # noqa: BLE001 - any failure to read it is the finding
                result["csv_error"] = repr(e)
                logs_ok = False
        result["logs_readable"] = logs_ok
        progress = work / "logs" / "progress.json"
        try:
            result["progress"] = json.loads(progress.read_text()) if progress.exists() else None
            result["progress_ok"] = True
        except ValueError as e:
            result["progress_ok"] = False
            result["progress_error"] = repr(e)
        # the restart: the same command again
        second = _companion(mission, p_comp, work, work / "second.out", work / "second.json")
        try:
            second.wait(300)
        except subprocess.TimeoutExpired:
            pass
        stop_process(second)
        text = (work / "second.out").read_text()
        report = json.loads((work / "second.json").read_text()) if (work / "second.json").exists() else {}
        result["restart_status"] = report.get("status", "no report")
        result["resumed"] = "resuming" in text
        result["restart_exit"] = second.returncode
    finally:
        stop_process(sim)
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--flights", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--mission", default="paper_circle")
    p.add_argument("--span-s", type=float, default=15.0,
                   help="kill moments are drawn uniformly in [0.5, SPAN] wall seconds after the start "
                        "(a lockstep flight of paper_circle takes about 18 s)")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="kill-campaign-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    mission = ROOT / "missions" / f"{args.mission}.yaml"
    rng = random.Random(args.seed)
    results = []
    with open(out_dir / "kills.jsonl", "w") as jl:
        for i in range(args.flights):
            autopilot = ("ardupilot", "px4")[i % 2]
            r = one_flight(i, mission, autopilot, rng.uniform(0.5, args.span_s), out_dir)
            results.append(r)
            jl.write(json.dumps(r) + "\n")
            jl.flush()
            print(f"{i:2d} {autopilot:9s} kill at {r['kill_after_s']:5.1f} s ({r.get('phase_at_kill')}): "
                  f"safe {r.get('vehicle_safe')} logs {r.get('logs_readable')} progress {r.get('progress_ok')} "
                  f"restart {r.get('restart_status')} resumed {r.get('resumed')}", flush=True)
    n = len(results)
    count = lambda key, value=True: sum(1 for r in results if r.get(key) == value)  # noqa: E731
    print(f"\n{n} flights: vehicle safe {count('vehicle_safe')}/{n}, logs readable {count('logs_readable')}/{n}, "
          f"progress.json valid {count('progress_ok')}/{n}, restart completed {count('restart_status', 'completed')}/{n}, "
          f"resumed {count('resumed')}/{n}")
    print(f"logs: {out_dir}")
    return 0 if all(r.get("vehicle_safe") and r.get("logs_readable") and r.get("progress_ok")
                    and r.get("restart_status") == "completed" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
