"""Figures of a simulation, the counterparts of Fig. 3.8-3.16 (matplotlib, Agg, lazy).

Each ``fig_*`` function takes a :class:`hevgym.sim.Trajectory` and returns a matplotlib
``Figure``; :func:`save_all` writes them all as PNG. Units at the edge: km/h and rpm are
not used; speeds are in m/s, powers in kW, as in the dissertation's figures.
Nothing in the physics imports this module.

:func:`pyplot` and :func:`save_figure` are the package's one way to get a headless pyplot
and to write a figure; the other figure modules (Chapter 2, platoon, learning curves) use
them too.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from hevgym.sim import Trajectory


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (imported on first use).

    Returns
    -------
    module
        ``matplotlib.pyplot``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int) -> Path:
    """Lay ``fig`` out, write it to ``path`` (creating the folder) and close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        Output file; the format follows the suffix.
    dpi : int
        Resolution [dots per inch].

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _title(traj: Trajectory, what: str) -> str:
    return f"{what} -- {traj.vehicle.name}, {traj.cycle.name} ({traj.mode})"


def fig_cycle_following(traj: Trajectory):
    """Fig. 3.8: reference and actual speed, and the speed error."""
    plt = pyplot()
    fig, (ax, ax2) = plt.subplots(2, 1, sharex=True, figsize=(9, 5), height_ratios=(3, 1))
    t = traj.time_s
    ax.plot(t, traj.speed_ref_mps, label="reference", lw=1.5)
    ax.plot(t, traj.speed_mps, "--", label="actual", lw=1)
    ax.set_ylabel("speed [m/s]")
    ax.legend()
    ax.set_title(_title(traj, "Drive-cycle following (Fig. 3.8)"))
    ax2.plot(t, traj.speed_error_max_mps, lw=0.8)
    ax2.set_ylabel("|error| [m/s]")
    ax2.set_xlabel("time [s]")
    return fig


def fig_throttle_brake(traj: Trajectory):
    """Fig. 3.9: operational throttle and brake."""
    plt = pyplot()
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(9, 4))
    ax[0].plot(traj.time_s, traj.throttle, lw=0.8)
    ax[0].set_ylabel("throttle f_t [-]")
    ax[0].set_title(_title(traj, "Throttle and brake (Fig. 3.9)"))
    ax[1].plot(traj.time_s, traj.brake, lw=0.8, color="C3")
    ax[1].set_ylabel("brake f_b [-]")
    ax[1].set_xlabel("time [s]")
    return fig


def fig_soc_state(traj: Trajectory):
    """Fig. 3.10: SOC and the controller state."""
    plt = pyplot()
    c = traj.vehicle.controller
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(9, 5))
    ax[0].plot(traj.time_s, traj.soc * 100, lw=1)
    for level in (c.soc_low, c.soc_med, c.soc_high):
        ax[0].axhline(level * 100, color="0.6", lw=0.6, ls=":")
    ax[0].set_ylabel("SOC [%]")
    ax[0].set_title(_title(traj, "SOC and controller state (Fig. 3.10)"))
    ax[1].step(traj.time_s, traj.state, where="post", lw=0.8)
    ax[1].set_yticks(range(1, 7))
    ax[1].set_ylabel("state (5 = charging)")
    ax[1].set_xlabel("time [s]")
    return fig


def fig_speed_soc_engine(traj: Trajectory):
    """Fig. 3.11: speed, SOC and engine on/off (e.g. three consecutive cycles)."""
    plt = pyplot()
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(9, 6))
    ax[0].plot(traj.time_s, traj.speed_mps, lw=0.8)
    ax[0].set_ylabel("speed [m/s]")
    ax[0].set_title(_title(traj, "Speed, SOC and ICE state (Fig. 3.11)"))
    ax[1].plot(traj.time_s, traj.soc * 100, lw=1)
    ax[1].set_ylabel("SOC [%]")
    ax[2].step(traj.time_s, traj.engine_on.astype(int), where="post", lw=0.8)
    ax[2].set_ylabel("ICE on")
    ax[2].set_xlabel("time [s]")
    return fig


