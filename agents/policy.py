"""Trained agents behind stable-baselines3's ``predict`` protocol, normaliser included.

:func:`load` takes a model ``.zip`` (or a run directory) and returns an
:class:`AgentPolicy` whose ``predict(observation, state=None, episode_start=None,
deterministic=True) -> (action, state)`` applies the observation statistics saved beside the
model before calling the network, so the harness can drive it like any reference policy.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.factories import card_path_for, normalizer_path_for
from hevgym.errors import ConfigError, require


@dataclass(frozen=True)
class ObsNormalizer:
    """Frozen observation statistics of a ``VecNormalize``: ``clip((x - mean) / std)``.

    ``std = sqrt(var + epsilon)``, exactly as SB3's ``VecNormalize._normalize_obs``.
    """

    mean: np.ndarray
    var: np.ndarray
    epsilon: float
    clip_obs: float

    @classmethod
    def from_vecnormalize(cls, vecnorm) -> ObsNormalizer | None:
        """Copy the statistics of a ``VecNormalize`` (``None`` if it does not normalise obs)."""
        if vecnorm is None or not vecnorm.norm_obs:
            return None
        return cls(
            mean=np.array(vecnorm.obs_rms.mean, dtype=np.float64),
            var=np.array(vecnorm.obs_rms.var, dtype=np.float64),
            epsilon=float(vecnorm.epsilon),
            clip_obs=float(vecnorm.clip_obs),
        )

    @classmethod
    def load(cls, path: str | Path) -> ObsNormalizer | None:
        """Read a saved ``VecNormalize`` pickle (``<stem>.vecnormalize.pkl``)."""
        require("stable_baselines3", "rl")  # the pickle references SB3 classes
        with open(path, "rb") as fh:
            vecnorm = pickle.load(fh)  # files written by agents.train
        return cls.from_vecnormalize(vecnorm)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        z = (x - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)


class AgentPolicy:
    """An SB3 model plus its observation normaliser, speaking SB3's ``predict`` protocol.

    Parameters
    ----------
    model : stable_baselines3.common.base_class.BaseAlgorithm
    normalizer : ObsNormalizer, optional
    card : dict, optional
        The model card (env, cycles, timesteps, seed, wall time, evaluation results).
    """

    def __init__(self, model, normalizer: ObsNormalizer | None = None, card=None) -> None:
        from agents.ecms_layer import build_layer

        self.model = model
        self.normalizer = normalizer
        self.card = dict(card or {})
        self.observation_space = model.observation_space
        # a model trained through agents.ecms_layer acts on the equivalence factor; the
        # layer (rebuilt from the spec saved with the model) turns that into env actions
        self.layer = build_layer(getattr(model, "action_layer", None))
        if self.layer is None:
            self.action_space = model.action_space
        else:
            import gymnasium as gym

            self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Action for ``observation`` (single or batched), as ``BaseAlgorithm.predict``."""
        raw = np.asarray(observation, dtype=np.float32)
        obs = self.normalizer(raw) if self.normalizer is not None else raw
        action, state = self.model.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )
        if self.layer is not None:
            shape = np.shape(action)
            action = self.layer(raw.reshape(-1, raw.shape[-1]), action).reshape(shape)
        return action, state

    def __repr__(self) -> str:
        name = type(self.model).__name__
        layer = "" if self.layer is None else ", action_layer=aecms_equivalence"
        return f"AgentPolicy({name}, normalised={self.normalizer is not None}{layer})"


def algo_class(name: str):
    """The SB3 class for ``"ppo"``, ``"sac"`` or ``"td3"``."""
    sb3 = require("stable_baselines3", "rl")
    classes = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}
    try:
        return classes[name.lower()]
    except KeyError:
        raise ConfigError(f"algo={name!r} is not one of {sorted(classes)}") from None


def detect_algo(model_path: str | Path) -> str:
    """Algorithm of a saved SB3 ``.zip``: from its card if present, else from its attributes.

    The zip's ``data`` entry (JSON) holds the algorithm's attributes: ``policy_delay`` only
    TD3 has, ``target_entropy`` only SAC, ``clip_range`` only PPO. Nothing is unpickled.
    """
    card = card_path_for(model_path)
    if card.is_file():
        algo = json.loads(card.read_text()).get("algo")
        if algo:
            return str(algo).lower()
    with zipfile.ZipFile(model_path) as zf:
        data = json.loads(zf.read("data"))
    # attributes only one of the algorithms saves
    if "policy_delay" in data:
        return "td3"
    if "target_entropy" in data:
        return "sac"
    if "clip_range" in data:
        return "ppo"
    raise ConfigError(f"{model_path}: cannot tell the algorithm; pass algo='ppo'|'sac'|'td3'")


def resolve_model_path(path: str | Path) -> Path:
    """A ``.zip`` path, or a run directory (its ``best_model.zip``, else ``model.zip``)."""
    p = Path(path)
    if p.is_dir():
        for name in ("best_model.zip", "model.zip", "checkpoints/last.zip"):
            if (p / name).is_file():
                return p / name
        raise FileNotFoundError(f"{p}: no best_model.zip, model.zip or checkpoints/last.zip")
    if not p.is_file() and p.with_suffix(".zip").is_file():
        p = p.with_suffix(".zip")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such model file")
    return p


def load(path: str | Path, algo: str | None = None, device: str = "cpu") -> AgentPolicy:
    """Load a trained agent with its normaliser.

    Parameters
    ----------
    path : path
        A model ``.zip`` (its ``<stem>.vecnormalize.pkl`` and ``<stem>.json`` card are picked
        up beside it) or a run directory.
    algo : {"ppo", "sac", "td3"}, optional
        Detected from the card or the file when omitted.
    device : str
        Torch device (``"cpu"``).

    Returns
    -------
    AgentPolicy
        ``predict(observation, state=None, episode_start=None, deterministic=True)``.
    """
    model_path = resolve_model_path(path)
    name = algo or detect_algo(model_path)
    model = algo_class(name).load(str(model_path), device=device)
    norm_path = normalizer_path_for(model_path)
    normalizer = ObsNormalizer.load(norm_path) if norm_path.is_file() else None
    card_path = card_path_for(model_path)
    card = json.loads(card_path.read_text()) if card_path.is_file() else {}
    return AgentPolicy(model, normalizer, card)
