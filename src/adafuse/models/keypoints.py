"""2D detections from another detector as a backbone: keypoints in, Gaussian heatmaps out.

``KeypointHeatmaps`` answers the same ``HeatmapOutput`` as the image backbones, so keypoint, video and image inputs
share one frame loop and one batch path through the engine. A detection becomes a Gaussian (``sigma`` heatmap
cells) whose peak is its confidence, in a heatmap covering the person's padded box; a missing keypoint (NaN or
confidence 0) gives an all-zero heatmap. Any skeleton: one heatmap channel per keypoint, named by
``joint_names``.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.conversions import apply_affine
from adafuse.models.base import Backbone, Frames, HeatmapOutput
from adafuse.models.codec import encode
from adafuse.models.crops import box_affine


def keypoints_to_heatmaps(
    points: Tensor, confidence: Tensor, affine: Tensor, size: tuple[int, int], sigma: float = 2.0
) -> Tensor:
    """Render 2D detections as heatmaps: one Gaussian per joint, its peak equal to the detection's confidence.

    Args:
        points: (*, J, 2) image pixels (NaN where missing).
        confidence: (*, J) in [0, 1]; 0 (or NaN point) gives an all-zero heatmap.
        affine: (*, 3, 3) image pixels -> heatmap pixels (``box_affine``).
        size: heatmap (w, h).
        sigma: Gaussian standard deviation in heatmap pixels.

    Returns:
        (*, J, h, w) heatmaps.
    """
    if points.shape[-1] != 2 or confidence.shape != points.shape[:-1] or affine.shape[-2:] != (3, 3):
        raise ShapeError(f"points (*, J, 2), confidence (*, J), affine (*, 3, 3) expected, got "
                         f"{tuple(points.shape)}, {tuple(confidence.shape)}, {tuple(affine.shape)}")
    hp = apply_affine(affine, points)  # (*, J, 2) heatmap pixels
    ok = torch.isfinite(hp).all(-1) & (confidence > 0)
    amp = torch.where(ok, confidence.clamp(0, 1), torch.zeros_like(confidence))
    return encode(torch.where(ok.unsqueeze(-1), hp, torch.full_like(hp, float("nan"))), size, sigma, amp)[0]


class KeypointHeatmaps(Backbone):
    """2D keypoints rendered as heatmaps, as a backbone (``from_frames`` reads ``Frames.keypoints``).

    Args:
        joint_names: (J,) names of the keypoints (the input skeleton's own names).
        heatmap_size: (w, h) cells (the shipped weight net was trained at 64 x 64, sigma 2).
        sigma: Gaussian width in heatmap cells.
        box_padding: person boxes are enlarged by this factor before the heatmap crop.
    """

    def __init__(self, joint_names: Sequence[str], heatmap_size: tuple[int, int] = (64, 64), sigma: float = 2.0,
                 box_padding: float = 1.25) -> None:
        self.joint_names = tuple(joint_names)
        self.heatmap_size = (int(heatmap_size[0]), int(heatmap_size[1]))
        self.sigma = float(sigma)
        self.box_padding = float(box_padding)

    def predict(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        raise ShapeError("KeypointHeatmaps renders 2D keypoints, not images: call from_frames(Frames(keypoints=...))")

    def from_frames(self, frames: Frames) -> HeatmapOutput:
        """Heatmaps of ``frames.keypoints`` (B, V, J, 3) (x, y, confidence; NaN = missing) in ``frames.boxes``."""
        kp, boxes = frames.keypoints, frames.boxes
        if kp is None or kp.dim() != 4 or kp.shape[-1] != 3 or kp.shape[2] != len(self.joint_names):
            raise ShapeError(f"keypoints must have shape (B, V, {len(self.joint_names)}, 3), got "
                             f"{None if kp is None else tuple(kp.shape)}")
        if tuple(boxes.shape) != (*kp.shape[:2], 4):
            raise ShapeError(f"boxes must have shape (B, V, 4) = {(*kp.shape[:2], 4)}, got {tuple(boxes.shape)}")
        A = box_affine(boxes, self.heatmap_size, self.box_padding)
        conf = torch.nan_to_num(kp[..., 2])
        return HeatmapOutput(keypoints_to_heatmaps(kp[..., :2], conf, A, self.heatmap_size, self.sigma), A)
