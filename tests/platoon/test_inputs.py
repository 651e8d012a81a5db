"""Bad configurations of the platoon's fleets and env are refused with a clear error."""

import pytest

from hevgym.envs.platoon_v0 import parallel_env
from hevgym.errors import ConfigError
from hevgym.params import preset
from hevgym.platoon.powertrain import EECVTFleet, PowerLimitFleet


@pytest.mark.parametrize("value", [0.0, -3.0, float("nan"), float("inf")])
def test_ecms_equivalence_factor_must_be_positive_and_finite(value):
    # A NaN factor made every ECMS cost NaN (the first candidate won); a negative one paid
    # the ECMS for draining the battery. Both ran silently.
    with pytest.raises(ConfigError, match=r"equivalence=.* valid range \(0, 100\]"):
        EECVTFleet((preset("van-ch5"),), equivalence=value)
    with pytest.raises(ConfigError, match="equivalence="):
        parallel_env(2, model="full", fleet_options={"equivalence": value})


def test_ecms_candidate_count_must_be_a_whole_number():
    with pytest.raises(ConfigError, match=r"n_candidates=2\.5"):
        EECVTFleet((preset("van-ch5"),), n_candidates=2.5)


@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan")])
def test_regeneration_efficiency_must_be_a_fraction(value):
    with pytest.raises(ConfigError, match=r"regen_efficiency=.* valid range \[0, 1\]"):
        PowerLimitFleet((preset("van-ch5"),), regen_efficiency=value)
