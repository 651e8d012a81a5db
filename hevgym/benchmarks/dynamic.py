"""Speed and agreement of the dynamic EECVT (issue 7): full UDDS and HWFET runs.

``dynamic_udds`` and ``dynamic_hwfet`` build the engine schedule with the quasi-static
thermostat rule (:func:`hevgym.powertrain.dynamic_schedule.quasi_static_run`), replay it
through :func:`hevgym.powertrain.dynamic.run_dynamic` and report the wall and CPU time of
the dynamic run (target: 120 s for UDDS on one core), the fuel and SOC-trace agreement with
the quasi-static run, the ripple reduction and the ledger residual. ``dynamic_rule_udds``
and ``dynamic_rule_hwfet`` run each fidelity under its own multi-state rule-based
controller (Section 3.3.2: the quasi-static forward run of :func:`hevgym.simulate`, the
dynamic one with the controller inside its loop) and compare their SOC-corrected MPG
(Eq. 3.30), against the quasi-static model as the dissertation has it and against the one
that books the mean loss of the ripple's cancellation
(``VehicleParams.ripple_cancellation_loss``, :mod:`hevgym.powertrain.ripple_mean`).
``dynamic_udds_ripple_loss`` and ``dynamic_hwfet_ripple_loss`` replay the schedule of the
latter. ``wall_s`` is noisy on a shared machine; ``cpu_s`` is the process CPU time of the
same run.

Eq. 3.30's eta_d of the dynamic runs is the parked charging of the quasi-static model with
the ripple's loss: parked, the dynamic model's A reacts the ripple (the brakes take it from
the shaft), which the model without it does not see.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from hevgym import cycles
from hevgym.params import preset
from hevgym.powertrain.dynamic import DynamicConfig, run_dynamic
from hevgym.powertrain.dynamic_schedule import quasi_static_run


def _sedan(ripple: bool):
    """``sedan-ch3``, with the engine's torque ripple switched off when ``ripple`` is false."""
    vehicle = preset("sedan-ch3")
    if ripple:
        return vehicle
    eng = dataclasses.replace(vehicle.engine, ripple_first_fraction=0.0, ripple_second_fraction=0.0)
    return vehicle.replace(engine=eng)


def _with_ripple_loss(vehicle):
    """The vehicle whose quasi-static model books the ripple's mean cancellation loss."""
    return vehicle.replace(ripple_cancellation_loss=True)


def _eta_d_dynamic(vehicle) -> float:
    """Eq. 3.30's eta_d for a dynamic run: parked charging with A reacting the ripple."""
    from hevgym import metrics

    return metrics.parked_charging_fuel_per_soc_g(vehicle, "dynamic")


def _detail_window(schedule, time_s) -> tuple[float, float] | None:
    on = np.asarray(schedule.engine_on, dtype=bool)
    for k in range(on.size - 3):
        if on[k : k + 4].all():
            t0 = float(time_s[k + 2]) + 0.3
            return (t0, t0 + 0.08)
    return None


