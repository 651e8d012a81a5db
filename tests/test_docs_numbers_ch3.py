"""The headline numbers of docs/reproduction/ch3.md, foundation.md and policies.md.

Each number here is printed in those documents (Table 3.7 beside the dissertation's, the
speed errors of Section 3.4.2, eta_d and eta_r, Table 3.5's failure modes, the engine and
machine calibration, the rule-based and ECMS rows of the sedan's policy table). A change
of the code that moves one fails here, so the document is re-measured with the change
instead of going stale. Tolerances are half a unit of the last digit the document prints.
"""

from __future__ import annotations

import math

import pytest

import hevgym
from hevgym import cycles, evaluation, metrics, sim
from hevgym.params import preset
from hevgym.physics import engine, machine


@pytest.fixture(scope="module")
def forward():
    """The forward-facing (default) runs of Table 3.7, summary per cycle."""
    return {c: hevgym.simulate("sedan-ch3", c).summary() for c in ("udds", "hwfet", "us06")}


@pytest.fixture(scope="module")
def backward():
    return {
        c: hevgym.simulate("sedan-ch3", c, mode="backward").summary()
        for c in ("udds", "hwfet", "us06")
    }


# ch3.md, "Table 3.7 and Section 3.4.2 side by side": Eq. 3.30, Eq. 3.31, raw MPG, final SOC.
FORWARD_TABLE = {
    "udds": (42.32, 43.39, 50.77, 0.510),
    "hwfet": (47.81, 47.69, 46.76, 0.557),
    "us06": (30.66, 32.98, 36.76, None),
}
FORWARD_SPEED_ERROR = {"udds": 0.0976, "hwfet": 0.0972, "us06": 0.876}
BACKWARD_TABLE = {"udds": (42.12, 43.68), "hwfet": (47.76, 47.65)}


@pytest.mark.parametrize("cycle", sorted(FORWARD_TABLE))
def test_table_3_7_forward(forward, cycle):
    s = forward[cycle]
    eq330, eq331, raw, soc_final = FORWARD_TABLE[cycle]
    assert s["mpg_soc_corrected_eq330"] == pytest.approx(eq330, abs=0.005)
    assert s["mpg_soc_corrected_eq331"] == pytest.approx(eq331, abs=0.005)
    assert s["mpg"] == pytest.approx(raw, abs=0.005)
    if soc_final is not None:
        assert s["soc_final"] == pytest.approx(soc_final, abs=5e-4)
    digits = 1e-4 if cycle != "us06" else 1e-3
    assert s["max_speed_error_mps"] == pytest.approx(FORWARD_SPEED_ERROR[cycle], abs=digits / 2)


@pytest.mark.parametrize("cycle", sorted(BACKWARD_TABLE))
def test_table_3_7_backward(backward, cycle):
    s = backward[cycle]
    eq330, eq331 = BACKWARD_TABLE[cycle]
    assert s["mpg_soc_corrected_eq330"] == pytest.approx(eq330, abs=0.005)
    assert s["mpg_soc_corrected_eq331"] == pytest.approx(eq331, abs=0.005)


def test_backward_us06_speed_error(backward):
    assert backward["us06"]["max_speed_error_mps"] == pytest.approx(0.769, abs=5e-4)


@pytest.mark.parametrize(("cycle", "mpg"), [("udds", 41.60), ("hwfet", 47.61)])
def test_table_3_7_conventional_forward(cycle, mpg):
    out = sim.conventional_mpg("sedan-ch3", cycle, repeats=6)
    assert out["mpg_conventional"] == pytest.approx(mpg, abs=0.005)


def test_eta_d_and_eta_r():
    """ch3.md: eta_d = 2074 g per unit SOC; eta_r = 43.8 / 50.3 / 22.5 km per unit SOC."""
    v = preset("sedan-ch3")
    assert metrics.parked_charging_fuel_per_soc_g(v) == pytest.approx(2074, abs=0.5)
    for name, km in (("udds", 43.8), ("hwfet", 50.3), ("us06", 22.5)):
        eta_r = metrics.ev_distance_per_soc_m(v, cycles.load(name))
        assert eta_r / 1e3 == pytest.approx(km, abs=0.05), name


def test_rigidly_coupled_engine_cannot_launch():
    """ch3.md, Table 3.5: battery and A failed, catch-up: 0 km, 25.35 m/s; reset: 11.89 km,
    326.5 g, 1.70 m/s."""
    stay = hevgym.simulate("sedan-ch3", "udds", mode="backward", failures="battery,a").summary()
    assert stay["distance_m"] == 0.0 and stay["fuel_g"] == 0.0
    assert stay["max_speed_error_mps"] == pytest.approx(25.35, abs=0.005)
    reset = hevgym.simulate(
        "sedan-ch3", "udds", mode="backward", failures="battery,a", shortfall="reset"
    ).summary()
    assert reset["distance_m"] / 1e3 == pytest.approx(11.89, abs=0.005)
    assert reset["fuel_g"] == pytest.approx(326.5, abs=0.05)
    assert reset["max_speed_error_mps"] == pytest.approx(1.70, abs=0.005)


@pytest.mark.parametrize(
    ("name", "bsfc", "rpm"), [("sedan-ch3", 232.4, 1857), ("van-ch5", 223.3, 2453)]
)
def test_engine_best_point(name, bsfc, rpm):
    """foundation.md, Section 2: best BSFC and its speed."""
    line = engine.optimal_line(preset(name).engine)
    assert line.best_bsfc_g_per_kwh == pytest.approx(bsfc, abs=0.05)
    assert line.best_speed_rad_s * 30.0 / math.pi == pytest.approx(rpm, abs=0.5)


@pytest.mark.parametrize(
    ("name", "key", "eff"),
    [("sedan-ch3", "b", 69.2), ("sedan-ch3", "a", 81.2), ("midsize-ch4", "b", 94.8)],
)
def test_machine_rated_point_efficiency(name, key, eff):
    """foundation.md, Section 3: efficiency at the rated point (`hevgym demo`)."""
    m = getattr(preset(name), f"machine_{key}")
    eta = float(machine.efficiency(m, m.rated_torque_nm, m.base_speed_rad_s))
    assert 100.0 * eta == pytest.approx(eff, abs=0.05)


# policies.md, sedan-ch3 table: MPG (SOC-corrected), fuel [g], ECMS factor (listed below it).
POLICY_ROWS = {
    ("udds", "rule"): (42.12, 383.3, None),
    ("udds", "ecms"): (50.38, 416.9, 3.019),
    ("udds", "aecms"): (49.96, 437.4, 3.031),
    ("hwfet", "rule"): (47.65, 618.5, None),
    ("hwfet", "ecms"): (54.22, 531.8, 3.235),
    ("hwfet", "aecms"): (53.71, 515.0, 3.031),
}


@pytest.fixture(scope="module")
def policy_rows():
    episodes = evaluation.compare(
        "EECVT-UDDS-v0", "rule,ecms,aecms", ("udds", "hwfet"), vehicle="sedan-ch3",
        progress=False,
    )  # fmt: skip
    return {(e.row["cycle"], e.row["policy"]): e.row for e in episodes}


@pytest.mark.parametrize("key", sorted(POLICY_ROWS))
def test_policy_table_sedan(policy_rows, key):
    row = policy_rows[key]
    mpg, fuel, factor = POLICY_ROWS[key]
    assert row["mpg_soc_corrected"] == pytest.approx(mpg, abs=0.005)
    assert row["fuel_g"] == pytest.approx(fuel, abs=0.05)
    if factor is not None:
        assert row["ecms_equivalence"] == pytest.approx(factor, abs=5e-4)
