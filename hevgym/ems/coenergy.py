"""Modal EM force and stiffness by the co-energy method (Section 2.2, Eq. 2.9-2.16),
and the regressions of Section 2.4.1 (Eq. 2.27, 2.30).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hevgym.errors import ConfigError, check_range

__all__ = [
    "CurrentFit",
    "GapFit",
    "device_coefficients",
    "fit_alpha_gamma",
    "fit_current_quadratic",
    "modal_force_stiffness",
]

CoEnergy = Callable[[np.ndarray, float], np.ndarray]


def modal_force_stiffness(
    coenergy: CoEnergy,
    n_modes: int,
    current_a: float,
    dq: float | np.ndarray = 1e-6,
    mixed: str = "central",
) -> tuple[np.ndarray, np.ndarray]:
    """Modal EM force ``f_0`` and stiffness ``K_e`` at ``q = 0`` by finite differences.

    Parameters
    ----------
    coenergy : callable
        ``W'(q, i)`` [J]: ``q`` of shape ``(batch, n_modes)`` [m kg^1/2], ``i`` [A];
        returns shape ``(batch,)``. All stencil points go in one call.
    n_modes : int
        Number of modal coordinates.
    current_a : float
        Current at which the derivatives are taken [A].
    dq : float or ndarray
        Perturbation per mode ``Delta q_i`` [m kg^1/2].
    mixed : {"central", "seed"}
        Off-diagonal stencil: ``"central"`` (default) uses
        ``[W'(+i+j) - W'(+i-j) - W'(-i+j) + W'(-i-j)] / (4 dq_i dq_j)``, second-order
        accurate like Eq. (2.12)-(2.13); ``"seed"`` is Eq. (2.14) as printed,
        ``[W'(dq_ij) + W'(0) - W'(dq_i) - W'(dq_j)] / (dq_i dq_j)``, a one-sided mixed
        difference with an O(dq) error (it is centred at ``(dq_i/2, dq_j/2)``, not 0).

    Returns
    -------
    (f0, k_e) : tuple of ndarray
        ``f0`` shape ``(n_modes,)`` [m kg^1/2 s^-2], Eq. (2.10)/(2.12); ``k_e`` shape
        ``(n_modes, n_modes)`` [s^-2], Eq. (2.11)/(2.13)/(2.14). Symmetric.
    """
    if int(n_modes) != n_modes or n_modes < 1:
        raise ConfigError(f"n_modes={n_modes!r} is outside the valid range [1, inf)")
    if mixed not in ("central", "seed"):
        raise ConfigError(f"mixed={mixed!r} is not one of 'central', 'seed'")
    n = int(n_modes)
    d = np.broadcast_to(np.asarray(dq, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise ConfigError(f"dq={dq!r} is outside the valid range (0, inf)")
    eye = np.eye(n) * d
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    pts = [np.zeros(n)] + [eye[i] for i in range(n)] + [-eye[i] for i in range(n)]
    for i, j in pairs:
        if mixed == "central":
            pts += [eye[i] + eye[j], eye[i] - eye[j], -eye[i] + eye[j], -eye[i] - eye[j]]
        else:
            pts += [eye[i] + eye[j]]
    w = np.asarray(coenergy(np.array(pts), current_a), dtype=float).reshape(-1)
    if w.size != len(pts):
        raise ConfigError(f"coenergy returned {w.size} values for {len(pts)} points")
    w0, wp, wm = w[0], w[1 : n + 1], w[n + 1 : 2 * n + 1]
    f0 = (wp - wm) / (2.0 * d)  # Eq. (2.12)
    ke = np.diag((wp + wm - 2.0 * w0) / d**2)  # Eq. (2.13)
    rest = w[2 * n + 1 :]
    for k, (i, j) in enumerate(pairs):
        if mixed == "central":
            a, b, c, e = rest[4 * k : 4 * k + 4]
            ke[i, j] = (a - b - c + e) / (4.0 * d[i] * d[j])
        else:
            ke[i, j] = (rest[k] + w0 - wp[i] - wp[j]) / (d[i] * d[j])  # Eq. (2.14)
        ke[j, i] = ke[i, j]
    return f0, ke


@dataclass(frozen=True)
class CurrentFit:
    """Least-squares fit ``y = a i^2`` through the origin (Eq. 2.27).

    Attributes
    ----------
    a : float
        Coefficient (``a_f`` [m kg^1/2 s^-2 A^-2] or ``a_k`` [s^-2 A^-2]).
    rel_rms : float
        RMS residual relative to the RMS of ``y``.
    """

    a: float
    rel_rms: float


def fit_current_quadratic(current_a: np.ndarray, y: np.ndarray) -> CurrentFit:
    """Fit ``y = a i^2`` (Eq. 2.27) by least squares."""
    i = np.asarray(current_a, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if i.size != y.size or i.size < 1 or not np.any(i != 0):
        raise ConfigError("current_a and y must have the same, non-zero length and i != 0")
    x = i**2
    a = float(x @ y / (x @ x))
    rms = np.sqrt(np.mean((y - a * x) ** 2)) / (np.sqrt(np.mean(y**2)) + 1e-300)
    return CurrentFit(a, float(rms))


@dataclass(frozen=True)
class GapFit:
    """Fit of Eq. (2.30), ``W' = gamma i^2 / (alpha q + 1)^2``.

    Attributes
    ----------
    alpha : float
        [m^-1 kg^-1/2]
    gamma : float
        [J A^-2]
    coenergy_rel_rms, force_rel_rms : float
        RMS errors of the co-energy and of the Eq. (2.31) force (against the central
        difference of the data in ``q``, when the data hold at least three ``q`` values
        at each current), relative to the RMS of the data (Fig. 2.6).
    """

    alpha: float
    gamma: float
    coenergy_rel_rms: float
    force_rel_rms: float

    def coenergy(self, q: np.ndarray, current_a: np.ndarray) -> np.ndarray:
        """Eq. (2.30) [J]."""
        return self.gamma * np.asarray(current_a) ** 2 / (self.alpha * np.asarray(q) + 1.0) ** 2

    def force(self, q: np.ndarray, current_a: np.ndarray) -> np.ndarray:
        """Eq. (2.31) [m kg^1/2 s^-2]."""
        i2 = np.asarray(current_a) ** 2
        return -2.0 * self.alpha * self.gamma * i2 / (self.alpha * np.asarray(q) + 1.0) ** 3


def fit_alpha_gamma(q: np.ndarray, current_a: np.ndarray, coenergy: np.ndarray) -> GapFit:
    """Fit Eq. (2.30) to co-energies ``W'(q, i)`` on a grid (Section 2.4.1.2).

    Parameters
    ----------
    q : ndarray, shape (n_q,)
        Modal displacements [m kg^1/2], distinct (any order: sorted here, with the
        columns of ``coenergy``, before the force is differenced).
    current_a : ndarray, shape (n_i,)
        Currents [A], non-zero.
    coenergy : ndarray, shape (n_i, n_q)
        Co-energies [J].

    Notes
    -----
    ``i / sqrt(W') = (1 + alpha q) / sqrt(gamma)`` is linear in ``q``, which gives the
    start; ``scipy.optimize.least_squares`` then minimises the relative co-energy error.
    """
    from scipy.optimize import least_squares

    q = np.asarray(q, dtype=float).ravel()
    cur = np.asarray(current_a, dtype=float).ravel()
    w = np.asarray(coenergy, dtype=float)
    if w.shape != (cur.size, q.size) or q.size < 2:
        raise ConfigError(f"coenergy must have shape (n_i, n_q)={(cur.size, q.size)}, n_q >= 2")
    if np.any(w <= 0) or np.any(cur == 0):
        raise ConfigError("coenergy must be positive and current_a non-zero")
    order = np.argsort(q, kind="stable")
    q, w = q[order], w[:, order]
    if np.any(np.diff(q) <= 0) or not np.all(np.isfinite(q)):
        raise ConfigError(f"q={q!r} must hold distinct finite modal displacements")
    for k, c in enumerate(cur):
        check_range(f"current_a[{k}]", abs(c), 1e-30, None)
    qq = np.broadcast_to(q, w.shape).ravel()
    y = (np.abs(cur)[:, None] / np.sqrt(w)).ravel()
    slope, icpt = np.polyfit(qq, y, 1)
    x0 = [slope / icpt, 1.0 / icpt**2]
    i2 = (cur**2)[:, None]

    def resid(p):
        return (p[1] * i2 / (p[0] * q[None, :] + 1.0) ** 2 / w - 1.0).ravel()

    sol = least_squares(resid, x0, x_scale=np.abs(x0), method="lm")
    alpha, gamma = (float(v) for v in sol.x)
    fit = GapFit(alpha, gamma, 0.0, 0.0)
    model = fit.coenergy(q[None, :], cur[:, None])
    w_rms = float(np.sqrt(np.mean((model - w) ** 2)) / np.sqrt(np.mean(w**2)))
    f_rms = float("nan")
    if q.size >= 3:
        fd = (w[:, 2:] - w[:, :-2]) / (q[2:] - q[:-2])
        fm = fit.force(q[None, 1:-1], cur[:, None])
        f_rms = float(np.sqrt(np.mean((fm - fd) ** 2)) / np.sqrt(np.mean(fd**2)))
    return GapFit(alpha, gamma, w_rms, f_rms)


def device_coefficients(
    coenergy: CoEnergy,
    currents_a: np.ndarray,
    dq: float,
    q_grid: np.ndarray,
) -> dict:
    """Eq. (2.27) and (2.30) coefficients of a single-mode device from its co-energy.

    Parameters
    ----------
    coenergy : callable
        ``W'(q, i)`` as in :func:`modal_force_stiffness` (one mode).
    currents_a : ndarray
        Currents for the ``f_0(i)``, ``k_e(i)`` regression [A].
    dq : float
        Finite-difference step [m kg^1/2].
    q_grid : ndarray
        Modal displacements for the ``alpha, gamma`` fit [m kg^1/2].

    Returns
    -------
    dict
        ``f0`` and ``k_e`` per current, ``a_f``/``a_k`` (:class:`CurrentFit`) and
        ``gap_fit`` (:class:`GapFit`).
    """
    cur = np.asarray(currents_a, dtype=float).ravel()
    f0, ke = [], []
    for i in cur:
        f, k = modal_force_stiffness(coenergy, 1, float(i), dq)
        f0.append(f[0])
        ke.append(k[0, 0])
    f0, ke = np.array(f0), np.array(ke)
    q = np.asarray(q_grid, dtype=float).ravel()
    nz = cur[cur != 0]
    w = np.array([coenergy(q[:, None], float(i)) for i in nz])
    return {
        "f0": f0,
        "k_e": ke,
        "a_f": fit_current_quadratic(cur, f0),
        "a_k": fit_current_quadratic(cur, ke),
        "gap_fit": fit_alpha_gamma(q, nz, w),
    }
