"""Temporal post-processing of 3D trajectories: gap interpolation and a zero-lag Butterworth filter (as Pose2Sim).

Both work on ``(T, J, 3)`` arrays (frames, joints, xyz) with NaN for missing values, one series per joint
coordinate; these are post-processing steps on at most a few thousand frames, not a hot path.
"""

from __future__ import annotations

import numpy as np

from adafuse.errors import ShapeError



def _scipy():
    """scipy's interpolate and signal, imported when a filter runs (they take ~1 s to import: not at start-up)."""
    import scipy.interpolate
    import scipy.signal

    return scipy

def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges where the 1D bool ``mask`` is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def interpolate_gaps(x: np.ndarray, max_gap: int = 10, kind: str = "cubic") -> np.ndarray:
    """Fill interior runs of NaN no longer than ``max_gap`` frames; longer gaps and the ends stay NaN.

    Args:
        x: (T, ...) series along the first axis (e.g. (T, J, 3)).
        max_gap: longest run of missing frames that is filled (0: none).
        kind: ``"linear"`` or ``"cubic"`` (cubic spline through all valid frames, as Pose2Sim's default;
            linear where fewer than 4 frames are valid).

    Returns:
        (T, ...) copy with the short gaps filled.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 1:
        raise ShapeError(f"x must have a time axis, got shape {x.shape}")
    if kind not in ("linear", "cubic"):
        raise ValueError(f"kind must be 'linear' or 'cubic', got {kind!r}")
    out = x.reshape(x.shape[0], -1).copy()
    t = np.arange(x.shape[0])
    for c in range(out.shape[1]):
        col = out[:, c]
        bad = ~np.isfinite(col)
        good = np.flatnonzero(~bad)
        if not bad.any() or good.size < 2 or max_gap <= 0:
            continue
        fill = np.zeros_like(bad)
        for s, e in _runs(bad):
            if s > 0 and e < len(col) and e - s <= max_gap:
                fill[s:e] = True
        if not fill.any():
            continue
        if kind == "cubic" and good.size >= 4:
            f = _scipy().interpolate.CubicSpline(good, col[good])
        else:
            f = _scipy().interpolate.interp1d(good, col[good], kind="linear")
        col[fill] = f(t[fill])
    return out.reshape(x.shape)


def butterworth(x: np.ndarray, fps: float, cutoff: float = 6.0, order: int = 4) -> np.ndarray:
    """Zero-lag low-pass Butterworth filter (forward-backward), as Pose2Sim applies it.

    Pose2Sim designs a filter of order ``order / 2`` and runs it forwards and backwards (``filtfilt``), so the
    result has the magnitude response of an ``order``-th order filter and no phase lag. Each run of valid frames
    is filtered on its own; runs too short for ``filtfilt``'s padding are left as they are, NaN stays NaN.

    Args:
        x: (T, ...) series along the first axis.
        fps: sampling rate in Hz.
        cutoff: cut-off frequency in Hz (below fps / 2).
        order: even filter order of the zero-lag result.

    Returns:
        (T, ...) filtered copy.
    """
    x = np.asarray(x, dtype=np.float64)
    if not 0 < cutoff < fps / 2:
        raise ValueError(f"cutoff must be in (0, fps/2) = (0, {fps / 2}), got {cutoff}")
    if order < 2 or order % 2:
        raise ValueError(f"order must be an even number >= 2, got {order}")
    signal = _scipy().signal
    b, a = signal.butter(order // 2, cutoff / (fps / 2), "low")
    padlen = 3 * max(len(a), len(b))
    out = x.reshape(x.shape[0], -1).copy()
    for c in range(out.shape[1]):
        col = out[:, c]
        for s, e in _runs(np.isfinite(col)):
            if e - s > padlen:
                col[s:e] = signal.filtfilt(b, a, col[s:e])
    return out.reshape(x.shape)
