"""Conversions at the edge: foreign camera conventions and image affines.

- Rodrigues vectors (OpenCV, Pose2Sim/anipose TOML, EasyMocap) <-> rotation matrices (via kornia).
- Human3.6M / official AdaFuse extrinsics ``x_cam = R (X - T)`` with ``T`` the camera centre <-> ours
  ``x_cam = R X + t`` (so ``t = -R T``).
- Image affines (3x3, last row 0 0 1) image -> crop -> resized crop -> heatmap. Pixel convention: integer coordinates
  are pixel centres, so an image of width ``w`` covers ``[-0.5, w - 0.5]``; every affine maps that covered
  rectangle onto the destination's. A heatmap camera is ``cams.transform_image(A, (w, h))`` (``K' = A K``).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras, broadcast_shapes, check_shape

__all__ = [
    "rodrigues_to_matrix",
    "matrix_to_rodrigues",
    "h36m_to_extrinsics",
    "extrinsics_to_h36m",
    "cameras_from_h36m",
    "crop_affine",
    "resize_affine",
    "image_to_heatmap_affine",
    "official_box_size",
    "apply_affine",
    "invert_affine",
]


def rodrigues_to_matrix(rvec: Tensor) -> Tensor:
    """Rodrigues (axis-angle) vectors (*, 3) -> rotation matrices (*, 3, 3), as ``cv2.Rodrigues``."""
    check_shape("rvec", rvec, (3,))
    # exp of the skew-symmetric matrix [r]x is Rodrigues' formula, exact at every angle (0 included); torch's
    # matrix_exp rather than kornia here: importing kornia costs ~1.5 s of every CLI start that reads a calibration
    x, y, z = rvec.unbind(-1)
    zero = torch.zeros_like(x)
    skew = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(*rvec.shape[:-1], 3, 3)
    return torch.linalg.matrix_exp(skew)


def matrix_to_rodrigues(R: Tensor) -> Tensor:
    """Rotation matrices (*, 3, 3) -> Rodrigues vectors (*, 3) with angle in [0, pi], as ``cv2.Rodrigues``.

    Computed in float64 (kornia's quaternion path) and returned in ``R``'s dtype.
    """
    check_shape("R", R, (3, 3))
    flat = R.reshape(-1, 3, 3).to(torch.float64)
    from kornia.geometry.conversions import rotation_matrix_to_axis_angle

    return rotation_matrix_to_axis_angle(flat).reshape(*R.shape[:-2], 3).to(R.dtype)


def h36m_to_extrinsics(R: Tensor, T: Tensor, scale: float = 1.0) -> tuple[Tensor, Tensor]:
    """Human3.6M / official convention ``x_cam = R (X - T)`` (T = camera centre) -> ``x_cam = R X + t``.

    Args:
        R: (*, 3, 3) world-to-camera rotation.
        T: (*, 3) or (*, 3, 1) camera centre in the file's unit.
        scale: multiplies T (e.g. 0.001 for millimetres to metres).

    Returns:
        R (*, 3, 3) unchanged and t (*, 3) = -R (scale T).
    """
    check_shape("R", R, (3, 3))
    if T.shape[-2:] == (3, 1):
        T = T.squeeze(-1)
    check_shape("T", T, (3,))
    t = -(R @ (scale * T).unsqueeze(-1)).squeeze(-1)
    return R, t


def extrinsics_to_h36m(R: Tensor, t: Tensor, scale: float = 1.0) -> tuple[Tensor, Tensor]:
    """Inverse of ``h36m_to_extrinsics``: R (*, 3, 3), t (*, 3) -> R, T (*, 3) = -R^T t / scale (camera centre)."""
    check_shape("R", R, (3, 3))
    check_shape("t", t, (3,))
    return R, -(R.transpose(-1, -2) @ t.unsqueeze(-1)).squeeze(-1) / scale


def cameras_from_h36m(
    R: Tensor,
    T: Tensor,
    f: Tensor,
    c: Tensor,
    k: Tensor | None = None,
    p: Tensor | None = None,
    size: Tensor | None = None,
    names: Sequence[str] = (),
    scale: float = 0.001,
) -> Cameras:
    """Cameras from the official AdaFuse / Human3.6M parameters.

    Args:
        R: (*, 3, 3); T: (*, 3) camera centre (millimetres by default: ``scale`` 0.001 gives metres).
        f: (*, 2) focal lengths fx, fy; c: (*, 2) principal point cx, cy (pixels).
        k: (*, 3) radial k1, k2, k3; p: (*, 2) tangential.
        size: (*, 2) width, height (default: twice the principal point).

    Note: Human3.6M's tangential model (``x (radial + p0 y + p1 x) + p1 r^2``) is not OpenCV's; ``p`` maps to
    OpenCV's (p1, p2) = (p[0], p[1]), which matches the ``r^2`` terms and differs in the cross terms by well
    under a pixel for the published coefficients (|p| < 2e-3).
    """
    R = torch.as_tensor(R, dtype=torch.float64)
    T = torch.as_tensor(T, dtype=torch.float64)
    f = torch.as_tensor(f, dtype=torch.float64).reshape(*R.shape[:-2], 2)
    c = torch.as_tensor(c, dtype=torch.float64).reshape(*R.shape[:-2], 2)
    R, t = h36m_to_extrinsics(R, T.reshape(*R.shape[:-2], 3), scale)
    K = torch.zeros(*R.shape[:-2], 3, 3, dtype=torch.float64)
    K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2], K[..., 2, 2] = f[..., 0], f[..., 1], c[..., 0], c[..., 1], 1
    lead = R.shape[:-2]
    k = (
        torch.zeros(*lead, 3, dtype=torch.float64)
        if k is None
        else torch.as_tensor(k, dtype=torch.float64).reshape(*lead, 3)
    )
    p = (
        torch.zeros(*lead, 2, dtype=torch.float64)
        if p is None
        else torch.as_tensor(p, dtype=torch.float64).reshape(*lead, 2)
    )
    dist = torch.stack([k[..., 0], k[..., 1], p[..., 0], p[..., 1], k[..., 2]], -1)
    return Cameras.create(K, R, t, dist, size, names)


# ---- image affines ---------------------------------------------------------------------------------------------------
def _as_size(size, name: str, like: Tensor) -> Tensor:
    s = torch.as_tensor(size, dtype=like.dtype, device=like.device)
    if s.shape[-1:] != (2,):
        raise ShapeError(f"{name} must be (w, h) or (*, 2), got shape {tuple(s.shape)}")
    if bool((s <= 0).any()):
        raise ShapeError(f"{name} must be positive, got {s.tolist()}")
    return s


def crop_affine(
    center: Tensor, size: Tensor, out_size: Tensor | Sequence[float], rotation_deg: Tensor | float = 0.0
) -> Tensor:
    """Affine from image pixels to the pixels of a (rotated) crop resized to ``out_size``.

    The crop is the box of ``size`` (w, h image pixels) centred at ``center``, turned by ``rotation_deg``
    anticlockwise as seen on screen (image y points down); its axes become the output's axes, its centre the output's
    centre ``((w_out - 1) / 2, (h_out - 1) / 2)``. With rotation 0 and ``size == out_size`` it is a pure shift.

    Args:
        center: (*, 2) box centre in image pixels.
        size: (*, 2) box width and height in image pixels.
        out_size: (2,) or (*, 2) output width and height in pixels.
        rotation_deg: (*) or scalar, degrees.

    Returns:
        (*, 3, 3) affine ``A`` with ``[u', v', 1] = A [u, v, 1]``.
    """
    check_shape("center", center, (2,))
    if not center.is_floating_point():
        center = center.to(torch.get_default_dtype())
    size = _as_size(size, "size", center)
    out = _as_size(out_size, "out_size", center)
    rot = torch.as_tensor(rotation_deg, dtype=center.dtype, device=center.device)
    lead = broadcast_shapes(center.shape[:-1], size.shape[:-1], out.shape[:-1], rot.shape)
    center, size, out = center.expand(*lead, 2), size.expand(*lead, 2), out.expand(*lead, 2)
    th = rot.expand(lead) * (math.pi / 180.0)
    cos, sin = torch.cos(th), torch.sin(th)
    sx, sy = out[..., 0] / size[..., 0], out[..., 1] / size[..., 1]
    # box axes in the image: e1 = (cos, -sin), e2 = (sin, cos); crop coords = S [e1; e2] (p - c) + out centre
    a, b = sx * cos, -sx * sin
    c_, d = sy * sin, sy * cos
    ox, oy = (out[..., 0] - 1) / 2, (out[..., 1] - 1) / 2
    tx = ox - (a * center[..., 0] + b * center[..., 1])
    ty = oy - (c_ * center[..., 0] + d * center[..., 1])
    zero, one = torch.zeros_like(a), torch.ones_like(a)
    return torch.stack(
        [torch.stack([a, b, tx], -1), torch.stack([c_, d, ty], -1), torch.stack([zero, zero, one], -1)], -2
    )


def resize_affine(in_size: Tensor | Sequence[float], out_size: Tensor | Sequence[float], dtype=None) -> Tensor:
    """Affine from the pixels of an image of ``in_size`` (w, h) to the same image resized to ``out_size``.

    ``u' = (u + 0.5) * w_out / w_in - 0.5`` (pixel-centre convention; e.g. crop 256 -> heatmap 64).

    Returns:
        (*, 3, 3).
    """
    like = torch.empty(0, dtype=dtype or torch.get_default_dtype())
    i = _as_size(in_size, "in_size", like)
    o = _as_size(out_size, "out_size", like)
    i, o = torch.broadcast_tensors(i, o)
    s = o / i
    zero, one = torch.zeros_like(s[..., 0]), torch.ones_like(s[..., 0])
    return torch.stack(
        [
            torch.stack([s[..., 0], zero, 0.5 * s[..., 0] - 0.5], -1),
            torch.stack([zero, s[..., 1], 0.5 * s[..., 1] - 0.5], -1),
            torch.stack([zero, zero, one], -1),
        ],
        -2,
    )


def image_to_heatmap_affine(
    center: Tensor,
    size: Tensor,
    input_size: Tensor | Sequence[float],
    heatmap_size: Tensor | Sequence[float],
    rotation_deg: Tensor | float = 0.0,
) -> Tensor:
    """Image pixels -> network input crop (``input_size``) -> heatmap (``heatmap_size``), composed: (*, 3, 3).

    The heatmap camera of each view is ``cams.transform_image(A, heatmap_size)``; back to image pixels with
    ``invert_affine(A)``.
    """
    crop = crop_affine(center, size, input_size, rotation_deg)
    return resize_affine(input_size, heatmap_size, dtype=crop.dtype).to(crop.device) @ crop


def official_box_size(scale: Tensor) -> Tensor:
    """The official code's ``scale`` (*, 2) (box size / 200, "pixel_std") -> box size (*, 2) in pixels."""
    return scale * 200.0


def apply_affine(A: Tensor, points: Tensor) -> Tensor:
    """Map points (*, N, 2) by affines (*, 3, 3) -> (*, N, 2)."""
    check_shape("A", A, (3, 3))
    check_shape("points", points, (None, 2))
    A = A.to(points.dtype)
    return points @ A[..., :2, :2].transpose(-1, -2) + A[..., None, :2, 2]


def invert_affine(A: Tensor) -> Tensor:
    """Inverse of affines (*, 3, 3) (last row 0 0 1), exact in closed form."""
    check_shape("A", A, (3, 3))
    L = A[..., :2, :2]
    det = L[..., 0, 0] * L[..., 1, 1] - L[..., 0, 1] * L[..., 1, 0]
    if bool((det == 0).any()):
        raise ShapeError("A is singular (its 2x2 linear part has determinant 0)")
    inv = (
        torch.stack(
            [torch.stack([L[..., 1, 1], -L[..., 0, 1]], -1), torch.stack([-L[..., 1, 0], L[..., 0, 0]], -1)], -2
        )
        / det[..., None, None]
    )
    t = -(inv @ A[..., :2, 2:3])
    bottom = torch.zeros_like(A[..., 2:3, :])
    bottom[..., 0, 2] = 1
    return torch.cat([torch.cat([inv, t], -1), bottom], -2)
