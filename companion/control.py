"""Nested-saturation tracking of the velocity field (Sec. 3), altitude and yaw hold.

Frames: ENU world, FLU body (see :mod:`companion.frames`).  g = 9.80665 m/s^2.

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
model's tilt is clipped to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from companion import frames
from companion.field import FieldSample, VelocityField

G_M_S2 = 9.80665
_TILT_BRAKE_PER_S = 10.0


@dataclass(frozen=True)
class SaturationGains:
    """Nested-saturation gains and bounds; defaults are the paper's Table 1.  ``k*`` in 1/s, bounds
    ``b*`` in rad/s^2 (each bounds a term of the tilt acceleration).  ``k1``/``b1`` are used only
    with four saturators (the paper gives no values; these keep b1 < b2/2 as Teel's construction
    asks and put the fourth pole at -k1)."""

    k1_per_s: float = 0.5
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
    """Guards on the feed-forward references (tilt rate t'_d and tilt acceleration t''_d, vector
    norms; the tilt t_d itself is bounded by the lean limit).

    They exist to keep every command finite, not to shape the flight: the error dynamics of the
    law are an exact triple integrator only while the references are used unclipped, and
    simulation shows that clipping them near the magnitudes a tight evasion needs (a few rad/s^2)
    destabilises the saturated loop.  So the bounds sit far above what any feasible flight asks
    (the paper's scenarios stay below 0.3 rad/s and 7 rad/s^2) and bind only where the field's
    derivatives grow without bound, at a stagnation point or the path's centre."""

    tilt_rate_max_rad_s: float = 10.0
    tilt_accel_max_rad_s2: float = 100.0


@dataclass(frozen=True)
class VehicleModel:
    """What the torque output needs of the vehicle: mass and principal inertia (FLU = FRD axes)."""

    mass_kg: float = 1.5
    inertia_kg_m2: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)


@dataclass(frozen=True)
class ControllerConfig:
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


@dataclass(frozen=True)
class VehicleState:
    """Measured state in the guidance frames: ENU position and velocity, attitude FLU->ENU, body
    rates FLU."""

    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    r_enu_flu: np.ndarray
    rate_flu_rad_s: np.ndarray


@dataclass(frozen=True)
class LawState:
    """The law's own state: integral of the velocity error (four saturators), reference-model tilt
    and tilt rate (attitude output)."""

    vel_error_integral_m: np.ndarray
    tilt_ref: np.ndarray
    tilt_rate_ref_per_s: np.ndarray

    @classmethod
    def engage(cls, state: VehicleState) -> "LawState":
        """Initial state at engagement: no accumulated error, reference model at the measured tilt."""
        t, t_dot = tilt_and_rate(state)
        return cls(np.zeros(2), t, t_dot)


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


_B_Z_MIN = 0.1  # cos(84 deg): below it (nearly on the side, or inverted) t is computed as if at 84 deg


def tilt_and_rate(state: VehicleState) -> tuple[np.ndarray, np.ndarray]:
    """Tilt vector t = b_xy / b_z and its time derivative from attitude and body rates."""
    b = state.r_enu_flu[:, 2]
    w_world = state.r_enu_flu @ state.rate_flu_rad_s
    b_dot = np.cross(w_world, b)
    b_z = max(float(b[2]), _B_Z_MIN)
    t = b[:2] / b_z
    return t, (b_dot[:2] - t * b_dot[2]) / b_z


def clip_norm(v: np.ndarray, bound: float) -> np.ndarray:
    """v scaled down to length `bound` if longer."""
    n = float(np.hypot(v[0], v[1]))
    return v if n <= bound else v * (bound / n)


def _sat(x: np.ndarray, bound: float) -> tuple[np.ndarray, np.ndarray]:
    return np.clip(x, -bound, bound), np.abs(x) > bound


