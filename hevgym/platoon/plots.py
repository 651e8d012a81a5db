"""Figures of the platoon studies (matplotlib, imported only when plots are asked for)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hevgym.plotting import pyplot, save_figure


def case_figures(row: dict, folder: str | Path) -> list[str]:
    """Schedules (Fig. 5.6/5.10) and headway errors (Fig. 5.7) of one case, initial vs optimal."""
    plt = pyplot()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # Two single-design episodes, initial then optimal (each simulated alone).
    traces = [ep.trace for ep in row["_episodes"]]
    out = []
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for tr, label in zip(traces, ("initial", "optimal"), strict=True):
        ax.plot(tr["position_m"][0, :, 0], tr["reference_speed_mps"][0, :, 0], label=label)
    ax.set_xlabel("distance [m]")
    ax.set_ylabel("v_des [m/s]")
    ax.set_title(f"{row['case']}: drive schedule (Fig. 5.6 / 5.10)")
    ax.legend()
    out.append(str(save_figure(fig, folder / f"{row['case']}_schedule.png", dpi=120)))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for tr, ax, label in zip(traces, axes, ("initial", "optimal"), strict=True):
        t = tr["time_s"][0, :, 0]
        for i in range(tr["gap_error_m"].shape[-1]):
            ax.plot(t, tr["gap_error_m"][0, :, i], label=f"vehicle {i + 1}")
        ax.set_title(f"{label} controller")
        ax.set_xlabel("time [s]")
    axes[0].set_ylabel("headway error [m]")
    axes[0].legend()
    fig.suptitle(f"{row['case']}: headway-keeping errors (Fig. 5.7)")
    out.append(str(save_figure(fig, folder / f"{row['case']}_headway_error.png", dpi=120)))
    return out


def savings_figure(rows: list[dict], folder: str | Path, name: str) -> str:
    """Bar chart of energy savings of the decomposition cases (Fig. 5.9 / 5.11)."""
    plt = pyplot()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    labels = [r["case"] for r in rows]
    vals = [r.get("energy_saving_pct", r.get("cost_reduction_pct")) for r in rows]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.bar(np.arange(len(vals)), vals)
    ax.set_xticks(np.arange(len(vals)), labels, rotation=45, ha="right")
    ax.set_ylabel("energy saving vs case 1 [%]")
    return str(save_figure(fig, folder / f"{name}.png", dpi=120))
