"""The Fig. 4.7 study's pieces: screening, the evaluation cache, the compass refinement."""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.design import fig47
from hevgym.design.costs import component_cost
from hevgym.design.evaluator import evaluate_static
from hevgym.design.fig47 import (
    SEED_OPTIMA,
    EvalCache,
    ScreenedEvaluator,
    pull_inside,
    refine,
    starts_for,
    true_j,
)
from hevgym.design.fig47_report import figure, front_summary, front_table, markdown_table
from hevgym.design.space import from_unit, to_unit
from hevgym.errors import ConfigError

# A statically feasible design (Table 4.7, consistent reading) and one that is not: a
# base speed of (30/pi) 60e3/150 = 3820 rpm > 2000 rpm violates c_2.
FEASIBLE = np.array([40.0, 250.0, 60.0, 275.0, 3.5, 250.0, 10.0])
SLOW_A = np.array([60.0, 150.0, 60.0, 275.0, 3.5, 250.0, 10.0])

U_STAR = np.array([0.2, -0.2, 0.0, 0.0, 0.4, 0.0, 0.0])


def fake_result(x: np.ndarray) -> dict:
    """A made-up smooth 'ECMS' answer with its maximum at U_STAR (unit coordinates)."""
    mpg = 60.0 - 10.0 * float(np.sum((to_unit(x) - U_STAR) ** 2))
    return {
        "feasible": True,
        "violations": [],
        "mpg_udds": mpg + 5.0,
        "mpg_hwfet": mpg - 5.0 * 0.55 / 0.45,
        "mpg_combined": mpg,
        "j_c": float(component_cost(x)[0]),
    }


def test_true_j_is_eq_4_3_and_inf_when_infeasible():
    r = fake_result(FEASIBLE)
    assert true_j(r, 2.0) == pytest.approx(-r["mpg_combined"] + 2.0 * r["j_c"])
    assert true_j({**r, "feasible": False}, 1.0) == float("inf")
    assert true_j({**r, "mpg_combined": None}, 1.0) == float("inf")


def test_screened_evaluator_skips_ecms_for_static_violations(monkeypatch):
    calls = []

    def fake_evaluate(x, architecture="eecvt"):
        calls.append(architecture)
        return fake_result(np.asarray(x))

    monkeypatch.setattr("hevgym.design.evaluator.evaluate_design", fake_evaluate)
    ev = ScreenedEvaluator("bp2")
    skipped = ev(SLOW_A)
    assert calls == []
    assert skipped["mpg_combined"] is None and not skipped["feasible"]
    assert skipped["violations"] == ["a_base_speed"]
    assert skipped["error"].startswith("not run")
    assert skipped["j_c"] == pytest.approx(float(component_cost(SLOW_A)[0]))
    ran = ev(FEASIBLE)
    assert calls == ["bp2"] and ran["mpg_combined"] is not None


def test_eval_cache_persists_and_never_repeats(tmp_path):
    calls = []

    def evaluate(x):
        calls.append(tuple(x))
        return fake_result(x)

    designs = [FEASIBLE, FEASIBLE + np.eye(7)[0]]
    cache = EvalCache(tmp_path / "e.db", workers=1)
    first, n1 = cache.evaluate_many("bp1", designs, evaluate)
    again, n2 = EvalCache(tmp_path / "e.db", workers=1).evaluate_many("bp1", designs, evaluate)
    assert (n1, n2) == (2, 0) and len(calls) == 2
    assert [r["mpg_combined"] for r in again] == [r["mpg_combined"] for r in first]
    # Another architecture is another key.
    _, n3 = cache.evaluate_many("bp2", designs[:1], evaluate)
    assert n3 == 1


