"""Stability of the damped Mathieu equation (Section 2.3).

``x'' + c x' + (delta + eps cos t) x = 0``  (Eq. 2.24)

Floquet multipliers are the eigenvalues of the monodromy matrix, integrated over one
period 2 pi with a batched fourth-order Magnus integrator (closed-form 2 x 2 exponentials),
vectorised over any array of ``(delta, eps, c)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hevgym.ems import _periodic
from hevgym.errors import ConfigError, check_range

__all__ = [
    "StabilityChart",
    "floquet_max_multiplier",
    "mathieu_monodromy",
    "stability_chart",
    "transition_curves",
    "transition_stiffness",
]

_CHUNK = 4096


def transition_stiffness(zeta: float | np.ndarray, k_rom: float | np.ndarray) -> np.ndarray:
    """Parametric-excitation amplitude at the stability transition, Eq. (2.26).

    Parameters
    ----------
    zeta : float or ndarray
        Modal damping ratio [-], ``c_rom = 2 zeta sqrt(k_rom)``.
    k_rom : float or ndarray
        Mass-normalised modal stiffness [s^-2].

    Returns
    -------
    ndarray
        ``k_1,t = 4 zeta k_rom`` [s^-2].

    Notes
    -----
    At twice the natural frequency, ``delta = 1/4`` and Eq. (2.25) gives the threshold
    ``eps = c``, i.e. ``k_1 / omega^2 = c_rom / omega`` with ``omega = 2 omega_n``, so
    ``k_1,t = 2 c_rom omega_n = 4 zeta k_rom``. The mean EM stiffness ``k_0`` is ignored,
    as in the seed (with ``k_0 > 0`` the exact threshold is lower by
    ``sqrt(1 - k_0 / k_rom)``).
    """
    zeta = np.asarray(zeta, dtype=float)
    k_rom = np.asarray(k_rom, dtype=float)
    if np.any(zeta < 0) or np.any(~np.isfinite(zeta)):
        raise ConfigError(f"zeta={zeta!r} is outside the valid range [0, inf)")
    if np.any(k_rom <= 0) or np.any(~np.isfinite(k_rom)):
        raise ConfigError(f"k_rom={k_rom!r} is outside the valid range (0, inf)")
    return 4.0 * zeta * k_rom  # Eq. (2.26)


def transition_curves(eps: float | np.ndarray, c: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """First-order transition curves near ``delta = 1/4``, Eq. (2.25).

    Parameters
    ----------
    eps : float or ndarray
        Parametric-excitation amplitude [-].
    c : float
        Damping coefficient of Eq. (2.24) [-].

    Returns
    -------
    (delta_low, delta_high) : tuple of ndarray
        ``1/4 -+ sqrt(eps^2 - c^2) / 2``; NaN where ``|eps| < c`` (no instability tongue).
    """
    check_range("c", c, 0.0, None)
    eps = np.abs(np.asarray(eps, dtype=float))
    arg = eps * eps - c * c
    half = np.where(arg >= 0, 0.5 * np.sqrt(np.maximum(arg, 0.0)), np.nan)
    return 0.25 - half, 0.25 + half  # Eq. (2.25)


def _validate_steps(steps: int | None, rate: float) -> int:
    if steps is None:
        return _periodic.choose_steps(rate, h_rate=0.1)
    if int(steps) != steps or steps < 8:
        raise ConfigError(f"steps={steps!r} is outside the valid range [8, inf) (integer)")
    return int(steps)


def mathieu_monodromy(
    delta: float | np.ndarray,
    eps: float | np.ndarray,
    c: float | np.ndarray = 0.0,
    steps: int | None = None,
) -> np.ndarray:
    """Monodromy matrices of Eq. (2.24) over one period ``2 pi``.

    Parameters
    ----------
    delta, eps, c : float or ndarray
        Broadcast against each other; ``c >= 0``.
    steps : int, optional
        Magnus steps per period (default: a power of two with ``h |lambda| <= 0.1``).

    Returns
    -------
    ndarray, shape ``broadcast_shape + (2, 2)``
        ``Phi(2 pi)`` for the state ``[x, x']``.
    """
    delta, eps, c = np.broadcast_arrays(
        np.asarray(delta, dtype=float), np.asarray(eps, dtype=float), np.asarray(c, dtype=float)
    )
    for name, arr in (("delta", delta), ("eps", eps), ("c", c)):
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{name} must be finite, got {arr!r}")
    if np.any(c < 0):
        raise ConfigError(f"c={c!r} is outside the valid range [0, inf)")
    shape = delta.shape
    d, e, cc = (a.ravel() for a in (delta, eps, c))
    rate = float(np.sqrt(np.max(np.abs(d) + np.abs(e), initial=0.0)) + np.max(cc, initial=0.0))
    n = _validate_steps(steps, rate)
    cos_t = np.cos(_periodic.gauss_nodes(n))  # (n, 2)
    out = np.empty((d.size, 2, 2))
    for s in range(0, d.size, _CHUNK):
        sl = slice(s, s + _CHUNK)
        p = d[sl, None, None] + e[sl, None, None] * cos_t[None]
        m = _periodic.monodromy(p, cc[sl, None], n)
        out[sl, 0, 0], out[sl, 0, 1], out[sl, 1, 0], out[sl, 1, 1] = m
    return out.reshape(*shape, 2, 2)


def floquet_max_multiplier(
    delta: float | np.ndarray,
    eps: float | np.ndarray,
    c: float | np.ndarray = 0.0,
    steps: int | None = None,
) -> np.ndarray:
    """Largest Floquet-multiplier modulus of Eq. (2.24), batched.

    Parameters
    ----------
    delta, eps, c : float or ndarray
        Broadcast against each other; ``c >= 0``.
    steps : int, optional
        Magnus steps per period (see :func:`mathieu_monodromy`).

    Returns
    -------
    ndarray
        ``max |mu|`` of the monodromy's eigenvalues; the solution is asymptotically
        stable where it is below 1. ``mu_1 mu_2 = exp(-2 pi c)`` (Liouville).
    """
    m = mathieu_monodromy(delta, eps, c, steps)
    return _periodic.max_abs_eig2(m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1])


@dataclass(frozen=True)
class StabilityChart:
    """Floquet stability over a ``(delta, eps)`` grid.

    Attributes
    ----------
    delta : ndarray, shape (n_delta,)
    eps : ndarray, shape (n_eps,)
    c : float
    max_multiplier : ndarray, shape (n_eps, n_delta)
        ``max |mu|``; stable where < 1.
    """

    delta: np.ndarray
    eps: np.ndarray
    c: float
    max_multiplier: np.ndarray

    @property
    def stable(self) -> np.ndarray:
        """Boolean grid, True where no solution grows (:func:`_periodic.is_stable`): every
        multiplier inside the unit circle, or on it (to 1e-9) when ``c = 0``."""
        return _periodic.is_stable(self.max_multiplier)


def stability_chart(
    delta: np.ndarray | None = None,
    eps: np.ndarray | None = None,
    c: float = 0.0,
    steps: int | None = None,
) -> StabilityChart:
    """Stability chart of the damped Mathieu equation over a ``(delta, eps)`` grid.

    Parameters
    ----------
    delta : ndarray, optional
        Grid of ``delta`` (default 200 points on [-0.25, 1.5]).
    eps : ndarray, optional
        Grid of ``eps`` (default 200 points on [0, 1]).
    c : float
        Damping coefficient [-].
    steps : int, optional
        Magnus steps per period.

    Returns
    -------
    StabilityChart
    """
    check_range("c", c, 0.0, None)
    delta = np.linspace(-0.25, 1.5, 200) if delta is None else np.asarray(delta, dtype=float)
    eps = np.linspace(0.0, 1.0, 200) if eps is None else np.asarray(eps, dtype=float)
    if delta.ndim != 1 or eps.ndim != 1:
        raise ConfigError("delta and eps must be 1-D grids")
    mu = floquet_max_multiplier(delta[None, :], eps[:, None], c, steps)
    return StabilityChart(delta=delta, eps=eps, c=float(c), max_multiplier=mu)
