"""Nested-saturation tracking of the velocity field (Sec. 3), altitude and yaw hold.

Frames: ENU world, FLU body (see :mod:`companion.core.frames`).  g = 9.80665 m/s^2.

The horizontal law, both axes at once
-------------------------------------
The paper's chains are ``x -> x' -> theta -> theta'`` with ``x'' = g theta`` and
``y -> y' -> phi -> phi'`` with ``y'' = -g phi`` (eqs. 11-12, zero yaw).  Here both run on the
*tilt vector* ``t = (b_x, b_y) / b_z``, ``b`` being the body z axis in ENU: at zero yaw and small
angles ``t = (theta, -phi)``, so the y chain's minus sign is handled once, by ``t_y = -phi``
(PAPER.md: "run it on w = -phi").  With the altitude law (8) holding ``z'' = 0`` the horizontal
acceleration is exactly ``g t`` at any heading and any tilt, so the chain ``p' -> t -> t'`` with
input ``t''`` is exactly linear and the law of eqs. (22)-(23) applies per axis unchanged:

    z2 = (k3 k4 / g) e_v + (k3 + k4) e_t + e_t'
    z3 = k4 e_t + e_t'
    z4 = e_t'
    t'' = t''_d - s4( k4 z4 + s3( k3 z3 + s2( k2 z2 ) ) )

with e = actual - desired, ``v_d = Kv V``, ``t_d = Kv V'/g``, ``t'_d = Kv V''/g``,
``t''_d = Kv V'''/g`` (eqs. 37-39).  With four saturators (eq. 19) the innermost term
``s1(k1 z1)`` is added, ``z1 = (k2k3k4/g) e_x + ((k2k3+k2k4+k3k4)/g) e_v + (k2+k3+k4) e_t + e_t'``,
where the position error of a velocity reference is the integral of the velocity error since
engagement (clamped so that it alone cannot hold s1 saturated).

Two outputs of the same law
---------------------------
``torque``   (the paper's model): the body angular acceleration that gives exactly ``t'' = u``
             and the yaw acceleration of eq. (7), turned into a body torque
             ``tau = J alpha + w x J w`` (the paper's tilde-tau of eqs. 4-6), and the thrust of
             eq. (8).  The attitude state of the law is the measured one.
``attitude`` (what a Pixhawk accepts, MAVLink SET_ATTITUDE_TARGET): the law drives a reference
             model, a double integrator ``t_c'' = u`` started from the measured tilt at
             engagement; its state ``(t_c, t_c')`` with the desired heading becomes an attitude
             quaternion and body-rate feed-forward, and the thrust of eq. (8) is normalised by the
             hover thrust.  The law's attitude state is the reference model, that is, the paper's
             assumption of a perfect inner loop made explicit: the autopilot's attitude loop makes
             the vehicle follow ``t_c`` and the velocity error closes the outer loop.  In the
             paper's model the body itself is the double integrator, so the two outputs are the
             same law; they differ only in who integrates ``t''``.

Both respect the lean-angle limit (ArduCopter ANGLE_MAX): the radial part of ``t''`` is limited so
that the tilt approaches ``angle_max`` critically damped and never passes it, and the reference
model's tilt is clipped to it.  Neither autopilot limits the tilt of an attitude target it is sent
(ArduCopter 4.5 GUIDED, PX4 OFFBOARD): the lean limit is the law's to keep.

The basin
---------
Table 1's bounds give the saturated velocity loop at most ``b2 / (k3 k4)`` = 0.05 rad of tilt
(0.49 m/s^2) and the tilt loop ``b4`` = 0.8 rad/s^2 of tilt acceleration.  Engaged pitching at
1 rad/s the vehicle reaches the lean limit before the law has stopped the rate (1.25 s), gains
15 m/s and takes 30 s to lose them; against drag, where decelerating that gently needs a forward
tilt beyond the lean limit, it never does.  Teel's nested saturation stabilises the chain of
integrators globally for any bounds with ``b_i <= b_(i+1) / 2``; multiplying all of them by one
factor F keeps those ratios and the linear law inside them (its linear region grows by F).  So
the bounds are scheduled on how far the errors lie outside the *published region*
``|e_v| <= |v_d|, |e_t| <= 0.1, |e_t'| <= 0.3 1/s`` (a start from hover, the paper's flights), in units
of its size: Table 1's inside it, F times them from twice its size on, continuous between
(:func:`recovery_bounds`).  F makes ``F b2 / (k3 k4)`` = ``recovery_tilt_share`` (0.5) of
``tan(angle_max)``: 0.29 rad, 2.8 m/s^2, F = 5.8 for Table 1 and 30 deg.  Far out, the law is
the same nested saturation with wider bounds, removing 5 m/s of speed error in about 2 s and
stopping 3 rad/s of tilt rate at F b4 = 4.6 rad/s^2 (the lean brake above adds what the lean
limit needs); once in the published region the published law finishes, as from the paper's start.
Each law of the schedule is Teel's; the schedule as a whole is checked by flying random states
(tests/test_law_basin.py).  ``recovery_tilt_share = 0`` is the law exactly as published.

References a vehicle can follow
-------------------------------
The field's derivatives are taken along the vehicle's measured motion in both outputs (PAPER.md:
p'' = g t and p''' = g t' with the measured, corrected tilt).  The law does not track the field's
(t_d, t'_d, t''_d) itself but a *feasible reference*, law state: a second-order tracker of them
(bandwidth 10 1/s) whose rate and acceleration stay within a share (0.7) of the vehicle's roll/pitch
rate limits and angular-acceleration limits (and :class:`ReferenceLimits`) and whose tilt stays in
the lean limit, so that the three stay one another's derivatives and the error dynamics exact.
Where the field asks no more, the reference is the field's; where it asks more (a wall met head on,
a stagnation point, the path's centre), the shortfall becomes velocity error for the outer
saturator.  The attitude output's command turns, from tick to tick, by at most the body-rate limits
(``ControllerConfig.rate_max_frd_rad_s``) times the tick on each body axis, its rate feed-forward is
within those limits, and whatever these limits and the lean limit take from the reference model is
taken from the feasible reference too.

Speed in a wind
---------------
Against a head wind the tilt that holds the vehicle's speed takes most of the lean limit (the
emulated PX4, SIH's 1 kg airframe with 1 N/(m/s) of drag, needs 28 deg to fly 2 m/s into 3.3
m/s of wind), and what is left cannot also turn it along a curved wall: vehicles flying upwind
along a wall at the lean limit for seconds drifted 0.1-0.4 m into it.  Two parts keep the tilt
for the field's direction:

* :func:`allocate_lean`: a command beyond the lean limit that pushes forward along the desired
  velocity keeps its part across the flow and gives up the forward part (as ArduPilot's
  ``limit_accel_xy`` gives cornering priority over speed); one that brakes is scaled back whole.
* the speed governor: the desired velocity is ``Kv s W``, ``s`` in [0.6, 1].  Its target falls
  while the actual tilt the law asks for reaches into the top ``lean_reserve_share`` (0.1) of the
  lean limit pushing forward, in proportion to how far into it, and returns to 1 at 0.25 1/s
  otherwise; ``s`` follows the target through a critically damped chain (triple pole at 3
  rad/s) whose state is ``(s, s', s'')``, so ``s'''`` is known and the derivatives of ``s W``
  (Leibniz) stay exact.  The floor is 0.6 because slower was worse: with a floor of 0.3 and a
  reserve of 0.2, vehicles in 4-5 m/s of wind spent so long beside walls, in gusts their airframe
  could not hold, that 4 of the 55 random flights whose hold took 75 % or more of the lean limit
  collided; with these values none did.
  ``lean_reserve_share = 0`` is the law exactly as published (``s = 1``).

What neither can do is fly in the gusts of a wind that holding station already takes most of
the lean limit against: beyond what is left, the vehicle is blown downwind, onto the windward
walls of the bodies behind it.  At engagement, :func:`windward_margin_enu_m` measures the tilt
that holds the vehicle (:func:`hold_tilt`) and gives the field a wind margin
(:attr:`companion.core.field.VelocityField.windward_m`, pointing upwind): 0 while holding station
takes at most ``WIND_MARGIN_FROM`` (0.7) of the lean limit, growing in proportion to
``FieldOptions.wind_margin_m`` (1 m in the default field) when it takes all of it.  In random
layouts a ramp from 0.5 narrowed a gap between two bodies from 1.8 to 1.5 m in 3.7 m/s of wind
(holding station at 0.65 of the lean limit's tilt) and the vehicle was held in its mouth; the
flights that came within 0.3 m of a wall without the margin, or collided, had all started tilted
at 0.73 of the lean limit's angle or more.
:func:`engaged_config` is the configuration a flight engages with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numba
import numpy as np

from companion.core import frames
from companion.core.field import FieldSample, VelocityField, _field_velocity

G_M_S2 = 9.80665
_TILT_BRAKE_PER_S = 10.0
# bandwidth of the feasible reference's tracking of the field's (1/s): five times the chain's poles
_REFERENCE_TRACK_PER_S = 10.0
# what the feasible reference's rate and acceleration may use of the vehicle's rate and angular
# acceleration limits; the rest is left to the law's feedback (at most b4 of tilt acceleration)
_REFERENCE_SHARE = 0.7
_B_Z_MIN = 0.1  # cos(84 deg): below it (nearly on the side, or inverted) t is computed as if at 84 deg
_jit = numba.njit(cache=True)
OUTPUTS = ("torque", "attitude")


@dataclass(frozen=True)
class SaturationGains:
    """Nested-saturation gains and bounds; defaults are the paper's Table 1.  ``k*`` in 1/s, bounds
    ``b*`` in rad/s^2 (each bounds a term of the tilt acceleration).  ``k1``/``b1`` are used only
    with four saturators; the paper gives no values: k1 = 2 puts the fourth pole with the other
    three at -2 (k1 = 0.5 left the integral to overshoot: speed settled at 10.6 s against 6.9 s),
    and b1 < b2/2 as Teel's construction asks."""

    k1_per_s: float = 2.0
    k2_per_s: float = 2.0
    k3_per_s: float = 2.0
    k4_per_s: float = 2.0
    b1_rad_s2: float = 0.08
    b2_rad_s2: float = 0.2
    b3_rad_s2: float = 0.4
    b4_rad_s2: float = 0.8
    saturators: int = 3