def compare(
    cycle_name: str,
    soc_initial: float | None = None,
    ripple: bool = True,
    figure_dir: str | Path | None = None,
    quasi_static_ripple_loss: bool = False,
    **config: object,
) -> dict[str, float]:
    """Quasi-static vs dynamic on one cycle; numbers with units in the keys.

    Parameters
    ----------
    cycle_name
        A shipped cycle (``"udds"``, ``"hwfet"``, ...).
    soc_initial
        Initial SOC; the preset's when None.
    ripple
        False runs the same comparison with the engine's ripple switched off, which isolates
        what the ripple cancellation costs (copper loss of the ripple currents).
    figure_dir
        When given, Fig. 3.13 and 3.14 counterparts are written there as PNG.
    quasi_static_ripple_loss
        True runs the quasi-static model that books the ripple's mean cancellation loss (and
        replays its schedule).
    **config
        Fields of :class:`hevgym.powertrain.dynamic.DynamicConfig`.
    """
    vehicle = _sedan(ripple)
    cyc = cycles.load(cycle_name)
    s0 = vehicle.soc_initial if soc_initial is None else soc_initial
    vehicle_qs = _with_ripple_loss(vehicle) if quasi_static_ripple_loss else vehicle
    qs = quasi_static_run(vehicle_qs, cyc, s0)
    cfg = DynamicConfig(detail_window_s=_detail_window(qs.schedule, cyc.time_s), **config)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    r = run_dynamic(vehicle, cyc, qs.schedule, config=cfg, soc_initial=s0)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    fq = float(np.sum(qs.steps["fuel_g"]))
    fd = float(np.sum(r.steps["fuel_g"]))
    soc_rms = float(np.sqrt(np.mean((qs.steps["soc"] - r.steps["soc"]) ** 2)))
    out = {
        "wall_s": wall,
        "cpu_s": cpu,
        "sim_time_s": float(cyc.duration_s),
        "fuel_quasi_static_g": fq,
        "fuel_dynamic_g": fd,
        "fuel_difference_pct": 100.0 * (fd / fq - 1.0) if fq > 0 else float("nan"),
        "soc_rms_difference_pct": 100.0 * soc_rms,
        "soc_final_quasi_static": float(qs.steps["soc"][-1]),
        "soc_final_dynamic": float(r.steps["soc"][-1]),
        "torque_ripple_reduction": r.torque_ripple_reduction,
        "ripple_rms_with_nm": r.ripple_rms_with_nm,
        "ripple_rms_without_nm": r.ripple_rms_without_nm,
        "ledger_residual_fraction": r.ledger.residual_fraction,
        "max_speed_error_mps": float(np.max(np.abs(r.steps["speed_error_max_mps"]))),
        "n_saturated_intervals": float(r.n_saturated_intervals),
        "engine_on_s": float(np.sum(np.asarray(r.steps["engine_on"], dtype=bool))),
        "machine_loss_extra_kj": 1e-3
        * float(
            np.sum(r.steps["energy_machine_a_loss_j"] + r.steps["energy_machine_b_loss_j"])
            - np.sum(qs.steps["energy_machine_a_loss_j"] + qs.steps["energy_machine_b_loss_j"])
        ),
    }
    if cycle_name == "udds":
        out["target_s"] = 120.0
    from hevgym import metrics

    dist = float(np.sum(r.steps["distance_m"]))
    for name, fuel, s1, eta_d in (
        (
            "quasi_static",
            fq,
            qs.steps["soc"][-1],
            metrics.parked_charging_fuel_per_soc_g(vehicle_qs),
        ),
        ("dynamic", fd, r.steps["soc"][-1], _eta_d_dynamic(vehicle)),
    ):
        out[f"mpg_soc_corrected_eq330_{name}"] = float(
            metrics.mpg_soc_corrected_eq330(dist, fuel, s0, float(s1), eta_d)
        )
    if figure_dir is not None:
        from hevgym.powertrain import dynamic_plots

        folder = Path(figure_dir)
        folder.mkdir(parents=True, exist_ok=True)
        dynamic_plots.plot_b_torque(r).savefig(folder / f"ch3-dynamic-fig3-13-{cycle_name}.png")
        if r.detail:
            dynamic_plots.plot_cancellation_detail(r).savefig(
                folder / f"ch3-dynamic-fig3-14-{cycle_name}.png"
            )
    return out


