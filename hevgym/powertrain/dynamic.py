"""Dynamic EECVT: flexible 5-DOF shafts, FOC machines, engine torque ripple (Chapter 3).

The high-fidelity counterpart of :mod:`hevgym.powertrain.eecvt` (``fidelity="dynamic"``).

Model
-----
* **Torsional model** (Eq. 3.1): crankshaft I_E, A rotor I_AR, A stator I_AS, B rotor I_B and
  the downstream inertia ``I_d = (6 m_w + m_v)/eta (r_w/r_f)^2`` joined by shafts k1 (crank
  to A rotor), k2 (A stator to B rotor), k3 (B rotor to the final drive), each with light
  viscous damping ``c = 2 zeta sqrt(k I_red)``. A's torque acts between its rotor and stator
  (``+T_A`` on the rotor, ``-T_A`` on the stator), B's stator is fixed. The road load comes
  from :func:`hevgym.physics.road.road_load`, reflected to the final-drive input with the
  final-drive efficiency in the direction of the power flow (eta when driving, 1/eta when
  the wheels drive the shaft; Eq. 3.1 prints 1/eta for both). Friction brakes act on the
  final-drive input shaft; a stopped vehicle is held (the downstream node is locked).
* **Machines** (Section 3.2.2, :mod:`hevgym.powertrain.foc`): rotor-frame dq currents
  (Eq. 3.17) under PI current regulators (Eq. 3.18-3.19), minimum-current commands
  (Eq. 3.8), torque Eq. 3.20, bus power Eq. 3.21-3.22. The inverter is PWM-averaged: inside
  the space-vector hexagon it applies the commanded voltage (Eq. 3.9-3.16); every interval
  whose PI output leaves the inscribed circle of radius ``V_b/sqrt(3)`` is checked with the
  duty-cycle equations, and an interval that really saturates is re-integrated with the
  saturating inverter at about 20 us sub-steps (integrators held while saturated).
  ``V_b`` is the battery terminal voltage of Eq. 3.24 (:func:`hevgym.physics.battery.solve`).
* **Engine** (Section 3.2.4): mean torque plus the 3-cylinder fluctuation
  :func:`hevgym.physics.engine.torque_ripple_nm` (orders 1.5 and 3) at the crank angle.
* **Control** (Section 3.3.1, 3.4.4): a driver (Eq. 3.27-3.29 PI, ``T_c = 375 N·m``) acting
  on the speed error, plus a feed-forward of the trace's shaft torque
  (:meth:`EECVT.demand` on the trace joined by straight lines, the constant acceleration
  per cycle step that the quasi-static step assumes) so that the tracking matches the
  quasi-static model's; the hybrid controller commands ``T_Ar = -T_E - r(theta_E) + T_gov``
  (A reacts the engine torque including its ripple, so the engine speed stays constant as
  Section 3.2.4 assumes; ``T_gov`` is a slow PI speed governor with anti-windup that also
  cranks and stops the engine along ramps within A's envelope) and
  ``T_Br = T_dr + T_Ar``: B cancels everything A's stator passes to the
  downstream shaft, the ripple included (the feed-forward from the crank angle). The
  ripple reaching B through k2 is shaped by the A-stator/k2 mode; the feed-forward adds its
  quasi-static correction ``-(I_AS/k2) d^2 r/dt^2`` (``shaft_compensation``). The engine
  schedule is replayed (e.g. from a quasi-static run) or decided inside the loop by the
  multi-state rule-based controller of Section 3.3.2 (``run_dynamic(controller="rule")``).

Integration
-----------
The state (19: crank angle, 3 twists, A and B electrical angles, 5 speeds, 4 currents, 4 PI
integrators) is linear between controller updates once the dq cross-coupling
``omega_e L`` is frozen at the interval's start (the back-EMF is linear in the speed and
stays in the matrix). Each controller interval (``dt_control_s``, default 10 ms) is
integrated exactly over mechanical steps ``dt_mech_s`` (default 0.25 ms: 43 samples per
period of the 3rd engine order at the best-efficiency speed) with a first-order hold on the
engine torque and the current commands: ``x_{k+1} = Phi x_k + Gamma_0 u_k + Gamma_1
(u_{k+1} - u_k) + gamma``, ``Phi = expm(A h)`` from one augmented matrix exponential,
cached per 10 rad/s bin of the two electrical speeds (the cross-coupling
``omega_e L`` then errs by at most 1 mOhm against the loop's ``k_p + R`` of 8 Ohm). The
current loop's fast pole (~3.8e4 rad/s) is integrated exactly, not resolved. Slow
commands follow a C1 cubic Hermite hold across each controller interval (the friction
brake too; the road load is held). The crank angle inside an interval is extrapolated
at the measured speed for the ripple (it is re-measured at the next interval; the largest
gap is reported as ``crank_angle_prediction_error_rad``).

Two more copies of the state run alongside with the same slow commands and matrices: one
with B's ripple feed-forward removed (A passes the ripple on), one with no engine ripple
at all. The model being linear in its inputs, a copy's downstream shaft torque minus the
ripple-free copy's is exactly its response to the ripple; its fluctuating part (less its
moving average over a firing period) over the steady engine-on steps, with and without
B's cancellation, gives ``torque_ripple_reduction``.

Energy ledger
-------------
Same terms as the quasi-static model. ``kinetic`` is the change of the stored mechanical
energy (every inertia and the shafts' strain energy); ``final_drive_loss`` includes the
shafts' damping. The residual measures the integration error.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hevgym.controllers.rule_based import BOOST, MODE_NORMAL, MultiStateController
from hevgym.cycles import DriveCycle
from hevgym.errors import ConfigError, check_range
from hevgym.params import VehicleParams
from hevgym.physics import battery as battery_model
from hevgym.physics import engine as engine_model
from hevgym.physics import machine as machine_model
from hevgym.physics import road as road_model
from hevgym.physics.ledger import EnergyLedger
from hevgym.powertrain import eecvt as eecvt_model
from hevgym.powertrain import foc
from hevgym.powertrain.dynamic_schedule import Schedule, quasi_static_run
from hevgym.powertrain.eecvt import EECVT

# State layout.
TH_E, D1, D2, D3, TH_A, TH_B, W_E, W_AR, W_AS, W_B, W_D = range(11)
IA = 11  # i_d, i_q, z_d, z_q of machine A
IB = 15  # the same for machine B
N_STATE = 19
N_FOH = 4  # engine torque, i_q* of A, i_q* of B, friction-brake torque
# Copies of the state integrated side by side with the same matrices and slow commands:
# 0 the model (B cancels the ripple), 1 B without the cancellation, 2 no engine ripple at all
# (what 0 and 1 would do without the ripple, so their difference from 2 is exactly the
# ripple's response, the model being linear in its inputs between controller updates).
N_ROWS = 3

MODE_DRIVE, MODE_REGEN, MODE_LOCKED = 0, 1, 2
# Share of A's torque envelope the engine's start and stop ramps may take as inertia torque.
START_TORQUE_SHARE = 0.8
# Limits of the quasi-static step that set the engine point the dynamic model is given.
ENGINE_LIMIT_FLAGS = (
    eecvt_model.ENGINE_CLIPPED | eecvt_model.ENGINE_DERATED | eecvt_model.A_TORQUE_LIMIT
)


@dataclass(frozen=True)
class ShaftParams:
    """Torsional stiffnesses of Eq. 3.1 and their damping.

    The dissertation gives no values (its drive-cycle results use very stiff shafts). The
    defaults, 1e6 N·m/rad, put the three shaft modes at 461, 769 and 1125 Hz, above the
    engine's highest firing harmonic (order 3 at 650 rad/s: 310 Hz), as for short solid
    shafts and splined couplings. ``damping_ratio`` is zeta of each shaft against its
    reduced inertia.
    """

    k1_nm_per_rad: float = 1.0e6
    k2_nm_per_rad: float = 1.0e6
    k3_nm_per_rad: float = 1.0e6
    damping_ratio: float = 0.02

    def __post_init__(self) -> None:
        for name in ("k1_nm_per_rad", "k2_nm_per_rad", "k3_nm_per_rad"):
            check_range(f"shafts.{name}", getattr(self, name), 1e2, 1e12)
        check_range("shafts.damping_ratio", self.damping_ratio, 0.0, 1.0)


@dataclass(frozen=True)
class DynamicConfig:
    """Settings of the dynamic simulation (all SI).

    ``a_reacts_ripple`` (default True, the dissertation's premise of a constant engine
    speed, Section 3.2.4): A's torque command includes minus the predicted ripple, so the
    crank speed stays constant, the ripple reaches the downstream shaft through A's stator
    and B cancels it (``cancel_ripple``, with the k2 correction ``shaft_compensation``).
    False: A reacts only the mean torque; the crankshaft and A's rotor absorb the ripple as a
    small speed fluctuation and nothing reaches the downstream shaft (no ripple currents).
    In both cases the reference copy for ``torque_ripple_reduction`` is A passing the ripple
    with no cancellation by B.

    ``engine_start_accel_rad_s2`` bounds the engine's start and stop speed ramps; they also
    ask A for at most :data:`START_TORQUE_SHARE` of its envelope as the crank's inertia
    torque (760 rad/s^2 for the sedan below A's base speed).
    """

    dt_mech_s: float = 2.5e-4
    dt_control_s: float = 1.0e-2
    c_p: float = foc.C_P_DEFAULT
    c_i: float = foc.C_I_DEFAULT
    shafts: ShaftParams = field(default_factory=ShaftParams)
    cancel_ripple: bool = True
    a_reacts_ripple: bool = True
    shaft_compensation: bool = True
    governor_bandwidth_rad_s: float = 20.0
    engine_start_accel_rad_s2: float = 1500.0
    engine_torque_rate_nm_s: float = 2000.0
    coupling_bin_rad_s: float = 10.0
    saturation_substeps: int = 12
    brake_handover_rate_nm_s: float = 500.0
    detail_window_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        check_range("dt_mech_s", self.dt_mech_s, 1e-6, 5e-3)
        check_range("dt_control_s", self.dt_control_s, self.dt_mech_s, 0.1)
        ratio = self.dt_control_s / self.dt_mech_s
        if abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(
                f"dt_control_s={self.dt_control_s:g} must be a multiple of "
                f"dt_mech_s={self.dt_mech_s:g}"
            )
        check_range("governor_bandwidth_rad_s", self.governor_bandwidth_rad_s, 0.1, 200.0)
        check_range("engine_start_accel_rad_s2", self.engine_start_accel_rad_s2, 1.0, 1e5)
        check_range("engine_torque_rate_nm_s", self.engine_torque_rate_nm_s, 1.0, 1e6)
        check_range("coupling_bin_rad_s", self.coupling_bin_rad_s, 0.0, 100.0)
        check_range("saturation_substeps", self.saturation_substeps, 1, 1000)
        check_range("brake_handover_rate_nm_s", self.brake_handover_rate_nm_s, 1.0, 1e6)


# --- the linear model ---------------------------------------------------------------------

_PADE13 = (
    64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
    129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
    40840800.0, 960960.0, 16380.0, 182.0, 1.0,
)  # fmt: skip


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with the [13/13] Pade approximant.

    Higham (2005), the algorithm behind :func:`scipy.linalg.expm`, written with numpy
    matmul and solve only: on a shared machine scipy's compiled version can be slowed by
    BLAS threading for the small matrices used here.
    """
    b = _PADE13
    norm = float(np.max(np.sum(np.abs(a), axis=0)))
    s = max(0, math.ceil(math.log2(norm / 5.371920351148152))) if norm > 0 else 0
    a = a / 2.0**s
    ident = np.eye(a.shape[0])
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2
             + b[1] * ident)  # fmt: skip
    v = a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2
    v = v + b[0] * ident
    r = np.linalg.solve(v - u, v + u)
    for _ in range(s):
        r = r @ r
    return r


