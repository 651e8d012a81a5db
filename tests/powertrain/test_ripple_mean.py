"""The quasi-static booking of the ripple's cancellation loss (``ripple_cancellation_loss``)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from hevgym import cli, sim
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.physics import battery, machine
from hevgym.physics import engine as engine_model
from hevgym.powertrain import EECVT, ripple_mean
from hevgym.powertrain import eecvt as E
from hevgym.powertrain.failures import FailedPowertrain
from tests.powertrain.batches import random_batch, residual_fraction

VEH = preset("sedan-ch3")
VEH_R = VEH.replace(ripple_cancellation_loss=True)
PACK = battery.pack_values(VEH.battery, 0.55)


def _mean(t_e, t_a, w_a, t_b, w_d, b_carries=True, vehicle=VEH, n_phases=ripple_mean.N_PHASES):
    return ripple_mean.period_mean(
        vehicle, True, b_carries, t_e, t_a, w_a, t_b, w_d, 0.55, PACK, n_phases=n_phases
    )


def test_each_machine_adds_the_quadratic_loss_of_the_ripple_current():
    """Mean torques beyond the ripple's peak keep every power's sign: only i^2 losses grow."""
    t_e, w_a, t_b, w_d = 110.0, 150.0, 100.0, 80.0
    r_rms = float(engine_model.torque_ripple_rms_nm(VEH.engine, t_e))
    assert r_rms == pytest.approx(130.0 * np.hypot(0.35, 0.15) / np.sqrt(2.0))
    p_ea, p_eb, _ = _mean(t_e, -t_e, w_a, t_b, w_d)
    for m, t, w, p in ((VEH.machine_a, -t_e, w_a, p_ea), (VEH.machine_b, t_b, w_d, p_eb)):
        a, _ = machine.bus_power_coefficients(m, w)
        extra = float(p) - float(machine.electrical_power_w(m, t, w))
        assert extra == pytest.approx(float(a) * r_rms**2, rel=1e-10)


def test_penalty_grows_where_the_ripple_reverses_b_and_the_samples_converge():
    """At zero mean torque B's Eq. 3.22 penalty charges eta_p |omega| mean|r|."""
    w_d = 80.0
    fine = _mean(110.0, -110.0, 150.0, 0.0, w_d, n_phases=100_000)
    coarse = _mean(110.0, -110.0, 150.0, 0.0, w_d)
    a, _ = machine.bus_power_coefficients(VEH.machine_b, w_d)
    r = engine_model.torque_ripple_nm(
        VEH.engine, 110.0, ripple_mean._crank_angles(VEH.engine, 100_000)
    )
    expected = (
        float(a) * np.mean(r * r)
        + VEH.machine_b.efficiency_penalty * w_d * np.mean(np.abs(r))
        + float(machine.electrical_power_w(VEH.machine_b, 0.0, w_d))
    )
    assert float(fine[1]) == pytest.approx(expected, rel=1e-9)
    assert float(coarse[1]) == pytest.approx(float(fine[1]), rel=2e-4)
    assert float(coarse[2].loss_w) == pytest.approx(float(fine[2].loss_w), rel=2e-5)


def test_battery_books_the_ripple_power_the_machines_return():
    """The bus sees -r omega_E: the mean current exceeds the mean power's (Eq. 3.26 convex)."""
    p_ea, p_eb, batt = _mean(110.0, -110.0, 150.0, 30.0, 45.0)
    p_bus = float(p_ea + p_eb)
    plain = battery.solve(VEH.battery, 0.55, p_bus, PACK)
    assert float(batt.loss_w) > 1.2 * float(plain.loss_w)
    assert float(batt.current_a) > float(plain.current_a)
    assert float(batt.chemical_power_w - batt.loss_w) == pytest.approx(p_bus, rel=1e-12)


def test_parked_b_carries_no_ripple_and_no_ripple_costs_nothing():
    p_ea, p_eb, _ = _mean(110.0, -110.0, 195.0, 0.0, 0.0, b_carries=False)
    assert float(p_eb) == float(machine.electrical_power_w(VEH.machine_b, 0.0, 0.0))
    assert float(p_ea) > float(machine.electrical_power_w(VEH.machine_a, -110.0, 195.0)) + 100.0
    calm = VEH.replace(
        engine=dataclasses.replace(
            VEH.engine, ripple_first_fraction=0.0, ripple_second_fraction=0.0
        )
    )
    p_ea, p_eb, _ = _mean(110.0, -110.0, 150.0, 30.0, 45.0, vehicle=calm)
    assert float(p_ea) == pytest.approx(
        float(machine.electrical_power_w(VEH.machine_a, -110.0, 150.0)), rel=1e-14
    )
    assert float(p_eb) == pytest.approx(
        float(machine.electrical_power_w(VEH.machine_b, 30.0, 45.0)), rel=1e-14
    )


