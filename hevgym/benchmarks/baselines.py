"""Speed of the reference policies (issue 5) and DP's grid convergence.

Targets: ECMS with its charge-sustaining secant tuning (Eq. 4.24-4.26) on UDDS in 1 s or
less and on UDDS plus HWFET in 2 s or less (the dissertation: about 2 CPU-minutes per
design); DP on UDDS at the default resolution (501 SOC points x 41 control levels) in 20 s
or less (the dissertation: about an hour). Each timing keeps the fastest of ``repeats``
runs, so load from other processes on a shared machine inflates it less; ``cpu_s`` is the
process CPU time of that run (numpy here is single-threaded), which load inflates far less
than the wall time. The model is the
sedan-ch3 preset; the tuning reuses nothing between runs (no cached trajectories).
"""

from __future__ import annotations

import time

from baselines.dp import solve_dp
from baselines.ecms import tune_equivalence
from hevgym import cycles
from hevgym.params import preset
from hevgym.powertrain.eecvt import EECVT


def _timed(fn, repeats: int, target_s: float) -> tuple[dict, object]:
    """Time ``fn`` as every timing here reports it.

    Returns ``({"wall_s", "cpu_s", "target_s"}, result)``: the fastest wall time of
    ``repeats`` runs, the process CPU time of that run, the target, and ``fn``'s result.
    """
    best, cpu, out = float("inf"), float("nan"), None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, cpu = wall, time.process_time() - c0
    return {"wall_s": best, "cpu_s": cpu, "target_s": target_s}, out


def bench_ecms_tuning_udds(repeats: int = 3) -> dict:
    pt = EECVT(preset("sedan-ch3"))
    c = cycles.load("udds")
    timing, res = _timed(lambda: tune_equivalence(pt, c), repeats, 1.0)
    return {
        **timing,
        "equivalence": res.equivalence,
        "soc_deviation": res.soc_deviation,
        "passes": res.iterations,
    }


def bench_ecms_tuning_udds_hwfet(repeats: int = 3) -> dict:
    pt = EECVT(preset("sedan-ch3"))
    cs = [cycles.load("udds"), cycles.load("hwfet")]
    timing, res = _timed(lambda: [tune_equivalence(pt, c) for c in cs], repeats, 2.0)
    return {
        **timing,
        "equivalence_udds": res[0].equivalence,
        "equivalence_hwfet": res[1].equivalence,
    }


def bench_dp_udds(repeats: int = 1) -> dict:
    pt = EECVT(preset("sedan-ch3"))
    c = cycles.load("udds")
    timing, sol = _timed(lambda: solve_dp(pt, c), repeats, 20.0)
    return {
        **timing,
        "soc_points": sol.n_soc,
        "control_levels": sol.n_controls,
        "fuel_g": sol.fuel_g,
        "soc_final": sol.soc_final,
    }


def bench_dp_udds_grid_doubling() -> dict:
    """Fuel change when the SOC grid doubles (501 -> 1001 points): grid convergence."""
    pt = EECVT(preset("sedan-ch3"))
    c = cycles.load("udds")
    t0 = time.perf_counter()
    a = solve_dp(pt, c, n_soc=501)
    b = solve_dp(pt, c, n_soc=1001)
    return {
        "wall_s": time.perf_counter() - t0,
        "fuel_501_g": a.fuel_g,
        "fuel_1001_g": b.fuel_g,
        "soc_final_501": a.soc_final,
        "soc_final_1001": b.soc_final,
        "fuel_change_pct": 100.0 * (b.fuel_g - a.fuel_g) / a.fuel_g,
        "target_abs_change_pct": 0.5,
    }


BENCHMARKS = [
    ("baselines.ecms_tuning_udds", bench_ecms_tuning_udds),
    ("baselines.ecms_tuning_udds_hwfet", bench_ecms_tuning_udds_hwfet),
    ("baselines.dp_udds", bench_dp_udds),
    ("baselines.dp_udds_grid_doubling", bench_dp_udds_grid_doubling),
]
