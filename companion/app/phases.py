"""Mission phases of ``companion fly`` as a transition table, and the failsafe predicates.

Phases
------
``CONNECTING``   waiting for the autopilot's heartbeat
``PREFLIGHT``    reading what the flight relies on (parameters, home, position) and checking it
``WAITING``      the field workflow: waiting for the pilot to arm, take off and select GUIDED
                 (ArduCopter) or OFFBOARD (PX4); nothing is commanded
``TAKEOFF``      only with ``--arm --takeoff``: the companion selects GUIDED, arms and takes off
``FOLLOWING``    engaged: one setpoint per telemetry sample
``STOOD_DOWN``   someone else changed the mode; no setpoints; engages again only when the pilot
                 selects GUIDED/OFFBOARD again
``FAILSAFE``     a failsafe fired; the vehicle was handed a hold/land mode; as STOOD_DOWN after
``ENDING``       the end condition was reached and the end action (hold / land / return) commanded
``DONE``         the mission is over (also: disarmed, or no hand-back within ``--handback-timeout``,
                 while stood down or after a failsafe)
``ABORTED``      preflight refused, Ctrl-C/SIGTERM, or the link was lost before or after following

An event the table does not list for the current phase raises :class:`IllegalTransition`.

Who chose the mode (:data:`AUTHORITY`)
--------------------------------------
A hand-back (the pilot selecting GUIDED/OFFBOARD after a stand-down or a failsafe) is recognised
only once the effect of the companion's own last mode command has been seen.  Heartbeats sent
before a commanded switch took effect still show GUIDED/OFFBOARD, arrive late (queued in the link,
or behind a busy companion) and must not read as the pilot handing control back:

``PILOT``      the mode the heartbeats show is not the companion's doing; a GUIDED/OFFBOARD
               selection is the pilot's
``COMMANDED``  the companion commanded a mode (failsafe hold/land, end action, Ctrl-C hold) and no
               heartbeat has shown a mode other than GUIDED/OFFBOARD since: a GUIDED/OFFBOARD
               heartbeat now is stale, from before the switch
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from flowpilot.statemachine import IllegalTransition, TransitionTable  # noqa: F401 (re-exported)

from companion.core.control import wind_hold_exceeded


class Phase(enum.Enum):
    CONNECTING = "connecting"
    PREFLIGHT = "preflight"
    WAITING = "waiting"
    TAKEOFF = "takeoff"
    FOLLOWING = "follow"
    STOOD_DOWN = "stood_down"
    FAILSAFE = "failsafe"
    ENDING = "ending"
    DONE = "done"
    ABORTED = "aborted"


class Ev(enum.Enum):
    CONNECTED = "connected"
    PREFLIGHT_OK = "preflight_ok"
    PREFLIGHT_FAILED = "preflight_failed"
    PILOT_ENGAGED = "pilot_engaged"  # armed, in the air, GUIDED/OFFBOARD selected by the pilot
    AUTO_TAKEOFF = "auto_takeoff"  # --arm --takeoff
    TAKEOFF_DONE = "takeoff_done"
    TAKEOFF_FAILED = "takeoff_failed"
    MODE_LOST = "mode_lost"  # the mode left GUIDED/OFFBOARD, not by the companion
    HANDED_BACK = "handed_back"  # the pilot selected GUIDED/OFFBOARD again
    END_REACHED = "end_reached"
    END_DONE = "end_done"
    FAILSAFE = "failsafe"
    INTERRUPT = "interrupt"
    LINK_LOST = "link_lost"
    DISARMED = "disarmed"  # seen disarmed while stood down or after a failsafe (landed)
    HANDBACK_TIMEOUT = "handback_timeout"  # no hand-back within --handback-timeout


P, E = Phase, Ev
PHASES = TransitionTable(
    "mission phase",
    {
        (P.CONNECTING, E.CONNECTED): P.PREFLIGHT,
        (P.CONNECTING, E.INTERRUPT): P.ABORTED,
        (P.CONNECTING, E.LINK_LOST): P.ABORTED,
        (P.PREFLIGHT, E.PREFLIGHT_OK): P.WAITING,
        (P.PREFLIGHT, E.PREFLIGHT_FAILED): P.ABORTED,
        (P.PREFLIGHT, E.INTERRUPT): P.ABORTED,
        (P.PREFLIGHT, E.LINK_LOST): P.ABORTED,
        (P.WAITING, E.PILOT_ENGAGED): P.FOLLOWING,
        (P.WAITING, E.AUTO_TAKEOFF): P.TAKEOFF,
        (P.WAITING, E.INTERRUPT): P.ABORTED,
        (P.WAITING, E.LINK_LOST): P.ABORTED,
        (P.TAKEOFF, E.TAKEOFF_DONE): P.FOLLOWING,
        (P.TAKEOFF, E.TAKEOFF_FAILED): P.ABORTED,
        (P.TAKEOFF, E.MODE_LOST): P.STOOD_DOWN,
        (P.TAKEOFF, E.FAILSAFE): P.FAILSAFE,
        (P.TAKEOFF, E.INTERRUPT): P.ABORTED,
        (P.TAKEOFF, E.LINK_LOST): P.ABORTED,
        (P.FOLLOWING, E.MODE_LOST): P.STOOD_DOWN,
        (P.FOLLOWING, E.END_REACHED): P.ENDING,
        (P.FOLLOWING, E.FAILSAFE): P.FAILSAFE,
        (P.FOLLOWING, E.INTERRUPT): P.ABORTED,
        (P.FOLLOWING, E.LINK_LOST): P.FAILSAFE,
        (P.STOOD_DOWN, E.HANDED_BACK): P.FOLLOWING,
        (P.STOOD_DOWN, E.DISARMED): P.DONE,
        (P.STOOD_DOWN, E.HANDBACK_TIMEOUT): P.DONE,
        (P.STOOD_DOWN, E.INTERRUPT): P.ABORTED,
        (P.STOOD_DOWN, E.LINK_LOST): P.ABORTED,
        (P.FAILSAFE, E.HANDED_BACK): P.FOLLOWING,
        (P.FAILSAFE, E.DISARMED): P.DONE,
        (P.FAILSAFE, E.HANDBACK_TIMEOUT): P.DONE,
        (P.FAILSAFE, E.INTERRUPT): P.ABORTED,
        (P.FAILSAFE, E.LINK_LOST): P.ABORTED,
        (P.ENDING, E.END_DONE): P.DONE,
        (P.ENDING, E.MODE_LOST): P.DONE,
        (P.ENDING, E.INTERRUPT): P.DONE,
        (P.ENDING, E.LINK_LOST): P.DONE,
    },
)




class Authority(enum.Enum):
    PILOT = "pilot"
    COMMANDED = "commanded"


class ModeEv(enum.Enum):
    COMMANDED = "the companion commanded a mode"
    CONTROL_SEEN = "a heartbeat in GUIDED/OFFBOARD"
    OTHER_SEEN = "a heartbeat in another mode"


A, M = Authority, ModeEv
AUTHORITY = TransitionTable(
    "mode authority",
    {
        (A.PILOT, M.COMMANDED): A.COMMANDED,
        (A.PILOT, M.CONTROL_SEEN): A.PILOT,
        (A.PILOT, M.OTHER_SEEN): A.PILOT,
        (A.COMMANDED, M.COMMANDED): A.COMMANDED,
        (A.COMMANDED, M.CONTROL_SEEN): A.COMMANDED,  # stale: sent before the command took effect
        (A.COMMANDED, M.OTHER_SEEN): A.PILOT,  # the command's effect (or the pilot's own choice) seen
    },
)


# --- the modes of each firmware --------------------------------------------------------------------

# What the companion flies in, and the mode each hand-back asks for, as pymavlink names them.
CONTROL_MODE = {"ardupilot": "GUIDED", "px4": "OFFBOARD"}
HOLD_MODE = {"ardupilot": "LOITER", "px4": "LOITER"}
END_ACTION_MODE = {
    "ardupilot": {"hold": "LOITER", "land": "LAND", "return": "RTL"},
    "px4": {"hold": "LOITER", "land": "LAND", "return": "RTL"},
}
LAND_MODE = {"ardupilot": "LAND", "px4": "LAND"}


# --- failsafes --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Failsafe:
    """Why the companion stood down and which mode it handed the vehicle (``hand_to``: "hold" or
    "land")."""

    reason: str
    hand_to: str = "hold"


def check_wind(hold_share: float, hold_share_max: float) -> Failsafe | None:
    """The wind check at engagement (pure): holding the vehicle as the autopilot hands it over
    (holding station) takes ``hold_share_max`` of the lean limit's tilt or more
    (:attr:`ControlOutput.hold_share <companion.core.control.ControlOutput.hold_share>` of the
    first tick, the observer's estimate started from the measured tilt): the airframe cannot hold
    itself in that wind, let alone follow the field, so the companion does not follow and the
    vehicle is landed where it is (PX4's COM_WIND_MAX_ACT can do the same on its wind estimate)."""
    if wind_hold_exceeded(hold_share, hold_share_max):
        return Failsafe(f"wind: holding station takes {100.0 * hold_share:.0f} % of the lean limit's tilt "
                        f"(limits.wind_hold_share_max {hold_share_max:g}): the airframe cannot fly in it",
                        hand_to="land")
    return None


def check_position(
    pos_enu_m,
    speed_m_s: float,
    fence_radius_m: float,
    fence_alt_max_m: float,
    speed_max_m_s: float,
    clearances_m: list[tuple[str, float]],
    min_clearance_m: float,
) -> Failsafe | None:
    """The failsafes a telemetry sample can trip while following (pure):

    * the vehicle outside the mission fence (inclusion cylinder around home): hold;
    * closer to an obstacle's real wall than ``limits.min_clearance_m``: hold;
    * faster than ``limits.speed_max_m_s``: hold;
    * a non-finite position: land (no position to hold)."""
    x, y, z = (float(v) for v in pos_enu_m)
    if not all(math.isfinite(v) for v in (x, y, z, speed_m_s)):
        return Failsafe("position estimate is not finite", hand_to="land")
    distance = math.hypot(x, y)
    if distance > fence_radius_m or z > fence_alt_max_m:
        return Failsafe(
            f"outside the mission fence ({distance:.1f} m from home, {z:.1f} m up; fence {fence_radius_m:g} m, "
            f"ceiling {fence_alt_max_m:g} m)"
        )
    for name, clearance in clearances_m:
        if clearance < min_clearance_m:
            return Failsafe(f"{clearance:.2f} m from obstacle {name!r}, inside limits.min_clearance_m {min_clearance_m:g} m")
    if speed_m_s > speed_max_m_s:
        return Failsafe(f"speed {speed_m_s:.2f} m/s above limits.speed_max_m_s {speed_max_m_s:g} m/s")
    return None
