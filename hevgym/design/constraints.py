"""Physical constraints of Table 4.7 with Table 4.8's constants, and how they are read.

Each constraint is ``g(x) <= 0``. As printed, Table 4.7 rejects both of Table 4.9's optimal
designs, so two constraints are read differently (``reading="consistent"``, the default);
``reading="printed"`` evaluates them exactly as printed:

* ``a_base_speed`` (c_2): printed ``-(30/pi) x1/x2 + c2 <= 0``, a *minimum* base speed of
  machine A of 2,000 rpm. Table 4.9's designs have 1,562 and 1,712 rpm (rounded 1,592 and
  1,685). The reading that admits them is a *maximum*: ``(30/pi) x1/x2 - c2 <= 0``, i.e. A
  must reach its rated torque by the engine's operating speed (~2,000 rpm, "derived from the
  powertrain kinematics"): at a standstill A turns at the engine's speed and must react the
  engine torque there, which a machine whose constant-torque region ends below that speed
  always can.
* ``acceleration`` (c_3): printed ``-(x4 + T_En) x5 / (r_w m_v) + c3 <= 0``. Table 4.9's
  design 1 gives (230 + 100) 2.003 / (0.287 m_v) ~ 1.35 m/s^2 < 2 for any realistic mass.
  Read with machine A's rated torque in place of T_En, ``(x2 + x4) x5 / (r_w m_v)``: in the
  EECVT the downstream shaft receives B's torque plus A's reaction torque, which A can hold
  up to its rating (against the engine, or against the locked crankshaft of Table 3.5).
  Both designs then pass (rounded: 2.33 and 2.41 m/s^2 with our masses; original: 2.35 and
  2.43).

Table 4.9's second design (rounded) still exceeds c_1 for machine B by 1 V (0.45 x 360 =
162 V > 161 V): reported as a violation of 0.6 %. Hand-computed values are in the tests.
"""

from __future__ import annotations

import numpy as np

from hevgym.design.space import NAMES, as_designs
from hevgym.errors import ConfigError

C1_V_PER_NM = 0.45  # Table 4.8
C2_RPM = 2000.0
C3_MPS2 = 2.0
C4_NM = 4000.0
T_EN_NM = 100.0

CONSTRAINTS = ("a_voltage", "b_voltage", "a_base_speed", "acceleration", "shaft_torque")
READINGS = ("consistent", "printed")


def constraint_values(
    x: np.typing.ArrayLike,
    vehicle_mass_kg: np.typing.ArrayLike,
    wheel_radius_m: float = 0.287,
    reading: str = "consistent",
) -> dict[str, np.ndarray]:
    """g_k(x) for every constraint of Table 4.7 (feasible where <= 0), batch over designs.

    Parameters
    ----------
    x
        Designs, shape (7,) or (N, 7), Table 4.1 units.
    vehicle_mass_kg
        m_v of each design (frame plus components, Eq. 4.10) [kg].
    wheel_radius_m
        r_w [m] (Table 4.5).
    reading
        ``"consistent"`` (default) or ``"printed"``; see the module docstring.
    """
    if reading not in READINGS:
        raise ConfigError(f"reading={reading!r}; valid: {', '.join(READINGS)}")
    d = as_designs(x)
    x1, x2, x3, x4, x5, x6, x7 = d.T
    m_v = np.asarray(vehicle_mass_kg, dtype=float)
    base_rpm = 30.0 / np.pi * (x1 * 1e3) / x2
    if reading == "printed":
        g_speed = -base_rpm + C2_RPM
        accel = (x4 + T_EN_NM) * x5 / (wheel_radius_m * m_v)
    else:
        g_speed = base_rpm - C2_RPM
        accel = (x2 + x4) * x5 / (wheel_radius_m * m_v)
    _ = (x3, x7)  # sizes without a physical constraint of their own
    return {
        "a_voltage": C1_V_PER_NM * x2 - x6,
        "b_voltage": C1_V_PER_NM * x4 - x6,
        "a_base_speed": g_speed,
        "acceleration": -accel + C3_MPS2,
        "shaft_torque": (x4 + T_EN_NM) * x5 - C4_NM,
    }


def violations(
    x: np.typing.ArrayLike,
    vehicle_mass_kg: np.typing.ArrayLike,
    wheel_radius_m: float = 0.287,
    reading: str = "consistent",
) -> list[list[str]]:
    """Names of the constraints each design violates (one list per design)."""
    g = constraint_values(x, vehicle_mass_kg, wheel_radius_m, reading)
    n = as_designs(x).shape[0]
    return [[name for name in CONSTRAINTS if g[name][i] > 1e-9] for i in range(n)]


def meets_table_4_7(violation_lists) -> np.ndarray:
    """Whether each design's violations (as stored by a sweep) name none of Table 4.7's
    constraints: the "valid designs" the dissertation's study sampled. A design that only
    misses a trace (``trace_following``, checked on the cycles) is valid in this sense."""
    table = set(CONSTRAINTS)
    return np.array([not table.intersection(v) for v in violation_lists], dtype=bool)


__all__ = ["CONSTRAINTS", "NAMES", "constraint_values", "meets_table_4_7", "violations"]
