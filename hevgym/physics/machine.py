"""Surface-mounted permanent-magnet machine, quasi-static (Eq. 3.20-3.22, 4.14-4.21).

Sign convention: torque and speed are the machine's own (for machine A, the speed is the
rotor relative to the stator, omega_A = omega_E - omega_d). Mechanical power
``P_m = T omega`` is positive when motoring. Electrical power ``P_e`` is drawn from the DC
bus: positive when motoring, negative when generating, and always
``P_e = P_m + losses`` with losses >= 0 (energy is conserved by construction).

Losses (Eq. 4.15-4.18), with minimum-current operation i_d = 0 (Eq. 3.8, 4.16):

* damping (friction, windage): ``b omega^2``;
* copper: ``(i_d^2 + i_q^2) R`` with ``i_q = T / (3/4 n_p Lambda)`` (Eq. 4.16-4.17);
* core: the power dissipated in the core-loss resistance R_C placed in parallel with the
  winding inductance. Eq. 4.18 as printed, ``I^2 L omega_e / sqrt((L omega_e)^2 + R_C^2)``,
  has units of A^2 (a resistance factor is missing, and ``omega^{p/2}`` stands for the
  electrical speed ``omega p / 2``); the physically consistent form used here is the real
  part of the L || R_C impedance, ``I^2 R_C (L omega_e)^2 / ((L omega_e)^2 + R_C^2)``;
* the Chapter 3 efficiency penalty (Eq. 3.21-3.22): ``eta_p |P_m|``, i.e. P_e =
  (1 + eta_p) P_m when motoring and (1 - eta_p) P_m when generating.

Eq. 4.20 prints the generator efficiency inverted; here the generator efficiency is
electrical out over mechanical in, ``|P_e| / |P_m|``, so efficiency lies in (0, 1].
"""

from __future__ import annotations

import numpy as np

from hevgym.params import MachineParams
from hevgym.physics import _ops as ops

ArrayLike = np.typing.ArrayLike


def max_torque_nm(p: MachineParams, speed_rad_s: ArrayLike) -> np.ndarray:
    """Torque envelope (Eq. 5.7): T_rated to the base speed, then P_rated/|omega| [N·m].

    Zero beyond ``max_speed_rad_s``. The envelope is symmetric: the minimum is its negative.
    """
    w = abs(ops.as_float(speed_rad_s))
    limit = ops.minimum(p.rated_torque_nm, p.rated_power_w / ops.maximum(w, 1e-9))
    return ops.where(w <= p.max_speed_rad_s, limit, 0.0)


def quadrature_current_a(p: MachineParams, torque_nm: ArrayLike) -> np.ndarray:
    """i_q = T / (3/4 n_p Lambda) (Eq. 3.8, 4.16) [A]."""
    return _quadrature_current(p, ops.as_float(torque_nm))


def _quadrature_current(p: MachineParams, t):
    """:func:`quadrature_current_a` of a float input (array or NumPy scalar) as it is."""
    return t / p.torque_constant_nm_per_a


