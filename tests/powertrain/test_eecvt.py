"""The quasi-static EECVT step: energy ledger, Table 3.1 modes, limits and the action map."""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.params import available_presets, preset
from hevgym.physics import battery, engine, machine
from hevgym.physics.ledger import EnergyLedger
from hevgym.powertrain import EECVT, decode_flags
from hevgym.powertrain import eecvt as E
from tests.powertrain.batches import random_batch, residual_fraction


@pytest.fixture(scope="module", params=available_presets())
def pt(request):
    return EECVT(preset(request.param))


def test_ledger_closes_every_step(pt):
    rng = np.random.default_rng(1)
    d, soc, on, w, t, dt = random_batch(pt, rng)
    r = pt.step(d, soc, on, w, t, dt)
    frac, scale = residual_fraction(r)
    idle = scale == 0  # parked with the engine off: nothing moves, every term is exactly 0
    assert np.all(~r.engine_on[idle] & (d.speed_start_mps[idle] == 0) & (r.speed_mps[idle] == 0))
    assert frac.max() < 1e-9, decode_flags(r.flags[np.argmax(frac)])
    # Every loss dissipates.
    for name in ("engine_loss", "machine_a_loss", "machine_b_loss", "battery_loss",
                 "final_drive_loss", "friction_brake"):  # fmt: skip
        assert np.all(r.ledger_terms()[name] >= -1e-9 * scale), name
    # The ledger type agrees with the per-step sums.
    ledger = EnergyLedger.from_terms(r.ledger_terms())
    assert ledger.residual_fraction < 1e-9


def test_step_outputs_are_finite_and_battery_never_infeasible(pt):
    rng = np.random.default_rng(2)
    d, soc, on, w, t, dt = random_batch(pt, rng)
    with np.errstate(all="raise"):
        r = pt.step(d, soc, on, w, t, dt)
    for name, value in r._asdict().items():
        assert np.all(np.isfinite(value)), name
    bp = pt.vehicle.battery
    state = battery.solve(bp, soc, r.battery_power_w)
    assert not state.infeasible.any()


def test_limits_hold(pt):
    rng = np.random.default_rng(3)
    d, soc, on, w, t, dt = random_batch(pt, rng)
    r = pt.step(d, soc, on, w, t, dt)
    v = pt.vehicle
    tol = 1e-9
    # Machine envelopes.
    b_env = machine.max_torque_nm(v.machine_b, r.b_speed_rad_s)
    assert np.all(np.abs(r.b_torque_nm) <= b_env * (1 + tol) + 1e-6)
    a_env = machine.max_torque_nm(v.machine_a, r.a_speed_rad_s)
    assert np.all(np.abs(r.a_torque_nm) <= a_env * (1 + tol) + 1e-6)
    # Engine envelope.
    eng = v.engine
    running = r.engine_on
    assert np.all(r.engine_speed_rad_s[running] >= eng.idle_speed_rad_s)
    assert np.all(r.engine_speed_rad_s[running] <= eng.max_speed_rad_s)
    wot = engine.wot_torque_nm(eng, r.engine_speed_rad_s)
    assert np.all((r.engine_torque_nm >= 0) & (r.engine_torque_nm <= wot + tol))
    # Battery: BMS power window and SOC window. Known exception: at a standstill with the
    # engine on at (almost) zero torque, A's no-load loss at the engine speed is drawn from
    # the battery and nothing can cover it if the pack is at its floor (a command the shared
    # action mapping never gives: its lowest "on" power is the line's idle-speed point).
    bp = v.battery
    p_dis, p_chg = battery.power_limits_w(bp, soc)
    exempt = running & (r.a_elec_power_w > 0) & (r.b_speed_rad_s == 0)
    assert exempt.mean() < 0.01
    ok = ~exempt
    assert np.all(r.battery_power_w[ok] <= p_dis[ok] * (1 + 1e-6) + 1e-3)
    assert np.all(r.battery_power_w[ok] >= -p_chg[ok] * (1 + 1e-6) - 1e-3)
    assert np.all(r.soc[ok] >= bp.soc_min - 1e-9) and np.all(r.soc[ok] <= bp.soc_max + 1e-9)
    assert np.all(r.battery_current_a[ok] <= bp.max_discharge_current_a * (1 + 1e-6))
    assert np.all(-r.battery_current_a[ok] <= bp.max_charge_current_a * (1 + 1e-6))
    # Brakes only brake (a vehicle held at rest on an uphill is held back by them, T_brk < 0:
    # see held_at_rest); the achieved speed never exceeds the target.
    parked = (d.speed_start_mps == 0) & (d.speed_end_mps == 0)
    assert np.all(r.brake_torque_nm[~parked] >= 0)
    assert np.all(r.speed_error_mps >= -1e-12)
    # Flags are consistent with what happened.
    fb = (r.flags & E.FRICTION_BRAKE) != 0
    np.testing.assert_array_equal(fb, r.brake_torque_nm != 0)
    short = (r.flags & E.SHORTFALL) != 0
    assert np.all(r.speed_error_mps[~short] == 0.0)
    # (A vehicle parked on a hill is held by the brakes: flagged, no error.)
    assert np.all(r.speed_error_mps[short & ~parked] > 0.0)
    clipped = (r.flags & E.ENGINE_CLIPPED) != 0
    assert not np.any(clipped & ~running)
    wot_cmd = engine.wot_torque_nm(eng, w)
    inside = (w >= eng.idle_speed_rad_s) & (w <= eng.max_speed_rad_s) & (t >= 0) & (t <= wot_cmd)
    outside = (w < eng.idle_speed_rad_s - 1e-6) | (w > eng.max_speed_rad_s + 1e-6) | (t < -1e-6)
    assert not np.any(clipped & running & inside)
    assert np.all(clipped[running & outside])


