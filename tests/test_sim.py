"""Simulation tests: backward == step-by-step, forward tracking (Section 3.4.2), SOC band
(Fig. 3.10-3.11), SOC-corrected vs conventional MPG (Table 3.7), API and errors."""

from __future__ import annotations

import numpy as np
import pytest

import hevgym
from hevgym import cycles, metrics, sim
from hevgym.controllers.rule_based import STATE_NAMES, MultiStateController
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.powertrain.eecvt import EECVT


@pytest.fixture(scope="module")
def sedan():
    return preset("sedan-ch3")


def _stepwise(vehicle, cycle, soc0):
    """Reference: the backward run one scalar step at a time."""
    pt = EECVT(vehicle)
    ctrl = MultiStateController(vehicle)
    mode = ctrl.initial_mode(soc0)
    soc, v_now = soc0, float(cycle.speed_mps[0])
    fuel, socs, states = [], [], []
    for i in range(cycle.n_steps):
        dt = float(cycle.time_s[i + 1] - cycle.time_s[i])
        d = pt.demand(v_now, float(cycle.speed_mps[i + 1]), dt)
        state = int(ctrl.states(mode, d.speed_start_mps, d.shaft_torque_nm))
        on, w, t = ctrl.engine_command(state)
        r = pt.step(d, soc, on, w, t, dt)
        soc, v_now = float(r.soc), float(r.speed_mps)
        mode = int(ctrl.next_mode(mode, soc))
        fuel.append(float(r.fuel_g))
        socs.append(soc)
        states.append(state)
    return np.array(fuel), np.array(socs), np.array(states)


def test_backward_segments_equal_stepwise(sedan, cycle_part):
    """The segmented batch evaluation reproduces the sequential simulation."""
    cyc = cycle_part("udds", 0, 300)
    soc0 = 0.452  # crosses SOC_med early: normal -> charging -> ...
    traj = hevgym.simulate(sedan, cyc, mode="backward", soc_initial=soc0)
    fuel, socs, states = _stepwise(sedan, cyc, soc0)
    assert np.array_equal(traj.state, states)
    np.testing.assert_allclose(traj.fuel_g, fuel, rtol=0, atol=1e-5)
    np.testing.assert_allclose(traj.soc, socs, rtol=0, atol=1e-6)
    assert set(np.unique(traj.soc_mode)) >= {0, 1}


def test_backward_udds_follows_and_closes(sedan):
    traj = hevgym.simulate(sedan, "udds", mode="backward")
    s = traj.summary()
    assert s["max_speed_error_mps"] < 1e-9
    assert s["energy_residual_frac"] < 1e-9
    assert s["distance_m"] == pytest.approx(cycles.load("udds").distance_m, rel=1e-9)
    assert sum(s["time_in_state_s"].values()) == pytest.approx(1369.0)
    assert s["fuel_g"] == pytest.approx(float(np.sum(traj.fuel_g)))
    assert 0.44 <= s["soc_min"] <= s["soc_max"] <= 0.56
    assert s["time_in_state_s"]["battery_charging"] > 0 and s["engine_starts"] > 0
    for key in ("fuel", "battery", "aero", "rolling", "grade", "friction_brake", "engine_loss"):
        assert key in s["energy_j"]


@pytest.mark.parametrize(("name", "limit"), [("udds", 0.2), ("hwfet", 0.2), ("us06", 1.0)])
def test_forward_tracking_and_ledger(sedan, name, limit):
    """Section 3.4.2: max speed error (seed 0.1052 / 0.0975 / 0.8078 m/s)."""
    traj = hevgym.simulate(sedan, name, mode="forward")
    s = traj.summary()
    assert s["max_speed_error_mps"] <= limit
    assert s["energy_residual_frac"] <= 1e-3
    assert s["distance_m"] == pytest.approx(cycles.load(name).distance_m, rel=0.01)
    # Throttle and brake are never both applied within a step on average (Eq. 3.27).
    assert np.all((traj.throttle == 0) | (traj.brake == 0) | (traj.throttle + traj.brake <= 1))


def test_three_hwfet_soc_band(sedan):
    """Fig. 3.10-3.11: three HWFET from SOC 0.55 stay within [0.43, 0.56]."""
    traj = hevgym.simulate(sedan, "hwfet", mode="backward", repeat=3, soc_initial=0.55)
    assert traj.soc.min() >= 0.43 and traj.soc.max() <= 0.56
    # The SOC really cycles through the band (charging entered in each cycle).
    ends = sim.repeat_ends(traj)
    starts = np.concatenate([[0], ends[:-1] + 1])
    for a, b in zip(starts, ends, strict=True):
        assert np.any(traj.state[a : b + 1] == 5)


