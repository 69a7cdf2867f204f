"""Random-weight stand-ins of released 2D pose architectures, for speed only (``adafuse bench backbone``).

Where the real model file cannot be had here (no network), its architecture with random weights runs at the same
speed. ``RTMPoseStandIn`` follows RTMPose's published design (CSPNeXt backbone: a three-convolution stem, four
stages of a strided 3x3 convolution and a CSP layer of CSPNeXt blocks (3x3 convolution, then a depthwise 5x5 and a
pointwise convolution) with channel attention, SPPF in the last stage; RTMCC head: a 7x7 convolution to K
channels, each flattened and embedded to 256 dims, one gated attention unit over the K tokens, and linear layers
to the x and y SimCC bins at split ratio 2). It is written from that description, not from mmpose's code; its
parameter count is checked against the published one (RTMPose-m: 13.59 M) in the tests. The outputs are the
RTMPose ONNX signature: ``simcc_x`` (N, K, 2 W), ``simcc_y`` (N, K, 2 H).

``ViTPoseStandIn`` (ViTPose-S / -B / -L, classic decoder) and ``HRNetStandIn`` (HRNet-W32 / -W48) are the common
heatmap exports ((N, K, H / 4, W / 4)), likewise written from their papers' descriptions, parameter counts checked
against the published ones (ViTPose-B 89.99 M, HRNet-W32 28.54 M at COCO-17).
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


# ---- ViTPose (heatmap head) ------------------------------------------------------------------------------------------

# name -> (embedding dim, depth, heads) of ViTPose-S / -B / -L (ViT backbones, patch 16, MLP ratio 4)
VITPOSE_SIZES = {"s": (384, 12, 6), "b": (768, 12, 12), "l": (1024, 24, 16)}


class _ViTBlock(nn.Module):  # pre-norm transformer block: multi-head self-attention, then a 4x MLP
    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim, eps=1e-6), nn.LayerNorm(dim, eps=1e-6)
        self.heads = heads
        self.qkv, self.proj = nn.Linear(dim, 3 * dim), nn.Linear(dim, dim)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(), nn.Linear(4 * dim, dim))

    def forward(self, x: Tensor) -> Tensor:  # (N, L, C)
        N, L, C = x.shape
        q, k, v = self.qkv(self.norm1(x)).reshape(N, L, 3, self.heads, C // self.heads).permute(2, 0, 3, 1, 4)
        a = torch.softmax(q @ k.transpose(-2, -1) / math.sqrt(C // self.heads), -1) @ v  # (N, heads, L, C / heads)
        x = x + self.proj(a.transpose(1, 2).reshape(N, L, C))
        return x + self.mlp(self.norm2(x))


class ViTPoseStandIn(nn.Module):
    """ViTPose-``size`` (s, b, l) with its classic decoder, random weights: (N, 3, H, W) -> heatmaps (N, K, H / 4,
    W / 4).

    ViTPose's published design: a plain ViT (16 x 16 patch embedding with padding 2, a learned position embedding
    with a class-token slot, pre-norm blocks of self-attention and a 4x MLP, a final layer norm) on the 16 x 12
    tokens of a 256 x 192 crop, then two 4 x 4 stride-2 deconvolutions (256 channels, batch norm, ReLU) and a 1 x 1
    convolution to K heatmaps. Parameter counts are checked against the published ones in the tests.

    Args:
        size: ``s``, ``b`` or ``l``.
        num_keypoints: K.
        input_size: (width, height), multiples of 16.
    """

    def __init__(self, size: str = "b", num_keypoints: int = 17, input_size: tuple[int, int] = (192, 256)) -> None:
        super().__init__()
        dim, depth, heads = VITPOSE_SIZES[size]
        W, H = input_size
        self.grid = (H // 16, W // 16)
        self.patch = nn.Conv2d(3, dim, 16, 16, padding=2)
        self.pos = nn.Parameter(torch.zeros(1, self.grid[0] * self.grid[1] + 1, dim))
        self.blocks = nn.Sequential(*[_ViTBlock(dim, heads) for _ in range(depth)])
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        layers: list[nn.Module] = []
        for cin in (dim, 256):
            layers += [nn.ConvTranspose2d(cin, 256, 4, 2, 1, bias=False), nn.BatchNorm2d(256), nn.ReLU(inplace=True)]
        self.head = nn.Sequential(*layers, nn.Conv2d(256, num_keypoints, 1))

    def forward(self, x: Tensor) -> Tensor:
        t = self.patch(x)  # (N, C, H / 16, W / 16)
        N, C, h, w = t.shape
        t = t.flatten(2).transpose(1, 2) + self.pos[:, 1:] + self.pos[:, :1]
        t = self.norm(self.blocks(t))
        return self.head(t.transpose(1, 2).reshape(N, C, h, w))


# ---- HRNet (heatmap head) --------------------------------------------------------------------------------------------


def _bn_conv(cin: int, cout: int, k: int, stride: int = 1, relu: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout)]
    return nn.Sequential(*layers, nn.ReLU(inplace=True)) if relu else nn.Sequential(*layers)


class _Basic(nn.Module):
    def __init__(self, c: int) -> None:
        super().__init__()
        self.body = nn.Sequential(_bn_conv(c, c, 3), _bn_conv(c, c, 3, relu=False))

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(x + self.body(x))


class _Bottleneck(nn.Module):
    def __init__(self, cin: int, mid: int) -> None:
        super().__init__()
        self.body = nn.Sequential(_bn_conv(cin, mid, 1), _bn_conv(mid, mid, 3), _bn_conv(mid, 4 * mid, 1, relu=False))
        self.down = _bn_conv(cin, 4 * mid, 1, relu=False) if cin != 4 * mid else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.down(x) + self.body(x))


class _HRModule(nn.Module):
    """Parallel branches of 4 basic blocks, then every branch fused into each of the first ``outputs`` outputs
    (upsampled with a 1 x 1 convolution + nearest interpolation, downsampled with strided 3 x 3 convolutions)."""

    def __init__(self, widths: tuple[int, ...], outputs: int | None = None) -> None:
        super().__init__()
        self.branches = nn.ModuleList(nn.Sequential(*[_Basic(c) for _ in range(4)]) for c in widths)
        self.fuse = nn.ModuleList()
        for i, ci in enumerate(widths[:outputs]):
            row = nn.ModuleList()
            for j, cj in enumerate(widths):
                if j > i:
                    row.append(_bn_conv(cj, ci, 1, relu=False))
                elif j == i:
                    row.append(nn.Identity())
                else:
                    steps = [_bn_conv(cj, cj, 3, 2) for _ in range(i - j - 1)]
                    row.append(nn.Sequential(*steps, _bn_conv(cj, ci, 3, 2, relu=False)))
            self.fuse.append(row)

    def forward(self, xs: list[Tensor]) -> list[Tensor]:
        xs = [b(x) for b, x in zip(self.branches, xs)]
        out = []
        for i, row in enumerate(self.fuse):
            y = xs[i]
            for j, f in enumerate(row):
                if j != i:
                    z = f(xs[j])
                    y = y + (F.interpolate(z, size=xs[i].shape[-2:], mode="nearest") if j > i else z)
            out.append(F.relu(y))
        return out


class HRNetStandIn(nn.Module):
    """HRNet-W``width`` (32, 48) for top-down pose, random weights: (N, 3, H, W) -> heatmaps (N, K, H / 4, W / 4).

    HRNet's published design: a stem of two stride-2 3 x 3 convolutions (64 channels), stage 1 of four bottleneck
    blocks (256 channels), then stages 2 / 3 / 4 of 1 / 4 / 3 high-resolution modules with 2 / 3 / 4 parallel
    branches of widths W, 2 W, 4 W, 8 W (each a new branch made by a strided 3 x 3 convolution of the previous
    lowest one), the last module fusing into the highest-resolution branch only, and a 1 x 1 convolution of that
    branch to K heatmaps.

    Args:
        width: 32 or 48.
        num_keypoints: K.
    """

    def __init__(self, width: int = 32, num_keypoints: int = 17) -> None:
        super().__init__()
        self.stem = nn.Sequential(_bn_conv(3, 64, 3, 2), _bn_conv(64, 64, 3, 2),
                                  _Bottleneck(64, 64), *[_Bottleneck(256, 64) for _ in range(3)])
        widths = [width * 2 ** i for i in range(4)]
        self.transitions = nn.ModuleList([nn.ModuleList([_bn_conv(256, widths[0], 3), _bn_conv(256, widths[1], 3, 2)])])
        self.stages = nn.ModuleList([nn.Sequential(_HRModule(tuple(widths[:2])))])
        for n_branch, n_modules in ((3, 4), (4, 3)):
            self.transitions.append(nn.ModuleList([_bn_conv(widths[n_branch - 2], widths[n_branch - 1], 3, 2)]))
            last = 1 if n_branch == 4 else None  # the last stage's final module: one output
            self.stages.append(nn.Sequential(*[_HRModule(tuple(widths[:n_branch]), last if m == n_modules - 1 else None)
                                               for m in range(n_modules)]))
        self.final = nn.Conv2d(width, num_keypoints, 1)

    def forward(self, x: Tensor) -> Tensor:
        x = self.stem(x)
        xs = [t(x) for t in self.transitions[0]]
        for s, stage in enumerate(self.stages):
            if s > 0:
                xs = xs + [self.transitions[s][0](xs[-1])]
            for module in stage:
                xs = module(xs)
        return self.final(xs[0])
