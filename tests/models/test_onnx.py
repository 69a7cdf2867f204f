"""ONNX backbones: tiny ONNX models exported here from torch modules with the signatures of the real ones (heatmap
(N, K, h, w) of SimpleBaseline / HRNet / ViTPose exports; SimCC x / y of RTMPose), each of which draws the red
channel of its crop as its heatmaps, so that a red blob painted at a known image pixel must come back at that
pixel through the crop, the model's cell convention and our affine.

The conversions without a model (SimCC -> heatmap, affines, skeletons, file resolution, the missing-dependency
error) run without onnxruntime; the rest needs ``adafuse[onnx]`` (in the test extra) and fails without it, never
skipped."""

import sys
import zipfile

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.errors import AdafuseError, MissingDependencyError, ShapeError
from adafuse.models.codec import decode
from adafuse.models.crops import input_to_heatmap
from adafuse.models.onnx import (
    IMAGENET_MEAN_255, IMAGENET_STD_255, INSTALL_HINT, SKELETONS, heatmap_affine, resolve_model, rtmlib_cache,
    simcc_to_heatmaps, skeleton_for,
)

torch.set_num_threads(1)
RTMLIB_HALPE = "rtmpose-m_simcc-body7_pt-body7-halpe26_700e-256x192-4d3e73dd_20230605"


def _gauss(n, mu, sigma):
    return torch.exp(-0.5 * ((torch.arange(n, dtype=torch.float64) - mu) / sigma) ** 2)


# ---- SimCC -> heatmaps, affines, skeletons (no onnxruntime needed) ----------------------------------------------


@settings(max_examples=40, deadline=None)
@given(x=st.floats(20, 170), y=st.floats(20, 230), stride=st.sampled_from([1.0, 2.0, 4.0]),
       split=st.sampled_from([2.0, 1.0]))
