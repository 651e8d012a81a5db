"""Every shipped policy loads with its normaliser, evaluates on a cycle and matches its card."""

from __future__ import annotations

import json
import math
import zipfile

import pytest

import agents

# the EECVT power-split agents (the platoon's shared policy is shipped here too)
SHIPPED = sorted(agents.PRETRAINED_DIR.glob("*_eecvt_*.zip"))
REQUIRED_KEYS = ("algo", "env", "cycles", "timesteps", "seed", "wall_s", "evaluation")


def test_the_required_policies_are_shipped():
    names = {p.stem for p in SHIPPED}
    assert {"ppo_eecvt_udds", "sac_eecvt_udds"} <= names
    assert names & {"ppo_eecvt_random", "sac_eecvt_random"}
    size = sum(p.stat().st_size for p in agents.PRETRAINED_DIR.iterdir() if p.is_file())
    assert size < 10e6  # a few MB in all


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_pretrained_policy_loads_and_reproduces_its_card(path):
    from agents.evaluate import evaluate_cycles

    card = json.loads(path.with_suffix(".json").read_text())
    for key in REQUIRED_KEYS:
        assert key in card, key
    assert path.with_name(path.stem + ".vecnormalize.pkl").is_file()
    policy = agents.load(path)
    assert policy.normalizer is not None
    assert policy.card["algo"] == card["algo"]
    assert card["wall_s"] <= 3600.0  # trained within an hour on two cores
    recorded = card["evaluation"][0]  # one cycle, as recorded when shipped
    (row,) = evaluate_cycles(policy, "EECVT-UDDS-v0", [recorded["cycle"]])
    assert math.isfinite(row["mpg_soc_corrected"])
    assert row["mpg_soc_corrected"] == pytest.approx(recorded["mpg_soc_corrected"], rel=1e-6)
    assert row["soc_final"] == pytest.approx(recorded["soc_final"], abs=1e-6)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_card_counts_the_updates_the_shipped_model_made(path):
    """The card's env steps and gradient updates are the saved model's own counters."""
    from agents.ship import saved_update_counts

    card = json.loads(path.with_suffix(".json").read_text())
    if "gradient_updates" not in card:
        pytest.skip("card written before update counts were recorded")
    saved = saved_update_counts(path)
    assert card["gradient_updates"] == saved["gradient_updates"]
    assert card["actor_updates"] == saved["actor_updates"]
    with zipfile.ZipFile(path) as zf:
        data = json.loads(zf.read("data"))
    assert card["timesteps"] == data["num_timesteps"]
    if card["algo"] == "sac":  # an SAC agent is one SAC has trained, not only a clone
        assert card["timesteps"] > 0 and card["actor_updates"] > 0


def test_pretrained_helper_names_what_is_shipped():
    with pytest.raises(FileNotFoundError, match="shipped"):
        agents.pretrained("no_such_model")
