"""A policy that acts through adaptive ECMS: the network sets the equivalence factor.

Residual RL on a model-based controller: the agent's action ``a`` in [-1, 1] scales adaptive
ECMS's equivalence factor (Eq. 5.12), ``s = C_v exp(log_range a)``, and the power split is
then ECMS's choice over its candidate grid for the demand and SOC *read from the
observation* (speed, acceleration demand and grade of the next step, SOC and its target).
``a = 0`` is adaptive ECMS exactly (up to the float32 rounding of the observation), so RL
starts from the online reference and learns only where to price battery energy higher or
lower: with the preview, the speed and the SOC in view it can, e.g., save charge before a
climb in speed that adaptive ECMS would meet from the battery.

What the layer knows is the vehicle model (as ECMS does), never the cycle: every input is
an observation entry, so the policy sees only what the env observes (tested against the
env's own demand). :class:`EquivalenceActionWrapper` puts the layer in front of the env for
training; :class:`agents.policy.AgentPolicy` applies the same layer when the trained model
drives the env in the harness, so the harness sees ordinary env actions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hevgym.errors import ConfigError, check_range

KIND = "aecms_equivalence"
#: Observation rows the layer reads (names of :data:`hevgym.envs._common.BASE_ROWS`).
ROWS = ("speed", "accel_demand", "soc", "soc_error", "grade")


class EquivalenceLayer:
    """Observation + agent action -> the env's power-split action, by adaptive ECMS.

    Parameters
    ----------
    env : EECVTEnv
        An env of the vehicle (its powertrain, step length, observation layout and SOC
        window are read once; its state never is).
    log_range : float
        ``s = C_v exp(log_range a)``: ``a = +-1`` multiplies the factor by ``e^(+-log_range)``.
    """

    def __init__(self, env: Any, log_range: float = 0.25) -> None:
        from baselines._common import DEFAULT_CONTROL_LEVELS, action_grid
        from baselines.policies import calibrated_equivalence
        from hevgym.envs import _common as C

        check_range("action_layer.log_range", log_range, 1e-6, 3.0)
        base = getattr(env, "unwrapped", env)
        names = tuple(getattr(base, "observation_names", ()))
        missing = [r for r in ROWS if r not in names]
        if missing:
            raise ConfigError(f"the env's observation lacks {missing}; it has {names}")
        self.index = {r: names.index(r) for r in ROWS}
        self.log_range = float(log_range)
        self.powertrain = base.powertrain
        self.dt_s = float(base.dt_s)
        veh = self.powertrain.vehicle
        self.soc_low = float(veh.controller.soc_low)
        self.soc_high = float(veh.controller.soc_high)
        self.actions = action_grid(DEFAULT_CONTROL_LEVELS)
        self.equivalence = float(calibrated_equivalence(veh, len(self.actions)))
        self.speed_scale = C.SPEED_SCALE_MPS
        self.accel_scale = C.ACCEL_SCALE_MPS2
        self.grade_scale = C.GRADE_SCALE

    def spec(self) -> dict[str, Any]:
        """What is saved with the model to rebuild the layer."""
        return {"kind": KIND, "log_range": self.log_range}

    def decode(self, obs: np.ndarray):
        """(demand, soc, soc_target) of one observation (1-D)."""
        i = self.index
        v0 = float(obs[i["speed"]]) * self.speed_scale
        v1 = max(0.0, v0 + float(obs[i["accel_demand"]]) * self.accel_scale * self.dt_s)
        grade = float(obs[i["grade"]]) * self.grade_scale
        soc = float(obs[i["soc"]])
        soc_target = soc - float(obs[i["soc_error"]])
        return self.powertrain.demand(v0, v1, self.dt_s, grade), soc, soc_target

    def __call__(self, obs: np.ndarray, agent_action: np.ndarray) -> np.ndarray:
        """Env actions, shape ``(n, 1)``, for observations ``(n, d)`` and actions ``(n, 1)``."""
        from baselines.ecms import ecms_choose
        from baselines.policies import soc_penalty_eq513

        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        a = np.clip(np.asarray(agent_action, dtype=np.float64).reshape(len(obs), -1), -1, 1)
        out = np.empty((len(obs), 1), dtype=np.float32)
        for n in range(len(obs)):
            demand, soc, target = self.decode(obs[n])
            s = self.equivalence * float(np.exp(self.log_range * a[n, 0]))

            def penalty(x, target=target):
                return soc_penalty_eq513(x, target, self.soc_low, self.soc_high)

            u, _ = ecms_choose(
                self.powertrain, demand, soc, s, penalty, self.actions, dt_s=self.dt_s
            )
            out[n, 0] = float(u)
        return out


SPEC_KEYS = ("kind", "log_range", "env_id", "env_kwargs")


def check_spec(spec: dict[str, Any]) -> None:
    """Raise :class:`ConfigError` for a malformed layer spec (``action_layer:`` in a config)."""
    if not isinstance(spec, dict):
        raise ConfigError(f"action_layer must be a mapping, got {type(spec).__name__}")
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise ConfigError(f"action_layer: unknown key(s) {unknown}; valid keys are {SPEC_KEYS}")
    if spec.get("kind") != KIND:
        raise ConfigError(f"action_layer.kind={spec.get('kind')!r} is not {KIND!r}")
    check_range("action_layer.log_range", spec.get("log_range", 0.25), 1e-6, 3.0)


def build_layer(spec: dict[str, Any] | None, env: Any = None) -> EquivalenceLayer | None:
    """The layer a saved ``spec`` describes (``None`` for none).

    ``env`` gives the vehicle; without it one is built from the spec's ``env_id`` and
    ``env_kwargs`` (saved with the model, the cycle and initial SOC left out).
    """
    if not spec:
        return None
    check_spec(spec)
    if env is None:
        import gymnasium as gym

        import hevgym  # noqa: F401  (registers the ids)

        env = gym.make(spec.get("env_id", "EECVT-UDDS-v0"), **dict(spec.get("env_kwargs") or {}))
    return EquivalenceLayer(env, float(spec.get("log_range", 0.25)))


def equivalence_action_wrapper(env: Any, spec: dict[str, Any]):
    """``env`` behind the layer: the agent's action sets the equivalence factor."""
    import gymnasium as gym

    layer = build_layer(spec, env)

    class EquivalenceActionWrapper(gym.Wrapper):
        """The agent acts on adaptive ECMS's equivalence factor (see the module)."""

        def __init__(self, inner) -> None:
            super().__init__(inner)
            self.layer = layer
            self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
            self._obs = None

        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            self._obs = obs
            return obs, info

        def step(self, action):
            u = self.layer(self._obs, np.asarray(action).reshape(1, -1))[0]
            obs, reward, terminated, truncated, info = self.env.step(u)
            info["equivalence_scale"] = float(np.exp(layer.log_range * np.clip(action, -1, 1)[0]))
            self._obs = obs
            return obs, reward, terminated, truncated, info

    return EquivalenceActionWrapper(env)
