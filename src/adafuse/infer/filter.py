"""Temporal post-processing of 3D trajectories: gap interpolation and three smoothers, never across a break.

Everything works on ``(T, J, 3)`` arrays (frames, joints, xyz) with NaN for missing values, one series per joint
coordinate; these are post-processing steps on at most a few thousand frames, not a hot path.

Smoothers (``smooth``; when to use which):

- ``butterworth``: zero-lag low-pass (forward-backward, as Pose2Sim): offline, steady sampling, motion well below
  the cut-off (6 Hz for walking; raise it for fast sport). It rings at a step and needs a run longer than its
  padding (runs of ~15 frames or fewer are left as they are).
- ``one_euro``: the One-Euro filter (Casiez et al., CHI 2012): causal, adaptive (its cut-off rises with speed), so
  little lag on fast moves and strong smoothing when still; for live use or jittery detections.
- ``kalman``: a constant-velocity Kalman filter with a Rauch-Tung-Striebel backward pass: offline, optimal for
  white measurement noise, bridges missing frames inside a run (with growing uncertainty), no ringing.

Breaks (``segments``): no interpolation or smoothing crosses a gap longer than the gap-fill limit, a jump in the
frame numbers (a cut, frames that are not a sequence) or a discontinuity: a frame whose median joint moved faster
than ``max_speed`` from the previous valid frame (no human moves so in one frame; another person, a wrong
association, independent poses). Each piece is filtered on its own and the breaks are returned so callers can say
where.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adafuse.errors import ShapeError

SMOOTHERS = ("butterworth", "one_euro", "kalman")


@dataclass(frozen=True)
class Break:
    """A place no filter crosses: between frame indices ``index - 1`` and ``index``.

    Attributes:
        index: first frame index of the new piece.
        reason: ``"gap"`` (no pose for more than the gap-fill limit), ``"frames"`` (frame numbers jump) or
            ``"jump"`` (the pose moved faster than any human: a cut, another person, independent poses).
        detail: numbers for the message (frames missing, metres moved, ...).
    """

    index: int
    reason: str
    detail: str


def segments(x: np.ndarray, fps: float, max_gap: int = 10, max_speed: float = 10.0,
             frame_numbers: np.ndarray | None = None) -> tuple[list[tuple[int, int]], list[Break]]:
    """Split a trajectory into pieces that can be filtered: [start, end) frame ranges and the breaks between.

    Args:
        x: (T, J, 3) joints (NaN = missing).
        fps: frame rate (Hz).
        max_gap: frames without any joint longer than this break the sequence (the gap-fill limit).
        max_speed: a median joint speed above this (metres per second) from the previous valid frame is a
            discontinuity (10 m/s: a sprinter's body; 0.33 m per frame at 30 fps).
        frame_numbers: (T,) the frames' numbers; a step other than 1 is a break (None: consecutive).

    Returns:
        pieces [(start, end)] covering 0..T, and the ``Break`` list (one per boundary between pieces).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ShapeError(f"x must have shape (T, J, 3), got {x.shape}")
    if not fps > 0 or max_speed <= 0:
        raise ValueError(f"fps and max_speed must be > 0, got {fps} and {max_speed}")
    T = x.shape[0]
    have = np.isfinite(x).all(-1)  # (T, J)
    any_ = have.any(-1)
    breaks: list[Break] = []
    last = -1  # last frame with a pose
    for t in range(T):
        if frame_numbers is not None and t > 0 and int(frame_numbers[t]) - int(frame_numbers[t - 1]) != 1:
            breaks.append(Break(t, "frames", f"frame {int(frame_numbers[t - 1])} is followed by "
                                             f"{int(frame_numbers[t])}"))
            last = t if any_[t] else -1
            continue
        if not any_[t]:
            continue
        if last >= 0:
            gap = t - last - 1
            both = have[t] & have[last]
            if gap > max_gap:
                breaks.append(Break(last + 1, "gap", f"{gap} frames without a pose"))
            elif both.any():
                d = float(np.median(np.linalg.norm(x[t, both] - x[last, both], axis=-1)))
                if d > max_speed * (gap + 1) / fps:
                    breaks.append(Break(t, "jump", f"the pose moved {d:.2f} m in {gap + 1} frame(s)"))
        last = t
    starts = [0] + [b.index for b in breaks]
    ends = starts[1:] + [T]
    return list(zip(starts, ends)), breaks


def smooth(x: np.ndarray, fps: float, kind: str, pieces: list[tuple[int, int]] | None = None, **params) -> np.ndarray:
    """Apply a smoother (``SMOOTHERS``) to each piece on its own: x (T, ...) -> (T, ...) copy.

    Args:
        x: (T, ...) series along the first axis.
        fps: frame rate (Hz).
        kind: ``"butterworth"`` (params: cutoff, order), ``"one_euro"`` (min_cutoff, beta, d_cutoff) or
            ``"kalman"`` (accel, noise).
        pieces: [start, end) ranges filtered independently (``segments``); None: the whole series.
    """
    fns = {"butterworth": butterworth, "one_euro": one_euro, "kalman": kalman_rts}
    if kind not in fns:
        raise ValueError(f"filter must be one of {SMOOTHERS}, got {kind!r}")
    x = np.asarray(x, dtype=np.float64)
    out = x.copy()
    for s, e in pieces or [(0, x.shape[0])]:
        if e > s:
            out[s:e] = fns[kind](x[s:e], fps, **params)
    return out


def min_frames(kind: str, order: int = 4) -> int:
    """Fewest frames a piece needs for ``smooth`` to change it.

    Butterworth: ``filtfilt``'s padding + 1; Kalman: 3 (a constant velocity fits any 2 points); One-Euro: 2.
    """
    if kind == "butterworth":
        return 3 * (order // 2 + 1) + 1
    return 3 if kind == "kalman" else 2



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


def one_euro(x: np.ndarray, fps: float, min_cutoff: float = 1.0, beta: float = 10.0, d_cutoff: float = 1.0) -> np.ndarray:
    """One-Euro filter (Casiez, Roussel and Vogel, CHI 2012), causal, per coordinate.

    ``x_hat_t = a x_t + (1 - a) x_hat_{t-1}`` with ``a = 1 / (1 + tau / dt)``, ``tau = 1 / (2 pi f_c)`` and the
    cut-off ``f_c = min_cutoff + beta |dx_hat|`` rising with the (low-passed at ``d_cutoff``) speed. A missing value
    restarts the filter at the next valid one.

    Args:
        x: (T, ...) series (metres).
        fps: frame rate (Hz).
        min_cutoff: cut-off when still (Hz): lower = smoother, more lag.
        beta: cut-off increase per m/s of speed: higher = less lag on fast moves.
        d_cutoff: cut-off of the speed estimate (Hz).

    Returns:
        (T, ...) filtered copy (NaN stays NaN).
    """
    x = np.asarray(x, dtype=np.float64)
    if min_cutoff <= 0 or d_cutoff <= 0 or beta < 0 or fps <= 0:
        raise ValueError(f"need min_cutoff, d_cutoff, fps > 0 and beta >= 0, got {min_cutoff}, {d_cutoff}, {fps}, "
                         f"{beta}")
    dt = 1.0 / fps
    alpha = lambda fc: 1.0 / (1.0 + 1.0 / (2 * np.pi * fc * dt))  # noqa: E731
    flat = x.reshape(x.shape[0], -1)
    out = np.full_like(flat, np.nan)
    prev = np.full(flat.shape[1], np.nan)
    dprev = np.zeros(flat.shape[1])
    a_d = alpha(d_cutoff)
    for t in range(flat.shape[0]):
        v = flat[t]
        ok = np.isfinite(v)
        fresh = ok & ~np.isfinite(prev)
        cont = ok & np.isfinite(prev)
        dx = np.where(cont, (v - np.where(cont, prev, 0.0)) / dt, 0.0)
        dhat = a_d * dx + (1 - a_d) * dprev
        a = alpha(min_cutoff + beta * np.abs(dhat))
        xhat = np.where(cont, a * v + (1 - a) * np.where(cont, prev, 0.0), v)
        out[t] = np.where(ok, xhat, np.nan)
        dprev = np.where(cont, dhat, 0.0)
        prev = np.where(ok, xhat, np.nan)
        prev[fresh] = v[fresh]
    return out.reshape(x.shape)


def kalman_rts(x: np.ndarray, fps: float, accel: float = 20.0, noise: float = 0.01) -> np.ndarray:
    """Constant-velocity Kalman filter and Rauch-Tung-Striebel smoother, per coordinate.

    State (position, velocity); white acceleration of standard deviation ``accel`` (m/s^2) drives it, positions are
    measured with Gaussian noise ``noise`` (m). Missing values (NaN) inside the series are bridged by the model
    (prediction only); before the first and after the last valid value the output is NaN.

    Args:
        x: (T, ...) series (metres).
        fps: frame rate (Hz).
        accel: process noise: how hard the joint may accelerate (higher = follows fast moves, smooths less).
        noise: measurement noise of a triangulated joint (higher = smoother).

    Returns:
        (T, ...) smoothed copy.
    """
    x = np.asarray(x, dtype=np.float64)
    if accel <= 0 or noise <= 0 or fps <= 0:
        raise ValueError(f"accel, noise and fps must be > 0, got {accel}, {noise}, {fps}")
    flat = x.reshape(x.shape[0], -1)
    T, C = flat.shape
    dt = 1.0 / fps
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Qm = accel**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    r = noise**2
    ok = np.isfinite(flat)
    m = np.zeros((T, C, 2))
    P = np.zeros((T, C, 2, 2))
    mp = np.zeros((T, C, 2))
    Pp = np.zeros((T, C, 2, 2))
    first = np.where(ok.any(0), ok.argmax(0), T)
    big = 1e6
    cur_m = np.zeros((C, 2))
    cur_P = np.tile(np.diag([big, big]), (C, 1, 1))
    for t in range(T):
        if t > 0:
            cur_m = cur_m @ F.T
            cur_P = F @ cur_P @ F.T + Qm
        mp[t], Pp[t] = cur_m, cur_P
        z = np.where(ok[t], flat[t], 0.0)
        S = cur_P[:, 0, 0] + r
        K = cur_P[:, :, 0] / S[:, None]  # (C, 2)
        innov = z - cur_m[:, 0]
        upd_m = cur_m + K * innov[:, None]
        upd_P = cur_P - K[:, :, None] * cur_P[:, None, 0, :]
        cur_m = np.where(ok[t][:, None], upd_m, cur_m)
        cur_P = np.where(ok[t][:, None, None], upd_P, cur_P)
        m[t], P[t] = cur_m, cur_P
    out_m = m.copy()
    for t in range(T - 2, -1, -1):
        G = P[t] @ F.T @ np.linalg.inv(Pp[t + 1])  # (C, 2, 2)
        out_m[t] = m[t] + np.einsum("cij,cj->ci", G, out_m[t + 1] - mp[t + 1])
    res = out_m[..., 0]
    last = T - 1 - np.where(ok.any(0), ok[::-1].argmax(0), T)
    idx = np.arange(T)[:, None]
    res = np.where((idx >= first[None]) & (idx <= last[None]), res, np.nan)
    return res.reshape(x.shape)