def test_eval_cache_keeps_designs_apart_below_six_significant_digits(tmp_path):
    # Two designs equal to 6 significant digits (as the surrogate optima of two weights
    # can be) are different designs: each gets its own evaluation, and each is found again.
    calls = []

    def evaluate(x):
        calls.append(np.array(x))
        return {**fake_result(x), "tag": len(calls)}

    near = FEASIBLE * (1.0 + 1e-8)
    assert f"{near[0]:.6g}" == f"{FEASIBLE[0]:.6g}"
    cache = EvalCache(tmp_path / "e.db", workers=1)
    (a,), na = cache.evaluate_many("eecvt", [FEASIBLE], evaluate)
    (b,), nb = cache.evaluate_many("eecvt", [near], evaluate)
    assert (na, nb) == (1, 1) and (a["tag"], b["tag"]) == (1, 2)
    np.testing.assert_array_equal(calls[1], near)
    assert cache.get("eecvt", near)["tag"] == 2
    assert cache.get("eecvt", FEASIBLE.copy())["tag"] == 1
    assert cache.get("eecvt", FEASIBLE * (1.0 + 1e-15)) is None


def _evaluate_many(counter):
    def run(xs):
        counter.extend(xs)
        return [fake_result(x) for x in xs], len(xs)

    return run


def test_refine_full_poll_reaches_the_grid_optimum():
    seen = []
    x0 = from_unit(np.zeros(7))
    res = refine(x0, fake_result(x0), 0.0, _evaluate_many(seen), budget=200, per_poll=14)
    # Steps 0.2, 0.1, ... put U_STAR on the search grid: the search must land on it.
    np.testing.assert_allclose(to_unit(res.x), U_STAR, atol=1e-9)
    assert res.j == pytest.approx(-60.0)
    assert res.n_true == len(seen) <= 200


def test_refine_says_whether_it_converged_or_ran_out_of_budget():
    x0 = from_unit(np.zeros(7))
    done = refine(x0, fake_result(x0), 0.0, _evaluate_many([]), budget=200, per_poll=14)
    assert done.converged and done.final_step < 0.025 and done.n_true < 200
    # The last poll before stopping found no improvement at the smallest step.
    assert done.history[-1]["step"] == pytest.approx(0.025) and not done.history[-1]["moved"]
    cut = refine(x0, fake_result(x0), 0.0, _evaluate_many([]), budget=4, per_poll=2)
    assert not cut.converged and cut.n_true == 4 and cut.final_step >= 0.025


def test_refine_never_polls_a_step_clipped_to_almost_nothing():
    # A start a hair inside the upper bounds: every + step clips to ~1e-7 and is dropped.
    seen = []
    x0 = from_unit(np.full(7, 1.0 - 1e-7))
    refine(x0, fake_result(x0), 0.0, _evaluate_many(seen), budget=2, per_poll=2)
    assert len(seen) == 2  # one poll, from x0
    for x in seen:
        moved = to_unit(x) - to_unit(x0)
        assert np.count_nonzero(np.abs(moved) > 1e-12) == 1
        assert moved.min() == pytest.approx(-0.2)


def test_refine_respects_budget_improves_and_skips_static_violations():
    seen = []
    x0 = FEASIBLE  # the start must itself meet the static constraints
    j0 = true_j(fake_result(x0), 1.0)

    def feasible(x):
        return not evaluate_static(x)["violations"]

    def predict(xs):  # an exact 'surrogate' ranks the best poll points first
        return np.array([fake_result(x)["mpg_combined"] for x in xs])

    res = refine(x0, fake_result(x0), 1.0, _evaluate_many(seen), predict, feasible, budget=7)
    assert res.n_true == len(seen) <= 7
    assert res.j < j0
    assert all(feasible(x) for x in seen)
    js = [min(h["j"]) for h in res.history if h["moved"]]
    assert js == sorted(js, reverse=True)  # every move strictly improves the true J


def test_refine_rejects_bad_arguments():
    with pytest.raises(ConfigError, match="budget"):
        refine(FEASIBLE, fake_result(FEASIBLE), 1.0, _evaluate_many([]), budget=-1)
    with pytest.raises(ConfigError, match="min_step"):
        refine(FEASIBLE, fake_result(FEASIBLE), 1.0, _evaluate_many([]), step=0.01)


def test_starts_for_takes_the_least_j_designs_first():
    x = np.array([FEASIBLE, FEASIBLE + 1.0, FEASIBLE + 2.0])
    j = np.array([0.0, -2.0, np.inf])
    starts = starts_for(x, j, n_best=5, n_lhs=2, seed=0)
    np.testing.assert_array_equal(starts[:2], x[[1, 0]])  # the infeasible one is not a start
    assert starts.shape == (4, 7)


