"""The simulated world around the vehicle: wind with gusts, sensor noise, and the battery.

Everything here is pure and seeded: the same parameters and seed give the same wind, noise and
battery history.

Sources
-------
[DRY]  MIL-F-8785C / MIL-HDBK-1797 Dryden turbulence model: the longitudinal gust spectrum is
       first order, Phi(w) = sigma^2 (2 L / (pi V)) / (1 + (L w / V)^2) (one-sided, rad/s), i.e. a
       correlation time tau = L / V.  Low-altitude scale: L = h / (0.177 + 0.000823 h)^1.2 (feet),
       about 67 m at 10 m height, so tau ~ 13 s in a 5 m/s wind.
[IRIS] ArduPilot Tools/Frame_params/3DR_Iris+.param: BATT_CAPACITY 5100 (mAh), FS_BATT_VOLTAGE
       10.5 V; the IRIS+ flies a 3S (11.1 V nominal) 5100 mAh LiPo.
[EST]  An estimate made here; the comment says how.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.physics.params import QuadParams
from sim.physics.plant import PlantState, _quat_from_rotvec, _quat_mul

# --- wind -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Wind:
    """Steady wind plus seeded, deterministic gusts, NED m/s.

    steady_ned_m_s        (3,) mean air velocity over the ground (the direction the air moves
                          toward: (0, 5, 0) blows toward the east)
    gust_std_m_s          standard deviation of the gust on each NED axis
    gust_time_constant_s  correlation time of the gusts: the Dryden first-order spectrum [DRY],
                          tau = L / V.  3 s is a short-gust default for a small multirotor; use
                          ~13 s for Dryden at 10 m height in a 5 m/s wind
    seed                  selects the gust realisation
    n_components          sinusoids per axis

    The gust is a sum of sinusoids per axis, frequencies log-spaced over 0.01/tau..30/tau (rad/s),
    amplitudes from the spectrum (rescaled so the variance is exactly gust_std^2), phases drawn
    from the seed: ``at(t)`` is a smooth deterministic function of time, so a fixed-step integrator
    sees the same wind whatever its step.
    """

    steady_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    gust_time_constant_s: float = 3.0
    seed: int = 0
    n_components: int = 48
    _omega: np.ndarray = field(init=False, repr=False, compare=False)
    _amp: np.ndarray = field(init=False, repr=False, compare=False)
    _phase: np.ndarray = field(init=False, repr=False, compare=False)
    _steady: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        steady = np.array(self.steady_ned_m_s, dtype=float)
        if steady.shape != (3,) or not np.all(np.isfinite(steady)):
            raise ValueError(f"Wind.steady_ned_m_s must be a finite (3,) vector, got {self.steady_ned_m_s}")
        if self.gust_std_m_s < 0.0 or self.gust_time_constant_s <= 0.0 or self.n_components < 1:
            raise ValueError("Wind needs gust_std_m_s >= 0, gust_time_constant_s > 0 and n_components >= 1")
        tau = self.gust_time_constant_s
        rng = np.random.default_rng(self.seed)
        edges = np.geomspace(0.01 / tau, 30.0 / tau, self.n_components + 1)
        # one frequency per bin, jittered inside it so the sum never repeats
        omega = edges[:-1] + (edges[1:] - edges[:-1]) * rng.uniform(0.0, 1.0, (3, self.n_components))
        psd = (2.0 * tau / math.pi) / (1.0 + (tau * omega) ** 2)  # per unit variance [DRY]
        amp = np.sqrt(2.0 * psd * (edges[1:] - edges[:-1]))
        amp *= self.gust_std_m_s / np.sqrt(0.5 * np.sum(amp**2, axis=1, keepdims=True))
        phase = rng.uniform(0.0, 2.0 * math.pi, (3, self.n_components))
        steady.flags.writeable = False
        for name, value in (("_omega", omega), ("_amp", amp), ("_phase", phase), ("_steady", steady)):
            value.flags.writeable = False
            object.__setattr__(self, name, value)

    def at(self, t_s: float) -> np.ndarray:
        """Wind (3,) NED m/s at time t_s (s)."""
        if self.gust_std_m_s == 0.0:
            return self._steady.copy()
        gust = np.sum(self._amp * np.cos(self._omega * t_s + self._phase), axis=1)
        return self._steady + gust


# --- sensor noise ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of white Gaussian measurement noise (defaults: none).

    pos_std_m        per NED axis, m
    vel_std_m_s      per NED axis, m/s
    att_std_rad      per body axis of a small rotation applied to the attitude, rad
    rate_std_rad_s   per FRD axis, rad/s
    """

    pos_std_m: float = 0.0
    vel_std_m_s: float = 0.0
    att_std_rad: float = 0.0
    rate_std_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pos_std_m", "vel_std_m_s", "att_std_rad", "rate_std_rad_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"SensorNoise.{name} must be >= 0, got {getattr(self, name)}")


def measure(state: PlantState, noise: SensorNoise, rng: np.random.Generator) -> PlantState:
    """What the autopilot's estimator would report: ``state`` with noise added.

    Always draws 12 normals from ``rng`` (so changing one standard deviation does not change the
    others' noise).  The attitude is perturbed by q (x) exp(delta) with delta ~ N(0, att_std^2 I)
    in the body frame.  Rotor speeds and on_ground pass through.
    """
    z = rng.standard_normal(12)
    q = state.quat_ned_frd
    if noise.att_std_rad > 0.0:
        q = _quat_mul(np.ascontiguousarray(q), _quat_from_rotvec(noise.att_std_rad * z[6:9]))
    return PlantState(
        pos_ned_m=state.pos_ned_m + noise.pos_std_m * z[0:3],
        vel_ned_m_s=state.vel_ned_m_s + noise.vel_std_m_s * z[3:6],
        quat_ned_frd=q,
        rate_frd_rad_s=state.rate_frd_rad_s + noise.rate_std_rad_s * z[9:12],
        rotor_rad_s=state.rotor_rad_s,
        on_ground=state.on_ground,
    )


