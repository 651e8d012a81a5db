"""Table and Fig. 4.7-style figure of the optimal designs (:mod:`hevgym.design.fig47`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hevgym.design.fig47 import ARCHITECTURES, SEED_OPTIMA
from hevgym.design.pareto import pareto_mask

_COLOURS = dict(
    zip(ARCHITECTURES, ("k", "tab:blue", "tab:orange", "tab:green", "tab:red"), strict=True)
)
_MARKERS = {1.0: "o", 2.0: "s"}


def _f(v: Any, fmt: str = ".2f") -> str:
    return "-" if v is None or v == float("inf") else format(float(v), fmt)


def _stop(row: dict[str, Any]) -> str:
    stop = row.get("refine_stop")
    if stop is None:
        return "-"
    step = row.get("refine_final_step")
    return stop if step is None else f"{stop} (step {float(step):.3g})"


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The results table: our optimum per (architecture, alpha) beside the seed's.

    Columns: design (Table 4.1 units), true-ECMS UDDS / HWFET / combined MPG, J_c, J (Eq.
    4.3), the surrogate's combined MPG at that design, true evaluations (sweep + check +
    refinement), how the refinement stopped (``converged``: no evaluated poll improved at
    the smallest step; ``budget``: out of evaluations first), and the seed's -J_f, J_c and J.
    """
    head = (
        "| arch, alpha | design (P_Ar, T_Ar, P_Br, T_Br, r_f, V_b, C_b) | UDDS | HWFET "
        "| combined | J_c | J | surrogate combined | true evals (sweep+check+refine) "
        "| refinement stopped | seed -J_f | seed J_c | seed J |\n|" + "---|" * 13 + "\n"
    )
    lines = []
    for r in rows:
        x = list(r["x"].values())
        formats = (".1f", ".0f", ".1f", ".0f", ".3f", ".0f", ".2f")
        design = ", ".join(_f(v, f) for v, f in zip(x, formats, strict=True))
        seed = SEED_OPTIMA.get((r["architecture"], float(r["alpha"])))
        n = r.get("n_true", {})
        lines.append(
            f"| {r['architecture']}, {r['alpha']:g} | {design} | {_f(r['mpg_udds'])} "
            f"| {_f(r['mpg_hwfet'])} | {_f(r['mpg_combined'])} | {_f(r['j_c'])} "
            f"| {_f(r['j'])} | {_f(r.get('surrogate_mpg_combined'))} "
            f"| {n.get('sweep_ecms', '-')}+{n.get('check', '-')}+{n.get('refine', '-')} "
            f"| {_stop(r)} "
            f"| {_f(seed and seed['mpg'])} | {_f(seed and seed['j_c'])} "
            f"| {_f(seed and -seed['mpg'] + r['alpha'] * seed['j_c'])} |"
        )
    return head + "\n".join(lines) + "\n"


def front_summary(j_c: np.ndarray, mpg: np.ndarray) -> dict[str, float]:
    """Pareto front (Fig. 4.3/4.6) of swept feasible designs in (J_f = -mpg, J_c).

    ``slope`` is the fuel economy the front gains per unit of J_c between its cheapest and
    its most economical design [mpg]: the weighted sum J = J_f + alpha J_c picks the cheap
    end of a (convex) front whenever alpha exceeds the front's steepest slope.
    """
    j_c, mpg = np.asarray(j_c, dtype=float), np.asarray(mpg, dtype=float)
    mask = pareto_mask(np.column_stack([-mpg, j_c]))
    fj, fm = j_c[mask], mpg[mask]
    order = np.argsort(fj)
    fj, fm = fj[order], fm[order]
    slopes = np.diff(fm) / np.diff(fj) if fj.size > 1 else np.array([0.0])
    return {
        "n_front": int(mask.sum()),
        "j_c_min": float(fj[0]),
        "j_c_max": float(fj[-1]),
        "mpg_at_j_c_min": float(fm[0]),
        "mpg_max": float(fm[-1]),
        "slope": float((fm[-1] - fm[0]) / (fj[-1] - fj[0])) if fj.size > 1 else 0.0,
        "steepest_slope": float(np.max(slopes)),
    }


def front_table(fronts: dict[str, dict[str, float]]) -> str:
    """Markdown table of :func:`front_summary` per architecture."""
    head = (
        "| arch | feasible swept | Pareto designs | J_c range | mpg at cheapest | best mpg "
        "| mpg per unit J_c (end to end / steepest) |\n|" + "---|" * 7 + "\n"
    )
    lines = [
        f"| {a} | {f.get('n_feasible', '-')} | {f['n_front']} | {f['j_c_min']:.2f}-"
        f"{f['j_c_max']:.2f} | {f['mpg_at_j_c_min']:.2f} | {f['mpg_max']:.2f} "
        f"| {f['slope']:.2f} / {f['steepest_slope']:.2f} |"
        for a, f in fronts.items()
    ]
    return head + "\n".join(lines) + "\n"


def figure(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Fig. 4.7 style: combined MPG against J_c of every optimum, ours filled, the seed's
    hollow; circles alpha = 1, squares alpha = 2. Small PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=100)
    for r in rows:
        arch, alpha = r["architecture"], float(r["alpha"])
        c, m = _COLOURS.get(arch, "grey"), _MARKERS.get(alpha, "^")
        if r.get("mpg_combined") is not None and r.get("feasible"):
            ax.plot(r["j_c"], r["mpg_combined"], m, color=c, ms=7)
        seed = SEED_OPTIMA.get((arch, alpha))
        if seed is not None:
            ax.plot(seed["j_c"], seed["mpg"], m, mfc="none", color=c, ms=7)
    for arch in ARCHITECTURES:
        ax.plot([], [], "-", color=_COLOURS[arch], label=arch.upper())
    ax.plot([], [], "o", color="grey", label="alpha = 1")
    ax.plot([], [], "s", color="grey", label="alpha = 2")
    ax.plot([], [], "o", mfc="none", color="grey", label="seed (Tables 4.9, A.1-A.4)")
    ax.set_xlabel("J_c (Eq. 4.1)")
    ax.set_ylabel("combined fuel economy -J_f [mpg] (Eq. 4.2)")
    ax.set_title("Optimal designs per architecture (filled: hevgym, true ECMS)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
