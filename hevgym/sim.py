"""Drive-cycle simulation of an EECVT vehicle: ``simulate(vehicle, cycle, ...) -> Trajectory``.

Two ways of driving the trace (``mode``):

``"backward"`` (fast; used by envs, ECMS, DP and sweeps)
    Each step asks the powertrain for the trace's next speed
    (:meth:`hevgym.powertrain.eecvt.EECVT.step`). Where it cannot deliver, the vehicle
    reaches what it can; the next step starts from the achieved speed and asks for the
    trace again (catch-up), and the shortfall is the speed error. The multi-state
    controller's state depends on SOC only through its thresholds, so the cycle is evaluated
    in *segments* in which the SOC mode cannot change: each segment is one batch of the
    powertrain step, with the segment's SOC path found by fixed-point iteration; a segment
    ends at the first SOC threshold crossing or the first shortfall, and the next one starts
    there. The result equals the step-by-step simulation to the iteration tolerance.

``"forward"`` (Chapter 3's default)
    The PI driver (Eq. 3.27-3.28) sees the speed error and produces throttle and brake; the
    hybrid controller turns them into the torque request T_dr (Eq. 3.29) and splits it between
    the engine (through A's reaction) and B (Section 3.3.1). The rigid 2-DOF vehicle
    (Eq. 3.7) is integrated with an internal step ``driver_substep_s`` (10 ms by default; the
    closed speed loop's time constant is about 0.08 s) using the road-load and final-drive
    functions of :mod:`hevgym.physics.road`; the request is capped at what the powertrain can
    deliver in the step. At a stop the driver holds the vehicle with the friction brakes
    (no request, the PI integral frozen; :func:`hevgym.controllers.driver.holds_at_rest`),
    which also react a grade's force at a standstill. Each controller step (``dt_s``) is
    then resolved by the same quasi-static powertrain step over the speed change the driver
    achieved, so every component limit and every energy term comes from one model and the
    ledger closes.

``fidelity`` selects a runner from a registry (:func:`register_fidelity`); ``"quasi-static"``
is this module's, ``"dynamic"`` is registered by :mod:`hevgym.powertrain.dynamic` when that
module is importable.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hevgym import metrics
from hevgym.controllers.driver import (
    STOP_DECEL_MPS2,
    PIDriver,
    holds_at_rest,
    throttle_brake,
)
from hevgym.controllers.rule_based import (
    BOOST,
    MODE_NAMES,
    MODE_NORMAL,
    REST,
    STATE_NAMES,
    MultiStateController,
)
from hevgym.cycles import DriveCycle
from hevgym.errors import ConfigError
from hevgym.params import VehicleParams, load_vehicle
from hevgym.physics import road as road_model
from hevgym.physics.ledger import EnergyLedger
from hevgym.powertrain.eecvt import EECVT, SHORTFALL, Demand, StepResult, held_at_rest

STEP_FIELDS = StepResult._fields
EXTRA_FIELDS = (
    "time_s",
    "state",
    "soc_mode",
    "request_nm",
    "throttle",
    "brake",
    "speed_error_max_mps",
    "output_torque_nm",
    "distance_m",
    "fuel_cumulative_g",
)
LEDGER_FIELDS = tuple(f for f in STEP_FIELDS if f.startswith("energy_"))
COMPONENTS = ("ice", "battery", "a", "b")


# --- the result ----------------------------------------------------------------------------


@dataclass
class Trajectory:
    """Every signal of a run, one entry per step (stamped at the step's end), and its ledger.

    Attributes
    ----------
    signals
        Arrays of shape (n_steps,): every field of
        :class:`hevgym.powertrain.eecvt.StepResult` (speeds, torques, powers of the engine,
        A, B, battery and brakes, SOC at the step end, fuel, flags, energy terms) plus
        ``time_s``, ``state`` (1-6, :data:`hevgym.controllers.rule_based.STATE_NAMES`),
        ``soc_mode`` (SOC hysteresis: 0 normal, 1 charging, 2 protection), ``request_nm``
        (T_dr), ``throttle``, ``brake``,
        ``speed_error_max_mps`` (largest |error| inside the step; forward mode resolves it
        on the driver's substeps), ``output_torque_nm`` (final-drive input torque T_d),
        ``distance_m`` and ``fuel_cumulative_g`` (cumulative). Signals are also attributes:
        ``traj.soc``.
    ledger
        :class:`hevgym.physics.ledger.EnergyLedger` over the run.
    propelled
        False when a failure leaves no way to drive (then the arrays are empty).
    """

    vehicle: VehicleParams
    cycle: DriveCycle
    base_cycle: DriveCycle
    controller: str
    fidelity: str
    mode: str
    dt_s: float
    soc_initial: float
    signals: dict[str, np.ndarray]
    ledger: EnergyLedger
    failures: tuple[str, ...] = ()
    propelled: bool = True
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    repeat: int = 1

    def __getattr__(self, name: str) -> np.ndarray:
        signals = self.__dict__.get("signals", {})
        if name in signals:
            return signals[name]
        raise AttributeError(f"Trajectory has no signal or attribute {name!r}")

    def __len__(self) -> int:
        return int(self.signals["time_s"].size) if "time_s" in self.signals else 0

    def to_dataframe(self):
        """The signals as a :class:`pandas.DataFrame` indexed by ``time_s`` (lazy import)."""
        from hevgym.errors import require

        pd = require("pandas", "dev")
        df = pd.DataFrame({k: np.asarray(v) for k, v in self.signals.items()})
        if "state" in df:
            df["state_name"] = df["state"].map(STATE_NAMES)
        return df.set_index("time_s")

    @property
    def soc_final(self) -> float:
        """SOC at the end of the run [-]."""
        return float(self.signals["soc"][-1]) if len(self) else self.soc_initial

    @property
    def distance_total_m(self) -> float:
        """Distance driven [m]."""
        return float(self.signals["distance_m"][-1]) if len(self) else 0.0

    @property
    def fuel_total_g(self) -> float:
        """Fuel burned [g]."""
        return float(np.sum(self.signals["fuel_g"])) if len(self) else 0.0

    def time_in_state_s(self) -> dict[str, float]:
        """Seconds spent in each controller state (Table 3.3), keyed by state name."""
        out = dict.fromkeys(STATE_NAMES.values(), 0.0)
        if not len(self):
            return out
        dt = np.diff(np.concatenate([[self.cycle.time_s[0]], self.signals["time_s"]]))
        for k, name in STATE_NAMES.items():
            out[name] = float(np.sum(dt[self.signals["state"] == k]))
        return out

    def corrected_mpg_series(self, method: str = "eq330") -> np.ndarray:
        """Real-time cumulative SOC-corrected MPG (Fig. 3.16) at each step end."""
        eta = (
            metrics.parked_charging_fuel_per_soc_g(self.vehicle, self.fidelity)
            if method == "eq330"
            else metrics.ev_distance_per_soc_m(self.vehicle, self.base_cycle)
        )
        return metrics.cumulative_corrected_mpg(
            self.signals["distance_m"],
            self.signals["fuel_cumulative_g"],
            self.signals["soc"],
            eta,
            method,
            soc_initial=self.soc_initial,
        )

    def summary(self) -> dict[str, Any]:
        """The run's figures, units in the keys (the JSON of ``hevgym simulate``).

        ``mpg_soc_corrected_eq330`` and ``..._eq331`` use eta_d and eta_r of
        :mod:`hevgym.metrics` (eta_r on ``base_cycle``, the cycle before repetition), both
        with the signed SOC change; ``mpg_soc_corrected`` is the dissertation's pairing of
        them (Eq. 3.30 for a deficit, Eq. 3.31 for a surplus,
        :func:`hevgym.metrics.mpg_soc_corrected`).
        ``energy_residual_frac`` is the ledger residual over the energy in. Where a failure
        leaves the vehicle unable to move, only ``propelled`` (false), ``failures`` and
        ``notes`` carry information and the numbers are ``None``.
        """
        base: dict[str, Any] = {
            "vehicle": self.vehicle.name,
            # The quasi-static option only: the dynamic fidelity carries the ripple itself.
            "ripple_cancellation_loss": (
                self.vehicle.ripple_cancellation_loss if self.fidelity == "quasi-static" else None
            ),
            "cycle": self.cycle.name,
            "controller": self.controller,
            "fidelity": self.fidelity,
            "mode": self.mode,
            "dt_s": self.dt_s,
            "repeat": self.repeat,
            "failures": list(self.failures),
            "propelled": self.propelled,
            "notes": list(self.notes),
            "wall_s": self.wall_s,
        }
        keys = (
            "distance_m fuel_g mpg soc_initial soc_final soc_min soc_max mpg_soc_corrected "
            "mpg_soc_corrected_eq330 mpg_soc_corrected_eq331 max_speed_error_mps "
            "energy_residual_frac time_in_state_s energy_j eta_d_g_per_soc eta_r_m_per_soc "
            "engine_on_s engine_starts"
        ).split()
        if not self.propelled or not len(self):
            return {**base, **dict.fromkeys(keys)}
        s = self.signals
        dist, fuel = self.distance_total_m, self.fuel_total_g
        s0, s1 = self.soc_initial, self.soc_final
        try:
            eta_d = metrics.parked_charging_fuel_per_soc_g(self.vehicle, self.fidelity)
        except ValueError:  # e.g. no working engine or battery: no parked charging exists
            eta_d = float("nan")
        try:
            eta_r = metrics.ev_distance_per_soc_m(self.vehicle, self.base_cycle)
        except ValueError:
            eta_r = float("nan")
        on = s["engine_on"].astype(bool)
        dt = np.diff(np.concatenate([[self.cycle.time_s[0]], s["time_s"]]))
        return {
            **base,
            "distance_m": dist,
            "fuel_g": fuel,
            "mpg": metrics.mpg(dist, fuel),
            "soc_initial": s0,
            "soc_final": s1,
            "soc_min": float(min(s0, np.min(s["soc"]))),
            "soc_max": float(max(s0, np.max(s["soc"]))),
            "mpg_soc_corrected": metrics.mpg_soc_corrected(dist, fuel, s0, s1, eta_d, eta_r),
            "mpg_soc_corrected_eq330": metrics.mpg_soc_corrected_eq330(dist, fuel, s0, s1, eta_d),
            "mpg_soc_corrected_eq331": metrics.mpg_soc_corrected_eq331(dist, fuel, s0, s1, eta_r),
            "max_speed_error_mps": float(np.max(np.abs(s["speed_error_max_mps"]))),
            "energy_residual_frac": metrics.energy_residual_fraction(self.ledger),
            "time_in_state_s": self.time_in_state_s(),
            "energy_j": metrics.ledger_summary(self.ledger),
            "eta_d_g_per_soc": eta_d,
            "eta_r_m_per_soc": eta_r,
            "engine_on_s": float(np.sum(dt[on])),
            "engine_starts": int(np.sum(on[1:] & ~on[:-1]) + int(on[0])),
        }


# --- the run specification and the registry --------------------------------------------------


@dataclass(frozen=True)
class SimSpec:
    """Everything a fidelity runner needs, validated by :func:`simulate`."""

    vehicle: VehicleParams
    cycle: DriveCycle  # already repeated and resampled to dt_s
    base_cycle: DriveCycle
    controller: str
    mode: str
    dt_s: float
    soc_initial: float
    failures: tuple[str, ...]
    repeat: int
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)


Runner = Callable[[SimSpec], Trajectory]
_RUNNERS: dict[str, Runner] = {}
_LAZY_RUNNERS = {"dynamic": "hevgym.powertrain.dynamic"}  # module that registers on import


def register_fidelity(name: str, runner: Runner) -> None:
    """Register ``runner(spec) -> Trajectory`` for ``simulate(..., fidelity=name)``."""
    _RUNNERS[str(name)] = runner


def available_fidelities() -> list[str]:
    """Registered fidelity names (lazily registered ones included)."""
    return sorted(set(_RUNNERS) | set(_LAZY_RUNNERS))


def _runner(name: str) -> Runner:
    if name not in _RUNNERS and name in _LAZY_RUNNERS:
        try:
            importlib.import_module(_LAZY_RUNNERS[name])
        except ImportError as exc:
            raise ConfigError(f"fidelity={name!r} is not available: {exc}") from exc
    if name not in _RUNNERS:
        raise ConfigError(f"fidelity={name!r} is not one of {available_fidelities()}")
    return _RUNNERS[name]


def parse_failures(failures: str | Iterable[str] | None) -> tuple[str, ...]:
    """Normalise ``"ice,a"`` or ``["ICE", "a"]`` to a sorted tuple of component names."""
    if failures is None:
        return ()
    items = failures.split(",") if isinstance(failures, str) else list(failures)
    out = set()
    for item in items:
        key = str(item).strip().lower()
        if not key:
            continue
        if key not in COMPONENTS:
            raise ConfigError(f"failure {item!r} is not one of {', '.join(COMPONENTS)}")
        out.add(key)
    return tuple(c for c in COMPONENTS if c in out)


def simulate(
    vehicle: str | VehicleParams | Mapping[str, Any],
    cycle: str | DriveCycle,
    controller: str = "rule",
    fidelity: str = "quasi-static",
    mode: str = "forward",
    dt_s: float | None = None,
    soc_initial: float | None = None,
    failures: str | Iterable[str] | None = (),
    repeat: int = 1,
    **options: Any,
) -> Trajectory:
    """Simulate a vehicle on a drive cycle.

    Parameters
    ----------
    vehicle
        Preset name, :class:`~hevgym.params.VehicleParams`, mapping or YAML path.
    cycle
        Cycle name (:func:`hevgym.cycles.load`) or a :class:`~hevgym.cycles.DriveCycle`.
    controller
        ``"rule"``: the multi-state controller of Section 3.3.2.
    fidelity
        ``"quasi-static"`` (rigid shafts, this module) or ``"dynamic"``
        (:mod:`hevgym.powertrain.dynamic`).
    mode
        ``"forward"`` (PI driver, Chapter 3) or ``"backward"`` (follows the trace).
    dt_s
        Controller / quasi-static step [s]; default the cycle's sample interval (the cycle
        is resampled when they differ).
    soc_initial
        Initial SOC [-]; default ``vehicle.soc_initial``.
    failures
        Failed components, any of ``"ice"``, ``"battery"``, ``"a"``, ``"b"`` (Table 3.5).
    repeat
        Drive the cycle this many times back to back.
    **options
        ``driver_substep_s`` (forward mode internal step, default 0.01 s),
        ``driver_capacity`` (forward mode: ``"b+engine"``, the default, scales the request
        to T_c plus the running engine's torque; ``"table"`` to T_c alone, see
        :func:`run_forward`),
        ``soc_tolerance`` (segment SOC fixed point, default 1e-7), ``forward_stepwise``
        (forward mode: resolve every step on its own instead of in segments; a reference),
        ``shortfall`` (backward mode and failures: ``"catch-up"``, the default, or
        ``"reset"``, see :func:`shortfall_policy`).

    Returns
    -------
    Trajectory

    Raises
    ------
    ConfigError
        For an unknown controller, fidelity, mode or failure name, or a bad step or SOC.
    """
    from hevgym import cycles as cycles_mod

    v = load_vehicle(vehicle)
    base = cycle if isinstance(cycle, DriveCycle) else cycles_mod.load(cycle)
    if not isinstance(base, DriveCycle):
        raise ConfigError(f"cycle={cycle!r} is not a cycle name or DriveCycle")
    if controller not in ("rule", "rule-based", "multistate"):
        raise ConfigError(f"controller={controller!r} is not one of 'rule'")
    if mode not in ("forward", "backward"):
        raise ConfigError(f"mode={mode!r} is not one of 'forward', 'backward'")
    if isinstance(repeat, bool) or not isinstance(repeat, int | np.integer) or repeat < 1:
        raise ConfigError(f"repeat={repeat!r} is outside the valid range: an integer >= 1")
    known = {
        "driver_substep_s",
        "driver_capacity",
        "soc_tolerance",
        "forward_stepwise",
        "shortfall",
    }
    unknown = sorted(set(options) - known)
    if unknown and fidelity == "quasi-static":
        raise TypeError(f"simulate() got unexpected keyword argument(s) {unknown}")
    cyc = base.repeat(int(repeat)) if repeat > 1 else base
    try:
        native_dt = cyc.dt_s
    except ValueError:
        native_dt = None
    if dt_s is None:
        if native_dt is None:
            raise ConfigError(f"cycle {cyc.name!r} is not uniformly sampled: give dt_s")
        dt_s = native_dt
    dt_s = float(dt_s)
    if not (0.0 < dt_s <= 10.0):
        raise ConfigError(f"dt_s={dt_s!r} is outside the valid range (0, 10] s")
    if native_dt is None or abs(native_dt - dt_s) > 1e-12:
        cyc = cyc.resample(dt_s)
    s0 = v.soc_initial if soc_initial is None else float(soc_initial)
    bp = v.battery
    if not (bp.soc_min <= s0 <= bp.soc_max):
        raise ConfigError(
            f"soc_initial={s0!r} is outside the valid range [{bp.soc_min}, {bp.soc_max}]"
        )
    spec = SimSpec(
        vehicle=v,
        cycle=cyc,
        base_cycle=base,
        controller="rule",
        mode=mode,
        dt_s=dt_s,
        soc_initial=s0,
        failures=parse_failures(failures),
        repeat=int(repeat),
        options=dict(options),
    )
    runner = _runner(fidelity)
    start = time.perf_counter()
    traj = runner(spec)
    traj.wall_s = time.perf_counter() - start
    return traj


# --- shared pieces for runners ---------------------------------------------------------------


def make_trajectory(
    spec: SimSpec, signals: Mapping[str, np.ndarray], fidelity: str, notes: Iterable[str] = ()
) -> Trajectory:
    """Assemble a :class:`Trajectory`: adds cumulative distance and fuel, fills the ledger.

    ``speed_start_mps`` (each step's start speed) is added when missing (the previous
    step's end speed). ``signals`` must hold the :class:`StepResult` fields (energy terms
    included) and the
    extra fields ``time_s``, ``state``, ``mode``, ``request_nm``, ``throttle``, ``brake``,
    ``speed_error_max_mps``, ``output_torque_nm``; runners of other fidelities use this too.
    """
    sig = {k: np.asarray(v) for k, v in signals.items()}
    if "speed_start_mps" not in sig:  # else steps may restart from the trace (reset)
        sig["speed_start_mps"] = np.concatenate([[spec.cycle.speed_mps[0]], sig["speed_mps"][:-1]])
    v0 = sig["speed_start_mps"]
    dt = np.diff(np.concatenate([[spec.cycle.time_s[0]], sig["time_s"]]))
    sig["distance_m"] = np.cumsum(0.5 * (v0 + sig["speed_mps"]) * dt)
    sig["fuel_cumulative_g"] = np.cumsum(sig["fuel_g"])
    ledger = EnergyLedger()
    ledger.add(**{f[len("energy_") : -len("_j")]: sig[f] for f in LEDGER_FIELDS})
    return Trajectory(
        vehicle=spec.vehicle,
        cycle=spec.cycle,
        base_cycle=spec.base_cycle,
        controller=spec.controller,
        fidelity=fidelity,
        mode=spec.mode,
        dt_s=spec.dt_s,
        soc_initial=spec.soc_initial,
        signals=sig,
        ledger=ledger,
        failures=spec.failures,
        propelled=True,
        notes=list(notes),
        repeat=spec.repeat,
    )


def _take(r: StepResult, n: int) -> dict[str, np.ndarray]:
    return {f: np.array(getattr(r, f)[:n]) for f in STEP_FIELDS}


def _rule_commands(ctrl, mode, demand, pt, soc_in, dt):
    """States and engine commands of a segment, and the step at ``soc_in`` for them.

    An engine the battery's charge limit derates keeps running at the torque the battery
    accepts (the step reports ``engine_derated``): the charge limit then binds, so the
    battery charges as fast as it can.
    """
    state = ctrl.states(mode, demand.speed_start_mps, demand.shaft_torque_nm)
    on, w, t = ctrl.engine_command(state)
    return state, on, w, t, pt.step(demand, soc_in, on, w, t, dt)


def _segment(pt, demand, soc0, on, w, t, dt, tol, first=None, max_iter=12):
    """Batch step of a segment with its SOC path by fixed-point iteration.

    Each pass evaluates the whole segment on the previous pass's SOC path; it stops when the
    path moves by at most ``tol``, so the returned step and SOC path agree to ``tol``
    (or after ``max_iter`` passes: the callers then accept at most the first step, whose
    SOC input is exact).
    """
    n = demand.speed_end_mps.shape[0]
    soc_in = np.full(n, soc0)
    r = first
    for it in range(max_iter):
        if r is None:
            r = pt.step(demand, soc_in, on, w, t, dt)
        soc_out = soc0 + np.cumsum(r.soc - soc_in)
        new_in = np.concatenate([[soc0], soc_out[:-1]])
        converged = bool(np.max(np.abs(new_in - soc_in)) <= tol)
        if converged or it == max_iter - 1:
            break
        soc_in, r = new_in, None
    return r, soc_out, converged


def shortfall_policy(spec: SimSpec) -> str:
    """``"catch-up"`` (default) or ``"reset"``: what a backward step starts from after a miss.

    ``"catch-up"``: the achieved speed (the vehicle is where it got to and asks for the trace
    again). ``"reset"``: the trace's speed, as trace-miss accounting in backward-facing
    simulators does; each step's shortfall is then that step's alone (a vehicle that cannot
    launch still shows what it does wherever the trace is within its reach).
    """
    policy = spec.options.get("shortfall", "catch-up")
    if policy not in ("catch-up", "reset"):
        raise ConfigError(f"shortfall={policy!r} is not one of 'catch-up', 'reset'")
    return policy


def window_demand(
    pt, cycle: DriveCycle, dt_all: np.ndarray, i: int, j: int, v_now: float, reset: bool
) -> tuple[Demand, np.ndarray]:
    """What the trace asks over its steps ``i .. j-1``, one backward-facing window.

    The first step starts from the speed reached, ``v_now`` (catch-up), or from the trace's
    (``reset``, see :func:`shortfall_policy`); every later step from the trace's.

    Parameters
    ----------
    pt
        The powertrain (``demand(v0, v1, dt, grade)`` as :meth:`EECVT.demand`).
    cycle : DriveCycle
    dt_all : ndarray
        ``np.diff(cycle.time_s)`` [s].
    i, j : int
        First step and one past the last.
    v_now : float
        Speed at the start of step ``i`` [m/s].
    reset : bool
        Start from the trace's speed instead of ``v_now``.

    Returns
    -------
    (Demand, ndarray)
        The window's demand and its step lengths [s].
    """
    speed = cycle.speed_mps
    v0 = speed[i:j].copy()
    if not reset:
        v0[0] = v_now
    dt = dt_all[i:j]
    return pt.demand(v0, speed[i + 1 : j + 1], dt, cycle.grade[i:j]), dt


def run_backward(spec: SimSpec, pt=None, window: int = 400) -> Trajectory:
    """Backward-facing quasi-static run with the multi-state controller (see module doc).

    ``window`` is the longest segment evaluated as one batch; after a segment cut short by
    a shortfall the next one is shorter (twice the last accepted length, at least 4).
    """
    max_window = window
    v = spec.vehicle
    pt = EECVT(v) if pt is None else pt
    ctrl = MultiStateController(v)
    cyc = spec.cycle
    dt_all = np.diff(cyc.time_s)
    n = cyc.n_steps
    tol = float(spec.options.get("soc_tolerance", 1e-7))
    reset = shortfall_policy(spec) == "reset"
    i, soc, v_now = 0, spec.soc_initial, float(cyc.speed_mps[0])
    mode = ctrl.initial_mode(soc)
    chunks: list[dict[str, np.ndarray]] = []
    while i < n:
        j = min(n, i + window)
        d, dt = window_demand(pt, cyc, dt_all, i, j, v_now, reset)
        state, on, w, t, first = _rule_commands(ctrl, mode, d, pt, np.full(j - i, soc), dt)
        r, soc_out, converged = _segment(pt, d, soc, on, w, t, dt, tol, first)
        cut = j - i if converged else 1
        changed = np.nonzero(ctrl.next_mode(mode, soc_out) != mode)[0]
        if changed.size:
            cut = min(cut, int(changed[0]) + 1)
        short = np.nonzero(r.flags & SHORTFALL)[0]
        if short.size and not reset:
            cut = min(cut, int(short[0]) + 1)
        part = _take(r, cut)
        part["speed_start_mps"] = np.array(d.speed_start_mps[:cut])
        part["soc"] = soc_out[:cut]
        part["state"] = state[:cut]
        part["soc_mode"] = np.full(cut, mode)
        part["request_nm"] = np.array(d.shaft_torque_nm[:cut])
        part["output_torque_nm"] = np.array(d.final_drive_torque_nm[:cut])
        chunks.append(part)
        soc = float(soc_out[cut - 1])
        v_now = float(r.speed_mps[cut - 1])
        mode = int(ctrl.next_mode(mode, soc))
        i += cut
        window = int(min(max_window, max(4, 2 * cut)))
    sig = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    # Backward facing: no driver; throttle/brake report the request as a fraction of T_c.
    _u, f_t, f_b = throttle_brake(sig["request_nm"] / v.controller.torque_capacity_nm)
    sig["throttle"], sig["brake"] = f_t, f_b
    sig["time_s"] = np.array(cyc.time_s[1:])
    sig["speed_error_max_mps"] = np.abs(sig["speed_error_mps"])
    notes = []
    n_short = int(np.count_nonzero(sig["flags"] & SHORTFALL))
    if n_short:
        notes.append(f"{n_short} steps fell short of the trace (see speed_error_mps)")
    return make_trajectory(spec, sig, "quasi-static", notes)


# --- forward-facing --------------------------------------------------------------------------


class _Longitudinal:
    """Rigid 2-DOF vehicle of Eq. 3.7 seen from the output shaft, for the driver loop.

    ``T = T_d + (I_AS + I_B) omega_d'`` and ``F_w(T_d) = m_eq a + F_road(v)`` (Eq. 3.3-3.4).
    The final drive is linear on each power-flow branch, so with the branch's wheel force
    per shaft torque ``s`` (from :func:`hevgym.physics.road.wheel_force_for_shaft_torque`)
    the acceleration is ``a = (s T - F_road) / (m_eq + s I r_f / r_w)`` exactly.
    """

    def __init__(self, pt: EECVT) -> None:
        body = pt.body
        self.body = body
        self.mass_kg = pt.mass_kg
        self.m_eq = pt.equivalent_mass_kg
        k = pt.downstream_inertia_kg_m2 * pt.shaft_per_speed
        self.s_pos = float(road_model.wheel_force_for_shaft_torque(body, 1.0))
        self.s_neg = -float(road_model.wheel_force_for_shaft_torque(body, -1.0))
        self.den_pos = self.m_eq + self.s_pos * k
        self.den_neg = self.m_eq + self.s_neg * k

    def road_n(self, speed_mps: np.ndarray, grade: float) -> list[float]:
        """Road load [N] along a speed path (one vectorised call)."""
        return road_model.road_load(self.body, self.mass_kg, speed_mps, grade).total_n.tolist()


def run_forward(spec: SimSpec, pt=None) -> Trajectory:
    """Forward-facing quasi-static run: PI driver, hybrid and multi-state controllers.

    Notes
    -----
    Speed: the driver and the vehicle are integrated step after step (plain arithmetic on
    the substeps) for a segment in which the SOC mode is assumed to hold; the powertrain
    steps of the segment are then resolved in one batch with the SOC path by fixed point.
    The segment is accepted up to the first SOC-mode change; a step the batch cannot settle
    (a shortfall) is redone on its own with the driver capped at what the powertrain
    reached. ``forward_stepwise=True`` resolves every
    step on its own (the reference the tests compare with).

    Torque capacity (Eq. 3.29). Table 3.6's T_c = 375 N·m equals machine B's rated
    torque. Read as a cap on the final-drive input torque it limits the sedan to about
    2.3 m/s^2, while US06 asks for 3.8 m/s^2: the speed error would reach ~2.9 m/s, not the
    seed's 0.81 m/s, and the seed's UDDS error (0.105 m/s) is likewise only reproduced with a
    larger capacity. So by default T_c is read as B's share and the running engine's torque
    adds to it (``T_dr = (f_t - f_b)(T_c + T_E)``): full throttle asks for all that B and the
    engine can give. ``driver_capacity="table"`` keeps T_c alone.
    """
    v = spec.vehicle
    pt = EECVT(v) if pt is None else pt
    ctrl = MultiStateController(v)
    cp = v.controller
    driver = PIDriver.from_params(cp)
    cyc = spec.cycle
    t_s, v_ref, grade = cyc.time_s, cyc.speed_mps, cyc.grade
    h_target = float(spec.options.get("driver_substep_s", 0.01))
    if not (0.0 < h_target <= spec.dt_s):
        raise ConfigError(f"driver_substep_s={h_target!r} is outside (0, dt_s={spec.dt_s}]")
    capacity = spec.options.get("driver_capacity", "b+engine")
    if capacity not in ("b+engine", "table"):
        raise ConfigError(f"driver_capacity={capacity!r} is not one of 'b+engine', 'table'")
    tol = float(spec.options.get("soc_tolerance", 1e-7))
    n = cyc.n_steps
    lon = _Longitudinal(pt)
    ctx = (pt, ctrl, cp, driver, lon, capacity, t_s, v_ref, grade, h_target)
    soc = spec.soc_initial
    ctrl.reset(soc)
    speed, request = float(v_ref[0]), 0.0
    chunks: list[dict[str, np.ndarray]] = []
    i, window = 0, 200
    stepwise = bool(spec.options.get("forward_stepwise", False))
    while i < n:
        if stepwise:  # reference path: every step resolved on its own
            part, soc, speed, request = _forward_scalar_step(ctx, i, speed, request, soc)
            chunks.append(part)
            ctrl.observe_soc(soc)
            i += 1
            continue
        # Drive a segment assuming the SOC mode holds, then resolve its steps in one batch.
        j = min(n, i + window)
        saved = (speed, request, driver.integral_m)
        rec = _drive_segment(ctx, i, j, speed, request)
        d = pt.demand(rec["v0"], rec["v1"], rec["dt"], grade[i:j])
        # A stop the driver holds starts and ends at rest: the step holds it with the
        # brakes (held_at_rest), and the final drive carries no torque there.
        d_pt = held_at_rest(d)[0]
        r, soc_out, converged = _segment(
            pt, d, soc, rec["on"], rec["w_e"], rec["t_e"], rec["dt"], tol
        )
        cut = j - i if converged else 1
        changed = np.nonzero(ctrl.next_mode(ctrl.mode, soc_out) != ctrl.mode)[0]
        if changed.size:
            cut = min(cut, int(changed[0]) + 1)
        # Steps the batch cannot settle (a shortfall) are redone one at a time with the
        # driver capped at what the powertrain reached.
        first_odd = np.nonzero((r.flags & SHORTFALL) != 0)[0]
        if first_odd.size and first_odd[0] < cut:
            cut = int(first_odd[0])
        if cut > 0:
            part = _take(r, cut)
            part["soc"] = soc_out[:cut]
            for key in ("state", "request_nm", "throttle", "brake", "speed_error_max_mps"):
                part[key] = rec[key][:cut]
            part["soc_mode"] = np.full(cut, ctrl.mode)
            part["output_torque_nm"] = np.array(d_pt.final_drive_torque_nm[:cut])
            chunks.append(part)
            soc = float(soc_out[cut - 1])
            speed = float(r.speed_mps[cut - 1])
            request = float(rec["request_nm"][cut - 1])
            driver.integral_m = float(rec["integral_after"][cut - 1])
            ctrl.observe_soc(soc)
            i += cut
        else:
            driver.integral_m = saved[2]
            part, soc, speed, request = _forward_scalar_step(ctx, i, speed, request, soc)
            chunks.append(part)
            ctrl.observe_soc(soc)
            i += 1
        window = int(min(400, max(8, 2 * max(cut, 1))))
    sig = {k: np.concatenate([np.atleast_1d(c[k]) for c in chunks]) for k in chunks[0]}
    sig["state"] = sig["state"].astype(int)
    sig["soc_mode"] = sig["soc_mode"].astype(int)
    sig["time_s"] = np.array(t_s[1:])
    # The steps were asked for the speed the driver reached; the reference is the trace.
    sig["speed_ref_mps"] = np.array(v_ref[1:])
    sig["speed_error_mps"] = sig["speed_ref_mps"] - sig["speed_mps"]
    sig["speed_error_max_mps"] = np.maximum(
        sig["speed_error_max_mps"], np.abs(sig["speed_error_mps"])
    )
    return make_trajectory(spec, sig, "quasi-static")


def _decide_and_drive(ctx, i, speed, request, a_cap=np.inf, forced=None):
    """Controller decision and driver integration of step ``i`` (no powertrain step)."""
    _, ctrl, cp, driver, lon, capacity, t_s, v_ref, grade, h_target = ctx
    dt = float(t_s[i + 1] - t_s[i])
    m = max(1, round(dt / h_target))
    vr0, vr1 = float(v_ref[i]), float(v_ref[i + 1])
    integral_before = driver.integral_m
    # The controller decides on the request the driver held over the last step; if the
    # driver's request during this step calls for boost (Table 3.4), it re-decides.
    if forced is None:
        state, on, w_e, t_e = ctrl.decide(speed, request)
    else:
        state, on, w_e, t_e = forced
    for _attempt in range(2):
        cap_nm = cp.torque_capacity_nm + (t_e if capacity == "b+engine" else 0.0)
        driver.integral_m = integral_before
        out = _integrate_driver(lon, driver, cap_nm, speed, vr0, vr1, float(grade[i]), m,
                                dt / m, a_cap)  # fmt: skip
        req_max = out[3]
        if forced is not None or state == BOOST or ctrl.mode != MODE_NORMAL:
            break
        if int(ctrl.normal_state(speed, req_max)) != BOOST:
            break
        on_b, w_b, t_b = ctrl.engine_command(BOOST)
        state, on, w_e, t_e = BOOST, bool(on_b), float(w_b), float(t_b)
    if state == REST and forced is None:
        # Decided at rest on a held stop's zero request, the step is a launch where the
        # driver asks for torque in it: label it by that request (EV or regenerative
        # braking keep the engine off, as rest does, so nothing else changes).
        state = int(ctrl.normal_state(speed, out[2]))
    return (state, on, w_e, t_e), dt, integral_before, out


def _drive_segment(ctx, i, j, speed, request):
    """Drive steps ``i..j-1`` with the current SOC mode, recording every command."""
    driver = ctx[3]
    keys = ("v0", "v1", "dt", "w_e", "t_e", "request_nm", "throttle", "brake",
            "speed_error_max_mps", "integral_after", "state")  # fmt: skip
    rec = {k: np.zeros(j - i) for k in keys}
    rec["on"] = np.zeros(j - i, dtype=bool)
    for k in range(i, j):
        (state, on, w_e, t_e), dt, _, out = _decide_and_drive(ctx, k, speed, request)
        v_end, err_max, req_mean, _req_max, thr, brk = out
        q = k - i
        rec["v0"][q], rec["v1"][q], rec["dt"][q] = speed, v_end, dt
        rec["on"][q], rec["w_e"][q], rec["t_e"][q] = on, w_e, t_e
        rec["state"][q], rec["request_nm"][q] = state, req_mean
        rec["throttle"][q], rec["brake"][q], rec["speed_error_max_mps"][q] = thr, brk, err_max
        rec["integral_after"][q] = driver.integral_m
        speed, request = v_end, req_mean
    return rec


def _forward_scalar_step(ctx, i, speed, request, soc):
    """One forward step resolved on its own; a shortfall is re-driven with the cap."""
    pt, ctrl, driver = ctx[0], ctx[1], ctx[3]
    (state, on, w_e, t_e), dt, integral_before, out = _decide_and_drive(ctx, i, speed, request)
    g = float(ctx[8][i])
    d = pt.demand(speed, out[0], dt, g)
    r = pt.step(d, soc, on, w_e, t_e, dt)  # a held stop: the brakes hold it (held_at_rest)
    if int(r.flags) & SHORTFALL:
        # Re-drive the step with the acceleration capped at what the powertrain reached.
        driver.integral_m = integral_before
        _, dt, _, out = _decide_and_drive(
            ctx, i, speed, request, float(r.accel_mps2), (state, on, w_e, t_e)
        )
        d = pt.demand(speed, min(out[0], float(r.speed_mps)), dt, g)
        r = pt.step(d, soc, on, w_e, t_e, dt)
    _, err_max, req_mean, _req_max, thr, brk = out
    part = {f: np.atleast_1d(np.asarray(getattr(r, f))).copy() for f in STEP_FIELDS}
    part.update(
        state=np.array([state]), request_nm=np.array([req_mean]), throttle=np.array([thr]),
        brake=np.array([brk]), speed_error_max_mps=np.array([err_max]),
        soc_mode=np.array([ctrl.mode]),
        output_torque_nm=np.atleast_1d(np.asarray(held_at_rest(d)[0].final_drive_torque_nm)),
    )  # fmt: skip
    return part, float(r.soc), float(r.speed_mps), req_mean


def _integrate_driver(lon, driver, capacity_nm, v0, vr0, vr1, grade, m, h, a_cap, passes=1):
    """Integrate the PI driver and the vehicle over one controller step of ``m`` substeps.

    The reference is interpolated linearly between the samples; the request is
    ``T_dr = (f_t - f_b) capacity_nm`` (Eq. 3.28-3.29); the acceleration is capped at
    ``a_cap`` (what the powertrain reached in this step when it fell short). Explicit Euler
    on the speed with the integral updated from the current error. The road load along the
    step is evaluated in one call on a guessed speed path (the start speed plus the
    reference's increments; with ``passes`` > 1 then on the previous pass's path), so the
    substep loop is plain arithmetic. The load error is that of the aerodynamic drag over a
    few tenths of a m/s, below 1 N; the energies come from the powertrain step anyway.
    Where the reference is at rest and the vehicle has (nearly) stopped
    (:func:`hevgym.controllers.driver.holds_at_rest`) the driver holds it with the brakes:
    no request, the integral frozen, the speed brought to zero at ``STOP_DECEL_MPS2`` and
    kept there whatever the grade.

    Returns
    -------
    v_end, err_max, req_mean, req_max, throttle_mean, brake_mean
    """
    kp, ki = driver.kp_s_per_m, driver.ki_per_m
    refs = [vr0 + (vr1 - vr0) * (k + 1) / m for k in range(m)]
    # Speed at each substep's start, first guessed as the start speed plus the reference's
    # increments (the tracking error is a few tenths of a m/s at most).
    path = np.maximum(v0 + (vr1 - vr0) * np.arange(m) / m, 0.0)
    integral0 = driver.integral_m
    for _ in range(passes):
        loads = lon.road_n(path, grade)
        integral = integral0
        speed = v0
        err_max = req_sum = req_max = thr_sum = brk_sum = 0.0
        starts = []
        for k in range(m):
            starts.append(speed)
            ref = refs[k]
            if holds_at_rest(ref, speed):
                # The driver stops and holds the vehicle with the brakes: no request, the
                # integral frozen; the brakes take the last <= 0.1 m/s and react the road
                # load (a grade) at a standstill.
                speed = max(speed - STOP_DECEL_MPS2 * h, 0.0)
                err = speed  # the reference is at rest
                if err > err_max:
                    err_max = err
                continue
            e = ref - speed
            u = kp * e + ki * integral
            if not ((u >= 1.0 and e > 0.0) or (u <= -1.0 and e < 0.0)):
                integral += e * h  # conditional integration (anti-windup)
            u = kp * e + ki * integral
            u = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
            req = u * capacity_nm  # Eq. 3.29 with f_t - f_b = u_s
            if req >= 0.0:
                a = (lon.s_pos * req - loads[k]) / lon.den_pos
            else:
                a = (lon.s_neg * req - loads[k]) / lon.den_neg
            if a > a_cap:
                a = a_cap
            speed = speed + a * h
            if speed < 0.0:
                speed = 0.0
            err = abs(ref - speed)
            if err > err_max:
                err_max = err
            req_sum += req
            req_max = max(req_max, req)
            thr_sum += u if u > 0.0 else 0.0
            brk_sum += -u if u < 0.0 else 0.0
        path = np.array(starts)
    driver.integral_m = integral
    return speed, err_max, req_sum / m, req_max, thr_sum / m, brk_sum / m


def _run_quasi_static(spec: SimSpec) -> Trajectory:
    if spec.failures:
        from hevgym.powertrain import failures as failures_mod

        return failures_mod.run(spec)
    if spec.mode == "backward":
        return run_backward(spec)
    return run_forward(spec)


register_fidelity("quasi-static", _run_quasi_static)

__all__ = [
    "SimSpec",
    "Trajectory",
    "available_fidelities",
    "make_trajectory",
    "parse_failures",
    "register_fidelity",
    "run_backward",
    "run_forward",
    "simulate",
]

_ = MODE_NAMES  # re-exported for callers labelling the mode signal


# --- conventional charge-balanced MPG --------------------------------------------------------


def repeat_ends(traj: Trajectory) -> np.ndarray:
    """Indices (into the step arrays) of the last step of each repetition of the cycle.

    :meth:`DriveCycle.concat` joins the copies with one step of the base cycle's last
    interval, counted here with the repetition it follows: copy ``r`` ends at
    ``t0 + (r + 1) (D + dt_join)``, the last one at the cycle's end. The boundaries are found
    by time, so a run resampled to another ``dt_s`` splits at the same instants (to the
    nearest step end where ``dt_s`` does not divide the period).
    """
    k = traj.repeat
    n = len(traj)
    if k == 1:
        return np.array([n - 1])
    t_base = traj.base_cycle.time_s
    join = float(t_base[-1] - t_base[-2]) if t_base.size > 1 else 1.0
    period = float(t_base[-1] - t_base[0]) + join
    t_end = np.asarray(traj.signals["time_s"], dtype=float)  # each step's end time
    targets = float(traj.cycle.time_s[0]) + period * np.arange(1, k)
    after = np.clip(np.searchsorted(t_end, targets), 1, n - 1)
    nearer = np.abs(t_end[after - 1] - targets) <= np.abs(t_end[after] - targets)
    ends = np.append(np.where(nearer, after - 1, after), n - 1)
    if np.any(np.diff(ends) <= 0):
        raise ConfigError(f"cannot split a run of {n} steps into {k} repeats")
    return ends


def conventional_mpg(
    vehicle: str | VehicleParams | Mapping[str, Any],
    cycle: str | DriveCycle,
    repeats: int = 6,
    tolerance: float = 1e-3,
    **kwargs: Any,
) -> dict[str, Any]:
    """The conventional charge-balanced MPG of Section 3.4.5 over consecutive cycles.

    Drives ``repeats`` copies of the cycle back to back (one :func:`simulate` run, same
    keyword arguments) and applies :func:`hevgym.metrics.charge_balanced_mpg` to the
    cumulative distance, fuel and SOC at the end of each copy: the last copy ending within
    ``tolerance`` of the initial SOC, else interpolation between the two copies whose end
    SOCs bracket it, else the regression over the copies.

    Returns
    -------
    dict
        ``mpg_conventional`` plus the balance point's ``distance_m``, ``fuel_g``,
        ``soc_error``, ``method`` and the per-repeat ``soc_end`` list, ``repeats``,
        ``wall_s``.
    """
    traj = simulate(vehicle, cycle, repeat=int(repeats), **kwargs)
    if not traj.propelled:
        return {"mpg_conventional": None, "repeats": int(repeats), "propelled": False}
    ends = repeat_ends(traj)
    s = traj.signals
    out = metrics.charge_balanced_mpg(
        s["distance_m"][ends], s["fuel_cumulative_g"][ends], s["soc"][ends],
        traj.soc_initial, tolerance,
    )  # fmt: skip
    return {
        "mpg_conventional": out["mpg"],
        "distance_m": out["distance_m"],
        "fuel_g": out["fuel_g"],
        "soc_error": out["soc_error"],
        "method": int(out["method"]),
        "soc_end": s["soc"][ends].tolist(),
        "repeats": int(repeats),
        "wall_s": traj.wall_s,
    }
