import itertools

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hevgym.ems import (
    SEED_TABLE_2_2,
    LinearROM,
    alpha_gamma_from_linear,
    linear_steady_state,
    nonlinear_steady_state,
    seed_linear_rom,
    seed_nonlinear_rom,
    sweep,
)
from hevgym.errors import ConfigError


def _march_p2p(rhs, period, periods):
    sol = solve_ivp(rhs, (0, periods * period), [0.0, 0.0], method="DOP853", rtol=1e-11,
                    atol=1e-15, dense_output=True)  # fmt: skip
    t = np.linspace((periods - 1) * period, periods * period, 4001)
    return np.ptp(sol.sol(t)[0])


def test_table_2_2_implies_k_rom_and_coefficients():
    t = SEED_TABLE_2_2
    assert t.k_rom == pytest.approx(8.52e4 / (4 * 0.045))
    rom = seed_linear_rom()
    assert rom.k1 == pytest.approx(9.32e4)
    assert rom.k0 == pytest.approx(9.32e4)  # i^2 = I^2 (1 + cos) / 2: mean = harmonic
    assert rom.f0v == pytest.approx(8.87)
    assert rom.transition_stiffness == pytest.approx(8.52e4)


def test_linear_periodic_orbit_matches_long_time_march():
    rom = seed_linear_rom()
    for ratio in (0.6, 0.9, 1.3):
        w = ratio * rom.omega_n
        st = linear_steady_state(rom, w)

        def rhs(t, z, w=w):
            ke = rom.k0 + rom.k1 * np.cos(w * t)
            f0 = rom.f0s + rom.f0v * np.cos(w * t)
            return [z[1], -rom.c_rom * z[1] - (rom.k_rom - ke) * z[0] + f0]

        ref = _march_p2p(rhs, 2 * np.pi / w, periods=120)
        assert st.stable[0]
        assert st.peak_to_peak[0] == pytest.approx(ref, rel=2e-4)


def test_no_coupling_resonance_is_the_analytic_one():
    rom = seed_linear_rom(coupling=False)
    r = np.array([0.5, 1.0, 1.7])
    st = sweep(rom, r)
    w = r * rom.omega_n
    amp = rom.f0v / np.abs(rom.k_rom - w**2 + 1j * rom.c_rom * w)
    np.testing.assert_allclose(st.peak_to_peak, 2 * amp, rtol=1e-5)
    np.testing.assert_allclose(st.floquet_max_abs, np.exp(-np.pi * rom.c_rom / w), rtol=1e-8)


def test_fig_2_3_parametric_resonance_only_above_transition():
    r = np.linspace(1.5, 2.5, 501)
    above = sweep(seed_linear_rom(k1_ratio=1.1, pure_mathieu=True), r)
    below = sweep(seed_linear_rom(k1_ratio=0.9, pure_mathieu=True), r)
    bad = r[~above.stable]
    assert bad.size > 0
    assert 1.9 < bad.min() < 2.0 < bad.max() < 2.1  # around twice the natural frequency
    assert np.all(np.isinf(above.peak_to_peak[~above.stable]))
    assert below.stable.all()
    # no parametric peak: the response keeps falling through ratio 2
    assert np.all(np.diff(below.peak_to_peak) < 0)
    k = np.argmin(np.abs(r - 2.0))
    assert below.floquet_max_abs[k] > 0.9  # close to, but inside, the unit circle


def test_fig_2_7_2_8_shift_amplification_and_damping_sensitivity():
    r = np.linspace(0.5, 2.5, 2001)
    plain = sweep(seed_linear_rom(coupling=False), r)
    widths, peaks = [], []
    for zeta in (0.035, 0.04, 0.045, 0.05):
        st = sweep(seed_linear_rom(zeta=zeta), r)
        bad = r[~st.stable]
        widths.append(bad.max() - bad.min() if bad.size else 0.0)
        assert bad.size and 1.6 < bad.min() and bad.max() < 1.95  # current freq. below f_n
        peaks.append(np.max(np.where(st.stable, st.peak_to_peak, 0.0)))
        if zeta == 0.045:
            primary = r[np.argmax(np.where(st.stable, st.peak_to_peak, 0.0))]
            assert primary < r[np.argmax(plain.peak_to_peak)] - 0.05  # leftward shift (k_0)
            assert primary == pytest.approx(np.sqrt(1 - 9.32e4 / SEED_TABLE_2_2.k_rom), abs=0.02)
            assert peaks[-1] > 1.2 * plain.peak_to_peak.max()  # amplification
    assert all(a > b for a, b in itertools.pairwise(widths))  # less damping, wider


def test_nonlinear_harmonic_balance_matches_time_march():
    rom = seed_nonlinear_rom()
    for ratio in (0.7, 1.3):
        w = ratio * rom.omega_n
        st = nonlinear_steady_state(rom, w)
        assert st.method == ("harmonic_balance",)

        def rhs(t, z, w=w):
            i2 = (rom.current_a * np.cos(0.5 * w * t)) ** 2
            return [z[1], -rom.c_rom * z[1] - rom.k_rom * z[0] + rom.force(z[0], i2)]

        ref = _march_p2p(rhs, 2 * np.pi / w, periods=150)
        assert st.peak_to_peak[0] == pytest.approx(ref, rel=1e-4)


