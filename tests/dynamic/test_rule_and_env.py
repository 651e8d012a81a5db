"""Dynamic EECVT under its own rule-based controller, in simulate() and in the Gymnasium env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import hevgym  # noqa: F401  (registers the env ids)
from hevgym import metrics, sim
from hevgym.controllers import rule_based as rb
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.powertrain import dynamic as dyn

VEH = preset("sedan-ch3")


@pytest.fixture(scope="module")
def rule_run(cycle_part):
    """The first 60 s of UDDS at SOC 0.46: EV driving with boost on the hard accelerations."""
    cyc = cycle_part("udds", 0, 60)
    return cyc, dyn.run_dynamic(VEH, cyc, controller="rule", soc_initial=0.46)


def test_rule_controller_decides_from_the_dynamic_state(rule_run):
    cyc, r = rule_run
    s = r.steps
    ctrl = rb.MultiStateController(VEH)
    state = s["state"]
    assert set(np.unique(state)) <= set(rb.STATE_NAMES)
    assert (state == rb.BOOST).any() and (state == rb.EV).any()
    assert np.all(s["soc_mode"] == rb.MODE_NORMAL)
    # Each step's state is Table 3.4's for the speed at its start and the request the driver
    # held over the step before, unless the driver's request inside the step called for
    # boost (then the engine was started mid-step).
    speed0 = np.concatenate([[cyc.speed_mps[0]], s["speed_mps"][:-1]])
    req0 = np.concatenate([[0.0], s["request_nm"][:-1]])
    decided = ctrl.normal_state(speed0, req0)
    assert np.all((state == decided) | (state == rb.BOOST))
    assert (decided != rb.BOOST).sum() > (state != rb.BOOST).sum()  # some boosts mid-step
    # The engine is commanded on exactly in boost (Section 3.2.4: at its best point).
    on = r.schedule.engine_on
    np.testing.assert_array_equal(on, state == rb.BOOST)
    np.testing.assert_allclose(r.schedule.engine_speed_rad_s[on], ctrl.best_point[0])
    assert s["fuel_g"][on].sum() > 0.0
    assert r.ledger.residual_fraction < 1e-3
    assert r.torque_ripple_reduction >= 0.995
    assert np.max(np.abs(s["speed_error_max_mps"])) < 0.1


def test_rule_controller_charges_below_soc_med(cycle_part):
    cyc = cycle_part("udds", 20, 20)
    r = dyn.run_dynamic(VEH, cyc, controller="rule", soc_initial=0.445)
    assert np.all(r.steps["state"] == rb.CHARGING)
    assert np.all(r.steps["soc_mode"] == rb.MODE_CHARGING)
    assert np.all(r.schedule.engine_on)
    assert r.steps["soc"][-1] > 0.445  # the engine charges the battery


def test_simulate_runs_the_controller_or_replays_the_quasi_static_schedule(cycle_part):
    cyc = cycle_part("udds", 0, 30)
    own = sim.simulate(VEH, cyc, fidelity="dynamic", soc_initial=0.46)
    replay = sim.simulate(VEH, cyc, fidelity="dynamic", soc_initial=0.46, engine_schedule="replay")
    ref = sim.simulate(VEH, cyc, soc_initial=0.46)
    assert "inside the dynamic loop" in own.notes[1]
    assert "replayed" in replay.notes[1]
    np.testing.assert_array_equal(replay.signals["state"], ref.signals["state"])
    for t in (own, replay):
        assert set(ref.signals) <= set(t.signals)
        assert t.ledger.residual_fraction < 1e-3
    # Eq. 3.30's eta_d is the parked charging of the run's own model (A reacts the ripple).
    summary, ref_summary = own.summary(), ref.summary()
    booked = VEH.replace(ripple_cancellation_loss=True)
    assert summary["eta_d_g_per_soc"] == metrics.parked_charging(booked)["fuel_per_soc_g"]
    assert summary["eta_d_g_per_soc"] > ref_summary["eta_d_g_per_soc"]
    assert summary["ripple_cancellation_loss"] is None
    assert ref_summary["ripple_cancellation_loss"] is False
    with pytest.raises(ConfigError, match="engine_schedule"):
        sim.simulate(VEH, cyc, fidelity="dynamic", engine_schedule="thermostat")
    with pytest.raises(ConfigError, match="backward"):
        sim.simulate(VEH, cyc, fidelity="dynamic", mode="backward")
    with pytest.raises(ConfigError, match="schedule=None"):
        dyn.run_dynamic(VEH, cyc, own.dynamic_result.schedule, controller="rule")


def test_env_steps_the_dynamic_model_with_the_same_info():
    dyn_env = gym.make("EECVT-UDDS-v0", fidelity="dynamic")
    qs_env = gym.make("EECVT-UDDS-v0")
    dyn_env.reset(seed=1)
    qs_env.reset(seed=1)
    charge = np.array([0.3], dtype=np.float32)  # engine on, charging while driving
    for k in range(30):
        a = charge if k >= 20 else np.array([-1.0], dtype=np.float32)
        i_d = dyn_env.step(a)[4]
        i_q = qs_env.step(a)[4]
        assert set(i_d) == set(i_q)
        assert abs(i_d["speed_mps"] - i_q["speed_mps"]) < 0.05
    assert i_d["engine_on"] and i_d["fuel_g"] > 0.0
    assert dyn_env.unwrapped.soc > dyn_env.unwrapped.soc_initial - 0.01
    # Same engine commands, same trace: the fuel of the charging steps agrees closely
    # (the dynamic engine first has to be cranked).
    assert i_d["fuel_g"] == pytest.approx(i_q["fuel_g"], rel=0.02)
    with pytest.raises(ConfigError, match="vector env"):
        gym.make_vec("EECVT-UDDS-v0", num_envs=2, fidelity="dynamic")
    with pytest.raises(ConfigError, match="architecture"):
        gym.make("EECVT-UDDS-v0", fidelity="dynamic", architecture="bp1")
