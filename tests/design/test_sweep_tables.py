"""Sweep tables: Parquet export, pooling with stores and CSVs, fields added since the first
stores (older stores and tables read them as nulls)."""

from __future__ import annotations

import json
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pytest

from hevgym.cli import main
from hevgym.design.space import NAMES
from hevgym.design.sweep import (
    done_indices,
    export_csv,
    export_parquet,
    import_csv,
    load_results,
    load_table,
    outcome_counts,
    read_csv,
    read_parquet,
    run_sweep,
    stored_settings,
)
from hevgym.errors import ConfigError, OptionalDependencyError

from .test_surrogate_pool import _same, fake_ecms


def test_parquet_reads_back_what_the_store_holds_with_typed_columns(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    db = tmp_path / "s.db"
    run_sweep(30, 4, db, fake_ecms, workers=1, progress=False)
    stored = load_results(db)
    assert np.isnan(stored["mpg_udds"]).any(), "the fixture should include unbalanced designs"
    path = export_parquet(db, tmp_path / "s.parquet")
    _same(read_parquet(path), stored)
    schema = pq.read_schema(path)
    assert schema.field("idx").type == pa.int64()
    assert schema.field("P_Ar").type == pa.float64()
    assert schema.field("violations").type == pa.string()
    # A design ECMS could not balance has a null MPG and its error, as in the store.
    table = pq.read_table(path).to_pydict()
    unbalanced = [k for k, e in enumerate(table["error"]) if e is not None]
    assert unbalanced and all(table["mpg_udds"][k] is None for k in unbalanced)


def test_load_table_pools_parquet_csv_and_store_once_each(tmp_path):
    run_sweep(20, 1, tmp_path / "a.db", fake_ecms, workers=1, progress=False)
    run_sweep(12, 2, tmp_path / "b.db", fake_ecms, workers=1, progress=False)
    pq_a = export_parquet(tmp_path / "a.db", tmp_path / "a.parquet")
    csv_b = export_csv(tmp_path / "b.db", tmp_path / "b.csv.gz")
    table = load_table(pq_a, csv_b, tmp_path / "a.db")
    assert len(table["idx"]) == 32  # the store repeats the Parquet file's designs
    assert np.array_equal(np.bincount(table["source"]), [20, 12])


def test_parquet_missing_a_column_is_refused_by_name(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    bad = tmp_path / "bad.parquet"
    pq.write_table(pa.table({"idx": [0], "P_Ar": [30.0]}), bad)
    with pytest.raises(ConfigError, match=r"bad\.parquet: missing column\(s\) T_Ar"):
        read_parquet(bad)


def test_parquet_without_pyarrow_names_the_extra(tmp_path, monkeypatch):
    run_sweep(3, 0, tmp_path / "s.db", fake_ecms, workers=1, progress=False)
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now fails
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(OptionalDependencyError, match=r"hevgym\[parquet\]"):
        export_parquet(tmp_path / "s.db", tmp_path / "s.parquet")


def test_design_sweep_exports_parquet(tmp_path):
    db, out = tmp_path / "s.db", tmp_path / "s.parquet"
    rc = main(["design", "sweep", "--n", "6", "--seed", "1", "--static", "--workers", "1",
               "--db", str(db), "--parquet", str(out)])  # fmt: skip
    assert rc == 0
    _same(read_parquet(out), load_results(db))


def ecms_with_speed_error(x: np.ndarray) -> dict:
    """:func:`fake_ecms` plus the largest speed error of a balanced design (a function of
    the design, so each design's value is known)."""
    out = fake_ecms(x)
    if out["error"] is None:
        out["max_speed_error_mps"] = float(0.01 * x[0] + 0.001 * x[6])
    return out


def test_the_largest_speed_error_is_stored_and_exported(tmp_path):
    db = tmp_path / "s.db"
    run_sweep(30, 4, db, ecms_with_speed_error, workers=1, progress=False)
    stored = load_results(db)
    err = stored["max_speed_error_mps"]
    balanced = ~np.isnan(stored["mpg_udds"])
    np.testing.assert_array_equal(
        err[balanced], 0.01 * stored["x"][balanced, 0] + 0.001 * stored["x"][balanced, 6]
    )
    assert np.all(np.isnan(err[~balanced]))  # a design ECMS could not balance: null
    for table in (
        read_csv(export_csv(db, tmp_path / "s.csv.gz")),
        read_parquet(export_parquet(db, tmp_path / "s.parquet")),
    ):
        np.testing.assert_array_equal(table["max_speed_error_mps"], err)
    assert import_csv(tmp_path / "s.csv.gz", tmp_path / "again.db", 30, 4) == 30
    np.testing.assert_array_equal(load_results(tmp_path / "again.db")["max_speed_error_mps"], err)


def test_a_store_written_before_the_speed_error_resumes_with_nulls(tmp_path):
    db = tmp_path / "old.db"
    run_sweep(5, 3, tmp_path / "ref.db", ecms_with_speed_error, workers=1, progress=False)
    ref = load_results(tmp_path / "ref.db")
    # The store's layout before the field existed, holding the sweep's first two designs.
    con = sqlite3.connect(db)
    cols = ", ".join(f"{n} REAL" for n in NAMES)
    con.execute("CREATE TABLE sweep (key TEXT PRIMARY KEY, n INTEGER, seed INTEGER)")
    con.execute("INSERT INTO sweep VALUES ('main', 5, 3)")
    con.execute(
        f"CREATE TABLE designs (idx INTEGER PRIMARY KEY, {cols}, feasible INTEGER, "
        "violations TEXT, mpg_udds REAL, mpg_hwfet REAL, mpg_combined REAL, j_c REAL, "
        "wall_s REAL, error TEXT)"
    )
    for k in (0, 1):
        con.execute(
            f"INSERT INTO designs VALUES ({', '.join('?' * 16)})",
            [k, *ref["x"][k], int(ref["feasible"][k]), json.dumps(ref["violations"][k]),
             ref["mpg_udds"][k], ref["mpg_hwfet"][k], ref["mpg_combined"][k], ref["j_c"][k],
             1.0, ref["error"][k]],
        )  # fmt: skip
    con.commit()
    con.close()
    summary = run_sweep(5, 3, db, ecms_with_speed_error, workers=1, progress=False)
    assert summary["n_new"] == 3
    err = load_results(db)["max_speed_error_mps"]
    assert np.all(np.isnan(err[:2]))  # written before the field: null
    np.testing.assert_array_equal(err[2:], ref["max_speed_error_mps"][2:])
    header = export_csv(db, tmp_path / "old.csv").read_text().splitlines()[0]
    assert header.endswith(",error,max_speed_error_mps,speed_error_floor_mps")  # as a new store


def test_a_shipped_table_without_the_speed_error_reads_it_as_null():
    shipped = Path(__file__).parents[2] / "docs/results/design/sweep_udds_hwfet_240.csv"
    table = read_csv(shipped)
    assert len(table["idx"]) == 240 and np.all(np.isnan(table["max_speed_error_mps"]))


def test_a_sweep_resumes_only_with_the_settings_it_started_with(tmp_path):
    db = tmp_path / "s.db"
    settings = {"evaluator": "ecms", "architecture": "eecvt", "valid_only": False}

    def stop_after_two(idx):
        if len(done_indices(db)) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(6, 2, db, fake_ecms, workers=1, progress=False, on_result=stop_after_two,
                  settings=settings)  # fmt: skip
    assert stored_settings(db) == settings
    other = {**settings, "valid_only": True, "architecture": "bp1"}
    with pytest.raises(ConfigError) as info:
        run_sweep(6, 2, db, fake_ecms, workers=1, progress=False, settings=other)
    message = str(info.value)
    assert "architecture='eecvt' in the store, 'bp1' asked for" in message
    assert "valid_only=False in the store, True asked for" in message
    assert "evaluator" not in message  # only what differs is named
    with pytest.raises(ConfigError, match="retry_settled=None in the store, True asked for"):
        run_sweep(6, 2, db, fake_ecms, workers=1, progress=False,
                  settings={**settings, "retry_settled": True})  # fmt: skip
    assert len(done_indices(db)) == 2  # nothing was evaluated under other settings
    summary = run_sweep(6, 2, db, fake_ecms, workers=1, progress=False, settings=settings)
    assert summary["n_new"] == 4 and summary["n_done"] == 6


def test_a_store_without_recorded_settings_adopts_them_with_a_warning(tmp_path):
    db = tmp_path / "s.db"
    run_sweep(4, 0, db, fake_ecms, workers=1, progress=False)  # settings not recorded
    assert stored_settings(db) == {}
    with pytest.warns(UserWarning, match="holds designs but no evaluator settings"):
        run_sweep(4, 0, db, fake_ecms, workers=1, progress=False, settings={"evaluator": "x"})
    assert stored_settings(db) == {"evaluator": "x"}


def test_design_sweep_records_its_settings(tmp_path):
    db = tmp_path / "s.db"
    args = ["design", "sweep", "--n", "3", "--seed", "1", "--static", "--workers", "1",
            "--db", str(db)]  # fmt: skip
    assert main(args) == 0
    assert stored_settings(db) == {"evaluator": "static"}
    rc = main(["design", "sweep", "--n", "3", "--seed", "1", "--workers", "1", "--db", str(db)])
    assert rc == 2  # the store's designs were evaluated without ECMS


def test_a_sweep_needs_at_least_one_worker(tmp_path):
    for bad in (0, -2, 1.5, None, True):
        with pytest.raises(ConfigError, match=f"workers={bad} must be an integer of at least 1"):
            run_sweep(3, 0, tmp_path / "s.db", fake_ecms, workers=bad, progress=False)
    from hevgym.design.fig47 import EvalCache
    from hevgym.design.infill import pool_map

    with pytest.raises(ConfigError, match="workers=0"):
        EvalCache(tmp_path / "c.db", workers=0)
    with pytest.raises(ConfigError, match="workers=0"):
        pool_map(0)


def test_stores_of_different_architectures_are_not_pooled(tmp_path):
    a, b, c = tmp_path / "a.db", tmp_path / "b.db", tmp_path / "c.db"
    run_sweep(5, 0, a, fake_ecms, workers=1, progress=False, settings={"architecture": "eecvt"})
    run_sweep(5, 1, b, fake_ecms, workers=1, progress=False, settings={"architecture": "bp1"})
    run_sweep(5, 2, c, fake_ecms, workers=1, progress=False)  # no settings recorded
    assert len(load_table(a, c)["idx"]) == 10  # a store that says nothing pools with any
    with pytest.raises(
        ConfigError, match=r"different architectures \(.*a\.db: eecvt, .*b\.db: bp1\)"
    ):
        load_table(a, c, b)


def test_outcomes_count_every_design_once(tmp_path):
    db = tmp_path / "s.db"
    run_sweep(40, 3, db, fake_ecms, workers=1, progress=False)
    table = load_results(db)
    counts = outcome_counts(table)
    failed = int(np.sum(np.isnan(table["mpg_udds"])))
    assert failed > 0  # fake_ecms fails small packs with an error of no TuningError kind
    assert counts == {"balanced": 40 - failed, "not_evaluated": 0, "other": failed}
    out = tmp_path / "static.json"
    rc = main(["design", "sweep", "--n", "5", "--seed", "1", "--static", "--workers", "1",
               "--db", str(tmp_path / "static.db"), "--json", str(out)])  # fmt: skip
    assert rc == 0
    assert json.loads(out.read_text())["outcomes"] == {"balanced": 0, "not_evaluated": 5}


def test_a_static_sweep_refuses_the_options_of_ecms(tmp_path, capsys):
    db = tmp_path / "s.db"
    base = ["design", "sweep", "--n", "2", "--static", "--workers", "1", "--db", str(db)]
    assert main([*base, "--valid-only", "--retry-settled"]) != 0
    err = capsys.readouterr().err
    assert "--valid-only, --retry-settled shape(s) the ECMS runs; --static runs none" in err
    assert not db.exists()
    assert main(base) == 0  # alone, --static runs
