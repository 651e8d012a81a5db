"""Speed of the EECVT envs: single-env ``step()`` against CartPole-v1's in the same process,
native vector-env throughput at 1024 sub-envs, and a 10^5-step random-action soak.

Targets (issue 4): single env at most 10x CartPole's step cost (goal 4x); vector env
500k env-steps/s at ``num_envs=1024`` (goal 1M). Timings alternate the contenders in blocks
and keep each one's fastest block, so that load from other processes on a shared machine
biases neither side.
"""

from __future__ import annotations

import time

import numpy as np


def _per_step_s(step, n: int) -> float:
    """Wall-clock seconds per step."""
    start = time.perf_counter()
    step(n)
    return (time.perf_counter() - start) / n


def _per_step_cpu_s(step, n: int) -> float:
    """CPU seconds of this process per step (less sensitive to other processes' load)."""
    start = time.process_time()
    step(n)
    return (time.process_time() - start) / n


def _cartpole_stepper(env):
    def run(n: int) -> None:
        for i in range(n):
            _, _, term, trunc, _ = env.step(i & 1)
            if term or trunc:
                env.reset()

    return run


def _eecvt_stepper(env, policy: str, seed: int = 0):
    rng = np.random.default_rng(seed)
    random_actions = rng.uniform(-1.0, 1.0, (4096, 1)).astype(np.float32)
    on = np.array([0.2], dtype=np.float32)
    off = np.array([-1.0], dtype=np.float32)
    state = {"obs": env.reset(seed=seed)[0]}

    def run(n: int) -> None:
        obs = state["obs"]
        for i in range(n):
            if policy == "random":
                a = random_actions[i & 4095]
            elif policy == "engine_off":  # EV driving: the cheapest branch of the step
                a = off
            else:  # thermostat: engine at moderate power while SOC is below its target
                a = on if obs[4] < 0.0 else off
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                obs, _ = env.reset()
        state["obs"] = obs

    return run


