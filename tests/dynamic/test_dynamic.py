"""Dynamic EECVT: discretisation, rigid limit, ripple cancellation, ledger, fidelity registry."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from hevgym.cycles import DriveCycle
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.physics import engine as engine_model
from hevgym.powertrain import dynamic as dyn
from hevgym.powertrain.dynamic_schedule import Schedule, quasi_static_run

VEH = preset("sedan-ch3")
LINE = engine_model.optimal_line(VEH.engine)


@pytest.fixture(scope="module")
def driving_run(cycle_part):
    """30 s of UDDS driving with the engine charging throughout (SOC below soc_med)."""
    cyc = cycle_part("udds", 20, 30)
    qs = quasi_static_run(VEH, cyc, 0.44)
    assert qs.schedule.engine_on.all()
    r = dyn.run_dynamic(VEH, cyc, qs.schedule, soc_initial=0.44)
    return cyc, qs, r


def test_expm_matches_scipy():
    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 50.0):
        a = rng.normal(size=(12, 12)) * scale
        np.testing.assert_allclose(dyn.expm(a), scipy.linalg.expm(a), rtol=1e-10, atol=1e-12)


def test_blocked_propagation_equals_plain_recursion():
    lm = dyn.LinearModel(VEH, dyn.DynamicConfig())
    phit, _, _, _, powers = lm.discrete(300.0, 400.0, dyn.MODE_DRIVE)
    rng = np.random.default_rng(4)
    x0 = rng.normal(size=(2, dyn.N_STATE))
    g = rng.normal(size=(2, 40, dyn.N_STATE))
    ref = [x0]
    for k in range(40):
        ref.append(ref[-1] @ phit + g[:, k])
    np.testing.assert_allclose(lm.propagate(x0, g, powers), np.stack(ref, axis=1), rtol=1e-9)


def _spin(k: float, t_e=80.0, t_a=-60.0, t_b=100.0, n_int=20):
    """Constant torques on the flexible model from rest; returns (t, w_E, w_d)."""
    cfg = dyn.DynamicConfig(shafts=dyn.ShaftParams(k, k, k), coupling_bin_rad_s=0.0)
    lm = dyn.LinearModel(VEH, cfg)
    g = lm.gains_a
    x = np.zeros((1, dyn.N_STATE))
    ia, ib = t_a / lm.kt_a, t_b / lm.kt_b
    # Start with the currents at their set points (steady PI at rest: v = R i = k_i z).
    x[0, dyn.IA + 1], x[0, dyn.IA + 3] = ia, VEH.machine_a.resistance_ohm * ia / g.ki_ohm_per_s
    x[0, dyn.IB + 1], x[0, dyn.IB + 3] = ib, VEH.machine_b.resistance_ohm * ib / g.ki_ohm_per_s
    u = np.zeros((41, dyn.N_FOH))
    u[:, 0], u[:, 1], u[:, 2] = t_e, ia, ib
    for _ in range(n_int):
        we_a = 4.0 * (x[0, dyn.W_AR] - x[0, dyn.W_AS])
        we_b = 4.0 * x[0, dyn.W_B]
        _, g0, g1, _, powers = lm.discrete(we_a, we_b, dyn.MODE_DRIVE)
        forcing = (u[:-1] @ g0 + (u[1:] - u[:-1]) @ g1)[None]
        x = lm.propagate(x, forcing, powers)[:, -1]
    t = n_int * 0.01
    return t, lm.tor, x[0, dyn.W_E], x[0, dyn.W_D]


def test_stiff_shafts_converge_to_rigid_model():
    """Eq. 3.1 with k1-k3 -> infinity approaches Eq. 3.7 (two lumped inertias)."""
    t_e, t_a, t_b = 80.0, -60.0, 100.0
    errors = []
    for k in (1e4, 1e6, 1e9):
        t, tor, w_e, w_d = _spin(k, t_e, t_a, t_b)
        w_e_rigid = (t_e + t_a) / (tor.i_e + tor.i_ar) * t  # Eq. 3.7
        w_d_rigid = (t_b - t_a) / (tor.i_as + tor.i_b + tor.i_d(dyn.MODE_DRIVE)) * t
        errors.append(max(abs(w_e / w_e_rigid - 1), abs(w_d / w_d_rigid - 1)))
    assert errors[-1] < 2e-3
    assert errors[2] < errors[1] < errors[0]


def test_ripple_cancelled_and_ledger_closes(driving_run):
    _cyc, qs, r = driving_run
    assert r.torque_ripple_reduction >= 0.995
    assert r.ripple_rms_without_nm > 20.0  # the 3-cylinder fluctuation reaches the shaft
    assert r.ledger.residual_fraction < 1e-3
    assert r.n_saturated_intervals == 0
    assert np.max(np.abs(r.steps["speed_error_mps"])) < 0.05
    fq, fd = qs.steps["fuel_g"].sum(), r.steps["fuel_g"].sum()
    assert abs(fd / fq - 1) < 0.01
    assert np.sqrt(np.mean((qs.steps["soc"] - r.steps["soc"]) ** 2)) < 0.005


def test_quasi_static_ripple_loss_books_what_the_dynamic_model_loses(driving_run):
    """``ripple_cancellation_loss`` reproduces the dynamic model's ripple-current losses.

    Same schedule, after the engine's start (step 0 cranks it): the quasi-static model
    without the ripple misses 16 kJ of A and B losses over 29 s of charging; the one that
    books its mean misses about 1 % of that.
    """
    cyc, qs, r = driving_run
    qsr = quasi_static_run(VEH.replace(ripple_cancellation_loss=True), cyc, 0.44)
    assert np.array_equal(qsr.schedule.engine_torque_nm, qs.schedule.engine_torque_nm)

    def losses(steps):
        return float(
            np.sum((steps["energy_machine_a_loss_j"] + steps["energy_machine_b_loss_j"])[1:])
        )

    missed = losses(r.steps) - losses(qs.steps)
    assert missed > 10e3
    assert abs(losses(r.steps) - losses(qsr.steps)) < 0.03 * missed
    soc_rms = np.sqrt(np.mean((qsr.steps["soc"] - r.steps["soc"]) ** 2))
    assert soc_rms < np.sqrt(np.mean((qs.steps["soc"] - r.steps["soc"]) ** 2))


def test_without_cancellation_ripple_reaches_output():
    cyc = DriveCycle("park", np.arange(3.0), np.zeros(3))
    sched = Schedule(np.ones(2, bool), np.full(2, LINE.best_speed_rad_s), np.full(2, 100.0))
    off = dyn.run_dynamic(VEH, cyc, sched, config=dyn.DynamicConfig(cancel_ripple=False))
    assert off.torque_ripple_reduction == pytest.approx(0.0, abs=1e-9)
    on = dyn.run_dynamic(VEH, cyc, sched)
    assert on.torque_ripple_reduction > 0.999
    # B's torque fluctuates against the engine's (Fig. 3.14): strongly anti-correlated.
    tr = on.trace
    keep = tr["time_s"] > 1.0
    fe = np.diff(tr["engine_torque_nm"][keep])
    fb = np.diff(tr["b_torque_nm"][keep])
    assert np.corrcoef(fe, fb)[0, 1] < -0.99


def test_zero_current_machines_produce_zero_torque():
    """Parked, engine off: commands are zero, so the currents and torques stay at zero."""
    cyc = DriveCycle("park", np.arange(3.0), np.zeros(3))
    sched = Schedule(np.zeros(2, bool), np.zeros(2), np.zeros(2))
    r = dyn.run_dynamic(VEH, cyc, sched)
    for key in ("a_torque_nm", "b_torque_nm", "output_torque_nm"):
        assert np.max(np.abs(r.trace[key])) < 1e-9
    assert r.steps["fuel_g"].sum() == 0.0


def test_bad_inputs_raise():
    cyc = DriveCycle("park", np.arange(3.0), np.zeros(3))
    with pytest.raises(ConfigError, match=r"schedule\.engine_on"):
        dyn.run_dynamic(VEH, cyc, Schedule(np.zeros(5, bool), np.zeros(5), np.zeros(5)))
    with pytest.raises(ConfigError, match="multiple"):
        dyn.DynamicConfig(dt_mech_s=3e-4, dt_control_s=1e-2)
    with pytest.raises(ConfigError, match=r"shafts\.k2"):
        dyn.ShaftParams(k2_nm_per_rad=-1.0)
    odd = DriveCycle("odd", np.array([0.0, 0.005, 1.0]), np.zeros(3))
    with pytest.raises(ConfigError, match="dt_control_s"):
        dyn.run_dynamic(VEH, odd, Schedule(np.zeros(2, bool), np.zeros(2), np.zeros(2)))


def test_registered_as_simulate_fidelity(cycle_part):
    sim = pytest.importorskip("hevgym.sim")
    cyc = cycle_part("udds", 0, 30)
    traj = sim.simulate(VEH, cyc, fidelity="dynamic", soc_initial=0.44)
    ref = sim.simulate(VEH, cyc, fidelity="quasi-static", soc_initial=0.44)
    assert traj.fidelity == "dynamic"
    assert set(ref.signals) <= set(traj.signals)
    assert set(traj.ledger.terms_j) == set(ref.ledger.terms_j)
    assert traj.ledger.residual_fraction < 1e-3
    assert 0.995 <= traj.torque_ripple_reduction <= 1.0
    assert abs(traj.fuel_total_g / ref.fuel_total_g - 1) < 0.02
    with pytest.raises(TypeError, match="no_such_option"):
        sim.simulate(VEH, cyc, fidelity="dynamic", no_such_option=1)


def test_saturating_inverter_is_integrated_and_flagged():
    """A low-voltage pack cannot hold A's back-EMF at engine speed: the hexagon saturates."""
    import dataclasses

    weak = VEH.replace(battery=dataclasses.replace(VEH.battery, cells_in_series=8))
    cyc = DriveCycle("park", np.array([0.0, 0.04, 0.08]), np.zeros(3))
    sched = Schedule(np.ones(2, bool), np.full(2, LINE.best_speed_rad_s), np.zeros(2))
    r = dyn.run_dynamic(weak, cyc, sched, soc_initial=0.5)
    assert r.n_saturated_intervals > 0
    assert np.all(np.isfinite(r.trace["a_torque_nm"]))
    assert r.ledger.residual_fraction < 1e-3
    # The engine still spins up (A motors it with whatever voltage is left).
    assert r.steps["engine_speed_rad_s"][-1] > 20.0


