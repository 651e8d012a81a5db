"""The EECVT powertrain with rigid shafts, quasi-static and backward-facing (Eq. 3.7 / 4.7).

The crankshaft drives machine A's rotor; A's stator turns with B's rotor on the final-drive
input shaft (speed omega_d); B's stator is fixed (Section 3.1). With rigid shafts:

* engine side, in the engine's steady state (Section 3.3.1): ``T_A = -T_E`` (Eq. 3.7 with
  theta_E'' = 0), so the engine's torque reaches the downstream shaft through A's stator;
* A turns at the relative speed ``omega_A = omega_E - omega_d`` and so carries the
  electrical part of the engine power, ``P_mA = T_A omega_A = -T_E (omega_E - omega_d)``:
  a generator when the engine turns faster than the shaft, a motor when slower (Table 3.1);
* downstream: ``(I_AS + I_B) omega_d' = T_B + T_E - T_brake - T_d`` where T_d drives the
  final drive (Eq. 4.7-4.9 with the vehicle's inertia counted in T_d), so B closes the gap
  between the engine's torque and the torque the trace requires;
* friction brakes act on the final-drive input shaft (the convention of Eq. 5.34) and take
  what regeneration cannot; a step that starts and ends at rest is held by them, the
  powertrain asked for nothing (:func:`held_at_rest`).

The step is backward-facing: given the speed at the start and the target speed at the end of
a step, it computes what every component must do, applies every limit (engine torque and
speed, both machines' envelopes, battery power and current, SOC window) and reports each one
in ``flags``. If the powertrain cannot deliver the acceleration the trace asks for, the
vehicle accelerates as much as it can and the shortfall appears as ``speed_error_mps``.
If the battery cannot absorb what the engine and regeneration would push into it, the engine
torque is derated (as a battery-management system would request) and then the friction
brakes take the rest.

Every method is batch-first: inputs broadcast against each other (scalars included) and the
same code serves one env, a vector env, ECMS candidates, DP grids and design sweeps.
The engine's and the shafts' kinetic energy transients are outside this quasi-static model
(the dynamic fidelity has them).
"""

from __future__ import annotations

import contextlib
import math
from typing import NamedTuple

import numpy as np

from hevgym.params import VehicleParams
from hevgym.physics import _ops as ops
from hevgym.physics import battery as battery_model
from hevgym.physics import engine as engine_model
from hevgym.physics import machine as machine_model
from hevgym.physics import road as road_model
from hevgym.powertrain import ripple_mean

ArrayLike = np.typing.ArrayLike

# Limit flags (bitmask in StepResult.flags).
ENGINE_CLIPPED = 1  # the engine command was outside its speed/torque envelope
A_TORQUE_LIMIT = 2  # machine A could not react the engine torque: engine torque reduced
A_OVERSPEED = 4  # machine A's relative speed exceeds its maximum
B_TORQUE_LIMIT = 8  # machine B's envelope limited its torque
B_OVERSPEED = 16  # machine B's speed exceeds its maximum
BATTERY_DISCHARGE_LIMIT = 32  # battery discharge power/current limit active
BATTERY_CHARGE_LIMIT = 64  # battery charge power/current limit active
SOC_WINDOW = 128  # the SOC window limited the battery current
ENGINE_DERATED = 256  # engine torque reduced because the battery could not absorb it
SHORTFALL = 512  # the vehicle could not follow the trace this step
FRICTION_BRAKE = 1024  # friction brakes active (informational)
# The ripple's peak bus power exceeds what the pack can deliver (vehicles that book the
# ripple's cancellation loss only): the battery's share of that loss is not booked.
RIPPLE_BEYOND_PACK = 2048

# Most passes of the shortfall resolution (each re-applies the limits at the achieved speed;
# it usually settles in one or two, a launch against a full battery in about twenty).
_SHORTFALL_PASSES = 40
# Bisection steps refining the speed reached where the limits loosen at lower speed
# (2^-16 of the gap to the last speed out of reach: 3e-5 m/s for a 2 m/s gap).
_SHORTFALL_REFINE_STEPS = 16
# So a step's speed reached lies below the fastest end speed within reach by at most this
# fraction of the gap it bisected (from the speed after the passes to one out of reach).
SHORTFALL_SPEED_RESOLUTION = 2.0**-_SHORTFALL_REFINE_STEPS

_NO_ERRSTATE = contextlib.nullcontext()

# Shaft speeds whose machine-B terms a powertrain remembers (a few cycles' worth).
_B_SIDE_MEMO_SIZE = 8192

FLAG_NAMES = {
    ENGINE_CLIPPED: "engine_clipped",
    A_TORQUE_LIMIT: "a_torque_limit",
    A_OVERSPEED: "a_overspeed",
    B_TORQUE_LIMIT: "b_torque_limit",
    B_OVERSPEED: "b_overspeed",
    BATTERY_DISCHARGE_LIMIT: "battery_discharge_limit",
    BATTERY_CHARGE_LIMIT: "battery_charge_limit",
    SOC_WINDOW: "soc_window",
    ENGINE_DERATED: "engine_derated",
    SHORTFALL: "shortfall",
    FRICTION_BRAKE: "friction_brake",
    RIPPLE_BEYOND_PACK: "ripple_beyond_pack",
}


def _one_value(x):
    """A field of a single-value step: a Python float (from a NumPy scalar or an array of
    one element), a boolean as a NumPy boolean."""
    if type(x) is np.ndarray:
        x = x.reshape(())[()]
    if type(x) is np.bool_ or type(x) is bool:
        return np.bool_(x)
    return float(x)


def single_value_result(values) -> StepResult:
    """The :class:`StepResult` of one value from :func:`step_result_values`'s fields:
    Python floats, ``engine_on`` a NumPy boolean, ``flags`` a 0-d int64 array. Shared by
    :meth:`EECVT.step` and the power splits."""
    fields = [x if type(x) is float else _one_value(x) for x in values]
    flags = values[25]
    if type(flags) is not np.ndarray or flags.shape != () or flags.dtype != np.int64:
        flags = np.asarray(flags, dtype=np.int64).reshape(())
    fields[25] = flags
    return StepResult._make(fields)


def _broadcast(x, shape: tuple[int, ...]) -> np.ndarray:
    """``np.broadcast_to(x, shape)`` without its overhead when ``x`` already has the shape.

    Same result (a read-only view of the same values); ``np.broadcast_to`` costs several
    microseconds a call, which dominated a scalar step. For a scalar step (shape ``()``)
    the value is returned as a NumPy scalar: immutable like the read-only view, and every
    later operation on it skips the array machinery (twenty times cheaper than on a 0-d
    array).
    """
    if not shape:  # the common single-value case first, without the array machinery
        t = type(x)
        if t is np.float64 or t is np.bool_ or t is np.int64:
            return x
        if t is float:
            return np.float64(x)
    a = np.asarray(x)
    if a.shape == shape:
        if not shape:
            return a[()]
        view = a.view()
        view.flags.writeable = False
        return view
    return np.broadcast_to(a, shape)


def _common_shape(*xs) -> tuple[int, ...]:
    """``np.broadcast_shapes`` of the arguments' shapes; ``()`` at once when none is an array."""
    for x in xs:
        if type(x) is np.ndarray:
            return np.broadcast_shapes(*(ops.shape_of(y) for y in xs))
    return ()


def _ndim(x) -> int:
    """``np.ndim(x)`` for arrays and NumPy or Python scalars."""
    return getattr(x, "ndim", 0)


def _at(x, shape: tuple[int, ...], idx) -> np.ndarray:
    """``np.broadcast_to(x, shape)[idx]`` (the same values, a copy), without
    ``np.broadcast_to``'s cost where ``x`` is an array of that shape already."""
    if type(x) is np.ndarray and x.shape == shape:
        return x[idx]
    return np.broadcast_to(x, shape)[idx]


def _remembered(memo: dict, machine, w_d, compute):
    """``compute()``'s values for a single nonzero shaft speed ``w_d``, remembered in ``memo``.

    A vehicle on a drive cycle meets the same shaft speeds every episode. The values belong
    to ``machine`` (the memo starts afresh when it changes) and the memo is bounded. Zero
    is not remembered, so that 0 and -0 each get their own values. Returns None where
    ``w_d`` is not a single float (or ``np.float64``) or is zero (nothing computed).
    """
    if (type(w_d) is not float and type(w_d) is not np.float64) or w_d == 0.0:
        return None
    if memo.get("machine") is not machine:  # the values are this machine's
        memo.clear()
        memo["machine"] = machine
    hit = memo.get(w_d)
    if hit is None:
        hit = compute()
        if len(memo) > _B_SIDE_MEMO_SIZE:  # bounded: start afresh
            memo.clear()
            memo["machine"] = machine
        memo[w_d] = hit
    return hit


def _smaller_root(qb, qc, disc, none):
    """``2 qc / (-qb + sqrt(disc))`` where ``disc >= 0``, else ``none``: the smaller root of
    ``qa x^2 + qb x + qc`` (``disc = qb^2 - 4 qa qc``) in the form without cancellation.

    Arrays are evaluated under the caller's ``np.errstate`` (both branches, as ``where``
    does). A single value takes one branch and needs no errstate (entering one costs more
    than the root): the division is plain float arithmetic wherever it cannot divide by
    zero or reach an invalid operation, and runs quietly on NumPy scalars otherwise (inf or
    NaN where a float division would raise); the values are NumPy's either way.
    """
    if type(disc) is np.ndarray or type(qb) is np.ndarray or type(qc) is np.ndarray:
        return np.where(disc >= 0.0, 2.0 * qc / (-qb + np.sqrt(disc)), none)
    if not disc >= 0.0:
        return float(none)
    num = 2.0 * qc
    den = -qb + ops.sqrt(disc)
    if 0.0 < abs(den) < math.inf and abs(num) < math.inf:
        return num / den
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.float64(num) / den)  # NumPy's inf or NaN where a float would raise