# --- battery -----------------------------------------------------------------------------------------

# [EST] resting (open-circuit) voltage of one LiPo cell against state of charge: a commonly used
# hobby-LiPo table (4.20 V full, ~3.7 V across the flat middle, falling steeply below 10 %).
_LIPO_SOC = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50,
             0.55, 0.60, 0.65, 0.70, 0.75, 0.80, 0.85, 0.90, 0.95, 1.00)  # fmt: skip
_LIPO_CELL_V = (3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
                3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20)  # fmt: skip


@dataclass(frozen=True)
class Battery:
    """A LiPo pack (default: the IRIS+'s 3S 5100 mAh) and the power its rotors draw.

    Electrical power = avionics + sum over rotors of the momentum-theory hover power of each
    rotor's thrust f_i = kT w_i^2:  f^1.5 / sqrt(2 rho A) / (figure of merit * motor/ESC
    efficiency), A the rotor disc.  At hover that is about 180 W, 16 A: 19 minutes from full to
    empty, the IRIS+'s quoted 16-22 minute flight time.
    """

    cells: int = 3  # 3S [IRIS]
    capacity_mah: float = 5100.0  # BATT_CAPACITY [IRIS]
    internal_resistance_ohm: float = 0.03  # [EST] ~10 mOhm per cell for a 5 Ah, 8-10C hobby LiPo
    soc_table: tuple[float, ...] = _LIPO_SOC
    cell_voltage_table_v: tuple[float, ...] = _LIPO_CELL_V
    figure_of_merit: float = 0.6  # [EST] small propellers in hover: 0.5-0.7
    motor_esc_efficiency: float = 0.75  # [EST] brushless motor and ESC together
    avionics_power_w: float = 5.0  # [EST] flight controller, GPS, radios
    quad: QuadParams = QuadParams()  # the airframe whose rotors draw the power

    def __post_init__(self) -> None:
        if self.cells < 1 or self.capacity_mah <= 0.0 or self.internal_resistance_ohm < 0.0:
            raise ValueError("Battery needs cells >= 1, capacity_mah > 0, internal_resistance_ohm >= 0")
        if len(self.soc_table) != len(self.cell_voltage_table_v) or np.any(np.diff(self.soc_table) <= 0):
            raise ValueError("Battery.soc_table must increase and match cell_voltage_table_v in length")
        if not (0.0 < self.figure_of_merit <= 1.0 and 0.0 < self.motor_esc_efficiency <= 1.0):
            raise ValueError("Battery efficiencies must be in (0, 1]")

    def open_circuit_voltage_v(self, charge_fraction: float) -> float:
        """Resting pack voltage at a state of charge (0..1), V."""
        return self.cells * float(np.interp(charge_fraction, self.soc_table, self.cell_voltage_table_v))

    def electrical_power_w(self, rotor_rad_s: np.ndarray) -> float:
        """Power drawn from the pack with the rotors at these speeds (rad/s), W."""
        q = self.quad
        f = q.motor_constant_n_s2 * np.square(np.asarray(rotor_rad_s, dtype=float))
        disc_m2 = math.pi * q.rotor_radius_m**2
        induced = np.sum(f**1.5) / math.sqrt(2.0 * q.air_density_kg_m3 * disc_m2)
        return self.avionics_power_w + induced / (self.figure_of_merit * self.motor_esc_efficiency)


@dataclass(frozen=True)
class BatteryState:
    """charge_fraction 0..1 (state of charge); consumed_mah since full; voltage_v at the
    terminals and current_a out of the pack during the last step."""

    charge_fraction: float
    consumed_mah: float
    voltage_v: float
    current_a: float

    @classmethod
    def full(cls, params: Battery) -> "BatteryState":
        """A fully charged pack at rest."""
        return cls(1.0, 0.0, params.open_circuit_voltage_v(1.0), 0.0)

    @property
    def remaining_percent(self) -> float:
        """State of charge in percent (MAVLink BATTERY_STATUS.battery_remaining)."""
        return 100.0 * self.charge_fraction


def battery_step(params: Battery, state: BatteryState, rotor_rad_s: np.ndarray, dt_s: float) -> BatteryState:
    """The pack ``dt_s`` seconds later, drained by the power of rotors at ``rotor_rad_s`` (4,) rad/s.

    Terminal voltage = open-circuit voltage - I R; the current solves V I = P.  A pack asked for
    more than it can deliver gives its maximum power (I = E / 2R).  Charge stops at zero.
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    power = params.electrical_power_w(rotor_rad_s)
    e = params.open_circuit_voltage_v(state.charge_fraction)
    r = params.internal_resistance_ohm
    if r > 0.0:
        disc = e * e - 4.0 * r * power
        current = (e - math.sqrt(disc)) / (2.0 * r) if disc > 0.0 else e / (2.0 * r)
    else:
        current = power / e
    used_mah = current * dt_s / 3.6
    soc = max(0.0, state.charge_fraction - used_mah / params.capacity_mah)
    return BatteryState(soc, state.consumed_mah + used_mah, e - current * r, current)