def test_simcc_heatmap_peak_maps_back_to_the_input_pixel(x, y, stride, split):
    # a SimCC distribution peaks at bin split * x_in (mmpose's SimCCLabel); after pooling, the heatmap's decoded
    # peak mapped through the inverse affine must be x_in again
    W, H = 192, 256
    sx = _gauss(int(W * split), split * x, 5.0 * split).view(1, 1, -1)
    sy = _gauss(int(H * split), split * y, 5.0 * split).view(1, 1, -1)
    hm, A = simcc_to_heatmaps(sx, sy, split, stride)
    f = int(stride * split)
    assert hm.shape == (1, 1, -(-int(H * split) // f), -(-int(W * split) // f))
    cells, peak = decode(hm, "taylor")
    back = torch.linalg.solve(A.double(), torch.tensor([*cells[0, 0].double(), 1.0]))
    assert abs(back[0] - x) < 0.05 and abs(back[1] - y) < 0.05
    assert 0.75 < float(peak) <= 1.0  # the sampled maximum of a peak between cells


def test_simcc_heatmap_is_the_outer_product():
    g = torch.Generator().manual_seed(0)
    sx, sy = torch.randn(2, 3, 20, generator=g), torch.randn(2, 3, 14, generator=g)
    hm, A = simcc_to_heatmaps(sx, sy, split=2.0, stride=0.5)  # one bin per cell
    expected = sy.clamp_min(0)[..., :, None] * sx.clamp_min(0)[..., None, :]
    torch.testing.assert_close(hm, expected)
    torch.testing.assert_close(A, torch.diag(torch.tensor([2.0, 2.0, 1.0])))  # cell = bin = 2 x_in


def test_simcc_rejects_bad_shapes_and_fractional_pooling():
    with pytest.raises(ShapeError):
        simcc_to_heatmaps(torch.zeros(1, 3, 10), torch.zeros(1, 4, 10))
    with pytest.raises(ShapeError, match="whole number"):
        simcc_to_heatmaps(torch.zeros(1, 3, 10), torch.zeros(1, 3, 10), split=2.0, stride=0.75)


@pytest.mark.parametrize("convention", ["msra", "udp", "adafuse"])
def test_heatmap_affines(convention):
    A = heatmap_affine(convention, (192, 256), (48, 64))
    pts = torch.tensor([[0.0, 0.0, 1.0], [191.0, 255.0, 1.0], [1.5, 1.5, 1.0]]).T
    got = (A @ pts).T[:, :2]
    if convention == "msra":  # cell i at input pixel 4 i
        torch.testing.assert_close(got[2], torch.tensor([1.5 / 4, 1.5 / 4]))
        torch.testing.assert_close(got[0], torch.zeros(2))
    elif convention == "udp":  # corners to corners
        torch.testing.assert_close(got[:2], torch.tensor([[0.0, 0.0], [47.0, 63.0]]))
    else:
        torch.testing.assert_close(A, input_to_heatmap((192, 256), (48, 64)))
        torch.testing.assert_close(got[2], torch.zeros(2))  # cell 0 = centre of pixels 0..3
    with pytest.raises(AdafuseError):
        heatmap_affine("dark", (192, 256), (48, 64))


def test_skeleton_from_the_keypoint_count_and_name():
    assert skeleton_for(17) == "COCO_17"
    assert skeleton_for(17, name="simplebaseline_h36m_res50.onnx") == "H36M_17"
    assert skeleton_for(26) == "HALPE_26"
    assert skeleton_for(133) == "WHOLEBODY_133"
    assert skeleton_for(17, "h36m") == "H36M_17"
    assert skeleton_for(26, "halpe-26") == "HALPE_26"
    with pytest.raises(AdafuseError, match="has 17 keypoints"):
        skeleton_for(26, "COCO_17")
    with pytest.raises(AdafuseError, match="21 keypoints"):
        skeleton_for(21)
    with pytest.raises(AdafuseError, match="not known"):
        skeleton_for(17, "mpii")
    assert all(len(set(v)) == len(v) for v in SKELETONS.values())
    assert len(SKELETONS["HALPE_26"]) == 26 and len(SKELETONS["WHOLEBODY_133"]) == 23  # body + feet kept


def test_resolve_model_files_folders_zips_and_rtmlib_cache(tmp_path, monkeypatch):
    model = tmp_path / "m.onnx"
    model.write_bytes(b"not parsed here")
    assert resolve_model(model) == (str(model), "m.onnx")
    sdk = tmp_path / "sdk"  # mmdeploy's SDK folder
    (sdk / "x").mkdir(parents=True)
    (sdk / "x" / "end2end.onnx").write_bytes(b"a")
    (sdk / "other.onnx").write_bytes(b"b")
    assert resolve_model(sdk)[0] == str(sdk / "x" / "end2end.onnx")
    zp = tmp_path / f"{RTMLIB_HALPE}.zip"  # rtmlib's downloads, before it unpacks them
    with zipfile.ZipFile(zp, "w") as zf:
        zf.writestr("20230605/end2end.onnx", b"zipped model")
        zf.writestr("20230605/pipeline.json", b"{}")
    assert resolve_model(zp) == (b"zipped model", RTMLIB_HALPE)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    assert rtmlib_cache() == tmp_path / "torch" / "hub" / "checkpoints"
    rtmlib_cache().mkdir(parents=True)
    (rtmlib_cache() / f"{RTMLIB_HALPE}.onnx").write_bytes(b"c")
    for name in (RTMLIB_HALPE, f"{RTMLIB_HALPE}.onnx"):
        assert resolve_model(name) == (str(rtmlib_cache() / f"{RTMLIB_HALPE}.onnx"), f"{RTMLIB_HALPE}.onnx")
    with pytest.raises(AdafuseError, match="never downloaded") as err:
        resolve_model("rtmpose-x_missing")
    assert str(rtmlib_cache()) in str(err.value) and "\n" not in str(err.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(AdafuseError, match="no .onnx"):
        resolve_model(empty)


def test_missing_onnxruntime_is_one_line_naming_the_install(tmp_path, monkeypatch):
    from adafuse.models.onnx import ONNXBackbone

    model = tmp_path / "m.onnx"
    model.write_bytes(b"x")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import fails as if not installed
    with pytest.raises(MissingDependencyError) as err:
        ONNXBackbone(model)
    assert INSTALL_HINT in str(err.value) and "\n" not in str(err.value)


# ---- real ONNX models exported from torch -----------------------------------------------------------------------


class RedHeatmaps(torch.nn.Module):
    """(N, 3, H, W) normalised crops -> (N, K, H / 4, W / 4): the red channel (0..1), sampled by ``convention``."""

    def __init__(self, K, convention, channel=0, mean=IMAGENET_MEAN_255, std=IMAGENET_STD_255):
        super().__init__()
        self.K, self.convention, self.channel = K, convention, channel
        self.mean, self.std = float(mean[channel]), float(std[channel])

    def forward(self, x):
        red = (x[:, self.channel: self.channel + 1] * self.std + self.mean) / 255.0
        h, w = x.shape[-2] // 4, x.shape[-1] // 4
        if self.convention == "msra":  # cell i = input pixel 4 i
            hm = red[:, :, ::4, ::4]
        elif self.convention == "udp":  # cell i = input pixel i (W - 1) / (w - 1)
            hm = F.interpolate(red, size=(h, w), mode="bilinear", align_corners=True)
        else:  # ours: cell i = centre of pixels 4 i .. 4 i + 3
            hm = F.avg_pool2d(red, 4)
        return hm.expand(-1, self.K, -1, -1)


class RedSimCC(torch.nn.Module):
    """(N, 3, H, W) -> SimCC x (N, K, 2 W), y (N, K, 2 H): the red channel's row / column maxima, bin b at pixel b / 2."""

    def __init__(self, K):
        super().__init__()
        self.K = K

    @staticmethod
    def _split2(p):  # (N, L) -> (N, 2 L): bin 2 i = pixel i, bin 2 i + 1 = half-way to pixel i + 1
        nxt = torch.cat([p[:, 1:], p[:, -1:]], 1)
        return torch.stack([p, (p + nxt) / 2], -1).flatten(1)

    def forward(self, x):
        red = (x[:, 0] * IMAGENET_STD_255[0] + IMAGENET_MEAN_255[0]) / 255.0
        sx = self._split2(red.amax(1)).unsqueeze(1).expand(-1, self.K, -1)
        sy = self._split2(red.amax(2)).unsqueeze(1).expand(-1, self.K, -1)
        return sx, sy


def _blob_views(points, size=(640, 480), sigma=5.0, channel=0):
    """(1, V, H, W, 3) uint8 images with one blob per view at ``points`` (V, 2) in ``channel``, and (1, V, 4) boxes
    around them (off-centre, 1:1 crops at 192 x 256 after the 1.25 padding)."""
    W, H = size
    xs, ys = torch.arange(W, dtype=torch.float64), torch.arange(H, dtype=torch.float64)
    imgs = torch.zeros(1, len(points), H, W, 3, dtype=torch.uint8)
    boxes = []
    for v, (px, py) in enumerate(points):
        g = torch.exp(-0.5 * (((xs[None] - px) / sigma) ** 2 + ((ys[:, None] - py) / sigma) ** 2))
        imgs[0, v, :, :, channel] = (255 * g).round().to(torch.uint8)
        cx, cy = px + 31.3, py - 27.9
        boxes.append([cx - 76.8, cy - 102.4, cx + 76.8, cy + 102.4])
    return imgs, torch.tensor([boxes], dtype=torch.float32)


def _image_positions(out):
    cells, peaks = decode(out.heatmaps.double(), "taylor")  # (B, V, K, 2)
    ones = torch.ones(*cells.shape[:-1], 1, dtype=torch.float64)
    img = torch.linalg.solve(out.affine.double()[:, :, None], torch.cat([cells, ones], -1)[..., None])[..., 0]
    return img[..., :2], peaks


POINTS = [(300.4, 211.7), (402.9, 260.2), (251.2, 188.6)]


@pytest.fixture(scope="module")
def ort():
    import onnx  # noqa: F401  (the test extra installs adafuse[onnx]: these tests run, never skipped)
    import onnxruntime

    return onnxruntime


@pytest.mark.parametrize("convention", ["msra", "udp", "adafuse"])
def test_heatmap_model_gives_the_blob_back(ort, tmp_path, convention):
    from adafuse.models.onnx import ONNXBackbone, export_onnx

    path = export_onnx(RedHeatmaps(17, convention), tmp_path / f"hm_{convention}.onnx", (192, 256), ["heatmaps"],
                       {"heatmap": convention})
    bb = ONNXBackbone(path)
    assert (bb.kind, bb.skeleton, bb.input_size, bb.heatmap) == ("heatmap", "COCO_17", (192, 256), convention)
    imgs, boxes = _blob_views(POINTS)
    out = bb(imgs, boxes)
    assert out.heatmaps.shape == (1, 3, 17, 64, 48)
    pos, peaks = _image_positions(out)
    err = (pos - torch.tensor(POINTS, dtype=torch.float64)[None, :, None]).norm(dim=-1)
    assert float(err.max()) < 0.3, err.max()
    assert float(peaks.min()) > 0.8
    # another convention's affine puts the joint elsewhere: the convention matters and is read from the file
    wrong = ONNXBackbone(path, heatmap={"msra": "adafuse", "udp": "msra", "adafuse": "msra"}[convention])
    werr = (_image_positions(wrong(imgs, boxes))[0] - torch.tensor(POINTS, dtype=torch.float64)[None, :, None])
    assert float(werr.norm(dim=-1).min()) > 0.8


def test_rtmlib_simcc_model_by_name_with_symbolic_size(ort, tmp_path, monkeypatch):
    # as rtmlib leaves it: <name>.onnx in its cache, no adafuse metadata, dynamic H x W, outputs simcc_x / simcc_y
    from adafuse.models.onnx import ONNXBackbone, export_onnx

    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    export_onnx(RedSimCC(26), rtmlib_cache() / f"{RTMLIB_HALPE}.onnx", (192, 256), ["simcc_x", "simcc_y"],
                dynamic_size=True)
    bb = ONNXBackbone(RTMLIB_HALPE)
    assert (bb.kind, bb.skeleton, bb.input_size) == ("simcc", "HALPE_26", (192, 256))
    assert bb.joint_names == SKELETONS["HALPE_26"]
    imgs, boxes = _blob_views(POINTS)
    out = bb(imgs, boxes)
    assert out.heatmaps.shape == (1, 3, 26, 64, 48)  # 4 px cells
    pos, peaks = _image_positions(out)
    err = (pos - torch.tensor(POINTS, dtype=torch.float64)[None, :, None]).norm(dim=-1)
    assert float(err.max()) < 0.3, err.max()
    assert float(peaks.min()) > 0.8
    fine = ONNXBackbone(RTMLIB_HALPE, simcc_stride=1.0)  # 1 px cells: same positions
    assert fine(imgs, boxes).heatmaps.shape[-2:] == (256, 192)
    pos1, _ = _image_positions(fine(imgs, boxes))
    assert float((pos1 - pos).norm(dim=-1).max()) < 0.3


def test_channel_order_fixed_batch_and_wholebody(ort, tmp_path):
    from adafuse.models.onnx import ONNXBackbone, export_onnx

    # a BGR-trained model reads the red blob from its third channel; a fixed batch of 1 runs one crop at a time
    mean, std = (10.0, 20.0, 30.0), (2.0, 3.0, 4.0)
    path = export_onnx(RedHeatmaps(133, "msra", channel=2, mean=mean[::-1], std=std[::-1]), tmp_path / "wb.onnx",
                       (192, 256), ["heatmaps"], {"channels": "bgr", "mean": mean[::-1], "std": std[::-1]},
                       dynamic_batch=False)
    bb = ONNXBackbone(path)
    assert (bb.channels, bb.fixed_batch, bb.skeleton, len(bb.joint_names)) == ("bgr", 1, "WHOLEBODY_133", 23)
    imgs, boxes = _blob_views(POINTS)
    out = bb(imgs, boxes)
    assert out.heatmaps.shape == (1, 3, 23, 64, 48)
    pos, peaks = _image_positions(out)
    assert float((pos - torch.tensor(POINTS, dtype=torch.float64)[None, :, None]).norm(dim=-1).max()) < 0.3
    as_rgb = ONNXBackbone(path, channels="rgb")  # the blue channel: no blob
    assert float(as_rgb(imgs, boxes).heatmaps.max()) < 0.05


def test_unusable_models_are_one_line_errors(ort, tmp_path):
    from adafuse.models.onnx import ONNXBackbone, export_onnx

    class Flat(torch.nn.Module):
        def forward(self, x):
            return x.mean((2, 3))

    with pytest.raises(ShapeError, match="neither"):
        ONNXBackbone(export_onnx(Flat(), tmp_path / "flat.onnx", (64, 64), ["out"]))
    with pytest.raises(ShapeError, match="no HxW"):
        ONNXBackbone(export_onnx(RedSimCC(17), tmp_path / "rtm.onnx", (64, 64), ["simcc_x", "simcc_y"],
                                 dynamic_size=True))
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x00not a model")
    with pytest.raises(AdafuseError, match="cannot load") as err:
        ONNXBackbone(bad)
    assert "\n" not in str(err.value)
    with pytest.raises(AdafuseError, match="21 keypoints"):
        ONNXBackbone(export_onnx(RedHeatmaps(21, "msra"), tmp_path / "k21.onnx", (64, 64), ["heatmaps"]))
    assert ONNXBackbone(export_onnx(RedHeatmaps(17, "msra"), tmp_path / "k17h36m.onnx", (64, 64), ["heatmaps"],
                                    {"skeleton": "H36M_17"})).skeleton == "H36M_17"


def test_exported_simplebaseline_matches_torch(ort, tmp_path):
    # our own and an imported (released heatmap convention, COCO names) SimpleBaseline: the ONNX backbone gives the
    # torch backbone's heatmaps, affines and joint names
    from adafuse.data.joints import OCCLUSION_PERSON
    from adafuse.models.convert import import_checkpoint
    from adafuse.models.onnx import ONNXBackbone, export_backbone
    from adafuse.models.registry import load_backbone
    from adafuse.models.simplebaseline import PoseResNet, SimpleBaseline

    from .test_convert import official_state

    torch.manual_seed(0)
    ours = SimpleBaseline(PoseResNet(18, len(OCCLUSION_PERSON), 8, 16), (64, 96), padding=1.3)
    src = tmp_path / "pose_resnet_18_96x64.pth.tar"
    torch.save({"state_dict": official_state(joints=17)}, src)
    import_checkpoint(src, tmp_path / "coco.pt", "simplebaseline")
    imported = load_backbone(tmp_path / "coco.pt", joint_names=None)
    imgs = torch.randint(0, 256, (2, 2, 120, 160, 3), dtype=torch.uint8)
    boxes = torch.tensor([[40.0, 10.0, 100.0, 110.0], [50.0, 20.0, 110.0, 115.0]]).expand(2, 2, 4)
    for bb, convention in ((ours, "adafuse"), (imported, "msra")):
        onnx_bb = ONNXBackbone(export_backbone(bb, tmp_path / f"{convention}.onnx"))
        assert (onnx_bb.joint_names, onnx_bb.heatmap, onnx_bb.padding) == (bb.joint_names, convention, bb.padding)
        a, b = bb(imgs, boxes), onnx_bb(imgs, boxes)
        torch.testing.assert_close(b.heatmaps, a.heatmaps, atol=1e-4, rtol=1e-3)
        torch.testing.assert_close(b.affine, a.affine)
    with pytest.raises(AdafuseError, match="only SimpleBaseline"):
        export_backbone(onnx_bb, tmp_path / "x.onnx")


def test_models_import_onnx_tags_a_copy_and_models_export(ort, tmp_path, capsys):
    import json

    from adafuse.cli import main as cli_main
    from adafuse.models.onnx import ONNXBackbone, export_onnx

    vit = export_onnx(RedHeatmaps(17, "udp"), tmp_path / "td-hm_ViTPose-base_coco-256x192.onnx", (192, 256),
                      ["heatmaps"])
    assert ONNXBackbone(vit).heatmap == "udp"  # ViTPose decodes as UDP (rtmlib does so too)
    plain = export_onnx(RedHeatmaps(17, "udp"), tmp_path / "model.onnx", (192, 256), ["heatmaps"])
    assert (ONNXBackbone(plain).heatmap, ONNXBackbone(plain).skeleton) == ("msra", "COCO_17")
    out = tmp_path / "tagged" / "model-h36m-udp.onnx"
    assert cli_main(["models", "import", str(plain), "--kind", "onnx", "--out", str(out), "--skeleton", "H36M_17",
                     "--heatmap", "udp", "--channels", "bgr", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["skeleton"], info["heatmap"], info["channels"], info["input_size"]) == ("H36M_17", "udp", "bgr",
                                                                                     [192, 256])
    bb = ONNXBackbone(out)
    assert (bb.skeleton, bb.heatmap, bb.channels) == ("H36M_17", "udp", "bgr")
    # a setting that does not fit the model is refused and nothing is written
    bad = tmp_path / "bad.onnx"
    assert cli_main(["models", "import", str(plain), "--kind", "onnx", "--out", str(bad), "--skeleton",
                     "HALPE_26"]) != 0
    assert not bad.exists() and not list(tmp_path.glob(".bad*"))
    assert "26 keypoints" in capsys.readouterr().err
    # models export: the shipped SimpleBaseline as ONNX, same joints
    sb = tmp_path / "sb.onnx"
    assert cli_main(["models", "export", "simplebaseline", "--out", str(sb)]) == 0
    from adafuse.data.joints import OCCLUSION_PERSON

    assert ONNXBackbone(sb).joint_names == OCCLUSION_PERSON