def held_at_rest(d: Demand) -> tuple[Demand, np.ndarray | float | None]:
    """The demand on the powertrain of a step that starts and ends at rest, and the torque
    the friction brakes hold there.

    A vehicle at rest through a step is held by its brakes: its demand is the road load at
    a standstill (on a grade ``m g sin(theta)`` at the wheels, Eq. 3.3), which the brakes
    react at the wheels, so the final drive and the shaft carry no torque (Eq. 3.4 with
    F_w = 0) and machine B is not asked to hold the vehicle with stall torque, which would
    draw the cells for no motion. This is the forward driver's hold at a stop
    (:func:`hevgym.controllers.driver.holds_at_rest`) for any step that starts and ends at
    rest.

    Returns
    -------
    demand, held_torque
        ``demand`` with no wheel force, final-drive or shaft torque where the step is held
        (``d`` itself where none is), and the shaft torque the brakes hold there [N·m]
        (0 where the step is not held; None where no step is).
    """
    held = (d.speed_start_mps == 0.0) & (d.speed_end_mps == 0.0) & (d.shaft_torque_nm != 0.0)
    if not ops.any_true(held):
        return d, None
    zero = {
        k: ops.where(held, 0.0, getattr(d, k))
        for k in ("wheel_force_n", "final_drive_torque_nm", "shaft_torque_nm")
    }
    return d._replace(**zero), ops.where(held, d.shaft_torque_nm, 0.0)


def decode_flags(flags: int) -> list[str]:
    """Names of the flags set in one ``flags`` value."""
    return [name for bit, name in FLAG_NAMES.items() if int(flags) & bit]


class Demand(NamedTuple):
    """What the trace asks of the powertrain over one step (all [SI], broadcast shape)."""

    speed_start_mps: np.ndarray
    speed_end_mps: np.ndarray
    speed_mean_mps: np.ndarray
    accel_mps2: np.ndarray
    grade: np.ndarray
    drag_reduction: np.ndarray
    shaft_speed_rad_s: np.ndarray  # omega_d at the mean speed
    wheel_force_n: np.ndarray  # F_w: inertia plus road load
    final_drive_torque_nm: np.ndarray  # T_d: final-drive input torque producing F_w
    shaft_torque_nm: np.ndarray  # T_d plus (I_AS + I_B) omega_d': what B and A's stator supply
    rolling_n: np.ndarray
    aero_n: np.ndarray
    grade_n: np.ndarray


class StepResult(NamedTuple):
    """Every signal of one quasi-static step; energies are over the step [J].

    Fields have the step's batch shape; the step of a single value gives Python floats
    (``engine_on`` a NumPy boolean, ``flags`` a 0-d integer array; see
    :func:`single_value_result`).
    """

    speed_mps: np.ndarray  # achieved speed at the end of the step
    speed_ref_mps: np.ndarray  # target speed at the end of the step
    speed_error_mps: np.ndarray  # target minus achieved, end of step
    accel_mps2: np.ndarray
    power_demand_w: np.ndarray  # wheel power the trace asked for, F_w v
    engine_on: np.ndarray
    engine_speed_rad_s: np.ndarray
    engine_torque_nm: np.ndarray
    engine_power_w: np.ndarray
    fuel_rate_g_s: np.ndarray
    fuel_g: np.ndarray
    a_speed_rad_s: np.ndarray
    a_torque_nm: np.ndarray
    a_mech_power_w: np.ndarray
    a_elec_power_w: np.ndarray
    b_speed_rad_s: np.ndarray
    b_torque_nm: np.ndarray
    b_mech_power_w: np.ndarray
    b_elec_power_w: np.ndarray
    brake_torque_nm: np.ndarray
    brake_power_w: np.ndarray
    battery_power_w: np.ndarray  # terminal (bus) power, positive discharging
    battery_current_a: np.ndarray
    battery_voltage_v: np.ndarray
    soc: np.ndarray  # SOC at the end of the step
    flags: np.ndarray
    energy_fuel_j: np.ndarray
    energy_battery_j: np.ndarray  # chemical energy taken from the cells
    energy_aero_j: np.ndarray
    energy_rolling_j: np.ndarray
    energy_grade_j: np.ndarray
    energy_kinetic_j: np.ndarray
    energy_friction_brake_j: np.ndarray
    energy_engine_loss_j: np.ndarray
    energy_machine_a_loss_j: np.ndarray
    energy_machine_b_loss_j: np.ndarray
    energy_battery_loss_j: np.ndarray
    energy_final_drive_loss_j: np.ndarray
    energy_accessory_j: np.ndarray

    def ledger_terms(self) -> dict[str, np.ndarray]:
        """Energy terms keyed as :class:`hevgym.physics.ledger.EnergyLedger` expects."""
        return {
            "fuel": self.energy_fuel_j,
            "battery": self.energy_battery_j,
            "aero": self.energy_aero_j,
            "rolling": self.energy_rolling_j,
            "grade": self.energy_grade_j,
            "kinetic": self.energy_kinetic_j,
            "friction_brake": self.energy_friction_brake_j,
            "engine_loss": self.energy_engine_loss_j,
            "machine_a_loss": self.energy_machine_a_loss_j,
            "machine_b_loss": self.energy_machine_b_loss_j,
            "battery_loss": self.energy_battery_loss_j,
            "final_drive_loss": self.energy_final_drive_loss_j,
            "accessory": self.energy_accessory_j,
        }


def step_result_values(
    reference: Demand,
    achieved: Demand,
    *,
    on,
    flags,
    dt,
    engine_speed_rad_s,
    engine_torque_nm,
    fuel_rate_kg_s,
    fuel_lhv_j_per_kg: float,
    a_speed_rad_s,
    a_torque_nm,
    a_elec_power_w,
    b_speed_rad_s,
    b_torque_nm,
    b_elec_power_w,
    brake_torque_nm,
    brake_speed_rad_s,
    battery_power_w,
    battery_current_a,
    battery_voltage_v,
    battery_chemical_power_w,
    battery_loss_w,
    soc_next,
    kinetic_j,
    final_drive_speed_rad_s,
    accessory_power_w,
    speed_ref_mps=None,
) -> tuple:
    """Every :class:`StepResult` field, in field order, from the signals of a resolved step.

    The one place a step's powers and energy terms are formed from its speeds and torques,
    shared by :meth:`EECVT.step`, the power splits and the failure modes; callers give the
    values their shape. ``reference`` is the trace's demand (the reference speed and the
    wheel power it asked for), ``achieved`` the demand the vehicle met (speed, acceleration,
    road forces). Mechanical powers are ``T omega``; the friction brakes act on the shaft
    turning at ``brake_speed_rad_s``, the final drive's input turns at
    ``final_drive_speed_rad_s``; ``kinetic_j`` is the change of the kinetic energy over the
    step (each architecture counts its own inertias). ``speed_ref_mps`` overrides the
    reference's end speed.
    """
    ref = reference.speed_end_mps if speed_ref_mps is None else speed_ref_mps
    w_e, t_e = engine_speed_rad_s, engine_torque_nm
    p_e = t_e * w_e
    fuel_rate_g_s = 1e3 * fuel_rate_kg_s
    p_fuel = fuel_rate_kg_s * fuel_lhv_j_per_kg
    w_a, t_a, p_ea = a_speed_rad_s, a_torque_nm, a_elec_power_w
    w_b, t_b, p_eb = b_speed_rad_s, b_torque_nm, b_elec_power_w
    p_ma = t_a * w_a
    p_mb = t_b * w_b
    brake_power = brake_torque_nm * brake_speed_rad_s
    vm = achieved.speed_mean_mps
    return (
        achieved.speed_end_mps,  # speed_mps
        ref,  # speed_ref_mps
        ref - achieved.speed_end_mps,  # speed_error_mps
        achieved.accel_mps2,
        reference.wheel_force_n * reference.speed_mean_mps,  # power_demand_w
        on,
        w_e,
        t_e,
        p_e,  # engine_power_w
        fuel_rate_g_s,
        fuel_rate_g_s * dt,  # fuel_g
        w_a,
        t_a,
        p_ma,
        p_ea,
        w_b,
        t_b,
        p_mb,
        p_eb,
        brake_torque_nm,
        brake_power,
        battery_power_w,
        battery_current_a,
        battery_voltage_v,
        soc_next,
        flags,
        p_fuel * dt,  # energy_fuel_j
        battery_chemical_power_w * dt,  # energy_battery_j
        achieved.aero_n * vm * dt,
        achieved.rolling_n * vm * dt,
        achieved.grade_n * vm * dt,
        kinetic_j,
        brake_power * dt,  # energy_friction_brake_j
        (p_fuel - p_e) * dt,  # energy_engine_loss_j
        (p_ea - p_ma) * dt,  # energy_machine_a_loss_j
        (p_eb - p_mb) * dt,  # energy_machine_b_loss_j
        battery_loss_w * dt,
        (achieved.final_drive_torque_nm * final_drive_speed_rad_s
         - achieved.wheel_force_n * vm) * dt,  # energy_final_drive_loss_j
        accessory_power_w * dt + 0.0 * vm,  # energy_accessory_j
    )  # fmt: skip


