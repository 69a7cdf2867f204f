"""The adaptive weight network: shapes, any number of views, ablations, the low-confidence rule, gradients."""

from __future__ import annotations

import pytest
import torch

from adafuse.config.fusion import WeightNetConfig
from adafuse.errors import ConfigError, ShapeError
from adafuse.fusion.weightnet import WeightNet

from .rigs import circle_rig, pose_heatmaps


@pytest.mark.parametrize("V", [1, 2, 5])
def test_any_number_of_views(V):
    torch.manual_seed(0)
    net = WeightNet()
    _, cams_hm, _ = circle_rig(2, V, (32, 32), seed=V)
    H, _ = pose_heatmaps(cams_hm, 4, seed=V, dtype=torch.float32)
    w = net(H, cams_hm)
    assert w.shape == (2, V, 4)
    assert bool(((w >= 0) & (w < 1)).all())


def test_small_and_zero_below_threshold():
    net = WeightNet()
    assert sum(p.numel() for p in net.parameters()) < 20_000  # official: 1.02 M
    _, cams_hm, _ = circle_rig(1, 3, (32, 32), seed=1)
    H, _ = pose_heatmaps(cams_hm, 3, seed=1, dtype=torch.float32)
    H[0, 1, 2] = 0.005  # a flat heatmap below the threshold
    w = net(H, cams_hm)
    assert float(w[0, 1, 2].detach()) == 0.0
    assert bool((w[0, 0] > 0).all())


@pytest.mark.parametrize("features", ["appearance", "geometry"])
def test_ablations(features):
    torch.manual_seed(1)
    net = WeightNet(WeightNetConfig(features=features))
    _, cams_hm, _ = circle_rig(1, 3, (32, 32), seed=2)
    H, _ = pose_heatmaps(cams_hm, 2, seed=2, dtype=torch.float32)
    w = net(H, cams_hm)
    assert w.shape == (1, 3, 2)
    if features == "appearance":  # no geometry: no cameras needed
        assert torch.equal(net(H), w)
    with pytest.raises(ConfigError, match="features"):
        WeightNet(WeightNetConfig(features="colour"))


def test_view_permutation_equivariance():
    torch.manual_seed(2)
    net = WeightNet().double()
    _, cams_hm, _ = circle_rig(1, 4, (32, 32), seed=3)
    H, _ = pose_heatmaps(cams_hm, 3, seed=3)
    perm = torch.tensor([3, 1, 0, 2])
    assert torch.allclose(net(H[:, perm], cams_hm[:, perm]), net(H, cams_hm)[:, perm], atol=1e-10)


def test_geometry_sees_an_inconsistent_view():
    """Moving one view's joint off its epipolar lines changes that view's weight (the geometry embedding is used)."""
    torch.manual_seed(3)
    net = WeightNet(WeightNetConfig(features="geometry")).double()
    _, cams_hm, _ = circle_rig(1, 4, (32, 32), seed=4)
    H, pts = pose_heatmaps(cams_hm, 1, seed=4)
    from adafuse.fusion.synthetic import gaussian_heatmaps

    H2 = H.clone()
    H2[0, 0, 0] = gaussian_heatmaps(pts[0, 0, 0] + torch.tensor([6.0, -5.0], dtype=torch.float64), (32, 32), 2.0,
                                    dtype=torch.float64)
    with torch.no_grad():
        assert float((net(H2, cams_hm)[0, 0, 0] - net(H, cams_hm)[0, 0, 0]).abs()) > 1e-6


def test_gradcheck_and_parameter_gradients():
    torch.manual_seed(4)
    net = WeightNet(WeightNetConfig(appearance_channels=(2, 3), appearance_dim=4, geometry_dim=4, hidden=(6, 4))).double()
    _, cams_hm, _ = circle_rig(1, 3, (12, 12), seed=5)
    H, _ = pose_heatmaps(cams_hm, 1, seed=5, sigma=1.5)
    H = (H + 0.02 * torch.rand_like(H)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda h: net(h, cams_hm), (H,), eps=1e-6, atol=1e-5, fast_mode=True)
    net(H, cams_hm).sum().backward()
    assert all(p.grad is not None and bool(torch.isfinite(p.grad).all()) for p in net.parameters())


def test_bad_inputs():
    net = WeightNet()
    with pytest.raises(ShapeError, match="heatmaps"):
        net(torch.zeros(2, 3, 8, 8))
    with pytest.raises(ShapeError, match="cams_hm"):
        net(torch.zeros(1, 2, 1, 8, 8))


@pytest.mark.parametrize("k", [2, 3, 4])
def test_block_max_equals_torch_max_pool(k):
    from adafuse.fusion.weightnet import BlockMax

    x = torch.randn(6, 1, 29, 34, generator=torch.Generator().manual_seed(k))
    assert torch.equal(BlockMax(k)(x), torch.nn.functional.max_pool2d(x, k))
