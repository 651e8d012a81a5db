"""The fastest speeds along a cycle (hevgym.powertrain.reach): the step's two monotonicity
properties the bound's induction rests on, and the bound against brute force."""

import itertools

import numpy as np
import pytest

from hevgym import cycles
from hevgym.design.space import latin_hypercube, vehicle_for_design
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.physics import battery as battery_model
from hevgym.powertrain.architectures import make_powertrain
from hevgym.powertrain.eecvt import EECVT
from hevgym.powertrain.reach import _resolution_slack, fastest_speeds, widest_window

# Designs of the seed-3 Latin hypercube: #875 trails UDDS by 0.87 m/s under ECMS.
TRAILING = latin_hypercube(960, 3)[875]


def _random_steps(pt, rng, n):
    v0 = rng.uniform(0.0, 30.0, n)
    v1 = np.maximum(v0 + rng.uniform(-2.0, 5.0, n), 0.0)
    grade = rng.choice([0.0, 0.0, 0.03, -0.03, 0.08], n)
    bp = pt.vehicle.battery
    soc = rng.uniform(bp.soc_min, bp.soc_max, n)
    on, w, t = pt.engine_command(rng.uniform(-1.0, 1.0, n))
    return v0, v1, grade, soc, on, w, t


@pytest.fixture(scope="module")
def design_pts():
    return [EECVT(vehicle_for_design(x)) for x in latin_hypercube(12, 4)]


def test_speed_reached_is_the_speed_step_reaches_in_the_window_of_its_soc(design_pts):
    rng = np.random.default_rng(0)
    for pt in design_pts[:4]:
        v0, v1, g, soc, on, w, t = _random_steps(pt, rng, 3000)
        d = pt.demand(v0, v1, 1.0, g)
        p_dis, p_chg, _ = pt.battery_window(soc, np.ones_like(soc))
        r = pt.step(d, soc, on, w, t, 1.0)
        assert np.count_nonzero(r.speed_mps < v1 - 1e-9) > 100  # shortfalls are exercised
        np.testing.assert_array_equal(pt.speed_reached(d, on, w, t, 1.0, p_dis, p_chg), r.speed_mps)


def test_the_speed_reached_is_within_the_slack_of_the_fastest_within_reach(design_pts):
    """Every end speed the slack above a short step's speed reached is out of reach (the
    demand there leaves torque unmet), so the fastest speed within reach lies below it."""
    rng = np.random.default_rng(6)
    for pt in design_pts:
        v0, v1, g, soc, on, w, t = _random_steps(pt, rng, 3000)
        r = pt.step(pt.demand(v0, v1, 1.0, g), soc, on, w, t, 1.0)
        short = r.speed_mps < v1
        above = r.speed_mps[short] + _resolution_slack(v0[short], v1[short], 1.0)
        inside = above < v1[short]
        assert np.count_nonzero(inside) > 100
        v0s, gs, ss, ons, ws, ts = (x[short][inside] for x in (v0, g, soc, on, w, t))
        unmet = pt.unmet_torque(pt.demand(v0s, above[inside], 1.0, gs), ss, ons, ws, ts, 1.0)
        assert np.all(unmet > 0.0)


def test_a_wider_battery_window_never_ends_a_step_slower(design_pts):
    """Up to the slack of the speed reached (the property holds for the fastest speed
    within reach, which the step finds to that precision)."""
    rng = np.random.default_rng(1)
    for pt in design_pts:
        v0, v1, g, soc, on, w, t = _random_steps(pt, rng, 3000)
        d = pt.demand(v0, v1, 1.0, g)
        p_dis, p_chg, _ = pt.battery_window(soc, np.ones_like(soc))
        wide = pt.speed_reached(d, on, w, t, 1.0, p_dis, p_chg)
        slack = _resolution_slack(v0, v1, 1.0)
        for f_dis, f_chg in ((0.5, 1.0), (1.0, 0.5), (0.8, 0.3), (0.0, 0.0)):
            narrow = pt.speed_reached(d, on, w, t, 1.0, f_dis * p_dis, f_chg * p_chg)
            assert np.all(narrow <= wide + slack)
        assert np.any(pt.speed_reached(d, on, w, t, 1.0, 0.3 * p_dis, p_chg) < wide - 1e-3)


