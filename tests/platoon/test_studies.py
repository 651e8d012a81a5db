"""Study helpers of Section 5.5 (the Fig. 5.9 / 5.11 decomposition)."""

import numpy as np
import pytest

from hevgym.errors import ConfigError
from hevgym.platoon.optimise import PlatoonProblem
from hevgym.platoon.road import random_profile
from hevgym.platoon.studies import SEED_TABLE_5_7, STUDIES, _decompose, run_study
from hevgym.platoon.vehicles import heterogeneous


def test_decomposition_cases_against_decoupled_baseline():
    road = random_profile(np.random.default_rng(2), 300.0)
    problem = PlatoonProblem(heterogeneous(2, 5.0), road, n_dc=3, dt_s=1.0)
    # "Optimised" design: the same schedule with stiffer controllers.
    x_opt = problem.x0.copy()
    x_opt[problem.n_dc :] = np.concatenate([np.full(6, 10.0), np.full(3, 1.0)])
    rows = _decompose("order_2", problem, x_opt)
    assert [r["case"] for r in rows] == ["order_2_case_2", "order_2_case_3", "order_2_case_4"]
    by = {r["case"][-1]: r for r in rows}
    # Case 3 is case 1 with the platoon's drag reduction: it must use less energy.
    assert by["3"]["energy_mj"] < by["3"]["energy_case1_mj"]
    assert by["3"]["energy_saving_pct"] > 0
    # Case 1's energy is the same reference for every row.
    assert len({r["energy_case1_mj"] for r in rows}) == 1
    for r in rows:
        assert r["energy_saving_pct"] == pytest.approx(
            100 * (1 - r["energy_mj"] / r["energy_case1_mj"])
        )


def test_all_seed_cases_are_defined():
    assert set(SEED_TABLE_5_7) == set(range(1, 7))  # Table 5.6's six orders
    assert set(STUDIES) == {"homogeneous", "heterogeneous", "scenarios", "decomposition"}
    with pytest.raises(ConfigError, match="study"):
        run_study("nonsense")
