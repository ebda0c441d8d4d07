"""The quadrotor plant: a rigid body with four rotors, in NED / FRD (PAPER.md eqs. 1-6).

Model
-----
State: position ``pos_ned_m`` and velocity ``vel_ned_m_s`` of the centre of mass (NED, origin at
home, the ground is the plane z = 0), attitude ``quat_ned_frd`` (w, x, y, z, FRD -> NED, see
``companion.core.frames``), body rate ``rate_frd_rad_s`` and the four rotor speeds ``rotor_rad_s``
(ArduCopter QUAD X order: 1 front-right CCW, 2 back-left CCW, 3 front-left CW, 4 back-right CW;
CCW seen from above).

    m dv/dt   = R (0, 0, -T) + m g e_z + F_drag                        (eqs. 1-3, in NED)
    J dw/dt   = tau - w x (J w + h_r) - dh_r/dt + tau_drag              (eqs. 4-6, body frame)
    dq/dt     = q (x) (0, w) / 2

with T the total thrust along -z_FRD and tau the body torque.  The paper writes (4-6) in Euler
angles with a Coriolis matrix C(eta, eta_dot); ``w x J w`` is the same physics in body rates.
``h_r = -J_r sum_i s_i w_i e_z`` is the rotors' angular momentum (s_i = +1 for CCW), which gives
the gyroscopic term and the spin-up reaction torque.  Drag acts on the air-relative velocity
v - wind: rotor (blade) drag linear in air speed and rotor speed, as PX4's Gazebo motor model
does, plus a quadratic body drag per FRD axis (``sim.physics.params`` cites both).

Two commands:

* :class:`WrenchCommand` (thrust, body torque) goes straight into the body: the paper's fidelity,
  no rotor dynamics.  The reported rotor speeds are the four equal speeds giving that thrust.
* :class:`RotorCommand` (four commanded rotor speeds) is clipped to [rotor_min, rotor_max], goes
  through a first-order motor lag (time constant up when speeding up, down when slowing down,
  integrated exactly), then each rotor gives thrust kT w^2 along -z_FRD at its arm position and a
  reaction torque s_i kQ w^2 about z_FRD.

Ground: the plane z_ned = 0.  After a step that ends at or below it, the vehicle is put back on
it at rest (no bounce, friction stops any sliding), levelled keeping its heading, and
``on_ground`` is True; it lifts off by itself once the thrust's vertical part exceeds the weight.

``step`` is pure and fixed-step (classical RK4 on the rigid body, rotor lag exact, quaternion
renormalised); the arithmetic runs in numba-compiled kernels on flat float64 vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Union

import numba
import numpy as np

from companion.core.frames import rotation_from_quat_kernel
from sim.physics.params import QuadParams

# --- packed layouts ---------------------------------------------------------------------------
# Parameters (QuadParams.packed)
P_MASS, P_G = 0, 1
P_J = 2  # 3: Jxx, Jyy, Jzz
P_KT, P_KQ = 5, 6
P_WMIN, P_WMAX = 7, 8
P_TAU_UP, P_TAU_DN = 9, 10
P_JR, P_CRD = 11, 12
P_CQ = 13  # 3: quadratic drag per FRD axis
P_RPOS = 16  # 12: rotor positions, 4 x (x, y, z) row-major
P_SPIN = 28  # 4
P_AINV = 32  # 16: 4x4 inverse allocation, per-rotor thrust = AINV @ (T, tau_x, tau_y, tau_z)
P_A = 48  # 16: 4x4 allocation, (T, tau) = A @ per-rotor thrust
P_SIZE = 64

# State (PlantState.packed)
S_POS, S_VEL, S_Q, S_W, S_ROT, S_GROUND = 0, 3, 6, 10, 13, 17
S_SIZE = 18

# Command modes of the step kernel
MODE_WRENCH, MODE_ROTOR = 0, 1

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


def allocation_matrix(params: QuadParams) -> np.ndarray:
    """4x4 matrix A with (T, tau_x, tau_y, tau_z) = A @ f, f the four rotor thrusts (N).

    Rows: total thrust (N, along -z_FRD); roll torque -sum y_i f_i; pitch torque sum x_i f_i;
    yaw torque sum s_i (kQ/kT) f_i (N m, FRD).  Positive roll is right wing down, positive pitch
    nose up, positive yaw nose right.
    """
    pos = np.asarray(params.rotor_pos_frd_m, dtype=float)
    spin = np.asarray(params.rotor_spin_dir, dtype=float)
    return np.vstack([np.ones(4), -pos[:, 1], pos[:, 0], spin * params.moment_constant_m])


def pack_params(params: QuadParams) -> np.ndarray:
    """QuadParams as the read-only flat vector the kernels read (layout ``P_*`` above)."""
    a = allocation_matrix(params)
    p = np.zeros(P_SIZE)
    p[P_MASS] = params.mass_kg
    p[P_G] = params.gravity_m_s2
    p[P_J : P_J + 3] = params.inertia_frd_kg_m2
    p[P_KT] = params.motor_constant_n_s2
    p[P_KQ] = params.moment_coefficient_n_m_s2
    p[P_WMIN] = params.rotor_min_rad_s
    p[P_WMAX] = params.rotor_max_rad_s
    p[P_TAU_UP] = params.motor_time_constant_up_s
    p[P_TAU_DN] = params.motor_time_constant_down_s
    p[P_JR] = params.rotor_inertia_kg_m2
    p[P_CRD] = params.rotor_drag_coefficient_n_s2_m
    p[P_CQ : P_CQ + 3] = params.drag_quadratic_frd_n_s2_m2
    p[P_RPOS : P_RPOS + 12] = np.asarray(params.rotor_pos_frd_m, dtype=float).ravel()
    p[P_SPIN : P_SPIN + 4] = params.rotor_spin_dir
    p[P_AINV : P_AINV + 16] = np.linalg.inv(a).ravel()
    p[P_A : P_A + 16] = a.ravel()
    p.flags.writeable = False
    return p


# --- compiled quaternion algebra (w, x, y, z), shared by the sim kernels ----------------------


@numba.njit(cache=True)
def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a (x) b."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@numba.njit(cache=True)
def _quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@numba.njit(cache=True)
def _quat_normalised(q: np.ndarray) -> np.ndarray:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


@numba.njit(cache=True)
def _quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector v (axis * angle, radians)."""
    ang = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    out = np.empty(4)
    if ang < 1e-12:
        out[0] = 1.0
        out[1] = 0.5 * v[0]
        out[2] = 0.5 * v[1]
        out[3] = 0.5 * v[2]
        return _quat_normalised(out)
    s = math.sin(0.5 * ang) / ang
    out[0] = math.cos(0.5 * ang)
    out[1] = v[0] * s
    out[2] = v[1] * s
    out[3] = v[2] * s
    return out