def test_engine_off_burns_no_fuel(pt):
    rng = np.random.default_rng(4)
    d, soc, _, w, t, dt = random_batch(pt, rng)
    r = pt.step(d, soc, False, w, t, dt)
    np.testing.assert_array_equal(r.fuel_g, 0.0)
    np.testing.assert_array_equal(r.energy_fuel_j, 0.0)
    np.testing.assert_array_equal(r.engine_torque_nm, 0.0)
    np.testing.assert_array_equal(r.a_torque_nm, 0.0)
    assert not r.engine_on.any()


def test_engine_on_burns_fuel():
    pt = EECVT(preset("sedan-ch3"))
    d = pt.demand(15.0, 15.0, 1.0)
    on, w, t = pt.engine_command(0.0)
    r = pt.step(d, 0.5, on, w, t, 1.0)
    expected = engine.fuel_rate_g_s(pt.vehicle.engine, r.engine_torque_nm, w)
    assert float(r.fuel_g) == pytest.approx(float(expected), rel=1e-12) and float(r.fuel_g) > 0


# --- Table 3.1 operating modes --------------------------------------------------------------


def _mode(r):
    def role(p):
        return np.where(p > 0, "motor", np.where(p < 0, "generator", "off"))

    ice = np.where(r.engine_on, "on", "off")
    return list(zip(ice.ravel(), role(r.a_mech_power_w).ravel(),
                    role(r.b_mech_power_w).ravel(), strict=True))  # fmt: skip


@pytest.mark.parametrize(
    ("mode", "v0", "v1", "on", "engine_speed", "engine_torque"),
    [
        (("off", "off", "motor"), 10.0, 11.0, False, 0.0, 0.0),  # EV acceleration
        (("off", "off", "generator"), 10.0, 9.0, False, 0.0, 0.0),  # EV regeneration
        # High speed (shaft faster than the engine): A motors.
        (("on", "motor", "motor"), 30.0, 31.0, True, 150.0, 100.0),  # power boost
        (("on", "motor", "generator"), 30.0, 30.0, True, 150.0, 100.0),  # charging
        # Low speed (engine faster than the shaft): A generates.
        (("on", "generator", "motor"), 5.0, 6.0, True, 250.0, 100.0),  # power boost
        (("on", "generator", "generator"), 5.0, 5.0, True, 250.0, 100.0),  # charging
    ],
)
def test_table_3_1_modes_reachable(mode, v0, v1, on, engine_speed, engine_torque):
    pt = EECVT(preset("sedan-ch3"))
    d = pt.demand(v0, v1, 1.0)
    r = pt.step(d, 0.55, on, engine_speed, engine_torque, 1.0)
    assert _mode(r) == [mode]
    assert float(r.speed_error_mps) == 0.0
    # The powertrain equations of Eq. 3.7 in the engine's steady state.
    assert float(r.a_torque_nm) == -float(r.engine_torque_nm)
    assert float(r.a_speed_rad_s) == pytest.approx(float(r.engine_speed_rad_s - r.b_speed_rad_s))
    assert float(r.b_torque_nm + r.engine_torque_nm - r.brake_torque_nm) == pytest.approx(
        float(d.shaft_torque_nm), rel=1e-12, abs=1e-9
    )
    assert float(r.engine_torque_nm) == (engine_torque if on else 0.0)  # no limit bound


