"""The vehicle's state machines as transition tables
(:class:`flowpilot.statemachine.TransitionTable`; an illegal move raises with the state and the
event named):

* :data:`PHASES`: disarmed -> landed (armed on the ground, ArduCopter's land_complete) -> flying,
  and back;
* :data:`RTL_STAGES`: climb to the return altitude -> return above home -> loiter -> descend.

:class:`GuidedSub` says which kind of setpoint GUIDED (and OFFBOARD) is flying.
"""

from __future__ import annotations

from enum import Enum

from flowpilot.statemachine import TransitionTable


class Phase(Enum):
    DISARMED = "disarmed"
    LANDED = "landed"  # armed, on the ground (ArduCopter's land_complete)
    FLYING = "flying"


class PhaseEvent(Enum):
    ARM_ON_GROUND = "arm on the ground"
    ARM_IN_AIR = "arm in the air"
    TAKE_OFF = "take off"
    TOUCH_DOWN = "touch down"
    DISARM = "disarm"


PHASES = TransitionTable("vehicle phase", {
    (Phase.DISARMED, PhaseEvent.ARM_ON_GROUND): Phase.LANDED,
    (Phase.DISARMED, PhaseEvent.ARM_IN_AIR): Phase.FLYING,
    (Phase.LANDED, PhaseEvent.TAKE_OFF): Phase.FLYING,
    (Phase.FLYING, PhaseEvent.TOUCH_DOWN): Phase.LANDED,
    (Phase.LANDED, PhaseEvent.DISARM): Phase.DISARMED,
    (Phase.FLYING, PhaseEvent.DISARM): Phase.DISARMED,
})


class RtlStage(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LOITER = "loiter"
    DESCEND = "descend"


class RtlEvent(Enum):
    AT_ALTITUDE = "at return altitude"
    AT_HOME = "above home"
    LOITER_DONE = "loiter time over"


RTL_STAGES = TransitionTable("RTL", {
    (RtlStage.CLIMB, RtlEvent.AT_ALTITUDE): RtlStage.RETURN,
    (RtlStage.RETURN, RtlEvent.AT_HOME): RtlStage.LOITER,
    (RtlStage.LOITER, RtlEvent.LOITER_DONE): RtlStage.DESCEND,
})


class GuidedSub(Enum):
    PVA = "position/velocity"
    ANGLE = "attitude"
    TAKEOFF = "take-off"
