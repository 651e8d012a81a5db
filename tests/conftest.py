"""Fixtures shared by every test folder."""

from __future__ import annotations

import pytest

from hevgym import cycles
from hevgym.cycles import DriveCycle


def _cycle_part(name: str, start: int, n_steps: int) -> DriveCycle:
    c = cycles.load(name)
    sl = slice(start, start + n_steps + 1)
    return DriveCycle(
        f"{name}[{start}:{start + n_steps}]", c.time_s[sl] - c.time_s[start], c.speed_mps[sl]
    )


@pytest.fixture(scope="session")
def cycle_part():
    """``cycle_part(name, start, n_steps)``: ``n_steps`` steps of a shipped cycle from step
    ``start``, its clock restarted at 0 (flat road)."""
    return _cycle_part
