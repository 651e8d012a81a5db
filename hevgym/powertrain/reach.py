"""The fastest a powertrain can follow a cycle, whatever its controller decides.

A sizing study rejects a design that trails a trace by more than a tolerance
(``trace_following``, :mod:`hevgym.design.evaluator`). Whether it does is known only after
ECMS is tuned, which for such designs is the dearest part of a sweep. This module bounds
it from the other side: :func:`fastest_speeds` follows the cycle taking, at every step, the
fastest end speed any of the candidate engine commands reaches from the fastest speed the
step before allowed, inside the widest battery window any SOC gives
(:func:`widest_window`). Every controller that picks its commands among those candidates
and keeps its SOC inside ``[soc_min, soc_max]`` drives no faster at any step, so its
largest speed error behind the trace is at least :attr:`FastestSpeeds.max_error_mps`. A
vehicle that books the ripple's cancellation loss is refused: that loss widens the charge
side of the window its step resolves B's torque in (:meth:`EECVT.step`), and where the
charge limit derates the engine such a step ends faster than any in the widest window.

The induction relies on two properties of the fastest end speed within reach of a step
(the speed :meth:`EECVT.step` reaches, :meth:`EECVT.speed_reached` with a given window),
both tested on random steps over the design space in ``tests/powertrain/test_reach.py``: a
wider battery window never lowers it, and a step started slower never ends faster (the
demand to reach an end speed rises as the start speed falls far faster than the machines'
limits move with the mean speed). The second is checked for steps of up to 1 s; on longer
steps up steep grades it fails at launch (B's constant-power torque at the step's lower
mean speed favours a start from standstill), so :func:`fastest_speeds` refuses them. The
step finds that speed by bisection, to within
:data:`~hevgym.powertrain.eecvt.SHORTFALL_SPEED_RESOLUTION` of the gap it bisects, so the
bound adds that much (:func:`_resolution_slack`) wherever it trails the trace. Then, if a
controller's speed at step k is at most the bound's, its speed at k + 1 is at most the
fastest speed within reach from the bound's speed with its own command in the widest
window, which is at most the fastest candidate's plus the slack: the bound's next speed.
The slack is 1.5e-4 m/s a 1-s step plus 1.5e-5 for each m/s the trace gains over it, so a
floor can sit that much per step of a stretch behind the trace below the true one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hevgym.cycles import DriveCycle
from hevgym.errors import ConfigError
from hevgym.physics import battery as battery_model
from hevgym.powertrain.eecvt import SHORTFALL_SPEED_RESOLUTION

# The step's shortfall resolution starts its bisection no lower than the start speed less
# this deceleration times the step (coasting up a 50 % grade, with the air's and the tyres'
# drag at motorway speed, decelerates by less than 6 m/s^2) [m/s^2].
_BISECTION_DECEL_MPS2 = 10.0
# SOC samples over the window besides the knots and branch changes that hold the limits'
# peaks (widest_window), and the relative margin for the round-off of those roots.
_WINDOW_SAMPLES = 2001
_WINDOW_MARGIN = 1e-6
# Longest step the start-speed monotonicity is checked for (tests/powertrain/test_reach.py);
# on 1.5-2 s steps up grades of 12 % and more it fails at launch (by up to 0.02 m/s with
# the best command), B's constant-power torque at the step's mean speed favouring a start
# from standstill [s].
_MAX_DT_S = 1.0


class FastestSpeeds(NamedTuple):
    """The fastest speeds along a cycle (see :func:`fastest_speeds`).

    Attributes
    ----------
    speed_mps : (n_steps + 1,)
        An upper bound on any controller's speed at each point of the trace (the fastest
        the candidates reach in the widest window, plus the bisection's slack) [m/s];
        below the trace only where no candidate follows it. Where the run stopped early
        (``stop_above``) the steps it did not finish are still upper bounds, not the
        fastest speeds.
    max_error_mps : float
        The largest ``trace - speed_mps`` [m/s]: a lower bound on any controller's largest
        speed error.
    waves : int
        Batched passes over the steps whose start speed changed (the longest stretch
        behind the trace).
    complete : bool
        False where the run stopped once ``max_error_mps`` passed ``stop_above``.
    """

    speed_mps: np.ndarray
    max_error_mps: float
    waves: int
    complete: bool


def widest_window(battery: battery_model.BatteryParams) -> tuple[float, float]:
    """The largest discharge and charge terminal powers over ``[soc_min, soc_max]`` [W].

    Each is the battery-management limit (:func:`hevgym.physics.battery.power_limits_w`)
    at its own most favourable SOC (discharge near the top of the window, charge where the
    cell's voltage limit takes over from its current limit), so the pair is at least as
    wide as the window at any SOC. Taken at the table knots, at the SOCs where a limit
    changes branch or ``V^2/4R`` peaks (:func:`_branch_socs`; between them each branch is
    linear or monotone in SOC, so the largest value is at one of them) and on a fine SOC
    grid, widened by a relative 1e-6 for round-off.
    """
    soc_t = np.asarray(battery.soc_breakpoints, dtype=float)
    lo, hi = battery.soc_min, battery.soc_max
    inner = np.concatenate([soc_t, _branch_socs(battery)])
    inner = inner[(inner > lo) & (inner < hi)]
    # Each side of a branch change too: the root is exact only to round-off.
    inner = np.concatenate([inner, np.nextafter(inner, 0.0), np.nextafter(inner, 1.0)])
    soc = np.union1d(np.linspace(lo, hi, _WINDOW_SAMPLES), np.clip(inner, lo, hi))
    p_dis, p_chg = battery_model.power_limits_w(battery, soc)
    scale = 1.0 + _WINDOW_MARGIN
    return float(np.max(p_dis)) * scale, float(np.max(p_chg)) * scale


def _branch_socs(battery: battery_model.BatteryParams) -> np.ndarray:
    """SOCs inside the table segments where a battery-management limit changes branch.

    On a segment the pack's OCV and resistances are linear in SOC (``v = a + b s``), so
    each branch of :func:`~hevgym.physics.battery.power_limits_w` is linear in SOC (the
    current limits), a ratio of linear functions, monotone (the voltage limits), or
    ``v^2 / 4R`` (the maximum-power point, stationary where ``2 v' R = v R'``). Returns
    where a voltage limit meets a current limit, where the maximum-power point meets the
    current limit or the voltage limit, and where ``v^2 / 4R`` is stationary.
    """
    soc_t = np.asarray(battery.soc_breakpoints, dtype=float)
    n = battery.cells_in_series
    v_min, v_max = n * battery.cell_min_voltage_v, n * battery.cell_max_voltage_v
    i_d, i_c = battery.max_discharge_current_a, battery.max_charge_current_a
    s0, s1 = soc_t[:-1], soc_t[1:]

    def line(table):
        slope = n * np.diff(np.asarray(table, dtype=float)) / np.diff(soc_t)
        return n * np.asarray(table, dtype=float)[:-1] - slope * s0, slope

    (av, bv), (ad, bd), (ac, bc) = (
        line(t)
        for t in (
            battery.cell_ocv_v,
            battery.cell_discharge_resistance_ohm,
            battery.cell_charge_resistance_ohm,
        )
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = (
            (v_max - av - i_c * ac) / (bv + i_c * bc),  # charge: (v_max - v)/R = I_c
            (v_min + i_d * ad - av) / (bv - i_d * bd),  # discharge: (v - v_min)/R = I_d
            (2.0 * i_d * ad - av) / (bv - 2.0 * i_d * bd),  # v/2R = I_d
            (2.0 * v_min - av) / bv,  # (v - v_min)/R = v/2R
            (av * bd - 2.0 * bv * ad) / (bv * bd),  # d(v^2/R)/ds = 0
        )
    inside = [np.where((r >= s0) & (r <= s1), r, np.nan) for r in roots]
    socs = np.concatenate(inside)
    return socs[np.isfinite(socs)]


def fastest_speeds(
    powertrain,
    cycle: DriveCycle,
    actions: np.typing.ArrayLike,
    stop_above: float | None = None,
) -> FastestSpeeds:
    """Follow ``cycle`` as fast as any command among ``actions`` allows (module docstring).

    Parameters
    ----------
    powertrain
        An :class:`~hevgym.powertrain.eecvt.EECVT` (the bound needs its
        :meth:`~hevgym.powertrain.eecvt.EECVT.speed_reached`).
    cycle
        The drive cycle.
    actions
        The candidate actions in [-1, 1] (:meth:`EECVT.engine_command`): every command a
        controller may choose, e.g. the union of ECMS's candidate grids.
    stop_above
        Stop as soon as the largest error passes this [m/s] (later passes only lower the
        speeds, so the verdict "trails by more than this" is final). None: run through.

    Notes
    -----
    The first pass steps every step of the trace from the trace's own speed (one batch:
    the strongest command first, then every candidate where that one falls short); each
    later pass steps again, all at once, the steps whose start speed the pass before
    lowered, so the passes number the longest stretch behind the trace.
    """
    if not hasattr(powertrain, "speed_reached"):
        raise ConfigError(
            f"fastest_speeds needs an EECVT powertrain (its speed_reached), got "
            f"{type(powertrain).__name__}"
        )
    if powertrain.vehicle.ripple_cancellation_loss:
        # The ripple's mean loss widens the charge side of the window B's torque is resolved
        # in (EECVT.step), so such a vehicle can end a step faster than speed_reached allows.
        raise ConfigError(
            "fastest_speeds bounds a vehicle without ripple_cancellation_loss only (the "
            "ripple's loss widens the charge side of its step's window), got "
            "ripple_cancellation_loss=True"
        )
    if cycle.dt_s > _MAX_DT_S:
        raise ConfigError(
            f"fastest_speeds needs a cycle of steps of at most 1 s (on longer steps up steep "
            f"grades a launch from standstill can end faster than one from a higher start, "
            f"which the bound rests on), got dt_s={cycle.dt_s!r}; resample it first"
        )
    acts = np.asarray(actions, dtype=float).ravel()
    if acts.size == 0 or not np.all(np.isfinite(acts)) or np.any(np.abs(acts) > 1.0):
        raise ConfigError(f"actions must be non-empty and within [-1, 1], got {acts!r}")
    if stop_above is not None and not (np.isfinite(stop_above) and stop_above >= 0.0):
        raise ConfigError(f"stop_above must be >= 0 [m/s] or None, got {stop_above!r}")
    on, w, t = powertrain.engine_command(acts)
    p_dis, p_chg = widest_window(powertrain.vehicle.battery)
    trace = np.asarray(cycle.speed_mps, dtype=float)
    grade = np.asarray(cycle.grade, dtype=float)[:-1]
    dt = cycle.dt_s
    speed = trace.copy()

    def fastest(steps, cands):
        start, end = speed[steps], trace[steps + 1]
        d = powertrain.demand(start[:, None], end[:, None], dt, grade[steps, None])
        reached = powertrain.speed_reached(d, on[cands], w[cands], t[cands], dt, p_dis, p_chg)
        reached = reached.max(axis=1)
        short = reached < end
        reached[short] += _resolution_slack(start[short], end[short], dt)
        return np.minimum(reached, end)

    # The first pass probes each step with the strongest command alone: where it follows
    # the trace, so does the fastest candidate; only the rest are stepped with all of them.
    everyone = np.arange(acts.size)
    steps = np.arange(trace.size - 1)
    probe = fastest(steps, [int(np.argmax(acts))])
    steps = steps[probe < trace[steps + 1]]
    waves = 0
    while steps.size:
        waves += 1
        # Each speed is kept at its lowest bound so far: one found from an earlier, faster
        # start still bounds the step from a slower one (monotonicity), so the speeds
        # only fall from pass to pass.
        reached = np.minimum(fastest(steps, everyone), speed[steps + 1])
        lowered = steps[reached < speed[steps + 1]]
        speed[steps + 1] = reached
        error = float(np.max(trace - speed))
        if stop_above is not None and error > stop_above:
            return FastestSpeeds(speed, error, waves, complete=False)
        steps = lowered + 1
        steps = steps[steps < trace.size - 1]
    return FastestSpeeds(speed, float(np.max(trace - speed)), waves, complete=True)


def _resolution_slack(start_mps: np.ndarray, end_mps: np.ndarray, dt_s: float) -> np.ndarray:
    """How far below the fastest speed within reach a short step's speed may lie [m/s].

    The shortfall resolution bisects between a speed no lower than ``start - 10 m/s^2 dt``
    and one no higher than the trace's ``end`` (:data:`SHORTFALL_SPEED_RESOLUTION` of that
    gap); 1e-9 m/s covers its torque test's round-off.
    """
    gap = end_mps - start_mps + _BISECTION_DECEL_MPS2 * dt_s
    return SHORTFALL_SPEED_RESOLUTION * np.maximum(gap, 0.0) + 1e-9
