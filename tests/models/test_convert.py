"""The converter of released PoseResNet checkpoints: state dicts built here with the official names and shapes
(random values), loaded into our network, every tensor found where it belongs, and the official forward pass
recomputed layer by layer from the official tensors with torch.nn.functional."""

import pytest
import torch
import torch.nn.functional as F

from adafuse.cli import main as cli_main
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError
from adafuse.models.convert import (
    CHECKPOINT_KIND, OFFICIAL_DATASETS, UNION_JOINTS, WEIGHT_NET_NOT_CONVERTIBLE, ImportedSimpleBaseline,
    convert_state, import_checkpoint, input_size_from_name, load_network, read_state_dict,
)
from adafuse.models.crops import crop_boxes
from adafuse.io.checkpoint import load

BLOCKS = {18: ("basic", (2, 2, 2, 2)), 50: ("bottleneck", (3, 4, 6, 3))}
IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


def _bn(sd, name, c, g):
    sd[f"{name}.weight"] = torch.rand(c, generator=g) + 0.5
    sd[f"{name}.bias"] = torch.randn(c, generator=g) * 0.1
    sd[f"{name}.running_mean"] = torch.randn(c, generator=g) * 0.1
    sd[f"{name}.running_var"] = torch.rand(c, generator=g) + 0.5
    sd[f"{name}.num_batches_tracked"] = torch.tensor(7)


def _conv(c_out, c_in, k, g):
    return torch.randn(c_out, c_in, k, k, generator=g) * (2.0 / (c_in * k * k)) ** 0.5


def official_state(depth=18, width=8, deconv=16, num_deconv=3, joints=20, seed=0):
    """A PoseResNet state dict in the official layout (pose_resnet.py: conv1/bn1/layerN/deconv_layers/final_layer)."""
    g = torch.Generator().manual_seed(seed)
    kind, layers = BLOCKS[depth]
    exp = 4 if kind == "bottleneck" else 1
    sd = {"conv1.weight": _conv(width, 3, 7, g)}
    _bn(sd, "bn1", width, g)
    cin = width
    for s, n in enumerate(layers, start=1):
        planes = width * 2 ** (s - 1)
        for b in range(n):
            p = f"layer{s}.{b}"
            if kind == "basic":
                sd[f"{p}.conv1.weight"] = _conv(planes, cin, 3, g)
                _bn(sd, f"{p}.bn1", planes, g)
                sd[f"{p}.conv2.weight"] = _conv(planes, planes, 3, g)
                _bn(sd, f"{p}.bn2", planes, g)
            else:
                sd[f"{p}.conv1.weight"] = _conv(planes, cin, 1, g)
                _bn(sd, f"{p}.bn1", planes, g)
                sd[f"{p}.conv2.weight"] = _conv(planes, planes, 3, g)
                _bn(sd, f"{p}.bn2", planes, g)
                sd[f"{p}.conv3.weight"] = _conv(planes * 4, planes, 1, g)
                _bn(sd, f"{p}.bn3", planes * 4, g)
            if b == 0 and (s > 1 or cin != planes * exp):
                sd[f"{p}.downsample.0.weight"] = _conv(planes * exp, cin, 1, g)
                _bn(sd, f"{p}.downsample.1", planes * exp, g)
            cin = planes * exp
    for i in range(num_deconv):
        sd[f"deconv_layers.{3 * i}.weight"] = torch.randn(cin, deconv, 4, 4, generator=g) * (1.0 / (cin * 4)) ** 0.5
        _bn(sd, f"deconv_layers.{3 * i + 1}", deconv, g)
        cin = deconv
    sd["final_layer.weight"] = _conv(joints, deconv, 1, g)
    sd["final_layer.bias"] = torch.randn(joints, generator=g)
    return sd


def official_forward(sd, x, depth, num_deconv=3):
    """The official PoseResNet forward, from its tensors alone: returns the output of the stem, each stage, the
    deconvolutions and the head."""
    def bn(t, p):
        return F.batch_norm(t, sd[f"{p}.running_mean"], sd[f"{p}.running_var"], sd[f"{p}.weight"], sd[f"{p}.bias"],
                            False, 0.0, 1e-5)

    kind, layers = BLOCKS[depth]
    x = F.max_pool2d(F.relu(bn(F.conv2d(x, sd["conv1.weight"], stride=2, padding=3), "bn1")), 3, 2, 1)
    outs = [x]
    for s, n in enumerate(layers, start=1):
        for b in range(n):
            p, stride = f"layer{s}.{b}", 2 if (b == 0 and s > 1) else 1
            if kind == "basic":
                y = F.relu(bn(F.conv2d(x, sd[f"{p}.conv1.weight"], stride=stride, padding=1), f"{p}.bn1"))
                y = bn(F.conv2d(y, sd[f"{p}.conv2.weight"], padding=1), f"{p}.bn2")
            else:
                y = F.relu(bn(F.conv2d(x, sd[f"{p}.conv1.weight"]), f"{p}.bn1"))
                y = F.relu(bn(F.conv2d(y, sd[f"{p}.conv2.weight"], stride=stride, padding=1), f"{p}.bn2"))
                y = bn(F.conv2d(y, sd[f"{p}.conv3.weight"]), f"{p}.bn3")
            res = bn(F.conv2d(x, sd[f"{p}.downsample.0.weight"], stride=stride), f"{p}.downsample.1") \
                if f"{p}.downsample.0.weight" in sd else x
            x = F.relu(y + res)
        outs.append(x)
    for i in range(num_deconv):
        x = F.conv_transpose2d(x, sd[f"deconv_layers.{3 * i}.weight"], stride=2, padding=1)
        x = F.relu(bn(x, f"deconv_layers.{3 * i + 1}"))
    outs.append(x)
    outs.append(F.conv2d(x, sd["final_layer.weight"], sd["final_layer.bias"]))
    return outs


