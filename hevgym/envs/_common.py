"""What the single EECVT env and its native vector env share: configuration, cycles,
observation, action decoding, reward terms, info fields and the episode summary.

Every function here is batch-first (leading axis = sub-environment; a scalar is a batch of
one), so :class:`~hevgym.envs.eecvt_env.EECVTEnv` and
:class:`~hevgym.envs.eecvt_vector_env.EECVTVectorEnv` call the same code and agree step for
step. The physics itself is :class:`hevgym.powertrain.eecvt.EECVT`; nothing here repeats it.
"""

from __future__ import annotations

import inspect
import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from hevgym import cycles as cycles_mod
from hevgym.cycles import DriveCycle
from hevgym.errors import ActionError, ConfigError, CycleFileError, check_range
from hevgym.params import VehicleParams, load_vehicle
from hevgym.physics import engine as engine_model
from hevgym.powertrain.eecvt import EECVT, FLAG_NAMES, StepResult

RANDOM = "random"
FIDELITIES = ("quasi-static", "dynamic")
REWARDS = ("equivalent_fuel", "fuel_soc_quadratic")
ACTION_TYPES = ("power", "engine_speed_torque")

# --- observation table (the single source of truth) ----------------------------------------

#: Normalisation constants of the observation (physical value / scale).
SPEED_SCALE_MPS = 30.0
ACCEL_SCALE_MPS2 = 3.0
GRADE_SCALE = 0.1


class ObsRow(NamedTuple):
    """One row of the observation table: the normalised value's bounds."""

    name: str
    unit: str  # how the entry is normalised from its SI value
    low: float
    high: float


#: Rows before the preview (index, name, normalisation, bounds). Values are clipped to the
#: bounds; the bounds are wide enough that shipped and synthetic cycles never reach them
#: except the demand after a large shortfall (acceleration) or at full power.
BASE_ROWS: tuple[ObsRow, ...] = (
    ObsRow("speed", f"v / {SPEED_SCALE_MPS:g} m/s", 0.0, 2.0),
    ObsRow("accel_demand", f"(v_ref[k+1] - v) / dt / {ACCEL_SCALE_MPS2:g} m/s^2", -4.0, 4.0),
    ObsRow("power_demand", "F_w v_mean / P_E,rated (wheel power the next step asks)", -4.0, 4.0),
    ObsRow("soc", "SOC (fraction)", 0.0, 1.0),
    ObsRow("soc_error", "SOC - soc_target", -1.0, 1.0),
    ObsRow("engine_on", "1 if the engine ran in the last step, else 0", 0.0, 1.0),
    ObsRow("engine_power", "P_E of the last step / P_max of the optimal-BSFC line", 0.0, 1.5),
    ObsRow("cycle_fraction", "k / n_steps (fraction of the cycle done)", 0.0, 1.0),
    ObsRow("grade", f"grade of the next step / {GRADE_SCALE:g} (rise/run)", -5.0, 5.0),
)
PREVIEW_ROW = ObsRow("preview_speed", f"v_ref(t + j dt_p) / {SPEED_SCALE_MPS:g} m/s", 0.0, 2.0)


def observation_rows(n_preview: int) -> tuple[ObsRow, ...]:
    """The full table: base rows, then ``preview_speed_1 .. preview_speed_n``."""
    preview = tuple(
        ObsRow(f"{PREVIEW_ROW.name}_{j}", PREVIEW_ROW.unit.replace("j", str(j)), 0.0, 2.0)
        for j in range(1, n_preview + 1)
    )
    return BASE_ROWS + preview


