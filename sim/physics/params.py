"""Vehicle parameters of the simulated quadrotor, as data.

Sources
-------
[SDF]  PX4/PX4-SITL_gazebo-classic, ``models/iris/iris.sdf.jinja`` (commit 568f5768), the IRIS
       model PX4's Gazebo-classic SITL flies: base_link inertial, rotor link poses and inertia, and
       the four ``libgazebo_motor_model.so`` plugin blocks (motorConstant, momentConstant,
       maxRotVelocity, timeConstantUp/Down, rotorDragCoefficient, rotorVelocitySlowdownSim).
[MOT]  PX4/PX4-SITL_gazebo-classic, ``src/gazebo_motor_model.cpp``: thrust = motorConstant w|w|,
       reaction torque = -turningDirection * thrust * momentConstant about the rotor axis (so
       momentConstant is in metres and kQ = motorConstant * momentConstant), rotor drag
       = -|w| * rotorDragCoefficient * (air velocity perpendicular to the rotor axis), and a
       first-order filter on the commanded speed with the up/down time constants.
[APM]  ArduPilot ``libraries/AP_Motors/AP_MotorsMulticopter.h``: MOT_SPIN_MIN 0.15,
       MOT_THST_HOVER default 0.35, MOT_THST_EXPO 0.65.
[EST]  An estimate made here; the comment says how.
[REF]  The reference flights: ArduCopter 4.5.6 and PX4 1.15.4 SITL responses (see sim.autopilot.calibration).
[SIH]  PX4-Autopilot v1.15.4 ``src/modules/simulation/simulator_sih`` (sih.cpp, sih_params.c) and
       the parameters a ``sihsim_quadx`` SITL reads back (SIH_*).

Frames: body FRD (x forward, y right, z down), metres.  Motor numbering is ArduCopter's QUAD X:
1 front-right CCW, 2 back-left CCW, 3 front-left CW, 4 back-right CW ("CCW" seen from above).
The SDF's rotor_0..rotor_3 are exactly these four in this order (its poses are FLU: rotor_0 at
(0.13, -0.22) FLU is front-right; rotor_0/1 turn ccw, rotor_2/3 cw).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

# Rotor positions in FRD, metres, ArduCopter order 1..4.  [SDF] poses converted FLU -> FRD
# (y and z change sign); the back arms are 0.20 m from the centre line, the front ones 0.22 m.
_IRIS_ROTOR_POS_FRD_M = (
    (0.13, 0.22, -0.023),  # 1 front-right  (SDF rotor_0, ccw)
    (-0.13, -0.20, -0.023),  # 2 back-left  (SDF rotor_1, ccw)
    (0.13, -0.22, -0.023),  # 3 front-left  (SDF rotor_2, cw)
    (-0.13, 0.20, -0.023),  # 4 back-right  (SDF rotor_3, cw)
)


@dataclass(frozen=True)
class QuadParams:
    """Rigid-body, rotor and drag parameters of an X quadrotor (defaults: PX4 Gazebo IRIS).

    All values SI; vectors in the FRD body frame.  ``rotor_spin_dir`` is +1 for a rotor turning
    counter-clockwise seen from above (its reaction torque on the body is +z FRD, nose right) and
    -1 for clockwise.
    """

    mass_kg: float = 1.5  # [SDF] base_link <mass>; the SDF's rotor, IMU and GPS links add ~0.04 kg, left out
    inertia_frd_kg_m2: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)  # [SDF] base_link ixx, iyy, izz
    gravity_m_s2: float = 9.80665  # standard gravity
    motor_constant_n_s2: float = 5.84e-06  # kT, thrust per (rad/s)^2: [SDF] motorConstant
    moment_constant_m: float = 0.06  # kQ / kT: [SDF] momentConstant (metres, see [MOT])
    rotor_max_rad_s: float = 1100.0  # [SDF] maxRotVelocity
    # [EST] idle: ArduCopter keeps armed motors at MOT_SPIN_MIN = 0.15 of the output range [APM];
    # taking rotor speed as roughly proportional to the ESC output gives 0.15 * 1100 rad/s.
    rotor_min_rad_s: float = 165.0
    motor_time_constant_up_s: float = 0.0125  # [SDF] timeConstantUp
    motor_time_constant_down_s: float = 0.025  # [SDF] timeConstantDown
    rotor_pos_frd_m: tuple[tuple[float, float, float], ...] = _IRIS_ROTOR_POS_FRD_M  # [SDF] rotor poses
    rotor_spin_dir: tuple[float, float, float, float] = (1.0, 1.0, -1.0, -1.0)  # [SDF] turningDirection
    # [EST from SDF] spin-axis inertia of one rotor.  The SDF gives izz = 2.74004e-4 kg m^2 but spins
    # the joint rotorVelocitySlowdownSim = 10 times slower than the real rotor, so the angular
    # momentum Gazebo integrates is that of 2.74e-5 kg m^2 at the real speed (a plausible figure for
    # a 10-inch propeller and motor bell).  Used for the gyroscopic and spin-up reaction torques.
    rotor_inertia_kg_m2: float = 2.74004e-05
    rotor_radius_m: float = 0.128  # [SDF] rotor collision cylinder radius (10-inch class propeller)
    # Rotor (blade) drag, linear in air speed: force = -|w| c v_perp per rotor [MOT].
    # Units N / ((rad/s) (m/s)) = N s^2 / m.  [SDF] rotorDragCoefficient.
    rotor_drag_coefficient_n_s2_m: float = 0.000175
    # [EST] quadratic body drag, force_i = -c_i |v_i| v_i per FRD axis, c = 0.5 rho Cd A with
    # rho 1.225 kg/m^3, Cd ~ 1.05 (bluff box) and the SDF collision box 0.47 x 0.47 x 0.11 m:
    # side area 0.052 m^2 -> 0.033, top area 0.22 m^2 -> 0.14.  Units N / (m/s)^2.
    drag_quadratic_frd_n_s2_m2: tuple[float, float, float] = (0.033, 0.033, 0.14)
    air_density_kg_m3: float = 1.225  # ISA sea level

    def __post_init__(self) -> None:
        if self.mass_kg <= 0.0:
            raise ValueError(f"QuadParams.mass_kg must be > 0, got {self.mass_kg}")
        if min(self.inertia_frd_kg_m2) <= 0.0:
            raise ValueError(f"QuadParams.inertia_frd_kg_m2 must be positive, got {self.inertia_frd_kg_m2}")
        if not 0.0 <= self.rotor_min_rad_s < self.rotor_max_rad_s:
            raise ValueError(
                f"QuadParams needs 0 <= rotor_min_rad_s < rotor_max_rad_s, got "
                f"{self.rotor_min_rad_s}, {self.rotor_max_rad_s}"
            )
        if self.motor_time_constant_up_s <= 0.0 or self.motor_time_constant_down_s <= 0.0:
            raise ValueError("QuadParams motor time constants must be > 0")
        if np.shape(self.rotor_pos_frd_m) != (4, 3) or len(self.rotor_spin_dir) != 4:
            raise ValueError("QuadParams describes a quadrotor: 4 rotor positions (x, y, z) and 4 spin directions")
        if sorted(self.rotor_spin_dir) != [-1.0, -1.0, 1.0, 1.0]:
            raise ValueError(f"QuadParams.rotor_spin_dir must hold two +1 and two -1, got {self.rotor_spin_dir}")

    @classmethod
    def paper(cls, **overrides: float) -> "QuadParams":
        """The paper's model (PAPER.md eqs. 1-6): the same airframe without drag or rotor inertia,
        so the body sees only thrust, the commanded torques, gravity and the Coriolis term."""
        base = dict(
            rotor_inertia_kg_m2=0.0,
            rotor_drag_coefficient_n_s2_m=0.0,
            drag_quadratic_frd_n_s2_m2=(0.0, 0.0, 0.0),
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def arducopter_sitl(cls, **overrides: object) -> "QuadParams":
        """The IRIS with the drag of ArduCopter 4.5.6 SITL's ``quad`` model as the reference
        flights show it [REF]: half the IRIS rotor drag and twice its quadratic side drag (fitted
        to the 20 deg pitch hold, -2.72 m/s^2 against g tan 20 deg = 3.57, and to 1 s open-loop
        windows of a companion flight at 2 m/s: velocity change within 0.03 m/s RMS, against 0.16
        with the IRIS drag).  Drag near hover 0.55 m/s^2 at 2 m/s, the IRIS's 0.83."""
        base = dict(
            rotor_drag_coefficient_n_s2_m=0.5 * 0.000175,
            drag_quadratic_frd_n_s2_m2=(0.066, 0.066, 0.14),
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def px4_sih(cls, **overrides: object) -> "QuadParams":
        """PX4 1.15's SIH quadrotor X (airframe 10040 ``sihsim_quadx``) with its default
        parameters [SIH]: SIH_MASS 1 kg, SIH_IXX/IYY 0.025, SIH_IZZ 0.030 kg m^2, SIH_T_MAX 5 N
        and SIH_Q_MAX 0.1 N m per rotor, SIH_L_ROLL/L_PITCH 0.2 m (rotors at x, y = +-0.2 m),
        SIH_T_TAU 0.05 s, SIH_KDV 1 N/(m/s) linear drag (here the rotor drag, horizontal:
        4 c w_hover = 1 N/(m/s)).  T_max = kT w_max^2 with w_max taken as 1000 rad/s; hover
        thrust m g / (4 T_max) = 0.490."""
        w_max = 1000.0
        kt = 5.0 / w_max**2
        w_hover = math.sqrt(1.0 * 9.80665 / (4.0 * kt))
        base = dict(
            mass_kg=1.0,
            inertia_frd_kg_m2=(0.025, 0.025, 0.030),
            motor_constant_n_s2=kt,
            moment_constant_m=0.1 / 5.0,
            rotor_max_rad_s=w_max,
            rotor_min_rad_s=0.0,
            motor_time_constant_up_s=0.05,
            motor_time_constant_down_s=0.05,
            rotor_pos_frd_m=((0.2, 0.2, 0.0), (-0.2, -0.2, 0.0), (0.2, -0.2, 0.0), (-0.2, 0.2, 0.0)),
            rotor_inertia_kg_m2=0.0,
            rotor_drag_coefficient_n_s2_m=1.0 / (4.0 * w_hover),
            drag_quadratic_frd_n_s2_m2=(0.0, 0.0, 0.0),
        )
        base.update(overrides)
        return cls(**base)

    def replace(self, **changes: object) -> "QuadParams":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # --- derived quantities -----------------------------------------------------------------

    @property
    def weight_n(self) -> float:
        """m g, newtons."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def moment_coefficient_n_m_s2(self) -> float:
        """kQ = kT * momentConstant: reaction torque per (rad/s)^2, N m s^2."""
        return self.motor_constant_n_s2 * self.moment_constant_m

    @property
    def hover_rotor_rad_s(self) -> float:
        """Rotor speed at which four equal rotors carry the weight, rad/s."""
        return float(np.sqrt(self.weight_n / (4.0 * self.motor_constant_n_s2)))

    @property
    def max_thrust_n(self) -> float:
        """Total thrust with every rotor at rotor_max_rad_s: 4 kT w_max^2, newtons."""
        return 4.0 * self.motor_constant_n_s2 * self.rotor_max_rad_s**2

    @property
    def min_thrust_n(self) -> float:
        """Total thrust with every rotor at idle: 4 kT w_min^2, newtons."""
        return 4.0 * self.motor_constant_n_s2 * self.rotor_min_rad_s**2

    @property
    def hover_thrust_norm(self) -> float:
        """m g / max_thrust_n: the fraction of full thrust that hovers (ArduCopter MOT_THST_HOVER)."""
        return self.weight_n / self.max_thrust_n

    @property
    def linear_drag_per_s(self) -> float:
        """Horizontal drag per unit speed near hover, 1/s: the rotor drag of four rotors at hover
        speed, 4 c w_hover / m (the quadratic body drag, small at a few m/s, is left out).  What a
        controller's linear drag model should use for this airframe."""
        return 4.0 * self.rotor_drag_coefficient_n_s2_m * self.hover_rotor_rad_s / self.mass_kg

    @property
    def quadratic_drag_per_m(self) -> float:
        """Horizontal body drag per speed squared, 1/m: c_x / m of the quadratic drag (x and y are
        equal on this airframe)."""
        return self.drag_quadratic_frd_n_s2_m2[0] / self.mass_kg

    @cached_property
    def packed(self) -> np.ndarray:
        """The parameters as the flat read-only float64 vector the compiled kernels read.

        Layout: see ``sim.physics.plant`` (``P_*`` indices).  Computed once per instance (the dataclass is
        frozen, so the cache cannot go stale).
        """
        from sim.physics.plant import pack_params  # the plant owns the layout

        return pack_params(self)
