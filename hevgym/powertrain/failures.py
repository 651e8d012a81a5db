"""Component failures of the EECVT and the reconfigured powertrains of Table 3.5.

Any subset of ``ice``, ``battery``, ``a`` and ``b`` can fail. Table 3.5 lists the ten
combinations in which the vehicle can still be driven; the other five (the engine and the
battery both failed, or the engine and both machines) leave no way to propel it, and
:func:`run` reports ``propelled=False`` without numbers.

Reconfigurations (the locks are simple locking devices, not clutches, Section 3.4.1):

``ev_b``  (ICE failed; B and the battery work: 0-1-0-1, 0-1-1-1)
    EV mode only: :meth:`hevgym.powertrain.eecvt.EECVT.step` with the engine off.
``ev_a``  (ICE and B failed: 0-1-1-0) "EV mode when ICE engine locked"
    The crankshaft is locked, so A's rotor stands still and A, reacting against it through
    its stator on the output shaft, becomes the traction motor (omega_A = -omega_d,
    T_shaft = -T_A). Resolved by the same step with A in B's place (the two machines'
    parameters swapped, inertias kept) and relabelled.
``direct`` (A failed with the battery, or both machines failed: 1-0-0-x, 1-1-0-0) "lock beta"
    A's rotor is locked to its stator, so the engine turns with the shaft (omega_E =
    omega_d) and its torque drives the vehicle directly through the final drive; the
    unpowered machines only drag (``damping_nm_s omega^2``). The engine needs
    omega_d >= idle speed: it can neither creep nor idle at a stop, and with A (or its
    inverter) failed nothing can let it slip against the shaft (the architecture has no
    clutch), so from rest the vehicle cannot launch; this shows as speed error and a note.
    Negative requests: the engine is motored with fuel cut (its friction brakes the vehicle)
    and the friction brakes take the rest.
``asc`` (battery failed, A and its inverter work: 1-0-1-x) "lock beta", with a launch
    Without DC power A's inverter can still apply the zero voltage vector (active short
    circuit, :mod:`hevgym.physics.short_circuit`): A becomes a slip coupling between the
    crankshaft and the shaft whose torque depends on the slip omega_A = omega_E - omega_d
    alone (Eq. 3.17 with v = 0, Eq. 3.20), peaking at omega_e = R/L. The engine keeps
    running (without DC power A cannot crank it again): at a stop and while braking below
    the idle shaft speed the inverter opens all switches (no current once the DC-link
    capacitor is charged, so no torque) and the engine idles (on sedan-ch3 the coupling
    torque at idle slip, 148 N·m, exceeds the engine's full-load torque at idle, 108 N·m: it
    could not idle against the short circuit). To drive below the idle shaft speed the
    engine runs at the lowest speed >= idle where the coupling torque meets the request
    within its full-load torque, like a fluid coupling; from rest that is on the falling
    side of the torque-slip curve, where the engine's speed governor holds it. Where the
    least coupling torque available exceeds the request (low speed, small request) the
    friction brakes take the excess, as a torque-converter car creeps against its brakes.
    When the step starts, and runs on average, at or above the idle shaft speed, beta locks
    (a locking device engages at zero slip: the engine's speed is brought down to the
    shaft's, a transient outside this quasi-static model) and ``direct`` applies, also where
    the request exceeds the locked engine's full load (slipping would let the engine run
    faster, where its full-load torque is higher, for a few N·m more at tens of kW of slip
    loss in A). A's slip power ``T_E omega_A`` is its copper and core loss. B has no DC
    power either and only drags (its own short circuit could only brake, which the friction
    brakes already do).
``direct_b`` (A failed: 1-1-0-1) "lock beta, various ICE speed"
    As ``direct`` with B and the battery: a single-ratio parallel hybrid. The engine runs
    its optimal-line torque at the shaft speed (more, up to full load, if B cannot make up
    the rest), B closes the gap within its envelope and the battery window; below idle
    speed, or braking, the engine is motored with fuel cut and B drives/regenerates alone.
    Under the SOC hysteresis of Fig. 3.7 (charging below SOC_med until SOC_high) the engine
    runs at full optimal-line torque and B charges.
``ice_torque`` (B failed: 1-1-1-0) "various ICE torque required"
    Without B the output torque is the engine's (through A's reaction): T_E = T_shaft. The
    engine speed is free: A sets it and carries P_A = -T_E (omega_E - omega_d) to the
    battery. omega_E = max(omega_d, idle), raised by ``CHARGE_SPEED_MARGIN_RAD_S`` while the
    SOC hysteresis asks for charging. The engine is off (and the friction brakes act) when
    the request is not positive.

Energy: every configuration returns a :class:`~hevgym.powertrain.eecvt.StepResult` whose
road, kinetic and final-drive terms come from the EECVT step on the same achieved demand and
whose engine, machine, battery and brake terms follow from the component functions, with
the shaft torque balance exact, so the ledger closes. A failed engine is off: zero fuel.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hevgym.errors import ConfigError
from hevgym.params import VehicleParams
from hevgym.physics import battery as battery_model
from hevgym.physics import engine as engine_model
from hevgym.physics import machine as machine_model
from hevgym.physics import short_circuit
from hevgym.powertrain.eecvt import (
    B_TORQUE_LIMIT,
    BATTERY_CHARGE_LIMIT,
    BATTERY_DISCHARGE_LIMIT,
    EECVT,
    FRICTION_BRAKE,
    SHORTFALL,
    StepResult,
    step_result_values,
)

COMPONENTS = ("ice", "battery", "a", "b")

# Table 3.5: (ICE, battery, A, B) with 1 = functional -> (description, strategy, locks).
TABLE_3_5: dict[tuple[int, int, int, int], tuple[str, str, tuple[str, ...]]] = {
    (0, 1, 0, 1): ("Only EV mode is possible", "ev_b", ()),
    (0, 1, 1, 0): ("EV mode when ICE engine locked", "ev_a", ("crankshaft",)),
    (0, 1, 1, 1): ("Only EV mode is possible", "ev_b", ()),
    (1, 0, 0, 0): ("Need to lock beta, various ICE operation required", "direct", ("beta",)),
    (1, 0, 0, 1): ("Need to lock beta, various ICE operation required", "direct", ("beta",)),
    (1, 0, 1, 0): ("Need to lock beta, various ICE operation required", "asc", ("beta",)),
    (1, 0, 1, 1): ("Need to lock beta, various ICE operation required", "asc", ("beta",)),
    (1, 1, 0, 0): ("Need to lock beta, various ICE operation required", "direct", ("beta",)),
    (1, 1, 0, 1): ("Need to lock beta, various ICE speed required", "direct_b", ("beta",)),
    (1, 1, 1, 0): ("Various ICE torque required", "ice_torque", ()),
}

CHARGE_SPEED_MARGIN_RAD_S = 60.0  # ice_torque: engine over shaft speed while charging
# asc: engine speeds searched between max(idle, omega_d) and the engine's top speed (3 rad/s
# apart on sedan-ch3); each crossing is narrowed by sub-grids, then by secant steps.
ASC_GRID = 193
ASC_SUBGRID = 48
ASC_ROUNDS = 2


@dataclass(frozen=True)
class Configuration:
    """The powertrain left after a set of failures (Table 3.5)."""

    failed: tuple[str, ...]
    functional: tuple[int, int, int, int]
    propelled: bool
    description: str
    strategy: str | None
    locks: tuple[str, ...]


def configuration(failed) -> Configuration:
    """Look up Table 3.5 for a set of failed components (names from :data:`COMPONENTS`)."""
    names = tuple(c for c in COMPONENTS if c in set(failed))
    bad = sorted(set(failed) - set(COMPONENTS))
    if bad:
        raise ConfigError(f"failure {bad[0]!r} is not one of {', '.join(COMPONENTS)}")
    key = tuple(0 if c in names else 1 for c in COMPONENTS)
    if key == (1, 1, 1, 1):
        return Configuration((), key, True, "No failure", None, ())
    if key in TABLE_3_5:
        desc, strategy, locks = TABLE_3_5[key]
        return Configuration(names, key, True, desc, strategy, locks)
    return Configuration(
        names,
        key,
        False,
        f"Not in Table 3.5: no remaining path can propel the vehicle (failed: {', '.join(names)})",
        None,
        (),
    )


def _swapped_vehicle(v: VehicleParams) -> VehicleParams:
    """The vehicle with A in B's place (for ``ev_a``), downstream inertia preserved.

    With the crankshaft locked, A's stator turns with the shaft and acts as the traction
    machine; the failed B's rotor still spins on the shaft. Put A's parameters in the "B"
    slot and B's in the "A" slot; the "A" slot's relative speed is then -omega_d, where B
    really turns at +omega_d (its drag is the same). Inertias are set so that I_AS + I_B on
    the shaft is the real one.
    """
    inertia = v.downstream_inertia_kg_m2
    new_b = dataclasses.replace(v.machine_a, rotor_inertia_kg_m2=inertia, stator_inertia_kg_m2=0)
    new_a = dataclasses.replace(v.machine_b, rotor_inertia_kg_m2=0.0, stator_inertia_kg_m2=0.0)
    return v.replace(machine_a=new_a, machine_b=new_b)


def _unlimited_vehicle(v: VehicleParams) -> VehicleParams:
    """The vehicle with a B and a battery that never limit (for the demand's road terms)."""
    big_b = dataclasses.replace(
        v.machine_b, rated_power_w=1e6, rated_torque_nm=5000.0, max_speed_rad_s=3000.0
    )
    bp = v.battery
    big_batt = dataclasses.replace(
        bp, max_discharge_current_a=1e4, max_charge_current_a=1e4, soc_min=0.0, soc_max=1.0
    )
    return v.replace(machine_b=big_b, battery=big_batt, soc_initial=0.5)


class FailedPowertrain:
    """Backward-facing quasi-static step of a reconfigured EECVT (batch-first).

    Parameters
    ----------
    vehicle
        The vehicle.
    failed
        Failed components; must be a combination of Table 3.5.
    """

    def __init__(self, vehicle: VehicleParams, failed) -> None:
        self.config = configuration(failed)
        if vehicle.ripple_cancellation_loss:
            raise ConfigError(
                "ripple_cancellation_loss=True is booked by the intact EECVT's step only; "
                "the failure modes (Table 3.5) model no ripple: set it to false"
            )
        if not self.config.propelled or self.config.strategy is None:
            raise ConfigError(f"failures {failed!r}: {self.config.description}")
        self.vehicle = vehicle
        self.pt = EECVT(vehicle)
        self.strategy = self.config.strategy
        if self.strategy == "ev_a":
            self._swap = EECVT(_swapped_vehicle(vehicle))
        self._road = EECVT(_unlimited_vehicle(vehicle))
        self.line = engine_model.optimal_line(vehicle.engine)

    def demand(self, *args, **kwargs):
        """Same as :meth:`hevgym.powertrain.eecvt.EECVT.demand`."""
        return self.pt.demand(*args, **kwargs)

    # --- the step ---------------------------------------------------------------------------

    def step(self, demand, soc, charging, dt_s) -> StepResult:
        """Resolve one step for the trace's demand; ``charging`` is the SOC hysteresis flag."""
        if self.strategy == "ev_b":
            return self.pt.step(demand, soc, False, 0.0, 0.0, dt_s)
        if self.strategy == "ev_a":
            return self._step_ev_a(demand, soc, dt_s)
        comps = self._components(demand, soc, charging, dt_s)
        short = comps["capacity"] < demand.shaft_torque_nm - 1e-6
        if not np.any(short):
            return self._assemble(demand, soc, dt_s, comps, demand.speed_end_mps)
        # Shortfall: the highest end speed at which the capacity covers the torque it needs.
        # The capacity depends on the speed reached (engine envelope, idle, B's envelope).
        # First a few passes of "reach what the capacity allows, re-evaluate there" (it
        # settles in one or two on the traction branch, in five where the capacity varies
        # with the speed reached, as the short-circuit coupling's does), then bisection on
        # the end speed, between 0 and the trace's target, for the steps that have not.
        d, pending = demand, short
        for _ in range(6):
            a_max = self.pt.max_accel_for_shaft_torque(d, comps["capacity"], dt_s)
            v1 = np.maximum(d.speed_start_mps + a_max * dt_s, 0.0)
            v1 = np.where(pending, np.minimum(v1, d.speed_end_mps), d.speed_end_mps)
            d = self.pt.demand(d.speed_start_mps, v1, dt_s, d.grade, d.drag_reduction)
            comps = self._components(d, soc, charging, dt_s)
            pending = comps["capacity"] < d.shaft_torque_nm - 1e-9
            if not np.any(pending):
                break
        if np.any(pending):
            shape = np.shape(d.shaft_torque_nm)
            idx = np.nonzero(np.broadcast_to(pending, shape))[0]

            def sub(x):
                return np.broadcast_to(np.asarray(x, dtype=float), shape)[idx]

            v0s, dts, gs, drs = (sub(x) for x in (demand.speed_start_mps, dt_s, demand.grade,
                                                   demand.drag_reduction))  # fmt: skip
            socs, chs = sub(soc), np.broadcast_to(np.asarray(charging, bool), shape)[idx]
            lo, hi = np.zeros(idx.size), sub(demand.speed_end_mps)
            for _ in range(30):  # 1e-9 of the target speed
                mid = 0.5 * (lo + hi)
                dm = self.pt.demand(v0s, mid, dts, gs, drs)
                cap = self._components(dm, socs, chs, dts)["capacity"]
                ok = cap >= dm.shaft_torque_nm - 1e-9
                lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
            v1 = np.array(np.broadcast_to(d.speed_end_mps, shape), dtype=float)
            v1[idx] = lo
            d = self.pt.demand(d.speed_start_mps, v1, dt_s, d.grade, d.drag_reduction)
            comps = self._components(d, soc, charging, dt_s)
        # A motored engine coupled to a shaft that stops within the step: its friction
        # acts only until the stop, i.e. it takes just the torque that stops the vehicle
        # (the quasi-static step would otherwise brake past zero speed and lose the excess
        # from the ledger).
        stop = (np.asarray(d.speed_end_mps) <= 0.0) & (comps["t_e"] < 0.0)
        stop &= (comps["w_a"] == 0.0) & (comps["t_e_shaft"] + comps["t_b"] < d.shaft_torque_nm)
        if np.any(stop):
            t_stop = np.minimum(d.shaft_torque_nm - comps["t_b"], 0.0)
            comps["t_e"] = np.where(stop, t_stop, comps["t_e"])
            comps["t_e_shaft"] = np.where(stop, t_stop, comps["t_e_shaft"])
        # What cannot move (the engine alone below idle speed, at rest) is held by the
        # brakes; B (or the drag) then balances the shaft exactly.
        comps["t_brk"] = np.maximum(comps["t_e_shaft"] + comps["t_b"] - d.shaft_torque_nm, 0.0)
        out = self._assemble(d, soc, dt_s, comps, demand.speed_end_mps)
        return out._replace(flags=out.flags | np.where(short, SHORTFALL, 0))

    def _step_ev_a(self, d, soc, dt):
        r = self._swap.step(d, soc, False, 0.0, 0.0, dt)
        w_d = r.b_speed_rad_s
        return r._replace(
            a_speed_rad_s=-w_d,
            a_torque_nm=-r.b_torque_nm,
            a_mech_power_w=r.b_mech_power_w,
            a_elec_power_w=r.b_elec_power_w,
            b_speed_rad_s=w_d,
            b_torque_nm=np.zeros_like(w_d),
            b_mech_power_w=-r.a_mech_power_w,
            b_elec_power_w=r.a_elec_power_w,
            energy_machine_a_loss_j=r.energy_machine_b_loss_j,
            energy_machine_b_loss_j=r.energy_machine_a_loss_j,
        )

    def _components(self, d, soc, charging, dt):
        """Torques and speeds of each component for a demand (no shortfall handling)."""
        v = self.vehicle
        eng = v.engine
        w_d = d.shaft_speed_rad_s
        need = d.shaft_torque_nm
        shape = np.shape(need)
        zero = np.zeros(shape)
        charging = np.broadcast_to(np.asarray(charging, dtype=bool), shape)
        flags = np.zeros(shape, dtype=np.int64)
        if self.strategy == "asc":
            return self._components_asc(d)
        if self.strategy in ("direct", "direct_b"):
            w_e = np.broadcast_to(w_d, shape).astype(float)
            # Coupled to the shaft, the engine runs only if it is above idle speed all step.
            w_start = self.pt.shaft_per_speed * d.speed_start_mps
            runs = (w_start >= eng.idle_speed_rad_s) & (w_e >= eng.idle_speed_rad_s)
            runs &= w_e <= eng.max_speed_rad_s
            wot = np.where(runs, engine_model.wot_torque_nm(eng, w_e), 0.0)
            motored = -engine_model.friction_torque_nm(eng, w_e)  # fuel cut: friction only
            # Unpowered machines turning with the shaft drag it (A is locked: omega_A = 0).
            drag_b = v.machine_b.damping_nm_s * w_d
            if self.strategy == "direct":
                t_b = np.broadcast_to(-drag_b, shape).astype(float)
                t_e = np.where(runs, np.clip(need - t_b, motored, wot), motored)
                t_e = np.where(w_e > 0, t_e, 0.0)
                capacity = np.where(runs, wot, np.where(w_e > 0, motored, 0.0)) + t_b
                b_elec = zero
            else:
                t_opt = np.where(runs, self.line.torque_nm(w_e), 0.0)
                p_dis, p_chg, _ = self.pt.battery_window(np.asarray(soc, float), dt)
                t_env, t_hi_b, t_lo_b = self.pt.b_torque_bounds(w_d, 0.0, 0.0, p_dis, p_chg)[:3]
                t_hi = np.minimum(t_env, t_hi_b)
                t_lo = np.minimum(np.maximum(-t_env, t_lo_b), t_hi)
                positive = need > 0.0
                base = np.where(charging, t_opt, np.minimum(need, t_opt))
                want = np.maximum(base, need - t_hi)  # more engine if B cannot make it up
                t_e = np.where(runs & positive, np.clip(want, 0.0, wot), motored)
                t_e = np.where(w_e > 0, t_e, 0.0)
                t_b = np.clip(need - t_e, t_lo, t_hi)
                capacity = np.where(runs, wot, np.where(w_e > 0, motored, 0.0)) + t_hi
                b_elec = machine_model.electrical_power_w(v.machine_b, t_b, w_d)
            on = runs & (t_e > motored + 1e-9)
            t_brk = np.maximum(t_e + t_b - need, 0.0)
            return {
                "on": on, "w_e": w_e, "t_e": t_e, "t_e_shaft": t_e, "t_a": zero,
                "w_a": zero, "a_elec": zero, "t_b": t_b, "b_elec": b_elec, "t_brk": t_brk,
                "capacity": capacity, "flags": flags,
            }  # fmt: skip
        # ice_torque: B failed; the engine's torque is the output torque through A.
        drag_b = v.machine_b.damping_nm_s * w_d
        t_b = np.broadcast_to(-drag_b, shape).astype(float)
        positive = need > 0.0
        w_e = np.maximum(w_d, eng.idle_speed_rad_s) + np.where(
            charging, CHARGE_SPEED_MARGIN_RAD_S, 0.0
        )
        # A request beyond the engine's full load there: run at the peak-torque speed.
        weak = engine_model.wot_torque_nm(eng, w_e) < need
        w_e = np.where(weak, np.maximum(w_e, eng.peak_torque_speed_rad_s), w_e)
        w_e = np.where(positive, np.clip(w_e, eng.idle_speed_rad_s, eng.max_speed_rad_s), 0.0)
        w_a = w_e - w_d
        wot = engine_model.wot_torque_nm(eng, w_e)
        cap_a = machine_model.max_torque_nm(v.machine_a, w_a)
        cap = np.minimum(wot, cap_a)
        flags |= np.where(positive & (need - t_b > cap), B_TORQUE_LIMIT, 0)
        t_e = np.where(positive, np.clip(need - t_b, 0.0, cap), 0.0)
        # Battery window: A's generated power (T_E times the slip) must fit the charge
        # limit, A's motoring (shaft faster than the engine's top speed) the discharge limit.
        p_dis, p_chg, _ = self.pt.battery_window(np.asarray(soc, float), dt)
        budget_lo = -p_chg - v.accessory_power_w
        budget_hi = p_dis - v.accessory_power_w
        a_elec = machine_model.electrical_power_w(v.machine_a, -t_e, w_a)
        over = a_elec < budget_lo
        if np.any(over):  # less slip first, then less torque
            with np.errstate(divide="ignore", invalid="ignore"):
                slip = np.where(t_e > 0, -budget_lo / np.where(t_e > 0, t_e, 1.0), 0.0)
            w_floor = np.maximum(w_d, eng.idle_speed_rad_s)
            w_e = np.where(over, np.clip(w_d + slip, w_floor, w_e), w_e)
            w_a = w_e - w_d
            a_elec = machine_model.electrical_power_w(v.machine_a, -t_e, w_a)
            still = over & (a_elec < budget_lo)
            t_gen = machine_model.torque_for_electrical_power(v.machine_a, budget_lo, w_a, False)
            t_e = np.where(still, np.minimum(t_e, np.abs(t_gen)), t_e)
            cap = np.where(still, np.minimum(cap, t_e), cap)
            flags |= np.where(over, BATTERY_CHARGE_LIMIT, 0)
            a_elec = machine_model.electrical_power_w(v.machine_a, -t_e, w_a)
        hot = a_elec > budget_hi
        if np.any(hot):
            t_mot = machine_model.torque_for_electrical_power(v.machine_a, budget_hi, w_a, True)
            t_e = np.where(hot, np.minimum(t_e, np.abs(t_mot)), t_e)
            cap = np.where(hot, np.minimum(cap, t_e), cap)
            flags |= np.where(hot, BATTERY_DISCHARGE_LIMIT, 0)
            a_elec = machine_model.electrical_power_w(v.machine_a, -t_e, w_a)
        on = positive & (w_e > 0)
        t_brk = np.maximum(t_e + t_b - need, 0.0)
        return {
            "on": on, "w_e": w_e, "t_e": t_e, "t_e_shaft": t_e, "t_a": -t_e, "w_a": w_a,
            "a_elec": a_elec, "t_b": t_b, "b_elec": zero, "t_brk": t_brk,
            "capacity": np.where(positive, cap, 0.0) + t_b, "flags": flags,
        }  # fmt: skip

    def asc_engine_torque_nm(self, engine_speed_rad_s, shaft_speed_rad_s) -> np.ndarray:
        """Engine torque that turns A's shorted rotor at the slip omega_E - omega_d [N·m].

        The short-circuit torque of :func:`hevgym.physics.short_circuit.short_circuit` plus
        A's damping (Eq. 4.15), both opposing the slip; the stator passes it to the shaft.
        """
        pa = self.vehicle.machine_a
        slip = np.asarray(engine_speed_rad_s, float) - np.asarray(shaft_speed_rad_s, float)
        return -short_circuit.short_circuit_torque_nm(pa, slip) + pa.damping_nm_s * slip

    def _asc_feasible(self, w_e, w_d):
        """The engine at full load can hold ``w_e`` against A's short circuit."""
        t = self.asc_engine_torque_nm(w_e, w_d)
        return t <= engine_model.wot_torque_nm(self.vehicle.engine, w_e), t

    @staticmethod
    def _crossing(pred, fun, x_false, x_true, *args):
        """Point on the true side of a crossing of ``pred`` between two speeds.

        ``pred(x, *args)`` and ``fun(x, *args)`` take per-row arrays (``args`` are given
        one column more to evaluate a sub-grid); ``fun`` is the smooth function whose sign
        change ``pred`` marks, positive on the true side. ``ASC_ROUNDS`` sub-grids of
        ``ASC_SUBGRID`` points narrow the bracket, two secant steps on ``fun`` reach float
        resolution; the root, or the root nudged 1e-11 rad/s to the true side, is kept
        where ``pred`` holds there, else the bracket's true end.
        """
        rows = np.arange(x_true.size)
        cols = [a[:, None] for a in args]
        u = np.linspace(0.0, 1.0, ASC_SUBGRID)[None, :]
        for _ in range(ASC_ROUNDS):
            pts = x_false[:, None] + (x_true - x_false)[:, None] * u
            ok = pred(pts, *cols)
            ok[:, 0], ok[:, -1] = False, True  # the ends are known
            k = np.argmax(ok, axis=1)
            x_true, x_false = pts[rows, k], pts[rows, k - 1]
        lo, hi = np.minimum(x_false, x_true), np.maximum(x_false, x_true)

        def secant(xa, fa, xb, fb):
            with np.errstate(divide="ignore", invalid="ignore"):
                x = xa - fa * (xa - xb) / (fa - fb)
            return np.where(np.isfinite(x), np.clip(x, lo, hi), xa)

        f_t, f_f = fun(x_true, *args), fun(x_false, *args)
        x1 = secant(x_true, f_t, x_false, f_f)
        f1 = fun(x1, *args)
        other_true = f1 <= 0.0  # x1 on the false side: pair it with the true end
        x2 = secant(x1, f1, np.where(other_true, x_true, x_false), np.where(other_true, f_t, f_f))
        nudged = np.clip(x2 + np.sign(x_true - x2) * 1e-11, lo, hi)
        return np.where(pred(x2, *args), x2, np.where(pred(nudged, *args), nudged, x_true))

    def _asc_slip_point(self, w_d, t_req):
        """Slipping operating point of the short-circuit coupling (``asc``).

        Returns the engine speed (the lowest >= max(idle, omega_d) whose coupling torque
        reaches ``t_req`` within the engine's full load, else the speed of the largest
        feasible coupling torque), its coupling torque, that largest torque (the capacity)
        and whether any engine speed is feasible at all.
        """
        eng = self.vehicle.engine
        top = eng.max_speed_rad_s
        lo = np.clip(np.maximum(w_d, eng.idle_speed_rad_s), eng.idle_speed_rad_s, top)
        grid = lo[:, None] + (top - lo)[:, None] * np.linspace(0.0, 1.0, ASC_GRID)[None, :]
        wd = w_d[:, None]
        feas, t_grid = self._asc_feasible(grid, wd)
        any_feas = feas.any(axis=1)
        rows = np.arange(w_d.size)
        # The lowest feasible engine speed whose coupling torque reaches the request.
        tr = t_req[:, None]
        cond = feas & (t_grid >= tr)
        has = cond.any(axis=1)
        j = np.argmax(cond, axis=1)
        w_pick = grid[rows, j]
        inner = has & (j > 0)
        if np.any(inner):
            idx = np.nonzero(inner)[0]

            def meets(w, wd, tr):
                ok, t = self._asc_feasible(w, wd)
                return ok & (t >= tr)

            # The crossing is the request's (T = t_req) where the grid point below it is
            # feasible, else the full-load curve's.
            def gap(w, wd, tr, ts):
                t = self.asc_engine_torque_nm(w, wd)
                return np.where(ts, t - tr, engine_model.wot_torque_nm(eng, w) - t)

            ts = feas[idx, j[idx] - 1]
            w_pick[idx] = self._crossing(
                lambda w, wd, tr, _ts: meets(w, wd, tr),
                gap,
                grid[idx, j[idx] - 1],
                grid[idx, j[idx]],
                w_d[idx],
                t_req[idx],
                ts,
            )
        # Capacity: the best feasible grid point; where no grid point meets the request, it
        # is refined towards an infeasible neighbour (where the coupling torque meets the
        # full-load curve), since only there does its precision matter.
        h = np.where(feas, t_grid, -np.inf)
        k = np.argmax(h, axis=1)
        w_cap, t_cap = grid[rows, k], h[rows, k]
        for nb in (k + 1, k - 1):
            nb_c = np.clip(nb, 0, ASC_GRID - 1)
            edge = ~has & any_feas & (nb == nb_c) & ~feas[rows, nb_c]
            if np.any(edge):
                idx = np.nonzero(edge)[0]
                w_b = self._crossing(
                    lambda w, wd: self._asc_feasible(w, wd)[0],
                    lambda w, wd: (
                        engine_model.wot_torque_nm(eng, w) - self.asc_engine_torque_nm(w, wd)
                    ),
                    grid[idx, nb_c[idx]],
                    grid[idx, k[idx]],
                    w_d[idx],
                )
                t_edge = self.asc_engine_torque_nm(w_b, w_d[idx])
                better = t_edge > t_cap[idx]
                w_cap[idx] = np.where(better, w_b, w_cap[idx])
                t_cap[idx] = np.where(better, t_edge, t_cap[idx])
        use_cap = ~has
        w_s = np.where(use_cap, w_cap, w_pick)
        t_s = np.where(use_cap, t_cap, self.asc_engine_torque_nm(w_pick, w_d))
        # A crossing of the request itself: the search leaves ~1e-13 N·m of excess.
        close = ~use_cap & (np.abs(t_s - t_req) <= 1e-9 * np.maximum(1.0, np.abs(t_req)))
        t_s = np.where(close, t_req, t_s)
        return w_s, t_s, np.where(any_feas, t_cap, 0.0), any_feas

    def _components_asc(self, d):
        """Components of ``asc``: beta locked, A as a short-circuit slip coupling, or open."""
        v = self.vehicle
        eng = v.engine
        pa = v.machine_a
        need = np.asarray(d.shaft_torque_nm, dtype=float)
        shape = need.shape
        flat = need.ravel()
        w_d = np.broadcast_to(d.shaft_speed_rad_s, shape).astype(float).ravel()
        w_start = np.broadcast_to(self.pt.shaft_per_speed * d.speed_start_mps, shape).ravel()
        t_b = -v.machine_b.damping_nm_s * w_d  # B unpowered: drag only
        t_req = flat - t_b  # torque A's stator (or the lock) must pass to the shaft
        idle = eng.idle_speed_rad_s
        # Beta locked, as in ``direct``: the engine runs at the shaft speed.
        runs = (w_start >= idle) & (w_d >= idle) & (w_d <= eng.max_speed_rad_s)
        wot_l = np.where(runs, engine_model.wot_torque_nm(eng, w_d), 0.0)
        motored = -engine_model.friction_torque_nm(eng, w_d)
        # A slipping in short circuit, searched only where the locked engine cannot run.
        w_s, t_s, t_cap = np.zeros_like(w_d), np.zeros_like(w_d), np.zeros_like(w_d)
        any_feas = np.zeros(w_d.shape, dtype=bool)
        need_slip = np.nonzero(~runs & (t_req > 0.0))[0]
        if need_slip.size:
            i = need_slip
            w_s[i], t_s[i], t_cap[i], any_feas[i] = self._asc_slip_point(w_d[i], t_req[i])
        # Inverter open (no current, no torque): the engine idles against A's damping only.
        w_open = np.full_like(w_d, idle)
        t_open = pa.damping_nm_s * (w_open - w_d)
        # Slipping only where the locked engine cannot run: at speed it could pass a little
        # more torque (its full load rises with speed) but at tens of kW of slip loss in A.
        slip = ~runs & (t_req > 0.0) & any_feas
        locked = runs
        t_lock = np.clip(t_req, motored, wot_l)
        w_e = np.where(slip, w_s, np.where(locked, w_d, w_open))
        t_e = np.where(slip, t_s, np.where(locked, t_lock, t_open))
        w_a = np.where(locked, 0.0, w_e - w_d)
        t_a = np.where(locked, 0.0, -t_e)  # the lock, not A, carries the torque when locked
        on = ~locked | (t_lock > motored + 1e-9)
        cap_slip = np.where(any_feas, t_cap, t_open)
        capacity = np.where(runs, wot_l, cap_slip) + t_b
        zero = np.zeros(flat.size)
        out = {
            "on": on, "w_e": w_e, "t_e": t_e, "t_e_shaft": t_e, "t_a": t_a, "w_a": w_a,
            "a_elec": zero, "t_b": t_b, "b_elec": zero,
            "t_brk": np.maximum(t_e + t_b - flat, 0.0), "capacity": capacity,
            "flags": np.zeros(flat.size, dtype=np.int64),
        }  # fmt: skip
        return {k: x.reshape(shape) for k, x in out.items()}

    def _assemble(self, d, soc, dt, c, speed_ref) -> StepResult:
        """StepResult with every energy term; road terms from the EECVT step on ``d``."""
        v = self.vehicle
        eng = v.engine
        # The kinetic term of the demand (and the step's shape), from the EECVT step of a
        # vehicle whose B and battery never bind (so it follows ``d`` exactly).
        base = self._road.step(d, 0.5, False, 0.0, 0.0, dt)
        w_d = d.shaft_speed_rad_s
        shape = np.shape(base.speed_mps)

        def full(x):
            return np.broadcast_to(np.asarray(x, dtype=float), shape)

        t_e, w_e = full(c["t_e"]), full(c["w_e"])
        fuel_rate = np.where(c["on"] | (t_e > 0), engine_model.fuel_rate_kg_s(eng, t_e, w_e), 0.0)
        p_ea = full(c["a_elec"])
        p_eb = full(c["b_elec"])
        has_battery = "battery" not in self.config.failed
        p_bus = p_ea + p_eb + (v.accessory_power_w if has_battery else 0.0)
        batt = battery_model.solve(v.battery, soc, p_bus)
        if has_battery:
            soc_next = full(soc + batt.soc_rate_per_s * dt)
            i_b, v_b, chem, b_loss = (
                batt.current_a,
                batt.terminal_voltage_v,
                batt.chemical_power_w,
                batt.loss_w,
            )
            acc = v.accessory_power_w
        else:  # failed battery: no bus, no accessories, SOC frozen
            soc_next = full(soc)
            p_bus = i_b = v_b = chem = b_loss = np.zeros(shape)
            acc = 0.0
        t_brk = full(c["t_brk"])
        flags = full(c["flags"]).astype(np.int64) | np.where(t_brk > 0, FRICTION_BRAKE, 0)
        on = np.broadcast_to(c["on"], shape)
        # The road, kinetic and final-drive terms are those of the step on ``d`` (the
        # unlimited vehicle follows it), its kinetic energy with the EECVT's inertias.
        values = step_result_values(
            d, d, on=on, flags=flags, dt=dt, engine_speed_rad_s=w_e, engine_torque_nm=t_e,
            fuel_rate_kg_s=fuel_rate, fuel_lhv_j_per_kg=eng.fuel_lhv_j_per_kg,
            a_speed_rad_s=full(c["w_a"]), a_torque_nm=full(c["t_a"]), a_elec_power_w=p_ea,
            b_speed_rad_s=full(w_d), b_torque_nm=full(c["t_b"]), b_elec_power_w=p_eb,
            brake_torque_nm=t_brk, brake_speed_rad_s=w_d, battery_power_w=full(p_bus),
            battery_current_a=full(i_b), battery_voltage_v=full(v_b),
            battery_chemical_power_w=full(chem), battery_loss_w=full(b_loss),
            soc_next=soc_next, kinetic_j=base.energy_kinetic_j, final_drive_speed_rad_s=w_d,
            accessory_power_w=acc, speed_ref_mps=full(speed_ref),
        )  # fmt: skip
        fields = [full(x) for x in values]
        fields[5], fields[25] = on, flags
        return StepResult._make(fields)


def _notes(cfg: Configuration, fp: FailedPowertrain, sig: dict, n: int, reset: bool) -> list:
    """What the reconfiguration does and, where the trace was missed, why."""
    notes = [f"failed: {', '.join(cfg.failed)}: {cfg.description}"]
    if cfg.locks:
        notes.append("locked: " + ", ".join(cfg.locks))
    v = fp.vehicle
    idle_mps = v.engine.idle_speed_rad_s / fp.pt.shaft_per_speed
    if cfg.strategy == "asc":
        w_pk, t_pk = short_circuit.short_circuit_peak(v.machine_a)
        from_rest = float(fp._asc_slip_point(np.zeros(1), np.full(1, np.inf))[2][0])
        notes.append(
            "machine A in active short circuit (its inverter's zero vector, no DC power) is "
            f"a slip coupling (at most {t_pk:.0f} N·m, at {w_pk:.0f} rad/s slip): below "
            f"the idle shaft speed ({idle_mps:.1f} m/s) the engine slips against it, at "
            f"stops it idles with the inverter open, above it beta locks"
        )
    n_short = int(np.count_nonzero(sig["flags"] & SHORTFALL))
    if n_short:
        err = float(np.max(np.abs(sig["speed_error_mps"])))
        why = ""
        if cfg.strategy == "direct":
            why = (
                "; the engine, rigidly coupled to the shaft, cannot run below its idle shaft "
                f"speed ({idle_mps:.1f} m/s) and with machine A failed nothing can let it slip "
                "(the architecture has no clutch), so the vehicle "
                + (
                    "cannot creep or idle at a stop (steps restart from the trace: shortfall=reset)"
                    if reset
                    else "cannot launch from rest"
                )
            )
        elif cfg.strategy == "asc":
            why = (
                "; the engine's full-load torque through the shorted A allows at most "
                f"{from_rest:.0f} N·m from rest, and the engine alone, locked, its full-load "
                "torque at the shaft speed: less than the trace's hardest accelerations need"
            )
        notes.append(
            f"{n_short} of {n} steps fell short of the trace (max speed error {err:.3g} m/s)" + why
        )
    return notes


def run(spec):
    """Simulate a :class:`hevgym.sim.SimSpec` with failures (backward-facing, catch-up).

    Failures are simulated backward-facing in either ``mode``: the reconfigured powertrains
    have no PI-driver tuning in the dissertation, and what matters is whether and how well
    the trace can be followed. Steps are evaluated in segments as in
    :func:`hevgym.sim.run_backward` (a segment ends at a shortfall or an SOC-mode change).
    """
    from hevgym.controllers.rule_based import (
        BOOST,
        CHARGING,
        EV,
        MODE_CHARGING,
        MODE_NORMAL,
        REGEN,
        REST,
        MultiStateController,
    )
    from hevgym.sim import Trajectory, make_trajectory, shortfall_policy, window_demand

    cfg = configuration(spec.failures)
    if not cfg.propelled:
        from hevgym.physics.ledger import EnergyLedger

        return Trajectory(
            vehicle=spec.vehicle,
            cycle=spec.cycle,
            base_cycle=spec.base_cycle,
            controller=spec.controller,
            fidelity="quasi-static",
            mode=spec.mode,
            dt_s=spec.dt_s,
            soc_initial=spec.soc_initial,
            signals={},
            ledger=EnergyLedger(),
            failures=spec.failures,
            propelled=False,
            notes=[cfg.description],
            repeat=spec.repeat,
        )
    reset = shortfall_policy(spec) == "reset"
    fp = FailedPowertrain(spec.vehicle, spec.failures)
    ctrl = MultiStateController(spec.vehicle)
    cyc = spec.cycle
    speed, grade = cyc.speed_mps, cyc.grade
    dt_all = np.diff(cyc.time_s)
    n = cyc.n_steps
    has_battery = "battery" not in cfg.failed
    soc, v_now, i = spec.soc_initial, float(speed[0]), 0
    # SOC hysteresis without the engine-on states: NORMAL or CHARGING (protection = charging).
    mode = MODE_NORMAL if not has_battery else min(ctrl.initial_mode(soc), MODE_CHARGING)
    chunks = []
    window = 64
    while i < n:
        j = min(n, i + window)
        d, dt = window_demand(fp, cyc, dt_all, i, j, v_now, reset)
        charging = mode == MODE_CHARGING
        soc_in = np.full(j - i, soc)
        for _ in range(8):
            r = fp.step(d, soc_in, charging, dt)
            soc_out = soc + np.cumsum(r.soc - soc_in)
            new_in = np.concatenate([[soc], soc_out[:-1]])
            if np.max(np.abs(new_in - soc_in)) <= 1e-9:
                break
            soc_in = new_in
        cut = j - i
        speculated = False
        if (
            not reset
            and v_now <= 0.0
            and r.speed_mps[0] <= 0.0
            and (r.flags[0] & SHORTFALL)
            and fp.strategy == "direct"
        ):
            # Stuck at rest (the engine coupled to the shaft cannot launch): speculate that
            # it stays at rest, which makes every step start from 0, and keep the prefix
            # where it does (exactly the step-by-step result, as one batch).
            j = n
            dt = dt_all[i:j]
            d = fp.demand(np.zeros(j - i), speed[i + 1 : j + 1], dt, grade[i:j])
            r = fp.step(d, soc, charging, dt)
            moving = np.nonzero(r.speed_mps > 0.0)[0]
            cut = int(moving[0]) + 1 if moving.size else j - i
            soc_out = soc + np.cumsum(r.soc - soc)  # only accessories draw at rest
            speculated = True
        if has_battery:
            nxt = np.minimum(ctrl.next_mode(mode, soc_out), MODE_CHARGING)
            changed = np.nonzero(nxt != mode)[0]
            if changed.size:
                cut = min(cut, int(changed[0]) + 1)
        short = np.nonzero(r.flags & SHORTFALL)[0]
        if short.size and not speculated and not reset:
            cut = min(cut, int(short[0]) + 1)
        part = {f: np.array(getattr(r, f)[:cut]) for f in StepResult._fields}
        part["speed_start_mps"] = np.array(d.speed_start_mps[:cut])
        part["soc"] = soc_out[:cut]
        req = np.array(d.shaft_torque_nm[:cut])
        on = part["engine_on"].astype(bool)
        state = np.where(req < 0, REGEN, np.where(on, BOOST, EV))
        state = np.where(on & charging, CHARGING, state)
        state = np.where((np.abs(req) < 1e-6) & (part["speed_mps"] <= 1e-6), REST, state)
        part["state"] = state
        part["soc_mode"] = np.full(cut, mode)
        part["request_nm"] = req
        part["output_torque_nm"] = np.array(d.final_drive_torque_nm[:cut])
        chunks.append(part)
        soc = float(soc_out[cut - 1])
        v_now = float(r.speed_mps[cut - 1])
        if has_battery:
            mode = int(min(ctrl.next_mode(mode, soc), MODE_CHARGING))
        i += cut
        window = int(min(400, max(4, 2 * cut)))  # short segments while falling short
    sig = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    cap = spec.vehicle.controller.torque_capacity_nm
    u = np.clip(sig["request_nm"] / cap, -1.0, 1.0)
    sig["throttle"], sig["brake"] = np.maximum(u, 0.0), np.maximum(-u, 0.0)
    sig["time_s"] = np.array(cyc.time_s[1:])
    sig["speed_error_max_mps"] = np.abs(sig["speed_error_mps"])
    notes = _notes(cfg, fp, sig, n, reset)
    if spec.mode == "forward":
        notes.append("failure modes are simulated backward-facing (catch-up on shortfall)")
    return make_trajectory(spec, sig, "quasi-static", notes)
