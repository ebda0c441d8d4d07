"""The emulated autopilot's flight logic (:class:`Vehicle`): modes, arming with pre-arm checks,
GUIDED / OFFBOARD setpoints, take-off, LOITER / ALT_HOLD / LAND / RTL / BRAKE, the landing
detector, failsafes and telemetry.  Sans-I/O: Python calls with SI values in, :class:`Outcome`
values and events out, time only through :meth:`Vehicle.advance` (:mod:`sim.mavlink` is its
MAVLink face).

=====================  ====================================================================
module                 concern
=====================  ====================================================================
``core``               :class:`Vehicle`: state, settings, time, the outer step, telemetry
``settings``           loop periods and rule constants, :class:`VehicleSettings`
``messages``           outcomes, events, setpoints, :class:`Telemetry` (all immutable)
``states``             the phase and RTL-stage transition tables, the GUIDED sub-mode
``modes``              each mode's behaviour, mode requests and mode entry
``takeoff``            MAV_CMD_NAV_TAKEOFF and the take-off climb
``setpoints``          GUIDED / GUIDED_NOGPS / OFFBOARD setpoints, GUID_TIMEOUT, the
                       offboard stream rules
``arming``             pre-arm checks, arming, disarming, flight termination
``failsafes``          landing detector, auto-disarm, battery, fence, offboard loss
=====================  ====================================================================

Each concern's handlers are a mixin of :class:`Vehicle` (they share the whole vehicle state;
each mixin's docstring names the attributes it uses); the data and the tables are plain frozen
dataclasses, enums and :class:`flowpilot.statemachine.TransitionTable` values.
"""

from sim.autopilot.vehicle.core import Vehicle
from sim.autopilot.vehicle.messages import (
    ArmingChanged, AttitudeSetpoint, HomeChanged, LandedState, ModeChanged, Outcome, PilotSticks, PvaSetpoint, Result,
    Severity, StatusText, Telemetry,
)
from sim.autopilot.vehicle.settings import FORCE_MAGIC, VehicleSettings
from sim.autopilot.vehicle.states import PHASES, Phase, PhaseEvent

__all__ = [
    "FORCE_MAGIC", "PHASES", "ArmingChanged", "AttitudeSetpoint", "HomeChanged", "LandedState", "ModeChanged",
    "Outcome", "Phase", "PhaseEvent", "PilotSticks", "PvaSetpoint", "Result", "Severity", "StatusText", "Telemetry",
    "Vehicle", "VehicleSettings",
]
