"""PoseFPN: a CPU-efficient high-resolution heatmap network, ResNet (or MobileNetV2-style) trunk + top-down decoder.

SimpleBaseline recovers stride 4 from the trunk's stride-32 output alone, with three 4x4 deconvolutions; at 256 px
their last one (64 x 64 cells x 256 x 256 x 16) costs more than the whole ResNet-18. Here the decoder instead keeps
the trunk's own high-resolution features, as HRNet keeps a high-resolution branch: each stage's output (strides
4, 8, 16, 32) is projected to ``channels`` by a 1x1 convolution, the coarser map is upsampled (bilinear) and added
(a feature pyramid, Lin et al. 2017), and a 3x3 convolution refines each sum; a 3x3 + 1x1 head gives the heatmaps
at stride 4. The stride-4 features carry the precise positions the paper's PCKh needs, at a fraction of the cost.

Bilinear upsampling with ``align_corners=False`` puts cell centres at ``(x + 0.5) / stride - 0.5`` of the finer
map, the convention of ``adafuse.models.crops.input_to_heatmap``, so the heatmaps' affine is SimpleBaseline's.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import ConfigError
from adafuse.models.resnet import MEAN, STD, ResNet


def _conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, groups: int = 1, relu: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, stride, k // 2, groups=groups, bias=False), nn.BatchNorm2d(cout)]
    if relu:
        layers.append(nn.ReLU6(inplace=True) if groups > 1 else nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class InvertedResidual(nn.Module):
    """MobileNetV2 block: 1x1 expand, 3x3 depthwise (stride), 1x1 project; residual when shapes agree."""

    def __init__(self, cin: int, cout: int, stride: int, expand: int = 6) -> None:
        super().__init__()
        mid = cin * expand
        self.body = nn.Sequential(_conv_bn(cin, mid, 1), _conv_bn(mid, mid, 3, stride, groups=mid),
                                  _conv_bn(mid, cout, 1, relu=False))
        self.residual = stride == 1 and cin == cout

    def forward(self, x: Tensor) -> Tensor:
        y = self.body(x)
        return x + y if self.residual else y


class MobileNetTrunk(nn.Module):
    """MobileNetV2-style trunk: (N, 3, H, W) -> features at strides 4, 8, 16, 32 (``out_channels`` each).

    ``width`` scales the channel counts (32 = MobileNetV2 x1.0's stem)."""

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        c = [max(8, round(width * f)) for f in (0.5, 0.75, 1.0, 2.0, 3.0, 5.0)]  # 16, 24, 32, 64, 96, 160 at 32
        self.stem = nn.Sequential(_conv_bn(3, width, 3, 2), InvertedResidual(width, c[0], 1, expand=1))
        plan = [(c[1], 2, 2), (c[2], 3, 2), (c[3], 4, 2), (c[4], 3, 1), (c[5], 3, 2)]  # (channels, blocks, stride)
        blocks, cin = [], c[0]
        for cout, n, stride in plan:
            blocks.append(nn.Sequential(*[InvertedResidual(cin if i == 0 else cout, cout, stride if i == 0 else 1)
                                          for i in range(n)]))
            cin = cout
        self.blocks = nn.ModuleList(blocks)
        self.out_channels = (c[1], c[2], c[4], c[5])

    def features(self, x: Tensor) -> list[Tensor]:
        x = self.stem(x)
        out = []
        for i, block in enumerate(self.blocks):
            x = block(x)
            if i != 2:  # block 2 (stride 16) is followed by block 3 at the same stride: keep the latter
                out.append(x)
        return out


class PoseFPN(nn.Module):
    """(N, 3, H, W) float crops in [0, 1] -> (N, J, H/4, W/4) heatmaps (see the module docstring).

    Args:
        trunk: ``resnet`` (ResNet ``depth`` at base ``width``) or ``mobilenet`` (``MobileNetTrunk(width)``).
        num_joints: heatmap channels.
        depth: ResNet depth (18, 34, 50, ...), for ``trunk="resnet"``.
        width: trunk base width.
        channels: decoder channels.
    """

    stride = 4

    def __init__(self, trunk: str = "resnet", num_joints: int = len(OCCLUSION_PERSON), depth: int = 18,
                 width: int = 64, channels: int = 64) -> None:
        super().__init__()
        if trunk == "resnet":
            self.trunk = ResNet(depth, width)
            expansion = self.trunk.out_channels // (8 * width)
            dims = tuple(width * 2**i * expansion for i in range(4))
        elif trunk == "mobilenet":
            self.trunk = MobileNetTrunk(width)
            dims = self.trunk.out_channels
        else:
            raise ConfigError(f"model.trunk must be 'resnet' or 'mobilenet', got {trunk!r}")
        if channels < 4:
            raise ConfigError(f"model.decoder_channels must be >= 4, got {channels!r}")
        self.lateral = nn.ModuleList(_conv_bn(d, channels, 1, relu=False) for d in dims)
        self.smooth = nn.ModuleList(_conv_bn(channels, channels, 3) for _ in dims[:-1])
        self.final = _conv_bn(channels, channels, 3)
        self.head = nn.Conv2d(channels, num_joints, 1)
        nn.init.normal_(self.head.weight, std=0.001)
        nn.init.zeros_(self.head.bias)
        self.register_buffer("mean", torch.tensor(MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        x = (x - self.mean) / self.std
        feats = self.trunk.features(x)
        p = self.lateral[-1](feats[-1])
        for i in range(len(feats) - 2, -1, -1):  # coarse to fine
            p = F.interpolate(p, size=feats[i].shape[-2:], mode="bilinear", align_corners=False)
            p = self.smooth[i](p + self.lateral[i](feats[i]))
        return self.head(self.final(p))
