"""The native vector env of the platoon: K platoons on one batch reproduce K ParallelEnvs
step for step (observations, rewards, terminations, infos), across resets and collisions."""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.envs.platoon_v0 import parallel_env, vector_env
from hevgym.envs.platoon_vector import INFO_KEYS, interp_rows
from hevgym.errors import ActionError, ConfigError
from hevgym.platoon.road import random_profile


def test_interp_rows_is_np_interp_bit_for_bit():
    rng = np.random.default_rng(3)
    roads = [random_profile(rng, float(length)) for length in (150.0, 900.0, 2439.3)]
    size = max(len(r.positions_m) for r in roads)
    xp = np.full((3, size), np.inf)
    fp = np.zeros((3, size))
    slopes = np.zeros((3, size - 1))
    last = np.zeros(3, dtype=np.int64)
    for i, r in enumerate(roads):
        x, g = np.asarray(r.positions_m), np.asarray(r.grades)
        xp[i, : x.size], fp[i, : x.size], fp[i, x.size :] = x, g, g[-1]
        slopes[i, : x.size - 1] = (g[1:] - g[:-1]) / (x[1:] - x[:-1])
        last[i] = x.size - 1
    q = rng.uniform(-100.0, 2600.0, (3, 500))
    q[:, :3] = xp[:, :3]  # on knots
    q[np.arange(3), 3] = xp[np.arange(3), last]  # on the last knot
    got = interp_rows(q, xp, fp, slopes, last)
    for i, r in enumerate(roads):
        np.testing.assert_array_equal(got[i], np.interp(q[i], r.positions_m, r.grades))


def _policy(kind: int, rng: np.random.Generator, n: int) -> np.ndarray:
    """Actions of one platoon: random, or leader braking with followers at full power."""
    if kind == 1:
        return np.concatenate([[-1.0], np.ones(n - 1)])[:, None]
    return rng.uniform(-1.2, 1.2, (n, 1))  # outside [-1, 1] at times: clipping


def _check_against_parallel_envs(kw: dict, k_envs: int, n_steps: int, seed: int) -> dict:
    vec = vector_env(k_envs, **kw)
    singles = [parallel_env(**kw) for _ in range(k_envs)]
    obs, _ = vec.reset(seed=seed)
    ref = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    agents = singles[0].possible_agents
    rng = np.random.default_rng(seed)
    seen = {"resets": 0, "collisions": 0}
    for _ in range(n_steps):
        for i, e in enumerate(singles):
            np.testing.assert_array_equal(obs[i], np.stack([ref[i][a] for a in agents]))
            np.testing.assert_array_equal(vec.state()[i], e.state())
        # sub-env 1 crashes its platoon in its first episode, then drives randomly
        kinds = [1 if (i == 1 and seen["resets"] == 0) else 0 for i in range(k_envs)]
        acts = np.stack([_policy(kind, rng, vec.n) for kind in kinds]).astype(np.float32)
        obs, rew, term, trunc, info = vec.step(acts)
        assert not trunc.any()
        for i, e in enumerate(singles):
            o, r, te, _, inf = e.step({a: acts[i, j] for j, a in
                                       enumerate(agents)})  # fmt: skip
            np.testing.assert_array_equal(rew[i], [r[a] for a in agents])
            np.testing.assert_array_equal(term[i], [te[a] for a in agents])
            for key in INFO_KEYS:
                np.testing.assert_array_equal(info[key][i], [inf[a][key] for a in agents],
                                              err_msg=key)  # fmt: skip
            if e.agents:
                ref[i] = o
                continue
            assert info["_final_obs"][i]
            np.testing.assert_array_equal(info["final_obs"][i], np.stack([o[a] for a in agents]))
            np.testing.assert_array_equal(info["final_state"][i], e.state())
            seen["resets"] += 1
            seen["collisions"] += bool(inf[agents[0]]["collision"])
            ref[i] = e.reset()[0]
    return seen


def test_sub_envs_equal_parallel_envs_across_resets_and_a_collision():
    kw = {"model": "simple", "road_length_m": 120.0, "schedule": "random",
          "comm_delay_s": 1.0, "initial_speed_mps": 5.0}  # fmt: skip
    seen = _check_against_parallel_envs(kw, 3, 160, seed=21)
    assert seen["collisions"] >= 1 and seen["resets"] > seen["collisions"]


@pytest.mark.parametrize("vehicles", [None, ["heavy-ch5", "medium-ch5", "light-ch5"]])
def test_full_model_sub_envs_equal_parallel_envs(vehicles):
    # vans: one powertrain for the whole batch; heavy-medium-light: one call per type
    kw = {"model": "full", "road_length_m": 40.0, "d0_m": 4.0, "vehicles": vehicles}
    seen = _check_against_parallel_envs(kw, 2, 40, seed=4)
    assert seen["resets"] >= 1 and seen["collisions"] >= 1


def test_spaces_errors_and_seeding():
    vec = vector_env(4, model="simple", road_length_m=100.0)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4, 3, vec.single_observation_space.shape[0])
    assert vec.observation_space.contains(obs) and vec.state_space.contains(vec.state())
    again, _ = vector_env(4, model="simple", road_length_m=100.0).reset(seed=0)
    np.testing.assert_array_equal(obs, again)
    other, _ = vec.reset(seed=[7, 8, 9, 10])
    single, _ = parallel_env(model="simple", road_length_m=100.0).reset(seed=9)
    np.testing.assert_array_equal(other[2], np.stack(list(single.values())))
    with pytest.raises(ActionError, match="shape"):
        vec.step(np.zeros((4, 2)))
    bad = np.zeros((4, 3, 1))
    bad[1, 2] = np.nan
    with pytest.raises(ActionError, match="finite"):
        vec.step(bad)
    with pytest.raises(ConfigError, match="num_envs"):
        vector_env(0)
    with pytest.raises(ConfigError, match="seeds"):
        vec.reset(seed=[1, 2])


def test_native_sb3_vec_env_gives_supersuits_streams():
    pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    from agents.platoon import make_vec_env

    kw = {"road_length_m": 60.0, "schedule": "random"}
    ss, native = (make_vec_env(2, seed=3, vectoriser=v, **kw) for v in ("supersuit", "native"))
    assert native.num_envs == ss.num_envs == 6
    np.testing.assert_array_equal(native.reset(), ss.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(60):
        act = rng.uniform(-1.0, 1.0, (6, 1)).astype(np.float32)
        got, want = native.step(act), ss.step(act)
        for a, b in zip(got[:3], want[:3], strict=True):
            np.testing.assert_array_equal(a, b)
        assert got[0].dtype == want[0].dtype and got[1].dtype == want[1].dtype
        for a, b in zip(got[3], want[3], strict=True):
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
                ends += 1
    assert ends >= 6
    with pytest.raises(ConfigError, match="vectoriser"):
        make_vec_env(1, vectoriser="ray")


def test_shared_ppo_trains_the_same_policy_on_either_vectoriser(
    tmp_path, check_same_ppo_policies, leaves_no_sb3_folders
):
    pytest.importorskip("supersuit")
    pytest.importorskip("torch")

    from agents.platoon import train_shared_ppo

    kw = {
        "timesteps": 96,
        "num_envs": 2,
        "env_kwargs": {"road_length_m": 60.0},
        "ppo_kwargs": {"n_steps": 16, "batch_size": 48, "n_epochs": 1},
        "warm_start": None,
    }
    paths = [train_shared_ppo(tmp_path / f"{v}.zip", vectoriser=v, **kw)
             for v in ("supersuit", "native")]  # fmt: skip
    check_same_ppo_policies(paths)
