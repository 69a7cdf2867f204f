"""The softmax step after fusion and the windowed soft-argmax decoding (paper Section 3.3, "SoftMax operator").

As in the official code: ``softmax(H / temperature)`` over the heatmap, multiplied by a hard disk of radius
``window_sigmas * sigma`` around the arg-max, renormalised, and the expectation of the pixel coordinates taken. A
heatmap whose maximum is at or below ``threshold`` is unusable (the official code returns (0, 0) for it; here the
location is still computed and ``usable`` says False). Coordinates are heatmap pixels, (0, 0) the centre of the
top-left cell; ``to_image`` maps them back to image pixels through each crop's affine.
"""

from __future__ import annotations

import torch
from torch import Tensor

from adafuse.errors import ShapeError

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

    Args:
        heatmaps: (*, h, w) heatmaps (fused or not).
        temperature: softmax temperature (official 0.05).
        radius: disk radius in heatmap pixels around the arg-max (official 2.5 sigma); None: no window.
        threshold: a heatmap whose maximum is at or below it is flagged unusable.

    Returns:
        joints: (*, 2) expected (x, y) in heatmap pixels (differentiable w.r.t. ``heatmaps``),
        maxval: (*,) heatmap maximum, usable: (*,) bool ``maxval > threshold``.
    """
    p = heatmap_softmax(heatmaps, temperature)
    h, w = heatmaps.shape[-2:]
    flat = p.flatten(-2)
    maxval, arg = heatmaps.flatten(-2).max(-1)
    ys = torch.arange(h, dtype=heatmaps.dtype, device=heatmaps.device)
    xs = torch.arange(w, dtype=heatmaps.dtype, device=heatmaps.device)
    gx = xs.repeat(h)  # (hw,)
    gy = ys.repeat_interleave(w)
    if radius is not None:
        ax = (arg % w).to(heatmaps.dtype).unsqueeze(-1)
        ay = torch.div(arg, w, rounding_mode="floor").to(heatmaps.dtype).unsqueeze(-1)
        disk = ((gx - ax) ** 2 + (gy - ay) ** 2 <= radius * radius).to(flat.dtype)
        flat = flat * disk
    flat = flat / flat.sum(-1, keepdim=True).clamp_min(torch.finfo(flat.dtype).tiny)
    joints = torch.stack([(flat * gx).sum(-1), (flat * gy).sum(-1)], -1)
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
