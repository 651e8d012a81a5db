"""Co-design evaluator throughput: designs per second, both cycles, SOC-balanced ECMS.

Target (issue): the dissertation's 40,000-design study in one hour on two cores, i.e.
about 11 designs/s, against the roughly 55 CPU-days its 2 CPU-minutes per design imply.
The designs are the first ones of the documented 240-design sweep (seed 0), so the sample
holds easy designs and ones ECMS cannot balance in about the sweep's proportion.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor

N_DESIGNS = 8
SWEEP_N, SWEEP_SEED = 240, 0


def _throughput(n: int = N_DESIGNS, workers: int = 2) -> dict[str, float]:
    from hevgym.design.evaluator import evaluate_design
    from hevgym.design.space import latin_hypercube

    designs = latin_hypercube(SWEEP_N, SWEEP_SEED)[:n]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(evaluate_design, designs))
    wall = time.perf_counter() - start
    return {
        "designs": float(n),
        "workers": float(workers),
        "balanced": float(sum(r["mpg_combined"] is not None for r in results)),
        "wall_s": wall,
        "designs_per_s": n / wall,
        "target_designs_per_s": 11.0,
        "seed_designs_per_s": 2.0 / 120.0,
    }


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
]
