"""Forward mode at stops: the driver holds the vehicle with the brakes (Eq. 3.27-3.29).

Before the hold, the PI integral's residual crept a stopped vehicle at about 3 mm/s while
B held about 22 N·m (193 s of EV mode at standstill on UDDS, 0.69 m, 21 kJ).
"""

from __future__ import annotations

import numpy as np
import pytest

import hevgym
from hevgym.controllers.rule_based import EV, REGEN, REST
from hevgym.cycles import DriveCycle
from hevgym.params import preset
from hevgym.powertrain.eecvt import FRICTION_BRAKE

# Launch tracking on UDDS measured before the hold (a creeping vehicle starts a launch a
# few mm/s ahead): the mean and the largest, over UDDS's 17 launches, of the largest speed
# error in the first 5 s of a launch [m/s] (0.07756 and 0.08565, rounded up). The hold must
# not make launches worse.
UDDS_LAUNCH_ERROR_MEAN_BEFORE = 0.0776
UDDS_LAUNCH_ERROR_MAX_BEFORE = 0.0857
LAUNCH_WINDOW_STEPS = 5


@pytest.fixture(scope="module")
def sedan():
    return preset("sedan-ch3")


@pytest.fixture(scope="module")
def udds_forward(sedan):
    return hevgym.simulate(sedan, "udds", mode="forward")


def _ref_start(traj):
    return np.concatenate([[traj.cycle.speed_mps[0]], traj.speed_ref_mps[:-1]])


def _held(traj):
    """Steps the vehicle starts at rest while the trace is at rest throughout."""
    return (traj.speed_start_mps == 0.0) & (_ref_start(traj) == 0.0) & (traj.speed_ref_mps == 0.0)


def test_udds_stops_do_not_creep(udds_forward):
    traj = udds_forward
    held = _held(traj)
    assert held.sum() > 150  # UDDS has 200 s of rest after the vehicle has stopped
    assert np.all(traj.speed_mps[held] == 0.0)  # zero distance at every held stop
    engine_off = ~traj.engine_on.astype(bool)
    # No traction at a stop: B carries no torque and the battery only feeds the accessories.
    assert np.all(traj.b_torque_nm[held & engine_off] == 0.0)
    assert np.all(traj.request_nm[held] == 0.0)
    # The trace at rest is never EV mode once the vehicle has stopped (it was 193 s).
    assert not np.any(held & (traj.state == EV))
    aux_j = traj.vehicle.accessory_power_w * 1.0
    batt = traj.energy_battery_j[held & engine_off]
    assert np.all(batt <= aux_j * 1.05 + 1e-9)


def test_udds_ledger_and_states_with_holds(udds_forward):
    traj = udds_forward
    s = traj.summary()
    assert s["energy_residual_frac"] <= 1e-9
    assert s["max_speed_error_mps"] <= 0.2  # Section 3.4.2 (seed 0.105 m/s)
    # In the normal SOC mode a held stop is rest (Table 3.3), as in the backward-facing run;
    # only a stop's first step, decided on the braking request of the step before, is
    # labelled regenerative braking (no torque flows at a standstill either way).
    held = _held(traj)
    first = held & ~np.concatenate([[False], held[:-1]])
    normal = traj.soc_mode == 0
    assert np.all(traj.state[held & normal & ~first] == REST)
    assert np.all(np.isin(traj.state[held & normal & first], [REST, REGEN]))
    assert s["time_in_state_s"]["rest"] >= 200.0  # the backward-facing run: 203 s


def test_udds_launches_not_worse(udds_forward):
    traj = udds_forward
    launch = np.nonzero((_ref_start(traj) == 0.0) & (traj.speed_ref_mps > 0.0))[0]
    assert launch.size == 17
    worst = np.array(
        [np.max(traj.speed_error_max_mps[k : k + LAUNCH_WINDOW_STEPS]) for k in launch]
    )
    assert np.mean(worst) <= UDDS_LAUNCH_ERROR_MEAN_BEFORE
    assert np.max(worst) <= UDDS_LAUNCH_ERROR_MAX_BEFORE
    # The hold ends with the trace: every launch step moves the vehicle on a traction
    # request, labelled by it (not as rest).
    assert np.all(traj.speed_mps[launch] > 0.0)
    assert np.all(traj.request_nm[launch] > 0.0)
    assert not np.any(traj.state[launch] == REST)


def _grade_stop_cycle(grade: float) -> DriveCycle:
    t = np.arange(61.0)
    v = np.zeros_like(t)
    v[5:15] = np.linspace(0.0, 5.0, 10)
    v[15:25] = 5.0
    v[25:30] = np.linspace(5.0, 0.0, 5)
    v[45:55] = np.linspace(0.0, 5.0, 10)
    v[55:] = 5.0
    return DriveCycle(f"stop-on-{grade:+.2f}", t, v).with_grade(grade)


@pytest.mark.parametrize("grade", [0.05, -0.05])
def test_stop_on_a_grade_is_held_by_the_brakes(sedan, grade):
    traj = hevgym.simulate(sedan, _grade_stop_cycle(grade), mode="forward")
    held = _held(traj)
    assert held.sum() >= 10
    assert np.all(traj.speed_mps[held] == 0.0)
    assert np.all(traj.b_torque_nm[held] == 0.0)  # B does not hold the car on the grade
    assert np.all((traj.flags[held] & FRICTION_BRAKE) != 0)
    # The brakes react the grade: m g sin(theta) at the wheels, shaft-equivalent, with the
    # sign of the shaft balance T_B + T_E - T_brk = T_shaft (negative uphill).
    pt = hevgym.powertrain.eecvt.EECVT(sedan)
    t_grade = float(pt.demand(0.0, 0.0, 1.0, grade).shaft_torque_nm)
    np.testing.assert_allclose(traj.brake_torque_nm[held], -t_grade, rtol=1e-12)
    assert traj.summary()["energy_residual_frac"] <= 1e-9
    # The launch off the grade follows the trace.
    assert traj.summary()["max_speed_error_mps"] <= 0.2


def test_segments_equal_stepwise_with_holds_on_a_grade(sedan):
    cyc = _grade_stop_cycle(0.05)
    a = hevgym.simulate(sedan, cyc, mode="forward")
    b = hevgym.simulate(sedan, cyc, mode="forward", forward_stepwise=True)
    assert np.array_equal(a.state, b.state)
    assert np.array_equal(a.flags, b.flags)
    np.testing.assert_allclose(a.speed_mps, b.speed_mps, atol=1e-9)
    np.testing.assert_allclose(a.brake_torque_nm, b.brake_torque_nm, atol=1e-9)
    np.testing.assert_allclose(a.soc, b.soc, atol=1e-9)