def test_all_modes_appear_in_arandom_batch():
    pt = EECVT(preset("sedan-ch3"))
    d, soc, on, w, t, dt = random_batch(pt, np.random.default_rng(5))
    modes = set(_mode(pt.step(d, soc, on, w, t, dt)))
    for a in ("motor", "generator"):
        for b in ("motor", "generator"):
            assert ("on", a, b) in modes
    assert ("off", "off", "motor") in modes and ("off", "off", "generator") in modes


# --- limits bind and are flagged ------------------------------------------------------------


def test_shortfall_gives_positive_speed_error_and_ledger_closes():
    pt = EECVT(preset("sedan-ch3"))
    d = pt.demand(np.array([0.0, 10.0, 30.0]), np.array([10.0, 20.0, 38.0]), 1.0)
    r = pt.step(d, 0.55, False, 0.0, 0.0, 1.0)
    assert np.all((r.flags & E.SHORTFALL) != 0)
    assert np.all((r.flags & E.B_TORQUE_LIMIT) != 0)
    assert np.all(r.speed_error_mps > 0)
    np.testing.assert_allclose(r.speed_mps + r.speed_error_mps, d.speed_end_mps)
    # B delivers its envelope (or the battery's limit) and the vehicle accelerates with it.
    b_env = machine.max_torque_nm(pt.vehicle.machine_b, r.b_speed_rad_s)
    assert np.all(r.b_torque_nm <= b_env * (1 + 1e-9))
    assert np.all(r.speed_mps > d.speed_start_mps)
    frac, _ = residual_fraction(r)
    assert frac.max() < 1e-9


def test_unmet_torque_is_zero_within_reach_and_positive_beyond_the_speed_reached():
    """EECVT.unmet_torque is the shortfall resolution's own test: within round-off of zero at
    the speed a short step reaches and at any demand within reach, positive at the trace's
    demand of a short step and at every speed above the one it reaches."""
    from hevgym.design.space import latin_hypercube, vehicle_for_design

    rng = np.random.default_rng(3)
    pt = EECVT(vehicle_for_design(latin_hypercube(240, 0)[3]))
    n = 4000
    v0 = rng.uniform(0.0, 25.0, n)
    v1 = np.maximum(v0 + rng.uniform(-2.0, 3.5, n), 0.0)
    soc = rng.uniform(0.45, 0.75, n)
    act = rng.uniform(-1.0, 1.0, n)
    on, w, t = pt.engine_command(act)
    d = pt.demand(v0, v1, 1.0)
    r = pt.step(d, soc, on, w, t, 1.0)
    short = (r.flags & E.SHORTFALL) != 0
    assert 200 < np.count_nonzero(short) < n - 200
    unmet = pt.unmet_torque(d, soc, on, w, t, 1.0)
    assert np.all(unmet[short] > 1e-6)
    assert np.all(np.abs(unmet[~short]) <= 1e-6)
    v0s, sos, ons, ws, ts = (x[short] for x in (v0, soc, on, w, t))
    reached = pt.demand(v0s, r.speed_mps[short], 1.0)
    at = pt.unmet_torque(reached, sos, ons, ws, ts, 1.0)
    assert np.all(at <= 1e-6 * (1.0 + np.abs(reached.shaft_torque_nm)))
    for dv in (1e-4, 1e-3, 1e-2, 0.1):
        faster = np.minimum(r.speed_mps[short] + dv, v1[short])
        beyond = faster > r.speed_mps[short]
        df = pt.demand(v0s[beyond], faster[beyond], 1.0)
        assert np.all(
            pt.unmet_torque(df, sos[beyond], ons[beyond], ws[beyond], ts[beyond], 1.0) > 1e-6
        )


def test_battery_discharge_and_soc_window_limits_flagged():
    pt = EECVT(preset("sedan-ch3"))
    bp = pt.vehicle.battery
    d = pt.demand(20.0, 22.0, 1.0)
    # SOC just above the floor: the window allows only a sliver of charge to be drawn.
    soc = bp.soc_min + 1e-6
    r = pt.step(d, soc, False, 0.0, 0.0, 1.0)
    flags = decode_flags(int(r.flags))
    assert "battery_discharge_limit" in flags and "soc_window" in flags and "shortfall" in flags
    assert float(r.soc) >= bp.soc_min - 1e-15
    # It draws what it may: the sliver, to the resolution of the speed bisection.
    assert float(r.soc) < bp.soc_min + 0.05e-6
    assert float(r.battery_power_w) > 0