def losses_w(
    p: MachineParams, torque_nm: ArrayLike, speed_rad_s: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Damping, copper, core and penalty losses [W] (Eq. 3.22, 4.15, 4.17, 4.18)."""
    return _losses(p, ops.as_float(torque_nm), ops.as_float(speed_rad_s))


def _losses(p: MachineParams, t, w):
    """:func:`losses_w` of float inputs (arrays or NumPy scalars) as they are."""
    i_q = _quadrature_current(p, t)
    i_sq = i_q * i_q
    damping = p.damping_nm_s * (w * w)
    copper = i_sq * p.resistance_ohm
    x = p.inductance_q_h * 0.5 * p.poles * w  # L omega_e [ohm]
    x_sq = x * x
    core = i_sq * p.core_loss_resistance_ohm * x_sq / (x_sq + p.core_loss_resistance_ohm**2)
    penalty = p.efficiency_penalty * abs(t * w)
    return damping, copper, core, penalty


def total_loss_w(p: MachineParams, torque_nm: ArrayLike, speed_rad_s: ArrayLike) -> np.ndarray:
    """Sum of all losses [W]."""
    d, c, k, e = losses_w(p, torque_nm, speed_rad_s)
    return d + c + k + e


def electrical_power_w(
    p: MachineParams, torque_nm: ArrayLike, speed_rad_s: ArrayLike
) -> np.ndarray:
    """Signed DC-bus power P_e = T omega + losses (Eq. 3.21, 4.21) [W]."""
    t = ops.as_float(torque_nm)
    w = ops.as_float(speed_rad_s)
    d, c, k, e = _losses(p, t, w)  # total_loss_w's sum, without converting again
    return t * w + (d + c + k + e)


def efficiency(p: MachineParams, torque_nm: ArrayLike, speed_rad_s: ArrayLike) -> np.ndarray:
    """Motor efficiency P_m/P_e, generator efficiency |P_e|/|P_m| (Eq. 4.19-4.20) [-].

    Where the machine generates less than its losses (|P_m| <= losses) the efficiency is 0;
    at zero mechanical power it is 0 as well.
    """
    t = np.asarray(torque_nm, dtype=float)
    w = np.asarray(speed_rad_s, dtype=float)
    pm = t * w
    pe = pm + total_loss_w(p, t, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        motor = np.where(pe > 0, pm / np.where(pe > 0, pe, 1.0), 0.0)
        gen = np.where(pm < 0, -pe / np.where(pm < 0, -pm, 1.0), 0.0)
    eta = np.where(pm > 0, motor, np.where(pm < 0, np.clip(gen, 0.0, 1.0), 0.0))
    return eta


def bus_power_coefficients(p: MachineParams, speed_rad_s: ArrayLike):
    """Coefficients of the bus power as a function of torque at a fixed speed.

    ``P_e(T) = T omega + eta_p |T omega| + a T^2 + d`` (the losses of :func:`losses_w`:
    copper and core losses are both ``i_q^2`` times a resistance, so quadratic in T).

    Returns
    -------
    a, d
        ``a = (R + R_C x^2 / (x^2 + R_C^2)) / k_t^2`` [W/(N·m)^2] with ``x = L omega_e``,
        and the damping loss ``d = b omega^2`` [W].
    """
    w = ops.as_float(speed_rad_s)
    kt = p.torque_constant_nm_per_a
    x = p.inductance_q_h * 0.5 * p.poles * w
    x_sq = x * x
    r_eff = p.resistance_ohm + p.core_loss_resistance_ohm * x_sq / (
        x_sq + p.core_loss_resistance_ohm**2
    )
    return r_eff / kt**2, p.damping_nm_s * (w * w)


def torque_for_electrical_power(
    p: MachineParams,
    power_w: ArrayLike,
    speed_rad_s: ArrayLike,
    motoring: ArrayLike,
    coefficients: tuple | None = None,
) -> np.ndarray:
    """Torque whose electrical power equals ``power_w`` at ``speed_rad_s`` [N·m].

    Inverts :func:`electrical_power_w` on the branch ``T omega >= 0`` when ``motoring`` is
    true and ``T omega <= 0`` otherwise; both branches are quadratics in T. On the
    motoring branch the power rises from the zero-torque (damping) power ``d``: below it
    zero torque is returned. On the generating branch the power falls from ``d`` to its
    minimum at the maximum-regeneration torque ``|T| = |omega| (1 - eta_p) / (2 a)`` and
    rises again (copper loss); the smaller-current root is returned, the
    maximum-regeneration torque below the minimum, and zero torque above ``d`` (the
    callers ask this branch only for powers at or below ``d``).
    Used to back a torque off until a battery power limit holds. ``coefficients`` is
    :func:`bus_power_coefficients` at ``speed_rad_s`` when the caller has them.
    """
    w = ops.as_float(speed_rad_s)
    pw = ops.as_float(power_w)
    mot = ops.as_bool(motoring)
    a, damping = bus_power_coefficients(p, w) if coefficients is None else coefficients
    # s = +1 on the motoring branch, -1 on the generating one (the sign of T omega there);
    # |dP/dT| of the linear term is |w| (1 + s eta_p).
    pen = p.efficiency_penalty
    b = abs(w) * ops.where(mot, 1.0 + pen, 1.0 - pen)
    c = damping - pw
    # Solve a u^2 + s b u + c = 0 for u = |T| >= 0 on the branch (T omega = s |T| |w|).
    disc = ops.maximum(b * b - 4.0 * a * c, 0.0)
    root_disc = ops.sqrt(disc)
    root = ops.where(mot, -b + root_disc, b - root_disc) / (2.0 * a)
    u = ops.maximum(root, 0.0)
    # T = s sign(w) u: +u where the branch's sign and the speed's agree.
    return ops.where(ops.logical_eq(mot, w >= 0), u, -u)
