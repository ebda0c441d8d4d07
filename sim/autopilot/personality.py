"""Autopilot personalities: what makes the simulated vehicle look like ArduCopter or like PX4.

A :class:`Personality` holds the flight-mode table (name, wire custom_mode, the behaviour that
flies it, whether it needs a position estimate and whether it can be armed in), the parameter
list, the parameter encoding, the HEARTBEAT's autopilot id, and :meth:`Personality.settings`
which turns a parameter table into the SI :class:`sim.autopilot.vehicle.VehicleSettings`.

ArduCopter custom modes (``custom_mode`` = the mode number; ArduCopter/mode.h): STABILIZE 0,
ACRO 1, ALT_HOLD 2, AUTO 3, GUIDED 4, LOITER 5, RTL 6, CIRCLE 7, LAND 9, POSHOLD 16, BRAKE 17,
SMART_RTL 21, GUIDED_NOGPS 20.  Flown here: STABILIZE, ALT_HOLD, GUIDED, LOITER, RTL, LAND,
GUIDED_NOGPS, BRAKE (what MAVSDK's Offboard.stop() asks ArduCopter for); the others are known by name and refused ("Mode change to X failed: not supported
by this simulator").

PX4 custom modes (``custom_mode = main << 16 | sub << 24``; PX4 px4_custom_mode.h): MANUAL 1,
ALTCTL 2, POSCTL 3, AUTO 4 (sub: READY 1, TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6),
ACRO 5, OFFBOARD 6, STABILIZED 7.  Flown: MANUAL, STABILIZED, ALTCTL, POSCTL, OFFBOARD,
AUTO.TAKEOFF, AUTO.LOITER, AUTO.RTL, AUTO.LAND.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from sim.autopilot.fence import FenceConfig, FENCE_TYPE_ALT_MAX, FENCE_TYPE_CIRCLE, FENCE_TYPE_POLYGON
from sim.autopilot.mavparams import ARDUPILOT_PARAMS, PX4_PARAMS, ParamSpec, ParamTable
from sim.physics.params import QuadParams
from sim.autopilot.poscontrol import HorizontalGains, VerticalGains

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

#: The reference SITLs hover below their hover-thrust parameter: ArduCopter 4.5.6 (``--model quad``,
#: 2240 m AMSL) at 0.3504 with MOT_THST_HOVER 0.39, PX4 1.15.4 SIH at 0.4898 with MPC_THR_HOVER 0.50
#: (measured hover thrust of the reference flights).  The emulated airframe hovers at this
#: fraction of the parameter's default, whatever the parameter is later set to.
ARDUCOPTER_HOVER_RATIO = 0.3504 / 0.39
PX4_HOVER_RATIO = 0.4898 / 0.50


class Behaviour(Enum):
    """What the vehicle does in a mode (see :mod:`sim.autopilot.vehicle`)."""

    STABILIZE = "stabilize"  # level with the pilot's (virtual) throttle
    ALT_HOLD = "alt_hold"  # level, hold altitude
    LOITER = "loiter"  # hold position and altitude
    GUIDED = "guided"  # external setpoints (attitude, position, velocity), take-off
    GUIDED_NOGPS = "guided_nogps"  # external attitude setpoints only
    RTL = "rtl"  # climb, return home, loiter, land
    LAND = "land"  # descend and disarm
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF: climb, then AUTO.LOITER
    OFFBOARD = "offboard"  # PX4 OFFBOARD: external setpoints streamed at >= 2 Hz
    BRAKE = "brake"  # stop as quickly as possible and hold position (no pilot input)
    UNSUPPORTED = "unsupported"


@dataclass(frozen=True)
class FlightMode:
    """A mode of a personality: ``name`` as the ground station shows it, ``custom_mode`` as it
    travels in HEARTBEAT / SET_MODE, the :class:`Behaviour`, whether it needs a position estimate
    (GPS fix) and whether arming is allowed in it."""

    name: str
    custom_mode: int
    behaviour: Behaviour
    requires_position: bool
    armable: bool

    @property
    def supported(self) -> bool:
        return self.behaviour is not Behaviour.UNSUPPORTED


class FenceAction(Enum):
    REPORT = "report"
    RTL = "rtl"  # RTL, or LAND if RTL is not possible
    LAND = "land"
    HOLD = "hold"
    TERMINATE = "terminate"


def px4_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode word for a main mode and sub mode."""
    return (main << 16) | (sub << 24)


