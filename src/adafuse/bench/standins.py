"""Random-weight stand-ins of released 2D pose architectures, for speed only (``adafuse bench backbone``).

Where the real model file cannot be had here (no network), its architecture with random weights runs at the same
speed. ``RTMPoseStandIn`` follows RTMPose's published design (CSPNeXt backbone: a three-convolution stem, four
stages of a strided 3x3 convolution and a CSP layer of CSPNeXt blocks (3x3 convolution, then a depthwise 5x5 and a
pointwise convolution) with channel attention, SPPF in the last stage; RTMCC head: a 7x7 convolution to K
channels, each flattened and embedded to 256 dims, one gated attention unit over the K tokens, and linear layers
to the x and y SimCC bins at split ratio 2). It is written from that description, not from mmpose's code; its
parameter count is checked against the published one (RTMPose-m: 13.59 M) in the tests. The outputs are the
RTMPose ONNX signature: ``simcc_x`` (N, K, 2 W), ``simcc_y`` (N, K, 2 H).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

# name -> (deepen, widen) factors of CSPNeXt (RTMPose t / s / m / l)
RTMPOSE_SIZES = {"t": (0.167, 0.375), "s": (0.33, 0.5), "m": (0.67, 0.75), "l": (1.0, 1.0)}
# (in, out, blocks, identity, spp) of the four P5 stages at widen = deepen = 1
_STAGES = ((64, 128, 3, True, False), (128, 256, 6, True, False), (256, 512, 6, True, False),
           (512, 1024, 3, False, True))


def _conv(cin: int, cout: int, k: int, stride: int = 1, groups: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2, groups=groups, bias=False), nn.BatchNorm2d(cout),
                         nn.SiLU(inplace=True))


class _Block(nn.Module):  # CSPNeXt block: 3x3 conv, depthwise 5x5 + pointwise conv, identity
    def __init__(self, c: int, identity: bool) -> None:
        super().__init__()
        self.conv1 = _conv(c, c, 3)
        self.dw, self.pw = _conv(c, c, 5, groups=c), _conv(c, c, 1)
        self.identity = identity

    def forward(self, x: Tensor) -> Tensor:
        y = self.pw(self.dw(self.conv1(x)))
        return x + y if self.identity else y


class _CSPLayer(nn.Module):
    def __init__(self, cin: int, cout: int, blocks: int, identity: bool) -> None:
        super().__init__()
        mid = cout // 2
        self.main, self.short = _conv(cin, mid, 1), _conv(cin, mid, 1)
        self.blocks = nn.Sequential(*[_Block(mid, identity) for _ in range(blocks)])
        self.attention = nn.Conv2d(2 * mid, 2 * mid, 1)
        self.final = _conv(2 * mid, cout, 1)

    def forward(self, x: Tensor) -> Tensor:
        y = torch.cat([self.blocks(self.main(x)), self.short(x)], 1)
        y = y * F.hardsigmoid(self.attention(y.mean((2, 3), keepdim=True)))
        return self.final(y)


class _SPPF(nn.Module):
    def __init__(self, c: int) -> None:
        super().__init__()
        self.conv1, self.conv2 = _conv(c, c // 2, 1), _conv(2 * c, c, 1)

    def forward(self, x: Tensor) -> Tensor:
        x = self.conv1(x)
        y1 = F.max_pool2d(x, 5, 1, 2)
        y2 = F.max_pool2d(y1, 5, 1, 2)
        return self.conv2(torch.cat([x, y1, y2, F.max_pool2d(y2, 5, 1, 2)], 1))


class _ScaleNorm(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.scale, self.g = dim ** -0.5, nn.Parameter(torch.ones(1))

    def forward(self, x: Tensor) -> Tensor:
        return x / (x.norm(dim=-1, keepdim=True) * self.scale).clamp_min(1e-5) * self.g


class _GAU(nn.Module):  # gated attention unit over the K keypoint tokens, squared-ReLU kernel
    def __init__(self, dim: int = 256, expansion: int = 2, s: int = 128) -> None:
        super().__init__()
        self.e, self.s = dim * expansion, s
        self.norm = _ScaleNorm(dim)
        self.uv = nn.Linear(dim, 2 * self.e + s, bias=False)
        self.gamma, self.beta = nn.Parameter(torch.rand(2, s)), nn.Parameter(torch.zeros(2, s))
        self.out = nn.Linear(self.e, dim, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        u, v, base = torch.split(F.silu(self.uv(self.norm(x))), [self.e, self.e, self.s], -1)
        q, k = (base.unsqueeze(-2) * self.gamma + self.beta).unbind(-2)
        kernel = F.relu(q @ k.transpose(-1, -2) / math.sqrt(self.s)) ** 2
        return x + self.out(u * (kernel @ v))


class RTMPoseStandIn(nn.Module):
    """RTMPose-``size`` (t, s, m, l) architecture, random weights: (N, 3, H, W) -> SimCC x (N, K, 2 W), y (N, K, 2 H).

    Args:
        size: ``t``, ``s``, ``m`` or ``l``.
        num_keypoints: K (17 COCO, 26 HALPE).
        input_size: (width, height), e.g. (192, 256).
    """

    def __init__(self, size: str = "m", num_keypoints: int = 17, input_size: tuple[int, int] = (192, 256)) -> None:
        super().__init__()
        deepen, widen = RTMPOSE_SIZES[size]
        c0 = int(64 * widen)
        layers: list[nn.Module] = [_conv(3, c0 // 2, 3, 2), _conv(c0 // 2, c0 // 2, 3), _conv(c0 // 2, c0, 3)]
        for cin, cout, n, identity, spp in _STAGES:
            cin, cout, n = int(cin * widen), int(cout * widen), max(round(n * deepen), 1)
            layers.append(_conv(cin, cout, 3, 2))
            if spp:
                layers.append(_SPPF(cout))
            layers.append(_CSPLayer(cout, cout, n, identity))
        self.backbone = nn.Sequential(*layers)
        W, H = input_size
        self.final = nn.Conv2d(int(1024 * widen), num_keypoints, 7, padding=3)
        self.embed = nn.Sequential(_ScaleNorm((W // 32) * (H // 32)), nn.Linear((W // 32) * (H // 32), 256, bias=False))
        self.gau = _GAU()
        self.cls_x, self.cls_y = nn.Linear(256, 2 * W, bias=False), nn.Linear(256, 2 * H, bias=False)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        tokens = self.gau(self.embed(self.final(self.backbone(x)).flatten(2)))
        return self.cls_x(tokens), self.cls_y(tokens)
