import numpy as np
import pytest

from hevgym.ems import (
    GapFit,
    fit_alpha_gamma,
    fit_current_quadratic,
    modal_force_stiffness,
)
from hevgym.errors import ConfigError

# analytic co-energy with cross terms and cubic terms (which make one-sided stencils err)
G = np.array([1.0, -2.0, 0.5])
H = np.array([[3.0, 0.7, -0.4], [0.7, 2.0, 0.9], [-0.4, 0.9, 1.5]])
C3 = 40.0  # cubic coupling q0^2 q1 and q0 q1^2 terms


def coenergy(q, i):
    q = np.atleast_2d(q)
    quad = 0.5 * np.einsum("bi,ij,bj->b", q, H, q)
    cubic = C3 * (q[:, 0] ** 2 * q[:, 1] + q[:, 0] * q[:, 1] ** 2)
    return i**2 * (1.0 + q @ G + quad + cubic)


def test_central_stencils_recover_analytic_force_and_stiffness():
    f0, ke = modal_force_stiffness(coenergy, 3, current_a=2.0, dq=1e-4)
    np.testing.assert_allclose(f0, 4.0 * G, rtol=1e-6)
    np.testing.assert_allclose(ke, 4.0 * H, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ke, ke.T)


def test_seed_mixed_stencil_is_first_order_and_central_is_second_order():
    dq = 1e-2
    _, central = modal_force_stiffness(coenergy, 3, 1.0, dq=dq, mixed="central")
    _, seed = modal_force_stiffness(coenergy, 3, 1.0, dq=dq, mixed="seed")
    # d^2/dq0 dq1 of the cubic at (dq/2, dq/2) is 2 C3 (dq/2 + dq/2) = 2 C3 dq
    assert seed[0, 1] - H[0, 1] == pytest.approx(2 * C3 * dq, rel=1e-6)
    assert abs(central[0, 1] - H[0, 1]) < 1e-9
    _, seed_half = modal_force_stiffness(coenergy, 3, 1.0, dq=dq / 2, mixed="seed")
    assert (seed_half[0, 1] - H[0, 1]) == pytest.approx(0.5 * (seed[0, 1] - H[0, 1]), rel=1e-6)


def test_regressions_recover_known_coefficients():
    cur = np.linspace(0.5, 2.5, 6)
    fit = fit_current_quadratic(cur, 3.2 * cur**2)
    assert fit.a == pytest.approx(3.2)
    assert fit.rel_rms < 1e-12
    truth = GapFit(alpha=-150.0, gamma=6e-4, coenergy_rel_rms=0, force_rel_rms=0)
    q = np.linspace(-1e-3, 1e-3, 9)
    w = truth.coenergy(q[None, :], cur[:, None])
    got = fit_alpha_gamma(q, cur, w)
    assert got.alpha == pytest.approx(-150.0, rel=1e-8)
    assert got.gamma == pytest.approx(6e-4, rel=1e-8)
    assert got.coenergy_rel_rms < 1e-10
    assert got.force_rel_rms < 1e-2  # only the finite difference of the data errs


def test_gap_fit_does_not_depend_on_the_order_of_q():
    # The force error differences neighbouring q; shuffled q used to give 99 % "error".
    cur = np.linspace(0.5, 2.5, 4)
    truth = GapFit(alpha=-150.0, gamma=6e-4, coenergy_rel_rms=0, force_rel_rms=0)
    q = np.linspace(-1e-3, 1e-3, 9)
    w = truth.coenergy(q[None, :], cur[:, None])
    ref = fit_alpha_gamma(q, cur, w)
    k = np.array([4, 0, 8, 2, 6, 1, 7, 3, 5])
    got = fit_alpha_gamma(q[k], cur, w[:, k])
    assert got.force_rel_rms == pytest.approx(ref.force_rel_rms, rel=1e-12)
    assert got.alpha == pytest.approx(ref.alpha, rel=1e-12)
    with pytest.raises(ConfigError, match="distinct"):
        fit_alpha_gamma(np.array([0.0, 1e-4, 1e-4]), cur, w[:, :3])


@pytest.mark.parametrize(
    "kwargs", [{"n_modes": 0}, {"dq": -1.0}, {"dq": 0.0}, {"mixed": "forward"}]
)
def test_bad_arguments_raise(kwargs):
    args = {"n_modes": 2, "current_a": 1.0, "dq": 1e-3, **kwargs}
    with pytest.raises(ConfigError):
        modal_force_stiffness(coenergy, **args)
