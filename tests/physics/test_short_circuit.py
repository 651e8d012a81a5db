"""Active short circuit of an SMPM machine: Eq. 3.17 with v = 0, Eq. 3.20, energy identity."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.physics import short_circuit as sc

MACHINE = preset("sedan-ch3").machine_a
SPEEDS = np.array([-700.0, -100.0, -3.0, 0.0, 1e-3, 0.5, 40.0, 100.0, 250.0, 649.0, 1500.0])


def test_currents_and_torque_match_the_closed_forms():
    p = MACHINE
    r, ell, lam = p.resistance_ohm, p.inductance_q_h, p.flux_linkage_wb
    w_e = 0.5 * p.poles * SPEEDS
    den = r**2 + (w_e * ell) ** 2
    i_q = -w_e * r * lam / den
    i_d = -(w_e**2) * ell * lam / den
    s = sc.short_circuit(p, SPEEDS, include_core_loss=False)
    np.testing.assert_allclose(s.electrical_speed_rad_s, w_e)
    np.testing.assert_allclose(s.current_q_a, i_q, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(s.current_d_a, i_d, rtol=1e-9, atol=1e-9)
    # Eq. 3.20 with the pole convention of MachineParams: 3/4 n_p Lambda = 3/2 (n_p/2) Lambda.
    torque = 1.5 * (0.5 * p.poles) * lam * i_q
    np.testing.assert_allclose(s.torque_nm, torque, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(s.torque_nm, p.torque_constant_nm_per_a * s.current_q_a)


def test_steady_state_of_eq_3_17_in_the_time_domain():
    """Integrate L di/dt = -R i + omega_e L J i - [0, omega_e Lambda] from rest with v = 0."""
    p = MACHINE
    r, ell, lam = p.resistance_ohm, p.inductance_q_h, p.flux_linkage_wb
    for w in (30.0, 100.0, 400.0):
        w_e = 0.5 * p.poles * w

        def rhs(_t, i, w_e=w_e):
            i_d, i_q = i
            return [
                (-r * i_d + w_e * ell * i_q) / ell,
                (-w_e * ell * i_d - r * i_q - w_e * lam) / ell,
            ]

        tau = ell / r  # the transient decays as exp(-t R / L)
        sol = solve_ivp(rhs, (0.0, 40 * tau), [0.0, 0.0], rtol=1e-10, atol=1e-10, method="LSODA")
        s = sc.short_circuit(p, w, include_core_loss=False)
        np.testing.assert_allclose(sol.y[:, -1], [s.current_d_a, s.current_q_a], rtol=1e-6)


def test_core_loss_circuit_against_an_independent_linear_solve():
    """R in series with (L || R_C) and the EMF: solve for the total and inductive currents."""
    p = MACHINE
    r, ell, lam, r_c = (
        p.resistance_ohm,
        p.inductance_q_h,
        p.flux_linkage_wb,
        p.core_loss_resistance_ohm,
    )
    for w in (20.0, 100.0, 649.0):
        w_e = 0.5 * p.poles * w
        x = w_e * ell
        # Unknowns [i_d, i_q, iL_d, iL_q]. Complex: R_C (i - iL) - j X iL = 0 and
        # R i + j X iL + j omega_e Lambda = 0; real and imaginary parts of each.
        a = np.array(
            [
                [r_c, 0.0, -r_c, x],
                [0.0, r_c, -x, -r_c],
                [r, 0.0, 0.0, -x],
                [0.0, r, x, 0.0],
            ]
        )
        rhs = np.array([0.0, 0.0, 0.0, -w_e * lam])
        i_d, i_q, il_d, il_q = np.linalg.solve(a, rhs)
        s = sc.short_circuit(p, w)
        np.testing.assert_allclose([s.current_d_a, s.current_q_a], [i_d, i_q], rtol=1e-9)
        # Power into the core-loss resistance: 3/2 R_C |i - iL|^2.
        core = 1.5 * r_c * ((i_d - il_d) ** 2 + (i_q - il_q) ** 2)
        np.testing.assert_allclose(s.core_loss_w, core, rtol=1e-9)


@pytest.mark.parametrize("core", [True, False], ids=["core-loss", "no-core-loss"])
def test_slip_power_is_the_winding_and_core_loss(core):
    s = sc.short_circuit(MACHINE, SPEEDS, include_core_loss=core)
    slip_power = -s.torque_nm * SPEEDS  # mechanical power absorbed, >= 0
    assert np.all(slip_power >= 0.0)
    np.testing.assert_allclose(slip_power, s.copper_loss_w + s.core_loss_w, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(s.copper_loss_w, 1.5 * MACHINE.resistance_ohm * s.current_a**2)
    if not core:
        assert np.all(s.core_loss_w == 0.0)
    # The torque opposes the motion and is odd in the speed.
    assert np.all(s.torque_nm * SPEEDS <= 0.0)
    np.testing.assert_allclose(
        sc.short_circuit_torque_nm(MACHINE, -SPEEDS, core), -s.torque_nm, rtol=1e-12
    )


def test_torque_peak_at_r_over_l():
    p = MACHINE
    w_pk, t_pk = sc.short_circuit_peak(p)
    n_pp = 0.5 * p.poles
    assert w_pk * n_pp == pytest.approx(p.resistance_ohm / p.inductance_q_h)  # omega_e = R/L
    assert t_pk == pytest.approx(0.75 * n_pp * p.flux_linkage_wb**2 / p.inductance_q_h)
    # sedan-ch3's A: R/L = 400 rad/s electrical, 100 rad/s mechanical; 150 N·m.
    assert (w_pk, t_pk) == pytest.approx((100.0, 150.0))
    w = np.linspace(0.0, 10 * w_pk, 200001)
    t = -sc.short_circuit_torque_nm(p, w, include_core_loss=False)
    k = int(np.argmax(t))
    assert w[k] == pytest.approx(w_pk, rel=1e-4)
    assert t[k] == pytest.approx(t_pk, rel=1e-9)
    # With sedan-ch3's R_C = 30 ohm the peak moves by well under 1 %.
    t_core = -sc.short_circuit_torque_nm(p, w)
    assert abs(t_core.max() / t_pk - 1.0) < 3e-3
    # At high speed the current tends to the characteristic current Lambda / L.
    s = sc.short_circuit(p, 1e5, include_core_loss=False)
    assert float(s.current_a) == pytest.approx(p.flux_linkage_wb / p.inductance_q_h, rel=1e-4)


def test_salient_machine_is_rejected():
    salient = dataclasses.replace(MACHINE, inductance_d_h=1.5 * MACHINE.inductance_q_h)
    with pytest.raises(ConfigError, match="inductance_d_h"):
        sc.short_circuit(salient, 10.0)
    with pytest.raises(ConfigError, match="inductance_q_h"):
        sc.short_circuit_peak(salient)
