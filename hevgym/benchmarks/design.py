"""Co-design evaluator throughput: designs per second, both cycles, SOC-balanced ECMS.

Target (issue): the dissertation's 40,000-design study in one hour on two cores, i.e.
about 11 designs/s, against the roughly 55 CPU-days its 2 CPU-minutes per design imply.
``sweep_throughput_2_workers`` takes the first 8 designs of the documented 240-design sweep
(seed 0): all balance at ECMS's first confirmation, so it measures the evaluator on easy
designs. ``sweep_throughput_representative`` takes every 40th design of the shipped
1,920-design sweep (seed 1): 48 designs whose mean wall time in that sweep (0.93 s) is the
whole sweep's (0.88 s), the rate a sizing study sees; 6 of them ECMS cannot balance (12.5 %
against the sweep's 6.6 %, all of the kind that does not reach the band in 30 passes).
``sweep_throughput_representative_valid_only`` runs every 10th design of that sweep (192)
as a sweep of valid designs (``evaluate_design(valid_only=True)``: ECMS only where Table 4.7
holds, as the dissertation's study sampled valid designs); it reports all designs per second
and the valid ones evaluated per second (the 48-design sample holds only 10 valid designs,
too few for that rate). The ``_screened`` variants run the same samples with the trace
screen (``evaluate_design(screen_trace=True)``): designs that no controller could drive
within the trace-following tolerance are reported infeasible before ECMS is tuned; they
also report how many designs the screen decided (``screened``).
"""

from __future__ import annotations

import functools
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

N_DESIGNS = 8
SWEEP_N, SWEEP_SEED = 240, 0
# docs/results/design/sweep_udds_hwfet_1920_seed1.csv.gz: every 40th of its designs.
REPRESENTATIVE_N, REPRESENTATIVE_SEED, REPRESENTATIVE_STRIDE = 1920, 1, 40
VALID_ONLY_STRIDE = 10  # every 10th: about 80 valid designs


def _throughput(n: int = N_DESIGNS, workers: int = 2) -> dict[str, float]:
    from hevgym.design.space import latin_hypercube

    return _rate(latin_hypercube(SWEEP_N, SWEEP_SEED)[:n], workers)


def _representative_designs(stride: int = REPRESENTATIVE_STRIDE):
    from hevgym.design.space import latin_hypercube

    return latin_hypercube(REPRESENTATIVE_N, REPRESENTATIVE_SEED)[::stride]


def _representative(workers: int = 2) -> dict[str, float]:
    return _rate(_representative_designs(), workers)


def _representative_screened(workers: int = 2) -> dict[str, float]:
    """The representative sample with the trace screen."""
    return _rate(_representative_designs(), workers, screen_trace=True)


def _representative_valid_only(workers: int = 2, screen_trace: bool = False) -> dict[str, float]:
    """Every 10th design of the sweep as a sweep of valid designs only (``valid_only``):
    ECMS runs on the designs that meet Table 4.7, the others get their violations and J_c."""
    designs = _representative_designs(VALID_ONLY_STRIDE)
    return _rate(designs, workers, valid_only=True, screen_trace=screen_trace)


def _timed_evaluation(x, valid_only: bool, screen_trace: bool) -> tuple[dict, float]:
    """``evaluate_design(x)`` and the CPU time of the worker process it took [s]."""
    from hevgym.design.evaluator import evaluate_design

    cpu0 = time.process_time()
    result = evaluate_design(x, valid_only=valid_only, screen_trace=screen_trace)
    return result, time.process_time() - cpu0


def _rate(
    designs, workers: int, valid_only: bool = False, screen_trace: bool = False
) -> dict[str, float]:
    """Designs per second of ``evaluate_design`` over ``designs`` on a process pool.

    ``designs_per_cpu_s_times_workers`` is the rate the workers' CPU time implies with each
    worker on a core of its own: on a shared machine the wall-clock rate also counts the
    time other processes take the cores, the CPU time does not.
    """
    n = len(designs)
    evaluate = functools.partial(
        _timed_evaluation, valid_only=valid_only, screen_trace=screen_trace
    )
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        pairs = list(pool.map(evaluate, designs))
    wall = time.perf_counter() - start
    results = [r for r, _ in pairs]
    cpu = sum(c for _, c in pairs)
    out = {
        "designs": float(n),
        "workers": float(workers),
        "balanced": float(sum(r["mpg_combined"] is not None for r in results)),
        "wall_s": wall,
        "designs_per_s": n / wall,
        "worker_cpu_s": cpu,
        "designs_per_cpu_s_times_workers": workers * n / cpu,
        "target_designs_per_s": 11.0,
        "seed_designs_per_s": 2.0 / 120.0,
    }
    if valid_only:  # the valid designs: those that meet Table 4.7 (ECMS or the screen ran)
        from hevgym.design.constraints import meets_table_4_7

        valid = int(np.sum(meets_table_4_7([r["violations"] for r in results])))
        out.update(valid=float(valid), valid_designs_per_s=valid / wall)
    if screen_trace:
        screened = sum(r["mpg_combined"] is None and r["error"] is None
                       and "speed_error_floor_mps" in r for r in results)  # fmt: skip
        out["screened"] = float(screened)
    return out


def _single() -> dict[str, float]:
    from hevgym.design.evaluator import evaluate_design
    from hevgym.design.space import latin_hypercube

    start = time.perf_counter()
    evaluate_design(latin_hypercube(SWEEP_N, SWEEP_SEED)[0])
    wall = time.perf_counter() - start
    return {"wall_s": wall, "seed_s": 120.0, "speedup_vs_seed": 120.0 / wall}


BENCHMARKS = [
    ("design.evaluate_one_design_udds_hwfet", _single),
    ("design.sweep_throughput_2_workers", _throughput),
    ("design.sweep_throughput_representative", _representative),
    ("design.sweep_throughput_representative_valid_only", _representative_valid_only),
    ("design.sweep_throughput_representative_screened", _representative_screened),
    (
        "design.sweep_throughput_representative_valid_only_screened",
        functools.partial(_representative_valid_only, screen_trace=True),
    ),
]