class EECVT:
    """Quasi-static rigid-shaft EECVT of one vehicle (Eq. 3.7 / 4.7).

    Parameters
    ----------
    vehicle
        The vehicle's parameters.

    Examples
    --------
    >>> from hevgym.params import preset
    >>> pt = EECVT(preset("sedan-ch3"))
    >>> d = pt.demand(10.0, 11.0, dt_s=1.0)
    >>> r = pt.step(d, soc=0.55, engine_on=False, engine_speed_rad_s=0.0,
    ...             engine_torque_nm=0.0, dt_s=1.0)
    >>> bool(r.engine_on), float(r.speed_mps)
    (False, 11.0)
    """

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self.body = vehicle.body
        self.mass_kg = vehicle.mass_kg
        self.equivalent_mass_kg = vehicle.equivalent_mass_kg
        self.downstream_inertia_kg_m2 = vehicle.downstream_inertia_kg_m2
        self.shaft_per_speed = self.body.final_drive_ratio / self.body.wheel_radius_m
        self.optimal_line = engine_model.optimal_line(vehicle.engine)
        self._b_side_memo: dict = {}  # shaft speed -> _b_side's values; "machine" -> B
        self._a_idle_memo: dict = {}  # shaft speed -> _a_idle's values; "machine" -> A

    # --- demand -----------------------------------------------------------------------------

    def demand(
        self,
        speed_start_mps: ArrayLike,
        speed_end_mps: ArrayLike,
        dt_s: ArrayLike,
        grade: ArrayLike = 0.0,
        drag_reduction: ArrayLike = 0.0,
    ) -> Demand:
        """Torque and speed the downstream shaft needs to go from one speed to the next.

        Road load at the step's mean speed and a constant acceleration make the road and
        kinetic energies of a step exact (``m a v_mean dt = m (v1^2 - v0^2) / 2``).
        """
        v0 = ops.as_float(speed_start_mps)
        v1 = ops.as_float(speed_end_mps)
        dt = ops.as_float(dt_s)
        vm = 0.5 * (v0 + v1)
        a = (v1 - v0) / dt
        g = ops.as_float(grade)
        dr = ops.as_float(drag_reduction)
        load = road_model.road_load(self.body, self.mass_kg, vm, g, dr)
        f_w = self.equivalent_mass_kg * a + load.total_n
        t_d = road_model.shaft_torque_for_wheel_force(self.body, f_w)
        t_shaft = t_d + self.downstream_inertia_kg_m2 * self.shaft_per_speed * a
        shape = _common_shape(v0, v1, dt, g, dr)

        def b(x):
            return _broadcast(x, shape)

        return Demand(
            b(v0), b(v1), b(vm), b(a), b(g), b(dr), b(self.shaft_per_speed * vm), b(f_w),
            b(t_d), b(t_shaft), b(load.rolling_n), b(load.aero_n), b(load.grade_n),
        )  # fmt: skip

    def max_accel_for_shaft_torque(self, d: Demand, torque_nm: np.ndarray, dt: np.ndarray):
        """Acceleration reached from ``d.speed_start_mps`` with a given shaft torque.

        Solves ``T = k (m_eq a + F_roll + F_grade + c v_m^2) + I r_f/r a`` with
        ``v_m = v0 + a dt / 2`` for a: a quadratic. ``k = r/(r_f eta)`` on the traction
        branch (``F_w >= 0``) and ``k = r eta / r_f`` where the wheels drive the shaft
        (``F_w < 0``, Eq. 3.4 with the loss reversed, as :meth:`demand` forms T_d): a
        shaft torque below the one that holds ``F_w = 0`` (B regenerating to cover A's
        and the accessories' draw at the battery's floor, say) takes the second branch.
        T rises with a on both branches and they meet at ``F_w = 0``, so the traction
        root is the answer where its wheel force is >= 0 and the other root elsewhere.
        """
        body = self.body
        r_w, r_f, eta = body.wheel_radius_m, body.final_drive_ratio, body.final_drive_efficiency
        c_aero = (0.5 * body.air_density_kg_m3 * body.drag_coefficient * body.frontal_area_m2) * (
            1.0 - d.drag_reduction
        )
        v0 = d.speed_start_mps
        f_const = d.rolling_n + d.grade_n
        half_dt = 0.5 * dt

        def root(k_fd):
            lin = k_fd * self.equivalent_mass_kg + self.downstream_inertia_kg_m2 * (
                self.shaft_per_speed
            )
            # k_fd c (v0 + a dt/2)^2 + lin a + k_fd f_const - T = 0
            qa = k_fd * c_aero * (half_dt * half_dt)
            qb = lin + k_fd * c_aero * v0 * dt
            qc = k_fd * (f_const + c_aero * (v0 * v0)) - torque_nm
            disc = ops.maximum(qb * qb - 4.0 * qa * qc, 0.0)
            return 2.0 * (-qc) / (qb + np.sqrt(disc))  # stable root of the quadratic

        a = root(r_w / (r_f * eta))
        v_m = v0 + a * half_dt
        f_w = self.equivalent_mass_kg * a + f_const + c_aero * (v_m * v_m)
        if not ops.any_true(f_w < 0.0):  # every element on the traction branch
            return a
        return ops.where(f_w < 0.0, root(r_w * eta / r_f), a)

    # --- engine commands --------------------------------------------------------------------

    def engine_point_for_power(self, power_w: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(speed, torque) on the optimal-BSFC line (Eq. 5.4) delivering ``power_w``."""
        return self.optimal_line.point_for_power(power_w)

    def engine_command(self, action: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Map the power-split action u in [-1, 1] to an engine command (on, speed, torque).

        ``P = (u + 1) / 2 * P_max`` where P_max is the optimal-BSFC line's highest power;
        the engine is off when P is below the line's lowest power (its idle-speed point),
        else it runs at the point of the line delivering P (Eq. 5.4). So u = -1 is always
        "engine off" and u = 1 full power. Environments, ECMS and DP share this mapping.
        Values outside [-1, 1] are clipped (callers validate and flag them).
        """
        # np.clip's values (NaN stays NaN) without its wrapper's cost.
        u = ops.minimum(ops.maximum(ops.as_float(action), -1.0), 1.0)
        power = 0.5 * (u + 1.0) * self.optimal_line.max_power_w
        on = power >= self.optimal_line.min_power_w
        if on is False or on is np.False_:  # one value, engine off: the where() gives zeros
            return on, 0.0, 0.0
        w, t = self.optimal_line.point_for_power(power)
        return on, ops.where(on, w, 0.0), ops.where(on, t, 0.0)

    def action_for_engine_power(self, power_w: ArrayLike) -> np.ndarray:
        """Inverse of :meth:`engine_command` for an engine power (0 -> engine off, u = -1)."""
        p = np.asarray(power_w, dtype=float)
        return np.clip(2.0 * p / self.optimal_line.max_power_w - 1.0, -1.0, 1.0)

    # --- the step ---------------------------------------------------------------------------

    def step(
        self,
        demand: Demand,
        soc: ArrayLike,
        engine_on: ArrayLike,
        engine_speed_rad_s: ArrayLike,
        engine_torque_nm: ArrayLike,
        dt_s: ArrayLike,
        _ripple_load_w=None,
    ) -> StepResult:
        """Apply an engine command for one step and resolve every component.

        Parameters
        ----------
        demand
            From :meth:`demand` (the trace's speeds over the step).
        soc
            SOC at the start of the step [-].
        engine_on
            Whether the engine runs (bool array).
        engine_speed_rad_s, engine_torque_nm
            Engine operating point when on; clipped to the engine's envelope (flagged).
        dt_s
            Step length [s].

        A vehicle with ``ripple_cancellation_loss`` books the mean loss of cancelling the
        engine's torque ripple (:mod:`hevgym.powertrain.ripple_mean`): the step is resolved
        once, and again with the battery's window narrowed by the ripple's mean extra bus
        power found there (``_ripple_load_w``), so the mean terminal power with that loss
        keeps to the window up to the change of the loss between the two resolutions.
        """
        v = self.vehicle
        eng = v.engine
        d = demand
        dt = ops.as_float(dt_s)
        soc = ops.as_float(soc)
        w_cmd = ops.as_float(engine_speed_rad_s)
        t_cmd = ops.as_float(engine_torque_nm)
        on = ops.as_bool(engine_on)
        shape = _common_shape(d.speed_end_mps, soc, on, w_cmd, t_cmd, dt)
        on = _broadcast(on, shape)
        # One value: flags accumulate in a Python int (returned as a 0-d array, as ever).
        flags = np.zeros(shape, dtype=np.int64) if shape else 0

        # Engine envelope (Eq. 5.3). An engine that is off everywhere (one env driving
        # electrically) skips the envelope: the where() below would give zeros.
        engine_off = not shape and not on
        if engine_off:
            w_e = t_e = 0.0
        else:
            w_e, t_wot, t_e = self._engine_envelope(on, w_cmd, t_cmd)
            clipped = on & ((abs(w_e - w_cmd) > 1e-9) | (abs(t_e - t_cmd) > 1e-9))
            flags |= ops.where(clipped, ENGINE_CLIPPED, 0)

        t_e_env = t_e  # engine torque within its own envelope

        # Battery terminal-power window: BMS limits and the SOC window over this step. The
        # pack's table values at this SOC serve the window and the battery's response.
        pack = battery_model.pack_values(v.battery, soc)
        p_dis_max, p_chg_max, window_flags = self.battery_window(soc, dt, pack)
        if _ripple_load_w is not None:  # the ripple's mean loss is drawn from the window
            p_dis_max = p_dis_max - _ripple_load_w[0]
            p_chg_max = p_chg_max + _ripple_load_w[1]

        d, w_d, w_a, t_b, t_brk, t_e, lim_flags, t_a_cap, p_ea, p_eb = self._traction(
            d, shape, w_e, t_e_env, p_dis_max, p_chg_max, dt
        )
        flags |= lim_flags
        over_a = (flags & A_TORQUE_LIMIT) != 0
        t_cmd_env = ops.minimum(ops.maximum(t_cmd, 0.0), t_a_cap)
        derated = t_e < ops.where(on, t_cmd_env, 0.0) - 1e-9
        flags |= ops.where(derated & ops.logical_not(over_a), ENGINE_DERATED, 0)
        flags |= ops.where(t_brk > 0.0, FRICTION_BRAKE, 0)
        flags |= ops.where(
            (flags & (BATTERY_DISCHARGE_LIMIT | BATTERY_CHARGE_LIMIT)) != 0, window_flags, 0
        )
        if not shape:
            flags = np.array(flags, dtype=np.int64)

        # Powers and energies.
        t_a = -t_e
        if p_ea is None:  # else B's bounds computed it at this very torque and speed
            p_ea = machine_model.electrical_power_w(v.machine_a, t_a, w_a)
        if p_eb is None:  # else B's bounds computed it at this very torque and speed
            p_eb = machine_model.electrical_power_w(v.machine_b, t_b, w_d)
        p_bus = p_ea + p_eb + v.accessory_power_w
        batt = battery_model.solve(v.battery, soc, p_bus, pack)
        if v.ripple_cancellation_loss and not engine_off:
            p_bus_plain = p_bus
            p_ea, p_eb, p_bus, batt, beyond = self._with_ripple_loss(
                d, on, t_e, w_a, t_b, w_d, soc, pack, p_ea, p_eb, p_bus, batt
            )
            if _ripple_load_w is None:  # resolve again inside the narrowed window
                return self.step(
                    demand, soc, engine_on, engine_speed_rad_s, engine_torque_nm, dt_s,
                    _ripple_load_w=self._ripple_load(on, soc, pack, p_bus_plain, p_bus, batt),
                )  # fmt: skip
            if np.ndim(flags):
                flags = flags | np.where(beyond, RIPPLE_BEYOND_PACK, 0)
            elif beyond:
                flags = np.array(int(flags) | RIPPLE_BEYOND_PACK, dtype=np.int64)
        if engine_off:  # an engine that is off burns nothing (fuel_rate_kg_s is 0 there)
            fuel_rate = 0.0
        else:  # the envelope's WOT torque at w_e is the map's (see fuel_rate_kg_s)
            fuel_rate = engine_model.fuel_rate_kg_s(eng, t_e, w_e, t_wot)
        v0, v1 = d.speed_start_mps, d.speed_end_mps
        w_d0 = self.shaft_per_speed * v0
        w_d1 = self.shaft_per_speed * v1
        kinetic = 0.5 * self.equivalent_mass_kg * (v1 * v1 - v0 * v0)
        kinetic = kinetic + 0.5 * self.downstream_inertia_kg_m2 * (w_d1 * w_d1 - w_d0 * w_d0)
        values = step_result_values(
            demand, d, on=on, flags=flags, dt=dt, engine_speed_rad_s=w_e, engine_torque_nm=t_e,
            fuel_rate_kg_s=fuel_rate, fuel_lhv_j_per_kg=eng.fuel_lhv_j_per_kg,
            a_speed_rad_s=w_a, a_torque_nm=t_a, a_elec_power_w=p_ea, b_speed_rad_s=w_d,
            b_torque_nm=t_b, b_elec_power_w=p_eb, brake_torque_nm=t_brk, brake_speed_rad_s=w_d,
            battery_power_w=p_bus, battery_current_a=batt.current_a,
            battery_voltage_v=batt.terminal_voltage_v,
            battery_chemical_power_w=batt.chemical_power_w, battery_loss_w=batt.loss_w,
            soc_next=soc + batt.soc_rate_per_s * dt, kinetic_j=kinetic,
            final_drive_speed_rad_s=w_d, accessory_power_w=v.accessory_power_w,
        )  # fmt: skip
        if not shape:
            return single_value_result(values)
        fields = [_broadcast(x, shape) for x in values]
        fields[5], fields[25] = on, flags  # already of the full shape
        return StepResult._make(fields)

    def unmet_torque(
        self,
        demand: Demand,
        soc: np.ndarray,
        engine_on: np.ndarray,
        engine_speed_rad_s: np.ndarray,
        engine_torque_nm: np.ndarray,
        dt_s: np.ndarray,
    ) -> np.ndarray:
        """Shaft torque the powertrain cannot supply for ``demand`` [N m].

        The demand's shaft torque less what machine B, the engine and the brakes give once
        every limit applies (the engine's and A's envelopes, B's bounds, the battery window
        at ``soc``): within round-off of zero where the demand is within reach, positive
        where it is not. It is the test :meth:`step`'s shortfall resolution makes at each
        speed it tries, so where a step falls short it is within round-off of zero at the
        speed reached and positive at any higher end speed (the demand's shaft torque rises
        with the end speed far faster than the limits move: the contraction that resolution
        relies on). The arguments are those of :meth:`step`.
        """
        on = np.asarray(engine_on, dtype=bool)
        w_e, _, t_e = self._engine_envelope(
            on, np.asarray(engine_speed_rad_s, dtype=float), np.asarray(engine_torque_nm, float)
        )
        p_dis, p_chg, _ = self.battery_window(np.asarray(soc, dtype=float), np.asarray(dt_s))
        _, _, t_b, t_brk, t_e, *_ = self._resolve(demand, w_e, t_e, p_dis, p_chg)
        return demand.shaft_torque_nm - (t_b + t_e - t_brk)

    def speed_reached(
        self,
        demand: Demand,
        engine_on: np.ndarray,
        engine_speed_rad_s: np.ndarray,
        engine_torque_nm: np.ndarray,
        dt_s: np.ndarray,
        p_discharge_max_w: np.ndarray,
        p_charge_max_w: np.ndarray,
    ) -> np.ndarray:
        """End speed a step reaches when the battery's terminal-power window is given [m/s].

        :meth:`step` resolves the same limits inside the window its SOC gives
        (:meth:`battery_window`); here the window is the caller's, so it serves bounds over
        every SOC (:mod:`hevgym.powertrain.reach`). The trace's end speed where the demand
        is within reach, else the shortfall resolution's speed. A vehicle's ripple loss is
        not booked (in :meth:`step` it narrows the window's discharge side and widens its
        charge side, so a step of such a vehicle can end faster than this speed). The other
        arguments are those of :meth:`step`.
        """
        on = np.asarray(engine_on, dtype=bool)
        w_cmd = np.asarray(engine_speed_rad_s, dtype=float)
        t_cmd = np.asarray(engine_torque_nm, dtype=float)
        dt = np.asarray(dt_s, dtype=float)
        p_dis = np.asarray(p_discharge_max_w, dtype=float)
        p_chg = np.asarray(p_charge_max_w, dtype=float)
        shape = _common_shape(demand.speed_end_mps, on, w_cmd, t_cmd, dt, p_dis, p_chg)
        w_e, _, t_e = self._engine_envelope(_broadcast(on, shape), w_cmd, t_cmd)
        d = self._traction(demand, shape, w_e, t_e, p_dis, p_chg, dt)[0]
        return _broadcast(d.speed_end_mps, shape)

    # --- internals --------------------------------------------------------------------------

    def _traction(self, d: Demand, shape, w_e, t_e_env, p_dis_max, p_chg_max, dt):
        """:meth:`_resolve`, and where B at its upper bound cannot close the gap, the speed
        the vehicle does reach with every limit applied again there
        (:meth:`_resolve_shortfall`). A step at rest is held by the brakes
        (:func:`held_at_rest`).

        Returns ``(d, w_d, w_a, t_b, t_brk, t_e, flags, t_a_cap, p_ea, p_eb)``: ``d`` the
        demand of the speed reached, the rest as :meth:`_resolve` returns them.
        """
        d, t_held = held_at_rest(d)
        w_d, w_a, t_b, t_brk, t_e, flags, t_a_cap, p_ea, p_eb = self._resolve(
            d, w_e, t_e_env, p_dis_max, p_chg_max
        )
        short = (t_b + t_e - t_brk) < d.shaft_torque_nm - 1e-6
        if ops.any_true(short):
            flags |= ops.where(short, SHORTFALL, 0)
            d, t_b, t_brk, t_e, f_short = self._resolve_shortfall(
                d, short, shape, w_e, t_e_env, t_b, t_e, t_brk, p_dis_max, p_chg_max, dt
            )
            flags |= f_short
            w_d = d.shaft_speed_rad_s
            w_a = w_e - w_d
            t_a_cap = machine_model.max_torque_nm(self.vehicle.machine_a, w_a)
            p_ea = p_eb = None  # the machines' speeds and torques changed
        if t_held is not None:
            # The brakes' holding torque, shaft-equivalent as the step reports brake torque:
            # T_B + T_E - T_brk = T_shaft with the road's standstill demand (negative on an
            # uphill, where they keep the vehicle from rolling back). No work at rest.
            t_brk = t_brk - t_held
            flags |= ops.where(t_held != 0.0, FRICTION_BRAKE, 0)
        return d, w_d, w_a, t_b, t_brk, t_e, flags, t_a_cap, p_ea, p_eb

    def _engine_envelope(self, on, w_cmd, t_cmd):
        """The commanded engine point within the engine's envelope (Eq. 5.3): ``(speed,
        WOT torque there, torque)``; zero where the engine is off."""
        eng = self.vehicle.engine
        w_e = ops.where(on, ops.clip(w_cmd, eng.idle_speed_rad_s, eng.max_speed_rad_s), 0.0)
        t_wot = engine_model.wot_torque_nm(eng, w_e)
        return w_e, t_wot, ops.where(on, ops.clip(t_cmd, 0.0, t_wot), 0.0)

    def _ripple_load(self, on, soc, pack, p_bus_plain, p_bus, batt):
        """How far the ripple's mean loss narrows the battery window: (discharge, charge) [W].

        The window's limits are currents (BMS, SOC window) turned into terminal powers. The
        mean current with the ripple exceeds the current of the mean terminal power (Eq.
        3.26 is convex in P: by R var(I)), so on the discharge side the window narrows by
        the power whose current the mean current is, on the charge side by the mean power
        itself (the mean current then keeps to the charge limits as well). Zero where the
        engine does not fire.
        """
        i_m = batt.current_a
        # (The current has the sign of the power it carries: it picks the resistance.)
        r_m = battery_model.resistance_ohm(self.vehicle.battery, soc, i_m, pack)
        p_equiv = pack.ocv_v * i_m - r_m * (i_m * i_m)
        return (
            ops.where(on, ops.maximum(p_equiv - p_bus_plain, 0.0), 0.0),
            ops.where(on, ops.maximum(p_bus - p_bus_plain, 0.0), 0.0),
        )

    def _with_ripple_loss(self, d, on, t_e, w_a, t_b, w_d, soc, pack, p_ea, p_eb, p_bus, batt):
        """The step's bus powers, battery response and where the ripple is beyond the pack.

        :func:`hevgym.powertrain.ripple_mean.period_mean` where the engine fires; the
        values without the ripple elsewhere (bit for bit). B carries the ripple unless the
        vehicle stands still over the step (the brakes hold the shaft then).
        """
        moving = (d.speed_start_mps != 0.0) | (d.speed_end_mps != 0.0)
        a_m, b_m, batt_m = ripple_mean.period_mean(
            self.vehicle, on, moving, t_e, -t_e, w_a, t_b, w_d, soc, pack
        )
        aux = self.vehicle.accessory_power_w
        bus_m = a_m + b_m + aux
        # Beyond the pack's maximum power at some crank angle the battery cannot follow the
        # ripple: it is solved at the mean bus power there (flagged by the caller).
        beyond = batt_m.infeasible
        if np.any(beyond):
            at_mean = battery_model.solve(self.vehicle.battery, soc, bus_m, pack)
            batt_m = battery_model.BatteryState(
                *(np.where(beyond, x, m) for x, m in zip(at_mean, batt_m, strict=True))
            )
        if not np.ndim(on):  # one value whose engine fires
            return (
                float(a_m),
                float(b_m),
                float(bus_m),
                battery_model.BatteryState(*(x[()] for x in batt_m)),
                bool(beyond),
            )
        sel = np.asarray(on)
        a_out = np.where(sel, a_m, p_ea)
        b_out = np.where(sel, b_m, p_eb)
        bus = np.where(sel, bus_m, p_bus)
        batt_out = battery_model.BatteryState(
            *(np.where(sel, m, x) for m, x in zip(batt_m, batt, strict=True))
        )
        return a_out, b_out, bus, batt_out, sel & beyond

    def _resolve(self, d: Demand, w_e, t_e, p_dis_max, p_chg_max):
        """Machine A's cap and machine B's torque for a demand (speeds follow from it).

        Returns ``(w_d, w_a, t_b, t_brk, t_e, flags, t_a_cap, p_ea, p_eb)``; ``t_a_cap``
        is A's torque envelope at ``w_a``, ``p_ea`` and ``p_eb`` the machines' electrical
        powers there or None where they were not formed (see :meth:`_resolve_b`).
        """
        v = self.vehicle
        w_d = d.shaft_speed_rad_s
        w_a = w_e - w_d
        # A single element whose engine stands still (engine off) looks A's terms up by
        # the shaft speed alone (see _a_idle).
        idle_a = None
        if type(w_e) is float and w_e == 0.0 and type(t_e) is float and t_e == 0.0:
            idle_a = self._a_idle(w_d)
        # A reacts the engine torque (T_A = -T_E): its envelope caps the engine torque.
        if idle_a is None:
            t_a_cap = machine_model.max_torque_nm(v.machine_a, w_a)
        else:
            t_a_cap = idle_a[0]
        over_a = t_e > t_a_cap + 1e-9
        t_e = ops.minimum(t_e, t_a_cap)
        flags = ops.where(over_a, A_TORQUE_LIMIT, 0)
        flags |= ops.where(abs(w_a) > v.machine_a.max_speed_rad_s, A_OVERSPEED, 0)
        flags |= ops.where(abs(w_d) > v.machine_b.max_speed_rad_s, B_OVERSPEED, 0)
        t_b, t_brk, t_e, lim_flags, p_ea, p_eb = self._resolve_b(
            d, w_d, w_a, w_e, t_e, p_dis_max, p_chg_max, None if idle_a is None else idle_a[1]
        )
        return w_d, w_a, t_b, t_brk, t_e, flags | lim_flags, t_a_cap, p_ea, p_eb

    def _resolve_shortfall(
        self, d, short, shape, w_e, t_e_env, t_b, t_e, t_brk, p_dis_max, p_chg_max, dt
    ):
        """Where the trace is out of reach: the speed reached and the torques there.

        The vehicle reaches a lower speed than the trace's, where A turns faster relative
        to its stator (a tighter envelope, more generated power). So the limits are applied
        again at the achieved speed, and the achieved speed found again from the torque
        available there, until the limits hold at the speed reached: a monotone sequence of
        lower speeds; each pass shrinks the remaining violation by a factor of order
        ``dt T_A r_f / (omega_A m_eq r_w)`` (usually one or two passes; a launch against a
        full battery, where the engine is derated to what B consumes, takes about twenty).
        Where the limits loosen at the lower speed instead, the speed reached is refined
        by bisection up to the fastest one at which they hold. Works on the elements that
        fall short only; returns full-shape arrays.
        """
        k = np.flatnonzero(np.broadcast_to(short, shape))

        def sub(x):
            return np.broadcast_to(x, shape).ravel()[k]

        def put(full, part):
            # C order so that reshape(-1) is a view (of Fortran-ordered inputs it is a copy).
            out = np.array(
                np.broadcast_to(full, shape), dtype=np.result_type(full, part), order="C"
            )
            out.reshape(-1)[k] = part
            return out

        ds = Demand(*(sub(x).astype(float) for x in d))  # writable copies
        w_e_s, t_env_s, dis_s, chg_s, dt_s = (sub(x) for x in (w_e, t_e_env, p_dis_max,
                                                               p_chg_max, dt))  # fmt: skip
        t_b_s, t_e_s, t_brk_s = (sub(x).astype(float) for x in (t_b, t_e, t_brk))
        f_s = np.zeros(k.size, dtype=np.int64)
        pending = np.ones(k.size, dtype=bool)

        def advance(j):
            """Achieved speed from the torque available at the current one (elements j)."""
            dj, t_b_j, t_brk_j = self.apply_shortfall(
                Demand(*(x[j] for x in ds)), np.ones(j.size, dtype=bool), t_b_s[j], t_e_s[j],
                t_brk_s[j], dt_s[j],
            )  # fmt: skip
            for x, y in zip(ds, dj, strict=True):
                x[j] = y
            t_b_s[j], t_brk_s[j] = t_b_j, t_brk_j

        above = ds.speed_end_mps.copy()  # a speed known to be out of reach (the trace's)
        for _ in range(_SHORTFALL_PASSES):
            j = np.flatnonzero(pending)
            above[j] = ds.speed_end_mps[j]
            advance(j)
            dj = Demand(*(x[j] for x in ds))
            _, _, t_b2, t_brk2, t_e2, f2, *_ = self._resolve(dj, w_e_s[j], t_env_s[j], dis_s[j],
                                                            chg_s[j])  # fmt: skip
            # At a standstill the brakes hold whatever B cannot (no power flows there).
            hold = (dj.speed_end_mps <= 0.0) & (dj.speed_start_mps <= 0.0)
            gap = dj.shaft_torque_nm - (t_b2 + t_e2 - t_brk2)
            t_b_s[j], t_brk_s[j], t_e_s[j] = t_b2, t_brk2, t_e2
            f_s[j] |= f2
            pending[j] = ~hold & (gap > 1e-9 * (1.0 + np.abs(dj.shaft_torque_nm)))
            if not np.any(pending):
                break
        else:  # what is left is below round-off after the passes: balance the shaft
            advance(np.flatnonzero(pending))
        # Where the limits hold with room to spare at the speed reached (they loosen at lower
        # speed: B's constant-power envelope, a battery-limited B), the vehicle can go a
        # little faster: bisect between that speed and the last one out of reach.
        j = np.flatnonzero(~pending & (above > ds.speed_end_mps + 1e-9))
        if j.size:  # keep those with room: B's upper bound above the torque it gives
            t_env, t_hi_batt, _, _ = self.b_torque_bounds(ds.shaft_speed_rad_s[j],
                                                    w_e_s[j] - ds.shaft_speed_rad_s[j],
                                                    t_e_s[j], dis_s[j], chg_s[j])  # fmt: skip
            room = np.minimum(t_env, t_hi_batt) - t_b_s[j]
            j = j[room > 1e-9 * (1.0 + np.abs(ds.shaft_torque_nm[j]))]
        if j.size:
            lo, hi = ds.speed_end_mps[j].copy(), above[j].copy()
            best = [ds[n][j].copy() for n in range(len(ds))]
            best_t = [t_b_s[j].copy(), t_brk_s[j].copy(), t_e_s[j].copy(), f_s[j].copy()]
            v0, g, dr = ds.speed_start_mps[j], ds.grade[j], ds.drag_reduction[j]
            for _ in range(_SHORTFALL_REFINE_STEPS):
                mid = 0.5 * (lo + hi)
                dm = self.demand(v0, mid, dt_s[j], g, dr)
                _, _, t_b2, t_brk2, t_e2, f2, *_ = self._resolve(dm, w_e_s[j], t_env_s[j],
                                                                dis_s[j], chg_s[j])  # fmt: skip
                ok = dm.shaft_torque_nm - (t_b2 + t_e2 - t_brk2) <= 1e-9 * (
                    1.0 + np.abs(dm.shaft_torque_nm)
                )
                lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
                best = [np.where(ok, x, b) for x, b in zip(dm, best, strict=True)]
                best_t = [np.where(ok, x, b) for x, b in zip((t_b2, t_brk2, t_e2, f2), best_t,
                                                              strict=True)]  # fmt: skip
            for x, y in zip(ds, best, strict=True):
                x[j] = y
            t_b_s[j], t_brk_s[j], t_e_s[j] = best_t[:3]
            f_s[j] |= best_t[3]
        # B closes the last round-off gap so the shaft balance (and the ledger) is exact; a
        # round-off brake torque (the achieved demand is B's bound to the last ulp) is none.
        t_brk_s = np.where(t_brk_s > 1e-9 * (1.0 + np.abs(ds.shaft_torque_nm)), t_brk_s, 0.0)
        moving = ~((ds.speed_end_mps <= 0.0) & (ds.speed_start_mps <= 0.0))
        t_b_s = np.where(moving, ds.shaft_torque_nm - t_e_s + t_brk_s, t_b_s)
        d_full = Demand(*(put(x, y) for x, y in zip(d, ds, strict=True)))
        return (d_full, put(t_b, t_b_s), put(t_brk, t_brk_s), put(t_e, t_e_s),
                put(np.zeros(shape, dtype=np.int64), f_s))  # fmt: skip

    def battery_window(
        self, soc: np.ndarray, dt: np.ndarray, pack: battery_model.PackValues | None = None
    ):
        """Terminal power limits from the BMS and from keeping SOC inside its window.

        Building block shared with the failure modes and the power splits. ``pack`` is
        :func:`hevgym.physics.battery.pack_values` at ``soc`` when the caller has it.

        Returns
        -------
        p_discharge_max_w, p_charge_max_w, flags
            Largest terminal power the pack may deliver and absorb over a step of ``dt``
            from ``soc`` [W], and :data:`SOC_WINDOW` where the SOC window is the tighter one.
        """
        bp = self.vehicle.battery
        soc = ops.as_float(soc)
        dt = ops.as_float(dt)
        if pack is None:
            pack = battery_model.pack_values(bp, soc)
        p_dis, p_chg = battery_model.power_limits_w(bp, soc, pack)
        v_oc, r_dis, r_chg = pack
        i_dis_w = ops.maximum(soc - bp.soc_min, 0.0) * bp.capacity_c / dt
        i_chg_w = ops.maximum(bp.soc_max - soc, 0.0) * bp.capacity_c / dt
        i_dis_w = ops.minimum(i_dis_w, v_oc / (2.0 * r_dis))
        p_dis_w = v_oc * i_dis_w - r_dis * (i_dis_w * i_dis_w)
        p_chg_w = v_oc * i_chg_w + r_chg * (i_chg_w * i_chg_w)
        window = ops.where((p_dis_w < p_dis) | (p_chg_w < p_chg), SOC_WINDOW, 0)
        return ops.minimum(p_dis, p_dis_w), ops.minimum(p_chg, p_chg_w), window

    def _b_side(self, w_d):
        """What B's bounds need of B at shaft speed ``w_d`` alone, whatever the engine does:
        ``(envelope, zero-torque bus power, bus_power_coefficients)``.

        A single nonzero value is remembered per machine B (:func:`_remembered`).
        """
        mb = self.vehicle.machine_b

        def compute():
            return (
                machine_model.max_torque_nm(mb, w_d),
                machine_model.electrical_power_w(mb, 0.0, w_d),
                machine_model.bus_power_coefficients(mb, w_d),
            )

        hit = _remembered(self._b_side_memo, mb, w_d, compute)
        return compute() if hit is None else hit

    def _a_idle(self, w_d):
        """Machine A's envelope and bus power where the engine stands still (speed and
        torque zero, ``w_A = 0 - w_d``), remembered per single shaft speed as
        :meth:`_b_side` is: ``(max_torque_nm, electrical_power_w at T_A = -0)``.

        An engine that is off meets the same shaft speeds every episode; the values are
        those :meth:`_resolve` computes otherwise (the sign of the zero torque changes
        neither, see :func:`machine.electrical_power_w`). Returns None for zero or a
        non-scalar speed.
        """
        ma = self.vehicle.machine_a

        def compute():
            w_a = 0.0 - w_d
            return (
                machine_model.max_torque_nm(ma, w_a),
                machine_model.electrical_power_w(ma, -0.0, w_a),
            )

        return _remembered(self._a_idle_memo, ma, w_d, compute)

    def b_torque_bounds(self, w_d, w_a, t_e, p_dis_max, p_chg_max, b_side=None):
        """B's torque bounds from its envelope and from the battery's power window.

        Building block shared with the failure modes. Returns ``(t_env, t_hi_batt,
        t_lo_batt, charge_binds)``: B's envelope magnitude, the upper bound the discharge
        limit sets, the lower bound the charge limit sets [N·m], and where that charge bound
        really binds. On the generating branch the smaller-current
        root is used: beyond B's maximum-regeneration torque more braking torque would only
        heat the copper, so the friction brakes take it instead. The shaft speed is >= 0.
        ``b_side`` is :meth:`_b_side` at ``w_d`` when the caller has it (it does not depend
        on the engine).
        """
        v = self.vehicle
        t_env, idle, coeffs = self._b_side(w_d) if b_side is None else b_side
        p_ea = machine_model.electrical_power_w(v.machine_a, -t_e, w_a)
        t_hi_batt = self._b_discharge_bound(w_d, p_ea, p_dis_max, idle, coeffs)
        t_lo_batt, charge_binds = self._b_charge_bound(w_d, p_ea, p_chg_max, idle, coeffs)
        return t_env, t_hi_batt, t_lo_batt, charge_binds

    def _b_discharge_bound(self, w_d, p_ea, p_dis_max, idle, coeffs=None):
        """B's upper torque bound from the discharge limit (``p_ea``: A's electrical power,
        ``idle``: B's at zero torque, ``coeffs``: B's bus-power coefficients, optional)."""
        v = self.vehicle
        budget_hi = p_dis_max - p_ea - v.accessory_power_w  # most B may draw
        return machine_model.torque_for_electrical_power(
            v.machine_b, budget_hi, w_d, budget_hi >= idle, coeffs
        )

    def _b_charge_bound(self, w_d, p_ea, p_chg_max, idle, coeffs=None):
        """B's lower torque bound from the charge limit and whether it binds.

        ``p_ea`` is A's electrical power and ``idle`` B's at zero torque. Where no B torque
        reaches the charge budget (more charge power is allowed than B can generate at its
        maximum-regeneration torque, e.g. at a standstill) the battery does not bind: the
        bound is B's maximum regeneration and the brakes take the rest. ``coeffs`` is
        B's :func:`machine.bus_power_coefficients` at ``w_d`` when the caller has them.
        """
        t_lo_batt, budget_lo = self._b_charge_torque(w_d, p_ea, p_chg_max, idle, coeffs)
        return t_lo_batt, self._b_charge_binds(w_d, t_lo_batt, budget_lo)

    def _b_charge_torque(self, w_d, p_ea, p_chg_max, idle, coeffs=None):
        """The torque half of :meth:`_b_charge_bound`: ``(t_lo_batt, budget_lo)``, B's
        charge-limit torque and the least bus power B may draw."""
        v = self.vehicle
        budget_lo = -p_chg_max - p_ea - v.accessory_power_w  # least B may draw
        t_lo_batt = machine_model.torque_for_electrical_power(
            v.machine_b, budget_lo, w_d, budget_lo > idle, coeffs
        )
        return t_lo_batt, budget_lo

    def _b_charge_binds(self, w_d, t_lo_batt, budget_lo):
        """The other half of :meth:`_b_charge_bound`: whether B's torque ``t_lo_batt``
        really reaches the charge budget (else B's maximum regeneration is the bound)."""
        p_lo = machine_model.electrical_power_w(self.vehicle.machine_b, t_lo_batt, w_d)
        return p_lo <= budget_lo + 1e-9 * abs(budget_lo) + 1e-6

    def _derate_ok(self, mid, sub, shaft, t_env_b, idle_b, coeffs_b=None):
        """The derating bisection's test: does engine torque ``mid`` leave B a torque?

        ``t_env_b``, ``idle_b`` and ``coeffs_b`` (optional) are B's envelope, zero-torque
        power and bus-power coefficients at ``sub[0]`` (they do not depend on ``mid``;
        :meth:`b_torque_bounds` computes the same values).
        """
        return self._derate_test(mid, sub, shaft, t_env_b, idle_b, coeffs_b)[0]

    def _derate_test(self, mid, sub, shaft, t_env_b, idle_b, coeffs_b=None):
        """:meth:`_derate_ok` and what it computed on the way: ``(ok, p_ea, t_lo, binds)``,
        A's electrical power and B's charge-limit bound at engine torque ``mid``."""
        p_ea = machine_model.electrical_power_w(self.vehicle.machine_a, -mid, sub[1])
        t_lo_m, binds_m = self._b_charge_bound(sub[0], p_ea, sub[3], idle_b, coeffs_b)
        ok = (ops.maximum(-t_env_b, t_lo_m) <= shaft - mid + 1e-9) | ops.logical_not(binds_m)
        return ok, p_ea, t_lo_m, binds_m

    def _derate_ok_one(self, mid, sub, shaft, t_env_b, idle_b, coeffs_b=None) -> bool:
        """:meth:`_derate_ok` of a single element, evaluated lazily: where B's charge-limit
        torque already leaves room, whether the bound binds is not needed (the test is
        ``room | ~binds``), so B's bus power at that torque is not computed."""
        p_ea = machine_model.electrical_power_w(self.vehicle.machine_a, -mid, sub[1])
        t_lo_m, budget_lo = self._b_charge_torque(sub[0], p_ea, sub[3], idle_b, coeffs_b)
        if ops.maximum(-t_env_b, t_lo_m) <= shaft - mid + 1e-9:
            return True
        return not self._b_charge_binds(sub[0], t_lo_m, budget_lo)

    def _derate_engine(self, hi, sub, shaft, b_side=None):
        """Largest engine torque in ``[0, hi]`` that passes :meth:`_derate_ok` (shape (c,)).

        See :meth:`_derate`, which also returns, for a single element, B's charge-limit
        bound at the result.
        """
        return self._derate(hi, sub, shaft, b_side)[0]

    def _derate(self, hi, sub, shaft, b_side=None):
        """:meth:`_derate_engine` and, for a single element (``hi`` a scalar) whose result
        is the checked closed-form candidate, ``(p_ea, t_lo_batt, binds)`` there (the
        candidate's test computed them; :meth:`b_torque_bounds` would again), else None.

        In closed form instead of 30 bisection steps. Each machine's bus power is
        ``T omega + eta_p |T omega| + a T^2 + d`` (:func:`machine.bus_power_coefficients`),
        so with A's torque ``-T_E`` and B's ``u = T_shaft - T_E`` the charge-limit boundary
        ``g(T_E) = P_A + P_B + P_acc + P_chg,max = 0`` (the bus absorbs exactly the charge
        power allowed) is a quadratic in T_E on each piece of constant sign of u. g falls as
        T_E rises (A generates more, B needs less), so the boundary is its smaller root:
        on ``u >= 0`` if that root has ``T_E <= T_shaft``, else on ``u < 0``. B must also
        stay within its envelope (``T_E <= T_shaft + T_B,max``) and on the near side of
        its maximum-regeneration torque (the charge bound is the smaller-current root).
        Below the root of ``h(T_E) = P_A + P_acc + P_chg,max + min P_B`` the charge limit
        does not bind at all (B cannot reach it; the brakes take the rest), which passes
        the test as well: the boundary is the larger of the two.

        Every element is checked with the bisection's own test: the result must pass and
        a torque ``5e-10 hi`` above it fail (finer than 30 bisection steps' ``2^-30 hi``).
        A candidate confirmed at or above the smallest bisection midpoint ``2^-30 hi`` is
        the result (the test is monotone in T_E, so that midpoint passes too); otherwise,
        where that midpoint fails, the result is 0, as 30 steps give. Elements confirmed by
        neither (about 1 in 10^4 random states, at round-off-sized margins the quadratics
        do not resolve) take the bisection.
        ``b_side`` is :meth:`_b_side` at ``sub[0]`` when the caller has it.
        """
        v = self.vehicle
        ma, mb = v.machine_a, v.machine_b
        w_d, w_a, _, p_chg = sub
        a_a, d_a = machine_model.bus_power_coefficients(ma, w_a)
        if b_side is None:
            b_side = self._b_side(w_d)
        t_env_b, idle_b, (a_b, d_b) = b_side
        k_a = ma.efficiency_penalty * abs(w_a) - w_a  # P_A's linear coefficient in T_E >= 0
        qa = a_a + a_b
        c0 = a_b * (shaft * shaft) + d_a + d_b + v.accessory_power_w + p_chg
        pen_b = mb.efficiency_penalty * abs(w_d)
        one = _ndim(hi) == 0  # a single element: scalar tests beat a (1, 3) batch
        # A batch: one errstate for the roots and the probes (entering one costs 1.5 us;
        # the probes' arithmetic has no division that can reach zero). A single element's
        # roots need none (see _smaller_root).
        quiet = _NO_ERRSTATE if one else np.errstate(divide="ignore", invalid="ignore")
        with quiet:
            roots = []
            for k_b in (w_d + pen_b, w_d - pen_b):  # B motoring (u >= 0), generating (u < 0)
                qb = k_a - 2.0 * a_b * shaft - k_b
                qc = c0 + k_b * shaft
                disc = qb * qb - 4.0 * qa * qc
                # The smaller root (-qb > 0 where it holds). No real root: g > 0 on the
                # whole piece, the charge limit never binds there.
                roots.append(_smaller_root(qb, qc, disc, np.inf))
            # The vertex of B's generating parabola (maximum regeneration), u* = -k / 2 a_B.
            k_gen = w_d - pen_b
            t_vertex = shaft + k_gen / (2.0 * a_b)
            # h's root, less the tolerance of the "binds" test of _b_charge_bound (it moves
            # the boundary by about 1e-9 |P| / omega_A, more than the check's window).
            p_min = d_b - k_gen * k_gen / (4.0 * a_b)
            hc = d_a + v.accessory_power_w + p_chg + p_min - (1e-9 * abs(p_min) + 1e-6)
            disc = k_a * k_a - 4.0 * a_a * hc
            h_root = _smaller_root(k_a, hc, disc, np.nan)
            t = ops.where(roots[0] <= shaft, roots[0], roots[1])
            t = ops.fmax(ops.minimum(ops.minimum(t, shaft + t_env_b), t_vertex), h_root)
            cand = t - 1e-10 * hi
            # The bisection's smallest midpoint: where it fails, 30 steps give exactly 0.
            first = hi * 2.0**-30
            probes = (cand, t + 4e-10 * hi, first)
            if one:
                # The batch's verdict below, ``confirmed``, else 0 where the smallest
                # midpoint fails, else the bisection, with each test run only where it can
                # change it (a confirmed candidate needs no third test).
                coeffs_b = (a_b, d_b)
                if (cand >= first) & (cand < hi):
                    ok0, *at_cand = self._derate_test(cand, sub, shaft, t_env_b, idle_b,
                                                      coeffs_b)  # fmt: skip
                    if ok0 and not self._derate_ok_one(probes[1], sub, shaft, t_env_b, idle_b,
                                                       coeffs_b):  # fmt: skip
                        return cand, at_cand
                if not self._derate_ok_one(first, sub, shaft, t_env_b, idle_b, coeffs_b):
                    return 0.0, None
            else:
                ok = self._derate_ok(np.stack(probes[:2], axis=1), [x[:, None] for x in sub],
                                     shaft[:, None], t_env_b[:, None], idle_b[:, None],
                                     (a_b[:, None], d_b[:, None]))  # fmt: skip
                ok0, ok1 = ok[:, 0], ok[:, 1]
                confirmed = ok0 & ~ok1 & (cand >= first) & (cand < hi)
                # The smallest midpoint's test matters only where the candidate is not
                # confirmed (``none`` is false wherever it is): it runs there alone, the
                # same elementwise test as on the whole batch.
                none = np.zeros(confirmed.shape, dtype=bool)
                rest = np.flatnonzero(~confirmed)
                if rest.size:
                    none[rest] = ~self._derate_ok(
                        first[rest], [x[rest] for x in sub], shaft[rest], t_env_b[rest],
                        idle_b[rest], (a_b[rest], d_b[rest]),
                    )  # fmt: skip
                cand = np.where(none, 0.0, cand)
                good = none | confirmed
        if one:  # the tests above did not confirm the candidate: the bisection decides
            col = [np.array([x]) for x in sub]
            t = self._bisect_derate(np.zeros(1), np.array([hi]), col, np.array([shaft]))
            return float(t[0]), None
        if not good.all():
            bad = np.flatnonzero(~good)
            cand = np.where(good, cand, 0.0)
            cand[bad] = self._bisect_derate(
                np.zeros(bad.size), hi[bad], [x[bad] for x in sub], shaft[bad]
            )
        return cand, None

    def _bisect_derate(self, lo, hi, sub, shaft, iterations: int = 30):
        """``iterations`` bisection steps on [lo, hi] (shape (c,)): the final ``lo``.

        The same as ``mid = (lo + hi) / 2; lo, hi = (mid, hi) if ok else (lo, mid)`` step by
        step, bit for bit, but ``depth`` levels of the bisection tree at a time: every mid
        the next ``depth`` steps could visit is formed by the same arithmetic, all are tested
        in one batch, and the path through them is then followed. A few elements (one env,
        one step) take a handful of wide evaluations instead of 30 tiny ones; many elements
        keep depth 1 (the plain loop).
        """
        c = lo.shape[0]
        depth = int(max(1, min(10, np.log2(max(1.0, 2048.0 / c)))))
        rows = np.arange(c)
        sub_col = [x[:, None] for x in sub]
        shaft_col = shaft[:, None]
        mb = self.vehicle.machine_b
        t_env_b = machine_model.max_torque_nm(mb, sub_col[0])
        idle_b = machine_model.electrical_power_w(mb, 0.0, sub_col[0])
        if depth == 1:  # many elements: the plain loop does the least arithmetic
            for _ in range(iterations):
                mid = 0.5 * (lo + hi)
                ok = self._derate_ok(mid, sub, shaft, t_env_b[:, 0], idle_b[:, 0])
                lo = np.where(ok, mid, lo)
                hi = np.where(ok, hi, mid)
            return lo
        done = 0
        while done < iterations:
            m = min(depth, iterations - done)
            los, his = lo[:, None], hi[:, None]
            mids = []
            for _ in range(m):  # level j holds 2**j nodes; children (lo, mid) and (mid, hi)
                mid = 0.5 * (los + his)
                mids.append(mid)
                k = mid.shape[1]
                nxt_lo = np.empty((c, k, 2))
                nxt_lo[:, :, 0] = los
                nxt_lo[:, :, 1] = mid
                nxt_hi = np.empty((c, k, 2))
                nxt_hi[:, :, 0] = mid
                nxt_hi[:, :, 1] = his
                los, his = nxt_lo.reshape(c, 2 * k), nxt_hi.reshape(c, 2 * k)
            ok = self._derate_ok(np.concatenate(mids, axis=1), sub_col, shaft_col, t_env_b, idle_b)
            node = np.zeros(c, dtype=np.intp)  # heap index: children 2i+1 (not ok), 2i+2 (ok)
            for _ in range(m):
                node = 2 * node + 1 + ok[rows, node]
            leaf = node - (2**m - 1)
            lo, hi = los[rows, leaf], his[rows, leaf]
            done += m
        return lo

    def _resolve_b(self, d, w_d, w_a, w_e, t_e, p_dis_max, p_chg_max, p_ea_idle=None):
        """B's torque and the friction brake for the demand; derate the engine if needed.

        Returns ``(t_b, t_brk, t_e, flags, p_ea, p_eb)``: ``p_ea`` is A's electrical power
        at the returned engine torque (B's bounds needed it), None where a batch's derate
        changed the engine torque or a single element's took the bisection; ``p_eb`` is
        B's electrical power at ``t_b`` where a single element formed it, else None.
        ``p_ea_idle`` is A's electrical power at zero engine torque and speed (from
        :meth:`_a_idle`) when the engine stands still.
        """
        b_side = self._b_side(w_d)
        t_env, idle_b, coeffs_b = b_side
        # b_torque_bounds in its two halves: the discharge half is formed once it is known
        # whether a single element's engine is derated (the derate replaces it).
        if p_ea_idle is None:
            p_ea = machine_model.electrical_power_w(self.vehicle.machine_a, -t_e, w_a)
        else:
            p_ea = p_ea_idle
        need = d.shaft_torque_nm - t_e
        scalar = _ndim(w_d) == 0 and _ndim(need) == 0 and _ndim(p_ea) == 0
        scalar = scalar and _ndim(p_chg_max) == 0
        # A single element placed against B's battery bounds by B's bus power at the need
        # (see _b_against_budgets): inside both, B gives the need; clearly below the charge
        # bound, the engine is derated; else the bounds are formed.
        verdict, p_eb = 0, None
        if scalar and _ndim(p_dis_max) == 0 and w_d > 0.0 and -t_env <= need <= t_env:
            verdict, p_eb = self._b_against_budgets(need, w_d, p_ea, p_dis_max, p_chg_max,
                                                    coeffs_b)  # fmt: skip
            if verdict > 0:
                return ops.as_float(need), 0.0, t_e, 0, p_ea, p_eb
        if verdict < 0 and t_e > 0.0:
            conflict = True  # the derate below forms the charge bound it needs
        else:
            t_lo_batt, budget_lo = self._b_charge_torque(w_d, p_ea, p_chg_max, idle_b,
                                                         coeffs_b)  # fmt: skip
            t_lo = ops.maximum(-t_env, t_lo_batt)
            # Whether the charge bound binds matters only where the bound lies above the
            # need (the conflict test and the charge-limit flag below): a single element
            # whose bound lies below it skips B's bus power at that bound.
            if not scalar or (
                (t_lo > need + 1e-9 and t_e > 0.0) or (need < t_lo_batt and t_lo_batt > -t_env)
            ):
                binds = self._b_charge_binds(w_d, t_lo_batt, budget_lo)
            else:
                binds = np.False_  # both expressions that read it are false whatever it is
            # Charge conflict: B would have to push more torque than the trace needs so
            # that the battery is not overcharged. Derate the engine to the limit (monotone
            # in T_E). (Where only B's maximum regeneration binds, the brakes take the
            # surplus torque.)
            conflict = (t_lo > need + 1e-9) & binds & (t_e > 0.0)
        t_hi_batt = None  # the discharge half, formed below unless it is not needed
        if scalar and conflict:  # one element: no index arrays
            sub = [w_d, w_a, p_dis_max, p_chg_max]
            t_e, at_t_e = self._derate(ops.as_float(t_e), sub, d.shaft_torque_nm, b_side)
            if at_t_e is None:
                bounds = self.b_torque_bounds(w_d, w_a, t_e, *sub[2:], b_side=b_side)
                _, t_hi_batt, t_lo_batt, binds = bounds
                p_ea = None
            else:  # b_torque_bounds at t_e, its charge-limit half from the derate's test
                p_ea, t_lo_batt, binds = at_t_e
            t_lo = ops.maximum(-t_env, t_lo_batt)
            need = d.shaft_torque_nm - t_e
            p_eb = None  # the need changed
        if scalar and t_hi_batt is None and p_eb is None and -t_env <= t_lo <= need <= t_env:
            # A single element whose need lies inside B's envelope and above its charge
            # bound: where B's bus power at the need is clearly within the discharge
            # budget, the need lies below the discharge bound (the bus power is convex in
            # T, the bound is the upper end of the set where it is within budget), so B
            # gives the need exactly and the bound's inversion is not needed; B's bus power
            # there is the step's. The margin is far above the inversion's round-off.
            p_eb = machine_model.electrical_power_w(self.vehicle.machine_b, need, w_d)
            if self._clearly_within_discharge(p_eb, p_dis_max, p_ea):
                flags = ops.where(
                    (need < t_lo_batt) & (t_lo_batt > -t_env) & binds, BATTERY_CHARGE_LIMIT, 0
                )
                return ops.as_float(need), 0.0, t_e, flags, p_ea, p_eb
        if t_hi_batt is None:
            t_hi_batt = self._b_discharge_bound(w_d, p_ea, p_dis_max, idle_b, coeffs_b)
        t_hi = ops.minimum(t_env, t_hi_batt)
        if not scalar and conflict.any():
            conflict = np.atleast_1d(conflict)
            t_e = np.array(np.broadcast_to(t_e, conflict.shape), dtype=float)
            idx = np.nonzero(conflict)
            hi = t_e[idx].copy()
            shape = conflict.shape
            sub = [_at(x, shape, idx) for x in (w_d, w_a, p_dis_max, p_chg_max)]
            shaft = _at(d.shaft_torque_nm, shape, idx)
            # B's terms at the derated elements' shaft speeds (elementwise: the values
            # _b_side computes on those speeds alone; they do not depend on T_E), for the
            # derate and for B's bounds again where the engine torque changed.
            b_sub = tuple(
                tuple(_at(y, shape, idx) for y in x) if isinstance(x, tuple) else _at(x, shape, idx)
                for x in b_side
            )
            # (A single shaft speed's terms are formed in scalar arithmetic: the derate
            # forms its own on the array, as ever.)
            t_e[idx] = self._derate_engine(hi, sub, shaft, b_sub if _ndim(w_d) else None)
            _, hi_s, lo_s, binds_s = self.b_torque_bounds(
                sub[0], sub[1], t_e[idx], *sub[2:], b_side=b_sub
            )
            t_hi_batt, t_lo_batt, binds = (
                np.array(np.broadcast_to(x, conflict.shape)) for x in (t_hi_batt, t_lo_batt, binds)
            )
            t_hi_batt[idx], t_lo_batt[idx], binds[idx] = hi_s, lo_s, binds_s
            p_ea = None
            t_hi = np.minimum(t_env, t_hi_batt)
            t_lo = np.maximum(-t_env, t_lo_batt)
            need = d.shaft_torque_nm - t_e
        t_lo = ops.minimum(t_lo, t_hi)
        t_b = ops.clip(need, t_lo, t_hi)
        t_brk = ops.maximum(t_b - need, 0.0)  # what B cannot absorb goes to the brakes
        flags = (
            ops.where((need > t_env) | (need < -t_env), B_TORQUE_LIMIT, 0)
            | ops.where((need > t_hi_batt) & (t_hi_batt < t_env), BATTERY_DISCHARGE_LIMIT, 0)
            | ops.where((need < t_lo_batt) & (t_lo_batt > -t_env) & binds, BATTERY_CHARGE_LIMIT, 0)
        )
        if type(t_b) is np.ndarray:  # the flags take B's torque's shape, as ever
            flags = flags | np.zeros(t_b.shape, dtype=np.int64)
        return t_b, t_brk, t_e, flags, p_ea, None

    def _clearly_within_discharge(self, p_eb, p_dis_max, p_ea) -> bool:
        """Whether B's bus power ``p_eb`` lies below the most B may draw (the discharge
        limit less A's power and the accessories) by a margin of 1e-6 of that budget, far
        above the discharge bound's round-off: B's torque is then below that bound."""
        budget_hi = p_dis_max - p_ea - self.vehicle.accessory_power_w
        return p_eb <= budget_hi - 1e-6 * (1.0 + abs(budget_hi))

    def _b_against_budgets(self, need, w_d, p_ea, p_dis_max, p_chg_max, coeffs_b):
        """Where one element's need lies against B's battery bounds, from B's bus power at
        the need alone: ``(verdict, p_eb)`` with verdict 1 inside both bounds, -1 below the
        charge bound by more than the conflict test's 1e-9 N·m, 0 undecided.

        For ``w_d > 0`` B's bus power rises strictly with its torque from its
        maximum-regeneration torque ``T_v`` on (:func:`machine.bus_power_coefficients`),
        and both bounds of :meth:`b_torque_bounds` lie there, where the power meets its
        budget (the charge bound is ``T_v`` where no torque reaches the budget). So for a
        need at or above ``T_v`` comparing the power with the budgets places the need
        against the bounds without inverting them. The margins (1e-6 of the budget, in
        power: near ``T_v`` the inversion is ill-conditioned in torque but not in power)
        are far above the inversions' round-off; what they cannot resolve is left
        undecided. ``coeffs_b`` is B's bus-power coefficients at ``w_d``.
        """
        v = self.vehicle
        mb = v.machine_b
        a_b = coeffs_b[0]
        slope_gen = w_d - mb.efficiency_penalty * w_d  # dP/dT at T = 0-, > 0
        if need < -slope_gen / (2.0 * a_b):  # beyond maximum regeneration
            return 0, None
        p_eb = machine_model.electrical_power_w(mb, need, w_d)
        budget_lo = -p_chg_max - p_ea - v.accessory_power_w
        tol_lo = 1e-6 * (1.0 + abs(budget_lo))
        if p_eb >= budget_lo + tol_lo:
            return (1 if self._clearly_within_discharge(p_eb, p_dis_max, p_ea) else 0), p_eb
        # 1e-8 N·m above the need the power is still below the budget (the slope there is
        # at most this): the charge bound lies more than 1e-8 N·m above the need.
        slope = w_d + mb.efficiency_penalty * w_d + 2.0 * a_b * (abs(need) + 1.0)
        return (-1 if p_eb + 1e-8 * slope <= budget_lo - tol_lo else 0), p_eb

    def apply_shortfall(self, d: Demand, short, t_b, t_e, t_brk, dt):
        """Replace the demand where the powertrain falls short by what it can achieve.

        Building block shared with the power splits: returns the achieved demand, B's
        torque and the brake torque where ``short`` is true (unchanged elsewhere).
        """
        delivered = t_b + t_e
        a_max = self.max_accel_for_shaft_torque(d, delivered, dt)
        v1 = np.maximum(d.speed_start_mps + a_max * dt, 0.0)
        v1 = np.where(short, np.minimum(v1, d.speed_end_mps), d.speed_end_mps)
        achieved = self.demand(d.speed_start_mps, v1, dt, d.grade, d.drag_reduction)
        # B supplies exactly the achieved shaft torque (within its bound up to round-off);
        # at a standstill the brakes hold whatever torque does not move the vehicle.
        t_b_new = np.where(short, achieved.shaft_torque_nm - t_e, t_b)
        hold = short & (v1 <= 0.0) & (d.speed_start_mps <= 0.0)
        t_b_new = np.where(hold, np.minimum(t_b, t_b_new), t_b_new)
        t_brk_new = np.where(
            short, np.maximum(t_b_new + t_e - achieved.shaft_torque_nm, 0.0), t_brk
        )
        return achieved, t_b_new, t_brk_new
