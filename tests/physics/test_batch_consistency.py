"""Every public physics function gives the same answer for a scalar and inside a batch.

Batch-first code must not let one element change another (no reductions across the batch,
no branch taken for the whole batch that changes an element's result). Each case evaluates a
batch spanning the regimes of the function, then every element again as Python scalars, and
requires bit-for-bit equality.
"""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.params import preset
from hevgym.physics import battery, engine, machine, road
from hevgym.powertrain import EECVT

N = 40
RNG = np.random.default_rng(20260101)
SEDAN = preset("sedan-ch3")
VAN = preset("van-ch5")
ENG = SEDAN.engine
LINE = engine.optimal_line(ENG)
MB = SEDAN.machine_b
MA_SCALED = VAN.machine_a
BAT = SEDAN.battery
PT = EECVT(SEDAN)
PT_VAN = EECVT(VAN)


def _u(low, high):
    return RNG.uniform(low, high, N)


SPEED = np.concatenate([[0.0, 0.0], _u(0.0, 40.0)[:-2]])
GRADE = _u(-0.1, 0.1)
W_ENG = _u(0.0, 1.1 * ENG.max_speed_rad_s)
T_ENG = _u(-20.0, 150.0)
W_M = _u(-1.1, 1.1) * MB.max_speed_rad_s
T_M = _u(-1.0, 1.0) * MB.rated_torque_nm
SOC = _u(0.0, 1.0)
P_BUS = _u(-80e3, 80e3)
P_BUS[:3] = [0.0, 1e9, -1e9]  # idle, infeasible, big charge

# Step cases: cruise, hard accelerations (shortfall), braking, engine on/off, SOC near the
# window's edges (charge conflicts and derating), grades.
V0 = _u(0.0, 35.0)
V0[:4] = 0.0
A = _u(-4.0, 5.0)
A[0] = 0.0  # parked
A[1] = 8.0  # launch beyond the powertrain's capability
V1 = np.maximum(V0 + A, 0.0)
STEP_SOC = _u(0.19, 0.91)
STEP_SOC[5:9] = [0.2, 0.9, 0.8999, 0.2001]
ON = RNG.uniform(size=N) < 0.6
ACTION = _u(-1.0, 1.0)
ON_W, ON_T = PT.engine_command(ACTION)[1:]
STEP_W = np.where(ON, np.where(ON_W > 0, ON_W, 150.0), 0.0)
STEP_T = np.where(ON, _u(0.0, 160.0), 0.0)


def _step(pt):
    def run(v0, v1, grade, soc, on, w, t):
        d = pt.demand(v0, v1, 1.0, grade)
        return pt.step(d, soc, on, w, t, 1.0)

    return run


def _shortfall_leaves(v0, v1, t_b):
    achieved, t_b_new, t_brk = PT.apply_shortfall(
        PT.demand(v0, v1, 1.0), np.asarray(t_b) > 150.0, t_b, np.zeros_like(t_b),
        np.zeros_like(t_b), np.asarray(1.0),
    )  # fmt: skip
    return (*achieved, t_b_new, t_brk)


def _unmet(v0, v1, grade, soc, on, w, t):
    return PT.unmet_torque(PT.demand(v0, v1, 1.0, grade), soc, on, w, t, np.asarray(1.0))


def _reached(v0, v1, grade, on, w, t, p_dis, p_chg):
    d = PT.demand(v0, v1, 1.0, grade)
    return PT.speed_reached(d, on, w, t, np.asarray(1.0), p_dis, p_chg)


