"""Random batches of EECVT steps over every operating range, shared by the step's tests."""

from __future__ import annotations

import numpy as np

from hevgym.physics.ledger import INPUT_TERMS, OUTPUT_TERMS
from hevgym.powertrain import EECVT

N = 4000


def random_batch(pt: EECVT, rng: np.random.Generator, n: int = N):
    """Speeds, accelerations, grades, SOCs and engine commands over the whole range."""
    v0 = rng.uniform(0.0, 40.0, n)
    v0[: n // 20] = 0.0
    accel = rng.uniform(-6.0, 6.0, n)
    accel[n // 20 : n // 10] = 0.0
    dt = rng.choice([0.1, 1.0, 2.0], n)
    v1 = np.maximum(v0 + accel * dt, 0.0)
    grade = rng.uniform(-0.08, 0.08, n)
    drag = rng.uniform(0.0, 0.4, n) * (rng.uniform(size=n) < 0.3)
    bp = pt.vehicle.battery
    soc = rng.uniform(bp.soc_min, bp.soc_max, n)
    soc[:50] = bp.soc_min
    soc[50:100] = bp.soc_max
    on, w, t = pt.engine_command(rng.uniform(-1.0, 1.0, n))
    # A quarter of the commands are arbitrary (w, T), some outside the engine's envelope.
    arb = rng.uniform(size=n) < 0.25
    eng = pt.vehicle.engine
    on = np.where(arb, rng.uniform(size=n) < 0.8, on)
    w = np.where(arb, rng.uniform(0.5 * eng.idle_speed_rad_s, 1.1 * eng.max_speed_rad_s, n), w)
    t = np.where(arb, rng.uniform(-10.0, 1.2 * eng.peak_torque_nm, n), t)
    d = pt.demand(v0, v1, dt, grade, drag)
    return d, soc, on, w, t, dt


def residual_fraction(r):
    """Per element: |inputs - outputs| of the step's ledger over its throughput, and that."""
    terms = r.ledger_terms()
    inputs = sum(terms[k] for k in INPUT_TERMS)
    outputs = sum(terms[k] for k in OUTPUT_TERMS)
    scale = sum(np.abs(v) for v in terms.values())
    return np.abs(inputs - outputs) / np.maximum(scale, 1e-300), scale
