"""Stable person IDs across frames: optimal assignment on constant-velocity predictions of 3D root positions.

Each frame's people (from ``adafuse.people.association``) are matched to the live tracks by
``scipy.optimize.linear_sum_assignment`` on the distance (metres) between their 3D root and each track's predicted
root (last root + velocity x frames since it was seen). A match must lie within the gate ``max_distance +
gate_growth x (frames missed)``; an unmatched person starts a new ID; a track not seen for more than
``max_missed`` frames ends (a person hidden for up to ``max_missed`` frames keeps the ID).

``Tracks.segments()`` gives, per ID, the runs of consecutive frames where it is present, so a temporal filter can
be run on each run alone: never across an ID change nor across a gap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from adafuse.errors import AdafuseError, ShapeError


@dataclass(frozen=True)
class Tracks:
    """IDs of the people of every frame.

    Attributes:
        ids: T arrays (P_t,) int64, the ID of each person of frame t (-1: its root was NaN, not tracked).
        n_ids: IDs are 0 .. n_ids - 1, in order of first appearance.
    """

    ids: tuple[np.ndarray, ...]
    n_ids: int

    @property
    def n_frames(self) -> int:
        return len(self.ids)

    def table(self) -> np.ndarray:
        """(T, n_ids) int64: index of ID i among frame t's people, -1 where absent."""
        out = np.full((self.n_frames, self.n_ids), -1, np.int64)
        for t, ids in enumerate(self.ids):
            ok = ids >= 0
            out[t, ids[ok]] = np.flatnonzero(ok)
        return out

    def segments(self) -> dict[int, list[tuple[int, int]]]:
        """Per ID, its runs of consecutive frames as (first, last) inclusive frame indices."""
        present = self.table() >= 0
        out: dict[int, list[tuple[int, int]]] = {}
        for i in range(self.n_ids):
            edges = np.diff(np.concatenate([[0], present[:, i].astype(np.int8), [0]]))
            starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
            out[i] = [(int(a), int(b)) for a, b in zip(starts, ends)]
        return out

    def frames_present(self) -> np.ndarray:
        """(n_ids,) number of frames each ID is present."""
        return (self.table() >= 0).sum(0)


def track(
    roots: Sequence[np.ndarray], max_distance: float = 0.5, gate_growth: float = 0.1, max_missed: int = 10
) -> Tracks:
    """Give every person of every frame a stable ID.

    Args:
        roots: T arrays (P_t, 3) of 3D root positions (world metres) of frame t's people (P_t may be 0; a NaN row
            is not tracked and gets ID -1).
        max_distance: metres; the largest distance between a person and a track's prediction one frame after it
            was last seen.
        gate_growth: metres added to the gate per further frame missed (uncertainty of the prediction).
        max_missed: a track unseen for more frames than this ends; its person comes back with a new ID.

    Returns:
        ``Tracks``.
    """
    if max_distance <= 0 or gate_growth < 0 or max_missed < 0:
        raise AdafuseError(f"need max_distance > 0, gate_growth >= 0, max_missed >= 0; got {max_distance}, "
                           f"{gate_growth}, {max_missed}")
    last_pos: list[np.ndarray] = []
    velocity: list[np.ndarray] = []
    last_seen: list[int] = []
    out = []
    for t, r in enumerate(roots):
        r = np.asarray(r, np.float64)
        if r.size == 0:
            r = np.zeros((0, 3))
        if r.ndim != 2 or r.shape[-1] != 3:
            raise ShapeError(f"roots[{t}] must have shape (P, 3), got {np.shape(r)}")
        ids = np.full(len(r), -1, np.int64)
        ok = np.flatnonzero(np.isfinite(r).all(-1))
        live = [i for i in range(len(last_pos)) if t - last_seen[i] <= max_missed + 1]
        if live and len(ok):
            gap = np.array([t - last_seen[i] for i in live])
            pred = np.stack([last_pos[i] + velocity[i] * g for i, g in zip(live, gap)])
            cost = np.linalg.norm(pred[:, None] - r[ok][None], axis=-1)  # (tracks, people)
            gate = (max_distance + gate_growth * (gap - 1))[:, None]
            rows, cols = linear_sum_assignment(np.where(cost < gate, cost, 1e6))
            for a, b in zip(rows, cols):
                if cost[a, b] < gate[a, 0]:
                    ids[ok[b]] = live[a]
        for k in ok:
            i = int(ids[k])
            if i < 0:  # a new person
                i = len(last_pos)
                ids[k] = i
                last_pos.append(r[k])
                velocity.append(np.zeros(3))
                last_seen.append(t)
                continue
            velocity[i] = (r[k] - last_pos[i]) / (t - last_seen[i])
            last_pos[i], last_seen[i] = r[k], t
        out.append(ids)
    return Tracks(tuple(out), len(last_pos))


def root_positions(joints: np.ndarray, root: int | None = 0) -> np.ndarray:
    """(P, 3) root of (P, J, 3) people: the root joint, or the mean of the finite joints where it is NaN (always
    the mean with ``root=None``, for skeletons without a root joint)."""
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3:
        raise ShapeError(f"joints must have shape (P, J, 3), got {joints.shape}")
    out = joints[:, root].copy() if root is not None else np.full((len(joints), 3), np.nan)
    missing = ~np.isfinite(out).all(-1)
    if missing.any():
        with np.errstate(invalid="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                out[missing] = np.nanmean(joints[missing], axis=1)
    return out
