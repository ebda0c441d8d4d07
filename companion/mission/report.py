"""The flight report: figures of merit computed from a flight log's columns.

The same function serves ``companion simulate`` and ``companion fly``; times are seconds from
the first logged tick of the follow phase.  Definitions:

``t_velocity_settled_s``        speed error < 0.01 m/s from then on (None: never)
``t_velocity_converged_s``      the first time the speed error fell below 0.01 m/s
``max_speed_error_after_settled_m_s``  the largest speed error after ``t_velocity_converged_s``:
                                 the "humps" of the paper's Fig. 8 (after the first settling, which
                                 is when the paper says the field is reached)
``speed_error_p50_after_10s_m_s``, ``speed_error_p95_after_10s_m_s``, ``speed_error_max_after_10s_m_s``
                                 median, 95th percentile and maximum of the speed error from 10 s
                                 into the follow phase (``STEADY_FROM_S``: past the initial
                                 acceleration of every shipped mission, and fixed, so a slowdown
                                 shows wherever it happens, before or after the first convergence)
``longest_speed_error_above_0_1_after_10s_s``  the longest stretch, in seconds, of a speed error
                                 above 0.1 m/s from 10 s on (0.0: none), and
                                 ``t_longest_speed_error_above_0_1_s`` when it began (None: none)
``t_path_settled_s``            position error < 0.05 m from then on
``t_path_within_0_5m_s``        position error < 0.5 m from then on
``final_speed_m_s``             horizontal ground speed at the last tick
``min_clearance_m``             closest approach to an obstacle's real wall (not the margin),
                                negative inside; None without obstacles
``collided``                    min_clearance_m < 0
``max_tilt_deg``                largest tilt of the body z axis from the vertical
``t_path_reached_s``            first time within ``PATH_NEAR_M`` (0.5 m) of the path (None: never)
``completed``                   the follow phase reached its end condition with status ``completed``

How an offline flight ended (:func:`end_status`): ``completed`` when the end condition was met and
the vehicle came within ``PATH_NEAR_M`` of the path at some time; ``never_reached`` when it never
did (whatever ended the flight: laps, time, ``--duration`` or the time cap); ``laps_not_flown``
when it reached the path but the time cap ended the flight before the laps asked; ``collided``
replaces any of these three when the vehicle entered an obstacle; ``diverged`` stands.

The speed error is |v_xy - Kv V| (eq. 15's [e_x', e_y']); the position error is the distance to the
closest point of the path (eq. 27's xi-tilde).
"""

from __future__ import annotations

import enum
import math

import numpy as np


class Status(str, enum.Enum):
    """How a flight ended."""

    COMPLETED = "completed"  # end condition reached
    COLLIDED = "collided"  # entered an obstacle (the flight went on: obstacles are virtual)
    DIVERGED = "diverged"  # left the fence or produced a non-finite state; stopped
    FAILSAFE = "failsafe"  # a failsafe ended the follow phase
    STOOD_DOWN = "stood_down"  # the pilot took control
    INTERRUPTED = "interrupted"  # Ctrl-C / SIGTERM
    INCOMPLETE = "incomplete"  # ended (duration) before the end condition
    REFUSED = "refused"  # preflight refused to fly (no vehicle, or the vehicle does not fit)
    NEVER_REACHED = "never_reached"  # never came within PATH_NEAR_M of the path (offline flights)
    LAPS_NOT_FLOWN = "laps_not_flown"  # reached the path, but the time cap came before the laps


# statuses a collision replaces: the flight went on and ended in one of these
_COLLISION_REPLACES = (Status.COMPLETED, Status.NEVER_REACHED, Status.LAPS_NOT_FLOWN)


SPEED_SETTLED_M_S = 0.01
STEADY_FROM_S = 10.0  # the follow phase's steady part starts this long after engaging
SLOW_SPEED_ERROR_M_S = 0.1
PATH_SETTLED_M = 0.05
PATH_NEAR_M = 0.5


