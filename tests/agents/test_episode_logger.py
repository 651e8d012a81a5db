"""The training-episode logger's TensorBoard tag names the quantity it logs."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("stable_baselines3")


def test_training_episodes_log_the_env_eq330_mpg_under_its_own_tag(tmp_path):
    from stable_baselines3.common.logger import Logger

    from agents.callbacks import RunClock, build_callbacks

    callbacks, *_ = build_callbacks(
        eval_fn=None, eval_freq=0, history_path=tmp_path / "h.csv",
        best_model_path=tmp_path / "best", checkpoint_path=tmp_path / "ckpt",
        checkpoint_freq=0, clock=RunClock(),
    )  # fmt: skip
    (episode_logger,) = [c for c in callbacks.callbacks if type(c).__name__ == "EpisodeLogger"]
    logger = Logger(folder=None, output_formats=[])
    episode_logger.model = SimpleNamespace(logger=logger)
    episode_logger.locals = {
        "infos": [
            {"episode_summary": {"mpg_soc_corrected_eq330": 40.0}},
            {},
            {"episode_summary": {"mpg_soc_corrected_eq330": 44.0}},
        ]
    }
    assert episode_logger._on_step()
    assert logger.name_to_value == {"train/mpg_soc_corrected_eq330": pytest.approx(42.0)}