CASES = {
    "road.road_load": (lambda m, v, g, dr: road.road_load(SEDAN.body, m, v, g, dr),
                       [np.full(N, SEDAN.mass_kg), SPEED, GRADE, _u(0.0, 0.5)]),
    "road.shaft_speed_rad_s": (lambda v: road.shaft_speed_rad_s(SEDAN.body, v), [SPEED]),
    "road.shaft_torque_for_wheel_force": (
        lambda f: road.shaft_torque_for_wheel_force(SEDAN.body, f), [_u(-5e3, 5e3)]),
    "road.wheel_force_for_shaft_torque": (
        lambda t: road.wheel_force_for_shaft_torque(SEDAN.body, t), [_u(-500, 500)]),
    "engine.wot_torque_nm": (lambda w: engine.wot_torque_nm(ENG, w), [W_ENG]),
    "engine.friction_torque_nm": (lambda w: engine.friction_torque_nm(ENG, w), [W_ENG]),
    "engine.indicated_efficiency": (
        lambda t, w: engine.indicated_efficiency(ENG, t, w), [T_ENG, W_ENG]),
    "engine.fuel_rate_kg_s": (lambda t, w: engine.fuel_rate_kg_s(ENG, t, w), [T_ENG, W_ENG]),
    "engine.fuel_rate_g_s": (lambda t, w: engine.fuel_rate_g_s(ENG, t, w), [T_ENG, W_ENG]),
    "engine.bsfc_g_per_kwh": (lambda t, w: engine.bsfc_g_per_kwh(ENG, t, w), [T_ENG, W_ENG]),
    "engine.torque_ripple_nm": (
        lambda t, th: engine.torque_ripple_nm(ENG, t, th), [T_ENG, _u(0, 20)]),
    "engine.torque_ripple_rms_nm": (lambda t: engine.torque_ripple_rms_nm(ENG, t), [T_ENG]),
    "engine.OptimalLine.torque_nm": (LINE.torque_nm, [W_ENG]),
    "engine.OptimalLine.point_for_power": (LINE.point_for_power, [_u(-1e3, 1.1 * 75e3)]),
    "machine.max_torque_nm": (lambda w: machine.max_torque_nm(MB, w), [W_M]),
    "machine.quadrature_current_a": (lambda t: machine.quadrature_current_a(MB, t), [T_M]),
    "machine.losses_w": (lambda t, w: machine.losses_w(MB, t, w), [T_M, W_M]),
    "machine.total_loss_w": (lambda t, w: machine.total_loss_w(MA_SCALED, t, w), [T_M, W_M]),
    "machine.electrical_power_w": (
        lambda t, w: machine.electrical_power_w(MB, t, w), [T_M, W_M]),
    "machine.efficiency": (lambda t, w: machine.efficiency(MB, t, w), [T_M, W_M]),
    "machine.bus_power_coefficients": (lambda w: machine.bus_power_coefficients(MB, w), [W_M]),
    "machine.torque_for_electrical_power": (
        lambda p, w, m: machine.torque_for_electrical_power(MB, p, w, m),
        [_u(-60e3, 60e3), W_M, RNG.uniform(size=N) < 0.5]),
    "battery.ocv_v": (lambda s: battery.ocv_v(BAT, s), [SOC]),
    "battery.pack_values": (lambda s: battery.pack_values(BAT, s), [SOC]),
    "battery.resistance_ohm": (lambda s, p: battery.resistance_ohm(BAT, s, p), [SOC, P_BUS]),
    "battery.current_a": (battery.current_a, [_u(200, 400), _u(0.0, 0.5), P_BUS]),
    "battery.solve": (lambda s, p: battery.solve(BAT, s, p), [SOC, P_BUS]),
    "battery.power_limits_w": (lambda s: battery.power_limits_w(BAT, s), [SOC]),
    "battery.soc_after": (lambda s, i, dt: battery.soc_after(BAT, s, i, dt),
                          [SOC, _u(-200, 200), _u(0.1, 2.0)]),
    "EECVT.demand": (lambda v0, v1, g, dr: PT.demand(v0, v1, 1.0, g, dr),
                     [V0, V1, GRADE, _u(0.0, 0.4)]),
    "EECVT.engine_command": (PT.engine_command, [np.concatenate([[-1.0, 1.0], ACTION[2:]])]),
    "EECVT.action_for_engine_power": (PT.action_for_engine_power, [_u(0, 80e3)]),
    "EECVT.engine_point_for_power": (PT.engine_point_for_power, [_u(-1e3, 80e3)]),
    "EECVT.step[sedan-ch3]": (_step(PT), [V0, V1, GRADE, STEP_SOC, ON, STEP_W, STEP_T]),
    "EECVT.battery_window": (lambda s: PT.battery_window(s, np.asarray(1.0)), [STEP_SOC]),
    "EECVT.b_torque_bounds": (
        lambda w_d, w_a, t_e, p_d, p_c: PT.b_torque_bounds(w_d, w_a, t_e, p_d, p_c),
        [_u(0, 900), _u(-300, 500), _u(0, 150), _u(0, 80e3), _u(0, 60e3)]),
    "EECVT.max_accel_for_shaft_torque": (
        lambda v0, g, t: PT.max_accel_for_shaft_torque(PT.demand(v0, v0, 1.0, g), t,
                                                       np.asarray(1.0)),
        [V0, GRADE, _u(0, 400)]),
    "EECVT.apply_shortfall": (_shortfall_leaves, [V0, V1, _u(0, 300)]),
    "EECVT.unmet_torque": (_unmet, [V0, V1, GRADE, STEP_SOC, ON, STEP_W, STEP_T]),
    "EECVT.speed_reached": (_reached, [V0, V1, GRADE, ON, STEP_W, STEP_T, _u(0, 6e4),
                                       _u(0, 4e4)]),
    "EECVT.step[van-ch5]": (_step(PT_VAN), [V0, V1, GRADE, STEP_SOC, ON,
                                             np.where(ON, 260.0, 0.0), STEP_T * 3]),
}  # fmt: skip


