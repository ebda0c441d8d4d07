"""Microseconds per call of the plant step (both command types) and the attitude controller.

Run:  python bench/plant_bench.py [n_calls]
Timings are from Python, dataclass wrapping included; the first call compiles (or loads the
numba cache) and is excluded.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from companion.core.frames import quat_from_euler
from sim.autopilot.attitude import AttitudeControllerParams, AttitudeControllerState, AttitudeTarget, attitude_control_step
from sim.physics.params import QuadParams
from sim.physics.plant import PlantState, RotorCommand, WrenchCommand, step

DT = 0.0025


def per_call_us(fn, n: int) -> float:
    fn()  # warm up
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def main(n: int = 20000) -> None:
    quad = QuadParams()
    atc = AttitudeControllerParams()
    hover = PlantState.hovering(quad, (0.0, 0.0, -100.0))
    rotor_cmd = RotorCommand(np.full(4, quad.hover_rotor_rad_s))
    wrench_cmd = WrenchCommand(quad.weight_n, (0.0, 0.0, 0.0))
    wind = np.array([1.0, 2.0, 0.0])
    target = AttitudeTarget(quat_from_euler(0.1, 0.0, 0.0), None, quad.hover_thrust_norm)

    box = {"s": hover, "c": AttitudeControllerState()}

    def plant_rotor():
        box["s"] = step(quad, hover, rotor_cmd, DT, wind)

    def plant_wrench():
        box["s"] = step(quad, hover, wrench_cmd, DT, wind)

    def controller():
        _, box["c"] = attitude_control_step(atc, quad, box["c"], hover, target, DT)

    def closed_loop():
        cmd, box["c"] = attitude_control_step(atc, quad, box["c"], box["s"], target, DT)
        box["s"] = step(quad, box["s"], cmd, DT)

    print(f"plant step, RotorCommand:     {per_call_us(plant_rotor, n):6.2f} us")
    print(f"plant step, WrenchCommand:    {per_call_us(plant_wrench, n):6.2f} us")
    print(f"attitude_control_step:        {per_call_us(controller, n):6.2f} us")
    box["s"], box["c"] = hover, AttitudeControllerState()
    print(f"controller + plant (one tick): {per_call_us(closed_loop, n):6.2f} us")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20000)