def _random_episode_cpu_s(env, seed: int = 0) -> float:
    """CPU seconds per step of one whole episode of random actions from a reset."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    n = env.unwrapped.cycle.n_steps
    actions = rng.uniform(-1.0, 1.0, (n, 1)).astype(np.float32)
    start = time.process_time()
    for a in actions:
        env.step(a)
    return (time.process_time() - start) / n


def single_env_vs_cartpole(blocks: int = 5, n_eecvt: int = 300, n_cartpole: int = 5000):
    """us per ``step()`` of ``gym.make("EECVT-UDDS-v0")`` and ``gym.make("CartPole-v1")``.

    The ``ratio_*`` entries take each contender's fastest block of ``n_eecvt`` steps (a
    random policy's blocks differ: the cheapest is one before its SOC saturates);
    ``ratio_random_episode_vs_cartpole_cpu`` takes the fastest of five whole UDDS episodes
    of random actions, which include the saturated SOC, where the battery derates the
    engine on most steps.
    """
    import gymnasium as gym

    import hevgym  # noqa: F401

    cart = gym.make("CartPole-v1")
    cart.reset(seed=0)
    runs = {
        "cartpole": _cartpole_stepper(cart),
        "eecvt_random": _eecvt_stepper(gym.make("EECVT-UDDS-v0"), "random"),
        "eecvt_thermostat": _eecvt_stepper(gym.make("EECVT-UDDS-v0"), "thermostat"),
        "eecvt_engine_off": _eecvt_stepper(gym.make("EECVT-UDDS-v0"), "engine_off"),
    }
    sizes = {name: n_eecvt for name in runs}
    sizes["cartpole"] = n_cartpole
    for name, run in runs.items():  # warm-up
        run(min(sizes[name], 50))
    best = {name: np.inf for name in runs}
    best_cpu = {name: np.inf for name in runs}
    for _ in range(blocks):
        for name, run in runs.items():
            best[name] = min(best[name], _per_step_s(run, sizes[name]))
            best_cpu[name] = min(best_cpu[name], _per_step_cpu_s(run, sizes[name]))
    cp, cp_cpu = best["cartpole"], best_cpu["cartpole"]
    episode_env = gym.make("EECVT-UDDS-v0")
    episode_cpu = min(_random_episode_cpu_s(episode_env) for _ in range(5))
    return {
        "cartpole_step_us": 1e6 * cp,
        "eecvt_random_step_us": 1e6 * best["eecvt_random"],
        "eecvt_thermostat_step_us": 1e6 * best["eecvt_thermostat"],
        "eecvt_engine_off_step_us": 1e6 * best["eecvt_engine_off"],
        "ratio_random_vs_cartpole": best["eecvt_random"] / cp,
        "ratio_thermostat_vs_cartpole": best["eecvt_thermostat"] / cp,
        "ratio_random_vs_cartpole_cpu": best_cpu["eecvt_random"] / cp_cpu,
        "ratio_thermostat_vs_cartpole_cpu": best_cpu["eecvt_thermostat"] / cp_cpu,
        "ratio_engine_off_vs_cartpole_cpu": best_cpu["eecvt_engine_off"] / cp_cpu,
        "ratio_random_episode_vs_cartpole_cpu": episode_cpu / cp_cpu,
        "target_ratio": 10.0,
        "goal_ratio": 4.0,
    }


def vector_throughput(num_envs: int = 1024, warmup_steps: int = 10):
    """Env-steps per second of ``gym.make_vec("EECVT-UDDS-v0", num_envs)``, random actions.

    Measured over one whole UDDS episode per sub-env (1369 steps and the autoreset step
    after it), so the random policy's saturated SOC (where the battery limits derate the
    engine, the most expensive branch of the step) is included; ``first_200_steps`` is the
    rate before the SOC saturates.
    """
    import gymnasium as gym

    import hevgym  # noqa: F401

    envs = gym.make_vec("EECVT-UDDS-v0", num_envs=num_envs)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (8, num_envs, 1)).astype(np.float32)

    def run(n: int) -> None:
        for i in range(n):
            envs.step(actions[i & 7])

    envs.reset(seed=0)
    run(warmup_steps)
    envs.reset(seed=0)
    n_total = envs.cycles[0].n_steps + 1
    wall0, cpu0 = time.perf_counter(), time.process_time()
    first = _per_step_s(run, 200)
    first_cpu = (time.process_time() - cpu0) / 200
    run(n_total - 200)
    wall = (time.perf_counter() - wall0) / n_total
    cpu = (time.process_time() - cpu0) / n_total
    return {
        "num_envs": float(num_envs),
        "step_ms": 1e3 * wall,
        "env_steps_per_s": num_envs / wall,
        "env_steps_per_cpu_s": num_envs / cpu,
        "env_steps_per_s_first_200_steps": num_envs / first,
        "env_steps_per_cpu_s_first_200_steps": num_envs / first_cpu,
        "target_env_steps_per_s": 5e5,
        "goal_env_steps_per_s": 1e6,
    }


def soak(total_steps: int = 100_000, num_envs: int = 8, seed: int = 2026):
    """Random actions (partly outside [-1, 1]) over every id and random seeds.

    Counts exceptions and non-finite numbers in observations, rewards and info. Each id
    gets an equal share through the native vector env; ``num_envs=8`` makes every shipped
    cycle end (and autoreset) at least once.
    """
    import gymnasium as gym

    import hevgym  # noqa: F401
    from hevgym.envs.registration import EECVT_IDS

    rng = np.random.default_rng(seed)
    done_steps = bad = errors = episodes = 0
    share = total_steps // len(EECVT_IDS)

    def count_bad(info) -> int:
        n = 0
        for value in info.values():
            if isinstance(value, dict):
                n += count_bad(value)
                continue
            arr = np.asarray(value)
            if arr.dtype.kind in "fc":
                n += int(np.sum(~np.isfinite(arr)))
        return n

    for env_id in EECVT_IDS:
        kw = {"random_cycle_s": 300.0} if "Random" in env_id else {}
        envs = gym.make_vec(env_id, num_envs=num_envs, soc_init=(0.25, 0.85), **kw)
        envs.reset(seed=int(rng.integers(1 << 30)))
        for _ in range(share // num_envs):
            try:
                obs, rew, term, trunc, info = envs.step(rng.uniform(-1.5, 1.5, (num_envs, 1)))
            except Exception:
                errors += 1
                envs.reset(seed=int(rng.integers(1 << 30)))
                continue
            bad += int(np.sum(~np.isfinite(obs))) + int(np.sum(~np.isfinite(rew)))
            bad += count_bad(info)
            episodes += int(np.sum(term | trunc))
            done_steps += num_envs
    return {
        "env_steps": float(done_steps),
        "episodes_ended": float(episodes),
        "exceptions": float(errors),
        "non_finite_values": float(bad),
    }


BENCHMARKS = [
    ("envs.single_step_vs_cartpole", single_env_vs_cartpole),
    ("envs.vector_throughput_1024", vector_throughput),
    ("envs.soak_1e5_random_steps", soak),
]
