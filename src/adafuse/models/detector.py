"""MediaPipe's BlazePose person detector (``pose_detection.tflite``, in the ``blazepose-full`` model files), run with
``ai-edge-litert``, to place the first person boxes in video / image mode.

The model takes a 224 x 224 RGB image in [-1, 1] (the frame letterboxed: scaled to fit, padded to a square) and
returns, for 2254 SSD anchors, a score logit and 12 numbers: box centre, width and height, and four keypoints
(x, y): 0 mid-hip, 1 a point whose distance to the mid-hip is the radius of a circle around the whole body,
2 mid-shoulder, 3 the same for the upper body. The anchors follow MediaPipe's SSD anchor options for this model
(5 layers, strides 8, 16, 32, 32, 32, one aspect ratio plus one interpolated scale, fixed anchor size, offset 0.5).
As in MediaPipe's pose landmark graph, the person's region is the square centred on keypoint 0 with half side
``|kp1 - kp0|``; the landmark model's crop then pads it by 1.25 (``adafuse.models.pretrained.BlazePose``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch import Tensor

from adafuse.errors import MissingDependencyError, ShapeError

INPUT = 224
STRIDES = (8, 16, 32, 32, 32)


def anchors() -> np.ndarray:
    """(2254, 2) anchor centres in [0, 1] (x, y), in the order of the model's outputs."""
    out = []
    layer = 0
    while layer < len(STRIDES):
        last = layer
        per_location = 0
        while last < len(STRIDES) and STRIDES[last] == STRIDES[layer]:
            per_location += 2  # aspect ratio 1 + the interpolated scale
            last += 1
        n = math.ceil(INPUT / STRIDES[layer])
        ys, xs = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")
        centres = np.stack([xs, ys], -1).reshape(-1, 1, 2).repeat(per_location, 1).reshape(-1, 2)
        out.append(centres)
        layer = last
    return np.concatenate(out)


@dataclass(frozen=True)
class Detections:
    """Persons found in one image: ``boxes`` (P, 4) x0, y0, x1, y1 (the landmark model's region before padding),
    ``keypoints`` (P, 4, 2) in image pixels, ``scores`` (P,)."""

    boxes: np.ndarray
    keypoints: np.ndarray
    scores: np.ndarray


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    return inter / np.maximum(area(a)[:, None] + area(b)[None, :] - inter, 1e-9)


class PersonDetector:
    """BlazePose person detector.

    Args:
        model_path: ``pose_detection.tflite`` (default: the cached ``blazepose-full`` model files).
        min_score: detections below this score are dropped (MediaPipe: 0.5).
        iou: non-maximum suppression threshold on the raw SSD boxes.
        num_threads: interpreter threads.
    """

    def __init__(self, model_path: str | Path | None = None, min_score: float = 0.5, iou: float = 0.3,
                 num_threads: int = 2) -> None:
        if model_path is None:
            from adafuse.models.store import model_file

            model_path = model_file("blazepose-full", "pose_detection.tflite")
        try:
            from ai_edge_litert.interpreter import Interpreter
        except ImportError as exc:
            raise MissingDependencyError(
                "the person detector needs ai-edge-litert; run: pip install 'adafuse[pretrained]'") from exc
        self.interpreter = Interpreter(model_path=str(model_path), num_threads=num_threads)
        self.interpreter.allocate_tensors()
        self._input = self.interpreter.get_input_details()[0]["index"]
        outs = sorted(self.interpreter.get_output_details(), key=lambda d: -int(d["shape"][-1]))
        if len(outs) != 2 or int(outs[0]["shape"][-1]) != 12:
            raise ShapeError(f"{model_path}: expected outputs (1, 2254, 12) and (1, 2254, 1); is this pose_detection?")
        self._regress, self._score = outs[0]["index"], outs[1]["index"]
        self.anchors = anchors()
        self.min_score, self.iou = min_score, iou

    def detect_image(self, image: np.ndarray) -> Detections:
        """All persons in one (H, W, 3) uint8 RGB image."""
        import cv2

        if image.ndim != 3 or image.shape[-1] != 3:
            raise ShapeError(f"image must have shape (H, W, 3), got {image.shape}")
        H, W = image.shape[:2]
        s = INPUT / max(H, W)
        nw, nh = max(1, round(W * s)), max(1, round(H * s))
        px, py = (INPUT - nw) // 2, (INPUT - nh) // 2
        canvas = np.zeros((INPUT, INPUT, 3), np.float32) - 1.0
        canvas[py : py + nh, px : px + nw] = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA) / 127.5 - 1.0
        self.interpreter.set_tensor(self._input, canvas[None])
        self.interpreter.invoke()
        raw = self.interpreter.get_tensor(self._regress)[0].astype(np.float64)  # (2254, 12)
        logit = self.interpreter.get_tensor(self._score)[0, :, 0].astype(np.float64)
        score = 1 / (1 + np.exp(-np.clip(logit, -100, 100)))
        keep = np.flatnonzero(score >= self.min_score)
        if keep.size == 0:
            return Detections(np.zeros((0, 4)), np.zeros((0, 4, 2)), np.zeros(0))
        a = self.anchors[keep]
        r = raw[keep] / INPUT
        centre = r[:, 0:2] + a
        size = r[:, 2:4]
        kps = r[:, 4:12].reshape(-1, 4, 2) + a[:, None, :]
        to_img = lambda p: (p * INPUT - np.array([px, py])) / s  # noqa: E731  letterbox [0, 1] -> image pixels
        ssd = np.concatenate([to_img(centre - size / 2), to_img(centre + size / 2)], -1)
        kps = to_img(kps)
        order = np.argsort(-score[keep])
        chosen: list[int] = []
        for i in order:  # greedy NMS on the SSD boxes
            if not chosen or (_iou(ssd[i : i + 1], ssd[chosen]) < self.iou).all():
                chosen.append(int(i))
        kps = kps[chosen]
        radius = np.linalg.norm(kps[:, 1] - kps[:, 0], axis=-1)
        boxes = np.concatenate([kps[:, 0] - radius[:, None], kps[:, 0] + radius[:, None]], -1)
        return Detections(boxes, kps, score[keep][chosen])

    def detect(self, images: Tensor | np.ndarray) -> list[Detections]:
        """Persons in each of (V, H, W, 3) uint8 RGB images."""
        arr = images.numpy() if isinstance(images, Tensor) else np.asarray(images)
        if arr.ndim != 4 or arr.shape[-1] != 3:
            raise ShapeError(f"images must have shape (V, H, W, 3), got {arr.shape}")
        return [self.detect_image(im) for im in arr]


def detections_to_candidates(dets: Detections, n_joints: int, root: int, neck: int) -> np.ndarray:
    """(P, J, 3) candidate 'keypoints' for multi-view association: mid-hip as the root, mid-shoulder as the neck,
    confidence = the detection score; the other joints missing."""
    P = dets.scores.shape[0]
    out = np.full((P, n_joints, 3), np.nan)
    out[..., 2] = 0.0
    out[:, root, :2] = dets.keypoints[:, 0]
    out[:, neck, :2] = dets.keypoints[:, 2]
    out[:, root, 2] = dets.scores
    out[:, neck, 2] = dets.scores
    return out
