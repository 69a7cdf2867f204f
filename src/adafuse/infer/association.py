"""Choosing one person per view when a camera sees several (single-person reconstruction).

``associate_multiview`` tries every combination of one detection per view, triangulates each combination at once
(batched RANSAC over the joints) and keeps the one with the most inlier joints, then the lowest reprojection error,
much as Pose2Sim's person association keeps the combination with the lowest reprojection error. A view whose
chosen person is an outlier for most joints (a wrong person, a bad detection) is left out of the frame.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from adafuse.geometry.camera import Cameras
from adafuse.io.keypoints import select_person


def associate_multiview(
    cams: Cameras,
    candidates: list[np.ndarray],
    min_confidence: float = 0.3,
    max_px: float = 60.0,
    max_combinations: int = 256,
) -> tuple[list[int | None], np.ndarray]:
    """Pick one detection per view so that the picks agree in 3D.

    Args:
        cams: cameras (V,).
        candidates: V arrays (P_v, J, 3) of detections (x, y, confidence) in our joints (P_v may be 0).
        min_confidence: keypoints below it are not used.
        max_px: RANSAC inlier threshold (pixels); a view whose pick is an inlier for fewer than half of its joints
            is dropped (None).
        max_combinations: with more combinations, only the 3 largest detections of each view are tried.

    Returns:
        picks: V indices into the candidates (None: no person used in that view) and the (V,) median
        reprojection error of each view's pick (NaN where none).
    """
    V = len(candidates)
    options = [list(range(c.shape[0])) for c in candidates]
    if int(np.prod([max(len(o), 1) for o in options])) > max_combinations:
        options = []
        for c in candidates:
            if c.shape[0] <= 3:
                options.append(list(range(c.shape[0])))
                continue
            from adafuse.io.keypoints import person_boxes

            b = person_boxes(c, min_confidence)
            area = np.nan_to_num((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]), nan=-1)
            options.append(list(np.argsort(-area)[:3]))
    seen = [v for v in range(V) if options[v]]
    errors = np.full(V, np.nan)
    picks: list[int | None] = [None] * V
    if len(seen) < 2:
        for v in seen:  # a single view cannot be checked; keep its largest person
            picks[v] = select_person(candidates[v], "largest", min_confidence=min_confidence)
        return picks, errors
    combos = list(itertools.product(*[options[v] for v in seen]))
    J = candidates[seen[0]].shape[1]
    pts = np.full((len(combos), V, J, 2), np.nan)
    conf = np.zeros((len(combos), V, J))
    for i, combo in enumerate(combos):
        for v, p in zip(seen, combo):
            pts[i, v] = candidates[v][p, :, :2]
            conf[i, v] = candidates[v][p, :, 2]
    use = (conf > min_confidence) & np.isfinite(pts).all(-1)
    from adafuse.geometry.triangulation import triangulate_ransac

    pt = torch.from_numpy(np.where(use[..., None], pts, np.nan))
    w = torch.from_numpy(np.where(use, conf, 0.0))
    # RANSAC per joint: a view that shows another person (or a bad detection) is an outlier for most joints,
    # whatever the other views say
    tri = triangulate_ransac(cams.to(dtype=torch.float64), pt, w, threshold_px=max_px, seed=0)
    inl = (tri.inliers.numpy() & use & tri.valid.numpy()[:, None, :])  # (C, V, J)
    err = np.where(use & tri.valid.numpy()[:, None, :], tri.reprojection_error.numpy(), np.nan)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            per_view = np.nanmedian(err, axis=-1)  # (C, V)
            inl_err = np.nanmean(np.where(inl, err, np.nan), axis=(-1, -2))
    frac = inl.sum(-1) / np.maximum(use.sum(-1), 1)  # (C, V) share of a view's joints that are inliers
    score = inl.sum((-1, -2)) - np.nan_to_num(inl_err, nan=max_px) / (max_px * 10)  # most inliers, then lowest error
    best = int(np.argmax(score))
    for v, p in zip(seen, combos[best]):
        errors[v] = per_view[best, v]
        if frac[best, v] >= 0.5:
            picks[v] = int(p)
    return picks, errors
