"""The Pareto front, the weighted-sum choices and the infill on several pooled sweeps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hevgym.cli import main
from hevgym.design.costs import combined_mpg, component_cost, deviation_penalty
from hevgym.design.evaluator import evaluate_static
from hevgym.design.infill import InfillSettings, run_infill
from hevgym.design.space import to_unit
from hevgym.design.sweep import done_indices, export_csv, load_results, run_sweep
from hevgym.errors import ConfigError


def fake_ecms(x: np.ndarray) -> dict:
    """Table 4.7 and J_c as the evaluator gives them, with MPGs a smooth function of the
    design (small machines and a tall final drive save fuel, as in the sweeps); designs with
    the smallest packs "fail to balance" (no MPG, an error), as ECMS can."""
    out = evaluate_static(x)
    u = to_unit(np.atleast_2d(x))[0]
    if u[6] < -0.9:
        out.update(mpg_udds=None, mpg_hwfet=None, mpg_combined=None, error="did not balance")
        return out
    udds = 55.0 - 3.0 * u[0] - 2.0 * u[2] + 1.5 * u[4] - (u[4] - 0.2) ** 2 + 0.5 * u[6]
    hwfet = 48.0 - 1.0 * u[0] - 1.5 * u[2] - 0.5 * (u[4] - 0.4) ** 2 + 0.3 * u[5]
    out.update(mpg_udds=udds, mpg_hwfet=hwfet, mpg_combined=float(combined_mpg(udds, hwfet)))
    return out


@pytest.fixture()
def sweeps(tmp_path):
    """Two sweeps of different seeds in stores, the second also exported as a table."""
    a, b = tmp_path / "a.db", tmp_path / "b.db"
    run_sweep(60, 1, a, fake_ecms, workers=1, progress=False)
    run_sweep(40, 2, b, fake_ecms, workers=1, progress=False)
    return a, b, export_csv(b, tmp_path / "b.csv.gz")


def _union(*dbs) -> dict[str, np.ndarray]:
    tables = [load_results(db) for db in dbs]
    return {k: np.concatenate([t[k] for t in tables]) for k in ("x", "feasible", "j_c",
            "mpg_udds", "mpg_hwfet", "mpg_combined")}  # fmt: skip


def _front_by_brute_force(u: dict[str, np.ndarray]) -> set[tuple[float, ...]]:
    ok = np.isfinite(u["mpg_combined"]) & u["feasible"]
    f = np.column_stack([-u["mpg_combined"][ok], u["j_c"][ok]])
    x = u["x"][ok]
    front = set()
    for i in range(len(f)):
        dominated = np.all(f <= f[i], axis=1) & np.any(f < f[i], axis=1)
        if not dominated.any():
            front.add(tuple(x[i]))
    return front


def test_pareto_pools_stores_and_tables_each_design_once(sweeps, tmp_path, capsys):
    a, b, csv_b = sweeps
    out = tmp_path / "pareto.json"
    png = tmp_path / "figs" / "pareto_pooled.png"
    rc = main(
        ["design", "pareto", "--db", str(a), "--db", str(b), "--csv", str(csv_b),
         "--alpha", "1,2", "--plots", str(png), "--json", str(out)]
    )  # fmt: skip
    assert rc == 0
    data = json.loads(out.read_text())
    # b's export repeats b's designs: the pool is the union, 100 designs, each once.
    assert data["n_designs"] == 100
    assert [s["n_designs"] for s in data["sources"]] == [60, 40, 0]
    union = _union(a, b)
    ok = np.isfinite(union["mpg_combined"]) & union["feasible"]
    assert data["n_feasible"] == int(ok.sum())
    assert 0 < data["sources"][0]["n_feasible"] and 0 < data["sources"][1]["n_feasible"]
    assert {tuple(r["x"]) for r in data["front"]} == _front_by_brute_force(union)
    for alpha in (1.0, 2.0):
        j = -union["mpg_combined"][ok] + alpha * union["j_c"][ok]
        choice = data["choices"][f"alpha={alpha:g}"]
        assert choice["x"] == union["x"][ok][np.argmin(j)].tolist()
        assert choice["j"] == pytest.approx(j.min())
        assert choice["source"] in (str(a), str(b))
    assert png.is_file() and data["plot"] == str(png)
    assert f"of {data['n_feasible']} feasible" in capsys.readouterr().out
    # The front of one source alone is the front of that source's designs.
    assert main(["design", "pareto", "--db", str(a), "--json", str(out)]) == 0
    alone = json.loads(out.read_text())
    assert {tuple(r["x"]) for r in alone["front"]} == _front_by_brute_force(_union(a))


def test_pareto_names_a_missing_empty_or_unreadable_source(sweeps, tmp_path, capsys):
    a, _, csv_b = sweeps
    empty_db = tmp_path / "empty.db"
    done_indices(empty_db)  # creates the store's tables, no designs
    header_only = tmp_path / "header.csv"
    header_only.write_text(_header(csv_b))
    junk = tmp_path / "junk.db"
    junk.write_text("not a database\n")
    cases = [
        (tmp_path / "nowhere.csv", "nowhere.csv' does not exist"),
        (empty_db, "empty.db' holds no designs"),
        (header_only, "header.csv' holds no designs"),
        (junk, "junk.db' is not an SQLite sweep database"),
    ]
    for path, message in cases:
        flag = "--csv" if path.name.endswith(".csv") else "--db"
        assert main(["design", "pareto", "--db", str(a), flag, str(path)]) == 2
        assert message in capsys.readouterr().err
    assert main(["design", "pareto", "--alpha", "1"]) == 2
    assert "design pareto needs at least one --db or --csv" in capsys.readouterr().err


def _header(csv_gz) -> str:
    import gzip

    with gzip.open(csv_gz, "rt") as fh:
        return fh.readline()


def _infill_fake(x: np.ndarray) -> dict:
    """Every design feasible and balanced, so the infill's J is defined everywhere."""
    out = fake_ecms(np.asarray(x, dtype=float))
    if out["mpg_udds"] is None:
        u = to_unit(np.atleast_2d(x))[0]
        udds, hwfet = 54.0 + u[4], 47.0 + u[4]
        out.update(mpg_udds=udds, mpg_hwfet=hwfet, mpg_combined=float(combined_mpg(udds, hwfet)))
    out.update(feasible=True, violations=[], error=None)
    out["j_c"] = float(component_cost(np.asarray(x, dtype=float))[0])
    return out


