"""The PI driver of Section 3.2.5 (Eq. 3.27-3.29).

``u = k_p (v_r - v) + k_i int (v_r - v) dt`` saturated to [-1, 1] (Eq. 3.28); the throttle
is its positive part and the brake its negative part (Eq. 3.27), never both non-zero. The
hybrid controller turns them into the torque request ``T_dr = (f_t - f_b) T_c`` (Eq. 3.29).
With Table 3.6's gains (k_p = 5 s/m, k_i = 1/60 m^-1, T_c = 375 N·m) the closed speed loop
of the sedan has a time constant of about 0.08 s, so a forward-facing simulation integrates
it with a step of 10-20 ms (see :func:`hevgym.sim.simulate`).

The integral is frozen while ``u`` is saturated in the direction of the error (conditional
integration, the standard anti-windup): Eq. 3.28 is silent on windup and a wound-up
integrator would only delay the recovery after US06's hardest accelerations.

Holding at a stop. Eq. 3.27-3.28 are silent on how the driver keeps a stopped vehicle at
rest. Applied as printed, the integral keeps the residual it built on the way to the stop,
and with the trace and the vehicle at rest (``e = 0``) that residual is a small traction
request that nothing balances (rolling resistance vanishes at a standstill), so the vehicle
creeps off; on a 5 % downhill the PI leaves it rolling at about 2 cm/s for as long as the
stop lasts. A driver stops and holds a car with the brake pedal: while the
reference is at rest and the vehicle has (nearly) stopped, ``|v| <= STOP_SPEED_MPS``
(0.1 m/s, 0.36 km/h), the command is zero (no traction or regenerative request: T_dr = 0
in Eq. 3.29), the friction brakes bring the vehicle to rest at ``STOP_DECEL_MPS2`` and
hold it whatever the grade, and the integral is frozen (it neither winds up against the
brakes nor acts while they hold; :func:`holds_at_rest`). The hold ends as soon as the
reference moves, and the launch starts from the integral the driver had on arriving at
the stop, as a driver remembers the pedal a start takes. Resetting it instead would start
every launch from the proportional term alone: on UDDS that raises the mean largest speed
error of the first 5 s of a launch from 0.077 to 0.085 m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hevgym.errors import check_range
from hevgym.params import ControllerParams

ArrayLike = np.typing.ArrayLike

STOP_SPEED_MPS = 0.1
"""Speed [m/s] at or below which a vehicle asked to rest is stopped and held by the brakes."""
STOP_DECEL_MPS2 = 1.5
"""Deceleration [m/s^2] of the brakes' last stop from ``STOP_SPEED_MPS`` or less (UDDS's
hardest braking is 1.48 m/s^2): at most 0.07 s."""


def holds_at_rest(speed_ref_mps: float, speed_mps: float) -> bool:
    """Whether the driver holds the vehicle at rest with the brakes (module doc).

    True where the reference is at rest and the vehicle has (nearly) stopped,
    ``|v| <= STOP_SPEED_MPS``: the command is then zero, the integral is frozen and the
    brakes bring the vehicle to rest (at ``STOP_DECEL_MPS2``) and keep it there.
    """
    return speed_ref_mps == 0.0 and abs(speed_mps) <= STOP_SPEED_MPS


def throttle_brake(u: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Saturate the PI output and split it (Eq. 3.27-3.28).

    Returns
    -------
    u_s, f_t, f_b
        Saturated command in [-1, 1], throttle in [0, 1] and brake in [0, 1].
    """
    u_s = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
    return u_s, np.maximum(u_s, 0.0), np.maximum(-u_s, 0.0)


@dataclass
class PIDriver:
    """Stateful PI speed controller (Eq. 3.28).

    Parameters
    ----------
    kp_s_per_m
        Proportional gain k_d^p [s/m] (Table 3.6: 5).
    ki_per_m
        Integral gain k_d^i [1/m] (Table 3.6 "1/601/m", read as 1/60).
    integral_m
        Initial value of the error integral [m].
    """

    kp_s_per_m: float
    ki_per_m: float
    integral_m: float = 0.0

    def __post_init__(self) -> None:
        check_range("driver.kp_s_per_m", self.kp_s_per_m, 0.0, None)
        check_range("driver.ki_per_m", self.ki_per_m, 0.0, None)

    @classmethod
    def from_params(cls, p: ControllerParams) -> PIDriver:
        """Driver with the gains of a vehicle's controller parameters."""
        return cls(p.driver_kp_s_per_m, p.driver_ki_per_m)

    def command(self, speed_ref_mps: float, speed_mps: float) -> float:
        """Saturated command u_s for the current error, without advancing the state.

        Zero where the driver holds the vehicle at rest (:func:`holds_at_rest`).
        """
        if holds_at_rest(speed_ref_mps, speed_mps):
            return 0.0
        e = speed_ref_mps - speed_mps
        u = self.kp_s_per_m * e + self.ki_per_m * self.integral_m
        return min(max(u, -1.0), 1.0)

    def update(self, speed_ref_mps: float, speed_mps: float, dt_s: float) -> float:
        """Advance the integral over ``dt_s`` and return the new saturated command u_s.

        Where the driver holds the vehicle at rest (:func:`holds_at_rest`) the integral is
        frozen and the command is zero.
        """
        if holds_at_rest(speed_ref_mps, speed_mps):
            return 0.0
        e = speed_ref_mps - speed_mps
        u = self.kp_s_per_m * e + self.ki_per_m * self.integral_m
        if not ((u >= 1.0 and e > 0.0) or (u <= -1.0 and e < 0.0)):
            self.integral_m += e * dt_s
        return self.command(speed_ref_mps, speed_mps)
