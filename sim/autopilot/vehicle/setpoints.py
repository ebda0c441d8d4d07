"""Setpoints: SET_ATTITUDE_TARGET and SET_POSITION_TARGET_* in GUIDED, GUIDED_NOGPS and PX4's
OFFBOARD, their timeouts and PX4's offboard stream rules.

:meth:`SetpointsMixin.attitude_target` and :meth:`SetpointsMixin.pva_target` take a validated
setpoint (SI, local NED; :mod:`sim.mavlink.setpoints` parses the messages) and return whether it
was used; the behaviour steps (:meth:`SetpointsMixin._guided_step`, ``_angle_step``,
``_pva_step``, ``_offboard_step``) fly the last one.

* GUIDED: position hold when entered; then the last setpoint:
  - SET_ATTITUDE_TARGET (see :meth:`attitude_target`): the attitude (and body-rate feed-forward)
    or body rates; its thrust is a climb rate (0 = WPNAV_SPEED_DN down, 0.5 = hold, 1 =
    WPNAV_SPEED_UP up) or, with GUID_OPTIONS bit 3, the throttle (MOT_THST_HOVER hovers, ANGLE
    BOOST applies as in ArduCopter's ``set_throttle_out(thrust, true, ...)``).  Landed, a
    positive climb rate or thrust takes off.  No setpoint for GUID_TIMEOUT: level (keeping the
    target's heading), zero rates, zero climb rate (and back to the climb-rate controller).
  - SET_POSITION_TARGET_*: position, velocity, position + velocity, or acceleration targets
    (horizontal controller + altitude/climb controller); velocity and acceleration targets time
    out after GUID_TIMEOUT to a stop.  They never take off.
* GUIDED_NOGPS: SET_ATTITUDE_TARGET only; level with zero climb rate when entered.
* [OFFBOARD]: entered only while a setpoint stream is alive (at least two setpoints, the last
  two at most 0.5 s apart and the last at most 0.5 s old: >= 2 Hz); attitude setpoints' thrust is
  the normalised thrust (MPC_THR_HOVER hovers, no angle boost); position/velocity setpoints as
  GUIDED; no setpoint for COM_OF_LOSS_T: failsafe to COM_OBL_RC_ACT's mode.  PX4 stores
  setpoints in every mode; ArduCopter ignores them outside GUIDED / GUIDED_NOGPS.

Sources: ArduCopter mode_guided.cpp (GUID_TIMEOUT, GUID_OPTIONS bit 3, set_throttle_out), PX4
commander offboard checks (COM_OF_LOSS_T, the 2 Hz stream) and FlightTaskOffboard.
"""

from __future__ import annotations

import math

import numpy as np

from companion.core.frames import quat_from_euler, wrap_pi
from sim.autopilot.attitude import M_QUAT, M_QUAT_RATES, M_RATE
from sim.autopilot.personality import Behaviour
from sim.autopilot.poscontrol import Z_ALT, Z_CLIMB, Z_THRUST
from sim.autopilot.vehicle.messages import AttitudeSetpoint, PvaSetpoint
from sim.autopilot.vehicle.settings import OFFBOARD_GAP_S, OUTER_S
from sim.autopilot.vehicle.states import GuidedSub


