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


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) intersection over union of boxes a (N, 4) and b (M, 4), x0, y0, x1, y1."""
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
            if not chosen or (box_iou(ssd[i : i + 1], ssd[chosen]) < self.iou).all():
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


# ---- person detectors exported to ONNX (YOLOX / RTMDet, as rtmlib and mmdeploy leave them) ------------------------

# per file-name family: (mean, std) in the model's channel order (BGR); YOLOX takes raw 0..255 pixels
_ONNX_NORMALISATION = {"yolox": ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
                       "rtmdet": ((103.53, 116.28, 123.675), (57.375, 57.12, 58.395))}


def letterbox(image: np.ndarray, size: tuple[int, int], pad: int = 114) -> tuple[np.ndarray, float]:
    """(H, W, 3) uint8 -> (h, w, 3) uint8 of ``size`` = (w, h): scaled by ``r = min(w / W, h / H)`` (sizes
    ``int(W r)`` x ``int(H r)``, bilinear) into the top-left corner, the rest ``pad``; returns it and ``r``
    (image pixel = input pixel / r), as YOLOX / RTMDet are fed by mmdet and rtmlib."""
    import cv2

    w, h = size
    r = min(w / image.shape[1], h / image.shape[0])
    nw, nh = max(int(image.shape[1] * r), 1), max(int(image.shape[0] * r), 1)
    out = np.full((h, w, 3), pad, np.uint8)
    out[:nh, :nw] = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    return out, r


class ONNXPersonDetector:
    """A YOLOX / RTMDet person detector exported to ONNX with its NMS (mmdeploy's ``end2end.onnx``, rtmlib's
    ``yolox_*`` files): input (1, 3, h, w), outputs ``dets`` (1, N, 5) x0, y0, x1, y1, score in input pixels and
    optionally ``labels`` (1, N) (class 0 = person kept).

    The frame is letterboxed (``letterbox``), put in ``channels`` order (BGR, as mmdet trains them and rtmlib feeds
    OpenCV frames) and normalised by ``mean`` / ``std`` (default by file name: YOLOX raw pixels, RTMDet mmdet's BGR
    ImageNet constants). The input size comes from the graph, else an ``HxW`` in the file name, else 640 x 640. A
    box carries rough association points (``Detections.keypoints``: 0 = mid-hip at 55 % of the box height, 2 =
    mid-shoulder at 20 %, on the vertical centre line; 1 and 3 repeat them) for ``adafuse.infer.persons``.

    Args:
        model: an ``.onnx`` file, an mmdeploy folder / ``.zip``, or a file name in rtmlib's cache
            (``adafuse.models.onnx.resolve_model``).
        min_score: boxes below it are dropped (rtmlib: 0.3), as are empty ones.
        channels: ``"bgr"`` (default) or ``"rgb"``.
        mean, std: normalisation in ``channels`` order (default: by file name, see above).
        num_threads: onnxruntime threads.
    """

    def __init__(self, model: str | Path, min_score: float = 0.3, channels: str = "bgr",
                 mean: tuple[float, ...] | None = None, std: tuple[float, ...] | None = None,
                 num_threads: int = 1) -> None:
        import re

        from adafuse.errors import AdafuseError
        from adafuse.models.onnx import open_session, resolve_model

        src, name = resolve_model(model)
        self.name = name
        self.session = open_session(src, num_threads)
        if channels not in ("bgr", "rgb"):
            raise AdafuseError(f"channels must be 'bgr' or 'rgb', got {channels!r}")
        inp = self.session.get_inputs()[0]
        shape = list(inp.shape)
        if len(shape) != 4:
            raise ShapeError(f"{name}: a person detector takes (1, 3, h, w) images, its input is {shape}")
        if isinstance(shape[2], int) and isinstance(shape[3], int):
            self.input_size = (shape[3], shape[2])
        else:
            m = re.search(r"(\d{2,4})x(\d{2,4})", name)
            self.input_size = (int(m.group(2)), int(m.group(1))) if m else (640, 640)
        outs = self.session.get_outputs()
        dets = [o for o in outs if len(o.shape) == 3 and o.shape[-1] == 5]
        if not dets:
            raise ShapeError(f"{name}: outputs {[list(o.shape) for o in outs]}; a person detector must give dets "
                             "(1, N, 5) with its NMS inside (mmdeploy end2end, rtmlib); raw YOLOX heads are not read")
        self._input, self._dets = inp.name, dets[0].name
        labels = [o for o in outs if o.name != dets[0].name and len(o.shape) == 2]
        self._labels = labels[0].name if labels else None
        family = next((k for k in _ONNX_NORMALISATION if k in name.lower()), "yolox")
        dm, ds = _ONNX_NORMALISATION[family]
        self.mean = np.asarray(mean if mean is not None else dm, np.float32)
        self.std = np.asarray(std if std is not None else ds, np.float32)
        self.channels, self.min_score = channels, min_score

    def detect_image(self, image: np.ndarray) -> Detections:
        """All persons in one (H, W, 3) uint8 RGB image."""
        if image.ndim != 3 or image.shape[-1] != 3:
            raise ShapeError(f"image must have shape (H, W, 3), got {image.shape}")
        boxed, r = letterbox(image, self.input_size)
        x = boxed[..., ::-1] if self.channels == "bgr" else boxed
        x = ((x.astype(np.float32) - self.mean) / self.std).transpose(2, 0, 1)[None]
        names = [self._dets] + ([self._labels] if self._labels else [])
        res = self.session.run(names, {self._input: np.ascontiguousarray(x)})
        dets = np.asarray(res[0], np.float64).reshape(-1, 5)
        keep = (dets[:, 4] > self.min_score) & (dets[:, 2] > dets[:, 0]) & (dets[:, 3] > dets[:, 1])
        if self._labels is not None:
            keep &= np.asarray(res[1]).reshape(-1) == 0
        boxes, scores = dets[keep, :4] / r, dets[keep, 4]
        cx = (boxes[:, 0] + boxes[:, 2]) / 2
        h = boxes[:, 3] - boxes[:, 1]
        hip = np.stack([cx, boxes[:, 1] + 0.55 * h], -1)
        shoulder = np.stack([cx, boxes[:, 1] + 0.20 * h], -1)
        order = np.argsort(-scores)
        kps = np.stack([hip, hip, shoulder, shoulder], 1)
        return Detections(boxes[order], kps[order], scores[order])

    def detect(self, images: Tensor | np.ndarray) -> list[Detections]:
        """Persons in each of (V, H, W, 3) uint8 RGB images."""
        arr = images.numpy() if isinstance(images, Tensor) else np.asarray(images)
        if arr.ndim != 4 or arr.shape[-1] != 3:
            raise ShapeError(f"images must have shape (V, H, W, 3), got {arr.shape}")
        return [self.detect_image(im) for im in arr]


def load_detector(name_or_file: str | Path = "blazepose", num_threads: int = 1):
    """``blazepose`` (the default: ``PersonDetector`` on the cached ``blazepose-full`` files) or an ONNX person
    detector (``ONNXPersonDetector``: a file, folder, zip or a name in rtmlib's cache)."""
    if str(name_or_file) == "blazepose":
        return PersonDetector(num_threads=max(num_threads, 1))
    return ONNXPersonDetector(name_or_file, num_threads=num_threads)
