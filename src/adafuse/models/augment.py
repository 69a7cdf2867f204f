"""Training augmentation beyond the crop affine (``adafuse.models.crops``): half-body boxes, colour jitter and
synthetic occluders pasted on crops. Pure tensor functions; every random draw comes from the ``generator`` passed,
so a seeded run is reproduced exactly (``adafuse train backbone --resume`` relies on it).

None of them moves a joint: half-body changes only the box the crop is taken around (the crop affine maps the
ground truth as always), colour and occluders change pixels only. Joints under a pasted occluder keep their
supervision (the network learns to place a joint it cannot see from the body around it, as occluded training
crops in SimpleBaseline-style pipelines do).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import check_shape


def half_body_boxes(joints: Tensor, valid: Tensor, boxes: Tensor, prob: float, upper: Sequence[int],
                    lower: Sequence[int], generator: torch.Generator | None = None, min_joints: int = 3,
                    grow: float = 1.3) -> Tensor:
    """Replace person boxes, with probability ``prob``, by the box of the upper or the lower body's joints
    (SimpleBaseline's half-body augmentation): the crop then shows half a person at a larger scale.

    Args:
        joints: (*, J, 2) 2D joints in image pixels.
        valid: (*, J) bool, joints that may define the box (e.g. in the image).
        boxes: (*, 4) person boxes x0, y0, x1, y1.
        prob: probability of a half-body box per view (0: no change, and no random draw).
        upper, lower: joint indices of the two halves; each view picks one at random.
        min_joints: fewer valid joints in the chosen half keep the full box.
        grow: the half box's width and height are multiplied by this about its centre.

    Returns:
        (*, 4) boxes.
    """
    check_shape("joints", joints, (None, 2))
    check_shape("boxes", boxes, (4,))
    if valid.shape != joints.shape[:-1] or boxes.shape[:-1] != joints.shape[:-2]:
        raise ShapeError(f"joints {tuple(joints.shape)}, valid {tuple(valid.shape)} and boxes {tuple(boxes.shape)} disagree")
    if prob <= 0:
        return boxes
    lead = boxes.shape[:-1]
    use = torch.rand(lead, generator=generator) < prob
    pick_upper = torch.rand(lead, generator=generator) < 0.5
    J = joints.shape[-2]
    member = torch.zeros(2, J, dtype=torch.bool)
    member[0, list(upper)] = True
    member[1, list(lower)] = True
    half = torch.where(pick_upper[..., None], member[0], member[1]) & valid.bool()  # (*, J)
    big = torch.tensor(float("inf"), dtype=joints.dtype)
    lo = torch.where(half[..., None], joints, big).amin(-2)
    hi = torch.where(half[..., None], joints, -big).amax(-2)
    centre, size = (lo + hi) / 2, (hi - lo).clamp_min(4.0) * grow
    half_box = torch.cat([centre - size / 2, centre + size / 2], -1).to(boxes.dtype)
    ok = use & (half.sum(-1) >= min_joints)
    return torch.where(ok[..., None], half_box, boxes)


def color_jitter(crops: Tensor, strength: float, generator: torch.Generator | None = None) -> Tensor:
    """Random brightness, contrast, saturation and per-channel gain per crop, each factor uniform in
    ``[1 - strength, 1 + strength]`` (channel gains in ``1 +- strength / 2``).

    Args:
        crops: (N, 3, H, W) float RGB in [0, 1].
        strength: 0 returns the crops unchanged (and draws nothing).

    Returns:
        (N, 3, H, W) in [0, 1].
    """
    check_shape("crops", crops, (3, None, None))
    if strength <= 0:
        return crops
    N = crops.shape[0]
    u = lambda *s: torch.rand(*s, generator=generator).to(crops)  # noqa: E731
    bright, contrast, sat = (1 + (u(N, 1, 1, 1) * 2 - 1) * strength for _ in range(3))
    gain = 1 + (u(N, 3, 1, 1) * 2 - 1) * strength / 2
    gray = (crops * torch.tensor([0.299, 0.587, 0.114]).to(crops).view(1, 3, 1, 1)).sum(1, keepdim=True)
    x = gray + sat * (crops - gray)
    x = x.mean((1, 2, 3), keepdim=True) + contrast * (x - x.mean((1, 2, 3), keepdim=True))
    return (x * bright * gain).clamp(0, 1)


def paste_occluders(crops: Tensor, prob: float, size: tuple[float, float] = (0.15, 0.4),
                    generator: torch.Generator | None = None) -> Tensor:
    """Paste one synthetic occluder on each crop with probability ``prob``: a rotated ellipse or rectangle of a
    random colour with a random linear shading, its size a uniform fraction ``size`` of the crop side.

    Args:
        crops: (N, 3, H, W) float RGB in [0, 1].
        prob: per crop (0: unchanged, no random draw).
        size: (min, max) of the occluder's width and height as fractions of the crop width / height.

    Returns:
        (N, 3, H, W).
    """
    check_shape("crops", crops, (3, None, None))
    if prob <= 0:
        return crops
    N, _, H, W = crops.shape
    u = lambda *s: torch.rand(*s, generator=generator).to(crops)  # noqa: E731
    use = u(N) < prob
    centre = u(N, 2) * torch.tensor([W - 1.0, H - 1.0]).to(crops)
    half = (size[0] + u(N, 2) * (size[1] - size[0])) * torch.tensor([W / 2.0, H / 2.0]).to(crops)
    angle = u(N) * math.pi
    ellipse = u(N) < 0.5
    color = u(N, 3)
    shade = (u(N, 2) * 2 - 1) * 0.4
    ys, xs = torch.meshgrid(torch.arange(H).to(crops), torch.arange(W).to(crops), indexing="ij")
    dx, dy = xs - centre[:, 0, None, None], ys - centre[:, 1, None, None]
    c, s = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
    a = (c * dx + s * dy) / half[:, 0, None, None]  # occluder coordinates: inside when |a|, |b| <= 1
    b = (-s * dx + c * dy) / half[:, 1, None, None]
    inside = torch.where(ellipse[:, None, None], a**2 + b**2 <= 1, (a.abs() <= 1) & (b.abs() <= 1))
    inside = inside & use[:, None, None]
    tone = (1 + shade[:, 0, None, None] * a + shade[:, 1, None, None] * b).clamp(0, 2)
    patch = (color[:, :, None, None] * tone[:, None]).clamp(0, 1)
    return torch.where(inside[:, None], patch, crops)