def observation_space(n_preview: int) -> spaces.Box:
    """Box built from :func:`observation_rows` (float32, finite bounds)."""
    rows = observation_rows(n_preview)
    low = np.array([r.low for r in rows], dtype=np.float32)
    high = np.array([r.high for r in rows], dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def observation_table_markdown(n_preview: int) -> str:
    """The table as Markdown rows (Num | Name | Unit | Min | Max), for the docstring."""
    lines = [
        "| Num | Name | Unit (normalisation) | Min | Max |",
        "|-----|------|----------------------|-----|-----|",
    ]
    for i, r in enumerate(observation_rows(n_preview)):
        lines.append(f"| {i} | {r.name} | {r.unit} | {r.low:g} | {r.high:g} |")
    return "\n".join(lines)


# --- configuration -------------------------------------------------------------------------


@dataclass(frozen=True)
class EnvConfig:
    """Validated keyword arguments shared by the single and the vector env."""

    vehicle: VehicleParams
    cycle_choices: tuple[DriveCycle, ...] | None  # None: synthesize per reset
    dt_s: float
    soc_init: tuple[float, float]  # (low, high); low == high for a fixed start
    soc_target: float
    fidelity: str
    reward: str
    speed_penalty_g_per_mps2: float
    soc_penalty_g_per_s: float
    preview_s: float
    preview_stride: int  # preview spacing in steps
    n_preview: int
    random_cycle_s: float
    action_type: str
    architecture: str = "eecvt"

    @property
    def preview_step_s(self) -> float:
        """Spacing of the preview samples [s]."""
        return self.preview_stride * self.dt_s


def _choice(name: str, value: Any, options: Sequence[str]) -> str:
    if value not in options:
        raise ConfigError(f"{name}={value!r} is not one of {', '.join(map(repr, options))}")
    return value


def _prepare_cycle(cycle: DriveCycle, dt_s: float) -> DriveCycle:
    """``cycle`` on a uniform ``dt_s`` grid (resampled unless it already is)."""
    if len(cycle) < 2:
        raise ConfigError(f"cycle {cycle.name!r} has {len(cycle)} sample; it needs at least 2")
    try:
        if abs(cycle.dt_s - dt_s) <= 1e-9 * dt_s:
            return cycle
    except CycleFileError:  # non-uniform sampling: resample below
        pass
    return cycle.resample(dt_s)


def _resolve_cycle(spec: Any, dt_s: float) -> tuple[DriveCycle, ...] | None:
    if isinstance(spec, str) and spec.strip().lower() == RANDOM:
        return None
    if isinstance(spec, (str, DriveCycle)):
        spec = [spec]
    if not isinstance(spec, (list, tuple)) or len(spec) == 0:
        raise ConfigError(
            f"cycle={spec!r} must be a cycle name ({', '.join(cycles_mod.available())}), "
            f"'{RANDOM}', a DriveCycle, or a non-empty list of names/DriveCycles"
        )
    out = []
    for item in spec:
        if isinstance(item, str):
            item = cycles_mod.load(item)
        if not isinstance(item, DriveCycle):
            raise ConfigError(f"cycle entry {item!r} is neither a cycle name nor a DriveCycle")
        out.append(_prepare_cycle(item, dt_s))
    return tuple(out)


def make_powertrain(cfg: EnvConfig):
    """The env's powertrain: the EECVT or a benchmark power split (same step interface)."""
    from hevgym.powertrain.architectures import make_powertrain as make

    return make(cfg.vehicle, cfg.architecture)


class EnvArgument(NamedTuple):
    """One keyword argument of the EECVT envs: its default and its docstring-table row."""

    name: str
    default: Any
    type_doc: str
    default_doc: str
    description: str


#: The keyword arguments both EECVT envs take, with their defaults: the one list behind
#: :func:`make_config`, the envs' signatures and the docstring's Arguments table.
ENV_ARGUMENTS: tuple[EnvArgument, ...] = (
    EnvArgument("vehicle", "sedan-ch3", "str or VehicleParams", '"sedan-ch3"',
                "preset name, params, mapping or YAML"),
    EnvArgument("cycle", "udds", "str, DriveCycle or list", "per id",
                'name, "random", a cycle, or a list'),
    EnvArgument("dt_s", 1.0, "float", "1.0", "step [s]; cycles are resampled to it"),
    EnvArgument("soc_init", None, "float or (low, high)", "vehicle's soc_initial",
                "initial SOC or its range"),
    EnvArgument("soc_target", None, "float", "soc_init",
                "SOC of soc_error and the quadratic reward (for a soc_init range: the "
                "vehicle's soc_initial)"),
    EnvArgument("fidelity", "quasi-static", "str", '"quasi-static"',
                '"dynamic": flexible shafts, FOC (dt_s: 10 ms steps)'),
    EnvArgument("reward", "equivalent_fuel", "str", '"equivalent_fuel"',
                'or "fuel_soc_quadratic"'),
    EnvArgument("speed_penalty_g_per_mps2", 1.0, "float", "1.0", "w_v [g s^-1 (m/s)^-2]"),
    EnvArgument("soc_penalty_g_per_s", 100.0, "float", "100.0",
                "w_s of the quadratic reward [g/s]"),
    EnvArgument("preview_s", 10.0, "float", "10.0",
                "reference-speed preview horizon [s] (0: none)"),
    EnvArgument("preview_step_s", None, "float", "the multiple of dt_s nearest 1 s, >= dt_s",
                "preview spacing, a multiple of dt_s"),
    EnvArgument("random_cycle_s", 1000.0, "float", "1000.0", "length of synthetic cycles [s]"),
    EnvArgument("action_type", "power", "str", '"power"', 'or "engine_speed_torque"'),
    EnvArgument("architecture", "eecvt", "str", '"eecvt"',
                'or a benchmark power split "bp1"-"bp4" (Sec. 4.4.3)'),
)  # fmt: skip
ENV_DEFAULTS: dict[str, Any] = {a.name: a.default for a in ENV_ARGUMENTS}


def env_signature(
    before: Sequence[tuple[str, Any]], after: Sequence[tuple[str, Any]] = ()
) -> inspect.Signature:
    """``__init__(self, *before, *, *ENV_ARGUMENTS, *after)`` as a signature.

    ``before`` and ``after`` are (name, default) pairs; ``before`` may be positional, the
    rest are keyword-only (as the envs' ``__init__`` take them).
    """
    P = inspect.Parameter
    params = [P("self", P.POSITIONAL_OR_KEYWORD)]
    params += [P(name, P.POSITIONAL_OR_KEYWORD, default=default) for name, default in before]
    shared = ((a.name, a.default) for a in ENV_ARGUMENTS)
    params += [P(name, P.KEYWORD_ONLY, default=default) for name, default in (*shared, *after)]
    return inspect.Signature(params)


def make_config(**kwargs: Any) -> EnvConfig:
    """Validate the env keyword arguments (:data:`ENV_ARGUMENTS`; the env docstring says
    what they mean). Unknown ones raise ``TypeError`` naming them."""
    unknown = sorted(set(kwargs) - set(ENV_DEFAULTS))
    if unknown:
        raise TypeError(
            f"unknown keyword argument {unknown[0]!r}; valid ones: {', '.join(ENV_DEFAULTS)}"
        )
    return _make_config(**{**ENV_DEFAULTS, **kwargs})


def _make_config(
    *,
    vehicle: Any,
    cycle: Any,
    dt_s: float,
    soc_init: float | tuple[float, float] | None,
    soc_target: float | None,
    fidelity: str,
    reward: str,
    speed_penalty_g_per_mps2: float,
    soc_penalty_g_per_s: float,
    preview_s: float,
    preview_step_s: float | None,
    random_cycle_s: float,
    action_type: str,
    architecture: str,
) -> EnvConfig:
    """Validate the env keyword arguments (see the env docstring for their meaning)."""
    veh = load_vehicle(vehicle)
    check_range("dt_s", dt_s, 1e-3, 60.0)
    dt_s = float(dt_s)
    _choice("fidelity", fidelity, FIDELITIES)
    if fidelity == "dynamic" and architecture != "eecvt":
        raise ConfigError(
            f"fidelity='dynamic' with architecture={architecture!r}: the dynamic model "
            "(hevgym.powertrain.dynamic) is the EECVT's; use architecture='eecvt'"
        )
    _choice("reward", reward, REWARDS)
    _choice("action_type", action_type, ACTION_TYPES)
    from hevgym.powertrain.architectures import available_architectures

    _choice("architecture", architecture, available_architectures())
    b = veh.battery
    if soc_init is None:
        soc_init = veh.soc_initial
    if isinstance(soc_init, (tuple, list)):
        if len(soc_init) != 2:
            raise ConfigError(f"soc_init={soc_init!r} must be a number or a (low, high) pair")
        lo, hi = (float(x) for x in soc_init)
        check_range("soc_init[0]", lo, b.soc_min, b.soc_max)
        check_range("soc_init[1]", hi, lo, b.soc_max)
    else:
        check_range("soc_init", soc_init, b.soc_min, b.soc_max)
        lo = hi = float(soc_init)
    if soc_target is None:
        soc_target = lo if lo == hi else veh.soc_initial
    check_range("soc_target", soc_target, b.soc_min, b.soc_max)
    check_range("speed_penalty_g_per_mps2", speed_penalty_g_per_mps2, 0.0, 1e6)
    check_range("soc_penalty_g_per_s", soc_penalty_g_per_s, 0.0, 1e9)
    check_range("preview_s", preview_s, 0.0, 600.0)
    if preview_step_s is None:
        stride = max(1, round(1.0 / dt_s))
    else:
        check_range("preview_step_s", preview_step_s, dt_s * (1 - 1e-9), 600.0)
        stride = round(preview_step_s / dt_s)
        if abs(stride * dt_s - preview_step_s) > 1e-9 * preview_step_s:
            raise ConfigError(
                f"preview_step_s={preview_step_s!r} must be a whole multiple of dt_s={dt_s!r}"
            )
    n_preview = math.floor(float(preview_s) / (stride * dt_s) + 1e-9)
    check_range("random_cycle_s", random_cycle_s, 10.0, 1e5)
    return EnvConfig(
        vehicle=veh,
        cycle_choices=_resolve_cycle(cycle, dt_s),
        dt_s=dt_s,
        soc_init=(lo, hi),
        soc_target=float(soc_target),
        fidelity=fidelity,
        reward=reward,
        speed_penalty_g_per_mps2=float(speed_penalty_g_per_mps2),
        soc_penalty_g_per_s=float(soc_penalty_g_per_s),
        preview_s=float(preview_s),
        preview_stride=int(stride),
        n_preview=int(n_preview),
        random_cycle_s=float(random_cycle_s),
        action_type=action_type,
        architecture=architecture,
    )


def draw_cycle(cfg: EnvConfig, rng: np.random.Generator) -> DriveCycle:
    """The cycle of the next episode: synthetic from ``rng``, or one of the choices."""
    if cfg.cycle_choices is None:
        return _prepare_cycle(cycles_mod.synthesize(cfg.random_cycle_s, rng), cfg.dt_s)
    if len(cfg.cycle_choices) == 1:
        return cfg.cycle_choices[0]
    return cfg.cycle_choices[int(rng.integers(len(cfg.cycle_choices)))]


def draw_soc(cfg: EnvConfig, rng: np.random.Generator) -> float:
    """Initial SOC of the next episode (drawn only when a range was given)."""
    lo, hi = cfg.soc_init
    return lo if lo == hi else float(rng.uniform(lo, hi))


# --- action --------------------------------------------------------------------------------


def action_space(cfg: EnvConfig) -> spaces.Box:
    """Box(-1, 1, (1,)) for ``"power"``, Box(-1, 1, (2,)) for ``"engine_speed_torque"``."""
    n = 1 if cfg.action_type == "power" else 2
    return spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)


