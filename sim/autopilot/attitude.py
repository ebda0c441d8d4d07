"""The emulated autopilot's attitude controller, after ArduCopter's (meant to run at 400 Hz), with
the parameters that make it behave as ArduCopter's or as PX4's.

What it does, per call (ArduCopter AC_AttitudeControl / AC_AttitudeControl_Multi, re-derived):

1. **Input.**  An attitude setpoint (quaternion, optionally with a body-rate feed-forward) or a
   body-rate setpoint alone, taken as sent: neither autopilot limits the tilt of an attitude
   target it is given.  ArduCopter 4.5 GUIDED (``ModeGuided::angle_control_run``) hands the
   SET_ATTITUDE_TARGET quaternion to ``AC_AttitudeControl::input_quaternion`` unchanged (ANGLE_MAX
   bounds the pilot's and the position controller's lean, and bounded a guided roll/pitch only up
   to 4.0, which clipped the Euler angles); PX4 1.15 OFFBOARD publishes it as
   ``vehicle_attitude_setpoint``, which mc_att_control tracks as it is (MPC_TILTMAX_AIR bounds the
   position controller's output, MPC_MAN_TILT_MAX the sticks).  Keeping the lean limit is the
   sender's job.  ``setpoint_tilt_limited`` clips the setpoint's tilt to ``angle_max_rad`` keeping
   its heading (the thrust-vector / heading split ArduCopter builds attitudes from), as the
   emulation of earlier releases (:meth:`AttitudeControllerParams.legacy`) did.
2. **Input shaping** (ArduCopter ``input_quaternion`` / ``input_rate_bf_roll_pitch_yaw`` with
   ATC_RATE_FF_ENAB = 1).  A *target* attitude and a *target* body rate move toward the setpoint
   with limited angular acceleration: per axis, the rate that would close the remaining angle
   error with a first-order time constant ``input_tc_s`` (a square-root curve where the
   acceleration limit binds), plus the feed-forward rate, clipped to the rate limit, then slewed by
   at most accel_max * dt.  The target attitude integrates the target rate.
3. **Attitude loop** (``attitude_controller_run_quat``).  The error from the measured attitude to
   the target is split into a thrust-vector tilt (x, y) and a heading part (z); each axis gives a
   rate correction through ArduCopter's square-root controller (angle P gain, deceleration
   limited to half the acceleration limit).  The target rate, rotated into the body frame, is added
   as feed-forward; while the thrust vector is more than 30 deg off, heading correction and
   feed-forward fade out so the tilt is fixed first.
4. **Rate loop** (AC_PID per axis): target low-pass, error low-pass, P + I + D on the error,
   integrator clipped to IMAX and frozen while the mixer saturates that axis (and cleared while
   the vehicle rests on the ground).  Its output is an angular acceleration demand; times the
   inertia it is the torque demand.
   PX4 (``rate_ff_enabled`` off, accel limits 0): no shaping, the setpoint is the target, P on
   the attitude error; D on the measured rate (``rate_d_on_measurement``).
5. **Mixer.**  Thrust = ``thrust_scale * thrust_norm`` * max thrust (linear, as ArduCopter's thrust
   linearisation makes it; tilt compensation only with ``angle_boost``) and the torque go through :func:`sim.plant.rotor_speeds_for_wrench` (roll/pitch, then thrust, then yaw).

Units: SI and radians; body rates FRD; quaternions (w, x, y, z) FRD -> NED.

Messages.  A setpoint arrives as a *message* (:func:`fly` and :func:`attitude_control_step`
deliver one per call unless told otherwise; the vehicle one per SET_ATTITUDE_TARGET).  The
controller acts on the last message once ``input_delay_s`` has passed since it arrived, on the
one before until then (a fresh controller's first message acts at once).  A message with body rates (mode ``M_QUAT_RATES``) gives them as
feed-forward (weighted per axis by ``rate_ff_weight``) and, for ``rate_replace_s`` after it takes
effect, as the rate setpoint itself in place of the attitude loop's output (PX4's receiver
publishes them as ``vehicle_rates_setpoint``, which the rate controller follows until
mc_att_control publishes again).  Thrust: the plant gets ``thrust_scale * thrust_norm`` of its
maximum thrust, divided by cos(tilt) with ``angle_boost`` (ArduCopter's ATC_ANGLE_BOOST).

Calibration.  Gains in physical units (angular acceleration per rate error).  The defaults and
:meth:`AttitudeControllerParams.arducopter` are ArduCopter 4.5.6's structure (shaping, square-root
attitude loop, rate PID on the error) with its parameters as the SITL ran them, the rate gains
fitted on this airframe so that replaying the recorded SET_ATTITUDE_TARGET sequences
(:mod:`sim.autopilot.calibration`) reproduces the recorded attitude: pitch steps rise 10-90 % in
0.28-0.29 s with no overshoot, yaw steps overshoot 32 %, the 1 Hz sweep has gain 0.78 and
-53 deg.  :meth:`AttitudeControllerParams.px4` is PX4 1.15.4's structure on SIH's airframe: steps
rise in 0.16 s and overshoot 11 %; 2 Hz sweep gain 0.79, -143 deg.  The README's calibration
table gives every figure beside the recorded one.

Sources
-------
[ATC]  ArduPilot libraries/AC_AttitudeControl/AC_AttitudeControl.h/.cpp: ATC_ANG_*_P = 4.5,
       ATC_INPUT_TC 0.15 s, accel/controller limits (AC_ATTITUDE_ACCEL_RP_CONTROLLER_MIN/MAX 40/720
       deg/s^2, yaw 10/120 deg/s^2), AC_ATTITUDE_THRUST_ERROR_ANGLE 30 deg.
[MULTI] AC_AttitudeControl_Multi.h: RAT_RLL/PIT P 0.135, I 0.135, D 0.0036, IMAX 0.5, FLTT 20 Hz,
       FLTD 20 Hz, FLTE 0; RAT_YAW P 0.18, I 0.018, D 0, IMAX 0.5, FLTT 20 Hz, FLTE 2.5 Hz.
[REF]  Recorded responses of ArduCopter 4.5.6 SITL (``--model quad``, copter.parm, GUID_OPTIONS 8,
       2240 m AMSL) and PX4 1.15.4 SITL (SIH ``sihsim_quadx``) to SET_ATTITUDE_TARGET at 50 Hz:
       steps, sweeps, thrust steps and the parameters read back (the reference flights).
[IRIS] ArduPilot Tools/Frame_params/3DR_Iris+.param (2014-10-23): ANGLE_MAX 3000 cdeg,
       ATC_ACCEL_RP_MAX 108000 cdeg/s^2, ATC_ACCEL_Y_MAX 18000 cdeg/s^2, ATC_RATE_RP_MAX 18000
       cdeg/s, ATC_RATE_Y_MAX 9000 cdeg/s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property

import numba
import numpy as np

from sim.physics.params import QuadParams
from sim.physics.plant import (
    P_J,
    P_KT,
    P_WMAX,
    S_GROUND,
    S_Q,
    S_W,
    MODE_ROTOR,
    PlantState,
    RotorCommand,
    _quat_mul,
    _quat_split_tilt_heading,
    _mix_s,
    _qfrom_rotvec_s,
    _qmul_s,
    _qnormalised_s,
    _qto_rotvec_s,
    _rot9,
    _step_inplace,
    _step_scratch,
)

_DEG = math.pi / 180.0
def _xyz(rp: float, yaw: float) -> tuple[float, float, float]:
    return (rp, rp, yaw)


@dataclass(frozen=True)
class AttitudeControllerParams:
    """Gains and limits; per-axis tuples are (roll, pitch, yaw) about FRD x, y, z.

    The defaults are ArduCopter 4.5.6's attitude controller calibrated on this airframe (the IRIS,
    :class:`sim.physics.params.QuadParams`) against the recorded ArduCopter SITL responses [REF] (see
    "Calibration" in the module docstring); the thrust fields are neutral (thrust_norm is the
    plant's).  :meth:`arducopter` adds ArduCopter's thrust handling, :meth:`px4` is PX4 1.15.4
    on SIH's airframe, :meth:`legacy` the uncalibrated emulation of earlier releases."""

    angle_max_rad: float = 30.0 * _DEG  # ANGLE_MAX 3000 cdeg [IRIS], also ArduCopter's default
    # clip an attitude setpoint's tilt to angle_max_rad (neither autopilot does: module docstring)
    setpoint_tilt_limited: bool = False
    input_tc_s: float = 0.15  # ATC_INPUT_TC [ATC] default ("medium")
    angle_p_1_s: tuple[float, float, float] = (4.5, 4.5, 4.5)  # ATC_ANG_RLL_P / PIT_P / YAW_P [ATC]
    accel_max_rad_s2: tuple[float, float, float] = _xyz(1100.0 * _DEG, 270.0 * _DEG)  # ATC_ACCEL_*_MAX [REF]
    # ATC_RATE_RP/Y_MAX [IRIS]; the SITL had none (0), and these do not bind in its recorded responses
    rate_max_rad_s: tuple[float, float, float] = _xyz(180.0 * _DEG, 90.0 * _DEG)
    rate_ff_enabled: bool = True  # ATC_RATE_FF_ENAB default 1 [ATC]: input shaping and feed-forward
    thrust_error_angle_rad: float = 30.0 * _DEG  # AC_ATTITUDE_THRUST_ERROR_ANGLE [ATC]
    # the attitude loop decelerates at half accel_max, clipped to these [ATC]
    stab_accel_min_rad_s2: tuple[float, float, float] = _xyz(40.0 * _DEG, 10.0 * _DEG)
    stab_accel_max_rad_s2: tuple[float, float, float] = _xyz(720.0 * _DEG, 120.0 * _DEG)
    # Rate PIDs, output = angular acceleration.  Fitted to the recorded responses [REF] (least
    # squares on the attitude over the pitch steps, roll step and pitch sweep): roll and pitch
    # 4 x ArduCopter's default P and I (ATC_RAT_RLL/PIT_P = I = 0.135 [MULTI]) times the roll
    # authority of this airframe (101.9 rad/s^2 per unit), D 8 x (0.0036); the SITL quad has more
    # authority per unit than the IRIS, so its default gains track the shaped target more tightly.
    # Yaw fitted to the yaw steps: 5.5 and 0.3 are the copter.parm ATC_RAT_YAW_P 0.3 / I 0.02 times
    # a yaw authority of 18 / 15 rad/s^2, error filter 1.5 Hz (FLTE).
    rate_p_1_s: tuple[float, float, float] = (4.0 * 0.135 * 101.9, 4.0 * 0.135 * 101.9, 5.5)  # rad/s^2 per rad/s
    rate_i_1_s2: tuple[float, float, float] = (4.0 * 0.135 * 101.9, 4.0 * 0.135 * 101.9, 0.3)  # rad/s^2 per rad
    rate_d: tuple[float, float, float] = (8.0 * 0.0036 * 101.9, 8.0 * 0.0036 * 101.9, 0.0)  # rad/s^2 per rad/s^2
    rate_imax_rad_s2: tuple[float, float, float] = (0.5 * 101.9, 0.5 * 63.1, 0.5 * 15.35)  # IMAX 0.5 of output
    rate_filt_target_hz: tuple[float, float, float] = (20.0, 20.0, 20.0)  # FLTT [MULTI]
    rate_filt_error_hz: tuple[float, float, float] = (0.0, 0.0, 1.5)  # FLTE [REF fit]; 0 = no filter
    rate_filt_d_hz: tuple[float, float, float] = (20.0, 20.0, 0.0)  # FLTD [MULTI]; 0 = no filter
    # Setpoint messages (see "Messages" in the module docstring)
    input_delay_s: float = 0.0  # a new setpoint takes effect this long after it arrives
    rate_replace_s: float = 0.0  # PX4: sent body rates are the rate setpoint this long after each message
    # Thrust: plant thrust fraction = thrust_scale * thrust_norm (/ cos(tilt) with angle_boost)
    thrust_scale: float = 1.0
    angle_boost: bool = False
    # how much of a sent body rate is feed-forward, per axis (PX4 uses only the yaw rate)
    rate_ff_weight: tuple[float, float, float] = (1.0, 1.0, 1.0)
    rate_d_on_measurement: bool = False  # D on the measured rate (PX4) instead of on the error (ArduCopter)

    @classmethod
    def arducopter(cls, **overrides: object) -> "AttitudeControllerParams":
        """ArduCopter 4.5.6 in GUIDED with GUID_OPTIONS 8: the calibrated defaults plus its thrust
        handling.  The thrust is a throttle that ArduCopter divides by cos(tilt) (ATC_ANGLE_BOOST 1)
        and that hovers at 0.350 while MOT_THST_HOVER reads 0.39 [REF]: a caller that takes the
        parameter's value to hover (thrust_norm = the plant's hover fraction) gets
        0.39 / 0.3504 = 1.113 times the thrust it expects."""
        base = dict(thrust_scale=0.39 / 0.3504, angle_boost=True)
        base.update(overrides)
        return cls(**base)

    @classmethod
    def px4(cls, **overrides: object) -> "AttitudeControllerParams":
        """PX4 1.15.4 mc_att_control / mc_rate_control in OFFBOARD, calibrated on SIH's airframe
        (:meth:`sim.physics.params.QuadParams.px4_sih`) against the recorded PX4 SITL responses [REF].
        No input shaping: the setpoint quaternion is the attitude setpoint; P on the attitude
        error (fitted 6.9 1/s roll/pitch against MC_ROLL_P / MC_PITCH_P 6.5; yaw 2.7 against
        MC_YAW_P 2.8), rate limits MC_*RATE_MAX 220 / 220 / 200 deg/s; rate PID with D on the
        measured rate, fitted to both recorded flights, type_mask 7 and 0 (in MC_ROLLRATE_P 0.15 /
        I 0.2 / D 0.003 times an authority of 80 rad/s^2 per unit: 1.81, 1.83 and 2.84 times
        those; yaw P 4.4, I none, D 0.59 fitted to the yaw steps); the sent body rates are the rate
        setpoint for 5 ms after each message (two 400 Hz steps of a 50 Hz stream: the 24 % of
        PX4's echoes that showed them), and the yaw rate alone is feed-forward; a setpoint takes
        effect 15 ms after it arrives; thrust not tilt-compensated, hovering at 0.490 while
        MPC_THR_HOVER reads 0.50 (thrust_scale 0.50 / 0.4898)."""
        r = _DEG
        base = dict(
            angle_max_rad=45.0 * r,  # MPC_TILTMAX_AIR
            input_tc_s=0.0,
            angle_p_1_s=(6.87, 6.87, 2.69),
            accel_max_rad_s2=(0.0, 0.0, 0.0),  # P on the error, no square-root limit
            rate_max_rad_s=(220.0 * r, 220.0 * r, 200.0 * r),
            rate_ff_enabled=False,
            rate_p_1_s=(21.74, 21.74, 4.38),
            rate_i_1_s2=(29.2, 29.2, 0.0),
            rate_d=(0.681, 0.681, 0.587),
            rate_imax_rad_s2=(24.0, 24.0, 6.0),
            rate_filt_target_hz=(0.0, 0.0, 0.0),
            rate_filt_error_hz=(0.0, 0.0, 0.0),
            rate_filt_d_hz=(30.0, 30.0, 30.0),  # IMU_DGYRO_CUTOFF
            input_delay_s=0.015,
            rate_replace_s=0.005,
            thrust_scale=0.50 / 0.4898,
            angle_boost=False,
            rate_ff_weight=(0.0, 0.0, 1.0),
            rate_d_on_measurement=True,
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def legacy(cls, **overrides: object) -> "AttitudeControllerParams":
        """The emulation before calibration (ArduCopter's default gains scaled to the IRIS, yaw
        8 / 0.8, accel limits of the IRIS parameter file): kept to compare against."""
        base = dict(
            setpoint_tilt_limited=True,
            accel_max_rad_s2=_xyz(1080.0 * _DEG, 180.0 * _DEG),
            rate_p_1_s=(0.135 * 101.9, 0.135 * 101.9, 8.0),
            rate_i_1_s2=(0.135 * 101.9, 0.135 * 101.9, 0.8),
            rate_d=(0.0036 * 101.9, 0.0036 * 101.9, 0.0),
            rate_filt_error_hz=(0.0, 0.0, 2.5),
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def for_autopilot(cls, name: str, **overrides: object) -> "AttitudeControllerParams":
        """:meth:`arducopter` for "ardupilot", :meth:`px4` for "px4", :meth:`legacy` for "legacy"."""
        makers = {"ardupilot": cls.arducopter, "px4": cls.px4, "legacy": cls.legacy}
        if name not in makers:
            raise ValueError(f"autopilot must be one of {sorted(makers)}, got {name!r}")
        return makers[name](**overrides)

    def __post_init__(self) -> None:
        if not 0.0 < self.angle_max_rad < 0.5 * math.pi:
            raise ValueError(f"AttitudeControllerParams.angle_max_rad must be in (0, pi/2), got {self.angle_max_rad}")
        if self.input_tc_s < 0.0:
            raise ValueError(f"AttitudeControllerParams.input_tc_s must be >= 0, got {self.input_tc_s}")
        for name in ("angle_p_1_s", "accel_max_rad_s2", "rate_max_rad_s", "rate_p_1_s", "rate_i_1_s2", "rate_d",
                     "rate_imax_rad_s2", "rate_filt_target_hz", "rate_filt_error_hz", "rate_filt_d_hz",
                     "stab_accel_min_rad_s2", "stab_accel_max_rad_s2", "rate_ff_weight"):
            v = getattr(self, name)
            if len(v) != 3 or any(not (x >= 0.0) for x in v):
                raise ValueError(f"AttitudeControllerParams.{name} must be three values >= 0, got {v}")
        if any(x <= 0.0 for x in self.rate_max_rad_s):
            raise ValueError("AttitudeControllerParams.rate_max_rad_s must be > 0 (math.inf for no limit)")
        for name in ("input_delay_s", "rate_replace_s"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"AttitudeControllerParams.{name} must be in [0, 1) s, got {getattr(self, name)}")
        if not 0.0 < self.thrust_scale <= 4.0:
            raise ValueError(f"AttitudeControllerParams.thrust_scale must be in (0, 4], got {self.thrust_scale}")

    def replace(self, **changes: object) -> "AttitudeControllerParams":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @cached_property
    def packed(self) -> np.ndarray:
        """Flat read-only vector for the compiled kernel (layout ``A_*``)."""
        a = np.zeros(A_SIZE)
        a[A_ANGLE_MAX] = self.angle_max_rad
        a[A_TC] = self.input_tc_s
        a[A_ANGP : A_ANGP + 3] = self.angle_p_1_s
        a[A_ACC : A_ACC + 3] = self.accel_max_rad_s2
        a[A_RMAX : A_RMAX + 3] = self.rate_max_rad_s
        a[A_FF] = 1.0 if self.rate_ff_enabled else 0.0
        a[A_THR_ERR] = self.thrust_error_angle_rad
        a[A_SMIN : A_SMIN + 3] = self.stab_accel_min_rad_s2
        a[A_SMAX : A_SMAX + 3] = self.stab_accel_max_rad_s2
        a[A_KP : A_KP + 3] = self.rate_p_1_s
        a[A_KI : A_KI + 3] = self.rate_i_1_s2
        a[A_KD : A_KD + 3] = self.rate_d
        a[A_IMAX : A_IMAX + 3] = self.rate_imax_rad_s2
        a[A_FT : A_FT + 3] = self.rate_filt_target_hz
        a[A_FE : A_FE + 3] = self.rate_filt_error_hz
        a[A_FD : A_FD + 3] = self.rate_filt_d_hz
        a[A_DELAY] = self.input_delay_s
        a[A_REPL] = self.rate_replace_s
        a[A_TSCALE] = self.thrust_scale
        a[A_BOOST] = 1.0 if self.angle_boost else 0.0
        a[A_FFW : A_FFW + 3] = self.rate_ff_weight
        a[A_DMEAS] = 1.0 if self.rate_d_on_measurement else 0.0
        a[A_LIMIT] = 1.0 if self.setpoint_tilt_limited else 0.0
        a.flags.writeable = False
        return a


# parameter layout
A_ANGLE_MAX, A_TC, A_ANGP, A_ACC, A_RMAX, A_FF, A_THR_ERR = 0, 1, 2, 5, 8, 11, 12
A_SMIN, A_SMAX, A_KP, A_KI, A_KD, A_IMAX, A_FT, A_FE, A_FD = 13, 16, 19, 22, 25, 28, 31, 34, 37
A_DELAY, A_REPL, A_TSCALE, A_BOOST, A_FFW, A_DMEAS, A_LIMIT = 40, 41, 42, 43, 44, 47, 48
A_SIZE = 49

# controller-state layout; C_MSG / C_PMSG: the last and the one-before-last setpoint message
# (mode, quaternion (4), rates (3), thrust), C_AGE: seconds since the last one arrived
C_QT, C_WT, C_WB, C_I, C_TF, C_EF, C_DF, C_LIM, C_ACC, C_INIT = 0, 4, 7, 10, 13, 16, 19, 22, 25, 28
C_AGE, C_MSG_INIT, C_MSG, C_PMSG, C_GYRO = 29, 30, 31, 40, 49
MSG_SIZE = 9
C_SIZE = 52

# input modes: attitude (rates, if any, are feed-forward), rates only, attitude with body rates
# that were sent (PX4 also takes those as its rate setpoint, see rate_replace_s)
M_QUAT, M_RATE, M_QUAT_RATES = 0, 1, 2

_NO_QUAT = np.array([1.0, 0.0, 0.0, 0.0])
_NO_QUAT.flags.writeable = False
_NO_RATE = np.zeros(3)
_NO_RATE.flags.writeable = False


def _ro_vec(value: object, n: int, name: str) -> np.ndarray:
    a = np.array(value, dtype=np.float64)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite ({n},) vector, got {value!r}")
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class AttitudeTarget:
    """A setpoint for the attitude controller (what MAVLink SET_ATTITUDE_TARGET carries).

    quat_ned_frd    (4,) desired attitude (w, x, y, z), FRD -> NED, or None for rates only
    rate_frd_rad_s  (3,) body rates, rad/s, FRD: feed-forward when a quaternion is given, the
                    rate setpoint when it is not; None = zero
    thrust_norm     0..1, fraction of the maximum total thrust (QuadParams.max_thrust_n), linear
                    in thrust; along body -z, not compensated for tilt
    """

    quat_ned_frd: np.ndarray | None = None
    rate_frd_rad_s: np.ndarray | None = None
    thrust_norm: float = 0.0

    def __post_init__(self) -> None:
        if self.quat_ned_frd is not None:
            q = _ro_vec(self.quat_ned_frd, 4, "AttitudeTarget.quat_ned_frd")
            n = float(np.linalg.norm(q))
            if n < 1e-9:
                raise ValueError("AttitudeTarget.quat_ned_frd must be non-zero")
            q = q / n
            q.flags.writeable = False
            object.__setattr__(self, "quat_ned_frd", q)
        if self.rate_frd_rad_s is not None:
            object.__setattr__(self, "rate_frd_rad_s", _ro_vec(self.rate_frd_rad_s, 3, "AttitudeTarget.rate_frd_rad_s"))
        t = float(self.thrust_norm)
        if not 0.0 <= t <= 1.0:
            raise ValueError(f"AttitudeTarget.thrust_norm must be in [0, 1], got {self.thrust_norm}")
        object.__setattr__(self, "thrust_norm", t)


@dataclass(frozen=True, eq=False)
class AttitudeControllerState:
    """Memory of the attitude controller between calls, as one packed read-only vector.

    ``AttitudeControllerState()`` is the state before the first call: the first call starts the
    target at the measured attitude and rate (ArduCopter's relax_attitude_controllers).
    Named views: :attr:`quat_target_ned_frd`, :attr:`rate_target_frd_rad_s`,
    :attr:`rate_demand_frd_rad_s`, :attr:`integrator_frd_rad_s2`, :attr:`accel_demand_frd_rad_s2`,
    :attr:`limited`, :attr:`initialised`.
    """

    packed: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.packed is None:
            y = np.zeros(C_SIZE)
            y[C_QT] = 1.0
        else:
            y = np.array(self.packed, dtype=np.float64)
            if y.shape != (C_SIZE,):
                raise ValueError(f"AttitudeControllerState.packed must have shape ({C_SIZE},), got {y.shape}")
        y.flags.writeable = False
        object.__setattr__(self, "packed", y)

    @classmethod
    def _wrap(cls, y: np.ndarray) -> "AttitudeControllerState":
        y.flags.writeable = False
        s = object.__new__(cls)
        object.__setattr__(s, "packed", y)
        return s

    @property
    def quat_target_ned_frd(self) -> np.ndarray:
        """(4,) the shaped target attitude the attitude loop tracks."""
        return self.packed[C_QT : C_QT + 4]

    @property
    def rate_target_frd_rad_s(self) -> np.ndarray:
        """(3,) the shaped target body rate (feed-forward), in the target's body frame."""
        return self.packed[C_WT : C_WT + 3]

    @property
    def rate_demand_frd_rad_s(self) -> np.ndarray:
        """(3,) the rate the rate loop was asked for last call (attitude correction + feed-forward)."""
        return self.packed[C_WB : C_WB + 3]

    @property
    def integrator_frd_rad_s2(self) -> np.ndarray:
        """(3,) rate-loop integrators, as angular acceleration."""
        return self.packed[C_I : C_I + 3]

    @property
    def accel_demand_frd_rad_s2(self) -> np.ndarray:
        """(3,) the rate loop's last output: the angular acceleration asked of the mixer."""
        return self.packed[C_ACC : C_ACC + 3]

    @property
    def limited(self) -> np.ndarray:
        """(3,) bool: the mixer could not give the last roll, pitch, yaw demand in full."""
        return self.packed[C_LIM : C_LIM + 3] > 0.5

    @property
    def initialised(self) -> bool:
        return bool(self.packed[C_INIT] > 0.5)


# --- compiled pieces ------------------------------------------------------------------------------


@numba.njit(cache=True)
def _sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """Proportional near zero, square root beyond: the rate that stops at zero error with
    deceleration second_ord_lim (ArduPilot's sqrt_controller, restated)."""
    if second_ord_lim <= 0.0:
        c = error * p
    elif p == 0.0:
        c = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        linear = second_ord_lim / (p * p)
        if error > linear:
            c = math.sqrt(2.0 * second_ord_lim * (error - 0.5 * linear))
        elif error < -linear:
            c = -math.sqrt(2.0 * second_ord_lim * (-error - 0.5 * linear))
        else:
            c = error * p
    if dt > 0.0:  # never overshoot zero within one step
        lim = abs(error) / dt
        c = min(max(c, -lim), lim)
    return c


@numba.njit(cache=True)
def _slew(target: float, desired: float, accel_max: float, dt: float) -> float:
    """Move a rate toward desired by at most accel_max * dt."""
    if accel_max > 0.0:
        d = accel_max * dt
        return min(max(desired, target - d), target + d)
    return desired


@numba.njit(cache=True)
def _shape_angle(err: float, tc: float, accel_max: float, target: float, ff: float, rate_max: float, dt: float) -> float:
    """Target rate closing an angle error with time constant tc, limited acceleration, plus ff."""
    desired = ff + _sqrt_controller(err, 1.0 / max(tc, 0.01), accel_max, dt)
    desired = min(max(desired, -rate_max), rate_max)
    return _slew(target, desired, accel_max, dt)


@numba.njit(cache=True)
def _lowpass_alpha(dt: float, hz: float) -> float:
    if hz <= 0.0:
        return 1.0
    return dt / (dt + 1.0 / (2.0 * math.pi * hz))


@numba.njit(cache=True)
def _limit_tilt(q: np.ndarray, angle_max: float) -> np.ndarray:
    """q with its tilt clipped to angle_max, keeping its heading."""
    q_tilt, q_head = _quat_split_tilt_heading(q)
    w = min(1.0, abs(q_tilt[0]))
    tilt = 2.0 * math.acos(w)
    if tilt <= angle_max:
        return q
    s = math.sqrt(q_tilt[1] ** 2 + q_tilt[2] ** 2 + q_tilt[3] ** 2)
    sign = 1.0 if q_tilt[0] >= 0.0 else -1.0
    k = sign * math.sin(0.5 * angle_max) / s
    q_new = np.empty(4)
    q_new[0] = math.cos(0.5 * angle_max)
    q_new[1] = q_tilt[1] * k
    q_new[2] = q_tilt[2] * k
    q_new[3] = q_tilt[3] * k
    return _quat_mul(q_new, q_head)


@numba.njit(cache=True)
def _thrust_heading_error_s(qt0, qt1, qt2, qt3, qb0, qb1, qb2, qb3, rt, rb) -> tuple:
    """Body-frame rotation (x, y: thrust-vector tilt; z: remaining heading) from the body attitude
    qb to the target qt, and the angle between the two thrust vectors (rad): (x, y, z, angle).
    ``rt``, ``rb``: the two rotations (:func:`sim.physics.plant._rot9` of qt and of qb)."""
    t0, t1, t2 = -rt[2], -rt[5], -rt[8]
    b0, b1, b2 = -rb[2], -rb[5], -rb[8]
    c0 = b1 * t2 - b2 * t1
    c1 = b2 * t0 - b0 * t2
    c2 = b0 * t1 - b1 * t0
    angle = math.acos(min(1.0, max(-1.0, b0 * t0 + b1 * t1 + b2 * t2)))
    n = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    ax0 = ax1 = ax2 = 0.0
    if n > 1e-12 and angle > 0.0:
        c0 /= n
        c1 /= n
        c2 /= n
        ax0 = rb[0] * c0 + rb[3] * c1 + rb[6] * c2
        ax1 = rb[1] * c0 + rb[4] * c1 + rb[7] * c2
        ax2 = rb[2] * c0 + rb[5] * c1 + rb[8] * c2
    rv0, rv1, rv2 = ax0 * angle, ax1 * angle, ax2 * angle
    qc0, qc1, qc2, qc3 = _qfrom_rotvec_s(rv0, rv1, rv2)
    m0, m1, m2, m3 = _qmul_s(qb0, -qb1, -qb2, -qb3, qt0, qt1, qt2, qt3)
    h0, h1, h2, h3 = _qmul_s(qc0, -qc1, -qc2, -qc3, m0, m1, m2, m3)
    return rv0, rv1, _qto_rotvec_s(h0, h1, h2, h3)[2], angle


@numba.njit(cache=True)
def _attitude_inplace(a, qp, c, ps, mode, qd0, qd1, qd2, qd3, wr0, wr1, wr2, thrust_norm, dt, replace_rates):
    """:func:`attitude_kernel` updating the packed controller state ``c`` in place, the setpoint
    as scalars (quaternion qd, rates wr); returns the four rotor speed commands.  Nothing is
    allocated (except for a setpoint clipped with ``setpoint_tilt_limited``)."""
    qb0, qb1, qb2, qb3 = ps[S_Q], ps[S_Q + 1], ps[S_Q + 2], ps[S_Q + 3]
    gyro = ps[S_W : S_W + 3]
    on_ground = ps[S_GROUND] > 0.5
    reset = c[C_INIT] < 0.5
    if reset:
        c[C_QT], c[C_QT + 1], c[C_QT + 2], c[C_QT + 3] = qb0, qb1, qb2, qb3
        for i in range(3):
            c[C_WT + i] = gyro[i]
            c[C_I + i] = 0.0
            c[C_LIM + i] = 0.0
        c[C_INIT] = 1.0
    qt0, qt1, qt2, qt3 = c[C_QT], c[C_QT + 1], c[C_QT + 2], c[C_QT + 3]
    wt0, wt1, wt2 = c[C_WT], c[C_WT + 1], c[C_WT + 2]
    ff_on = a[A_FF] > 0.5
    if mode != M_RATE:
        wd0, wd1, wd2 = wr0 * a[A_FFW], wr1 * a[A_FFW + 1], wr2 * a[A_FFW + 2]
    else:
        wd0, wd1, wd2 = wr0, wr1, wr2
    rm0, rm1, rm2 = a[A_RMAX], a[A_RMAX + 1], a[A_RMAX + 2]

    # 1-2: input and shaping
    if mode == M_QUAT or mode == M_QUAT_RATES:
        if a[A_LIMIT] > 0.5:
            q_lim = _limit_tilt(np.array([qd0, qd1, qd2, qd3]), a[A_ANGLE_MAX])
            qd0, qd1, qd2, qd3 = q_lim[0], q_lim[1], q_lim[2], q_lim[3]
        if ff_on:
            e0, e1, e2 = _qto_rotvec_s(*_qmul_s(qt0, -qt1, -qt2, -qt3, qd0, qd1, qd2, qd3))
            tc = a[A_TC]
            wt0 = _shape_angle(e0, tc, a[A_ACC], wt0, min(max(wd0, -rm0), rm0), rm0, dt)
            wt1 = _shape_angle(e1, tc, a[A_ACC + 1], wt1, min(max(wd1, -rm1), rm1), rm1, dt)
            wt2 = _shape_angle(e2, tc, a[A_ACC + 2], wt2, min(max(wd2, -rm2), rm2), rm2, dt)
        else:
            qt0, qt1, qt2, qt3 = qd0, qd1, qd2, qd3
            wt0 = min(max(wd0, -rm0), rm0)
            wt1 = min(max(wd1, -rm1), rm1)
            wt2 = min(max(wd2, -rm2), rm2)
    else:
        if ff_on:
            wt0 = _slew(wt0, min(max(wd0, -rm0), rm0), a[A_ACC], dt)
            wt1 = _slew(wt1, min(max(wd1, -rm1), rm1), a[A_ACC + 1], dt)
            wt2 = _slew(wt2, min(max(wd2, -rm2), rm2), a[A_ACC + 2], dt)
        else:
            qt0, qt1, qt2, qt3 = _qnormalised_s(*_qmul_s(qt0, qt1, qt2, qt3,
                                                         *_qfrom_rotvec_s(wd0 * dt, wd1 * dt, wd2 * dt)))
            wt0 = wt1 = wt2 = 0.0

    # 3: attitude loop
    rt = _rot9(qt0, qt1, qt2, qt3)
    rb = _rot9(qb0, qb1, qb2, qb3)
    e0, e1, e2, thrust_err = _thrust_heading_error_s(qt0, qt1, qt2, qt3, qb0, qb1, qb2, qb3, rt, rb)
    for i in range(3):
        e = e0 if i == 0 else (e1 if i == 1 else e2)
        acc = a[A_ACC + i]
        if acc > 0.0:
            lim = min(max(0.5 * acc, a[A_SMIN + i]), a[A_SMAX + i])
            v = _sqrt_controller(e, a[A_ANGP + i], lim, dt)
        else:
            v = a[A_ANGP + i] * e
        c[C_WB + i] = min(max(v, -a[A_RMAX + i]), a[A_RMAX + i])
    wb0, wb1, wb2 = c[C_WB], c[C_WB + 1], c[C_WB + 2]
    # the target-frame rate seen in the body frame: rb^T rt wt
    wn0 = rt[0] * wt0 + rt[1] * wt1 + rt[2] * wt2  # NED
    wn1 = rt[3] * wt0 + rt[4] * wt1 + rt[5] * wt2
    wn2 = rt[6] * wt0 + rt[7] * wt1 + rt[8] * wt2
    fb0 = 0.0 + rb[0] * wn0 + rb[3] * wn1 + rb[6] * wn2
    fb1 = 0.0 + rb[1] * wn0 + rb[4] * wn1 + rb[7] * wn2
    fb2 = 0.0 + rb[2] * wn0 + rb[5] * wn1 + rb[8] * wn2
    thr = a[A_THR_ERR]
    if thrust_err > 2.0 * thr:  # fix the tilt first: no heading correction, no feed-forward
        wb2 = gyro[2]
    elif thrust_err > thr:
        k = 1.0 - (thrust_err - thr) / thr
        wb0 += fb0 * k
        wb1 += fb1 * k
        wb2 = gyro[2] * (1.0 - k) + (wb2 + fb2) * k
    else:
        wb0 += fb0
        wb1 += fb1
        wb2 += fb2
    if replace_rates:
        wb0 = min(max(wr0, -rm0), rm0)
        wb1 = min(max(wr1, -rm1), rm1)
        wb2 = min(max(wr2, -rm2), rm2)
    c[C_WB], c[C_WB + 1], c[C_WB + 2] = wb0, wb1, wb2
    if ff_on:
        qt0, qt1, qt2, qt3 = _qmul_s(qt0, qt1, qt2, qt3, *_qfrom_rotvec_s(wt0 * dt, wt1 * dt, wt2 * dt))
    qt0, qt1, qt2, qt3 = _qnormalised_s(qt0, qt1, qt2, qt3)

    # 4: rate PIDs
    for i in range(3):
        wb = c[C_WB + i]
        if reset:
            c[C_TF + i] = wb
            c[C_EF + i] = wb - gyro[i]
            c[C_DF + i] = 0.0
        else:
            c[C_TF + i] += _lowpass_alpha(dt, a[A_FT + i]) * (wb - c[C_TF + i])
            e_last = c[C_EF + i]
            c[C_EF + i] += _lowpass_alpha(dt, a[A_FE + i]) * ((c[C_TF + i] - gyro[i]) - c[C_EF + i])
            if a[A_DMEAS] > 0.5:
                d = -(gyro[i] - c[C_GYRO + i]) / dt
            else:
                d = (c[C_EF + i] - e_last) / dt
            c[C_DF + i] += _lowpass_alpha(dt, a[A_FD + i]) * (d - c[C_DF + i])
        c[C_GYRO + i] = gyro[i]
        e = c[C_EF + i]
        integ = c[C_I + i]
        if on_ground:
            integ = 0.0
        elif c[C_LIM + i] < 0.5 or (integ > 0.0 and e < 0.0) or (integ < 0.0 and e > 0.0):
            integ = min(max(integ + a[A_KI + i] * e * dt, -a[A_IMAX + i]), a[A_IMAX + i])
        c[C_I + i] = integ
        c[C_ACC + i] = a[A_KP + i] * e + integ + a[A_KD + i] * c[C_DF + i]

    # 5: mixer
    max_thrust = 4.0 * qp[P_KT] * qp[P_WMAX] * qp[P_WMAX]
    thr = thrust_norm * a[A_TSCALE]
    if a[A_BOOST] > 0.5:  # ArduCopter's get_throttle_boosted: / cos(tilt), fading out past 84 deg
        cos_tilt = 1.0 - 2.0 * (qb1 * qb1 + qb2 * qb2)
        thr = thr * min(max(10.0 * cos_tilt, 0.0), 1.0) / min(max(cos_tilt, 0.1), 1.0)
    thrust = min(max(thr, 0.0), 1.0) * max_thrust
    s_rp, k_yaw, _, w0, w1, w2, w3 = _mix_s(
        qp, thrust, qp[P_J] * c[C_ACC], qp[P_J + 1] * c[C_ACC + 1], qp[P_J + 2] * c[C_ACC + 2])
    lim_rp = 1.0 if s_rp < 1.0 - 1e-9 else 0.0
    c[C_LIM] = lim_rp
    c[C_LIM + 1] = lim_rp
    c[C_LIM + 2] = 1.0 if k_yaw < 1.0 - 1e-9 else 0.0

    c[C_QT], c[C_QT + 1], c[C_QT + 2], c[C_QT + 3] = qt0, qt1, qt2, qt3
    c[C_WT], c[C_WT + 1], c[C_WT + 2] = wt0, wt1, wt2
    c[C_AGE] += dt
    return w0, w1, w2, w3


@numba.njit(cache=True)
def attitude_kernel(
    a: np.ndarray,
    qp: np.ndarray,
    cs: np.ndarray,
    ps: np.ndarray,
    mode: int,
    q_des: np.ndarray,
    w_des: np.ndarray,
    thrust_norm: float,
    dt: float,
    replace_rates: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """One controller step: (rotor speed command (4,), next packed controller state).
    ``replace_rates``: the sent body rates w_des are the rate setpoint this step (PX4's receiver
    publishing them as vehicle_rates_setpoint), in place of the attitude loop's output."""
    c = cs.copy()
    w0, w1, w2, w3 = _attitude_inplace(a, qp, c, ps, mode, q_des[0], q_des[1], q_des[2], q_des[3], w_des[0],
                                       w_des[1], w_des[2], thrust_norm, dt, replace_rates)
    w_cmd = np.empty(4)
    w_cmd[0], w_cmd[1], w_cmd[2], w_cmd[3] = w0, w1, w2, w3
    return w_cmd, c


@numba.njit(cache=True)
def deliver_kernel(cs: np.ndarray, mode: int, q_des: np.ndarray, w_des: np.ndarray, thrust_norm: float) -> np.ndarray:
    """A new setpoint message arrives: it becomes the last message, the last one the one before."""
    c = cs.copy()
    if c[C_MSG_INIT] > 0.5:
        c[C_PMSG : C_PMSG + MSG_SIZE] = c[C_MSG : C_MSG + MSG_SIZE]
    c[C_MSG] = mode
    c[C_MSG + 1 : C_MSG + 5] = q_des
    c[C_MSG + 5 : C_MSG + 8] = w_des
    c[C_MSG + 8] = thrust_norm
    if c[C_MSG_INIT] < 0.5:
        c[C_PMSG : C_PMSG + MSG_SIZE] = c[C_MSG : C_MSG + MSG_SIZE]
        c[C_MSG_INIT] = 1.0
    c[C_AGE] = 0.0
    return c


@numba.njit(cache=True)
def active_message(a: np.ndarray, cs: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, float, bool]:
    """The setpoint the controller acts on now: the last message once input_delay_s has passed
    since it arrived, the one before until then; and whether its sent rates replace the rate
    setpoint (M_QUAT_RATES within rate_replace_s of taking effect)."""
    age = cs[C_AGE] - a[A_DELAY]
    k = C_MSG if age >= -1e-9 else C_PMSG
    mode = int(cs[k])
    replace = mode == M_QUAT_RATES and a[A_REPL] > 0.0 and -1e-9 <= age < a[A_REPL] - 1e-9
    return mode, cs[k + 1 : k + 5].copy(), cs[k + 5 : k + 8].copy(), cs[k + 8], replace


@numba.njit(cache=True)
def controller_tick(a, qp, cs, ps, dt):
    """One step of the controller on the active message (see :func:`active_message`)."""
    mode, q_des, w_des, thr, replace = active_message(a, cs)
    return attitude_kernel(a, qp, cs, ps, mode, q_des, w_des, thr, dt, replace)


@numba.njit(cache=True)
def _controller_tick_inplace(a, qp, c, ps, dt):
    """:func:`controller_tick` updating the packed controller state ``c`` in place; returns the
    four rotor speed commands."""
    age = c[C_AGE] - a[A_DELAY]
    k = C_MSG if age >= -1e-9 else C_PMSG
    mode = int(c[k])
    replace = mode == M_QUAT_RATES and a[A_REPL] > 0.0 and -1e-9 <= age < a[A_REPL] - 1e-9
    return _attitude_inplace(a, qp, c, ps, mode, c[k + 1], c[k + 2], c[k + 3], c[k + 4], c[k + 5], c[k + 6],
                             c[k + 7], c[k + 8], dt, replace)


def attitude_control_step(
    params: AttitudeControllerParams,
    quad: QuadParams,
    ctrl_state: AttitudeControllerState,
    plant_state: PlantState,
    target: AttitudeTarget,
    dt_s: float,
    new_message: bool = True,
) -> tuple[RotorCommand, AttitudeControllerState]:
    """One step of the emulated attitude controller (ArduCopter runs it at 400 Hz, dt_s 0.0025).

    params       gains and limits
    quad         the airframe (inertia, rotor limits, max thrust, mixer geometry)
    ctrl_state   the controller's memory from the previous call (``AttitudeControllerState()`` first)
    plant_state  the measured vehicle state (attitude, body rate, on_ground are used)
    target       the setpoint (see :class:`AttitudeTarget`); a quaternion setpoint's tilt is
                 clipped to params.angle_max_rad only with params.setpoint_tilt_limited
    dt_s         time since the previous call, s (> 0)
    new_message  the target arrives now as a new setpoint message (False: the controller keeps
                 acting on the messages it has, and ``target`` is not used)

    Returns the rotor speed command for :func:`sim.plant.step` and the next controller state.
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    cs = ctrl_state.packed
    if new_message:
        cs = deliver_kernel(cs, *_message(target))
    w_cmd, c = controller_tick(params.packed, quad.packed, cs, plant_state.packed, float(dt_s))
    return RotorCommand.from_array(w_cmd), AttitudeControllerState._wrap(c)


def _message(target: AttitudeTarget) -> tuple[int, np.ndarray, np.ndarray, float]:
    if target.quat_ned_frd is None:
        mode, q_des = M_RATE, _NO_QUAT
    else:
        mode = M_QUAT if target.rate_frd_rad_s is None else M_QUAT_RATES
        q_des = target.quat_ned_frd
    w_des = _NO_RATE if target.rate_frd_rad_s is None else target.rate_frd_rad_s
    return mode, q_des, w_des, target.thrust_norm


@numba.njit(cache=True)
def _fly_kernel(a, qp, cs, ps, new, mode, q_des, w_des, thrust_norm, dt, n, wind):
    # the cycles work in place on copies of the two states and preallocated buffers
    cs = deliver_kernel(cs, mode, q_des, w_des, thrust_norm) if new else cs.copy()
    ps = ps.copy()
    sx, sr = _step_scratch()
    w_cmd = np.empty(4)
    for _ in range(n):
        w_cmd[0], w_cmd[1], w_cmd[2], w_cmd[3] = _controller_tick_inplace(a, qp, cs, ps, dt)
        _step_inplace(qp, ps, w_cmd, MODE_ROTOR, dt, wind, sx, sr)
    return ps, cs


def fly(
    params: AttitudeControllerParams,
    quad: QuadParams,
    ctrl_state: AttitudeControllerState,
    plant_state: PlantState,
    target: AttitudeTarget,
    dt_s: float,
    n: int,
    wind_ned_m_s: np.ndarray | None = None,
    new_message: bool = True,
) -> tuple[PlantState, AttitudeControllerState]:
    """``n`` fast-loop cycles under one setpoint: the attitude controller (:func:`attitude_control_step`)
    then the plant (:func:`sim.plant.step`) at ``dt_s``, in one compiled loop.  ``target``
    arrives as a new setpoint message at the start (``new_message``; False: the cycles continue on
    the messages already delivered, e.g. to sample the flight between two messages).  Returns the
    plant and controller states after ``n * dt_s`` seconds."""
    if not dt_s > 0.0 or n < 1:
        raise ValueError(f"need dt_s > 0 and n >= 1, got dt_s={dt_s}, n={n}")
    mode, q_des, w_des, thrust = _message(target)
    wind = np.zeros(3) if wind_ned_m_s is None else np.asarray(wind_ned_m_s, dtype=np.float64)
    ps, cs = _fly_kernel(
        params.packed, quad.packed, ctrl_state.packed, plant_state.packed, bool(new_message), mode, q_des,
        w_des, thrust, float(dt_s), int(n), wind,
    )
    return PlantState.from_packed(ps), AttitudeControllerState._wrap(cs)
