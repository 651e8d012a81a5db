"""Parameter-shared PPO for the platoon env (SuperSuit vectorisation into stable-baselines3).

Every vehicle of :mod:`hevgym.envs.platoon_v0` has the same observation and action space,
so one policy network drives all of them (parameter sharing): SuperSuit's
``pettingzoo_env_to_vec_env_v1`` turns the n agents of one platoon into n sub-envs of a
vector env, ``concat_vec_envs_v1`` stacks ``num_envs`` platoons, and SB3's PPO trains on
the ``n num_envs`` streams. ``vectoriser="native"`` gives PPO the same streams from
:func:`hevgym.envs.platoon_v0.vector_env` instead (:class:`NativeSharedVecEnv`): every
platoon in one batched physics call per step rather than one ParallelEnv after another in
Python, with the same seeds, order, observations, rewards and same-step resets (a test
checks the two step for step), so training on either gives the same policy. The
observation carries the vehicle's place in the platoon
(``position``), so the shared network can still act differently as leader and follower.

Warm start (optional, ``warm_start="acc"``): before PPO, the policy's mean is fitted by
behaviour cloning to the decentralised ACC (:class:`baselines.acc.ACC`) on episodes of
the same env (maximum likelihood of the ACC's actions under the Gaussian policy), and the
value head by regression on the discounted returns of those episodes; PPO then improves
on it. Without it PPO starts from scratch, which needs far more samples before the
platoon stops colliding.

``hevgym train --env platoon`` is the agents CLI's; it calls :func:`train_shared_ppo`.
"""

from __future__ import annotations

import functools
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from hevgym.errors import ConfigError, require

DEFAULT_ENV_KWARGS: dict[str, Any] = {"n_vehicles": 3, "model": "simple"}
DEFAULT_PPO_KWARGS: dict[str, Any] = {
    "n_steps": 256,
    "batch_size": 256,
    "n_epochs": 5,
    "learning_rate": 1e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.1,
    "ent_coef": 0.0,
    "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -1.5},
}


VECTORISERS = ("supersuit", "native")


def make_vec_env(num_envs: int = 2, seed: int = 0, vectoriser: str = "supersuit", **env_kwargs):
    """SB3 vector env of ``num_envs`` platoons, one sub-env per vehicle.

    ``vectoriser="supersuit"`` (default): SuperSuit's ``pettingzoo_env_to_vec_env_v1`` and
    ``concat_vec_envs_v1``; ``"native"``: :class:`NativeSharedVecEnv` on the batched
    :func:`hevgym.envs.platoon_v0.vector_env`. Sub-env ``j n + i`` is vehicle i of
    platoon j in both, platoon j seeded with ``seed + j``.
    """
    if vectoriser not in VECTORISERS:
        raise ConfigError(f"vectoriser={vectoriser!r} must be one of {VECTORISERS}")
    kw = {**DEFAULT_ENV_KWARGS, **env_kwargs}
    if vectoriser == "native":
        from hevgym.envs.platoon_v0 import vector_env

        out = _native_vec_env_class()(vector_env(int(num_envs), **kw))
        out.seed(seed)
        return out
    ss = require("supersuit", "rl")
    from hevgym.envs.platoon_v0 import parallel_env

    env = parallel_env(**kw)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, int(num_envs), num_cpus=0, base_class="gymnasium")
    out = _seeded_wrapper()(vec)
    out.seed(seed)
    return out