class SetpointsMixin:
    """The setpoint handling of :class:`sim.autopilot.vehicle.Vehicle`.  Uses the vehicle's state ``_angle``,
    ``_angle_arrived``, ``_angle_t``, ``_angle_timed_out``, ``_guided``, ``_hold_ne``,
    ``_offboard_att``, ``_offboard_att_t``, ``_offboard_last_t``, ``_offboard_prev_t``,
    ``_offboard_pva``, ``_offboard_pva_t``, ``_pva``, ``_pva_t``, ``_q_level``,
    ``_speed_override``, ``_xy``, ``_yaw_hold``, ``mode``, ``personality``, ``position_ok``,
    ``settings`` and its methods and properties ``_behaviour``, ``_offboard_failsafe``, ``_pos``,
    ``_reset_xy``, ``_stopping_point``, ``_takeoff_hold_step``, ``_target_yaw``, ``_vel``,
    ``_xy_hold``, ``time_s``."""

    def _guided_step(self, t):
        sub = self._guided
        if sub is GuidedSub.ANGLE:
            return self._angle_step(t)
        if sub is GuidedSub.TAKEOFF:
            return self._takeoff_hold_step()
        return self._pva_step(t, self._pva, self._pva_t, timeout=self.settings.guided_timeout_s, may_take_off=False)

    def _angle_step(self, t):
        quat, rates, zm, zv = self._angle
        if t - self._angle_t > self.settings.guided_timeout_s and not self._angle_timed_out:
            # ArduCopter: level at the target's heading, no rates, zero climb, climb-rate control
            self._angle_timed_out = True
            self._angle = quat, rates, zm, zv = quat_from_euler(0.0, 0.0, self._target_yaw()), None, Z_CLIMB, 0.0
        climb = zv > 0.0 if zm in (Z_CLIMB, Z_THRUST) else False
        if quat is None:
            return M_RATE, self._q_level, rates, zm, zv, climb
        return (M_QUAT if rates is None else M_QUAT_RATES), quat, rates, zm, zv, climb

    def _pva_step(self, t, sp: PvaSetpoint | None, sp_t: float, timeout: float, may_take_off: bool):
        pn, pe, pd = self._pos()
        alt = -pd
        if sp is not None and (sp.vel_ned_m_s is not None or sp.accel_ned_m_s2 is not None) and sp.pos_ned_m is None \
                and t - sp_t > timeout:
            # velocity/acceleration targets time out to a stop
            sp = None
            self._pva = None
            self._hold_ne = self._stopping_point()
        if sp is None:
            if self._hold_ne is None:
                self._hold_ne = self._stopping_point()
            q = self._xy_hold(self._hold_ne)
            return M_QUAT, q, None, Z_CLIMB, 0.0, False
        if sp.yaw_rad is not None:
            self._yaw_hold = sp.yaw_rad
        elif sp.yaw_rate_rad_s is not None:
            self._yaw_hold = wrap_pi(self._yaw_hold + sp.yaw_rate_rad_s * OUTER_S)
        vel = sp.vel_ned_m_s
        if vel is None and sp.accel_ned_m_s2 is not None:
            a = sp.accel_ned_m_s2
            vn, ve, vd = self._vel()
            vel = (self._xy.vel_target_n + a[0] * OUTER_S, self._xy.vel_target_e + a[1] * OUTER_S, vd + a[2] * OUTER_S)
        speed = self._speed_override or self.settings.speed_xy_m_s
        if sp.pos_ned_m is not None:
            ff = (vel[0], vel[1]) if vel is not None else (0.0, 0.0)
            q = self._xy_hold((sp.pos_ned_m[0], sp.pos_ned_m[1]), ff, speed=speed)
            target_alt = -sp.pos_ned_m[2]
            wants = may_take_off and target_alt > alt + 0.2
            return M_QUAT, q, None, Z_ALT, target_alt, wants
        # velocity control, position-stabilised around a target that follows the velocity
        if self._hold_ne is None:
            self._hold_ne = (pn, pe)
        hn = self._hold_ne[0] + vel[0] * OUTER_S
        he = self._hold_ne[1] + vel[1] * OUTER_S
        en, ee = hn - pn, he - pe
        d = math.hypot(en, ee)
        if d > 2.0:  # a leash, so a blocked vehicle does not wind the target away
            hn, he = pn + en * 2.0 / d, pe + ee * 2.0 / d
        self._hold_ne = (hn, he)
        q = self._xy_hold(self._hold_ne, (vel[0], vel[1]), speed=max(speed, math.hypot(vel[0], vel[1])))
        wants = may_take_off and vel[2] < -0.1
        return M_QUAT, q, None, Z_CLIMB, -vel[2], wants

    def _offboard_step(self, t):
        s = self.settings
        if t - self._offboard_last_t > s.offboard_loss_s:
            self._offboard_failsafe()
            return self._behaviour(t) if self.mode.behaviour is not Behaviour.OFFBOARD else \
                (M_QUAT, self._q_level, None, Z_CLIMB, 0.0, False)
        if self._guided is GuidedSub.ANGLE:
            return self._angle_step(t)
        return self._pva_step(t, self._offboard_pva, self._offboard_last_t, timeout=math.inf, may_take_off=True)

    def _interpret_thrust(self, thrust: float) -> tuple[int, float]:
        """(z mode, z value) of a SET_ATTITUDE_TARGET thrust in the current mode."""
        s = self.settings
        if s.thrust_is_thrust or self.mode.behaviour is Behaviour.OFFBOARD:
            return Z_THRUST, min(max(thrust, 0.0), 1.0)
        t = min(max(thrust, 0.0), 1.0)
        if t == 0.5:
            return Z_CLIMB, 0.0
        if t > 0.5:
            return Z_CLIMB, (t - 0.5) * 2.0 * s.vertical.climb_max_m_s
        return Z_CLIMB, (t - 0.5) * 2.0 * s.vertical.descent_max_m_s

    def attitude_target(self, sp: AttitudeSetpoint) -> bool:
        """A SET_ATTITUDE_TARGET (already validated).  Returns whether it was used: ArduCopter
        uses it in GUIDED / GUIDED_NOGPS only; PX4 keeps it as the offboard setpoint in every
        mode and flies it in OFFBOARD."""
        t = self.time_s
        b = self.mode.behaviour
        if self.personality.name == "px4":
            self._note_offboard(t)
            self._offboard_att = sp
            self._offboard_att_t = t
            if b is Behaviour.OFFBOARD:
                self._apply_offboard_att(sp)
            return True
        if b not in (Behaviour.GUIDED, Behaviour.GUIDED_NOGPS):
            return False
        zm, zv = self._interpret_thrust(sp.thrust)
        prev = self._guided
        self._guided = GuidedSub.ANGLE
        quat = None if sp.quat_ned_frd is None else np.asarray(sp.quat_ned_frd, dtype=np.float64)
        rates = None if sp.rate_frd_rad_s is None else np.asarray(sp.rate_frd_rad_s, dtype=np.float64)
        self._angle = (quat, rates, zm, zv)
        self._angle_t = t
        self._angle_timed_out = False
        self._angle_arrived = True
        if prev is not GuidedSub.ANGLE:
            self._hold_ne = None
        return True

    def _apply_offboard_att(self, sp: AttitudeSetpoint) -> None:
        zm, zv = self._interpret_thrust(sp.thrust)
        self._guided = GuidedSub.ANGLE
        quat = None if sp.quat_ned_frd is None else np.asarray(sp.quat_ned_frd, dtype=np.float64)
        rates = None if sp.rate_frd_rad_s is None else np.asarray(sp.rate_frd_rad_s, dtype=np.float64)
        self._angle = (quat, rates, zm, zv)
        self._angle_t = self.time_s
        self._angle_timed_out = False
        self._angle_arrived = True

    def pva_target(self, sp: PvaSetpoint) -> bool:
        """A SET_POSITION_TARGET_* (validated, local NED).  ArduCopter: GUIDED only; PX4: kept
        as the offboard setpoint, flown in OFFBOARD.  Returns whether it was used."""
        t = self.time_s
        b = self.mode.behaviour
        if self.personality.name == "px4":
            self._note_offboard(t)
            self._offboard_pva = sp
            self._offboard_pva_t = t
            if b is Behaviour.OFFBOARD:
                self._start_pva(sp)
            return True
        if b is not Behaviour.GUIDED or not self.position_ok:
            return False
        self._start_pva(sp)
        return True

    def _start_pva(self, sp: PvaSetpoint) -> None:
        if self._guided is not GuidedSub.PVA or (self._pva is not None and (self._pva.pos_ned_m is None) != (sp.pos_ned_m is None)):
            self._reset_xy()
            self._hold_ne = None
        self._guided = GuidedSub.PVA
        self._pva = sp
        self._pva_t = self.time_s
        if sp.pos_ned_m is None and self._hold_ne is None:
            pn, pe, _ = self._pos()
            self._hold_ne = (pn, pe)

    def _note_offboard(self, t: float) -> None:
        self._offboard_prev_t = self._offboard_last_t
        self._offboard_last_t = t

    def offboard_stream_alive(self) -> bool:
        """PX4: at least two setpoints, the last two at most 0.5 s apart and the last at most
        0.5 s old (a >= 2 Hz stream)."""
        t = self.time_s
        return (t - self._offboard_last_t <= OFFBOARD_GAP_S
                and self._offboard_last_t - self._offboard_prev_t <= OFFBOARD_GAP_S)
