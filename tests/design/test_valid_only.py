"""Sweeps of valid designs only: ECMS runs where Table 4.7 holds, nowhere else."""

from __future__ import annotations

import numpy as np

from hevgym.cli import main
from hevgym.design import evaluator
from hevgym.design.evaluator import evaluate_design, evaluate_static
from hevgym.design.space import latin_hypercube
from hevgym.design.sweep import load_results


def test_valid_only_skips_ecms_exactly_where_a_constraint_breaks(monkeypatch):
    calls = []

    def counted(vehicle, cycle, architecture="eecvt", seed_factor=None, retry_settled=False):
        calls.append(cycle.name)
        return 50.0, 2.7, 0.01

    monkeypatch.setattr(evaluator, "ecms_mpg", counted)
    designs = latin_hypercube(40, 3)
    static = [evaluate_static(x) for x in designs]
    valid = np.array([s["feasible"] for s in static])
    assert valid.any() and not valid.all(), "the sample should hold both kinds"
    for x, s, ok in zip(designs, static, valid, strict=True):
        calls.clear()
        r = evaluate_design(x, valid_only=True)
        assert r["violations"] == s["violations"] and r["j_c"] == s["j_c"]
        if ok:
            assert calls == ["udds", "hwfet"] and r["mpg_combined"] is not None
        else:  # not evaluated (no MPG), and not an ECMS failure (no error)
            assert calls == [] and r["mpg_udds"] is None and r["error"] is None
            assert not r["feasible"]
    calls.clear()
    evaluate_design(designs[np.flatnonzero(~valid)[0]])  # the default evaluates every design
    assert calls == ["udds", "hwfet"]


def test_design_sweep_valid_only_stores_the_skipped_designs_without_mpg(tmp_path, monkeypatch):
    monkeypatch.setattr(evaluator, "ecms_mpg", lambda *a, **k: (50.0, 2.7, 0.01))
    db = tmp_path / "s.db"
    rc = main(["design", "sweep", "--n", "12", "--seed", "3", "--valid-only", "--workers", "1",
               "--db", str(db)])  # fmt: skip
    assert rc == 0
    rows = load_results(db)
    valid = np.array([evaluate_static(x)["feasible"] for x in latin_hypercube(12, 3)])
    np.testing.assert_array_equal(~np.isnan(rows["mpg_udds"]), valid)
    assert all(e is None for e in rows["error"])


def test_design_fit_valid_only_fits_the_designs_that_meet_table_4_7(tmp_path):
    import json

    from hevgym.design.constraints import meets_table_4_7
    from hevgym.design.sweep import run_sweep

    from .test_surrogate_pool import fake_ecms

    db = tmp_path / "a.db"
    run_sweep(400, 1, db, fake_ecms, workers=1, progress=False)
    rows = load_results(db)
    balanced = ~np.isnan(rows["mpg_udds"])
    valid = meets_table_4_7(rows["violations"])
    assert 10 <= np.count_nonzero(balanced & valid) < np.count_nonzero(balanced)
    out = tmp_path / "fit.json"
    rc = main(["design", "fit", "--db", str(db), "--valid-only", "--orders", "2,0,1,0,1,0,0",
               "--out", str(tmp_path / "s.json"), "--json", str(out)])  # fmt: skip
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["valid_only"] is True
    assert data["n_designs"] == np.count_nonzero(balanced & valid)
    assert data["sources"][0]["n_balanced"] == np.count_nonzero(balanced)
    assert data["models"]["mpg_udds"]["cv5_residual"] < 1e-8  # the fixture is that polynomial


def test_meets_table_4_7_ignores_only_the_trace_check():
    from hevgym.design.constraints import meets_table_4_7

    got = meets_table_4_7(
        [[], ["trace_following"], ["a_base_speed"], ["b_voltage", "trace_following"]]
    )
    np.testing.assert_array_equal(got, [True, True, False, False])
