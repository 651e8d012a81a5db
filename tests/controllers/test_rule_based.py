"""Multi-state controller: Table 3.4 map, Fig. 3.7 hysteresis, engine points."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hevgym.controllers import rule_based as rb
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.physics import engine as engine_model


@pytest.fixture(scope="module")
def ctrl():
    return rb.MultiStateController(preset("sedan-ch3"))


def test_table_3_4(ctrl):
    v_lo, v_hi = 10.0, 30.0  # below / above v_t = 25 m/s
    t = np.array([50.0, 50.0, 150.0, 150.0, 250.0, 250.0])
    v = np.array([v_lo, v_hi, v_lo, v_hi, v_lo, v_hi])
    expected = [rb.EV, rb.EV, rb.EV, rb.BOOST, rb.BOOST, rb.BOOST]
    assert ctrl.normal_state(v, t).tolist() == expected
    # Boundaries: T_l and T_h are "medium" (>= T_l and <= T_h).
    assert int(ctrl.normal_state(25.0, 100.0)) == rb.BOOST
    assert int(ctrl.normal_state(24.9, 200.0)) == rb.EV
    assert int(ctrl.normal_state(24.9, 200.1)) == rb.BOOST
    assert int(ctrl.normal_state(10.0, -5.0)) == rb.REGEN
    assert int(ctrl.normal_state(0.0, 0.0)) == rb.REST


def test_fig_3_7_hysteresis(ctrl):
    n, c, p = rb.MODE_NORMAL, rb.MODE_CHARGING, rb.MODE_PROTECTION
    assert ctrl.next_mode(n, 0.46) == n
    assert ctrl.next_mode(n, 0.449) == c
    assert ctrl.next_mode(n, 0.43) == p
    assert ctrl.next_mode(c, 0.54) == c  # charging holds until SOC_high
    assert ctrl.next_mode(c, 0.55) == n
    assert ctrl.next_mode(c, 0.439) == p
    assert ctrl.next_mode(p, 0.449) == p  # protection holds until SOC_med
    assert ctrl.next_mode(p, 0.45) == c
    with pytest.raises(ConfigError):
        ctrl.next_mode(7, 0.5)
    # Speed and request do not matter in charging and protection (Table 3.3 "DC").
    assert set(ctrl.states(c, [0.0, 30.0], [-100.0, 300.0]).tolist()) == {rb.CHARGING}
    assert set(ctrl.states(p, [0.0, 30.0], [-100.0, 300.0]).tolist()) == {rb.PROTECTION}


def test_engine_points(ctrl):
    line = engine_model.optimal_line(preset("sedan-ch3").engine)
    on, w, t = ctrl.engine_command(np.array([rb.REST, rb.EV, rb.BOOST, rb.REGEN, rb.CHARGING,
                                             rb.PROTECTION]))  # fmt: skip
    assert on.tolist() == [False, False, True, False, True, True]
    assert w[2] == line.best_speed_rad_s and t[2] == line.best_torque_nm
    assert w[4] * t[4] == pytest.approx(line.best_power_w)
    assert w[5] * t[5] == pytest.approx(1.5 * line.best_power_w, rel=1e-6)


def test_step_interface(ctrl):
    ctrl.reset(0.449)
    assert ctrl.mode == rb.MODE_CHARGING
    state, on, w, t = ctrl.decide(20.0, 50.0)
    assert state == rb.CHARGING and on and w > 0 and t > 0
    assert ctrl.observe_soc(0.56) == rb.MODE_NORMAL
    assert ctrl.decide(20.0, 50.0)[0] == rb.EV


@pytest.mark.parametrize(
    ("controller", "match"),
    [
        ({"soc_high": 0.95}, r"controller\.soc_high=0\.95 must lie below battery\.soc_max=0\.9"),
        ({"soc_high": 0.9}, r"controller\.soc_high=0\.9 must lie below"),
        ({"soc_low": 0.1, "soc_med": 0.15}, r"controller\.soc_med=0\.15 must lie above"),
    ],
)
def test_thresholds_outside_the_battery_window_are_refused(controller, match):
    """With SOC_high at or above the window's top the battery never reaches it: a run
    starting in battery charging charged for the whole cycle (UDDS: 1369 s of state 5,
    the SOC pinned at 0.9) without a word."""
    v = preset("sedan-ch3")
    bad = dataclasses.replace(v, controller=dataclasses.replace(v.controller, **controller))
    with pytest.raises(ConfigError, match=match):
        rb.MultiStateController(bad)


@pytest.mark.parametrize(
    ("name", "value"),
    [("charge_power_w", 100e3), ("charge_power_w", 1e3), ("protection_power_w", 9e5)],
)
def test_engine_powers_off_the_line_are_refused(name, value):
    """sedan-ch3's line delivers 8.5-75 kW: 100 kW of charging used to run at 75 kW and
    1 kW at 8.5 kW without a word."""
    v = preset("sedan-ch3")
    bad = dataclasses.replace(v, controller=dataclasses.replace(v.controller, **{name: value}))
    with pytest.raises(ConfigError, match=rf"controller\.{name}=.*outside the valid range"):
        rb.MultiStateController(bad)
