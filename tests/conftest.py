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


@pytest.fixture
def leaves_no_sb3_folders(tmp_path, monkeypatch):
    """The temporary directory as SB3 sees it, checked to hold no ``SB3-<date>`` folder
    after the test (SB3's default logger creates one on every ``learn()`` unless the
    model has a logger of its own)."""
    import tempfile

    scratch = tmp_path / "system_tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    yield scratch
    assert not sorted(p.name for p in scratch.glob("SB3-*"))