def test_battery_charge_limit_with_friction_brakes():
    pt = EECVT(preset("sedan-ch3"))
    bp = pt.vehicle.battery
    d = pt.demand(25.0, 20.0, 1.0)  # hard braking
    r = pt.step(d, bp.soc_max - 1e-6, False, 0.0, 0.0, 1.0)
    flags = decode_flags(int(r.flags))
    assert "battery_charge_limit" in flags and "friction_brake" in flags
    assert float(r.soc) <= bp.soc_max + 1e-15
    assert float(r.speed_error_mps) == 0.0  # brakes always manage to slow down
    r_free = pt.step(d, 0.5, False, 0.0, 0.0, 1.0)
    assert float(r_free.brake_power_w) < float(r.brake_power_w)


def test_engine_derated_only_when_the_battery_cannot_absorb():
    """Derating is the BMS's request: the charge limit binds after it."""
    pt = EECVT(preset("sedan-ch3"))
    bp = pt.vehicle.battery
    d = pt.demand(15.0, 15.0, 1.0)
    r = pt.step(d, bp.soc_max - 1e-5, True, 300.0, 120.0, 1.0)
    assert "engine_derated" in decode_flags(int(r.flags))
    assert float(r.engine_torque_nm) < 120.0
    window = pt.battery_window(np.asarray(bp.soc_max - 1e-5), np.asarray(1.0))
    assert float(r.battery_power_w) == pytest.approx(-float(window[1]), rel=1e-6)


def _derate_cases(pt: EECVT, monkeypatch, seeds=range(3)):
    """(hi, sub, shaft) of every engine derate the steps of random batches ask for."""
    seen = []
    derate = EECVT._derate_engine

    def record(self, hi, sub, shaft, b_side=None):
        seen.append((hi.copy(), [x.copy() for x in sub], shaft.copy()))
        return derate(self, hi, sub, shaft, b_side)

    monkeypatch.setattr(EECVT, "_derate_engine", record)
    for seed in seeds:
        pt.step(*random_batch(pt, np.random.default_rng(seed), 8000))
    monkeypatch.undo()
    hi = np.concatenate([c[0] for c in seen])
    sub = [np.concatenate([c[1][i] for c in seen]) for i in range(4)]
    return hi, sub, np.concatenate([c[2] for c in seen])


def test_analytic_engine_derate_agrees_with_the_bisection(pt, monkeypatch):
    """The closed-form derate (roots of the bus-power quadratics) lands where 30 steps of
    bisection on the same test do, on every kind of boundary, and rarely needs them."""
    hi, sub, shaft = _derate_cases(pt, monkeypatch)
    calls = []
    bisect = EECVT._bisect_derate

    def counted(self, lo, hi_, sub_, shaft_, iterations=30):
        calls.append(lo.size)
        return bisect(self, lo, hi_, sub_, shaft_, iterations)

    monkeypatch.setattr(EECVT, "_bisect_derate", counted)
    t = pt._derate_engine(hi, sub, shaft)
    monkeypatch.undo()
    ref = pt._bisect_derate(np.zeros(hi.size), hi, sub, shaft)
    assert hi.size > 1000
    np.testing.assert_array_less(np.abs(t - ref), hi * 2.0**-30 + 1e-300)
    assert sum(calls) <= 0.01 * hi.size  # the quadratics describe (almost) every case
    # Every kind of boundary appears: B motoring (u >= 0) and generating, B's envelope, the
    # charge limit ceasing to bind, and a full derate to zero.
    w_d = sub[0]
    u = shaft - t
    t_env = machine.max_torque_nm(pt.vehicle.machine_b, w_d)
    assert np.any((u >= 0.0) & (t > 0.0)) and np.any((u < 0.0) & (t > 0.0))
    assert np.any(np.abs(u + t_env) < 1e-6 * t_env)
    mb = pt.vehicle.machine_b
    p_ea = machine.electrical_power_w(pt.vehicle.machine_a, -t, sub[1])
    _, binds = pt._b_charge_bound(w_d, p_ea, sub[3], machine.electrical_power_w(mb, 0.0, w_d))
    assert np.any(~binds & (t > 0.0))
    assert np.any(t == 0.0)


