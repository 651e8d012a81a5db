"""The evaluator's trace screen: designs no controller could drive within the trace-following
tolerance are reported so before ECMS is tuned, and only those."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hevgym import cycles
from hevgym.cli import main
from hevgym.design import evaluator
from hevgym.design.evaluator import MAX_SPEED_ERROR_MPS, evaluate_design, trace_error_floor
from hevgym.design.space import latin_hypercube, vehicle_for_design
from hevgym.design.sweep import load_results, outcome_counts
from hevgym.errors import ConfigError

SWEEP = latin_hypercube(960, 3)
TRAILING = SWEEP[875]  # ECMS balances it but trails UDDS by 0.87 m/s
FOLLOWING = SWEEP[405]  # trails UDDS by 0.03 m/s at most


def test_a_design_that_trails_under_ecms_trails_at_least_by_its_floor():
    result = evaluate_design(TRAILING)
    floor = trace_error_floor(vehicle_for_design(TRAILING), (cycles.load("udds"),), None)
    assert "trace_following" in result["violations"] and result["mpg_combined"] is not None
    assert MAX_SPEED_ERROR_MPS < floor <= result["max_speed_error_mps"]
    assert result["max_speed_error_mps"] - floor < 0.05  # and the floor is close to it

    def refused(*args, **kwargs):
        raise AssertionError("ECMS must not run on a screened design")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(evaluator, "ecms_mpg", refused)
        screened = evaluate_design(TRAILING, screen_trace=True)
    assert not screened["feasible"] and screened["violations"] == result["violations"]
    assert screened["mpg_udds"] is None and screened["error"] is None
    assert screened["speed_error_floor_mps"] > MAX_SPEED_ERROR_MPS
    assert screened["j_c"] == result["j_c"]


def test_a_design_that_can_follow_is_evaluated_as_without_the_screen():
    plain = evaluate_design(FOLLOWING)
    screened = evaluate_design(FOLLOWING, screen_trace=True)
    floor = screened.pop("speed_error_floor_mps")
    for r in (plain, screened):
        r.pop("wall_s")
    assert screened == plain
    assert 0.0 < floor <= plain["max_speed_error_mps"] <= MAX_SPEED_ERROR_MPS


def test_the_screen_needs_the_eecvt(tmp_path, capsys):
    with pytest.raises(ConfigError, match="screen_trace needs architecture 'eecvt'"):
        evaluate_design(FOLLOWING, architecture="bp1", screen_trace=True)
    db = tmp_path / "s.db"
    argv = ["design", "sweep", "--n", "2", "--db", str(db), "--architecture", "bp1"]
    assert main([*argv, "--screen-trace"]) != 0
    assert "--screen-trace needs --architecture eecvt, got 'bp1'" in capsys.readouterr().err
    assert not db.exists()  # refused before a store was started
    static = ["design", "sweep", "--n", "2", "--db", str(db), "--static", "--screen-trace"]
    assert main(static) != 0
    assert "--screen-trace shape(s) the ECMS runs; --static runs none" in (capsys.readouterr().err)
    assert not db.exists()


def test_a_screened_sweep_stores_the_floor_and_counts_the_designs_that_cannot_follow(
    tmp_path, monkeypatch, capsys
):
    """Designs #873-#876 of the sweep hold #875; ECMS is replaced by a stub (its numbers
    are not the point here), the screen is not."""
    designs = SWEEP[873:877]
    monkeypatch.setattr(evaluator, "ecms_mpg", lambda *a, **k: (50.0, 2.7, 0.01))
    monkeypatch.setattr("hevgym.design.sweep.latin_hypercube", lambda n, seed: designs)
    db, out = tmp_path / "s.db", tmp_path / "s.json"
    argv = ["design", "sweep", "--n", "4", "--seed", "3", "--workers", "1", "--db", str(db),
            "--screen-trace", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = load_results(db)
    floors = rows["speed_error_floor_mps"]
    assert np.all(np.isfinite(floors))
    cannot = floors > MAX_SPEED_ERROR_MPS
    assert cannot[2] and np.all(np.isnan(rows["mpg_udds"][cannot]))
    assert np.all(np.isfinite(rows["mpg_udds"][~cannot]))
    counts = outcome_counts(rows)
    assert counts["cannot_follow"] == int(cannot.sum())
    assert json.loads(out.read_text())["outcomes"] == counts
    # The store records the screen, so a resume without it is refused.
    capsys.readouterr()
    assert main(argv[:-3]) != 0
    assert "screen_trace=True in the store, None asked for" in capsys.readouterr().err


def test_design_evaluate_reports_the_screen(tmp_path, capsys):
    out = tmp_path / "e.json"
    arg = ",".join(f"{v:.17g}" for v in TRAILING)
    assert main(["design", "evaluate", "--x", arg, "--screen-trace", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["screen_trace"] is True and result["mpg_combined"] is None
    assert result["violations"] == ["trace_following"]
    assert result["speed_error_floor_mps"] > MAX_SPEED_ERROR_MPS
    assert "(at least: the bound stops past the tolerance)" in capsys.readouterr().out