#: For ``action_type="engine_speed_torque"``: the engine is off while u[1] is below this.
ENGINE_OFF_BELOW = -0.9


_FLOAT_ACTIONS = (np.dtype(np.float32), np.dtype(np.float64))


def check_action(action: Any, n: int, batch: int | None) -> tuple[Any, Any]:
    """Validate an action (batch) and clip it to [-1, 1].

    Returns the clipped values and whether anything was clipped: for a batch a float64
    array of shape ``(batch, n)`` and a boolean array per row; for one env (``batch``
    None) a list of ``n`` Python floats and a bool.

    Raises
    ------
    ActionError
        For a wrong shape or a NaN / infinite entry (names the entry).
    """
    a = action
    # One env's float32/float64 array is read as it is (its tolist() gives the float64
    # values); anything else is converted first.
    if not (batch is None and type(a) is np.ndarray and a.dtype in _FLOAT_ACTIONS):
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ActionError(f"action {action!r} is not numeric") from None
    if batch is None and a.shape == (n,):
        # One env: the checks and clip on Python floats (a tenth of the array calls' cost
        # on a handful of entries); anything not finite takes the path below.
        values = a.tolist()
        if all(map(math.isfinite, values)):
            clipped = [min(max(x, -1.0), 1.0) for x in values]
            return clipped, clipped != values
    a = np.asarray(a, dtype=np.float64)
    shape = (n,) if batch is None else (batch, n)
    if a.shape != shape:
        if a.size == int(np.prod(shape)):
            a = a.reshape(shape)
        else:
            raise ActionError(f"action has shape {a.shape}; expected {shape}")
    finite = np.isfinite(a)
    if not finite.all():
        bad = np.argwhere(~finite)[0]
        raise ActionError(
            f"action{list(map(int, bad))} = {a[tuple(bad)]!r} is not finite (NaN or inf); "
            "actions must be finite numbers in [-1, 1]"
        )
    # np.clip's values for finite entries, without its wrapper's cost (it dominated here).
    clipped = np.minimum(np.maximum(a, -1.0), 1.0)
    return clipped, (clipped != a).any(axis=-1)