def our_layers(net, x):
    """Our network's stem, stage, deconvolution and head outputs for RGB [0, 1] crops x (via forward hooks)."""
    got = []
    mods = [net.backbone.stem, *net.backbone.stages, net.deconv, net.head]
    hooks = [m.register_forward_hook(lambda _m, _i, o: got.append(o)) for m in mods]
    try:
        with torch.no_grad():
            net(x)
    finally:
        for h in hooks:
            h.remove()
    return got


def _tensors(sd):
    return [v for k, v in sd.items() if not k.endswith("num_batches_tracked")]


@pytest.mark.parametrize("depth", [18, 50])
def test_official_checkpoint_loads_every_tensor_and_recomputes_layer_by_layer(depth):
    sd = official_state(depth)
    wrapped = {f"module.resnet.{k}": v for k, v in sd.items()}
    ckpt = convert_state(wrapped, "adafuse-official", "occlusion-person", bgr=True, input_size=(64, 64))
    net, cfg = load_network(ckpt)
    assert cfg.model.depth == depth and cfg.model.width == 8 and cfg.model.num_joints == 15
    assert ckpt["joint_names"] == list(OCCLUSION_PERSON)
    # every official tensor lands in exactly one of ours with its values (conv1 reordered RGB<-BGR, head rows kept)
    ours = {k: v for k, v in net.state_dict().items() if not k.endswith("num_batches_tracked")}
    assert len(ours) == len(_tensors(sd))
    rows = list(OFFICIAL_DATASETS["occlusion-person"][0])
    expected = {k: v for k, v in sd.items() if not k.endswith("num_batches_tracked")}
    expected["conv1.weight"] = sd["conv1.weight"][:, [2, 1, 0]]
    expected["final_layer.weight"] = sd["final_layer.weight"][rows]
    expected["final_layer.bias"] = sd["final_layer.bias"][rows]
    for k, v in expected.items():
        hits = [name for name, w in ours.items() if w.shape == v.shape and torch.equal(w, v)]
        assert len(hits) == 1, (k, hits)
    # layer by layer, in float64: official forward on a BGR crop normalised with RGB-ordered ImageNet statistics
    rgb = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    bgr = rgb.flip(1)
    sd64 = {k: v.double() if v.is_floating_point() else v for k, v in sd.items()}
    want = official_forward(sd64, (bgr - IMAGENET_MEAN.double()) / IMAGENET_STD.double(), depth)
    got = our_layers(net.double(), rgb)
    assert len(got) == len(want) == 7
    for i, (a, b) in enumerate(zip(got[:-1], want[:-1])):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-9, msg=f"layer {i}")
    torch.testing.assert_close(got[-1], want[-1][:, rows], rtol=1e-9, atol=1e-9)


def test_union_rows_follow_the_official_joint_mapping():
    sd = official_state()
    ckpt = convert_state(sd, "adafuse-official", "h36m", input_size=(64, 64))
    net, _ = load_network(ckpt)
    names = ckpt["joint_names"]
    assert len(names) == 17 and names[9] == "nose" and names[10] == "head"
    for j, name in enumerate(names):  # H36M's names are union names: the row is the union row of that name
        torch.testing.assert_close(net.head.bias[j], sd["final_layer.bias"][UNION_JOINTS.index(name)])
    pan = convert_state(sd, "adafuse-official", "panoptic", input_size=(64, 64))
    assert pan["joint_names"][:3] == ["neck", "nose", "root"]
    torch.testing.assert_close(pan["model"]["head.bias"][15], sd["final_layer.bias"][7])  # lEye in union slot 7
    custom = convert_state(sd, "adafuse-official", "lwrist,rwrist", input_size=(64, 64))
    torch.testing.assert_close(custom["model"]["head.bias"], sd["final_layer.bias"][[16, 19]])


