import pytest
import torch

from adafuse.config.backbone import BackboneConfig, ModelConfig
from adafuse.config.base import config_to_dict
from adafuse.errors import ConfigError, ShapeError
from adafuse.models.base import Backbone, HeatmapOutput
from adafuse.models.codec import decode, encode
from adafuse.geometry.conversions import apply_affine
from adafuse.models.crops import crop_boxes, input_to_heatmap
from adafuse.data.joints import OCCLUSION_PERSON_FLIP
from adafuse.models.resnet import ResNet
from adafuse.models.simplebaseline import PoseResNet, SimpleBaseline, build_network, flip_test_heatmaps
from adafuse.io.checkpoint import save_atomic

# Parameter counts of torchvision's resnetN minus its 1000-class fc layer (2048*1000+1000 or 512*1000+1000),
# from torchvision's model documentation: 11,689,512 / 21,797,672 / 25,557,032 / 44,549,160 / 60,192,808.
TORCHVISION_TRUNK = {18: 11_689_512 - 513_000, 34: 21_797_672 - 513_000, 50: 25_557_032 - 2_049_000,
                     101: 44_549_160 - 2_049_000, 152: 60_192_808 - 2_049_000}


@pytest.mark.parametrize("depth", [18, 34, 50, 101, 152])
def test_resnet_matches_torchvision_parameter_counts(depth):
    assert sum(p.numel() for p in ResNet(depth).parameters()) == TORCHVISION_TRUNK[depth]


def test_pose_resnet_shapes_and_stride():
    net = PoseResNet(18, 15, width=8, deconv_channels=16).eval()
    out = net(torch.rand(2, 3, 96, 64))
    assert out.shape == (2, 15, 24, 16) and net.stride == 4
    net50 = PoseResNet(50, 7, width=8, deconv_channels=16, num_deconv=2).eval()
    assert net50(torch.rand(1, 3, 64, 64)).shape == (1, 7, 8, 8)
    with pytest.raises(ConfigError, match="depth"):
        PoseResNet(20)


def test_simplebaseline_predict_contract():
    net = PoseResNet(18, 15, width=8, deconv_channels=16)
    bb = SimpleBaseline(net, (64, 64), batch_size=3)
    images = torch.randint(0, 255, (2, 3, 80, 100, 3), dtype=torch.uint8)
    boxes = torch.tensor([10.0, 10.0, 60.0, 70.0]).expand(2, 3, 4)
    out = bb(images, boxes)
    assert isinstance(out, HeatmapOutput)
    assert out.heatmaps.shape == (2, 3, 15, 16, 16) and out.size == (16, 16)
    _, A = crop_boxes(images, boxes, (64, 64))
    assert torch.allclose(out.affine, input_to_heatmap((64, 64), (16, 16)) @ A)
    with pytest.raises(ShapeError, match="images"):
        bb(images.float(), boxes)
    with pytest.raises(ShapeError, match="boxes"):
        bb(images, boxes[:, :2])


class PooledRed(torch.nn.Module):
    """A mirror-equivariant stand-in network: every channel is the red channel averaged over 4 x 4 cells (cell i
    covers input pixels 4i..4i+3, the alignment of ``input_to_heatmap``)."""

    def __init__(self, joints: int = 15) -> None:
        super().__init__()
        self.joints = joints

    def forward(self, x):
        return torch.nn.functional.avg_pool2d(x[:, :1], 4).expand(-1, self.joints, -1, -1) * 1.0


def test_flip_test_is_aligned_with_no_shift():
    # an equivariant network gives the same heatmaps with and without the flip test: a shift by a cell (as some
    # implementations apply) or a missing mirror-back would break this
    x = torch.rand(3, 3, 32, 48)
    net = PooledRed()
    assert torch.allclose(flip_test_heatmaps(net, x, OCCLUSION_PERSON_FLIP), net(x), atol=1e-6)


