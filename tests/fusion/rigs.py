"""Camera rigs for the fusion tests, including the hard cases of the line-max."""

from __future__ import annotations

import torch

from adafuse.fusion.synthetic import circle_rig, gaussian_heatmaps, look_at, random_pose
from adafuse.geometry.camera import Cameras


def heatmap_cams(C: torch.Tensor, target: torch.Tensor, size: tuple[int, int], f: float = 1.2) -> Cameras:
    """(B, V) heatmap cameras at centres C (B, V, 3) looking at target (B, V, 3); focal f * w, centred principal point."""
    w, h = size
    R, t = look_at(C.double(), target.double())
    B, V = C.shape[:2]
    K = torch.zeros(B, V, 3, 3, dtype=torch.float64)
    K[..., 0, 0] = f * w
    K[..., 1, 1] = f * w
    K[..., 0, 2] = (w - 1) / 2
    K[..., 1, 2] = (h - 1) / 2
    K[..., 2, 2] = 1
    return Cameras.create(K, R, t, size=torch.tensor([float(w), float(h)], dtype=torch.float64).expand(B, V, 2))


def hard_rigs(size: tuple[int, int]) -> dict[str, Cameras]:
    """Rigs with epipoles inside the heatmaps, at infinity (parallel cameras), vertical lines, lines missing."""
    o = torch.zeros(1, 1, 3, dtype=torch.float64)
    rigs = {}
    # facing each other: epipoles near the heatmap centre (inside), plus a third camera at 90 degrees
    C = torch.tensor([[[3.0, 0.1, 1.0], [-3.0, -0.1, 1.1], [0.2, 3.0, 1.3]]], dtype=torch.float64)
    rigs["epipole_inside"] = heatmap_cams(C, o.expand(1, 3, 3) + torch.tensor([0.0, 0.0, 1.0]), size)
    # side by side, same orientation: epipoles at infinity, horizontal epipolar lines
    C = torch.tensor([[[-0.5, -3.0, 1.0], [0.5, -3.0, 1.0]]], dtype=torch.float64)
    T = C + torch.tensor([0.0, 3.0, 0.0], dtype=torch.float64)
    rigs["parallel_horizontal"] = heatmap_cams(C, T, size)
    # stacked vertically (slightly off the z axis to keep look_at defined): near-vertical epipolar lines
    C = torch.tensor([[[0.0, -3.0, 0.5], [0.0, -3.0, 1.5]]], dtype=torch.float64)
    T = C + torch.tensor([0.0, 3.0, 0.0], dtype=torch.float64)
    rigs["parallel_vertical"] = heatmap_cams(C, T, size)
    # one camera looks away from where the others look: many lines miss its heatmap
    C = torch.tensor([[[3.0, 0.0, 1.0], [0.0, 3.0, 1.0], [-2.0, -2.0, 1.0]]], dtype=torch.float64)
    T = torch.tensor([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [-2.0, -6.0, 1.0]]], dtype=torch.float64)
    rigs["lines_miss"] = heatmap_cams(C, T, size)
    return rigs


def random_heatmaps(B: int, V: int, J: int, size: tuple[int, int], seed: int, power: float = 8.0) -> torch.Tensor:
    """Rough random nonnegative heatmaps (B, V, J, h, w) float64 (no ties)."""
    w, h = size
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, V, J, h, w, generator=g, dtype=torch.float64) ** power


def pose_heatmaps(cams_hm: Cameras, J: int, seed: int, sigma: float = 2.0, dtype=torch.float64):
    """Gaussian heatmaps at the projections of a random pose: heatmaps (B, V, J, h, w), points (B, V, J, 2)."""
    B, V = cams_hm.shape
    w, h = (int(s) for s in cams_hm.size[0, 0].tolist())
    g = torch.Generator().manual_seed(seed)
    X = torch.stack([random_pose(J, g) for _ in range(B)])
    pts = cams_hm.project(X[:, None].expand(B, V, J, 3))
    return gaussian_heatmaps(pts, (w, h), sigma, dtype=dtype), pts


__all__ = ["circle_rig", "hard_rigs", "heatmap_cams", "random_heatmaps", "pose_heatmaps"]