def test_infill_pools_read_only_tables_with_its_database(sweeps, tmp_path):
    a, b, csv_b = sweeps
    csv_a = export_csv(a, tmp_path / "a.csv")
    settings = InfillSettings(alpha=1.0, max_iter=1, n_nearby=2)
    res = run_infill(a, _infill_fake, settings, sources=[csv_b, csv_a])
    union = _union(a, b)
    balanced = np.isfinite(union["mpg_udds"])
    assert res["samples"] == {
        "sources": [str(a), str(csv_b), str(csv_a)],
        "n_designs": 100,
        "n_balanced": int(balanced.sum()),
    }
    assert res["history"][0]["n_samples"] == int(balanced.sum())
    # The centre starts at the pool's best feasible design by true J (Eq. 4.35).
    ok = balanced & union["feasible"]
    j = -union["mpg_combined"][ok] + union["j_c"][ok]
    j += deviation_penalty(union["mpg_udds"][ok], union["mpg_hwfet"][ok])
    assert res["history"][0]["centre"] == pytest.approx(union["x"][ok][np.argmin(j)].tolist())
    # The tables were only read; the plans and results went to the database.
    assert len(load_results(a)["idx"]) == 60
    assert len(json.loads(_rows(a, "infill_plan")[0][0])) == 3


def _rows(db, table: str) -> list[tuple]:
    import sqlite3

    con = sqlite3.connect(str(db))
    try:
        return con.execute(f"SELECT plan FROM {table}").fetchall()
    finally:
        con.close()


def test_infill_refuses_to_resume_from_other_samples(sweeps):
    a, _, csv_b = sweeps
    settings = InfillSettings(alpha=2.0, max_iter=1, n_nearby=1)
    first = run_infill(a, _infill_fake, settings)
    with pytest.raises(ConfigError, match=r"alpha=2 infill started from \d+ samples of .*a\.db"):
        run_infill(a, _infill_fake, settings, sources=[csv_b])
    # The same samples resume the stored loop; another alpha is a loop of its own.
    assert run_infill(a, _infill_fake, settings)["history"] == first["history"]
    other = run_infill(a, _infill_fake, InfillSettings(alpha=1.0, max_iter=1), sources=[csv_b])
    assert other["samples"]["n_designs"] == 100


