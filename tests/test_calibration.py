"""The emulated ArduCopter and PX4 attitude controllers against the recorded SITL responses.

Each test replays a recorded SET_ATTITUDE_TARGET sequence (the ``setpoint`` rows, at their
recorded times) through the emulation (:func:`sim.calibration.replay`) and compares the attitude
it flies with the attitude the autopilot reported at the same times.  The slices in tests/data/
(ArduCopter 4.5.6 and PX4 1.15.4 SITL, from the reference flights) are enough for the core test;
the full recordings, where ``../shared/reference-flights`` is present, add every step, sweep and
thrust step.

Bounds: the calibrated emulation stays well inside them, and the uncalibrated one
(``AttitudeControllerParams.legacy()`` on the IRIS, what the simulator flew before) falls outside
the attitude bounds on every slice (measured: RMS 0.05 / 0.21 / 0.15 / 0.11 / 0.05 / 0.58 deg
calibrated against 0.51 / 1.93 / 0.50 / 0.32 / 1.53 / 1.83 deg before).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.autopilot.attitude import AttitudeControllerParams
from sim.autopilot.calibration import (
    Emulation, attitude_difference_deg, load_recording, phase_bounds, replay, step_metrics, sweep_metrics,
    thrust_metrics,
)
from sim.physics.params import QuadParams

DATA = Path(__file__).resolve().parent / "data"
SHARED = Path(__file__).resolve().parent.parent.parent / "shared" / "reference-flights"

ARDUCOPTER = Emulation("ardupilot", AttitudeControllerParams.arducopter(), QuadParams(), 0.39)
PX4 = Emulation("px4", AttitudeControllerParams.px4(), QuadParams.px4_sih(), 0.50)
# the emulation before calibration: one controller for both personalities, on the IRIS, the
# recorded hover thrust taken to hover
LEGACY = {"ardupilot": Emulation("legacy", AttitudeControllerParams.legacy(), QuadParams(), 0.3504),
          "px4": Emulation("legacy", AttitudeControllerParams.legacy(), QuadParams(), 0.4898)}
EMULATIONS = {"ardupilot": ARDUCOPTER, "px4": PX4}

# slice, autopilot, axis, phase of the step (None: a sine), RMS and max bound (deg)
SLICES = [
    ("ardupilot-4.5.6-pitch10", "ardupilot", "pitch", "step-pitch+10", 0.15, 0.5),
    ("ardupilot-4.5.6-yaw30", "ardupilot", "yaw", "step-yaw+30", 0.5, 1.5),
    ("ardupilot-4.5.6-sine1hz", "ardupilot", "pitch", None, 0.15, 0.5),
    ("px4-1.15.4-pitch10", "px4", "pitch", "step-pitch+10", 0.3, 1.0),
    ("px4-1.15.4-ratesff-pitch10", "px4", "pitch", "step-pitch+10", 0.25, 0.8),
    ("px4-1.15.4-sine2hz", "px4", "pitch", None, 1.0, 2.5),
]

# step metrics: calibrated within these of the recorded value
STEP_TOL = {"delay_s": 0.02, "t10_s": 0.015, "rise_10_90_s": 0.03, "overshoot_pct": 3.0, "settling_5pct_s": 0.1}
# over all recorded steps: PX4's estimate noise moves its delay (0.018-0.054 s) and settling
# (0.33-0.52 s at type_mask 0; its roll return step overshoots 6.9 %) from step to step
FULL_TOL = {"delay_s": 0.035, "t10_s": 0.02, "rise_10_90_s": 0.03, "overshoot_pct": 4.0, "settling_5pct_s": 0.2}
YAW_TOL = {"delay_s": 0.03, "t10_s": 0.03, "rise_10_90_s": 0.06, "overshoot_pct": 5.0, "settling_5pct_s": 0.2}


def _sine(rec):
    phase = next(p for p in phase_bounds(rec) if p.startswith("sine"))
    return phase, float(phase.split("-")[-1].removesuffix("Hz"))


@pytest.mark.parametrize("name, autopilot, axis, phase, rms_max, abs_max", SLICES, ids=[s[0] for s in SLICES])
def test_replayed_setpoints_fly_the_recorded_attitude(name, autopilot, axis, phase, rms_max, abs_max):
    rec = load_recording(DATA / f"{name}.csv.gz")
    sim = replay(rec, EMULATIONS[autopilot])
    d = attitude_difference_deg(rec, sim)
    assert len(sim.times["attitude"]) > 100
    assert d[axis]["rms"] < rms_max and d[axis]["max"] < abs_max, d[axis]
    for other in ("roll", "pitch", "yaw"):  # the other axes stay where they were (PX4's estimate wanders ~0.5 deg)
        assert d[other]["rms"] < max(rms_max, 0.8), (other, d[other])
    before = attitude_difference_deg(rec, replay(rec, LEGACY[autopilot]))[axis]
    assert before["rms"] > rms_max, before  # the uncalibrated emulation fails this bound


@pytest.mark.parametrize("name, autopilot, axis, phase", [s[:4] for s in SLICES if s[3]], ids=[s[0] for s in SLICES if s[3]])
def test_step_metrics_match_the_recorded_ones(name, autopilot, axis, phase):
    """Delay to first motion, time to 10 %, rise 10-90 %, overshoot and settling of the replayed
    step within STEP_TOL (yaw: YAW_TOL) of the recorded step."""
    rec = load_recording(DATA / f"{name}.csv.gz")
    ref = step_metrics(rec, phase, axis)
    got = step_metrics(replay(rec, EMULATIONS[autopilot]), phase, axis)
    tol = YAW_TOL if axis == "yaw" else STEP_TOL
    for key, t in tol.items():
        assert got[key] == pytest.approx(ref[key], abs=t), (key, got[key], ref[key])


@pytest.mark.parametrize("name, autopilot", [s[:2] for s in SLICES if s[3] is None], ids=[s[0] for s in SLICES if s[3] is None])
def test_sine_gain_and_phase_match_the_recorded_ones(name, autopilot):
    rec = load_recording(DATA / f"{name}.csv.gz")
    phase, f = _sine(rec)
    ref = sweep_metrics(rec, phase, f)
    got = sweep_metrics(replay(rec, EMULATIONS[autopilot]), phase, f)
    assert got["gain"] == pytest.approx(ref["gain"], abs=0.05)
    assert got["phase_deg"] == pytest.approx(ref["phase_deg"], abs=8.0)


def test_metrics_restate_the_reference_analysis():
    """The metric code gives the reference flights' own figures (characteristics.json) on the
    recorded attitude."""
    rec = load_recording(DATA / "ardupilot-4.5.6-pitch10.csv.gz")
    m = step_metrics(rec, "step-pitch+10", "pitch")
    assert m["delay_s"] == pytest.approx(0.0275, abs=5e-4) and m["rise_10_90_s"] == pytest.approx(0.2866, abs=5e-4)
    assert m["t10_s"] == pytest.approx(0.0532, abs=5e-4) and m["settling_5pct_s"] == pytest.approx(0.411, abs=2e-3)
    rec = load_recording(DATA / "ardupilot-4.5.6-sine1hz.csv.gz")
    s = sweep_metrics(rec, "sine-pitch-1Hz", 1.0)
    assert s["gain"] == pytest.approx(0.7802, abs=2e-3) and s["phase_deg"] == pytest.approx(-53.09, abs=0.3)


# --- the full recordings (../shared/reference-flights) ----------------------------------------------

FULL = [("ardupilot-4.5.6", "ardupilot"), ("px4-1.15.4", "px4"), ("px4-1.15.4-ratesff", "px4")]
STEPS = [("pitch-steps", "pitch", p) for p in ("step-pitch+5", "level-p5", "step-pitch+10", "level-p10",
                                               "step-pitch+20", "level-p20")] + \
        [("roll-step", "roll", "step-roll+10"), ("roll-step", "roll", "level-r10"),
         ("yaw-step", "yaw", "step-yaw+30"), ("yaw-step", "yaw", "back-yaw0")]


def _shared(prefix: str, test: str) -> Path:
    path = SHARED / f"{prefix}-{test}.csv"
    if not path.exists():
        pytest.skip(f"{path} not present (the full reference flights live in ../shared/reference-flights)")
    return path


@pytest.mark.parametrize("prefix, autopilot", FULL)
def test_full_recordings_every_step_and_sweep(prefix, autopilot):
    emu = EMULATIONS[autopilot]
    for test, axis, phase in STEPS:
        rec = load_recording(_shared(prefix, test))
        sim = replay(rec, emu)
        ref, got = step_metrics(rec, phase, axis), step_metrics(sim, phase, axis)
        tol = YAW_TOL if axis == "yaw" else FULL_TOL
        for key, t in tol.items():
            if ref[key] is None:  # e.g. a settling still outside the band at the end of the hold
                continue
            assert got[key] == pytest.approx(ref[key], abs=t), (prefix, phase, key, got[key], ref[key])
        d = attitude_difference_deg(rec, sim)[axis]
        assert d["rms"] < (0.5 if axis == "yaw" else 0.4), (prefix, test, d)
    rec = load_recording(_shared(prefix, "pitch-sweep"))
    sim = replay(rec, emu)
    for f in (0.5, 1.0, 2.0):
        ref, got = sweep_metrics(rec, f"sine-pitch-{f:g}Hz", f), sweep_metrics(sim, f"sine-pitch-{f:g}Hz", f)
        assert got["gain"] == pytest.approx(ref["gain"], abs=0.05), (prefix, f, got, ref)
        assert got["phase_deg"] == pytest.approx(ref["phase_deg"], abs=8.0), (prefix, f, got, ref)


def test_full_recordings_thrust_step():
    """Vertical acceleration per 0.05 of thrust right after the step (0.1-0.4 s): ArduCopter
    1.46 m/s^2, PX4 (SIH truth) 1.06 m/s^2; the emulation within 10 %."""
    for prefix, autopilot in FULL[:2]:
        rec = load_recording(_shared(prefix, "thrust-step"))
        kind = "truth_local" if "truth_local" in rec.times else "local"
        ref = thrust_metrics(rec, kind)["per_0.05_initial_m_s2"]
        got = thrust_metrics(replay(rec, EMULATIONS[autopilot]))["per_0.05_initial_m_s2"]
        assert got == pytest.approx(ref, rel=0.10), (prefix, got, ref)


def test_metrics_agree_with_characteristics_json():
    path = SHARED / "characteristics.json"
    if not path.exists():
        pytest.skip(f"{path} not present")
    chars = json.loads(path.read_text())
    for prefix, _ in FULL:
        rec = load_recording(_shared(prefix, "pitch-steps"))
        for a in (5, 10, 20):
            ref = chars[prefix][f"pitch+{a}/attitude"]
            got = step_metrics(rec, f"step-pitch+{a}", "pitch")
            for key in ("delay_s", "t10_s", "rise_10_90_s", "overshoot_pct"):
                assert got[key] == pytest.approx(ref[key], abs=6e-3), (prefix, a, key)  # the file rounds
        rec = load_recording(_shared(prefix, "pitch-sweep"))
        for f in (0.5, 1.0, 2.0):
            ref = chars[prefix][f"sweep{f:g}/attitude"]
            got = sweep_metrics(rec, f"sine-pitch-{f:g}Hz", f)
            assert got["gain"] == pytest.approx(ref["gain"], abs=0.01) and got["phase_deg"] == pytest.approx(ref["phase_deg"], abs=1.0)