@functools.cache
def _native_vec_env_class():
    """:class:`NativeSharedVecEnv`, built on first use (SB3 is an optional dependency)."""
    sb3_vec = require("stable_baselines3.common.vec_env", "rl")

    class NativeSharedVecEnv(sb3_vec.VecEnv):
        """An SB3 ``VecEnv`` of the K n agents of a :class:`~hevgym.envs.platoon_vector.
        PlatoonVectorEnv` (parameter sharing): row ``j n + i`` is vehicle i of platoon j.

        Same-step autoreset as the vector env: a finished platoon's agents report
        ``done`` with ``infos[row]["terminal_observation"]`` and return the first
        observation of the next episode. ``seed(s)`` applies at the next reset, platoon j
        getting ``s + j``. Infos carry nothing else (PPO reads only the terminal
        observation); the per-agent terms are in the vector env's infos.
        """

        def __init__(self, venv) -> None:
            self.venv = venv
            self.k, self.n = venv.num_envs, venv.n
            super().__init__(self.k * self.n, venv.single_observation_space,
                             venv.single_action_space)  # fmt: skip
            self._pending_seed: int | None = None
            self._actions = None

        def seed(self, seed=None):
            self._pending_seed = seed
            return [seed] * self.num_envs

        def reset(self):
            obs, _ = self.venv.reset(seed=self._pending_seed)
            self._pending_seed = None
            self.reset_infos = [{} for _ in range(self.num_envs)]
            return obs.reshape(self.num_envs, -1)

        def step_async(self, actions) -> None:
            self._actions = np.asarray(actions).reshape(self.k, self.n, -1)

        def step_wait(self):
            obs, rew, term, trunc, info = self.venv.step(self._actions)
            dones = (term | trunc).reshape(-1)
            infos: list[dict] = [{} for _ in range(self.num_envs)]
            if "_final_obs" in info:
                for j in np.flatnonzero(info["_final_obs"]):
                    for i in range(self.n):
                        infos[j * self.n + i]["terminal_observation"] = info["final_obs"][j, i]
            return obs.reshape(self.num_envs, -1), rew.astype(np.float32).reshape(-1), dones, infos

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name, indices=None):
            value = getattr(self.venv, attr_name, None)
            return [value] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None) -> None:
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            result = getattr(self.venv, method_name)(*args, **kwargs)
            return [result] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    NativeSharedVecEnv.__qualname__ = "NativeSharedVecEnv"
    return NativeSharedVecEnv


@functools.cache
def _seeded_wrapper():
    """SuperSuit's SB3 wrapper with a working ``seed`` (it has none: SB3's PPO(seed=...)
    calls ``env.seed``, which SuperSuit's ConcatVecEnv lacks); the seed is applied at the
    next reset, sub-env i of platoon j getting ``seed + j`` via ConcatVecEnv."""
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    class SeededSB3VecEnv(SB3VecEnvWrapper):
        _pending_seed: int | None = None

        def seed(self, seed=None):
            self._pending_seed = seed
            return [seed] * self.num_envs

        def reset(self, seed=None, options=None):
            seed = self._pending_seed if seed is None else seed
            self._pending_seed = None
            observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
            return observations

    return SeededSB3VecEnv


def _teacher_data(env_kwargs: dict, episodes: int, seed: int, gamma: float):
    """(observations, actions, discounted returns) of ACC episodes, one row per agent-step."""
    from baselines.acc import ACC
    from hevgym.envs.platoon_v0 import parallel_env

    env = parallel_env(**{**DEFAULT_ENV_KWARGS, **env_kwargs})
    acc = ACC.from_env(env)
    xs, us, gs = [], [], []
    for j in range(episodes):
        obs, _ = env.reset(seed=seed + 10_000 + j)
        ep_x, ep_u, ep_r = [], [], []
        while env.agents:
            act = acc.act(obs)
            ep_x.append(np.stack([obs[a] for a in env.possible_agents]))
            ep_u.append(np.stack([act[a] for a in env.possible_agents]))
            obs, rew, _, _, _ = env.step(act)
            ep_r.append([rew[a] for a in env.possible_agents])
        r = np.asarray(ep_r)
        g = np.zeros_like(r)
        acc_ret = np.zeros(r.shape[1])
        for t in range(len(r) - 1, -1, -1):
            acc_ret = r[t] + gamma * acc_ret
            g[t] = acc_ret
        xs.append(np.concatenate(ep_x))
        us.append(np.concatenate(ep_u))
        gs.append(g.reshape(-1))
    return np.concatenate(xs), np.concatenate(us), np.concatenate(gs)


def behaviour_clone(
    model,
    obs: np.ndarray,
    actions: np.ndarray,
    returns: np.ndarray,
    epochs: int = 60,
    batch: int = 512,
    lr: float = 1e-3,
    seed: int = 0,
) -> dict:
    """Fit the policy's mean to ``actions`` and its value to ``returns`` (in place)."""
    import torch

    policy = model.policy
    log_std = policy.log_std.detach().clone()
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    x = torch.as_tensor(obs, dtype=torch.float32)
    u = torch.as_tensor(actions, dtype=torch.float32)
    g = torch.as_tensor(returns, dtype=torch.float32)
    gen = torch.Generator().manual_seed(seed)
    mse = vf = 0.0
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=gen)
        for k in range(0, len(x), batch):
            idx = perm[k : k + batch]
            feats = policy.extract_features(x[idx])
            lat_pi, lat_vf = policy.mlp_extractor(feats)
            mean = policy.action_net(lat_pi)
            value = policy.value_net(lat_vf).squeeze(-1)
            loss_pi = ((mean - u[idx]) ** 2).mean()
            loss_vf = ((value - g[idx]) ** 2).mean()
            opt.zero_grad()
            (loss_pi + 0.1 * loss_vf).backward()
            opt.step()
            mse, vf = float(loss_pi.detach()), float(loss_vf.detach())
    with torch.no_grad():
        policy.log_std.copy_(log_std)  # exploration stays where PPO starts it
    return {"bc_action_mse": mse, "bc_value_mse": vf, "bc_samples": len(x)}


