"""Environment factories and the wrappers an agent needs.

``make_vec_env`` builds ``n_envs`` seeded copies of a registered hevgym env in SB3's
``DummyVecEnv`` (the physics is cheap, so worker processes would cost more in IPC than they
save on two cores), each behind a ``Monitor``, and wraps them in ``VecNormalize``: running
mean/std of the observations and of the discounted return. Those statistics are part of the
policy, so they are saved beside the model (``<stem>.vecnormalize.pkl``) and re-applied by
:func:`agents.load`.

Cycle specifications are strings so that a resolved config stays plain data: a shipped
cycle name (``"udds"``) or the path of a CSV cycle file (``"my_route.csv"``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hevgym.errors import ConfigError, require

NORMALIZER_SUFFIX = ".vecnormalize.pkl"
REPLAY_SUFFIX = ".replay_buffer.pkl"


def resolve_cycle(spec: str):
    """A shipped cycle's name, or the :class:`~hevgym.cycles.DriveCycle` of a CSV path or of
    a ``"synthetic:SEED[:DURATION_S]"`` spec (:func:`synthetic_cycle`)."""
    from hevgym import cycles

    text = str(spec)
    if text.lower().startswith("synthetic:"):
        return synthetic_cycle(text)
    if text.lower().endswith(".csv") or Path(text).is_file():
        return cycles.DriveCycle.from_csv(text)
    if text.lower() not in cycles.available():
        raise ConfigError(
            f"cycle={text!r} is neither a shipped cycle {list(cycles.available())} nor a CSV file"
        )
    return text.lower()


def synthetic_cycle(spec: str):
    """``"synthetic:SEED"`` or ``"synthetic:SEED:DURATION_S"``: a seeded Markov cycle.

    :func:`hevgym.cycles.synthesize` with ``numpy.random.default_rng(SEED)`` (duration
    1000 s by default, the length ``EECVT-Random-v0`` trains on): validation cycles for a
    generalist that are neither the held-out cycles nor any training episode.
    """
    import numpy as np

    from hevgym import cycles

    parts = spec.split(":")
    try:
        seed = int(parts[1])
        duration = float(parts[2]) if len(parts) > 2 else 1000.0
    except (IndexError, ValueError):
        raise ConfigError(
            f"cycle={spec!r}: expected 'synthetic:SEED' or 'synthetic:SEED:DURATION_S'"
        ) from None
    if len(parts) > 3:
        raise ConfigError(f"cycle={spec!r}: expected 'synthetic:SEED[:DURATION_S]'")
    return cycles.synthesize(duration, np.random.default_rng(seed), name=f"synthetic_s{seed}")


def env_kwargs_for(
    cycles: Sequence[str] | None = None, base: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Keyword arguments for ``gymnasium.make``: ``base`` plus the resolved ``cycle``.

    One cycle is passed as itself, several as a list (the env samples one per reset).
    """
    kwargs = dict(base or {})
    if cycles:
        resolved = [resolve_cycle(c) for c in cycles]
        kwargs["cycle"] = resolved[0] if len(resolved) == 1 else resolved
    return kwargs


def surplus_credit_wrapper(env, fraction: float):
    """Price a charge *above* the episode's initial SOC at ``fraction`` of ``eta_d``.

    The env's ``equivalent_fuel`` reward prices every SOC change at ``eta_d``, the fuel of
    charging parked at the engine's best point (Eq. 3.30 with the signed SOC change), so a
    return credits a final surplus at ``eta_d``. The harness corrects a surplus with
    Eq. 3.31 instead (EV distance), which is worth less: linearised,
    ``credit = eta_r F/d`` per unit SOC (UDDS, with DP's fuel per metre: 43,761 m x
    0.0348 g/m = 1,523 g, i.e. 0.73 ``eta_d``; 0.52 on US06 to 0.78 on HWFET). A policy
    trained on the env's reward is therefore paid for charging while driving whenever that
    costs less than ``eta_d``, and SAC found exactly that (the battery charged to the SOC
    ceiling). This wrapper replaces
    ``reward_soc`` by the potential difference ``phi(SOC_k+1) - phi(SOC_k)`` with
    ``phi(x) = eta_d (x - SOC_0)`` below the initial SOC and ``fraction eta_d (x - SOC_0)``
    above it. The return then telescopes to ``-fuel + phi(SOC_N)``: minus the fuel corrected
    as the harness does, to first order. The episode's initial SOC is read from the env
    (the reward is a training signal; the policy still sees only the observation).

    Parameters
    ----------
    env : gymnasium.Env
        An :class:`~hevgym.envs.eecvt_env.EECVTEnv` with ``reward="equivalent_fuel"``.
    fraction : float
        Surplus price as a fraction of ``eta_d``, in [0, 1].
    """
    import gymnasium as gym

    from hevgym.errors import check_range

    check_range("surplus_credit", fraction, 0.0, 1.0)
    base = env.unwrapped
    if getattr(base.config, "reward", "equivalent_fuel") != "equivalent_fuel":
        raise ConfigError(
            f"surplus_credit needs reward='equivalent_fuel', the env has {base.config.reward!r}"
        )

    class SurplusCredit(gym.Wrapper):
        def _phi(self, soc: float) -> float:
            d = soc - self._soc0
            return base.eta_d_g * d * (fraction if d > 0 else 1.0)

        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            self._soc0 = float(base.soc_initial)
            self._soc = float(base.soc)
            return obs, info

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            soc1 = float(info["soc"])
            shaped = self._phi(soc1) - self._phi(self._soc)
            reward = float(reward) - float(info["reward_soc"]) + shaped
            info["reward_soc_env"] = info["reward_soc"]
            info["reward_soc"] = shaped
            self._soc = soc1
            return obs, reward, terminated, truncated, info

    return SurplusCredit(env)