def test_a_step_started_slower_never_ends_faster(design_pts):
    """Up to the slack of the speed reached, as above."""
    rng = np.random.default_rng(2)
    for pt in design_pts:
        v0, v1, g, soc, on, w, t = _random_steps(pt, rng, 3000)
        r = pt.step(pt.demand(v0, v1, 1.0, g), soc, on, w, t, 1.0)
        slack = _resolution_slack(v0, v1, 1.0)
        for dv in (1e-3, 0.1, 1.0, 3.0):
            slower = pt.step(pt.demand(np.maximum(v0 - dv, 0.0), v1, 1.0, g), soc, on, w, t, 1.0)
            assert np.all(slower.speed_mps <= r.speed_mps + slack)
        assert np.any(slower.speed_mps < r.speed_mps - 1e-3)


def test_widest_window_is_at_least_the_window_at_every_soc():
    for x in latin_hypercube(6, 5):
        bp = vehicle_for_design(x).battery
        p_dis, p_chg = widest_window(bp)
        soc = np.linspace(bp.soc_min, bp.soc_max, 7919)
        dis, chg = battery_model.power_limits_w(bp, soc)
        assert np.all(dis <= p_dis) and np.all(chg <= p_chg)


def test_widest_window_holds_the_peak_between_soc_samples():
    """The charge limit peaks where the cell's voltage limit takes over from its current
    limit, between the knots of the pack's tables (a kink): a grid of SOCs misses the peak
    unless it holds that SOC. Checked against two million SOCs over the window."""
    for x in latin_hypercube(3, 9):
        bp = vehicle_for_design(x).battery
        p_dis, p_chg = widest_window(bp)
        dis, chg = battery_model.power_limits_w(bp, np.linspace(bp.soc_min, bp.soc_max, 2_000_001))
        assert dis.max() <= p_dis and chg.max() <= p_chg
        assert p_dis <= dis.max() * (1 + 2e-6) and p_chg <= chg.max() * (1 + 2e-6)


def _hard_launch():
    speed = np.array([0.0, 3.5, 7.0, 10.5, 14.0, 17.0, 17.0])
    return cycles.DriveCycle("launch", np.arange(speed.size, dtype=float), speed)


def test_fastest_speeds_are_the_best_of_every_command_sequence():
    """Brute force: every sequence of 5 commands over a 6-step launch. In the widest window
    the fastest sequence's speed at each step is the bound's; at the SOCs each sequence
    really has (its own battery window), no sequence is faster than the bound."""
    pt = EECVT(vehicle_for_design(TRAILING))
    cyc = _hard_launch()
    acts = np.linspace(-1.0, 1.0, 5)
    bound = fastest_speeds(pt, cyc, acts)
    assert bound.complete and bound.max_error_mps > 2.0  # the design trails this launch
    seqs = np.array(list(itertools.product(range(acts.size), repeat=cyc.n_steps)))
    on, w, t = pt.engine_command(acts[seqs])
    p_dis, p_chg = widest_window(pt.vehicle.battery)
    v_wide = np.zeros(len(seqs))
    v_real = np.zeros(len(seqs))
    soc = np.full(len(seqs), 0.6)
    for k in range(cyc.n_steps):
        v_next = cyc.speed_mps[k + 1]
        cmd = (on[:, k], w[:, k], t[:, k])
        v_wide = pt.speed_reached(pt.demand(v_wide, v_next, 1.0), *cmd, 1.0, p_dis, p_chg)
        r = pt.step(pt.demand(v_real, v_next, 1.0), soc, *cmd, 1.0)
        v_real, soc = r.speed_mps, r.soc
        # The bound is the fastest sequence's speed plus the slack of each step behind.
        assert 0.0 <= bound.speed_mps[k + 1] - v_wide.max() <= 3e-4 * (k + 1)
        assert np.all(v_real <= bound.speed_mps[k + 1])
    assert np.isclose(bound.max_error_mps, np.max(cyc.speed_mps - bound.speed_mps))


def test_stopping_early_gives_a_lower_bound_of_the_full_error():
    pt = EECVT(vehicle_for_design(TRAILING))
    udds = cycles.load("udds")
    acts = np.linspace(-1.0, 1.0, 41)
    full = fastest_speeds(pt, udds, acts)
    early = fastest_speeds(pt, udds, acts, stop_above=0.3)
    assert full.complete and not early.complete
    assert 0.3 < early.max_error_mps <= full.max_error_mps
    assert early.waves < full.waves
    assert np.all(early.speed_mps >= full.speed_mps)  # still upper bounds of the speeds
    easy = fastest_speeds(pt, udds, acts, stop_above=full.max_error_mps + 0.1)
    assert easy.complete and easy.max_error_mps == full.max_error_mps


