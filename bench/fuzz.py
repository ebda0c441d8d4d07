"""The fuzz tests for a long budget: prints executions per target and the findings, as one JSON object.

    python bench/fuzz.py [--minutes M | --examples N] [--only TEXT ...] [--chunk N]

Targets are the hypothesis tests of tests/test_fuzz_mission.py (the mission and obstacle loader),
tests/test_fuzz_sim.py (the simulator's MAVLink endpoint) and tests/test_fuzz_session.py (the
companion's MAVLink session and the pure path from its samples to a setpoint); the normal suite
runs each with the "ci" settings profile (tests/conftest.py), a few dozen examples.  Here each
target runs in chunks of ``--chunk`` examples, each chunk with a fresh random seed, until its share
of ``--minutes`` (split evenly between the targets) is spent, or for ``--examples`` in all.

Keys
----
``targets``       per test: ``executions`` (calls of the test body, shrinking included),
                  ``seconds``, ``per_s`` and ``finding`` (null, or the first failure: the
                  exception and hypothesis's minimal failing example; the target stops there).
``executions``    the sum over targets; ``findings`` how many targets failed.
``machine``       CPU count, platform and Python, for comparing runs.

Exit status 1 when anything was found.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from hypothesis import HealthCheck, settings  # noqa: E402

MODULES = ("test_fuzz_mission", "test_fuzz_sim", "test_fuzz_session")


def targets(only: list[str]) -> dict:
    """name -> the hypothesis test function, from the fuzz test modules."""
    import importlib

    found = {}
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name in sorted(dir(module)):
            fn = getattr(module, name)
            if name.startswith("test_") and hasattr(fn, "hypothesis"):
                key = f"{module_name}.{name}"
                if not only or any(o in key for o in only):
                    found[key] = fn
    return found


def run_target(fn, seconds: float | None, examples: int | None, chunk: int) -> dict:
    """Run one target in chunks until its time or example budget is spent, or it fails."""
    count = [0]
    inner = fn.hypothesis.inner_test

    def counted(*args, **kwargs):
        count[0] += 1
        return inner(*args, **kwargs)

    fn.hypothesis.inner_test = counted  # hypothesis reads it at each call
    finding = None
    t0 = time.perf_counter()
    done = 0
    try:
        while True:
            n = chunk if examples is None else min(chunk, examples - done)
            if n <= 0 or (seconds is not None and time.perf_counter() - t0 >= seconds):
                break
            # the test's settings, read by hypothesis at each call (the decorator may be applied once)
            fn._hypothesis_internal_use_settings = settings(
                max_examples=n, deadline=10_000, database=None, derandomize=False, suppress_health_check=list(HealthCheck))
            try:
                fn()
            except Exception as exc:  # a finding: hypothesis has shrunk it to a minimal example
                text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
                notes = "\n".join(getattr(exc, "__notes__", []))
                finding = f"{text}\n{notes}".strip()
                break
            done += n
    finally:
        fn.hypothesis.inner_test = inner
    elapsed = time.perf_counter() - t0
    return {"executions": count[0], "seconds": round(elapsed, 1), "per_s": round(count[0] / elapsed, 1) if elapsed else None,
            "finding": finding}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = ap.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, help="wall-clock budget for all targets (default 10)")
    budget.add_argument("--examples", type=int, help="examples per target instead of a time budget")
    ap.add_argument("--only", nargs="*", default=[], help="run the targets whose name contains any of these")
    ap.add_argument("--chunk", type=int, default=200, help="examples per hypothesis run (each a fresh seed)")
    args = ap.parse_args(argv)
    found = targets(args.only)
    if not found:
        ap.error(f"no target matches {args.only}")
    minutes = args.minutes if args.minutes is not None or args.examples is not None else 10.0
    share = None if minutes is None else minutes * 60.0 / len(found)
    results = {}
    t0 = time.perf_counter()
    for name, fn in found.items():
        print(f"fuzzing {name} ...", file=sys.stderr, flush=True)
        results[name] = r = run_target(fn, share, args.examples, args.chunk)
        print(f"  {r['executions']} executions in {r['seconds']} s" + (f"; FOUND: {r['finding']}" if r["finding"] else ""),
              file=sys.stderr, flush=True)
    report = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "wall_s": round(time.perf_counter() - t0, 1),
        "executions": sum(r["executions"] for r in results.values()),
        "findings": sum(1 for r in results.values() if r["finding"]),
        "targets": results,
    }
    print(json.dumps(report, indent=2))
    return 1 if report["findings"] else 0


if __name__ == "__main__":
    sys.exit(main())
