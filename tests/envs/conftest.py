"""Shared fixtures for the env tests: short cycles keep the suite fast."""

from __future__ import annotations

import numpy as np
import pytest

from hevgym import cycles


@pytest.fixture(scope="session")
def short_udds():
    """The first 200 s of UDDS (a hill, a stop, a second hill) as a DriveCycle."""
    c = cycles.load("udds")
    return cycles.DriveCycle("udds200", c.time_s[:201], c.speed_mps[:201], c.grade[:201])


@pytest.fixture(scope="session")
def steep_cycle():
    """A trace no engine-off powertrain can follow (9 m/s^2 for 4 s), then a stop."""
    t = np.arange(0.0, 21.0)
    v = np.concatenate([[0.0], 9.0 * np.arange(1, 5), np.full(8, 36.0), np.linspace(32, 0, 8)])
    return cycles.DriveCycle("steep", t, v)


def assert_finite_info(info: dict, where: str = "info") -> None:
    """Every number in ``info`` (recursively) is finite."""
    for key, value in info.items():
        if isinstance(value, dict):
            assert_finite_info(value, f"{where}[{key!r}]")
        elif isinstance(value, (bool, str, list)) or value is None:
            continue
        else:
            arr = np.asarray(value)
            if arr.dtype.kind in "fc":
                assert np.all(np.isfinite(arr)), f"{where}[{key!r}] = {value!r} is not finite"


@pytest.fixture(scope="session")
def check_finite_info():
    return assert_finite_info


def assert_same_ppo_policies(paths) -> None:
    """The PPO models saved at the two ``paths`` hold bit-identical policy parameters."""
    import torch
    from stable_baselines3 import PPO

    first, second = (PPO.load(p, device="cpu").policy.parameters() for p in paths)
    for a, b in zip(first, second, strict=True):
        assert torch.equal(a, b)


@pytest.fixture(scope="session")
def check_same_ppo_policies():
    return assert_same_ppo_policies
