"""Planetary power-split powertrains (BP1-BP4 of Section 4.4.3) with the EECVT's interface.

:class:`PowerSplit` puts the same engine, SMPM machines, battery, body and final drive as
:class:`~hevgym.powertrain.eecvt.EECVT` behind a planetary gear train described as data
(:mod:`hevgym.powertrain.planetary`). MG1 plays machine A's role (it sets the engine
speed and reacts its torque), MG2 machine B's (it closes the torque gap to the wheels);
``StepResult.a_*`` fields are MG1's, ``b_*`` MG2's. ``demand``, ``engine_command`` (the
shared action mapping on the optimal-BSFC line), ``action_for_engine_power`` and the road /
battery-window physics are the EECVT's own methods (an internal EECVT instance), so ECMS,
DP and the envs drive either model unchanged.

The step is quasi-static and backward-facing, like the EECVT's:

1. the engine command is clipped to its envelope (Eq. 5.3); in a fixed-ratio mode the
   engine turns at the speed the gears impose and delivers the commanded power there;
2. the mode's speed map gives MG1's and MG2's speeds from the output (final-drive input)
   speed and the engine speed (Willis equations);
3. the static torque balance makes both machine torques affine in the output torque
   ``T_p``; MG envelopes bound ``T_p`` to an interval and, where a machine's torque does
   not depend on ``T_p`` (MG1 in an input split), cap the engine torque (flagged
   ``a_torque_limit`` like the EECVT's machine A);
4. ``T_p`` is the demanded final-drive torque clipped to that interval and then moved
   (bisection on the convex bus power) until the battery's discharge/charge window holds;
   friction brakes on the output take what regeneration cannot; if the battery cannot
   absorb the engine's charging power the engine is derated; a shortfall becomes a speed
   error through the EECVT's own shortfall solver; at standstill the brakes hold the
   output so that no machine wastes current holding torque;
5. where clutches offer several modes, every admissible mode (and, in a two-motor EV
   mode, every candidate MG1 torque) is evaluated for the batch and each element keeps
   the one of least ``fuel + battery chemical energy`` (in grams of fuel; a speed error
   costs 1e4 g per m/s and a machine overspeed 1e4 g, as in the baselines, so feasibility
   dominates). ``mode=`` forces a mode per element instead (ECMS/DP can search over it).

Rotating inertias: the gears are massless and the machines' rotor inertias are neglected
(the EECVT keeps its two shaft-mounted rotors, ~0.1 kg m^2 at the final-drive input); the
wheels' rotation is in the equivalent mass. Gears are ideal (no mesh loss): the gear set's
power balance ``T_e w_e + T_1 w_1 + T_2 w_2 = T_p w_p`` holds to round-off, so the EECVT
ledger terms close to round-off with no gear-loss term.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hevgym.errors import ConfigError
from hevgym.params import VehicleParams
from hevgym.physics import battery as battery_model
from hevgym.physics import engine as engine_model
from hevgym.physics import machine as machine_model
from hevgym.powertrain import planetary
from hevgym.powertrain.eecvt import (
    A_OVERSPEED,
    A_TORQUE_LIMIT,
    B_OVERSPEED,
    B_TORQUE_LIMIT,
    BATTERY_CHARGE_LIMIT,
    BATTERY_DISCHARGE_LIMIT,
    EECVT,
    ENGINE_CLIPPED,
    ENGINE_DERATED,
    FRICTION_BRAKE,
    SHORTFALL,
    Demand,
    StepResult,
    held_at_rest,
    single_value_result,
    step_result_values,
)

ArrayLike = np.typing.ArrayLike

SHORTFALL_SCORE_G_PER_MPS = 1.0e4
OVERSPEED_SCORE_G = 1.0e4
INADMISSIBLE_SCORE_G = 1.0e15  # e.g. a fixed ratio that would take the engine below idle
_BISECTIONS = 40
_GOLDEN = 36  # golden-section steps: 0.618^36 ~ 3e-8 of the torque interval
_INV_PHI = (np.sqrt(5.0) - 1.0) / 2.0


class SplitDetail(NamedTuple):
    """What a power-split step adds to :class:`StepResult` (flattened back to its shape)."""

    mode: np.ndarray  # index into ``PowerSplit.modes``
    candidate: np.ndarray  # index into ``PowerSplit.candidates``
    output_torque_nm: np.ndarray  # T_p: torque the gear train delivers to the final drive
    output_speed_rad_s: np.ndarray  # omega_p at the achieved mean speed
    mg1_fixed_torque_nm: np.ndarray  # T_f in a two-motor EV mode, else 0


class PowerSplit:
    """A planetary power-split powertrain of one vehicle (quasi-static, backward-facing).

    Parameters
    ----------
    vehicle
        Vehicle parameters; ``machine_a`` is MG1 and ``machine_b`` MG2.
    architecture
        A shipped name (``"bp1"`` ... ``"bp4"``) or a :class:`planetary.Architecture`.

    Examples
    --------
    >>> from hevgym.params import preset
    >>> pt = PowerSplit(preset("midsize-ch4"), "bp1")
    >>> d = pt.demand(10.0, 11.0, dt_s=1.0)
    >>> r = pt.step(d, 0.55, False, 0.0, 0.0, 1.0)
    >>> float(r.speed_mps), float(r.a_torque_nm)
    (11.0, 0.0)
    """

    def __init__(self, vehicle: VehicleParams, architecture: str | planetary.Architecture) -> None:
        arch = (
            planetary.load_architecture(architecture)
            if isinstance(architecture, str)
            else architecture
        )
        if not isinstance(arch, planetary.Architecture):
            raise ConfigError(f"architecture={architecture!r} must be a name or Architecture")
        if vehicle.ripple_cancellation_loss:
            raise ConfigError(
                "ripple_cancellation_loss=True is booked by the EECVT only (its A reacts and "
                f"its B cancels the ripple); the power split {arch.name} has no such "
                "mechanism: set it to false"
            )
        self.architecture = arch
        self.name = arch.name
        base = EECVT(vehicle)
        # Massless gears and rotors: the demand carries no shaft inertia (module notes).
        base.downstream_inertia_kg_m2 = 0.0
        self._base = base
        self.vehicle = vehicle
        self.body = vehicle.body
        self.mass_kg = base.mass_kg
        self.equivalent_mass_kg = base.equivalent_mass_kg
        self.downstream_inertia_kg_m2 = 0.0
        self.shaft_per_speed = base.shaft_per_speed
        self.optimal_line = base.optimal_line
        self.modes = arch.modes
        self.solutions = tuple(planetary.solve_mode(arch, m.name) for m in arch.modes)
        cands: list[tuple[int, float]] = []
        for i, m in enumerate(arch.modes):
            for f in m.mg1_torque_fractions or (0.0,):
                cands.append((i, float(f)))
        self.candidates = tuple(cands)
        for state in (True, False):
            if not any(m.engine_on == state for m in arch.modes):
                raise ConfigError(
                    f"{arch.name}: needs at least one engine-{'on' if state else 'off'} mode"
                )

    # --- shared with the EECVT ------------------------------------------------------------

    def demand(
        self,
        speed_start_mps: ArrayLike,
        speed_end_mps: ArrayLike,
        dt_s: ArrayLike,
        grade: ArrayLike = 0.0,
        drag_reduction: ArrayLike = 0.0,
    ) -> Demand:
        """What the trace asks (:meth:`EECVT.demand`; no shaft inertia, see the notes)."""
        return self._base.demand(speed_start_mps, speed_end_mps, dt_s, grade, drag_reduction)

    def engine_command(self, action: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The shared action mapping (:meth:`EECVT.engine_command`)."""
        return self._base.engine_command(action)

    def action_for_engine_power(self, power_w: ArrayLike) -> np.ndarray:
        """Inverse of :meth:`engine_command` (:meth:`EECVT.action_for_engine_power`)."""
        return self._base.action_for_engine_power(power_w)

    def engine_point_for_power(self, power_w: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(speed, torque) on the optimal-BSFC line (Eq. 5.4)."""
        return self._base.engine_point_for_power(power_w)

    # --- the step -------------------------------------------------------------------------

    def step(
        self,
        demand: Demand,
        soc: ArrayLike,
        engine_on: ArrayLike,
        engine_speed_rad_s: ArrayLike,
        engine_torque_nm: ArrayLike,
        dt_s: ArrayLike,
        mode: ArrayLike | None = None,
    ) -> StepResult:
        """One quasi-static step (same signature and result as :meth:`EECVT.step`).

        ``mode`` (optional, int array broadcast with the batch) forces a mode index of
        :attr:`modes`; its engine state must match ``engine_on``. By default each element
        takes its best admissible mode (module notes).
        """
        return self.step_detail(
            demand, soc, engine_on, engine_speed_rad_s, engine_torque_nm, dt_s, mode
        )[0]

    def step_detail(
        self,
        demand: Demand,
        soc: ArrayLike,
        engine_on: ArrayLike,
        engine_speed_rad_s: ArrayLike,
        engine_torque_nm: ArrayLike,
        dt_s: ArrayLike,
        mode: ArrayLike | None = None,
    ) -> tuple[StepResult, SplitDetail]:
        """:meth:`step` plus the chosen mode and the gear train's output torque."""
        v = self.vehicle
        eng = v.engine
        dt_arr = np.asarray(dt_s, dtype=float)
        soc_arr = np.asarray(soc, dtype=float)
        shape = np.broadcast_shapes(
            np.shape(demand.speed_end_mps), soc_arr.shape, np.shape(engine_on),
            np.shape(engine_speed_rad_s), np.shape(engine_torque_nm), dt_arr.shape,
            np.shape(mode) if mode is not None else (),
        )  # fmt: skip

        def flat(x, dtype=float):
            return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=dtype), shape)).ravel()

        d = Demand(*(flat(f) for f in demand))
        d, t_held = held_at_rest(d)  # a step at rest is held by the friction brakes
        soc_f, dt = flat(soc_arr), flat(dt_arr)
        on = flat(engine_on, bool)
        w_cmd, t_cmd = flat(engine_speed_rad_s), flat(engine_torque_nm)
        n = on.size

        # Engine envelope (Eq. 5.3), exactly as the EECVT.
        w_e = np.where(on, np.clip(w_cmd, eng.idle_speed_rad_s, eng.max_speed_rad_s), 0.0)
        t_e = np.where(on, np.clip(t_cmd, 0.0, engine_model.wot_torque_nm(eng, w_e)), 0.0)
        clipped = on & ((np.abs(w_e - w_cmd) > 1e-9) | (np.abs(t_e - t_cmd) > 1e-9))
        p_dis, p_chg, window = self._base.battery_window(soc_f, dt)

        forced = None
        if mode is not None:
            forced = flat(mode, np.int64)
            if np.any((forced < 0) | (forced >= len(self.modes))):
                raise ConfigError(f"mode indices must lie in [0, {len(self.modes) - 1}]")
            states = np.array([m.engine_on for m in self.modes])[forced]
            if np.any(states != on):
                k = int(np.flatnonzero(states != on)[0])
                raise ConfigError(
                    f"mode {self.modes[forced[k]].name!r} has the engine "
                    f"{'on' if states[k] else 'off'} but engine_on={bool(on[k])} (element {k})"
                )

        best = np.full(n, np.inf)
        out: dict[str, np.ndarray] = {}
        for c, (mi, frac) in enumerate(self.candidates):
            sol = self.solutions[mi]
            sel = on == sol.mode.engine_on
            if forced is not None:
                sel &= forced == mi
            idx = np.flatnonzero(sel)
            if idx.size == 0:
                continue
            sub = self._resolve(
                sol, frac, Demand(*(f[idx] for f in d)), soc_f[idx], w_e[idx], t_e[idx],
                p_dis[idx], p_chg[idx], dt[idx],
            )  # fmt: skip
            score = sub.pop("score")
            take = score < best[idx]
            if not out:
                out = {k: np.zeros(n, dtype=np.asarray(val).dtype) for k, val in sub.items()}
                out["mode"] = np.zeros(n, dtype=np.int64)
                out["candidate"] = np.zeros(n, dtype=np.int64)
            rows = idx[take]
            for k, val in sub.items():
                out[k][rows] = val[take]
            out["mode"][rows] = mi
            out["candidate"][rows] = c
            best[rows] = score[take]
        flags = out["flags"] | np.where(clipped, ENGINE_CLIPPED, 0)
        if t_held is not None:  # the brakes' holding torque, booked as the EECVT books it
            out["t_brk"] = out["t_brk"] - t_held
            flags |= np.where(t_held != 0.0, FRICTION_BRAKE, 0)
        flags |= np.where((flags & (BATTERY_DISCHARGE_LIMIT | BATTERY_CHARGE_LIMIT)) != 0,
                          window, 0)  # fmt: skip
        res = self._assemble(out, d, demand, soc_f, on, flags, dt, shape)
        det = SplitDetail(*(out[k].reshape(shape) for k in
                            ("mode", "candidate", "t_p", "w_p", "t_f")))  # fmt: skip
        return res, det

    # --- internals ------------------------------------------------------------------------

    def _bus_power(self, sol, t_e, t_p, t_f, w1, w2):
        """Bus power [W] drawn by both machines plus accessories for given torques."""
        tq = sol.machine_torques(t_e, t_p, t_f)
        v = self.vehicle
        return (
            machine_model.electrical_power_w(v.machine_a, tq["mg1"], w1)
            + machine_model.electrical_power_w(v.machine_b, tq["mg2"], w2)
            + v.accessory_power_w
        )

    def _bounds(self, sol, t_e, t_f, env):
        """Interval of T_p allowed by the envelopes of machines whose torque depends on it."""
        lo = np.full(np.shape(t_e), -np.inf)
        hi = np.full(np.shape(t_e), np.inf)
        for i, m in enumerate(sol.unknown):
            ge, gp, gf = sol.torque_map[i]
            if gp == 0.0:
                continue
            base = ge * t_e + gf * t_f
            a = (-env[m] - base) / gp
            b = (env[m] - base) / gp
            lo = np.maximum(lo, np.minimum(a, b))
            hi = np.minimum(hi, np.maximum(a, b))
        return lo, hi

    def _argmin_bus(self, sol, t_e, t_f, w1, w2, lo, hi):
        """Golden-section minimiser of the (convex) bus power over T_p in [lo, hi]."""
        a, b = lo.copy(), hi.copy()
        c = b - _INV_PHI * (b - a)
        e = a + _INV_PHI * (b - a)
        fc = self._bus_power(sol, t_e, c, t_f, w1, w2)
        fe = self._bus_power(sol, t_e, e, t_f, w1, w2)
        for _ in range(_GOLDEN):
            left = fc < fe
            b = np.where(left, e, b)
            a = np.where(left, a, c)
            new = np.where(left, b - _INV_PHI * (b - a), a + _INV_PHI * (b - a))
            fnew = self._bus_power(sol, t_e, new, t_f, w1, w2)
            e, fe, c, fc = (
                np.where(left, c, new), np.where(left, fc, fnew),
                np.where(left, new, e), np.where(left, fnew, fe),
            )  # fmt: skip
        return 0.5 * (a + b)

    def _bisect(self, ok_end, bad_end, ok_fn):
        """Move from ``bad_end`` toward ``ok_end`` (vectorised bisection); returns the ok end."""
        ok, bad = ok_end.copy(), bad_end.copy()
        for _ in range(_BISECTIONS):
            mid = 0.5 * (ok + bad)
            good = ok_fn(mid)
            ok = np.where(good, mid, ok)
            bad = np.where(good, bad, mid)
        return ok

    def _choose_output_torque(self, sol, t_e, t_f, w1, w2, env, t_need, p_dis, p_chg, still):
        """T_p nearest the demand within the envelopes and the battery window (+ flags)."""
        n = t_e.size
        flags = np.zeros(n, dtype=np.int64)
        lo, hi = self._bounds(sol, t_e, t_f, env)
        lo = np.minimum(lo, hi)
        # Envelope cap for safety against +-inf (no machine depends on T_p: T_p is free).
        lo = np.where(np.isfinite(lo), lo, -1e7)
        hi = np.where(np.isfinite(hi), hi, 1e7)
        flags |= np.where((t_need > hi + 1e-9) | (t_need < lo - 1e-9), B_TORQUE_LIMIT, 0)
        t_p = np.clip(t_need, lo, hi)
        hold = still & (t_e > 0.0)  # parked with the engine on: brakes hold, machines idle
        if np.any(hold):
            k = np.flatnonzero(hold)
            lo_k = np.clip(np.maximum(t_need[k], lo[k]), None, hi[k])
            t_p[k] = self._argmin_bus(sol, t_e[k], t_f[k], w1[k], w2[k], lo_k, hi[k])
        p = self._bus_power(sol, t_e, t_p, t_f, w1, w2)
        over = p > p_dis
        if np.any(over):
            k = np.flatnonzero(over)
            args = (t_e[k], t_f[k], w1[k], w2[k])
            star = self._argmin_bus(sol, *args[:2], *args[2:], lo[k], hi[k])
            p_star = self._bus_power(sol, t_e[k], star, t_f[k], w1[k], w2[k])
            lim = p_dis[k]
            root = self._bisect(
                star, t_p[k],
                lambda x: self._bus_power(sol, t_e[k], x, t_f[k], w1[k], w2[k]) <= lim,
            )  # fmt: skip
            t_p[k] = np.where(p_star > lim, star, root)
            flags[k] |= BATTERY_DISCHARGE_LIMIT
        p = self._bus_power(sol, t_e, t_p, t_f, w1, w2)
        under = p < -p_chg
        if np.any(under):
            k = np.flatnonzero(under)
            star = self._argmin_bus(sol, t_e[k], t_f[k], w1[k], w2[k], lo[k], hi[k])
            start = np.maximum(t_p[k], star)
            lim = -p_chg[k]
            p_hi = self._bus_power(sol, t_e[k], hi[k], t_f[k], w1[k], w2[k])
            root = self._bisect(
                hi[k], start,
                lambda x: self._bus_power(sol, t_e[k], x, t_f[k], w1[k], w2[k]) >= lim,
            )  # fmt: skip
            t_p[k] = np.where(p_hi < lim, hi[k], root)
            flags[k] |= BATTERY_CHARGE_LIMIT
        return t_p, lo, hi, flags

    def _resolve(self, sol, frac, d: Demand, soc, w_e, t_e, p_dis, p_chg, dt):
        """Resolve one mode (one candidate) for a flat subset of the batch."""
        v = self.vehicle
        eng = v.engine
        n = soc.size
        ref = d.speed_end_mps
        flags = np.zeros(n, dtype=np.int64)
        admissible = np.ones(n, dtype=bool)
        w_p = d.shaft_speed_rad_s
        on = sol.mode.engine_on
        k_out = sol.speed_coefficients("engine")[0]
        if on and sol.dof == 1:
            # Fixed ratio: the gears set the engine speed; deliver the commanded power.
            power = w_e * t_e
            w_e = k_out * w_p
            admissible &= (w_e >= eng.idle_speed_rad_s) & (w_e <= eng.max_speed_rad_s)
            # Outside the engine's speed range the mode is inadmissible (WOT torque is 0
            # there, so the engine delivers nothing; flagged, and never chosen freely).
            w_safe = np.clip(w_e, eng.idle_speed_rad_s, eng.max_speed_rad_s)
            t_e = np.clip(power / w_safe, 0.0, engine_model.wot_torque_nm(eng, w_e))
            t_cmd = power / w_safe
            flags |= np.where(~admissible, ENGINE_CLIPPED, 0)
        elif on:
            # Electrically variable: keep both machines within their speed limits by moving
            # the engine speed (as a THS controller does at low road speed), same power.
            w_lo = np.full(n, eng.idle_speed_rad_s)
            w_hi = np.full(n, eng.max_speed_rad_s)
            for m, mp in (("mg1", v.machine_a), ("mg2", v.machine_b)):
                a, b = sol.speed_coefficients(m)
                if b == 0.0:
                    continue
                e1 = (-mp.max_speed_rad_s - a * w_p) / b
                e2 = (mp.max_speed_rad_s - a * w_p) / b
                w_lo = np.maximum(w_lo, np.minimum(e1, e2))
                w_hi = np.minimum(w_hi, np.maximum(e1, e2))
            move = (w_lo <= w_hi) & ((w_e < w_lo) | (w_e > w_hi))
            if np.any(move):
                power = w_e * t_e
                w_new = np.clip(w_e, w_lo, w_hi)
                t_new = np.clip(power / w_new, 0.0, engine_model.wot_torque_nm(eng, w_new))
                w_e, t_e = np.where(move, w_new, w_e), np.where(move, t_new, t_e)
                flags |= np.where(move, ENGINE_CLIPPED, 0)
            t_cmd = t_e
        else:
            t_cmd = t_e
        speeds = sol.speeds(w_p, w_e)
        m1, m2 = sol.members.index("mg1"), sol.members.index("mg2")
        w1, w2 = speeds[m1], speeds[m2]
        env = {
            "mg1": machine_model.max_torque_nm(v.machine_a, w1),
            "mg2": machine_model.max_torque_nm(v.machine_b, w2),
        }
        t_f = frac * env["mg1"] if sol.fixed else np.zeros(n)
        # Machines whose torque does not depend on T_p react the engine: cap its torque.
        over_a = np.zeros(n, dtype=bool)
        for i, m in enumerate(sol.unknown):
            ge, gp, gf = sol.torque_map[i]
            if gp == 0.0 and ge != 0.0:
                cap = np.maximum(env[m] - np.abs(gf * t_f), 0.0) / abs(ge)
                hit = t_e > cap + 1e-9
                t_e = np.minimum(t_e, cap)
                over_a |= hit
                flags |= np.where(hit, A_TORQUE_LIMIT if m == "mg1" else B_TORQUE_LIMIT, 0)
        lo, hi = self._bounds(sol, t_e, t_f, env)
        empty = lo > hi + 1e-9
        if np.any(empty):  # compound split: the engine torque is too large for both machines
            k = np.flatnonzero(empty)
            env_k = {m: env[m][k] for m in env}

            def fits(te, k=k, env_k=env_k):
                a, b = self._bounds(sol, te, t_f[k], env_k)
                return a <= b

            t_e[k] = self._bisect(np.zeros(k.size), t_e[k], fits)
            flags[k] |= A_TORQUE_LIMIT
            over_a[k] = True
        flags |= np.where(np.abs(w1) > v.machine_a.max_speed_rad_s, A_OVERSPEED, 0)
        flags |= np.where(np.abs(w2) > v.machine_b.max_speed_rad_s, B_OVERSPEED, 0)
        t_need = d.final_drive_torque_nm
        still = (d.speed_start_mps <= 0.0) & (d.speed_end_mps <= 0.0)
        t_p, lo, hi, lim = self._choose_output_torque(
            sol, t_e, t_f, w1, w2, env, t_need, p_dis, p_chg, still
        )
        # Charge conflict: the powertrain would push more torque than the trace needs so as
        # not to overcharge the battery. Derate the engine instead (as a BMS would).
        conflict = (t_e > 0.0) & (t_p > t_need + 1e-9) & ~still
        # At standstill the output does no work, so the engine's power can only go to the
        # battery: cap it at the charge limit (conservatively, ignoring machine losses).
        parked = still & (t_e > 0.0) & ((lim & BATTERY_CHARGE_LIMIT) != 0)
        if np.any(parked):
            t_e = np.where(parked, np.minimum(t_e, p_chg / np.maximum(w_e, 1e-9)), t_e)
            if not np.any(conflict):
                t_p, lo, hi, lim = self._choose_output_torque(
                    sol, t_e, t_f, w1, w2, env, t_need, p_dis, p_chg, still
                )
        if np.any(conflict):
            k = np.flatnonzero(conflict)
            sub = (t_f[k], w1[k], w2[k])
            env_k = {m: env[m][k] for m in env}
            need_k, chg_k = t_need[k], p_chg[k]

            def ok(te, sub=sub, env_k=env_k, need_k=need_k, chg_k=chg_k):
                a, b = self._bounds(sol, te, sub[0], env_k)
                tp = np.clip(need_k, a, np.maximum(a, b))
                return (a <= need_k + 1e-9) & (self._bus_power(sol, te, tp, *sub) >= -chg_k - 1e-6)

            t_e[k] = self._bisect(np.zeros(k.size), t_e[k], ok)
            t_p, lo, hi, lim = self._choose_output_torque(
                sol, t_e, t_f, w1, w2, env, t_need, p_dis, p_chg, still
            )
        flags |= lim
        flags |= np.where(on & (t_e < t_cmd - 1e-9) & ~over_a, ENGINE_DERATED, 0)
        t_brk = np.maximum(t_p - t_need, 0.0)
        short = t_p < t_need - 1e-6
        if np.any(short):
            d, t_p_new, t_brk = self._base.apply_shortfall(d, short, t_p, np.zeros(n), t_brk, dt)
            t_p = np.where(short, t_p_new, t_p)
            w_p = d.shaft_speed_rad_s
            if on and sol.dof == 1:  # the gears move the engine with the achieved speed
                w_e = k_out * w_p
                t_e = np.minimum(t_e, engine_model.wot_torque_nm(eng, w_e))
            speeds = sol.speeds(w_p, w_e)
            w1, w2 = speeds[m1], speeds[m2]
            flags |= np.where(short, SHORTFALL, 0)
        flags |= np.where(t_brk > 0.0, FRICTION_BRAKE, 0)
        tq = sol.machine_torques(t_e, t_p, t_f)
        t1, t2 = tq["mg1"], tq["mg2"]
        p_bus = (
            machine_model.electrical_power_w(v.machine_a, t1, w1)
            + machine_model.electrical_power_w(v.machine_b, t2, w2)
            + v.accessory_power_w
        )
        batt = battery_model.solve(v.battery, soc, p_bus)
        fuel_g = 1e3 * engine_model.fuel_rate_kg_s(eng, t_e, w_e) * dt
        over = (flags & (A_OVERSPEED | B_OVERSPEED)) != 0
        lhv = eng.fuel_lhv_j_per_kg
        score = (
            fuel_g
            + 1e3 * batt.chemical_power_w * dt / lhv
            + np.where(over, OVERSPEED_SCORE_G, 0.0)
            + SHORTFALL_SCORE_G_PER_MPS * np.abs(ref - d.speed_end_mps)
        )
        return {
            "w_e": w_e, "t_e": t_e, "w1": w1, "t1": t1, "w2": w2, "t2": t2, "w_p": w_p,
            "t_p": t_p, "t_brk": t_brk, "t_f": t_f, "flags": flags,
            **{f"d_{k}": val for k, val in d._asdict().items()},
            "score": np.where(admissible, score, INADMISSIBLE_SCORE_G),
        }  # fmt: skip

    def _assemble(self, o, d, demand, soc, on, flags, dt, shape) -> StepResult:
        """StepResult (and its energy ledger) from the chosen candidates' signals."""
        v = self.vehicle
        eng = v.engine
        da = Demand(*(o[f"d_{k}"] for k in Demand._fields))
        w_e, t_e, w1, t1, w2, t2, w_p = (o[k] for k in ("w_e", "t_e", "w1", "t1", "w2", "t2",
                                                       "w_p"))  # fmt: skip
        t_brk = o["t_brk"]
        p_e1 = machine_model.electrical_power_w(v.machine_a, t1, w1)
        p_e2 = machine_model.electrical_power_w(v.machine_b, t2, w2)
        p_bus = p_e1 + p_e2 + v.accessory_power_w
        batt = battery_model.solve(v.battery, soc, p_bus)
        fuel_rate = engine_model.fuel_rate_kg_s(eng, t_e, w_e)
        kinetic = 0.5 * self.equivalent_mass_kg * (da.speed_end_mps**2 - da.speed_start_mps**2)
        values = step_result_values(
            d, da, on=on, flags=flags, dt=dt, engine_speed_rad_s=w_e, engine_torque_nm=t_e,
            fuel_rate_kg_s=fuel_rate, fuel_lhv_j_per_kg=eng.fuel_lhv_j_per_kg,
            a_speed_rad_s=w1, a_torque_nm=t1, a_elec_power_w=p_e1, b_speed_rad_s=w2,
            b_torque_nm=t2, b_elec_power_w=p_e2, brake_torque_nm=t_brk, brake_speed_rad_s=w_p,
            battery_power_w=p_bus, battery_current_a=batt.current_a,
            battery_voltage_v=batt.terminal_voltage_v,
            battery_chemical_power_w=batt.chemical_power_w, battery_loss_w=batt.loss_w,
            soc_next=soc + batt.soc_rate_per_s * dt, kinetic_j=kinetic,
            final_drive_speed_rad_s=w_p, accessory_power_w=v.accessory_power_w,
        )  # fmt: skip
        if not shape:
            return single_value_result(values)
        return StepResult._make(np.asarray(val).reshape(shape) for val in values)
