"""Sample age under load: the companion flying against the simulator over loopback UDP, with and
without a CPU-bound process beside it (the closed-loop lockstep factor is companion_bench.py's
``closed_loop_realtime_factor``).

    python bench/load_bench.py [--quick]   # prints the JSON section bench/run.py merges

``sample_age_ms``               per condition ("idle": the machine as it is; "loaded": the same
                                flight beside a CPU-bound process): the report's ``sample_age_ms``
                                of a ``companion fly`` of paper_circle (20 s of following, 10 s with
                                ``--quick``) against the simulator at 5x: ``since_received``
                                (a sample's arrival at the companion's socket -> its setpoint sent)
                                and ``behind_newest`` (vehicle time between the answered sample and
                                the newest one received), each median / p99 / max in ms, plus
                                ``samples_skipped`` (samples superseded before they were answered)
``load_ratios``                 the same figures as ratios against baselines run in this process:
                                ``loaded_vs_idle`` (loaded median and p99 age / idle ones),
                                and ``median_age_per_baseline`` (idle and loaded median age / the
                                pure-Python workload of bench/run.py, ``baseline_us``)
``baseline_us``                 that workload, timed in this process
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.harness import short_mission  # noqa: E402
from tests.test_load import busy_loop  # noqa: E402


def _sibling(name: str):
    """Another script of bench/ as a module (bench/ is a folder of scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", Path(__file__).resolve().parent / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_companion_bench = _sibling("companion_bench")


def _baseline_us() -> float:
    return _sibling("run")._baseline_us()


def _flight(mission: Path, sim_args: tuple[str, ...], tmp: Path) -> dict:
    return _companion_bench._flight(mission, "pymavlink", sim_args, tmp)


def _age(report: dict) -> dict:
    age = report["sample_age_ms"]
    return {"since_received": age["since_received"], "behind_newest": age["behind_newest"],
            "samples_skipped": report["samples_skipped"], "answered": age["answered"]}


def run(quick: bool = False) -> dict:
    baseline = _baseline_us()
    out: dict = {"sample_age_ms": {}}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        follow_s = 10 if quick else 20
        mission = short_mission(tmp, ROOT / "missions" / "paper_circle.yaml", end=f"end:\n  time_s: {follow_s}\n  action: hold")
        for condition in ("idle", "loaded"):
            run_dir = tmp / condition
            run_dir.mkdir()
            hog = busy_loop(300.0) if condition == "loaded" else None
            try:
                out["sample_age_ms"][condition] = _age(_flight(mission, ("--speed", "5"), run_dir))
            except (RuntimeError, KeyError, TypeError, subprocess.SubprocessError) as e:
                out["sample_age_ms"][condition] = {"error": str(e).splitlines()[0]}
            finally:
                if hog is not None:
                    hog.kill()
                    hog.wait()
    ratios: dict = {}
    ages = out["sample_age_ms"]
    try:
        idle, loaded = ages["idle"]["since_received"], ages["loaded"]["since_received"]
        ratios["loaded_vs_idle"] = {k: round(loaded[k] / idle[k], 2) for k in ("median", "p99")}
        ratios["median_age_per_baseline"] = {c: round(ages[c]["since_received"]["median"] * 1000.0 / baseline, 3)
                                             for c in ("idle", "loaded")}
    except (KeyError, TypeError, ZeroDivisionError):
        pass
    out["load_ratios"] = ratios
    out["baseline_us"] = round(baseline, 2)
    return out


if __name__ == "__main__":
    started = time.perf_counter()
    result = run("--quick" in sys.argv)
    result["wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result, indent=2))
