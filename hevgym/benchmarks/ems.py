"""Speed of the EMS ROMs (seed Table 2.3: 31.0 ms linearised, 953 ms nonlinear, per
frequency)."""

from __future__ import annotations

import numpy as np

from hevgym.benchmarks import best_wall_s


def linear_one_frequency() -> dict:
    """Linearised ROM (Eq. 2.28) periodic steady state + Floquet at one frequency."""
    from hevgym.ems.rom import linear_steady_state, seed_linear_rom

    rom = seed_linear_rom()
    wall = best_wall_s(lambda: linear_steady_state(rom, 0.9 * rom.omega_n), 20)
    return {"wall_s": wall, "target_s": 1e-3, "seed_s": 31.0e-3}


def nonlinear_one_frequency() -> dict:
    """Nonlinear ROM (Eq. 2.32) steady state (harmonic balance + Floquet) at one frequency."""
    from hevgym.ems.rom import nonlinear_steady_state, seed_nonlinear_rom

    rom = seed_nonlinear_rom()
    wall = best_wall_s(lambda: nonlinear_steady_state(rom, 0.8 * rom.omega_n), 10)
    return {"wall_s": wall, "target_s": 30e-3, "seed_s": 953e-3}


def stability_chart_200() -> dict:
    """200 x 200 Floquet stability chart of the damped Mathieu equation."""
    from hevgym.ems.mathieu import stability_chart

    delta = np.linspace(-0.25, 1.5, 200)
    eps = np.linspace(0.0, 1.0, 200)
    wall = best_wall_s(lambda: stability_chart(delta, eps, 0.05), 2)
    return {"wall_s": wall, "target_s": 10.0}


def linear_sweep_401() -> dict:
    """Linearised ROM over 401 frequencies (one batched call)."""
    from hevgym.ems.rom import seed_linear_rom, sweep

    rom = seed_linear_rom()
    ratios = np.linspace(0.5, 2.5, 401)
    wall = best_wall_s(lambda: sweep(rom, ratios), 3)
    return {"wall_s": wall, "per_frequency_s": wall / ratios.size}


BENCHMARKS = [
    ("ems_linear_rom_one_frequency", linear_one_frequency),
    ("ems_nonlinear_rom_one_frequency", nonlinear_one_frequency),
    ("ems_stability_chart_200x200", stability_chart_200),
    ("ems_linear_sweep_401", linear_sweep_401),
]
