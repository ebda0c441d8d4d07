"""Campaign throughput: flights of 60 s per second of wall time on one worker and on two, with the ratio.

Run:  python bench/campaign.py [flights] [--fidelity autopilot|paper]

The flights are random layouts of ``missions/campaign_random.yaml``'s distribution (a circle 20-40 m
away, 0-10 obstacles of 0.2-4 m, wind to 5 m/s with gusts, sensor noise) flown for exactly 60 s
(``end: {time_s: 60}``) in one fidelity (default autopilot, ArduCopter emulated), through the
same path as ``companion campaign``: planned, written as mission text, loaded, flown by
``simulate`` without log rows.  Both runs are made in this process run, one after the other, on
the same flights; the kernels are compiled (or loaded from the cache) before the clock starts.
Also printed: one 60 s flight's simulate() time with and without log rows, on one core, and the
CPU seconds each flight took (this process and its workers together), which a machine shared
with other work inflates less than the wall time: compare the load average printed at the end.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

SPEC = """
flights: {flights}
seed: 1
layout:
  circle_distance_m: [20, 40]
  circle_radius_m: [3, 10]
  obstacle_count: [0, 10]
  obstacle_radius_m: [0.2, 4]
  end: {{time_s: 60}}
environment:
  wind_max_m_s: 5
  gust_std_m_s: [0, 1]
  sensor_noise: {{pos_std_m: [0, 0.05], vel_std_m_s: [0, 0.05], att_std_rad: [0, 0.005], rate_std_rad_s: [0, 0.02]}}
  fidelity: {fidelity}
  autopilot: ardupilot
  field: default
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("flights", type=int, nargs="?", default=40)
    parser.add_argument("--fidelity", choices=("autopilot", "paper"), default="autopilot")
    args = parser.parse_args()

    from companion.app.campaign import load_spec, plan_flights, run_flights, warm_up
    from companion.app.simulate import SimulationSetup, simulate
    from companion.mission import load_mission

    with tempfile.TemporaryDirectory() as folder:
        spec_path = Path(folder) / "bench.yaml"
        spec_path.write_text(SPEC.format(flights=args.flights, fidelity=args.fidelity))
        plans = plan_flights(load_spec(spec_path))
        one_path = Path(folder) / "one.yaml"
        one_path.write_text(plans[0].mission_text)
        mission = load_mission(one_path)
    warm_up()

    setup = SimulationSetup.from_mission(mission)
    for record_rows in (True, False):
        s = SimulationSetup.from_mission(mission, record_rows=record_rows)
        simulate(mission, s)
        cpu0 = time.process_time()
        best = min(_timed(lambda: simulate(mission, s)) for _ in range(3))
        cpu = (time.process_time() - cpu0) / 3
        print(f"one 60 s flight, {setup.fidelity} fidelity, log rows {'kept' if record_rows else 'not kept'}: "
              f"{best:.3f} s wall (best of 3), {cpu:.3f} s CPU (mean)")

    rates = {}
    for workers in (1, 2):
        cpu0 = _cpu_s()
        wall = _timed(lambda: run_flights(plans, workers=workers))
        cpu = _cpu_s() - cpu0
        rates[workers] = len(plans) / wall
        print(f"{workers} worker{'s' if workers > 1 else ''}: {len(plans)} flights of 60 s in {wall:.2f} s = "
              f"{rates[workers]:.2f} flights/s ({cpu / len(plans):.3f} CPU s a flight)")
    print(f"ratio 2 workers / 1 worker: {rates[2] / rates[1]:.2f} (cores: {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f})")


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished children (the pool's workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
