"""LQR about the time-varying reference (Eq. 5.19-5.30, 5.38) and LQRPlatoon."""

import numpy as np
import pytest
import scipy.linalg

from baselines import LQRPlatoon
from baselines.lqr import initial_x_ct
from hevgym.errors import ActionError, ConfigError
from hevgym.platoon.lqr import (
    FORCE_UNIT_N,
    block_gains,
    block_gains_scipy,
    full_gain,
    gain_tables,
    interpolate_gains,
    linearise,
    model_resistance_n,
)
from hevgym.platoon.vehicles import heterogeneous, homogeneous


def f_hat(platoon, x, u, v_des):
    """Eq. 5.19 written out."""
    n = platoon.n
    v = x[1::2]
    m = platoon.equivalent_mass_kg
    out = np.empty(2 * n)
    out[0] = v_des - v[0]
    out[2::2] = v[:-1] - v[1:]
    out[1::2] = (u - model_resistance_n(platoon, v)) / m
    return out


def test_linearisation_matches_finite_differences():
    p = heterogeneous(3)
    v = np.array([18.0, 21.0, 15.0])
    x = np.array([0.0, v[0], 10.0, v[1], 12.0, v[2]])
    u = np.array([800.0, 600.0, 400.0])
    jx, ju, a_prime = linearise(p, v)
    h = 1e-5
    for j in range(6):
        dx = np.zeros(6)
        dx[j] = h
        fd = (f_hat(p, x + dx, u, 20.0) - f_hat(p, x - dx, u, 20.0)) / (2 * h)
        assert jx[:, j] == pytest.approx(fd, rel=1e-6, abs=1e-9)
    for j in range(3):
        du = np.zeros(3)
        du[j] = 1.0
        fd = f_hat(p, x, u + du, 20.0) - f_hat(p, x, u, 20.0)
        assert ju[:, j] == pytest.approx(fd, rel=1e-9)
    # The residual of Eq. 5.25: reference headway rates use the predecessor's actual speed.
    assert a_prime[2, 1] == 1 and a_prime[4, 3] == 1 and a_prime.sum() == 2
    # A(t) = J - A' is block diagonal (Eq. 5.28).
    a = jx - a_prime
    for i in range(3):
        for j in range(3):
            if i != j:
                assert np.all(a[2 * i : 2 * i + 2, 2 * j : 2 * j + 2] == 0)


def test_block_gains_equal_the_full_riccati_solution():
    p = heterogeneous(5)
    x_ct = np.array([10, 20, 30, 5, 100, 1, 50, 200, 300.0])
    v = np.array([0.0, 20.0, 40.0])
    k_full = full_gain(p, x_ct, v)
    tables = gain_tables(p, x_ct)
    k_blocks = interpolate_gains(tables, v)
    for i in range(3):
        assert k_full[i, 2 * i : 2 * i + 2] == pytest.approx(k_blocks[i], rel=1e-6)
        others = np.delete(k_full[i], [2 * i, 2 * i + 1])
        assert np.abs(others).max() < 1e-6 * np.abs(k_full[i]).max()
    # Closed loop is stable: A - B K Hurwitz.
    jx, ju, a_prime = linearise(p, v)
    eig = np.linalg.eigvals(jx - a_prime - ju @ k_full)
    assert np.all(eig.real < 0)


def test_closed_form_block_gains_equal_scipy_care():
    rng = np.random.default_rng(3)
    for _ in range(200):
        m = rng.uniform(1000.0, 4000.0)
        c = rng.uniform(0.2, 2.0)
        q_d, q_v, r = 10.0 ** rng.uniform(-1.0, 3.0, size=3)
        v = rng.uniform(0.0, 50.0)
        ref = block_gains_scipy(m, c, q_d, q_v, r, v)
        assert block_gains(m, c, q_d, q_v, r, v) == pytest.approx(ref, rel=1e-7, abs=1e-9)


def test_initial_design_gain_in_kn_units():
    # Q = 10 m^-2, R = 100 kN^-2: headway gain sqrt(10/100) kN/m = 316 N/m (magnitude).
    p = homogeneous(2)
    k = interpolate_gains(gain_tables(p, initial_x_ct(2)), np.array([0.0, 0.0]))
    assert abs(k[0, 0]) == pytest.approx(FORCE_UNIT_N * np.sqrt(10 / 100), rel=1e-6)
    # scipy agrees with its own residual.
    m = p.equivalent_mass_kg[0]
    a = np.array([[0.0, -1.0], [0.0, 0.0]])
    b = np.array([[0.0], [FORCE_UNIT_N / m]])
    pm = scipy.linalg.solve_continuous_are(a, b, np.diag([10.0, 10.0]), np.array([[100.0]]))
    res = a.T @ pm + pm @ a - pm @ b @ b.T @ pm / 100 + np.diag([10.0, 10.0])
    assert np.abs(res).max() < 1e-8


def test_x_ct_bounds_are_enforced():
    with pytest.raises(ConfigError, match="x_ct"):
        gain_tables(homogeneous(2), [10, 10, 10, 10, 100, 5000])
    with pytest.raises(ConfigError, match="x_ct"):
        gain_tables(homogeneous(2), [10, 10, 10])


def test_lqr_platoon_act_dict_and_array():
    p = homogeneous(2)
    pol = LQRPlatoon(p, dt_s=0.5)
    obs = {"vehicle_0": [0.0, 0.0, 1.0, 2.0], "vehicle_1": [10.0, 0.0, 1.0, 2.0]}
    act = pol.act(obs)
    assert set(act) == {"vehicle_0", "vehicle_1"}
    # At rest on the reference the leader's command is the feedforward m a + R_0(v_des) minus
    # the speed-error feedback (v - v_des < 0 asks for more force).
    assert act["vehicle_0"][0] > p.equivalent_mass_kg[0] * 2.0
    pol.reset()
    arr, _ = pol.predict(np.array([obs["vehicle_0"], obs["vehicle_1"]]), episode_start=[True])
    assert arr == pytest.approx([act["vehicle_0"][0], act["vehicle_1"][0]])
    with pytest.raises(ActionError):
        pol.act({"vehicle_0": [0, 0, 0, 0]})
    with pytest.raises(ActionError):
        pol.act(np.zeros((2, 3)))