_B = Behaviour
ARDUCOPTER_MODES: tuple[FlightMode, ...] = (
    FlightMode("STABILIZE", 0, _B.STABILIZE, False, True),
    FlightMode("ACRO", 1, _B.UNSUPPORTED, False, True),
    FlightMode("ALT_HOLD", 2, _B.ALT_HOLD, False, True),
    FlightMode("AUTO", 3, _B.UNSUPPORTED, True, False),
    FlightMode("GUIDED", 4, _B.GUIDED, True, True),
    FlightMode("LOITER", 5, _B.LOITER, True, True),
    FlightMode("RTL", 6, _B.RTL, True, False),
    FlightMode("CIRCLE", 7, _B.UNSUPPORTED, True, False),
    FlightMode("LAND", 9, _B.LAND, False, False),
    FlightMode("DRIFT", 11, _B.UNSUPPORTED, True, True),
    FlightMode("SPORT", 13, _B.UNSUPPORTED, False, True),
    FlightMode("FLIP", 14, _B.UNSUPPORTED, False, False),
    FlightMode("AUTOTUNE", 15, _B.UNSUPPORTED, False, False),
    FlightMode("POSHOLD", 16, _B.UNSUPPORTED, True, True),
    FlightMode("BRAKE", 17, _B.BRAKE, True, False),
    FlightMode("THROW", 18, _B.UNSUPPORTED, True, True),
    FlightMode("GUIDED_NOGPS", 20, _B.GUIDED_NOGPS, False, True),
    FlightMode("SMART_RTL", 21, _B.UNSUPPORTED, True, False),
)

PX4_MODES: tuple[FlightMode, ...] = (
    FlightMode("MANUAL", px4_mode(1), _B.STABILIZE, False, True),
    FlightMode("ALTCTL", px4_mode(2), _B.ALT_HOLD, False, True),
    FlightMode("POSCTL", px4_mode(3), _B.LOITER, True, True),
    FlightMode("AUTO.READY", px4_mode(4, 1), _B.UNSUPPORTED, True, True),
    FlightMode("AUTO.TAKEOFF", px4_mode(4, 2), _B.TAKEOFF, True, True),
    FlightMode("AUTO.LOITER", px4_mode(4, 3), _B.LOITER, True, True),
    FlightMode("AUTO.MISSION", px4_mode(4, 4), _B.UNSUPPORTED, True, True),
    FlightMode("AUTO.RTL", px4_mode(4, 5), _B.RTL, True, False),
    FlightMode("AUTO.LAND", px4_mode(4, 6), _B.LAND, False, False),
    FlightMode("ACRO", px4_mode(5), _B.UNSUPPORTED, False, True),
    FlightMode("OFFBOARD", px4_mode(6), _B.OFFBOARD, True, True),
    FlightMode("STABILIZED", px4_mode(7), _B.STABILIZE, False, True),
)


@dataclass(frozen=True)
class Personality:
    """Everything that differs between the ArduCopter and PX4 faces of the simulator."""

    name: str  # "ardupilot" | "px4"
    autopilot_id: int  # HEARTBEAT.autopilot
    modes: tuple[FlightMode, ...]
    initial_mode: str
    params: tuple[ParamSpec, ...]
    param_encoding: str  # "cast" | "bytewise"
    sysid_param: str

    def mode_by_name(self, name: str) -> FlightMode:
        for m in self.modes:
            if m.name == name.upper():
                return m
        raise KeyError(f"{self.name} has no mode {name!r}; known: {', '.join(m.name for m in self.modes)}")

    def mode_by_custom(self, custom_mode: int) -> FlightMode | None:
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m
        return None

    def default_params(self) -> ParamTable:
        return ParamTable.from_specs(self.params)

    def settings(self, params: ParamTable, quad: QuadParams):
        """The vehicle settings (SI) that a parameter table stands for."""
        from sim.autopilot.vehicle import VehicleSettings  # the vehicle owns the settings type

        if self.name == "ardupilot":
            return _ardupilot_settings(params, quad, VehicleSettings)
        return _px4_settings(params, quad, VehicleSettings)


def _default(specs: tuple[ParamSpec, ...], name: str) -> float:
    for spec in specs:
        if spec.name == name:
            return spec.default
    raise KeyError(name)


