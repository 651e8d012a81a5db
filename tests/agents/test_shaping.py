"""The surplus-priced reward, the ECMS action layer, the SAC warm start's std and actor hold."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hevgym.errors import ConfigError


def _episode(env, policy):
    obs, _ = env.reset(seed=0)
    rewards, infos = [], []
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        rewards.append(float(r))
        infos.append(info)
        if term or trunc:
            return np.array(rewards), infos


@pytest.mark.parametrize("fraction", [0.0, 0.7, 1.0])
def test_surplus_credit_return_telescopes_to_fuel_and_the_priced_final_soc(
    short_cycle_csv, fraction
):
    from agents.factories import make_env, resolve_cycle

    env = make_env(
        "EECVT-UDDS-v0", {"cycle": resolve_cycle(short_cycle_csv)}, monitor=False,
        surplus_credit=fraction,
    )  # fmt: skip
    base = env.unwrapped

    def charge(obs):  # engine at 60 % of the line's power: the battery gains charge
        return np.array([0.2], dtype=np.float32)

    rewards, infos = _episode(env, charge)
    summary = infos[-1]["episode_summary"]
    s0, s1 = summary["soc_initial"], summary["soc_final"]
    assert s1 > s0  # the test needs a surplus
    speed = sum(i["reward_speed"] for i in infos)
    expected = -summary["fuel_g"] + fraction * base.eta_d_g * (s1 - s0) + speed
    assert rewards.sum() == pytest.approx(expected, rel=1e-9, abs=1e-9)
    # at fraction 1 the shaped reward is the env's own, step by step
    if fraction == 1.0:
        env_soc = np.array([i["reward_soc_env"] for i in infos])
        np.testing.assert_allclose([i["reward_soc"] for i in infos], env_soc, atol=1e-9)


def test_surplus_credit_prices_a_deficit_at_eta_d(short_cycle_csv):
    from agents.factories import make_env, resolve_cycle

    env = make_env(
        "EECVT-UDDS-v0", {"cycle": resolve_cycle(short_cycle_csv)}, monitor=False,
        surplus_credit=0.3,
    )  # fmt: skip

    def electric(obs):
        return np.array([-1.0], dtype=np.float32)

    rewards, infos = _episode(env, electric)
    summary = infos[-1]["episode_summary"]
    assert summary["soc_final"] < summary["soc_initial"]
    # below the initial SOC the price is the env's: the same return as without the wrapper
    assert rewards.sum() == pytest.approx(summary["episode_return"], rel=1e-9)


def test_surplus_credit_rejects_a_fraction_outside_0_1():
    from agents.factories import make_env

    with pytest.raises(ConfigError, match="surplus_credit"):
        make_env("EECVT-UDDS-v0", {}, monitor=False, surplus_credit=1.5)


def test_ecms_layer_at_zero_is_adaptive_ecms_from_the_observation_alone(short_cycle_csv):
    import gymnasium as gym

    import hevgym  # noqa: F401
    from agents.ecms_layer import EquivalenceLayer
    from agents.factories import resolve_cycle
    from baselines import AdaptiveECMS

    env = gym.make("EECVT-UDDS-v0", cycle=resolve_cycle(short_cycle_csv))
    obs, _ = env.reset(seed=0)
    layer = EquivalenceLayer(env, log_range=0.25)
    teacher = AdaptiveECMS.from_env(env)
    higher = 0
    for _ in range(120):
        u_ref, _ = teacher.predict(obs)
        u = layer(obs.copy(), np.zeros((1, 1)))[0]
        assert u[0] == pytest.approx(float(u_ref[0]), abs=1e-12)
        # a dearer battery (a = 1) never asks the engine for less power
        up = layer(obs.copy(), np.ones((1, 1)))[0]
        assert up[0] >= u[0] - 1e-12
        higher += up[0] > u[0]
        obs, *_ = env.step(u)
    assert higher > 0  # and sometimes for more


def test_ecms_layer_spec_is_checked():
    from agents.ecms_layer import check_spec

    check_spec({"kind": "aecms_equivalence", "log_range": 0.2})
    with pytest.raises(ConfigError, match="kind"):
        check_spec({"kind": "ecms", "log_range": 0.2})
    with pytest.raises(ConfigError, match="unknown"):
        check_spec({"kind": "aecms_equivalence", "range": 0.2})
    with pytest.raises(ConfigError, match="log_range"):
        check_spec({"kind": "aecms_equivalence", "log_range": -1.0})


def test_ppo_through_the_ecms_layer_trains_saves_and_loads(tmp_path, short_cycle_csv, make_spec):
    import agents
    from agents.callbacks import read_history
    from agents.evaluate import evaluate_cycles
    from agents.train import run

    layer = {"kind": "aecms_equivalence", "log_range": 0.25}
    spec = make_spec("ppo", tmp_path / "run", short_cycle_csv, 256, action_layer=layer)
    spec.config = spec.config.with_overrides({"init_action": 0.0, "surplus_credit": 0.7})
    card = run(spec)
    policy = agents.load(tmp_path / "run" / "model.zip")
    assert policy.layer is not None and policy.layer.log_range == 0.25
    (row,) = evaluate_cycles(policy, "EECVT-UDDS-v0", [short_cycle_csv])
    assert row["mpg_soc_corrected"] == pytest.approx(
        card["evaluation"]["final"][0]["mpg_soc_corrected"], rel=1e-12
    )
    # the 0-step evaluation is adaptive ECMS itself (mean action 0 at initialisation)
    from agents.factories import resolve_cycle
    from hevgym.evaluation import compare

    first = read_history(tmp_path / "run" / "eval_history.csv")[0]
    assert first["timesteps"] == "0"
    cycle = resolve_cycle(short_cycle_csv)
    (ref,) = compare("EECVT-UDDS-v0", ["aecms"], cycles=[cycle], progress=False)
    assert float(first["mpg_soc_corrected"]) == pytest.approx(
        ref.row["mpg_soc_corrected"], rel=1e-3
    )


def test_action_layer_and_a_teacher_exclude_each_other():
    from agents.config import load_config

    with pytest.raises(ConfigError, match="exclude"):
        load_config("ppo").with_overrides(
            {
                "action_layer": {"kind": "aecms_equivalence", "log_range": 0.2},
                "warm_start.teacher": "aecms",
            }
        )


def test_sac_warm_start_sets_the_std_and_the_hold_keeps_the_actor(
    tmp_path, short_cycle_csv, make_spec, leaves_no_sb3_folders
):
    import torch

    import agents
    from agents.train import run

    over = {
        "warm_start.teacher": "rule",
        "warm_start.episodes": 1,
        "warm_start.epochs": 5,
        "warm_start.critic_steps": 20,
        "warm_start.log_std": -2.0,
        "warm_start.actor_hold_steps": 10_000,  # longer than the run: the actor never moves
        "hyperparams.learning_starts": 0,
    }
    spec = make_spec("sac", tmp_path / "run", short_cycle_csv, 300, **over)
    card = run(spec)
    stats = json.loads((tmp_path / "run" / "warm_start.json").read_text())
    assert stats["log_std"] == -2.0 and stats["critic_pretrain_updates"] == 20
    assert card["gradient_updates"] == 300 and card["actor_updates"] == 0
    model = agents.load(tmp_path / "run" / "model.zip").model
    layer = model.actor.log_std
    assert torch.count_nonzero(layer.weight) == 0
    assert torch.allclose(layer.bias, torch.full_like(layer.bias, -2.0))


def test_synthetic_cycle_specs_are_seeded_and_checked():
    from agents.factories import resolve_cycle

    a, b = resolve_cycle("synthetic:7:300"), resolve_cycle("synthetic:7:300")
    np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
    assert a.name == "synthetic_s7" and a.time_s[-1] == pytest.approx(300.0, abs=1.0)
    assert not np.array_equal(a.speed_mps, resolve_cycle("synthetic:8:300").speed_mps)
    with pytest.raises(ConfigError, match="synthetic"):
        resolve_cycle("synthetic:x")


def test_actor_lr_scale_slows_the_actor_not_the_critics(tmp_path, short_cycle_csv, make_spec):
    import torch

    import agents
    from agents.train import run

    moved = {}
    for scale in (1.0, 1e-3):
        over = {
            "warm_start.teacher": "rule",
            "warm_start.episodes": 1,
            "warm_start.epochs": 5,
            "warm_start.critic_steps": 0,
            "warm_start.actor_lr_scale": scale,
            "hyperparams.learning_starts": 0,
            "eval.freq": 100_000,  # only the 0-step evaluation: best_model is the warm start
        }
        out = tmp_path / f"s{scale}"
        spec = make_spec("sac", out, short_cycle_csv, 200, **over)
        run(spec)
        first = agents.load(out / "best_model.zip").model  # the 0-step evaluation's model
        last = agents.load(out / "model.zip").model

        def delta(a, b):
            return max(
                float(torch.max(torch.abs(p - q)).detach())
                for p, q in zip(a.parameters(), b.parameters(), strict=True)
            )

        moved[scale] = (delta(first.actor, last.actor), delta(first.critic, last.critic))
    assert moved[1e-3][0] < 0.05 * moved[1.0][0]  # the actor barely moved
    assert moved[1e-3][1] > 0.2 * moved[1.0][1]  # the critics learnt as before
