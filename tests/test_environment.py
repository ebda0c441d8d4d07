"""Wind, sensor noise and battery: seeded, deterministic, with the statistics asked for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.frames import quat_from_euler
from sim.physics.environment import Battery, BatteryState, SensorNoise, Wind, battery_step, measure
from sim.physics.params import QuadParams
from sim.physics.plant import PlantState, RotorCommand, step

IRIS = QuadParams()


# --- wind -------------------------------------------------------------------------------------------


def test_same_seed_same_gusts_and_different_seed_different_gusts():
    a = Wind((1.0, 2.0, 0.0), gust_std_m_s=1.5, gust_time_constant_s=2.0, seed=7)
    b = Wind((1.0, 2.0, 0.0), gust_std_m_s=1.5, gust_time_constant_s=2.0, seed=7)
    c = Wind((1.0, 2.0, 0.0), gust_std_m_s=1.5, gust_time_constant_s=2.0, seed=8)
    ts = np.linspace(0.0, 60.0, 301)
    wa = np.array([a.at(t) for t in ts])
    np.testing.assert_array_equal(wa, np.array([b.at(t) for t in ts]))
    assert np.max(np.abs(wa - np.array([c.at(t) for t in ts]))) > 0.5
    assert a == b and a != c


def test_calm_and_steady_wind_are_exact():
    assert np.array_equal(Wind().at(12.3), np.zeros(3))
    np.testing.assert_array_equal(Wind((0.0, 5.0, 0.0)).at(99.0), (0.0, 5.0, 0.0))


def test_gust_statistics_match_the_requested_spectrum():
    tau, sigma = 2.0, 1.2
    w = Wind((3.0, 0.0, 0.0), gust_std_m_s=sigma, gust_time_constant_s=tau, seed=1, n_components=64)
    dt = 0.1
    ts = np.arange(0.0, 4000.0, dt)
    g = np.array([w.at(t) for t in ts]) - np.array([3.0, 0.0, 0.0])
    assert np.all(np.abs(g.mean(axis=0)) < 0.15 * sigma)
    np.testing.assert_allclose(g.std(axis=0), sigma, rtol=0.15)
    # first-order (Dryden-like) spectrum: autocorrelation ~ exp(-lag / tau)
    lag = int(round(tau / dt))
    rho = [np.corrcoef(g[:-lag, i], g[lag:, i])[0, 1] for i in range(3)]
    assert np.all(np.abs(np.array(rho) - math.exp(-1.0)) < 0.15), rho


def test_wind_rejects_bad_parameters():
    with pytest.raises(ValueError):
        Wind(gust_std_m_s=-1.0)
    with pytest.raises(ValueError):
        Wind(steady_ned_m_s=(1.0, 2.0))  # type: ignore[arg-type]


def test_gusting_wind_drives_the_plant_downwind_on_average():
    wind = Wind((0.0, 4.0, 0.0), gust_std_m_s=1.0, gust_time_constant_s=1.0, seed=3)
    s = PlantState.hovering(IRIS, (0.0, 0.0, -50.0))
    cmd = RotorCommand(np.full(4, IRIS.hover_rotor_rad_s))
    dt = 0.0025
    for k in range(400):
        s = step(IRIS, s, cmd, dt, wind.at(k * dt))
    assert s.vel_ned_m_s[1] > 0.2


# --- sensor noise -----------------------------------------------------------------------------------


def test_default_noise_changes_nothing():
    s = PlantState(pos_ned_m=(1, 2, -3), vel_ned_m_s=(0.1, 0, 0), quat_ned_frd=quat_from_euler(0.1, 0.2, 0.3))
    m = measure(s, SensorNoise(), np.random.default_rng(0))
    assert m == s


def test_noise_is_seeded_and_has_the_requested_spread():
    noise = SensorNoise(pos_std_m=0.5, vel_std_m_s=0.1, att_std_rad=0.01, rate_std_rad_s=0.02)
    s = PlantState(pos_ned_m=(1, 2, -3), quat_ned_frd=quat_from_euler(0.1, 0.2, 0.3), rotor_rad_s=(500, 510, 520, 530))
    a = [measure(s, noise, np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(11)
    ms = [measure(s, noise, rng) for _ in range(4000)]
    pos = np.array([m.pos_ned_m for m in ms]) - s.pos_ned_m
    rate = np.array([m.rate_frd_rad_s for m in ms])
    np.testing.assert_allclose(pos.std(axis=0), 0.5, rtol=0.06)
    np.testing.assert_allclose(rate.std(axis=0), 0.02, rtol=0.06)
    # attitude: the rotation between truth and measurement, RMS angle sqrt(3) * std
    q0 = s.quat_ned_frd
    ang = np.array([2 * math.acos(min(1.0, abs(float(np.dot(q0, m.quat_ned_frd))))) for m in ms])
    assert math.sqrt(np.mean(ang**2)) == pytest.approx(math.sqrt(3) * 0.01, rel=0.06)
    assert all(abs(np.linalg.norm(m.quat_ned_frd) - 1) < 1e-12 for m in ms[:50])
    np.testing.assert_array_equal(ms[0].rotor_rad_s, s.rotor_rad_s)


# --- battery ----------------------------------------------------------------------------------------


def test_full_pack_reads_12_6_volts_and_drains_at_hover_like_an_iris():
    b = Battery()
    st = BatteryState.full(b)
    assert st.voltage_v == pytest.approx(12.6)
    hover = np.full(4, IRIS.hover_rotor_rad_s)
    st = battery_step(b, st, hover, 1.0)
    assert 12.0 < st.current_a < 20.0  # the IRIS+ hovers on about 15-18 A
    assert st.voltage_v < 12.6  # sag under load
    # fly until 20 % is left: minutes of hover
    t, dt = 0.0, 1.0
    while st.charge_fraction > 0.2:
        st = battery_step(b, st, hover, dt)
        t += dt
    assert 12.0 < t / 60.0 < 20.0
    assert st.consumed_mah == pytest.approx(0.8 * b.capacity_mah, rel=0.01)
    assert 10.5 < st.voltage_v < 11.4  # still above the IRIS+ failsafe voltage


def test_more_thrust_draws_more_current_and_charge_never_goes_negative():
    b = Battery()
    st = BatteryState.full(b)
    idle = battery_step(b, st, np.full(4, IRIS.rotor_min_rad_s), 0.1)
    hover = battery_step(b, st, np.full(4, IRIS.hover_rotor_rad_s), 0.1)
    full = battery_step(b, st, np.full(4, IRIS.rotor_max_rad_s), 0.1)
    assert idle.current_a < hover.current_a < full.current_a
    assert full.voltage_v < hover.voltage_v < idle.voltage_v
    empty = BatteryState(0.001, 5095.0, 10.0, 0.0)
    for _ in range(100):
        empty = battery_step(b, empty, np.full(4, IRIS.rotor_max_rad_s), 1.0)
    assert empty.charge_fraction == 0.0 and empty.voltage_v > 0.0
