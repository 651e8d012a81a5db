"""The env comparison reports the cells' share of the energy and the final SOC."""

import numpy as np
import pytest

from baselines.acc import ACC
from hevgym.envs.platoon_eval import compare, run_episode
from hevgym.envs.platoon_v0 import parallel_env


def test_episode_reports_cell_energy_and_final_soc():
    env = parallel_env(2, model="full", road_length_m=300.0)
    acc = ACC.from_env(env)
    ep = run_episode(env, acc, 4)
    # Re-run the same episode and add the per-step entries by hand.
    obs, _ = env.reset(seed=4)
    cells, energy = 0.0, 0.0
    while env.agents:
        obs, _, _, _, info = env.step(acc.act(obs))
        cells += sum(info[a]["battery_energy_j"] for a in info)
        energy += sum(info[a]["energy_j"] for a in info)
    assert ep["cell_energy_j"] == pytest.approx(cells, rel=1e-12)
    assert ep["energy_j"] == pytest.approx(energy, rel=1e-12)
    assert ep["soc_final"] == pytest.approx(env.soc.tolist(), rel=1e-12)
    # Cells that gave net energy end below their initial SOC, and the other way round.
    soc0 = env.fleet.initial_soc()
    assert np.sign(np.mean(soc0) - np.mean(ep["soc_final"])) == np.sign(ep["cell_energy_j"])


def test_compare_rows_carry_the_cell_terms():
    out = compare(["acc"], 2, model="simple", n_vehicles=2, road_length_m=300.0)
    row = out["results"][0]
    assert {"cell_energy_mj", "soc_final_mean"} <= set(row)
    assert row["soc_final_mean"] == pytest.approx(0.6)  # the power-limit model keeps SOC
