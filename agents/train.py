"""The training loop and its run directory.

A run directory holds::

    config.yaml, config.json     the resolved run (algorithm, env, cycles, seed, timesteps,
                                 every hyper-parameter, library versions)
    eval_history.csv             one row per evaluation and cycle (SOC-corrected MPG, ...)
    tb/                          TensorBoard log
    checkpoints/last.zip (+ .vecnormalize.pkl, .replay_buffer.pkl, .json)
                                 the resumable checkpoint
    best_model.zip (+ .vecnormalize.pkl)   best evaluation so far
    model.zip (+ .vecnormalize.pkl, model.json card)   the final model

``run(spec, resume=True)`` continues from ``checkpoints/last.zip``: the model, normaliser
statistics, replay buffer, evaluation state and wall time are restored and the history rows
written after that checkpoint are dropped, so the history continues without gaps or
duplicates. A checkpoint counts only the steps its model has learnt from (PPO: up to the
last rollout whose update ran; SAC/TD3: the steps in the replay buffer), so a resumed run
makes the same number of updates over the same number of steps as an uninterrupted one.
An exception during training (Ctrl-C, SIGTERM, a failing callback) saves the checkpoint
before propagating. Fresh runs with the same seed are reproducible on one
machine (torch on CPU with a fixed thread count); a resumed run continues the same
statistics but not the same random streams.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from agents.config import OFF_POLICY, AgentConfig, check_hyperparams, load_config
from hevgym.errors import ConfigError, check_range, require

SPEC_KEYS_FIXED_ON_RESUME = ("algo", "env_id", "cycles", "seed", "config", "eval_cycles")


@dataclass
class RunSpec:
    """What a training run is.

    Parameters
    ----------
    algo : {"ppo", "sac", "td3"}
    env_id : str
        Registered id, e.g. ``"EECVT-UDDS-v0"``.
    timesteps : int
        Total environment steps (over all parallel envs) of the finished run.
    seed : int
    out : str
        Run directory.
    cycles : list of str
        Training cycles (names or CSV paths) passed to the env's ``cycle``; empty keeps the
        env's own (e.g. the synthetic cycles of ``EECVT-Random-v0``).
    eval_cycles : list of str, optional
        Cycles of the periodic evaluation (default: the config's ``eval.cycles``).
    max_wall_s : float, optional
        Stop when the run's cumulative wall time exceeds this [s] (a training budget).
    torch_threads : int
        ``torch.set_num_threads`` (1 makes runs reproducible and polite on shared cores).
    config : AgentConfig
    """

    algo: str
    env_id: str
    timesteps: int
    seed: int
    out: str
    cycles: list[str] = field(default_factory=list)
    eval_cycles: list[str] | None = None
    max_wall_s: float | None = None
    torch_threads: int = 1
    config: AgentConfig | None = None

    def __post_init__(self) -> None:
        check_range("timesteps", self.timesteps, 1, None)
        check_range("seed", self.seed, 0, 2**32 - 1)
        check_range("torch_threads", self.torch_threads, 1, 256)
        if self.max_wall_s is not None:
            check_range("max_wall_s", self.max_wall_s, 0, None)
        if self.config is None:
            self.config = load_config(self.algo)
        if self.config.algo != self.algo:
            raise ConfigError(f"algo={self.algo!r} but the config is for {self.config.algo!r}")
        self.cycles = [str(c) for c in self.cycles]
        if self.eval_cycles is None:
            self.eval_cycles = list(self.config.eval.cycles)
        self.eval_cycles = [str(c) for c in self.eval_cycles]
        _check_cycles("cycles", self.cycles)
        _check_cycles("eval_cycles", self.eval_cycles)

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["config"] = self.config.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        data = dict(data)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"run spec: unknown key(s) {unknown}")
        data["config"] = AgentConfig.from_dict(data["config"])
        return cls(**data)


def _check_cycles(field_name: str, names: list[str]) -> None:
    """Resolve every cycle now: a misspelt evaluation cycle would otherwise surface only at
    the first evaluation, ``eval.freq`` steps into the run."""
    from agents.factories import resolve_cycle

    for name in names:
        try:
            resolve_cycle(name)
        except (ValueError, OSError) as exc:  # ConfigError, CycleFileError, no such file
            raise ConfigError(f"{field_name}: cycle {name!r} cannot be loaded: {exc}") from None


class RunDir:
    """Paths of a run directory."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.config_yaml = self.root / "config.yaml"
        self.config_json = self.root / "config.json"
        self.history = self.root / "eval_history.csv"
        self.tensorboard = self.root / "tb"
        self.checkpoint = self.root / "checkpoints" / "last.zip"
        self.checkpoint_state = self.root / "checkpoints" / "last.json"
        self.best_model = self.root / "best_model.zip"
        self.model = self.root / "model.zip"
        self.card = self.root / "model.json"

    def load_spec(self) -> RunSpec:
        if not self.config_json.is_file():
            raise FileNotFoundError(f"{self.config_json}: not a run directory (no config.json)")
        data = json.loads(self.config_json.read_text())
        return RunSpec.from_dict(data["run"])


def versions() -> dict[str, str]:
    """Versions of the libraries a result depends on."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for name in ("hevgym", "stable-baselines3", "torch", "gymnasium", "numpy"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:  # pragma: no cover
            out[name] = "absent"
    return out


def _write_resolved(run_dir: RunDir, spec: RunSpec) -> None:
    payload = {"run": spec.to_dict(), "versions": versions()}
    run_dir.root.mkdir(parents=True, exist_ok=True)
    run_dir.config_json.write_text(json.dumps(payload, indent=2) + "\n")
    run_dir.config_yaml.write_text(yaml.safe_dump(payload, sort_keys=False))


def _policy_kwargs(config: AgentConfig) -> dict[str, Any]:
    kwargs = dict(config.policy_kwargs)
    act = kwargs.get("activation_fn")
    if isinstance(act, str):
        import torch.nn as nn

        if not hasattr(nn, act):
            raise ConfigError(f"policy_kwargs.activation_fn={act!r} is not a torch.nn class")
        kwargs["activation_fn"] = getattr(nn, act)
    return kwargs


def apply_init_action(model, algo: str, action: float) -> None:
    """Make the untrained policy's mean action ``action`` (bias of its output layer).

    PPO's Gaussian mean is ``action_net`` (SB3 initialises its weights with gain 0.01, so
    the bias dominates); SAC and TD3 squash through tanh, so their bias is ``atanh(action)``
    and the layer's weights are shrunk by 100x to start near that action everywhere.
    """
    import torch

    with torch.no_grad():
        if algo == "ppo":
            model.policy.action_net.bias.fill_(float(action))
            return
        target = math.atanh(max(-0.995, min(0.995, float(action))))
        if algo == "sac":
            layer = model.actor.mu
        else:  # td3: mu = Sequential(..., Linear, Tanh)
            layer = [m for m in model.actor.mu if isinstance(m, torch.nn.Linear)][-1]
        layer.weight.mul_(0.01)
        layer.bias.fill_(target)
        if algo == "td3":
            model.actor_target.load_state_dict(model.actor.state_dict())


def _eval_fn(spec: RunSpec):
    from agents.evaluate import evaluate_cycles

    cycles = list(spec.eval_cycles or [])
    if not cycles:
        return None
    env_kwargs = dict(spec.config.env_kwargs)

    def fn(policy):
        return evaluate_cycles(policy, spec.env_id, cycles, env_kwargs, seed=spec.seed)

    return fn


def run(
    spec: RunSpec,
    resume: bool = False,
    progress: bool = False,
    callbacks: list | None = None,
    verbose: int = 0,
) -> dict[str, Any]:
    """Train (or resume) the run ``spec`` and return its model card.

    Parameters
    ----------
    spec : RunSpec
    resume : bool
        Continue from ``<out>/checkpoints/last.zip``; the saved spec must match ``spec``
        except for ``timesteps`` and ``max_wall_s``. Without a checkpoint the run starts
        fresh.
    progress : bool
        Show a tqdm progress bar.
    callbacks : list of BaseCallback, optional
        Appended to the run's own callbacks (tests use this to interrupt a run).
    verbose : int
        SB3 verbosity.

    Returns
    -------
    dict
        The model card also written to ``<out>/model.json``.
    """
    require("stable_baselines3", "rl")
    import torch

    from agents.callbacks import (
        RunClock,
        build_callbacks,
        truncate_history,
        update_counts,
        write_json_atomic,
    )
    from agents.factories import env_kwargs_for, make_vec_env, normalizer_path_for, replay_path_for
    from agents.policy import algo_class

    run_dir = RunDir(spec.out)
    config = spec.config
    torch.set_num_threads(spec.torch_threads)
    cls = algo_class(spec.algo)
    check_hyperparams(config, cls)
    gamma = float(config.hyperparams.get("gamma", 0.99))
    env_kwargs = env_kwargs_for(spec.cycles, config.env_kwargs)
    layer_spec = None
    if config.action_layer:  # saved with the model (an SB3 attribute) so loading rebuilds it
        base_kwargs = {k: v for k, v in config.env_kwargs.items() if k not in ("soc_init",)}
        layer_spec = {**config.action_layer, "env_id": spec.env_id, "env_kwargs": base_kwargs}

    resuming = resume and run_dir.checkpoint.is_file() and run_dir.checkpoint_state.is_file()
    if resume and run_dir.config_json.is_file():
        saved = run_dir.load_spec()
        for key in SPEC_KEYS_FIXED_ON_RESUME:
            a, b = getattr(saved, key), getattr(spec, key)
            a = a.to_dict() if key == "config" else a
            b = b.to_dict() if key == "config" else b
            if a != b:
                raise ConfigError(f"--resume: {key} differs from the run's ({a!r} != {b!r})")
    elif not resume and run_dir.config_json.is_file():
        raise ConfigError(f"{run_dir.root} already holds a run; pass --resume or a new --out")
    _write_resolved(run_dir, spec)

    if resuming:
        state = json.loads(run_dir.checkpoint_state.read_text())
        truncate_history(run_dir.history, int(state["timesteps"]))
        norm_path = normalizer_path_for(run_dir.checkpoint)
        venv = make_vec_env(
            spec.env_id,
            config.n_envs,
            seed=spec.seed + int(state["timesteps"]),
            env_kwargs=env_kwargs,
            surplus_credit=config.surplus_credit,
            action_layer=layer_spec,
            normalizer_path=norm_path if norm_path.is_file() else None,
        )
        model = cls.load(
            str(run_dir.checkpoint),
            env=venv,
            device="cpu",
            tensorboard_log=str(run_dir.tensorboard),
        )
        replay = replay_path_for(run_dir.checkpoint)
        if spec.algo in OFF_POLICY and replay.is_file():
            model.load_replay_buffer(str(replay))
        clock = RunClock(float(state.get("wall_s", 0.0)), float(state.get("cpu_s", 0.0)))
    else:
        if run_dir.history.is_file():
            run_dir.history.unlink()
        state = {}
        venv = make_vec_env(
            spec.env_id,
            config.n_envs,
            seed=spec.seed,
            env_kwargs=env_kwargs,
            surplus_credit=config.surplus_credit,
            action_layer=layer_spec,
            normalize=config.normalize,
            gamma=gamma,
        )
        model = cls(
            config.policy,
            venv,
            seed=spec.seed,
            device="cpu",
            verbose=verbose,
            tensorboard_log=str(run_dir.tensorboard),
            policy_kwargs=_policy_kwargs(config),
            **config.hyperparams,
        )
        if config.init_action is not None:
            apply_init_action(model, spec.algo, config.init_action)
        if layer_spec is not None:
            model.action_layer = layer_spec
        clock = RunClock(0.0)
        if config.warm_start.teacher is not None:
            from agents.callbacks import write_json_atomic as _write
            from agents.warmstart import collect, warm_start

            data = collect(
                spec.env_id, env_kwargs, config.warm_start, spec.seed, config.surplus_credit
            )
            stats = warm_start(model, venv, spec.algo, data, config.warm_start)
            stats["wall_s"] = clock.elapsed_s()
            _write(run_dir.root / "warm_start.json", stats)

    cb_list, eval_cb, ckpt_cb = build_callbacks(
        eval_fn=_eval_fn(spec),
        eval_freq=config.eval.freq,
        history_path=run_dir.history,
        best_model_path=run_dir.best_model,
        checkpoint_path=run_dir.checkpoint,
        checkpoint_freq=config.checkpoint_freq,
        clock=clock,
        eval_state=state,
        patience=config.eval.patience,
        min_delta_mpg=config.eval.min_delta_mpg,
        save_replay=spec.algo in OFF_POLICY,
        max_wall_s=spec.max_wall_s,
        progress_total=spec.timesteps if progress else None,
        extra=callbacks,
        eval_at_start=not resuming
        and (config.warm_start.teacher is not None or config.action_layer is not None),
        actor_hold_steps=config.warm_start.actor_hold_steps if spec.algo in OFF_POLICY else 0,
        actor_lr_scale=config.warm_start.actor_lr_scale if spec.algo in OFF_POLICY else 1.0,
    )
    remaining = spec.timesteps - model.num_timesteps
    if remaining > 0:
        try:
            model.learn(
                total_timesteps=remaining,
                callback=cb_list,
                reset_num_timesteps=not resuming,
                tb_log_name="run",
                progress_bar=False,
            )
        except BaseException:
            if getattr(ckpt_cb, "model", None) is not None:  # learning had started
                ckpt_cb.save()  # keep what was learnt; `--resume` continues from here
            raise
        ckpt_cb.save()
    # else: a finished run resumed with no more steps; its checkpoint is already the last
    from agents.callbacks import save_model_with_normalizer
    from agents.factories import get_vecnormalize
    from agents.policy import AgentPolicy, ObsNormalizer

    save_model_with_normalizer(model, run_dir.model)
    eval_fn = _eval_fn(spec)
    final_rows = []
    if eval_fn is not None:  # the saved final model, exactly as agents.load will see it
        normalizer = ObsNormalizer.from_vecnormalize(get_vecnormalize(venv))
        final_rows = eval_fn(AgentPolicy(model, normalizer))
    card = {
        "algo": spec.algo,
        "env": spec.env_id,
        "cycles": spec.cycles,
        "eval_cycles": spec.eval_cycles,
        "timesteps": int(model.num_timesteps),
        **update_counts(model),
        "seed": spec.seed,
        "wall_s": clock.elapsed_s(),
        "cpu_s": clock.cpu_s(),
        "torch_threads": spec.torch_threads,
        "normalizer": normalizer_path_for(run_dir.model).name,
        "evaluation": {
            "final": final_rows,
            "last_periodic": eval_cb.last_rows,
            "best_mean_mpg_soc_corrected": eval_cb.state()["best_mpg"],
            "best_timesteps": eval_cb.best_timesteps,
            "n_evals": eval_cb.n_evals,
        },
        "config": config.to_dict(),
        "versions": versions(),
    }
    write_json_atomic(run_dir.card, card)
    venv.close()
    return card