def make_env(
    env_id: str,
    env_kwargs: dict[str, Any] | None = None,
    monitor: bool = True,
    surplus_credit: float | None = None,
    action_layer: dict[str, Any] | None = None,
):
    """One environment (``hevgym`` imported first so the ids are registered).

    ``surplus_credit`` wraps it in :func:`surplus_credit_wrapper` (``None``: the env's
    reward); ``action_layer`` puts :mod:`agents.ecms_layer` between the agent and the env.
    """
    import gymnasium as gym

    import hevgym  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **(env_kwargs or {}))
    if surplus_credit is not None:
        env = surplus_credit_wrapper(env, surplus_credit)
    if action_layer:
        from agents.ecms_layer import equivalence_action_wrapper

        env = equivalence_action_wrapper(env, action_layer)
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env)
    return env


def env_fns(
    env_id: str,
    n_envs: int,
    env_kwargs: dict[str, Any] | None = None,
    surplus_credit: float | None = None,
    action_layer: dict[str, Any] | None = None,
) -> list[Callable[[], Any]]:
    """``n_envs`` thunks building the environment (for ``DummyVecEnv``)."""
    kwargs = dict(env_kwargs or {})

    def thunk():
        return make_env(env_id, kwargs, surplus_credit=surplus_credit, action_layer=action_layer)

    return [thunk for _ in range(n_envs)]


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    normalize=None,
    gamma: float = 0.99,
    normalizer_path: str | Path | None = None,
    training: bool = True,
    surplus_credit: float | None = None,
    action_layer: dict[str, Any] | None = None,
):
    """A seeded ``DummyVecEnv`` of ``n_envs`` envs, wrapped in ``VecNormalize``.

    Parameters
    ----------
    env_id : str
        Registered id, e.g. ``"EECVT-UDDS-v0"``.
    n_envs : int
        Number of copies; copy ``i`` is seeded ``seed + i``.
    seed : int, optional
    env_kwargs : dict, optional
        Passed to ``gymnasium.make``.
    normalize : agents.config.NormalizeConfig, optional
        ``None`` disables ``VecNormalize``.
    gamma : float
        Discount used by the return normaliser (the algorithm's).
    normalizer_path : path, optional
        Load saved statistics instead of starting fresh (resume).
    training : bool
        Whether the statistics keep updating.
    surplus_credit : float, optional
        Reward with a surplus priced at this fraction of ``eta_d``
        (:func:`surplus_credit_wrapper`); ``None`` keeps the env's reward.
    action_layer : dict, optional
        The agent acts through :mod:`agents.ecms_layer` (``None``: on the env's action).
    """
    require("stable_baselines3", "rl")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = DummyVecEnv(env_fns(env_id, n_envs, env_kwargs, surplus_credit, action_layer))
    if seed is not None:
        venv.seed(int(seed))
    if normalizer_path is not None:
        venv = VecNormalize.load(str(normalizer_path), venv)
        venv.training = training
        return venv
    if normalize is None:
        return venv
    return VecNormalize(
        venv,
        training=training,
        norm_obs=normalize.obs,
        norm_reward=normalize.reward,
        clip_obs=normalize.clip_obs,
        clip_reward=normalize.clip_reward,
        gamma=gamma,
    )


def normalizer_path_for(model_path: str | Path) -> Path:
    """``run/model.zip`` -> ``run/model.vecnormalize.pkl`` (statistics beside the model)."""
    p = Path(model_path)
    stem = p.name[: -len(".zip")] if p.name.endswith(".zip") else p.name
    return p.with_name(stem + NORMALIZER_SUFFIX)


def card_path_for(model_path: str | Path) -> Path:
    """``run/model.zip`` -> ``run/model.json`` (the model card)."""
    p = Path(model_path)
    stem = p.name[: -len(".zip")] if p.name.endswith(".zip") else p.name
    return p.with_name(stem + ".json")


def replay_path_for(model_path: str | Path) -> Path:
    """``run/ckpt/last.zip`` -> ``run/ckpt/last.replay_buffer.pkl``."""
    p = Path(model_path)
    stem = p.name[: -len(".zip")] if p.name.endswith(".zip") else p.name
    return p.with_name(stem + REPLAY_SUFFIX)


def get_vecnormalize(venv):
    """The ``VecNormalize`` layer of a wrapped VecEnv, or ``None``."""
    from stable_baselines3.common.vec_env import VecNormalize, unwrap_vec_wrapper

    return unwrap_vec_wrapper(venv, VecNormalize)
