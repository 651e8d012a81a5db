"""Speed of the PettingZoo platoon env (issue 11): agent-steps per second of the 3-vehicle
``platoon_v0`` (target 20k), with the full EECVT + adaptive-ECMS powertrain and with the
power-limit model, under random actions and under the ACC, plus the share of a step that
the physics itself (the fleet's ``realise``) takes.

An agent-step is one vehicle's step: a ParallelEnv step of n vehicles counts n. CPU-time
rates are reported beside wall-clock ones (the machine is shared). Under the ACC the rate
includes the policy's own time (its per-vehicle road-load evaluation), not only the env's.
"""

from __future__ import annotations

import time

import numpy as np

TARGET_AGENT_STEPS_PER_S = 20_000.0


def _rate(model: str, policy: str, n_steps: int) -> dict:
    from baselines.acc import ACC
    from hevgym.envs.platoon_v0 import parallel_env

    env = parallel_env(3, model=model)
    acc = ACC.from_env(env)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-0.2, 0.6, (4096, 3, 1)).astype(np.float32)
    obs, _ = env.reset(seed=0)
    seed = 0
    fleet_s = 0.0
    realise = env.fleet.realise

    def timed(*a, **k):
        nonlocal fleet_s
        t = time.perf_counter()
        out = realise(*a, **k)
        fleet_s += time.perf_counter() - t
        return out

    env.fleet.realise = timed
    start, cpu = time.perf_counter(), time.process_time()
    for i in range(n_steps):
        if policy == "acc":
            act = acc.act(obs)
        else:
            a = acts[i % 4096]
            act = {"vehicle_0": a[0], "vehicle_1": a[1], "vehicle_2": a[2]}
        obs, *_ = env.step(act)
        if not env.agents:
            seed += 1
            obs, _ = env.reset(seed=seed)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    agent_steps = 3 * n_steps
    return {
        "agent_steps_per_s": agent_steps / wall,
        "agent_steps_per_cpu_s": agent_steps / cpu,
        "target_agent_steps_per_s": TARGET_AGENT_STEPS_PER_S,
        "us_per_env_step": 1e6 * wall / n_steps,
        "physics_fraction": fleet_s / wall,
        "wall_s": wall,
    }


def simple_random() -> dict:
    """Power-limit model (Fig. 5.4), random actions."""
    return _rate("simple", "random", 6000)


def simple_acc() -> dict:
    """Power-limit model under the decentralised ACC."""
    return _rate("simple", "acc", 6000)


def full_random() -> dict:
    """EECVT + adaptive ECMS per vehicle, random actions."""
    return _rate("full", "random", 300)


def full_acc() -> dict:
    """EECVT + adaptive ECMS per vehicle under the ACC."""
    return _rate("full", "acc", 300)


BENCHMARKS = [
    ("platoon_env.simple_random_3veh", simple_random),
    ("platoon_env.simple_acc_3veh", simple_acc),
    ("platoon_env.full_random_3veh", full_random),
    ("platoon_env.full_acc_3veh", full_acc),
]
