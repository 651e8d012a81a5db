"""The compare harness and its CLI on a short cycle (every reference policy runs)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import baselines  # noqa: F401  (the package, imported before the harness needs it)
from hevgym import cycles, evaluation, metrics
from hevgym.cli import main
from hevgym.cycles import DriveCycle


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory):
    c = cycles.load("udds")
    sl = slice(0, 121)
    part = DriveCycle("udds120", c.time_s[sl], c.speed_mps[sl])
    return part.to_csv(tmp_path_factory.mktemp("cyc") / "udds120.csv")


def test_compare_rows_and_pct_of_dp(short_csv, tmp_path):
    part = DriveCycle.from_csv(short_csv)
    eps = evaluation.compare(
        "EECVT-UDDS-v0",
        ["rule", "ecms", "aecms", "dp"],
        [part],
        options={"dp": {"n_soc": 101, "soc_range": (0.5, 0.6)}, "aecms": {"equivalence": 3.0}},
        progress=False,
    )
    rows = [e.row for e in eps]
    assert [r["policy"] for r in rows] == ["rule", "ecms", "aecms", "dp"]
    dp = rows[-1]
    assert dp["pct_of_dp"] == pytest.approx(100.0)
    assert dp["dp_soc_points"] == 101 and dp["dp_control_levels"] == 41
    for r in rows:
        assert r["distance_m"] == pytest.approx(part.distance_m, rel=1e-9)
        assert r["pct_of_dp"] == pytest.approx(
            100 * r["mpg_soc_corrected"] / dp["mpg_soc_corrected"]
        )
        assert r["wall_s"] > 0 and r["soc_initial"] == pytest.approx(0.55)
        # The seed's pairing: Eq. 3.30 for a deficit, Eq. 3.31 for a surplus.
        surplus = r["soc_final"] > r["soc_initial"]
        assert r["soc_correction"] == ("eq331" if surplus else "eq330")
        assert r["mpg_soc_corrected"] == r[f"mpg_{r['soc_correction']}"]
        assert metrics.mpg(r["distance_m"], r["fuel_soc_corrected_g"]) == pytest.approx(
            r["mpg_soc_corrected"], rel=1e-12
        )
    ep = eps[1]
    assert ep.traces["soc"].shape == (part.n_steps + 1,)
    assert ep.traces["fuel_g"].sum() == pytest.approx(rows[1]["fuel_g"], rel=1e-9)
    table = evaluation.markdown_table(rows)
    assert table.count("\n") == len(rows) + 1 and "dp (101x41)" in table
    csv_path = evaluation.write_csv(rows, tmp_path / "r.csv")
    assert csv_path.read_text().splitlines()[0].startswith("policy,cycle,vehicle")
    figs = evaluation.plot_comparison(eps, tmp_path / "plots")
    assert len(figs) == 3 and all(p.stat().st_size > 1000 for p in figs)


def test_cli_compare_writes_json(short_csv, tmp_path, capsys):
    out = tmp_path / "cmp.json"
    rc = main(
        [
            "compare",
            "--policies",
            "ecms,dp",
            "--cycle-file",
            str(short_csv),
            "--dp-soc-points",
            "51",
            "--dp-same-soc",
            "--json",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    data = json.loads(out.read_text())
    rows = data["results"]
    assert {r["policy"] for r in rows} == {"ecms", "dp"}
    for key in ("mpg_soc_corrected", "fuel_g", "distance_m", "soc_initial", "soc_final"):
        assert all(np.isfinite(r[key]) for r in rows), key
    assert "| udds120 | ecms |" in capsys.readouterr().out
    ecms = next(r for r in rows if r["policy"] == "ecms")
    # DP re-solved to ECMS's own final SOC (on this coarse 51-point grid only roughly: the
    # fine-grid claim is test_dp_not_beaten_by_ecms_at_the_same_final_soc).
    assert ecms["dp_same_soc_soc_final"] >= ecms["soc_final"] - 2 * 0.2 / 50
    assert 90.0 < ecms["pct_of_dp_same_soc"] < 110.0
    assert "dp_same_soc_fuel_g" not in next(r for r in rows if r["policy"] == "dp")


@pytest.mark.parametrize(("flag", "least"), [("--dp-soc-points", 3), ("--dp-control-levels", 2)])
def test_cli_compare_refuses_zero_dp_grid_sizes(short_csv, flag, least, capsys):
    """0 used to be read as "not given" and the default grid ran instead."""
    argv = ["compare", "--policies", "dp", "--cycle-file", str(short_csv), flag, "0"]
    assert main([*argv, "--no-progress"]) == 2
    assert f"{flag}=0 must be an integer >= {least}" in capsys.readouterr().err
