"""Study helpers of Section 5.5 (the Fig. 5.9 / 5.11 decomposition)."""

import json

import numpy as np
import pytest

from hevgym.errors import ConfigError
from hevgym.platoon.optimise import PlatoonProblem
from hevgym.platoon.road import random_profile
from hevgym.platoon.studies import (
    SEED_TABLE_5_7,
    STUDIES,
    _decompose,
    _problem,
    run_case,
    run_study,
)
from hevgym.platoon.vehicles import heterogeneous, homogeneous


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


def test_run_case_reports_each_design_simulated_alone(tmp_path):
    platoon = homogeneous(2, 10.0)
    opts = {"dt_s": 1.0}
    # A finished optimisation state whose "optimum" has stiffer controllers.
    problem = _problem(platoon, opts)
    x_opt = problem.x0.copy()
    x_opt[problem.n_dc :] = [10.0, 10.0, 10.0, 10.0, 1.0, 1.0]
    state = {
        "stage": "done", "x": x_opt.tolist(), "cost_j": 1.0, "x_initial": problem.x0.tolist(),
        "initial_cost_j": 2.0, "history": [], "fails": 0, "wall_s": 0.0,
        "rng_state": np.random.default_rng(0).bit_generator.state,
    }  # fmt: skip
    (tmp_path / "case.json").write_text(json.dumps(state))
    row, problem, _ = run_case(
        "case", platoon, state_dir=tmp_path, options=opts, evaluation_dt_s=0.5
    )
    assert problem.dt_s == 0.5 and row["evaluation_dt_s"] == 0.5
    assert row["at_optimisation_dt"]["dt_s"] == 1.0
    alone = [float(problem.evaluate(x, "full")[0][0]) * 1e-6 for x in (problem.x0, x_opt)]
    assert row["initial_cost_mj"] == pytest.approx(alone[0], rel=1e-12)
    assert row["optimal_cost_mj"] == pytest.approx(alone[1], rel=1e-12)
    # The optimiser's own (batch) values are kept apart.
    assert row["optimiser_optimal_cost_mj"] == pytest.approx(1e-6)
    assert row["max_headway_error_optimal_m"] == pytest.approx(
        max(row["max_headway_error_per_vehicle_optimal_m"])
    )
    assert len(row["_episodes"]) == 2


def test_study_command_refuses_a_report_inside_the_state_folder(tmp_path, capsys):
    from hevgym.cli import main

    argv = ["platoon", "study", "homogeneous", "--d0", "3", "--state-dir", str(tmp_path),
            "--json", str(tmp_path / "homogeneous_d0_3m.json")]  # fmt: skip
    assert main(argv) == 2
    assert "--state-dir" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
