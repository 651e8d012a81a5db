"""Training callbacks: evaluation on SOC-corrected MPG, checkpoints, early stop, wall budget.

All subclass SB3's ``BaseCallback`` (built lazily by :func:`build_callbacks` so that
importing this module needs no torch). They share a :class:`RunClock` whose offset carries
the wall time of earlier sessions of a resumed run.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hevgym.errors import require

HISTORY_FIELDS = (
    "eval",
    "timesteps",
    "wall_s",
    "cycle",
    "mpg_soc_corrected",
    "mpg_eq330",
    "pct_of_dp",
    "fuel_g",
    "distance_m",
    "soc_final",
    "return",
    "is_best",
)


class RunClock:
    """Wall and CPU time of a run across sessions: earlier sessions' offsets plus this one.

    CPU time (this process's, all threads) is kept beside the wall time because on a
    shared machine the wall time mostly measures the other users' load.
    """

    def __init__(self, offset_s: float = 0.0, cpu_offset_s: float = 0.0) -> None:
        self.offset_s = float(offset_s)
        self.cpu_offset_s = float(cpu_offset_s)
        self._start = time.perf_counter()
        self._cpu_start = time.process_time()

    def elapsed_s(self) -> float:
        return self.offset_s + time.perf_counter() - self._start

    def cpu_s(self) -> float:
        return self.cpu_offset_s + time.process_time() - self._cpu_start


def read_history(path: str | Path) -> list[dict[str, str]]:
    """Rows of an evaluation-history CSV (empty list if absent)."""
    p = Path(path)
    if not p.is_file():
        return []
    with p.open(newline="") as fh:
        return list(csv.DictReader(fh))


def truncate_history(path: str | Path, max_timesteps: int) -> list[dict[str, str]]:
    """Drop history rows written after the checkpoint at ``max_timesteps`` (for resume)."""
    rows = [r for r in read_history(path) if int(r["timesteps"]) <= max_timesteps]
    write_history(path, rows)
    return rows


def write_history(path: str | Path, rows: list[dict[str, Any]]) -> None:
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=HISTORY_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, p)


def append_history(path: str | Path, rows: list[dict[str, Any]]) -> None:
    p = Path(path)
    new = not p.is_file()
    with p.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=HISTORY_FIELDS)
        if new:
            writer.writeheader()
        writer.writerows(rows)


def save_model_with_normalizer(model, path: str | Path, replay: bool = False) -> None:
    """Save ``model`` to ``path`` (``.zip``) with its normaliser (and replay buffer) beside it.

    Each file is written to a temporary name and renamed, so a kill mid-save leaves the
    previous complete checkpoint.
    """
    from agents.factories import get_vecnormalize, normalizer_path_for, replay_path_for

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name[: -len(".zip")] + ".tmp.zip")
    model.save(str(tmp))
    vecnorm = get_vecnormalize(model.get_env()) if model.get_env() is not None else None
    if vecnorm is not None:
        npath = normalizer_path_for(path)
        ntmp = npath.with_name(npath.name + ".tmp")
        vecnorm.save(str(ntmp))
        os.replace(ntmp, npath)
    if replay and getattr(model, "replay_buffer", None) is not None:
        rpath = replay_path_for(path)
        rtmp = rpath.with_name(rpath.name + ".tmp")
        model.save_replay_buffer(str(rtmp))
        # SB3 appends ".pkl" when the name lacks it
        produced = rtmp if rtmp.is_file() else rtmp.with_name(rtmp.name + ".pkl")
        os.replace(produced, rpath)
    os.replace(tmp, path)


def update_counts(model) -> dict[str, int]:
    """Gradient updates a model has made: ``gradient_updates`` and ``actor_updates``.

    SB3's ``_n_updates``: for SAC/TD3 the critic gradient steps, for PPO the epochs over a
    rollout (each of ``n_steps * n_envs / batch_size`` minibatch steps). Actor updates are
    those minus the steps held by the warm start's actor hold (off-policy only).
    """
    n = int(getattr(model, "_n_updates", 0))
    held = int(getattr(model, "held_actor_updates", 0))
    return {"gradient_updates": n, "actor_updates": n - held}


def write_json_atomic(path: str | Path, payload: dict[str, Any]) -> None:
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    os.replace(tmp, p)


def build_callbacks(
    *,
    eval_fn: Callable[[Any], list[dict[str, Any]]] | None,
    eval_freq: int,
    history_path: Path,
    best_model_path: Path,
    checkpoint_path: Path,
    checkpoint_freq: int,
    clock: RunClock,
    eval_state: dict[str, Any] | None = None,
    patience: int = 0,
    min_delta_mpg: float = 0.0,
    dp_mpg: dict[str, float] | None = None,
    save_replay: bool = False,
    max_wall_s: float | None = None,
    progress_total: int | None = None,
    extra: list | None = None,
    eval_at_start: bool = False,
    actor_hold_steps: int = 0,
    actor_lr_scale: float = 1.0,
):
    """The callback list of a training run (SB3 ``CallbackList``) and its eval callback.

    Order matters: the checkpoint's step mark first (it notes the count before the step's
    evaluation), evaluation (it may save the best model and decide to stop), then
    the checkpoint (which records the evaluation state so a resume continues it), then the
    wall-clock budget, the training-episode logger, the actor hold (off-policy warm starts),
    the progress bar, and ``extra``.
    """
    require("stable_baselines3", "rl")
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from agents.factories import get_vecnormalize
    from agents.policy import AgentPolicy, ObsNormalizer

    class HarnessEvalCallback(BaseCallback):
        """Every ``eval_freq`` env steps: evaluate on whole cycles, log, keep the best.

        Writes one CSV row per cycle to ``history_path``; saves ``best_model.zip`` (with its
        normaliser) when the mean SOC-corrected MPG improves by more than ``min_delta_mpg``;
        stops training after ``patience`` evaluations without improvement (0 = never).
        """

        def __init__(self) -> None:
            super().__init__()
            state = dict(eval_state or {})
            self.n_evals = int(state.get("n_evals", 0))
            self.best_mpg = float(state.get("best_mpg", -math.inf))
            self.best_timesteps = int(state.get("best_timesteps", -1))
            self.no_improve = int(state.get("no_improve", 0))
            self.last_eval_timesteps = int(state.get("last_eval_timesteps", 0))
            self.last_rows: list[dict[str, Any]] = []

        def state(self) -> dict[str, Any]:
            return {
                "n_evals": self.n_evals,
                "best_mpg": self.best_mpg if math.isfinite(self.best_mpg) else None,
                "best_timesteps": self.best_timesteps,
                "no_improve": self.no_improve,
                "last_eval_timesteps": self.last_eval_timesteps,
            }

        def policy(self) -> AgentPolicy:
            vecnorm = get_vecnormalize(self.training_env)
            return AgentPolicy(self.model, ObsNormalizer.from_vecnormalize(vecnorm))

        def evaluate(self) -> bool:
            rows = eval_fn(self.policy())
            self.n_evals += 1
            self.last_eval_timesteps = self.num_timesteps
            mean = sum(r["mpg_soc_corrected"] for r in rows) / len(rows)
            improved = mean > self.best_mpg + min_delta_mpg
            if improved:
                self.best_mpg, self.best_timesteps, self.no_improve = mean, self.num_timesteps, 0
                save_model_with_normalizer(self.model, best_model_path)
            else:
                self.no_improve += 1
            out = []
            for r in rows:
                dp = (dp_mpg or {}).get(r["cycle"])
                pct = 100.0 * r["mpg_soc_corrected"] / dp if dp else float("nan")
                out.append(
                    {
                        **{k: r[k] for k in HISTORY_FIELDS if k in r},
                        "eval": self.n_evals,
                        "timesteps": self.num_timesteps,
                        "wall_s": round(clock.elapsed_s(), 3),  # training wall time so far
                        "pct_of_dp": pct,
                        "is_best": int(improved),
                    }
                )
                self.logger.record(f"eval/mpg_soc_corrected/{r['cycle']}", r["mpg_soc_corrected"])
                if dp:
                    self.logger.record(f"eval/pct_of_dp/{r['cycle']}", pct)
            self.logger.record("eval/mean_mpg_soc_corrected", mean)
            self.logger.record("eval/best_mean_mpg_soc_corrected", self.best_mpg)
            append_history(history_path, out)
            self.last_rows = out
            if patience and self.no_improve >= patience:
                if self.verbose:
                    print(f"early stop: {patience} evaluations without improvement")
                return False
            return True

        def _on_training_start(self) -> None:
            # a warm-started policy is evaluated before RL changes it (row at 0 steps)
            if eval_at_start and eval_fn is not None and self.num_timesteps == 0:
                self.evaluate()

        def _on_step(self) -> bool:
            if eval_fn is None or eval_freq <= 0:
                return True
            if self.num_timesteps - self.last_eval_timesteps >= eval_freq:
                return self.evaluate()
            return True

    class ResumableCheckpoint(BaseCallback):
        """Every ``checkpoint_freq`` env steps save model, normaliser, replay buffer, state.

        A checkpoint counts only the steps the saved run has learnt from, so a resume
        neither loses nor repeats any. PPO learns from a rollout in the update after it and
        its rollout buffer is not saved: the count is that of the last rollout whose update
        has run (periodic saves happen at the start of a rollout). SAC and TD3 store a step
        in the replay buffer after the callbacks have seen it: the count is that of the
        steps stored. A save elsewhere (an exception, an early stop mid-rollout) records
        that count and the evaluation state of the same moment; the model's parameters are
        those of that moment too (no update runs in between). The uncounted steps are
        collected again on resume.
        """

        def __init__(self, eval_cb: HarnessEvalCallback) -> None:
            super().__init__()
            self.eval_cb = eval_cb
            self.last_saved = int((eval_state or {}).get("checkpoint_timesteps", 0))
            # (timesteps, evaluation state) of the last moment every counted step was
            # learnt from, and (PPO) of a rollout that ended but whose update has not run.
            self._learnt: tuple[int, dict[str, Any]] | None = None
            self._pending: tuple[int, dict[str, Any]] | None = None
            self._off_policy = False

        def _mark(self, lag: int = 0) -> tuple[int, dict[str, Any]]:
            return int(self.model.num_timesteps) - lag, self.eval_cb.state()

        def _on_training_start(self) -> None:
            from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

            self._off_policy = isinstance(self.model, OffPolicyAlgorithm)
            self._learnt, self._pending = self._mark(), None

        def mark_step(self) -> None:
            """At a step's callbacks, before its evaluation: the earlier steps are stored."""
            if self._off_policy:
                self._learnt = self._mark(lag=self.model.n_envs)

        def _on_rollout_end(self) -> None:
            if self._off_policy:  # every step of the rollout is in the replay buffer
                self._learnt = self._mark()
            else:  # learnt from once the update that follows has run
                self._pending = self._mark()

        def _promote(self) -> None:
            if self._pending is not None:
                self._learnt, self._pending = self._pending, None

        def _on_rollout_start(self) -> None:
            self._promote()
            if self.model.num_timesteps - self.last_saved >= checkpoint_freq:
                self.save()

        def _on_training_end(self) -> None:
            self._promote()

        def save(self) -> None:
            model = self.model
            timesteps, eval_state = self._learnt if self._learnt is not None else self._mark()
            counted = model.num_timesteps
            model.num_timesteps = timesteps  # saved with the parameters that learnt from it
            try:
                save_model_with_normalizer(model, checkpoint_path, replay=save_replay)
            finally:
                model.num_timesteps = counted
            self.last_saved = timesteps
            state = {
                "timesteps": timesteps,
                "wall_s": clock.elapsed_s(),
                "cpu_s": clock.cpu_s(),
                "checkpoint_timesteps": timesteps,
                **update_counts(model),
                **eval_state,
            }
            write_json_atomic(checkpoint_path.with_suffix(".json"), state)

        def _on_step(self) -> bool:
            return True

    class StepMark(BaseCallback):
        """First in the list: lets the checkpoint note each step before it is evaluated."""

        def __init__(self, checkpoint: ResumableCheckpoint) -> None:
            super().__init__()
            self.checkpoint = checkpoint

        def _on_step(self) -> bool:
            self.checkpoint.mark_step()
            return True

    class WallClockBudget(BaseCallback):
        """Stop when the run's cumulative wall time exceeds ``max_wall_s``."""

        def _on_step(self) -> bool:
            return max_wall_s is None or clock.elapsed_s() < max_wall_s

    class EpisodeLogger(BaseCallback):
        """Log the SOC-corrected MPG of finished training episodes to TensorBoard.

        The tag is ``train/mpg_soc_corrected_eq330``: a training episode's summary holds
        the env's Eq. 3.30 figure, not the harness's Eq. 3.30/3.31 one that the evaluation
        logs as ``eval/mpg_soc_corrected``, so the two tags are not the same quantity.
        """

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                summary = info.get("episode_summary")
                mpg = summary.get("mpg_soc_corrected_eq330") if summary else None
                if mpg is not None:
                    self.logger.record_mean("train/mpg_soc_corrected_eq330", float(mpg))
            return True

    class TqdmProgress(BaseCallback):
        """A tqdm progress bar over the run's total timesteps."""

        def _on_training_start(self) -> None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=progress_total, initial=self.num_timesteps, unit="step")

        def _on_step(self) -> bool:
            self.bar.update(self.num_timesteps - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    class ActorHold(BaseCallback):
        """Hold an off-policy actor (and SAC's entropy coefficient) for ``actor_hold_steps``,
        then step the actor at ``actor_lr_scale`` times the critics' learning rate.

        SB3 updates critics and actor in one ``train()`` with one learning rate; the hold
        makes the actor's and the entropy coefficient's optimiser steps no-ops while
        ``num_timesteps`` is below the hold, so only the critics learn. Skipped actor steps
        are counted in ``model.held_actor_updates`` (saved with the model).
        """

        def _on_training_start(self) -> None:
            model = self.model
            if not hasattr(model, "held_actor_updates"):
                model.held_actor_updates = 0
            self._wrap(model.actor.optimizer, actor=True)
            if getattr(model, "ent_coef_optimizer", None) is not None:
                self._wrap(model.ent_coef_optimizer, actor=False)

        def _wrap(self, opt, actor: bool) -> None:
            original = opt.step
            model = self.model

            def step(*args, **kwargs):
                if model.num_timesteps < actor_hold_steps:
                    if actor:
                        model.held_actor_updates += 1
                    return None
                if not actor or actor_lr_scale == 1.0:
                    return original(*args, **kwargs)
                rates = [g["lr"] for g in opt.param_groups]
                for g in opt.param_groups:
                    g["lr"] = g["lr"] * actor_lr_scale
                try:
                    return original(*args, **kwargs)
                finally:
                    for g, lr in zip(opt.param_groups, rates, strict=True):
                        g["lr"] = lr

            opt.step = step

        def _on_step(self) -> bool:
            return True

    eval_cb = HarnessEvalCallback()
    ckpt_cb = ResumableCheckpoint(eval_cb)
    items = [StepMark(ckpt_cb), eval_cb, ckpt_cb, WallClockBudget(), EpisodeLogger()]
    if actor_hold_steps > 0 or actor_lr_scale != 1.0:
        items.append(ActorHold())
    if progress_total:
        items.append(TqdmProgress())
    items.extend(extra or [])
    return CallbackList(items), eval_cb, ckpt_cb
