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


# ---- breaks and the other smoothers ---------------------------------------------------------------------------------
from adafuse.infer.filter import kalman_rts, min_frames, one_euro, segments, smooth  # noqa: E402


def _walk(T=300, fps=60.0, seed=0):
    """(T, 2, 3) a walk (0.5 m/s, 10 cm sway at 0.5 Hz) and a noisy copy (1 cm)."""
    t = np.arange(T) / fps
    base = np.stack([0.1 * np.sin(np.pi * t), 0.5 * t, 0.9 + 0.05 * np.cos(np.pi * t)], -1)
    x = np.stack([base, base + 0.3], 1)
    rng = np.random.default_rng(seed)
    return x, x + rng.normal(0, 0.01, x.shape)


def test_segments_break_at_gaps_frame_jumps_and_discontinuities():
    x, _ = _walk()
    y = x.copy()
    y[100:115] = np.nan  # 15 frames without a pose > max_gap 10
    y[200:, :, 0] += 2.0  # a cut: 2 m in one frame
    frames = np.arange(300)
    frames[250:] += 7  # frame numbers jump
    pieces, breaks = segments(y, 60.0, max_gap=10, max_speed=10.0, frame_numbers=frames)
    assert [(b.index, b.reason) for b in breaks] == [(100, "gap"), (200, "jump"), (250, "frames")]
    assert pieces == [(0, 100), (100, 200), (200, 250), (250, 300)]
    assert "moved 2.00 m" in breaks[1].detail and "in 1 frame" in breaks[1].detail
    # a real motion (1 m/s sway) never breaks, and short gaps do not either
    z = x.copy()
    z[50:55] = np.nan
    assert segments(z, 60.0)[1] == []


@pytest.mark.parametrize("kind,gain", [("butterworth", 0.6), ("one_euro", 0.85), ("kalman", 0.6)])
def test_smoothers_reduce_noise_and_never_cross_a_break(kind, gain):
    x, noisy = _walk()
    out = smooth(noisy, 60.0, kind)
    # the causal One-Euro filter pays for its lag on a moving joint; the offline smoothers halve the noise
    assert np.sqrt(np.mean((out - x)[20:-20] ** 2)) < gain * np.sqrt(np.mean((noisy - x)[20:-20] ** 2))
    # independent poses (every frame a piece of its own): nothing is smoothed, nothing is mixed
    rng = np.random.default_rng(3)
    poses = rng.uniform(-1, 1, (40, 3, 3))
    pieces, breaks = segments(poses, 30.0)
    assert len(pieces) == 40 and all(b.reason == "jump" for b in breaks)
    np.testing.assert_allclose(smooth(poses, 30.0, kind, pieces), poses)
    # a step between two pieces stays a step
    step = np.concatenate([np.zeros((100, 1, 3)), np.ones((100, 1, 3))])
    pieces, _ = segments(step, 30.0)
    np.testing.assert_allclose(smooth(step, 30.0, kind, pieces), step, atol=1e-9)


def test_one_euro_is_causal_and_restarts_after_missing():
    x, noisy = _walk()
    out = one_euro(noisy, 60.0)
    cut = one_euro(noisy[:150], 60.0)
    np.testing.assert_allclose(out[:150], cut)  # the past never depends on the future
    y = noisy.copy()
    y[80:83] = np.nan
    o = one_euro(y, 60.0)
    assert np.isnan(o[80:83]).all() and np.allclose(o[83], y[83])
    const = np.full((50, 1, 3), 0.7)
    np.testing.assert_allclose(one_euro(const, 30.0), const)


def test_kalman_follows_constant_velocity_and_bridges_gaps():
    t = np.arange(100) / 30.0
    line = np.stack([0.5 + 1.2 * t, -0.3 * t, np.full_like(t, 1.0)], -1)[:, None]
    y = line.copy()
    y[40:46] = np.nan
    y[:3] = np.nan
    out = kalman_rts(y, 30.0)
    assert np.isnan(out[:3]).all()
    np.testing.assert_allclose(out[3:], line[3:], atol=1e-4)  # a constant velocity is the model's own motion
    with pytest.raises(ValueError, match="accel"):
        kalman_rts(y, 30.0, accel=0)
    with pytest.raises(ValueError, match="filter must be one of"):
        smooth(y, 30.0, "median")


@pytest.mark.parametrize("kind,order", [("butterworth", 4), ("butterworth", 2), ("one_euro", 4), ("kalman", 4)])
def test_min_frames_is_the_shortest_piece_a_smoother_changes(kind, order):
    _, noisy = _walk()
    n = min_frames(kind, order)
    params = {"order": order} if kind == "butterworth" else {}
    # (the Kalman prior is wide, not infinite: nm-scale changes below its minimum)
    np.testing.assert_allclose(smooth(noisy[: n - 1], 60.0, kind, **params), noisy[: n - 1], atol=1e-6)
    assert np.abs(smooth(noisy[:n], 60.0, kind, **params) - noisy[:n]).max() > 1e-4
