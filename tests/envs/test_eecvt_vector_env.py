"""EECVTVectorEnv: native make_vec, step-for-step agreement with the single env, autoreset,
and a random-action soak over every id."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import hevgym  # noqa: F401
from hevgym.envs.eecvt_env import EECVTEnv
from hevgym.envs.eecvt_vector_env import EECVTVectorEnv
from hevgym.envs.registration import EECVT_IDS
from hevgym.errors import ActionError, ConfigError

#: Step-info keys the single and the vector env share.
COMMON_KEYS = (
    "fuel_g", "soc", "speed_mps", "speed_ref_mps", "speed_error_mps", "power_demand_w",
    "engine_on", "engine_speed_rad_s", "engine_torque_nm", "engine_power_w", "a_speed_rad_s",
    "a_torque_nm", "b_speed_rad_s", "b_torque_nm", "brake_power_w", "battery_power_w",
    "battery_current_a", "limit_flags", "action_clipped", "reward_fuel", "reward_soc",
    "reward_speed", "step_index",
)  # fmt: skip


def test_make_vec_returns_the_native_vector_env():
    for env_id in EECVT_IDS:
        kw = {"random_cycle_s": 30.0} if "Random" in env_id else {}
        envs = gym.make_vec(env_id, num_envs=3, **kw)
        assert isinstance(envs, EECVTVectorEnv)
        assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert envs.single_observation_space == EECVTEnv(**kw).observation_space
        assert envs.observation_space.shape == (3, 19)
        assert envs.action_space.shape == (3, 1)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"cycle": "random", "random_cycle_s": 40.0},  # different cycles; two autoresets
        {"cycle": ["udds", "us06"], "soc_init": (0.3, 0.8)},  # sampled cycles and SOC
        {"cycle": "steep"},  # shortfall: the demand is recomputed from the achieved speed
    ],
)
def test_sub_env_i_matches_the_single_env_step_for_step(kwargs, steep_cycle):
    if kwargs["cycle"] == "steep":
        kwargs = {"cycle": steep_cycle}
    n, seed = 3, 21
    venv = EECVTVectorEnv(num_envs=n, **kwargs)
    singles = [EECVTEnv(**kwargs) for _ in range(n)]
    obs, _ = venv.reset(seed=seed)
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=seed + i)
        np.testing.assert_array_equal(obs[i], o)
    rng = np.random.default_rng(0)
    pending = [False] * n
    ended = 0
    for _ in range(100):
        a = rng.uniform(-1.3, 1.3, (n, 1)).astype(np.float32)
        a[:, 0] = np.where(rng.random(n) < 0.3, -1.0, a[:, 0])
        obs, rew, term, trunc, info = venv.step(a)
        for i, e in enumerate(singles):
            if pending[i]:  # next-step autoreset: the vector env reset this sub-env now
                o, _ = e.reset()
                assert rew[i] == 0.0 and not term[i] and not trunc[i]
                assert not info["_fuel_g"][i]
                pending[i] = False
                np.testing.assert_array_equal(obs[i], o)
                continue
            o, r, t, tr, inf = e.step(a[i])
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r and term[i] == t and trunc[i] == tr
            for key in COMMON_KEYS:
                assert info[key][i] == inf[key], key
            if t:
                pending[i] = True
                ended += 1
                assert info["_episode_summary"][i]
                for key, value in inf["episode_summary"].items():
                    assert info["episode_summary"][key][i] == value, key
    if kwargs["cycle"] == "random":
        assert ended >= n  # every sub-env finished (and was reset) at least once


def test_truncation_by_max_episode_steps():
    venv = gym.make_vec("EECVT-UDDS-v0", num_envs=2, max_episode_steps=5)
    venv.reset(seed=0)
    for _k in range(5):
        _, _, term, trunc, info = venv.step(np.zeros((2, 1), dtype=np.float32))
    assert trunc.all() and not term.any()
    assert info["_episode_summary"].all()
    obs, rew, _, trunc, _ = venv.step(np.zeros((2, 1), dtype=np.float32))
    assert (rew == 0).all() and not trunc.any()
    assert (obs[:, 7] == 0).all()  # cycle fraction back at the start


def test_vector_env_errors_and_pickling():
    venv = EECVTVectorEnv(num_envs=2)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 1)))
    venv.reset(seed=0)
    with pytest.raises(ActionError, match="not finite"):
        venv.step(np.array([[0.0], [np.nan]]))
    with pytest.raises(ActionError, match="shape"):
        venv.step(np.zeros((3, 1)))
    with pytest.raises(ConfigError, match="render"):
        EECVTVectorEnv(num_envs=2, render_mode="rgb_array")
    with pytest.raises(TypeError, match="bogus"):
        EECVTVectorEnv(num_envs=2, bogus=True)
    venv.step(np.zeros((2, 1)))
    clone = pickle.loads(pickle.dumps(venv))
    a = np.array([[0.4], [-0.6]])
    x, y = venv.step(a), clone.step(a)
    np.testing.assert_array_equal(x[0], y[0])
    np.testing.assert_array_equal(x[1], y[1])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 2.5}, r"num_envs=2\.5 must be a whole number"),
        ({"num_envs": True}, "num_envs=True is not a number"),
        ({"num_envs": 0}, r"num_envs=0 is outside the valid range \[1, "),
        ({"num_envs": 2, "max_episode_steps": 7.5}, "max_episode_steps=7.5 must be a whole"),
    ],
)
def test_counts_that_are_not_whole_numbers_are_refused(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        EECVTVectorEnv(**kwargs)


@pytest.mark.parametrize("seed", [1.5, "3", True])
def test_a_seed_that_is_not_an_integer_or_list_is_refused_naming_it(seed):
    venv = EECVTVectorEnv(num_envs=2)
    with pytest.raises(ConfigError, match=f"seed={seed!r} must be None, an integer"):
        venv.reset(seed=seed)


def test_random_actions_every_id_no_exception_no_nan(check_finite_info):
    """2 x 10^4 env-steps of random (partly out-of-range) actions across all ids and seeds.

    (The 10^5-step version is a measured run, see hevgym/benchmarks/envs.py `soak`.)
    """
    total = 0
    budget = 20_000
    rng = np.random.default_rng(2026)
    ids = sorted(EECVT_IDS)
    for _j, env_id in enumerate(ids):
        kw = {"random_cycle_s": 60.0} if "Random" in env_id else {}
        n = 32
        venv = gym.make_vec(env_id, num_envs=n, soc_init=(0.25, 0.85), **kw)
        obs, _ = venv.reset(seed=int(rng.integers(1 << 30)))
        steps = budget // (len(ids) * n)
        for _ in range(steps):
            a = rng.uniform(-1.5, 1.5, (n, 1))
            obs, rew, _term, _trunc, info = venv.step(a)
            assert venv.observation_space.contains(obs)
            assert np.all(np.isfinite(rew))
            check_finite_info(info)
        total += steps * n
    assert total >= budget * 0.99


def test_native_vector_env_equals_gymnasium_sync_vector_env():
    kw = {"random_cycle_s": 30.0, "soc_init": (0.3, 0.8)}
    native = gym.make_vec("EECVT-Random-v0", num_envs=2, **kw)
    sync = gym.make_vec("EECVT-Random-v0", num_envs=2, vectorization_mode="sync", **kw)
    a_obs, _ = native.reset(seed=4)
    b_obs, _ = sync.reset(seed=4)
    np.testing.assert_array_equal(a_obs, b_obs)
    rng = np.random.default_rng(9)
    for _ in range(70):  # two autoresets per sub-env
        act = rng.uniform(-1, 1, (2, 1)).astype(np.float32)
        a, b = native.step(act), sync.step(act)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        if "fuel_g" in b[4]:  # SyncVectorEnv leaves step keys out of a reset step's info
            m = b[4]["_fuel_g"]
            np.testing.assert_array_equal(a[4]["_fuel_g"], m)
            np.testing.assert_array_equal(a[4]["fuel_g"][m], b[4]["fuel_g"][m])


def test_two_vector_envs_same_seed_identical_over_a_whole_udds():
    """Seeded determinism over a whole shipped cycle (1369 steps, random SOC starts)."""
    runs = []
    for _ in range(2):
        venv = gym.make_vec("EECVT-UDDS-v0", num_envs=2, soc_init=(0.3, 0.8))
        obs, _ = venv.reset(seed=7)
        rng = np.random.default_rng(7)
        trace = [obs]
        for _ in range(1369):
            obs, rew, term, _, info = venv.step(rng.uniform(-1, 1, (2, 1)))
            trace += [obs, rew, info["fuel_g"]]
        assert term.all()
        trace.append(info["episode_summary"]["mpg_soc_corrected_eq330"])
        runs.append(trace)
    for x, y in zip(*runs, strict=True):
        np.testing.assert_array_equal(x, y)