def train_shared_ppo(
    out: str | Path,
    timesteps: int = 100_000,
    *,
    seed: int = 0,
    num_envs: int = 2,
    env_kwargs: dict | None = None,
    ppo_kwargs: dict | None = None,
    warm_start: str | None = "acc",
    warm_start_episodes: int = 8,
    progress: bool = False,
    vectoriser: str = "supersuit",
) -> Path:
    """Train one PPO policy shared by every vehicle; writes ``out`` (.zip) and its card.

    Parameters
    ----------
    out
        Path of the model ``.zip``; the card is ``out`` with ``.json``.
    timesteps
        PPO agent-steps (every vehicle's step counts).
    seed
        Seeds torch, the vector env and the teacher episodes.
    num_envs
        Platoons simulated side by side.
    env_kwargs
        Keyword arguments of :func:`hevgym.envs.platoon_v0.parallel_env` (default
        ``{"n_vehicles": 3, "model": "simple"}``: the power-limit model trains ~10x faster
        than the full EECVT; evaluate on ``model="full"``).
    ppo_kwargs
        Overrides of :data:`DEFAULT_PPO_KWARGS`.
    warm_start
        ``"acc"`` (behaviour cloning of the ACC first) or None.
    vectoriser
        ``"supersuit"`` (default) or ``"native"`` (see :func:`make_vec_env`; same streams,
        one batched physics call per step).

    Returns
    -------
    pathlib.Path
        The saved model.
    """
    sb3 = require("stable_baselines3", "rl")
    import torch

    if warm_start not in (None, "acc"):
        raise ConfigError(f"warm_start={warm_start!r} must be 'acc' or None")
    if int(timesteps) < 0:
        raise ConfigError(f"timesteps={timesteps!r} must be >= 0")
    out = Path(out)
    if out.suffix != ".zip":
        out = out.with_suffix(".zip")
    out.parent.mkdir(parents=True, exist_ok=True)
    env_kwargs = {**DEFAULT_ENV_KWARGS, **(env_kwargs or {})}
    ppo = {**DEFAULT_PPO_KWARGS, **(ppo_kwargs or {})}
    torch.set_num_threads(1)
    start = time.perf_counter()
    vec = make_vec_env(num_envs, seed, vectoriser, **env_kwargs)
    model = sb3.PPO("MlpPolicy", vec, seed=seed, device="cpu", verbose=0, **ppo)
    # Nothing is logged (the card holds the run's record); SB3's default logger would
    # still create an empty SB3-<date> folder in the temporary directory on every learn().
    model.set_logger(sb3.common.logger.Logger(folder=None, output_formats=[]))
    card: dict[str, Any] = {
        "algo": "ppo",
        "parameter_sharing": True,
        "env": "hevgym.envs.platoon_v0.parallel_env",
        "env_kwargs": env_kwargs,
        "ppo_kwargs": ppo,
        "num_envs": int(num_envs),
        "seed": int(seed),
        "warm_start": warm_start,
        "vectoriser": vectoriser,
    }
    if warm_start == "acc":
        x, u, g = _teacher_data(env_kwargs, int(warm_start_episodes), seed, ppo["gamma"])
        card.update(behaviour_clone(model, x, u, g, seed=seed))
    if timesteps:
        model.learn(total_timesteps=int(timesteps), progress_bar=progress)
    model.save(out)
    card.update(
        timesteps=int(model.num_timesteps),
        wall_s=time.perf_counter() - start,
        versions={
            "python": platform.python_version(),
            "stable_baselines3": sb3.__version__,
            "torch": torch.__version__,
        },
    )
    out.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    vec.close()
    return out
