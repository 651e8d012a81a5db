"""Mean cost of cancelling the engine's torque ripple, for the quasi-static EECVT.

The quasi-static step (:meth:`hevgym.powertrain.eecvt.EECVT.step`) resolves the mean
operating point of a step. With the engine held at constant speed (Section 3.3.1) machine A
reacts the instantaneous engine torque ``T_E + r(theta)``, and B cancels what A's stator
passes to the output shaft (Section 3.4.4), so both machines carry the ripple r of
:func:`hevgym.physics.engine.torque_ripple_nm` on top of their mean torques:

    T_A(theta) = T_A - r(theta),    T_B(theta) = T_B - r(theta).

Their mechanical ripple powers, ``-r omega_A - r omega_d = -r omega_E``, average to zero;
what does not is the loss. Copper and core losses are quadratic in torque (they add
``a r_rms^2`` to each machine, ``a`` of :func:`hevgym.physics.machine.bus_power_coefficients`),
the efficiency penalty of Eq. 3.22 charges ``eta_p |T omega|`` (it grows wherever the ripple
reverses the machine's power), and the battery's current solves Eq. 3.26 at every crank
angle, so its ``I^2 R`` grows with the ripple power the two machines return to the bus.

:func:`period_mean` evaluates every machine's bus power and the battery's response at
:data:`N_PHASES` crank angles spread evenly over one firing period and averages them. The
average is the quasi-static counterpart of what the dynamic fidelity integrates (its
Section 4.1 in docs/reproduction/ch3-dynamic.md): the mean torques, speeds and limits are
those of the step as resolved without the ripple, as the dynamic model's torque windows are
the mean's too. While the vehicle stands still with the shaft held by the brakes (the trace
and the vehicle at rest over the step), the brakes take the ripple and B carries none, as
in the dynamic model's parked lock.
"""

from __future__ import annotations

import functools

import numpy as np

from hevgym.params import EngineParams, VehicleParams
from hevgym.physics import battery as battery_model
from hevgym.physics import engine as engine_model
from hevgym.physics import machine as machine_model

ArrayLike = np.typing.ArrayLike

# Crank angles per firing period. The ripple has the firing order and its double, so the
# quadratic losses are trigonometric polynomials of degree 4 in the firing phase, averaged
# exactly by 5 or more even samples; the penalty's |.| and the battery's square root are
# not polynomials, and 64 samples put the means within 2e-4 of the continuous ones (tested).
N_PHASES = 64


@functools.lru_cache(maxsize=16)
def _crank_angles(engine: EngineParams, n_phases: int) -> np.ndarray:
    """``n_phases`` crank angles spread evenly over one firing period [rad]."""
    period = 2.0 * np.pi / engine_model.firing_order(engine)
    theta = np.arange(n_phases) * (period / n_phases)
    theta.setflags(write=False)
    return theta


def period_mean(
    vehicle: VehicleParams,
    ripple_on: ArrayLike,
    b_carries: ArrayLike,
    engine_torque_nm: ArrayLike,
    a_torque_nm: ArrayLike,
    a_speed_rad_s: ArrayLike,
    b_torque_nm: ArrayLike,
    b_speed_rad_s: ArrayLike,
    soc: ArrayLike,
    pack: battery_model.PackValues,
    n_phases: int = N_PHASES,
) -> tuple[np.ndarray, np.ndarray, battery_model.BatteryState]:
    """Machines' bus powers and the battery's response averaged over a firing period.

    Parameters
    ----------
    vehicle
        The vehicle (its engine's ripple, machines and battery).
    ripple_on
        Where the engine fires (bool, the step's batch shape); elsewhere the ripple is 0.
    b_carries
        Where B cancels the ripple (bool); elsewhere the brakes hold the shaft and take it.
    engine_torque_nm, a_torque_nm, a_speed_rad_s, b_torque_nm, b_speed_rad_s
        The step's mean operating point [N·m, rad/s] (A's speed relative to its stator).
    soc, pack
        SOC at the start of the step and :func:`hevgym.physics.battery.pack_values` there.
    n_phases
        Crank angles averaged over.

    Returns
    -------
    a_elec_power_w, b_elec_power_w, battery
        Mean bus power of A and of B [W] and a
        :class:`hevgym.physics.battery.BatteryState` of period means (current, terminal
        voltage, chemical power, loss, SOC rate; ``infeasible`` where any angle is), all of
        the broadcast batch shape. ``battery.chemical_power_w - battery.loss_w`` equals
        the mean terminal power, A's and B's mean bus powers plus the accessories.
    """
    theta = _crank_angles(vehicle.engine, n_phases)
    t_e = np.asarray(engine_torque_nm, dtype=float)[..., None]
    on = np.asarray(ripple_on)[..., None]
    r = np.where(on, engine_model.torque_ripple_nm(vehicle.engine, t_e, theta), 0.0)
    r_b = np.where(np.asarray(b_carries)[..., None], r, 0.0)
    w_a = np.asarray(a_speed_rad_s, dtype=float)[..., None]
    w_b = np.asarray(b_speed_rad_s, dtype=float)[..., None]
    p_ea = machine_model.electrical_power_w(
        vehicle.machine_a, np.asarray(a_torque_nm, dtype=float)[..., None] - r, w_a
    )
    p_eb = machine_model.electrical_power_w(
        vehicle.machine_b, np.asarray(b_torque_nm, dtype=float)[..., None] - r_b, w_b
    )
    p_bus = p_ea + p_eb + vehicle.accessory_power_w
    pack_k = battery_model.PackValues(*(np.asarray(x, dtype=float)[..., None] for x in pack))
    batt = battery_model.solve(vehicle.battery, np.asarray(soc)[..., None], p_bus, pack_k)
    mean = functools.partial(np.mean, axis=-1)
    current = mean(batt.current_a)
    battery = battery_model.BatteryState(
        current,
        pack_k.ocv_v[..., 0] + 0.0 * current,  # ocv_v, of the batch shape
        mean(batt.resistance_ohm),  # the period's mean resistance (informational)
        mean(batt.terminal_voltage_v),
        mean(batt.chemical_power_w),
        mean(batt.loss_w),
        mean(batt.soc_rate_per_s),
        np.any(batt.infeasible, axis=-1),
    )
    return mean(p_ea), mean(p_eb), battery