def test_seed_optima_match_the_printed_j_c():
    # Tables 4.9, A.1-A.4 print J_c beside each design; ours agree to the seed's rounding.
    for s in SEED_OPTIMA.values():
        assert float(component_cost(np.array(s["x"]))[0]) == pytest.approx(s["j_c"], abs=0.03)
    assert set(SEED_OPTIMA) == {(a, al) for a in fig47.ARCHITECTURES for al in fig47.ALPHAS}


def test_table_and_figure(tmp_path):
    r = fake_result(FEASIBLE)
    row = fig47.summary_row("bp1", 1.0, r, FEASIBLE)
    row.update(surrogate_mpg_combined=59.0, n_true={"sweep_ecms": 30, "check": 1, "refine": 8})
    cut = {**row, "alpha": 2.0, "refine_stop": "budget", "refine_final_step": 0.05}
    text = markdown_table([{**row, "refine_stop": "converged", "refine_final_step": 0.0125}, cut])
    assert "| bp1, 1 |" in text and "30+1+8 | converged (step 0.0125) |" in text
    assert "| bp1, 2 |" in text and "| budget (step 0.05) |" in text
    assert "64.42 | 18.60 | -45.82 |" in text  # the seed's -J_f, J_c and J = J_f + J_c
    png = figure([row], tmp_path / "f.png")
    assert png.stat().st_size > 5_000


def test_screened_evaluator_timeout_reports_not_finished(monkeypatch):
    import time

    def slow(x, architecture="eecvt"):
        time.sleep(5.0)
        return fake_result(np.asarray(x))

    monkeypatch.setattr("hevgym.design.evaluator.evaluate_design", slow)
    start = time.perf_counter()
    out = ScreenedEvaluator("bp3", timeout_s=0.3)(FEASIBLE)
    assert time.perf_counter() - start < 2.0
    assert out["error"].startswith("timeout") and out["mpg_combined"] is None
    assert not out["feasible"] and true_j(out, 1.0) == float("inf")
    # Without a limit the same evaluator waits for the answer.
    monkeypatch.setattr("hevgym.design.evaluator.evaluate_design", lambda x, architecture: {})
    assert ScreenedEvaluator("bp3")(FEASIBLE) == {}


def test_pull_inside_moves_a_hair_into_the_feasible_set():
    def feasible(x):
        return not evaluate_static(x)["violations"]

    # 0.45 T_Br <= V_b is active at T_Br = 222.2222 N·m with V_b = 100 V; SLSQP leaves ~1e-7.
    x = np.array([20.0, 163.68, 20.0, 222.2222224, 3.0, 100.0, 5.0])
    assert evaluate_static(x)["violations"] == ["b_voltage"]
    inside = pull_inside(x, FEASIBLE, feasible)
    assert feasible(inside)
    assert np.max(np.abs(inside - x)) < 1e-6 * np.max(np.abs(FEASIBLE - x))
    np.testing.assert_array_equal(pull_inside(FEASIBLE, x, feasible), FEASIBLE)
    with pytest.raises(ConfigError, match="x_inside"):
        pull_inside(x, x, feasible)


def test_front_summary_slopes_of_a_known_front():
    # Front (J_c, mpg): (7, 50), (10, 56), (20, 58); (12, 55) is dominated by (10, 56).
    jc = np.array([7.0, 10.0, 12.0, 20.0])
    mpg = np.array([50.0, 56.0, 55.0, 58.0])
    f = front_summary(jc, mpg)
    assert f["n_front"] == 3
    assert (f["j_c_min"], f["j_c_max"], f["mpg_at_j_c_min"], f["mpg_max"]) == (7, 20, 50, 58)
    assert f["slope"] == pytest.approx(8.0 / 13.0)
    assert f["steepest_slope"] == pytest.approx(2.0)
    assert "| eecvt | - | 3 | 7.00-20.00 |" in front_table({"eecvt": f})
