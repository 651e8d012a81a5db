"""Spark-ignition engine: fuel-rate map, wide-open-throttle curve, optimal-BSFC line.

The dissertation publishes no engine map (it uses one in Eq. 4.12 and 5.2). This model is a
Willans line, the standard physically based form of an engine map:

.. math:: \\dot m_f = \\frac{(T + T_f(\\omega))\\,\\omega}{\\eta_i(\\omega, T)\\, Q_{LHV}}

with friction torque from a friction mean effective pressure rising with speed,
``T_f = V_d/(4 pi) (p_f0 + p_f2 (omega/omega_rated)^2)``, and an indicated efficiency that
peaks at ``best_efficiency_speed_rad_s`` (heat loss at low speed, gas-exchange loss at high
speed) and drops at high load, where a real engine enriches the mixture to protect the
catalyst: ``eta_i = eta_0 (1 - s ln^2(omega/omega_b)) (1 - k max(0, x - x_e)^2)`` with
``x = T / T_wot``. Calibrated to a best BSFC of 220-245 g/kWh. Torque below ``-T_f`` is
impossible; between ``-T_f`` and 0 the engine is motored with fuel cut (zero fuel).

All functions are batch-first: arrays of any broadcastable shape, scalars included.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
from scipy.interpolate import PchipInterpolator

from hevgym.params import EngineParams
from hevgym.physics import _ops as ops

ArrayLike = np.typing.ArrayLike


def wot_torque_nm(p: EngineParams, speed_rad_s: ArrayLike) -> np.ndarray:
    """Wide-open-throttle torque T_max(omega) of Eq. 5.3 [N·m]; 0 outside [idle, max]."""
    w = ops.as_float(speed_rad_s)
    t_idle = p.idle_torque_fraction * p.peak_torque_nm
    rising = t_idle + (p.peak_torque_nm - t_idle) * (w - p.idle_speed_rad_s) / (
        p.peak_torque_speed_rad_s - p.idle_speed_rad_s
    )
    # Constant power from where the torque plateau meets P_rated/omega up to rated speed.
    power_limited = p.rated_power_w / ops.maximum(w, 1.0)
    t_rated = p.rated_power_w / p.rated_speed_rad_s
    falling = t_rated * (
        1.0
        - (1.0 - p.max_torque_fraction_at_max_speed)
        * (w - p.rated_speed_rad_s)
        / max(p.max_speed_rad_s - p.rated_speed_rad_s, 1e-9)
    )
    torque = ops.where(
        w < p.peak_torque_speed_rad_s,
        rising,
        ops.where(w <= p.rated_speed_rad_s, ops.minimum(p.peak_torque_nm, power_limited), falling),
    )
    inside = (w >= p.idle_speed_rad_s - 1e-9) & (w <= p.max_speed_rad_s + 1e-9)
    return ops.where(inside, torque, 0.0)


def friction_torque_nm(p: EngineParams, speed_rad_s: ArrayLike) -> np.ndarray:
    """Friction and pumping torque T_f(omega) = V_d/(4 pi) FMEP(omega) [N·m]."""
    w = ops.as_float(speed_rad_s)
    r = w / p.rated_speed_rad_s
    fmep = p.friction_mep_pa + p.friction_mep_speed_pa * (r * r)
    return p.displacement_m3 / (4.0 * np.pi) * fmep


def indicated_efficiency(
    p: EngineParams,
    torque_nm: ArrayLike,
    speed_rad_s: ArrayLike,
    wot_nm: ArrayLike | None = None,
):
    """Indicated (fuel-to-gas-work) efficiency eta_i(omega, T) [-].

    ``wot_nm`` is :func:`wot_torque_nm` at ``speed_rad_s`` when the caller has it (the
    curve is 0 below idle speed, so it equals the curve at the guarded speed used here).
    """
    w = ops.maximum(ops.as_float(speed_rad_s), 1e-6)
    t = ops.as_float(torque_nm)
    log_w = ops.log(w / p.best_efficiency_speed_rad_s)
    speed_factor = 1.0 - p.efficiency_speed_sensitivity * (log_w * log_w)
    wot = ops.maximum(wot_torque_nm(p, w) if wot_nm is None else wot_nm, 1e-6)
    excess = ops.maximum(t / wot - p.enrichment_start_fraction, 0.0)
    load_factor = 1.0 - p.enrichment_penalty * (excess * excess)
    return (
        p.peak_indicated_efficiency
        * ops.clip(speed_factor, 0.05, 1.0)
        * ops.clip(load_factor, 0.05, 1.0)
    )


def fuel_rate_kg_s(
    p: EngineParams,
    torque_nm: ArrayLike,
    speed_rad_s: ArrayLike,
    wot_nm: ArrayLike | None = None,
) -> np.ndarray:
    """Fuel mass flow mdot_E(T, omega) of Eq. 4.12 / 5.2 [kg/s].

    Zero at zero speed (engine off) and under fuel cut (T <= -T_f). The caller keeps T
    within the envelope; values above the WOT curve are extrapolated, not clipped.
    ``wot_nm`` is :func:`wot_torque_nm` at ``speed_rad_s`` when the caller has it.
    """
    t = ops.as_float(torque_nm)
    w = ops.as_float(speed_rad_s)
    gross = (t + friction_torque_nm(p, w)) * w
    eta = indicated_efficiency(p, t, w, wot_nm)
    rate = ops.maximum(gross, 0.0) / (eta * p.fuel_lhv_j_per_kg)
    return ops.where(w > 0.0, rate, 0.0)


def fuel_rate_g_s(p: EngineParams, torque_nm: ArrayLike, speed_rad_s: ArrayLike) -> np.ndarray:
    """Fuel mass flow [g/s]; see :func:`fuel_rate_kg_s`."""
    return 1e3 * fuel_rate_kg_s(p, torque_nm, speed_rad_s)


def bsfc_g_per_kwh(p: EngineParams, torque_nm: ArrayLike, speed_rad_s: ArrayLike) -> np.ndarray:
    """Brake-specific fuel consumption of Eq. 5.5 [g/kWh]; inf where brake power <= 0."""
    t = np.asarray(torque_nm, dtype=float)
    w = np.asarray(speed_rad_s, dtype=float)
    power = t * w
    mdot = fuel_rate_kg_s(p, t, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(power > 0.0, mdot / np.where(power > 0, power, 1.0) * 3.6e9, np.inf)


def firing_order(p: EngineParams) -> float:
    """Firings per crank revolution of a four-stroke engine, ``n_cylinders / 2`` [-]."""
    return 0.5 * p.cylinders


def torque_ripple_nm(
    p: EngineParams, mean_torque_nm: ArrayLike, crank_angle_rad: ArrayLike
) -> np.ndarray:
    """Fluctuating part of the engine torque (Section 3.2.4, Fig. 3.5) [N·m].

    A constant plus two harmonics at the firing frequency and its double: for a four-stroke
    engine with ``n`` cylinders the firing order is ``n/2`` per crank revolution. Amplitudes
    grow with load: ``a_k = f_k (|T_mean| + T_0)``. Zero mean over a firing period.
    """
    t = np.abs(np.asarray(mean_torque_nm, dtype=float)) + p.ripple_offset_nm
    order = firing_order(p)
    theta = np.asarray(crank_angle_rad, dtype=float)
    return t * (
        p.ripple_first_fraction * np.sin(order * theta + p.ripple_first_phase_rad)
        + p.ripple_second_fraction * np.sin(2.0 * order * theta + p.ripple_second_phase_rad)
    )


def torque_ripple_rms_nm(p: EngineParams, mean_torque_nm: ArrayLike) -> np.ndarray:
    """RMS of :func:`torque_ripple_nm` over a firing period [N·m].

    The two harmonics are orthogonal, so ``(|T| + T_0) sqrt(f_1^2 + f_2^2) / sqrt(2)``.
    """
    t = np.abs(np.asarray(mean_torque_nm, dtype=float)) + p.ripple_offset_nm
    return t * (np.hypot(p.ripple_first_fraction, p.ripple_second_fraction) / np.sqrt(2.0))


class OptimalLine:
    """The optimal-BSFC operating line of Eq. 5.4 and the best-efficiency point.

    ``torque_nm(omega)`` is argmin_T BSFC(T, omega) (Eq. 5.4). Along the line the brake power
    ``P(omega) = omega T_opt(omega)`` rises with speed, so the line is also parametrised by
    power: ``point_for_power(P)`` returns the (omega, T) on the line delivering P. Power
    commands above the line's maximum saturate at it (flagged by the caller).
    """

    def __init__(self, p: EngineParams, n_speed: int = 241, n_torque: int = 801) -> None:
        w = np.linspace(p.idle_speed_rad_s, p.max_speed_rad_s, n_speed)
        frac = np.linspace(0.02, 1.0, n_torque)
        t = frac[None, :] * wot_torque_nm(p, w)[:, None]
        bsfc = bsfc_g_per_kwh(p, t, w[:, None])
        j = np.argmin(bsfc, axis=1)
        t_opt = t[np.arange(n_speed), j]
        power = w * t_opt
        # The line is used up to where its power stops rising (it always does for this map).
        keep = np.concatenate([[True], np.diff(power) > 0])
        keep = np.logical_and.accumulate(keep)
        self.speed_rad_s = w[keep]
        self.torque_nm_table = t_opt[keep]
        self.power_w_table = power[keep]
        self.min_power_w = float(self.power_w_table[0])
        self.max_power_w = float(self.power_w_table[-1])
        # Dense tables from monotone cubic (PCHIP) interpolation, then np.interp at run time:
        # the line is queried every step of every env, ECMS candidate and DP node.
        dense_w = np.linspace(self.speed_rad_s[0], self.speed_rad_s[-1], 4001)
        self._dense_speed = dense_w
        self._dense_torque = PchipInterpolator(self.speed_rad_s, self.torque_nm_table)(dense_w)
        dense_p = dense_w * self._dense_torque
        self._dense_power, self._dense_power_speed = _power_inverse_table(dense_w, dense_p)
        k = int(np.argmin(bsfc.min(axis=1)))
        self.best_speed_rad_s = float(w[k])
        self.best_torque_nm = float(t[k, j[k]])
        self.best_bsfc_g_per_kwh = float(bsfc[k, j[k]])
        self.best_power_w = self.best_speed_rad_s * self.best_torque_nm
        self._params = p

    def torque_nm(self, speed_rad_s: ArrayLike) -> np.ndarray:
        """T_opt(omega) of Eq. 5.4 [N·m], clamped to the tabulated speed range."""
        return np.interp(
            np.asarray(speed_rad_s, dtype=float), self._dense_speed, self._dense_torque
        )

    def point_for_power(self, power_w: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(speed [rad/s], torque [N·m]) on the line delivering ``power_w`` (saturated)."""
        pw = ops.clip(ops.as_float(power_w), self.min_power_w, self.max_power_w)
        w = ops.interp(pw, self._dense_power, self._dense_power_speed)
        return w, pw / w