def fig_a_speed(traj: Trajectory):
    """Fig. 3.12: machine A's relative speed omega_A against the vehicle speed."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(traj.time_s, traj.a_speed_rad_s, lw=0.8, label="omega_A [rad/s]")
    ax2 = ax.twinx()
    ax2.plot(traj.time_s, traj.speed_mps, lw=0.8, color="C1", label="speed [m/s]")
    ax.set_ylabel("omega_A [rad/s]")
    ax2.set_ylabel("vehicle speed [m/s]")
    ax.set_xlabel("time [s]")
    ax.set_title(_title(traj, "A speed and vehicle speed (Fig. 3.12)"))
    return fig


def fig_b_torque(traj: Trajectory):
    """Fig. 3.13: B torque against the output (final-drive input) torque."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(traj.time_s, traj.output_torque_nm, lw=1, label="output torque T_d")
    ax.plot(traj.time_s, traj.b_torque_nm, lw=0.8, label="B torque T_B")
    ax.set_ylabel("torque [N·m]")
    ax.set_xlabel("time [s]")
    ax.legend()
    ax.set_title(_title(traj, "B torque and output torque (Fig. 3.13)"))
    return fig


def fig_b_torque_detail(traj: Trajectory, width_s: float = 5.0):
    """Fig. 3.14: detail of the B torque while the engine runs.

    With the quasi-static fidelity there is no ripple to cancel (the step averages it);
    the dynamic fidelity's trajectories show the cancellation.
    """
    plt = pyplot()
    on = np.nonzero(traj.engine_on.astype(bool))[0]
    k = int(on[0]) if on.size else 0
    t0 = traj.time_s[k]
    sel = (traj.time_s >= t0) & (traj.time_s <= t0 + width_s)
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(traj.time_s[sel], traj.b_torque_nm[sel], label="B torque")
    ax.plot(traj.time_s[sel], traj.engine_torque_nm[sel], label="engine torque")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque [N·m]")
    ax.legend()
    ax.set_title(_title(traj, "B torque with the ICE on (Fig. 3.14)"))
    return fig


def fig_machine_power(traj: Trajectory):
    """Fig. 3.15: electrical power of A and B."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(traj.time_s, traj.a_elec_power_w / 1e3, lw=0.8, label="A")
    ax.plot(traj.time_s, traj.b_elec_power_w / 1e3, lw=0.8, label="B")
    ax.set_ylabel("electrical power [kW] (+ motoring)")
    ax.set_xlabel("time [s]")
    ax.legend()
    ax.set_title(_title(traj, "Power of A and B (Fig. 3.15)"))
    return fig


def fig_realtime_mpg(traj: Trajectory):
    """Fig. 3.16: real-time cumulative SOC-corrected MPG and the controller state."""
    plt = pyplot()
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(9, 5))
    for method in ("eq330", "eq331"):
        try:
            series = traj.corrected_mpg_series(method)
        except ValueError:
            continue
        ax[0].plot(traj.time_s, series, lw=1, label=f"Eq. {method[2]}.{method[3:]}")
    ax[0].set_ylabel("corrected MPG [mi/gal]")
    ax[0].set_ylim(0, 150)
    ax[0].legend()
    ax[0].set_title(_title(traj, "Real-time corrected MPG (Fig. 3.16)"))
    ax[1].step(traj.time_s, traj.state, where="post", lw=0.8)
    ax[1].set_ylabel("state")
    ax[1].set_xlabel("time [s]")
    return fig


FIGURES = {
    "fig3_08_cycle_following": fig_cycle_following,
    "fig3_09_throttle_brake": fig_throttle_brake,
    "fig3_10_soc_state": fig_soc_state,
    "fig3_11_speed_soc_engine": fig_speed_soc_engine,
    "fig3_12_a_speed": fig_a_speed,
    "fig3_13_b_torque": fig_b_torque,
    "fig3_14_b_torque_detail": fig_b_torque_detail,
    "fig3_15_machine_power": fig_machine_power,
    "fig3_16_realtime_mpg": fig_realtime_mpg,
}


def save_all(traj: Trajectory, directory: str | Path, dpi: int = 110) -> list[Path]:
    """Write every figure of :data:`FIGURES` as ``DIR/<name>.png``; returns the paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    if not traj.propelled or not len(traj):
        return []
    return [save_figure(func(traj), out / f"{name}.png", dpi) for name, func in FIGURES.items()]
