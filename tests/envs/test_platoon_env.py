"""The PettingZoo platoon env: API, spaces, determinism, reward terms, termination, the
reference controllers (LQR, ACC) and the compare harness. Short roads keep it fast."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from pettingzoo.test import parallel_api_test

from baselines.acc import ACC
from hevgym.envs import platoon_spaces as S
from hevgym.envs.platoon_eval import compare, run_episode
from hevgym.envs.platoon_policies import LQRAdapter
from hevgym.envs.platoon_v0 import PlatoonParallelEnv, parallel_env
from hevgym.errors import ActionError, ConfigError
from hevgym.platoon.road import flat_road

SHORT = {"road_length_m": 300.0}


def fast_env(**kw) -> PlatoonParallelEnv:
    return parallel_env(**{"model": "simple", **SHORT, **kw})


def rollout(env, policy, seed):
    """Observations, rewards and infos of a whole episode (policy: obs -> actions)."""
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    while env.agents:
        obs, rew, term, trunc, info = env.step(policy(obs))
        trace.append((obs, rew, term, trunc, info))
    return trace


def test_parallel_api_test_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(fast_env(), num_cycles=400)
        parallel_api_test(parallel_env(road_length_m=100.0), num_cycles=15)  # full EECVT


def test_aec_view_passes_the_aec_api_test():
    from pettingzoo.test import api_test

    from hevgym.envs import platoon_v0

    api_test(platoon_v0.env(model="simple", **SHORT), num_cycles=100)


def test_native_parallel_env_with_identical_cached_spaces():
    env = fast_env()
    a0, a1 = env.possible_agents[:2]
    assert env.possible_agents == ["vehicle_0", "vehicle_1", "vehicle_2"]
    assert env.observation_space(a0) is env.observation_space(a0)
    assert env.observation_space(a0) is env.observation_space(a1)
    assert env.action_space(a0) is env.action_space(a1)
    assert env.action_space(a0).shape == (1,)
    assert np.all(env.action_space(a0).low == -1) and np.all(env.action_space(a0).high == 1)


def test_docstring_table_matches_observation_space():
    doc = PlatoonParallelEnv.__doc__
    space = fast_env().observation_space("vehicle_0")
    assert space.shape == (len(S.OBS_ROWS),)
    for i, row in enumerate(S.OBS_ROWS):
        line = f"| {i} | {row.name} | {row.unit} | {row.low:g} | {row.high:g} |"
        assert line in doc
        assert space.low[i] == np.float32(row.low) and space.high[i] == np.float32(row.high)
    assert "{observation_table}" not in doc


def test_observations_and_state_stay_in_their_spaces():
    env = fast_env()
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=3)
    while env.agents:
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), (a, o)
        assert env.state_space.contains(env.state())
        obs, *_ = env.step({a: rng.uniform(-0.3, 1.0, 1) for a in env.agents})


def test_seeded_determinism_over_a_whole_episode():
    def noisy(seed):
        rng = np.random.default_rng(seed)
        return lambda obs: {a: rng.uniform(-1, 1, (1,)).astype(np.float32) for a in obs}

    for env_kw in ({"model": "simple"}, {"model": "full", "road_length_m": 120.0}):
        e1, e2 = fast_env(**env_kw), fast_env(**env_kw)
        t1, t2 = rollout(e1, noisy(7), seed=11), rollout(e2, noisy(7), seed=11)
        assert len(t1) == len(t2) > 2
        for a in t1[0]:
            np.testing.assert_array_equal(t1[0][a], t2[0][a])
        for (o1, r1, *_, i1), (o2, r2, *_, i2) in zip(t1[1:], t2[1:], strict=True):
            assert r1 == r2 and i1 == i2
            for a in o1:
                np.testing.assert_array_equal(o1[a], o2[a])
    # ... and a different seed draws a different road
    e = fast_env()
    e.reset(seed=1)
    g1 = e.road.grades
    e.reset(seed=2)
    assert e.road.grades != g1


def test_reward_terms_sum_and_match_eq_539():
    env = fast_env(alpha=2.0e4)
    lqr = LQRAdapter(env)
    obs, _ = env.reset(seed=0)
    lqr.reset()
    for _ in range(30):
        obs, rew, _, _, info = env.step(lqr.act(obs))
        for a, inf in info.items():
            total = inf["reward_energy"] + inf["reward_headway"] + inf["reward_collision"]
            assert rew[a] == pytest.approx(total, rel=1e-12, abs=1e-15)
            assert inf["energy_j"] == pytest.approx(inf["fuel_energy_j"] + inf["battery_energy_j"])
            assert inf["reward_energy"] == pytest.approx(-inf["energy_j"] / env.energy_scale_j)
            e = inf["headway_error_m"]
            assert inf["reward_headway"] == pytest.approx(-2.0e4 * e * e * env.dt_s / 1e5)
    # the headway error is d - d0 - h v for followers and d for the leader (Eq. 5.23)
    i1 = info["vehicle_1"]
    assert i1["headway_error_m"] == pytest.approx(
        i1["headway_m"] - env.d0_m - env.headway_s * i1["speed_mps"]
    )
    assert info["vehicle_0"]["headway_error_m"] == info["vehicle_0"]["headway_m"]


def test_force_mapping_is_piecewise_linear_and_inverted():
    env = fast_env()
    u = np.array([-1.0, -0.25, 0.0, 0.5, 1.0])
    tmax, bmax = env.traction_max_n[0], env.brake_max_n[0]
    f = S.action_to_force(u, tmax, bmax)
    np.testing.assert_allclose(f, [-bmax, -0.25 * bmax, 0.0, 0.5 * tmax, tmax])
    np.testing.assert_allclose(S.force_to_action(f, tmax, bmax), u)
    assert bmax == pytest.approx(0.8 * 9.81 * env.platoon.vehicles[0].mass_kg, rel=1e-3)
    _obs, _ = env.reset(seed=0)
    _, _, _, _, info = env.step({a: np.array([0.5]) for a in env.agents})
    assert info["vehicle_0"]["force_command_n"] == pytest.approx(0.5 * tmax)


def test_bad_actions_raise():
    env = fast_env()
    env.reset(seed=0)
    with pytest.raises(ActionError, match="missing"):
        env.step({"vehicle_0": [0.0], "vehicle_1": [0.0]})
    with pytest.raises(ActionError, match="unexpected"):
        env.step({a: [0.0] for a in [*env.agents, "vehicle_9"]})
    with pytest.raises(ActionError, match="not finite"):
        env.step({a: [np.nan] for a in env.agents})
    with pytest.raises(ActionError, match="entries"):
        env.step({a: [0.0, 0.0] for a in env.agents})
    _, _, _, _, info = env.step({a: [3.0] for a in env.agents})
    assert info["vehicle_0"]["action_clipped"]


def test_collision_terminates_every_agent_with_the_penalty():
    env = fast_env(initial_speed_mps=15.0, collision_penalty=50.0)
    env.reset(seed=0)
    act = {"vehicle_0": [-1.0], "vehicle_1": [1.0], "vehicle_2": [1.0]}
    for _ in range(40):
        _, _rew, term, trunc, info = env.step(act)
        if any(term.values()):
            break
    assert all(term.values()) and not any(trunc.values())
    assert info["vehicle_1"]["collision"] and info["vehicle_1"]["headway_m"] < env.min_gap_m
    assert all(i["reward_collision"] == -50.0 for i in info.values())
    assert env.agents == []
    with pytest.raises(ResetNeeded):
        env.step({})


def test_road_end_terminates_after_schedule_and_tail():
    env = fast_env()
    acc = ACC.from_env(env)
    trace = rollout(env, acc.act, seed=4)
    steps = len(trace) - 1
    assert steps == env.n_steps == int(np.ceil((env.schedule.duration_s + env.tail_s) / 0.5))
    last = trace[-1]
    assert all(last[2].values()) and not last[4]["vehicle_0"]["collision"]
    assert env.road.length_m == pytest.approx(300.0)


def test_communicated_acceleration_is_delayed():
    env = fast_env(comm_delay_s=1.0)  # two steps
    assert env.delay_steps == 2
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    accel0, seen = [], []
    for _ in range(8):
        obs, _, _, _, info = env.step({a: rng.uniform(0, 1, 1) for a in env.agents})
        accel0.append(info["vehicle_0"]["accel_mps2"])
        seen.append(S.decode(obs["vehicle_1"], "predecessor_accel"))
    np.testing.assert_allclose(seen[2:], accel0[:-2], rtol=1e-6, atol=1e-6)
    assert seen[0] == 0.0 and seen[1] == 0.0
    with pytest.raises(ConfigError, match="multiple"):
        fast_env(comm_delay_s=0.3)


def test_config_errors():
    with pytest.raises(ConfigError):
        fast_env(n_vehicles=0)
    with pytest.raises(ConfigError):
        fast_env(vehicles=["van-ch5"])
    with pytest.raises(ConfigError):
        fast_env(model="exact")
    with pytest.raises(TypeError):
        fast_env(no_such_option=1)
    with pytest.raises(ResetNeeded):
        fast_env().state()


def test_step_agrees_with_the_platoon_package_functions():
    """The env's per-step shortcuts (cached road arrays, inlined headways, the drag model,
    state() read from the observation matrix) give what the package's functions give."""
    from hevgym.platoon.drag import drag_reduction

    env = fast_env(comm_delay_s=0.5, initial_speed_mps=12.0)
    rng = np.random.default_rng(8)
    obs, _ = env.reset(seed=8)
    while env.agents:
        q, v, gaps = env.q.copy(), env.v.copy(), env._gaps.copy()
        obs, _, _, _, info = env.step({a: rng.uniform(-0.5, 0.8, (1,)) for a in env.agents})
        p = env.platoon
        grade = env.road.grade(q)
        dr = drag_reduction(p.per_vehicle("drag_coefficient"), p.per_vehicle("frontal_area_m2"),
                            gaps, v, p.v0_mps)  # fmt: skip
        rows = [info[a] for a in env.possible_agents]
        np.testing.assert_array_equal([r["grade"] for r in rows], grade)
        np.testing.assert_array_equal([r["drag_reduction"] for r in rows], dr)
        gaps_now = p.gaps_m(env._q_des[env.k], env.q)
        np.testing.assert_array_equal([r["headway_m"] for r in rows], gaps_now)
        ahead = S.decode(np.stack([obs[a] for a in env.possible_agents]), "grade_ahead")
        np.testing.assert_allclose(ahead, env.road.grade(env.q + env.lookahead_m), atol=1e-7)
        err = gaps_now - p.gap0_m - np.where(np.arange(env.n) > 0, env.headway_s, 0.0) * env.v
        per = np.stack([env.v / S.SPEED_SCALE_MPS, env.a / S.ACCEL_SCALE_MPS2,
                        gaps_now / S.HEADWAY_SCALE_M, err / S.HEADWAY_ERROR_SCALE_M, env.soc,
                        env.road.grade(env.q) / S.GRADE_SCALE], axis=-1).ravel()  # fmt: skip
        glob = [env._v_des[env.k] / S.SPEED_SCALE_MPS, env._a_des[env.k] / S.ACCEL_SCALE_MPS2,
                env.k / env.n_steps]  # fmt: skip
        low, high = env.state_space.low, env.state_space.high
        expected = np.clip(np.concatenate([per, glob]), low, high).astype(np.float32)
        np.testing.assert_array_equal(env.state(), expected)


