"""The PowerSplit step (BP1-BP4): ledger, Willis equations and torque balance at every step,
limits, mode choice, registry, and ECMS / DP running unchanged on it."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import dp as dp_module
from baselines._common import action_grid
from baselines.dp import solve_dp
from baselines.ecms import ecms_choose, run_ecms, tune_equivalence
from hevgym import cycles
from hevgym.cycles import DriveCycle
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.physics import machine
from hevgym.physics.ledger import INPUT_TERMS, OUTPUT_TERMS
from hevgym.powertrain import eecvt as E
from hevgym.powertrain.architectures import available_architectures, make_powertrain
from hevgym.powertrain.powersplit import PowerSplit

PRESETS = ("bp1", "bp2", "bp3", "bp4")
N = 3000


@pytest.fixture(scope="module")
def vehicle():
    return preset("midsize-ch4")


@pytest.fixture(scope="module", params=PRESETS)
def pt(request, vehicle):
    return PowerSplit(vehicle, request.param)


def _batch(pt, rng, n=N):
    v0 = rng.uniform(0.0, 35.0, n)
    v0[: n // 20] = 0.0
    dt = rng.choice([0.5, 1.0], n)
    v1 = np.maximum(v0 + rng.uniform(-5.0, 4.0, n) * dt, 0.0)
    v1[: n // 40] = 0.0
    grade = rng.uniform(-0.06, 0.06, n)
    bp = pt.vehicle.battery
    soc = rng.uniform(bp.soc_min, bp.soc_max, n)
    soc[:40], soc[40:80] = bp.soc_min, bp.soc_max
    on, w, t = pt.engine_command(rng.uniform(-1.0, 1.0, n))
    return pt.demand(v0, v1, dt, grade), soc, on, w, t, dt


def test_ledger_closes_to_round_off_every_step(pt):
    r = pt.step(*_batch(pt, np.random.default_rng(2)))
    terms = r.ledger_terms()
    res = sum(terms[k] for k in INPUT_TERMS) - sum(terms[k] for k in OUTPUT_TERMS)
    scale = sum(np.abs(v) for v in terms.values())
    assert np.all(np.abs(res) <= 1e-12 * scale + 1e-9)


def test_willis_and_torque_balance_hold_at_every_step(pt):
    d, soc, on, w, t, dt = _batch(pt, np.random.default_rng(3))
    r, det = pt.step_detail(d, soc, on, w, t, dt)
    for i, sol in enumerate(pt.solutions):
        k = det.mode == i
        if not np.any(k):
            continue
        speeds = sol.speeds(det.output_speed_rad_s[k], r.engine_speed_rad_s[k])
        members = sol.members
        np.testing.assert_allclose(speeds[members.index("mg1")], r.a_speed_rad_s[k], atol=1e-9)
        np.testing.assert_allclose(speeds[members.index("mg2")], r.b_speed_rad_s[k], atol=1e-9)
        np.testing.assert_allclose(speeds[members.index("engine")], r.engine_speed_rad_s[k],
                                   atol=1e-9)  # fmt: skip
        np.testing.assert_allclose(sol.constraint @ speeds, 0.0, atol=1e-9)  # every Willis row
        tau = sol.external_torques(r.engine_torque_nm[k], r.a_torque_nm[k], r.b_torque_nm[k],
                                   det.output_torque_nm[k])  # fmt: skip
        np.testing.assert_allclose(sol.balance_residual(tau), 0.0, atol=1e-8)
    # Ideal gears: engine + MG1 + MG2 mechanical power = power into the final drive.
    gear = r.engine_power_w + r.a_mech_power_w + r.b_mech_power_w
    out = det.output_torque_nm * det.output_speed_rad_s
    np.testing.assert_allclose(gear, out, atol=1e-7 * (1 + np.abs(out).max()))


def test_limits_are_respected_and_flagged(pt):
    d, soc, on, w, t, dt = _batch(pt, np.random.default_rng(4))
    r = pt.step(d, soc, on, w, t, dt)
    v = pt.vehicle
    env_a = machine.max_torque_nm(v.machine_a, r.a_speed_rad_s)
    env_b = machine.max_torque_nm(v.machine_b, r.b_speed_rad_s)
    ok_speed = (r.flags & (E.A_OVERSPEED | E.B_OVERSPEED | E.SHORTFALL)) == 0
    assert np.all(np.abs(r.a_torque_nm)[ok_speed] <= env_a[ok_speed] + 1e-6)
    assert np.all(np.abs(r.b_torque_nm)[ok_speed] <= env_b[ok_speed] + 1e-6)
    eng = v.engine
    assert np.all(r.engine_torque_nm <= E.engine_model.wot_torque_nm(eng, r.engine_speed_rad_s)
                  + 1e-9)  # fmt: skip
    p_dis, p_chg, _ = pt._base.battery_window(soc, dt)
    fine = ok_speed & ((r.flags & E.ENGINE_DERATED) == 0)
    assert np.all(r.battery_power_w[fine] <= p_dis[fine] + 1.0)
    assert np.all(r.battery_power_w[fine] >= -p_chg[fine] - 1.0)
    parked = (d.speed_start_mps == 0.0) & (d.speed_end_mps == 0.0)  # held back uphill
    assert np.all(r.brake_torque_nm[~parked] >= 0.0)
    assert np.all(r.soc[ok_speed] >= v.battery.soc_min - 1e-9)
    assert np.all(r.soc[ok_speed] <= v.battery.soc_max + 1e-9)
    short = (r.flags & E.SHORTFALL) != 0
    assert np.all(r.speed_error_mps[~short] == 0.0)
    assert np.all(r.speed_error_mps[short] >= 0.0)


def test_scalar_step_equals_batch_element(pt):
    d, soc, on, w, t, dt = _batch(pt, np.random.default_rng(5), n=64)
    r = pt.step(d, soc, on, w, t, dt)
    for k in (0, 7, 33, 63):
        dk = type(d)(*(f[k] for f in d))
        rk = pt.step(dk, soc[k], on[k], w[k], t[k], dt[k])
        for name, a, b in zip(r._fields, r, rk, strict=True):
            np.testing.assert_allclose(np.asarray(a)[k], b, rtol=1e-12, atol=1e-9, err_msg=name)


def test_chosen_mode_is_the_cheapest_admissible(pt):
    """Default choice scores no worse than any forced mode (fuel + battery at s = 1)."""
    d, soc, on, w, t, dt = _batch(pt, np.random.default_rng(6), n=400)
    lhv = pt.vehicle.engine.fuel_lhv_j_per_kg

    def score(r):
        over = (r.flags & (E.A_OVERSPEED | E.B_OVERSPEED)) != 0
        return (r.fuel_g + 1e3 * r.energy_battery_j / lhv + 1e4 * np.abs(r.speed_error_mps)
                + 1e4 * over)  # fmt: skip

    best = score(pt.step(d, soc, on, w, t, dt))
    for i, m in enumerate(pt.modes):
        k = on == m.engine_on
        dk = type(d)(*(f[k] for f in d))
        forced = pt.step(dk, soc[k], on[k], w[k], t[k], dt[k], mode=np.full(k.sum(), i))
        eng = pt.vehicle.engine
        w_f = forced.engine_speed_rad_s
        inadmissible = on[k] & ((w_f < eng.idle_speed_rad_s) | (w_f > eng.max_speed_rad_s))
        assert np.all((best[k] <= score(forced) + 1e-9) | inadmissible)


def test_bp1_input_split_relations():
    pt = make_powertrain(preset("midsize-ch4"), "bp1")
    rho = 78 / 30
    d = pt.demand(np.linspace(5, 25, 50), np.linspace(5.5, 25, 50), 1.0)
    on, w, t = pt.engine_command(np.full(50, 0.0))
    r = pt.step(d, 0.55, on, w, t, 1.0)
    k = (r.flags & (E.A_TORQUE_LIMIT | E.ENGINE_DERATED)) == 0
    assert k.sum() > 10
    np.testing.assert_allclose(r.a_torque_nm[k], -r.engine_torque_nm[k] / (1 + rho), rtol=1e-12)
    np.testing.assert_allclose(r.a_speed_rad_s + rho * r.b_speed_rad_s,
                               (1 + rho) * r.engine_speed_rad_s, atol=1e-9)  # fmt: skip
    # Engine off: MG1 unloaded, MG2 alone drives (EV).
    off = pt.step(d, 0.55, False, 0.0, 0.0, 1.0)
    assert np.all(off.a_torque_nm == 0.0) and np.all(off.fuel_g == 0.0)


def test_forced_mode_must_match_the_engine_state(vehicle):
    pt = PowerSplit(vehicle, "bp4")
    d = pt.demand(10.0, 10.5, 1.0)
    with pytest.raises(ConfigError, match="engine"):
        pt.step(d, 0.55, True, 200.0, 50.0, 1.0, mode=pt.architecture.mode_index("ev1"))
    r = pt.step(d, 0.55, True, 200.0, 50.0, 1.0, mode=pt.architecture.mode_index("fixed"))
    w_fixed = pt.solutions[pt.architecture.mode_index("fixed")].speed_coefficients("engine")[0]
    assert float(r.engine_speed_rad_s) == pytest.approx(w_fixed * float(d.shaft_speed_rad_s))
    assert float(r.a_speed_rad_s) == 0.0  # MG A held by C1 + C2


def test_registry(vehicle):
    assert set(available_architectures()) == {"eecvt", *PRESETS}
    assert isinstance(make_powertrain(vehicle), E.EECVT)
    assert make_powertrain(vehicle, "BP3").name == "bp3"
    with pytest.raises(ConfigError, match="available"):
        make_powertrain(vehicle, "bp7")


# --- ECMS and DP drive the power splits unchanged --------------------------------------


def _segment(name: str, n: int) -> DriveCycle:
    c = cycles.load(name)
    return DriveCycle(f"{name}[:{n}]", c.time_s[: n + 1], c.speed_mps[: n + 1])


@pytest.mark.parametrize("arch", PRESETS)
@pytest.mark.parametrize("cycle", ["udds", "hwfet"])
def test_ecms_is_charge_sustaining(vehicle, arch, cycle):
    pt = make_powertrain(vehicle, arch)
    seg = _segment(cycle, 200)
    tr = tune_equivalence(pt, seg, actions=action_grid(21), tol=1e-3)
    assert abs(tr.soc_deviation) <= 1e-3
    assert np.all(np.abs(tr.run.speed_error_mps) < 1e-9)
    best, cost = ecms_choose(pt, pt.demand(10.0, 11.0, 1.0), 0.55, tr.equivalence)
    assert np.isfinite(cost) and -1.0 <= float(best) <= 1.0


@pytest.mark.parametrize("arch", PRESETS)
def test_dp_beats_or_matches_ecms(vehicle, arch):
    """DP minimises fuel plus a price for ending below the start SOC. An ECMS run that ends at
    or above the start is a policy of the same problem with no terminal price, so DP's cost
    must not exceed its fuel, up to the SOC-grid interpolation of the value function (0.5 %)."""
    pt = make_powertrain(vehicle, arch)
    seg = _segment("udds", 60)
    acts = action_grid(11)
    tr = tune_equivalence(pt, seg, actions=acts, tol=1e-3)
    factors = sorted(f for f, dsoc in tr.history if dsoc >= 0) or [tr.equivalence * 1.2]
    run = None
    for f in [*factors[:3], factors[-1] * 1.3]:
        run = run_ecms(pt, seg, f, actions=acts)
        if run.soc_deviation[0] >= 0:
            break
    assert run.soc_deviation[0] >= 0
    sol = solve_dp(pt, seg, n_soc=101, actions=acts, soc_range=(0.545, 0.555))
    assert np.all(np.abs(sol.replay.speed_error_mps) < 1e-9)
    # DP's objective: fuel plus its terminal price of ending below the start (phi = 0 for
    # the ECMS run, which ends at or above it).
    slope = getattr(sol, "terminal_penalty_g_per_soc", dp_module.TERMINAL_PENALTY_G_PER_SOC)
    dp_cost = sol.fuel_g + slope * max(sol.soc_initial - sol.soc_final, 0.0)
    assert dp_cost <= float(run.total_fuel_g[0]) * 1.005


def test_bp3_shifts_to_hi_when_lo_would_overspeed_mg2(vehicle):
    """Lo (3.9) would spin MG2 past its maximum speed at 30 m/s; the choice takes Hi (1.9)."""
    pt = PowerSplit(vehicle, "bp3")
    d = pt.demand(30.0, 30.2, 1.0)
    w_out = float(d.shaft_speed_rad_s)
    assert 3.9 * w_out > vehicle.machine_b.max_speed_rad_s > 1.9 * w_out
    for on, names in ((False, ("ev_lo", "ev_hi")), (True, ("split_lo", "split_hi"))):
        cmd = pt.engine_command(0.2 if on else -1.0)
        r, det = pt.step_detail(d, 0.55, *cmd, 1.0)
        assert pt.modes[int(det.mode)].name == names[1]
        assert float(r.b_speed_rad_s) == pytest.approx(1.9 * w_out)
        assert (int(r.flags) & E.B_OVERSPEED) == 0


@pytest.mark.parametrize("grade", [0.05, -0.05])
def test_a_step_at_rest_is_held_by_the_brakes(pt, grade):
    # As the EECVT (eecvt.held_at_rest): at rest the brakes react the grade, MG2 is not
    # stalled against it, and the brake torque keeps the output's torque balance.
    d = pt.demand(0.0, 0.0, 1.0, grade)
    r = pt.step(d, 0.6, False, 0.0, 0.0, 1.0)
    assert r.b_torque_nm == 0.0 and r.b_elec_power_w == 0.0 and r.a_elec_power_w == 0.0
    assert r.brake_torque_nm == pytest.approx(-float(d.shaft_torque_nm))
    assert int(r.flags) & E.FRICTION_BRAKE and r.speed_error_mps == 0.0
