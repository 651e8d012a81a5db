"""The Pareto front and the weighted-sum choices on several pooled sweeps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hevgym.cli import main
from hevgym.design.costs import combined_mpg
from hevgym.design.evaluator import evaluate_static
from hevgym.design.space import to_unit
from hevgym.design.sweep import done_indices, export_csv, load_results, run_sweep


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
