"""The emulated autopilots against the recorded ArduCopter 4.5.6 and PX4 1.15.4 SITL responses.

    python bench/calibration.py [--markdown] [--reference-dir DIR]

Replays every recorded SET_ATTITUDE_TARGET sequence of the reference flights (the ``setpoint``
rows with their times, :func:`sim.calibration.replay`) through the emulation before calibration
(``AttitudeControllerParams.legacy()`` on the IRIS airframe, the one controller both
personalities flew) and after it (``arducopter()`` on the IRIS, ``px4()`` on SIH's airframe), and
prints each response metric beside the recorded one: metric, before, after, reference.  Also the
RMS of the attitude difference over each whole recording.  Definitions: ``sim.autopilot.calibration``.

The recordings are read from ``../shared/reference-flights`` (or ``--reference-dir``); where they
are absent the section is skipped.  ``run()`` gives the same figures to ``bench/run.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim.autopilot.attitude import AttitudeControllerParams  # noqa: E402
from sim.autopilot.calibration import (  # noqa: E402
    Emulation, attitude_difference_deg, hold_acceleration, load_recording, replay, step_metrics, sweep_metrics,
    thrust_metrics,
)
from sim.physics.params import QuadParams  # noqa: E402

DEFAULT_DIR = ROOT.parent / "shared" / "reference-flights"

AUTOPILOTS = (
    # label, file prefix, before, after
    ("ArduCopter 4.5.6", "ardupilot-4.5.6",
     Emulation("legacy", AttitudeControllerParams.legacy(), QuadParams(), 0.3504),
     Emulation("ardupilot", AttitudeControllerParams.arducopter(), QuadParams(), 0.39)),
    ("PX4 1.15.4", "px4-1.15.4",
     Emulation("legacy", AttitudeControllerParams.legacy(), QuadParams(), 0.4898),
     Emulation("px4", AttitudeControllerParams.px4(), QuadParams.px4_sih(), 0.50)),
    ("PX4 1.15.4 rates ff (type_mask 0)", "px4-1.15.4-ratesff",
     Emulation("legacy", AttitudeControllerParams.legacy(), QuadParams(), 0.4872),
     Emulation("px4", AttitudeControllerParams.px4(), QuadParams.px4_sih(), 0.50)),
)

STEPS = (
    ("pitch 0->+10 deg", "pitch-steps", "pitch", "step-pitch+10"),
    ("pitch +20->0 deg", "pitch-steps", "pitch", "level-p20"),
    ("roll 0->+10 deg", "roll-step", "roll", "step-roll+10"),
    ("yaw +30 deg", "yaw-step", "yaw", "step-yaw+30"),
)
STEP_KEYS = (("delay to first motion, s", "delay_s"), ("time to 10 %, s", "t10_s"),
             ("rise 10-90 %, s", "rise_10_90_s"), ("overshoot, %", "overshoot_pct"),
             ("settling +-5 %, s", "settling_5pct_s"))
SWEEP_KEYS = (("gain", "gain"), ("phase, deg", "phase_deg"), ("equivalent lag, s", "lag_s"))
FILES = ("pitch-steps", "roll-step", "yaw-step", "pitch-sweep", "thrust-step")


def table(ref_dir: Path = DEFAULT_DIR) -> list[dict]:
    """Rows {autopilot, metric, before, after, reference}."""
    rows: list[dict] = []

    def add(label, metric, before, after, reference):
        rows.append(dict(autopilot=label, metric=metric, before=before, after=after, reference=reference))

    for label, prefix, before, after in AUTOPILOTS:
        recs = {f: load_recording(ref_dir / f"{prefix}-{f}.csv") for f in FILES}
        sims = {f: (replay(r, before), replay(r, after)) for f, r in recs.items()}
        for name, f, axis, phase in STEPS:
            ref = step_metrics(recs[f], phase, axis)
            b, a = (step_metrics(s, phase, axis) for s in sims[f])
            for text, key in STEP_KEYS:
                add(label, f"{name}: {text}", b[key], a[key], ref[key])
        for hz in (0.5, 1.0, 2.0):
            phase = f"sine-pitch-{hz:g}Hz"
            ref = sweep_metrics(recs["pitch-sweep"], phase, hz)
            b, a = (sweep_metrics(s, phase, hz) for s in sims["pitch-sweep"])
            for text, key in SWEEP_KEYS:
                add(label, f"pitch sine {hz:g} Hz: {text}", b[key], a[key], ref[key])
        kind = "truth_local" if "truth_local" in recs["thrust-step"].times else "local"
        ref = thrust_metrics(recs["thrust-step"], kind)
        b, a = (thrust_metrics(s) for s in sims["thrust-step"])
        add(label, "thrust step: up accel per 0.05, first 0.1-0.4 s, m/s^2", b["per_0.05_initial_m_s2"],
            a["per_0.05_initial_m_s2"], ref["per_0.05_initial_m_s2"])
        add(label, "thrust step: up accel per 0.05, mean over 1 s, m/s^2", b["per_0.05_m_s2"], a["per_0.05_m_s2"],
            ref["per_0.05_m_s2"])
        kind = "truth_local" if "truth_local" in recs["pitch-steps"].times else "local"
        ref = hold_acceleration(recs["pitch-steps"], "step-pitch+20", kind)
        b, a = (hold_acceleration(s, "step-pitch+20") for s in sims["pitch-steps"])
        add(label, "20 deg pitch hold: north accel (2nd half), m/s^2", b[0], a[0], ref[0])
        add(label, "20 deg pitch hold: up accel (2nd half), m/s^2", b[1], a[1], ref[1])
        for f, axis in (("pitch-steps", "pitch"), ("roll-step", "roll"), ("yaw-step", "yaw"), ("pitch-sweep", "pitch")):
            b, a = (attitude_difference_deg(recs[f], s)[axis] for s in sims[f])
            add(label, f"{f}: {axis} RMS difference to the recording, deg", b["rms"], a["rms"], 0.0)
    return rows


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"


def markdown(rows: list[dict]) -> str:
    out = ["| autopilot | metric | built-in before | built-in after | reference (SITL) |", "|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['autopilot']} | {r['metric']} | {_fmt(r['before'])} | {_fmt(r['after'])} | {_fmt(r['reference'])} |")
    return "\n".join(out)


def run(quick: bool = False, ref_dir: Path = DEFAULT_DIR) -> dict:
    """Section for bench/run.py: {"calibration": {autopilot: {metric: [before, after, reference]}}}."""
    if not (ref_dir / "characteristics.json").exists():
        return {"calibration": {"skipped": f"no reference flights at {ref_dir}"}}
    out: dict = {}
    for r in table(ref_dir):
        out.setdefault(r["autopilot"], {})[r["metric"]] = [
            None if v is None else round(v, 4) for v in (r["before"], r["after"], r["reference"])]
    return {"calibration": out}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--markdown", action="store_true", help="a Markdown table instead of JSON")
    parser.add_argument("--reference-dir", type=Path, default=DEFAULT_DIR)
    args = parser.parse_args(argv)
    if not (args.reference_dir / "characteristics.json").exists():
        print(f"no reference flights at {args.reference_dir}", file=sys.stderr)
        return 1
    if args.markdown:
        print(markdown(table(args.reference_dir)))
    else:
        print(json.dumps(run(ref_dir=args.reference_dir), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