def engine_command(powertrain: EECVT, cfg: EnvConfig, u: np.ndarray):
    """(on, speed, torque) for clipped actions ``u`` of shape ``(..., n)`` (or one env's list).

    ``"power"``: the shared mapping :meth:`EECVT.engine_command` of u[..., 0].
    ``"engine_speed_torque"``: speed ``omega_idle + (u0 + 1)/2 (omega_max - omega_idle)``,
    engine off while ``u1 < ENGINE_OFF_BELOW``, else torque
    ``(u1 - ENGINE_OFF_BELOW) / (1 - ENGINE_OFF_BELOW) * T_wot(omega)`` (Eq. 5.3).
    """
    if type(u) is list:  # one env's clipped action (see check_action)
        if cfg.action_type == "power":
            return powertrain.engine_command(u[0])
        u = np.array(u)
    elif cfg.action_type == "power":
        return powertrain.engine_command(u[..., 0])
    eng = powertrain.vehicle.engine
    span = eng.max_speed_rad_s - eng.idle_speed_rad_s
    w = eng.idle_speed_rad_s + 0.5 * (u[..., 0] + 1.0) * span
    on = u[..., 1] >= ENGINE_OFF_BELOW
    frac = (u[..., 1] - ENGINE_OFF_BELOW) / (1.0 - ENGINE_OFF_BELOW)
    t = np.where(on, frac * engine_model.wot_torque_nm(eng, w), 0.0)
    return on, np.where(on, w, 0.0), t