def _ardupilot_settings(p: ParamTable, quad: QuadParams, VehicleSettings):
    cm = 0.01
    hover = min(max(p["MOT_THST_HOVER"], 0.125), 0.6875)  # ArduCopter's MOT_THST_HOVER range
    vert = VerticalGains(
        pos_p_1_s=p["PSC_POSZ_P"], vel_p_1_s=p["PSC_VELZ_P"], acc_p=p["PSC_ACCZ_P"], acc_i=p["PSC_ACCZ_I"],
        acc_imax=p["PSC_ACCZ_IMAX"], accel_m_s2=max(p["WPNAV_ACCEL_Z"] * cm, 0.1),
        climb_max_m_s=max(p["WPNAV_SPEED_UP"] * cm, 0.1), descent_max_m_s=max(p["WPNAV_SPEED_DN"] * cm, 0.1),
        hover_throttle=hover, plant_hover_thrust_norm=quad.hover_thrust_norm, angle_boost=p["ATC_ANGLE_BOOST"] != 0,
        true_hover_throttle=ARDUCOPTER_HOVER_RATIO * _default(ARDUPILOT_PARAMS, "MOT_THST_HOVER"),
    )
    horiz = HorizontalGains(pos_p_1_s=p["PSC_POSXY_P"], vel_p_1_s=p["PSC_VELXY_P"], vel_i_1_s2=p["PSC_VELXY_I"],
                            vel_d=p["PSC_VELXY_D"])
    action = {0: FenceAction.REPORT, 1: FenceAction.RTL, 2: FenceAction.LAND, 3: FenceAction.RTL,
              4: FenceAction.LAND, 5: FenceAction.RTL}.get(int(p["FENCE_ACTION"]), FenceAction.RTL)
    fence = FenceConfig(enabled=p["FENCE_ENABLE"] != 0, types=int(p["FENCE_TYPE"]), action=int(p["FENCE_ACTION"]),
                        alt_max_m=p["FENCE_ALT_MAX"], alt_min_m=p["FENCE_ALT_MIN"], radius_m=p["FENCE_RADIUS"],
                        margin_m=p["FENCE_MARGIN"])
    pilot_up = max(p["PILOT_SPEED_UP"] * cm, 0.1)
    land_high = p["LAND_SPEED_HIGH"] * cm if p["LAND_SPEED_HIGH"] > 0 else vert.descent_max_m_s
    rtl_speed = p["RTL_SPEED"] * cm if p["RTL_SPEED"] > 0 else p["WPNAV_SPEED"] * cm
    return VehicleSettings(
        personality="ardupilot",
        guided_timeout_s=max(p["GUID_TIMEOUT"], 0.1),
        thrust_is_thrust=(int(p["GUID_OPTIONS"]) & 8) != 0,
        angle_max_rad=math.radians(min(max(p["ANGLE_MAX"], 1000.0), 8000.0) / 100.0),
        vertical=vert,
        horizontal=horiz,
        speed_xy_m_s=max(p["WPNAV_SPEED"] * cm, 0.2),
        accel_xy_m_s2=max(p["WPNAV_ACCEL"] * cm, 0.5),
        pilot_climb_m_s=pilot_up,
        pilot_descent_m_s=p["PILOT_SPEED_DN"] * cm if p["PILOT_SPEED_DN"] > 0 else pilot_up,
        loiter_speed_m_s=max(p["LOIT_SPEED"] * cm, 0.2),
        takeoff_climb_m_s=vert.climb_max_m_s,
        takeoff_default_alt_m=None,
        land_speed_m_s=max(p["LAND_SPEED"] * cm, 0.3),
        land_speed_high_m_s=land_high,
        land_alt_low_m=p["LAND_ALT_LOW"] * cm,
        rtl_alt_m=p["RTL_ALT"] * cm,
        rtl_alt_final_m=p["RTL_ALT_FINAL"] * cm,
        rtl_climb_min_m=p["RTL_CLIMB_MIN"] * cm,
        rtl_speed_m_s=max(rtl_speed, 0.2),
        rtl_loiter_s=max(p["RTL_LOIT_TIME"], 0.0) / 1000.0,
        disarm_delay_s=max(p["DISARM_DELAY"], 0.0),
        disarm_on_land_s=0.0,
        fence=fence,
        fence_action=action,
        battery_capacity_mah=max(p["BATT_CAPACITY"], 100.0),
        battery_low_v=p["BATT_LOW_VOLT"],
        battery_low_action={1: "LAND", 2: "RTL"}.get(int(p["BATT_FS_LOW_ACT"])),
        arming_checks=p["ARMING_CHECK"] != 0,
    )


