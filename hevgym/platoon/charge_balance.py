"""Charge-balanced evaluation of a platoon design (the SOC condition of Eq. 5.12).

Eq. 5.12 comes with the condition ``SOC_i(t_f) = SOC_i(0)``, met by tuning the conversion
factor C_v ("a constant that requires tuning to obtain consistency of initial and final
SOC", Section 5.2.2). The studies run every vehicle's ECMS with one fixed factor
(``s = 2.5``, :data:`hevgym.platoon.powertrain.DEFAULT_EQUIVALENCE`), which is not charge
sustaining on the study road: the vans end at SOC 0.53-0.54 from 0.60, so about 0.7 MJ of
cell energy per van is part of Eq. 5.39's energy, priced like the same joules of fuel.

:func:`charge_balanced` finds, by bisection, the factor s (one for the whole platoon) at
which the platoon's net cell energy over the episode is zero, and returns that episode:
its energy is then fuel only (to the tolerance), so designs compare at equal stored
energy. The net cell energy falls as s rises (battery energy dearer), so a sign change
between the bounds brackets the root. The ECMS chooses among discrete candidates, so the
net energy can jump; the result says whether the tolerance was met (``converged``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hevgym.errors import ConfigError, ConvergenceError
from hevgym.platoon.road import GradeProfile
from hevgym.platoon.schedule import N_DC_DEFAULT, DriveSchedule
from hevgym.platoon.simulate import DEFAULT_ALPHA, EpisodeResult, simulate
from hevgym.platoon.studies import platoon_for_case
from hevgym.platoon.vehicles import Platoon

EQUIVALENCE_BOUNDS = (1.0, 6.0)  # bracket of the bisection on s [-]
RELATIVE_TOLERANCE = 1e-3  # |net cell energy| <= this x the platoon's energy


@dataclass
class ChargeBalanced:
    """The charge-balanced episode of one design."""

    equivalence: float  # s of Eq. 5.12 at which the net cell energy vanishes
    result: EpisodeResult  # the episode simulated with it
    net_cell_energy_j: float  # sum_i int P_b,i dt of that episode
    converged: bool  # |net cell energy| <= rel_tol x energy
    iterations: int


def charge_balanced(
    platoon: Platoon,
    road: GradeProfile,
    x: np.typing.ArrayLike,
    *,
    n_dc: int = N_DC_DEFAULT,
    dt_s: float = 0.1,
    alpha: float = DEFAULT_ALPHA,
    bounds: tuple[float, float] = EQUIVALENCE_BOUNDS,
    rel_tol: float = RELATIVE_TOLERANCE,
    max_iter: int = 30,
) -> ChargeBalanced:
    """Simulate design ``x = [x_DC, x_CT]`` with the ECMS factor that balances the cells.

    Parameters
    ----------
    platoon, road
        The platoon and its road (the road's length is the schedule's d_tot).
    x
        Design variables: ``n_dc`` characteristic speeds, then the 3n controller weights.
    n_dc, dt_s, alpha
        Schedule points, simulation step [s] and Eq. 5.39's headway weight.
    bounds
        Bracket of s; the net cell energy must change sign between them.
    rel_tol
        Stop when ``|net cell energy| <= rel_tol * energy`` (``converged``).
    max_iter
        Bisection steps; the bracket then has shrunk by ``2^-max_iter``.

    Raises
    ------
    ConvergenceError
        When the net cell energy has the same sign at both bounds (no root between them).
    """
    lo, hi = (float(b) for b in bounds)
    if not 0.0 < lo < hi <= 100.0:
        raise ConfigError(f"bounds={bounds!r} must satisfy 0 < low < high <= 100")
    if not 0.0 < rel_tol < 1.0:
        raise ConfigError(f"rel_tol={rel_tol!r} is outside the valid range (0, 1)")
    x = np.asarray(x, dtype=float)
    if x.shape != (n_dc + 3 * platoon.n,):
        raise ConfigError(
            f"x has shape {x.shape}; n_dc={n_dc} and {platoon.n} vehicles need "
            f"({n_dc + 3 * platoon.n},)"
        )
    schedule = DriveSchedule(road.length_m, x[:n_dc])

    def run(s: float) -> tuple[EpisodeResult, float]:
        res = simulate(platoon, road, schedule, x[n_dc:], dt_s=dt_s, alpha=alpha,
                       fleet_options={"equivalence": s})  # fmt: skip
        return res, float(res.battery_energy_j[0].sum())

    def done(res: EpisodeResult, net: float) -> bool:
        return abs(net) <= rel_tol * abs(float(res.energy_j[0]))

    r_lo, e_lo = run(lo)
    r_hi, e_hi = run(hi)
    best = min(((lo, r_lo, e_lo), (hi, r_hi, e_hi)), key=lambda t: abs(t[2]))
    if done(best[1], best[2]):
        return ChargeBalanced(best[0], best[1], best[2], True, 0)
    if e_lo < 0.0 or e_hi > 0.0:
        raise ConvergenceError(
            f"the net cell energy does not change sign between s={lo:g} ({e_lo * 1e-6:.3f} MJ) "
            f"and s={hi:g} ({e_hi * 1e-6:.3f} MJ): widen bounds={bounds!r}"
        )
    for k in range(1, int(max_iter) + 1):
        mid = 0.5 * (lo + hi)
        r_mid, e_mid = run(mid)
        if abs(e_mid) < abs(best[2]):
            best = (mid, r_mid, e_mid)
        if done(r_mid, e_mid):
            return ChargeBalanced(mid, r_mid, e_mid, True, k)
        if e_mid > 0.0:
            lo = mid
        else:
            hi = mid
    return ChargeBalanced(best[0], best[1], best[2], False, int(max_iter))


def balance_case(row: dict, *, dt_s: float = 0.1, road: GradeProfile | None = None) -> dict:
    """Charge-balanced initial and optimal designs of one study row (``case``, ``x_optimal``).

    Returns a JSON-ready row: per design the factor s, energy, net cell energy, final SOC
    and headway error, and the energy reduction between them.
    """
    from hevgym.platoon.optimise import initial_design
    from hevgym.platoon.road import study_road

    road = road or study_road()
    platoon = platoon_for_case(row["case"])
    x_opt = np.asarray(row["x_optimal"], dtype=float)
    n_dc = x_opt.size - 3 * platoon.n
    out: dict = {"case": row["case"], "dt_s": float(dt_s)}
    energies = {}
    for label, x in (("initial", initial_design(platoon, road.length_m, n_dc)),
                     ("optimal", x_opt)):  # fmt: skip
        b = charge_balanced(platoon, road, x, n_dc=n_dc, dt_s=dt_s)
        r = b.result.row(0)
        energies[label] = r["energy_mj"]
        out[label] = {
            "equivalence": b.equivalence,
            "converged": b.converged,
            "energy_mj": r["energy_mj"],
            "fuel_energy_mj": r["fuel_energy_mj"],
            "net_cell_energy_mj": b.net_cell_energy_j * 1e-6,
            "cost_mj": r["cost_mj"],
            "soc_final": r["soc_final"],
            "max_headway_error_m": r["max_headway_error_m"],
            "collided": r["collided"],
        }
    out["energy_reduction_pct"] = 100.0 * (1.0 - energies["optimal"] / energies["initial"])
    return out
