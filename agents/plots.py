"""Learning-curve figures from run directories' ``eval_history.csv`` (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from agents.callbacks import read_history
from hevgym.plotting import pyplot, save_figure


def plot_learning_curves(
    runs: Mapping[str, str | Path],
    out_png: str | Path,
    references: Mapping[str, Mapping[str, float]] | None = None,
    title: str = "Deterministic evaluation during training",
) -> Path:
    """One panel per evaluation cycle: SOC-corrected MPG against environment steps.

    Parameters
    ----------
    runs : mapping
        Label -> run directory.
    out_png : path
    references : mapping, optional
        Cycle -> {policy label: SOC-corrected MPG}, drawn as horizontal lines (e.g. DP, ECMS).
    title : str
    """
    plt = pyplot()
    curves: dict[str, dict[str, tuple[list[int], list[float]]]] = {}
    for label, run in runs.items():
        for row in read_history(Path(run) / "eval_history.csv"):
            xs, ys = curves.setdefault(row["cycle"], {}).setdefault(label, ([], []))
            xs.append(int(row["timesteps"]))
            ys.append(float(row["mpg_soc_corrected"]))
    cycles = sorted(curves)
    if not cycles:
        raise FileNotFoundError(f"no evaluation history in {list(runs.values())}")
    width = max(7.0, 5.0 * len(cycles))
    fig, axes = plt.subplots(1, len(cycles), figsize=(width, 4.2), squeeze=False)
    for ax, cycle in zip(axes[0], cycles, strict=True):
        for label, (xs, ys) in curves[cycle].items():
            ax.plot(xs, ys, marker="o", ms=3, label=label)
        for j, (ref, value) in enumerate(((references or {}).get(cycle) or {}).items()):
            ax.axhline(value, ls="--", lw=1, color=f"C{j + 5}", label=ref)
        ax.set_title(cycle)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("SOC-corrected MPG")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, out_png, dpi=110)
