"""A step of one value (one env) takes its own fast paths; they give the batch's answer.

The single-value paths of :meth:`EECVT.step` (the engine-off shortcut, the closed-form
derate of one element handing back B's charge-limit bound, the step result assembled from
NumPy scalars) must give, bit for bit, what the same element gives inside a batch: the
vector env's sub-env equals the single env only if they do.
"""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.params import preset
from hevgym.physics import engine, machine
from hevgym.powertrain import EECVT
from hevgym.powertrain import eecvt as E


# The presets whose battery, at the top of its window, derates the engine in these states
# (light-ch5, medium-ch5 and van-ch5 do not derate in them).
@pytest.fixture(scope="module", params=["sedan-ch3", "midsize-ch4", "heavy-ch5"])
def pt(request):
    return EECVT(preset(request.param))


def _states(pt: EECVT, rng: np.random.Generator, n: int):
    """Cruise and mild accelerations at a SOC at or near the top of its window (the battery
    can absorb little: the engine is derated), the engine on most of the time."""
    bp = pt.vehicle.battery
    v0 = rng.uniform(0.0, 30.0, n)
    v1 = np.maximum(v0 + rng.uniform(-2.0, 1.5, n), 0.0)
    soc = bp.soc_max - rng.uniform(0.0, 1e-4, n) * (rng.uniform(size=n) < 0.5)
    on, w, t = pt.engine_command(rng.uniform(-0.3, 1.0, n))
    return pt.demand(v0, v1, 1.0, rng.uniform(-0.03, 0.03, n)), soc, on, w, t


def _window_states(pt: EECVT, rng: np.random.Generator, n: int, accel, u_max: float):
    """Speeds up to 30 m/s with speed changes in ``accel`` [m/s per step], SOC anywhere in
    its window, engine commands of actions in [-1, u_max], grades within 5 %."""
    bp = pt.vehicle.battery
    v0 = rng.uniform(0.0, 30.0, n)
    v1 = np.maximum(v0 + rng.uniform(*accel, n), 0.0)
    soc = rng.uniform(bp.soc_min, bp.soc_max, n)
    on, w, t = pt.engine_command(rng.uniform(-1.0, u_max, n))
    return pt.demand(v0, v1, 1.0, rng.uniform(-0.05, 0.05, n)), soc, on, w, t


def test_single_value_steps_equal_their_batch_elements_where_the_engine_is_derated(pt):
    d, soc, on, w, t = _states(pt, np.random.default_rng(11), 600)
    batch = pt.step(d, soc, on, w, t, 1.0)
    derated = (batch.flags & E.ENGINE_DERATED) != 0
    assert derated.sum() > 50 and (batch.engine_torque_nm[derated] == 0.0).any()
    for i in range(d.speed_end_mps.size):
        di = E.Demand(*(float(f[i]) for f in d))
        one = pt.step(di, float(soc[i]), bool(on[i]), float(w[i]), float(t[i]), 1.0)
        for name, b, s in zip(E.StepResult._fields, batch, one, strict=True):
            assert np.shape(s) == (), name
            assert np.array_equal(b[i], s), (name, i, b[i], s)
        assert type(one.speed_mps) is float and one.flags.dtype == np.int64


def test_single_element_derate_hands_back_the_bounds_b_torque_bounds_gives(pt):
    """Where the closed form's candidate is the result, the charge-limit half of the bounds
    comes from the candidate's test; it equals a fresh evaluation."""
    d, soc, on, w, t = _states(pt, np.random.default_rng(12), 400)
    p_dis, p_chg, _ = pt.battery_window(soc, np.asarray(1.0))
    handed = 0
    for i in range(soc.size):
        if not on[i]:
            continue
        w_d = d.shaft_speed_rad_s[i]
        w_a = w[i] - w_d
        sub = [w_d, w_a, p_dis[i], p_chg[i]]
        t_e, at = pt._derate(np.float64(t[i]), sub, d.shaft_torque_nm[i])
        assert t_e == pt._derate_engine(np.array([t[i]]), [np.array([x]) for x in sub],
                                        np.array([d.shaft_torque_nm[i]]))[0]  # fmt: skip
        if at is None:
            continue
        handed += 1
        _, _, t_lo, binds = pt.b_torque_bounds(w_d, w_a, t_e, p_dis[i], p_chg[i])
        p_ea = machine.electrical_power_w(pt.vehicle.machine_a, -t_e, w_a)
        assert (at[0], at[1], bool(at[2])) == (p_ea, t_lo, bool(binds))
    assert handed > 20