def compare_rule(
    cycle_name: str, soc_initial: float | None = None, ripple: bool = True, **config: object
) -> dict[str, float]:
    """Each fidelity under its own rule-based controller on one cycle (numbers, units in keys).

    Keys without a suffix compare the dynamic run with the quasi-static model as the
    dissertation has it; keys ending in ``_ripple_loss`` with the quasi-static model that
    books the ripple's mean cancellation loss.

    Parameters
    ----------
    cycle_name
        A shipped cycle.
    soc_initial
        Initial SOC; the preset's when None.
    ripple
        False switches the engine's ripple off in both runs (what its cancellation costs).
    **config
        Fields of :class:`hevgym.powertrain.dynamic.DynamicConfig`.
    """
    from hevgym import metrics, sim

    vehicle = _sedan(ripple)
    cyc = cycles.load(cycle_name)
    s0 = vehicle.soc_initial if soc_initial is None else soc_initial
    qs = sim.simulate(vehicle, cyc, soc_initial=s0).summary()
    qs_r = sim.simulate(_with_ripple_loss(vehicle), cyc, soc_initial=s0).summary()
    cfg = DynamicConfig(**config)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    r = run_dynamic(vehicle, cyc, controller="rule", config=cfg, soc_initial=s0)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    st = r.steps
    dist, fuel, s1 = float(np.sum(st["distance_m"])), float(np.sum(st["fuel_g"])), st["soc"][-1]
    mpg_d = float(
        metrics.mpg_soc_corrected_eq330(dist, fuel, s0, float(s1), _eta_d_dynamic(vehicle))
    )
    mpg_q = float(qs["mpg_soc_corrected_eq330"])
    mpg_qr = float(qs_r["mpg_soc_corrected_eq330"])
    on = np.asarray(st["engine_on"], dtype=bool)
    a_loss = float(np.sum(st["energy_machine_a_loss_j"]))
    b_loss = float(np.sum(st["energy_machine_b_loss_j"]))
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "mpg_soc_corrected_eq330_quasi_static": mpg_q,
        "mpg_soc_corrected_eq330_dynamic": mpg_d,
        "mpg_difference_pct": 100.0 * (mpg_d / mpg_q - 1.0),
        "mpg_soc_corrected_eq330_quasi_static_ripple_loss": mpg_qr,
        "mpg_difference_ripple_loss_pct": 100.0 * (mpg_d / mpg_qr - 1.0),
        "fuel_quasi_static_g": float(qs["fuel_g"]),
        "fuel_quasi_static_ripple_loss_g": float(qs_r["fuel_g"]),
        "fuel_dynamic_g": fuel,
        "soc_final_quasi_static": float(qs["soc_final"]),
        "soc_final_quasi_static_ripple_loss": float(qs_r["soc_final"]),
        "soc_final_dynamic": float(s1),
        "engine_on_quasi_static_s": float(qs["engine_on_s"]),
        "engine_on_quasi_static_ripple_loss_s": float(qs_r["engine_on_s"]),
        "engine_on_dynamic_s": float(np.sum(np.diff(cyc.time_s)[on])),
        "engine_starts_quasi_static": float(qs["engine_starts"]),
        "engine_starts_dynamic": float(np.sum(on[1:] & ~on[:-1]) + int(on[0])),
        "machine_loss_dynamic_minus_quasi_static_kj": 1e-3
        * (a_loss + b_loss - qs["energy_j"]["machine_a_loss"] - qs["energy_j"]["machine_b_loss"]),
        "machine_loss_dynamic_minus_quasi_static_ripple_loss_kj": 1e-3
        * (
            a_loss
            + b_loss
            - qs_r["energy_j"]["machine_a_loss"]
            - qs_r["energy_j"]["machine_b_loss"]
        ),
        "ledger_residual_fraction_quasi_static_ripple_loss": float(qs_r["energy_residual_frac"]),
        "torque_ripple_reduction": r.torque_ripple_reduction,
        "ledger_residual_fraction": r.ledger.residual_fraction,
        "max_speed_error_mps": float(np.max(np.abs(st["speed_error_max_mps"]))),
    }


def bench_udds() -> dict[str, float]:
    """Full dynamic UDDS (target 120 s) and its agreement with the quasi-static run."""
    return compare("udds")


def bench_hwfet() -> dict[str, float]:
    """Full dynamic HWFET from SOC 0.47 (the engine charges during the cycle)."""
    return compare("hwfet", soc_initial=0.47)


def bench_udds_ripple_loss() -> dict[str, float]:
    """Full dynamic UDDS replaying the quasi-static model that books the ripple's loss."""
    return compare("udds", quasi_static_ripple_loss=True)


def bench_hwfet_ripple_loss() -> dict[str, float]:
    """HWFET from SOC 0.47, replaying the quasi-static model that books the ripple's loss."""
    return compare("hwfet", soc_initial=0.47, quasi_static_ripple_loss=True)


def bench_rule_udds() -> dict[str, float]:
    """UDDS from SOC 0.55, each fidelity under its own rule-based controller."""
    return compare_rule("udds")


def bench_rule_hwfet() -> dict[str, float]:
    """HWFET from SOC 0.55, each fidelity under its own rule-based controller."""
    return compare_rule("hwfet")


BENCHMARKS = [
    ("dynamic_udds", bench_udds),
    ("dynamic_hwfet", bench_hwfet),
    ("dynamic_udds_ripple_loss", bench_udds_ripple_loss),
    ("dynamic_hwfet_ripple_loss", bench_hwfet_ripple_loss),
    ("dynamic_rule_udds", bench_rule_udds),
    ("dynamic_rule_hwfet", bench_rule_hwfet),
]
