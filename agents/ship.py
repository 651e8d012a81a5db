"""Copy a trained model out of its run directory into ``agents/pretrained/`` with a card.

    python -m agents.ship --run runs/ppo_udds --name ppo_eecvt_udds --eval-cycles udds,hwfet

writes ``<name>.zip``, ``<name>.vecnormalize.pkl`` (the normaliser statistics) and
``<name>.json`` (the card: env, training cycles, timesteps and wall time of the shipped
checkpoint, seed, how it was selected, the full training config, and its evaluation on
each cycle measured now, through the same env, by :func:`agents.evaluate.evaluate_cycles`).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

from agents.callbacks import read_history
from agents.factories import normalizer_path_for


def _env_cycle(env_id: str) -> str:
    """The cycle an env id trains on when no ``--cycles`` were given."""
    from hevgym.envs.registration import EECVT_IDS

    cycle = EECVT_IDS.get(env_id, env_id)
    return (
        "random (a fresh seeded synthetic Markov cycle per reset)" if cycle == "random" else cycle
    )


def _checkpoint(run_dir, which: str) -> tuple[Path, int, float]:
    """(model path, timesteps, training wall time [s]) of the chosen checkpoint."""
    card = json.loads(run_dir.card.read_text()) if run_dir.card.is_file() else {}
    history = read_history(run_dir.history)
    if which == "best":
        best = [r for r in history if r["is_best"] == "1"]
        if not best or not run_dir.best_model.is_file():
            raise FileNotFoundError(f"{run_dir.root}: no best_model.zip / best history row")
        row = best[-1]
        return run_dir.best_model, int(row["timesteps"]), float(row["wall_s"])
    if which == "final":
        return run_dir.model, int(card["timesteps"]), float(card["wall_s"])
    state = json.loads(run_dir.checkpoint_state.read_text())
    return run_dir.checkpoint, int(state["timesteps"]), float(state["wall_s"])


def saved_update_counts(model_path: str | Path) -> dict[str, int]:
    """``gradient_updates`` / ``actor_updates`` of a saved SB3 model (from its JSON data).

    Read from the zip's ``data`` entry, which SB3 writes as JSON: nothing is unpickled.
    """
    import zipfile

    with zipfile.ZipFile(model_path) as zf:
        data = json.loads(zf.read("data"))
    n = int(data.get("_n_updates", 0))
    held = int(data.get("held_actor_updates", 0))
    return {"gradient_updates": n, "actor_updates": n - held}


def ship(
    run: str | Path,
    name: str,
    checkpoint: str = "best",
    eval_cycles: list[str] | None = None,
    dest: str | Path | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Copy the ``checkpoint`` ("best", "final" or "last") of ``run`` as ``dest/name``."""
    import agents
    from agents.evaluate import evaluate_cycles
    from agents.train import RunDir

    run_dir = RunDir(run)
    spec = run_dir.load_spec()
    model_path, timesteps, wall_s = _checkpoint(run_dir, checkpoint)
    dest = Path(dest or agents.PRETRAINED_DIR)
    dest.mkdir(parents=True, exist_ok=True)
    target = dest / f"{name}.zip"
    shutil.copyfile(model_path, target)
    norm = normalizer_path_for(model_path)
    if norm.is_file():
        shutil.copyfile(norm, normalizer_path_for(target))
    cycles = eval_cycles or spec.eval_cycles
    policy = agents.load(target, algo=spec.algo)
    rows = evaluate_cycles(policy, spec.env_id, cycles, dict(spec.config.env_kwargs))
    # totals of the run: its card when it finished, else its last checkpoint (interrupted)
    if run_dir.card.is_file():
        total = json.loads(run_dir.card.read_text())
    elif run_dir.checkpoint_state.is_file():
        total = json.loads(run_dir.checkpoint_state.read_text())
    else:
        total = {}
    warm = run_dir.root / "warm_start.json"
    warm_stats = json.loads(warm.read_text()) if warm.is_file() else None
    ws = spec.config.warm_start
    updates = saved_update_counts(model_path)
    reward = (
        "the env's reward"
        if spec.config.surplus_credit is None
        else f"the env's reward with a surplus priced at {spec.config.surplus_credit:g} eta_d "
        "(agents.factories.surplus_credit_wrapper)"
    )
    layer = (
        " through the adaptive-ECMS layer (agents.ecms_layer: the action scales A-ECMS's "
        "equivalence factor)"
        if spec.config.action_layer
        else ""
    )
    what = (
        f"{timesteps} {spec.algo.upper()} env steps on {reward}{layer} with "
        f"{updates['gradient_updates']} gradient updates"
        + (f" ({updates['actor_updates']} of the actor)" if spec.algo != "ppo" else "")
    )
    training = (
        f"imitation of {ws.teacher} ({ws.episodes} teacher-labelled episodes, "
        f"agents.warmstart), then {what}"
        if ws.teacher
        else f"{what}, starting at adaptive ECMS (the layer's zero action)"
        if spec.config.action_layer
        else f"{what} from scratch"
    )
    card = {
        "name": name,
        "algo": spec.algo,
        "env": spec.env_id,
        "cycles": spec.cycles or [_env_cycle(spec.env_id)],
        "env_kwargs": spec.config.env_kwargs,
        "seed": spec.seed,
        "timesteps": timesteps,
        **updates,
        "wall_s": wall_s,
        "training": training,
        "warm_start": warm_stats,
        "checkpoint": checkpoint,
        "selection": (
            "the evaluation with the highest mean SOC-corrected MPG on "
            f"{spec.eval_cycles} during training"
            if checkpoint == "best"
            else f"the {checkpoint} checkpoint"
        ),
        "run_timesteps": total.get("timesteps"),
        "run_wall_s": total.get("wall_s"),
        "run_cpu_s": total.get("cpu_s"),
        "machine": "2 shared CPU cores, torch threads 1, several concurrent jobs",
        "evaluation": rows,
        "config": spec.config.to_dict(),
        "versions": total.get("versions"),
        **(extra or {}),
    }
    target.with_suffix(".json").write_text(json.dumps(card, indent=2, default=float) + "\n")
    return card


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--name", required=True)
    parser.add_argument("--checkpoint", choices=("best", "final", "last"), default="best")
    parser.add_argument("--eval-cycles", default=None, help="comma-separated")
    parser.add_argument("--dest", default=None)
    parser.add_argument("--note", default=None, help="a caveat recorded in the card")
    args = parser.parse_args(argv)
    cycles = args.eval_cycles.split(",") if args.eval_cycles else None
    extra = {"note": args.note} if args.note else None
    card = ship(args.run, args.name, args.checkpoint, cycles, args.dest, extra=extra)
    for row in card["evaluation"]:
        print(f"{card['name']} on {row['cycle']}: {row['mpg_soc_corrected']:.3f} mpg (SOC-corr.)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
