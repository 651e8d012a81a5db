"""Battery pack: series string of cells with an internal-resistance model (Eq. 3.23-3.26,
4.22-4.23).

``P_bus`` is the power drawn at the terminals (positive discharging). With open-circuit
voltage V and resistance R the current solves ``V I - R I^2 = P_bus`` (Eq. 3.26 / 4.22):

.. math:: I = \\frac{V - \\sqrt{V^2 - 4 R P}}{2R} = \\frac{2P}{V + \\sqrt{V^2 - 4RP}}

The second form is the same root without the cancellation of the first, and has the right
R -> 0 limit ``P/V``. (Eq. 5.9 drops the R in the denominator, a typo.) When a demand exceeds
what the pack can deliver (``P > V^2 / 4R``) the current at maximum power, ``V/2R``, is
returned with the ``infeasible`` flag set: never a NaN.

The chemical power leaving the cells is ``P_b = I V`` (Eq. 4.23) and the resistive loss is
``I^2 R``, so ``P_b = P_bus + I^2 R`` exactly. SOC falls at ``I / (3600 C)`` per second.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from hevgym.params import BatteryParams
from hevgym.physics import _ops as ops

ArrayLike = np.typing.ArrayLike


class BatteryState(NamedTuple):
    """Result of :func:`solve`; every field has the broadcast shape of the inputs."""

    current_a: np.ndarray
    ocv_v: np.ndarray
    resistance_ohm: np.ndarray
    terminal_voltage_v: np.ndarray
    chemical_power_w: np.ndarray
    loss_w: np.ndarray
    soc_rate_per_s: np.ndarray
    infeasible: np.ndarray


class PackValues(NamedTuple):
    """The pack's table values at one SOC (see :func:`pack_values`)."""

    ocv_v: np.ndarray  # V_0 = n_c V_0^c(SOC) [V]
    discharge_resistance_ohm: np.ndarray  # n_c R_c,dis(SOC) [ohm]
    charge_resistance_ohm: np.ndarray  # n_c R_c,chg(SOC) [ohm]