class Torsional:
    """Inertias, stiffnesses and dampings of Eq. 3.1 for one vehicle."""

    def __init__(self, vehicle: VehicleParams, shafts: ShaftParams) -> None:
        b = vehicle.body
        self.i_e = vehicle.engine.inertia_kg_m2
        self.i_ar = vehicle.machine_a.rotor_inertia_kg_m2
        self.i_as = max(vehicle.machine_a.stator_inertia_kg_m2, 1e-4)
        self.i_b = max(vehicle.machine_b.rotor_inertia_kg_m2, 1e-4)
        self.ratio = b.wheel_radius_m / b.final_drive_ratio  # v / omega_d [m]
        self.eta_f = b.final_drive_efficiency
        self.m_eq = vehicle.equivalent_mass_kg
        # Eq. 3.1: I_d = (6 m_w + m_v) / eta (r_w / r_f)^2, eta in the power-flow direction.
        self.i_d_phys = self.m_eq * self.ratio**2
        self.k = np.array([shafts.k1_nm_per_rad, shafts.k2_nm_per_rad, shafts.k3_nm_per_rad])
        z = shafts.damping_ratio
        red = np.array(
            [
                self.i_e * self.i_ar / (self.i_e + self.i_ar),
                self.i_as * self.i_b / (self.i_as + self.i_b),
                self.i_b * self.i_d_phys / (self.i_b + self.i_d_phys),
            ]
        )
        self.c = 2.0 * z * np.sqrt(self.k * red)

    def i_d(self, mode: int) -> float:
        """Reflected downstream inertia for a power-flow mode [kg m^2]."""
        return self.i_d_phys / (self.eta_f if mode == MODE_DRIVE else 1.0 / self.eta_f)

    def eta_eff(self, mode: int) -> float:
        """Final-drive factor F_w r_w / (r_f T) in a mode."""
        return self.eta_f if mode == MODE_DRIVE else 1.0 / self.eta_f


def mechanical_matrix(tor: Torsional, ka: float, kb: float, mode: int) -> np.ndarray:
    """Continuous-time matrix of Eq. 3.1 (rows of the 11 mechanical states).

    Columns: the full 19-state vector; the machines' torques enter through their i_q
    columns with torque constants ``ka``, ``kb``.
    """
    a = np.zeros((N_STATE, N_STATE))
    k1, k2, k3 = tor.k
    c1, c2, c3 = tor.c
    a[TH_E, W_E] = 1.0
    a[D1, W_E], a[D1, W_AR] = 1.0, -1.0
    a[D2, W_AS], a[D2, W_B] = 1.0, -1.0
    a[D3, W_B], a[D3, W_D] = 1.0, -1.0
    a[TH_A, W_AR], a[TH_A, W_AS] = 1.0, -1.0
    a[TH_B, W_B] = 1.0
    # I_E w_E' = T_E - k1 d1 - c1 d1'  (T_E enters through the input matrix)
    a[W_E, D1] = -k1 / tor.i_e
    a[W_E, W_E], a[W_E, W_AR] = -c1 / tor.i_e, c1 / tor.i_e
    # I_AR w_AR' = k1 d1 + c1 d1' + T_A
    a[W_AR, D1] = k1 / tor.i_ar
    a[W_AR, W_E], a[W_AR, W_AR] = c1 / tor.i_ar, -c1 / tor.i_ar
    a[W_AR, IA + 1] = ka / tor.i_ar
    # I_AS w_AS' = -T_A - k2 d2 - c2 d2'
    a[W_AS, D2] = -k2 / tor.i_as
    a[W_AS, W_AS], a[W_AS, W_B] = -c2 / tor.i_as, c2 / tor.i_as
    a[W_AS, IA + 1] = -ka / tor.i_as
    # I_B w_B' = k2 d2 + c2 d2' + T_B - k3 d3 - c3 d3'
    a[W_B, D2], a[W_B, D3] = k2 / tor.i_b, -k3 / tor.i_b
    a[W_B, W_AS] = c2 / tor.i_b
    a[W_B, W_B] = -(c2 + c3) / tor.i_b
    a[W_B, W_D] = c3 / tor.i_b
    a[W_B, IB + 1] = kb / tor.i_b
    if mode != MODE_LOCKED:
        i_d = tor.i_d(mode)
        # I_d w_d' = k3 d3 + c3 d3' - T_load - T_brake (the load enters as a constant)
        a[W_D, D3] = k3 / i_d
        a[W_D, W_B], a[W_D, W_D] = c3 / i_d, -c3 / i_d
    return a


