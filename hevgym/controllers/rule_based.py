"""The multi-state EECVT controller of Section 3.3.2 (Tables 3.3-3.4, Fig. 3.7).

Six states (numbered as in Fig. 3.10, where "state 5" is battery charging):

==  ====================  ===================================================================
1   rest                  parked: speed and torque request zero; engine off
2   EV mode               B alone (Table 3.4: low request, or medium request below v_t)
3   boost                 engine at its best point plus B (high request, or medium at >= v_t)
4   regenerative braking  negative request; engine off, B regenerates
5   battery charging      SOC fell below SOC_med: engine at its charging point until SOC_high
6   SOC protection        SOC fell below SOC_low: engine at a higher-power point until SOC_med
==  ====================  ===================================================================

The SOC logic (Fig. 3.7) is a hysteresis with three *modes*: ``NORMAL`` (states 1-4 chosen by
speed and request), ``CHARGING`` (state 5: speed and request do not matter) and
``PROTECTION`` (state 6). Transitions, on the SOC at the end of a step:

* NORMAL -> CHARGING when SOC < SOC_med (-> PROTECTION directly if SOC < SOC_low);
* CHARGING -> NORMAL when SOC >= SOC_high; CHARGING -> PROTECTION when SOC < SOC_low;
* PROTECTION -> CHARGING when SOC >= SOC_med.

Engine points (Section 3.2.4): on means the best-efficiency point of the optimal-BSFC line
(``controller.charge_power_w`` overrides it for charging when > 0); SOC protection runs the
point of the line delivering ``protection_power_factor`` times the best point's power, or
the line's full power if that is less (``protection_power_w`` overrides it when > 0). A
power given explicitly must lie on the line, between its idle-speed and full powers.

Everything here is vectorised over steps so that a simulation can evaluate a whole segment
of a cycle, in which the mode cannot change, as one batch.
"""

from __future__ import annotations

import numpy as np

from hevgym.errors import ConfigError, check_range
from hevgym.params import VehicleParams
from hevgym.physics import engine as engine_model

ArrayLike = np.typing.ArrayLike

REST, EV, BOOST, REGEN, CHARGING, PROTECTION = 1, 2, 3, 4, 5, 6
STATE_NAMES = {
    REST: "rest",
    EV: "ev",
    BOOST: "boost",
    REGEN: "regenerative_braking",
    CHARGING: "battery_charging",
    PROTECTION: "soc_protection",
}
MODE_NORMAL, MODE_CHARGING, MODE_PROTECTION = 0, 1, 2
MODE_NAMES = {MODE_NORMAL: "normal", MODE_CHARGING: "charging", MODE_PROTECTION: "protection"}

REST_SPEED_MPS = 1e-6  # "vehicle speed 0" of Table 3.3
REST_TORQUE_NM = 1e-6  # "torque required 0"


def _check_thresholds(vehicle: VehicleParams) -> None:
    """The hysteresis must be able to switch inside the battery's SOC window.

    The battery step keeps the SOC strictly inside ``[soc_min, soc_max]``, so with
    ``soc_high >= soc_max`` battery charging (Fig. 3.7) would never end (the engine would
    charge for the rest of the run) and with ``soc_med <= soc_min`` it would never start.
    """
    c, b = vehicle.controller, vehicle.battery
    if not c.soc_high < b.soc_max:
        raise ConfigError(
            f"controller.soc_high={c.soc_high!r} must lie below battery.soc_max={b.soc_max!r}"
            " (the valid range is [controller.soc_med, battery.soc_max)): battery charging "
            "ends only when the SOC reaches soc_high"
        )
    if not c.soc_med > b.soc_min:
        raise ConfigError(
            f"controller.soc_med={c.soc_med!r} must lie above battery.soc_min={b.soc_min!r}"
            " (the valid range is (battery.soc_min, controller.soc_high]): battery charging "
            "starts only when the SOC falls below soc_med"
        )