def test_one_element_derate_equals_its_batch_element(pt, monkeypatch):
    """A single element's derate runs its checks lazily (the candidate's tests first, the
    smallest midpoint only where they do not confirm it): it returns the batch's
    torque bit for bit, for results of zero, of the checked candidate and of the
    bisection (a ceiling below the boundary, where the candidate is out of range), and
    B's charge-limit bound at the result exactly as the test gives it there."""
    hi, sub, shaft = _derate_cases(pt, monkeypatch)
    t_batch = pt._derate_engine(hi, sub, shaft)
    # Ceilings below the boundary: nothing binds below them, the bisection finds ~hi.
    k = np.flatnonzero(t_batch > 1.0)[:50]
    hi_low = 0.5 * t_batch[k]
    t_low = pt._derate_engine(hi_low, [x[k] for x in sub], shaft[k])
    cases = [(hi, sub, shaft, t_batch), (hi_low, [x[k] for x in sub], shaft[k], t_low)]
    kinds = set()
    for h, s, sh, ref in cases:
        for i in range(h.size):
            si = [float(x[i]) for x in s]  # a single element's numbers, as the step has them
            t, at_t = pt._derate(float(h[i]), si, float(sh[i]))
            assert type(t) is float and t == ref[i], (i, t, ref[i])
            if at_t is None:
                kinds.add("zero" if t == 0.0 else "bisection")
                continue
            kinds.add("candidate")
            b_side = pt._b_side(si[0])
            ok, *want = pt._derate_test(t, si, float(sh[i]), b_side[0], b_side[1], b_side[2])
            assert ok and [type(x) for x in at_t] == [type(x) for x in want]
            assert all(x == y for x, y in zip(at_t, want, strict=True))
    assert kinds == {"zero", "candidate", "bisection"}


def test_batch_derate_with_b_terms_given_equals_its_own(pt, monkeypatch):
    """The step hands the derate B's terms at the derated elements' shaft speeds (a subset
    of the batch's): the torques are those the derate gets forming them itself, bit for
    bit, and each element's is its single-element derate's (whose smallest-midpoint test
    runs only where the candidate is not confirmed, as the batch's now does)."""
    hi, sub, shaft = _derate_cases(pt, monkeypatch)
    own = pt._derate_engine(hi, sub, shaft)
    b_side = pt._b_side(sub[0])
    given = pt._derate_engine(hi, sub, shaft, b_side)
    np.testing.assert_array_equal(given, own)
    for i in range(0, hi.size, 7):
        t, _ = pt._derate(float(hi[i]), [float(x[i]) for x in sub], float(shaft[i]))
        assert t == own[i]
    assert np.any(own == 0.0) and np.any(own > 0.0)


def test_lazy_derate_test_equals_the_full_one(pt, monkeypatch):
    """The single-element derate test skips B's bus power where B's torque already leaves
    room; its verdict is the full test's on both sides of every boundary."""
    hi, sub, shaft = _derate_cases(pt, monkeypatch)
    t_batch = pt._derate_engine(hi, sub, shaft)
    verdicts = set()
    for i in range(0, hi.size, 3):
        si = [x[i] for x in sub]
        b_side = pt._b_side(si[0])
        for mid in (t_batch[i], t_batch[i] + 4e-10 * hi[i], hi[i] * 2.0**-30, hi[i]):
            full = bool(pt._derate_ok(mid, si, shaft[i], *b_side))
            assert pt._derate_ok_one(mid, si, shaft[i], *b_side) is full
            verdicts.add(full)
    assert verdicts == {True, False}


def test_parked_charging_is_not_derated():
    """Table 3.1 'battery charging low speed' at a standstill: A generates the engine's
    power while B (or the brake) holds the shaft; nothing forces the engine to derate."""
    pt = EECVT(preset("sedan-ch3"))
    line = pt.optimal_line
    d = pt.demand(0.0, 0.0, 1.0)
    r = pt.step(d, 0.5, True, line.best_speed_rad_s, line.best_torque_nm, 1.0)
    assert "engine_derated" not in decode_flags(int(r.flags))
    assert float(r.engine_torque_nm) == pytest.approx(line.best_torque_nm)
    assert float(r.speed_mps) == 0.0 and float(r.speed_error_mps) == 0.0
    assert float(r.battery_power_w) < -0.8 * line.best_power_w  # charging
    assert float(r.soc) > 0.5
    frac, _ = residual_fraction(r)
    assert float(frac) < 1e-9