class LinearModel:
    """Exact discretisation of the closed-loop linear model, cached per speed bin."""

    def __init__(self, vehicle: VehicleParams, cfg: DynamicConfig) -> None:
        self.vehicle = vehicle
        self.cfg = cfg
        self.tor = Torsional(vehicle, cfg.shafts)
        ma, mb = vehicle.machine_a, vehicle.machine_b
        self.gains_a = foc.pi_gains(ma, cfg.c_p, cfg.c_i)
        self.gains_b = foc.pi_gains(mb, cfg.c_p, cfg.c_i)
        self.kt_a = ma.torque_constant_nm_per_a
        self.kt_b = mb.torque_constant_nm_per_a
        self._mech = {
            m: mechanical_matrix(self.tor, self.kt_a, self.kt_b, m)
            for m in (MODE_DRIVE, MODE_REGEN, MODE_LOCKED)
        }
        self._cache: dict[tuple, tuple[np.ndarray, ...]] = {}
        self.h = cfg.dt_mech_s
        n_sub = round(cfg.dt_control_s / cfg.dt_mech_s)
        self.block = max(d for d in range(1, 9) if n_sub % d == 0)

    def propagate(self, x0: np.ndarray, g: np.ndarray, powers: np.ndarray) -> np.ndarray:
        """States at every step of ``x_{k+1} = x_k Phi^T + g_k`` (rows = batch).

        Blocked: the recursion runs over blocks of ``m`` steps with ``(Phi^T)^m`` and the
        steps inside the blocks are filled in afterwards, vectorised over the blocks. The
        result is the same sequence as the plain loop (to round-off) with about
        ``K/m + m`` instead of ``K`` Python-level operations.

        Parameters
        ----------
        x0 : (b, n)
        g : (b, K, n)
        powers : (m + 1, n, n), ``(Phi^T)^r``
        """
        b, kk, n = g.shape
        m = self.block
        nb = kk // m
        gr = g.reshape(b, nb, m, n)
        # Block forcing F_j = sum_r g_{jm+r} (Phi^T)^(m-1-r).
        f = np.matmul(gr[:, :, :, None, :], powers[m - 1 :: -1][:m]).sum(axis=2)[:, :, 0]
        xb = np.empty((b, nb + 1, n))
        xb[:, 0] = x0
        pm = powers[m]
        for j in range(nb):
            xb[:, j + 1] = xb[:, j] @ pm + f[:, j]
        out = np.empty((b, nb, m, n))
        y = xb[:, :nb]
        out[:, :, 0] = y
        phit = powers[1]
        for r in range(1, m):
            y = y @ phit + gr[:, :, r - 1]
            out[:, :, r] = y
        res = np.empty((b, kk + 1, n))
        res[:, :kk] = out.reshape(b, kk, n)
        res[:, kk] = xb[:, nb]
        return res

    def continuous(self, we_a: float, we_b: float, mode: int):
        """(A, B_foh, b_const) of the full 19-state model at frozen electrical speeds."""
        v = self.vehicle
        a = self._mech[mode].copy()
        b = np.zeros((N_STATE, N_FOH))
        b[W_E, 0] = 1.0 / self.tor.i_e
        for off, mach, gains, we, w_cols, col in (
            (IA, v.machine_a, self.gains_a, we_a, (W_AR, W_AS), 1),
            (IB, v.machine_b, self.gains_b, we_b, (W_B, None), 2),
        ):
            ae, bc, bs = foc.current_loop_matrices(mach, we, gains)
            a[off : off + 4, off : off + 4] = ae
            a[off : off + 4, w_cols[0]] += bs
            if w_cols[1] is not None:
                a[off : off + 4, w_cols[1]] -= bs
            b[off : off + 4, col] = bc
        bconst = np.zeros(N_STATE)
        if mode != MODE_LOCKED:
            bconst[W_D] = -1.0 / self.tor.i_d(mode)
        b[:, 3] = bconst  # the brake torque acts on the downstream node like the load
        return a, b, bconst

    def discrete(self, we_a: float, we_b: float, mode: int, h: float | None = None):
        """(Phi^T, Gamma_0^T, Gamma_1^T, gamma) for a step h with FOH inputs (cached)."""
        h = self.h if h is None else h
        bw = self.cfg.coupling_bin_rad_s
        if bw > 0:
            ka, kb = round(we_a / bw), round(we_b / bw)
            we_a, we_b = ka * bw, kb * bw
            key = (ka, kb, mode, h)
            hit = self._cache.get(key)
            if hit is not None:
                return hit
        a, b, bconst = self.continuous(we_a, we_b, mode)
        n, m = N_STATE, N_FOH
        big = np.zeros((n + 2 * m + 1, n + 2 * m + 1))
        big[:n, :n] = a
        big[:n, n : n + m] = b
        big[n : n + m, n + m : n + 2 * m] = np.eye(m)
        big[:n, n + 2 * m] = bconst
        e = expm(big * h)
        phi = e[:n, :n]
        g0 = e[:n, n : n + m]
        g1 = e[:n, n + m : n + 2 * m] / h
        gc = e[:n, n + 2 * m]
        # Powers (Phi^T)^r, r = 0..block, for the blocked recursion of propagate().
        pw = [np.eye(n)]
        for _ in range(self.block):
            pw.append(pw[-1] @ phi.T)
        powers = np.array(pw)
        out = (np.ascontiguousarray(phi.T), np.ascontiguousarray(g0.T), g1.T.copy(), gc, powers)
        if bw > 0:
            if len(self._cache) > 50000:
                self._cache.clear()
            self._cache[key] = out
        return out

    def open_loop(self, we_a: float, we_b: float, mode: int, tau: float):
        """Discretisation with the PI loops opened: inputs [T_E, v_dA, v_qA, v_dB, v_qB, 1].

        Used where the inverter saturates (ZOH over ``tau``); the integrators are
        advanced outside (with anti-windup).
        """
        v = self.vehicle
        a, _, bconst = self.continuous(0.0, 0.0, mode)
        b = np.zeros((N_STATE, 6))
        b[W_E, 0] = 1.0 / self.tor.i_e
        for off, mach, we, w_cols, col in (
            (IA, v.machine_a, we_a, (W_AR, W_AS), 1),
            (IB, v.machine_b, we_b, (W_B, None), 3),
        ):
            r, ld, lq = mach.resistance_ohm, mach.inductance_d_h, mach.inductance_q_h
            blk = np.zeros((4, 4))
            blk[0, 0], blk[0, 1] = -r / ld, we * lq / ld
            blk[1, 0], blk[1, 1] = -we * ld / lq, -r / lq
            a[off : off + 4, off : off + 4] = blk  # z rows stay zero
            a[off + 1, w_cols[0]] = -0.5 * mach.poles * mach.flux_linkage_wb / lq
            if w_cols[1] is not None:
                a[off + 1, w_cols[1]] = 0.5 * mach.poles * mach.flux_linkage_wb / lq
            b[off, col] = 1.0 / ld
            b[off + 1, col + 1] = 1.0 / lq
        b[:, 5] = bconst
        n = N_STATE
        big = np.zeros((n + 6, n + 6))
        big[:n, :n] = a
        big[:n, n:] = b
        e = expm(big * tau)
        return np.ascontiguousarray(e[:n, :n].T), np.ascontiguousarray(e[:n, n:].T)


# --- results ------------------------------------------------------------------------------


@dataclass
class DynamicResult:
    """Outcome of :func:`run_dynamic`.

    ``steps`` holds one value per cycle interval under the field names of
    :class:`hevgym.powertrain.eecvt.StepResult` (means over the interval for torques,
    speeds and powers; end values for ``speed_mps`` and ``soc``; energies summed).
    """

    time_s: np.ndarray
    steps: dict[str, np.ndarray]
    ledger: EnergyLedger
    torque_ripple_reduction: float
    ripple_rms_with_nm: float
    ripple_rms_without_nm: float
    n_saturated_intervals: int
    crank_angle_prediction_error_rad: float
    wall_s: float
    trace: dict[str, np.ndarray]  # one sample per controller interval (end values)
    detail: dict[str, np.ndarray]  # every mechanical step inside config.detail_window_s
    schedule: Schedule
    config: DynamicConfig

    def summary(self) -> dict[str, Any]:
        """JSON-ready numbers with units in the keys."""
        s = self.steps
        return {
            "fuel_g": float(np.sum(s["fuel_g"])),
            "soc_initial": float(self.trace["soc_initial"][0]),
            "soc_final": float(s["soc"][-1]),
            "distance_m": float(np.sum(s["distance_m"])),
            "max_speed_error_mps": float(np.max(np.abs(s["speed_error_mps"]))),
            "torque_ripple_reduction": self.torque_ripple_reduction,
            "ripple_rms_with_nm": self.ripple_rms_with_nm,
            "ripple_rms_without_nm": self.ripple_rms_without_nm,
            "ledger_residual_fraction": self.ledger.residual_fraction,
            "n_saturated_intervals": self.n_saturated_intervals,
            "crank_angle_prediction_error_rad": self.crank_angle_prediction_error_rad,
            "wall_s": self.wall_s,
        }


# --- the simulation -----------------------------------------------------------------------


def _mechanical_energy(tor: Torsional, x: np.ndarray) -> float:
    """Kinetic energy of all inertias (vehicle with its physical mass) plus strain energy."""
    ke = 0.5 * (
        tor.i_e * x[W_E] ** 2
        + tor.i_ar * x[W_AR] ** 2
        + tor.i_as * x[W_AS] ** 2
        + tor.i_b * x[W_B] ** 2
        + tor.i_d_phys * x[W_D] ** 2
    )
    pe = 0.5 * (tor.k[0] * x[D1] ** 2 + tor.k[1] * x[D2] ** 2 + tor.k[2] * x[D3] ** 2)
    return float(ke + pe)


STEP_SIGNALS = (
    "speed_mps speed_ref_mps speed_error_mps accel_mps2 power_demand_w engine_on "
    "engine_speed_rad_s engine_torque_nm engine_power_w fuel_rate_g_s fuel_g a_speed_rad_s "
    "a_torque_nm a_mech_power_w a_elec_power_w b_speed_rad_s b_torque_nm b_mech_power_w "
    "b_elec_power_w brake_torque_nm brake_power_w battery_power_w battery_current_a "
    "battery_voltage_v soc flags distance_m energy_fuel_j energy_battery_j energy_aero_j "
    "energy_rolling_j energy_grade_j energy_kinetic_j energy_friction_brake_j "
    "energy_engine_loss_j energy_machine_a_loss_j energy_machine_b_loss_j "
    "energy_battery_loss_j energy_final_drive_loss_j energy_accessory_j request_nm "
    "throttle brake speed_error_max_mps output_torque_nm"
).split()
TRACE_SIGNALS = (
    "time_s",
    "b_torque_nm",
    "a_torque_nm",
    "engine_torque_nm",
    "output_torque_nm",
    "output_torque_no_cancel_nm",
    "b_torque_no_cancel_nm",
)
DETAIL_SIGNALS = (
    "time_s",
    "engine_torque_nm",
    "a_torque_nm",
    "b_torque_nm",
    "output_torque_nm",
    "b_torque_no_cancel_nm",
    "output_torque_no_cancel_nm",
)


@dataclass
class StepperState:
    """What :class:`DynamicStepper` carries from one controller interval to the next.

    ``x`` holds the :data:`N_ROWS` copies of the 19-state vector (layout at the top of the
    module); the rest is the controllers' memory and the run's tallies. All SI.
    """

    x: np.ndarray  # (N_ROWS, N_STATE)
    locked: bool  # the stopped vehicle is held (downstream node locked)
    soc: float
    v_bus: float  # battery terminal voltage of the last step (Eq. 3.24) [V]
    drv_int: float  # driver PI integral (Eq. 3.28) [m]
    gov_int: float  # engine-speed governor integral [rad]
    w_ref: float  # engine speed reference [rad/s]
    w_ref_rate: float  # its slope over the last interval [rad/s^2]
    w_e_prev: float  # crank speed at the last controller instant [rad/s]
    w_hist: np.ndarray  # crank speed over the last two intervals [rad/s]
    t_mean: float  # mean engine torque [N·m]
    running: bool  # the engine is fuelled
    ta_prev: float  # A's, B's and the brake's last commands and their last increments,
    tb_prev: float  # for the C1 Hermite hold [N·m]
    da_prev: float
    db_prev: float
    brk_prev: float
    dbrk_prev: float
    worst_theta: float  # largest crank-angle prediction error [rad]
    n_sat: int  # intervals re-integrated with the saturating inverter
    ss_with: float  # sums of squares of the fluctuating downstream torque [N^2 m^2]
    ss_without: float
    n_ripple: int  # samples in those sums
    e_mech_prev: float  # stored mechanical energy at the last step end [J]


