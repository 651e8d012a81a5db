"""The ``asc`` reconfiguration (battery failed, A working): A's short circuit as a coupling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from hevgym.params import preset
from hevgym.physics import engine as engine_model
from hevgym.physics import short_circuit as sc
from hevgym.powertrain.failures import FailedPowertrain

VEHICLE = preset("sedan-ch3")
ENG = VEHICLE.engine
IDLE = ENG.idle_speed_rad_s


@pytest.fixture(scope="module")
def fp():
    return FailedPowertrain(VEHICLE, ("battery",))


def _coupling(w_e, w_d):
    """Engine torque that turns A's shorted rotor (short circuit plus damping), by hand."""
    slip = w_e - w_d
    t = -sc.short_circuit_torque_nm(VEHICLE.machine_a, slip)
    return float(t + VEHICLE.machine_a.damping_nm_s * slip)


def test_from_rest_capacity_is_where_the_coupling_meets_full_load(fp):
    """At omega_d = 0 every engine speed >= idle is past the low-slip side's reach (the
    coupling torque at idle slip exceeds the full-load torque), so the most the engine can
    pass is where the falling side of the torque-slip curve meets the full-load curve."""
    assert _coupling(IDLE, 0.0) > float(engine_model.wot_torque_nm(ENG, IDLE))
    w_pk, _ = sc.short_circuit_peak(VEHICLE.machine_a)
    w_star = brentq(
        lambda w: _coupling(w, 0.0) - float(engine_model.wot_torque_nm(ENG, w)),
        w_pk,
        ENG.max_speed_rad_s,
        xtol=1e-12,
    )
    w_s, t_s, cap, feasible = fp._asc_slip_point(np.zeros(1), np.full(1, np.inf))
    assert feasible[0]
    assert w_s[0] == pytest.approx(w_star, abs=1e-6)
    assert cap[0] == pytest.approx(_coupling(w_star, 0.0), rel=1e-9)
    assert t_s[0] == cap[0]
    # sedan-ch3: about 118 N·m at about 211 rad/s (2000 rpm), a torque converter's stall.
    assert 100.0 < cap[0] < 135.0 and 180.0 < w_star < 260.0


def test_request_met_at_the_lowest_engine_speed_on_the_low_slip_side(fp):
    w_d, t_req = 60.0, 70.0  # below the idle shaft speed; a moderate request
    w_s, t_s, _, _ = fp._asc_slip_point(np.array([w_d]), np.array([t_req]))
    w_low = brentq(lambda w: _coupling(w, w_d) - t_req, IDLE, w_d + 100.0, xtol=1e-12)
    assert w_s[0] == pytest.approx(w_low, abs=1e-6)
    assert t_s[0] == pytest.approx(t_req, rel=1e-12)
    assert t_s[0] <= float(engine_model.wot_torque_nm(ENG, w_s[0]))


def test_small_request_at_low_speed_idles_and_brakes_the_excess(fp):
    """The coupling torque at idle slip exceeds a small request: the engine idles, the
    friction brakes take the excess (creeping against the brakes)."""
    v = 6.0  # m/s, below the idle shaft speed of 7.7 m/s
    d = fp.demand(v, v, 1.0)
    c = fp._components(d, 0.5, False, 1.0)
    assert float(c["w_e"]) == pytest.approx(IDLE)
    t_idle = _coupling(IDLE, float(d.shaft_speed_rad_s))
    assert float(c["t_e"]) == pytest.approx(t_idle, rel=1e-12)
    drag_b = VEHICLE.machine_b.damping_nm_s * float(d.shaft_speed_rad_s)
    assert float(c["t_brk"]) == pytest.approx(t_idle - drag_b - float(d.shaft_torque_nm))
    assert float(c["t_brk"]) > 0


def test_stop_and_braking_open_the_inverter(fp):
    for v0, v1 in ((0.0, 0.0), (5.0, 3.0)):
        d = fp.demand(v0, v1, 1.0)
        c = fp._components(d, 0.5, False, 1.0)
        w_a = IDLE - float(d.shaft_speed_rad_s)
        assert float(c["w_e"]) == pytest.approx(IDLE) and bool(c["on"])
        # Only A's damping: no short-circuit current.
        assert float(c["t_a"]) == pytest.approx(-VEHICLE.machine_a.damping_nm_s * w_a)


def test_beta_locks_at_and_above_the_idle_shaft_speed(fp):
    """Above the idle shaft speed the engine turns with the shaft, even where its full load
    falls short (slipping would buy a few N·m at tens of kW of loss in A)."""
    for v0, v1 in ((12.0, 12.3), (8.0, 10.0), (15.0, 17.0)):
        d = fp.demand(v0, v1, 1.0)
        c = fp._components(d, 0.5, False, 1.0)
        w_d = float(d.shaft_speed_rad_s)
        assert float(c["w_e"]) == pytest.approx(w_d)
        assert float(c["w_a"]) == 0.0 and float(c["t_a"]) == 0.0
        wot = float(engine_model.wot_torque_nm(ENG, w_d))
        drag_b = VEHICLE.machine_b.damping_nm_s * w_d
        assert float(c["capacity"]) == pytest.approx(wot - drag_b)
        assert float(c["t_e"]) == pytest.approx(min(wot, float(d.shaft_torque_nm) + drag_b))
    # Just below the idle shaft speed, the coupling slips.
    d = fp.demand(7.0, 7.2, 1.0)
    c = fp._components(d, 0.5, False, 1.0)
    assert float(c["w_a"]) > 0 and float(c["w_e"]) >= IDLE
