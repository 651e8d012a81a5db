"""Machine and pack scaling laws (hevgym.physics.scaling) hold at the rated point."""

from __future__ import annotations

import numpy as np
import pytest

from hevgym.errors import ConfigError
from hevgym.physics import battery, machine, scaling


@pytest.mark.parametrize(
    ("power_w", "torque_nm", "bus_v"), [(60e3, 275.0, 250.0), (200e3, 500.0, 600.0)]
)
def test_scaled_machine_meets_its_design_fractions(power_w, torque_nm, bus_v):
    p = scaling.scaled_machine(power_w, torque_nm, bus_v)
    base = power_w / torque_nm
    assert p.base_speed_rad_s == pytest.approx(base)
    # Back-EMF at base speed is KAPPA_EMF of the bus voltage.
    assert p.flux_linkage_wb * 0.5 * p.poles * base == pytest.approx(scaling.KAPPA_EMF * bus_v)
    damping, copper, core, penalty = machine.losses_w(p, torque_nm, base)
    assert float(copper) == pytest.approx(scaling.XI_COPPER * power_w, rel=1e-9)
    assert float(core) == pytest.approx(scaling.XI_CORE * power_w, rel=0.01)  # R_C >> X
    assert float(damping) == pytest.approx(scaling.XI_MECH * power_w, rel=1e-9)
    assert float(penalty) == 0.0
    assert p.mass_kg == pytest.approx(
        scaling.HOUSING_MASS_KG + torque_nm / scaling.TORQUE_DENSITY_NM_PER_KG
    )


def test_scaled_battery_voltage_and_limits():
    p = scaling.scaled_battery(330.0, 22.0)
    cell_v = float(np.interp(0.5, scaling.CELL_SOC, scaling.CELL_OCV_V))
    assert abs(p.nominal_voltage_v - 330.0) <= 0.5 * cell_v
    assert p.max_discharge_current_a == scaling.DISCHARGE_C_RATE * 22.0
    assert p.max_charge_current_a == scaling.CHARGE_C_RATE * 22.0
    # Cell resistance inversely proportional to capacity.
    q = scaling.scaled_battery(330.0, 44.0)
    assert q.cell_discharge_resistance_ohm[6] == pytest.approx(
        0.5 * p.cell_discharge_resistance_ohm[6]
    )
    # Specific energy of the cells as documented.
    wh = p.cells_in_series * cell_v * p.capacity_ah
    assert wh / (p.cells_in_series * p.cell_mass_kg) == pytest.approx(
        scaling.CELL_SPECIFIC_ENERGY_WH_PER_KG
    )
    assert float(battery.ocv_v(p, 0.5)) == pytest.approx(p.nominal_voltage_v)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"rated_torque_nm": 0.0}, "rated_torque_nm=0.0"),
        ({"dc_voltage_v": 0.0}, "dc_voltage_v=0.0"),
        ({"dc_voltage_v": -300.0}, "dc_voltage_v=-300.0"),
        ({"dc_voltage_v": float("nan")}, "dc_voltage_v=nan"),
        ({"max_speed_rad_s": -1.0}, "max_speed_rad_s=-1.0"),
    ],
)
def test_scaled_machine_rejects_bad_inputs_by_name(kwargs, field):
    args = {"rated_power_w": 50e3, "rated_torque_nm": 200.0, "dc_voltage_v": 300.0, **kwargs}
    with pytest.raises(ConfigError, match=f"{field} is outside the valid range"):
        scaling.scaled_machine(**args)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"voltage_v": -5.0}, "voltage_v=-5.0"),
        ({"voltage_v": 0.0}, "voltage_v=0.0"),
        ({"voltage_v": float("nan")}, "voltage_v=nan"),
        ({"capacity_ah": 0.0}, "capacity_ah=0.0"),
    ],
)
def test_scaled_battery_rejects_bad_inputs_by_name(kwargs, field):
    # A negative or zero voltage used to give a one-cell pack without a word.
    args = {"voltage_v": 330.0, "capacity_ah": 22.0, **kwargs}
    with pytest.raises(ConfigError, match=f"{field} is outside the valid range"):
        scaling.scaled_battery(**args)
