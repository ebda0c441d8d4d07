"""The vehicle's clock and its settings: the loop periods (:data:`TICK_S`, :data:`OUTER_TICKS`,
:data:`SLOW_EVERY`), the constants of the rules (:data:`FORCE_MAGIC`, :data:`LAND_DETECT_S`,
:data:`OFFBOARD_GAP_S`), and :class:`VehicleSettings`, the parameters in SI (built from a
parameter table by :meth:`sim.autopilot.personality.Personality.settings`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.autopilot.fence import FenceConfig
from sim.autopilot.personality import FenceAction
from sim.autopilot.poscontrol import HorizontalGains, VerticalGains


TICK_S = 0.0025  #: fast-loop period, s (400 Hz)
OUTER_TICKS = 4  #: outer loop every 4 ticks (100 Hz)
OUTER_S = TICK_S * OUTER_TICKS
SLOW_EVERY = 10  #: slow loop every 10 outer steps (10 Hz)
FORCE_MAGIC = 21196  #: COMPONENT_ARM_DISARM param2 that forces arming / disarming
LAND_DETECT_S = 1.0  #: ArduCopter LAND_DETECTOR_TRIGGER_SEC
OFFBOARD_GAP_S = 0.5  #: 2 Hz


@dataclass(frozen=True)
class VehicleSettings:
    """Everything the parameters say, in SI (built by :meth:`sim.autopilot.personality.Personality.settings`)."""

    personality: str = "ardupilot"
    guided_timeout_s: float = 3.0
    thrust_is_thrust: bool = False
    angle_max_rad: float = math.radians(30.0)
    vertical: VerticalGains = VerticalGains()
    horizontal: HorizontalGains = HorizontalGains()
    speed_xy_m_s: float = 5.0
    accel_xy_m_s2: float = 2.5
    pilot_climb_m_s: float = 2.5
    pilot_descent_m_s: float = 2.5
    loiter_speed_m_s: float = 12.5
    takeoff_climb_m_s: float = 2.5
    takeoff_default_alt_m: float | None = None
    land_speed_m_s: float = 0.5
    land_speed_high_m_s: float = 1.5
    land_alt_low_m: float = 10.0
    rtl_alt_m: float = 15.0
    rtl_alt_final_m: float = 0.0
    rtl_climb_min_m: float = 0.0
    rtl_speed_m_s: float = 5.0
    rtl_loiter_s: float = 5.0
    disarm_delay_s: float = 10.0
    disarm_on_land_s: float = 0.0
    offboard_loss_s: float = 1.0
    offboard_loss_action: str = "POSCTL"
    fence: FenceConfig = FenceConfig()
    fence_action: FenceAction = FenceAction.RTL
    battery_capacity_mah: float = 5100.0
    battery_low_v: float = 10.5
    battery_low_action: str | None = None
    arming_checks: bool = True
