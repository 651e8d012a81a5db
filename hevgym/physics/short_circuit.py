"""SMPM machine with its phases shorted by the inverter (active short circuit), steady state.

The active short circuit (ASC) closes the three upper (or lower) switches of the inverter:
the zero voltage vector, ``v_d = v_q = 0``. It needs no DC power and is a standard
fail-safe state of permanent-magnet drives. The magnets' back-EMF then drives currents
through the winding impedance, and the machine becomes a slip coupling whose torque depends
only on its own speed (for machine A: the rotor relative to the stator,
``omega_A = omega_E - omega_d``).

Eq. 3.17 in steady state (``d/dt = 0``) with ``v = 0``, electrical speed
``omega_e = n_p/2 omega`` (n_p poles, as in :mod:`hevgym.physics.machine`)::

    0 = -R i_d + omega_e L i_q
    0 = -omega_e L i_d - R i_q - omega_e Lambda

so, with the complex notation ``i = i_d + j i_q``, ``Z = R + j omega_e L`` and the back-EMF
``E = j omega_e Lambda``: ``i = -E / Z``, i.e.

    i_q = -omega_e R Lambda / (R^2 + omega_e^2 L^2)
    i_d = -omega_e^2 L Lambda / (R^2 + omega_e^2 L^2)

and the torque is Eq. 3.20, ``T = 3/4 n_p Lambda i_q = 3/2 (n_p/2) Lambda i_q``. It brakes
the relative motion (T omega <= 0), peaks at ``omega_e = R / L`` with
``|T|_max = 3/4 (n_p/2) Lambda^2 / L`` and falls as ``1/omega_e`` beyond (the shape of an
induction machine's torque-slip curve).

Core loss. :mod:`hevgym.physics.machine` places the core-loss resistance R_C in parallel
with the winding inductance and charges the total current through it (Eq. 4.18 in its
physically consistent form). The same circuit is used here: ``Z = R + (j X || R_C)`` with
``X = omega_e L``, whose real part ``R_eff = R + R_C X^2 / (X^2 + R_C^2)`` is the copper
plus the core-loss resistance and whose imaginary part is ``X R_C^2 / (X^2 + R_C^2)``. With
R_C -> infinity the formulae above are recovered; for sedan-ch3's machines (R_C = 30 ohm)
the core term changes the torque by less than 0.05 % up to the peak and by 11 % at
650 rad/s, where the core loss is a tenth of the slip power.

Energy. The amplitude-invariant Clarke transform of Eq. 3.15 makes the three-phase power
``3/2 (v_d i_d + v_q i_q)``. With ``v = 0`` the mechanical power goes entirely into the
winding and the core, ``-T omega = 3/2 R_eff |i|^2`` exactly (tested). Eq. 3.21 as printed
(and :func:`hevgym.physics.machine.losses_w`) charges ``R |i|^2`` without the factor 3/2;
in the short circuit the loss is fixed by the torque (it must equal the slip power), so the
factor of the transform is used here.

The model assumes equal d and q inductances (surface-mounted magnets, Table 3.2); a salient
machine raises :class:`~hevgym.errors.ConfigError`. Damping (``b omega^2``, Eq. 4.15) acts
on top of this electromagnetic torque and is left to the caller, as in
:func:`hevgym.physics.machine.losses_w`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hevgym.errors import ConfigError
from hevgym.params import MachineParams

ArrayLike = np.typing.ArrayLike


class ShortCircuitState(NamedTuple):
    """Steady state of a machine in active short circuit at a mechanical speed."""

    electrical_speed_rad_s: np.ndarray  # omega_e = n_p/2 omega [rad/s]
    current_d_a: np.ndarray  # i_d, rotor frame [A]
    current_q_a: np.ndarray  # i_q, rotor frame [A]
    current_a: np.ndarray  # |i| = sqrt(i_d^2 + i_q^2), the phase-current amplitude [A]
    torque_nm: np.ndarray  # electromagnetic torque, Eq. 3.20 [N·m], opposes omega
    copper_loss_w: np.ndarray  # 3/2 R |i|^2 [W]
    core_loss_w: np.ndarray  # 3/2 (R_eff - R) |i|^2 [W]


def _check_smpm(p: MachineParams) -> None:
    if abs(p.inductance_d_h - p.inductance_q_h) > 1e-9 * p.inductance_q_h:
        raise ConfigError(
            f"machine.inductance_d_h={p.inductance_d_h:g} must equal "
            f"machine.inductance_q_h={p.inductance_q_h:g} for the active-short-circuit model "
            "(surface-mounted magnets, Table 3.2)"
        )


def short_circuit(
    p: MachineParams, speed_rad_s: ArrayLike, include_core_loss: bool = True
) -> ShortCircuitState:
    """Currents, torque and losses of a machine whose inverter applies the zero vector.

    Parameters
    ----------
    p
        The machine (equal d and q inductances).
    speed_rad_s
        The machine's own mechanical speed [rad/s] (machine A: rotor relative to stator).
    include_core_loss
        With False, R_C -> infinity: the closed forms of the module docstring.

    Returns
    -------
    ShortCircuitState
        Steady state of Eq. 3.17 with ``v_d = v_q = 0`` (see the module docstring).
    """
    _check_smpm(p)
    w = np.asarray(speed_rad_s, dtype=float)
    w_e = 0.5 * p.poles * w
    x = p.inductance_q_h * w_e  # X = omega_e L [ohm]
    if include_core_loss:
        r_c = p.core_loss_resistance_ohm
        den = x**2 + r_c**2
        r_eff = p.resistance_ohm + r_c * x**2 / den  # Re(Z) [ohm]
        x_eff = x * r_c**2 / den  # Im(Z) [ohm]
    else:
        r_eff, x_eff = np.full_like(x, p.resistance_ohm), x
    z_sq = r_eff**2 + x_eff**2
    emf = w_e * p.flux_linkage_wb  # |E| = omega_e Lambda [V], signed with omega
    # i = -E / Z with E = j emf: i_d = -emf X_eff / |Z|^2, i_q = -emf R_eff / |Z|^2.
    i_d = -emf * x_eff / z_sq
    i_q = -emf * r_eff / z_sq
    i_sq = i_d**2 + i_q**2
    return ShortCircuitState(
        electrical_speed_rad_s=w_e,
        current_d_a=i_d,
        current_q_a=i_q,
        current_a=np.sqrt(i_sq),
        torque_nm=p.torque_constant_nm_per_a * i_q,
        copper_loss_w=1.5 * p.resistance_ohm * i_sq,
        core_loss_w=1.5 * (r_eff - p.resistance_ohm) * i_sq,
    )


def short_circuit_torque_nm(
    p: MachineParams, speed_rad_s: ArrayLike, include_core_loss: bool = True
) -> np.ndarray:
    """Electromagnetic torque in active short circuit (Eq. 3.17, 3.20) [N·m]; opposes omega.

    The torque of :func:`short_circuit` alone, ``T = 3/4 n_p Lambda i_q`` with
    ``i_q = -omega_e Lambda R_eff / |Z|^2`` (fewer operations: it is searched over engine
    speeds every step of a failure-mode run).
    """
    _check_smpm(p)
    w_e = 0.5 * p.poles * np.asarray(speed_rad_s, dtype=float)
    x = p.inductance_q_h * w_e
    if include_core_loss:
        r_c = p.core_loss_resistance_ohm
        den = x * x + r_c * r_c
        r_eff = p.resistance_ohm + r_c * x * x / den
        x_eff = x * (r_c * r_c / den)
    else:
        r_eff, x_eff = p.resistance_ohm, x
    i_q = -w_e * p.flux_linkage_wb * r_eff / (r_eff * r_eff + x_eff * x_eff)
    return p.torque_constant_nm_per_a * i_q


def short_circuit_peak(p: MachineParams) -> tuple[float, float]:
    """Speed and magnitude of the short-circuit torque peak without core loss.

    ``omega_e = R / L``, i.e. a mechanical speed ``R / (L n_p/2)``, and
    ``|T|_max = 3/4 (n_p/2) Lambda^2 / L`` (R_C -> infinity; a finite R_C shifts both by
    ``O((omega_e L / R_C)^2)``).

    Returns
    -------
    tuple of float
        (mechanical speed [rad/s], torque magnitude [N·m]).
    """
    _check_smpm(p)
    pole_pairs = 0.5 * p.poles
    speed = p.resistance_ohm / (p.inductance_q_h * pole_pairs)
    torque = 0.75 * pole_pairs * p.flux_linkage_wb**2 / p.inductance_q_h
    return speed, torque
