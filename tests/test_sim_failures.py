"""Failure modes of Table 3.5: which combinations move, how, and that the ledger closes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import hevgym
from hevgym import cycles
from hevgym.cycles import DriveCycle
from hevgym.physics import engine as engine_model
from hevgym.physics import short_circuit as sc
from hevgym.powertrain.failures import COMPONENTS, TABLE_3_5, configuration

ALL_FAILURES = [f for k in range(1, 5) for f in itertools.combinations(COMPONENTS, k)]


def _failed_from_key(key):
    return tuple(c for c, ok in zip(COMPONENTS, key, strict=True) if not ok)


def _slice(name, start, n):
    c = cycles.load(name)
    return DriveCycle(
        f"{name}[{start}:{start + n}]",
        c.time_s[start : start + n + 1],
        c.speed_mps[start : start + n + 1],
    )


UDDS_START = _slice("udds", 0, 120)  # rest, then the first launches
HIGHWAY = _slice("hwfet", 100, 120)  # starts at ~20 m/s, above the engine's idle speed


def test_table_lists_ten_combinations_and_five_fail():
    propelled = [f for f in ALL_FAILURES if configuration(f).propelled]
    assert len(propelled) == 10 and len(ALL_FAILURES) - len(propelled) == 5
    assert {tuple(configuration(f).functional) for f in propelled} == set(TABLE_3_5)
    assert configuration(("ice", "b")).locks == ("crankshaft",)
    assert configuration(("a",)).locks == ("beta",)


@pytest.mark.parametrize("failed", [f for f in ALL_FAILURES if not configuration(f).propelled])
def test_outside_table_not_propelled(failed):
    traj = hevgym.simulate("sedan-ch3", UDDS_START, mode="backward", failures=failed)
    s = traj.summary()
    assert s["propelled"] is False and s["fuel_g"] is None and s["distance_m"] is None
    assert "Table 3.5" in s["notes"][0]


@pytest.mark.parametrize("key", sorted(TABLE_3_5))
def test_table_combinations_run_and_close(key):
    failed = _failed_from_key(key)
    for cyc in (UDDS_START, HIGHWAY):
        traj = hevgym.simulate("sedan-ch3", cyc, mode="backward", failures=failed)
        s = traj.summary()
        assert s["propelled"] is True and len(traj) == cyc.n_steps
        assert s["energy_residual_frac"] <= 1e-6
        assert np.all(np.isfinite(traj.speed_mps)) and np.all(traj.speed_mps >= 0)
        if "ice" in failed:  # a failed engine burns no fuel and never runs
            assert s["fuel_g"] == 0.0 and not np.any(traj.engine_on)
        if "battery" in failed:  # no battery: SOC frozen, no bus power
            assert s["soc_final"] == s["soc_initial"] and np.all(traj.battery_power_w == 0)
        if "a" in failed:
            assert np.all(traj.a_torque_nm == 0)
        if "b" in failed:
            assert np.all(traj.b_torque_nm <= 0)  # at most the unpowered rotor's drag
    # On the highway slice every listed combination moves the vehicle.
    assert s["distance_m"] > 0.5 * HIGHWAY.distance_m


def test_engine_alone_cannot_launch_but_drives_at_speed():
    traj = hevgym.simulate("sedan-ch3", UDDS_START, mode="backward", failures="battery,a,b")
    s = traj.summary()
    assert s["distance_m"] == 0.0 and s["max_speed_error_mps"] > 5.0
    assert any("cannot launch" in n for n in s["notes"])
    hw = hevgym.simulate("sedan-ch3", HIGHWAY, mode="backward", failures="battery,a,b")
    h = hw.summary()
    assert h["fuel_g"] > 0 and h["max_speed_error_mps"] < 0.5
    # Lock beta: the engine turns with the shaft.
    on = hw.engine_on.astype(bool)
    np.testing.assert_allclose(hw.engine_speed_rad_s[on], hw.b_speed_rad_s[on])


def test_ev_modes_follow_udds_start():
    for failed in (("ice",), ("ice", "a")):
        s = hevgym.simulate("sedan-ch3", UDDS_START, mode="backward", failures=failed).summary()
        assert s["max_speed_error_mps"] < 1e-9 and s["soc_final"] < s["soc_initial"]
    # ICE locked, B failed: A drives (omega_A = -omega_d) and reacts against the crankshaft.
    traj = hevgym.simulate("sedan-ch3", UDDS_START, mode="backward", failures="ice,b")
    moving = traj.speed_mps > 1
    np.testing.assert_allclose(traj.a_speed_rad_s[moving], -traj.b_speed_rad_s[moving])
    assert traj.summary()["distance_m"] > 0.9 * UDDS_START.distance_m


def test_b_failed_engine_torque_is_output_torque():
    traj = hevgym.simulate("sedan-ch3", HIGHWAY, mode="backward", failures="b")
    on = traj.engine_on.astype(bool) & (traj.brake_torque_nm == 0)
    assert on.any()
    np.testing.assert_allclose(
        traj.engine_torque_nm[on] + traj.b_torque_nm[on], traj.request_nm[on], atol=1e-6
    )


def test_engine_alone_with_trace_reset_moves_on_udds():
    """shortfall="reset": each step restarts from the trace, so the rigidly coupled engine
    drives wherever the trace is above its idle shaft speed and misses the rest."""
    cyc = _slice("udds", 0, 400)
    traj = hevgym.simulate(
        "sedan-ch3", cyc, mode="backward", failures="battery,a,b", shortfall="reset"
    )
    s = traj.summary()
    assert s["propelled"] is True and s["fuel_g"] > 0
    assert 0.3 * cyc.distance_m < s["distance_m"] < cyc.distance_m
    assert s["max_speed_error_mps"] > 1.0 and s["energy_residual_frac"] < 1e-6
    assert any("creep or idle" in n for n in s["notes"])
    np.testing.assert_allclose(traj.speed_start_mps, cyc.speed_mps[:-1])


# --- battery failed, A working (1010, 1011): the launch through A's active short circuit ----


@pytest.fixture(scope="module", params=[("battery",), ("battery", "b")], ids=["1011", "1010"])
def asc_udds(request):
    traj = hevgym.simulate("sedan-ch3", "udds", mode="backward", failures=request.param)
    return request.param, traj


def test_asc_launches_from_rest_on_udds_in_catch_up_mode(asc_udds):
    failed, traj = asc_udds
    s = traj.summary()
    udds = cycles.load("udds")
    assert s["propelled"] is True and len(traj) == udds.n_steps
    assert s["failures"] == list(failed)
    # It moves from the first launch on and covers most of the cycle...
    first = int(np.argmax(udds.speed_mps > 0))
    assert np.all(traj.speed_mps[first : first + 10] > 0)
    assert s["distance_m"] > 0.9 * udds.distance_m
    # ...slower than the trace where the coupling's torque falls short: the speed error.
    assert s["max_speed_error_mps"] > 1.0
    assert s["max_speed_error_mps"] == pytest.approx(float(np.max(np.abs(traj.speed_error_mps))))
    notes = " ".join(s["notes"])
    assert "active short circuit" in notes and "fell short of the trace" in notes
    assert "cannot launch" not in notes
    # No battery: SOC frozen, no bus power, A and B draw nothing.
    assert s["soc_final"] == s["soc_initial"] and np.all(traj.battery_power_w == 0)
    assert np.all(traj.a_elec_power_w == 0) and np.all(traj.b_elec_power_w == 0)


def test_asc_ledger_closes_and_the_slip_power_is_a_loss(asc_udds):
    _, traj = asc_udds
    s = traj.summary()
    v = traj.vehicle
    assert s["energy_residual_frac"] <= 1e-9
    sig = traj.signals
    dt = np.diff(np.concatenate([[traj.cycle.time_s[0]], sig["time_s"]]))
    w_e, t_e = sig["engine_speed_rad_s"], sig["engine_torque_nm"]
    w_a, w_d = sig["a_speed_rad_s"], sig["b_speed_rad_s"]
    # The engine keeps turning at or above idle, within its full load; it burns fuel
    # except when locked to the shaft and motored with fuel cut.
    locked = w_a == 0
    assert np.all(w_e >= v.engine.idle_speed_rad_s - 1e-9)
    assert np.all(t_e <= engine_model.wot_torque_nm(v.engine, w_e) + 1e-9)
    assert np.all(sig["fuel_g"][~locked] > 0) and np.all(sig["fuel_g"][t_e > 0] > 0)
    # Locked: the engine turns with the shaft; else A's slip is the engine's speed over it.
    np.testing.assert_allclose(w_e[locked], w_d[locked])
    np.testing.assert_allclose(w_a[~locked], w_e[~locked] - w_d[~locked])
    # Slipping: A's loss is its short-circuit winding and core loss plus damping (the torque
    # passed is the short circuit's to 1e-9 where it was matched to the request).
    slipping = ~locked & (sig["a_torque_nm"] < -1.0)
    assert slipping.sum() > 100
    st = sc.short_circuit(v.machine_a, w_a[slipping])
    loss = st.copper_loss_w + st.core_loss_w + v.machine_a.damping_nm_s * w_a[slipping] ** 2
    np.testing.assert_allclose(sig["energy_machine_a_loss_j"][slipping] / dt[slipping], loss,
                               rtol=1e-8)  # fmt: skip
    np.testing.assert_allclose(-sig["a_mech_power_w"][slipping], loss, rtol=1e-8)
    # At a stop the inverter is open: the engine idles against A's damping only.
    stop = (traj.speed_mps == 0) & (sig["speed_start_mps"] == 0) & (traj.speed_ref_mps == 0)
    assert stop.sum() > 100
    np.testing.assert_allclose(w_e[stop], v.engine.idle_speed_rad_s)
    np.testing.assert_allclose(sig["a_torque_nm"][stop], -v.machine_a.damping_nm_s * w_a[stop])


@pytest.mark.parametrize("failed", [("battery", "a", "b"), ("battery", "a"), ("a", "b")])
def test_rigidly_coupled_engine_stays_at_rest_in_catch_up_and_moves_with_reset(failed):
    """1000, 1001, 1100: A failed, so nothing lets the engine slip; no clutch exists."""
    udds = cycles.load("udds")
    s = hevgym.simulate("sedan-ch3", udds, mode="backward", failures=failed).summary()
    assert s["propelled"] is True and s["distance_m"] == 0.0 and s["fuel_g"] == 0.0
    assert s["max_speed_error_mps"] == pytest.approx(float(np.max(udds.speed_mps)), rel=1e-3)
    notes = " ".join(s["notes"])
    assert "cannot launch from rest" in notes and "no clutch" in notes
    r = hevgym.simulate(
        "sedan-ch3", udds, mode="backward", failures=failed, shortfall="reset"
    ).summary()
    assert r["propelled"] is True and r["fuel_g"] > 0
    assert 0.9 * udds.distance_m < r["distance_m"] < udds.distance_m
    assert "creep or idle" in " ".join(r["notes"])
