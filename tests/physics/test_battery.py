"""Battery pack: current from power (Eq. 3.26 / 4.22), limits, SOC (Eq. 4.23)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hevgym.params import available_presets, preset
from hevgym.physics import battery

PACKS = {name: preset(name).battery for name in available_presets()}


@settings(max_examples=300, deadline=None)
@given(
    voltage=st.floats(10.0, 1000.0),
    resistance=st.floats(1e-6, 2.0),
    frac=st.floats(-50.0, 1.0),
)
def test_power_current_power_round_trip(voltage, resistance, frac):
    """P -> I -> V I - R I^2 reproduces P to 1e-9 relative on the whole feasible range."""
    p_max = voltage**2 / (4.0 * resistance)
    power = frac * p_max
    current, infeasible = battery.current_a(voltage, resistance, power)
    assert not bool(infeasible) or frac >= 1.0 - 1e-12  # round-off exactly at P = V^2/4R
    current = float(current)
    assert np.isfinite(current)
    back = voltage * current - resistance * current**2
    assert back == pytest.approx(power, rel=1e-9, abs=1e-9 * p_max)
    # The physical (smaller-magnitude) root: terminal voltage stays above V/2.
    assert voltage - resistance * current >= 0.5 * voltage * (1 - 1e-12)
    assert np.sign(current) == np.sign(power)


def test_round_trip_on_presets_at_every_soc():
    for p in PACKS.values():
        soc = np.linspace(p.soc_min, p.soc_max, 15)[:, None]
        p_dis, p_chg = battery.power_limits_w(p, soc)
        power = np.linspace(-1.0, 1.0, 41)[None, :] * np.where(
            np.linspace(-1.0, 1.0, 41)[None, :] >= 0, p_dis, p_chg
        )
        state = battery.solve(p, soc, power)
        assert not state.infeasible.any()
        back = state.ocv_v * state.current_a - state.resistance_ohm * state.current_a**2
        np.testing.assert_allclose(back, power, rtol=1e-9, atol=1e-9 * p_dis.max())


def test_zero_resistance_limit():
    """R -> 0: I -> P / V (the cancellation-free root has the right limit)."""
    v, power = 350.0, 40e3
    errors = []
    for r in (1e-2, 1e-4, 1e-6, 1e-9, 1e-12):
        i, infeasible = battery.current_a(v, r, power)
        assert not bool(infeasible)
        errors.append(abs(float(i) - power / v) / (power / v))
    assert all(b < a for a, b in itertools.pairwise(errors))
    assert errors[-1] < 1e-9
    # First-order expansion I = P/V (1 + R P / V^2 + ...).
    i, _ = battery.current_a(v, 1e-4, power)
    assert float(i) == pytest.approx(power / v * (1 + 1e-4 * power / v**2), rel=1e-7)
    i0, _ = battery.current_a(v, 0.0, power)  # R = 0 exactly is still finite
    assert float(i0) == power / v


def test_infeasible_demand_flagged_never_nan():
    v, r = 300.0, 0.5
    p_max = v**2 / (4 * r)
    power = np.array([0.5 * p_max, p_max, 1.0001 * p_max, 10 * p_max, 1e12])
    i, infeasible = battery.current_a(v, r, power)
    assert np.all(np.isfinite(i))
    np.testing.assert_array_equal(infeasible, [False, False, True, True, True])
    np.testing.assert_allclose(i[2:], v / (2 * r))  # current at the maximum-power point
    with np.errstate(all="raise"):  # and no floating-point warning on the way
        battery.current_a(v, r, power)


def test_single_values_give_the_batch_values_on_both_branches():
    v, r = 300.0, 0.5
    p_max = v**2 / (4 * r)
    power = np.array([-0.5 * p_max, 0.0, 0.5 * p_max, p_max, 1.0001 * p_max, 1e12])
    i, infeasible = battery.current_a(v, r, power)
    for k, pw in enumerate(power):
        i_k, inf_k = battery.current_a(v, r, float(pw))
        assert type(i_k) is float and type(inf_k) is bool
        assert i_k == i[k] and inf_k == infeasible[k], (pw, i_k, i[k])


def test_infeasible_flag_through_solve():
    p = PACKS["sedan-ch3"]
    state = battery.solve(p, 0.5, 1e9)
    assert bool(state.infeasible)
    assert all(np.all(np.isfinite(x)) for x in state[:-1])


@pytest.mark.parametrize("name", sorted(PACKS))
def test_solve_energy_and_soc_bookkeeping(name):
    p = PACKS[name]
    soc = np.array([0.3, 0.5, 0.7])[:, None]
    power = np.array([-20e3, -1e3, 0.0, 1e3, 20e3])[None, :]
    s = battery.solve(p, soc, power)
    # Chemical power = terminal power + I^2 R exactly (Eq. 4.23); losses never negative.
    np.testing.assert_allclose(s.chemical_power_w, power + s.loss_w, rtol=1e-12, atol=1e-9)
    assert np.all(s.loss_w >= 0)
    np.testing.assert_allclose(s.terminal_voltage_v, s.ocv_v - s.resistance_ohm * s.current_a)
    np.testing.assert_allclose(s.soc_rate_per_s, -s.current_a / (3600 * p.capacity_ah))
    # SOC after 10 s by coulomb counting.
    np.testing.assert_allclose(
        battery.soc_after(p, soc, s.current_a, 10.0), soc - s.current_a * 10.0 / p.capacity_c
    )
    # Discharge and charge use their own resistance tables.
    r_dis = p.cells_in_series * np.interp(soc, p.soc_breakpoints, p.cell_discharge_resistance_ohm)
    r_chg = p.cells_in_series * np.interp(soc, p.soc_breakpoints, p.cell_charge_resistance_ohm)
    np.testing.assert_allclose(s.resistance_ohm, np.where(power >= 0, r_dis, r_chg))


@pytest.mark.parametrize("name", sorted(PACKS))
def test_ocv_rises_with_soc(name):
    p = PACKS[name]
    soc = np.linspace(0.0, 1.0, 101)
    v = battery.ocv_v(p, soc)
    assert np.all(np.diff(v) > 0)
    assert float(battery.ocv_v(p, 0.5)) == pytest.approx(p.nominal_voltage_v)


@pytest.mark.parametrize("name", sorted(PACKS))
def test_power_limits_respect_current_and_voltage_window(name):
    p = PACKS[name]
    soc = np.linspace(0.0, 1.0, 51)
    p_dis, p_chg = battery.power_limits_w(p, soc)
    assert np.all(p_dis >= 0) and np.all(p_chg >= 0)
    dis = battery.solve(p, soc, p_dis)
    chg = battery.solve(p, soc, -p_chg)
    assert not dis.infeasible.any()
    tol = 1e-9
    assert np.all(dis.current_a <= p.max_discharge_current_a * (1 + tol))
    assert np.all(-chg.current_a <= p.max_charge_current_a * (1 + tol))
    n = p.cells_in_series
    ok = dis.ocv_v >= n * p.cell_min_voltage_v  # where the OCV itself is inside the window
    assert np.all(dis.terminal_voltage_v[ok] >= n * p.cell_min_voltage_v * (1 - tol))
    ok = chg.ocv_v <= n * p.cell_max_voltage_v
    assert np.all(chg.terminal_voltage_v[ok] <= n * p.cell_max_voltage_v * (1 + tol))
    # At least one limit binds at every SOC: slightly more power violates a limit.
    more = battery.solve(p, soc, p_dis * 1.001 + 1.0)
    binds = (
        (more.current_a > p.max_discharge_current_a)
        | (more.terminal_voltage_v < n * p.cell_min_voltage_v)
        | more.infeasible
    )
    assert np.all(binds)