class DynamicStepper:
    """The dynamic EECVT advanced one cycle step at a time (the state persists).

    :func:`run_dynamic` drives one over a whole cycle; :meth:`step` is the per-step API for
    callers that decide the engine command step by step (e.g. an environment).

    Parameters
    ----------
    vehicle
        Vehicle parameters.
    config
        :class:`DynamicConfig`.
    soc_initial
        Initial SOC [-] (the vehicle's when None).
    speed_initial_mps
        Initial vehicle speed [m/s].
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        config: DynamicConfig | None = None,
        soc_initial: float | None = None,
        speed_initial_mps: float = 0.0,
    ) -> None:
        cfg = DynamicConfig() if config is None else config
        soc0 = float(vehicle.soc_initial if soc_initial is None else soc_initial)
        check_range("soc_initial", soc0, vehicle.battery.soc_min, vehicle.battery.soc_max)
        check_range("speed_initial_mps", speed_initial_mps, 0.0, 100.0)
        v = vehicle
        eng, ma, mb, bp, body = v.engine, v.machine_a, v.machine_b, v.battery, v.body
        ctl = v.controller
        lm = LinearModel(v, cfg)
        tor = lm.tor
        # The quasi-static step only limits engine commands here; this model carries the
        # ripple itself, so the quasi-static booking of its mean loss stays off.
        pt = EECVT(v.replace(ripple_cancellation_loss=False))
        h = cfg.dt_mech_s
        dtc = cfg.dt_control_s
        n_sub = round(dtc / h)
        tk = np.arange(n_sub + 1) * h  # fine sample times inside an interval
        tk_x = np.arange(-1, n_sub + 2) * h
        frac = tk / dtc
        hm = np.array(
            [2 * frac**3 - 3 * frac**2 + 1, frac**3 - 2 * frac**2 + frac, 3 * frac**2 - 2 * frac**3,
             frac**3 - frac**2]
        )  # fmt: skip
        wts = np.full(n_sub + 1, h)
        wts[0] = wts[-1] = 0.5 * h  # trapezoid weights
        kt_a, kt_b = lm.kt_a, lm.kt_b
        pa, pb = 0.5 * ma.poles, 0.5 * mb.poles
        ratio = tor.ratio
        k2, k3 = tor.k[1], tor.k[2]
        c3 = tor.c[2]
        # k2 d2 = F - I_AS d2'' ~ F - (I_AS/k2) F'' for the ripple F reaching A's stator.
        comp_gain = -tor.i_as / k2 if (cfg.cancel_ripple and cfg.shaft_compensation) else 0.0
        held = 1.0 if cfg.a_reacts_ripple else 0.0
        cancel = held if cfg.cancel_ripple else 0.0
        order = engine_model.firing_order(eng)

        # Controller constants.
        j_side = tor.i_e + tor.i_ar
        kp_g = j_side * cfg.governor_bandwidth_rad_s
        ki_g = kp_g * cfg.governor_bandwidth_rad_s / 4.0
        t_cap = ctl.torque_capacity_nm
        kp_d, ki_d = ctl.driver_kp_s_per_m, ctl.driver_ki_per_m

        # State: the N_ROWS copies (the model, B without cancellation, no ripple).
        x = np.zeros((N_ROWS, N_STATE))
        x[:, W_D] = speed_initial_mps / ratio
        x[:, W_AS] = x[:, W_B] = x[:, W_D]
        # Pre-charge the B integrator so its current starts at zero without a transient.
        x[:, IB + 3] = pb * mb.flux_linkage_wb * x[0, W_B] / lm.gains_b.ki_ohm_per_s
        x[:, IA + 3] = -pa * ma.flux_linkage_wb * x[0, W_D] / lm.gains_a.ki_ohm_per_s
        locked = speed_initial_mps <= 0.0
        soc = soc0
        v_bus = float(battery_model.ocv_v(bp, soc))
        drv_int = 0.0
        gov_int = 0.0
        w_ref = 0.0
        w_ref_rate = 0.0  # slope of the speed ramp over the last interval [rad/s^2]
        w_e_prev = 0.0
        w_hist = np.zeros(2 * n_sub + 1)  # crank speed over the last two intervals
        t_mean = 0.0
        running = False
        ta_prev = tb_prev = 0.0
        da_prev = db_prev = 0.0
        brk_prev = dbrk_prev = 0.0
        worst_theta = 0.0
        n_sat = 0

        ss_with = ss_without = 0.0
        n_ripple = 0
        win = cfg.detail_window_s
        e_mech_prev = _mechanical_energy(tor, x[0])
        self.cfg = cfg
        self.v = v
        self.eng = eng
        self.ma = ma
        self.mb = mb
        self.bp = bp
        self.body = body
        self.lm = lm
        self.tor = tor
        self.h = h
        self.dtc = dtc
        self.n_sub = n_sub
        self.tk = tk
        self.tk_x = tk_x
        self.frac = frac
        self.hm = hm
        self.wts = wts
        self.kt_a = kt_a
        self.kt_b = kt_b
        self.pa = pa
        self.pb = pb
        self.ratio = ratio
        self.k3 = k3
        self.c3 = c3
        self.comp_gain = comp_gain
        self.held = held
        self.cancel = cancel
        self.order = order
        self.j_side = j_side
        self.kp_g = kp_g
        self.ki_g = ki_g
        self.t_cap = t_cap
        self.kp_d = kp_d
        self.ki_d = ki_d
        self.win = win
        self.state = StepperState(
            x=x,
            locked=locked,
            soc=soc,
            v_bus=v_bus,
            drv_int=drv_int,
            gov_int=gov_int,
            w_ref=w_ref,
            w_ref_rate=w_ref_rate,
            w_e_prev=w_e_prev,
            w_hist=w_hist,
            t_mean=t_mean,
            running=running,
            ta_prev=ta_prev,
            tb_prev=tb_prev,
            da_prev=da_prev,
            db_prev=db_prev,
            brk_prev=brk_prev,
            dbrk_prev=dbrk_prev,
            worst_theta=worst_theta,
            n_sat=n_sat,
            ss_with=ss_with,
            ss_without=ss_without,
            n_ripple=n_ripple,
            e_mech_prev=e_mech_prev,
        )
        self.pt = pt

    @property
    def speed_mps(self) -> float:
        """Vehicle speed now [m/s] (the downstream shaft's)."""
        return float(self.state.x[0, W_D]) * self.ratio

    @property
    def soc(self) -> float:
        """SOC now [-]."""
        return float(self.state.soc)

    def resolve_engine_command(
        self,
        speed_end_mps: float,
        dt_s: float,
        engine_on: bool,
        engine_speed_rad_s: float,
        engine_torque_nm: float,
        grade: float = 0.0,
    ) -> tuple[bool, float, float, int]:
        """The engine point the powertrain's limits allow for a command over the next step.

        The quasi-static step (:meth:`hevgym.powertrain.eecvt.EECVT.step`) from the present
        speed and SOC to ``speed_end_mps`` applies the engine envelope (Eq. 5.3), A's torque
        cap and the battery's charge window, exactly as the engine schedule of a quasi-static
        run records them. Returns (on, speed [rad/s], torque [N·m], the step's limit flags).
        """
        d = self.pt.demand(self.speed_mps, float(speed_end_mps), float(dt_s), float(grade))
        r = self.pt.step(
            d, self.state.soc, bool(engine_on), float(engine_speed_rad_s), float(engine_torque_nm),
            float(dt_s),
        )  # fmt: skip
        return (
            bool(r.engine_on), float(r.engine_speed_rad_s), float(r.engine_torque_nm),
            int(r.flags),
        )  # fmt: skip

    def step(
        self,
        speed_start_mps: float,
        speed_end_mps: float,
        dt_s: float,
        engine_on: bool,
        engine_speed_rad_s: float,
        engine_torque_nm: float,
        grade: float = 0.0,
        resolve: bool = False,
    ) -> dict[str, float]:
        """Drive one step of the trace (linear in time) under an engine command.

        ``dt_s`` must be a multiple of ``config.dt_control_s``. With ``resolve`` the command
        is first limited as :meth:`resolve_engine_command` does (for a raw command, e.g. an
        agent's action); a replayed schedule is already limited. Returns the step's signals
        under the :class:`hevgym.powertrain.eecvt.StepResult` names (energies over the
        step, SOC and speed at its end; ``flags`` holds the engine limits applied) plus
        ``ripple_rms_nm`` where measured.
        """
        n = round(float(dt_s) / self.dtc)
        if n < 1 or abs(n * self.dtc - float(dt_s)) > 1e-9:
            raise ConfigError(f"dt_s={dt_s!r} must be a multiple of dt_control_s={self.dtc:g}")
        flags = 0
        if resolve:
            engine_on, engine_speed_rad_s, engine_torque_nm, qs_flags = self.resolve_engine_command(
                speed_end_mps, dt_s, engine_on, engine_speed_rad_s, engine_torque_nm, grade
            )
            flags = qs_flags & ENGINE_LIMIT_FLAGS
        v_ref = np.maximum(np.linspace(float(speed_start_mps), float(speed_end_mps), n + 1), 0.0)
        dem = self.pt.demand(v_ref[:-1], v_ref[1:], self.dtc, grade)
        t_ff = np.asarray(dem.shaft_torque_nm, dtype=float)
        o, _, _ = self.advance(
            v_ref, t_ff, dt_s, grade, engine_on, engine_speed_rad_s, engine_torque_nm,
            float(speed_end_mps),
        )  # fmt: skip
        o["flags"] = flags
        return o

    def advance(
        self,
        v_ref: np.ndarray,
        t_ff: np.ndarray,
        dt_s: float,
        grade: float,
        engine_on: bool,
        engine_speed: float,
        engine_torque: float,
        speed_ref_end: float,
        t_start: float = 0.0,
        boost: tuple[Callable[[float, float], bool], float, float] | None = None,
    ) -> tuple[dict[str, float], dict[str, np.ndarray], list[np.ndarray]]:
        """Advance one cycle step of ``len(t_ff)`` controller intervals.

        ``v_ref`` holds the reference speed at the ``len(t_ff) + 1`` controller instants,
        ``t_ff`` the trace's feed-forward shaft torque per interval. ``boost`` =
        ``(calls_for_boost(speed, request), speed, torque)``: while the engine is off, the
        rule is asked at every controller interval with the vehicle's speed and the driver's
        request; once it answers true the engine is started for the point given (the
        multi-state controller's boost, Table 3.4) and ``o["boosted"]`` is 1. Returns the
        step's signals (StepResult names), per-interval records (interval-end values) and the
        detail rows inside ``config.detail_window_s``.
        """
        cfg = self.cfg
        v = self.v
        eng = self.eng
        ma = self.ma
        mb = self.mb
        bp = self.bp
        body = self.body
        lm = self.lm
        tor = self.tor
        h = self.h
        dtc = self.dtc
        n_sub = self.n_sub
        tk = self.tk
        tk_x = self.tk_x
        frac = self.frac
        hm = self.hm
        wts = self.wts
        kt_a = self.kt_a
        kt_b = self.kt_b
        pa = self.pa
        pb = self.pb
        ratio = self.ratio
        k3 = self.k3
        c3 = self.c3
        comp_gain = self.comp_gain
        held = self.held
        cancel = self.cancel
        order = self.order
        j_side = self.j_side
        kp_g = self.kp_g
        ki_g = self.ki_g
        t_cap = self.t_cap
        kp_d = self.kp_d
        ki_d = self.ki_d
        win = self.win
        st = self.state
        nj = len(t_ff)
        rec = {f: np.zeros(nj) for f in TRACE_SIGNALS}
        detail_rows: list[np.ndarray] = []
        xs = np.empty((nj, n_sub + 1, N_STATE))
        te_s = np.empty((nj, n_sub + 1))  # engine torque samples
        tm_s = np.empty((nj, n_sub + 1))  # mean engine torque samples (fuel)
        fuel_on = np.zeros(nj, dtype=bool)
        t_ext = np.zeros(nj)
        t_brk_a = np.zeros((nj, n_sub + 1))
        eta_a = np.ones(nj)
        f_roll = np.zeros(nj)
        f_aero = np.zeros(nj)
        f_grade = np.zeros(nj)
        td0 = np.empty((nj, n_sub + 1))
        td1 = np.empty((nj, n_sub + 1))
        td2 = np.empty((nj, n_sub + 1))
        brake_extra = 0.0
        steady = True
        req_sum = err_max = 0.0
        # B's torque window, evaluated at the step's start speed and at the trace's end
        # speed and interpolated in time (a window that jumps would jolt the shafts).
        wd_pair = np.array([float(st.x[0, W_D]), speed_ref_end / ratio])
        wa_pair = float(st.x[0, W_E]) - wd_pair
        lo_pair, hi_pair = _b_window(v, wd_pair, wa_pair, float(engine_torque), st.soc, st.v_bus)
        a_env = float(machine_model.max_torque_nm(ma, wa_pair[0]))
        on_k, w_k, tq_k = bool(engine_on), float(engine_speed), float(engine_torque)
        boosted = False
        for jj in range(nj):
            x0 = st.x[0]
            wd = float(x0[W_D])
            speed = wd * ratio
            # Parking brake: hold a stopped vehicle while the trace is stopped.
            if st.locked and v_ref[jj + 1] > 0.0:
                st.locked = False
            if not st.locked and v_ref[jj] <= 0.0 and v_ref[jj + 1] <= 0.0 and speed < 0.05:
                brake_extra += _stop_downstream(tor, st.x)
                st.locked = True
                wd = speed = 0.0
            # Driver (Eq. 3.27-3.29) with the trace's feed-forward.
            err = float(v_ref[jj]) - speed
            u_fb = kp_d * err + ki_d * (st.drv_int + err * dtc)
            if -1.0 < u_fb < 1.0:
                st.drv_int += err * dtc
            u_fb = min(max(u_fb, -1.0), 1.0)
            t_dr = 0.0 if st.locked else float(t_ff[jj]) + t_cap * u_fb
            req_sum += t_dr
            err_max = max(err_max, abs(err))
            if boost is not None and not on_k and not st.locked and boost[0](speed, t_dr):
                # The driver's request calls for boost: start the engine for the rest of the
                # step; B's window and A's envelope follow the new engine point.
                on_k, w_k, tq_k = True, float(boost[1]), float(boost[2])
                boosted = True
                wa_pair = w_k - wd_pair
                lo_pair, hi_pair = _b_window(v, wd_pair, wa_pair, tq_k, st.soc, st.v_bus)
                a_env = float(machine_model.max_torque_nm(ma, wa_pair[0]))
            # Engine state machine (start by A, fuel once at speed, stop by A).
            w_e = float(x0[W_E])
            w_target = w_k if on_k else 0.0
            # The speed ramp (start and stop) asks A for at most START_TORQUE_SHARE of its
            # envelope as the inertia torque, leaving the rest to the governor's feedback: a
            # ramp A cannot follow would saturate it and wind the governor up (overshoot).
            ramp = min(cfg.engine_start_accel_rad_s2, START_TORQUE_SHARE * a_env / j_side)
            step_w = ramp * dtc
            if st.w_ref < w_target:
                w_ref_new = min(st.w_ref + step_w, w_target)
            else:
                w_ref_new = max(st.w_ref - step_w, w_target)
            if on_k and abs(w_ref_new - w_k) < 1e-9 and w_e > 0.95 * w_k:
                st.running = True
            t_target = tq_k if (on_k and st.running) else 0.0
            step_t = cfg.engine_torque_rate_nm_s * dtc
            t_mean_new = (
                min(st.t_mean + step_t, t_target)
                if st.t_mean < t_target
                else max(st.t_mean - step_t, t_target)
            )
            if not on_k and t_mean_new <= 0.0:
                st.running = False
            if not (on_k and st.running and st.t_mean == tq_k and t_mean_new == tq_k):
                steady = False
            # Speed governor through A (Section 3.3.1: T_A = -T_E in the steady state).
            # The governor sees the crank speed averaged over one firing period (the last
            # samples), so the firing-frequency wobble is not aliased into A's command.
            # The average lags the present by half its window: on a ramp it is compared with
            # the reference as it was at the window's centre.
            if w_e > 1.0:
                n_avg = min(max(round(2.0 * np.pi / (order * w_e * h)), 1), st.w_hist.size)
                w_gov = float(np.mean(st.w_hist[-n_avg:]))
                lag = 0.5 * (n_avg - 1) * h
            else:
                w_gov, lag = w_e, 0.0
            err_w = st.w_ref - st.w_ref_rate * lag - w_gov
            t_ff_gov = j_side * (w_ref_new - st.w_ref) / dtc - t_mean_new
            ta_raw = t_ff_gov + kp_g * err_w + ki_g * (st.gov_int + err_w * dtc)
            # Conditional integration (anti-windup): not while A saturates in the error's
            # direction.
            if not ((ta_raw >= a_env and err_w > 0.0) or (ta_raw <= -a_env and err_w < 0.0)):
                st.gov_int += err_w * dtc
            ta_new = min(max(t_ff_gov + kp_g * err_w + ki_g * st.gov_int, -a_env), a_env)
            # B: the downstream torque request plus A's stator torque (Eq. 3.7).
            tb_req = t_dr + ta_new
            f_win = (jj + 1) / nj
            b_lo = float(lo_pair[0] + (lo_pair[1] - lo_pair[0]) * f_win)
            b_hi = float(hi_pair[0] + (hi_pair[1] - hi_pair[0]) * f_win)
            t_brk = 0.0
            if not st.locked and tb_req < b_lo:
                t_brk = (b_lo - tb_req) if wd > 0.0 else 0.0
                tb_req = b_lo
            tb_new = min(max(tb_req, b_lo), b_hi)
            if st.locked:
                # The parking brake takes over A's stator reaction, as in EECVT.step; B hands
                # it over at a limited rate (a torque step would ring the shafts).
                step_b = cfg.brake_handover_rate_nm_s * dtc
                tb_new = min(max(0.0, st.tb_prev - step_b), st.tb_prev + step_b)
            mode = MODE_LOCKED if st.locked else (MODE_DRIVE if t_dr >= 0.0 else MODE_REGEN)
            eta = tor.eta_eff(mode)
            if st.locked:
                fr = fa = fg = 0.0
                load = 0.0
            else:
                rl = road_model.road_load(body, v.mass_kg, speed, grade)
                fr, fa, fg = float(rl.rolling_n), float(rl.aero_n), float(rl.grade_n)
                load = (fr + fa + fg) * ratio / eta
            # Fine inputs: engine torque with ripple, current commands with feed-forward.
            tm = st.t_mean + (t_mean_new - st.t_mean) * frac
            # Crank angle over the interval, extrapolated from the measured speed and the
            # last interval's acceleration.
            alpha = (w_e - st.w_e_prev) / dtc
            theta = float(x0[TH_E]) + w_e * tk + 0.5 * alpha * tk * tk
            st.w_e_prev = w_e
            if st.running or st.t_mean > 0.0 or t_mean_new > 0.0:
                # One call on the grid extended by a sample each side gives r and d2r/dt2.
                tm_x = np.concatenate([[tm[0]], tm, [tm[-1]]])
                th_x = float(x0[TH_E]) + w_e * tk_x + 0.5 * alpha * tk_x * tk_x
                rip_x = engine_model.torque_ripple_nm(eng, tm_x, th_x)
                rip = rip_x[1:-1]
                comp = comp_gain * (rip_x[2:] - 2.0 * rip + rip_x[:-2]) / (h * h)
            else:
                rip = np.zeros(n_sub + 1)
                comp = 0.0
            # C1 (cubic Hermite) hold of the slow commands: a ramp with kinks every interval
            # would ring the shafts.
            ta = _hermite(hm, st.ta_prev, st.da_prev, ta_new)
            tb = _hermite(hm, st.tb_prev, st.db_prev, tb_new)
            u0 = np.empty((n_sub + 1, N_FOH))
            u0[:, 3] = _hermite(hm, st.brk_prev, st.dbrk_prev, t_brk)
            np.maximum(u0[:, 3], 0.0, out=u0[:, 3])  # a brake cannot drive
            if st.locked:
                u0[:, 3] = 0.0
            u0[:, 0] = tm + rip
            u0[:, 1] = (ta - held * rip) / kt_a
            u0[:, 2] = (tb - cancel * (rip + comp)) / kt_b
            u1 = u0.copy()
            # The reference copy: A passes the ripple on, B does not cancel it.
            u1[:, 1] = (ta - rip) / kt_a
            u1[:, 2] = tb / kt_b
            # The ripple-free copy: the same slow commands without any ripple.
            u2 = u1.copy()
            u2[:, 0] = tm
            u2[:, 1] = ta / kt_a
            we_a = pa * float(x0[W_AR] - x0[W_AS])
            we_b = pb * float(x0[W_B])
            _, g0t, g1t, gc, powers = lm.discrete(we_a, we_b, mode)
            uu = np.stack([u0, u1, u2])
            g = uu[:, :-1] @ g0t + (uu[:, 1:] - uu[:, :-1]) @ g1t + load * gc
            xx = lm.propagate(st.x, g, powers)
            # Saturation check on the PI output (row 0), exact with the duty cycles.
            sat = False
            rv = st.v_bus / foc.SQRT3
            for off, gains, col, pp in ((IA, lm.gains_a, 1, pa), (IB, lm.gains_b, 2, pb)):
                vd, vq = foc.rotor_voltage_command(
                    gains, xx[0, :, off], xx[0, :, off + 1], xx[0, :, off + 2],
                    xx[0, :, off + 3], u0[:, col],
                )  # fmt: skip
                if np.max(vd * vd + vq * vq) > rv * rv:
                    th_e = pp * (xx[0, :, TH_A] if off == IA else xx[0, :, TH_B])
                    _, _, s = foc.applied_rotor_voltage(vd, vq, th_e, st.v_bus)
                    sat = sat or bool(np.any(s))
            if sat:
                st.n_sat += 1
                xx = _saturated_interval(lm, st.x, uu, load, mode, we_a, we_b, st.v_bus, cfg)
            st.x = xx[:, -1].copy()
            # Downstream may not roll backwards under the brakes.
            if not st.locked and st.x[0, W_D] < 0.0 and t_brk > 0.0:
                brake_extra += _stop_downstream(tor, st.x)
            if st.running:  # the ripple is evaluated at the extrapolated crank angle
                pred_err = float(np.max(np.abs(xx[0, :, TH_E] - theta)))
                st.worst_theta = max(st.worst_theta, pred_err)
            # Keep the angles small (ripple and Park transforms are periodic in them).
            for idx, period in ((TH_E, 4.0 * np.pi), (TH_A, 2.0 * np.pi), (TH_B, 2.0 * np.pi)):
                shift = math.floor(st.x[0, idx] / period) * period
                st.x[:, idx] -= shift
            # Record.
            xs[jj] = xx[0]
            st.w_hist[:n_sub] = st.w_hist[n_sub:-1]
            st.w_hist[n_sub:] = xx[0, :, W_E]
            te_s[jj] = u0[:, 0]
            tm_s[jj] = tm
            fuel_on[jj] = st.running
            t_ext[jj] = load
            t_brk_a[jj] = u0[:, 3]
            eta_a[jj] = eta
            f_roll[jj], f_aero[jj], f_grade[jj] = fr, fa, fg
            td0[jj] = k3 * xx[0, :, D3] + c3 * (xx[0, :, W_B] - xx[0, :, W_D])
            td1[jj] = k3 * xx[1, :, D3] + c3 * (xx[1, :, W_B] - xx[1, :, W_D])
            td2[jj] = k3 * xx[2, :, D3] + c3 * (xx[2, :, W_B] - xx[2, :, W_D])
            rec["time_s"][jj] = t_start + dtc * (jj + 1)
            rec["b_torque_nm"][jj] = kt_b * xx[0, -1, IB + 1]
            rec["b_torque_no_cancel_nm"][jj] = kt_b * xx[1, -1, IB + 1]
            rec["a_torque_nm"][jj] = kt_a * xx[0, -1, IA + 1]
            rec["engine_torque_nm"][jj] = u0[-1, 0]
            rec["output_torque_nm"][jj] = td0[jj, -1]
            rec["output_torque_no_cancel_nm"][jj] = td1[jj, -1]
            t0_int = t_start + dtc * jj
            if win is not None and t0_int + dtc > win[0] and t0_int < win[1]:
                detail_rows.append(
                    np.column_stack(
                        [(t_start + dtc * jj) + tk, u0[:, 0], kt_a * xx[0, :, IA + 1],
                         kt_b * xx[0, :, IB + 1], td0[jj], kt_b * xx[1, :, IB + 1], td1[jj]]
                    )
                )  # fmt: skip
            st.da_prev, st.db_prev = ta_new - st.ta_prev, tb_new - st.tb_prev
            st.dbrk_prev, st.brk_prev = t_brk - st.brk_prev, t_brk
            st.w_ref_rate = (w_ref_new - st.w_ref) / dtc
            st.ta_prev, st.tb_prev, st.t_mean, st.w_ref = ta_new, tb_new, t_mean_new, w_ref_new

        # --- bookkeeping of the cycle step (vectorised over its fine samples) -------------
        w_e_s = xs[:, :, W_E]
        w_a_s = xs[:, :, W_AR] - xs[:, :, W_AS]
        w_b_s = xs[:, :, W_B]
        w_d_s = xs[:, :, W_D]
        ta_s = kt_a * xs[:, :, IA + 1]
        tb_s = kt_b * xs[:, :, IB + 1]
        pba = foc.bus_power_w(ma, xs[:, :, IA], xs[:, :, IA + 1], w_a_s)
        pbb = foc.bus_power_w(mb, xs[:, :, IB], xs[:, :, IB + 1], w_b_s)
        p_bus = pba + pbb + v.accessory_power_w
        batt = battery_model.solve(bp, st.soc, p_bus)
        fuel_rate = np.where(fuel_on[:, None], engine_model.fuel_rate_kg_s(eng, tm_s, w_e_s), 0.0)
        dur = float(dt_s)

        def integ(p):
            return float(np.sum(p * wts))

        e_fuel = integ(fuel_rate) * eng.fuel_lhv_j_per_kg
        e_engine = integ(te_s * w_e_s)
        e_ma = integ(ta_s * w_a_s)
        e_mb = integ(tb_s * w_b_s)
        e_pba = integ(pba)
        e_pbb = integ(pbb)
        e_batt = integ(batt.chemical_power_w)
        charge = integ(batt.current_a)
        speed_s = w_d_s * ratio
        e_roll = integ(f_roll[:, None] * speed_s)
        e_aero = integ(f_aero[:, None] * speed_s)
        e_grade = integ(f_grade[:, None] * speed_s)
        t_d_s = k3 * xs[:, :, D3] + c3 * (w_b_s - w_d_s)
        e_fd = integ((1.0 - eta_a[:, None]) * (t_d_s - t_brk_a) * w_d_s)
        c1, c2, _ = tor.c
        e_damp = integ(
            c1 * (w_e_s - xs[:, :, W_AR]) ** 2
            + c2 * (xs[:, :, W_AS] - w_b_s) ** 2
            + c3 * (w_b_s - w_d_s) ** 2
        )
        e_brk = integ(t_brk_a * w_d_s) + brake_extra
        e_mech = _mechanical_energy(tor, st.x[0])
        soc_new = st.soc - charge / bp.capacity_c
        o: dict[str, float] = {}
        o["speed_mps"] = float(st.x[0, W_D]) * ratio
        o["speed_ref_mps"] = speed_ref_end
        o["speed_error_mps"] = o["speed_ref_mps"] - o["speed_mps"]
        o["accel_mps2"] = (o["speed_mps"] - float(xs[0, 0, W_D]) * ratio) / dur
        o["distance_m"] = integ(speed_s)
        o["power_demand_w"] = integ((t_d_s - t_brk_a) * w_d_s) / dur
        o["engine_on"] = float(np.any(fuel_on))
        o["engine_speed_rad_s"] = integ(w_e_s) / dur
        o["engine_torque_nm"] = integ(te_s) / dur
        o["engine_power_w"] = e_engine / dur
        o["fuel_g"] = 1e3 * integ(fuel_rate)
        o["fuel_rate_g_s"] = o["fuel_g"] / dur
        o["a_speed_rad_s"] = integ(w_a_s) / dur
        o["a_torque_nm"] = integ(ta_s) / dur
        o["a_mech_power_w"] = e_ma / dur
        o["a_elec_power_w"] = e_pba / dur
        o["b_speed_rad_s"] = integ(w_b_s) / dur
        o["b_torque_nm"] = integ(tb_s) / dur
        o["b_mech_power_w"] = e_mb / dur
        o["b_elec_power_w"] = e_pbb / dur
        o["brake_torque_nm"] = float(np.mean(t_brk_a))
        o["brake_power_w"] = e_brk / dur
        o["battery_power_w"] = integ(p_bus) / dur
        o["battery_current_a"] = charge / dur
        o["battery_voltage_v"] = integ(batt.terminal_voltage_v) / dur
        o["soc"] = soc_new
        o["flags"] = 0
        o["boosted"] = float(boosted)
        o["engine_command_on"] = float(on_k)
        o["engine_command_speed_rad_s"] = w_k
        o["engine_command_torque_nm"] = tq_k
        o["request_nm"] = req_sum / nj
        u_req = min(max(o["request_nm"] / t_cap, -1.0), 1.0)  # Eq. 3.27-3.29 read back
        o["throttle"] = max(u_req, 0.0)
        o["brake"] = max(-u_req, 0.0)
        o["speed_error_max_mps"] = max(err_max, abs(o["speed_error_mps"]))
        o["output_torque_nm"] = integ(t_d_s) / dur
        o["energy_fuel_j"] = e_fuel
        o["energy_battery_j"] = e_batt
        o["energy_aero_j"] = e_aero
        o["energy_rolling_j"] = e_roll
        o["energy_grade_j"] = e_grade
        o["energy_kinetic_j"] = e_mech - st.e_mech_prev
        o["energy_friction_brake_j"] = e_brk
        o["energy_engine_loss_j"] = e_fuel - e_engine
        o["energy_machine_a_loss_j"] = e_pba - e_ma
        o["energy_machine_b_loss_j"] = e_pbb - e_mb
        o["energy_battery_loss_j"] = integ(batt.loss_w)
        o["energy_final_drive_loss_j"] = e_fd + e_damp
        o["energy_accessory_j"] = v.accessory_power_w * dur
        st.e_mech_prev = e_mech
        st.soc = soc_new
        st.v_bus = o["battery_voltage_v"]
        # Ripple metric over steps where the engine ran at its scheduled point throughout.
        if steady and on_k:
            period = 2.0 * np.pi / (order * max(w_k, 1.0))
            nwin = max(round(period / h), 2)
            for td, acc in ((td0 - td2, 0), (td1 - td2, 1)):
                sig = np.concatenate([td[:, :-1].ravel(), td[-1:, -1]])
                if sig.size <= 2 * nwin:
                    continue
                ma_ = np.convolve(sig, np.ones(nwin) / nwin, mode="valid")
                lo = nwin // 2
                fl = sig[lo : lo + ma_.size] - ma_
                if acc == 0:
                    st.ss_with += float(np.sum(fl * fl))
                    st.n_ripple += fl.size
                    o["ripple_rms_nm"] = math.sqrt(float(np.mean(fl * fl)))
                else:
                    st.ss_without += float(np.sum(fl * fl))
                    o["ripple_rms_no_cancel_nm"] = math.sqrt(float(np.mean(fl * fl)))

        return o, rec, detail_rows


def run_dynamic(
    vehicle: VehicleParams,
    cycle: DriveCycle,
    schedule: Schedule | None = None,
    *,
    controller: str = "replay",
    config: DynamicConfig | None = None,
    soc_initial: float | None = None,
) -> DynamicResult:
    """Simulate the dynamic EECVT over a drive cycle under an engine schedule or controller.

    Parameters
    ----------
    vehicle
        Vehicle parameters.
    cycle
        Drive cycle; every interval must be a multiple of ``config.dt_control_s``.
    schedule
        ``controller="replay"``: engine on/off and operating point per cycle interval. When
        None it is taken from a quasi-static run
        (:func:`hevgym.powertrain.dynamic_schedule.quasi_static_run`).
    controller
        ``"replay"``: follow ``schedule``. ``"rule"``: the multi-state controller of
        Section 3.3.2 (:class:`hevgym.controllers.rule_based.MultiStateController`) decides
        inside the dynamic loop, from the dynamic model's own state: at the start of each
        cycle step from the vehicle's speed and the driver's mean request over the last
        step (as the forward-facing quasi-static run does), at every controller interval
        whether the driver's request calls for boost, and after each step its SOC
        hysteresis from the dynamic SOC. The engine point is limited as
        :meth:`DynamicStepper.resolve_engine_command` describes. ``steps`` then also holds
        ``state`` and ``soc_mode``, and ``schedule`` the commands it gave.
    config
        Integration and control settings (:class:`DynamicConfig`).
    soc_initial
        Initial SOC [-] (the vehicle's when None).

    Returns
    -------
    DynamicResult
        Per-interval signals, the energy ledger and the ripple metrics.

    Examples
    --------
    >>> from hevgym import cycles
    >>> from hevgym.params import preset
    >>> from hevgym.powertrain.dynamic_schedule import quasi_static_run
    >>> veh, cyc = preset("sedan-ch3"), cycles.load("udds")
    >>> qs = quasi_static_run(veh, cyc)  # the engine schedule to replay
    >>> r = run_dynamic(veh, cyc, qs.schedule)  # about 30 s of CPU
    >>> r.torque_ripple_reduction > 0.995, r.ledger.residual_fraction < 1e-6
    (True, True)
    """
    start_wall = time.perf_counter()
    cfg = DynamicConfig() if config is None else config
    soc0 = float(vehicle.soc_initial if soc_initial is None else soc_initial)
    n_steps = cycle.n_steps
    if controller not in ("replay", "rule"):
        raise ConfigError(f"controller={controller!r} is not one of 'replay', 'rule'")
    if controller == "rule":
        if schedule is not None:
            raise ConfigError("controller='rule' decides the engine itself: give schedule=None")
        # Filled in as the controller decides.
        schedule = Schedule(np.zeros(n_steps, bool), np.zeros(n_steps), np.zeros(n_steps))
        rule = MultiStateController(vehicle)
        rule.reset(soc0)
    else:
        rule = None
        if schedule is None:
            schedule = quasi_static_run(vehicle, cycle, soc0).schedule
    for name, arr in zip(Schedule._fields, schedule, strict=True):
        if np.shape(arr) != (n_steps,):
            raise ConfigError(
                f"schedule.{name} has shape {np.shape(arr)}; the cycle has {n_steps} intervals"
            )
    dt_steps = np.diff(cycle.time_s)
    per_step = np.rint(dt_steps / cfg.dt_control_s).astype(int)
    if np.any(np.abs(per_step * cfg.dt_control_s - dt_steps) > 1e-9) or np.any(per_step < 1):
        raise ConfigError(
            f"cycle intervals must be multiples of dt_control_s={cfg.dt_control_s:g} s"
        )
    dtc = cfg.dt_control_s

    # Trace: the cycle's samples joined by straight lines (constant acceleration over each
    # cycle step, as the quasi-static step and the forward driver of hevgym.sim assume) at
    # every controller instant; feed-forward torque.
    n_int = int(per_step.sum())
    t_int = cycle.time_s[0] + dtc * np.arange(n_int + 1)
    # Times are rebuilt from step boundaries so non-uniform cycles stay aligned.
    bounds = np.concatenate([[0], np.cumsum(per_step)])
    for k in range(n_steps):
        t_int[bounds[k] : bounds[k + 1]] = cycle.time_s[k] + dtc * np.arange(per_step[k])
    t_int[-1] = cycle.time_s[-1]
    v_ref = np.maximum(np.interp(t_int, cycle.time_s, cycle.speed_mps), 0.0)
    stepper = DynamicStepper(vehicle, cfg, soc0, speed_initial_mps=float(v_ref[0]))
    step_of = np.repeat(np.arange(n_steps), per_step)
    grade_int = cycle.grade[step_of]
    dem = stepper.pt.demand(v_ref[:-1], v_ref[1:], dtc, grade_int)
    t_ff = np.asarray(dem.shaft_torque_nm, dtype=float)
    sched_on = np.asarray(schedule.engine_on, dtype=bool)
    sched_w = np.asarray(schedule.engine_speed_rad_s, dtype=float)
    sched_t = np.asarray(schedule.engine_torque_nm, dtype=float)

    out = {f: np.zeros(n_steps) for f in STEP_SIGNALS}
    trace: dict[str, np.ndarray] = {f: np.zeros(n_int) for f in TRACE_SIGNALS}
    trace["soc_initial"] = np.array([soc0])
    step_rms = np.full((2, n_steps), np.nan)
    detail_rows: list[np.ndarray] = []
    if rule is not None:
        out["state"] = np.zeros(n_steps, dtype=int)
        out["soc_mode"] = np.zeros(n_steps, dtype=int)
        request = 0.0
    for k in range(n_steps):
        a, b = bounds[k], bounds[k + 1]
        boost = None
        dt_k, grade_k, v_end = float(dt_steps[k]), float(cycle.grade[k]), float(v_ref[b])
        if rule is not None:
            mode = rule.mode
            state, on, w, t = rule.decide(stepper.speed_mps, request)
            if on:
                on, w, t, _ = stepper.resolve_engine_command(v_end, dt_k, on, w, t, grade_k)
            if mode == MODE_NORMAL and state != BOOST:
                _, w_b, t_b = rule.engine_command(BOOST)
                _, w_b, t_b, _ = stepper.resolve_engine_command(
                    v_end, dt_k, True, float(w_b), float(t_b), grade_k
                )
                boost = (rule.calls_for_boost, w_b, t_b)
        else:
            on, w, t = bool(sched_on[k]), float(sched_w[k]), float(sched_t[k])
        o, rec, rows = stepper.advance(
            v_ref[a : b + 1], t_ff[a:b], dt_k, grade_k, on, w, t,
            float(cycle.speed_mps[k + 1]), t_start=float(cycle.time_s[k]), boost=boost,
        )  # fmt: skip
        if rule is not None:
            out["state"][k] = BOOST if o["boosted"] else state
            out["soc_mode"][k] = mode
            sched_on[k] = bool(o["engine_command_on"])
            sched_w[k] = o["engine_command_speed_rad_s"]
            sched_t[k] = o["engine_command_torque_nm"]
            request = o["request_nm"]
            rule.observe_soc(o["soc"])
        for f in STEP_SIGNALS:
            out[f][k] = o[f]
        step_rms[0, k] = o.get("ripple_rms_nm", np.nan)
        step_rms[1, k] = o.get("ripple_rms_no_cancel_nm", np.nan)
        for f, arr in rec.items():
            trace[f][a:b] = arr
        detail_rows.extend(rows)

    trace["ripple_rms_step_nm"] = step_rms[0]
    trace["ripple_rms_step_no_cancel_nm"] = step_rms[1]
    st = stepper.state
    n_ripple = st.n_ripple
    rms_with = math.sqrt(st.ss_with / n_ripple) if n_ripple else 0.0
    rms_without = math.sqrt(st.ss_without / n_ripple) if n_ripple else 0.0
    reduction = 1.0 - rms_with / rms_without if rms_without > 0 else float("nan")
    terms = {
        name[len("energy_") : -len("_j")]: out[name] for name in out if name.startswith("energy_")
    }
    ledger = EnergyLedger.from_terms(terms)
    detail = {}
    win = cfg.detail_window_s
    if detail_rows and win is not None:
        d = np.concatenate(detail_rows)
        keep = (d[:, 0] >= win[0]) & (d[:, 0] <= win[1])
        detail = {n: d[keep, i] for i, n in enumerate(DETAIL_SIGNALS)}
    out["engine_on"] = out["engine_on"].astype(bool)
    out["flags"] = out["flags"].astype(np.int64)
    return DynamicResult(
        time_s=cycle.time_s[1:].copy(),
        steps=out,
        ledger=ledger,
        torque_ripple_reduction=float(reduction),
        ripple_rms_with_nm=rms_with,
        ripple_rms_without_nm=rms_without,
        n_saturated_intervals=st.n_sat,
        crank_angle_prediction_error_rad=st.worst_theta,
        wall_s=time.perf_counter() - start_wall,
        trace=trace,
        detail=detail,
        schedule=schedule,
        config=cfg,
    )


def _hermite(hm: np.ndarray, prev: float, slope: float, new: float) -> np.ndarray:
    """C1 cubic Hermite hold of a command across one controller interval.

    From ``prev`` (leaving with the last interval's increment ``slope``) to ``new``
    (arriving with the increment ``new - prev``), at the fine samples weighted by ``hm``.
    """
    return hm[0] * prev + hm[1] * slope + hm[2] * new + hm[3] * (new - prev)


def _stop_downstream(tor: Torsional, x: np.ndarray) -> float:
    """Bring the downstream shaft to rest (the brake locks) without jolting the shafts.

    The speed of the final-drive input is removed from every inertia on the downstream
    shaft (A's stator, B's rotor, the vehicle), so no shaft's twist rate jumps. Returns the
    mechanical energy taken out (row 0), which the friction brake dissipated [J].
    """
    before = _mechanical_energy(tor, x[0])
    wd = x[:, W_D].copy()
    for idx in (W_AS, W_B, W_D):
        x[:, idx] -= wd
    return before - _mechanical_energy(tor, x[0])


def _b_window(v: VehicleParams, w_d, w_a, engine_torque_nm: float, soc: float, v_bus: float):
    """B's torque bounds (lo, hi) [N·m] at shaft speeds ``w_d`` (arrays).

    The envelope (:func:`hevgym.physics.machine.max_torque_nm`), the hexagon limit with
    i_d = 0 (:func:`hevgym.powertrain.foc.voltage_limited_torque_nm`) and, on the
    generating side, the battery's charge-power window less A's electrical power, inverted
    as in :meth:`hevgym.powertrain.eecvt.EECVT.step` (beyond B's maximum-regeneration torque
    the friction brakes take the rest).
    """
    mb = v.machine_b
    env = machine_model.max_torque_nm(mb, w_d)
    v_lo, v_hi = foc.voltage_limited_torque_nm(mb, w_d, v_bus)
    _p_dis, p_chg = battery_model.power_limits_w(v.battery, soc)
    p_ea = machine_model.electrical_power_w(v.machine_a, -engine_torque_nm, w_a)
    budget_lo = -p_chg - p_ea - v.accessory_power_w
    idle_b = machine_model.electrical_power_w(mb, 0.0, w_d)
    t_lo_batt = machine_model.torque_for_electrical_power(mb, budget_lo, w_d, budget_lo > idle_b)
    lo = np.maximum(np.maximum(-env, v_lo), t_lo_batt)
    hi = np.minimum(env, v_hi)
    return lo, np.maximum(hi, lo)


def _saturated_interval(lm: LinearModel, x, uu, load, mode, we_a, we_b, v_bus, cfg):
    """Re-integrate one controller interval with the saturating averaged inverter.

    Sub-steps of ``dt_mech_s / saturation_substeps`` (about 20 us, a PWM half-period) with
    the PI outputs held over each; the applied voltage comes from
    :func:`hevgym.powertrain.foc.applied_rotor_voltage` (Eq. 3.9-3.16); the PI integrators
    do not integrate while their bridge saturates (anti-windup). The discrete loop gain
    ``k_p tau / L`` stays below 1.
    """
    rows, n_sub = uu.shape[0], uu.shape[1] - 1
    m = cfg.saturation_substeps
    tau = cfg.dt_mech_s / m
    phit, gt = lm.open_loop(we_a, we_b, mode, tau)
    v = lm.vehicle
    xx = np.empty((rows, n_sub + 1, N_STATE))
    xx[:, 0] = x
    xc = x.copy()
    # Both machines at once: columns (A, B) of the current, integrator and angle states.
    cd, cq, czd, czq = [IA, IB], [IA + 1, IB + 1], [IA + 2, IB + 2], [IA + 3, IB + 3]
    kp = np.array([lm.gains_a.kp_ohm, lm.gains_b.kp_ohm])
    ki = np.array([lm.gains_a.ki_ohm_per_s, lm.gains_b.ki_ohm_per_s])
    pole_pairs = np.array([0.5 * v.machine_a.poles, 0.5 * v.machine_b.poles])
    inp = np.empty((rows, 6))
    for i in range(n_sub):
        for s in range(m):
            f = s / m
            u = uu[:, i] + (uu[:, i + 1] - uu[:, i]) * f  # (rows, N_FOH)
            icmd = u[:, 1:3]  # i_q* of A and B, shape (rows, 2 machines)
            i_d, i_q = xc[:, cd], xc[:, cq]
            vd = -kp * i_d + ki * xc[:, czd]  # Eq. 3.18-3.19 PI, i_d* = 0
            vq = kp * (icmd - i_q) + ki * xc[:, czq]
            th = pole_pairs * xc[:, [TH_A, TH_B]]
            vd, vq, sat = foc.applied_rotor_voltage(vd, vq, th, v_bus)
            inp[:, 0] = u[:, 0]
            inp[:, 1], inp[:, 2] = vd[:, 0], vq[:, 0]
            inp[:, 3], inp[:, 4] = vd[:, 1], vq[:, 1]
            inp[:, 5] = load + u[:, 3]
            ok = ~sat  # anti-windup: integrate only while the bridge is not saturated
            zd = xc[:, czd] + np.where(ok, -i_d * tau, 0.0)
            zq = xc[:, czq] + np.where(ok, (icmd - i_q) * tau, 0.0)
            xc = xc @ phit + inp @ gt
            xc[:, czd], xc[:, czq] = zd, zq
        xx[:, i + 1] = xc
    return xx


# --- hevgym.simulate(..., fidelity="dynamic") ----------------------------------------------

_SIM_OPTIONS = ("driver_substep_s", "driver_capacity", "soc_tolerance", "shortfall")
ENGINE_SCHEDULES = ("rule", "replay")


def run_for_sim(spec: Any) -> Any:
    """Runner of :func:`hevgym.sim.simulate` for ``fidelity="dynamic"``.

    Option ``engine_schedule``: ``"rule"`` (default) runs the multi-state controller of
    Section 3.3.2 inside the dynamic loop (``run_dynamic(..., controller="rule")``);
    ``"replay"`` replays the engine decisions of the quasi-static rule-based run of the same
    :class:`hevgym.sim.SimSpec` (its on/off decisions, speeds and torques per step, and its
    ``state`` and ``soc_mode`` signals; ``mode`` and the quasi-static options select that
    run). Options named like :class:`DynamicConfig` fields configure the dynamic model. The
    Trajectory gets ``torque_ripple_reduction`` as an attribute and in its notes.
    """
    import dataclasses as dc

    from hevgym import sim

    if spec.failures:
        raise ConfigError(
            f"failures={list(spec.failures)!r}: fidelity='dynamic' models the intact "
            "powertrain only; use fidelity='quasi-static' for failure modes"
        )
    dyn_keys = {f.name for f in dc.fields(DynamicConfig)}
    known = dyn_keys | set(_SIM_OPTIONS) | {"engine_schedule"}
    unknown = sorted(set(spec.options) - known)
    if unknown:
        raise TypeError(f"simulate(fidelity='dynamic') got unexpected keyword(s) {unknown}")
    how = spec.options.get("engine_schedule", "rule")
    if how not in ENGINE_SCHEDULES:
        raise ConfigError(f"engine_schedule={how!r} is not one of {list(ENGINE_SCHEDULES)}")
    cfg = DynamicConfig(**{k: v for k, v in spec.options.items() if k in dyn_keys})
    if how == "rule":
        if spec.mode != "forward":
            raise ConfigError(
                f"mode={spec.mode!r}: fidelity='dynamic' with engine_schedule='rule' drives "
                "the trace with its own PI driver (forward-facing); mode='backward' only "
                "selects the quasi-static run that engine_schedule='replay' replays"
            )
        r = run_dynamic(spec.vehicle, spec.cycle, controller="rule", config=cfg,
                        soc_initial=spec.soc_initial)  # fmt: skip
        signals = dict(r.steps)
        note = "multi-state rule-based controller (Section 3.3.2) inside the dynamic loop"
    else:
        qs_opts = {k: v for k, v in spec.options.items() if k in _SIM_OPTIONS}
        qs_spec = dc.replace(spec, options=qs_opts)
        qs = sim.run_backward(qs_spec) if spec.mode == "backward" else sim.run_forward(qs_spec)
        sig = qs.signals
        sched = Schedule(
            np.asarray(sig["engine_on"], dtype=bool),
            np.asarray(sig["engine_speed_rad_s"], dtype=float),
            np.asarray(sig["engine_torque_nm"], dtype=float),
        )
        r = run_dynamic(spec.vehicle, spec.cycle, sched, config=cfg, soc_initial=spec.soc_initial)
        signals = dict(r.steps)
        for name, values in sig.items():  # the replayed controller's labels (state, mode, ...)
            if name not in signals and name not in ("distance_m", "fuel_cumulative_g"):
                signals[name] = np.asarray(values).copy()
        note = "engine schedule replayed from the quasi-static rule-based run"
    signals["time_s"] = spec.cycle.time_s[1:].copy()
    notes = [f"torque_ripple_reduction={r.torque_ripple_reduction:.6f}", note]
    traj = sim.make_trajectory(spec, signals, "dynamic", notes)
    traj.torque_ripple_reduction = r.torque_ripple_reduction
    traj.dynamic_result = r
    return traj


def _register() -> None:
    try:
        from hevgym import sim
    except ImportError:  # pragma: no cover - hevgym.sim is part of the package
        return
    sim.register_fidelity("dynamic", run_for_sim)


_register()
