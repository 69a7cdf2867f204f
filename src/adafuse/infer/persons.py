"""Who is reconstructed: one person's detections per view and frame, and person boxes for the image backbones.

- keypoints mode (``select_detections``): with one detection per view, the views are checked against each other
  at once for a whole batch of frames (batched RANSAC per joint: a view that is an outlier for most of its joints
  shows another person or a bad detection and is left out of that frame); with several detections in a view, one
  per view is chosen by multi-view association (``adafuse.infer.association``) or by a per-view rule;
- video / image mode: boxes from the person detector (``detect_boxes``) or from the previous 3D pose projected into
  each view (``boxes_from_projection``).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor

from adafuse.config.infer import InferConfig
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.geometry.camera import Cameras
from adafuse.geometry.triangulation import triangulate_ransac
from adafuse.infer.association import associate_multiview
from adafuse.io import keypoints as kpio
from adafuse.models.detector import detections_to_candidates


def _masked(c: np.ndarray, min_confidence: float) -> np.ndarray:
    """Detections (..., K, 3) with keypoints below ``min_confidence`` set missing (NaN, confidence 0)."""
    c = np.array(c, dtype=np.float64)
    low = ~(c[..., 2] >= min_confidence)
    c[..., 2] = np.where(low, 0.0, c[..., 2])
    c[..., :2] = np.where(low[..., None], np.nan, c[..., :2])
    return c


def agreeing_views(cams: Cameras, dets: np.ndarray, min_confidence: float, max_px: float) -> np.ndarray:
    """Which views' detections agree with the others, for a batch of frames at once.

    Args:
        cams: (V,) image cameras.
        dets: (T, V, K, 3) one detection per view and frame (NaN / confidence 0 = missing).
        min_confidence: keypoints below it are not used.
        max_px: RANSAC inlier threshold, pixels.

    Returns:
        (T, V) bool: the view has a detection and it is an inlier for at least half of its usable keypoints;
        a frame with fewer than two detected views keeps them (nothing to check against).
    """
    use = (dets[..., 2] > min_confidence) & np.isfinite(dets[..., :2]).all(-1)  # (T, V, K)
    have = use.any(-1)
    if dets.shape[0] == 0:
        return have
    pt = torch.from_numpy(np.where(use[..., None], dets[..., :2], np.nan))
    w = torch.from_numpy(np.where(use, dets[..., 2], 0.0))
    tri = triangulate_ransac(cams.to(dtype=torch.float64), pt, w, threshold_px=max_px, seed=0)
    inl = tri.inliers.numpy() & use & tri.valid.numpy()[:, None, :]
    frac = inl.sum(-1) / np.maximum(use.sum(-1), 1)
    checked = have.sum(-1, keepdims=True) >= 2
    return have & (~checked | (frac >= 0.5))


def select_detections(cams: Cameras, candidates: Sequence[Sequence[np.ndarray]], cfg: InferConfig,
                      previous: np.ndarray | None = None) -> tuple[np.ndarray, list[tuple[int, int, str]]]:
    """One detection per view and frame, for a batch of frames.

    Args:
        cams: (V,) image cameras.
        candidates: T lists of V arrays (P, K, 3) (x, y, confidence in image pixels; P may be 0).
        cfg: ``person`` rule, ``min_confidence``, ``association_max_px``.
        previous: (V, K, 3) the detections kept in the frame before the batch (rule ``previous``), or None.

    Returns:
        (T, V, K, 3) chosen detections (NaN, confidence 0 where none), and (t, view, note) notes: ``"none"`` (no
        person detected) or ``"disagrees"`` (its detections do not agree with the other cameras).
    """
    T, V = len(candidates), len(cams)
    K = next((c.shape[1] for frame in candidates for c in frame if c.ndim == 3), 0)
    out = np.full((T, V, K, 3), np.nan)
    out[..., 2] = 0.0
    notes: list[tuple[int, str]] = []
    single = []
    for t, frame in enumerate(candidates):
        cand = [_masked(c, cfg.min_confidence) for c in frame]
        if cfg.person == "multiview" and all(c.shape[0] <= 1 for c in cand):
            for v, c in enumerate(cand):
                if c.shape[0]:
                    out[t, v] = c[0]
            single.append(t)
            continue
        if cfg.person == "multiview":
            picks, _ = associate_multiview(cams, cand, cfg.min_confidence, cfg.association_max_px)
        else:
            picks = []
            for v in range(V):
                prev = out[t - 1, v] if t > 0 else (None if previous is None else previous[v])
                prev = prev if prev is not None and np.isfinite(prev[:, 0]).any() else None
                picks.append(kpio.select_person(cand[v], cfg.person, prev, cfg.min_confidence)
                             if cand[v].shape[0] else None)
        for v, p in enumerate(picks):
            if p is not None:
                out[t, v] = cand[v][p]
            elif cand[v].shape[0]:
                notes.append((t, v, "disagrees"))
    if single:
        idx = np.asarray(single)
        keep = agreeing_views(cams, out[idx], cfg.min_confidence, cfg.association_max_px)
        had = (out[idx][..., 2] > 0).any(-1)
        for t, v in zip(*np.nonzero(had & ~keep)):
            notes.append((int(idx[t]), int(v), "disagrees"))
        out[idx] = np.where(keep[..., None, None], out[idx], np.where(np.arange(3) == 2, 0.0, np.nan))
    for t, frame in enumerate(candidates):
        for v, c in enumerate(frame):
            if c.shape[0] == 0:
                notes.append((t, v, "none"))
    return out, notes


def detection_boxes(dets: np.ndarray, sizes: Tensor) -> tuple[Tensor, Tensor]:
    """Person boxes of chosen detections, the whole image where a view has none.

    Args:
        dets: (T, V, K, 3) detections (NaN / confidence 0 = missing).
        sizes: (V, 2) image (width, height).

    Returns:
        boxes (T, V, 4) float32 image pixels and have (T, V) bool.
    """
    T, V, K, _ = dets.shape
    box = torch.from_numpy(kpio.person_boxes(dets.reshape(T * V, K, 3), 0.0).reshape(T, V, 4)).float()
    have = torch.isfinite(box).all(-1)
    full = torch.cat([torch.zeros_like(sizes), sizes], -1).float().expand_as(box)
    return torch.where(have.unsqueeze(-1), box, full), have


def boxes_from_projection(cams: Cameras, joints: Tensor, head_margin: float = 0.25, motion_margin: float = 0.3
                          ) -> Tensor:
    """Person boxes from a 3D pose projected into each view (head, feet and motion margins added).

    Args:
        cams: (V,) image cameras.
        joints: (J, 3) world joints (NaN = missing).
        head_margin: the box grows upwards by this fraction of its height (our joints stop at the neck).
        motion_margin: every side grows by this fraction of the box's longer side, for the motion until the next
            frame: a box as tight as the last pose cuts off limbs that move out of it, and the next pose, seen
            through that box, shrinks further (measured on the demo's rendered get-up clip, nofuse: MPJPE 455 mm
            with no margin, 122 mm with 0.15, 93 mm with 0.3, 87 mm with the detector on every frame).

    Returns:
        (V, 4) boxes x0, y0, x1, y1; NaN where fewer than 4 joints project in front of the camera.
    """
    uv = cams.project(joints.to(cams.dtype).unsqueeze(0).expand(len(cams), -1, -1))  # (V, J, 2)
    ok = torch.isfinite(uv).all(-1)
    big = torch.full_like(uv[..., 0], float("inf"))
    x0 = torch.where(ok, uv[..., 0], big).amin(-1)
    y0 = torch.where(ok, uv[..., 1], big).amin(-1)
    x1 = torch.where(ok, uv[..., 0], -big).amax(-1)
    y1 = torch.where(ok, uv[..., 1], -big).amax(-1)
    hgt = (y1 - y0).clamp_min(1.0)
    pad = motion_margin * torch.maximum(hgt, (x1 - x0).clamp_min(1.0))
    box = torch.stack([x0 - pad, y0 - head_margin * hgt - pad, x1 + pad, y1 + 0.05 * hgt + pad], -1)
    enough = ok.sum(-1) >= 4
    return torch.where(enough.unsqueeze(-1), box, torch.full_like(box, float("nan")))


def detect_boxes(detector: Any, cams: Cameras, images: np.ndarray, ok_views: Sequence[bool],
                 association_max_px: float) -> Tensor:
    """(V, 4) person boxes from the person detector; with several persons in a view, the one whose mid-hip and
    mid-shoulder agree with the other views (multi-view association); NaN where none is found."""
    V = len(ok_views)
    dets = [detector.detect_image(images[v]) if ok_views[v] else None for v in range(V)]
    J = len(OCCLUSION_PERSON)
    root, neck = OCCLUSION_PERSON.index("root"), OCCLUSION_PERSON.index("neck")
    cand = [detections_to_candidates(d, J, root, neck) if d is not None else np.zeros((0, J, 3)) for d in dets]
    many = any(c.shape[0] > 1 for c in cand)
    picks: list[int | None]
    if many:
        # detector keypoints are rough: a looser threshold than for 2D joints
        picks, _ = associate_multiview(cams, cand, 0.0, 2 * association_max_px)
    else:
        picks = [0 if c.shape[0] else None for c in cand]
    out = torch.full((V, 4), float("nan"))
    for v, p in enumerate(picks):
        if p is not None and dets[v] is not None:
            out[v] = torch.from_numpy(dets[v].boxes[p]).float()
    return out