# --- observation ---------------------------------------------------------------------------


def power_scale_w(vehicle: VehicleParams) -> float:
    """P_E,rated, the wheel-power normaliser of the observation [W]."""
    return float(vehicle.engine.rated_power_w)


def observe(
    cfg: EnvConfig,
    engine_max_power_w: float,
    low: np.ndarray,
    high: np.ndarray,
    speed: np.ndarray,
    accel_demand: np.ndarray,
    power_demand: np.ndarray,
    soc: np.ndarray,
    engine_on: np.ndarray,
    engine_power: np.ndarray,
    fraction: np.ndarray,
    grade: np.ndarray,
    preview: np.ndarray,
) -> np.ndarray:
    """The normalised observation of :func:`observation_rows`, shape ``batch + (n_obs,)``.

    Scalars give shape ``(n_obs,)``; ``preview`` has shape ``batch + (n_preview,)`` [m/s].
    Entries are clipped to the table's bounds.
    """
    cols = _base_columns(
        cfg, engine_max_power_w, speed, accel_demand, power_demand, soc, engine_on,
        engine_power, fraction, grade,
    )  # fmt: skip
    if getattr(speed, "ndim", 0) == 0:  # one env: a flat row (cheaper than stacking 0-d arrays)
        n_base = len(cols)
        obs = np.empty(n_base + len(preview))
        obs[:n_base] = cols
        np.divide(preview, SPEED_SCALE_MPS, out=obs[n_base:])
        return np.minimum(np.maximum(obs, low, out=obs), high, out=obs).astype(np.float32)
    # A batch: entries along the first axis, so each column and the clip run on contiguous
    # rows (several times faster than stacking the columns along the last axis).
    batch = np.shape(speed)
    n_base = len(cols)
    obs = np.empty((n_base + np.shape(preview)[-1], *batch))
    for i, col in enumerate(cols):
        obs[i] = col
    np.divide(np.moveaxis(np.asarray(preview, dtype=float), -1, 0), SPEED_SCALE_MPS,
              out=obs[n_base:])  # fmt: skip
    bounds = (slice(None),) + (None,) * len(batch)
    np.minimum(np.maximum(obs, low[bounds], out=obs), high[bounds], out=obs)
    return np.moveaxis(obs, 0, -1).astype(np.float32, order="C")


