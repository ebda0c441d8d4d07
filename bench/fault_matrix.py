"""The link-fault matrix: each paper mission flown by ``companion fly`` against ``flowpilot-sim``
with one fault on the companion's link, in lockstep, and what became of the flight.

    python bench/fault_matrix.py [--missions paper_circle ...] [--rows loss5 ...] [--out DIR]

Each flight: ``flowpilot-sim --lockstep --fault 0:SPEC`` (the fault on both directions of the
companion's link unless the row says ``in:``/``out:``) and ``companion fly MISSION --arm --takeoff
--handback-timeout 10``.  Lockstep paces by the companion's answers; a frame whose telemetry the
link lost or holds back leaves the companion nothing to answer and lasts its own 20 ms of wall
time (:mod:`sim.runner`), so an outage lasts as long for the companion's wall-clock failsafe
timers as for the vehicle.  Blackouts start at 30 s of vehicle time (every mission is following
by then).

Per flight, from the report and the tlog: the outcome (completed, or the failsafe's reason), the
time from the last packet before the fault to the failsafe's mode command (wall seconds, the
companion's clock), SET_ATTITUDE_TARGETs sent after that command (must be 0), the flight figures
(laps, closest approach to a wall, speed-error p95 after 10 s, largest tilt), the companion's
link counters (packets received, sequence gaps where the report has them) and the mode the
vehicle ended in.  Prints a Markdown table (the README's) and writes ``matrix.jsonl`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sim_bench import free_udp_port, stop_process  # noqa: E402 - bench/ is on the path when run as a script

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
BLACKOUT_AT_S = 30.0

ROWS = {  # name: (fault spec on link 0, what it stands for)
    "none": (None, "no fault"),
    "loss5": ("loss=5", "5 % loss each way"),
    "loss20": ("loss=20", "20 % loss each way"),
    "loss50": ("loss=50", "50 % loss each way"),
    "lat50": ("latency=50,jitter=10", "50 ms latency, 10 ms jitter each way"),
    "lat200": ("latency=200,jitter=50", "200 ms latency, 50 ms jitter each way"),
    "blackout0.3": (f"blackout=0.3@{BLACKOUT_AT_S:g}", "0.3 s blackout"),
    "blackout1": (f"blackout=1@{BLACKOUT_AT_S:g}", "1 s blackout"),
    "blackout5": (f"blackout=5@{BLACKOUT_AT_S:g}", "5 s blackout"),
    "corrupt": ("corrupt=1e-4", "1e-4 of the bytes corrupted"),
    "radio57600": ("bandwidth=5760", "57600 baud (5,760 bytes/s) each way, telemetry at 50 Hz"),
}
MISSIONS = ("paper_circle", "paper_obstacles", "paper_experiment")
MODES = {3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 0: "STABILIZE"}


def _tlog_figures(path: Path, failsafe: bool) -> dict:
    """From the companion's tlog: failsafe timing and setpoints after it (None where no failsafe)."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    packets = []
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            out = msg.get_srcComponent() == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
            packets.append((msg._timestamp, "out" if out else "in", msg))
    following = [t for t, d, m in packets if d == "out" and m.get_type() == "SET_ATTITUDE_TARGET"]
    modes = [t for t, d, m in packets if d == "out" and m.get_type() == "COMMAND_LONG"
             and m.command == mavlink.MAV_CMD_DO_SET_MODE and following and t > following[0]]
    # the link as the tlog saw it: the autopilot's packets received and the ones its sequence
    # numbers say were lost (a gap of k is k lost; a step back, a duplicate or reordering, none)
    received = lost = 0
    last_seq = None
    for _, d, m in packets:
        if d != "in" or m.get_srcComponent() != 1:
            continue
        seq = m.get_seq()
        if last_seq is not None:
            gap = (seq - last_seq - 1) % 256
            lost += gap if gap < 128 else 0
        if last_seq is None or (seq - last_seq) % 256 < 128:
            last_seq = seq
        received += 1
    figures = {"setpoints": len(following), "t_fault_to_failsafe_s": None, "setpoints_after_failsafe": None,
               "autopilot_packets": received, "autopilot_lost_pct": round(100.0 * lost / max(received + lost, 1), 1)}
    if failsafe and modes:  # (the time from the fault is the README's for blackouts: a fault with a start)
        t_mode = modes[0]
        t_last = max((t for t, d, m in packets if d == "in" and t < t_mode), default=t_mode)
        figures["t_fault_to_failsafe_s"] = round(t_mode - t_last, 3)
        figures["setpoints_after_failsafe"] = sum(1 for t in following if t > t_mode)
    return figures


