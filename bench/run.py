"""flowpilot benchmarks: prints one JSON object of figures.

    python bench/run.py [--quick] [--only KEY ...]

Keys
----
``tick_us``              median wall time of one control tick (field + its three derivatives +
                         the law, ``companion.core.control.control_step``) by obstacle count "0", "3",
                         "10", "100", microseconds.
``realtime_factor``      simulated seconds per wall second of ``companion simulate`` on
                         paper_circle, by fidelity ("paper", "autopilot").
``baseline_us``          a fixed pure-Python workload timed in the same process (10^4 float
                         multiply-adds), so figures from different machines can be compared as
                         ratios; ``tick_vs_baseline`` gives tick_us / baseline_us.
Later sections (sim, companion, load: sample age with and without a CPU-bound process beside
the companion) add their keys to the same object when their
modules exist.

Compilation (numba) happens before timing starts; every figure is a median over repeats.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from companion.core.control import ControllerConfig, LawState, VehicleState, control_step  # noqa: E402
from companion.core.field import CirclePath, FieldOptions, Obstacle, VelocityField  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from companion.app.simulate import SimulationSetup, simulate  # noqa: E402


def _baseline_us(repeats: int = 31) -> float:
    def work() -> float:
        s = 0.0
        x = 1.000001
        for _ in range(10_000):
            s = s * x + 1.0
        return s

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        work()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def _obstacles(count: int) -> tuple[Obstacle, ...]:
    """`count` disjoint obstacles of radius 0.5 m on a 3 m grid south-west of the circle."""
    side = int(np.ceil(np.sqrt(count)))
    return tuple(
        Obstacle((-5.0 - 3.0 * (i % side), -5.0 - 3.0 * (i // side)), 0.5, f"o{i}") for i in range(count)
    )


def tick_us(counts=(0, 3, 10, 100), ticks: int = 2000) -> dict:
    out = {}
    for count in counts:
        field = VelocityField(CirclePath((40.0, 30.0), 10.0), _obstacles(count), 0.4, 2.0, FieldOptions.default())
        config = ControllerConfig(field=field, altitude_m=10.0, output="attitude", observer_bandwidth_rad_s=3.0)
        state = VehicleState(
            pos_enu_m=np.array([3.0, 4.0, 10.0]),
            vel_enu_m_s=np.array([1.2, 0.9, 0.0]),
            r_enu_flu=np.eye(3),
            rate_flu_rad_s=np.array([0.01, -0.02, 0.0]),
        )
        law = LawState.engage(state)
        control_step(config, law, state, 0.02)  # compile
        samples = []
        n = ticks if count <= 10 else ticks // 4
        for _ in range(n):
            t0 = time.perf_counter()
            _, law = control_step(config, law, state, 0.02)
            samples.append(time.perf_counter() - t0)
        out[str(count)] = round(statistics.median(samples) * 1e6, 2)
    return out


def realtime_factor(duration_s: float = 60.0) -> dict:
    mission = load_mission(ROOT / "missions" / "paper_circle.yaml")
    out = {}
    for fidelity in ("paper", "autopilot"):
        simulate(mission, SimulationSetup(fidelity=fidelity, duration_s=2.0))  # compile
        t0 = time.perf_counter()
        simulate(mission, SimulationSetup(fidelity=fidelity, duration_s=duration_s))
        out[fidelity] = round(duration_s / (time.perf_counter() - t0), 1)
    return out


# Sections contributed by other parts of the tree: bench/<file>.py whose run() returns a dict.
_EXTRA_SECTIONS = ("sim_bench.py", "companion_bench.py", "calibration.py", "load_bench.py")


def _extra_section(filename: str, quick: bool) -> dict:
    path = Path(__file__).resolve().parent / filename
    if not path.exists():
        return {}
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    run = module.run
    return run(quick=quick) if "quick" in inspect.signature(run).parameters else run()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    result: dict = {}
    result["baseline_us"] = round(_baseline_us(), 2)
    result["tick_us"] = tick_us(ticks=200 if args.quick else 2000)
    result["tick_vs_baseline"] = {k: round(v / result["baseline_us"], 4) for k, v in result["tick_us"].items()}
    result["realtime_factor"] = realtime_factor(10.0 if args.quick else 60.0)
    for filename in _EXTRA_SECTIONS:
        result.update(_extra_section(filename, args.quick))
    result["bench_wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
