"""Figures of Chapter 2 (matplotlib, Agg): counterparts of Figs. 2.3 and 2.7-2.10 and a
Mathieu stability chart. Never imported by the physics modules."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hevgym.ems import _periodic
from hevgym.ems.mathieu import StabilityChart, transition_curves
from hevgym.ems.rom import SteadyState
from hevgym.plotting import pyplot, save_figure

__all__ = ["plot_force_amplitude", "plot_stability_chart", "plot_sweeps", "save_chapter2_figures"]


def _plot_state(ax, state: SteadyState, label: str, marker: str) -> None:
    p2p = np.where(state.stable, state.peak_to_peak, np.nan)
    ax.semilogy(state.ratio, p2p, marker, ms=3, label=label)
    if np.any(~state.stable):
        bottom = np.nanmin(p2p) if np.any(np.isfinite(p2p)) else 1.0
        ax.plot(state.ratio[~state.stable], np.full((~state.stable).sum(), bottom), "|", ms=12,
                color="red", label=f"{label}: unstable (Floquet)")  # fmt: skip


def plot_sweeps(states: dict[str, SteadyState], path: str | Path, title: str = "") -> Path:
    """Peak-to-peak modal response vs frequency ratio for several ROMs (Figs. 2.3, 2.7-2.9)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    markers = ["+", "o", "x", "s", "^", "v"]
    for (label, st), mk in zip(states.items(), markers * 3, strict=False):
        _plot_state(ax, st, label, mk + "-")
    ax.set_xlabel("force-harmonic frequency / natural frequency [-]")
    ax.set_ylabel("peak-to-peak modal displacement [m kg$^{1/2}$]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=120)


def plot_force_amplitude(states: dict[str, SteadyState], path: str | Path) -> Path:
    """Peak-to-peak modal EM force with and without coupling (Fig. 2.10)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    first = next(iter(states.values()))
    ax.plot(first.ratio, first.force_uncoupled_peak_to_peak, "k--", label="without EMS coupling")
    for label, st in states.items():
        ax.plot(st.ratio, np.where(st.stable, st.force_peak_to_peak, np.nan), ".-", ms=3,
                label=label)  # fmt: skip
    ax.set_xlabel("force-harmonic frequency / natural frequency [-]")
    ax.set_ylabel("peak-to-peak modal EM force [m kg$^{1/2}$ s$^{-2}$]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=120)


def plot_stability_chart(chart: StabilityChart, path: str | Path) -> Path:
    """Floquet stability chart of Eq. (2.24) with the Eq. (2.25) transition curves."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    mu = np.log10(np.maximum(chart.max_multiplier, 1e-300))
    im = ax.pcolormesh(chart.delta, chart.eps, mu, shading="auto", cmap="RdBu_r",
                       vmin=-abs(mu).max(), vmax=abs(mu).max())  # fmt: skip
    # The stability boundary at the level StabilityChart.stable uses: at c = 0 the stable
    # multipliers sit on |mu| = 1 to round-off, and a contour at exactly 1 would trace it.
    edge = 1.0 + _periodic.STABILITY_TOLERANCE
    ax.contour(chart.delta, chart.eps, chart.max_multiplier, levels=[edge], colors="k")
    lo, hi = transition_curves(chart.eps, chart.c)
    ax.plot(lo, chart.eps, "y--", hi, chart.eps, "y--", lw=1.2)
    fig.colorbar(im, ax=ax, label="log10 max |Floquet multiplier|")
    ax.set_xlabel(r"$\delta$")
    ax.set_ylabel(r"$\epsilon$")
    ax.set_title(f"damped Mathieu, c = {chart.c:g} (black: |mu| = 1; yellow: Eq. 2.25)")
    return save_figure(fig, path, dpi=120)


def save_chapter2_figures(directory: str | Path, ratios: np.ndarray | None = None) -> list[Path]:
    """Write the counterparts of Figs. 2.3, 2.7, 2.8, 2.9 and 2.10 into ``directory``."""
    from hevgym.ems.rom import seed_linear_rom, seed_nonlinear_rom, sweep

    d = Path(directory)
    r = np.linspace(0.5, 2.5, 801) if ratios is None else np.asarray(ratios)
    out = []
    for kr in (1.1, 0.9):
        states = {
            "without parametric term": sweep(seed_linear_rom(k1_ratio=kr, coupling=False), r),
            f"k1 = {kr} k1,t": sweep(seed_linear_rom(k1_ratio=kr, pure_mathieu=True), r),
        }
        out.append(plot_sweeps(states, d / f"fig2_3_k1_{kr}.png", f"Fig. 2.3: k1 = {kr} k1,t"))
    out.append(
        plot_sweeps(
            {
                "without k_e": sweep(seed_linear_rom(coupling=False), r),
                "with k_e": sweep(seed_linear_rom(), r),
            },
            d / "fig2_7.png",
            "Fig. 2.7: zeta = 0.045, Table 2.2",
        )
    )
    states = {f"zeta = {z}": sweep(seed_linear_rom(zeta=z), r) for z in (0.05, 0.045, 0.04, 0.035)}
    out.append(plot_sweeps(states, d / "fig2_8.png", "Fig. 2.8: damping sensitivity"))
    nl = seed_nonlinear_rom()
    rn = np.linspace(0.5, 2.5, 401)
    nonlin = {
        "without coupling": sweep(seed_linear_rom(zeta=0.02, current_a=1.2, coupling=False), rn),
        "linearised EM force": sweep(nl.linearised(), rn),
        "nonlinear EM force": sweep(nl, rn),
    }
    out.append(plot_sweeps(nonlin, d / "fig2_9.png", "Fig. 2.9: zeta = 0.02, I = 1.2 A"))
    out.append(
        plot_force_amplitude(
            {k: v for k, v in nonlin.items() if k != "without coupling"}, d / "fig2_10.png"
        )
    )
    return out
