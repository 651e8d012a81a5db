"""Observation and action tables of the platoon env (:mod:`hevgym.envs.platoon_v0`).

The single source of truth for what each entry of an agent's observation means, how it is
normalised and its bounds; the env builds its spaces from it, renders it into its
docstring, and the reference policies (:class:`baselines.acc.ACC`,
:class:`hevgym.envs.platoon_policies.LQRAdapter`) decode observations with it. A test
checks that the table, the spaces and the docstring agree.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from hevgym.envs._common import ObsRow

SPEED_SCALE_MPS = 30.0
ACCEL_SCALE_MPS2 = 3.0
HEADWAY_SCALE_M = 50.0
HEADWAY_ERROR_SCALE_M = 10.0
REL_SPEED_SCALE_MPS = 10.0
GRADE_SCALE = 0.1

#: Rows of one agent's observation, in order. Values are clipped to the bounds.
OBS_ROWS: tuple[ObsRow, ...] = (
    ObsRow("speed", f"v_i / {SPEED_SCALE_MPS:g} m/s", 0.0, 2.0),
    ObsRow("accel", f"a_i (last step's mean) / {ACCEL_SCALE_MPS2:g} m/s^2", -4.0, 4.0),
    ObsRow(
        "headway",
        f"d_i (Eq. 5.14; leader: to its reference point) / {HEADWAY_SCALE_M:g} m",
        -4.0,
        4.0,
    ),
    ObsRow(
        "headway_error",
        f"(d_i - d0 - h v_i) / {HEADWAY_ERROR_SCALE_M:g} m (Eq. 5.23; leader: d_1)",
        -5.0,
        5.0,
    ),
    ObsRow(
        "relative_speed",
        f"(v_i-1 - v_i) / {REL_SPEED_SCALE_MPS:g} m/s (leader: v_des - v_1)",
        -3.0,
        3.0,
    ),
    ObsRow(
        "predecessor_accel",
        f"a_i-1 sent comm_delay_s ago / {ACCEL_SCALE_MPS2:g} m/s^2 (leader: a_des now)",
        -4.0,
        4.0,
    ),
    ObsRow("soc", "SOC_i (fraction)", 0.0, 1.0),
    ObsRow("grade", f"grade at q_i / {GRADE_SCALE:g} (rise/run)", -5.0, 5.0),
    ObsRow("grade_ahead", f"grade at q_i + lookahead_m / {GRADE_SCALE:g}", -5.0, 5.0),
    ObsRow("reference_speed", f"v_des (schedule, Eq. 5.37) / {SPEED_SCALE_MPS:g} m/s", 0.0, 2.0),
    ObsRow("reference_accel", f"a_des / {ACCEL_SCALE_MPS2:g} m/s^2", -4.0, 4.0),
    ObsRow("position", "i / (n - 1) (0 leader, 1 last; 0 if n = 1)", 0.0, 1.0),
)
OBS_INDEX = {r.name: i for i, r in enumerate(OBS_ROWS)}
OBS_LOW = np.array([r.low for r in OBS_ROWS])
OBS_HIGH = np.array([r.high for r in OBS_ROWS])
#: Normalisation of every row: observation = SI value / scale (then clipped to the bounds).
OBS_SCALE_BY_NAME = {
    "speed": SPEED_SCALE_MPS,
    "accel": ACCEL_SCALE_MPS2,
    "headway": HEADWAY_SCALE_M,
    "headway_error": HEADWAY_ERROR_SCALE_M,
    "relative_speed": REL_SPEED_SCALE_MPS,
    "predecessor_accel": ACCEL_SCALE_MPS2,
    "soc": 1.0,
    "grade": GRADE_SCALE,
    "grade_ahead": GRADE_SCALE,
    "reference_speed": SPEED_SCALE_MPS,
    "reference_accel": ACCEL_SCALE_MPS2,
    "position": 1.0,
}
OBS_SCALE = np.array([OBS_SCALE_BY_NAME[r.name] for r in OBS_ROWS])

#: Per-vehicle rows of the global state (``state()``), then the three global rows.
STATE_VEHICLE_ROWS: tuple[ObsRow, ...] = (
    OBS_ROWS[0], OBS_ROWS[1], OBS_ROWS[2], OBS_ROWS[3], OBS_ROWS[6], OBS_ROWS[7],
)  # fmt: skip
STATE_GLOBAL_ROWS: tuple[ObsRow, ...] = (
    OBS_ROWS[9],
    OBS_ROWS[10],
    ObsRow("time_fraction", "k / n_steps (fraction of the episode done)", 0.0, 1.0),
)


def observation_space() -> spaces.Box:
    """One agent's Box (float32), from :data:`OBS_ROWS`."""
    return spaces.Box(OBS_LOW.astype(np.float32), OBS_HIGH.astype(np.float32), dtype=np.float32)


def state_space(n: int) -> spaces.Box:
    """The global state's Box: the vehicle rows for vehicle 0 .. n-1, then the global rows."""
    low = [r.low for r in STATE_VEHICLE_ROWS] * n + [r.low for r in STATE_GLOBAL_ROWS]
    high = [r.high for r in STATE_VEHICLE_ROWS] * n + [r.high for r in STATE_GLOBAL_ROWS]
    return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)


def action_space() -> spaces.Box:
    """Box(-1, 1, (1,), float32): the normalised wheel-force command."""
    return spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)


def table_markdown(rows: tuple[ObsRow, ...] = OBS_ROWS) -> str:
    """Num | Name | Unit (normalisation) | Min | Max, as Markdown."""
    lines = [
        "| Num | Name | Unit (normalisation) | Min | Max |",
        "|-----|------|----------------------|-----|-----|",
    ]
    for i, r in enumerate(rows):
        lines.append(f"| {i} | {r.name} | {r.unit} | {r.low:g} | {r.high:g} |")
    return "\n".join(lines)


def action_to_force(u, traction_max_n, brake_max_n) -> np.ndarray:
    """Wheel-force command of normalised actions (piecewise linear, 0 -> 0 N) [N].

    ``F = u F_trac,max`` for ``u >= 0`` and ``F = u F_brake,max`` for ``u < 0``.
    """
    u = np.asarray(u, dtype=float)
    return np.where(u >= 0.0, u * traction_max_n, u * brake_max_n)


def force_to_action(force_n, traction_max_n, brake_max_n) -> np.ndarray:
    """Inverse of :func:`action_to_force`, clipped to [-1, 1]."""
    f = np.asarray(force_n, dtype=float)
    u = np.where(f >= 0.0, f / traction_max_n, f / brake_max_n)
    return np.clip(u, -1.0, 1.0)


def decode(obs: np.ndarray, name: str) -> np.ndarray:
    """SI value of column ``name`` of observations (..., n_obs) (inverse normalisation)."""
    scale = OBS_SCALE_BY_NAME[name]
    return np.asarray(obs, dtype=float)[..., OBS_INDEX[name]] * scale
