"""Sweep tables pooled from several stores and CSVs; the surrogate's learning curve."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hevgym.cli import main
from hevgym.design import surrogate as sg
from hevgym.design.evaluator import evaluate_static
from hevgym.design.space import latin_hypercube, to_unit
from hevgym.design.sweep import (
    export_csv,
    import_csv,
    load_results,
    load_table,
    read_csv,
    run_sweep,
)
from hevgym.errors import ConfigError


def _poly(u: np.ndarray) -> np.ndarray:
    return 50.0 + 3.0 * u[0] - 2.0 * u[0] ** 2 * u[4] + 0.5 * u[2]


def fake_ecms(x: np.ndarray) -> dict:
    """Static result plus MPG values that are an exact polynomial of the design.

    Designs with a small pack "fail to balance" (no MPG, an error), as ECMS can.
    """
    out = evaluate_static(x)
    u = to_unit(np.atleast_2d(x))[0]
    if u[6] < -0.9:
        out.update(mpg_udds=None, mpg_hwfet=None, mpg_combined=None, error="did not balance")
        return out
    udds, hwfet = _poly(u), 40.0 + u[1] - u[3] ** 2
    out.update(mpg_udds=udds, mpg_hwfet=hwfet, mpg_combined=0.55 * udds + 0.45 * hwfet)
    return out


def _same(a: dict, b: dict) -> None:
    assert np.array_equal(a["idx"], b["idx"])
    assert np.array_equal(a["x"], b["x"])
    assert np.array_equal(a["feasible"], b["feasible"])
    for key in ("mpg_udds", "mpg_hwfet", "mpg_combined", "j_c"):
        assert np.array_equal(a[key], b[key], equal_nan=True)
    assert list(a["violations"]) == list(b["violations"])
    assert list(a["error"]) == list(b["error"])


@pytest.mark.parametrize("name", ["sweep.csv", "sweep.csv.gz"])
def test_csv_reads_back_what_the_store_holds(tmp_path, name):
    db = tmp_path / "s.db"
    run_sweep(30, 4, db, fake_ecms, workers=1, progress=False)
    stored = load_results(db)
    assert np.isnan(stored["mpg_udds"]).any(), "the fixture should include unbalanced designs"
    assert stored["violations"].shape == (30,)
    path = export_csv(db, tmp_path / name)
    if name.endswith(".gz"):
        assert path.read_bytes()[:2] == b"\x1f\x8b"
    _same(read_csv(path), stored)
    # The compressed table resumes a sweep as the plain one does.
    assert import_csv(path, tmp_path / "again.db", 30, 4) == 30
    _same(load_results(tmp_path / "again.db"), stored)


def test_load_table_pools_sweeps_and_counts_each_design_once(tmp_path):
    run_sweep(12, 1, tmp_path / "a.db", fake_ecms, workers=1, progress=False)
    run_sweep(8, 2, tmp_path / "b.db", fake_ecms, workers=1, progress=False)
    csv_b = export_csv(tmp_path / "b.db", tmp_path / "b.csv.gz")
    table = load_table(tmp_path / "a.db", csv_b)
    assert len(table["idx"]) == 20
    assert np.bincount(table["source"]).tolist() == [12, 8]
    assert np.array_equal(table["x"][:12], latin_hypercube(12, 1))
    assert np.array_equal(table["x"][12:], latin_hypercube(8, 2))
    # A store given with its own export: every design once, from the first source.
    again = load_table(tmp_path / "b.db", csv_b, tmp_path / "a.db")
    assert len(again["idx"]) == 20
    assert np.bincount(again["source"]).tolist() == [8, 0, 12]


def test_load_table_refuses_missing_sources_and_columns(tmp_path):
    with pytest.raises(ConfigError, match="at least one"):
        load_table()
    with pytest.raises(ConfigError, match=r"nowhere\.db"):
        load_table(tmp_path / "nowhere.db")
    bad = tmp_path / "bad.csv"
    bad.write_text("idx,P_Ar\n0,30\n")
    with pytest.raises(ConfigError, match=r"missing column.*T_Ar"):
        load_table(bad)


def test_learning_curve_is_capped_by_the_samples_then_exact():
    # y needs orders (2, 0, 1, 0, 1, 0, 0): 12 terms. With 16 samples the search caps the
    # terms at half of the 13 training samples (6), so it cannot reach them; with 200 it does.
    x = latin_hypercube(200, 7)
    y = np.array([_poly(u) for u in to_unit(x)])
    rows = sg.learning_curve(x, y, [200, 16], seed=0, repeats=2)
    assert [(r["n"], r["repeat"]) for r in rows] == [(16, 0), (200, 0), (16, 1), (200, 1)]
    for r in rows:
        if r["n"] == 16:
            assert r["n_terms"] <= 6
            assert r["validation_residual"] > 1e-3 and r["cv_residual"] > 1e-3
        else:
            assert r["validation_residual"] < 1e-8 and r["cv_residual"] < 1e-8
            assert r["orders"][0] >= 2 and r["orders"][2] >= 1 and r["orders"][4] >= 1
    # Fixed orders skip the search; the subsets of one repeat are nested.
    fixed = sg.learning_curve(x, y, [40, 200], orders=(2, 0, 1, 0, 1, 0, 0))
    assert all(r["orders"] == [2, 0, 1, 0, 1, 0, 0] for r in fixed)
    assert all(r["cv_residual"] < 1e-8 for r in fixed)


def test_curve_summary_takes_median_and_range_per_size():
    rows = [
        {"n": 50, "validation_residual": v, "cv_residual": 2 * v} for v in (0.03, 0.01, 0.02)
    ] + [{"n": 20, "validation_residual": 0.05, "cv_residual": 0.07}]
    summary = sg.summarise_curve(rows)
    assert [r["n"] for r in summary] == [20, 50]
    assert summary[1]["repeats"] == 3
    assert summary[1]["validation_residual"] == pytest.approx(
        {"median": 0.02, "min": 0.01, "max": 0.03}
    )
    assert summary[1]["cv_residual"] == pytest.approx({"median": 0.04, "min": 0.02, "max": 0.06})
    assert summary[0]["cv_residual"]["median"] == 0.07


def test_learning_curve_refuses_sizes_outside_the_pool():
    x = latin_hypercube(30, 0)
    y = np.ones(30)
    with pytest.raises(ConfigError, match=r"sizes \[31\].*\[10, 30\]"):
        sg.learning_curve(x, y, [20, 31])
    with pytest.raises(ConfigError, match="repeats"):
        sg.learning_curve(x, y, [20], repeats=0)


def test_design_fit_pools_stores_and_csvs_and_reports_the_curve(tmp_path, capsys):
    run_sweep(150, 1, tmp_path / "a.db", fake_ecms, workers=1, progress=False)
    run_sweep(100, 2, tmp_path / "b.db", fake_ecms, workers=1, progress=False)
    csv_b = export_csv(tmp_path / "b.db", tmp_path / "b.csv")
    out = tmp_path / "fit.json"
    rc = main(
        ["design", "fit", "--db", str(tmp_path / "a.db"), "--csv", str(csv_b),
         "--out", str(tmp_path / "s.json"), "--learning-curve", "60,120",
         "--json", str(out)]
    )  # fmt: skip
    assert rc == 0
    data = json.loads(out.read_text())
    balanced = [s["n_balanced"] for s in data["sources"]]
    assert [s["n_designs"] for s in data["sources"]] == [150, 100]
    assert 0 < balanced[0] < 150 and 0 < balanced[1] < 100
    assert data["n_designs"] == sum(balanced)
    assert data["models"]["mpg_udds"]["cv5_residual"] < 1e-8
    curve = data["learning_curve"]["mpg_udds"]
    assert [r["n"] for r in curve] == [60, 120]
    assert curve[-1]["cv_residual"] < 1e-8
    summary = data["learning_curve_summary"]["mpg_hwfet"]
    assert [r["n"] for r in summary] == [60, 120] and summary[0]["repeats"] == 1
    assert "n=  120" in capsys.readouterr().out
    assert main(["design", "fit", "--out", str(tmp_path / "s.json")]) == 2
    assert "at least one --db or --csv" in capsys.readouterr().err
