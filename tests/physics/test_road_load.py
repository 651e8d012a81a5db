"""Road load and final drive against analytic answers (Eq. 3.2-3.6, 5.16)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hevgym.params import GRAVITY_MPS2, available_presets, preset
from hevgym.physics import road


def _aero_coefficient(body) -> float:
    return 0.5 * body.air_density_kg_m3 * body.drag_coefficient * body.frontal_area_m2


@pytest.mark.parametrize("name", available_presets())
def test_constant_speed_power_is_analytic(name):
    v = preset(name)
    b = v.body
    speed = np.array([1.0, 5.0, 13.9, 25.0, 36.0])
    load = road.road_load(b, v.mass_kg, speed)
    expected = (
        b.rolling_resistance_coefficient * v.mass_kg * GRAVITY_MPS2
        + 0.5 * b.air_density_kg_m3 * b.drag_coefficient * b.frontal_area_m2 * speed**2
    ) * speed
    np.testing.assert_allclose(load.total_n * speed, expected, rtol=1e-13)
    np.testing.assert_array_equal(load.grade_n, 0.0)
    np.testing.assert_allclose(load.rolling_n + load.aero_n, load.total_n, rtol=1e-15)


def test_parked_vehicle_has_no_rolling_resistance_and_aero_opposes_motion():
    v = preset("sedan-ch3")
    load = road.road_load(v.body, v.mass_kg, np.array([0.0, -2.0, 2.0]))
    assert load.rolling_n[0] == 0.0 and load.aero_n[0] == 0.0
    assert load.aero_n[1] == -load.aero_n[2] < 0.0
    # Rolling resistance opposes the motion both ways (it was 0 when rolling back).
    assert load.rolling_n[1] == -load.rolling_n[2] < 0.0


def test_grade_force_and_rolling_cosine():
    v = preset("van-ch5")
    b = v.body
    grade = np.array([-0.08, 0.0, 0.05, 0.12])
    load = road.road_load(b, v.mass_kg, 10.0, grade)
    theta = np.arctan(grade)
    np.testing.assert_allclose(load.grade_n, v.mass_kg * GRAVITY_MPS2 * np.sin(theta), rtol=1e-14)
    np.testing.assert_allclose(
        load.rolling_n,
        b.rolling_resistance_coefficient * v.mass_kg * GRAVITY_MPS2 * np.cos(theta),
        rtol=1e-14,
    )


def test_drag_reduction_scales_aero_only():
    # Eq. 5.16: D_R multiplies the drag term by (1 - D_R).
    v = preset("heavy-ch5")
    alone = road.road_load(v.body, v.mass_kg, 25.0)
    shielded = road.road_load(v.body, v.mass_kg, 25.0, drag_reduction=0.3)
    assert shielded.aero_n == pytest.approx(0.7 * alone.aero_n, rel=1e-14)
    assert shielded.rolling_n == alone.rolling_n


def _coast_down_closed_form(v0: float, t: np.ndarray, m_eq: float, f0: float, c: float):
    """m_eq v' = -(f0 + c v^2): v(t) = sqrt(f0/c) tan(atan(v0 sqrt(c/f0)) - sqrt(f0 c) t / m_eq)."""
    k = np.sqrt(f0 / c)
    phase = np.arctan(v0 / k) - np.sqrt(f0 * c) * t / m_eq
    return k * np.tan(phase), m_eq * np.arctan(v0 / k) / np.sqrt(f0 * c)


@pytest.mark.parametrize("name", ["sedan-ch3", "heavy-ch5"])
def test_coast_down_matches_closed_form(name):
    """Coasting in neutral: aero plus rolling decelerate the equivalent mass (Eq. 3.3)."""
    v = preset(name)
    b = v.body
    m_eq = v.equivalent_mass_kg
    f0 = b.rolling_resistance_coefficient * v.mass_kg * GRAVITY_MPS2
    c = _aero_coefficient(b)
    v0 = 30.0
    _, t_stop = _coast_down_closed_form(v0, np.zeros(1), m_eq, f0, c)
    times = np.linspace(0.0, 0.98 * t_stop, 25)
    closed, _ = _coast_down_closed_form(v0, times, m_eq, f0, c)

    def rhs(_t, y):
        return [-float(road.road_load(b, v.mass_kg, y[0]).total_n) / m_eq]

    sol = solve_ivp(rhs, (0.0, times[-1]), [v0], t_eval=times, rtol=1e-11, atol=1e-11)
    assert sol.success
    np.testing.assert_allclose(sol.y[0], closed, rtol=1e-7, atol=1e-8)
    # A plausible coast-down: a car from 30 m/s rolls for one to three minutes.
    assert 40.0 < t_stop < 400.0


def test_constant_accel_step_is_second_order_coast_down():
    """The quasi-static step (road load at the mean speed, constant accel) converges to the
    closed-form coast-down at second order: the wheel force needed to follow the exact
    trajectory shrinks like dt^2."""
    from hevgym.powertrain import EECVT

    v = preset("sedan-ch3")
    pt = EECVT(v)
    f0 = v.body.rolling_resistance_coefficient * v.mass_kg * GRAVITY_MPS2
    c = _aero_coefficient(v.body)
    forces = []
    for dt in (2.0, 1.0, 0.5):
        v0, v1 = _coast_down_closed_form(30.0, np.array([0.0, dt]), v.equivalent_mass_kg, f0, c)[0]
        forces.append(abs(float(pt.demand(v0, v1, dt).wheel_force_n)))
    ratios = np.array(forces[:-1]) / np.array(forces[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.05)


def test_shaft_speed_and_final_drive_round_trip():
    b = preset("sedan-ch3").body
    speed = np.linspace(0.0, 40.0, 9)
    np.testing.assert_allclose(
        road.shaft_speed_rad_s(b, speed), b.final_drive_ratio * speed / b.wheel_radius_m
    )
    force = np.linspace(-6000.0, 6000.0, 13)
    torque = road.shaft_torque_for_wheel_force(b, force)
    np.testing.assert_allclose(road.wheel_force_for_shaft_torque(b, torque), force, rtol=1e-14)


def test_final_drive_loss_nonnegative_both_directions():
    b = preset("midsize-ch4").body
    speed = 20.0
    w_d = road.shaft_speed_rad_s(b, speed)
    force = np.linspace(-5000.0, 5000.0, 21)
    torque = road.shaft_torque_for_wheel_force(b, force)
    loss = torque * w_d - force * speed
    assert np.all(loss >= -1e-9)
    # Driving: wheel power is eta_f times shaft power; braking: shaft gets eta_f of wheel power.
    drive = force > 0
    np.testing.assert_allclose(
        force[drive] * speed, b.final_drive_efficiency * torque[drive] * w_d, rtol=1e-14
    )
    brake = force < 0
    np.testing.assert_allclose(
        torque[brake] * w_d, b.final_drive_efficiency * force[brake] * speed, rtol=1e-14
    )