def test_a_torque_limit_caps_engine_torque():
    pt = EECVT(preset("sedan-ch3"))
    ma = pt.vehicle.machine_a
    # A's relative speed well above its base speed: its envelope is below the engine torque.
    d = pt.demand(0.0, 0.0, 1.0)
    w_e = 600.0
    r = pt.step(d, 0.5, True, w_e, 120.0, 1.0)
    cap = float(machine.max_torque_nm(ma, w_e))
    assert cap < 120.0
    assert "a_torque_limit" in decode_flags(int(r.flags))
    assert float(r.engine_torque_nm) <= cap * (1 + 1e-12)


# --- the shared action mapping --------------------------------------------------------------


def test_engine_command_mapping(pt):
    line = pt.optimal_line
    on, w, t = pt.engine_command(-1.0)
    assert not bool(on) and float(w) == 0.0 and float(t) == 0.0
    on, w, t = pt.engine_command(1.0)
    assert bool(on)
    assert float(w * t) == pytest.approx(line.max_power_w, rel=1e-12)
    u = np.linspace(-1.0, 1.0, 2001)
    on, w, t = pt.engine_command(u)
    power = w * t
    assert np.all(np.diff(power) >= 0)  # monotone in u
    assert np.all(np.diff(on.astype(int)) >= 0)  # off below a threshold, on above
    expected = 0.5 * (u + 1.0) * line.max_power_w
    np.testing.assert_allclose(power[on], expected[on], rtol=1e-12)
    assert np.all(expected[~on] < line.min_power_w)
    # On the optimal-BSFC line (Eq. 5.4).
    np.testing.assert_allclose(t[on], line.torque_nm(w[on]), rtol=1e-5)
    # Out-of-range actions are clipped.
    np.testing.assert_array_equal(np.stack(pt.engine_command([-5.0, 5.0])),
                                  np.stack(pt.engine_command([-1.0, 1.0])))  # fmt: skip


def test_one_value_engine_command_equals_its_batch_element(pt):
    """A single action gives the batch's command bit for bit, as Python numbers, also where
    the engine is off (which skips the line look-up) and for NaN."""
    u = np.concatenate([np.linspace(-1.5, 1.5, 601), [np.nan, -0.0, 0.0]])
    on_b, w_b, t_b = pt.engine_command(u)
    assert np.any(~on_b) and np.any(on_b)
    for i, x in enumerate(u):
        on, w, t = pt.engine_command(np.float64(x))
        assert type(on) is bool and type(w) is float and type(t) is float
        assert on == on_b[i]
        assert np.array([w, t]).tobytes() == np.array([w_b[i], t_b[i]]).tobytes()


def test_b_side_of_one_speed_is_remembered_with_the_same_values(pt):
    """B's speed-only terms of a single shaft speed are looked up the second time: the same
    values as computing them; zero (either sign) is always computed; the memo is bounded."""
    fresh = EECVT(pt.vehicle)
    speeds = np.random.default_rng(4).uniform(0.0, 1.2 * pt.vehicle.machine_b.max_speed_rad_s, 50)
    for w in map(np.float64, speeds):
        first = fresh._b_side(w)
        again = fresh._b_side(np.float64(float(w)))  # an equal value, another object
        assert again is first
        want = EECVT(pt.vehicle)._b_side(np.array([w]))
        got = [first[0], first[1], *first[2]]
        assert got == [want[0][0], want[1][0], want[2][0][0], want[2][1][0]]
    for zero in (np.float64(0.0), np.float64(-0.0)):
        assert fresh._b_side(zero) is not fresh._b_side(zero)
    assert len(fresh._b_side_memo) == 1 + 50  # the machine and 50 speeds
    fresh._b_side_memo.update({np.float64(i + 0.5): () for i in range(E._B_SIDE_MEMO_SIZE)})
    fresh._b_side(np.float64(1.25))
    assert len(fresh._b_side_memo) == 2
    # Another machine B (a vehicle swapped in): its own values, not the remembered ones.
    import dataclasses

    mb = fresh.vehicle.machine_b
    other = dataclasses.replace(
        fresh.vehicle, machine_b=dataclasses.replace(mb, rated_power_w=0.5 * mb.rated_power_w)
    )
    w = np.float64(0.9 * mb.max_speed_rad_s)
    before = fresh._b_side(w)
    fresh.vehicle = other
    assert fresh._b_side(w)[0] == EECVT(other)._b_side(w)[0] != before[0]


