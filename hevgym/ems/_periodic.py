"""Batched propagation of linear, 2-periodic second-order systems (private helpers).

The systems are ``x'' + c x' + p(tau) x = r(tau)`` on one period ``tau in [0, 2 pi]``
with state ``z = [x, x']``. Each step is a fourth-order Magnus step: the generator is
sampled at the two Gauss-Legendre nodes of the step, and its exponential is taken in
closed form (2 x 2), so the constant part of the dynamics (stiffness, damping) is
integrated exactly and only the time variation of ``p`` and ``r`` carries the O(h^4)
error. Everything is elementwise numpy over a leading batch axis and the step axis;
the step products are reduced by pairwise (tree) multiplication or a Hillis-Steele
prefix scan, so no Python loop runs over the batch or over the steps.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
_GAUSS = (0.5 - math.sqrt(3.0) / 6.0, 0.5 + math.sqrt(3.0) / 6.0)


def gauss_nodes(steps: int) -> np.ndarray:
    """Return the Gauss-node times, shape ``(steps, 2)``, of a uniform grid on [0, 2 pi]."""
    h = TWO_PI / steps
    start = h * np.arange(steps)[:, None]
    return start + h * np.asarray(_GAUSS)[None, :]


def choose_steps(rate: float, minimum: int = 64, h_rate: float = 0.2) -> int:
    """Power-of-two step count with ``h * rate <= h_rate`` (rate: largest |eigenvalue|)."""
    needed = max(minimum, math.ceil(TWO_PI * max(rate, 0.0) / h_rate))
    return 1 << (needed - 1).bit_length()


def _sinh_over(r: np.ndarray) -> np.ndarray:
    safe = np.where(r < 1e-6, 1.0, r)
    return np.where(r < 1e-6, 1.0 + r * r / 6.0, np.sinh(safe) / safe)


def expm2(x11, x12, x21, x22):
    """Closed-form exponential of 2 x 2 matrices given elementwise.

    With ``m = tr/2`` and ``Y = X - m I`` one has ``Y^2 = sigma I``, so
    ``exp(X) = e^m (C I + S Y)`` with ``C = cosh(sqrt(sigma))``,
    ``S = sinh(sqrt(sigma)) / sqrt(sigma)`` (trigonometric when ``sigma < 0``).
    Returns the four entries and ``exp(X) - I`` computed without cancellation.
    """
    m = 0.5 * (x11 + x22)
    y11 = 0.5 * (x11 - x22)
    sigma = y11 * y11 + x12 * x21
    r = np.sqrt(np.abs(sigma))
    pos = sigma > 0
    with np.errstate(over="ignore", invalid="ignore"):
        c = np.where(pos, np.cosh(r), np.cos(r))
        cm1 = np.where(pos, 2.0 * np.sinh(0.5 * r) ** 2, -2.0 * np.sin(0.5 * r) ** 2)
        s = np.where(pos, _sinh_over(r), np.sinc(r / math.pi))
    em = np.exp(m)
    e11 = em * (c + s * y11)
    e22 = em * (c - s * y11)
    e12 = em * s * x12
    e21 = em * s * x21
    # exp(X) - I on the diagonal: e^m C - 1 = expm1(m) C + (C - 1)
    d = np.expm1(m) * c + cm1
    return e11, e12, e21, e22, d + em * s * y11, d - em * s * y11


def _phi1_apply(x11, x12, x21, x22, em11, e12, e21, em22, u, v):
    """Apply ``phi1(X) = X^{-1} (exp(X) - I)`` to the vector ``(u, v)`` elementwise.

    ``em11``/``em22`` are the diagonal entries of ``exp(X) - I``. Where ``det X`` is
    tiny relative to ``|X|^2`` a Taylor series (to ``X^6``) is used instead.
    """
    w1 = em11 * u + e12 * v
    w2 = e21 * u + em22 * v
    det = x11 * x22 - x12 * x21
    scale = x11 * x11 + x12 * x12 + x21 * x21 + x22 * x22
    small = np.abs(det) <= 1e-8 * scale
    safe = np.where(small, 1.0, det)
    a1 = (x22 * w1 - x12 * w2) / safe
    a2 = (-x21 * w1 + x11 * w2) / safe
    if np.any(small):
        # phi1(X) = sum_k X^k / (k+1)!
        t1, t2 = u.copy(), v.copy()
        s1, s2 = u.copy(), v.copy()
        fact = 1.0
        for k in range(1, 8):
            t1, t2 = x11 * t1 + x12 * t2, x21 * t1 + x22 * t2
            fact *= k + 1
            s1 = s1 + t1 / fact
            s2 = s2 + t2 / fact
        a1 = np.where(small, s1, a1)
        a2 = np.where(small, s2, a2)
    return a1, a2


def magnus_generator(p: np.ndarray, c: np.ndarray, steps: int):
    """Fourth-order Magnus exponent of ``[[0, 1], [-p, -c]]`` for every step.

    ``p`` has shape ``(..., steps, 2)`` (values at the two Gauss nodes), ``c`` broadcasts
    against ``(..., 1)``. Returns the four entries of Omega, shape ``(..., steps)``.
    """
    h = TWO_PI / steps
    kappa = math.sqrt(3.0) * h * h / 12.0
    p1, p2 = p[..., 0], p[..., 1]
    dp = p1 - p2
    c = np.asarray(c, dtype=float)
    o11 = -kappa * dp
    o12 = np.full_like(p1, h)
    o21 = -0.5 * h * (p1 + p2) + kappa * c * dp
    o22 = -h * c + kappa * dp
    return o11, o12, o21, o22


def monodromy(p: np.ndarray, c: np.ndarray, steps: int):
    """Monodromy matrices (four entries, shape ``p.shape[:-2]``) of ``x'' + c x' + p x = 0``."""
    o = magnus_generator(p, c, steps)
    m11, m12, m21, m22 = expm2(*o)[:4]
    while m11.shape[-1] > 1:
        if m11.shape[-1] % 2:  # pad with identity so pairs line up
            pad = [(0, 0)] * (m11.ndim - 1) + [(0, 1)]
            m11, m22 = (np.pad(a, pad, constant_values=1.0) for a in (m11, m22))
            m12, m21 = (np.pad(a, pad) for a in (m12, m21))
        a11, a12, a21, a22 = (a[..., 0::2] for a in (m11, m12, m21, m22))  # earlier
        b11, b12, b21, b22 = (a[..., 1::2] for a in (m11, m12, m21, m22))  # later
        m11, m12, m21, m22 = (
            b11 * a11 + b12 * a21,
            b11 * a12 + b12 * a22,
            b21 * a11 + b22 * a21,
            b21 * a12 + b22 * a22,
        )
    return m11[..., 0], m12[..., 0], m21[..., 0], m22[..., 0]


