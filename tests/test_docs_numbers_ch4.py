"""Chapter 4's documented numbers that come from stored tables and closed forms.

docs/reproduction/ch4.md quotes these beside the dissertation's; each is cheap to compute
(no ECMS run), so a change of the code or of the shipped tables that moves one fails here
instead of leaving the page stale. Precision: the page's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hevgym.design import surrogate as sg
from hevgym.design.constraints import constraint_values
from hevgym.design.pareto import pareto_study
from hevgym.design.space import TABLE_4_9_ORIGINAL, TABLE_4_9_ROUNDED, vehicle_for_design
from hevgym.design.sweep import balanced, load_table

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "design"
SWEEP_240 = RESULTS / "sweep_udds_hwfet_240.csv"
POOLED = [
    SWEEP_240,
    RESULTS / "sweep_udds_hwfet_480.csv",
    RESULTS / "sweep_udds_hwfet_1920_seed1.csv.gz",
    RESULTS / "sweep_udds_hwfet_1920_seed2.csv.gz",
]


def _base_speed_rpm(x) -> float:
    return 30.0 / math.pi * x[0] * 1e3 / x[1]


def test_table_4_9_base_speeds_acceleration_and_b_voltage():
    # "Constraints: how Table 4.7 is read": 1,562 and 1,712 rpm (original), 1,592 and
    # 1,685 rpm (rounded); 2.33 and 2.41 m/s^2 (rounded designs, consistent reading);
    # design 2 exceeds c_1 for B by 1 V rounded, 2.8 V original.
    assert round(_base_speed_rpm(TABLE_4_9_ORIGINAL["alpha=1"])) == 1562
    assert round(_base_speed_rpm(TABLE_4_9_ORIGINAL["alpha=2"])) == 1712
    assert round(_base_speed_rpm(TABLE_4_9_ROUNDED["alpha=1"])) == 1592
    assert round(_base_speed_rpm(TABLE_4_9_ROUNDED["alpha=2"])) == 1685
    accel = []
    for key in ("alpha=1", "alpha=2"):
        x = TABLE_4_9_ROUNDED[key]
        g = constraint_values(x, vehicle_for_design(x).mass_kg)
        accel.append(2.0 - float(g["acceleration"][0]))
    assert accel == pytest.approx([2.33, 2.41], abs=0.005)
    for table, excess in ((TABLE_4_9_ROUNDED, 1.0), (TABLE_4_9_ORIGINAL, 2.8)):
        x = table["alpha=2"]
        g = constraint_values(x, vehicle_for_design(x).mass_kg)
        assert float(g["b_voltage"][0]) == pytest.approx(excess, abs=0.05)


def test_the_240_design_front_and_choice():
    # Results table: 8 Pareto-efficient designs (J_c 10.3-21.2, J_f -55.5 to -58.9) of 75
    # feasible; one choice for alpha = 1 and 2: 58.74 / 51.46, combined 55.46, J_c 10.35.
    out = pareto_study(load_table(SWEEP_240), [1.0, 2.0])
    front = out["front"]
    assert len(front) == 8 and out["n_feasible"] == 75 and out["n_balanced"] == 219
    assert round(front[0]["j_c"], 1) == 10.3 and round(front[-1]["j_c"], 1) == 21.2
    assert round(front[0]["j_f"], 1) == -55.5 and round(front[-1]["j_f"], 1) == -58.9
    for key, j in (("alpha=1", -45.12), ("alpha=2", -34.77)):
        c = out["choices"][key]
        assert c["idx"] == 141
        assert [round(c["mpg_udds"], 2), round(c["mpg_hwfet"], 2)] == [58.74, 51.46]
        assert round(-c["j_f"], 2) == 55.46 and round(c["j_c"], 2) == 10.35
        assert round(c["j"], 2) == j


def test_the_pooled_front_and_choices():
    # Results table, pooled: 4,560 designs, 4,246 balanced, 1,524 feasible; 9 on the front
    # (J_c 9.69-16.68, J_f -55.60 to -59.54), 8 from the two 1,920-design sweeps and 1 from
    # the 480-design one; alpha = 1: 63.26 / 53.36, 58.81, J_c 12.81, J -46.00; alpha = 2:
    # 60.27 / 49.89, 55.60, J_c 9.69, J -36.21.
    names = [str(p) for p in POOLED]
    out = pareto_study(load_table(*POOLED), [1.0, 2.0], names)
    assert (out["n_designs"], out["n_balanced"], out["n_feasible"]) == (4560, 4246, 1524)
    front = out["front"]
    assert len(front) == 9
    assert [round(front[0]["j_c"], 2), round(front[-1]["j_c"], 2)] == [9.69, 16.68]
    assert [round(front[0]["j_f"], 2), round(front[-1]["j_f"], 2)] == [-55.60, -59.54]
    origin = [Path(f["source"]).name for f in front]
    assert sum("1920" in o for o in origin) == 8
    assert origin.count("sweep_udds_hwfet_480.csv") == 1
    expected = {
        "alpha=1": (63.26, 53.36, 58.81, 12.81, -46.00),
        "alpha=2": (60.27, 49.89, 55.60, 9.69, -36.21),
    }
    for key, (u, h, cb, jc, j) in expected.items():
        c = out["choices"][key]
        got = (c["mpg_udds"], c["mpg_hwfet"], -c["j_f"], c["j_c"], c["j"])
        assert [round(v, 2) for v in got] == [u, h, cb, jc, j]


def test_the_240_design_surrogate_residuals_at_its_orders():
    # Results table and "Surrogate residual": with the orders the search finds on the
    # 240-design sweep (48, 64, 36 terms), Eq. 4.34 on the 80/20 split and over five folds
    # is 2.66 / 3.62 % (UDDS), 1.25 / 1.93 % (HWFET), 2.61 / 4.38 % (combined).
    rows = load_table(SWEEP_240)
    ok = balanced(rows)
    x = rows["x"][ok]
    expected = {
        "mpg_udds": ((1, 1, 1, 1, 2, 0, 0), 48, 2.66, 3.62),
        "mpg_hwfet": ((1, 1, 3, 1, 1, 0, 0), 64, 1.25, 1.93),
        "mpg_combined": ((0, 1, 0, 1, 2, 2, 0), 36, 2.61, 4.38),
    }
    for key, (orders, terms, split_pct, cv_pct) in expected.items():
        model, res, cv = sg.fit_and_validate(x, np.asarray(rows[key][ok], float), 0, orders)
        assert model.n_terms == terms
        assert [round(100 * res, 2), round(100 * cv, 2)] == [split_pct, cv_pct]


@pytest.mark.parametrize(
    ("architecture", "expected"),
    [("eecvt", (64.26, 52.11, 2.773, 2.779)), ("bp1", (59.79, 50.51, 2.628, 2.417))],
)
def test_ecms_on_the_preset_design(architecture, expected):
    # docs/reproduction/ch4-benchmarks.md, "ECMS (41 action levels, tuned to |dSOC| <=
    # 1e-3), midsize-ch4 preset design": UDDS / HWFET mpg over the cycle and the factors.
    from baselines.ecms import tune_equivalence
    from hevgym import cycles, metrics
    from hevgym.params import preset
    from hevgym.powertrain.architectures import make_powertrain

    pt = make_powertrain(preset("midsize-ch4"), architecture)
    got = []
    factors = []
    for name in ("udds", "hwfet"):
        cycle = cycles.load(name)
        tuned = tune_equivalence(pt, cycle)
        distance = float(np.trapezoid(cycle.speed_mps, cycle.time_s))
        got.append(round(float(metrics.mpg(distance, float(tuned.run.fuel_g[:, 0].sum()))), 2))
        factors.append(round(tuned.equivalence, 3))
        assert abs(tuned.soc_deviation) <= 1e-3
    assert got + factors == list(expected)