@pytest.mark.parametrize("name", ["sedan-ch3", "midsize-ch4", "light-ch5", "heavy-ch5"])
def test_step_books_the_loss_keeps_the_window_and_closes_the_ledger(name):
    plain_pt = EECVT(preset(name))
    pt = EECVT(preset(name).replace(ripple_cancellation_loss=True))
    d, soc, on, w, t, dt = random_batch(pt, np.random.default_rng(3))
    r = pt.step(d, soc, on, w, t, dt)
    r0 = plain_pt.step(d, soc, on, w, t, dt)
    frac, _ = residual_fraction(r)
    assert frac.max() < 1e-9
    # Nothing changes where the engine does not fire.
    off = ~r.engine_on
    for field in r._fields:
        assert np.array_equal(getattr(r, field)[off], getattr(r0, field)[off]), field
    # At the same operating point (the window did not bind) both machines lose more.
    same = (r.engine_torque_nm == r0.engine_torque_nm) & (r.b_torque_nm == r0.b_torque_nm)
    running = r.engine_on & same
    assert running.sum() > 400
    for term in ("energy_machine_a_loss_j", "energy_machine_b_loss_j"):
        assert np.all(getattr(r, term)[running] >= getattr(r0, term)[running]), term
    extra_w = (r.energy_machine_a_loss_j - r0.energy_machine_a_loss_j)[running] / dt[running]
    assert np.median(extra_w) > 30.0
    # The battery window holds with the loss drawn from it (to the change of the loss between
    # the step's two resolutions), the SOC window to 1e-5.
    bp = pt.vehicle.battery
    p_dis, p_chg = battery.power_limits_w(bp, soc)
    exempt = r.engine_on & (r.a_elec_power_w > 0) & (r.b_speed_rad_s == 0)  # see test_eecvt
    ok = ~exempt
    assert np.all(r.battery_power_w[ok] <= p_dis[ok] * (1 + 1e-6) + 1.0)
    assert np.all(r.battery_power_w[ok] >= -p_chg[ok] * (1 + 1e-6) - 1.0)
    assert np.all(r.soc[ok] >= bp.soc_min - 1e-5) and np.all(r.soc[ok] <= bp.soc_max + 1e-5)
    beyond = (r.flags & E.RIPPLE_BEYOND_PACK) != 0
    assert np.all(r.engine_on[beyond])
    # One value gives its batch element bit for bit.
    for k in range(0, d.speed_end_mps.size, 211):
        dk = pt.demand(float(d.speed_start_mps[k]), float(d.speed_end_mps[k]), float(dt[k]),
                       float(d.grade[k]), float(d.drag_reduction[k]))  # fmt: skip
        rk = pt.step(dk, float(soc[k]), bool(on[k]), float(w[k]), float(t[k]), float(dt[k]))
        for field in r._fields:
            assert np.array_equal(np.asarray(getattr(rk, field)), getattr(r, field)[k]), field


def test_simulate_books_it_and_the_failure_modes_refuse_it(cycle_part, tmp_path):
    cyc = cycle_part("udds", 0, 300)
    plain = sim.simulate(VEH, cyc, soc_initial=0.44).summary()
    booked = sim.simulate(VEH_R, cyc, soc_initial=0.44).summary()
    assert booked["ripple_cancellation_loss"] is True and plain["ripple_cancellation_loss"] is False
    assert booked["energy_residual_frac"] < 1e-9
    assert booked["energy_j"]["machine_a_loss"] > plain["energy_j"]["machine_a_loss"] + 20e3
    assert booked["mpg_soc_corrected_eq330"] < plain["mpg_soc_corrected_eq330"]
    with pytest.raises(ConfigError, match="ripple_cancellation_loss"):
        FailedPowertrain(VEH_R, ("battery",))
    path = tmp_path / "r.json"
    csv = cyc.to_csv(tmp_path / "c.csv")
    assert cli.main(["simulate", "--cycle-file", str(csv), "--ripple-loss", "--soc-initial",
                     "0.44", "--json", str(path)]) == 0  # fmt: skip
    data = json.loads(path.read_text())
    assert data["ripple_cancellation_loss"] is True
    assert data["fuel_g"] == pytest.approx(booked["fuel_g"], rel=1e-12)


def test_ecms_steps_afresh_and_power_splits_refuse_it(cycle_part):
    """ECMS's reuse of reference steps assumes the battery responds to the mean bus power."""
    from baselines.ecms import run_ecms
    from hevgym.powertrain.architectures import make_powertrain

    cyc = cycle_part("udds", 0, 120)
    pt = EECVT(VEH_R)
    factors = np.array([2.8, 3.1])
    seq = run_ecms(pt, cyc, equivalence=factors, method="sequential")
    rel = run_ecms(pt, cyc, equivalence=factors, method="relaxation")
    np.testing.assert_array_equal(rel.actions, seq.actions)
    np.testing.assert_allclose(rel.soc, seq.soc, rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match="ripple_cancellation_loss"):
        make_powertrain(VEH_R, "bp1")
