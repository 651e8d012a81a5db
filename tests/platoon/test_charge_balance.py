"""Charge-balanced evaluation: the ECMS factor that zeroes the net cell energy (Eq. 5.12)."""

import json

import numpy as np
import pytest

from hevgym.cli import main
from hevgym.errors import ConfigError, ConvergenceError
from hevgym.platoon.charge_balance import balance_case, charge_balanced, platoon_for_case
from hevgym.platoon.optimise import initial_design
from hevgym.platoon.road import random_profile
from hevgym.platoon.vehicles import homogeneous

L = 400.0


@pytest.fixture(scope="module")
def road():
    return random_profile(np.random.default_rng(3), L)


def test_charge_balanced_episode_has_no_net_cell_energy(road):
    p = homogeneous(2, 10.0)
    x = initial_design(p, L, 4)
    b = charge_balanced(p, road, x, n_dc=4, dt_s=0.5)
    energy = float(b.result.energy_j[0])
    # The ECMS's discrete choices make the net cell energy jump with s (by a few kJ on a
    # road this short), so the tolerance may be missed; the flag then says so.
    assert b.converged == (abs(b.net_cell_energy_j) <= 1e-3 * energy)
    assert abs(b.net_cell_energy_j) <= 5e-3 * energy
    assert float(b.result.fuel_energy_j[0].sum()) == pytest.approx(energy, rel=1e-2)
    # The fixed factor of the studies draws the cells on this road (the reason for this).
    from hevgym.platoon.schedule import DriveSchedule
    from hevgym.platoon.simulate import simulate

    fixed = simulate(p, road, DriveSchedule(L, x[:4]), x[4:], dt_s=0.5)
    assert float(fixed.battery_energy_j[0].sum()) > 10 * abs(b.net_cell_energy_j)
    assert b.equivalence > 2.5


def test_no_root_in_the_bracket_is_an_error_not_a_result(road):
    p = homogeneous(1)
    x = initial_design(p, L, 4)
    with pytest.raises(ConvergenceError, match="does not change sign"):
        charge_balanced(p, road, x, n_dc=4, dt_s=1.0, bounds=(1.0, 1.1))
    with pytest.raises(ConfigError, match="x has shape"):
        charge_balanced(p, road, x[:-1], n_dc=4)
    with pytest.raises(ConfigError, match="bounds="):
        charge_balanced(p, road, x, n_dc=4, bounds=(3.0, 2.0))


def test_case_names_and_the_command(road, tmp_path):
    assert platoon_for_case("homogeneous_d0_3m").standstill_gap_m == (3.0,)
    assert [v.name for v in platoon_for_case("heterogeneous_order_2").vehicles] == [
        "heavy-ch5", "light-ch5", "medium-ch5"
    ]  # fmt: skip
    with pytest.raises(ConfigError, match="not a study case"):
        platoon_for_case("scenario_1")
    p = platoon_for_case("homogeneous_d0_10m")
    x = initial_design(p, L, 4)
    x[4:] = [30.0, 10.0, 30.0, 10.0, 30.0, 30.0]
    row = balance_case({"case": "homogeneous_d0_10m", "x_optimal": x.tolist()}, dt_s=0.5,
                       road=road)  # fmt: skip
    for design in ("initial", "optimal"):
        d = row[design]
        # The flag tells the truth: the ECMS's discrete choices can make the net cell energy
        # jump past the tolerance on a road this short, and then it says so.
        assert d["converged"] == (abs(d["net_cell_energy_mj"]) <= 1e-3 * d["energy_mj"])
        assert abs(d["net_cell_energy_mj"]) < 0.05 * d["energy_mj"]
    assert row["energy_reduction_pct"] == pytest.approx(
        100 * (1 - row["optimal"]["energy_mj"] / row["initial"]["energy_mj"])
    )
    results = tmp_path / "study.json"
    results.write_text(json.dumps({"cases": [{"case": "scenario_1"}]}))
    assert main(["platoon", "charge-balance", "--results", str(results)]) == 2
