"""The EECVT step at the battery's floor: nothing is drawn that the window does not allow.

At ``soc_min`` the window's discharge limit is 0 W. With the engine off and the vehicle
moving, machine A still turns (``w_A = -w_d``) and draws its no-load loss, so B must
regenerate at least that much, and the vehicle falls further short of a trace it cannot
follow. The shortfall resolution finds that speed from the shaft torque B and the engine
give, a negative torque there: the wheels drive the shaft, the final drive's loss
reverses (Eq. 3.4), and :meth:`EECVT.max_accel_for_shaft_torque` must invert that branch.
"""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.design.space import latin_hypercube, vehicle_for_design
from hevgym.params import available_presets, preset
from hevgym.physics import machine
from hevgym.powertrain import EECVT, decode_flags
from hevgym.powertrain import eecvt as E
from tests.powertrain.batches import random_batch, residual_fraction

# Chapter 4 designs (rows of the seeded Latin hypercube) besides the presets.
DESIGN_ROWS = (0, 37, 173)


def _vehicles():
    return [pytest.param(preset(p), id=p) for p in available_presets()] + [
        pytest.param(vehicle_for_design(latin_hypercube(240, 0)[i]), id=f"design{i}")
        for i in DESIGN_ROWS
    ]


def _round_off(p_dis):
    """The terminal power's allowance over the window's discharge limit [W]: round-off."""
    return 1e-6 * (1.0 + np.abs(p_dis)) + 1e-3


def test_reported_descent_at_the_floor_stays_inside_the_window():
    """Engine off at soc_min on a 12 % descent, a trace asking more than gravity gives: B
    regenerates at least A's no-load loss, the bus draws nothing and the SOC stays put."""
    pt = EECVT(preset("sedan-ch3"))
    bp = pt.vehicle.battery
    p_dis, _, window = pt.battery_window(bp.soc_min, 1.0)
    assert p_dis == 0.0 and window == E.SOC_WINDOW
    for v1 in (25.0, 16.0):
        d = pt.demand(15.0, v1, 1.0, -0.12)
        r = pt.step(d, bp.soc_min, False, 0.0, 0.0, 1.0)
        flags = decode_flags(int(r.flags))
        assert "shortfall" in flags and "battery_discharge_limit" in flags, flags
        assert r.a_elec_power_w > 20.0  # A's no-load loss at w_A = -w_d
        assert r.b_elec_power_w <= -r.a_elec_power_w - pt.vehicle.accessory_power_w + 1e-3
        assert r.battery_power_w <= 1e-3
        assert r.soc >= bp.soc_min - 1e-15
        assert 15.0 < r.speed_mps < 16.0 and r.speed_error_mps > 0.0
        frac, _ = residual_fraction(r)
        assert frac < 1e-9


@pytest.mark.parametrize("name", ["light-ch5", "sedan-ch3"])
def test_long_descent_with_the_engine_off_never_leaves_the_soc_window(name):
    """600 steps down a 6 % grade behind a trace the vehicle cannot follow, engine off,
    starting at the floor: every step keeps to the window (before the fix light-ch5 ended
    8.8e-4 below it)."""
    pt = EECVT(preset(name))
    bp = pt.vehicle.battery
    soc, v, shortfalls = bp.soc_min, 10.0, 0
    for _ in range(600):
        r = pt.step(pt.demand(v, min(30.0, v + 3.0), 1.0, -0.06), soc, False, 0.0, 0.0, 1.0)
        p_dis, _, _ = pt.battery_window(soc, 1.0)
        assert r.battery_power_w <= p_dis + _round_off(p_dis)
        soc, v = r.soc, r.speed_mps
        assert soc >= bp.soc_min - 1e-12
        shortfalls += (int(r.flags) & E.SHORTFALL) != 0
    assert shortfalls > 20  # the trace was out of reach for a good part of the descent