def test_substepped_inverter_path_agrees_with_exact_discretisation_when_unsaturated():
    cfg = dyn.DynamicConfig()
    lm = dyn.LinearModel(VEH, cfg)
    x = np.zeros((2, dyn.N_STATE))
    x[:, dyn.W_E] = x[:, dyn.W_AR] = 200.0
    x[:, dyn.IA + 3] = -4.0 * VEH.machine_a.flux_linkage_wb * -200.0 / lm.gains_a.ki_ohm_per_s
    u = np.zeros((2, 41, dyn.N_FOH))
    u[:, :, 0] = 100.0
    u[:, :, 1] = -100.0 / lm.kt_a
    u[:, :, 2] = np.linspace(0.0, 50.0, 41) / lm.kt_b
    we_a = 4.0 * 200.0
    _, g0, g1, _, powers = lm.discrete(we_a, 0.0, dyn.MODE_LOCKED)
    exact = lm.propagate(x, u[:, :-1] @ g0 + (u[:, 1:] - u[:, :-1]) @ g1, powers)
    sub = dyn._saturated_interval(lm, x, u, 0.0, dyn.MODE_LOCKED, we_a, 0.0, 330.0, cfg)
    # The sub-stepped loop (ZOH at ~20 us) misses part of the first 0.25 ms overshoot of
    # the continuous loop and its slow tail; after 2 ms both agree closely.
    for col, scale in ((dyn.IA + 1, 170.0), (dyn.IB + 1, 85.0), (dyn.W_E, 200.0)):
        np.testing.assert_allclose(sub[0, :2, col], exact[0, :2, col], atol=0.04 * scale)
        np.testing.assert_allclose(sub[0, 8:, col], exact[0, 8:, col], atol=3e-3 * scale)


def test_stepper_drives_step_by_step_like_the_whole_cycle_run(driving_run):
    """The per-step API (for environments) follows the trace with the same physics."""
    cyc, qs, whole = driving_run
    st = dyn.DynamicStepper(VEH, soc_initial=0.44, speed_initial_mps=float(cyc.speed_mps[0]))
    s = qs.schedule
    rows = [
        st.step(
            cyc.speed_mps[k], cyc.speed_mps[k + 1], 1.0, s.engine_on[k],
            s.engine_speed_rad_s[k], s.engine_torque_nm[k],
        )
        for k in range(cyc.n_steps)
    ]  # fmt: skip
    # Both follow the trace in straight lines between its samples: the same computation.
    fuel = sum(r["fuel_g"] for r in rows)
    assert fuel == pytest.approx(whole.steps["fuel_g"].sum(), rel=1e-9)
    assert st.soc == pytest.approx(whole.steps["soc"][-1], abs=1e-9)
    assert max(abs(r["speed_error_mps"]) for r in rows) < 0.05
    with pytest.raises(ConfigError, match="dt_s"):
        st.step(5.0, 5.0, 0.015, False, 0.0, 0.0)
