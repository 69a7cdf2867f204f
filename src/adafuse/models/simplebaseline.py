"""SimpleBaseline (Xiao et al. 2018), the paper's 2D backbone: a ResNet, three 4x4 stride-2 deconvolutions, a 1x1
head giving one heatmap per joint (stride 4: a 256 x 256 crop gives 64 x 64 heatmaps). Randomly initialised; the
ResNet trunk is ``adafuse.models.resnet.ResNet`` (written here, torchvision is not used), with an optional width
multiplier for small CPU models.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch
from torch import Tensor, nn

from adafuse.data.joints import OCCLUSION_PERSON, flip_permutation
from adafuse.errors import ConfigError, MissingDependencyError
from adafuse.models.base import Backbone, HeatmapOutput
from adafuse.models.crops import crop_boxes, input_to_heatmap
from adafuse.models.resnet import MEAN, STD, ResNet

SHIPPED_CHECKPOINT = Path(__file__).resolve().parents[1] / "assets" / "backbone-cpu" / "model.pt"

class PoseResNet(nn.Module):
    """SimpleBaseline network: (N, 3, H, W) float crops in [0, 1] -> (N, J, H/4, W/4) heatmaps.

    Args:
        depth: ResNet depth (18, 34, 50, 101, 152).
        num_joints: heatmap channels.
        width: ResNet base width (64 in the paper; smaller for CPU models).
        deconv_channels: channels of each deconvolution (256 in the paper).
        num_deconv: number of 4x4 stride-2 deconvolutions (3 in the paper: stride 32 -> 4).
    """

    def __init__(self, depth: int = 50, num_joints: int = len(OCCLUSION_PERSON), width: int = 64,
                 deconv_channels: int = 256, num_deconv: int = 3) -> None:
        super().__init__()
        self.backbone = ResNet(depth, width)
        layers, cin = [], self.backbone.out_channels
        for _ in range(num_deconv):
            layers += [
                nn.ConvTranspose2d(cin, deconv_channels, 4, 2, 1, output_padding=0, bias=False),
                nn.BatchNorm2d(deconv_channels),
                nn.ReLU(inplace=True),
            ]
            cin = deconv_channels
        self.deconv = nn.Sequential(*layers)
        self.head = nn.Conv2d(cin, num_joints, 1)
        for m in self.deconv.modules():
            if isinstance(m, nn.ConvTranspose2d):
                nn.init.normal_(m.weight, std=0.001)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.head.weight, std=0.001)
        nn.init.zeros_(self.head.bias)
        self.register_buffer("mean", torch.tensor(MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(STD).view(1, 3, 1, 1), persistent=False)
        self.stride = 2 ** (5 - num_deconv)

    def forward(self, x: Tensor) -> Tensor:
        x = (x - self.mean) / self.std
        return self.head(self.deconv(self.backbone(x)))


def flip_test_heatmaps(net: nn.Module, crops: Tensor, flip_index: Sequence[int]) -> Tensor:
    """Test-time flip (SimpleBaseline's FLIP_TEST): the mean of the heatmaps of the crops and of their mirror images.

    The mirror image's heatmaps are mirrored back and their channels reindexed by ``flip_index`` (left <-> right).
    With cell centres at ``x_hm = (x_in + 0.5) / stride - 0.5`` (``input_to_heatmap``), mirroring the input about its
    centre mirrors the heatmap about its centre exactly, so no shift is needed.

    Args:
        net: (N, 3, H, W) -> (N, J, h, w) heatmap network.
        crops: (N, 3, H, W) float crops.
        flip_index: (J,) the mirror joint of each channel (``adafuse.data.joints.flip_permutation``).

    Returns:
        (N, J, h, w) heatmaps.
    """
    both = net(torch.cat([crops, crops.flip(-1)]))
    plain, mirrored = both.chunk(2)
    return (plain + mirrored.flip(-1)[:, list(flip_index)]) / 2


class SimpleBaseline(Backbone):
    """``Backbone`` around a heatmap network (``PoseResNet`` or ``PoseFPN``: ``net.head`` its last conv, ``net.stride``
    its heatmap stride): crops each view by its box, runs the network, returns the affines.

    Args:
        net: the network (eval mode is set by ``predict``).
        input_size: (width, height) of the crops.
        padding: box padding factor of the crops.
        joint_names: names of the heatmap channels.
        batch_size: views per forward pass (bounds memory).
        flip_test: average with the mirrored crop's heatmaps (``flip_test_heatmaps``; a second network pass). Off
            by default: on the synthetic validation set it raises 2D PCKh but not AdaFuse's 3D accuracy, and
            NoFuse's 3D error grows (docs/backbones.md).
    """

    def __init__(self, net: nn.Module, input_size: Sequence[int] = (256, 256), padding: float = 1.25,
                 joint_names: Sequence[str] = OCCLUSION_PERSON, batch_size: int = 64, flip_test: bool = False) -> None:
        self.net = net
        if len(joint_names) != net.head.out_channels:
            raise ConfigError(f"{len(joint_names)} joint names for a network with {net.head.out_channels} heatmaps")
        self.flip_test = bool(flip_test)
        self.flip_index = flip_permutation(tuple(joint_names))
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.heatmap_size = (self.input_size[0] // net.stride, self.input_size[1] // net.stride)
        self.padding = padding
        self.joint_names = tuple(joint_names)
        self.batch_size = batch_size

    @classmethod
    def from_checkpoint(cls, path, **kwargs) -> "SimpleBaseline":
        """Load a checkpoint written by ``adafuse train backbone`` (``model.pt`` or ``last.pt``)."""
        from adafuse.config.backbone import BackboneConfig
        from adafuse.config.base import merge_config
        from adafuse.io.checkpoint import load

        ckpt = load(path)
        cfg = merge_config(BackboneConfig(), ckpt["config"])
        net = build_network(cfg)
        net.load_state_dict(ckpt["model"])
        return cls(net, cfg.input_size, cfg.box_padding, **kwargs)

    @classmethod
    def shipped(cls, **kwargs) -> "SimpleBaseline":
        """The checkpoint shipped in the package (``adafuse/assets/backbone-cpu/model.pt``, trained with
        ``configs/backbone-cpu.toml`` on the synthetic default dataset)."""
        path = SHIPPED_CHECKPOINT
        if not path.is_file():
            raise MissingDependencyError(
                f"the shipped backbone checkpoint {path} is missing; train one: adafuse train backbone --config "
                "configs/backbone-cpu.toml, then copy runs/backbone-cpu/model.pt there"
            )
        return cls.from_checkpoint(path, **kwargs)

    @torch.no_grad()
    def predict(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        self.net.eval()
        B, V = images.shape[:2]
        crops, A = crop_boxes(images, boxes, self.input_size, self.padding)
        flat = crops.flatten(0, 1)
        step = max(1, self.batch_size // 2) if self.flip_test else self.batch_size
        run = (lambda x: flip_test_heatmaps(self.net, x, self.flip_index)) if self.flip_test else self.net
        hm = torch.cat([run(flat[i : i + step]) for i in range(0, flat.shape[0], step)])
        affine = input_to_heatmap(self.input_size, self.heatmap_size, A.dtype) @ A
        return HeatmapOutput(hm.unflatten(0, (B, V)), affine)


def build_network(cfg) -> nn.Module:
    """The network of a ``BackboneConfig``: ``PoseResNet`` (``model.arch = "simplebaseline"``) or
    ``adafuse.models.fpn.PoseFPN`` (``"fpn"``); both map (N, 3, H, W) crops to (N, J, H/stride, W/stride)."""
    m = cfg.model
    if m.arch == "fpn":
        from adafuse.models.fpn import PoseFPN

        return PoseFPN(m.trunk, m.num_joints, m.depth, m.width, m.decoder_channels)
    return PoseResNet(m.depth, m.num_joints, m.width, m.deconv_channels, m.num_deconv)