@dataclass(frozen=True)
class HoldGains:
    """PD gains of the altitude law (8) and the yaw law (7).  The paper gives no values; these
    place both loops' poles at -2 and -2 (1/s), critically damped, as fast as the horizontal
    chain."""

    kp_z_per_s2: float = 4.0
    kv_z_per_s: float = 4.0
    kp_yaw_per_s2: float = 4.0
    kv_yaw_per_s: float = 4.0
    climb_rate_max_m_s: float = 2.5


@dataclass(frozen=True)
class ReferenceLimits:
    """Upper bounds on the feasible reference's tilt rate (rad/s) and tilt acceleration (rad/s^2),
    vector norms, besides those derived from the vehicle (a share of its rate and angular
    acceleration limits, see the module docstring); the tilt is bounded by the lean limit.  The
    defaults leave the vehicle's bounds in charge.  They bound the reference as a whole (rate and
    acceleration of one trajectory), not each derivative on its own: clipping the field's
    derivatives separately breaks the exactness of the error dynamics and destabilises the
    saturated loop."""

    tilt_rate_max_rad_s: float = 10.0
    tilt_accel_max_rad_s2: float = 100.0


@dataclass(frozen=True)
class VehicleModel:
    """What the law knows of the vehicle.  Mass and principal inertia (FLU = FRD axes) are used by
    the torque output only.  ``drag_per_s`` is the linear horizontal drag D of the chain model
    ``p'' = g t - D p' - C |p'| p'`` (rotor drag, linear, the dominant aerodynamic force on a
    multirotor, and body drag, quadratic; both 0 in the paper's model): the law then runs exactly
    linear on the drag-corrected tilt.  D can be read off a steady flight: D = g tan(tilt) / speed."""

    mass_kg: float = 1.5
    inertia_kg_m2: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)
    drag_per_s: float = 0.0
    drag_quadratic_per_m: float = 0.0
    # The torque output never asks more angular acceleration than this (roll, pitch, yaw; rad/s^2):
    # ArduCopter's ATC_ACCEL_R/P/Y_MAX of the 3DR IRIS+ parameter file, 108000 and 18000 cdeg/s^2.
    angular_accel_max_rad_s2: tuple[float, float, float] = (18.85, 18.85, 3.14)


# Body-rate limits (FRD roll, pitch, yaw; rad/s) assumed where the vehicle does not state its own
# (ArduCopter's ATC_RATE_R/P/Y_MAX = 0, "no limit", or a parameter that could not be read): PX4's
# defaults MC_ROLLRATE_MAX = MC_PITCHRATE_MAX = 220 deg/s and MC_YAWRATE_MAX = 200 deg/s.  They are
# the limits a stock PX4 multirotor enforces on its own rate setpoints, well above what the paper's
# flights ask (below 0.3 rad/s) and within what any multirotor's rate loop follows, so a command
# inside them is one a vehicle with unknown limits can be expected to fly.
DEFAULT_RATE_MAX_FRD_RAD_S: tuple[float, float, float] = (math.radians(220.0), math.radians(220.0), math.radians(200.0))


def rate_limits_frd_rad_s(rate_max_frd_rad_s=None) -> tuple[float, float, float]:
    """The body-rate limits (FRD roll, pitch, yaw; rad/s) with each missing entry (None, zero,
    negative or not finite: the autopilot has no limit or it is unknown) replaced by
    :data:`DEFAULT_RATE_MAX_FRD_RAD_S`; ``None`` as a whole gives the defaults."""
    if rate_max_frd_rad_s is None:
        return DEFAULT_RATE_MAX_FRD_RAD_S
    values = tuple(rate_max_frd_rad_s)
    if len(values) != 3:
        raise ValueError(f"rate_max_frd_rad_s needs three entries (roll, pitch, yaw), got {values!r}")
    out = []
    for value, default in zip(values, DEFAULT_RATE_MAX_FRD_RAD_S):
        ok = value is not None and math.isfinite(float(value)) and float(value) > 0.0
        out.append(float(value) if ok else default)
    return (out[0], out[1], out[2])


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the law needs.  ``rate_max_frd_rad_s``: the vehicle's body-rate limits (FRD roll,
    pitch, yaw; rad/s: ArduCopter ATC_RATE_R/P/Y_MAX, PX4 MC_ROLLRATE_MAX/MC_PITCHRATE_MAX/
    MC_YAWRATE_MAX); a missing entry (None or 0) takes :data:`DEFAULT_RATE_MAX_FRD_RAD_S`."""

    field: VelocityField
    altitude_m: float
    heading_enu_rad: float = 0.5 * np.pi
    gains: SaturationGains = field(default_factory=SaturationGains)
    hold: HoldGains = field(default_factory=HoldGains)
    angle_max_rad: float = np.radians(30.0)
    limits: ReferenceLimits = field(default_factory=ReferenceLimits)
    hover_thrust_norm: float = 0.5
    output: str = "torque"  # "torque" or "attitude"
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    observer_bandwidth_rad_s: float = 0.0
    # eq. (8) divides the thrust by cos(theta) cos(phi) = b_z.  ArduCopter with ATC_ANGLE_BOOST = 1
    # does that division itself on the thrust of SET_ATTITUDE_TARGET; then the attitude output's
    # thrust_norm must not: False here.
    tilt_compensated_thrust: bool = True
    rate_max_frd_rad_s: tuple[float, float, float] = DEFAULT_RATE_MAX_FRD_RAD_S
    # Share of the lean limit's tilt (tan angle_max) that the saturated velocity loop may command
    # far outside the published law's region (see "The basin" in the module docstring): there the
    # bounds b1..b4 are scaled up by one common factor until b2 / (k3 k4) reaches it.  0: the
    # bounds as given everywhere (the law exactly as published).
    recovery_tilt_share: float = 0.5
    # Share of the lean limit kept in reserve (see "Speed in a wind" in the module docstring):
    # where the actual tilt the law asks for reaches into the top ``lean_reserve_share`` of the lean
    # limit pushing forward, the speed asked for falls (to no less than 0.6 of the field's).  0:
    # never (the law exactly as published).
    lean_reserve_share: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 <= self.recovery_tilt_share <= 1.0:
            raise ValueError(f"recovery_tilt_share must be in [0, 1], got {self.recovery_tilt_share}")
        if not 0.0 <= self.lean_reserve_share < 1.0:
            raise ValueError(f"lean_reserve_share must be in [0, 1), got {self.lean_reserve_share}")
        object.__setattr__(self, "rate_max_frd_rad_s", rate_limits_frd_rad_s(self.rate_max_frd_rad_s))
        object.__setattr__(self, "_packed", pack_config(self))


@dataclass(frozen=True)
class VehicleState:
    """Measured state in the guidance frames: ENU position and velocity, attitude FLU->ENU, body
    rates FLU."""

    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    r_enu_flu: np.ndarray
    rate_flu_rad_s: np.ndarray

    @classmethod
    def from_ned(cls, pos_ned_m, vel_ned_m_s, quat_ned_frd, rate_frd_rad_s) -> "VehicleState":
        """From MAVLink's frames: NED position/velocity, FRD->NED quaternion, FRD body rates."""
        return cls(
            pos_enu_m=frames.enu_from_ned(pos_ned_m),
            vel_enu_m_s=frames.enu_from_ned(vel_ned_m_s),
            r_enu_flu=frames.r_enu_flu_from_r_ned_frd(frames.rotation_from_quat(quat_ned_frd)),
            rate_flu_rad_s=frames.flu_from_frd(rate_frd_rad_s),
        )


