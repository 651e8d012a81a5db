"""Warm start: imitate a reference controller before reinforcement learning.

A sensible initial policy matters for this env (an untrained Gaussian policy wastes most
of a short budget burning fuel at poor operating points). This module

1. drives the training env with a *teacher* (by default :class:`baselines.AdaptiveECMS`,
   the online controller of Chapter 5, which needs no knowledge of the cycle ahead), with
   Gaussian noise on the executed action in all but the first episode so that the data also
   cover states off the teacher's own trajectory, and records at every visited state the
   teacher's (noise-free) action (DAgger-style labels);
2. initialises the ``VecNormalize`` statistics from those observations and discounted
   returns, so that the normaliser does not shift under the cloned policy;
3. fits the policy's deterministic action to the labels (mean-squared error; PPO's Gaussian
   mean, SAC's ``tanh(mu)``, TD3's actor) and, for PPO, the value function to the
   normalised discounted returns; for SAC/TD3 it puts the transitions in the replay buffer
   and pre-trains the critics on them with the cloned actor restored afterwards.

The RL phase then starts from (roughly) the teacher's performance and optimises the env's
reward from there. The teacher reads the env's state (``from_env``); the *student* sees only
the observation, so what it learns is what the observation can support.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hevgym.errors import ConfigError, check_range

TEACHERS = ("aecms", "ecms", "rule")


@dataclass(frozen=True)
class WarmStartConfig:
    """Settings of the warm start (``warm_start:`` in a config YAML).

    Parameters
    ----------
    teacher : {"aecms", "ecms", "rule"} or None
        Reference policy imitated; ``None`` disables the warm start.
    episodes : int
        Teacher-labelled episodes collected on the training env.
    noise : float
        Std of the Gaussian noise on the executed action (episodes after the first).
    epochs : int
        Passes over the data when fitting.
    learning_rate : float
    batch_size : int
    critic_steps : int
        SAC/TD3: gradient steps pre-training the critics on the teacher's transitions.
    log_std : float or None
        SAC: the cloned actor's log standard deviation (before the tanh squash), made
        state-independent at this value. Imitation fits only the mean; SB3's untrained
        log-std head gives a standard deviation near 1, so the first SAC rollouts would
        explore far from the imitated split (``tanh`` of a unit-variance Gaussian spans
        most of [-1, 1]) and fill the replay buffer with poor transitions. ``None`` keeps
        SB3's head.
    actor_hold_steps : int
        SAC/TD3: environment steps at the start of RL during which only the critics learn
        (the actor and SAC's entropy coefficient are held). The critics pre-trained on the
        teacher's transitions know nothing of actions the teacher never took; letting them
        first learn from the cloned actor's own exploration keeps the first actor updates
        from following their extrapolation errors. The updates held are counted in the card.
    actor_lr_scale : float
        SAC/TD3: the actor's learning rate as a fraction of the critics' after the hold
        (SB3 has one rate for both): a slower actor stays where its critics are accurate.
    """

    teacher: str | None = None
    episodes: int = 4
    noise: float = 0.3
    epochs: int = 60
    learning_rate: float = 1e-3
    batch_size: int = 256
    critic_steps: int = 1000
    log_std: float | None = None
    actor_hold_steps: int = 0
    actor_lr_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.teacher is not None and self.teacher not in TEACHERS:
            raise ConfigError(f"warm_start.teacher={self.teacher!r} is not one of {TEACHERS}")
        check_range("warm_start.episodes", self.episodes, 1, 1000)
        check_range("warm_start.noise", self.noise, 0.0, 2.0)
        check_range("warm_start.epochs", self.epochs, 1, 100000)
        check_range("warm_start.learning_rate", self.learning_rate, 1e-7, 1.0)
        check_range("warm_start.batch_size", self.batch_size, 1, 1 << 20)
        check_range("warm_start.critic_steps", self.critic_steps, 0, 1 << 24)
        if self.log_std is not None:
            check_range("warm_start.log_std", self.log_std, -10.0, 2.0)
        check_range("warm_start.actor_hold_steps", self.actor_hold_steps, 0, 1 << 40)
        check_range("warm_start.actor_lr_scale", self.actor_lr_scale, 1e-6, 1.0)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WarmStartConfig:
        from hevgym.errors import UnknownKeyError

        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise UnknownKeyError(
                f"warm_start: unknown key(s) {unknown}; valid keys are {sorted(names)}"
            )
        return cls(**data)


def _teacher(name: str, env):
    import baselines

    cls = {"aecms": "AdaptiveECMS", "ecms": "ECMS", "rule": "RuleBased"}[name]
    return getattr(baselines, cls).from_env(env)


def collect(
    env_id: str,
    env_kwargs: dict[str, Any],
    ws: WarmStartConfig,
    seed: int,
    surplus_credit: float | None = None,
) -> dict[str, np.ndarray]:
    """Teacher-labelled transitions: obs, action (label), reward, next_obs, done, episode.

    The rewards are the training env's (``surplus_credit`` as in
    :func:`agents.factories.make_env`), so the critics pre-train on the reward RL optimises.
    """
    from agents.factories import make_env

    rng = np.random.default_rng(seed)
    keys = ("obs", "action", "reward", "next_obs", "done", "episode")
    data: dict[str, list] = {k: [] for k in keys}
    summaries = []
    for ep in range(ws.episodes):
        env = make_env(env_id, env_kwargs, monitor=False, surplus_credit=surplus_credit)
        obs, _ = env.reset(seed=seed + 1000 * (ep + 1))
        teacher = _teacher(ws.teacher, env.unwrapped)
        noise = 0.0 if ep == 0 else ws.noise
        while True:
            label, _ = teacher.predict(obs, deterministic=True)
            label = np.clip(np.asarray(label, dtype=np.float32).reshape(1), -1.0, 1.0)
            act = np.clip(label + noise * rng.standard_normal(1), -1.0, 1.0).astype(np.float32)
            next_obs, reward, terminated, truncated, info = env.step(act)
            for k, v in zip(keys, (obs, label, reward, next_obs, terminated, ep), strict=True):
                data[k].append(v)
            obs = next_obs
            if terminated or truncated:
                summaries.append(info.get("episode_summary", {}))
                break
        env.close()
    out = {k: np.asarray(v) for k, v in data.items()}
    out["action"] = out["action"].reshape(-1, 1).astype(np.float32)
    out["summaries"] = summaries
    return out


def _discounted_returns(reward: np.ndarray, episode: np.ndarray, gamma: float) -> np.ndarray:
    g = np.zeros_like(reward, dtype=np.float64)
    running = 0.0
    for i in range(len(reward) - 1, -1, -1):
        if i == len(reward) - 1 or episode[i + 1] != episode[i]:
            running = 0.0
        running = reward[i] + gamma * running
        g[i] = running
    return g


def _deterministic_action(model, algo: str, obs_t):
    if algo == "ppo":
        return model.policy.get_distribution(obs_t).distribution.mean
    return model.actor(obs_t, deterministic=True) if algo == "sac" else model.actor(obs_t)


def set_sac_log_std(model, log_std: float) -> None:
    """Make a SAC actor's log std (pre-squash) the constant ``log_std`` in every state.

    The log-std head is a linear layer on the actor's latent features: zero weights and a
    bias of ``log_std`` give that value everywhere; SAC's own updates then learn it.
    """
    import torch

    layer = model.actor.log_std
    if not isinstance(layer, torch.nn.Linear):  # gSDE actors keep a parameter instead
        raise ConfigError("warm_start.log_std needs SAC without gSDE (use_sde=False)")
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.fill_(float(log_std))


def warm_start(model, venv, algo: str, data: dict[str, np.ndarray], ws: WarmStartConfig):
    """Fit ``model`` to the teacher data (see module docstring); returns fit statistics."""
    import torch

    from agents.factories import get_vecnormalize

    gamma = float(model.gamma)
    vecnorm = get_vecnormalize(venv)
    returns = _discounted_returns(data["reward"].astype(np.float64), data["episode"], gamma)
    if vecnorm is not None:
        if vecnorm.norm_obs:
            vecnorm.obs_rms.update(np.concatenate([data["obs"], data["next_obs"]]))
        if vecnorm.norm_reward:
            vecnorm.ret_rms.update(returns)
        obs_n = vecnorm.normalize_obs(data["obs"]).astype(np.float32)
        rew_n = vecnorm.normalize_reward(data["reward"]).astype(np.float32)
    else:
        obs_n, rew_n = data["obs"].astype(np.float32), data["reward"].astype(np.float32)
    returns_n = _discounted_returns(rew_n.astype(np.float64), data["episode"], gamma)
    target = data["action"]
    if algo != "ppo":  # tanh-squashed actors cannot reach +-1 exactly
        target = np.clip(target, -0.98, 0.98)
    rng = np.random.default_rng(0)
    obs_t = torch.as_tensor(obs_n)
    act_t = torch.as_tensor(target)
    ret_t = torch.as_tensor(returns_n, dtype=torch.float32).reshape(-1, 1)
    params = list(model.policy.parameters()) if algo == "ppo" else list(model.actor.parameters())
    with torch.no_grad():
        initial_mse = float(
            torch.nn.functional.mse_loss(_deterministic_action(model, algo, obs_t), act_t)
        )
    opt = torch.optim.Adam(params, lr=ws.learning_rate)
    n = len(obs_t)
    losses = []
    for _ in range(ws.epochs):
        order = rng.permutation(n)
        total = 0.0
        for start in range(0, n, ws.batch_size):
            idx = torch.as_tensor(order[start : start + ws.batch_size])
            pred = _deterministic_action(model, algo, obs_t[idx])
            loss = torch.nn.functional.mse_loss(pred, act_t[idx])
            if algo == "ppo":
                value = model.policy.predict_values(obs_t[idx])
                loss = loss + 0.5 * torch.nn.functional.mse_loss(value, ret_t[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / n)
    with torch.no_grad():
        bc_mse = float(
            torch.nn.functional.mse_loss(_deterministic_action(model, algo, obs_t), act_t)
        )
    stats = {
        "samples": int(n),
        "initial_action_mse": initial_mse,
        "bc_action_mse": bc_mse,
        "final_loss": losses[-1],
    }
    if algo == "sac" and ws.log_std is not None:
        set_sac_log_std(model, ws.log_std)
        stats["log_std"] = float(ws.log_std)
    if algo != "ppo":
        if algo == "td3":
            model.actor_target.load_state_dict(model.actor.state_dict())
        buffer = model.replay_buffer
        k = buffer.n_envs  # the buffer takes one transition per parallel env per add
        for i in range(0, n - k + 1, k):
            buffer.add(
                data["obs"][i : i + k],
                data["next_obs"][i : i + k],
                data["action"][i : i + k],
                data["reward"][i : i + k],
                data["done"][i : i + k],
                [{} for _ in range(k)],
            )
        if ws.critic_steps:
            actor_state = {k: v.clone() for k, v in model.actor.state_dict().items()}
            ent = getattr(model, "log_ent_coef", None)
            ent_state = ent.detach().clone() if ent is not None else None
            from stable_baselines3.common.logger import Logger

            # train() logs; nowhere, here (SB3's configure(None, ...) would leave an empty
            # SB3-<date> folder in the temporary directory)
            model.set_logger(Logger(folder=None, output_formats=[]))
            model.train(gradient_steps=ws.critic_steps, batch_size=ws.batch_size)
            model._custom_logger = False  # learn() then sets up the run's own logger
            # train() also moved the actor and the entropy coefficient: undo both, and
            # forget their optimiser moments, so RL starts from the clone as fitted
            model.actor.load_state_dict(actor_state)
            model.actor.optimizer.state.clear()
            if ent_state is not None:
                with torch.no_grad():
                    ent.copy_(ent_state)
                model.ent_coef_optimizer.state.clear()
            model._n_updates = 0  # the card counts RL updates only
            stats["critic_pretrain_updates"] = int(ws.critic_steps)
            if algo == "td3":
                model.actor_target.load_state_dict(actor_state)
        stats["replay_prefill"] = int(n)
    teacher_mpg = [s.get("mpg_soc_corrected_eq330") for s in data.get("summaries", []) if s]
    stats["teacher_mpg_soc_corrected"] = [
        float(m) if m is not None and math.isfinite(m) else None for m in teacher_mpg
    ]
    return stats