def test_optional_precomputed_arguments_change_nothing():
    v = preset("sedan-ch3")
    pt = EECVT(v)
    rng = np.random.default_rng(13)
    w = np.concatenate([[0.0, 1e-7, 50.0], rng.uniform(0.0, 1.1 * v.engine.max_speed_rad_s, 200)])
    tq = rng.uniform(-10.0, 160.0, w.size)
    wot = engine.wot_torque_nm(v.engine, w)
    np.testing.assert_array_equal(engine.fuel_rate_kg_s(v.engine, tq, w, wot),
                                  engine.fuel_rate_kg_s(v.engine, tq, w))  # fmt: skip
    mb = v.machine_b
    w_b = rng.uniform(-900.0, 900.0, w.size)
    p = rng.uniform(-6e4, 6e4, w.size)
    mot = rng.uniform(size=w.size) < 0.5
    coeffs = machine.bus_power_coefficients(mb, w_b)
    np.testing.assert_array_equal(machine.torque_for_electrical_power(mb, p, w_b, mot, coeffs),
                                  machine.torque_for_electrical_power(mb, p, w_b, mot))  # fmt: skip
    w_d = np.abs(w_b)
    args = (w_d, rng.uniform(-300.0, 500.0, w.size), rng.uniform(0.0, 150.0, w.size),
            rng.uniform(0.0, 8e4, w.size), rng.uniform(0.0, 6e4, w.size))  # fmt: skip
    for a, b in zip(pt.b_torque_bounds(*args, b_side=pt._b_side(w_d)), pt.b_torque_bounds(*args),
                    strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b)