@dataclass(frozen=True)
class LawState:
    """The law's own state: integral of the velocity error (four saturators), reference-model tilt
    and tilt rate (attitude output, in the disturbance-corrected tilt), and the disturbance
    observer's velocity estimate, disturbance estimate and last vertical acceleration command."""

    vel_error_integral_m: np.ndarray
    tilt_ref: np.ndarray
    tilt_rate_ref_per_s: np.ndarray
    obs_vel_enu_m_s: np.ndarray
    disturbance_enu_m_s2: np.ndarray
    disturbance_rate_enu_m_s3: np.ndarray
    accel_up_cmd_m_s2: float = 0.0
    tilt_cmd: np.ndarray | None = None
    tilt_feasible: np.ndarray | None = None
    tilt_rate_feasible_per_s: np.ndarray | None = None
    # the speed governor (see "Speed in a wind" in the module docstring): the share of the field's
    # speed it aims at, and the share asked for with its first two time derivatives (1/s, 1/s^2)
    speed_target_share: float = 1.0
    speed_share: tuple[float, float, float] = (1.0, 0.0, 0.0)

    @classmethod
    def engage(cls, state: VehicleState, config: "ControllerConfig | None" = None) -> "LawState":
        """Initial state at engagement: no accumulated error, the feasible reference starting on
        the field's at the first tick, and the disturbance estimate either

        * 0 (no ``config``, or one without the observer: the law as published): the vehicle's
          tilt is taken to be accelerating it, as in calm air (the reference model, in the
          corrected tilt, starts at the measured tilt); or
        * with a ``config`` whose observer is on, what holds the vehicle unaccelerated at its
          tilt and velocity, ``d = -(g t + drag(v))`` horizontally (the config's vehicle model's
          drag): it is holding station or flying steadily, as an autopilot or a pilot hands it
          over.  Then the corrected tilt starts at 0 and the command at the measured tilt.
          Engaged tilted into a wind with a zero estimate, the law took the tilt for an acceleration, and as the observer learnt
          the wind it tilted further into it: in 3.7 m/s of wind on the emulated PX4 the vehicle
          flew upwind at up to 1.35 m/s, into an obstacle 1 m from its start."""
        t, t_dot = tilt_and_rate(state)
        vel = np.array(state.vel_enu_m_s, dtype=float)
        dist = np.zeros(3)
        tilt_ref = t
        if config is not None and config.observer_bandwidth_rad_s > 0.0:
            dist[:2] = -G_M_S2 * hold_tilt(state, config)
            tilt_ref = np.zeros(2)
        return cls(np.zeros(2), tilt_ref, t_dot, vel, dist, np.zeros(3), 0.0, t)

    def packed(self) -> np.ndarray:
        y = np.empty(L_SIZE)
        y[L_INT : L_INT + 2] = self.vel_error_integral_m
        y[L_TREF : L_TREF + 2] = self.tilt_ref
        y[L_TDREF : L_TDREF + 2] = self.tilt_rate_ref_per_s
        y[L_OBSV : L_OBSV + 3] = self.obs_vel_enu_m_s
        y[L_DIST : L_DIST + 3] = self.disturbance_enu_m_s2
        y[L_DRATE : L_DRATE + 3] = self.disturbance_rate_enu_m_s3
        y[L_AZ] = self.accel_up_cmd_m_s2
        y[L_TCMD : L_TCMD + 2] = self.tilt_ref if self.tilt_cmd is None else self.tilt_cmd
        y[L_TF : L_TF + 2] = np.nan if self.tilt_feasible is None else self.tilt_feasible
        y[L_TFD : L_TFD + 2] = np.nan if self.tilt_rate_feasible_per_s is None else self.tilt_rate_feasible_per_s
        y[L_GOV] = self.speed_target_share
        y[L_SPD : L_SPD + 3] = self.speed_share
        return y

    @classmethod
    def unpack(cls, y: np.ndarray) -> "LawState":
        return cls(
            y[L_INT : L_INT + 2], y[L_TREF : L_TREF + 2], y[L_TDREF : L_TDREF + 2], y[L_OBSV : L_OBSV + 3],
            y[L_DIST : L_DIST + 3], y[L_DRATE : L_DRATE + 3], float(y[L_AZ]), y[L_TCMD : L_TCMD + 2],
            y[L_TF : L_TF + 2], y[L_TFD : L_TFD + 2], float(y[L_GOV]), tuple(float(v) for v in y[L_SPD : L_SPD + 3]),
        )


@dataclass(frozen=True)
class ControlOutput:
    """One tick's command and the law's internals.

    ``thrust_n``/``torque_flu_n_m``: torque output.  ``quat_ned_frd``/``rate_frd_rad_s``/
    ``thrust_norm``/``climb_rate_m_s``: attitude output (climb rate for autopilots that read the
    thrust field as a climb-rate demand).  ``tilt_accel_cmd`` is the law's u = t'' (2,),
    ``z`` rows z1..z4 (z1 zero with three saturators) by axis (4, 2), ``saturated`` flags of
    s1..s4 by axis (4, 2)."""

    thrust_n: float
    torque_flu_n_m: np.ndarray
    quat_ned_frd: np.ndarray
    rate_frd_rad_s: np.ndarray
    thrust_norm: float
    climb_rate_m_s: float
    sample: FieldSample
    vel_des_enu_m_s: np.ndarray
    vel_error_enu_m_s: np.ndarray
    tilt: np.ndarray
    tilt_des: np.ndarray
    tilt_accel_cmd: np.ndarray
    z: np.ndarray
    saturated: np.ndarray
    disturbance_enu_m_s2: np.ndarray
    # the desired velocity Kv s W and its first three time derivatives along the measured motion
    # (4, 2: m/s, m/s^2, m/s^3, m/s^4), and s, the speed governor's share of the field's speed
    desired_derivs_enu: np.ndarray
    speed_share: float
    # the tilt that holds the vehicle unaccelerated at its velocity against the modelled drag and
    # the observer's disturbance estimate, over the lean limit's (tan angle_max); at engagement,
    # holding station, from 1 on the airframe cannot hold itself in that wind
    hold_share: float