def test_time_marched_orbit_reports_its_measured_floquet_multiplier():
    # Table 2.2 at 2 A, ratio 1.75: the harmonic-balance orbit is Floquet-unstable and the
    # march settles on a period-2 (subharmonic) orbit. Its two-period multipliers form a
    # complex pair, so Liouville fixes their modulus: exp(-2 pi c / omega) over two
    # periods, i.e. exp(-pi c / omega) per forcing period.
    rom = seed_nonlinear_rom(zeta=0.045, current_a=2.0)
    w = 1.75 * rom.omega_n
    st = nonlinear_steady_state(rom, w)
    assert st.method == ("time_march",) and st.stable[0]
    assert st.floquet_max_abs[0] == pytest.approx(np.exp(-np.pi * rom.c_rom / w), rel=1e-6)


def test_nonlinear_force_amplifies_more_than_linearised():
    rom = seed_nonlinear_rom()
    r = np.linspace(0.5, 1.2, 141)
    nl, lin = sweep(rom, r), sweep(rom.linearised(), r)
    ok = nl.stable & lin.stable
    near = ok & (r > 0.75) & (r < 1.0)
    assert np.all(nl.peak_to_peak[near] > lin.peak_to_peak[near])
    assert np.max(nl.peak_to_peak[ok]) > 1.2 * np.max(lin.peak_to_peak[ok])
    # Fig. 2.10: the coupled force exceeds the uncoupled f_0 near resonance, more so nonlinear
    assert np.max(nl.force_peak_to_peak[ok]) > 4 * nl.force_uncoupled_peak_to_peak[0]
    assert np.max(nl.force_peak_to_peak[ok]) > np.max(lin.force_peak_to_peak[ok])
    # a pull-in band near resonance is reported, not hidden
    assert "pull_in" in nl.method
    assert np.all(np.isinf(nl.peak_to_peak[~nl.stable]))


def test_pull_in_from_rest_beyond_the_band():
    # Fig. 2.9's nonlinear ROM: at ratio 0.90 no bounded steady state exists; at 0.95 the
    # continuation finds a stable bounded orbit, yet a start from rest at full current
    # still pulls in (coexisting attractors, docs/reproduction/ch2.md); at 0.98 it does not.
    rom = seed_nonlinear_rom()
    st = sweep(rom, np.array([0.90, 0.95, 0.98]))
    assert st.method == ("pull_in", "harmonic_balance", "harmonic_balance")
    assert not st.stable[0] and st.stable[1] and st.floquet_max_abs[1] < 1.0

    def pulls_in_from_rest(ratio: float) -> bool:
        w = ratio * rom.omega_n

        def rhs(t, z):
            i2 = (rom.current_a * np.cos(0.5 * w * t)) ** 2
            return [z[1], -rom.c_rom * z[1] - rom.k_rom * z[0] + rom.force(z[0], i2)]

        def gap(t, z):
            return 1.0 + rom.alpha * z[0] - 0.02

        gap.terminal = True
        sol = solve_ivp(rhs, (0.0, 60 * 2 * np.pi / w), [0.0, 0.0], method="DOP853",
                        rtol=1e-9, atol=1e-15, events=gap)  # fmt: skip
        return sol.status == 1

    assert pulls_in_from_rest(0.95)
    assert not pulls_in_from_rest(0.98)


def test_linearisation_of_nonlinear_rom_reproduces_eq_2_27():
    alpha, gamma = alpha_gamma_from_linear(SEED_TABLE_2_2.a_f, SEED_TABLE_2_2.a_k)
    assert alpha < 0 < gamma
    assert -2 * alpha * gamma == pytest.approx(SEED_TABLE_2_2.a_f)
    assert 6 * alpha**2 * gamma == pytest.approx(SEED_TABLE_2_2.a_k)
    lin = seed_nonlinear_rom(zeta=0.045, current_a=2.0).linearised()
    ref = seed_linear_rom()
    assert lin.k1 == pytest.approx(ref.k1) and lin.f0v == pytest.approx(ref.f0v)


def test_bad_inputs_raise():
    with pytest.raises(ConfigError):
        LinearROM(k_rom=1.0, c_rom=0.1, k0=0.6, k1=0.5)
    with pytest.raises(ConfigError):
        LinearROM.from_zeta(1.0, -0.1)
    with pytest.raises(ConfigError):
        sweep(seed_linear_rom(), np.array([0.5, -1.0]))
    with pytest.raises(ConfigError):
        linear_steady_state(seed_linear_rom(), np.nan)
    # a fractional step count was truncated without a word (10.7 -> 10 steps)
    with pytest.raises(ConfigError, match=r"steps=10\.7 is outside the valid range"):
        linear_steady_state(seed_linear_rom(), 500.0, steps=10.7)
    with pytest.raises(ConfigError, match="steps=4 is outside the valid range"):
        linear_steady_state(seed_linear_rom(), 500.0, steps=4)
