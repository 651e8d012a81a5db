"""Fixtures of the reference-policy tests."""

from __future__ import annotations

import pytest

from hevgym.params import preset
from hevgym.powertrain.eecvt import EECVT


@pytest.fixture(scope="module")
def pt():
    """The Chapter 3 sedan's EECVT, one per test module."""
    return EECVT(preset("sedan-ch3"))
