"""Pareto front in (J_f, J_c) (Fig. 4.3) and the weighted-sum choice on it (Fig. 4.4)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hevgym.design.sweep import balanced as balanced_rows
from hevgym.design.sweep import source_counts
from hevgym.errors import ConfigError


def pareto_mask(objectives: np.typing.ArrayLike) -> np.ndarray:
    """Boolean mask of the non-dominated rows (every column minimised), O(N log N) in 2-D.

    A row is dominated if another is no worse in every objective and better in one.
    """
    f = np.asarray(objectives, dtype=float)
    if f.ndim != 2:
        raise ValueError(f"objectives must be (N, M), got shape {f.shape}")
    n = f.shape[0]
    mask = np.ones(n, dtype=bool)
    if f.shape[1] == 2:
        order = np.lexsort((f[:, 1], f[:, 0]))
        best = np.inf
        for i in order:
            if f[i, 1] < best:
                best = f[i, 1]
            else:
                mask[i] = False
        # Exact duplicates of a front point stay on the front.
        return mask | _duplicates_of(f, mask)
    for i in range(n):
        if mask[i]:
            dominated = np.all(f <= f[i], axis=1) & np.any(f < f[i], axis=1)
            if np.any(dominated):
                mask[i] = False
    return mask


def _duplicates_of(f: np.ndarray, mask: np.ndarray) -> np.ndarray:
    front = {tuple(row) for row in f[mask]}
    return np.array([tuple(row) in front for row in f])


def weighted_choice(j_f: np.ndarray, j_c: np.ndarray, alpha: float) -> int:
    """Index minimising J = J_f + alpha J_c (Eq. 4.3): the tangent point of Fig. 4.4."""
    return int(np.argmin(np.asarray(j_f) + alpha * np.asarray(j_c)))


def objectives(table: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the designs that may enter the front, and their J_f and J_c (Eq. 4.1-4.2).

    Those are the designs ECMS balanced on both cycles that meet every constraint of
    Table 4.7 (and follow both traces).

    Raises
    ------
    ConfigError
        If there is none.
    """
    balanced = balanced_rows(table)
    rows = np.flatnonzero(balanced & table["feasible"])
    if rows.size == 0:
        raise ConfigError(
            f"no balanced, feasible design among {len(balanced)} (balanced: {int(balanced.sum())})"
        )
    return rows, -table["mpg_combined"][rows], table["j_c"][rows]


def pareto_study(
    table: dict[str, np.ndarray],
    alphas: list[float] | tuple[float, ...],
    sources: list[str] | tuple[str, ...] | None = None,
    figure: str | Path | None = None,
) -> dict[str, Any]:
    """The front in (J_f, J_c) and the weighted-sum choices of a (pooled) sweep table.

    Parameters
    ----------
    table
        Rows as :func:`hevgym.design.sweep.load_table` gives them (one or several sweeps,
        each design once).
    alphas
        Weights of J_c in J (Eq. 4.3), one choice each.
    sources
        Names of the table's sources, in the order of its ``source`` column, for the
        per-source counts and to say where each front design comes from.
    figure
        Where to draw Fig. 4.3 (:func:`hevgym.design.plots.pareto_figure`), if given.

    Returns
    -------
    dict
        ``front`` (the non-dominated feasible designs, by increasing J_c: ``x``, ``j_f``,
        ``j_c``, both MPGs, ``source`` and ``idx``), ``choices`` (one per alpha, keyed
        ``"alpha=<alpha>"``, the same fields and ``j``), the counts ``n_designs``,
        ``n_balanced`` and ``n_feasible``, ``sources`` (the same counts per source) and
        ``plot`` (the figure's path, with ``figure``).
        Only the designs of :func:`objectives` enter the front and the choices.

    Raises
    ------
    ConfigError
        If no design is balanced and feasible, or an alpha is negative.
    """
    bad = [a for a in alphas if not a >= 0]
    if bad:
        raise ConfigError(f"alpha={bad[0]!r} must be >= 0 (the weight of J_c, Eq. 4.3)")
    rows, j_f, j_c = objectives(table)
    balanced = balanced_rows(table)
    ok = np.zeros_like(balanced)
    ok[rows] = True
    names = list(sources) if sources is not None else None

    def record(i: int) -> dict[str, Any]:
        r = rows[i]
        k = int(table["source"][r]) if "source" in table else 0
        return {
            "x": table["x"][r].tolist(),
            "j_f": float(j_f[i]),
            "j_c": float(j_c[i]),
            "mpg_udds": float(table["mpg_udds"][r]),
            "mpg_hwfet": float(table["mpg_hwfet"][r]),
            "source": names[k] if names else k,
            "idx": int(table["idx"][r]),
        }

    mask = pareto_mask(np.column_stack([j_f, j_c]))
    front = sorted((record(i) for i in np.flatnonzero(mask)), key=lambda r: r["j_c"])
    choices = {}
    for alpha in alphas:
        i = weighted_choice(j_f, j_c, alpha)
        choices[f"alpha={alpha:g}"] = record(i) | {"j": float(j_f[i] + alpha * j_c[i])}
    out: dict[str, Any] = {
        "front": front,
        "choices": choices,
        "n_designs": len(balanced),
        "n_balanced": int(balanced.sum()),
        "n_feasible": int(ok.sum()),
    }
    if names:
        out["sources"] = source_counts(table, names, balanced=balanced, feasible=ok)
    if figure is not None:
        from hevgym.design.plots import pareto_figure

        pareto_figure(j_f, j_c, mask, figure)
        out["plot"] = str(figure)
    return out
