"""Position, velocity and altitude control of the emulated autopilot (after ArduCopter's
AC_PosControl), and the compiled 400 Hz fast loop that runs the vertical controller, the attitude
controller (:mod:`sim.autopilot.attitude`) and the plant (:mod:`sim.physics.plant`) together.

Vertical (compiled, every 2.5 ms tick; "up" is -z NED):

* ``Z_CLIMB``  a climb-rate demand (m/s, up positive).  The target climb rate moves toward it at
  the vertical acceleration limit, the target altitude integrates the target climb rate (so a zero
  demand holds the altitude reached, as ArduCopter's ``set_pos_target_z_from_climb_rate`` does),
  the altitude error is clipped to a leash (3 m above, 2 m below: ArduCopter's stopping
  distances; 0.3 m above while on the ground, so the target cannot run away before lift-off) and
      climb_cmd  = climb_target + sqrt_controller(alt_target - alt, PSC_POSZ_P, accel_z)
      accel_cmd  = PSC_VELZ_P (climb_cmd - climb) + d(climb_target)/dt             (m/s^2)
      throttle   = MOT_THST_HOVER + 0.001 (PSC_ACCZ_P e + I),  e = 100 (accel_cmd - accel) cm/s^2
  with the error low-passed at 20 Hz, I += PSC_ACCZ_I e dt clipped to +-PSC_ACCZ_IMAX and frozen
  while the throttle saturates in the error's direction.  Entering it from a thrust or idle mode
  starts the targets at the measured altitude and climb rate and the integrator at the last
  thrust demand's throttle (ArduCopter's ``init_z_controller``), or at hover when taking off from
  idle.
* ``Z_ALT``    an altitude target (m above home): the climb demand is
  sqrt_controller(z_value - target altitude), clipped to [-descent max, climb max], then as
  ``Z_CLIMB``: the target altitude moves at most at the climb/descent limit and stops at z_value.
* ``Z_THRUST`` a throttle 0..1 straight from the caller.
* ``Z_IDLE``   armed on the ground: throttle 0 (rotors at idle).
* ``Z_OFF``    disarmed: no thrust, no torque, rotors stopped.

Throttle to thrust: ArduCopter's throttle space has MOT_THST_HOVER at hover; the simulated
airframe hovers at ``QuadParams.hover_thrust_norm``.  The fast loop scales
``thrust_norm = throttle * k_thr`` with ``k_thr = hover_thrust_norm / true hover throttle``
(``VerticalGains.true_hover_throttle``: the personalities put it where the reference SITLs hover
relative to their parameter, 0.3504 / 0.39 of MOT_THST_HOVER's default and 0.4898 / 0.50 of
MPC_THR_HOVER's; without it the parameter's value hovers), after the angle boost when it is on
(``throttle / cos(tilt)``, tilt from the measured attitude, fading to zero past 84 deg as
ArduCopter's ``get_throttle_boosted``).

Horizontal (Python, :func:`xy_step`, run by the vehicle at 100 Hz): position error through a
square-root controller (PSC_POSXY_P, acceleration limit) plus the velocity feed-forward gives a
desired velocity, limited to the speed limit and slewed at the acceleration limit; a PID on the
velocity error (PSC_VELXY_P/I/D) plus the acceleration feed-forward gives the acceleration
target, limited to g tan(angle max); :func:`lean_quat` turns it into roll and pitch at the wanted
heading (ArduCopter's ``accel_to_lean_angles``: pitch = atan(-a_fwd / g),
roll = atan(a_right cos(pitch) / g)).

Sources
-------
[PSC] ArduPilot libraries/AC_AttitudeControl/AC_PosControl.cpp/.h: POSCONTROL_POS_Z_P 1.0,
      VEL_Z_P 5.0, ACC_Z_P 0.5, ACC_Z_I 1.0, ACC_Z_IMAX 800, ACC_Z_FILT_HZ 20, POS_XY_P 1.0,
      VEL_XY_P 2.0, VEL_XY_I 1.0, VEL_XY_D 0.5, VEL_XY_IMAX 1000 cm/s^2, VEL_XY_FILT_HZ 5,
      stopping distances 300 cm up / 200 cm down; ``thr_out = accel PID * 0.001 + hover``.
[AMC] libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.cpp ``get_throttle_boosted``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from companion.core.frames import quat_from_euler
from sim.autopilot.attitude import active_message, attitude_kernel, deliver_kernel, _sqrt_controller, _lowpass_alpha
from sim.physics.plant import MODE_ROTOR, MODE_WRENCH, S_GROUND, S_POS, S_Q, S_VEL, _step_kernel

# vertical modes
Z_OFF, Z_IDLE, Z_THRUST, Z_CLIMB, Z_ALT = 0, 1, 2, 3, 4

# vertical controller state layout
Z_ALT_T, Z_CLIMB_T, Z_I, Z_EF, Z_PREV_MODE, Z_THR, Z_CLIMB_PREV = 0, 1, 2, 3, 4, 5, 6
Z_SIZE = 7

# vertical configuration layout
ZC_POS_P, ZC_VEL_P, ZC_ACC_P, ZC_ACC_I, ZC_IMAX, ZC_FILT_HZ = 0, 1, 2, 3, 4, 5
ZC_ACCEL, ZC_HOVER, ZC_K_THR, ZC_BOOST, ZC_CLIMB_MAX, ZC_DESCENT_MAX = 6, 7, 8, 9, 10, 11
ZC_LEASH_UP, ZC_LEASH_DN = 12, 13
ZC_SIZE = 14

_ZERO_WRENCH = np.zeros(4)
_ZERO_WRENCH.flags.writeable = False


@dataclass(frozen=True)
class VerticalGains:
    """Vertical controller settings (SI; ArduCopter parameter in brackets)."""

    pos_p_1_s: float = 1.0  # [PSC_POSZ_P]
    vel_p_1_s: float = 5.0  # [PSC_VELZ_P]
    acc_p: float = 0.5  # [PSC_ACCZ_P] throttle per 1000 cm/s^2
    acc_i: float = 1.0  # [PSC_ACCZ_I]
    acc_imax: float = 800.0  # [PSC_ACCZ_IMAX] throttle * 1000
    filt_hz: float = 20.0  # ACC_Z error filter [PSC]
    accel_m_s2: float = 1.0  # [WPNAV_ACCEL_Z] 100 cm/s^2
    climb_max_m_s: float = 2.5  # [WPNAV_SPEED_UP]
    descent_max_m_s: float = 1.5  # [WPNAV_SPEED_DN]
    hover_throttle: float = 0.52  # [MOT_THST_HOVER]
    plant_hover_thrust_norm: float = 0.52  # QuadParams.hover_thrust_norm
    angle_boost: bool = True  # [ATC_ANGLE_BOOST]
    leash_up_m: float = 3.0  # [PSC] stopping distance up
    leash_down_m: float = 2.0  # [PSC] stopping distance down
    # the throttle that really hovers the emulated airframe (None: hover_throttle does); the
    # reference SITLs hover below their parameter (ArduCopter 0.350 for MOT_THST_HOVER 0.39,
    # PX4 SIH 0.490 for MPC_THR_HOVER 0.50), and the controller's integrator takes up the rest
    true_hover_throttle: float | None = None

    def packed(self) -> np.ndarray:
        c = np.zeros(ZC_SIZE)
        c[ZC_POS_P] = self.pos_p_1_s
        c[ZC_VEL_P] = self.vel_p_1_s
        c[ZC_ACC_P] = self.acc_p
        c[ZC_ACC_I] = self.acc_i
        c[ZC_IMAX] = self.acc_imax
        c[ZC_FILT_HZ] = self.filt_hz
        c[ZC_ACCEL] = self.accel_m_s2
        c[ZC_HOVER] = self.hover_throttle
        hover = self.hover_throttle if self.true_hover_throttle is None else self.true_hover_throttle
        c[ZC_K_THR] = self.plant_hover_thrust_norm / max(hover, 1e-3)
        c[ZC_BOOST] = 1.0 if self.angle_boost else 0.0
        c[ZC_CLIMB_MAX] = self.climb_max_m_s
        c[ZC_DESCENT_MAX] = self.descent_max_m_s
        c[ZC_LEASH_UP] = self.leash_up_m
        c[ZC_LEASH_DN] = self.leash_down_m
        c.flags.writeable = False
        return c


def initial_z_state() -> np.ndarray:
    """Vertical controller state before the first call (mode Z_OFF)."""
    z = np.zeros(Z_SIZE)
    z[Z_PREV_MODE] = Z_OFF
    return z


@numba.njit(cache=True)
def _vertical_throttle(zc, zs, ps, z_mode, z_value, dt):
    """One tick of the vertical controller: updates zs in place, returns the throttle 0..1."""
    alt = -ps[S_POS + 2]
    climb = -ps[S_VEL + 2]
    prev = int(zs[Z_PREV_MODE])
    accel_meas = (climb - zs[Z_CLIMB_PREV]) / dt if prev != Z_OFF else 0.0
    zs[Z_CLIMB_PREV] = climb
    if z_mode == Z_THRUST or z_mode == Z_IDLE:
        thr = min(max(z_value, 0.0), 1.0) if z_mode == Z_THRUST else 0.0
        zs[Z_ALT_T] = alt
        zs[Z_CLIMB_T] = climb
        zs[Z_EF] = 0.0
        zs[Z_PREV_MODE] = z_mode
        zs[Z_THR] = thr
        return thr
    if prev != Z_CLIMB and prev != Z_ALT:  # bumpless start from the measured state
        zs[Z_ALT_T] = alt
        zs[Z_CLIMB_T] = climb
        if prev == Z_THRUST:  # from a thrust demand in flight: continue at its throttle
            zs[Z_I] = min(max((zs[Z_THR] - zc[ZC_HOVER]) * 1000.0, -zc[ZC_IMAX]), zc[ZC_IMAX])
        else:  # taking off from idle: start at the hover throttle
            zs[Z_I] = 0.0
        zs[Z_EF] = 0.0
        accel_meas = 0.0
    acc_lim = zc[ZC_ACCEL]
    if z_mode == Z_ALT:  # a trajectory: the target altitude decelerates to stop at z_value
        want = _sqrt_controller(z_value - zs[Z_ALT_T], zc[ZC_POS_P], acc_lim, dt)
    else:
        want = z_value
    want = min(max(want, -zc[ZC_DESCENT_MAX]), zc[ZC_CLIMB_MAX])
    ct = zs[Z_CLIMB_T]
    dct = min(max(want - ct, -acc_lim * dt), acc_lim * dt)
    ct += dct
    zs[Z_CLIMB_T] = ct
    at = zs[Z_ALT_T] + ct * dt
    # the leash; on the ground a short one, so the target does not run away before lift-off
    leash_up = 0.3 if ps[S_GROUND] > 0.5 else zc[ZC_LEASH_UP]
    err = min(max(at - alt, -zc[ZC_LEASH_DN]), leash_up)
    zs[Z_ALT_T] = alt + err
    climb_cmd = ct + _sqrt_controller(err, zc[ZC_POS_P], acc_lim, dt)
    accel_cmd = zc[ZC_VEL_P] * (climb_cmd - climb) + dct / dt  # + the target's acceleration
    e_cm = 100.0 * (accel_cmd - accel_meas)
    zs[Z_EF] += _lowpass_alpha(dt, zc[ZC_FILT_HZ]) * (e_cm - zs[Z_EF])
    e = zs[Z_EF]
    integ = zs[Z_I]
    thr_unlim = zc[ZC_HOVER] + 0.001 * (zc[ZC_ACC_P] * e + integ)
    if not ((thr_unlim >= 1.0 and e > 0.0) or (thr_unlim <= 0.0 and e < 0.0)):
        integ = min(max(integ + zc[ZC_ACC_I] * e * dt, -zc[ZC_IMAX]), zc[ZC_IMAX])
    zs[Z_I] = integ
    thr = min(max(zc[ZC_HOVER] + 0.001 * (zc[ZC_ACC_P] * e + integ), 0.0), 1.0)
    zs[Z_PREV_MODE] = z_mode
    zs[Z_THR] = thr
    return thr


@numba.njit(cache=True)
def fast_loop_kernel(a, qp, zc, cs, ps, zs, att_mode, q_des, w_des, z_mode, z_value, dt, n, wind, new=True):
    """``n`` ticks of vertical controller + attitude controller + plant; returns (ps, cs, zs).
    ``new``: (att_mode, q_des, w_des) arrive as a new attitude message at the start (the attitude
    controller acts on it after its input delay, :func:`sim.attitude.active_message`)."""
    zs = zs.copy()
    if new:
        cs = deliver_kernel(cs, att_mode, q_des, w_des, 0.0)
    for _ in range(n):
        if z_mode == Z_OFF:
            ps = _step_kernel(qp, ps, _ZERO_WRENCH, MODE_WRENCH, dt, wind)
            zs[Z_PREV_MODE] = Z_OFF
            zs[Z_THR] = 0.0
            zs[Z_I] = 0.0
            zs[Z_CLIMB_PREV] = -ps[S_VEL + 2]
            continue
        thr = _vertical_throttle(zc, zs, ps, z_mode, z_value, dt)
        if zc[ZC_BOOST] > 0.5 and z_mode != Z_IDLE:
            q = ps[S_Q : S_Q + 4]
            cos_tilt = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])  # R[2,2]: body z against down
            inverted = min(max(10.0 * cos_tilt, 0.0), 1.0)
            thr = thr * inverted / min(max(cos_tilt, 0.1), 1.0)
        thrust_norm = min(max(thr * zc[ZC_K_THR], 0.0), 1.0)
        mode, q_act, w_act, _, replace = active_message(a, cs)
        w_cmd, cs = attitude_kernel(a, qp, cs, ps, mode, q_act, w_act, thrust_norm, dt, replace)
        ps = _step_kernel(qp, ps, w_cmd, MODE_ROTOR, dt, wind)
    return ps, cs, zs


# --- horizontal ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HorizontalGains:
    """Horizontal controller settings (SI; ArduCopter parameter in brackets)."""

    pos_p_1_s: float = 1.0  # [PSC_POSXY_P]
    vel_p_1_s: float = 2.0  # [PSC_VELXY_P]
    vel_i_1_s2: float = 1.0  # [PSC_VELXY_I]
    vel_d: float = 0.5  # [PSC_VELXY_D]
    imax_m_s2: float = 10.0  # VEL_XY_IMAX 1000 cm/s^2 [PSC]
    d_filt_hz: float = 5.0  # VEL_XY_FILT_D_HZ [PSC]


@dataclass(frozen=True)
class XYState:
    """Memory of the horizontal controller: the slewed velocity target, the velocity-error
    integrator and the filtered error derivative (all NED north, east; m/s, m/s^2)."""

    vel_target_n: float = 0.0
    vel_target_e: float = 0.0
    integ_n: float = 0.0
    integ_e: float = 0.0
    err_prev_n: float = 0.0
    err_prev_e: float = 0.0
    d_n: float = 0.0
    d_e: float = 0.0

    @classmethod
    def starting_at(cls, vel_n: float, vel_e: float) -> "XYState":
        """Bumpless start: the velocity target at the measured velocity."""
        return cls(vel_n, vel_e)


def _sqrt_ctrl(error: float, p: float, accel: float) -> float:
    if accel <= 0.0:
        return error * p
    linear = accel / (p * p) if p > 0.0 else 0.0
    if p == 0.0:
        return math.copysign(math.sqrt(2.0 * accel * abs(error)), error)
    if error > linear:
        return math.sqrt(2.0 * accel * (error - 0.5 * linear))
    if error < -linear:
        return -math.sqrt(2.0 * accel * (-error - 0.5 * linear))
    return error * p


def xy_step(
    state: XYState,
    pos_n: float, pos_e: float, vel_n: float, vel_e: float,
    target_n: float | None, target_e: float | None,
    vel_ff_n: float, vel_ff_e: float,
    gains: HorizontalGains, speed_max_m_s: float, accel_max_m_s2: float, lean_accel_max_m_s2: float,
    dt_s: float,
) -> tuple[float, float, XYState]:
    """One step of the horizontal controller.

    target_n/e     position target, NED m (None: velocity control only, no position correction)
    vel_ff_n/e     velocity feed-forward / velocity target, m/s
    speed_max      limit of the desired velocity, m/s; accel_max the slew limit of the velocity
                   target, m/s^2; lean_accel_max the limit of the output, m/s^2 (g tan(angle max))
    Returns (acceleration target north, east in m/s^2, next state).
    """
    want_n, want_e = vel_ff_n, vel_ff_e
    if target_n is not None and target_e is not None:
        en, ee = target_n - pos_n, target_e - pos_e
        dist = math.hypot(en, ee)
        if dist > 1e-9:
            s = _sqrt_ctrl(dist, gains.pos_p_1_s, accel_max_m_s2) / dist
            want_n += en * s
            want_e += ee * s
    sp = math.hypot(want_n, want_e)
    if sp > speed_max_m_s > 0.0:
        want_n *= speed_max_m_s / sp
        want_e *= speed_max_m_s / sp
    # slew the velocity target
    dn, de = want_n - state.vel_target_n, want_e - state.vel_target_e
    dv = math.hypot(dn, de)
    step = accel_max_m_s2 * dt_s
    if dv > step > 0.0:
        dn *= step / dv
        de *= step / dv
    vt_n, vt_e = state.vel_target_n + dn, state.vel_target_e + de
    ff_n, ff_e = dn / dt_s, de / dt_s  # the target's own acceleration
    err_n, err_e = vt_n - vel_n, vt_e - vel_e
    alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * gains.d_filt_hz))
    d_n = state.d_n + alpha * ((err_n - state.err_prev_n) / dt_s - state.d_n)
    d_e = state.d_e + alpha * ((err_e - state.err_prev_e) / dt_s - state.d_e)
    i_n = state.integ_n + gains.vel_i_1_s2 * err_n * dt_s
    i_e = state.integ_e + gains.vel_i_1_s2 * err_e * dt_s
    im = math.hypot(i_n, i_e)
    if im > gains.imax_m_s2:
        i_n *= gains.imax_m_s2 / im
        i_e *= gains.imax_m_s2 / im
    a_n = ff_n + gains.vel_p_1_s * err_n + i_n + gains.vel_d * d_n
    a_e = ff_e + gains.vel_p_1_s * err_e + i_e + gains.vel_d * d_e
    am = math.hypot(a_n, a_e)
    if am > lean_accel_max_m_s2:
        a_n *= lean_accel_max_m_s2 / am
        a_e *= lean_accel_max_m_s2 / am
        # do not wind the integrator up while the output saturates
        i_n, i_e = state.integ_n, state.integ_e
    return a_n, a_e, XYState(vt_n, vt_e, i_n, i_e, err_n, err_e, d_n, d_e)


def lean_quat(accel_n_m_s2: float, accel_e_m_s2: float, yaw_rad: float, gravity_m_s2: float = 9.80665) -> np.ndarray:
    """Attitude quaternion FRD->NED (w, x, y, z) that tilts the thrust to give a horizontal
    acceleration (NED north, east; m/s^2) at heading ``yaw_rad`` (ArduCopter's
    accel_to_lean_angles: +north at yaw 0 needs nose down, i.e. negative pitch)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = accel_n_m_s2 * c + accel_e_m_s2 * s
    a_right = -accel_n_m_s2 * s + accel_e_m_s2 * c
    pitch = math.atan(-a_fwd / gravity_m_s2)
    roll = math.atan(a_right * math.cos(pitch) / gravity_m_s2)
    return quat_from_euler(roll, pitch, yaw_rad)


def stopping_point(pos: float, vel: float, accel_m_s2: float) -> float:
    """Where a coordinate moving at ``vel`` stops decelerating at ``accel_m_s2`` (m)."""
    if accel_m_s2 <= 0.0:
        return pos
    return pos + vel * abs(vel) / (2.0 * accel_m_s2)
