"""Whole-cycle deterministic evaluation of a policy on SOC-corrected fuel economy.

The comparison harness (:mod:`hevgym.evaluation`) is used when it is installed; otherwise an
episode is rolled out here and the env's ``info["episode_summary"]`` (computed by
:mod:`hevgym.metrics`) is read. Either way the numbers come from the same env and metrics.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

MPG_KEYS = ("mpg_soc_corrected", "mpg_soc_corrected_eq330")

#: Env keywords that randomise training episodes and are dropped for evaluation, so that
#: every evaluation starts as the harness's does (the vehicle's standard initial SOC).
TRAINING_ONLY_KWARGS = ("soc_init",)


def summary_mpg(summary: dict[str, Any]) -> float:
    """SOC-corrected MPG of an episode summary (harness key first, then Eq. 3.30's)."""
    for key in MPG_KEYS:
        if key in summary and summary[key] is not None:
            return float(summary[key])
    raise KeyError(f"episode summary has none of {MPG_KEYS}: keys {sorted(summary)}")


def run_episode(policy, env, seed: int = 0, deterministic: bool = True) -> dict[str, Any]:
    """Roll one full episode of ``env`` with ``policy.predict``; return its summary.

    The summary is ``info["episode_summary"]`` of the last step plus ``return`` (sum of
    rewards), ``steps`` and ``wall_s``.
    """
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    state, episode_start = None, np.ones((1,), dtype=bool)
    while True:
        action, state = policy.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )
        episode_start = np.zeros((1,), dtype=bool)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
        if terminated or truncated:
            break
    summary = dict(info.get("episode_summary", {}))
    if not summary:
        raise KeyError("the env's last info carries no 'episode_summary'")
    summary.update({"return": total, "steps": steps, "wall_s": time.perf_counter() - start})
    return summary


def harness_soc_corrected(summary: dict[str, Any], env) -> dict[str, Any]:
    """The harness's SOC-corrected economy of an episode (Eq. 3.30 deficit, 3.31 surplus).

    Uses :func:`hevgym.evaluation.soc_corrected_fields` when the harness provides it, so a
    training-time evaluation ranks exactly as ``hevgym compare`` does; otherwise (an older
    harness) the env's Eq. 3.30 value. Returns ``mpg_soc_corrected``, ``mpg_eq330`` and,
    where known, ``soc_correction`` and ``mpg_eq331``.
    """
    eq330 = float(summary.get("mpg_soc_corrected_eq330", np.nan))
    try:
        from hevgym.evaluation import soc_corrected_fields
    except ImportError:
        return {"mpg_soc_corrected": summary_mpg(summary), "mpg_eq330": eq330}
    base = env.unwrapped
    row = {k: float(summary[k]) for k in ("distance_m", "fuel_g", "soc_initial", "soc_final")}
    fields = soc_corrected_fields(row, base.vehicle, base.cycle, float(summary["eta_d_g"]))
    return {
        "mpg_soc_corrected": float(fields["mpg_soc_corrected"]),
        "mpg_eq330": float(fields.get("mpg_eq330", eq330)),
        "mpg_eq331": float(fields.get("mpg_eq331", np.nan)),
        "soc_correction": fields.get("soc_correction"),
    }


def _harness_episode(policy, env, seed: int) -> dict[str, Any]:
    """One episode through :func:`hevgym.evaluation.run_episode` when the harness exists."""
    try:
        from hevgym.evaluation import run_episode as harness_run_episode
    except ImportError:
        return run_episode(policy, env, seed=seed)
    start = time.perf_counter()
    env.reset(seed=seed)  # seeds the env's generator; the harness then resets unseeded
    summary, _ = harness_run_episode(env, policy, record=False)
    summary = dict(summary)
    summary.update(
        {
            "return": float(summary.get("episode_return", np.nan)),
            "wall_s": time.perf_counter() - start,
        }
    )
    return summary


def evaluate_cycles(
    policy,
    env_id: str,
    cycles: Sequence[str],
    env_kwargs: dict[str, Any] | None = None,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Evaluate ``policy`` on each cycle (one deterministic episode each).

    Keywords in :data:`TRAINING_ONLY_KWARGS` (a randomised initial SOC) are dropped from
    ``env_kwargs``: evaluations start from the vehicle's standard initial SOC.

    Returns one row per cycle with ``cycle``, ``mpg_soc_corrected`` (the harness's:
    Eq. 3.30 for a deficit, Eq. 3.31 for a surplus), ``mpg_eq330`` (Eq. 3.30 signed, what the
    env's return ranks by), ``soc_correction``, ``mpg_eq331``, ``fuel_g`` (raw),
    ``distance_m``, ``soc_final``, ``return`` and ``wall_s``.
    """
    import gymnasium as gym

    import hevgym  # noqa: F401  (registers the ids)
    from agents.factories import resolve_cycle

    rows = []
    base = {k: v for k, v in (env_kwargs or {}).items() if k not in TRAINING_ONLY_KWARGS}
    for name in cycles:
        kwargs = dict(base)
        kwargs["cycle"] = resolve_cycle(name)
        env = gym.make(env_id, **kwargs)
        try:
            summary = _harness_episode(policy, env, seed)
            corrected = harness_soc_corrected(summary, env)
        finally:
            env.close()
        rows.append(
            {
                "cycle": str(name),
                **corrected,
                "fuel_g": float(summary.get("fuel_g", np.nan)),
                "distance_m": float(summary.get("distance_m", np.nan)),
                "soc_final": float(summary.get("soc_final", np.nan)),
                "return": summary["return"],
                "wall_s": summary["wall_s"],
            }
        )
    return rows