def test_repeats_split_at_the_same_instants_at_any_step(sedan):
    """The copies end at the same times whatever ``dt_s`` the run was resampled to."""
    native = hevgym.simulate(sedan, "udds", mode="backward", repeat=3)
    t_native = native.time_s[sim.repeat_ends(native)]
    np.testing.assert_array_equal(t_native, [1370.0, 2740.0, 4109.0])  # joins go with the copy
    for dt in (0.5, 2.0):
        traj = hevgym.simulate(sedan, "udds", mode="backward", repeat=3, dt_s=dt)
        ends = sim.repeat_ends(traj)
        np.testing.assert_allclose(traj.time_s[ends], t_native, atol=dt / 2)
    conv = sim.conventional_mpg(sedan, "hwfet", repeats=3, mode="backward", dt_s=0.5)
    assert np.isfinite(conv["mpg_conventional"]) and len(conv["soc_end"]) == 3


def test_corrected_mpg_close_to_conventional(sedan):
    """Table 3.7: SOC-corrected vs charge-balanced MPG (seed: within 2.2 %).

    The seed's pairing (Eq. 3.30 for UDDS's deficit, Eq. 3.31 for HWFET's surplus) agrees
    within 3 % on both. Signed, Eq. 3.30 agrees within 3 % on both; Eq. 3.31 applied to
    UDDS's deficit values it at EV-driving cost, ~17 % below its fuel value, which moves it
    5-7 % from the conventional number (see docs/reproduction/ch3.md).
    """
    for name in ("udds", "hwfet"):
        s = hevgym.simulate(sedan, name, mode="backward").summary()
        conv = sim.conventional_mpg(sedan, name, repeats=6, mode="backward")
        ref = conv["mpg_conventional"]
        assert (s["soc_final"] > s["soc_initial"]) == (name == "hwfet")
        assert abs(s["mpg_soc_corrected"] / ref - 1) < 0.03
        assert abs(s["mpg_soc_corrected_eq330"] / ref - 1) < 0.03
        if name == "hwfet":
            assert abs(s["mpg_soc_corrected_eq331"] / ref - 1) < 0.03
        else:
            assert abs(s["mpg_soc_corrected_eq331"] / ref - 1) < 0.08


def test_cumulative_corrected_series_ends_at_summary(sedan):
    traj = hevgym.simulate(sedan, "hwfet", mode="backward")
    series = traj.corrected_mpg_series("eq330")
    assert series.shape == (len(traj),)
    assert series[-1] == pytest.approx(traj.summary()["mpg_soc_corrected_eq330"])


def test_dataframe_and_signals(sedan, cycle_part):
    traj = hevgym.simulate(sedan, cycle_part("udds", 0, 60), mode="backward")
    df = traj.to_dataframe()
    for col in ("speed_mps", "speed_ref_mps", "soc", "state", "engine_torque_nm",
                "a_elec_power_w", "b_torque_nm", "brake_torque_nm", "fuel_rate_g_s",
                "battery_power_w", "throttle", "brake", "state_name"):  # fmt: skip
        assert col in df.columns
    assert len(df) == 60 and df.index.name == "time_s"
    assert set(df["state_name"]) <= set(STATE_NAMES.values())


def test_errors_and_registry(sedan, cycle_part):
    with pytest.raises(ConfigError, match="fidelity"):
        hevgym.simulate(sedan, "udds", fidelity="warp")
    with pytest.raises(ConfigError, match="mode"):
        hevgym.simulate(sedan, "udds", mode="sideways")
    with pytest.raises(ConfigError, match="failure"):
        hevgym.simulate(sedan, "udds", failures="gearbox")
    with pytest.raises(ConfigError, match="soc_initial"):
        hevgym.simulate(sedan, "udds", soc_initial=0.99)
    with pytest.raises(TypeError):
        hevgym.simulate(sedan, "udds", bogus=1)
    seen = {}

    def runner(spec):
        seen["spec"] = spec
        return sim.run_backward(spec)

    sim.register_fidelity("test-dummy", runner)
    traj = hevgym.simulate(sedan, cycle_part("udds", 0, 30), fidelity="test-dummy", mode="backward")
    assert seen["spec"].dt_s == 1.0 and len(traj) == 30
    assert "test-dummy" in sim.available_fidelities()


def test_dt_resampling(sedan, cycle_part):
    traj = hevgym.simulate(sedan, cycle_part("hwfet", 0, 120), mode="backward", dt_s=2.0)
    assert len(traj) == 60 and traj.dt_s == 2.0
    assert metrics.max_speed_error(traj.speed_ref_mps, traj.speed_mps) < 1e-9


def test_forward_segments_equal_stepwise(sedan, cycle_part):
    """Forward mode: batched segments reproduce the step-by-step resolution."""
    cyc = cycle_part("us06", 0, 150)  # hard launches (boost re-decisions) and a mode change
    kw = {"mode": "forward", "soc_initial": 0.452}
    a = hevgym.simulate(sedan, cyc, **kw)
    b = hevgym.simulate(sedan, cyc, forward_stepwise=True, **kw)
    assert np.array_equal(a.state, b.state)
    np.testing.assert_allclose(a.speed_mps, b.speed_mps, atol=1e-9)
    np.testing.assert_allclose(a.fuel_g, b.fuel_g, atol=1e-5)
    np.testing.assert_allclose(a.soc, b.soc, atol=1e-6)
    assert set(np.unique(a.soc_mode)) >= {0, 1}
