"""The softmax step after fusion and the windowed soft-argmax decoding (paper Section 3.3, "SoftMax operator").

As in the official code: ``softmax(H / temperature)`` over the heatmap, multiplied by a hard disk of radius
``window_sigmas * sigma`` around the arg-max, renormalised, and the expectation of the pixel coordinates taken. A
heatmap whose maximum is at or below ``threshold`` is unusable (the official code returns (0, 0) for it; here the
location is still computed and ``usable`` says False). Coordinates are heatmap pixels, (0, 0) the centre of the
top-left cell; ``to_image`` maps them back to image pixels through each crop's affine.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.models.codec import flat_argmax

__all__ = ["heatmap_softmax", "soft_argmax", "to_image"]


def heatmap_softmax(heatmaps: Tensor, temperature: float = 0.05) -> Tensor:
    """The paper's SoftMax operator: ``softmax(H / temperature)`` over each heatmap.

    Args:
        heatmaps: (*, h, w).

    Returns:
        (*, h, w) probabilities summing to 1 over each heatmap.
    """
    if not isinstance(heatmaps, Tensor) or heatmaps.dim() < 2:
        raise ShapeError(f"heatmaps must have shape (*, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}")
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    h, w = heatmaps.shape[-2:]
    return torch.softmax(heatmaps.flatten(-2) / temperature, -1).view(heatmaps.shape)


def soft_argmax(
    heatmaps: Tensor,
    temperature: float = 0.05,
    radius: float | None = 5.0,
    threshold: float = 0.01,
) -> tuple[Tensor, Tensor, Tensor]:
    """Windowed soft-argmax (official SoftArgmax2D): softmax, disk around the arg-max, renormalise, expectation.

    Computed as ``exp((H - max) / temperature)`` on the disk only (the softmax's normalisation cancels in the
    renormalisation; only the ``(2r + 1)^2`` box around the arg-max is read), exponents clamped at -80: the same
    values as the three steps, to rounding.

    Args:
        heatmaps: (*, h, w) heatmaps (fused or not).
        temperature: softmax temperature (official 0.05).
        radius: disk radius in heatmap pixels around the arg-max (official 2.5 sigma); None: no window.
        threshold: a heatmap whose maximum is at or below it is flagged unusable.

    Returns:
        joints: (*, 2) expected (x, y) in heatmap pixels (differentiable w.r.t. ``heatmaps``),
        maxval: (*,) heatmap maximum, usable: (*,) bool ``maxval > threshold``.
    """
    if not isinstance(heatmaps, Tensor) or heatmaps.dim() < 2:
        raise ShapeError(f"heatmaps must have shape (*, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}")
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    h, w = heatmaps.shape[-2:]
    flat = heatmaps.flatten(-2)
    maxval, arg = flat_argmax(heatmaps)
    dt, dev = heatmaps.dtype, heatmaps.device
    # softmax, window and renormalisation in one: the softmax's own normalisation cancels in the renormalisation.
    # Exponents are clamped at -80 (exp(-80) ~ 2e-35 next to the peak's 1: no visible change), because torch.exp
    # is ~100x slower on arguments whose result underflows.
    R = -1 if radius is None else math.floor(radius)
    if R >= 0 and (2 * R + 1) ** 2 < h * w:
        # only the (2R + 1)^2 box around the arg-max can be inside the disk: gather it
        off = torch.arange(-R, R + 1, device=dev)
        ay = torch.div(arg, w, rounding_mode="floor").unsqueeze(-1)  # (*, 1)
        ax = (arg % w).unsqueeze(-1)
        py = (ay + off).unsqueeze(-1)  # (*, 2R+1, 1)
        px = (ax + off).unsqueeze(-2)  # (*, 1, 2R+1)
        inside = (py >= 0) & (py < h) & (px >= 0) & (px < w)
        inside = inside & ((off * off).unsqueeze(-1) + (off * off).unsqueeze(0) <= radius * radius)
        idx = (py.clamp(0, h - 1) * w + px.clamp(0, w - 1)).flatten(-2)  # (*, (2R+1)^2)
        vals = flat.gather(-1, idx)
        z = (vals - maxval.unsqueeze(-1)).mul_(1.0 / temperature).clamp_min_(-80.0)
        e = torch.exp(z) * inside.flatten(-2).to(dt)
        total = e.sum(-1).clamp_min(torch.finfo(dt).tiny)
        joints = torch.stack([(e * px.expand_as(inside).flatten(-2).to(dt)).sum(-1),
                              (e * py.expand_as(inside).flatten(-2).to(dt)).sum(-1)], -1) / total.unsqueeze(-1)
        return joints, maxval, maxval > threshold
    z = (flat - maxval.unsqueeze(-1)).mul_(1.0 / temperature).clamp_min_(-80.0)
    e = torch.exp(z).view(heatmaps.shape)
    ys = torch.arange(h, dtype=dt, device=dev)
    xs = torch.arange(w, dtype=dt, device=dev)
    if radius is not None:
        ax = (arg % w).to(dt).unsqueeze(-1)
        ay = torch.div(arg, w, rounding_mode="floor").to(dt).unsqueeze(-1)
        d2 = ((ys - ay) ** 2).unsqueeze(-1) + ((xs - ax) ** 2).unsqueeze(-2)  # (*, h, w)
        e = e * (d2 <= radius * radius).to(e.dtype)
    sx = e.sum(-2)  # (*, w)
    sy = e.sum(-1)  # (*, h)
    total = sx.sum(-1).clamp_min(torch.finfo(e.dtype).tiny)
    joints = torch.stack([(sx * xs).sum(-1), (sy * ys).sum(-1)], -1) / total.unsqueeze(-1)
    return joints, maxval, maxval > threshold


def to_image(joints: Tensor, affine: Tensor) -> Tensor:
    """Map heatmap pixels back to image pixels through each crop's affine (image -> heatmap): ``x = A^-1 x_hm``.

    Args:
        joints: (B, V, J, 2) heatmap pixels.
        affine: (B, V, 3, 3) image pixels -> heatmap pixels (the backbone's ``HeatmapOutput.affine``).

    Returns:
        (B, V, J, 2) image pixels.
    """
    if not isinstance(joints, Tensor) or joints.dim() < 2 or joints.shape[-1] != 2:
        raise ShapeError(f"joints must have shape (B, V, J, 2), got {tuple(getattr(joints, 'shape', ()))}")
    if not isinstance(affine, Tensor) or affine.shape[-2:] != (3, 3) or affine.shape[:-2] != joints.shape[:-2]:
        raise ShapeError(
            f"affine must have shape {tuple(joints.shape[:-2]) + (3, 3)} to match joints {tuple(joints.shape)}, "
            f"got {tuple(getattr(affine, 'shape', ()))}"
        )
    Ainv = torch.linalg.inv(affine.to(torch.float64)).to(joints.dtype)
    hom = torch.cat([joints, torch.ones_like(joints[..., :1])], -1)
    out = hom @ Ainv.transpose(-1, -2)
    return out[..., :2] / out[..., 2:3]
