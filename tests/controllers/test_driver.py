"""PI driver (Eq. 3.27-3.28) and hybrid controller (Eq. 3.29, Section 3.3.1)."""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.controllers import PIDriver, split_torque_nm, throttle_brake, torque_request_nm
from hevgym.controllers.driver import STOP_SPEED_MPS, holds_at_rest
from hevgym.errors import ConfigError
from hevgym.params import preset


def test_throttle_brake_exclusive_and_saturated():
    u, ft, fb = throttle_brake(np.array([-3.0, -0.4, 0.0, 0.7, 2.0]))
    assert u.tolist() == [-1.0, -0.4, 0.0, 0.7, 1.0]
    assert np.all(ft * fb == 0) and ft.max() <= 1 and fb.max() <= 1
    assert torque_request_nm(ft, fb, 375.0).tolist() == pytest.approx([-375, -150, 0, 262.5, 375])


def test_pi_law_and_anti_windup():
    d = PIDriver.from_params(preset("sedan-ch3").controller)
    assert d.kp_s_per_m == 5.0 and d.ki_per_m == pytest.approx(1 / 60)
    u = d.update(10.1, 10.0, 0.5)  # u = 5 * 0.1 + (1/60) * 0.05
    assert u == pytest.approx(0.5 + 0.05 / 60)
    d2 = PIDriver(5.0, 1.0)
    for _ in range(100):
        d2.update(10.0, 0.0, 0.1)  # saturated: the integral is frozen
    assert d2.integral_m == 0.0
    with pytest.raises(ConfigError):
        PIDriver(-1.0, 0.0)


def test_split_closes_output_torque():
    t_a, t_b = split_torque_nm(np.array([200.0, -50.0]), np.array([110.0, 110.0]))
    assert t_a.tolist() == [-110.0, -110.0]
    np.testing.assert_allclose(t_b - t_a, [200.0, -50.0])  # Eq. 3.7: T_d = T_B - T_A


def test_driver_holds_a_stopped_vehicle_and_freezes_its_integral():
    """At rest with a residual integral the command is zero (the brakes hold), not creep."""
    d = PIDriver.from_params(preset("sedan-ch3").controller)
    d.integral_m = 3.0  # residual of an approach: u = 3/60 = 0.05 without the hold
    assert holds_at_rest(0.0, 0.0) and holds_at_rest(0.0, STOP_SPEED_MPS)
    assert not holds_at_rest(0.0, 2.0 * STOP_SPEED_MPS) and not holds_at_rest(0.1, 0.0)
    for _ in range(50):
        assert d.update(0.0, 0.0, 0.1) == 0.0 and d.command(0.0, 0.0) == 0.0
    assert d.integral_m == 3.0  # frozen: neither wound up nor reset
    # Nearly stopped while the reference is at rest: still held (brakes, no request).
    assert d.update(0.0, 0.5 * STOP_SPEED_MPS, 0.1) == 0.0
    # The reference moves: the hold ends at once and the PI law resumes (Eq. 3.28).
    u = d.update(0.05, 0.0, 0.1)
    assert u == pytest.approx(5.0 * 0.05 + (3.0 + 0.05 * 0.1) / 60.0)
    # Moving faster than the band with the reference at rest: the PI brakes as printed.
    assert d.command(0.0, 1.0) == pytest.approx(max(-1.0, -5.0 * 1.0 + d.integral_m / 60.0))
