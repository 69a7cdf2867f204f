"""PoseFPN: shapes, the stride-4 cell convention of its upsampling, the config switch."""

import pytest
import torch
import torch.nn.functional as F

from adafuse.config.backbone import BackboneConfig, ModelConfig
from adafuse.errors import ConfigError
from adafuse.models.fpn import MobileNetTrunk, PoseFPN
from adafuse.models.simplebaseline import SimpleBaseline, build_network


@pytest.mark.parametrize("trunk", ["resnet", "mobilenet"])
def test_pose_fpn_shapes(trunk):
    net = PoseFPN(trunk, 15, depth=18, width=8, channels=8).eval()
    assert net(torch.rand(2, 3, 64, 96)).shape == (2, 15, 16, 24) and net.stride == 4


def test_mobilenet_trunk_strides():
    feats = MobileNetTrunk(8).features(torch.rand(1, 3, 64, 64))
    assert [f.shape[-1] for f in feats] == [16, 8, 4, 2]
    assert tuple(f.shape[1] for f in feats) == MobileNetTrunk(8).out_channels


def test_bilinear_upsampling_keeps_the_cell_centre_convention():
    # a map whose value is each cell's centre in input pixels at stride s stays so at stride s/2 (interior cells),
    # the convention of adafuse.models.crops.input_to_heatmap the decoder relies on
    s = 8
    coarse = (s * torch.arange(8.0) + (s - 1) / 2).view(1, 1, 1, 8).expand(1, 1, 8, 8)
    fine = F.interpolate(coarse, size=(16, 16), mode="bilinear", align_corners=False)
    want = (s / 2) * torch.arange(16.0) + (s / 2 - 1) / 2
    assert torch.allclose(fine[0, 0, 0, 1:-1], want[1:-1])


def test_config_switch_and_errors():
    cfg = BackboneConfig(model=ModelConfig(arch="fpn", depth=18, width=8, decoder_channels=8),
                         input_size=(64, 64), heatmap_size=(16, 16))
    net = build_network(cfg)
    assert isinstance(net, PoseFPN)
    assert SimpleBaseline(net, (64, 64)).heatmap_size == (16, 16)
    with pytest.raises(ConfigError, match="arch"):
        BackboneConfig(model=ModelConfig(arch="hrnet"))
    with pytest.raises(ConfigError, match="stride 4"):
        BackboneConfig(model=ModelConfig(arch="fpn", num_deconv=2), input_size=(64, 64), heatmap_size=(8, 8))
    with pytest.raises(ConfigError, match="trunk"):
        PoseFPN("vgg")