@pytest.mark.parametrize("vehicle", _vehicles())
def test_max_accel_inverts_the_demand_on_both_final_drive_branches(vehicle):
    """The acceleration a shaft torque gives is the demand's own, whether the shaft drives
    the wheels (F_w >= 0) or the wheels drive the shaft (F_w < 0)."""
    pt = EECVT(vehicle)
    rng = np.random.default_rng(11)
    n = 4000
    v0 = rng.uniform(0.5, 40.0, n)
    dt = rng.choice([0.1, 1.0, 2.0], n)
    v1 = np.maximum(v0 + rng.uniform(-6.0, 6.0, n) * dt, 0.0)
    d = pt.demand(v0, v1, dt, rng.uniform(-0.12, 0.12, n), rng.uniform(0.0, 0.4, n))
    braking = d.wheel_force_n < 0.0
    assert 0.2 < braking.mean() < 0.8
    a = pt.max_accel_for_shaft_torque(d, d.shaft_torque_nm, dt)
    np.testing.assert_allclose(a, d.accel_mps2, rtol=1e-9, atol=1e-9)


def _floor_exempt(pt, d, r, p_dis):
    """Where the step cannot keep to the window at the floor (docs/reproduction/
    foundation.md, "Known, documented behaviour"), as boolean masks.

    ``a_uncovered``: the engine runs and A's draw exceeds what B can regenerate at the
    shaft's speed at its maximum regeneration within its envelope (at a standstill, zero).
    ``stops_in_step``: a moving vehicle that comes to rest within the step, on a climb
    where the constant deceleration to rest would take a driving torque.
    """
    v = pt.vehicle
    mb = v.machine_b
    w_b = r.b_speed_rad_s
    a_b, _ = machine.bus_power_coefficients(mb, w_b)
    t_vertex = np.where(w_b > 0.0, -(w_b - mb.efficiency_penalty * w_b) / (2.0 * a_b), 0.0)
    t_best = np.maximum(t_vertex, -machine.max_torque_nm(mb, w_b))
    b_most = machine.electrical_power_w(mb, t_best, w_b)
    least_bus = r.a_elec_power_w + b_most + v.accessory_power_w
    a_uncovered = r.engine_on & (least_bus > p_dis + _round_off(p_dis))
    stops_in_step = (
        (d.speed_start_mps > 0.0) & (r.speed_mps == 0.0) & ((r.flags & E.SHORTFALL) != 0)
    )
    return a_uncovered, stops_in_step


@pytest.mark.parametrize("engine", ["off", "on"])
@pytest.mark.parametrize("vehicle", _vehicles())
def test_limits_hold_at_the_soc_floor(vehicle, engine):
    """Random batches with every element at soc_min: the terminal power keeps to the
    window up to round-off, SOC stays in it and the ledger closes."""
    pt = EECVT(vehicle)
    bp = vehicle.battery
    rng = np.random.default_rng(5 if engine == "off" else 6)
    d, soc, on, w, t, dt = random_batch(pt, rng)
    soc = np.full_like(soc, bp.soc_min)
    if engine == "off":
        on = np.zeros_like(on)
    r = pt.step(d, soc, on, w, t, dt)
    p_dis, _, _ = pt.battery_window(soc, dt)
    a_uncovered, stops_in_step = _floor_exempt(pt, d, r, p_dis)
    exempt = a_uncovered | stops_in_step
    assert exempt.mean() < 0.01, exempt.sum()
    if engine == "off":
        assert not a_uncovered.any()
    ok = ~exempt
    moving = d.speed_start_mps + d.speed_end_mps > 0.0
    assert np.count_nonzero(ok & moving & ((r.flags & E.SHORTFALL) != 0)) > 100
    over = r.battery_power_w - p_dis
    worst = np.argmax(np.where(ok, over, -np.inf))
    assert over[worst] <= _round_off(p_dis[worst]), (
        over[worst], decode_flags(int(r.flags[worst])),
    )  # fmt: skip
    assert np.all(r.soc[ok] >= bp.soc_min - 1e-9)
    frac, _ = residual_fraction(r)
    assert frac.max() < 1e-9
