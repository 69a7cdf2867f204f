"""Synthetic rigs and heatmaps for the fusion tests and the fusion benchmark (no data files needed).

``circle_rig`` places cameras on a circle looking at the origin (like Occlusion-Person's rig), crops each view
around a person-sized box, and returns the heatmap cameras ``cams.transform_image(affine, (w, h))``.
``gaussian_heatmaps`` renders unit-peak Gaussians at given heatmap pixels.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from adafuse.geometry.camera import Cameras, look_at
from adafuse.models.codec import encode

__all__ = ["look_at", "circle_rig", "gaussian_heatmaps", "random_pose"]


def random_pose(J: int, generator: torch.Generator, dtype=torch.float64) -> Tensor:
    """(J, 3) random points in a person-sized box around the origin (metres, z up)."""
    lo = torch.tensor([-0.35, -0.35, -0.9], dtype=dtype)
    hi = torch.tensor([0.35, 0.35, 0.9], dtype=dtype)
    return lo + (hi - lo) * torch.rand(J, 3, generator=generator, dtype=dtype)


def circle_rig(
    B: int,
    V: int,
    size: tuple[int, int] = (64, 64),
    radius: float = 3.0,
    jitter: float = 0.3,
    seed: int = 0,
    dtype=torch.float64,
    image_size: int = 1000,
) -> tuple[Cameras, Cameras, Tensor]:
    """A batch of random circular rigs with per-frame, per-view crops.

    Args:
        B: frames; each frame gets new camera heights, look-at jitter and crops (new geometry every frame).
        V: views, evenly spaced on the circle (with angular jitter).
        size: heatmap (w, h).

    Returns:
        cams: (B, V) full-image cameras; cams_hm: (B, V) heatmap cameras; affine: (B, V, 3, 3) image -> heatmap px.
    """
    g = torch.Generator().manual_seed(seed)
    w, h = size
    ang = torch.arange(V, dtype=dtype) * 2 * math.pi / V + jitter * 0.3 * torch.randn(B, V, generator=g, dtype=dtype)
    height = 0.9 + 1.4 * torch.rand(B, V, generator=g, dtype=dtype)
    r = radius * (1 + 0.1 * torch.randn(B, V, generator=g, dtype=dtype))
    C = torch.stack([r * torch.cos(ang), r * torch.sin(ang), height], -1)
    target = jitter * torch.randn(B, V, 3, generator=g, dtype=dtype)
    R, t = look_at(C, target)
    f = image_size * (1.0 + 0.2 * torch.rand(B, V, generator=g, dtype=dtype))
    K = torch.zeros(B, V, 3, 3, dtype=dtype)
    K[..., 0, 0] = f
    K[..., 1, 1] = f
    K[..., 0, 2] = image_size / 2
    K[..., 1, 2] = image_size / 2
    K[..., 2, 2] = 1
    cams = Cameras.create(K, R, t, size=torch.full((B, V, 2), float(image_size), dtype=dtype))
    # crop: a box around the projection of a 2 m tall person, aspect w:h, with random offset and scale
    centre = cams.project(torch.zeros(B, V, 1, 3, dtype=dtype))[..., 0, :]
    depth = (cams.world_to_camera(torch.zeros(B, V, 1, 3, dtype=dtype)))[..., 0, 2]
    box_h = f * 2.2 / depth * (1 + 0.15 * torch.randn(B, V, generator=g, dtype=dtype))
    box_w = box_h * w / h
    centre = centre + 0.1 * box_h[..., None] * torch.randn(B, V, 2, generator=g, dtype=dtype)
    A = torch.zeros(B, V, 3, 3, dtype=dtype)
    A[..., 0, 0] = w / box_w
    A[..., 1, 1] = h / box_h
    A[..., 0, 2] = -(centre[..., 0] - box_w / 2) * w / box_w - 0.5
    A[..., 1, 2] = -(centre[..., 1] - box_h / 2) * h / box_h - 0.5
    A[..., 2, 2] = 1
    cams_hm = cams.transform_image(A, torch.tensor([float(w), float(h)], dtype=dtype))
    return cams, cams_hm, A


def gaussian_heatmaps(points: Tensor, size: tuple[int, int], sigma: float = 2.0, dtype=torch.float32) -> Tensor:
    """Unit-peak Gaussian heatmaps (``adafuse.models.codec.encode``, computed in float64).

    Args:
        points: (*, 2) heatmap pixels (x, y); NaN gives an all-zero heatmap.
        size: (w, h).

    Returns:
        (*, h, w) ``exp(-|p - x|^2 / (2 sigma^2))``.
    """
    w, h = size
    hm = encode(points.to(torch.float64).reshape(-1, 2), size, sigma)[0]
    return hm.reshape(*points.shape[:-1], h, w).to(dtype)