def settled_time(t: np.ndarray, err: np.ndarray, threshold: float) -> float | None:
    """First time after which err < threshold holds to the end; None if it does not hold at the
    last sample."""
    if len(t) == 0:
        return None
    bad = np.nonzero(~(err < threshold))[0]
    if len(bad) == 0:
        return float(t[0])
    last = bad[-1]
    return None if last + 1 >= len(t) else float(t[last + 1])


def first_time_below(t: np.ndarray, err: np.ndarray, threshold: float) -> float | None:
    idx = np.nonzero(err < threshold)[0]
    return float(t[idx[0]]) if len(idx) else None


def longest_stretch_above(t: np.ndarray, err: np.ndarray, threshold: float) -> tuple[float, float | None]:
    """(duration s, start time s) of the longest run of consecutive ticks with err > threshold;
    each tick lasts until the next (the last one a median tick); (0.0, None) when there is none."""
    if len(t) == 0:
        return 0.0, None
    dt = np.diff(t)
    dt = np.append(dt, np.median(dt) if len(dt) else 0.0)
    best, best_start, run, start = 0.0, None, 0.0, None
    for i in range(len(t)):
        if err[i] > threshold:
            if start is None:
                start, run = float(t[i]), 0.0
            run += float(dt[i])
            if run > best:
                best, best_start = run, start
        else:
            start = None
    return best, best_start


def end_status(end_condition_met: bool, reached_path: bool, diverged: bool = False, failsafe: bool = False) -> Status:
    """How an offline flight ended: ``diverged`` stops it, and a failsafe (the wind's) lands it;
    else ``never_reached`` if it never came within ``PATH_NEAR_M`` of the path, else ``completed``
    if the end condition was met, else (the time cap ended it) ``laps_not_flown``.  A collision is
    applied by :func:`flight_report`."""
    if diverged:
        return Status.DIVERGED
    if failsafe:
        return Status.FAILSAFE
    if not reached_path:
        return Status.NEVER_REACHED
    return Status.COMPLETED if end_condition_met else Status.LAPS_NOT_FLOWN


def _maybe(x: float | None, ndigits: int = 4) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), ndigits)