def test_a_electrical_power_is_that_of_the_reported_torque_and_speed(pt):
    """A's electrical power, taken from B's bounds where the engine torque did not change,
    is the machine model's at the reported torque and speed bit for bit: in a batch and
    for single values, with derates, shortfalls and A's torque limit among them."""
    d, soc, on, w, t, dt = random_batch(pt, np.random.default_rng(11), 1500)
    r = pt.step(d, soc, on, w, t, dt)
    flags = r.flags
    for bit in (E.ENGINE_DERATED, E.SHORTFALL, E.A_TORQUE_LIMIT):
        assert np.any(flags & bit)
    want = machine.electrical_power_w(pt.vehicle.machine_a, r.a_torque_nm, r.a_speed_rad_s)
    assert r.a_elec_power_w.tobytes() == want.tobytes()
    for i in range(0, 1500, 7):
        one = pt.step(type(d)(*(x[i] for x in d)), soc[i], on[i], w[i], t[i], dt[i])
        assert one.a_elec_power_w == machine.electrical_power_w(
            pt.vehicle.machine_a, one.a_torque_nm, one.a_speed_rad_s
        )
        assert one.a_elec_power_w == r.a_elec_power_w[i]


def test_smaller_root_of_one_value_equals_the_batch_without_warnings():
    """The derate's quadratic root: a single value gives the batch's number bit for bit
    (no real root, a zero denominator, 0/0, infinities, NaN) and raises no warning."""
    import warnings

    rng = np.random.default_rng(3)
    qb = np.concatenate([rng.normal(0.0, 1e3, 400), [2.0, -2.0, 0.0, np.inf, np.nan, 1e300]])
    qc = np.concatenate([rng.normal(0.0, 1e3, 400), [0.0, 0.0, 0.0, 1.0, 1.0, -1e300]])
    qa = rng.uniform(1e-3, 1.0, qb.size)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        want = E._smaller_root(qb, qc, disc, np.inf)
    assert np.any(disc < 0.0) and np.any(np.isnan(want)) and np.any(np.isinf(want))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for i in range(qb.size):
            if not abs(qb[i]) < 1e200:  # overflow warns in either form (not silenced)
                continue
            got = E._smaller_root(float(qb[i]), float(qc[i]), float(disc[i]), np.inf)
            assert type(got) is float
            assert np.array(got).tobytes() == np.array(want[i]).tobytes(), i


def test_action_for_engine_power_inverts(pt):
    line = pt.optimal_line
    power = np.linspace(line.min_power_w * (1 + 1e-9), line.max_power_w, 50)
    on, w, t = pt.engine_command(pt.action_for_engine_power(power))
    assert on.all()
    np.testing.assert_allclose(w * t, power, rtol=1e-9)
    assert float(pt.action_for_engine_power(0.0)) == -1.0


def test_demand_is_road_load_plus_inertia():
    pt = EECVT(preset("midsize-ch4"))
    v = pt.vehicle
    d = pt.demand(10.0, 12.0, 2.0, grade=0.02)
    assert float(d.accel_mps2) == 1.0 and float(d.speed_mean_mps) == 11.0
    load = float(d.rolling_n + d.aero_n + d.grade_n)
    assert float(d.wheel_force_n) == pytest.approx(v.equivalent_mass_kg * 1.0 + load)
    assert float(d.shaft_speed_rad_s) == pytest.approx(
        11.0 * v.body.final_drive_ratio / v.body.wheel_radius_m
    )


def test_overspeed_flags_at_high_speed():
    """heavy-ch5: r_f / r_w = 25, so 42 m/s puts B's shaft beyond its 1000 rad/s."""
    pt = EECVT(preset("heavy-ch5"))
    d = pt.demand(42.0, 42.0, 1.0)
    r = pt.step(d, 0.5, False, 0.0, 0.0, 1.0)
    flags = decode_flags(int(r.flags))
    assert float(r.b_speed_rad_s) > pt.vehicle.machine_b.max_speed_rad_s
    assert "b_overspeed" in flags and "a_overspeed" in flags  # engine off: omega_A = -omega_d
    assert abs(float(r.b_torque_nm)) < 1e-9  # no torque beyond the envelope (round-off)
    assert "shortfall" in flags and float(r.speed_error_mps) > 0  # coasts down
    assert "friction_brake" not in flags and float(r.brake_torque_nm) == 0.0
    frac, _ = residual_fraction(r)
    assert float(frac) < 1e-9


def test_docstring_example_runs():
    import doctest

    result = doctest.testmod(E, verbose=False)
    assert result.attempted > 0 and result.failed == 0


