"""``platoon_v0``: a PettingZoo ParallelEnv of an n-vehicle EECVT platoon (Chapter 5).

Build it with :func:`parallel_env` (or :class:`PlatoonParallelEnv`). The physics is the
platoon package's: headways (Eq. 5.14), drag reduction (Eq. 5.17-5.18), road grade
(Fig. 5.5), drive schedules (Eq. 5.35-5.37) and each vehicle's powertrain realising a
wheel-force command (:mod:`hevgym.platoon.powertrain`: EECVT + adaptive ECMS, or the power
limits of Fig. 5.4). This module only wires them into the multi-agent API.
:func:`vector_env` steps K such platoons as one batch for training
(:mod:`hevgym.envs.platoon_vector`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, NamedTuple

import numpy as np
from gymnasium.error import ResetNeeded
from pettingzoo import ParallelEnv

from hevgym.envs import platoon_spaces as S
from hevgym.envs import platoon_step as P
from hevgym.errors import ActionError, ConfigError, check_range
from hevgym.params import GRAVITY_MPS2
from hevgym.platoon.drag import PlatoonDrag
from hevgym.platoon.powertrain import PowerLimitFleet, make_fleet
from hevgym.platoon.road import STUDY_ROAD_LENGTH_M, GradeProfile, random_profile, study_road
from hevgym.platoon.schedule import DriveSchedule, constant_speed_x_dc
from hevgym.platoon.simulate import DEFAULT_ALPHA
from hevgym.platoon.vehicles import Platoon

BRAKE_ADHESION = 0.8  # tyre-road friction coefficient bounding the braking force [-]
DEFAULT_ENERGY_SCALE_J = 1.0e5  # reward unit [J]
DEFAULT_MIN_GAP_M = 1.0  # collision threshold on a follower's headway [m]
DEFAULT_COLLISION_PENALTY = 100.0  # reward units
DEFAULT_TAIL_S = 10.0  # time after the schedule ends for the platoon to stop [s]
RANDOM_SPEED_RANGE_MPS = (12.0, 25.0)  # cruise speeds of schedule="random"
# Per-agent info entries that come from one array each (then reward_collision, collision,
# time_s), in the order of the class docstring's Info section.
_INFO_COLUMNS = (
    "reward_energy", "reward_headway", "energy_j", "fuel_energy_j", "battery_energy_j",
    "headway_m", "headway_error_m", "speed_mps", "accel_mps2", "soc", "force_command_n",
    "force_n", "shortfall", "action_clipped", "grade", "drag_reduction",
)  # fmt: skip


class Episode(NamedTuple):
    """What a reset draws: the road, the schedule and its reference at every step."""

    road: GradeProfile
    schedule: Any  # anything with duration_s and sample(times)
    n_steps: int
    q_des: np.ndarray  # (n_steps + 1,) reference position at every step [m]
    v_des: np.ndarray  # reference speed [m/s]
    a_des: np.ndarray  # reference acceleration [m/s^2]
    position_m: np.ndarray  # (n,) the vehicles' starting positions [m]


class PlatoonParallelEnv(ParallelEnv):
    """
    ## Description

    ``n_vehicles`` EECVT hybrid vehicles drive in a platoon along a road with grade. The
    leader, ``vehicle_0``, tracks a virtual reference point that moves along the drive
    schedule (Eq. 5.15, Fig. 5.3); follower ``vehicle_i`` keeps the constant-time-headway
    gap ``d0 + h v_i`` (Eq. 5.23) to ``vehicle_{i-1}``. Followers drive in the wake of the
    vehicle ahead and the vehicle ahead gains from the follower filling its wake, so gaps
    change every vehicle's aerodynamic drag (Eq. 5.17-5.18). Each agent commands its
    vehicle's wheel force; the vehicle's own adaptive ECMS (Eq. 5.12-5.13) splits the power
    between engine and battery inside the EECVT powertrain, within every component limit
    (:class:`hevgym.platoon.powertrain.EECVTFleet`). The goal is the platoon's cost of
    Eq. 5.39: energy plus a price on headway errors, without collisions.

    ## Action Space

    Every agent: ``Box(-1, 1, (1,), float32)``, the wheel-force command, piecewise linear
    with 0 -> 0 N: ``F = u F_trac,max`` for ``u >= 0`` and ``F = u F_brake,max`` for
    ``u < 0``. ``F_trac,max`` is the wheel force of machine A's and B's rated torques
    (the force limit of :class:`hevgym.platoon.powertrain.PowerLimitFleet`), ``F_brake,max =
    0.8 m g`` (tyre adhesion; friction brakes take what regeneration cannot). The
    powertrain may deliver less (``info["shortfall"]``). Actions outside [-1, 1] are clipped
    (``info["action_clipped"]``); NaN, a wrong shape or actions for agents that are not live
    raise :class:`hevgym.errors.ActionError`; a missing live agent's action also raises.

    ## Observation Space

    Every agent: a float32 ``Box`` of the rows below, normalised and clipped to the
    bounds; the same space for all agents (parameter sharing). ``d0`` and ``h`` are the
    follower's ``d0_m`` and ``headway_s``; for the leader ``d0 = 0``, ``h = 0`` and its
    "predecessor" is the reference point. The predecessor's acceleration reaches the
    follower over a link with delay ``comm_delay_s`` (a ring buffer; zero before anything
    was sent); each vehicle measures its own states and the relative speed without delay.

    {observation_table}

    ``state()`` (for centralised critics): per vehicle ``speed, accel, headway,
    headway_error, soc, grade`` (same normalisation) for vehicle 0 .. n-1, then
    ``reference_speed, reference_accel, time_fraction``; ``state_space`` is its Box.

    ## Rewards

    Per agent and step, in units of ``energy_scale_j`` (100 kJ by default):

    ``r_i = -(E_i + alpha e_i^2 dt) / energy_scale_j``, i.e. vehicle i's share of the cost
    of Eq. 5.39, with ``E_i`` the chemical energy of the fuel burnt plus that taken from the
    cells in the step (negative when charging) and ``e_i`` the headway error at the end of
    the step (``d_i - d0 - h v_i``; the leader's distance to its reference point).
    ``info`` holds ``reward_energy``, ``reward_headway`` and ``reward_collision`` (their sum
    is the reward). A collision adds ``-collision_penalty`` to every agent.

    ## Starting State

    Leader at the reference point (position 0), followers behind it on their reference gaps
    ``d0 + h v0`` with every speed ``initial_speed_mps`` (0: at rest), SOC at each vehicle's
    preset initial SOC (also its ECMS target). With ``road=None`` a random grade profile of
    ``road_length_m`` is drawn every reset from the env's seeded generator
    (:func:`hevgym.platoon.road.random_profile`); ``schedule="random"`` draws a cruise speed
    in 12-25 m/s likewise.

    ## Episode End

    * Termination (all agents at once): a collision, i.e. a follower's headway below
      ``min_gap_m`` (1 m by default; the bumpers have not touched, but at platoon speeds a
      1 m gap is a crash in all but name); or the road's end: the schedule ends at the road's
      end and ``tail_s`` (10 s) later, with the platoon stopped behind the reference point,
      the episode ends.
    * Truncation: never by the env.

    Agents are removed from ``agents`` when they terminate and never return before
    ``reset``.

    ## Info

    Per agent: ``reward_energy``, ``reward_headway``, ``reward_collision``, ``energy_j``,
    ``fuel_energy_j``, ``battery_energy_j``, ``headway_m``, ``headway_error_m``,
    ``speed_mps``, ``accel_mps2``, ``soc``, ``force_command_n``, ``force_n``, ``shortfall``,
    ``action_clipped``, ``grade``, ``drag_reduction``, ``collision``, ``time_s``.

    ## Arguments

    | Parameter | Type | Default | Description |
    |-----------|------|---------|-------------|
    | n_vehicles | int | 3 | platoon size (1-10) |
    | vehicles | list of preset names / VehicleParams | ``["van-ch5"] * n`` | leader first |
    | road | GradeProfile, "study" or None | None | None: a random profile every reset |
    | road_length_m | float | 2439.3 | length of random roads and default schedules |
    | schedule | schedule object, "random" or None | None | None: 20 m/s cruise (Sec. 5.5.1) |
    | d0_m | float | 10.0 | standstill gap d_i,0 of Eq. 5.23 [m] |
    | headway_s | float | 0.1 | time headway h of Eq. 5.23 [s] (Chapter 5's value) |
    | comm_delay_s | float | 0.0 | delay of the communicated acceleration, a multiple of dt_s |
    | dt_s | float | 0.5 | step [s] |
    | model | str | "full" | "full" (EECVT + adaptive ECMS) or "simple" (power limits, fast) |
    | drag_reduction | bool | True | aerodynamic coupling Eq. 5.16-5.18 |
    | alpha | float | 1e4 | headway-error price of Eq. 5.39 [J/(m^2 s)] |
    | energy_scale_j | float | 1e5 | reward unit [J] |
    | min_gap_m | float | 1.0 | collision threshold [m], at most the starting gap d0 + h v0 |
    | collision_penalty | float | 100 | added (negated) to every agent's reward |
    | lookahead_m | float | 100.0 | distance of the grade preview [m] |
    | initial_speed_mps | float | 0.0 | starting speed |
    | tail_s | float | 10.0 | time after the schedule's end [s] |
    | render_mode | str or None | None | "ansi" (a text line per step) |

    Unknown keyword arguments raise ``TypeError``; bad values raise
    :class:`hevgym.errors.ConfigError`.

    ## Version History

    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "platoon_v0",
        "render_modes": ["ansi"],
        "is_parallelizable": True,
        "render_fps": 2,
    }

    def __init__(
        self,
        n_vehicles: int = 3,
        vehicles: Sequence[Any] | None = None,
        road: GradeProfile | str | None = None,
        schedule: Any = None,
        d0_m: float = 10.0,
        headway_s: float = 0.1,
        comm_delay_s: float = 0.0,
        dt_s: float = 0.5,
        render_mode: str | None = None,
        *,
        model: str = "full",
        drag_reduction: bool = True,
        road_length_m: float = STUDY_ROAD_LENGTH_M,
        alpha: float = DEFAULT_ALPHA,
        energy_scale_j: float = DEFAULT_ENERGY_SCALE_J,
        min_gap_m: float = DEFAULT_MIN_GAP_M,
        collision_penalty: float = DEFAULT_COLLISION_PENALTY,
        lookahead_m: float = 100.0,
        initial_speed_mps: float = 0.0,
        tail_s: float = DEFAULT_TAIL_S,
        fleet_options: Mapping[str, Any] | None = None,
    ) -> None:
        if int(n_vehicles) != n_vehicles or not 1 <= n_vehicles <= 10:
            raise ConfigError(f"n_vehicles={n_vehicles!r} is outside the valid range 1-10")
        n = int(n_vehicles)
        if vehicles is None:
            vehicles = ["van-ch5"] * n
        vehicles = list(vehicles)
        if len(vehicles) != n:
            raise ConfigError(f"vehicles has {len(vehicles)} entries; n_vehicles={n}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode={render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        check_range("dt_s", dt_s, 1e-3, 2.0)
        check_range("comm_delay_s", comm_delay_s, 0.0, 10.0)
        delay = round(comm_delay_s / dt_s)
        if abs(delay * dt_s - comm_delay_s) > 1e-9 * max(dt_s, 1.0):
            raise ConfigError(
                f"comm_delay_s={comm_delay_s!r} must be a whole multiple of dt_s={dt_s!r}"
            )
        for name, value, lo, hi in (
            ("alpha", alpha, 0.0, 1e9),
            ("energy_scale_j", energy_scale_j, 1e-3, 1e12),
            ("min_gap_m", min_gap_m, 0.0, 100.0),
            ("collision_penalty", collision_penalty, 0.0, 1e9),
            ("lookahead_m", lookahead_m, 0.0, 5000.0),
            ("initial_speed_mps", initial_speed_mps, 0.0, 60.0),
            ("tail_s", tail_s, 0.0, 600.0),
            ("road_length_m", road_length_m, 10.0, 1e6),
        ):
            check_range(name, value, lo, hi)
        if model not in ("full", "simple"):
            raise ConfigError(f"model={model!r} must be 'full' or 'simple'")
        self.platoon = Platoon(
            tuple(vehicles),
            standstill_gap_m=float(d0_m),
            headway_time_s=float(headway_s),
            drag_reduction=bool(drag_reduction),
        )
        start_gap = (
            self.platoon.standstill_gap_m[0] + headway_s * initial_speed_mps if n > 1 else None
        )
        if start_gap is not None and start_gap < min_gap_m:
            # Followers start on d0 + h v0; below the collision threshold every episode
            # would end in a collision at its first step, whatever the agents do.
            raise ConfigError(
                f"d0_m={d0_m!r} (starting gap d0 + h v0 = {start_gap:g} m) is below "
                f"min_gap_m={min_gap_m!r}: the platoon would start in collision; valid: "
                f"d0_m + headway_s * initial_speed_mps >= min_gap_m"
            )
        self.n = n
        self.dt_s = float(dt_s)
        self.d0_m = float(d0_m)
        self.headway_s = float(headway_s)
        self.comm_delay_s = float(comm_delay_s)
        self.delay_steps = int(delay)
        self.model = model
        self.alpha = float(alpha)
        self.energy_scale_j = float(energy_scale_j)
        self.min_gap_m = float(min_gap_m)
        self.collision_penalty = float(collision_penalty)
        self.lookahead_m = float(lookahead_m)
        self.initial_speed_mps = float(initial_speed_mps)
        self.tail_s = float(tail_s)
        self.render_mode = render_mode
        self.fleet = make_fleet(model, self.platoon.vehicles, **dict(fleet_options or {}))
        self.traction_max_n = PowerLimitFleet(self.platoon.vehicles).force_peak_n
        self.brake_max_n = (
            BRAKE_ADHESION * GRAVITY_MPS2 * np.array([v.mass_kg for v in self.platoon.vehicles])
        )
        self._road_spec = road
        self.road_length_m = (
            float(road.length_m) if isinstance(road, GradeProfile) else float(road_length_m)
        )
        if isinstance(road, str):
            if road != "study":
                raise ConfigError(f"road={road!r} must be a GradeProfile, 'study' or None")
            self._road_spec = study_road()
            self.road_length_m = self._road_spec.length_m
        elif road is not None and not isinstance(road, GradeProfile):
            raise ConfigError(f"road={road!r} must be a GradeProfile, 'study' or None")
        if isinstance(schedule, str) and schedule != "random":
            raise ConfigError(f"schedule={schedule!r} must be a schedule object, 'random' or None")
        if not (schedule is None or isinstance(schedule, str) or hasattr(schedule, "sample")):
            raise ConfigError(f"schedule={schedule!r} needs duration_s and sample(times)")
        self._schedule_spec = schedule
        self._default_schedule = None
        self.possible_agents = [f"vehicle_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._obs_space = S.observation_space()
        self._act_space = S.action_space()
        self.state_space = S.state_space(n)
        self._cd = self.platoon.per_vehicle("drag_coefficient")
        self._area = self.platoon.per_vehicle("frontal_area_m2")
        self._drag = (
            PlatoonDrag(self._cd, self._area, self.platoon.v0_mps)
            if self.platoon.drag_reduction and n > 1
            else None
        )
        self._gap0 = self.platoon.gap0_m
        self._h = np.where(np.arange(n) > 0, self.headway_s, 0.0)
        self._lengths_ahead = np.asarray(self.platoon.lengths_m)[:-1]
        self._position = np.arange(n) / max(n - 1, 1)
        # Observation rows in SI units (vehicles x rows), divided by S.OBS_SCALE in one call.
        self._obs_si = np.zeros((n, len(S.OBS_ROWS)))
        self._obs_si[:, S.OBS_INDEX["position"]] = self._position
        self._obs_norm = np.empty_like(self._obs_si)
        self._state_cols = [S.OBS_ROWS.index(r) for r in S.STATE_VEHICLE_ROWS]
        self._state_glob = [S.OBS_ROWS.index(r) for r in S.STATE_GLOBAL_ROWS[:2]]
        self._lookahead = np.array([[0.0], [self.lookahead_m]])  # grade now and ahead
        self._agent_keys = frozenset(self.possible_agents)
        self.np_random = np.random.default_rng()
        self._needs_reset = True

    # -- spaces -------------------------------------------------------------------------
    def observation_space(self, agent: str):
        """The one observation Box shared by every agent (the same object each call)."""
        return self._obs_space

    def action_space(self, agent: str):
        """The one action Box shared by every agent (the same object each call)."""
        return self._act_space

    # -- episode ------------------------------------------------------------------------
    def _draw_road(self) -> GradeProfile:
        if self._road_spec is None:
            return random_profile(self.np_random, self.road_length_m)
        return self._road_spec

    def _draw_schedule(self):
        spec = self._schedule_spec
        if spec is None:
            if self._default_schedule is None:
                self._default_schedule = DriveSchedule(
                    self.road_length_m, constant_speed_x_dc(self.road_length_m)
                )
            return self._default_schedule
        if isinstance(spec, str):
            speed = float(self.np_random.uniform(*RANDOM_SPEED_RANGE_MPS))
            return DriveSchedule(
                self.road_length_m, constant_speed_x_dc(self.road_length_m, speed_mps=speed)
            )
        return spec

    def _new_episode(self, rng: np.random.Generator) -> Episode:
        """Draw an episode's road and schedule from ``rng`` and tabulate its reference.

        The vector env starts its sub-envs' episodes with this too, so both draw the same
        episode from the same generator state.
        """
        self.np_random = rng  # the draws below read the env's generator
        road = self._draw_road()
        schedule = self._draw_schedule()
        n_steps = int(np.ceil((schedule.duration_s + self.tail_s) / self.dt_s - 1e-9))
        times = self.dt_s * np.arange(n_steps + 1)
        q_des, v_des, a_des = (np.asarray(x) for x in schedule.sample(times))
        v0 = self.initial_speed_mps
        lengths = np.asarray(self.platoon.lengths_m)
        spacing = self._gap0[1:] + self.headway_s * v0 + lengths[:-1]
        q = float(q_des[0]) - np.concatenate([[0.0], np.cumsum(spacing)])
        return Episode(road, schedule, n_steps, q_des, v_des, a_des, q)

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        ep = self._new_episode(self.np_random)
        self.road, self.schedule, self.n_steps = ep.road, ep.schedule, ep.n_steps
        self._q_des, self._v_des, self._a_des = ep.q_des, ep.v_des, ep.a_des
        self.q = ep.position_m
        self.v = np.full(self.n, self.initial_speed_mps)
        self.a = np.zeros(self.n)
        self.soc = self.fleet.initial_soc()
        self.k = 0
        self._sent = np.zeros((self.delay_steps + 1, self.n))  # ring buffer of sent accels
        self.agents = list(self.possible_agents)
        self._needs_reset = False
        # Per-episode tables: the road's grade points as arrays (GradeProfile.grade's
        # interpolation without converting its tuples every step) and the reference as
        # Python floats for the per-step scalar reads.
        self._road_x = np.asarray(self.road.positions_m, dtype=float)
        self._road_g = np.asarray(self.road.grades, dtype=float)
        self._q_des_f, self._v_des_f, self._a_des_f = (
            x.tolist() for x in (self._q_des, self._v_des, self._a_des)
        )
        self._gaps = self.platoon.gaps_m(self._q_des[0], self.q)
        self._err = self._errors(self._gaps, self.v)
        obs = self._observe()
        return obs, {a: {} for a in self.agents}

    def _errors(self, gaps: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Headway errors d_i - d0 - h v_i (Eq. 5.23); the leader's d_1 [m]."""
        return P.headway_errors(gaps, speed, self._gap0, self._h)

    def _observe(self) -> dict[str, np.ndarray]:
        """Observations of the current state; also caches the grade under every vehicle."""
        k = self.k
        v = self.v
        v_des, a_des = self._v_des_f[k], self._a_des_f[k]
        received = self._sent[(k - self.delay_steps) % self._sent.shape[0]]
        # Grade under each vehicle and lookahead_m ahead of it (Fig. 5.5), one interpolation.
        grades = np.interp(self.q + self._lookahead, self._road_x, self._road_g)  # (2, n)
        self._grade = grades[0]
        P.observation_rows(self._obs_si, v, self.a, self._gaps, self._err, v_des, a_des,
                           received, self.soc, grades.T)  # fmt: skip
        obs = P.normalise(self._obs_si, self._obs_norm)
        return dict(zip(self.agents, obs, strict=True))

    def state(self) -> np.ndarray:
        """Global state (see the class docstring), float32, within ``state_space``."""
        if self._needs_reset:
            raise ResetNeeded("call reset() before state()")
        # The per-vehicle rows and the reference rows are observation rows with the same
        # normalisation and bounds (platoon_spaces.STATE_*_ROWS): read them from the last
        # observation's normalised, clipped matrix.
        norm = self._obs_norm
        t = min(max(min(self.k, self.n_steps) / self.n_steps, 0.0), 1.0)
        out = np.concatenate([norm[:, self._state_cols].ravel(), norm[0, self._state_glob], [t]])
        return out.astype(np.float32)

    def _actions(self, actions: Mapping[str, Any]) -> tuple[np.ndarray, list[bool]]:
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ActionError(f"actions must be a dict keyed by agent, got {type(actions)}")
        if actions.keys() != self._agent_keys:  # every live agent (they end together)
            extra = set(actions) - set(self.agents)
            missing = set(self.agents) - set(actions)
            raise ActionError(
                f"actions must be keyed exactly by the live agents {self.agents}; "
                f"unexpected {sorted(extra)}, missing {sorted(missing)}"
            )
        values, clipped = [], []
        for agent in self.possible_agents:
            a = actions[agent]
            if type(a) is np.ndarray and a.shape == (1,) and a.dtype.kind == "f":
                x = float(a[0])  # the usual case: a policy's (1,) float array
            else:
                try:
                    a = np.asarray(a, dtype=float).reshape(-1)
                except (TypeError, ValueError):
                    raise ActionError(f"action of {agent} = {a!r} is not numeric") from None
                if a.shape != (1,):
                    raise ActionError(f"action of {agent} has {a.size} entries; expected 1")
                x = float(a[0])
            if not math.isfinite(x):
                raise ActionError(f"action of {agent} = {x!r} is not finite; use [-1, 1]")
            c = min(max(x, -1.0), 1.0)  # clipping is exact: no rounding
            values.append(c)
            clipped.append(c != x)
        return np.array(values), clipped

    def step(self, actions: Mapping[str, Any]):
        if self._needs_reset or not self.agents:
            raise ResetNeeded("the episode is over (or never started): call reset()")
        u, was_clipped = self._actions(actions)
        force_cmd = S.action_to_force(u, self.traction_max_n, self.brake_max_n)
        k, dt, v0 = self.k, self.dt_s, self.v
        grade = self._grade  # at self.q, from the last observation
        dr = np.zeros(self.n) if self._drag is None else self._drag(self._gaps, v0)
        r = self.fleet.realise(force_cmd, v0, self.soc, grade, dr, dt)
        v1 = r.speed_end_mps
        q, self.a = P.advance(self.q, v0, v1, dt)
        self.q, self.v, self.soc = q, v1, r.soc_end
        self.k = k = k + 1
        self._sent[k % self._sent.shape[0]] = self.a
        gaps = self._gaps = P.headways(self._q_des_f[k], q, self._lengths_ahead)
        err = self._err = self._errors(gaps, v1)
        collided = bool(P.collided(gaps, self.min_gap_m))
        r_coll = -self.collision_penalty if collided else 0.0  # float
        done = collided or k >= self.n_steps
        rw = P.rewards(r.fuel_energy_j, r.battery_energy_j, err, r_coll, dt, self.alpha,
                       self.energy_scale_j)  # fmt: skip
        energy, r_energy, r_head, rew = rw
        obs = self._observe()
        time_s = k * dt
        # One list conversion per quantity (cheaper than n x 19 scalar conversions).
        columns = (
            r_energy.tolist(),
            r_head.tolist(),
            energy.tolist(),
            r.fuel_energy_j.tolist(),
            r.battery_energy_j.tolist(),
            gaps.tolist(),
            err.tolist(),
            v1.tolist(),
            self.a.tolist(),
            self.soc.tolist(),
            force_cmd.tolist(),
            r.wheel_force_n.tolist(),
            np.asarray(r.shortfall, dtype=bool).tolist(),
            was_clipped,
            grade.tolist(),
            dr.tolist(),
        )
        infos = {}
        for agent, row in zip(self.possible_agents, zip(*columns, strict=True), strict=True):
            info = dict(zip(_INFO_COLUMNS, row, strict=True))
            info["reward_collision"] = r_coll
            info["collision"] = collided
            info["time_s"] = time_s
            infos[agent] = info
        agents = self.possible_agents
        rewards = dict(zip(agents, rew.tolist(), strict=True))
        terms = dict.fromkeys(agents, done)
        truncs = dict.fromkeys(agents, False)
        if done:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def render(self) -> str | None:
        """``"ansi"``: one line with time, speeds and headways; None otherwise."""
        if self.render_mode != "ansi" or self._needs_reset:
            return None
        parts = [
            f"t={self.k * self.dt_s:7.1f}s v_des={self._v_des[min(self.k, self.n_steps)]:5.2f}"
        ]
        for i in range(self.n):
            parts.append(f"v{i}={self.v[i]:5.2f} d{i}={self._gaps[i]:6.2f}")
        return " | ".join(parts)

    def close(self) -> None:
        pass


def parallel_env(n_vehicles: int = 3, **kwargs) -> PlatoonParallelEnv:
    """A native PettingZoo ParallelEnv of the platoon (see :class:`PlatoonParallelEnv`)."""
    return PlatoonParallelEnv(n_vehicles, **kwargs)


def vector_env(num_envs: int = 1, n_vehicles: int = 3, **kwargs):
    """``num_envs`` platoons stepped as one batch (:class:`~hevgym.envs.platoon_vector.
    PlatoonVectorEnv`); the other keyword arguments are :func:`parallel_env`'s."""
    from hevgym.envs.platoon_vector import PlatoonVectorEnv

    return PlatoonVectorEnv(num_envs, n_vehicles, **kwargs)


def env(n_vehicles: int = 3, **kwargs):
    """The same env behind PettingZoo's AEC API (``parallel_to_aec``), for AEC-only tools."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(n_vehicles, **kwargs))


def observation_table_markdown() -> str:
    """The observation table rendered into the env's docstring."""
    return S.table_markdown()


if PlatoonParallelEnv.__doc__ is not None:  # None under python -OO
    PlatoonParallelEnv.__doc__ = PlatoonParallelEnv.__doc__.replace(
        "{observation_table}", S.table_markdown().replace("\n", "\n    ")
    )
