"""The hard layouts of the README's "Any obstacle layout" section, flown offline with three fields.

    python bench/layout_cases.py [--fidelity autopilot|paper] [--autopilot ardupilot|px4]

Cases (start (0, 0), circle of radius 5 m centred 30 m east, 2 m/s, one lap):
  offset  one obstacle of radius 2 m centred 15 m east, offset north by -3..3 m (every 0.25 m);
  gap     two obstacles of radius 2 m, 15 m east, with a 1.5 m gap between their walls, the pair
          offset north by -3..3 m;
  near    one obstacle of radius 2 m on the approach, its wall 0.7..1.7 m outside the circle
          (every 0.25 m), offset north by -1, 0, 1 m.
Fields: ``published`` (eqs. 35-45 exactly), ``earlier`` (the vortex 1.5 and margin 0.5 of earlier
releases, nothing else), ``default`` (today's: margin 1 m, merging, braking).  Each flight is
``companion.app.simulate`` with its time cap; a failure is a collision or a flight that did not
complete its lap.  Prints one table row per case and field.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from companion.app.simulate import SimulationSetup, simulate  # noqa: E402
from companion.core.control import VehicleModel  # noqa: E402
from companion.core.field import CirclePath, FieldOptions, Obstacle  # noqa: E402
from companion.mission.model import EndCondition, Fence, Limits, Mission  # noqa: E402

FIELDS = {
    "published": FieldOptions.published(),
    "earlier": FieldOptions(vortex=1.5, margin_m=0.5),
    "default": FieldOptions.default(),
}
CIRCLE = CirclePath((30.0, 0.0), 5.0)


def cases() -> dict[str, list[tuple[float, tuple[Obstacle, ...]]]]:
    out: dict[str, list] = {"offset": [], "gap": [], "near": []}
    for north in np.arange(-3.0, 3.001, 0.25):
        out["offset"].append((north, (Obstacle((15.0, float(north)), 2.0),)))
        half = 2.0 + 0.75
        out["gap"].append((north, (Obstacle((15.0, float(north) + half), 2.0), Obstacle((15.0, float(north) - half), 2.0))))
    for wall in np.arange(0.7, 1.701, 0.25):
        for north in (-1.0, 0.0, 1.0):
            east = 30.0 - 5.0 - float(wall) - 2.0
            out["near"].append((wall, (Obstacle((east, north), 2.0),)))
    return out


def fly(args) -> tuple[str, str, bool, float]:
    case, field, obstacles, fidelity, autopilot = args
    mission = Mission(
        name=case, source="bench", path=CIRCLE, obstacles=obstacles, start_enu_m=(0.0, 0.0), altitude_m=10.0,
        vehicle=VehicleModel(drag_per_s=0.37, drag_quadratic_per_m=0.022),
        limits=Limits(fence=Fence(radius_m=200.0)), end=EndCondition(laps=1.0, time_s=None),
    )
    report = simulate(mission, SimulationSetup(fidelity=fidelity, autopilot=autopilot, field_options=FIELDS[field],
                                               record_rows=False)).report
    return case, field, report["status"] == "completed", float(report["min_clearance_m"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fidelity", default="autopilot", choices=("paper", "autopilot"))
    parser.add_argument("--autopilot", default="ardupilot", choices=("ardupilot", "px4"))
    args = parser.parse_args()
    jobs = [(case, field, obstacles, args.fidelity, args.autopilot)
            for case, items in cases().items() for field in FIELDS for _, obstacles in items]
    with multiprocessing.get_context("fork").Pool(os.cpu_count()) as pool:
        results = pool.map(fly, jobs, chunksize=2)
    print(f"fidelity {args.fidelity}, autopilot {args.autopilot}")
    print("| case | field | flights | failed (collided or lap not flown) | closest approach (m) |")
    print("|---|---|---|---|---|")
    for case in cases():
        for field in FIELDS:
            rows = [r for r in results if r[0] == case and r[1] == field]
            failed = sum(1 for r in rows if not r[2])
            print(f"| {case} | {field} | {len(rows)} | {failed} | {min(r[3] for r in rows):.2f} |")


if __name__ == "__main__":
    main()
