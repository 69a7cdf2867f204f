"""Heatmap codec: Gaussian targets (encode) and their decoding (argmax, soft-argmax), tested against each other.

Heatmap pixels (cells) have their centres at integer coordinates: cell ``(i, j)`` (row, column) is the point
``x = j, y = i``. Targets are unnormalised Gaussians ``exp(-d^2 / (2 sigma^2))`` centred at the sub-cell joint
position (peak 1 when the joint sits on a cell centre), so decoding can recover sub-cell positions.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import check_shape


def _hm_size(size: Sequence[int] | int) -> tuple[int, int]:
    if isinstance(size, int):
        size = (size, size)
    if len(size) != 2 or any(int(s) <= 0 for s in size):
        raise ShapeError(f"size must be (width, height) with positive entries, got {size!r}")
    return int(size[0]), int(size[1])


def encode(joints: Tensor, size: Sequence[int] | int, sigma: float, amplitude: Tensor | None = None
           ) -> tuple[Tensor, Tensor]:
    """Gaussian target heatmaps.

    Args:
        joints: (*, J, 2) joint positions in heatmap pixels (NaN: missing).
        size: (width, height) of the heatmaps.
        sigma: Gaussian standard deviation in heatmap pixels.
        amplitude: (*, J) peak of each Gaussian, or None for 1 (applied to the (h,) factor before the outer
            product: one pass over the heatmaps, not two).

    Returns:
        heatmaps (*, J, h, w) in [0, 1] (all zeros for a missing joint) and inside (*, J) bool, True where the joint
        lies on the heatmap (within half a cell of its border) and is finite.
    """
    check_shape("joints", joints, (None, 2))
    if not sigma > 0:
        raise ShapeError(f"sigma must be positive, got {sigma!r}")
    w, h = _hm_size(size)
    dtype = joints.dtype if joints.is_floating_point() else torch.float32
    joints = joints.to(dtype)
    finite = torch.isfinite(joints).all(-1)
    pos = torch.where(finite.unsqueeze(-1), joints, torch.zeros_like(joints))
    xs = torch.arange(w, dtype=dtype, device=joints.device)
    ys = torch.arange(h, dtype=dtype, device=joints.device)
    gx = torch.exp(-((xs - pos[..., 0:1]) ** 2) / (2 * sigma**2))  # (*, J, w)
    gy = torch.exp(-((ys - pos[..., 1:2]) ** 2) / (2 * sigma**2))  # (*, J, h)
    scale = finite.to(dtype) if amplitude is None else torch.where(finite, amplitude.to(dtype), 0.0)
    heatmaps = (gy * scale.unsqueeze(-1)).unsqueeze(-1) * gx.unsqueeze(-2)
    inside = finite & (pos[..., 0] >= -0.5) & (pos[..., 0] <= w - 0.5) & (pos[..., 1] >= -0.5) & (pos[..., 1] <= h - 0.5)
    return heatmaps, inside


def flat_argmax(heatmaps: Tensor) -> tuple[Tensor, Tensor]:
    """Maximum of each heatmap and its index in the flattened heatmap (the first one in row-major order on ties,
    as ``heatmaps.flatten(-2).max(-1)``), found from the row maxima: torch's CPU arg-max over a whole heatmap is
    ~10x slower than a max, so only the (h,) row maxima and one (w,) row go through an arg-max.

    Args:
        heatmaps: (*, h, w).

    Returns:
        maxvals (*,) and idx (*,) int64 ``row * w + column``.
    """
    h, w = heatmaps.shape[-2:]
    rows = heatmaps.amax(-1)  # (*, h)
    maxvals, r = rows.max(-1)
    row = heatmaps.gather(-2, r[..., None, None].expand(*r.shape, 1, w)).squeeze(-2)  # (*, w)
    return maxvals, r * w + row.argmax(-1)


def argmax(heatmaps: Tensor) -> tuple[Tensor, Tensor]:
    """Integer position and value of each heatmap's maximum.

    Args:
        heatmaps: (*, J, h, w).

    Returns:
        coords (*, J, 2) (x, y) heatmap pixels, float; maxvals (*, J).
    """
    check_shape("heatmaps", heatmaps, (None, None, None))
    w = heatmaps.shape[-1]
    maxvals, idx = flat_argmax(heatmaps)
    coords = torch.stack([idx % w, torch.div(idx, w, rounding_mode="floor")], -1).to(heatmaps.dtype)
    return coords, maxvals


def soft_argmax(heatmaps: Tensor, temperature: float | None = 0.05, radius: float | None = None) -> tuple[Tensor, Tensor]:
    """Expected position under weights derived from the heatmap, optionally within a disk around the argmax.

    With ``temperature`` the weights are ``softmax(H / temperature)`` over the heatmap (the official AdaFuse
    "SoftMax" uses 0.05 with a disk of radius 2.5 sigma); with ``temperature=None`` they are ``max(H, 0)``, which
    recovers the centre of a Gaussian target exactly up to the truncation at the border. Differentiable in H.

    Args:
        heatmaps: (*, J, h, w).
        temperature: softmax temperature, or None for the heatmap values themselves.
        radius: disk radius in heatmap pixels around the argmax, or None for the whole heatmap.

    Returns:
        coords (*, J, 2) (x, y) heatmap pixels; maxvals (*, J) the heatmap maxima.
    """
    check_shape("heatmaps", heatmaps, (None, None, None))
    h, w = heatmaps.shape[-2:]
    flat = heatmaps.flatten(-2)
    maxvals, _ = flat.max(-1, keepdim=True)
    if temperature is None:
        weights = flat.clamp_min(0)
    else:
        if not temperature > 0:
            raise ShapeError(f"temperature must be positive or None, got {temperature!r}")
        weights = torch.exp((flat - maxvals) / temperature)
    xs = torch.arange(w, dtype=heatmaps.dtype, device=heatmaps.device).repeat(h)
    ys = torch.arange(h, dtype=heatmaps.dtype, device=heatmaps.device).repeat_interleave(w)
    if radius is not None:
        peak, _ = argmax(heatmaps.detach())
        d2 = (xs - peak[..., 0:1]) ** 2 + (ys - peak[..., 1:2]) ** 2
        weights = weights * (d2 <= radius**2)
    total = weights.sum(-1)
    safe = torch.where(total > 0, total, torch.ones_like(total))
    x = (weights * xs).sum(-1) / safe
    y = (weights * ys).sum(-1) / safe
    coords = torch.stack([x, y], -1)
    if temperature is None:  # an all-zero heatmap has no position: fall back to its argmax
        coords = torch.where((total > 0).unsqueeze(-1), coords, argmax(heatmaps)[0])
    return coords, maxvals.squeeze(-1)


def decode(heatmaps: Tensor, method: str = "taylor", sigma: float = 2.0) -> tuple[Tensor, Tensor]:
    """Joint positions from heatmaps.

    Args:
        heatmaps: (*, J, h, w).
        method: ``"argmax"`` (integer cells), ``"quarter"`` (argmax moved a quarter cell towards the larger
            neighbour, as SimpleBaseline), ``"taylor"`` (one Newton step on log H at the argmax from finite
            differences, as DARK without its blur: exact for a Gaussian, hence the inverse of ``encode``; falls back
            to the argmax where log H is not concave there, and the step is clipped to one cell) or ``"local"``
            (``soft_argmax`` of max(H, 0) within 2 sigma of the argmax).
        sigma: the targets' sigma (used by ``"local"``).

    Returns:
        coords (*, J, 2) (x, y) heatmap pixels; maxvals (*, J).
    """
    if method == "argmax":
        return argmax(heatmaps)
    if method == "local":
        return soft_argmax(heatmaps, temperature=None, radius=2.0 * sigma)
    if method not in ("quarter", "taylor"):
        raise ShapeError(f"method must be 'argmax', 'quarter', 'taylor' or 'local', got {method!r}")
    coords, maxvals = argmax(heatmaps)
    h, w = heatmaps.shape[-2:]
    ix, iy = coords[..., 0].long(), coords[..., 1].long()
    src = heatmaps if method == "quarter" else torch.log(heatmaps.clamp_min(1e-10))
    flat = src.flatten(-2)

    def at(dx: int, dy: int) -> Tensor:
        x, y = (ix + dx).clamp(0, w - 1), (iy + dy).clamp(0, h - 1)
        return flat.gather(-1, (y * w + x).unsqueeze(-1)).squeeze(-1)

    inx = (ix > 0) & (ix < w - 1)
    iny = (iy > 0) & (iy < h - 1)
    zero = torch.zeros_like(maxvals)
    if method == "quarter":
        dx = torch.where(inx, torch.sign(at(1, 0) - at(-1, 0)), zero)
        dy = torch.where(iny, torch.sign(at(0, 1) - at(0, -1)), zero)
        return coords + 0.25 * torch.stack([dx, dy], -1), maxvals
    c = at(0, 0)
    gx, gy = (at(1, 0) - at(-1, 0)) / 2, (at(0, 1) - at(0, -1)) / 2
    hxx, hyy = at(1, 0) - 2 * c + at(-1, 0), at(0, 1) - 2 * c + at(0, -1)
    hxy = (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1)) / 4
    det = hxx * hyy - hxy * hxy
    ok = inx & iny & (hxx < 0) & (det > 0)
    safe = torch.where(ok, det, torch.ones_like(det))
    ox = -(hyy * gx - hxy * gy) / safe  # -H^-1 g
    oy = -(hxx * gy - hxy * gx) / safe
    offset = torch.stack([torch.where(ok, ox, zero), torch.where(ok, oy, zero)], -1).clamp(-1, 1)
    return coords + offset, maxvals
