"""The RTMPose stand-in has the published architecture's size and the RTMPose ONNX signature."""

import pytest
import torch

from adafuse.bench.standins import HRNetStandIn, RTMPoseStandIn, ViTPoseStandIn

torch.set_num_threads(1)
# parameters (millions) of RTMPose-t / s / m / l at 256 x 192, COCO-17 (mmpose's RTMPose model zoo)
PUBLISHED_PARAMS_M = {"t": 3.34, "s": 5.47, "m": 13.59, "l": 27.66}
# ViTPose-S / -B / -L (classic decoder) and HRNet-W32 / -W48 at 256 x 192, COCO-17 (mmpose's model zoo)
VITPOSE_PARAMS_M = {"s": 24.29, "b": 89.99, "l": 308.54}
HRNET_PARAMS_M = {32: 28.54, 48: 63.60}


def _params_m(net):
    return sum(p.numel() for p in net.parameters()) / 1e6


@pytest.mark.parametrize("size", sorted(PUBLISHED_PARAMS_M))
def test_parameter_count_is_the_published_one(size):
    net = RTMPoseStandIn(size, 17, (192, 256))
    n = sum(p.numel() for p in net.parameters()) / 1e6
    assert abs(n - PUBLISHED_PARAMS_M[size]) < 0.006, n


@pytest.mark.parametrize("size", sorted(VITPOSE_PARAMS_M))
def test_vitpose_parameter_count_is_the_published_one(size):
    n = _params_m(ViTPoseStandIn(size, 17, (192, 256)))
    assert abs(n - VITPOSE_PARAMS_M[size]) < 0.006, n


@pytest.mark.parametrize("width", sorted(HRNET_PARAMS_M))
def test_hrnet_parameter_count_is_the_published_one(width):
    n = _params_m(HRNetStandIn(width, 17))
    assert abs(n - HRNET_PARAMS_M[width]) < 0.006, n


def test_heatmap_outputs():
    x = torch.zeros(2, 3, 256, 192)
    assert ViTPoseStandIn("s", 26).eval()(x).shape == (2, 26, 64, 48)
    assert HRNetStandIn(32, 17).eval()(x).shape == (2, 17, 64, 48)


def test_simcc_outputs():
    x, y = RTMPoseStandIn("t", 26, (192, 256)).eval()(torch.zeros(2, 3, 256, 192))
    assert x.shape == (2, 26, 384) and y.shape == (2, 26, 512)


def test_exported_stand_in_runs_as_an_onnx_backbone(tmp_path):
    import onnx  # noqa: F401  (adafuse[onnx] is in the test extra: never skipped)
    import onnxruntime  # noqa: F401
    from adafuse.models.onnx import ONNXBackbone, export_onnx

    path = export_onnx(RTMPoseStandIn("t", 26).eval(), tmp_path / "rtmpose-t_halpe26-256x192.onnx", (192, 256),
                       ["simcc_x", "simcc_y"])
    bb = ONNXBackbone(path)  # its keypoint count is symbolic in the graph: found by a probe run
    assert (bb.kind, bb.num_keypoints, bb.skeleton, bb.input_size) == ("simcc", 26, "HALPE_26", (192, 256))
    out = bb(torch.zeros(1, 2, 100, 80, 3, dtype=torch.uint8), torch.tensor([[[10.0, 10.0, 60.0, 90.0]] * 2]))
    assert out.heatmaps.shape == (1, 2, 26, 64, 48) and torch.isfinite(out.heatmaps).all()
