"""Sweep tables exported to Parquet and read back, alone or pooled with stores and CSVs."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from hevgym.cli import main
from hevgym.design.sweep import (
    export_csv,
    export_parquet,
    load_results,
    load_table,
    read_parquet,
    run_sweep,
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
