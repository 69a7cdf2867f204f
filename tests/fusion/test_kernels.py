"""The compiled kernels' building blocks against numpy: the polynomial atan2 and the cell selection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.fusion import _kernels

pytestmark = pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not importable")

finite = st.floats(-1e6, 1e6, allow_nan=False, width=32)


@settings(max_examples=300, deadline=None)
@given(finite, finite)
def test_atan2_matches_numpy(y, x):
    got = float(_kernels._atan2(np.float32(y), np.float32(x)))
    want = float(np.arctan2(np.float64(np.float32(y)), np.float64(np.float32(x))))
    assert abs(got - want) <= 3e-7 or abs(abs(got - want) - 2 * np.pi) <= 3e-7  # +-pi on the negative x axis


def test_atan2_dense_grid_and_signed_zeros():
    t = np.linspace(-np.pi, np.pi, 100001)
    y, x = np.sin(t).astype(np.float32), np.cos(t).astype(np.float32)
    got = np.array([_kernels._atan2(a, b) for a, b in zip(y[::7], x[::7])], dtype=np.float64)
    want = np.arctan2(y[::7].astype(np.float64), x[::7].astype(np.float64))
    err = np.abs(got - want)
    err = np.minimum(err, np.abs(err - 2 * np.pi))
    assert err.max() < 3e-7
    assert _kernels._atan2(np.float32(-0.0), np.float32(-1.0)) == np.float32(-np.pi)  # as libm
    assert _kernels._atan2(np.float32(0.0), np.float32(0.0)) == 0.0


def test_select_cells_threshold_and_cap():
    rng = np.random.default_rng(0)
    heat = (rng.random((5, 64)) ** 4).astype(np.float32)
    heat[1] = 0.0  # nothing positive: no cell
    heat[2] *= 0.1
    heat[2, :10] = 0.5  # ten equal largest values, cap 8: ties at the cap are all kept
    start, cells, values = _kernels.select_cells(heat, 0.05, 8)
    for r in range(5):
        got = set(cells[start[r]:start[r + 1]].tolist())
        row = heat[r]
        keep = (row > 0) & (row >= 0.05 * row.max())
        if keep.sum() > 8:
            keep &= row >= np.sort(row)[::-1][7]
        assert got == set(np.nonzero(keep)[0].tolist()), r
        assert np.array_equal(values[start[r]:start[r + 1]], row[cells[start[r]:start[r + 1]]])
    assert start[2] == start[1]  # the empty row
    assert start[3] - start[2] == 10