def test_lqr_adapter_reads_what_the_lqr_expects():
    env = fast_env()
    lqr = LQRAdapter(env)
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        obs, *_ = env.step(lqr.act(obs))
    m = lqr.lqr_observations(obs)
    np.testing.assert_allclose(m[:, 0], env._gaps, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(m[:, 1], env.v, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(m[:, 2], env._v_des[env.k], rtol=1e-6)


@pytest.mark.parametrize("make", [LQRAdapter.from_env, ACC.from_env])
def test_reference_controllers_never_collide_on_random_grades(make):
    env = fast_env(road_length_m=600.0, schedule="random")
    pol = make(env)
    for seed in range(10):
        ep = run_episode(env, pol, seed)
        assert not ep["collided"], seed
        assert ep["min_gap_m"] > 3.0 and ep["max_headway_error_m"] < 10.0
    full = parallel_env(road_length_m=200.0)
    ep = run_episode(full, make(full), 0)
    assert not ep["collided"] and ep["max_headway_error_m"] < 10.0


def test_acc_is_decentralised():
    env = fast_env()
    acc = ACC.from_env(env)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(acc.act(obs))
    both = acc.act(obs)
    alone = acc.act({"vehicle_2": obs["vehicle_2"]})
    np.testing.assert_array_equal(both["vehicle_2"], alone["vehicle_2"])
    u, _ = acc.predict(obs["vehicle_1"])
    np.testing.assert_array_equal(u, both["vehicle_1"])


def test_compare_rows_and_string_stability():
    out = compare(["lqr", "acc"], 1, **{"model": "simple", **SHORT})
    keys = {"policy", "energy_mj", "max_headway_error_m", "collisions",
            "string_stability_l2_gain", "wall_s"}  # fmt: skip
    assert [r["policy"] for r in out["results"]] == ["lqr", "acc"]
    for r in out["results"]:
        assert keys <= set(r) and r["collisions"] == 0 and r["energy_mj"] > 0
        assert np.isfinite(r["string_stability_l2_gain"]) and r["string_stability_l2_gain"] > 0
    with pytest.raises(ConfigError):
        compare(["mpc"], 1, **SHORT)


def test_flat_road_and_fixed_schedule_are_used_as_given():
    road = flat_road(400.0)
    env = fast_env(road=road)
    env.reset(seed=0)
    assert env.road is road and env.road_length_m == 400.0
    obs, _ = env.reset(seed=5)
    assert S.decode(obs["vehicle_0"], "grade") == 0.0


def test_supersuit_vectorisation_for_parameter_sharing():
    pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    from agents.platoon import make_vec_env

    vec = make_vec_env(2, seed=0, **SHORT)
    assert vec.num_envs == 6
    obs = vec.reset()
    assert obs.shape == (6, len(S.OBS_ROWS))
    obs, rew, done, _info = vec.step(np.zeros((6, 1), dtype=np.float32))
    assert rew.shape == (6,) and not done.any()
    # the shared policy's numpy forward pass is SB3's deterministic predict
    from stable_baselines3 import PPO

    from hevgym.envs.platoon_eval import SharedPolicy

    model = PPO("MlpPolicy", vec, n_steps=8, batch_size=8, seed=0, device="cpu")
    shared = SharedPolicy(model)
    x = np.random.default_rng(0).uniform(-1, 1, (20, len(S.OBS_ROWS))).astype(np.float32)
    ref, _ = model.predict(x, deterministic=True)
    assert shared._layers is not None
    np.testing.assert_allclose(shared.actions_for(x), ref, atol=1e-5)
    vec.close()


def test_shared_ppo_training_smoke_is_reproducible(tmp_path, check_same_ppo_policies):
    pytest.importorskip("supersuit")
    pytest.importorskip("torch")

    from agents.platoon import train_shared_ppo

    kw = {
        "timesteps": 96,
        "num_envs": 1,
        "env_kwargs": {"road_length_m": 60.0},
        "ppo_kwargs": {"n_steps": 32, "batch_size": 48, "n_epochs": 1},
        "warm_start_episodes": 1,
    }
    paths = [train_shared_ppo(tmp_path / f"run{i}.zip", **kw) for i in range(2)]
    check_same_ppo_policies(paths)
    card = (tmp_path / "run0.json").read_text()
    assert '"parameter_sharing": true' in card and '"timesteps": 96' in card


def test_ansi_render_and_copy():
    import copy

    env = fast_env(render_mode="ansi")
    env.reset(seed=0)
    assert env.render().startswith("t=    0.0s")
    twin = copy.deepcopy(env)  # SuperSuit copies the env this way
    a = {x: np.array([0.3], np.float32) for x in env.agents}
    o1, r1, *_ = env.step(a)
    o2, r2, *_ = twin.step(a)
    assert r1 == r2
    np.testing.assert_array_equal(o1["vehicle_2"], o2["vehicle_2"])
    with pytest.raises(ConfigError):
        fast_env(render_mode="human")