def _power_inverse_table(speed: np.ndarray, power: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(power, speed) knots for inverting P(omega) on the line by linear interpolation.

    Where the dense line's power dips and recovers (the BSFC argmin can make it sag by a
    few W near full power), the first speed reaching each power is the one on the line:
    the dip is skipped, and at its end a knot one ulp above the power before the dip sits
    where the recovering segment crosses that power. Without it the interpolation would
    join the two sides of the dip in a straight line in (P, omega) whose points lie off
    the line (by up to 7e-5 of the torque on sedan-ch3's engine).
    """
    rising = np.concatenate([[True], power[1:] > np.maximum.accumulate(power)[:-1]])
    idx = np.flatnonzero(rising)
    p_out, w_out = [power[idx[0]]], [speed[idx[0]]]
    for prev, k in itertools.pairwise(idx):
        just_above = np.nextafter(power[prev], np.inf)
        if k != prev + 1 and just_above < power[k]:  # a dip: cross power[prev] on (k-1, k)
            frac = (power[prev] - power[k - 1]) / (power[k] - power[k - 1])
            p_out.append(just_above)
            w_out.append(speed[k - 1] + frac * (speed[k] - speed[k - 1]))
        p_out.append(power[k])
        w_out.append(speed[k])
    return np.asarray(p_out), np.asarray(w_out)


@functools.lru_cache(maxsize=64)
def optimal_line(p: EngineParams) -> OptimalLine:
    """Cached :class:`OptimalLine` of an engine (parameters are frozen, hence hashable)."""
    return OptimalLine(p)
