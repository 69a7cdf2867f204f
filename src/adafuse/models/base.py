"""The one interface every 2D backbone answers, so that fusion never knows which backbone ran.

Coordinate systems (see also ``adafuse.geometry``):

- image pixels: the full camera image, pixel centres at integer coordinates (OpenCV convention);
- crop pixels: the network input, ``A_crop @ [x, y, 1]`` of image pixels (``adafuse.models.crops``);
- heatmap pixels (cells): ``affine @ [x, y, 1]`` of image pixels, cell centres at integer coordinates.

A backbone returns, per view, the heatmaps and the 3x3 affine from image pixels to heatmap pixels. The cameras
of the heatmaps are ``cams.transform_image(affine, (w, h))``; ``adafuse.fusion.to_image`` maps 2D joints back.

Adding a backbone (e.g. your own network) is one small class::

    class MyBackbone(Backbone):
        joint_names = OCCLUSION_PERSON

        def __init__(self, net):
            self.net = net

        def predict(self, images, boxes):
            crops, A = crop_boxes(images, boxes, (256, 256))              # (B, V, 3, 256, 256), (B, V, 3, 3)
            hm = self.net(crops.flatten(0, 1)).unflatten(0, crops.shape[:2])  # (B, V, J, 64, 64)
            return HeatmapOutput(hm, input_to_heatmap((256, 256), (64, 64)) @ A)
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import torch
from torch import Tensor

from adafuse.errors import ShapeError


@dataclass(frozen=True)
class HeatmapOutput:
    """What every backbone returns.

    Attributes:
        heatmaps: (B, V, J, h, w) float; peak about 1 at a confident joint, about 0 elsewhere.
        affine: (B, V, 3, 3) map from image pixels to heatmap pixels (last row 0, 0, 1).
    """

    heatmaps: Tensor
    affine: Tensor

    def __post_init__(self) -> None:
        if self.heatmaps.dim() != 5:
            raise ShapeError(f"heatmaps must have shape (B, V, J, h, w), got {tuple(self.heatmaps.shape)}")
        if tuple(self.affine.shape) != (*self.heatmaps.shape[:2], 3, 3):
            raise ShapeError(
                f"affine must have shape (B, V, 3, 3) = {(*self.heatmaps.shape[:2], 3, 3)}, got {tuple(self.affine.shape)}"
            )

    @property
    def size(self) -> tuple[int, int]:
        """Heatmap (width, height) in cells, as ``Cameras.transform_image`` wants it."""
        return int(self.heatmaps.shape[-1]), int(self.heatmaps.shape[-2])


@dataclass(frozen=True)
class Frames:
    """One batch of synchronised frames as every backbone takes them (``Backbone.from_frames``).

    Attributes:
        boxes: (B, V, 4) person boxes x0, y0, x1, y1 in image pixels (the whole image where no person was found).
        images: (B, V, H, W, 3) uint8 RGB full images (image backbones), or None.
        keypoints: (B, V, J, 3) 2D detections x, y, confidence (``KeypointHeatmaps``), or None.
    """

    boxes: Tensor
    images: Tensor | None = None
    keypoints: Tensor | None = None


def check_inputs(images: Tensor, boxes: Tensor) -> None:
    """Raise ``ShapeError`` unless ``images`` is uint8 (B, V, H, W, 3) and ``boxes`` is (B, V, 4)."""
    if not isinstance(images, Tensor) or images.dim() != 5 or images.shape[-1] != 3:
        shape = tuple(images.shape) if isinstance(images, Tensor) else type(images).__name__
        raise ShapeError(f"images must be a uint8 tensor of shape (B, V, H, W, 3), got {shape}")
    if images.dtype != torch.uint8:
        raise ShapeError(f"images must be uint8 RGB, got dtype {images.dtype}")
    if not isinstance(boxes, Tensor) or tuple(boxes.shape) != (*images.shape[:2], 4):
        shape = tuple(boxes.shape) if isinstance(boxes, Tensor) else type(boxes).__name__
        raise ShapeError(f"boxes must have shape (B, V, 4) = {(*images.shape[:2], 4)} (x0, y0, x1, y1), got {shape}")


class Backbone(abc.ABC):
    """A 2D pose network seen from outside: images and person boxes in, heatmaps and affines out.

    Attributes:
        joint_names: names of the J heatmap channels, in order (``adafuse.data.joints.OCCLUSION_PERSON``
            for the built-in backbones).
    """

    joint_names: tuple[str, ...] = ()

    @abc.abstractmethod
    def predict(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        """Heatmaps of every view.

        Args:
            images: (B, V, H, W, 3) uint8 RGB full images.
            boxes: (B, V, 4) person boxes x0, y0, x1, y1 in image pixels.

        Returns:
            ``HeatmapOutput`` with heatmaps (B, V, J, h, w) and affine (B, V, 3, 3) image px -> heatmap px.
        """

    def __call__(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        check_inputs(images, boxes)
        return self.predict(images, boxes)

    def from_frames(self, frames: Frames) -> HeatmapOutput:
        """Heatmaps of a batch of ``Frames`` (image backbones read ``frames.images``; see ``KeypointHeatmaps``)."""
        if frames.images is None:
            raise ShapeError(f"{type(self).__name__} needs images (Frames.images)")
        return self(frames.images, frames.boxes)