@functools.lru_cache(maxsize=64)
def _tables_of(p: BatteryParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cell tables as float arrays (SOC, OCV, R_dis, R_chg), cached per pack.

    ``np.interp`` converts tuples to arrays on every call; the tables are queried every
    powertrain step, so they are converted once (same values, same results).
    """
    return (
        np.asarray(p.soc_breakpoints, dtype=float),
        np.asarray(p.cell_ocv_v, dtype=float),
        np.asarray(p.cell_discharge_resistance_ohm, dtype=float),
        np.asarray(p.cell_charge_resistance_ohm, dtype=float),
    )


_TABLES_BY_ID: dict[int, tuple[BatteryParams, tuple]] = {}


def _tables(p: BatteryParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_tables_of` found by the params object's identity first.

    Hashing a frozen params object (every field, the tables included) costs 1.4 us, more
    than the look-ups it serves on one value. The entry holds the object, so its id cannot
    be reused while the entry lives; equal but distinct objects share ``_tables_of``.
    """
    hit = _TABLES_BY_ID.get(id(p))
    if hit is not None and hit[0] is p:
        return hit[1]
    tables = _tables_of(p)
    if len(_TABLES_BY_ID) >= 64:  # bounded like the cache below it: drop the oldest
        _TABLES_BY_ID.pop(next(iter(_TABLES_BY_ID)))
    _TABLES_BY_ID[id(p)] = (p, tables)
    return tables


def ocv_v(p: BatteryParams, soc: ArrayLike) -> np.ndarray:
    """Pack open-circuit voltage V_0 = n_c V_0^c(SOC) (Eq. 3.23) [V]."""
    s = ops.as_float(soc)
    soc_t, ocv_t, _, _ = _tables(p)
    return p.cells_in_series * ops.interp(s, soc_t, ocv_t)


def pack_values(p: BatteryParams, soc: ArrayLike) -> PackValues:
    """Open-circuit voltage and both pack resistances at ``soc`` (Eq. 3.23, Section 3.2.3).

    One table look-up each; a powertrain step needs all three several times (power limits,
    SOC window, the battery's response), so it looks them up once and passes them on.
    """
    s = ops.as_float(soc)
    soc_t, ocv_t, r_dis_t, r_chg_t = _tables(p)
    n = p.cells_in_series
    return PackValues(
        n * ops.interp(s, soc_t, ocv_t),
        n * ops.interp(s, soc_t, r_dis_t),
        n * ops.interp(s, soc_t, r_chg_t),
    )


def resistance_ohm(
    p: BatteryParams, soc: ArrayLike, bus_power_w: ArrayLike, pack: PackValues | None = None
) -> np.ndarray:
    """Pack resistance R_b = n_c R_c(SOC, sign P) [ohm] (Section 3.2.3).

    ``pack`` is :func:`pack_values` at ``soc`` when the caller has it already.
    """
    if pack is None:
        pack = pack_values(p, soc)
    return ops.where(
        ops.as_float(bus_power_w) >= 0.0,
        pack.discharge_resistance_ohm,
        pack.charge_resistance_ohm,
    )


def current_a(
    voltage_v: ArrayLike, resistance: ArrayLike, bus_power_w: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Current for a terminal power (Eq. 3.26 / 4.22) and an infeasibility flag.

    Returns
    -------
    current_a, infeasible
        Current [A] (positive discharging) and a boolean array, true where
        ``P > V^2 / (4 R)`` (the current at maximum power is returned there).
    """
    v = ops.as_float(voltage_v)
    r = ops.as_float(resistance)
    pw = ops.as_float(bus_power_w)
    disc = v * v - 4.0 * r * pw
    infeasible = disc < 0.0
    root = ops.sqrt(ops.maximum(disc, 0.0))
    current = 2.0 * pw / (v + root)
    # Beyond the maximum-power point return its current V/2R (as documented), not 2P/V.
    # (R > 0 wherever the demand is infeasible, so the guarded division is exact.) A single
    # feasible demand (the common case) keeps 2P/V: the where() would choose it.
    if type(infeasible) is np.ndarray or infeasible:
        current = ops.where(infeasible, v / (2.0 * ops.where(infeasible, r, 1.0)), current)
    return current, infeasible


def solve(
    p: BatteryParams, soc: ArrayLike, bus_power_w: ArrayLike, pack: PackValues | None = None
) -> BatteryState:
    """Battery response to a terminal power demand at a given SOC (batch-first).

    ``pack`` is :func:`pack_values` at ``soc`` when the caller has it already.
    """
    pw = ops.as_float(bus_power_w)
    if pack is None:
        pack = pack_values(p, soc)
    v = pack.ocv_v
    r = resistance_ohm(p, soc, pw, pack)
    i, infeasible = current_a(v, r, pw)
    # Positional (in field order): a keyword construction costs a microsecond per step.
    return BatteryState(
        i,  # current_a
        v,  # ocv_v
        r,  # resistance_ohm
        v - r * i,  # terminal_voltage_v, Eq. 3.24
        i * v,  # chemical_power_w, Eq. 4.23
        (i * i) * r,  # loss_w
        -i / p.capacity_c,  # soc_rate_per_s, Eq. 4.23
        infeasible,
    )


def power_limits_w(
    p: BatteryParams, soc: ArrayLike, pack: PackValues | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Terminal power limits (max discharge >= 0, max charge >= 0) [W].

    The battery-management limits: the current limits of the pack and the cell voltage
    window (terminal voltage stays within ``[cell_min_voltage_v, cell_max_voltage_v]`` per
    cell). Discharge is also capped at the maximum-power point V^2/4R. ``pack`` is
    :func:`pack_values` at ``soc`` when the caller has it already.
    """
    if pack is None:
        pack = pack_values(p, soc)
    v, r_dis, r_chg = pack
    v_min = p.cells_in_series * p.cell_min_voltage_v
    v_max = p.cells_in_series * p.cell_max_voltage_v
    i_dis = ops.minimum(p.max_discharge_current_a, ops.maximum((v - v_min) / r_dis, 0.0))
    i_dis = ops.minimum(i_dis, v / (2.0 * r_dis))
    i_chg = ops.minimum(p.max_charge_current_a, ops.maximum((v_max - v) / r_chg, 0.0))
    p_dis = v * i_dis - r_dis * (i_dis * i_dis)
    p_chg = v * i_chg + r_chg * (i_chg * i_chg)  # magnitude of the (negative) terminal power
    return p_dis, p_chg


def soc_after(p: BatteryParams, soc: ArrayLike, current: ArrayLike, dt_s: ArrayLike):
    """SOC after ``dt_s`` at constant current (Eq. 3.25, 4.23, explicit in the step)."""
    return np.asarray(soc, dtype=float) - np.asarray(current) * np.asarray(dt_s) / p.capacity_c