def test_infill_names_bad_sources(sweeps, tmp_path):
    a, _, csv_b = sweeps
    settings = InfillSettings(max_iter=1)
    with pytest.raises(ConfigError, match=r"nowhere\.csv\.gz' does not exist"):
        run_infill(a, _infill_fake, settings, sources=[tmp_path / "nowhere.csv.gz"])
    with pytest.raises(ConfigError, match="writes its plans to an SQLite database"):
        run_infill(csv_b, _infill_fake, settings)
    empty = tmp_path / "empty.db"
    done_indices(empty)
    with pytest.raises(ConfigError, match=r"empty\.db' holds no designs"):
        run_infill(empty, _infill_fake, settings, sources=[csv_b])


def test_design_infill_command_takes_tables(sweeps, tmp_path, monkeypatch):
    import hevgym.design.evaluator as ev

    a, _, csv_b = sweeps
    monkeypatch.setattr(ev, "evaluate_design", lambda x, architecture="eecvt": _infill_fake(x))
    out = tmp_path / "infill.json"
    rc = main(
        ["design", "infill", "--db", str(a), "--csv", str(csv_b), "--alpha", "1",
         "--max-iter", "1", "--nearby", "1", "--workers", "1", "--json", str(out)]
    )  # fmt: skip
    assert rc == 0
    res = json.loads(out.read_text())["results"][0]
    assert res["samples"]["sources"] == [str(a), str(csv_b)]
    assert res["samples"]["n_designs"] == 100


def test_infill_reports_its_best_designs(sweeps):
    a, _, _ = sweeps
    res = run_infill(a, _infill_fake, InfillSettings(alpha=1.0, max_iter=4, n_nearby=3))
    assert res["stop_reason"] == "optimum_confirmed"
    # A confirmed optimum becomes the last centre, as every improving step does.
    assert res["best_confirmed"]["x"] == res["x"]
    assert res["best_confirmed"]["j_true"] == res["history"][-1]["j_true"]
    best = res["best_evaluated"]
    assert best["j_true"] <= min(row["j_true"] for row in res["history"])
    assert best["j_true"] <= res["history"][0]["j_centre"]
    # Here a design beside an optimum beats every optimum and the sweeps' best.
    assert best["iteration"] >= 0 and best["k"] > 0
    assert best["j_true"] < min(row["j_true"] for row in res["history"])
    r = _infill_fake(np.array(best["x"]))
    j = -r["mpg_combined"] + r["j_c"] + float(deviation_penalty(r["mpg_udds"], r["mpg_hwfet"]))
    assert best["j_true"] == pytest.approx(j)


def test_an_optimum_on_an_active_constraint_is_moved_just_inside_it():
    from hevgym.design.infill import _within_constraints

    anchor = np.array([30.0, 200.0, 40.0, 300.0, 2.5, 200.0, 8.0])
    # B's voltage limit (c_1: 0.45 T_Br <= V_b) broken by 10 nV, as SLSQP may leave it.
    x = np.array([25.0, 180.0, 30.0, 380.0, 2.2, 0.45 * 380.0 - 1e-8, 6.0])
    assert evaluate_static(x)["violations"] == ["b_voltage"]
    moved = _within_constraints(x, anchor)
    assert evaluate_static(moved)["feasible"]
    np.testing.assert_allclose(moved, x, rtol=1e-9)
    # A feasible design stays; with an infeasible anchor there is nothing to move toward.
    assert _within_constraints(anchor, x) is anchor
    short = x.copy()
    short[5] = 100.0  # V_b far below 0.45 T_Br
    assert not evaluate_static(short)["feasible"]
    assert _within_constraints(x, short) is x


def test_design_infill_refuses_a_store_of_another_architecture(tmp_path):
    db = tmp_path / "bp1.db"
    run_sweep(20, 1, db, fake_ecms, workers=1, progress=False,
              settings={"evaluator": "ecms", "architecture": "bp1"})  # fmt: skip
    rc = main(["design", "infill", "--db", str(db), "--alpha", "1", "--workers", "1"])
    assert rc == 2  # ConfigError: the store's designs are bp1's, the infill would be the EECVT's
