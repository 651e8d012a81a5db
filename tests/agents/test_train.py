"""Smoke training, save/load round trip, seeded reproducibility and resume (seconds each)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agents.callbacks import read_history


def _run(spec, **kwargs):
    from agents.train import run

    return run(spec, **kwargs)


def _observations(n: int = 64) -> np.ndarray:
    import gymnasium as gym

    import hevgym  # noqa: F401

    space = gym.make("EECVT-UDDS-v0").observation_space
    rng = np.random.default_rng(0)
    return rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(np.float32)


@pytest.mark.parametrize(("algo", "steps"), [("ppo", 512), ("sac", 300), ("td3", 250)])
def test_smoke_training_writes_a_complete_run_directory(
    tmp_path, short_cycle_csv, algo, steps, make_spec
):
    card = _run(make_spec(algo, tmp_path / algo, short_cycle_csv, steps))
    root = tmp_path / algo
    for name in (
        "config.yaml",
        "config.json",
        "eval_history.csv",
        "model.zip",
        "model.vecnormalize.pkl",
        "model.json",
        "best_model.zip",
        "best_model.vecnormalize.pkl",
        "checkpoints/last.zip",
        "checkpoints/last.json",
    ):
        assert (root / name).is_file(), name
    assert any((root / "tb").rglob("events.out.tfevents*"))
    assert card["timesteps"] >= steps
    history = read_history(root / "eval_history.csv")
    assert len(history) >= 1
    assert all(math.isfinite(float(r["mpg_soc_corrected"])) for r in history)
    # the resolved config is complete: it rebuilds the same spec
    resolved = json.loads((root / "config.json").read_text())["run"]
    assert resolved["algo"] == algo and resolved["seed"] == 0
    assert resolved["config"]["hyperparams"]["batch_size"] == 64
    if algo == "sac":
        assert (root / "checkpoints/last.replay_buffer.pkl").is_file()


def test_loaded_model_reproduces_training_evaluation_and_actions(
    tmp_path, short_cycle_csv, make_spec
):
    import agents
    from agents.evaluate import evaluate_cycles
    from agents.policy import ObsNormalizer

    card = _run(make_spec("ppo", tmp_path / "run", short_cycle_csv, 512))
    policy = agents.load(tmp_path / "run" / "model.zip")
    assert policy.normalizer is not None
    assert policy.card["algo"] == "ppo" and policy.card["seed"] == 0
    # the normaliser is applied: whole-cycle evaluation matches the one made in training
    (row,) = evaluate_cycles(policy, "EECVT-UDDS-v0", [short_cycle_csv])
    assert row["mpg_soc_corrected"] == pytest.approx(
        card["evaluation"]["final"][0]["mpg_soc_corrected"], rel=1e-12
    )
    # round trip: save the loaded model again, load it, same actions
    policy.model.save(tmp_path / "again.zip")
    (tmp_path / "again.vecnormalize.pkl").write_bytes(
        (tmp_path / "run" / "model.vecnormalize.pkl").read_bytes()
    )
    again = agents.load(tmp_path / "again.zip")
    obs = _observations()
    a1, _ = policy.predict(obs)
    a2, _ = again.predict(obs)
    np.testing.assert_array_equal(a1, a2)
    # without the normaliser the actions differ (the statistics matter)
    raw, _ = policy.model.predict(obs, deterministic=True)
    assert not np.array_equal(raw, a1)
    # the frozen statistics equal SB3's own normalisation
    import pickle

    with open(tmp_path / "run" / "model.vecnormalize.pkl", "rb") as fh:
        vecnorm = pickle.load(fh)
    np.testing.assert_allclose(
        ObsNormalizer.from_vecnormalize(vecnorm)(obs), vecnorm.normalize_obs(obs), rtol=1e-6
    )


def test_seeded_runs_are_reproducible(tmp_path, short_cycle_csv, make_spec):
    h = []
    for name in ("a", "b"):
        _run(make_spec("ppo", tmp_path / name, short_cycle_csv, 512, seed=3))
        h.append(
            [r["mpg_soc_corrected"] for r in read_history(tmp_path / name / "eval_history.csv")]
        )
    assert h[0] == h[1]
    import agents

    obs = _observations()
    a = agents.load(tmp_path / "a").predict(obs)[0]
    b = agents.load(tmp_path / "b").predict(obs)[0]
    np.testing.assert_array_equal(a, b)


class _Crash(RuntimeError):
    pass


def _crash_after(n_steps: int):
    from stable_baselines3.common.callbacks import BaseCallback

    class CrashAfter(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= n_steps:
                raise _Crash(f"simulated crash at {self.num_timesteps} steps")
            return True

    return CrashAfter()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_interrupted_run_resumes_without_losing_history(tmp_path, short_cycle_csv, algo, make_spec):
    total = 1024 if algo == "ppo" else 600
    crash_at = 600 if algo == "ppo" else 350
    spec = make_spec(algo, tmp_path / "run", short_cycle_csv, total)
    with pytest.raises(_Crash):
        _run(spec, callbacks=[_crash_after(crash_at)])
    state = json.loads((tmp_path / "run" / "checkpoints" / "last.json").read_text())
    # the checkpoint counts the steps learnt from: PPO's last rollout whose update ran
    # (2 envs x 64 steps, 2 epochs each), SAC's steps in the replay buffer
    if algo == "ppo":
        assert state["timesteps"] == 512 and state["gradient_updates"] == 8
    else:
        assert state["timesteps"] == crash_at - 1
        assert state["gradient_updates"] == state["timesteps"] - 100  # learning_starts=100
    before = read_history(tmp_path / "run" / "eval_history.csv")
    assert before, "evaluations before the crash are kept"
    card = _run(make_spec(algo, tmp_path / "run", short_cycle_csv, total), resume=True)
    after = read_history(tmp_path / "run" / "eval_history.csv")
    assert after[: len(before)] == before  # history continues, nothing lost
    evals = [int(r["eval"]) for r in after]
    steps = [int(r["timesteps"]) for r in after]
    assert evals == list(range(1, len(after) + 1))
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    assert len(after) > len(before)
    assert card["wall_s"] >= state["wall_s"]
    # no step lost or repeated: the same counts as the run that was never interrupted
    whole = _run(make_spec(algo, tmp_path / "whole", short_cycle_csv, total))
    for key in ("timesteps", "gradient_updates", "actor_updates"):
        assert card[key] == whole[key], key
    assert card["timesteps"] == total
    if algo == "sac":
        import pickle

        with open(tmp_path / "run" / "checkpoints" / "last.replay_buffer.pkl", "rb") as fh:
            assert pickle.load(fh).pos == total  # every step stored once


def test_a_killed_run_resumes_from_its_periodic_checkpoint_losing_no_update(
    tmp_path, short_cycle_csv, make_spec
):
    """A kill leaves the last periodic checkpoint: it holds every update its steps imply."""
    from stable_baselines3.common.callbacks import BaseCallback

    seen = []

    class ReadCheckpoint(BaseCallback):  # what a kill at this step would leave
        def _on_step(self) -> bool:
            path = tmp_path / "run" / "checkpoints" / "last.json"
            if path.is_file():
                state = json.loads(path.read_text())
                seen.append((state["timesteps"], state["gradient_updates"]))
            return True

    # 2 envs x 64 steps per rollout, 2 epochs per update, a checkpoint every 256 steps
    _run(make_spec("ppo", tmp_path / "run", short_cycle_csv, 1024), callbacks=[ReadCheckpoint()])
    assert {s for s, _ in seen} == {256, 512, 768}
    assert all(updates == 2 * steps // 128 for steps, updates in seen), sorted(set(seen))


def test_a_finished_run_refuses_to_be_overwritten(tmp_path, short_cycle_csv, make_spec):
    from hevgym.errors import ConfigError

    _run(make_spec("ppo", tmp_path / "run", short_cycle_csv, 256))
    with pytest.raises(ConfigError, match="resume"):
        _run(make_spec("ppo", tmp_path / "run", short_cycle_csv, 256))
    with pytest.raises(ConfigError, match="seed"):
        _run(make_spec("ppo", tmp_path / "run", short_cycle_csv, 512, seed=1), resume=True)
    # resuming the finished run with no steps left rebuilds its card and trains nothing
    card = _run(make_spec("ppo", tmp_path / "run", short_cycle_csv, 256), resume=True)
    assert card["timesteps"] == 256 and card["gradient_updates"] == 4


def test_cli_trains_and_resumes(tmp_path, short_cycle_csv, make_spec):
    from hevgym.cli import main

    out = tmp_path / "cli"
    common = ["--set", "n_envs=1", "--set", "hyperparams.n_steps=128", "--set", "eval.freq=128"]
    common += ["--set", "hyperparams.batch_size=64"]
    args = ["train", "--algo", "ppo", "--env", "EECVT-UDDS-v0", "--cycle-file", short_cycle_csv]
    args += ["--eval-cycles", short_cycle_csv, "--timesteps", "256", "--seed", "1"]
    args += ["--out", str(out), "--no-progress", "--json", str(tmp_path / "card.json"), *common]
    assert main(args) == 0
    card = json.loads((tmp_path / "card.json").read_text())
    assert card["timesteps"] == 256 and card["cycles"] == [short_cycle_csv]
    assert (
        main(["train", "--out", str(out), "--resume", "--timesteps", "512", "--no-progress"]) == 0
    )
    assert json.loads((out / "model.json").read_text())["timesteps"] == 512
    assert main(["train", "--out", str(out), "--resume", "--seed", "5"]) == 2  # named error
    # options that would change the run are refused, not ignored; the original ones pass
    resume = ["train", "--out", str(out), "--resume", "--no-progress"]
    for extra in (
        ["--set", "hyperparams.learning_rate=1e-5"],
        ["--cycles", "udds"],
        ["--eval-cycles", "udds"],
        ["--config", "sac"],
    ):
        assert main([*resume, *extra]) == 2, extra
    assert main([*args, "--resume"]) == 0  # the original command, resumed: nothing to do


def test_ship_copies_the_best_checkpoint_with_normaliser_and_card(
    tmp_path, short_cycle_csv, make_spec
):
    import agents
    from agents.ship import ship

    _run(make_spec("ppo", tmp_path / "run", short_cycle_csv, 512))
    card = ship(tmp_path / "run", "tiny", dest=tmp_path / "shipped")
    for suffix in (".zip", ".vecnormalize.pkl", ".json"):
        assert (tmp_path / "shipped" / f"tiny{suffix}").is_file()
    best = [r for r in read_history(tmp_path / "run" / "eval_history.csv") if r["is_best"] == "1"]
    assert card["timesteps"] == int(best[-1]["timesteps"])
    # the card's evaluation is the shipped model's, and it equals the best evaluation
    assert card["evaluation"][0]["mpg_soc_corrected"] == pytest.approx(
        float(best[-1]["mpg_soc_corrected"]), rel=1e-9
    )
    assert agents.load(tmp_path / "shipped" / "tiny.zip").card["name"] == "tiny"


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_warm_start_imitates_the_teacher(tmp_path, short_cycle_csv, make_spec, algo):
    ws = {"warm_start.teacher": "rule", "warm_start.episodes": 1, "warm_start.epochs": 40}
    ws["warm_start.critic_steps"] = 20
    _run(make_spec(algo, tmp_path / "run", short_cycle_csv, 1, **ws))
    stats = json.loads((tmp_path / "run" / "warm_start.json").read_text())
    assert stats["samples"] == 120  # one episode of the short cycle
    # imitation: the fitted policy is much closer to the teacher's labels than before
    assert stats["bc_action_mse"] < 0.5 * stats["initial_action_mse"]
    if algo == "sac":
        assert stats["replay_prefill"] == 120
    # the imitated policy is evaluated before any RL update
    history = read_history(tmp_path / "run" / "eval_history.csv")
    assert history[0]["timesteps"] == "0"
