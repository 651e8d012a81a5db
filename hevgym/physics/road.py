"""Longitudinal road load and the final drive (Eq. 3.2-3.6, 4.8-4.9, 5.16).

``grade`` is rise over run (tan of the road angle theta), positive uphill. Rolling
resistance acts only while the vehicle moves (a parked car needs no traction force),
against the motion (it changes sign if the vehicle rolls back), and uses ``cos(theta)`` of
Eq. 5.16 (1 on the flat roads of Chapters 3-4). ``drag_reduction`` is D_R of Eq. 5.16-5.18
(0 for a vehicle driving alone).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hevgym.params import GRAVITY_MPS2, BodyParams
from hevgym.physics import _ops as ops

ArrayLike = np.typing.ArrayLike


class RoadLoad(NamedTuple):
    """Resistive forces [N] at a speed; ``total`` excludes inertia."""

    rolling_n: np.ndarray
    aero_n: np.ndarray
    grade_n: np.ndarray
    total_n: np.ndarray


def road_load(
    body: BodyParams,
    mass_kg: ArrayLike,
    speed_mps: ArrayLike,
    grade: ArrayLike = 0.0,
    drag_reduction: ArrayLike = 0.0,
) -> RoadLoad:
    """Rolling, aerodynamic and grade forces (Eq. 3.3 and 5.16) [N]."""
    v = ops.as_float(speed_mps)
    m = ops.as_float(mass_kg)
    theta = np.arctan(ops.as_float(grade))
    # Rolling resistance opposes the motion: +f m g cos(theta) forward, the negative when the
    # vehicle rolls back (a steep grade in the dynamic model), none at a standstill.
    roll = body.rolling_resistance_coefficient * m * GRAVITY_MPS2
    rolling = ops.where(v > 0.0, roll, ops.where(v < 0.0, -roll, 0.0))
    rolling = rolling * np.cos(theta)
    aero = (
        0.5
        * body.air_density_kg_m3
        * body.drag_coefficient
        * (1.0 - ops.as_float(drag_reduction))
        * body.frontal_area_m2
        * v
        * abs(v)
    )
    grade_force = m * GRAVITY_MPS2 * np.sin(theta)
    return RoadLoad(rolling, aero, grade_force, rolling + aero + grade_force)


def shaft_speed_rad_s(body: BodyParams, speed_mps: ArrayLike) -> np.ndarray:
    """Final-drive input speed omega_d = r_f v / r_w [rad/s] (Section 3.1)."""
    return body.final_drive_ratio * np.asarray(speed_mps, dtype=float) / body.wheel_radius_m


def shaft_torque_for_wheel_force(body: BodyParams, wheel_force_n: ArrayLike) -> np.ndarray:
    """Final-drive input torque T_d that produces the wheel force F_w (Eq. 3.4) [N·m].

    ``F_w = r_f eta_f T_d / r_w`` when driving; when the wheels drive the shaft (F_w < 0)
    the loss reverses: ``T_d = eta_f F_w r_w / r_f``.
    """
    f = ops.as_float(wheel_force_n)
    ratio = body.wheel_radius_m / body.final_drive_ratio
    eta = body.final_drive_efficiency
    return ops.where(f >= 0.0, f * ratio / eta, f * ratio * eta)


def wheel_force_for_shaft_torque(body: BodyParams, shaft_torque_nm: ArrayLike) -> np.ndarray:
    """Inverse of :func:`shaft_torque_for_wheel_force` [N]."""
    t = np.asarray(shaft_torque_nm, dtype=float)
    ratio = body.final_drive_ratio / body.wheel_radius_m
    eta = body.final_drive_efficiency
    return np.where(t >= 0.0, t * ratio * eta, t * ratio / eta)
