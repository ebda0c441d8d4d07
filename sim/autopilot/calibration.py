"""Replay of recorded autopilot responses through the emulated attitude controller, and the
response metrics (step, sine sweep, thrust step) both are compared by.

Recordings are the reference-flight CSVs of ArduCopter 4.5.6 and PX4 1.15.4 SITL (columns
``t_s,kind,phase,host_s,q_w..q_z,roll_rate,pitch_rate,yaw_rate,thrust,type_mask,roll_deg,
pitch_deg,yaw_deg,p,q,r,x,y,z,vx,vy,vz``; kinds ``setpoint`` (each SET_ATTITUDE_TARGET sent,
on the autopilot's clock), ``pos_setpoint``, ``attitude`` (ATTITUDE_QUATERNION), ``local``
(LOCAL_POSITION_NED), ``truth_attitude`` / ``truth_local`` (PX4 SIH ground truth)).  NED, FRD,
quaternion (w, x, y, z) FRD -> NED, Euler angles ZYX in degrees, as MAVLink.

:func:`replay` sends each run of attitude setpoints (the ``setpoint`` rows between two position
holds) to :func:`sim.attitude.fly` at its recorded time, starting from the recorded attitude,
body rate and velocity, and returns a :class:`Recording` whose ``attitude`` and ``local`` rows
are the emulation's, sampled at the recorded telemetry times.  The metric functions take either.

Metric definitions (the reference flights' ``scripts/analyze.py``, restated): ts = first setpoint
of the phase; baseline y0 = mean angle over [ts - 0.5, ts); e = (y - y0) / (cmd - y0);
delay = first time |y - y0| >= max(0.05 deg, 2 % of the step); rise = t(e = 0.9) - t(e = 0.1);
overshoot = (max e - 1) 100 % within the hold; settling = end of the last excursion outside
e = 1 +- 0.05 within the hold; sweep: a sin wt + b cos wt + c + d t fitted over cycles 2-3 to
command and response, gain = amplitude ratio, phase = response - command (negative = lag),
lag = -phase / (360 f); thrust step: vertical acceleration (up +) from a line fitted to vz over
each 1 s phase from 0.1 s after its start.
"""

from __future__ import annotations

import csv
import gzip
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.core.frames import euler_from_quat
from sim.autopilot.attitude import AttitudeControllerParams, AttitudeControllerState, AttitudeTarget, fly
from sim.physics.params import QuadParams
from sim.physics.plant import S_POS, S_Q, S_VEL, S_W, PlantState

_COLS = ("q_w", "q_x", "q_y", "q_z", "roll_rate", "pitch_rate", "yaw_rate", "thrust", "type_mask",
         "roll_deg", "pitch_deg", "yaw_deg", "p", "q", "r", "x", "y", "z", "vx", "vy", "vz")
_CI = {c: i for i, c in enumerate(_COLS)}