def test_a_strong_vehicle_follows_a_cycle_at_the_bound():
    pt = EECVT(preset("midsize-ch4"))
    bound = fastest_speeds(pt, cycles.load("hwfet"), np.linspace(-1.0, 1.0, 41))
    assert bound.complete and bound.max_error_mps == 0.0
    np.testing.assert_array_equal(bound.speed_mps, cycles.load("hwfet").speed_mps)


def test_bad_input_is_refused():
    pt = EECVT(preset("midsize-ch4"))
    cyc = _hard_launch()
    with pytest.raises(ConfigError, match="needs an EECVT"):
        fastest_speeds(make_powertrain(preset("midsize-ch4"), "bp1"), cyc, [1.0])
    for acts in ([], [0.0, 1.5], [np.nan]):
        with pytest.raises(ConfigError, match="actions must be"):
            fastest_speeds(pt, cyc, acts)
    for stop in (-0.1, np.nan):
        with pytest.raises(ConfigError, match="stop_above must be"):
            fastest_speeds(pt, cyc, [1.0], stop_above=stop)


# A corner of Table 4.6 (large engine-side machine A, small pack) whose charge limit derates
# the engine in traction shortfalls even in the widest window.
CHARGE_LIMITED = np.array([100.0, 150.0, 100.0, 150.0, 1.75, 100.0, 30.0])


def test_a_vehicle_that_books_the_ripple_loss_can_beat_the_widest_window():
    """Why fastest_speeds refuses such a vehicle: its step's window is wider on the charge
    side (the ripple's mean loss is drawn from what B's charging would put into the pack),
    so at the SOC of the pack's largest charge power a launch ends faster, with the best
    of ECMS's commands, than any command can in the widest window."""
    vehicle = vehicle_for_design(CHARGE_LIMITED)
    pt = EECVT(vehicle)
    rippled = EECVT(vehicle.replace(ripple_cancellation_loss=True))
    acts = np.unique(np.concatenate([np.linspace(-1, 1, n) for n in (41, 81)]))
    on, w, t = pt.engine_command(acts)
    p_dis, p_chg = widest_window(vehicle.battery)
    v0, v1 = 0.5351305151056087, 1.6319276960226101
    d = pt.demand(v0, v1, 1.0)
    bound = pt.speed_reached(d, on, w, t, 1.0, p_dis, p_chg).max() + _resolution_slack(
        np.array(v0), np.array(v1), 1.0
    )
    assert rippled.step(d, 0.823, on, w, t, 1.0).speed_mps.max() > bound + 1e-3
    assert pt.step(d, 0.823, on, w, t, 1.0).speed_mps.max() <= bound


def test_fastest_speeds_refuses_a_vehicle_that_books_the_ripple_loss():
    vehicle = vehicle_for_design(CHARGE_LIMITED).replace(ripple_cancellation_loss=True)
    with pytest.raises(ConfigError, match="ripple_cancellation_loss=True"):
        fastest_speeds(EECVT(vehicle), _hard_launch(), [1.0])


def test_on_longer_steps_a_launch_from_standstill_can_end_faster():
    """Why fastest_speeds takes steps of at most 1 s: on a 2 s step up a 16 % grade, B
    held at its constant-power envelope at the step's mean speed gives a start from
    standstill more torque than a start at 0.56 m/s, so with ECMS's best command it ends
    faster than any command does from the faster start (the start-speed monotonicity of
    the bound's induction fails)."""
    pt = EECVT(vehicle_for_design([20.0, 150.0, 20.0, 400.0, 5.25, 400.0, 30.0]))
    acts = np.unique(np.concatenate([np.linspace(-1, 1, n) for n in (41, 81)]))
    on, w, t = pt.engine_command(acts)
    p_dis, p_chg = widest_window(pt.vehicle.battery)
    v_fast, v1, dt, grade = 0.5553866284752118, 8.312234069619661, 2.0, 0.16
    d_fast = pt.demand(v_fast, v1, dt, grade)
    bound = pt.speed_reached(d_fast, on, w, t, dt, p_dis, p_chg).max()
    bound += _resolution_slack(np.array(v_fast), np.array(v1), dt)
    from_rest = pt.step(pt.demand(0.0, v1, dt, grade), 0.4483, on, w, t, dt).speed_mps.max()
    assert from_rest > bound + 0.01


def test_fastest_speeds_refuses_steps_longer_than_a_second():
    pt = EECVT(preset("midsize-ch4"))
    slow = cycles.load("udds").resample(2.0)
    with pytest.raises(ConfigError, match=r"steps of at most 1 s.*got dt_s=2"):
        fastest_speeds(pt, slow, [1.0])
    assert fastest_speeds(pt, cycles.load("udds").resample(0.5), [1.0]).complete
