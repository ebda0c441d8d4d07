"""Convergence onto each closed path, flown offline, as the README's table.

    python bench/paths.py            # a markdown table on stdout
    python bench/paths.py --json     # the same figures as JSON

Each row is one ``companion simulate`` run (:func:`companion.app.simulate.simulate`) of a shipped
mission: ``paper_circle`` (the paper's Sec. 6.1, for comparison), ``polygon_rounded`` and
``ellipse`` (and the polygon with wider corners, ``corner_radius_m`` 4 m instead of the default
1.42 m), each without its obstacles (``bare``: convergence onto the path, as the paper reports
it for the circle) and with them, in paper and autopilot fidelity.  The columns:

* converged: the time from engagement after which the distance to the path stays under 0.1 m
  (``never``: it does not stay under it to the end);
* cross-track: over the last lap flown (its length over the mission's speed, up to the end), the
  RMS and the largest distance to the path;
* speed error: RMS and largest |[e_x', e_y']| of the law over that last lap;
* laps flown, and the closest approach to an obstacle's real wall (``-`` without obstacles).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from companion.app.simulate import SimulationSetup, simulate  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from companion.mission.report import settled_time  # noqa: E402

MISSIONS = ("paper_circle", "polygon_rounded", "ellipse")
CONVERGED_M = 0.1


def run(name: str, fidelity: str, bare: bool, corner_radius_m: float | None = None) -> dict:
    mission = load_mission(ROOT / "missions" / f"{name}.yaml")
    if bare:
        mission = dataclasses.replace(mission, obstacles=())
    if corner_radius_m is not None:
        mission = dataclasses.replace(mission, path=dataclasses.replace(mission.path, corner_radius_m=corner_radius_m))
    result = simulate(mission, SimulationSetup(fidelity=fidelity, record_rows=False))
    flown, report = result.flown, result.report
    t = flown["t_s"] - flown["t_s"][0]
    err, speed_err = flown["path_error_m"], flown["speed_error_m_s"]
    last = t >= t[-1] - mission.path.length_m() / mission.speed_m_s
    converged = settled_time(t, err, CONVERGED_M)
    return {
        "mission": name + ("" if corner_radius_m is None else f" (corner_radius_m {corner_radius_m:g})"),
        "obstacles": "none" if bare else str(len(mission.obstacles)), "fidelity": fidelity,
        "length_m": round(mission.path.length_m(), 2),
        "converged_s": None if converged is None else round(converged, 2),
        "cross_track_rms_m": round(float(np.sqrt(np.mean(err[last] ** 2))), 4),
        "cross_track_max_m": round(float(err[last].max()), 4),
        "speed_error_rms_m_s": round(float(np.sqrt(np.mean(speed_err[last] ** 2))), 4),
        "speed_error_max_m_s": round(float(speed_err[last].max()), 4),
        "laps": report["laps"], "status": report["status"],
        "min_clearance_m": None if bare else report["min_clearance_m"],
    }


COLUMNS = [
    ("mission", "path"), ("obstacles", "obstacles"), ("fidelity", "fidelity"), ("length_m", "length (m)"),
    ("converged_s", "within 0.1 m from (s)"), ("cross_track_rms_m", "last lap: cross-track RMS (m)"),
    ("cross_track_max_m", "max (m)"), ("speed_error_rms_m_s", "speed err. RMS (m/s)"),
    ("speed_error_max_m_s", "max (m/s)"), ("laps", "laps"), ("min_clearance_m", "closest obstacle (m)"),
    ("status", "status"),
]


def _cell(value) -> str:
    if value is None:
        return "-"
    return f"{value:g}" if isinstance(value, float) else str(value)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    rows = [run(name, fidelity, bare) for name in MISSIONS for bare in (True, False) for fidelity in ("paper", "autopilot")
            if not (name == "paper_circle" and not bare)]
    # the polygon's corners at the default (the least radius the lean limit allows) and wider
    rows[4:4] = [run("polygon_rounded", fidelity, True, 4.0) for fidelity in ("paper", "autopilot")]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print("| " + " | ".join(title for _, title in COLUMNS) + " |")
    print("|" + "|".join("---" for _ in COLUMNS) + "|")
    for r in rows:
        print("| " + " | ".join(_cell(r[k]) for k, _ in COLUMNS) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