def _px4_settings(p: ParamTable, quad: QuadParams, VehicleSettings):
    hover = min(max(p["MPC_THR_HOVER"], 0.1), 0.8)
    climb = max(p["MPC_Z_VEL_MAX_UP"], 0.1)
    vert = VerticalGains(accel_m_s2=max(min(p["MPC_ACC_UP_MAX"], 4.0) * 0.5, 0.5), climb_max_m_s=climb,
                         descent_max_m_s=max(p["MPC_Z_VEL_MAX_DN"], 0.1), hover_throttle=hover,
                         plant_hover_thrust_norm=quad.hover_thrust_norm, angle_boost=False,
                         true_hover_throttle=PX4_HOVER_RATIO * _default(PX4_PARAMS, "MPC_THR_HOVER"))
    gf_action = {0: FenceAction.REPORT, 1: FenceAction.REPORT, 2: FenceAction.HOLD, 3: FenceAction.RTL,
                 4: FenceAction.TERMINATE, 5: FenceAction.LAND}.get(int(p["GF_ACTION"]), FenceAction.HOLD)
    types = FENCE_TYPE_POLYGON
    if p["GF_MAX_VER_DIST"] > 0:
        types |= FENCE_TYPE_ALT_MAX
    if p["GF_MAX_HOR_DIST"] > 0:
        types |= FENCE_TYPE_CIRCLE
    fence = FenceConfig(enabled=int(p["GF_ACTION"]) > 0, types=types, action=int(p["GF_ACTION"]),
                        alt_max_m=p["GF_MAX_VER_DIST"], radius_m=p["GF_MAX_HOR_DIST"], margin_m=0.0)
    loss = {0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "AUTO.RTL", 4: "AUTO.LAND", 5: "AUTO.LOITER",
            6: "TERMINATE", 7: "DISARM"}.get(int(p["COM_OBL_RC_ACT"]), "POSCTL")
    land = max(p["MPC_LAND_SPEED"], 0.2)
    return VehicleSettings(
        personality="px4",
        guided_timeout_s=math.inf,
        thrust_is_thrust=True,
        angle_max_rad=math.radians(min(max(p["MPC_TILTMAX_AIR"], 20.0), 89.0)),
        vertical=vert,
        horizontal=HorizontalGains(),
        speed_xy_m_s=max(p["MPC_XY_CRUISE"], 0.2),
        accel_xy_m_s2=max(p["MPC_ACC_HOR"], 0.5),
        pilot_climb_m_s=climb,
        pilot_descent_m_s=vert.descent_max_m_s,
        loiter_speed_m_s=max(p["MPC_XY_VEL_MAX"], 0.2),
        takeoff_climb_m_s=max(p["MPC_TKO_SPEED"], 0.1),
        takeoff_default_alt_m=max(p["MIS_TAKEOFF_ALT"], 0.5),
        land_speed_m_s=land,
        land_speed_high_m_s=vert.descent_max_m_s,
        land_alt_low_m=p["MPC_LAND_ALT1"],
        rtl_alt_m=p["RTL_RETURN_ALT"],
        rtl_alt_final_m=0.0,
        rtl_climb_min_m=0.0,
        rtl_speed_m_s=max(p["MPC_XY_CRUISE"], 0.2),
        rtl_loiter_s=max(p["RTL_LAND_DELAY"], 0.0),
        disarm_delay_s=max(p["COM_DISARM_PRFLT"], 0.0),
        disarm_on_land_s=max(p["COM_DISARM_LAND"], 0.0),
        offboard_loss_s=max(p["COM_OF_LOSS_T"], 0.0),
        offboard_loss_action=loss,
        fence=fence,
        fence_action=gf_action,
        battery_capacity_mah=max(p["BAT1_CAPACITY"], 100.0),
        battery_low_v=0.0,
        battery_low_action=None,
        arming_checks=True,
    )


ARDUPILOT = Personality("ardupilot", MAV_AUTOPILOT_ARDUPILOTMEGA, ARDUCOPTER_MODES, "STABILIZE", ARDUPILOT_PARAMS,
                        "cast", "SYSID_THISMAV")
PX4 = Personality("px4", MAV_AUTOPILOT_PX4, PX4_MODES, "AUTO.LOITER", PX4_PARAMS, "bytewise", "MAV_SYS_ID")
PERSONALITIES = {"ardupilot": ARDUPILOT, "px4": PX4}