def test_shortfall_reaches_the_fastest_feasible_speed():
    """A short step ends at the highest speed at which every limit holds: nothing slower
    (checked against a bisection on the target speed, each candidate a full step)."""
    from hevgym import cycles

    pt = EECVT(preset("light-ch5"))  # 27 kW pack: battery- and envelope-limited launches
    v = cycles.load("us06").speed_mps
    d = pt.demand(v[:-1], v[1:], 1.0)
    r = pt.step(d, 0.6, False, 0.0, 0.0, 1.0)
    short = np.flatnonzero((r.flags & E.SHORTFALL) != 0)
    assert short.size > 20
    for i in short[:: max(1, short.size // 5)]:
        reached = float(r.speed_mps[i])
        lo, hi = reached, float(v[i + 1])

        def feasible(target, i=i):
            res = pt.step(pt.demand(v[i], target, 1.0), 0.6, False, 0.0, 0.0, 1.0)
            return (int(res.flags) & E.SHORTFALL) == 0

        assert feasible(reached - 1e-6) or reached < 1e-6
        for _ in range(24):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
        assert lo - reached < 1e-4, (i, reached, lo)


def test_fortran_ordered_inputs_give_the_c_ordered_result():
    """A shortfall inside a Fortran-ordered batch is resolved like in a C-ordered one."""
    pt = EECVT(preset("van-ch5"))
    v0 = np.array([[3.604, 23.716]] * 2)
    v1 = np.array([[3.345, 26.280]] * 2)
    grade = np.array([[0.0197, -0.0054]] * 2)
    soc = np.array([[0.547, 0.563]] * 2)
    out = {}
    for order in "CF":
        a = [np.asarray(x, order=order) for x in (v0, v1, grade, soc)]
        r = pt.step(pt.demand(a[0], a[1], 1.0, a[2]), a[3], False, 0.0, 0.0, 1.0)
        out[order] = r
    for f_c, f_f in zip(out["C"], out["F"], strict=True):
        assert np.array_equal(np.asarray(f_c), np.asarray(f_f))
    assert out["F"].speed_mps[0, 1] < 26.28  # the shortfall is applied
    terms = out["F"].ledger_terms()
    resid = (terms["fuel"] + terms["battery"]) - sum(
        v for k, v in terms.items() if k not in ("fuel", "battery")
    )
    assert np.max(np.abs(resid)) < 1e-6 * np.max(np.abs(terms["battery"]))


@pytest.mark.parametrize("grade", [0.05, 0.12, -0.05])
def test_a_step_at_rest_is_held_by_the_brakes(pt, grade):
    # At rest through a step the brakes react the grade (Eq. 3.3-3.4 with F_w = 0): B is
    # not stalled against it, so nothing is drawn from the cells; the brake torque keeps
    # the shaft balance T_B + T_E - T_brk = T_shaft of the standstill demand.
    d = pt.demand(0.0, 0.0, 1.0, grade)
    assert d.shaft_torque_nm != 0.0
    off = pt.step(d, 0.6, False, 0.0, 0.0, 1.0)
    assert off.b_torque_nm == 0.0 and off.b_elec_power_w == 0.0
    assert off.battery_power_w == pytest.approx(pt.vehicle.accessory_power_w)
    assert off.b_torque_nm + off.engine_torque_nm - off.brake_torque_nm == pytest.approx(
        d.shaft_torque_nm
    )
    assert int(off.flags) & E.FRICTION_BRAKE and off.speed_error_mps == 0.0
    # With the engine running A's reaction reaches the shaft; the brakes take it with the
    # grade, and B again does nothing.
    w, t = pt.engine_point_for_power(10e3)
    on = pt.step(d, 0.6, True, w, t, 1.0)
    assert on.b_torque_nm == 0.0
    assert on.engine_torque_nm - on.brake_torque_nm == pytest.approx(d.shaft_torque_nm)
    # One element of a batch at rest is held; the moving ones are stepped as alone.
    v0, v1 = np.array([0.0, 0.0, 5.0]), np.array([0.0, 1.0, 5.0])
    batch = pt.step(pt.demand(v0, v1, 1.0, grade), 0.6, False, 0.0, 0.0, 1.0)
    assert batch.b_torque_nm[0] == 0.0
    for k in (1, 2):
        alone = pt.step(pt.demand(v0[k], v1[k], 1.0, grade), 0.6, False, 0.0, 0.0, 1.0)
        assert batch.b_torque_nm[k] == pytest.approx(alone.b_torque_nm, rel=1e-12)
        assert batch.battery_power_w[k] == pytest.approx(alone.battery_power_w, rel=1e-12)