@numba.njit(cache=True)
def _quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    if w < 0.0:  # same rotation, shortest way
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    out = np.empty(3)
    if s < 1e-12:
        out[0] = 2.0 * x
        out[1] = 2.0 * y
        out[2] = 2.0 * z
        return out
    k = 2.0 * math.atan2(s, w) / s
    out[0] = x * k
    out[1] = y * k
    out[2] = z * k
    return out


# The same products as scalars (tuples in, tuples out, nothing allocated), for the kernels of the
# fast loop; the arithmetic is that of the array versions above, in the same order.


@numba.njit(cache=True)
def _qmul_s(a0: float, a1: float, a2: float, a3: float, b0: float, b1: float, b2: float, b3: float) -> tuple:
    """:func:`_quat_mul` on scalars."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@numba.njit(cache=True)
def _qnormalised_s(q0: float, q1: float, q2: float, q3: float) -> tuple:
    """:func:`_quat_normalised` on scalars."""
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 / n, q1 / n, q2 / n, q3 / n


@numba.njit(cache=True)
def _qfrom_rotvec_s(v0: float, v1: float, v2: float) -> tuple:
    """:func:`_quat_from_rotvec` on scalars."""
    ang = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if ang < 1e-12:
        return _qnormalised_s(1.0, 0.5 * v0, 0.5 * v1, 0.5 * v2)
    s = math.sin(0.5 * ang) / ang
    return math.cos(0.5 * ang), v0 * s, v1 * s, v2 * s


@numba.njit(cache=True)
def _qto_rotvec_s(w: float, x: float, y: float, z: float) -> tuple:
    """:func:`_quat_to_rotvec` on scalars."""
    if w < 0.0:  # same rotation, shortest way
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(s, w) / s
    return x * k, y * k, z * k


@numba.njit(cache=True)
def _quat_split_tilt_heading(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q = q_tilt (x) q_heading: q_tilt is the shortest rotation taking the NED z axis onto the
    body z axis (a rotation about a horizontal axis), q_heading a rotation about z.  This is the
    thrust-vector / heading split ArduCopter's attitude_from_thrust_vector builds attitudes from."""
    r = rotation_from_quat_kernel(q)
    bz0, bz1, bz2 = r[0, 2], r[1, 2], r[2, 2]  # body z axis in NED
    # axis = e_z x b_z = (-bz1, bz0, 0), angle = acos(bz2)
    ang = math.acos(min(1.0, max(-1.0, bz2)))
    ax0, ax1 = -bz1, bz0
    n = math.sqrt(ax0 * ax0 + ax1 * ax1)
    q_tilt = np.empty(4)
    if n < 1e-12:
        if bz2 > 0.0:
            q_tilt[0], q_tilt[1], q_tilt[2], q_tilt[3] = 1.0, 0.0, 0.0, 0.0
        else:  # upside down: any horizontal axis; take body x
            q_tilt[0], q_tilt[1], q_tilt[2], q_tilt[3] = 0.0, r[0, 0], r[1, 0], 0.0
            q_tilt = _quat_normalised(q_tilt)
    else:
        s = math.sin(0.5 * ang) / n
        q_tilt[0], q_tilt[1], q_tilt[2], q_tilt[3] = math.cos(0.5 * ang), ax0 * s, ax1 * s, 0.0
    q_head = _quat_mul(_quat_conj(q_tilt), q)
    q_head[1] = 0.0  # numerically a pure z rotation already
    q_head[2] = 0.0
    return q_tilt, _quat_normalised(q_head)


