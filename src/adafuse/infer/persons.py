"""Who is reconstructed: one person's detections per view and frame, and person boxes for the image backbones.

- keypoints mode (``select_detections``): with one detection per view, the views are checked against each other
  at once for a whole batch of frames (batched RANSAC per joint: a view that is an outlier for most of its joints
  shows another person or a bad detection and is left out of that frame); with several detections in a view, one
  per view is chosen by multi-view association (``adafuse.infer.association``) or by a per-view rule;
- several people (``track_people``): every person of every frame found by multi-view association, tracked across
  frames and ranked (``adafuse.people``); the kept people's detections go to the engine together;
- video / image mode: boxes from the person detector (``detect_boxes``) or from the previous 3D pose projected into
  each view (``boxes_from_projection``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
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
from adafuse.people.association import Associator
from adafuse.people.select import SubjectChoice, select_subject
from adafuse.people.tracking import Tracks, root_positions, track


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


# ---- several people (keypoints mode) --------------------------------------------------------------------------------

@dataclass
class PeoplePlan:
    """Who is reconstructed, for the whole trial: every person found, tracked, and the ones kept.

    Attributes:
        ids: the kept track IDs, best first by the selection rule (the first is the subject).
        detections: (T, P, V, K, 3) each kept person's detections (NaN, confidence 0 where not seen).
        tracks: the IDs of every frame's people.
        choice: the selection rule's figures and ranking of every ID.
        n_views: T arrays (P_t,) cameras that saw each person of frame t.
        notes: (t, view, what) with ``what`` ``"none"`` (nobody detected in that view) or ``"not seen"`` (the
            first kept person is not among that view's detections).
        seconds_association: time spent associating (the whole trial).
    """

    ids: list[int]
    detections: np.ndarray
    tracks: Tracks
    choice: SubjectChoice
    n_views: list[np.ndarray]
    notes: list[tuple[int, int, str]]
    seconds_association: float

    def summary(self) -> dict[str, Any]:
        """Per ID: frames present, runs of frames, ID changes; which were kept and why (summary.json)."""
        seg = self.tracks.segments()
        present = self.tracks.frames_present()
        c = self.choice
        return {
            "seen": int(self.tracks.n_ids), "kept": [int(i) for i in self.ids], "rule": c.rule, "reason": c.reason,
            "ids": {str(i): {"frames_present": int(present[i]), "segments": [list(r) for r in seg[i]],
                             "camera_frames": int(c.camera_frames[i]), "motion_m": round(float(c.motion[i]), 3),
                             "static": bool(c.static[i]),
                             "mean_size_px": None if not np.isfinite(c.size[i]) else round(float(c.size[i]), 1)}
                    for i in range(self.tracks.n_ids)},
            "association_ms_per_frame": round(1000 * self.seconds_association / max(self.tracks.n_frames, 1), 3),
        }


def several_people(candidates: Sequence[Sequence[np.ndarray]]) -> bool:
    """True when some view of some frame holds more than one detection (T lists of V arrays (P, K, 3))."""
    return any(c.shape[0] > 1 for frame in candidates for c in frame)


def track_people(cams: Cameras, candidates: Sequence[Sequence[np.ndarray]], cfg: InferConfig) -> PeoplePlan:
    """Find every person of every frame (``adafuse.people``), track them, and choose who is kept.

    Args:
        cams: (V,) image cameras.
        candidates: T lists of V arrays (P, K, 3) (x, y, confidence in image pixels; P may be 0).
        cfg: ``min_confidence`` and ``people`` (``PeopleConfig``).

    Returns:
        ``PeoplePlan``.
    """
    pc = cfg.people
    assoc = Associator(cams, min_confidence=cfg.min_confidence, max_px=pc.max_px, reject_px=pc.reject_px,
                       min_views=pc.min_views)
    T, V = len(candidates), len(cams)
    K = next((c.shape[1] for frame in candidates for c in frame if c.ndim == 3 and c.shape[0]), 0)
    masked, found, roots, n_views, sizes = [], [], [], [], []
    t0 = time.perf_counter()
    for frame in candidates:
        cand = [_masked(c, cfg.min_confidence) for c in frame]
        ppl = assoc(cand)
        masked.append(cand)
        found.append(ppl)
        roots.append(root_positions(np.stack([p.joints for p in ppl]), root=None) if ppl else np.zeros((0, 3)))
        n_views.append(np.array([p.n_views for p in ppl], np.int64))
        sz = []
        for p in ppl:
            d = [_diagonal(cand[v][i]) for v, i in enumerate(p.indices) if i >= 0]
            sz.append(float(np.nanmean(d)) if np.isfinite(d).any() else np.nan)
        sizes.append(np.array(sz))
    seconds = time.perf_counter() - t0
    tracks = track(roots, max_distance=pc.track_max_distance, max_missed=pc.track_max_missed)
    choice = select_subject(tracks, n_views, roots, sizes, rule=pc.select)
    if pc.count == "auto":
        need = max(pc.min_frames, int(np.ceil(pc.min_fraction * T)))
        present = tracks.frames_present()
        ids = [int(i) for i in choice.order if present[i] >= need]  # the subject first
        if not ids and choice.id is not None:
            ids = [choice.id]
    else:
        ids = [int(i) for i in choice.order[: int(pc.count)]]
    table = tracks.table()
    out = np.full((T, len(ids), V, K, 3), np.nan)
    out[..., 2] = 0.0
    notes: list[tuple[int, int, str]] = []
    for t in range(T):
        for k, i in enumerate(ids):
            q = table[t, i]
            if q < 0:
                continue
            for v, c in enumerate(found[t][q].indices):
                if c >= 0:
                    out[t, k, v] = masked[t][v][c]
        for v in range(V):
            if masked[t][v].shape[0] == 0:
                notes.append((t, v, "none"))
            elif ids and not (out[t, 0, v, :, 2] > 0).any():
                notes.append((t, v, "not seen"))
    return PeoplePlan(ids, out, tracks, choice, n_views, notes, seconds)


def _diagonal(det: np.ndarray) -> float:
    """2D box diagonal (pixels) of one detection (K, 3) (NaN when fewer than two keypoints)."""
    ok = np.isfinite(det[:, :2]).all(-1) & (det[:, 2] > 0)
    if ok.sum() < 2:
        return float("nan")
    xy = det[ok, :2]
    return float(np.linalg.norm(xy.max(0) - xy.min(0)))