def nested_saturation(
    gains: SaturationGains,
    e_x: np.ndarray,
    e_v: np.ndarray,
    e_t: np.ndarray,
    e_r: np.ndarray,
    t_ddot_des: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (22)-(23) (three saturators) or (19) (four), per axis on arrays of shape (2,).

    Returns the commanded tilt acceleration u (2,), the z values (4, 2) and the saturated flags
    (4, 2), rows for saturators 1..4."""
    k1, k2, k3, k4 = gains.k1_per_s, gains.k2_per_s, gains.k3_per_s, gains.k4_per_s
    g = G_M_S2
    z2 = (k3 * k4 / g) * e_v + (k3 + k4) * e_t + e_r
    z3 = k4 * e_t + e_r
    z4 = e_r
    if gains.saturators == 4:
        z1 = (k2 * k3 * k4 / g) * e_x + ((k2 * k3 + k2 * k4 + k3 * k4) / g) * e_v + (k2 + k3 + k4) * e_t + e_r
        s1, f1 = _sat(k1 * z1, gains.b1_rad_s2)
    else:
        z1 = np.zeros(2)
        s1, f1 = np.zeros(2), np.zeros(2, dtype=bool)
    s2, f2 = _sat(k2 * z2 + s1, gains.b2_rad_s2)
    s3, f3 = _sat(k3 * z3 + s2, gains.b3_rad_s2)
    s4, f4 = _sat(k4 * z4 + s3, gains.b4_rad_s2)
    return t_ddot_des - s4, np.array([z1, z2, z3, z4]), np.array([f1, f2, f3, f4])


def limit_tilt_accel(t: np.ndarray, t_dot: np.ndarray, u: np.ndarray, t_max: float) -> np.ndarray:
    """Limit the radial part of the tilt acceleration so |t| approaches t_max critically damped and
    does not pass it; the tangential part is kept."""
    r = float(np.hypot(t[0], t[1]))
    if r < 1e-9:
        return u
    n = t / r
    u_r = float(u @ n)
    rate_r = float(t_dot @ n)
    k = _TILT_BRAKE_PER_S
    cap = k * (k * (t_max - r) - rate_r)
    return u if u_r <= cap else u + (cap - u_r) * n


def _body_accel_for_tilt_accel(state: VehicleState, u: np.ndarray, yaw_accel: float) -> np.ndarray:
    """Body angular acceleration (FLU) giving t'' = u exactly, with `yaw_accel` about body z."""
    r = state.r_enu_flu
    b = r[:, 2]
    w = r @ state.rate_flu_rad_s
    b_dot = np.cross(w, b)
    t, t_dot = tilt_and_rate(state)
    c = np.cross(w, b_dot)  # b'' = alpha x b + c
    rhs = b[2] * u + 2.0 * b_dot[2] * t_dot  # required b''_xy - t b''_z
    q = rhs - c[:2] + t * c[2]  # required m_xy - t m_z, m = alpha_perp x b
    m_z = -b[2] * float(b[0] * q[0] + b[1] * q[1])
    m = np.array([q[0] + t[0] * m_z, q[1] + t[1] * m_z, m_z])
    alpha_world = np.cross(b, m) + yaw_accel * b
    return r.T @ alpha_world


def attitude_from_tilt(tilt: np.ndarray, tilt_rate: np.ndarray, heading_enu_rad: float):
    """Attitude FLU->ENU with body z along (t_x, t_y, 1) and the given heading, and its body rates
    (FLU) for a tilt moving at `tilt_rate` with the heading held."""
    u = np.array([tilt[0], tilt[1], 1.0])
    u_dot = np.array([tilt_rate[0], tilt_rate[1], 0.0])
    nu = np.linalg.norm(u)
    b3 = u / nu
    b3_dot = (u_dot - b3 * (b3 @ u_dot)) / nu
    x_c = np.array([np.cos(heading_enu_rad), np.sin(heading_enu_rad), 0.0])
    v = np.cross(b3, x_c)
    nv = np.linalg.norm(v)
    b2 = v / nv
    v_dot = np.cross(b3_dot, x_c)
    b2_dot = (v_dot - b2 * (b2 @ v_dot)) / nv
    b1 = np.cross(b2, b3)
    b1_dot = np.cross(b2_dot, b3) + np.cross(b2, b3_dot)
    r = np.column_stack([b1, b2, b3])
    w_world = np.cross(b3, b3_dot) + (b1_dot @ b2) * b3
    return r, r.T @ w_world


def _heading_enu(r_enu_flu: np.ndarray) -> float:
    return float(np.arctan2(r_enu_flu[1, 0], r_enu_flu[0, 0]))


def control_step(
    config: ControllerConfig, law: LawState, state: VehicleState, dt_s: float
) -> tuple[ControlOutput, LawState]:
    """One control tick: field, its derivatives, the law, the chosen output.  Pure."""
    g = G_M_S2
    kv = config.field.speed_m_s
    t_meas, t_dot_meas = tilt_and_rate(state)
    if config.output == "attitude":
        t_src, t_dot_src = law.tilt_ref, law.tilt_rate_ref_per_s
    else:
        t_src, t_dot_src = t_meas, t_dot_meas
    pos = state.pos_enu_m
    vel = state.vel_enu_m_s
    sample = config.field.evaluate(pos[:2], vel[:2], g * t_src, g * t_dot_src)
    d = sample.unit_derivs
    t_max = float(np.tan(config.angle_max_rad))
    lim = config.limits
    vel_des = kv * d[0]
    tilt_des = clip_norm(kv * d[1] / g, t_max)
    e_v = vel[:2] - vel_des
    e_t = t_src - tilt_des
    e_r = t_dot_src - clip_norm(kv * d[2] / g, lim.tilt_rate_max_rad_s)
    gains = config.gains
    t_ddot_des = clip_norm(kv * d[3] / g, lim.tilt_accel_max_rad_s2)
    u, z, saturated = nested_saturation(gains, law.vel_error_integral_m, e_v, e_t, e_r, t_ddot_des)
    u = limit_tilt_accel(t_src, t_dot_src, u, t_max)

    # altitude (8): thrust along body z that gives z'' = -kp (z - zd) - kv z'
    hold = config.hold
    e_z = pos[2] - config.altitude_m
    az = -hold.kp_z_per_s2 * e_z - hold.kv_z_per_s * vel[2]
    b_z = max(float(state.r_enu_flu[2, 2]), _B_Z_MIN)
    thrust_per_weight = (az + g) / (g * b_z)
    climb_rate = float(np.clip(-hold.kp_z_per_s2 / hold.kv_z_per_s * e_z, -hold.climb_rate_max_m_s, hold.climb_rate_max_m_s))

    # integral of the velocity error for four saturators, clamped so it cannot alone saturate s1
    integral = law.vel_error_integral_m
    if gains.saturators == 4:
        k = gains.k2_per_s * gains.k3_per_s * gains.k4_per_s / g
        bound = gains.b1_rad_s2 / (gains.k1_per_s * k)
        integral = np.clip(integral + e_v * dt_s, -bound, bound)

    # reference model (attitude output): exact integration of t'' = u over the tick
    t_ref = law.tilt_ref + law.tilt_rate_ref_per_s * dt_s + 0.5 * u * dt_s**2
    t_dot_ref = law.tilt_rate_ref_per_s + u * dt_s
    r_ref = float(np.hypot(t_ref[0], t_ref[1]))
    if r_ref > t_max:
        n = t_ref / r_ref
        t_ref = n * t_max
        t_dot_ref = t_dot_ref - max(float(t_dot_ref @ n), 0.0) * n
    new_law = replace(law, vel_error_integral_m=integral, tilt_ref=t_ref, tilt_rate_ref_per_s=t_dot_ref)

    heading_err = frames.wrap_pi(_heading_enu(state.r_enu_flu) - config.heading_enu_rad)
    yaw_rate = float((state.r_enu_flu @ state.rate_flu_rad_s)[2])
    yaw_accel = -hold.kp_yaw_per_s2 * heading_err - hold.kv_yaw_per_s * yaw_rate
    if config.output == "torque":
        veh = config.vehicle
        inertia = np.asarray(veh.inertia_kg_m2)
        alpha = _body_accel_for_tilt_accel(state, u, yaw_accel)
        w = state.rate_flu_rad_s
        torque = inertia * alpha + np.cross(w, inertia * w)
        thrust_n = veh.mass_kg * g * thrust_per_weight
        quat = frames.quat_from_rotation(frames.r_ned_frd_from_r_enu_flu(state.r_enu_flu))
        rate_frd = frames.frd_from_flu(state.rate_flu_rad_s)
    else:
        torque = np.zeros(3)
        thrust_n = float("nan")
        r_sp, w_sp = attitude_from_tilt(t_ref, t_dot_ref, config.heading_enu_rad)
        quat = frames.quat_from_rotation(frames.r_ned_frd_from_r_enu_flu(r_sp))
        rate_frd = frames.frd_from_flu(w_sp)
    thrust_norm = float(np.clip(config.hover_thrust_norm * thrust_per_weight, 0.0, 1.0))
    out = ControlOutput(
        thrust_n=float(thrust_n),
        torque_flu_n_m=torque,
        quat_ned_frd=quat,
        rate_frd_rad_s=rate_frd,
        thrust_norm=thrust_norm,
        climb_rate_m_s=climb_rate,
        sample=sample,
        vel_des_enu_m_s=vel_des,
        vel_error_enu_m_s=e_v,
        tilt=t_src,
        tilt_des=tilt_des,
        tilt_accel_cmd=u,
        z=z,
        saturated=saturated,
    )
    return out, new_law
