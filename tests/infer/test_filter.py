import numpy as np
import pytest

from adafuse.infer.filter import butterworth, interpolate_gaps


def test_interpolate_short_gaps_only():
    t = np.arange(40, dtype=float)
    x = np.stack([2 * t + 1, -t], -1)[:, None, :]  # (T, 1, 2), linear
    y = x.copy()
    y[5:8] = np.nan  # 3 frames: filled
    y[20:32] = np.nan  # 12 frames: too long
    y[:2] = np.nan  # the start: never extrapolated
    out = interpolate_gaps(y, max_gap=10, kind="linear")
    np.testing.assert_allclose(out[5:8], x[5:8])
    assert np.isnan(out[20:32]).all() and np.isnan(out[:2]).all()
    out_c = interpolate_gaps(y, max_gap=10, kind="cubic")
    np.testing.assert_allclose(out_c[5:8], x[5:8], atol=1e-9)  # a spline through a line is the line
    assert np.isnan(interpolate_gaps(y, max_gap=0)[5:8]).all()


def _amplitude(f_hz, fps=100.0, T=2000):
    t = np.arange(T) / fps
    x = np.sin(2 * np.pi * f_hz * t)[:, None]
    y = butterworth(x, fps, cutoff=6.0, order=4)[:, 0]
    mid = slice(T // 4, 3 * T // 4)
    return np.abs(y[mid]).max(), x[mid, 0], y[mid]


def test_butterworth_response_and_zero_lag():
    a_low, x, y = _amplitude(1.0)
    assert a_low == pytest.approx(1.0, abs=0.01)
    assert np.abs(y - x).max() < 0.01  # no phase lag
    a_cut, _, _ = _amplitude(6.0)
    assert a_cut == pytest.approx(0.5, abs=0.02)  # forward-backward: |H|^2 = 1/2 at the cut-off
    a_high, _, _ = _amplitude(30.0)
    assert a_high < 0.01


def test_butterworth_keeps_nan_runs_and_constants():
    x = np.full((200, 2, 3), 1.5)
    x[50:60, 0] = np.nan
    y = butterworth(x, 60.0)
    assert np.isnan(y[50:60, 0]).all()
    np.testing.assert_allclose(y[np.isfinite(y)], 1.5)
    with pytest.raises(ValueError, match="cutoff"):
        butterworth(x, 10.0, cutoff=6.0)
    with pytest.raises(ValueError, match="order"):
        butterworth(x, 60.0, order=3)