@dataclass(frozen=True, eq=False)
class Recording:
    """Rows of one recording, by kind: ``times[kind]`` (n,) s, ``values[kind]`` (n, 21) float
    (NaN where the row leaves a column empty; columns as ``_COLS``), ``phases[kind]`` tuple of
    phase names."""

    times: dict = field(default_factory=dict)
    values: dict = field(default_factory=dict)
    phases: dict = field(default_factory=dict)

    def col(self, kind: str, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(t, value) of one column of one kind, rows where it is filled."""
        if kind not in self.times:
            return np.zeros(0), np.zeros(0)
        v = self.values[kind][:, _CI[name]]
        k = np.isfinite(v)
        return self.times[kind][k], v[k]

    def with_kinds(self, **kinds: tuple[np.ndarray, np.ndarray]) -> "Recording":
        """A copy with the rows of some kinds replaced: kind=(times, values)."""
        t, v, p = dict(self.times), dict(self.values), dict(self.phases)
        for kind, (tt, vv) in kinds.items():
            t[kind], v[kind], p[kind] = tt, vv, ("",) * len(tt)
        return Recording(t, v, p)


def load_recording(path: str | Path) -> Recording:
    """Read a reference-flight CSV (gzip-compressed when the name ends in .gz)."""
    rows: dict[str, list] = {}
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt", newline="") as f:
        for r in csv.DictReader(f):
            vals = [float(r[c]) if r.get(c, "") not in ("", None) else math.nan for c in _COLS]
            rows.setdefault(r["kind"], []).append((float(r["t_s"]), r["phase"], vals))
    rec = Recording()
    for kind, lst in rows.items():
        lst.sort(key=lambda x: x[0])
        rec.times[kind] = np.array([x[0] for x in lst])
        rec.values[kind] = np.array([x[2] for x in lst], dtype=float).reshape(len(lst), len(_COLS))
        rec.phases[kind] = tuple(x[1] for x in lst)
    return rec


# --- metrics ------------------------------------------------------------------------------------


def phase_bounds(rec: Recording) -> dict[str, tuple[float, float]]:
    """phase -> (first setpoint time, first setpoint time of the next phase)."""
    sp = []
    for kind in ("setpoint", "pos_setpoint"):
        if kind in rec.times:
            sp += list(zip(rec.times[kind].tolist(), rec.phases[kind]))
    sp.sort(key=lambda x: x[0])
    first: dict[str, list] = {}
    order: list[str] = []
    for t, p in sp:
        if p not in first:
            first[p] = [t, t]
            order.append(p)
        first[p][1] = t
    out = {}
    for i, p in enumerate(order):
        end = first[order[i + 1]][0] if i + 1 < len(order) else first[p][1] + 0.02
        out[p] = (first[p][0], end)
    return out


def _cross(t: np.ndarray, e: np.ndarray, level: float, t0: float) -> float | None:
    for i in range(1, len(t)):
        if t[i] < t0:
            continue
        if (e[i - 1] - level) * (e[i] - level) <= 0 and e[i] != e[i - 1] and t[i - 1] >= t0 - 0.03:
            return float(t[i - 1] + (level - e[i - 1]) / (e[i] - e[i - 1]) * (t[i] - t[i - 1]))
        if e[i] >= level > e[i - 1]:
            return float(t[i])
    return None


def _unwrap_deg(v: np.ndarray) -> np.ndarray:
    return np.degrees(np.unwrap(np.radians(v)))


def step_metrics(rec: Recording, phase: str, axis: str, kind: str = "attitude") -> dict | None:
    """Step response of ``axis`` ("roll", "pitch", "yaw") to the setpoint step at the start of
    ``phase``: delay_s, t10_s, rise_10_90_s, overshoot_pct, settling_5pct_s, ss_error_deg,
    peak_rate_deg_s (None where not reached)."""
    bounds = phase_bounds(rec)
    if phase not in bounds:
        return None
    ts, te = bounds[phase]
    col = axis + "_deg"
    tc, vc = rec.col("setpoint", col)
    if axis == "yaw":
        vc = _unwrap_deg(vc)
    cmd_new = float(np.median(vc[(tc >= ts) & (tc < te)]))
    cmd_old = float(np.median(vc[(tc >= ts - 0.5) & (tc < ts)]))
    t, y = rec.col(kind, col)
    if len(t) == 0:
        return None
    if axis == "yaw":
        y = _unwrap_deg(y)
    pre = (t >= ts - 0.5) & (t < ts)
    y0 = float(np.mean(y[pre]))
    relative = kind == "truth_attitude"
    a = (cmd_new - cmd_old) if relative else (cmd_new - y0)
    k = (t >= ts - 0.04) & (t < te)
    tt, yy = t[k], y[k]
    e = (yy - y0) / a
    thr = max(0.05, 0.02 * abs(a)) / abs(a)
    td = _cross(tt, np.abs(e), thr, ts)
    t10, t90 = _cross(tt, e, 0.1, ts), _cross(tt, e, 0.9, ts)
    kk = tt >= ts
    overshoot = max(0.0, (float(np.max(e[kk])) - 1.0) * 100.0)
    outside = np.where(kk & (np.abs(e - 1.0) > 0.05))[0]
    if len(outside) == 0:
        settle = 0.0
    elif outside[-1] == len(tt) - 1:
        settle = None
    else:
        settle = float(tt[outside[-1] + 1] - ts)
    last = (t >= te - 0.3) & (t < te)
    sse = (a - (float(np.mean(y[last])) - y0)) if relative else (cmd_new - float(np.mean(y[last])))
    tr, vr = rec.col(kind, {"roll": "p", "pitch": "q", "yaw": "r"}[axis])
    kr = (tr >= ts) & (tr < te)
    peak = float(np.degrees(np.max(np.abs(vr[kr])))) if kr.any() else None
    return dict(
        delay_s=None if td is None else td - ts,
        t10_s=None if t10 is None else t10 - ts,
        rise_10_90_s=None if (t10 is None or t90 is None) else t90 - t10,
        overshoot_pct=overshoot,
        settling_5pct_s=settle,
        ss_error_deg=sse,
        peak_rate_deg_s=peak,
    )


def _fit_sine(t: np.ndarray, y: np.ndarray, w: float) -> tuple[float, float]:
    x = np.vstack([np.sin(w * t), np.cos(w * t), np.ones_like(t), t]).T
    c, *_ = np.linalg.lstsq(x, y, rcond=None)
    return math.hypot(c[0], c[1]), math.degrees(math.atan2(c[1], c[0]))


def sweep_metrics(rec: Recording, phase: str, f_hz: float, kind: str = "attitude") -> dict | None:
    """Pitch response to the sine of ``phase`` at ``f_hz``: gain, gain_db, phase_deg, lag_s.
    The frequency is taken from the setpoints themselves (a least-squares fit over the phase)."""
    bounds = phase_bounds(rec)
    if phase not in bounds:
        return None
    ts, te = bounds[phase]
    tc, vc = rec.col("setpoint", "pitch_deg")
    f = _sine_frequency(tc[(tc >= ts) & (tc < te)] - ts, vc[(tc >= ts) & (tc < te)], f_hz)
    w = 2.0 * math.pi * f
    a0 = ts + 1.0 / f
    k = (tc >= a0) & (tc < te)
    ac, pc = _fit_sine(tc[k] - ts, vc[k], w)
    t, y = rec.col(kind, "pitch_deg")
    k = (t >= a0) & (t < te)
    if k.sum() < 10:
        return None
    ar, pr = _fit_sine(t[k] - ts, y[k], w)
    dp = (pr - pc + 180.0) % 360.0 - 180.0
    return dict(f_hz=f, gain=ar / ac, gain_db=20.0 * math.log10(ar / ac), phase_deg=dp, lag_s=-dp / (360.0 * f))


def _sine_frequency(t: np.ndarray, y: np.ndarray, f0: float) -> float:
    """Frequency (Hz) near f0 that best fits a sine to (t, y): a fine scan of the residual."""
    best, best_f = math.inf, f0
    for f in np.linspace(0.95 * f0, 1.05 * f0, 201):
        w = 2.0 * math.pi * f
        x = np.vstack([np.sin(w * t), np.cos(w * t), np.ones_like(t)]).T
        c, *_ = np.linalg.lstsq(x, y, rcond=None)
        r = float(np.sum((y - x @ c) ** 2))
        if r < best:
            best, best_f = r, float(f)
    return best_f


def thrust_metrics(rec: Recording, kind: str = "local") -> dict | None:
    """Vertical acceleration (m/s^2, up +) after the +0.05 and -0.05 thrust steps (phases
    ``thrust+0.05``, ``thrust-0.05``): mean over each phase from 0.1 s and initial (0.1-0.4 s),
    relative to the last 1 s before the step; and per 0.05 of thrust, the mean of the two."""
    bounds = phase_bounds(rec)
    t, vz = rec.col(kind, "vz")
    if len(t) == 0 or "thrust+0.05" not in bounds:
        return None

    def slope(a: float, b: float) -> float:
        k = (t >= a) & (t < b)
        return float(np.polyfit(t[k] - a, vz[k], 1)[0])

    ps, pe = bounds["pre-thr"]
    base = slope(pe - 1.0, pe)
    out = {}
    for ph in ("thrust+0.05", "thrust-0.05"):
        a, b = bounds[ph]
        out[ph] = dict(a_up_m_s2=-(slope(a + 0.1, b) - base), a_up_initial_m_s2=-slope(a + 0.1, a + 0.4))
    p, m = out["thrust+0.05"], out["thrust-0.05"]
    out["per_0.05_m_s2"] = (p["a_up_m_s2"] - m["a_up_m_s2"]) / 2.0
    out["per_0.05_initial_m_s2"] = (p["a_up_initial_m_s2"] - m["a_up_initial_m_s2"]) / 2.0
    return out


def hold_acceleration(rec: Recording, phase: str, kind: str = "local") -> tuple[float, float]:
    """Mean horizontal (along the setpoint's tilt, signed as NED x) and vertical (up +)
    acceleration over the second half of a phase (m/s^2), from straight-line fits of vx and vz."""
    ts, te = phase_bounds(rec)[phase]
    a0 = 0.5 * (ts + te)
    t, vx = rec.col(kind, "vx")
    _, vz = rec.col(kind, "vz")
    k = (t >= a0) & (t < te)
    return float(np.polyfit(t[k], vx[k], 1)[0]), -float(np.polyfit(t[k], vz[k], 1)[0])


# --- replay -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Emulation:
    """An emulated autopilot for replay: attitude controller, airframe, and the thrust the
    recorded setpoints' normalised thrust stands for: the autopilot's hover-thrust parameter
    (MOT_THST_HOVER / MPC_THR_HOVER) is taken to hover the airframe before ``attitude``'s
    thrust_scale, as a companion computer reading that parameter expects."""

    name: str
    attitude: AttitudeControllerParams
    quad: QuadParams
    hover_param: float

    def thrust_norm(self, sent: float) -> float:
        return min(max(sent * self.quad.hover_thrust_norm / self.hover_param, 0.0), 1.0)


TICK_S = 0.0025


def _attitude_row(ps: np.ndarray) -> list[float]:
    q = ps[S_Q : S_Q + 4]
    r, p, y = euler_from_quat(q)
    row = [math.nan] * len(_COLS)
    row[0:4] = q.tolist()
    row[_CI["roll_deg"]], row[_CI["pitch_deg"]], row[_CI["yaw_deg"]] = math.degrees(r), math.degrees(p), math.degrees(y)
    row[_CI["p"]], row[_CI["q"]], row[_CI["r"]] = ps[S_W : S_W + 3].tolist()
    return row


def _local_row(ps: np.ndarray) -> list[float]:
    row = [math.nan] * len(_COLS)
    row[_CI["x"] : _CI["x"] + 3] = ps[S_POS : S_POS + 3].tolist()
    row[_CI["vx"] : _CI["vx"] + 3] = ps[S_VEL : S_VEL + 3].tolist()
    return row


def setpoint_runs(rec: Recording) -> list[tuple[int, int]]:
    """Index ranges [i, j) of the setpoint rows that form one run of attitude setpoints (no
    position setpoint between them)."""
    ts = rec.times["setpoint"]
    tp = rec.times.get("pos_setpoint", np.zeros(0))
    runs, start = [], 0
    for i in range(1, len(ts) + 1):
        if i == len(ts) or np.any((tp > ts[i - 1]) & (tp < ts[i])):
            runs.append((start, i))
            start = i
    return runs


def _initial_state(rec: Recording, t0: float, quad: QuadParams) -> PlantState:
    ta = rec.times["attitude"]
    i = max(int(np.searchsorted(ta, t0)) - 1, 0)
    va = rec.values["attitude"][i]
    tl = rec.times["local"]
    j = max(int(np.searchsorted(tl, t0)) - 1, 0)
    vl = rec.values["local"][j]
    pos = vl[_CI["x"] : _CI["x"] + 3].copy()
    pos[2] = min(pos[2], -1.0)
    base = PlantState.hovering(quad, pos, va[0:4])
    return PlantState(base.pos_ned_m, vl[_CI["vx"] : _CI["vx"] + 3], base.quat_ned_frd,
                      va[_CI["p"] : _CI["p"] + 3], base.rotor_rad_s)


def replay(rec: Recording, emu: Emulation, runs: list[tuple[int, int]] | None = None, settle_s: float = 0.0) -> Recording:
    """The recording as the emulation flies it: each run of setpoints (:func:`setpoint_runs`, or
    the given index ranges) sent at its recorded times, from the recorded state at the run's
    first setpoint minus ``settle_s`` (the first setpoint held over that lead-in); ``attitude``
    and ``local`` rows sampled at the recorded ``attitude`` / ``local`` times within each run.
    Body rates are sent when the setpoint's type_mask does not ignore them (bits 0-2)."""
    sp_t = rec.times["setpoint"]
    sp_v = rec.values["setpoint"]
    att_t = rec.times["attitude"]
    loc_t = rec.times.get("local", np.zeros(0))
    out_att_t, out_att, out_loc_t, out_loc = [], [], [], []
    for i0, i1 in runs if runs is not None else setpoint_runs(rec):
        t_start = sp_t[i0] - settle_s
        t_end = sp_t[i1 - 1] + 0.02
        ps = _initial_state(rec, t_start, emu.quad)
        cs = AttitudeControllerState()

        def target(i: int) -> AttitudeTarget:
            v = sp_v[i]
            mask = int(v[_CI["type_mask"]]) if np.isfinite(v[_CI["type_mask"]]) else 7
            rates = None if (mask & 7) == 7 else v[_CI["roll_rate"] : _CI["roll_rate"] + 3]
            return AttitudeTarget(v[0:4], rates, emu.thrust_norm(float(v[_CI["thrust"]])))

        # events on the tick grid: samples (state at that tick), then deliveries
        events: dict[int, list] = {}
        for i in range(i0, i1):
            events.setdefault(max(int(round((sp_t[i] - t_start) / TICK_S)), 0), []).append(("sp", i))
        for kind, times in (("att", att_t), ("loc", loc_t)):
            for t in times[(times >= sp_t[i0]) & (times <= t_end)]:
                events.setdefault(int(round((t - t_start) / TICK_S)), []).append((kind, float(t)))
        tick = 0
        first = target(i0)
        plant, cs = fly(emu.attitude, emu.quad, cs, ps, first, TICK_S, 1)
        tick = 1
        pending = None
        last = first
        for k in sorted(events):
            if k > tick:
                plant, cs = fly(emu.attitude, emu.quad, cs, plant, pending or last, TICK_S, k - tick,
                                new_message=pending is not None)
                if pending is not None:
                    last = pending
                pending = None
                tick = k
            for kind, x in events[k]:
                if kind == "att":
                    out_att_t.append(x)
                    out_att.append(_attitude_row(plant.packed))
                elif kind == "loc":
                    out_loc_t.append(x)
                    out_loc.append(_local_row(plant.packed))
                else:
                    pending = target(x)
    n = len(_COLS)
    return rec.with_kinds(attitude=(np.array(out_att_t), np.array(out_att).reshape(-1, n)),
                          local=(np.array(out_loc_t), np.array(out_loc).reshape(-1, n)))


def attitude_difference_deg(rec: Recording, sim: Recording) -> dict:
    """Per axis, RMS and max of the simulated minus the recorded Euler angle (deg) at the
    simulated sample times (the recorded attitude there, yaw unwrapped)."""
    out = {}
    for axis in ("roll", "pitch", "yaw"):
        t, y = rec.col("attitude", axis + "_deg")
        ts, ys = sim.col("attitude", axis + "_deg")
        k = np.isin(t, ts)
        d = (ys - y[k] + 180.0) % 360.0 - 180.0
        out[axis] = dict(rms=float(np.sqrt(np.mean(d * d))), max=float(np.max(np.abs(d))))
    return out
