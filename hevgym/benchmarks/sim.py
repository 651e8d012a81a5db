"""Speed of the Chapter 3 simulation (issue 3).

``sim_backward_udds``: one quasi-static backward-facing UDDS run of ``sedan-ch3`` with the
multi-state controller at dt 1 s. Target 50 ms (a compiled peer simulator's HEV run of the
same cycle). Best of ten after one warm-up run (presets, optimal line and imports cached).
``sim_forward_udds``: the forward-facing run (PI driver on 10 ms substeps), for reference.
"""

from __future__ import annotations

from hevgym.benchmarks import best_wall_s


def bench_backward_udds() -> dict[str, float]:
    from hevgym import cycles, sim
    from hevgym.params import preset

    vehicle, cycle = preset("sedan-ch3"), cycles.load("udds")
    wall = best_wall_s(lambda: sim.simulate(vehicle, cycle, mode="backward", dt_s=1.0), 10)
    return {"wall_s": wall, "target_s": 0.05, "steps": float(cycle.n_steps)}


def bench_forward_udds() -> dict[str, float]:
    from hevgym import cycles, sim
    from hevgym.params import preset

    vehicle, cycle = preset("sedan-ch3"), cycles.load("udds")
    wall = best_wall_s(lambda: sim.simulate(vehicle, cycle, mode="forward", dt_s=1.0), 1)
    return {"wall_s": wall, "substep_s": 0.01, "steps": float(cycle.n_steps)}


BENCHMARKS = [
    ("sim_backward_udds", bench_backward_udds),
    ("sim_forward_udds", bench_forward_udds),
]
