"""``companion fly`` on a busy machine: against the simulator at 5x with a CPU-bound process
beside it, the companion must never answer a stale sample (it skips to the newest when it falls
behind) and ``paper_experiment`` must complete.

What is asserted is what the vehicle would see: the tlog (every packet, in the order the
companion handled it) says how far each setpoint's sample (its time_boot_ms) was behind the newest
LOCAL_POSITION_NED the companion had read when it sent it; the report says how old the answered
samples were and how many were skipped.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pymavlink import mavutil

from tests.harness import ROOT, fly, free_port, simulator

pytestmark = pytest.mark.slow

BUSY_S = 240.0  # the busy loop ends by itself after this, whatever happens to the test
PERIOD_MS = 20.0  # 50 Hz telemetry


def busy_loop(seconds: float) -> subprocess.Popen:
    """A CPU-bound process (a pure-Python spin) that stops by itself after `seconds`."""
    code = f"import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end:\n    pass\n"
    return subprocess.Popen([sys.executable, "-c", code])


def setpoint_lags_ms(tlog) -> np.ndarray:
    """For each SET_ATTITUDE_TARGET in the tlog: the newest LOCAL_POSITION_NED time_boot_ms read
    before it minus the setpoint's own (its sample's) time_boot_ms, milliseconds."""
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    newest = None
    lags = []
    while True:
        msg = conn.recv_match()
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            newest = msg.time_boot_ms if newest is None else max(newest, msg.time_boot_ms)
        elif kind == "SET_ATTITUDE_TARGET" and newest is not None:
            lags.append(newest - msg.time_boot_ms)
    return np.array(lags, dtype=float)


def test_paper_experiment_completes_at_5x_beside_a_cpu_bound_process(tmp_path):
    port = free_port()
    hog = busy_loop(BUSY_S)
    try:
        with simulator("--listen", f"udpout:127.0.0.1:{port}", "--speed", "5", "--param", "GUID_OPTIONS=8",
                       log_path=tmp_path / "sim.out"):
            rc, report, out = fly(ROOT / "missions" / "paper_experiment.yaml", f"udpin:127.0.0.1:{port}", tmp_path,
                                  "--arm", "--takeoff", "--timeout", "120", timeout_s=BUSY_S - 20.0)
    finally:
        hog.kill()
        hog.wait()
    assert report.get("status") == "completed", out[-3000:]
    assert rc == 0
    assert report["failsafes"] == [] and report["collided"] is False
    # never a stale sample: each answered sample was the newest the companion had (a position may
    # wait for its attitude, so one period behind the newest position is the most)
    lags = setpoint_lags_ms(report["tlog"])
    assert len(lags) == report["ticks"]
    assert np.percentile(lags, 99) <= PERIOD_MS and lags.max() <= 2 * PERIOD_MS, (np.percentile(lags, 99), lags.max())
    age = report["sample_age_ms"]
    assert age["answered"] == report["ticks"]
    assert age["behind_newest"]["max"] <= 2 * PERIOD_MS
    assert report["samples_skipped"] == report["link"]["samples_skipped"] >= 0
