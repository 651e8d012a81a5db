"""The parametric studies of Section 5.5 (Tables 5.3, 5.4, 5.7; Figs. 5.6-5.11).

Every case optimises (or re-uses the saved optimum of) one platoon on the study road and
reports the JSON row of the CLI: ``case``, ``initial_cost_mj``, ``optimal_cost_mj``,
``cost_reduction_pct``, ``max_headway_error_initial_m``, ``max_headway_error_optimal_m``,
``wall_s``, plus energies (Eq. 5.39 without the headway term) and the seed's numbers.

Optimisation states are kept in ``state_dir`` (one JSON per case) so that a study resumes
and the ``scenarios`` / ``decomposition`` studies re-use the optima.

Reported numbers come from simulations of one design at a time (the optimiser's batches
once coupled their designs through a shared ECMS candidate ceiling; the ceiling is now per
vehicle, so a design's numbers no longer depend on its batch) at
:data:`EVALUATION_DT_S` (the sampled continuous-time LQR needs a finer step than the
optimiser's 0.5 s); the values at the optimisation step are kept in each row under
``at_optimisation_dt``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hevgym.errors import ConfigError
from hevgym.platoon.optimise import PlatoonProblem, optimise
from hevgym.platoon.road import study_road
from hevgym.platoon.schedule import DriveSchedule, peak_x_dc
from hevgym.platoon.simulate import DEFAULT_DT_S, simulate
from hevgym.platoon.vehicles import Platoon, heterogeneous, homogeneous

SEED_TABLE_5_4 = {3.0: (5.561, 4.520, 18.7), 10.0: (6.376, 5.280, 17.4), 30.0: (6.910, 5.523, 20.1)}
SEED_TABLE_5_7 = {
    1: (14.20, 10.43, 26.6), 2: (13.17, 9.06, 31.2), 3: (14.54, 9.17, 37.0),
    4: (12.33, 9.49, 23.0), 5: (13.30, 8.36, 37.2), 6: (13.20, 9.67, 26.7),
}  # fmt: skip
SEED_TABLE_5_3 = {2: 7.132, 3: 7.232}  # MJ, d_2,0 = 30 m
HOMOGENEOUS_GAPS_M = (3.0, 10.0, 30.0)
HETEROGENEOUS_GAP_M = 10.0  # not given in Section 5.5.2; the middle value of Table 5.4
SCENARIO_PEAK_MPS = 25.0  # not given for Fig. 5.8
LAUNCH_S = 10.0  # the start from rest, excluded from the second headway-error measure
# Step of the simulations that report a case. The optimiser works at the problem's step
# (0.5 s by default, for speed); the LQR of Section 5.3 is a continuous-time law, and held
# for 0.5 s its force lags the reference by a quarter of a second, which doubles the launch
# errors (docs/reproduction/ch5.md). Reported numbers therefore come from 0.1 s steps,
# with the optimisation step's values kept beside them.
EVALUATION_DT_S = 0.1


def _problem(platoon: Platoon, options: dict) -> PlatoonProblem:
    keys = ("n_dc", "alpha", "dt_s", "fleet_options")
    return PlatoonProblem(platoon, study_road(), **{k: options[k] for k in keys if k in options})


def run_case(
    name: str,
    platoon: Platoon,
    *,
    state_dir: str | Path,
    seed_values: tuple[float, float, float] | None = None,
    options: dict | None = None,
    optimiser: dict | None = None,
    progress: Callable[[str], None] | None = None,
    evaluation_dt_s: float | None = EVALUATION_DT_S,
) -> tuple[dict, PlatoonProblem, np.ndarray]:
    """Optimise one platoon (resuming from ``state_dir``) and summarise it.

    Returns the JSON row, the problem at the evaluation step ``evaluation_dt_s`` (None:
    the optimisation step) on which the row was computed, and the optimal design.
    """
    options = options or {}
    start = time.perf_counter()
    problem = _problem(platoon, options)
    state = Path(state_dir) / f"{name}.json"
    log = (lambda m: progress(f"[{name}] {m}")) if progress else None
    res = optimise(problem, state_path=state, resume=True, progress=log, **(optimiser or {}))
    # Each design is simulated alone (one design per row of the report). The full model's
    # ECMS candidate ceiling is per vehicle, so this equals the design's row in any batch.
    at_opt_dt = [problem.evaluate(x, "full")[1].row(0) for x in (res.x_initial, res.x_optimal)]
    if evaluation_dt_s is not None and evaluation_dt_s != problem.dt_s:
        problem = _problem(platoon, {**options, "dt_s": evaluation_dt_s})
    episodes = [problem.evaluate(x, "full", record=True)[1] for x in (res.x_initial, res.x_optimal)]
    init, opt = episodes[0].row(0), episodes[1].row(0)
    # The largest error after the launch transient (t > LAUNCH_S), as a second measure.
    late_max = []
    for ep in episodes:
        t = ep.trace["time_s"][0, :, 0]
        late_max.append(float(np.abs(ep.trace["gap_error_m"][0, t > LAUNCH_S]).max()))
    row = {
        "case": name,
        "initial_cost_mj": init["cost_mj"],
        "optimal_cost_mj": opt["cost_mj"],
        "cost_reduction_pct": 100.0 * (1.0 - opt["cost_mj"] / init["cost_mj"]),
        "optimiser_initial_cost_mj": res.initial_cost_j * 1e-6,
        "optimiser_optimal_cost_mj": res.optimal_cost_j * 1e-6,
        "initial_energy_mj": init["energy_mj"],
        "optimal_energy_mj": opt["energy_mj"],
        "energy_reduction_pct": 100.0 * (1.0 - opt["energy_mj"] / init["energy_mj"]),
        "max_headway_error_initial_m": init["max_headway_error_m"],
        "max_headway_error_optimal_m": opt["max_headway_error_m"],
        "headway_error_ratio": init["max_headway_error_m"] / max(opt["max_headway_error_m"], 1e-12),
        "max_headway_error_after_launch_initial_m": late_max[0],
        "max_headway_error_after_launch_optimal_m": late_max[1],
        "max_headway_error_per_vehicle_initial_m": init["max_headway_error_per_vehicle_m"],
        "max_headway_error_per_vehicle_optimal_m": opt["max_headway_error_per_vehicle_m"],
        "duration_initial_s": init["duration_s"],
        "duration_optimal_s": opt["duration_s"],
        "soc_final_initial": init["soc_final"],
        "soc_final_optimal": opt["soc_final"],
        "collided_optimal": opt["collided"],
        "evaluation_dt_s": problem.dt_s,
        "at_optimisation_dt": {
            "dt_s": options.get("dt_s", DEFAULT_DT_S),
            "initial_cost_mj": at_opt_dt[0]["cost_mj"],
            "optimal_cost_mj": at_opt_dt[1]["cost_mj"],
            "initial_energy_mj": at_opt_dt[0]["energy_mj"],
            "optimal_energy_mj": at_opt_dt[1]["energy_mj"],
            "max_headway_error_initial_m": at_opt_dt[0]["max_headway_error_m"],
            "max_headway_error_optimal_m": at_opt_dt[1]["max_headway_error_m"],
        },
        "x_optimal": res.x_optimal.tolist(),
        # How each SLSQP stage ended (an iteration limit is not a converged optimum).
        "slsqp_stages": [
            {k: h[k] for k in ("stage", "slsqp_success", "slsqp_message", "slsqp_nit")}
            for h in res.history
            if "slsqp_success" in h
        ],
        "evaluations": res.evaluations,
        "wall_s": time.perf_counter() - start,
        "optimisation_wall_s": res.wall_s,
    }
    if seed_values is not None:
        row.update(seed_initial_cost_mj=seed_values[0], seed_optimal_cost_mj=seed_values[1],
                   seed_cost_reduction_pct=seed_values[2])  # fmt: skip
    row["_episodes"] = episodes
    return row, problem, res.x_optimal


def homogeneous_case(gap_m: float) -> str:
    """The ``case`` name of the two-van study with standstill gap ``gap_m`` (Table 5.4)."""
    return f"homogeneous_d0_{gap_m:g}m"


def heterogeneous_case(order: int) -> str:
    """The ``case`` name of the heterogeneous study in order ``order`` (Table 5.7)."""
    return f"heterogeneous_order_{order}"


def platoon_for_case(case: str) -> Platoon:
    """The platoon of a study case name (:func:`homogeneous_case`, :func:`heterogeneous_case`)."""
    if case.startswith("homogeneous_d0_") and case.endswith("m"):
        return homogeneous(2, float(case[len("homogeneous_d0_") : -1]))
    if case.startswith("heterogeneous_order_"):
        return heterogeneous(int(case[len("heterogeneous_order_") :]), HETEROGENEOUS_GAP_M)
    raise ConfigError(
        f"case={case!r} is not a study case: homogeneous_d0_<G>m or heterogeneous_order_<K>"
    )


def homogeneous_study(gaps=HOMOGENEOUS_GAPS_M, **kw) -> list[dict]:
    """Table 5.4: two vans, d_2,0 = 3, 10, 30 m."""
    return [run_case(homogeneous_case(g), homogeneous(2, g),
                     seed_values=SEED_TABLE_5_4.get(float(g)), **kw)[0]
            for g in gaps]  # fmt: skip


def heterogeneous_study(orders=tuple(range(1, 7)), **kw) -> list[dict]:
    """Table 5.7: heavy, medium and light in the six orders of Table 5.6."""
    return [run_case(heterogeneous_case(k), heterogeneous(k, HETEROGENEOUS_GAP_M),
                     seed_values=SEED_TABLE_5_7.get(int(k)), **kw)[0]
            for k in orders]  # fmt: skip


def scenarios_study(gap_m: float = 30.0, **kw) -> list[dict]:
    """Table 5.3 / Fig. 5.8: constant 20 m/s vs a peak near 750 m vs near 1,500 m.

    The controllers are the optimal ones for ``d_2,0 = gap_m`` (optimised first if needed).
    """
    base, problem, x_opt = run_case(homogeneous_case(gap_m), homogeneous(2, gap_m),
                                    seed_values=SEED_TABLE_5_4.get(float(gap_m)), **kw)  # fmt: skip
    start = time.perf_counter()
    n_dc = problem.n_dc
    x_dc0 = problem.x0[:n_dc]
    d = DriveSchedule(problem.length_m, x_dc0).d_dc
    k750, k1500 = int(np.argmin(np.abs(d - 750))), int(np.argmin(np.abs(d - 1500)))
    designs = [x_dc0, peak_x_dc(x_dc0, k750, SCENARIO_PEAK_MPS),
               peak_x_dc(x_dc0, k1500, SCENARIO_PEAK_MPS)]  # fmt: skip
    rows = []
    for j, xd in enumerate(designs):
        # One design per simulation (the full model's batch coupling, see run_case).
        r = problem.evaluate(np.concatenate([xd, x_opt[n_dc:]]), "full")[1].row(0)
        rows.append({
            "case": f"scenario_{j + 1}", "initial_cost_mj": base["initial_cost_mj"],
            "optimal_cost_mj": r["cost_mj"],
            "cost_reduction_pct": 100 * (1 - r["cost_mj"] / base["initial_cost_mj"]),
            "energy_mj": r["energy_mj"], "peak_position_m": [None, float(d[k750]),
                                                              float(d[k1500])][j],
            "max_headway_error_initial_m": base["max_headway_error_initial_m"],
            "max_headway_error_optimal_m": r["max_headway_error_m"],
            "duration_s": r["duration_s"], "seed_energy_mj": SEED_TABLE_5_3.get(j + 1),
            "wall_s": time.perf_counter() - start,
        })  # fmt: skip
    return rows


def _decompose(label: str, problem: PlatoonProblem, x_opt: np.ndarray) -> list[dict]:
    """Cases 2-4 of Fig. 5.9 / 5.11 against case 1 for one optimised platoon."""
    start = time.perf_counter()
    n_dc = problem.n_dc
    out = {}
    for coupled in (False, True):
        p = problem.platoon.replace(drag_reduction=coupled)
        # One design per simulation (the full model's batch coupling, see run_case).
        out[coupled] = [
            simulate(p, problem.road, DriveSchedule(problem.length_m, x[:n_dc]), x[n_dc:],
                     dt_s=problem.dt_s, alpha=problem.alpha,
                     fleet_options=problem.fleet_options).row(0)
            for x in (problem.x0, x_opt)
        ]  # fmt: skip
    e1 = out[False][0]["energy_mj"] * 1e6
    cases = {2: out[False][1], 3: out[True][0], 4: out[True][1]}
    c1 = out[False][0]["cost_mj"] * 1e6
    rows = []
    for k, r in cases.items():
        rows.append({
            "case": f"{label}_case_{k}", "initial_cost_mj": c1 * 1e-6,
            "optimal_cost_mj": r["cost_mj"],
            "cost_reduction_pct": 100 * (1 - r["cost_mj"] / (c1 * 1e-6)),
            "energy_case1_mj": e1 * 1e-6, "energy_mj": r["energy_mj"],
            "energy_saving_pct": 100 * (1 - r["energy_mj"] / (e1 * 1e-6)),
            "max_headway_error_initial_m": out[False][0]["max_headway_error_m"],
            "max_headway_error_optimal_m": r["max_headway_error_m"],
            "wall_s": time.perf_counter() - start,
        })  # fmt: skip
    return rows


def decomposition_study(gaps=HOMOGENEOUS_GAPS_M, orders=(), **kw) -> list[dict]:
    """Fig. 5.9 (homogeneous, ``gaps``) and Fig. 5.11 (heterogeneous, ``orders``): savings
    of (2) optimised decoupled, (3) coupled initial, (4) coupled optimal against (1)
    decoupled vehicles on the initial design (drag reduction off = decoupled). Re-uses (or
    first runs) the optimisations of the homogeneous and heterogeneous studies."""
    rows = []
    for g in gaps:
        _, problem, x_opt = run_case(homogeneous_case(g), homogeneous(2, g),
                                     seed_values=SEED_TABLE_5_4.get(float(g)), **kw)  # fmt: skip
        rows += _decompose(f"d0_{g:g}m", problem, x_opt)
    for k in orders:
        _, problem, x_opt = run_case(heterogeneous_case(k),
                                     heterogeneous(k, HETEROGENEOUS_GAP_M),
                                     seed_values=SEED_TABLE_5_7.get(int(k)), **kw)  # fmt: skip
        rows += _decompose(f"order_{k}", problem, x_opt)
    return rows


STUDIES = {
    "homogeneous": homogeneous_study,
    "heterogeneous": heterogeneous_study,
    "scenarios": scenarios_study,
    "decomposition": decomposition_study,
}


def run_study(name: str, **kw) -> list[dict]:
    """Run one of :data:`STUDIES` by name."""
    if name not in STUDIES:
        raise ConfigError(f"study={name!r} must be one of {sorted(STUDIES)}")
    return STUDIES[name](**kw)
