"""Person crops as one image affine, shared by the network input, its heatmaps and the view's camera.

Every crop, with or without augmentation (scale, rotation, shift), is a single 3x3 affine ``A`` from image pixels
to crop pixels (pixel centres at integer coordinates, OpenCV's convention). The same ``A`` warps the image
(``warp``), maps the 2D ground truth (``adafuse.geometry.conversions.apply_affine``) and updates the camera (``Cameras.transform_image``), so the
epipolar geometry of augmented crops stays exact. The heatmap affine is ``input_to_heatmap(...) @ A``.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras, broadcast_shapes, check_shape


def _size2(size: Sequence[int] | int, name: str) -> tuple[int, int]:
    if isinstance(size, int):
        size = (size, size)
    if len(size) != 2 or any(int(s) <= 0 for s in size):
        raise ShapeError(f"{name} must be (width, height) with positive entries, got {size!r}")
    return int(size[0]), int(size[1])


def box_center_size(boxes: Tensor, aspect: float = 1.0, padding: float = 1.25) -> tuple[Tensor, Tensor]:
    """The crop region of each person box: its centre and a size of the given aspect ratio, padded.

    Args:
        boxes: (*, 4) x0, y0, x1, y1 in image pixels.
        aspect: width / height of the crop (the network input's aspect ratio).
        padding: factor applied to the box after it was grown to ``aspect`` (the official code uses 1.25).

    Returns:
        center (*, 2) and size (*, 2) (width, height) of the crop region, in image pixels.
    """
    check_shape("boxes", boxes, (4,))
    boxes = boxes.to(torch.get_default_dtype()) if not boxes.is_floating_point() else boxes
    center = (boxes[..., :2] + boxes[..., 2:]) / 2
    w = (boxes[..., 2] - boxes[..., 0]).clamp_min(1.0)
    h = (boxes[..., 3] - boxes[..., 1]).clamp_min(1.0)
    w = torch.maximum(w, h * aspect)
    h = w / aspect
    return center, torch.stack([w, h], -1) * padding


def crop_affine(
    center: Tensor,
    size: Tensor,
    out_size: Sequence[int] | int,
    scale: Tensor | None = None,
    rotation: Tensor | None = None,
    shift: Tensor | None = None,
) -> Tensor:
    """The affine from image pixels to crop pixels.

    The region of ``size * scale`` image pixels around ``center + shift * size``, rotated by ``rotation``, fills the
    ``out_size`` crop. Pixel centres are at integer coordinates in both images.

    Args:
        center: (*, 2) region centre in image pixels.
        size: (*, 2) region width and height in image pixels.
        out_size: (width, height) of the crop in pixels.
        scale: (*,) zoom-out factor (> 1 shows more of the image), default 1.
        rotation: (*,) degrees; positive turns the image content counter-clockwise on screen. Default 0.
        shift: (*, 2) centre offset as a fraction of ``size``. Default 0.

    Returns:
        (*, 3, 3) affine ``A``: crop = A @ [x, y, 1].
    """
    check_shape("center", center, (2,))
    check_shape("size", size, (2,))
    ow, oh = _size2(out_size, "out_size")
    lead = broadcast_shapes(center.shape[:-1], size.shape[:-1])
    dtype = center.dtype if center.is_floating_point() else torch.get_default_dtype()
    center = center.to(dtype).expand(*lead, 2)
    size = size.to(dtype).expand(*lead, 2)
    scale = torch.ones(lead, dtype=dtype) if scale is None else scale.to(dtype).expand(lead)
    rotation = torch.zeros(lead, dtype=dtype) if rotation is None else rotation.to(dtype).expand(lead)
    if shift is not None:
        center = center + shift.to(dtype).expand(*lead, 2) * size
    sx = ow / (size[..., 0] * scale)
    sy = oh / (size[..., 1] * scale)
    th = rotation * (math.pi / 180.0)
    c, s = torch.cos(th), torch.sin(th)
    # q = S @ Rot @ (p - center) + out_centre; the rotation is clockwise in y-down coordinates = counter-clockwise
    # on screen for the content.
    a11, a12 = sx * c, sx * s
    a21, a22 = -sy * s, sy * c
    ocx, ocy = (ow - 1) / 2.0, (oh - 1) / 2.0
    tx = ocx - (a11 * center[..., 0] + a12 * center[..., 1])
    ty = ocy - (a21 * center[..., 0] + a22 * center[..., 1])
    zero, one = torch.zeros_like(tx), torch.ones_like(tx)
    return torch.stack(
        [torch.stack([a11, a12, tx], -1), torch.stack([a21, a22, ty], -1), torch.stack([zero, zero, one], -1)], -2
    )


def box_affine(boxes: Tensor, size: tuple[int, int], padding: float = 1.25) -> Tensor:
    """Affines from image pixels to a (w, h) heatmap of a padded box grown to the heatmap's aspect ratio.

    Args:
        boxes: (*, 4) x0, y0, x1, y1 in image pixels.
        size: heatmap (w, h).
        padding: the box is enlarged by this factor about its centre.

    Returns:
        (*, 3, 3) affine ``A`` with heatmap pixel = A @ image pixel (pixel centres at integer coordinates).
    """
    if not isinstance(boxes, Tensor):
        raise ShapeError(f"boxes must be a tensor of shape (*, 4), got {type(boxes).__name__}")
    w, h = size
    center, region = box_center_size(boxes, aspect=w / h, padding=padding)
    return crop_affine(center, region, (w, h))


def input_to_heatmap(in_size: Sequence[int] | int, hm_size: Sequence[int] | int, dtype=None) -> Tensor:
    """(3, 3) affine from network-input pixels to heatmap cells (cell ``i`` covers input pixels of its stride).

    ``x_hm = (x_in + 0.5) * w_hm / w_in - 0.5``, so the centres of pixels and cells line up.
    """
    iw, ih = _size2(in_size, "in_size")
    hw, hh = _size2(hm_size, "hm_size")
    sx, sy = hw / iw, hh / ih
    A = torch.eye(3, dtype=dtype or torch.get_default_dtype())
    A[0, 0], A[1, 1] = sx, sy
    A[0, 2], A[1, 2] = 0.5 * sx - 0.5, 0.5 * sy - 0.5
    return A


def warp(images: Tensor, A: Tensor, out_size: Sequence[int] | int, backend: str = "auto") -> Tensor:
    """Warp images into crops (bilinear, zeros outside the image).

    Args:
        images: (*, H, W, 3) uint8 (or float in [0, 1]) RGB images.
        A: (*, 3, 3) image pixels -> crop pixels.
        out_size: (width, height) of the crops.
        backend: ``"torch"`` (one batched ``grid_sample``; any device, differentiable in float images), ``"cv2"``
            (``cv2.warpAffine`` per image, uint8 on the CPU: 4x faster there, fixed-point interpolation within
            1/255 of the torch result) or ``"auto"`` (cv2 for uint8 CPU images, else torch).

    Returns:
        (*, 3, h, w) float32 crops in [0, 1], channels first.
    """
    if not isinstance(images, Tensor) or images.dim() < 3 or images.shape[-1] != 3:
        raise ShapeError(f"images must have shape (*, H, W, 3), got {tuple(getattr(images, 'shape', ()))}")
    check_shape("A", A, (3, 3))
    if A.shape[:-2] != images.shape[:-3]:
        raise ShapeError(f"A must have shape {(*images.shape[:-3], 3, 3)} to match images, got {tuple(A.shape)}")
    if backend not in ("auto", "torch", "cv2"):
        raise ShapeError(f"backend must be 'auto', 'torch' or 'cv2', got {backend!r}")
    ow, oh = _size2(out_size, "out_size")
    lead = images.shape[:-3]
    H, W = images.shape[-3], images.shape[-2]
    use_cv2 = backend == "cv2" or (backend == "auto" and images.dtype == torch.uint8 and images.device.type == "cpu")
    if use_cv2:
        import cv2
        import numpy as np

        src = images.reshape(-1, H, W, 3).cpu().numpy()
        M = A.reshape(-1, 3, 3)[:, :2].detach().cpu().double().numpy()
        out = np.stack([
            cv2.warpAffine(src[i], M[i], (ow, oh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            for i in range(src.shape[0])  # one C call per view: no batched warp in OpenCV
        ]) if src.shape[0] else np.zeros((0, oh, ow, 3), src.dtype)
        crops = torch.from_numpy(out).to(images.device).permute(0, 3, 1, 2).float()
        crops = crops / 255.0 if images.dtype == torch.uint8 else crops
        return crops.reshape(*lead, 3, oh, ow)
    img = images.reshape(-1, H, W, 3).permute(0, 3, 1, 2)
    img = img.float() / 255.0 if images.dtype == torch.uint8 else img.float()
    Ainv = torch.linalg.inv(A.reshape(-1, 3, 3).double()).float().to(images.device)
    ys, xs = torch.meshgrid(torch.arange(oh, dtype=torch.float32, device=images.device),
                            torch.arange(ow, dtype=torch.float32, device=images.device), indexing="ij")
    grid = torch.stack([xs, ys], -1).reshape(1, -1, 2)  # (1, h*w, 2) crop pixels
    src_pts = grid @ Ainv[:, :2, :2].transpose(-1, -2) + Ainv[:, None, :2, 2]  # (N, h*w, 2) image pixels
    norm = torch.tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)], device=images.device)
    src_pts = (src_pts * norm - 1).reshape(-1, oh, ow, 2)
    out_t = F.grid_sample(img, src_pts, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out_t.reshape(*lead, 3, oh, ow)


def crop_boxes(
    images: Tensor,
    boxes: Tensor,
    out_size: Sequence[int] | int,
    padding: float = 1.25,
    scale: Tensor | None = None,
    rotation: Tensor | None = None,
    shift: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Crop every view around its person box.

    Args:
        images: (*, H, W, 3) uint8 RGB, e.g. (B, V, H, W, 3).
        boxes: (*, 4) person boxes x0, y0, x1, y1 in image pixels.
        out_size: (width, height) of the crops.
        padding: box padding factor (see ``box_center_size``).
        scale, rotation, shift: optional augmentation, (*,), (*,) degrees, (*, 2) (see ``crop_affine``).

    Returns:
        crops (*, 3, h, w) float in [0, 1] and A (*, 3, 3) image pixels -> crop pixels.
    """
    ow, oh = _size2(out_size, "out_size")
    center, size = box_center_size(boxes.float(), ow / oh, padding)
    A = crop_affine(center, size, (ow, oh), scale, rotation, shift)
    return warp(images, A, (ow, oh)), A


def crop_views(
    images: Tensor,
    boxes: Tensor,
    cams: Cameras,
    out_size: Sequence[int] | int,
    padding: float = 1.25,
    scale: Tensor | None = None,
    rotation: Tensor | None = None,
    shift: Tensor | None = None,
) -> tuple[Tensor, Tensor, Cameras]:
    """``crop_boxes`` plus the cameras of the crops (``K' = A @ K``), so that projections land in the crops.

    Args:
        images: (B, V, H, W, 3) uint8; boxes: (B, V, 4); cams: ``Cameras`` (B, V) of the full images.

    Returns:
        crops (B, V, 3, h, w), A (B, V, 3, 3), cams_crop ``Cameras`` (B, V) with size (w, h).
    """
    if tuple(cams.shape) != tuple(boxes.shape[:-1]):
        raise ShapeError(f"cams must have shape {tuple(boxes.shape[:-1])} like boxes, got {tuple(cams.shape)}")
    crops, A = crop_boxes(images, boxes, out_size, padding, scale, rotation, shift)
    ow, oh = _size2(out_size, "out_size")
    return crops, A, cams.transform_image(A, (float(ow), float(oh)))


def random_augmentation(
    shape: Sequence[int],
    scale_factor: float,
    rotation_factor: float,
    rotation_prob: float = 0.6,
    shift_factor: float = 0.0,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Random crop augmentation, as in SimpleBaseline: scale ``1 + N(0,1) * sf`` clipped to ``[1-sf, 1+sf]``,
    rotation ``N(0,1) * rf`` clipped to ``[-2rf, 2rf]`` degrees with probability ``rotation_prob`` (else 0), and a
    shift uniform in ``[-shift_factor, shift_factor]`` of the region size.

    Returns:
        scale (*shape), rotation (*shape) degrees, shift (*shape, 2).
    """
    shape = tuple(shape)
    g = generator
    scale = (1 + torch.randn(shape, generator=g) * scale_factor).clamp(1 - scale_factor, 1 + scale_factor)
    rot = (torch.randn(shape, generator=g) * rotation_factor).clamp(-2 * rotation_factor, 2 * rotation_factor)
    rot = torch.where(torch.rand(shape, generator=g) < rotation_prob, rot, torch.zeros_like(rot))
    shift = (torch.rand(*shape, 2, generator=g) * 2 - 1) * shift_factor
    return scale, rot, shift