def _base_columns(
    cfg, engine_max_power_w, speed, accel_demand, power_demand, soc, engine_on, engine_power,
    fraction, grade,
):  # fmt: skip
    """The entries of :data:`BASE_ROWS`, normalised (not clipped): numbers or arrays."""
    return (
        speed / SPEED_SCALE_MPS,
        accel_demand / ACCEL_SCALE_MPS2,
        power_demand / power_scale_w(cfg.vehicle),
        soc,
        soc - cfg.soc_target,
        engine_on * 1.0,
        engine_power / engine_max_power_w,
        fraction,
        grade / GRADE_SCALE,
    )


def preview_rows(preview: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Observation rows, float32, whose preview entries are :func:`observe`'s for each row
    of ``preview`` (shape ``(n, n_preview)`` [m/s]) and whose base entries are 0.

    A single env looks up its step's row and fills the base entries with
    :func:`observe_one`: the preview of a cycle is known at reset.
    """
    n_base = len(BASE_ROWS)
    rows = np.zeros((preview.shape[0], n_base + preview.shape[1]))
    np.divide(preview, SPEED_SCALE_MPS, out=rows[:, n_base:])
    np.minimum(np.maximum(rows, low, out=rows), high, out=rows)
    return rows.astype(np.float32)


def observe_one(
    cfg: EnvConfig,
    engine_max_power_w: float,
    low: Sequence[float],
    high: Sequence[float],
    row: np.ndarray,
    speed: float,
    accel_demand: float,
    power_demand: float,
    soc: float,
    engine_on: bool,
    engine_power: float,
    fraction: float,
    grade: float,
) -> np.ndarray:
    """:func:`observe` of one env (the same values bit for bit) from its precomputed row.

    ``row`` is this step's row of :func:`preview_rows`; ``low`` and ``high`` are the
    bounds of the base entries as Python floats. The base entries are clipped one by one
    with ``np.maximum``/``np.minimum``'s rules (NaN propagates, of equal values the bound)
    and cast to float32 by the assignment, as ``astype`` casts them.
    """
    cols = _base_columns(
        cfg, engine_max_power_w, speed, accel_demand, power_demand, soc, engine_on,
        engine_power, fraction, grade,
    )  # fmt: skip
    obs = row.copy()
    clipped = []
    for x, lo, hi in zip(cols, low, high, strict=True):
        x = x if (x > lo or x != x) else lo
        clipped.append(x if (x < hi or x != x) else hi)
    obs[: len(clipped)] = clipped
    return obs


def preview_offsets(cfg: EnvConfig) -> np.ndarray:
    """Step offsets of the preview samples: stride, 2 stride, ... (never past preview_s)."""
    return cfg.preview_stride * np.arange(1, cfg.n_preview + 1)


# --- reward --------------------------------------------------------------------------------


def reward_terms(
    cfg: EnvConfig,
    eta_d_g: float,
    fuel_g: np.ndarray,
    soc_start: np.ndarray,
    soc_end: np.ndarray,
    speed_error_mps: np.ndarray,
) -> dict[str, np.ndarray]:
    """Named reward terms of one step (each already signed; the reward is their sum).

    ``equivalent_fuel`` (default), all in grams of fuel:

    * ``reward_fuel = -fuel_g``
    * ``reward_soc = -eta_d (SOC_k - SOC_k+1)`` (Eq. 3.30: the fuel that restores the
      charge used, or the fuel a charge gained is worth), so the episode sum telescopes to
      ``-eta_d (SOC_0 - SOC_N)`` and the return is minus the SOC-corrected fuel of Eq. 3.30;
    * ``reward_speed = -w_v e_v^2 dt`` with ``e_v`` the speed the vehicle fell short of the
      trace at the end of the step and ``w_v = speed_penalty_g_per_mps2`` [g s^-1 (m/s)^-2].

    ``fuel_soc_quadratic``: ``reward_fuel`` and ``reward_speed`` as above and
    ``reward_soc = -w_s (SOC_k+1 - soc_target)^2 dt`` with ``w_s = soc_penalty_g_per_s``.
    """
    # Plain arithmetic: floats for one env, arrays for the vector env (same IEEE results).
    dt = cfg.dt_s
    fuel = -fuel_g
    speed = -cfg.speed_penalty_g_per_mps2 * speed_error_mps * speed_error_mps * dt
    if cfg.reward == "equivalent_fuel":
        soc = -eta_d_g * (soc_start - soc_end)
    else:
        dev = soc_end - cfg.soc_target
        soc = -cfg.soc_penalty_g_per_s * dev * dev * dt
    return {"reward_fuel": fuel, "reward_soc": soc, "reward_speed": speed}


# --- info ----------------------------------------------------------------------------------

#: info key -> StepResult field, reported every step.
INFO_FIELDS: tuple[tuple[str, str], ...] = (
    ("fuel_g", "fuel_g"),
    ("fuel_rate_g_s", "fuel_rate_g_s"),
    ("soc", "soc"),
    ("speed_mps", "speed_mps"),
    ("speed_ref_mps", "speed_ref_mps"),
    ("speed_error_mps", "speed_error_mps"),
    ("accel_mps2", "accel_mps2"),
    ("power_demand_w", "power_demand_w"),
    ("engine_on", "engine_on"),
    ("engine_speed_rad_s", "engine_speed_rad_s"),
    ("engine_torque_nm", "engine_torque_nm"),
    ("engine_power_w", "engine_power_w"),
    ("a_speed_rad_s", "a_speed_rad_s"),
    ("a_torque_nm", "a_torque_nm"),
    ("a_mech_power_w", "a_mech_power_w"),
    ("a_elec_power_w", "a_elec_power_w"),
    ("b_speed_rad_s", "b_speed_rad_s"),
    ("b_torque_nm", "b_torque_nm"),
    ("b_mech_power_w", "b_mech_power_w"),
    ("b_elec_power_w", "b_elec_power_w"),
    ("brake_torque_nm", "brake_torque_nm"),
    ("brake_power_w", "brake_power_w"),
    ("battery_power_w", "battery_power_w"),
    ("battery_current_a", "battery_current_a"),
    ("battery_voltage_v", "battery_voltage_v"),
    ("limit_flags", "flags"),
)
_INDEX = {name: i for i, name in enumerate(StepResult._fields)}
INFO_INDEX: tuple[tuple[str, int], ...] = tuple((k, _INDEX[f]) for k, f in INFO_FIELDS)
#: The info keys of :data:`INFO_INDEX` and a getter of their StepResult fields, in order.
INFO_KEYS: tuple[str, ...] = tuple(k for k, _ in INFO_INDEX)
INFO_GETTER = operator.itemgetter(*(i for _, i in INFO_INDEX))
FLAG_ITEMS: tuple[tuple[int, str], ...] = tuple(FLAG_NAMES.items())
_FLAG_NAMES_CACHE: dict[int, tuple[str, ...]] = {}


def flag_names(flags: int) -> list[str]:
    """Decoded names of a limit-flag bitmask (a new list each call)."""
    names = _FLAG_NAMES_CACHE.get(flags)
    if names is None:
        names = tuple(name for bit, name in FLAG_ITEMS if flags & bit)
        if len(_FLAG_NAMES_CACHE) < 4096:  # bounded: flags have 12 bits
            _FLAG_NAMES_CACHE[flags] = names
    return list(names)


# --- episode summary -----------------------------------------------------------------------


def episode_summary(
    eta_d_g: float,
    fuel_g: np.ndarray,
    distance_m: np.ndarray,
    distance_ref_m: np.ndarray,
    soc_initial: np.ndarray,
    soc_final: np.ndarray,
    max_speed_error_mps: np.ndarray,
    steps: np.ndarray,
    dt_s: float,
    episode_return: np.ndarray,
    reward_sums: dict[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """``info["episode_summary"]`` at the end of an episode (metrics of Section 3.4.5).

    Batch-first like the rest: arrays in, arrays out (the single env converts to floats).
    ``mpg`` is inf for a run that burned no fuel and ``mpg_soc_corrected_eq330`` nan where
    the corrected fuel is not positive (see :mod:`hevgym.metrics`).
    """
    from hevgym import metrics

    fuel = np.asarray(fuel_g, dtype=float)
    s0 = np.asarray(soc_initial, dtype=float)
    s1 = np.asarray(soc_final, dtype=float)
    dist = np.asarray(distance_m, dtype=float)
    return {
        "steps": np.asarray(steps),
        "duration_s": np.asarray(steps) * dt_s,
        "distance_m": dist,
        "distance_ref_m": np.asarray(distance_ref_m, dtype=float),
        "fuel_g": fuel,
        "soc_initial": s0,
        "soc_final": s1,
        "eta_d_g": np.full(np.shape(fuel), float(eta_d_g)),
        "fuel_soc_corrected_g": fuel + eta_d_g * (s0 - s1),
        "mpg": np.asarray(metrics.mpg(dist, fuel)),
        "mpg_soc_corrected_eq330": np.asarray(
            metrics.mpg_soc_corrected_eq330(dist, fuel, s0, s1, eta_d_g)
        ),
        "max_speed_error_mps": np.asarray(max_speed_error_mps, dtype=float),
        "episode_return": np.asarray(episode_return, dtype=float),
        **{f"{k}_sum": np.asarray(v, dtype=float) for k, v in reward_sums.items()},
    }
