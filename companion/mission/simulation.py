"""The optional ``simulation:`` section of a mission file: the world ``companion simulate`` flies it in.

A mission that carries this section is replayed exactly by ``companion simulate FILE``: the
fidelity, the emulated autopilot, the wind and its gusts, the sensor noise and the seed that draws
both (the same seed as ``flowpilot-sim --seed``: the gusts are ``Wind(seed=seed)``, the noise a
``numpy.random.default_rng(seed)``).  ``companion campaign`` writes it into every failure it
saves.  The flags of ``companion simulate`` override it; ``companion fly`` ignores it.
::

    simulation:
      fidelity: autopilot             # paper | autopilot (default paper)
      autopilot: ardupilot            # ardupilot | px4 | legacy (autopilot fidelity; default ardupilot)
      wind_ned_m_s: [0, 3, 0]         # steady wind, NED m/s, toward (default none)
      gust_std_m_s: 0.5               # gust standard deviation per axis, m/s, >= 0 (default 0)
      gust_time_constant_s: 3         # gust correlation time, s, > 0 (default 3)
      sensor_noise:                   # white noise on what the law measures (default none), each >= 0
        pos_std_m: 0.02
        vel_std_m_s: 0.05
        att_std_rad: 0.003
        rate_std_rad_s: 0.02
      seed: 7                         # whole number >= 0 (default 0)
"""

from __future__ import annotations

from types import MappingProxyType

from dataclasses import dataclass

from companion.mission.yaml_nodes import _Choice, _Map, _Number, _Section

FIDELITIES = ("paper", "autopilot")
AUTOPILOTS = ("ardupilot", "px4", "legacy")


@dataclass(frozen=True)
class SimulationEnvironment:
    """The simulated world of a mission file's ``simulation:`` section (see the module docstring).

    ``sensor_noise`` holds the standard deviations (position m, velocity m/s, attitude rad, body
    rate rad/s) of :class:`sim.physics.environment.SensorNoise`."""

    fidelity: str = "paper"
    autopilot: str = "ardupilot"
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    gust_time_constant_s: float = 3.0
    sensor_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0

    def to_yaml_dict(self) -> dict:
        """The section as plain data, as a mission file writes it."""
        return {
            "fidelity": self.fidelity,
            "autopilot": self.autopilot,
            "wind_ned_m_s": [float(x) for x in self.wind_ned_m_s],
            "gust_std_m_s": float(self.gust_std_m_s),
            "gust_time_constant_s": float(self.gust_time_constant_s),
            "sensor_noise": dict(zip(NOISE_KEYS, (float(x) for x in self.sensor_noise))),
            "seed": int(self.seed),
        }


_D = SimulationEnvironment()
NOISE = MappingProxyType({
    k: _Number(unit=u, lo=0.0, default=0.0)
    for k, u in zip(("pos_std_m", "vel_std_m_s", "att_std_rad", "rate_std_rad_s"), ("m", "m/s", "rad", "rad/s"))
})
NOISE_KEYS = tuple(NOISE)
# The section's keys and the rule of each value (read by _read_simulation and by the JSON Schema).
SIMULATION = MappingProxyType({
    "fidelity": _Choice(FIDELITIES, _D.fidelity),
    "autopilot": _Choice(AUTOPILOTS, _D.autopilot, "in autopilot fidelity"),
    "wind_ned_m_s": _Number(unit="m/s, NED, toward", count=3, default=_D.wind_ned_m_s),
    "gust_std_m_s": _Number(unit="m/s", lo=0.0, default=_D.gust_std_m_s),
    "gust_time_constant_s": _Number(unit="s", lo=0.0, lo_open=True, default=_D.gust_time_constant_s),
    "sensor_noise": _Section(NOISE),
    "seed": _Number(integer=True, lo=0.0, default=_D.seed),
})
SIMULATION_KEYS = tuple(SIMULATION)


def _read_simulation(top: _Map) -> SimulationEnvironment | None:
    """The ``simulation:`` section of a mission's top-level mapping: None when absent or unusable
    (its problems reported on their lines)."""
    if not top.has("simulation"):
        return None
    sm = top.mapping("simulation", SIMULATION)
    if sm is None:
        return None
    fidelity, autopilot, wind, gust, tau, seed = (
        sm.value(k) for k in ("fidelity", "autopilot", "wind_ned_m_s", "gust_std_m_s", "gust_time_constant_s", "seed")
    )
    noise: tuple | None = _D.sensor_noise
    nm = sm.section("sensor_noise", NOISE)
    if nm is None:
        noise = None
    else:
        values = [nm.value(k) for k in NOISE]
        noise = None if None in values else tuple(values)
    parts = (fidelity, autopilot, wind, gust, tau, noise, seed)
    if None in parts:
        return None
    return SimulationEnvironment(fidelity, autopilot, tuple(wind), gust, tau, noise, int(seed))
