"""Primary-to-secondary scaling of machines and battery packs (Chapter 4, Section 4.2.3).

Chapter 4 sizes each machine by its rated power and torque and each pack by its voltage and
capacity (Table 4.1). The secondary parameters (resistance, inductance, flux linkage,
damping, core-loss resistance, mass; cells, cell resistance, mass) came in the dissertation
from a polynomial fitted to commercial machines it does not publish. Here they follow from
scaling laws of a machine family designed to a fixed electrical and thermal loading:

* **Voltage matching**: the winding is chosen so that the back-EMF at base speed is a fixed
  fraction ``KAPPA_EMF`` of the DC bus voltage: ``Lambda = kappa V_dc / ((p/2) omega_base)``.
* **Fixed copper-loss fraction** at the rated point (the same current density and cooling
  for every size): ``R = XI_COPPER P_r / i_q,r^2`` with ``i_q,r = T_r / (3/4 p Lambda)``.
* **Fixed per-unit reactance**: ``L i_q,r = LAMBDA_PU Lambda``.
* **Fixed core-loss and mechanical-loss fractions** at the rated point.
* **Mass and inertia proportional to torque** (torque scales with rotor volume): a torque
  density ``TORQUE_DENSITY_NM_PER_KG`` plus a fixed housing mass; rotor inertia
  ``INERTIA_PER_NM`` per N·m.

Packs are single series strings of a power cell: ``round(V_b / V_cell)`` cells of capacity
``C_b``; cell resistance inversely proportional to capacity (parallel electrode area);
current limits as C-rates; mass from a specific energy.
"""

from __future__ import annotations

import numpy as np

from hevgym.errors import check_range
from hevgym.params import BatteryParams, MachineParams

KAPPA_EMF = 0.45  # back-EMF at base speed / DC bus voltage
XI_COPPER = 0.04  # copper loss / rated power at the rated point
XI_CORE = 0.01  # core loss / rated power at the rated point
XI_MECH = 0.005  # friction and windage / rated power at base speed
LAMBDA_PU = 0.3  # L i_q,r / Lambda (per-unit synchronous reactance)
TORQUE_DENSITY_NM_PER_KG = 8.0
HOUSING_MASS_KG = 5.0
INERTIA_PER_NM = 2.0e-4  # rotor inertia per N·m of rated torque [kg m^2 / N·m]
POLES = 8

CELL_SOC = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0)
# Open-circuit voltage of an NMC/graphite power cell [V].
CELL_OCV_V = (3.00, 3.30, 3.45, 3.55, 3.61, 3.65, 3.69, 3.75, 3.84, 3.94, 4.05, 4.10, 4.18)
# Resistance x capacity [ohm Ah] and its SOC shape, discharge and charge.
CELL_SPECIFIC_RESISTANCE_OHM_AH = 0.02
DISCHARGE_SHAPE = (2.5, 1.8, 1.4, 1.15, 1.05, 1.0, 1.0, 1.0, 1.02, 1.05, 1.1, 1.15, 1.2)
CHARGE_SHAPE = (2.2, 1.7, 1.35, 1.15, 1.08, 1.05, 1.05, 1.07, 1.1, 1.15, 1.25, 1.4, 1.6)
DISCHARGE_C_RATE = 15.0
CHARGE_C_RATE = 10.0
CELL_SPECIFIC_ENERGY_WH_PER_KG = 80.0
PACK_OVERHEAD_FRACTION = 0.2