#: Largest multiplier modulus still counted stable: 1 + this. Undamped (c = 0) systems
#: have their stable multipliers on the unit circle (Liouville: mu_1 mu_2 = 1), where
#: ``|mu| < 1`` would be decided by round-off; above it a solution grows.
STABILITY_TOLERANCE = 1e-9


def is_stable(max_abs_multiplier):
    """True where no solution grows: ``max |mu| <= 1 + STABILITY_TOLERANCE``.

    Asymptotically stable where ``c > 0`` (then ``max |mu| < 1``); bounded where ``c = 0``.
    """
    return np.asarray(max_abs_multiplier) <= 1.0 + STABILITY_TOLERANCE


def max_abs_eig2(m11, m12, m21, m22) -> np.ndarray:
    """Largest eigenvalue modulus of 2 x 2 matrices given elementwise."""
    half_tr = 0.5 * (m11 + m22)
    det = m11 * m22 - m12 * m21
    disc = half_tr * half_tr - det
    root = np.sqrt(np.abs(disc))
    real = np.abs(half_tr) + root  # real eigenvalues: |tr/2| + sqrt(disc)
    cplx = np.sqrt(np.abs(det))  # complex pair: modulus sqrt(det)
    return np.where(disc >= 0, real, cplx)


def affine_orbit(p: np.ndarray, c: np.ndarray, r: np.ndarray, steps: int):
    """Periodic orbit of ``x'' + c x' + p x = r`` (batched over leading axes).

    Parameters
    ----------
    p, r : ndarray, shape ``(..., steps, 2)``
        Stiffness and forcing at the Gauss nodes of each step.
    c : ndarray
        Damping, broadcastable against ``p.shape[:-2] + (1,)``.

    Returns
    -------
    x : ndarray, shape ``(..., steps + 1)``
        Displacement on the step grid of the periodic solution, from
        ``z(0) = (I - Phi)^{-1} z_p(2 pi)`` (one linear solve replaces the time march).
    monodromy : tuple of four ndarrays
        The homogeneous monodromy matrix entries.
    """
    h = TWO_PI / steps
    kappa = math.sqrt(3.0) * h * h / 12.0
    o11, o12, o21, o22 = magnus_generator(p, c, steps)
    r1, r2 = r[..., 0], r[..., 1]
    dr = r1 - r2
    c = np.asarray(c, dtype=float)
    wb1 = kappa * dr
    wb2 = 0.5 * h * (r1 + r2) - kappa * c * dr
    e11, e12, e21, e22, em11, em22 = expm2(o11, o12, o21, o22)
    g1, g2 = _phi1_apply(o11, o12, o21, o22, em11, e12, e21, em22, wb1, wb2)
    # inclusive Hillis-Steele scan of the affine step maps z -> E z + g
    n = steps
    d = 1
    while d < n:
        a = [x[..., :-d] for x in (e11, e12, e21, e22, g1, g2)]  # earlier maps
        b = [x[..., d:] for x in (e11, e12, e21, e22, g1, g2)]  # later maps
        n11 = b[0] * a[0] + b[1] * a[2]
        n12 = b[0] * a[1] + b[1] * a[3]
        n21 = b[2] * a[0] + b[3] * a[2]
        n22 = b[2] * a[1] + b[3] * a[3]
        ng1 = b[0] * a[4] + b[1] * a[5] + b[4]
        ng2 = b[2] * a[4] + b[3] * a[5] + b[5]
        e11, e12, e21, e22, g1, g2 = (
            np.concatenate([x[..., :d], y], axis=-1)
            for x, y in zip(
                (e11, e12, e21, e22, g1, g2), (n11, n12, n21, n22, ng1, ng2), strict=True
            )
        )
        d *= 2
    p11, p12, p21, p22 = (x[..., -1] for x in (e11, e12, e21, e22))
    q1, q2 = g1[..., -1], g2[..., -1]
    # (I - Phi) z0 = g(2 pi)
    a11, a12, a21, a22 = 1.0 - p11, -p12, -p21, 1.0 - p22
    det = a11 * a22 - a12 * a21
    with np.errstate(divide="ignore", invalid="ignore"):
        z1 = (a22 * q1 - a12 * q2) / det
        z2 = (-a21 * q1 + a11 * q2) / det
    x = e11 * z1[..., None] + e12 * z2[..., None] + g1
    x = np.concatenate([z1[..., None], x], axis=-1)
    return x, (p11, p12, p21, p22)
