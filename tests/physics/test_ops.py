"""The single-value fast paths of :mod:`hevgym.physics._ops` give NumPy's results exactly."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hevgym.params import preset
from hevgym.physics import _ops as ops
from hevgym.physics import battery

SPECIAL = [0.0, -0.0, 1.0, -1.0, 2.5, np.inf, -np.inf, np.nan]
VALUES = [np.float64(x) for x in SPECIAL] + SPECIAL


def _same(a, b) -> bool:
    """Equal value, NaN where NaN, and the same sign of zero."""
    a, b = np.asarray(a), np.asarray(b)
    if np.isnan(a) or np.isnan(b):
        return bool(np.isnan(a) and np.isnan(b))
    return bool(a == b and np.signbit(a) == np.signbit(b))


@pytest.mark.parametrize(("fast", "ref"), [(ops.maximum, np.maximum), (ops.minimum, np.minimum)])
def test_maximum_and_minimum_match_numpy_on_special_values(fast, ref):
    for a, b in itertools.product(VALUES, VALUES):
        out = fast(a, b)
        assert type(out) is type(a) or type(out) is type(b), (a, b, type(out))
        assert _same(out, ref(a, b)), (a, b, out, ref(a, b))


def test_fmax_matches_numpy_on_special_values():
    for a, b in itertools.product(VALUES, VALUES):
        out = ops.fmax(a, b)
        assert type(out) is type(a) or type(out) is type(b), (a, b, type(out))
        assert _same(out, np.fmax(np.float64(a), np.float64(b))), (a, b, out)
    x = np.array([-1.0, 0.0, -0.0, np.nan])
    np.testing.assert_array_equal(ops.fmax(x, 0.0), np.fmax(x, 0.0))


def test_logical_not_and_eq_match_numpy_on_booleans():
    flags = [True, False, np.True_, np.False_]
    for a in flags:
        want = np.logical_not(a)
        assert ops.logical_not(a) == want and type(ops.logical_not(a)) is type(a), a
    for a, b in itertools.product(flags, flags):
        assert ops.logical_eq(a, b) is np.equal(a, b), (a, b)
    x = np.array([True, False])
    np.testing.assert_array_equal(ops.logical_not(x), [False, True])
    np.testing.assert_array_equal(ops.logical_eq(x, np.True_), [True, False])
    np.testing.assert_array_equal(ops.logical_eq(True, x), [True, False])


def test_clip_matches_numpy_on_special_values():
    for x, lo, hi in itertools.product(VALUES, VALUES, VALUES):
        assert _same(ops.clip(x, lo, hi), np.clip(x, lo, hi)), (x, lo, hi)


def test_where_picks_like_numpy_and_keeps_numpy_semantics():
    for c, a, b in itertools.product([True, False, np.True_, np.False_], VALUES, VALUES):
        out = ops.where(c, a, b)
        assert _same(out, np.where(c, a, b))
        assert out is (a if c else b)  # the value chosen, as it is (no conversion)
    assert ops.where(True, 8, 0) == 8  # integer flags stay integers


def test_arrays_take_numpy_itself():
    x = np.array([-1.0, 0.0, 2.0, np.nan])
    np.testing.assert_array_equal(ops.maximum(x, 0.0), np.maximum(x, 0.0))
    np.testing.assert_array_equal(ops.minimum(0.5, x), np.minimum(0.5, x))
    np.testing.assert_array_equal(ops.clip(x, 0.0, 1.0), np.clip(x, 0.0, 1.0))
    np.testing.assert_array_equal(ops.where(x > 0, x, -x), np.where(x > 0, x, -x))
    assert ops.any_true(x > 1.0) and not ops.all_true(x > 1.0)
    assert ops.shape_of(x) == (4,) and ops.shape_of(np.float64(1.0)) == ()


def test_as_float_and_as_bool():
    assert type(ops.as_float(3)) is float and ops.as_float(3) == 3.0
    assert type(ops.as_float(np.asarray(2.0))) is float
    assert ops.as_float(np.float32(0.1)) == np.float64(np.float32(0.1))
    assert type(ops.as_float(np.float64(0.5))) is float
    x = np.arange(3.0)
    assert ops.as_float(x) is x
    np.testing.assert_array_equal(ops.as_float([1, 2]), [1.0, 2.0])
    assert type(ops.as_bool(True)) is bool and type(ops.as_bool(np.True_)) is np.bool_
    assert type(ops.as_bool(1)) is np.bool_
    np.testing.assert_array_equal(ops.as_bool([0, 1]), [False, True])


def test_pack_values_are_the_cell_tables_times_the_cells_in_series():
    bp = preset("sedan-ch3").battery
    soc = np.linspace(0.0, 1.0, 23)
    pack = battery.pack_values(bp, soc)
    n, table = bp.cells_in_series, bp.soc_breakpoints
    np.testing.assert_array_equal(pack.ocv_v, n * np.interp(soc, table, bp.cell_ocv_v))
    r_dis = n * np.interp(soc, table, bp.cell_discharge_resistance_ohm)
    r_chg = n * np.interp(soc, table, bp.cell_charge_resistance_ohm)
    np.testing.assert_array_equal(pack.discharge_resistance_ohm, r_dis)
    np.testing.assert_array_equal(pack.charge_resistance_ohm, r_chg)
    p_bus = np.linspace(-6e4, 6e4, 23)
    np.testing.assert_array_equal(battery.resistance_ohm(bp, soc, p_bus),
                                  np.where(p_bus >= 0.0, r_dis, r_chg))  # fmt: skip
    given, looked_up = battery.solve(bp, soc, p_bus, pack), battery.solve(bp, soc, p_bus)
    for a, b in zip(given, looked_up, strict=True):
        np.testing.assert_array_equal(a, b)


def test_interp_is_numpys():
    xp = np.array([0.0, 0.1, 0.5, 0.9, 1.0])
    fp = np.array([3.0, 3.4, 3.7, 4.0, 4.2])
    x = np.concatenate([np.linspace(-0.5, 1.5, 401), xp, [np.nan, np.inf, -np.inf]])
    np.testing.assert_array_equal(ops.interp(x, xp, fp), np.interp(x, xp, fp))
    for xi in x:
        out = ops.interp(xi, xp, fp)
        assert type(out) is float and _same(out, np.interp(xi, xp, fp))


def test_sqrt_and_log_match_numpy_on_single_values():
    values = [*SPECIAL, 1e-300, 7.0, 1e300, -3.0]
    for x in values + [np.float64(v) for v in values]:
        with np.errstate(invalid="ignore", divide="ignore"):
            want_sqrt, want_log = np.sqrt(np.float64(x)), np.log(np.float64(x))
            got_log = ops.log(x)
        got_sqrt = ops.sqrt(x)
        assert type(got_sqrt) is float and _same(got_sqrt, want_sqrt), x
        assert type(got_log) is float and _same(got_log, want_log), x
    x = np.array([0.0, 2.0, 9.0])
    np.testing.assert_array_equal(ops.sqrt(x), np.sqrt(x))
    np.testing.assert_array_equal(ops.log(x[1:]), np.log(x[1:]))