# --- compiled dynamics -----------------------------------------------------------------------
# The step works in place on preallocated buffers (no array is allocated per step): the RK4
# stages in a (6, 13) scratch (``_SX_*`` rows), the rotor speeds and rates of the three stage
# times in a (6, 4) one (``_SR_*`` rows).  The arithmetic, and its order, is that of the
# array expressions it replaces, so the results are bit for bit the same.
_SX_X, _SX_T, _SX_K1, _SX_K2, _SX_K3, _SX_K4 = 0, 1, 2, 3, 4, 5
_SR_WA, _SR_DA, _SR_WB, _SR_DB, _SR_WC, _SR_DC = 0, 1, 2, 3, 4, 5


@numba.njit(cache=True)
def _rot9(q0: float, q1: float, q2: float, q3: float) -> tuple:
    """:func:`companion.core.frames.rotation_from_quat_kernel` as nine scalars (row-major)."""
    n = math.sqrt(q0**2 + q1**2 + q2**2 + q3**2)
    w, x, y, z = q0 / n, q1 / n, q2 / n, q3 / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@numba.njit(cache=True)
def _deriv_into(
    p: np.ndarray, x: np.ndarray, mode: int, cmd: np.ndarray, w: np.ndarray, wdot: np.ndarray, wind: np.ndarray,
    dx: np.ndarray,
) -> None:
    """Time derivative of the rigid-body part x = (pos, vel, quat, rate) (13,), written to dx."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rot9(x[6], x[7], x[8], x[9])
    om0, om1, om2 = x[10], x[11], x[12]
    kt = p[P_KT]
    crd = p[P_CRD]

    # thrust, torque and the rotor sums the drag and gyroscopic terms need
    thrust = 0.0
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    hr = 0.0  # rotor angular momentum along z_FRD
    hr_dot = 0.0
    sum_w = 0.0
    wr0 = 0.0  # sum |w_i| r_i
    wr1 = 0.0
    wr2 = 0.0
    if mode == MODE_ROTOR:
        for i in range(4):
            f = kt * w[i] * w[i]
            thrust += f
            t0 += p[P_A + 4 + i] * f
            t1 += p[P_A + 8 + i] * f
            t2 += p[P_A + 12 + i] * f
            hr -= p[P_JR] * p[P_SPIN + i] * w[i]
            hr_dot -= p[P_JR] * p[P_SPIN + i] * wdot[i]
            aw = abs(w[i])
            sum_w += aw
            wr0 += aw * p[P_RPOS + 3 * i]
            wr1 += aw * p[P_RPOS + 3 * i + 1]
            wr2 += aw * p[P_RPOS + 3 * i + 2]
    else:
        thrust = cmd[0]
        t0, t1, t2 = cmd[1], cmd[2], cmd[3]
        weq = math.sqrt(max(thrust, 0.0) / (4.0 * kt))
        sum_w = 4.0 * weq
        for i in range(4):
            wr0 += weq * p[P_RPOS + 3 * i]
            wr1 += weq * p[P_RPOS + 3 * i + 1]
            wr2 += weq * p[P_RPOS + 3 * i + 2]

    # air-relative velocity in the body frame
    va0 = x[3] - wind[0]
    va1 = x[4] - wind[1]
    va2 = x[5] - wind[2]
    vb0 = r00 * va0 + r10 * va1 + r20 * va2
    vb1 = r01 * va0 + r11 * va1 + r21 * va2
    vb2 = r02 * va0 + r12 * va1 + r22 * va2

    # rotor drag on the in-rotor-plane air speed (each rotor: -|w_i| c v_perp at r_i)
    fd0 = -crd * sum_w * vb0
    fd1 = -crd * sum_w * vb1
    d0 = -crd * vb0  # per unit |w|
    d1 = -crd * vb1
    # torque sum_i r_i x F_i = (sum |w_i| r_i) x (d0, d1, 0)
    t0 += -wr2 * d1
    t1 += wr2 * d0
    t2 += wr0 * d1 - wr1 * d0
    # quadratic body drag
    fb0 = fd0 - p[P_CQ] * abs(vb0) * vb0
    fb1 = fd1 - p[P_CQ + 1] * abs(vb1) * vb1
    fb2 = -thrust - p[P_CQ + 2] * abs(vb2) * vb2

    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    inv_m = 1.0 / p[P_MASS]
    dx[3] = (r00 * fb0 + r01 * fb1 + r02 * fb2) * inv_m
    dx[4] = (r10 * fb0 + r11 * fb1 + r12 * fb2) * inv_m
    dx[5] = (r20 * fb0 + r21 * fb1 + r22 * fb2) * inv_m + p[P_G]

    # quaternion kinematics: dq = q (x) (0, w) / 2
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    dx[6] = 0.5 * (-qx * om0 - qy * om1 - qz * om2)
    dx[7] = 0.5 * (qw * om0 + qy * om2 - qz * om1)
    dx[8] = 0.5 * (qw * om1 - qx * om2 + qz * om0)
    dx[9] = 0.5 * (qw * om2 + qx * om1 - qy * om0)

    # Euler's equations with the rotors' angular momentum (0, 0, hr)
    jx, jy, jz = p[P_J], p[P_J + 1], p[P_J + 2]
    h0 = jx * om0
    h1 = jy * om1
    h2 = jz * om2 + hr
    dx[10] = (t0 - (om1 * h2 - om2 * h1)) / jx
    dx[11] = (t1 - (om2 * h0 - om0 * h2)) / jy
    dx[12] = (t2 - (om0 * h1 - om1 * h0) - hr_dot) / jz


@numba.njit(cache=True)
def _deriv(
    p: np.ndarray, x: np.ndarray, mode: int, cmd: np.ndarray, w: np.ndarray, wdot: np.ndarray, wind: np.ndarray
) -> np.ndarray:
    """Time derivative of the rigid-body part x = (pos, vel, quat, rate) (13,)."""
    dx = np.empty(13)
    _deriv_into(p, x, mode, cmd, w, wdot, wind, dx)
    return dx


@numba.njit(cache=True)
def _step_scratch() -> tuple[np.ndarray, np.ndarray]:
    """The buffers :func:`_step_inplace` works in."""
    return np.empty((6, 13)), np.empty((6, 4))


@numba.njit(cache=True)
def _step_inplace(p: np.ndarray, y: np.ndarray, cmd_in: np.ndarray, mode: int, dt: float, wind: np.ndarray,
                  sx: np.ndarray, sr: np.ndarray) -> None:
    """One fixed step of length dt of the packed state y (``S_*``), in place; ``sx``, ``sr``:
    :func:`_step_scratch`'s buffers."""
    x = sx[_SX_X]
    for i in range(13):
        x[i] = y[i]
    ground_before = y[S_GROUND]
    pos0, pos1 = y[S_POS], y[S_POS + 1]
    w_a, wd_a, w_b, wd_b, w_c, wd_c = sr[_SR_WA], sr[_SR_DA], sr[_SR_WB], sr[_SR_DB], sr[_SR_WC], sr[_SR_DC]
    if mode == MODE_ROTOR:
        # (the commanded speeds, clipped, in w_c until the lag toward them is computed)
        w0 = sx[_SX_T]
        for i in range(4):
            w0[i] = y[S_ROT + i]
            w_c[i] = min(max(cmd_in[i], p[P_WMIN]), p[P_WMAX])
        # the lag's decay factors at the stage times, per time constant (exp(-0 / tau) is 1)
        tau_up, tau_dn = p[P_TAU_UP], p[P_TAU_DN]
        e_b_up, e_c_up = math.exp(-(0.5 * dt) / tau_up), math.exp(-dt / tau_up)
        e_b_dn, e_c_dn = math.exp(-(0.5 * dt) / tau_dn), math.exp(-dt / tau_dn)
        for i in range(4):
            wc = w_c[i]
            up = wc >= w0[i]
            tau = tau_up if up else tau_dn
            w_a[i] = wc + (w0[i] - wc) * 1.0
            wd_a[i] = (wc - w_a[i]) / tau
            w_b[i] = wc + (w0[i] - wc) * (e_b_up if up else e_b_dn)
            wd_b[i] = (wc - w_b[i]) / tau
            w_c[i] = wc + (w0[i] - wc) * (e_c_up if up else e_c_dn)
            wd_c[i] = (wc - w_c[i]) / tau

    xt = sx[_SX_T]
    k1, k2, k3, k4 = sx[_SX_K1], sx[_SX_K2], sx[_SX_K3], sx[_SX_K4]
    h = 0.5 * dt
    _deriv_into(p, x, mode, cmd_in, w_a, wd_a, wind, k1)
    for i in range(13):
        xt[i] = x[i] + h * k1[i]
    _deriv_into(p, xt, mode, cmd_in, w_b, wd_b, wind, k2)
    for i in range(13):
        xt[i] = x[i] + h * k2[i]
    _deriv_into(p, xt, mode, cmd_in, w_b, wd_b, wind, k3)
    for i in range(13):
        xt[i] = x[i] + dt * k3[i]
    _deriv_into(p, xt, mode, cmd_in, w_c, wd_c, wind, k4)
    h6 = dt / 6.0
    for i in range(13):
        y[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

    q0, q1, q2, q3 = y[S_Q], y[S_Q + 1], y[S_Q + 2], y[S_Q + 3]
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
    if q0 < 0.0:
        q0, q1, q2, q3 = -q0, -q1, -q2, -q3
    y[S_Q], y[S_Q + 1], y[S_Q + 2], y[S_Q + 3] = q0, q1, q2, q3
    if mode == MODE_ROTOR:
        for i in range(4):
            y[S_ROT + i] = w_c[i]
    else:
        weq = math.sqrt(max(cmd_in[0], 0.0) / (4.0 * p[P_KT]))
        for i in range(4):
            y[S_ROT + i] = weq

    if y[S_POS + 2] >= 0.0:
        # on (or pushed into) the ground: rest on it, no sliding, level with the same heading
        y[S_POS + 2] = 0.0
        if ground_before > 0.5:  # already resting: static friction holds it in place
            y[S_POS] = pos0
            y[S_POS + 1] = pos1
        for i in range(3):
            y[S_VEL + i] = 0.0
            y[S_W + i] = 0.0
        _, q_head = _quat_split_tilt_heading(y[S_Q : S_Q + 4].copy())
        if q_head[0] < 0.0:
            q_head = -q_head
        y[S_Q : S_Q + 4] = q_head
        y[S_GROUND] = 1.0
    else:
        y[S_GROUND] = 0.0


@numba.njit(cache=True)
def _step_kernel(p: np.ndarray, y: np.ndarray, cmd_in: np.ndarray, mode: int, dt: float, wind: np.ndarray) -> np.ndarray:
    """One fixed step of length dt; y is the packed state (``S_*``), returns the next one."""
    out = y.copy()
    sx, sr = _step_scratch()
    _step_inplace(p, out, cmd_in, mode, dt, wind, sx, sr)
    return out


@numba.njit(cache=True)
def _accel_kernel(p: np.ndarray, y: np.ndarray, cmd_in: np.ndarray, mode: int, wind: np.ndarray) -> np.ndarray:
    """(linear acceleration NED (3), angular acceleration FRD (3)) at the state y."""
    w = y[S_ROT : S_ROT + 4].copy()
    wd = np.zeros(4)
    if mode == MODE_ROTOR:
        for i in range(4):
            wc = min(max(cmd_in[i], p[P_WMIN]), p[P_WMAX])
            tau = p[P_TAU_UP] if wc >= w[i] else p[P_TAU_DN]
            wd[i] = (wc - w[i]) / tau
    dx = _deriv(p, y[0:13].copy(), mode, cmd_in, w, wd, wind)
    out = np.empty(6)
    out[0:3] = dx[3:6]
    out[3:6] = dx[10:13]
    if y[S_GROUND] > 0.5 and dx[5] >= 0.0:  # the ground carries the rest
        out[:] = 0.0
    return out


@numba.njit(cache=True)
def _range4(a: float, b: float, c: float, d: float) -> tuple:
    """(least, greatest) of four; both the first NaN if any is one: what ndarray.min and
    ndarray.max give in a kernel."""
    lo = hi = a
    if math.isnan(a):
        return a, a
    for v in (b, c, d):
        if math.isnan(v):
            return v, v
        if v < lo:
            lo = v
        if v > hi:
            hi = v
    return lo, hi


@numba.njit(cache=True)
def _mix_s(p: np.ndarray, thrust_n: float, t0: float, t1: float, t2: float) -> tuple:
    """:func:`mix_kernel` on scalars: (roll/pitch scale, yaw scale, achieved thrust N, the four
    rotor speeds)."""
    kt = p[P_KT]
    fmin = kt * p[P_WMIN] * p[P_WMIN]
    fmax = kt * p[P_WMAX] * p[P_WMAX]
    rp0 = p[P_AINV + 1] * t0 + p[P_AINV + 2] * t1
    rp1 = p[P_AINV + 5] * t0 + p[P_AINV + 6] * t1
    rp2 = p[P_AINV + 9] * t0 + p[P_AINV + 10] * t1
    rp3 = p[P_AINV + 13] * t0 + p[P_AINV + 14] * t1
    yw0 = p[P_AINV + 3] * t2
    yw1 = p[P_AINV + 7] * t2
    yw2 = p[P_AINV + 11] * t2
    yw3 = p[P_AINV + 15] * t2
    span = fmax - fmin
    lo, hi = _range4(rp0, rp1, rp2, rp3)
    s_rp = 1.0
    if hi - lo > span:
        s_rp = span / (hi - lo)
        rp0 *= s_rp
        rp1 *= s_rp
        rp2 *= s_rp
        rp3 *= s_rp
        lo *= s_rp
        hi *= s_rp
    c = min(max(0.25 * thrust_n, fmin - lo), fmax - hi)
    k = 1.0
    for rp, yw in ((rp0, yw0), (rp1, yw1), (rp2, yw2), (rp3, yw3)):
        g = c + rp
        if yw > 1e-15:
            k = min(k, (fmax - g) / yw)
        elif yw < -1e-15:
            k = min(k, (fmin - g) / yw)
    k = max(k, 0.0)
    w0 = math.sqrt(min(max(c + rp0 + k * yw0, fmin), fmax) / kt)
    w1 = math.sqrt(min(max(c + rp1 + k * yw1, fmin), fmax) / kt)
    w2 = math.sqrt(min(max(c + rp2 + k * yw2, fmin), fmax) / kt)
    w3 = math.sqrt(min(max(c + rp3 + k * yw3, fmin), fmax) / kt)
    return s_rp, k, 4.0 * c, w0, w1, w2, w3


@numba.njit(cache=True)
def mix_kernel(p: np.ndarray, thrust_n: float, t0: float, t1: float, t2: float, w_out: np.ndarray) -> np.ndarray:
    """Rotor speeds (written to w_out) for a wrench, with ArduCopter-like priorities.

    Works on per-rotor thrusts f_i in [kT w_min^2, kT w_max^2].  Roll/pitch first: if their
    spread does not fit the range they are scaled down together (direction kept).  Thrust next:
    the collective is the requested one, moved only as far as needed to fit roll/pitch.  Yaw last:
    scaled down to whatever room is left.  Returns (roll/pitch scale, yaw scale, achieved thrust N),
    each scale in [0, 1] (1 = fully achieved).
    """
    s_rp, k, thrust, w0, w1, w2, w3 = _mix_s(p, thrust_n, t0, t1, t2)
    w_out[0], w_out[1], w_out[2], w_out[3] = w0, w1, w2, w3
    res = np.empty(3)
    res[0] = s_rp
    res[1] = k
    res[2] = thrust
    return res


@numba.njit(cache=True)
def _wrench_kernel(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    for i in range(4):
        f = p[P_KT] * w[i] * w[i]
        for j in range(4):
            out[j] += p[P_A + 4 * j + i] * f
    return out


# --- public API ------------------------------------------------------------------------------


def _vec(value: object, n: int, name: str) -> np.ndarray:
    a = np.array(value, dtype=np.float64)  # a copy: the state owns its arrays
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class PlantState:
    """State of the plant.  Arrays are read-only float64.

    pos_ned_m       (3,) centre of mass, NED metres from home (z down; the ground is z = 0)
    vel_ned_m_s     (3,) NED velocity, m/s
    quat_ned_frd    (4,) attitude (w, x, y, z), rotates FRD body vectors into NED; unit norm
    rate_frd_rad_s  (3,) body angular rate (roll, pitch, yaw rate), rad/s, FRD
    rotor_rad_s     (4,) rotor speeds, rad/s, ArduCopter order (1 FR CCW, 2 BL CCW, 3 FL CW, 4 BR CW)
    on_ground       True while resting on the ground (set by :func:`step`)
    """

    pos_ned_m: np.ndarray = (0.0, 0.0, 0.0)  # type: ignore[assignment]
    vel_ned_m_s: np.ndarray = (0.0, 0.0, 0.0)  # type: ignore[assignment]
    quat_ned_frd: np.ndarray = (1.0, 0.0, 0.0, 0.0)  # type: ignore[assignment]
    rate_frd_rad_s: np.ndarray = (0.0, 0.0, 0.0)  # type: ignore[assignment]
    rotor_rad_s: np.ndarray = (0.0, 0.0, 0.0, 0.0)  # type: ignore[assignment]
    on_ground: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", _vec(self.pos_ned_m, 3, "PlantState.pos_ned_m"))
        object.__setattr__(self, "vel_ned_m_s", _vec(self.vel_ned_m_s, 3, "PlantState.vel_ned_m_s"))
        q = np.array(self.quat_ned_frd, dtype=np.float64)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
            raise ValueError(f"PlantState.quat_ned_frd must be a non-zero finite (4,) quaternion, got {q}")
        object.__setattr__(self, "quat_ned_frd", _vec(q / np.linalg.norm(q), 4, "PlantState.quat_ned_frd"))
        object.__setattr__(self, "rate_frd_rad_s", _vec(self.rate_frd_rad_s, 3, "PlantState.rate_frd_rad_s"))
        object.__setattr__(self, "rotor_rad_s", _vec(self.rotor_rad_s, 4, "PlantState.rotor_rad_s"))
        object.__setattr__(self, "on_ground", bool(self.on_ground))

    @classmethod
    def at_rest(cls, pos_ned_m: object = (0.0, 0.0, 0.0), quat_ned_frd: object = (1.0, 0.0, 0.0, 0.0)) -> "PlantState":
        """Motionless, rotors stopped; on the ground when pos z >= 0."""
        pos = np.asarray(pos_ned_m, dtype=float)
        return cls(pos_ned_m=pos, quat_ned_frd=quat_ned_frd, on_ground=bool(pos[2] >= 0.0))

    @classmethod
    def hovering(
        cls, params: QuadParams, pos_ned_m: object, quat_ned_frd: object = (1.0, 0.0, 0.0, 0.0)
    ) -> "PlantState":
        """Airborne and motionless with every rotor at hover speed (pos z must be < 0)."""
        pos = np.asarray(pos_ned_m, dtype=float)
        if pos[2] >= 0.0:
            raise ValueError(f"PlantState.hovering needs pos_ned_m z < 0 (above the ground), got {pos}")
        return cls(pos_ned_m=pos, quat_ned_frd=quat_ned_frd, rotor_rad_s=np.full(4, params.hover_rotor_rad_s))

    @cached_property
    def packed(self) -> np.ndarray:
        """Flat (18,) float64 vector: pos, vel, quat, rate, rotors, on_ground (layout ``S_*``)."""
        y = np.empty(S_SIZE)
        y[S_POS : S_POS + 3] = self.pos_ned_m
        y[S_VEL : S_VEL + 3] = self.vel_ned_m_s
        y[S_Q : S_Q + 4] = self.quat_ned_frd
        y[S_W : S_W + 3] = self.rate_frd_rad_s
        y[S_ROT : S_ROT + 4] = self.rotor_rad_s
        y[S_GROUND] = 1.0 if self.on_ground else 0.0
        y.flags.writeable = False
        return y

    @classmethod
    def from_packed(cls, y: np.ndarray) -> "PlantState":
        """Inverse of :attr:`packed`; takes ownership of ``y`` (it is made read-only)."""
        y.flags.writeable = False
        s = object.__new__(cls)
        set_ = object.__setattr__
        set_(s, "pos_ned_m", y[S_POS : S_POS + 3])
        set_(s, "vel_ned_m_s", y[S_VEL : S_VEL + 3])
        set_(s, "quat_ned_frd", y[S_Q : S_Q + 4])
        set_(s, "rate_frd_rad_s", y[S_W : S_W + 3])
        set_(s, "rotor_rad_s", y[S_ROT : S_ROT + 4])
        set_(s, "on_ground", bool(y[S_GROUND] > 0.5))
        s.__dict__["packed"] = y
        return s

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PlantState):
            return NotImplemented
        return bool(np.array_equal(self.packed, other.packed))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class WrenchCommand:
    """Total thrust (N, along -z_FRD, i.e. up when level) and body torque (N m, FRD: +x right
    wing down, +y nose up, +z nose right), applied straight to the rigid body."""

    thrust_n: float
    torque_frd_n_m: np.ndarray = (0.0, 0.0, 0.0)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        object.__setattr__(self, "thrust_n", float(self.thrust_n))
        object.__setattr__(self, "torque_frd_n_m", _vec(self.torque_frd_n_m, 3, "WrenchCommand.torque_frd_n_m"))

    @cached_property
    def packed(self) -> np.ndarray:
        c = np.empty(4)
        c[0] = self.thrust_n
        c[1:4] = self.torque_frd_n_m
        c.flags.writeable = False
        return c


@dataclass(frozen=True, eq=False)
class RotorCommand:
    """Commanded rotor speeds (4,), rad/s, ArduCopter order; the plant clips them to
    [rotor_min_rad_s, rotor_max_rad_s] and lags them (motor time constants)."""

    rotor_rad_s: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotor_rad_s", _vec(self.rotor_rad_s, 4, "RotorCommand.rotor_rad_s"))

    @classmethod
    def from_array(cls, rotor_rad_s: np.ndarray) -> "RotorCommand":
        """Wrap a fresh (4,) float64 array without copying (it is made read-only)."""
        rotor_rad_s.flags.writeable = False
        c = object.__new__(cls)
        object.__setattr__(c, "rotor_rad_s", rotor_rad_s)
        return c

    @property
    def packed(self) -> np.ndarray:
        return self.rotor_rad_s


Command = Union[WrenchCommand, RotorCommand]


def _mode_and_packed(command: Command) -> tuple[int, np.ndarray]:
    if isinstance(command, RotorCommand):
        return MODE_ROTOR, command.rotor_rad_s
    if isinstance(command, WrenchCommand):
        return MODE_WRENCH, command.packed
    raise TypeError(f"command must be a WrenchCommand or a RotorCommand, got {type(command).__name__}")


def step(
    params: QuadParams,
    state: PlantState,
    command: Command,
    dt_s: float,
    wind_ned_m_s: np.ndarray | None = None,
) -> PlantState:
    """The plant state ``dt_s`` seconds later under a command held over the step.

    params         vehicle parameters
    state          state at the start of the step
    command        :class:`WrenchCommand` (torques straight into the body) or :class:`RotorCommand`
    dt_s           step length, s (> 0); fourth order: at 2.5 ms a tumbling, accelerating flight
                   stays within ~2e-8 (m, m/s, rad/s) of the converged answer after 0.5 s
    wind_ned_m_s   (3,) air velocity over the ground, NED m/s (default calm); drag acts on v - wind
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    mode, cmd = _mode_and_packed(command)
    wind = _ZERO3 if wind_ned_m_s is None else np.asarray(wind_ned_m_s, dtype=np.float64)
    return PlantState.from_packed(_step_kernel(params.packed, state.packed, cmd, mode, float(dt_s), wind))


@numba.njit(cache=True)
def _steps_kernel(p: np.ndarray, y: np.ndarray, cmd_in: np.ndarray, mode: int, dt: float, n: int, wind: np.ndarray) -> np.ndarray:
    out = y.copy()
    sx, sr = _step_scratch()
    for _ in range(n):
        _step_inplace(p, out, cmd_in, mode, dt, wind, sx, sr)
    return out


def step_many(
    params: QuadParams,
    state: PlantState,
    command: Command,
    dt_s: float,
    n: int,
    wind_ned_m_s: np.ndarray | None = None,
) -> PlantState:
    """``n`` steps of :func:`step` under the same command and wind, in one compiled loop."""
    if not dt_s > 0.0 or n < 1:
        raise ValueError(f"need dt_s > 0 and n >= 1, got dt_s={dt_s}, n={n}")
    mode, cmd = _mode_and_packed(command)
    wind = _ZERO3 if wind_ned_m_s is None else np.asarray(wind_ned_m_s, dtype=np.float64)
    return PlantState.from_packed(_steps_kernel(params.packed, state.packed, cmd, mode, float(dt_s), int(n), wind))


def acceleration(
    params: QuadParams, state: PlantState, command: Command, wind_ned_m_s: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(linear acceleration NED m/s^2 (3,), angular acceleration FRD rad/s^2 (3,)) at ``state``.

    For an IMU: the accelerometer's specific force is R^T (a - g e_z).  Zero while the ground
    carries the vehicle.
    """
    mode, cmd = _mode_and_packed(command)
    wind = _ZERO3 if wind_ned_m_s is None else np.asarray(wind_ned_m_s, dtype=np.float64)
    out = _accel_kernel(params.packed, state.packed, cmd, mode, wind)
    return out[0:3], out[3:6]


def trimmed_hover(
    params: QuadParams, pos_ned_m: object, yaw_rad: float, wind_ned_m_s: object = (0.0, 0.0, 0.0)
) -> PlantState:
    """Holding station in a steady wind: motionless over the ground at ``pos_ned_m`` (z < 0), heading
    ``yaw_rad``, with every rotor at the speed and the body at the roll and pitch for which the
    thrust balances weight and drag (the attitude an autopilot holds in that wind before it
    hands over; level in calm air or without drag).  Newton's method on (roll, pitch, rotor speed)
    with a finite-difference Jacobian; ValueError if no trim within 60 deg of tilt is found (a
    wind the airframe cannot hold against)."""
    wind = np.asarray(wind_ned_m_s, dtype=np.float64)
    x = np.array([0.0, 0.0, params.hover_rotor_rad_s])

    pos = _vec(pos_ned_m, 3, "PlantState.pos_ned_m")
    p = params.packed

    def quat(x: np.ndarray) -> tuple:
        cr, sr, cp, sp = math.cos(x[0] / 2), math.sin(x[0] / 2), math.cos(x[1] / 2), math.sin(x[1] / 2)
        cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy)

    def state(x: np.ndarray) -> PlantState:
        return PlantState(pos_ned_m=pos_ned_m, quat_ned_frd=quat(x), rotor_rad_s=np.full(4, x[2]))

    def residual(x: np.ndarray) -> np.ndarray:
        # acceleration(params, state(x), RotorCommand(np.full(4, x[2])), wind)[0], with the state
        # packed directly (as PlantState packs it) rather than built and checked 28 times a call
        if not np.all(np.isfinite(x)):
            return acceleration(params, state(x), RotorCommand(np.full(4, x[2])), wind)[0]  # (raises as before)
        q = np.array(quat(x), dtype=np.float64)
        y = np.zeros(S_SIZE)
        y[S_POS : S_POS + 3] = pos
        y[S_Q : S_Q + 4] = q / np.linalg.norm(q)
        y[S_ROT : S_ROT + 4] = x[2]
        y.flags.writeable = False
        w = np.full(4, x[2])
        w.flags.writeable = False
        return _accel_kernel(p, y, w, MODE_ROTOR, wind)[0:3]

    for _ in range(30):
        r = residual(x)
        if float(np.max(np.abs(r))) < 1e-10:
            break
        jac = np.empty((3, 3))
        for j, h in enumerate((1e-6, 1e-6, 1e-3)):
            dx = np.zeros(3)
            dx[j] = h
            jac[:, j] = (residual(x + dx) - residual(x - dx)) / (2.0 * h)
        x = x - np.linalg.solve(jac, r)
    if not (float(np.max(np.abs(residual(x)))) < 1e-6 and math.hypot(x[0], x[1]) < math.radians(60.0)):
        raise ValueError(f"no hover trim in a wind of {wind.tolist()} m/s NED for this airframe")
    return state(x)


def rotor_speeds_for_wrench(params: QuadParams, thrust_n: float, torque_frd_n_m: np.ndarray) -> np.ndarray:
    """Rotor speeds (4,), rad/s, ArduCopter order, that produce a wrench (X-quad allocation inverse).

    Inside the rotor limits the result reproduces the wrench exactly.  Outside them, ArduCopter's
    priorities: roll and pitch are kept (scaled down together only if they alone do not fit), then
    the thrust, and yaw is sacrificed first.  Every speed is within [rotor_min, rotor_max].
    """
    tau = np.asarray(torque_frd_n_m, dtype=np.float64)
    w = np.empty(4)
    mix_kernel(params.packed, float(thrust_n), float(tau[0]), float(tau[1]), float(tau[2]), w)
    return w


def wrench_for_rotor_speeds(params: QuadParams, rotor_rad_s: np.ndarray) -> tuple[float, np.ndarray]:
    """(thrust N along -z_FRD, torque (3,) N m FRD) of four steady rotor speeds (rad/s)."""
    out = _wrench_kernel(params.packed, np.asarray(rotor_rad_s, dtype=np.float64))
    return float(out[0]), out[1:4]