# Public functions that are not elementwise maps of arrays (constructors of cached tables).
NOT_ELEMENTWISE = {"engine.optimal_line", "engine.firing_order"}  # of parameters only


def test_every_public_physics_function_is_covered():
    import inspect

    public = set()
    for mod in (road, engine, machine, battery):
        short = mod.__name__.rsplit(".", 1)[1]
        for name, func in inspect.getmembers(mod, inspect.isfunction):
            if func.__module__ == mod.__name__ and not name.startswith("_"):
                public.add(f"{short}.{name}")
    for name, _ in inspect.getmembers(EECVT, inspect.isfunction):
        if not name.startswith("_"):
            public.add(f"EECVT.{name}")
    covered = {name.split("[")[0] for name in CASES} | NOT_ELEMENTWISE
    assert public - covered == set()


def _leaves(out):
    if isinstance(out, tuple):
        return [np.asarray(x) for x in out]
    return [np.asarray(out)]


def _scalar(x):
    return x.item()  # a Python float / bool, not a numpy array


@pytest.mark.parametrize("name", sorted(CASES))
def test_scalar_equals_batch_element(name):
    func, inputs = CASES[name]
    batch = _leaves(func(*inputs))
    for leaf in batch:
        assert leaf.shape == (N,), (name, leaf.shape)
    for i in range(N):
        single = _leaves(func(*[_scalar(a[i]) for a in inputs]))
        assert len(single) == len(batch)
        for k, (b, s) in enumerate(zip(batch, single, strict=True)):
            assert s.shape == (), (name, k, s.shape)
            assert np.array_equal(b[i], s), (name, i, k, b[i], s)


def test_two_dimensional_batches_broadcast_like_the_flat_batch():
    """(N, M) grids (DP: SOC x controls) equal the flattened evaluation element-wise."""
    soc = np.linspace(0.25, 0.85, 5)[:, None]
    on, w, t = PT.engine_command(np.linspace(-1.0, 1.0, 7)[None, :])
    d = PT.demand(12.0, 13.0, 1.0)
    grid = PT.step(d, soc, on, w, t, 1.0)
    s2, o2, w2, t2 = np.broadcast_arrays(soc, on, w, t)
    flat = PT.step(d, s2.ravel(), o2.ravel(), w2.ravel(), t2.ravel(), 1.0)
    for a, b in zip(grid, flat, strict=True):
        assert np.array_equal(np.asarray(a).ravel(), np.asarray(b)), a
