"""Elementwise primitives of the batch-first physics, cheap on a single value.

The physics is written once, batch-first: every function takes arrays of any broadcastable
shape, scalars included. On a batch NumPy's cost per call is small against the work; on a
single value (one env stepping) it is everything: ``np.where`` on scalars costs about
2 us and returns a 0-d array on which every later operation costs five times what it does
on a NumPy scalar, ``np.clip`` about 5 us, ``np.asarray`` 0.3 us. A powertrain step makes
hundreds of such calls.

These primitives give NumPy's results bit for bit (same IEEE operations, same NaN and
signed-zero rules) and take a fast path when no argument is an array: a single value
becomes a Python float, on which arithmetic is the same IEEE double arithmetic at a third
of a NumPy scalar's cost (70 ns a product on ``np.float64``, 23 ns on ``float``) and a
twentieth of a 0-d array's. One difference remains: a float division by zero raises
``ZeroDivisionError`` where NumPy gives inf. The single-value paths divide only by
positive parameters or guarded values; the one that can reach zero
(``powertrain.eecvt._smaller_root``) divides on NumPy scalars there. They are dispatch,
not physics: no formula lives here.
"""

from __future__ import annotations

import math

import numpy as np

try:  # np.interp's compiled kernel; the wrapper's checks cost 1 us a call (NumPy >= 2.0)
    from numpy._core.multiarray import interp as _compiled_interp
except ImportError:  # pragma: no cover - older NumPy keeps it elsewhere; the wrapper is fine
    _compiled_interp = None

_ND = np.ndarray
_F64 = np.float64
_PLAIN = (np.float64, int, bool, np.bool_, np.int64, np.float32, np.int32)


def as_float(x):
    """``np.asarray(x, dtype=float)``, but a single value becomes a Python float.

    Arrays of float64 pass through unchanged (no copy, like ``np.asarray``); 0-d arrays
    become scalars (same value; a scalar is immutable like the values the physics returns).
    """
    t = type(x)
    if t is float:
        return x
    if t is _ND:
        if x.dtype == _F64:
            return float(x) if x.ndim == 0 else x
    elif t in _PLAIN:
        return float(x)
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a


def as_bool(x):
    """``np.asarray(x, dtype=bool)``; a single value stays the boolean it is (``bool`` or
    ``np.bool_``), others become an ``np.bool_`` scalar."""
    t = type(x)
    if t is np.bool_ or t is bool:
        return x
    a = np.asarray(x, dtype=bool)
    return a[()] if a.ndim == 0 else a


def where(cond, a, b):
    """``np.where(cond, a, b)``; on single values ``a if cond else b`` (no 0-d array).

    The value chosen is returned as it is.
    """
    if type(cond) is _ND or type(a) is _ND or type(b) is _ND:
        return np.where(cond, a, b)
    return a if cond else b


def maximum(a, b):
    """``np.maximum(a, b)``: NaN propagates; of two equal values (0 and -0) ``b``."""
    if type(a) is _ND or type(b) is _ND:
        return np.maximum(a, b)
    return a if (a > b or a != a) else b


def minimum(a, b):
    """``np.minimum(a, b)``: NaN propagates; of two equal values (0 and -0) ``b``."""
    if type(a) is _ND or type(b) is _ND:
        return np.minimum(a, b)
    return a if (a < b or a != a) else b


def fmax(a, b):
    """``np.fmax(a, b)``: a NaN is ignored (of two NaNs the first); of equal values ``a``.

    On single values the ufunc costs 0.7 us; the choice costs a comparison.
    """
    if type(a) is _ND or type(b) is _ND:
        return np.fmax(a, b)
    return a if (a >= b or b != b) else b


def logical_not(x):
    """``~x`` of booleans; a single value without the ufunc (0.4 us), a ``bool`` as a
    ``bool``, else as an ``np.bool_``."""
    if type(x) is _ND:
        return ~x
    if type(x) is bool:
        return not x
    return np.False_ if x else np.True_


def logical_eq(a, b):
    """``a == b`` of booleans; single values without the ufunc (0.6 us on two ``np.bool_``)."""
    if type(a) is _ND or type(b) is _ND:
        return a == b
    return np.True_ if (not a) is (not b) else np.False_


def clip(x, lo, hi):
    """``np.clip(x, lo, hi)``: NaN propagates; a value equal to a bound is kept (0 and -0)."""
    if type(x) is _ND or type(lo) is _ND or type(hi) is _ND:
        return np.clip(x, lo, hi)
    r = x
    if r < lo or lo != lo:  # a NaN bound gives NaN, as in NumPy
        r = lo
    if r > hi or hi != hi:
        r = hi
    return r


def any_true(x) -> bool:
    """``bool(np.any(x))`` without its wrapper (about 5 us on a single value)."""
    if type(x) is _ND:
        return bool(x.any())
    return bool(x)


def all_true(x) -> bool:
    """``bool(np.all(x))`` without its wrapper."""
    if type(x) is _ND:
        return bool(x.all())
    return bool(x)


def shape_of(x) -> tuple[int, ...]:
    """``np.shape(x)`` (a NumPy scalar's shape is ``()``; Python numbers too)."""
    s = getattr(x, "shape", None)
    return np.shape(x) if s is None else s


def interp(x, xp: np.ndarray, fp: np.ndarray):
    """``np.interp(x, xp, fp)`` for float64 tables ``xp`` (increasing) and ``fp`` (real).

    Calls the kernel ``np.interp`` calls, without the wrapper's complex-table check that
    tables of real numbers never need (a third of the cost on one value).
    """
    if _compiled_interp is None:  # pragma: no cover
        r = np.interp(x, xp, fp)
    else:
        r = _compiled_interp(x, xp, fp, None, None)
    return r if type(x) is _ND else float(r)


def sqrt(x):
    """``np.sqrt(x)``; a single value by ``math.sqrt`` (the same correctly rounded root),
    NaN for a negative one as NumPy gives."""
    if type(x) is _ND:
        return np.sqrt(x)
    if x >= 0.0:
        return math.sqrt(x)
    return math.nan if x < 0.0 else float(x)  # a NaN stays NaN


def log(x):
    """``np.log(x)``; a single value as a Python float of NumPy's own result."""
    if type(x) is _ND:
        return np.log(x)
    return float(np.log(x))