def flight_report(columns: dict, status: Status | str, extra: dict | None = None) -> dict:
    """Report of the follow phase of a flight from its log columns (see module docstring).  Without
    a ``phase`` column every row is of the follow phase."""
    t_all = columns["t_s"]
    phase = columns.get("phase")
    if phase is None:
        follow = np.ones(len(t_all), dtype=bool)
    else:
        follow = np.array([p == "follow" for p in phase], dtype=bool)
    t = t_all[follow]
    t = t - t[0] if len(t) else t
    speed_err = columns["speed_error_m_s"][follow]
    path_err = columns["path_error_m"][follow]
    clearance = columns["clearance_m"][follow]
    t_conv = first_time_below(t, speed_err, SPEED_SETTLED_M_S)
    if t_conv is not None:
        after = speed_err[t >= t_conv]
        max_after = float(after.max()) if len(after) else None
    else:
        max_after = None
    steady = speed_err[t >= STEADY_FROM_S] if len(t) else speed_err
    steady_t = t[t >= STEADY_FROM_S] if len(t) else t
    slow_s, slow_start = longest_stretch_above(steady_t, steady, SLOW_SPEED_ERROR_M_S)
    has_obstacles = bool(np.any(np.isfinite(clearance)))
    min_clearance = float(np.nanmin(clearance)) if has_obstacles else None
    speed = np.hypot(columns["vel_east_m_s"][follow], columns["vel_north_m_s"][follow])
    status = Status(status)
    report = {
        "status": status.value,
        "completed": status == Status.COMPLETED,
        "duration_s": _maybe(float(t[-1]) if len(t) else 0.0, 3),
        "t_velocity_settled_s": _maybe(settled_time(t, speed_err, SPEED_SETTLED_M_S), 3),
        "t_velocity_converged_s": _maybe(t_conv, 3),
        "t_path_settled_s": _maybe(settled_time(t, path_err, PATH_SETTLED_M), 3),
        "t_path_within_0_5m_s": _maybe(settled_time(t, path_err, PATH_NEAR_M), 3),
        "t_path_reached_s": _maybe(first_time_below(t, path_err, PATH_NEAR_M), 3),
        "final_speed_m_s": _maybe(float(speed[-1]) if len(speed) else None),
        "max_speed_error_after_settled_m_s": _maybe(max_after),
        "speed_error_p50_after_10s_m_s": _maybe(float(np.percentile(steady, 50)) if len(steady) else None),
        "speed_error_p95_after_10s_m_s": _maybe(float(np.percentile(steady, 95)) if len(steady) else None),
        "speed_error_max_after_10s_m_s": _maybe(float(np.max(steady)) if len(steady) else None),
        "longest_speed_error_above_0_1_after_10s_s": _maybe(slow_s if len(steady) else None, 3),
        "t_longest_speed_error_above_0_1_s": _maybe(slow_start, 3),
        "final_path_error_m": _maybe(float(path_err[-1]) if len(path_err) else None),
        "min_clearance_m": _maybe(min_clearance),
        "collided": bool(min_clearance is not None and min_clearance < 0.0),
        "max_tilt_deg": _maybe(float(np.max(columns["tilt_deg"][follow])) if len(t) else None, 3),
        "max_speed_m_s": _maybe(float(np.max(speed)) if len(speed) else None),
        # the least share of the field's speed the law's speed governor asked for (1: it never
        # slowed; None: a log without the column)
        "min_speed_share": _maybe(float(np.min(columns["speed_share"][follow]))
                                  if "speed_share" in columns and len(t) else None),
        # the most that holding the vehicle took of the lean limit (None: a log without it)
        "max_hold_share": _maybe(float(np.max(columns["hold_share"][follow]))
                                 if "hold_share" in columns and len(t) else None),
        "ticks": int(len(t)),
    }
    if report["collided"] and status in _COLLISION_REPLACES:
        report["status"] = Status.COLLIDED.value
        report["completed"] = False
    if extra:
        report.update(extra)
    return report


def segment_figures(t: np.ndarray, path_err: np.ndarray, speed_err: np.ndarray, t0_s: float) -> dict | None:
    """Convergence onto a path flown from ``t0_s`` (a DO_ORBIT, a change in flight), times from then:
    ``t_within_0_5m_s`` / ``t_within_0_1m_s`` the position error below 0.5 / 0.1 m from then on (None:
    not at the end), ``path_error_*_m`` and ``speed_error_*_m_s`` its median, 95th percentile and
    maximum once within 0.1 m for good (the steady cross-track and speed errors, the position error's
    maximum below 0.1 m by that definition; None: never), ``flown_s``."""
    t, path_err, speed_err = (np.asarray(a, dtype=float) for a in (t, path_err, speed_err))
    keep = t >= t0_s
    if not keep.any():
        return None
    t, path_err, speed_err = t[keep] - t0_s, path_err[keep], speed_err[keep]
    out: dict = {"flown_s": round(float(t[-1]), 3), "initial_path_error_m": round(float(path_err[0]), 3)}
    for name, threshold in (("t_within_0_5m_s", 0.5), ("t_within_0_1m_s", 0.1)):
        at = settled_time(t, path_err, threshold)
        out[name] = None if at is None else round(at, 3)
    start = out["t_within_0_1m_s"]
    steady = t >= start if start is not None else np.zeros(len(t), dtype=bool)
    for name, values, unit in (("path_error", path_err, "m"), ("speed_error", speed_err, "m_s")):
        v = values[steady]
        for stat, fn in (("p50", np.median), ("p95", lambda a: np.percentile(a, 95)), ("max", np.max)):
            out[f"{name}_{stat}_{unit}"] = round(float(fn(v)), 4) if len(v) else None
    return out