def test_flip_test_output_is_exactly_mirror_equivariant():
    torch.manual_seed(0)
    net = PoseResNet(18, 15, width=8, deconv_channels=16).eval()
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        h = flip_test_heatmaps(net, x, OCCLUSION_PERSON_FLIP)
        hm = flip_test_heatmaps(net, x.flip(-1), OCCLUSION_PERSON_FLIP)
        plain = net(x)
    scale = plain.abs().max()
    assert (hm - h.flip(-1)[:, list(OCCLUSION_PERSON_FLIP)]).abs().max() < 1e-5 * scale
    assert (h - plain).abs().max() > 0.1 * scale  # a random network is not equivariant: the flip does something


def test_simplebaseline_flip_test_option():
    torch.manual_seed(0)
    net = PoseResNet(18, 15, width=8, deconv_channels=16)
    images = torch.randint(0, 255, (1, 3, 80, 100, 3), dtype=torch.uint8)
    boxes = torch.tensor([10.0, 10.0, 60.0, 70.0]).expand(1, 3, 4)
    flip, plain = SimpleBaseline(net, (64, 64), batch_size=3, flip_test=True), SimpleBaseline(net, (64, 64))
    assert flip.flip_test and not plain.flip_test
    crops, _ = crop_boxes(images, boxes, (64, 64))
    with torch.no_grad():
        want = flip_test_heatmaps(net.eval(), crops.flatten(0, 1), OCCLUSION_PERSON_FLIP).unflatten(0, (1, 3))
        no_flip = net(crops.flatten(0, 1)).unflatten(0, (1, 3))
        close = lambda a, b: bool((a - b).abs().max() <= 1e-5 * b.abs().max())  # noqa: E731 (outputs ~1e-10)
        assert close(flip(images, boxes).heatmaps, want)  # split into batches of one view
        assert close(plain(images, boxes).heatmaps, no_flip) and not close(want, no_flip)
    with pytest.raises(ConfigError, match="joint names"):
        SimpleBaseline(net, (64, 64), joint_names=("a", "b"))


def test_from_checkpoint_round_trip(tmp_path):
    cfg = BackboneConfig(model=ModelConfig(depth=18, width=8, deconv_channels=16), input_size=(64, 64), heatmap_size=(16, 16))
    net = build_network(cfg)
    save_atomic({"config": config_to_dict(cfg), "model": net.state_dict()}, tmp_path / "model.pt")
    bb = SimpleBaseline.from_checkpoint(tmp_path / "model.pt")
    assert not bb.flip_test and SimpleBaseline.from_checkpoint(tmp_path / "model.pt", flip_test=True).flip_test
    x = torch.rand(1, 3, 64, 64)
    assert torch.allclose(bb.net.eval()(x), net.eval()(x))
    assert bb.input_size == (64, 64) and bb.heatmap_size == (16, 16)


def test_config_checks_heatmap_size():
    with pytest.raises(ConfigError, match="heatmap_size"):
        BackboneConfig(input_size=(128, 128), heatmap_size=(64, 64))


class OracleBackbone(Backbone):
    """A third backbone in a few lines: heatmaps drawn at known 2D joints (stands in for a user's own network)."""

    joint_names = ("a", "b")

    def __init__(self, joints):
        self.joints = joints  # (B, V, J, 2) image pixels

    def predict(self, images, boxes):
        _, A = crop_boxes(images, boxes, (64, 64))
        affine = input_to_heatmap((64, 64), (16, 16)) @ A
        return HeatmapOutput(encode(apply_affine(affine, self.joints), (16, 16), 1.5)[0], affine)


def test_a_third_backbone_is_one_small_class():
    joints = torch.tensor([[30.0, 40.0], [50.0, 45.0]]).expand(1, 2, 2, 2)
    bb = OracleBackbone(joints)
    out = bb(torch.zeros(1, 2, 80, 100, 3, dtype=torch.uint8), torch.tensor([20.0, 20.0, 70.0, 70.0]).expand(1, 2, 4))
    coords, _ = decode(out.heatmaps, "taylor")
    back = apply_affine(torch.linalg.inv(out.affine), coords)
    assert torch.allclose(back, joints, atol=1e-3)
