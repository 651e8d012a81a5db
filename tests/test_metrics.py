"""Tests of hevgym.metrics: units, Eq. 3.30/3.31 algebra, eta_d and eta_r, balance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hevgym import cycles, metrics
from hevgym.errors import ConfigError, ConvergenceError
from hevgym.params import GASOLINE_DENSITY_KG_PER_L, LITRES_PER_US_GALLON, preset
from hevgym.physics import battery as battery_model

GALLON_G = GASOLINE_DENSITY_KG_PER_L * LITRES_PER_US_GALLON * 1e3


@pytest.fixture(scope="module")
def sedan():
    return preset("sedan-ch3")


def test_mpg_units():
    assert metrics.mpg(1609.344 * 50, GALLON_G) == pytest.approx(50.0, rel=1e-12)
    out = metrics.mpg(np.array([1609.344, 1609.344, 0.0]), np.array([GALLON_G / 2, 0.0, 0.0]))
    assert out[0] == pytest.approx(2.0)
    assert math.isinf(out[1]) and math.isnan(out[2])


def test_eq330_eq331_signed_correction():
    d, f = 1609.344 * 40, GALLON_G
    # No SOC change: both reduce to the plain MPG.
    assert metrics.mpg_soc_corrected_eq330(d, f, 0.5, 0.5, 2000.0) == pytest.approx(40.0)
    assert metrics.mpg_soc_corrected_eq331(d, f, 0.5, 0.5, 5e4) == pytest.approx(40.0)
    # A deficit costs fuel (330) or distance (331); a surplus is credited.
    eta_d = GALLON_G / 0.1  # one gallon per 0.1 SOC
    assert metrics.mpg_soc_corrected_eq330(d, f, 0.55, 0.45, eta_d) == pytest.approx(20.0)
    assert metrics.mpg_soc_corrected_eq330(d, f, 0.45, 0.50, eta_d) == pytest.approx(80.0)
    eta_r = 1609.344 * 10 / 0.1  # ten miles per 0.1 SOC
    assert metrics.mpg_soc_corrected_eq331(d, f, 0.55, 0.45, eta_r) == pytest.approx(30.0)
    assert metrics.mpg_soc_corrected_eq331(d, f, 0.45, 0.55, eta_r) == pytest.approx(50.0)
    # No fuel yet: Eq. 3.31 undefined.
    assert math.isnan(metrics.mpg_soc_corrected_eq331(d, 0.0, 0.5, 0.5, eta_r))


def test_seed_pairing_takes_eq330_for_a_deficit_and_eq331_for_a_surplus():
    d, f = 1609.344 * 40, GALLON_G
    eta_d, eta_r = GALLON_G / 0.1, 1609.344 * 10 / 0.1
    # Deficit 0.1: one more gallon (Eq. 3.30); surplus 0.1: ten more miles (Eq. 3.31).
    assert metrics.mpg_soc_corrected(d, f, 0.55, 0.45, eta_d, eta_r) == pytest.approx(20.0)
    assert metrics.mpg_soc_corrected(d, f, 0.45, 0.55, eta_d, eta_r) == pytest.approx(50.0)
    # Without eta_r a surplus falls back to Eq. 3.30 (credited at eta_d).
    assert metrics.mpg_soc_corrected(d, f, 0.45, 0.50, eta_d, math.nan) == pytest.approx(80.0)
    # Vectorised, and the fuel form gives the same MPG at the run's distance.
    s1 = np.array([0.45, 0.5, 0.55])
    mpg = metrics.mpg_soc_corrected(d, f, 0.5, s1, eta_d, eta_r)
    fuel = metrics.fuel_soc_corrected_g(d, f, 0.5, s1, eta_d, eta_r)
    np.testing.assert_allclose(metrics.mpg(d, fuel), mpg, rtol=1e-12)
    assert fuel[0] == pytest.approx(1.5 * GALLON_G) and fuel[1] == pytest.approx(GALLON_G)
    assert fuel[2] == pytest.approx(GALLON_G * 40 / 45)


def test_cumulative_corrected_mpg_shape_and_last_value():
    dist = np.linspace(0, 16000, 11)
    fuel = np.linspace(0, 900, 11)
    soc = np.linspace(0.55, 0.50, 11)
    out = metrics.cumulative_corrected_mpg(dist, fuel, soc, 2000.0, "eq330")
    assert out.shape == (11,) and math.isnan(out[0])
    assert out[-1] == pytest.approx(metrics.mpg_soc_corrected_eq330(16000, 900, 0.55, 0.50, 2000.0))
    with pytest.raises(ConfigError):
        metrics.cumulative_corrected_mpg(dist, fuel, soc, 1.0, "eq999")


def test_parked_charging_energy_balance(sedan):
    """eta_d: engine power in = battery chemical energy stored + every loss (parked)."""
    r = metrics.parked_charging(sedan)
    c = sedan.controller
    assert r["soc_start"] == c.soc_med and r["soc_end"] == c.soc_high
    # Chemical energy stored: integral of OCV dQ over the SOC window.
    soc = np.linspace(c.soc_med, c.soc_high, 2001)
    stored = np.trapezoid(battery_model.ocv_v(sedan.battery, soc), soc) * sedan.battery.capacity_c
    mech_in = r["engine_power_w"] * r["time_s"]
    assert 0.6 * mech_in < stored < mech_in  # A and battery losses are positive, not huge
    # Best point: fuel rate equals engine power times best BSFC.
    line = __import__("hevgym.physics.engine", fromlist=["optimal_line"]).optimal_line(sedan.engine)
    assert r["fuel_rate_g_s"] == pytest.approx(
        line.best_power_w * line.best_bsfc_g_per_kwh / 3.6e6, rel=1e-9
    )
    assert metrics.parked_charging_fuel_per_soc_g(sedan) == pytest.approx(r["fuel_g"] / 0.1)


def test_ev_distance_per_soc(sedan):
    hw = cycles.load("hwfet")
    eta_r = metrics.ev_distance_per_soc_m(sedan, hw)
    # Same order as distance over the battery energy spent per distance on that cycle.
    assert 2e4 < eta_r < 1.5e5
    # Aggressive US06 costs more SOC per metre than HWFET.
    assert metrics.ev_distance_per_soc_m(sedan, cycles.load("us06")) < eta_r


def test_charge_balanced_exact_interpolated_and_regression():
    d = np.array([1e4, 2e4, 3e4])
    f = np.array([500.0, 1000.0, 1500.0])
    out = metrics.charge_balanced_mpg(d, f, [0.50, 0.52, 0.5500001], 0.55)
    assert out["method"] == 1.0 and out["mpg"] == pytest.approx(metrics.mpg(3e4, 1500.0))
    # Crossing between repeat 1 (-0.02) and repeat 2 (+0.02): halfway.
    out = metrics.charge_balanced_mpg(d, f, [0.53, 0.57, 0.58], 0.55)
    assert out["method"] == 2.0
    assert out["distance_m"] == pytest.approx(1.5e4) and out["fuel_g"] == pytest.approx(750.0)
    # Regression: F = a D + b (SOC0 - SOC_k) with known a, b.
    a, b = 0.04, 3000.0
    soc = np.array([0.50, 0.48, 0.47])
    fuel = a * d + b * (0.55 - soc)
    out = metrics.charge_balanced_mpg(d, fuel, soc, 0.55)
    assert out["method"] == 3.0 and out["mpg"] == pytest.approx(metrics.mpg(1.0, a))
    with pytest.raises(ConvergenceError):
        metrics.charge_balanced_mpg([1e4], [500.0], [0.5], 0.55)


def test_max_speed_error_and_ledger_summary():
    assert metrics.max_speed_error([1.0, 2.0, 3.0], [1.0, 2.5, 2.9]) == pytest.approx(0.5)
    from hevgym.physics.ledger import EnergyLedger

    led = EnergyLedger.from_terms({"fuel": 100.0, "engine_loss": 60.0, "aero": 39.0})
    s = metrics.ledger_summary(led)
    assert s["residual"] == pytest.approx(1.0) and s["energy_in"] == pytest.approx(100.0)
    assert metrics.energy_residual_fraction(led) == pytest.approx(0.01)


def test_parked_charging_matches_time_stepping(sedan):
    """The SOC quadrature equals stepping the EECVT parked at dt = 0.5 s."""
    from hevgym.powertrain.eecvt import EECVT

    pt = EECVT(sedan)
    line = pt.optimal_line
    d = pt.demand(0.0, 0.0, 0.5)
    soc, fuel, t = sedan.controller.soc_med, 0.0, 0.0
    while soc < sedan.controller.soc_high:
        r = pt.step(d, soc, True, line.best_speed_rad_s, line.best_torque_nm, 0.5)
        step = float(r.soc) - soc
        frac = min(1.0, (sedan.controller.soc_high - soc) / step)
        fuel += frac * float(r.fuel_g)
        t += frac * 0.5
        soc += frac * step
    ref = metrics.parked_charging(sedan)
    assert ref["time_s"] == pytest.approx(t, rel=1e-4)
    assert ref["fuel_g"] == pytest.approx(fuel, rel=1e-4)


def test_ev_distance_matches_ev_only_simulation(sedan):
    """eta_r equals the distance of an ICE-failed (EV-only) run from SOC_high to SOC_med."""
    import hevgym

    c = sedan.controller
    traj = hevgym.simulate(sedan, "udds", mode="backward", failures="ice", soc_initial=c.soc_high)
    k = int(np.nonzero(traj.soc <= c.soc_med)[0][0])
    s_prev = traj.soc[k - 1]
    frac = (s_prev - c.soc_med) / (s_prev - traj.soc[k])
    dist = traj.distance_m[k - 1] + frac * (traj.distance_m[k] - traj.distance_m[k - 1])
    eta_r = metrics.ev_distance_per_soc_m(sedan, cycles.load("udds"))
    assert eta_r == pytest.approx(dist / (c.soc_high - c.soc_med), rel=1e-6)


def test_parked_charging_of_a_small_pack_uses_the_highest_accepted_line_power():
    """A 6 Ah pack cannot take the best point's power: eta_d comes from the line below it."""
    from hevgym.design import vehicle_for_design
    from hevgym.design.space import TABLE_4_9_ROUNDED
    from hevgym.physics import engine as engine_model

    vehicle = vehicle_for_design(TABLE_4_9_ROUNDED["alpha=2"])
    line = engine_model.optimal_line(vehicle.engine)
    out = metrics.parked_charging(vehicle)
    assert line.min_power_w <= out["engine_power_w"] < line.best_power_w
    _, p_chg = battery_model.power_limits_w(vehicle.battery, vehicle.controller.soc_high)
    assert -out["bus_power_w"] <= p_chg + 1e-6
    assert out["fuel_per_soc_g"] > 0.0