# --- compiled pieces (plain arrays; the dataclasses above are packed into them) ---------------

# packed configuration
(C_K1, C_K2, C_K3, C_K4, C_B1, C_B2, C_B3, C_B4, C_SATS, C_KPZ, C_KVZ, C_KPY, C_KVY, C_CLIMB, C_TMAX,
 C_RATE_MAX, C_ACC_MAX, C_HOVER, C_OUTPUT, C_MASS, C_JX, C_JY, C_JZ, C_DRAG, C_DRAG2, C_OBS, C_ALT,
 C_HEADING, C_KV, C_AMAX, C_BOOST, C_WMAX, C_REC, C_REC_V, C_RESERVE, C_SIZE) = (
    *range(29), 29, 32, 33, 36, 37, 38, 39)
# packed law state
L_INT, L_TREF, L_TDREF, L_OBSV, L_DIST, L_DRATE, L_AZ, L_TCMD, L_TF, L_TFD, L_GOV, L_SPD, L_SIZE = (
    0, 2, 4, 6, 9, 12, 15, 16, 18, 20, 22, 23, 26)


@_jit
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@_jit
def _mv(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r @ v for a 3x3 matrix (numba's @ needs SciPy's BLAS)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = r[i, 0] * v[0] + r[i, 1] * v[1] + r[i, 2] * v[2]
    return out


@_jit
def _mtv(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r.T @ v for a 3x3 matrix."""
    out = np.empty(3)
    for i in range(3):
        out[i] = r[0, i] * v[0] + r[1, i] * v[1] + r[2, i] * v[2]
    return out


@_jit
def _tilt_and_rate(r_enu_flu: np.ndarray, rate_flu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tilt vector t = b_xy / b_z and its time derivative from attitude and body rates."""
    b = r_enu_flu[:, 2].copy()
    w_world = _mv(r_enu_flu, rate_flu)
    b_dot = _cross(w_world, b)
    b_z = max(b[2], _B_Z_MIN)
    t = b[:2] / b_z
    return t, (b_dot[:2] - t * b_dot[2]) / b_z


@_jit
def clip_norm(v: np.ndarray, bound: float) -> np.ndarray:
    """v scaled down to length `bound` if longer."""
    n = math.hypot(v[0], v[1])
    return v if n <= bound else v * (bound / n)


@_jit
def _sat(x: np.ndarray, bound: float, flags: np.ndarray, row: int) -> np.ndarray:
    """sigma_b(x) = clip(x, -b, b) per axis, recording which axes were clipped."""
    out = x.copy()
    for i in range(2):
        if abs(x[i]) > bound:
            out[i] = math.copysign(bound, x[i])
            flags[row, i] = 1.0
    return out


@_jit
def nested_saturation(c: np.ndarray, e_x, e_v, e_t, e_r, t_ddot_des):
    """Eqs. (22)-(23) (three saturators) or (19) (four), per axis on arrays of shape (2,).

    Returns the commanded tilt acceleration u (2,), the z values (4, 2) and the saturated flags
    (4, 2) (1.0 where clipped), rows for saturators 1..4."""
    k1, k2, k3, k4 = c[C_K1], c[C_K2], c[C_K3], c[C_K4]
    g = G_M_S2
    z = np.zeros((4, 2))
    flags = np.zeros((4, 2))
    z[1] = (k3 * k4 / g) * e_v + (k3 + k4) * e_t + e_r
    z[2] = k4 * e_t + e_r
    z[3] = e_r
    s1 = np.zeros(2)
    if c[C_SATS] == 4.0:
        z[0] = (k2 * k3 * k4 / g) * e_x + ((k2 * k3 + k2 * k4 + k3 * k4) / g) * e_v + (k2 + k3 + k4) * e_t + e_r
        s1 = _sat(k1 * z[0], c[C_B1], flags, 0)
    s2 = _sat(k2 * z[1] + s1, c[C_B2], flags, 1)
    s3 = _sat(k3 * z[2] + s2, c[C_B3], flags, 2)
    s4 = _sat(k4 * z[3] + s3, c[C_B4], flags, 3)
    return t_ddot_des - s4, z, flags


# The published law's region (see "The basin" in the module docstring): speed error up to the
# speed the field asks for (a start from hover; no less than _REC_SPEED_SHARE of the field's
# speed, where it asks for almost none), tilt-rate error up to 0.3 rad/s (the paper's flights ask
# less), tilt error up to 0.1 rad (b3 / (k3 k4) of Table 1); the bounds grow to F over as much again.
_REC_RATE_RAD_S = 0.3
_REC_TILT = 0.1
_REC_SPEED_SHARE = 0.25


@_jit
def recovery_bounds(c: np.ndarray, e_v: np.ndarray, e_t: np.ndarray, e_r: np.ndarray, speed_des_m_s: float) -> np.ndarray:
    """The packed configuration with b1..b4 scaled by ``1 + (F - 1) clip(rho, 0, 1)``, F =
    ``c[C_REC]``, rho the furthest that (e_v, e_t, e_r) lie outside the published law's region,
    each in units of that region's size: the bounds as given inside it, F times them from twice
    its size on, continuous in between.  The region's speed error is the speed asked for now,
    ``speed_des_m_s`` (the field slows beside walls): a vehicle 1.6 m/s too fast where the field
    asks 0.9 m/s is as far out as one 3.6 m/s too fast where it asks 2, and is braked as hard."""
    if c[C_REC] <= 1.0:
        return c
    speed = max(speed_des_m_s, _REC_SPEED_SHARE * c[C_REC_V], 1e-6)
    rho = max(
        (math.hypot(e_v[0], e_v[1]) - speed) / speed,
        (math.hypot(e_r[0], e_r[1]) - _REC_RATE_RAD_S) / _REC_RATE_RAD_S,
        (math.hypot(e_t[0], e_t[1]) - _REC_TILT) / _REC_TILT,
    )
    if rho <= 0.0:
        return c
    f = 1.0 + (c[C_REC] - 1.0) * min(rho, 1.0)
    out = c.copy()
    for i in (C_B1, C_B2, C_B3, C_B4):
        out[i] = c[i] * f
    return out


@_jit
def limit_tilt_accel(t: np.ndarray, t_dot: np.ndarray, u: np.ndarray, t_max: float) -> np.ndarray:
    """Limit the radial part of the tilt acceleration so that r = |t| obeys at most
    ``r'' = k^2 (t_max - r) - 2 k r'`` (critically damped toward t_max, so it never passes it);
    ``r'' = (t . t'')/r + (|t'|^2 - r'^2)/r``, the second term being the centripetal part of a tilt
    turning round.  The tangential part of u is kept.

    The centripetal part is taken at no less than half the lean limit's radius: a tilt passing
    close by level with some rate has ``|t'|^2 / r`` without bound for an instant, which as a cap
    would brake it hardest where it is furthest from the limit (a tilt acceleration of thousands
    of rad/s^2 in one tick).  From half the radius outward the cap is exact."""
    r = math.hypot(t[0], t[1])
    if r < 1e-9:
        return u
    n = t / r
    u_r = u[0] * n[0] + u[1] * n[1]
    rate_r = t_dot[0] * n[0] + t_dot[1] * n[1]
    centripetal = (t_dot[0] ** 2 + t_dot[1] ** 2 - rate_r**2) / max(r, 0.5 * t_max)
    k = _TILT_BRAKE_PER_S
    cap = k * k * (t_max - r) - 2.0 * k * rate_r - centripetal
    return u if u_r <= cap else u + (cap - u_r) * n


@_jit
def _drag(c: np.ndarray, vel_xy: np.ndarray, acc_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal drag acceleration ``-D v - C |v| v`` (m/s^2) and its time derivative for the
    given acceleration (m/s^3)."""
    speed = math.hypot(vel_xy[0], vel_xy[1])
    k = c[C_DRAG] + c[C_DRAG2] * speed
    accel = -k * vel_xy
    rate = -k * acc_xy
    if speed > 1e-9:
        rate = rate - c[C_DRAG2] * (vel_xy[0] * acc_xy[0] + vel_xy[1] * acc_xy[1]) / speed * vel_xy
    return accel, rate


@_jit
def _body_accel_for_tilt_accel(r, rate_flu, u, yaw_accel):
    """Body angular acceleration (FLU) giving t'' = u exactly, with `yaw_accel` about body z."""
    b = r[:, 2].copy()
    w = _mv(r, rate_flu)
    b_dot = _cross(w, b)
    t, t_dot = _tilt_and_rate(r, rate_flu)
    c = _cross(w, b_dot)  # b'' = alpha x b + c
    rhs = b[2] * u + 2.0 * b_dot[2] * t_dot  # required b''_xy - t b''_z
    q = rhs - c[:2] + t * c[2]  # required m_xy - t m_z, m = alpha_perp x b
    m_z = -b[2] * (b[0] * q[0] + b[1] * q[1])
    m = np.array([q[0] + t[0] * m_z, q[1] + t[1] * m_z, m_z])
    alpha_world = _cross(b, m) + yaw_accel * b
    return _mtv(r, alpha_world)


@_jit
def attitude_from_tilt_kernel(tilt: np.ndarray, tilt_rate: np.ndarray, heading_enu_rad: float):
    """Attitude FLU->ENU with body z along (t_x, t_y, 1) and the given heading, and its body rates
    (FLU) for a tilt moving at `tilt_rate` with the heading held."""
    u = np.array([tilt[0], tilt[1], 1.0])
    u_dot = np.array([tilt_rate[0], tilt_rate[1], 0.0])
    nu = math.sqrt(u[0] ** 2 + u[1] ** 2 + 1.0)
    b3 = u / nu
    b3_dot = (u_dot - b3 * (b3[0] * u_dot[0] + b3[1] * u_dot[1])) / nu
    x_c = np.array([math.cos(heading_enu_rad), math.sin(heading_enu_rad), 0.0])
    v = _cross(b3, x_c)
    nv = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    b2 = v / nv
    v_dot = _cross(b3_dot, x_c)
    b2_dot = (v_dot - b2 * (b2[0] * v_dot[0] + b2[1] * v_dot[1] + b2[2] * v_dot[2])) / nv
    b1 = _cross(b2, b3)
    b1_dot = _cross(b2_dot, b3) + _cross(b2, b3_dot)
    r = np.empty((3, 3))
    r[:, 0] = b1
    r[:, 1] = b2
    r[:, 2] = b3
    w_world = _cross(b3, b3_dot) + (b1_dot[0] * b2[0] + b1_dot[1] * b2[1] + b1_dot[2] * b2[2]) * b3
    return r, _mtv(r, w_world)


def attitude_from_tilt(tilt, tilt_rate, heading_enu_rad: float):
    """Python entry to :func:`attitude_from_tilt_kernel`."""
    return attitude_from_tilt_kernel(np.asarray(tilt, dtype=float), np.asarray(tilt_rate, dtype=float), float(heading_enu_rad))


_GUARD = 1e3  # a bound on the field's tilt rate and acceleration that only keeps them finite


@_jit
def project_lean(t: np.ndarray, t_max: float) -> np.ndarray:
    """The tilt vector scaled back onto the lean limit |t| = t_max if beyond it."""
    return clip_norm(t, t_max)


@_jit
def allocate_lean(t: np.ndarray, t_max: float, along: np.ndarray) -> np.ndarray:
    """The tilt command brought within the lean limit, the forward part given up first.

    ``along`` is the direction the field asks the vehicle to fly (its desired velocity).  Where a
    command beyond the limit pushes forward along it (``t . n > 0``: speeding up, or holding the
    speed against a head wind) the part across the flow is kept, up to the limit, and the forward
    part gets what tilt is left: flying upwind along a wall at the lean limit, the vehicle gives
    up ground speed rather than the tilt that holds it off the wall.  (Scaled back radially, the
    cross-wind hold shrank with the forward push, and emulated PX4 vehicles in 3-5 m/s of wind
    drifted 0.1-0.4 m into walls.)  A command that brakes (``t . n <= 0``) is scaled back as a
    whole, as is any where the field asks for no speed.  Continuous, and the identity inside the
    limit."""
    if math.hypot(t[0], t[1]) <= t_max:
        return t
    speed = math.hypot(along[0], along[1])
    if speed < 1e-6:
        return clip_norm(t, t_max)
    n0, n1 = along[0] / speed, along[1] / speed
    fwd = t[0] * n0 + t[1] * n1
    if fwd <= 0.0:
        return clip_norm(t, t_max)
    cross = np.array([t[0] - fwd * n0, t[1] - fwd * n1])
    c = math.hypot(cross[0], cross[1])
    if c >= t_max:
        return clip_norm(cross, t_max)
    fwd_left = math.sqrt(t_max * t_max - c * c)
    return np.array([cross[0] + fwd_left * n0, cross[1] + fwd_left * n1])


@_jit
def _rate_scale(c: np.ndarray, w_flu: np.ndarray) -> float:
    """The largest factor <= 1 that brings body rates (FLU) within the vehicle's limits."""
    scale = 1.0
    for i in range(3):
        if abs(w_flu[i]) * scale > c[C_WMAX + i]:
            scale = c[C_WMAX + i] / abs(w_flu[i])
    return scale


@_jit
def _rotation_vector(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, in r0's body axes) of the rotation r0^T r1."""
    m = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            m[i, j] = r0[0, i] * r1[0, j] + r0[1, i] * r1[1, j] + r0[2, i] * r1[2, j]
    cos_a = min(1.0, max(-1.0, 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)))
    angle = math.acos(cos_a)
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    n = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    if n < 1e-300:
        return np.zeros(3)
    return axis * (angle / n)


@_jit
def _step_scale(c: np.ndarray, prev: np.ndarray, step: np.ndarray, dt: float) -> float:
    """The largest factor <= 1 (to 0.1 %) for which the attitude of tilt ``prev + factor * step``
    is reached from that of ``prev`` by a rotation within the body-rate limits times dt, axis by
    axis (the rotation is nearly linear in the factor: a few rescalings converge)."""
    zero = np.zeros(2)
    r0, _ = attitude_from_tilt_kernel(prev, zero, c[C_HEADING])
    scale = 1.0
    for _ in range(6):
        r1, _ = attitude_from_tilt_kernel(prev + scale * step, zero, c[C_HEADING])
        phi = _rotation_vector(r0, r1)
        f = 1.0
        for i in range(3):
            if abs(phi[i]) > c[C_WMAX + i] * dt:
                f = min(f, 0.999 * c[C_WMAX + i] * dt / abs(phi[i]))
        if f >= 1.0:
            break
        scale *= f
    return scale


@_jit
def reference_bounds(c: np.ndarray) -> tuple[float, float]:
    """Rate (rad/s) and acceleration (rad/s^2) bounds of the feasible tilt reference: a share of
    the vehicle's roll/pitch rate and angular-acceleration limits, within the mission's
    :class:`ReferenceLimits`."""
    rate = min(c[C_RATE_MAX], _REFERENCE_SHARE * min(c[C_WMAX], c[C_WMAX + 1]))
    acc = min(c[C_ACC_MAX], _REFERENCE_SHARE * min(c[C_AMAX], c[C_AMAX + 1]))
    return rate, acc


# The speed governor (see "Speed in a wind" in the module docstring).
_GOVERNOR_FLOOR = 0.6  # the least share of the field's speed it asks for
_GOVERNOR_DOWN_PER_S = 2.0  # how fast the target falls with the whole reserve used, toward the floor
_GOVERNOR_UP_PER_S = 0.25  # how fast it returns to the field's speed with the reserve untouched
_GOVERNOR_SMOOTH_RAD_S = 3.0  # the triple pole of the chain from the target to the share asked for


@_jit
def _governor_rate(c: np.ndarray, target: float, demand: np.ndarray, along: np.ndarray) -> float:
    """The time derivative of the governor's target share: falling while the actual tilt the law
    asks for reaches into the lean limit's reserve (the top ``c[C_RESERVE]`` of it) and pushes
    forward along the desired velocity ``along``, in proportion to how far into it; rising back to 1
    otherwise.  0 with no reserve (the law as published)."""
    reserve = c[C_RESERVE]
    if reserve <= 0.0:
        return 0.0
    q = math.hypot(demand[0], demand[1]) / c[C_TMAX]
    a = min(max((q - (1.0 - reserve)) / reserve, 0.0), 1.0)
    if a > 0.0 and demand[0] * along[0] + demand[1] * along[1] <= 0.0:
        a = 0.0  # braking, or across the flow only: slowing down asks for no less tilt
    return -_GOVERNOR_DOWN_PER_S * a * (target - _GOVERNOR_FLOOR) + _GOVERNOR_UP_PER_S * (1.0 - a) * (1.0 - target)


@_jit
def _governor_jerk(target: float, share: np.ndarray) -> float:
    """s''' of the smoothing chain from the target to the share asked for (critically damped,
    triple pole at ``_GOVERNOR_SMOOTH_RAD_S``): s, s' and s'' are the chain's state, so the share
    and its three derivatives are exact."""
    w = _GOVERNOR_SMOOTH_RAD_S
    return w**3 * (target - share[0]) - 3.0 * w * w * share[1] - 3.0 * w * share[2]


@_jit
def _observe(omega, law, vel, model_accel, dt):
    """One step of the disturbance observer (see :func:`control_step`).  Returns the new velocity,
    disturbance and disturbance-rate estimates."""
    e = vel - law[L_OBSV : L_OBSV + 3]
    d = law[L_DIST : L_DIST + 3]
    r = law[L_DRATE : L_DRATE + 3]
    xi = law[L_OBSV : L_OBSV + 3] + dt * (model_accel + d + 3.0 * omega * e)
    return xi, d + dt * (r + 3.0 * omega * omega * e), r + dt * omega**3 * e


@_jit
def _tick_kernel(c, field_args, law, pos, vel, r, rate_flu, dt):
    g = G_M_S2
    kv = c[C_KV]
    torque_out = c[C_OUTPUT] == 0.0
    t_meas, t_dot_meas = _tilt_and_rate(r, rate_flu)
    drag_meas, _ = _drag(c, vel[:2], g * t_meas)
    omega = c[C_OBS]
    if omega > 0.0:
        # the tilt the law believes the vehicle has: measured for the torque output, commanded for
        # the attitude output (so the estimate also covers an autopilot holding a steady offset)
        t_model = t_meas if torque_out else law[L_TCMD : L_TCMD + 2]
        model = np.array([g * t_model[0] + drag_meas[0], g * t_model[1] + drag_meas[1], law[L_AZ]])
        obs_vel, dist, dist_rate = _observe(omega, law, vel, model, dt)
    else:
        obs_vel = law[L_OBSV : L_OBSV + 3].copy()
        dist = law[L_DIST : L_DIST + 3].copy()
        dist_rate = law[L_DRATE : L_DRATE + 3].copy()
    offset = (dist[:2] + drag_meas) / g  # corrected tilt = actual tilt + offset
    # the measured motion: p'' = g t_c, p''' = g t_c', t_c the measured tilt corrected
    t_moving = t_meas + offset
    t_dot_moving = t_dot_meas + (dist_rate[:2] + _drag(c, vel[:2], g * t_moving)[1]) / g
    if torque_out:
        t_src = t_moving
        t_dot_src = t_dot_moving
    else:
        t_src = law[L_TREF : L_TREF + 2].copy()
        t_dot_src = law[L_TDREF : L_TDREF + 2].copy()

    # The field's derivatives along the vehicle's measured motion (PAPER.md, eqs. 38-39), in both
    # outputs.  Not along the reference model's: its tilt leads the vehicle's by the autopilot's
    # lag, and V''' = J p''' + ... then feeds the model's own tilt rate back into its tilt
    # acceleration with the gain Kv J, which beside an obstacle's wall exceeds what the chain's
    # feedback holds (k3 k4 / (k3 + k4) = 1 1/s): the model ran away exponentially.
    p_jet = ((pos[0], vel[0], 0.5 * g * t_moving[0], g * t_dot_moving[0] / 6.0),
             (pos[1], vel[1], 0.5 * g * t_moving[1], g * t_dot_moving[1] / 6.0))
    v_jet = _field_velocity(field_args, p_jet)
    derivs = np.empty((4, 2))
    for k in range(4):
        fact = 1.0 if k < 2 else (2.0 if k == 2 else 6.0)
        derivs[k, 0] = v_jet[0][k] * fact
        derivs[k, 1] = v_jet[1][k] * fact

    t_max = c[C_TMAX]
    # the desired velocity Kv s W, s the governor's speed share (1 without it), and its derivatives
    # exactly: (s W)^(k) by Leibniz, s''' from the governor's smoothing chain
    share = law[L_SPD : L_SPD + 3]
    share3 = _governor_jerk(law[L_GOV], share)
    scaled = np.empty((4, 2))
    for i in range(2):
        w0, w1, w2, w3 = derivs[0, i], derivs[1, i], derivs[2, i], derivs[3, i]
        scaled[0, i] = share[0] * w0
        scaled[1, i] = share[0] * w1 + share[1] * w0
        scaled[2, i] = share[0] * w2 + 2.0 * share[1] * w1 + share[2] * w0
        scaled[3, i] = share[0] * w3 + 3.0 * share[1] * w2 + 3.0 * share[2] * w1 + share3 * w0
    vel_des = kv * scaled[0]
    e_v = vel[:2] - vel_des
    offset_rate = (dist_rate[:2] + _drag(c, vel[:2], g * t_src)[1]) / g
    # The feasible reference: the tilt, tilt rate and tilt acceleration the field asks for (eqs.
    # 38-39), followed by a second-order tracker whose rate and acceleration are bounded by what
    # the vehicle can do and whose tilt stays inside the lean limit, so the three stay one
    # another's derivatives.  Where the field asks no more than that the tracker holds it
    # exactly; where it asks more (a stagnation point, a wall met head on, the path's centre),
    # what cannot be flown is left to the velocity error instead of to tilt rates that the
    # saturated feedback (at most b4 of tilt acceleration) would take seconds to undo.
    rate_f, acc_f = reference_bounds(c)
    t_d = clip_norm(kv * scaled[1] / g, t_max)
    t_d_dot = clip_norm(kv * scaled[2] / g, _GUARD)
    t_d_ddot = clip_norm(kv * scaled[3] / g, _GUARD)
    if np.isnan(law[L_TF]):  # the first tick: start on the field's, as far as the bounds allow
        tilt_des = t_d
        tilt_rate_des = clip_norm(t_d_dot, rate_f)
    else:
        tilt_des = law[L_TF : L_TF + 2].copy()
        tilt_rate_des = law[L_TFD : L_TFD + 2].copy()
    w_f = _REFERENCE_TRACK_PER_S
    t_ddot_des = t_d_ddot + w_f * w_f * (t_d - tilt_des) + 2.0 * w_f * (t_d_dot - tilt_rate_des)
    t_ddot_des = clip_norm(t_ddot_des, acc_f)
    t_ddot_des = limit_tilt_accel(tilt_des - offset, tilt_rate_des - offset_rate, t_ddot_des, t_max)
    # the rate bound as a bound on this tick's acceleration, so that the law gets it as well
    t_ddot_des = (clip_norm(tilt_rate_des + t_ddot_des * dt, rate_f) - tilt_rate_des) / dt
    e_t = t_src - tilt_des
    e_r = t_dot_src - tilt_rate_des
    bounds = recovery_bounds(c, e_v, e_t, e_r, math.hypot(vel_des[0], vel_des[1]))
    u, z, flags = nested_saturation(bounds, law[L_INT : L_INT + 2], e_v, e_t, e_r, t_ddot_des)
    u_law = u
    u = limit_tilt_accel(t_src - offset, t_dot_src - offset_rate, u, t_max)

    # altitude (8): thrust along body z giving z'' = -kp (z - zd) - kv z' (less the vertical estimate)
    e_z = pos[2] - c[C_ALT]
    az = -c[C_KPZ] * e_z - c[C_KVZ] * vel[2]
    b_z = max(r[2, 2], _B_Z_MIN)
    thrust_per_weight = (az - dist[2] + g) / (g * b_z)
    climb_rate = min(max(-c[C_KPZ] / c[C_KVZ] * e_z, -c[C_CLIMB]), c[C_CLIMB])

    new = np.empty(L_SIZE)
    # integral of the velocity error for four saturators, clamped so it cannot alone saturate s1
    integral = law[L_INT : L_INT + 2].copy()
    if c[C_SATS] == 4.0:
        bound = c[C_B1] / (c[C_K1] * c[C_K2] * c[C_K3] * c[C_K4] / g)
        for i in range(2):
            integral[i] = min(max(integral[i] + e_v[i] * dt, -bound), bound)
    # reference model (attitude output): exact integration of t_c'' = u over the tick; the
    # commanded actual tilt t_c - offset is kept inside the lean limit (the forward part given up first)
    t_ref_free = law[L_TREF : L_TREF + 2] + law[L_TDREF : L_TDREF + 2] * dt + 0.5 * u_law * dt * dt
    t_dot_ref_free = law[L_TDREF : L_TDREF + 2] + u_law * dt
    t_ref = law[L_TREF : L_TREF + 2] + law[L_TDREF : L_TDREF + 2] * dt + 0.5 * u * dt * dt
    t_dot_ref = law[L_TDREF : L_TDREF + 2] + u * dt
    demand = t_ref - offset  # the actual tilt the law asks for
    t_cmd = allocate_lean(demand, t_max, vel_des)
    # what the vehicle can follow: from one tick to the next the command turns no faster than the
    # vehicle's body-rate limits (the first command may jump from a measured tilt outside the
    # lean limit onto it), and the rate feed-forward is within them too
    prev = law[L_TCMD : L_TCMD + 2]
    if math.hypot(prev[0], prev[1]) <= t_max * (1.0 + 1e-12):
        step = t_cmd - prev
        t_cmd = project_lean(prev + step * _step_scale(c, prev, step, dt), t_max)
    t_ref = t_cmd + offset  # the model is what was sent
    r_cmd = math.hypot(t_cmd[0], t_cmd[1])
    if r_cmd >= t_max * (1.0 - 1e-12):  # on the lean limit: no rate outward
        n = t_cmd / r_cmd
        t_dot_ref = t_dot_ref - max(t_dot_ref[0] * n[0] + t_dot_ref[1] * n[1], 0.0) * n
    t_dot_cmd = t_dot_ref - (dist_rate[:2] + _drag(c, vel[:2], g * t_ref)[1]) / g
    _, w_cmd = attitude_from_tilt_kernel(t_cmd, t_dot_cmd, c[C_HEADING])
    scale = _rate_scale(c, w_cmd)
    t_dot_ref = t_dot_ref - (1.0 - scale) * t_dot_cmd
    t_dot_cmd = t_dot_cmd * scale
    tilt_f = tilt_des + tilt_rate_des * dt + 0.5 * t_ddot_des * dt * dt
    tilt_rate_f = tilt_rate_des + t_ddot_des * dt
    if not torque_out:
        # What the command's limits (lean limit, turn per tick, rate feed-forward) took from the
        # reference model is taken from the feasible reference too: the law's tilt errors then
        # come from the vehicle alone, and what the limits withhold shows as velocity error, which
        # the law's outer saturator handles, instead of as a tilt-rate error that its inner one
        # (at most b4 of tilt acceleration) would take seconds to remove.
        tilt_f = tilt_f + (t_ref - t_ref_free)
        tilt_rate_f = tilt_rate_f + (t_dot_ref - t_dot_ref_free)
    new[L_INT : L_INT + 2] = integral
    new[L_TREF : L_TREF + 2] = t_ref
    new[L_TDREF : L_TDREF + 2] = t_dot_ref
    new[L_OBSV : L_OBSV + 3] = obs_vel
    new[L_DIST : L_DIST + 3] = dist
    new[L_DRATE : L_DRATE + 3] = dist_rate
    new[L_AZ] = az - dist[2]  # what the thrust was sized to give in calm air: the observer's model
    new[L_TCMD : L_TCMD + 2] = t_cmd
    new[L_TF : L_TF + 2] = tilt_f
    new[L_TFD : L_TFD + 2] = tilt_rate_f
    if torque_out:
        demand = t_meas  # the body is the double integrator: its own tilt is what the law asks for
    gov = law[L_GOV]
    new[L_GOV] = gov + dt * _governor_rate(c, gov, demand, vel_des)
    new[L_SPD] = share[0] + dt * share[1]
    new[L_SPD + 1] = share[1] + dt * share[2]
    new[L_SPD + 2] = share[2] + dt * share3

    # yaw (7)
    heading = math.atan2(r[1, 0], r[0, 0])
    err = (heading - c[C_HEADING] + math.pi) % (2.0 * math.pi) - math.pi
    yaw_rate = _mv(r, rate_flu)[2]
    yaw_accel = -c[C_KPY] * err - c[C_KVY] * yaw_rate

    torque = np.zeros(3)
    thrust_n = np.nan
    if torque_out:
        # actual t'' = u - offset''; the drag's second derivative linearised: the drag-rate operator
        # applied to the jerk g t_c'
        drag_jerk = _drag(c, vel[:2], g * t_dot_src)[1]
        alpha = _body_accel_for_tilt_accel(r, rate_flu, u - drag_jerk / g, yaw_accel)
        for i in range(3):  # the vehicle's angular-acceleration limits
            alpha[i] = min(max(alpha[i], -c[C_AMAX + i]), c[C_AMAX + i])
        j = np.array([c[C_JX], c[C_JY], c[C_JZ]])
        torque = j * alpha + _cross(rate_flu, j * rate_flu)
        thrust_n = c[C_MASS] * g * thrust_per_weight
        r_sp = r.copy()
        w_sp = rate_flu.copy()
    else:
        r_sp, w_sp = attitude_from_tilt_kernel(t_cmd, t_dot_cmd, c[C_HEADING])
    quat = frames.quat_from_rotation_kernel(frames.swap_attitude_frames_kernel(r_sp))
    rate_frd = np.array([w_sp[0], -w_sp[1], -w_sp[2]])
    # the autopilot may divide by b_z itself (ArduCopter's angle boost): then send the thrust level
    thrust_norm = min(max(c[C_HOVER] * thrust_per_weight * (1.0 if c[C_BOOST] > 0.5 else b_z), 0.0), 1.0)
    # what holding the vehicle unaccelerated takes of the lean limit (ControlOutput.hold_share)
    scalars = np.array([thrust_n, thrust_norm, climb_rate, share[0], math.hypot(offset[0], offset[1]) / t_max])
    return new, scalars, torque, quat, rate_frd, derivs, kv * scaled, e_v, t_src, tilt_des, u, z, flags, dist


def recovery_scale(config: ControllerConfig) -> float:
    """The full common factor F (>= 1) on the saturation bounds b1..b4, far outside the published
    law's region: the smallest that lets the saturated velocity loop command
    ``recovery_tilt_share`` of the lean limit's tilt, ``F b2 / (k3 k4) >= share * tan(angle_max)``;
    1 with a share of 0 (the bounds as given)."""
    g = config.gains
    want = config.recovery_tilt_share * math.tan(config.angle_max_rad) * g.k3_per_s * g.k4_per_s
    return max(1.0, want / g.b2_rad_s2)


def pack_config(config: ControllerConfig) -> np.ndarray:
    """The configuration as the flat array the compiled tick reads (``C_*`` layout)."""
    if config.output not in OUTPUTS:
        raise ValueError(f"output must be one of {OUTPUTS}, got {config.output!r}")
    g, h, v = config.gains, config.hold, config.vehicle
    c = np.zeros(C_SIZE)
    c[C_K1], c[C_K2], c[C_K3], c[C_K4] = g.k1_per_s, g.k2_per_s, g.k3_per_s, g.k4_per_s
    c[C_B1], c[C_B2], c[C_B3], c[C_B4] = g.b1_rad_s2, g.b2_rad_s2, g.b3_rad_s2, g.b4_rad_s2
    c[C_REC] = recovery_scale(config)
    c[C_REC_V] = config.field.speed_m_s
    c[C_SATS] = g.saturators
    c[C_KPZ], c[C_KVZ], c[C_KPY], c[C_KVY], c[C_CLIMB] = (
        h.kp_z_per_s2, h.kv_z_per_s, h.kp_yaw_per_s2, h.kv_yaw_per_s, h.climb_rate_max_m_s)
    c[C_TMAX] = math.tan(config.angle_max_rad)
    c[C_RATE_MAX], c[C_ACC_MAX] = config.limits.tilt_rate_max_rad_s, config.limits.tilt_accel_max_rad_s2
    c[C_HOVER] = config.hover_thrust_norm
    c[C_OUTPUT] = OUTPUTS.index(config.output)
    c[C_MASS] = v.mass_kg
    c[C_JX], c[C_JY], c[C_JZ] = v.inertia_kg_m2
    c[C_DRAG], c[C_DRAG2] = v.drag_per_s, v.drag_quadratic_per_m
    c[C_AMAX : C_AMAX + 3] = v.angular_accel_max_rad_s2
    c[C_BOOST] = 1.0 if config.tilt_compensated_thrust else 0.0
    c[C_WMAX : C_WMAX + 3] = rate_limits_frd_rad_s(config.rate_max_frd_rad_s)
    c[C_OBS] = config.observer_bandwidth_rad_s
    c[C_ALT] = config.altitude_m
    c[C_HEADING] = config.heading_enu_rad
    c[C_KV] = config.field.speed_m_s
    c[C_RESERVE] = config.lean_reserve_share
    return c


def tilt_and_rate(state: VehicleState) -> tuple[np.ndarray, np.ndarray]:
    """Tilt vector t = b_xy / b_z of a state and its time derivative."""
    return _tilt_and_rate(np.asarray(state.r_enu_flu, dtype=float), np.asarray(state.rate_flu_rad_s, dtype=float))


def hold_tilt(state: VehicleState, config: ControllerConfig) -> np.ndarray:
    """The tilt vector (2,) that holds the vehicle unaccelerated at its velocity, as it flies
    steadily or holds station when it is handed over: its measured tilt less what the config's
    vehicle model's drag at that velocity takes, ``t + drag(v) / g``.  It points upwind."""
    t, _ = tilt_and_rate(state)
    packed = config._packed if hasattr(config, "_packed") else pack_config(config)
    drag, _ = _drag(packed, np.asarray(state.vel_enu_m_s, dtype=float)[:2], np.zeros(2))
    return t + drag / G_M_S2


def hold_share(state: VehicleState, config: ControllerConfig) -> float:
    """What holding the vehicle takes of the lean limit's tilt: ``|hold_tilt|`` over tan angle_max."""
    h = hold_tilt(state, config)
    return math.hypot(h[0], h[1]) / math.tan(config.angle_max_rad)


@_jit
def wind_hold_exceeded(hold_share_now: float, hold_share_max: float) -> bool:
    """The wind check's test, in ``companion fly`` (:func:`companion.app.phases.check_wind`) and in
    the offline flight's kernel alike: holding station takes ``hold_share_max`` of the lean limit's
    tilt or more."""
    return hold_share_now >= hold_share_max


WIND_MARGIN_FROM = 0.7  # the share of the lean limit holding station takes up to which there is no wind margin


def windward_margin_enu_m(state: VehicleState, config: ControllerConfig) -> tuple[float, float]:
    """The wind margin (:attr:`companion.core.field.VelocityField.windward_m`, ENU m, pointing
    upwind) for engaging in ``state``: of length ``wind_margin_m`` times how far the share of the
    lean limit's tilt that holding the vehicle takes (:func:`hold_tilt` over tan angle_max) lies
    between ``WIND_MARGIN_FROM`` and 1, clipped to [0, 1]."""
    h = hold_tilt(state, config)
    size = math.hypot(h[0], h[1])
    depth = min(1.0, max(0.0, (hold_share(state, config) - WIND_MARGIN_FROM) / (1.0 - WIND_MARGIN_FROM)))
    length = config.field.options.wind_margin_m * depth
    if length <= 0.0 or size <= 0.0:
        return (0.0, 0.0)
    return (float(length * h[0] / size), float(length * h[1] / size))


def with_windward(config: ControllerConfig, windward_m: tuple[float, float]) -> ControllerConfig:
    """``config`` with its field's wind margin ``windward_m`` (``config`` itself when unchanged)."""
    if tuple(config.field.windward_m) == tuple(windward_m):
        return config
    return replace(config, field=replace(config.field, windward_m=tuple(windward_m)))


def engaged_config(config: ControllerConfig, state: VehicleState) -> ControllerConfig:
    """The configuration a flight engages with in ``state``: ``config`` with the wind margin
    :func:`windward_margin_enu_m` measures there."""
    return with_windward(config, windward_margin_enu_m(state, config))


def control_step(
    config: ControllerConfig, law: LawState, state: VehicleState, dt_s: float, time_s: float | None = None
) -> tuple[ControlOutput, LawState]:
    """One control tick: field, its derivatives, the law, the chosen output.  Pure.

    ``dt_s`` is the time since the previous tick (it integrates the reference model, the
    observer and the four-saturator integral); ``time_s`` the sample's time on the field's clock
    (the autopilot's boot time, s), where moving obstacles are (None: at their t0).

    The chain is ``p'' = g t + a_d``, ``a_d`` = the modelled drag of :class:`VehicleModel` plus the
    disturbance observer's estimate ``d`` (both zero in the paper's model).  The law runs on the
    corrected tilt ``t_c = t + a_d / g``, for which ``p'' = g t_c`` exactly; the attitude command is
    the corrected tilt turned back into an actual one and the altitude law subtracts the vertical
    estimate.  The observer is third order per axis, ``xi' = model + d + 3w (v - xi)``,
    ``d' = r + 3w^2 (v - xi)``, ``r' = w^3 (v - xi)``, triple pole at ``-w``: it estimates ``d`` and its
    rate ``r`` from the measured velocity alone (unmodelled drag, steady wind, a wrong hover
    thrust, an autopilot that holds a steady attitude offset), and the rate lets it follow a
    disturbance that turns with the vehicle without lag."""
    packed = config._packed if hasattr(config, "_packed") else pack_config(config)
    args = config.field.kernel_args(time_s)
    new, scalars, torque, quat, rate_frd, derivs, desired, e_v, t_src, tilt_des, u, z, flags, dist = _tick_kernel(
        packed, args, law.packed(), np.asarray(state.pos_enu_m, dtype=float), np.asarray(state.vel_enu_m_s, dtype=float),
        np.ascontiguousarray(state.r_enu_flu, dtype=float), np.asarray(state.rate_flu_rad_s, dtype=float), float(dt_s),
    )
    out = ControlOutput(
        thrust_n=float(scalars[0]),
        torque_flu_n_m=torque,
        quat_ned_frd=quat,
        rate_frd_rad_s=rate_frd,
        thrust_norm=float(scalars[1]),
        climb_rate_m_s=float(scalars[2]),
        sample=FieldSample(derivs),
        vel_des_enu_m_s=desired[0],
        desired_derivs_enu=desired,
        speed_share=float(scalars[3]),
        hold_share=float(scalars[4]),
        vel_error_enu_m_s=e_v,
        tilt=t_src,
        tilt_des=tilt_des,
        tilt_accel_cmd=u,
        z=z,
        saturated=flags > 0.5,
        disturbance_enu_m_s2=dist,
    )
    return out, LawState.unpack(new)