def test_single_value_steps_equal_their_batch_elements_across_the_soc_window(pt):
    """A single element decides lazily whether B's charge bound binds (only where the bound
    lies above the need); over the whole window, with and without the charge limit and
    braking, every field equals the batch's."""
    rng = np.random.default_rng(13)
    n = 800
    d, soc, on, w, t = _window_states(pt, rng, n, (-4.0, 2.5), 1.0)
    soc[: n // 4] = pt.vehicle.battery.soc_max - rng.uniform(0.0, 1e-3, n // 4)
    batch = pt.step(d, soc, on, w, t, 1.0)
    charge = (batch.flags & E.BATTERY_CHARGE_LIMIT) != 0
    brake = (batch.flags & E.FRICTION_BRAKE) != 0
    assert 20 < charge.sum() < n - 20 and brake.any() and (~charge & on).any()
    for i in range(n):
        di = E.Demand(*(float(f[i]) for f in d))
        one = pt.step(di, float(soc[i]), bool(on[i]), float(w[i]), float(t[i]), 1.0)
        for name, b, s in zip(E.StepResult._fields, batch, one, strict=True):
            assert np.array_equal(b[i], s), (name, i, b[i], s)


def test_engine_off_steps_look_a_up_by_shaft_speed_with_the_same_values(pt):
    """An engine at rest: A's envelope and bus power come from a memo per shaft speed; the
    step equals its batch element, the memo's values a fresh computation, and another
    machine A gets its own values."""
    import dataclasses

    rng = np.random.default_rng(14)
    n = 300
    v0 = rng.uniform(0.0, 35.0, n)
    v1 = np.maximum(v0 + rng.uniform(-3.0, 2.0, n), 0.0)
    soc = rng.uniform(pt.vehicle.battery.soc_min, pt.vehicle.battery.soc_max, n)
    d = pt.demand(v0, v1, 1.0)
    off = np.zeros(n, dtype=bool)
    batch = pt.step(d, soc, off, 0.0, 0.0, 1.0)
    fresh = EECVT(pt.vehicle)
    for _ in range(2):  # computed, then looked up
        for i in range(n):
            di = E.Demand(*(f[i] for f in d))  # NumPy scalars, as a demand's rows hold
            one = fresh.step(di, float(soc[i]), False, 0.0, 0.0, 1.0)
            for name, b, s in zip(E.StepResult._fields, batch, one, strict=True):
                assert np.array_equal(b[i], s), (name, i, b[i], s)
    assert len(fresh._a_idle_memo) > n // 2
    ma = pt.vehicle.machine_a
    for w_d in map(np.float64, d.shaft_speed_rad_s[:20]):
        if w_d == 0.0:
            assert fresh._a_idle(w_d) is None
            continue
        cap, p_idle = fresh._a_idle(w_d)
        assert cap == machine.max_torque_nm(ma, np.array([-w_d]))[0]
        assert p_idle == machine.electrical_power_w(ma, np.array([0.0]), np.array([-w_d]))[0]
    other = dataclasses.replace(ma, damping_nm_s=2.0 * ma.damping_nm_s + 1e-3)
    fresh.vehicle = dataclasses.replace(fresh.vehicle, machine_a=other)
    w_d = np.float64(d.shaft_speed_rad_s.max())
    assert fresh._a_idle(w_d)[1] == machine.electrical_power_w(other, 0.0, -w_d)
    assert len(fresh._a_idle_memo) == 2


def test_single_value_steps_place_the_need_against_b_s_bounds_by_bus_power(pt, monkeypatch):
    """A single element compares B's bus power at the need with the battery budgets before
    inverting any bound: inside both it gives the need (and hands its bus power to the
    step), clearly below the charge bound it derates at once, else it forms the bounds.
    Every way every field equals the batch's, the discharge bound is inverted only where
    the comparison could not clear it, and the discharge-limit flag only on such steps."""
    rng = np.random.default_rng(15)
    n = 900
    bp = pt.vehicle.battery
    d, soc, on, w, t = _window_states(pt, rng, n, (-3.0, 3.5), 0.8)
    soc[: n // 3] = bp.soc_min + rng.uniform(0.0, 2e-4, n // 3)  # discharge window tight
    soc[n // 3 : n // 2] = bp.soc_max - rng.uniform(0.0, 1e-4, n // 2 - n // 3)  # charge
    batch = pt.step(d, soc, on, w, t, 1.0)
    inversions, verdicts, derates = [], [], []
    inverse, place, derate = EECVT._b_discharge_bound, EECVT._b_against_budgets, EECVT._derate

    def counted(self, *args, **kwargs):
        inversions.append(1)
        return inverse(self, *args, **kwargs)

    def recorded(self, *args):
        verdicts.append(place(self, *args)[0])
        return place(self, *args)

    def derating(self, *args):
        derates.append(1)
        return derate(self, *args)

    monkeypatch.setattr(EECVT, "_b_discharge_bound", counted)
    monkeypatch.setattr(EECVT, "_b_against_budgets", recorded)
    monkeypatch.setattr(EECVT, "_derate", derating)
    seen = set()
    for i in range(n):
        inversions.clear()
        verdicts.clear()
        derates.clear()
        di = E.Demand(*(f[i] for f in d))
        one = pt.step(di, float(soc[i]), bool(on[i]), float(w[i]), float(t[i]), 1.0)
        for name, b, s in zip(E.StepResult._fields, batch, one, strict=True):
            assert np.array_equal(b[i], s), (name, i, b[i], s)
        if verdicts:
            seen.add(verdicts[0])
            if verdicts[0] == 1:
                assert not inversions and not one.flags & E.BATTERY_DISCHARGE_LIMIT, i
            if verdicts[0] == -1:  # the engine derated, or (engine off) B at the charge limit
                assert derates if one.engine_on else one.flags & E.BATTERY_CHARGE_LIMIT, i
        if one.flags & E.BATTERY_DISCHARGE_LIMIT:
            assert inversions, i
    discharge = (batch.flags & E.BATTERY_DISCHARGE_LIMIT) != 0
    assert discharge.sum() > 20 and seen == {-1, 0, 1}


def test_single_value_steps_equal_their_batch_elements_at_the_charge_bound(pt):
    """Engine torques just below, at and just above where the charge limit derates the
    engine (B's need within round-off of its charge bound, where the bus-power comparison
    must leave the verdict to the bounds): every field equals the batch's."""
    d, soc, on, w, t = _states(pt, np.random.default_rng(16), 400)
    first = pt.step(d, soc, on, w, t, 1.0)
    k = np.flatnonzero((first.flags & E.ENGINE_DERATED) != 0)
    assert k.size > 30
    t_star = first.engine_torque_nm[k]
    scales = np.array(
        [1.0 - 1e-3, 1.0 - 1e-7, 1.0 - 1e-12, 1.0, 1.0 + 1e-12, 1.0 + 1e-7, 1.0 + 1e-3]
    )
    t_new = (t_star[:, None] * scales).ravel()
    pick = np.repeat(k, scales.size)
    dn = E.Demand(*(f[pick] for f in d))
    batch = pt.step(dn, soc[pick], on[pick], w[pick], t_new, 1.0)
    derated = (batch.flags & E.ENGINE_DERATED) != 0
    assert derated.any() and (~derated).any()
    for i in range(pick.size):
        di = E.Demand(*(f[i] for f in dn))
        one = pt.step(di, float(soc[pick[i]]), True, float(w[pick[i]]), float(t_new[i]), 1.0)
        for name, b, s in zip(E.StepResult._fields, batch, one, strict=True):
            assert np.array_equal(b[i], s), (name, i, b[i], s)