def test_official_weight_net_keys_are_reported_not_converted():
    sd = {f"resnet.{k}": v for k, v in official_state().items()}
    sd["view_weight_net.heatmap_feature_net.0.weight"] = torch.zeros(256, 1, 3, 3)
    sd["view_weight_net.conf_out.0.weight"] = torch.zeros(512, 384)
    ckpt = convert_state(sd, "adafuse-official", input_size=(64, 64))
    assert sorted(ckpt["source"]["skipped_keys"]) == ["view_weight_net.conf_out.0.weight",
                                                      "view_weight_net.heatmap_feature_net.0.weight"]
    assert "heatmap_feature_net.0/1/4/5" in WEIGHT_NET_NOT_CONVERTIBLE


def test_rgb_model_keeps_conv1_and_statistics():
    sd = official_state()
    ckpt = convert_state({f"backbone.{k}" if not k.startswith(("deconv", "final")) else f"keypoint_head.{k}": v
                          for k, v in sd.items()}, "adafuse-official", bgr=False, input_size=(64, 64))
    net, _ = load_network(ckpt)
    torch.testing.assert_close(net.backbone.stem[0].weight, sd["conv1.weight"])
    x = torch.rand(1, 3, 64, 64)
    want = official_forward(sd, (x - IMAGENET_MEAN) / IMAGENET_STD, 18)[-1][:, list(OFFICIAL_DATASETS["occlusion-person"][0])]
    torch.testing.assert_close(net(x), want, rtol=1e-4, atol=1e-4)


def test_unsupported_layouts_are_refused_naming_the_problem():
    sd = official_state()
    with pytest.raises(AdafuseError, match="bias"):
        convert_state({**sd, "deconv_layers.0.bias": torch.zeros(16)}, "adafuse-official", input_size=(64, 64))
    with pytest.raises(AdafuseError, match="unexpected keys"):
        convert_state({**sd, "fc.weight": torch.zeros(3, 3)}, "adafuse-official", input_size=(64, 64))
    with pytest.raises(AdafuseError, match="17"):
        convert_state(sd, "simplebaseline", "coco", input_size=(64, 64))  # 20 channels are not a COCO head
    with pytest.raises(AdafuseError, match="unknown"):
        convert_state(sd, "adafuse-official", "lwrist,tail", input_size=(64, 64))
    bad = {k: v for k, v in sd.items() if not k.startswith("layer4.1.")}
    with pytest.raises(AdafuseError, match="blocks"):
        convert_state(bad, "adafuse-official", input_size=(64, 64))


def test_file_name_gives_input_size():
    assert input_size_from_name("pose_resnet_50_256x192.pth.tar") == (192, 256)
    assert input_size_from_name("final_state.pth.tar") is None


def test_imported_backbone_uses_the_released_heatmap_convention(tmp_path):
    path = tmp_path / "pose_resnet_18_96x64.pth.tar"
    torch.save({"state_dict": {f"module.{k}": v for k, v in official_state(joints=17).items()}}, path)
    info = import_checkpoint(path, tmp_path / "coco.pt", "simplebaseline")
    assert info["config"]["input_size"] == [64, 96] and info["joint_names"][0] == "Nose"
    bb = ImportedSimpleBaseline.from_file(tmp_path / "coco.pt")
    images = torch.randint(0, 255, (1, 2, 90, 120, 3), dtype=torch.uint8)
    boxes = torch.tensor([[[20.0, 10.0, 60.0, 80.0], [30.0, 5.0, 90.0, 85.0]]])
    out = bb(images, boxes)
    assert out.heatmaps.shape == (1, 2, 17, 24, 16)
    _, A = crop_boxes(images, boxes, (64, 96))
    torch.testing.assert_close(out.affine, torch.diag(torch.tensor([0.25, 0.25, 1.0])) @ A)
    assert load(tmp_path / "coco.pt")["kind"] == CHECKPOINT_KIND


def test_models_import_cli(tmp_path, capsys):
    src = tmp_path / "final_state.pth.tar"
    torch.save({f"resnet.{k}": v for k, v in official_state().items()}, src)
    out = tmp_path / "op.pt"
    assert cli_main(["models", "import", str(src), "--kind", "adafuse-official", "--out", str(out),
                     "--input-size", "64x64"]) == 0
    assert "occlusion-person" in capsys.readouterr().out
    assert ImportedSimpleBaseline.from_file(out).joint_names == OCCLUSION_PERSON
    assert cli_main(["models", "import", str(tmp_path / "missing.pth"), "--kind", "simplebaseline",
                     "--out", str(out)]) == 2


def test_read_state_dict_refuses_non_checkpoints(tmp_path):
    p = tmp_path / "x.pth"
    p.write_bytes(b"not a checkpoint")
    with pytest.raises(AdafuseError, match="not a PyTorch checkpoint"):
        read_state_dict(p)
    torch.save({"epoch": 3}, p)
    with pytest.raises(AdafuseError, match="no state dict"):
        read_state_dict(p)