class MultiStateController:
    """Rule-based energy management of Chapter 3.

    Parameters
    ----------
    vehicle
        Supplies ``controller`` thresholds (Table 3.4, 3.6) and the engine's optimal line.

    Examples
    --------
    >>> from hevgym.params import preset
    >>> c = MultiStateController(preset("sedan-ch3"))
    >>> int(c.normal_state(10.0, 50.0)), int(c.normal_state(30.0, 150.0))
    (2, 3)
    >>> c.next_mode(MODE_NORMAL, 0.449)
    1
    """

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self.params = vehicle.controller
        _check_thresholds(vehicle)
        line = engine_model.optimal_line(vehicle.engine)
        self.line = line
        p = self.params
        self.best_point = (line.best_speed_rad_s, line.best_torque_nm)
        # An explicit power must be one the line delivers (the line would saturate it
        # silently); the factor's power saturates at the line's full power (documented).
        for name in ("charge_power_w", "protection_power_w"):
            value = getattr(p, name)
            if value > 0:
                check_range(f"controller.{name}", value, line.min_power_w, line.max_power_w)
        if p.charge_power_w > 0:
            w, t = line.point_for_power(p.charge_power_w)
            self.charge_point = (float(w), float(t))
        else:
            self.charge_point = self.best_point
        prot_p = p.protection_power_w or p.protection_power_factor * line.best_power_w
        w, t = line.point_for_power(prot_p)
        self.protection_point = (float(w), float(t))
        self.mode = MODE_NORMAL

    # --- SOC hysteresis (Fig. 3.7) ----------------------------------------------------------

    def initial_mode(self, soc: float) -> int:
        """Mode at the start of a run: charging below SOC_med, protection below SOC_low."""
        return self.next_mode(MODE_NORMAL, soc)

    def next_mode(self, mode: int, soc: ArrayLike) -> np.ndarray | int:
        """Mode for the next step given the SOC at the end of this one (vectorised in SOC)."""
        p = self.params
        s = np.asarray(soc, dtype=float)
        if mode == MODE_NORMAL:
            out = np.where(
                s < p.soc_low, MODE_PROTECTION, np.where(s < p.soc_med, MODE_CHARGING, mode)
            )
        elif mode == MODE_CHARGING:
            out = np.where(
                s < p.soc_low, MODE_PROTECTION, np.where(s >= p.soc_high, MODE_NORMAL, mode)
            )
        elif mode == MODE_PROTECTION:
            out = np.where(s >= p.soc_med, MODE_CHARGING, mode)
        else:
            raise ConfigError(f"mode={mode!r} is not one of {sorted(MODE_NAMES)}")
        return int(out) if out.ndim == 0 else out

    # --- states (Tables 3.3-3.4) ------------------------------------------------------------

    def normal_state(self, speed_mps: ArrayLike, request_nm: ArrayLike) -> np.ndarray:
        """State 1-4 from speed and torque request when SOC is sufficient (Table 3.4)."""
        p = self.params
        v = np.asarray(speed_mps, dtype=float)
        t = np.asarray(request_nm, dtype=float)
        boost = (t > p.torque_high_nm) | ((t >= p.torque_low_nm) & (v >= p.speed_threshold_mps))
        state = np.where(boost, BOOST, EV)
        state = np.where(t < -REST_TORQUE_NM, REGEN, state)
        rest = (np.abs(v) <= REST_SPEED_MPS) & (np.abs(t) <= REST_TORQUE_NM)
        return np.where(rest, REST, state)

    def calls_for_boost(self, speed_mps: float, request_nm: float) -> bool:
        """Whether a speed and request select boost in the normal mode (Table 3.4, scalar).

        The same rule as :meth:`normal_state` for one point, without array overhead: the
        dynamic model asks it at every controller interval.
        """
        p = self.params
        return request_nm > p.torque_high_nm or (
            request_nm >= p.torque_low_nm and speed_mps >= p.speed_threshold_mps
        )

    def states(self, mode: int, speed_mps: ArrayLike, request_nm: ArrayLike) -> np.ndarray:
        """Controller state for each step in one mode (vectorised)."""
        shape = np.broadcast_shapes(np.shape(speed_mps), np.shape(request_nm))
        if mode == MODE_CHARGING:
            return np.full(shape, CHARGING)
        if mode == MODE_PROTECTION:
            return np.full(shape, PROTECTION)
        return np.broadcast_to(self.normal_state(speed_mps, request_nm), shape)

    def engine_command(self, state: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Engine (on, speed [rad/s], torque [N·m]) for each state (Section 3.2.4)."""
        s = np.asarray(state)
        on = (s == BOOST) | (s == CHARGING) | (s == PROTECTION)
        w = np.where(s == BOOST, self.best_point[0], 0.0)
        t = np.where(s == BOOST, self.best_point[1], 0.0)
        w = np.where(s == CHARGING, self.charge_point[0], w)
        t = np.where(s == CHARGING, self.charge_point[1], t)
        w = np.where(s == PROTECTION, self.protection_point[0], w)
        t = np.where(s == PROTECTION, self.protection_point[1], t)
        return on, w, t

    # --- one step at a time (forward-facing use) --------------------------------------------

    def reset(self, soc: float) -> None:
        """Start a run at ``soc``."""
        self.mode = self.initial_mode(soc)

    def decide(self, speed_mps: float, request_nm: float) -> tuple[int, bool, float, float]:
        """State and engine command for the current step in the current mode."""
        state = int(self.states(self.mode, speed_mps, request_nm))
        on, w, t = self.engine_command(state)
        return state, bool(on), float(w), float(t)

    def observe_soc(self, soc: float) -> int:
        """Advance the SOC hysteresis with the SOC at the end of a step; returns the mode."""
        self.mode = int(self.next_mode(self.mode, soc))
        return self.mode
