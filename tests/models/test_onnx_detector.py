"""ONNX person detectors (YOLOX / RTMDet with their NMS, as mmdeploy and rtmlib leave them): a tiny model exported
here with their signature boxes the bright pixels of its letterboxed input, so a painted rectangle must come back
at its image position through the letterbox, the channel order and the label filter."""

import numpy as np
import pytest
import torch

import onnx  # noqa: F401  (adafuse[onnx] is in the test extra: never skipped)
import onnxruntime  # noqa: F401

from adafuse.errors import AdafuseError, ShapeError
from adafuse.models.detector import ONNXPersonDetector, letterbox, load_detector
from adafuse.models.onnx import export_onnx

MARGIN = 10.0  # input pixels


class ColourBoxes(torch.nn.Module):
    """(1, 3, h, w) BGR -> dets (1, 3, 5), labels (1, 3): row 0 the box (+- MARGIN) of the pixels whose green or
    red is above ``level`` (after ``(x - mean) / std`` is undone), label 0 (person), score 0.9; row 1 that box
    moved by 50 px, label 1 (not a person), score 0.95; row 2 zeros (mmdeploy's padding)."""

    def __init__(self, mean=(0.0, 0.0, 0.0), std=(1.0, 1.0, 1.0), level=200.0):
        super().__init__()
        self.mean, self.std, self.level = torch.tensor(mean).view(1, 3, 1, 1), torch.tensor(std).view(1, 3, 1, 1), level

    def forward(self, x):
        px = x * self.std + self.mean
        m = px[:, 1:3].amax(1)[0] > self.level  # BGR: green, red
        h, w = m.shape
        ys = torch.arange(h, dtype=x.dtype)[:, None].expand(h, w)
        xs = torch.arange(w, dtype=x.dtype)[None, :].expand(h, w)
        big = torch.full((), 1e6, dtype=x.dtype)
        box = torch.stack([torch.where(m, xs, big).amin() - MARGIN, torch.where(m, ys, big).amin() - MARGIN,
                           torch.where(m, xs, -big).amax() + MARGIN, torch.where(m, ys, -big).amax() + MARGIN])
        dets = torch.stack([torch.cat([box, torch.full((1,), 0.9)]), torch.cat([box + 50, torch.full((1,), 0.95)]),
                            torch.zeros(5)])[None]
        labels = (torch.arange(3) == 1).long()[None] + 0 * x.sum().long()
        return dets, labels


def _image(H=720, W=1280, rect=(400, 150, 520, 500), colour=(255, 40, 0)):
    img = np.full((H, W, 3), 20, np.uint8)
    x0, y0, x1, y1 = rect
    img[y0:y1 + 1, x0:x1 + 1] = colour  # RGB
    return img


def test_letterbox_scales_into_the_top_left_corner():
    out, r = letterbox(_image(), (640, 640))
    assert r == 0.5 and out.shape == (640, 640, 3)
    assert (out[360:] == 114).all() and out[:360].max() == 255
    out, r = letterbox(np.zeros((100, 50, 3), np.uint8), (64, 64))
    assert r == 0.64 and (out[:, 32:] == 114).all() and (out[:64, :32] == 0).all()


@pytest.mark.parametrize("H,W", [(720, 1280), (1920, 1080), (480, 640)])
def test_box_comes_back_in_image_pixels(tmp_path, H, W):
    rect = (300, 150, 420, 450)
    path = export_onnx(ColourBoxes(), tmp_path / "yolox_tiny.onnx", (640, 640), ["dets", "labels"],
                       dynamic_batch=False)
    det = ONNXPersonDetector(path)
    assert det.input_size == (640, 640)
    d = det.detect_image(_image(H, W, rect))
    r = min(640 / W, 640 / H)
    assert d.boxes.shape == (1, 4) and d.scores.tolist() == [pytest.approx(0.9)]  # label 1 and padding dropped
    want = np.array(rect, float) + np.array([-1, -1, 1, 1]) * MARGIN / r
    assert np.abs(d.boxes[0] - want).max() <= 1.5 / r, (d.boxes[0], want)
    # association points on the box's centre line, hip below shoulder
    hip, shoulder = d.keypoints[0, 0], d.keypoints[0, 2]
    assert hip[0] == pytest.approx((want[0] + want[2]) / 2, abs=2 / r) and hip[1] > shoulder[1]
    assert det.detect(np.stack([_image(H, W, rect)] * 2))[1].boxes.shape == (1, 4)


def test_channel_order_normalisation_and_size_from_the_name(tmp_path):
    # the model sees BGR: a blue rectangle (RGB) is invisible to it, a red one is found
    path = export_onnx(ColourBoxes(), tmp_path / "m.onnx", (640, 640), ["dets", "labels"], dynamic_batch=False)
    blue = _image(colour=(0, 0, 255))
    assert ONNXPersonDetector(path).detect_image(blue).boxes.shape == (0, 4)  # its empty (inverted) box is dropped
    assert ONNXPersonDetector(path).detect_image(_image(colour=(255, 0, 0))).boxes.shape == (1, 4)
    assert ONNXPersonDetector(path, channels="rgb").detect_image(blue).boxes.shape == (1, 4)  # read as "red"
    # RTMDet: mmdet's BGR mean / std by file name; a dynamic input's size from the name
    mean, std = (103.53, 116.28, 123.675), (57.375, 57.12, 58.395)
    rtm = export_onnx(ColourBoxes(mean, std), tmp_path / "rtmdet_nano_320x320.onnx", (320, 320), ["dets", "labels"],
                      dynamic_batch=False, dynamic_size=True)
    det = ONNXPersonDetector(rtm)
    assert det.input_size == (320, 320) and np.allclose(det.mean, mean) and np.allclose(det.std, std)
    rect = (300, 150, 420, 450)
    box = det.detect_image(_image(rect=rect)).boxes[0]
    assert np.abs(box - (np.array(rect) + np.array([-1, -1, 1, 1]) * MARGIN / 0.25)).max() <= 6
    assert load_detector(rtm).input_size == (320, 320)


def test_unusable_detectors_are_one_line_errors(tmp_path):
    class Raw(torch.nn.Module):  # YOLOX without NMS: (1, 8400, 85)
        def forward(self, x):
            return x.mean() + torch.zeros(1, 8400, 85)

    with pytest.raises(ShapeError, match="NMS"):
        ONNXPersonDetector(export_onnx(Raw(), tmp_path / "raw.onnx", (640, 640), ["out"], dynamic_batch=False))
    with pytest.raises(AdafuseError, match="never downloaded"):
        load_detector(tmp_path / "missing.onnx")
    with pytest.raises(AdafuseError, match="channels"):
        ONNXPersonDetector(export_onnx(ColourBoxes(), tmp_path / "m.onnx", (64, 64), ["dets", "labels"],
                                       dynamic_batch=False), channels="xyz")