def fly(mission: str, row: str, out_dir: Path, timeout_s: float = 400.0) -> dict:
    spec, _ = ROWS[row]
    port = free_udp_port()
    work = out_dir / f"{mission}-{row}"
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim_args = [PYTHON, "-m", "sim", "--listen", f"udpout:127.0.0.1:{port}", "--lockstep", "--seed", "1",
                "--param", "GUID_OPTIONS=8"] + (["--fault", f"0:{spec}"] if spec else [])
    t0 = time.monotonic()
    with open(work / "sim.out", "w") as sim_out, open(work / "companion.out", "w") as comp_out:
        sim = subprocess.Popen(sim_args, cwd=ROOT, env=env, stdout=sim_out, stderr=subprocess.STDOUT)
        try:
            comp = subprocess.Popen(
                [PYTHON, "-m", "companion.app.cli", "fly", str(ROOT / "missions" / f"{mission}.yaml"),
                 "--connect", f"udpin:127.0.0.1:{port}", "--arm", "--takeoff", "--handback-timeout", "10",
                 "--log-dir", str(work / "logs"), "--report", str(work / "report.json"), "-q"],
                cwd=ROOT, env=env, stdout=comp_out, stderr=subprocess.STDOUT)
            try:
                comp.wait(timeout_s)
            except subprocess.TimeoutExpired:
                pass
            stop_process(comp)
        finally:
            stop_process(sim)
    wall_s = time.monotonic() - t0
    report = json.loads((work / "report.json").read_text()) if (work / "report.json").exists() else {}
    sim_text = (work / "sim.out").read_text()
    status_lines = re.findall(r"INFO: (\w+)\s+(ARMED|disarmed)\s", sim_text)
    tlogs = sorted((work / "logs").glob("*.tlog"))
    result = {
        "mission": mission, "row": row, "fault": spec or "-", "exit_code": comp.returncode,
        "status": report.get("status", "no report"), "failsafe": report.get("failsafe"),
        "laps": report.get("laps"), "min_clearance_m": report.get("min_clearance_m"),
        "speed_error_p95_m_s": report.get("speed_error_p95_after_10s_m_s"),
        "max_tilt_deg": report.get("max_tilt_deg"), "link": report.get("link"),
        "vehicle_mode_at_end": status_lines[-1][0] if status_lines else None, "wall_s": round(wall_s, 1),
    }
    result.update(_tlog_figures(tlogs[-1], bool(report.get("failsafe"))) if tlogs else {})
    return result


def _cell(value, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def table(results: list[dict]) -> str:
    head = ("| mission | fault | outcome | fault to failsafe (s) | setpoints after it | telemetry lost (%) | laps "
            "| closest wall (m) | speed err p95 (m/s) | max tilt (deg) | vehicle ends in |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in results:
        outcome = r["status"] if not r["failsafe"] else f"failsafe: {r['failsafe'].split(':')[0]}"
        to_failsafe = r.get("t_fault_to_failsafe_s") if r["row"].startswith("blackout") else None
        lines.append(f"| {r['mission']} | {ROWS[r['row']][1]} | {outcome} | {_cell(to_failsafe)} "
                     f"| {_cell(r.get('setpoints_after_failsafe'))} | {_cell(r.get('autopilot_lost_pct'), 1)} | {_cell(r['laps'])} | {_cell(r['min_clearance_m'])} "
                     f"| {_cell(r['speed_error_p95_m_s'], 3)} | {_cell(r['max_tilt_deg'], 1)} | {r['vehicle_mode_at_end'] or '-'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--missions", nargs="+", default=list(MISSIONS), choices=MISSIONS)
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    p.add_argument("--out", type=Path, default=None, help="keep every flight's logs here (default: a temporary folder)")
    args = p.parse_args(argv)
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="fault-matrix-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    with open(out_dir / "matrix.jsonl", "w") as jl:
        for mission in args.missions:
            for row in args.rows:
                r = fly(mission, row, out_dir)
                results.append(r)
                jl.write(json.dumps(r) + "\n")
                jl.flush()
                print(f"{mission} {row}: {r['status']} {r['failsafe'] or ''} ({r['wall_s']} s)", file=sys.stderr, flush=True)
    print(table(results))
    print(f"\nlogs: {out_dir}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