def scaled_machine(
    rated_power_w: float,
    rated_torque_nm: float,
    dc_voltage_v: float,
    max_speed_rad_s: float = 1000.0,
    efficiency_penalty: float = 0.0,
    stator_rotates: bool = False,
) -> MachineParams:
    """An SMPM machine of the given rating for a DC bus voltage (scaling laws above).

    Parameters
    ----------
    rated_power_w : float
        Rated power [W], in [1e3, 1e6].
    rated_torque_nm : float
        Rated torque [N·m], in [5, 5000].
    dc_voltage_v : float
        DC bus voltage the winding is matched to [V], in [1, 1e4].
    max_speed_rad_s : float
        Maximum speed [rad/s], in [50, 3000]; raised to the base speed
        ``rated_power_w / rated_torque_nm`` when below it.
    efficiency_penalty : float
        Eq. 3.22's ``eta_p`` [-].
    stator_rotates : bool
        True gives the stator an inertia (machine A's rotating stator).

    Raises
    ------
    ConfigError
        For an input outside its range (named), before any derived parameter is formed.
    """
    check_range("rated_power_w", rated_power_w, 1e3, 1e6)
    check_range("rated_torque_nm", rated_torque_nm, 5.0, 5000.0)
    check_range("dc_voltage_v", dc_voltage_v, 1.0, 1e4)
    check_range("max_speed_rad_s", max_speed_rad_s, 50.0, 3000.0)
    base = rated_power_w / rated_torque_nm
    flux = KAPPA_EMF * dc_voltage_v / (0.5 * POLES * base)
    iq = rated_torque_nm / (0.75 * POLES * flux)
    resistance = XI_COPPER * rated_power_w / iq**2
    inductance = LAMBDA_PU * flux / iq
    x = inductance * 0.5 * POLES * base
    # Core loss at the rated point: iq^2 x^2 / R_C (R_C >> x) = XI_CORE P_r.
    core_r = iq**2 * x**2 / (XI_CORE * rated_power_w)
    damping = XI_MECH * rated_power_w / base**2
    mass = HOUSING_MASS_KG + rated_torque_nm / TORQUE_DENSITY_NM_PER_KG
    inertia = INERTIA_PER_NM * rated_torque_nm
    return MachineParams(
        rated_power_w=float(rated_power_w),
        rated_torque_nm=float(rated_torque_nm),
        max_speed_rad_s=float(max(max_speed_rad_s, base)),
        resistance_ohm=float(resistance),
        inductance_d_h=float(inductance),
        inductance_q_h=float(inductance),
        flux_linkage_wb=float(flux),
        poles=POLES,
        damping_nm_s=float(damping),
        core_loss_resistance_ohm=float(core_r),
        efficiency_penalty=float(efficiency_penalty),
        rotor_inertia_kg_m2=float(inertia),
        stator_inertia_kg_m2=float(0.6 * inertia if stator_rotates else 0.0),
        mass_kg=float(mass),
    )


def scaled_battery(
    voltage_v: float,
    capacity_ah: float,
    soc_min: float = 0.2,
    soc_max: float = 0.9,
) -> BatteryParams:
    """A single series string of power cells with pack OCV ~ ``voltage_v`` at SOC 0.5.

    Parameters
    ----------
    voltage_v : float
        Pack voltage [V]: ``round(voltage_v / V_cell)`` cells, 1 to 2000, so ``voltage_v``
        lies in ``[V_cell / 2, 2000 V_cell]`` with ``V_cell`` the cell OCV at SOC 0.5.
    capacity_ah : float
        Cell (and pack) capacity [Ah], in [0.1, 1000].
    soc_min, soc_max : float
        The pack's SOC window [-].

    Raises
    ------
    ConfigError
        For an input outside its range (named).
    """
    v_cell = float(np.interp(0.5, CELL_SOC, CELL_OCV_V))
    check_range("voltage_v", voltage_v, 0.5 * v_cell, 2000.0 * v_cell)
    check_range("capacity_ah", capacity_ah, 0.1, 1000.0)
    cells = max(1, round(voltage_v / v_cell))
    r = CELL_SPECIFIC_RESISTANCE_OHM_AH / capacity_ah
    cell_mass = capacity_ah * v_cell / CELL_SPECIFIC_ENERGY_WH_PER_KG
    return BatteryParams(
        cells_in_series=cells,
        capacity_ah=float(capacity_ah),
        soc_breakpoints=CELL_SOC,
        cell_ocv_v=CELL_OCV_V,
        cell_discharge_resistance_ohm=tuple(r * k for k in DISCHARGE_SHAPE),
        cell_charge_resistance_ohm=tuple(r * k for k in CHARGE_SHAPE),
        max_discharge_current_a=DISCHARGE_C_RATE * capacity_ah,
        max_charge_current_a=CHARGE_C_RATE * capacity_ah,
        soc_min=soc_min,
        soc_max=soc_max,
        cell_mass_kg=cell_mass,
        pack_overhead_mass_kg=PACK_OVERHEAD_FRACTION * cells * cell_mass,
    )
