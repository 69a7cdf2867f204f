"""Which tracked person is *the* subject when one person is asked for.

The rule (documented for users; the CLI should print its outcome):

1. Each ID gets ``camera_frames`` = the sum over the trial of the number of cameras that saw it, ``motion`` = the
   90th percentile distance (metres) of its root from its median root position, and ``size`` = its mean 2D size
   (pixels; optional).
2. A person whose ``motion`` is below ``static_m`` is a *static bystander*. If any moving person has at least
   ``min_share`` of the largest ``camera_frames``, the static ones are not candidates (a still bystander, however
   well detected, is never picked over a moving subject that is reasonably well seen).
3. Among the candidates, those within ``tie`` (relative) of the most ``camera_frames`` are tied; of these the one
   that moves most wins, then the largest, then the lowest ID.

Other rules (``rule``): ``views`` (most camera-frames), ``largest`` (mean 2D size), ``moving`` (most motion), or an
ID. Every rule also ranks all IDs (``SubjectChoice.order``), so the N best people can be kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from adafuse.errors import AdafuseError

RULES = ("auto", "views", "largest", "moving")
from adafuse.people.tracking import Tracks


@dataclass(frozen=True)
class SubjectChoice:
    """Outcome of ``select_subject``.

    Attributes:
        id: the chosen ID (None when nobody was seen).
        n_seen: number of IDs seen in the trial.
        camera_frames, motion, size: (n_ids,) the figures of every ID (size NaN when not given).
        static: (n_ids,) bool, motion below ``static_m``.
        reason: one line saying why (for the CLI and the summary).
        order: (n_ids,) every ID, best first by the rule (``order[0] == id``).
        rule: the rule that ranked them.
    """

    id: int | None
    n_seen: int
    camera_frames: np.ndarray
    motion: np.ndarray
    size: np.ndarray
    static: np.ndarray
    reason: str
    order: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    rule: str = "auto"


def select_subject(
    tracks: Tracks,
    n_views: Sequence[np.ndarray],
    roots: Sequence[np.ndarray],
    sizes: Sequence[np.ndarray] | None = None,
    static_m: float = 0.15,
    min_share: float = 0.5,
    tie: float = 0.1,
    rule: str | int = "auto",
) -> SubjectChoice:
    """Pick the subject among the tracked people by the rule of this module (or another ``rule``).

    Args:
        tracks: IDs of every frame's people.
        n_views: T arrays (P_t,) number of cameras that saw each person of frame t.
        roots: T arrays (P_t, 3) root positions (metres), as given to ``track``.
        sizes: optional T arrays (P_t,) mean 2D box diagonal (pixels) of each person.
        static_m: metres of root motion (90th percentile from the median) below which a person is static.
        min_share: a moving person with at least this share of the best ``camera_frames`` excludes static ones.
        tie: relative margin of ``camera_frames`` within which people are tied.
        rule: ``auto`` (this module's rule), ``views``, ``largest``, ``moving`` or an ID (int, or its digits).

    Returns:
        ``SubjectChoice``.
    """
    T, n = tracks.n_frames, tracks.n_ids
    if isinstance(rule, str) and rule.isdigit():
        rule = int(rule)
    if not isinstance(rule, int) and rule not in RULES:
        raise AdafuseError(f"person selection rule must be one of {list(RULES)} or an ID, got {rule!r}")
    if len(n_views) != T or len(roots) != T or (sizes is not None and len(sizes) != T):
        raise AdafuseError(f"select_subject: tracks have {T} frames, n_views {len(n_views)}, roots {len(roots)}")
    cf = np.zeros(n)
    pos: list[list[np.ndarray]] = [[] for _ in range(n)]
    size_sum, size_n = np.zeros(n), np.zeros(n)
    for t, ids in enumerate(tracks.ids):
        for k, i in enumerate(ids):
            if i < 0:
                continue
            cf[i] += float(n_views[t][k])
            pos[i].append(np.asarray(roots[t][k], np.float64))
            if sizes is not None and np.isfinite(sizes[t][k]):
                size_sum[i] += float(sizes[t][k])
                size_n[i] += 1
    motion = np.array([np.percentile(np.linalg.norm(np.stack(p) - np.median(np.stack(p), 0), axis=-1), 90)
                       if p else 0.0 for p in pos])
    size = np.where(size_n > 0, size_sum / np.maximum(size_n, 1), np.nan)
    static = motion < static_m
    if n == 0:
        return SubjectChoice(None, 0, cf, motion, size, static, "nobody was seen by two cameras",
                             np.zeros(0, np.int64), str(rule))
    sz = np.nan_to_num(size, nan=0.0)
    best = cf.max()
    moving_ok = ~static & (cf >= min_share * best)
    cand = np.flatnonzero(moving_ok) if moving_ok.any() else np.arange(n)
    top = cf[cand].max()
    tied = cand[cf[cand] >= (1 - tie) * top]
    auto = sorted(range(n), key=lambda i: (i not in tied, i not in cand, -motion[i] if i in tied else -cf[i],
                                           -sz[i], i))
    keys = {"views": lambda i: (-cf[i], -motion[i], i), "largest": lambda i: (-sz[i], -cf[i], i),
            "moving": lambda i: (-motion[i], -cf[i], i)}
    if isinstance(rule, int):
        if not 0 <= rule < n:
            raise AdafuseError(f"person {rule} was not seen: IDs 0..{n - 1}")
        order = [rule] + [i for i in auto if i != rule]
    elif rule == "auto":
        order = auto
    else:
        order = sorted(range(n), key=keys[rule])
    chosen = int(order[0])
    if rule == "auto":
        why = (f"person {chosen} of {n}: seen in {int(cf[chosen])} camera-frames, moves {motion[chosen]:.2f} m"
               + (f"; {int((static & (np.arange(n) != chosen)).sum())} static bystander(s) not considered"
                  if moving_ok.any() and static.any() else ""))
    else:
        what = {"views": "most camera-frames", "largest": "largest on average", "moving": "moves most"}
        why = (f"person {chosen} of {n} ({'asked for' if isinstance(rule, int) else what[rule]}): seen in "
               f"{int(cf[chosen])} camera-frames, moves {motion[chosen]:.2f} m")
    return SubjectChoice(chosen, n, cf, motion, size, static, why, np.asarray(order, np.int64), str(rule))
