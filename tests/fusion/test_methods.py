"""The four fusion methods: peaks stay at true projections, a wrong view is pulled toward the truth, equivariance,
V = 2, gradients (gradcheck through fusion; the weight network trains through AdaFuse)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from adafuse.config.fusion import FusionConfig
from adafuse.errors import ConfigError, ShapeError
from adafuse.fusion import METHODS, WeightNet, fuse, fuse_methods
from adafuse.fusion.synthetic import gaussian_heatmaps

from .rigs import circle_rig, pose_heatmaps

SIZE = (48, 48)


def inside(pts, size=SIZE, margin=5):
    return ((pts[..., 0] > margin) & (pts[..., 0] < size[0] - 1 - margin)
            & (pts[..., 1] > margin) & (pts[..., 1] < size[1] - 1 - margin))


def test_true_projections_keep_their_peaks():
    torch.manual_seed(0)
    _, cams_hm, _ = circle_rig(2, 4, SIZE, seed=11)
    H, pts = pose_heatmaps(cams_hm, 6, seed=11)
    ok = inside(pts)
    assert float(ok.double().mean()) > 0.7
    net = WeightNet().double()
    out = fuse_methods(list(METHODS), H, cams_hm, weight_net=net)
    for m, o in out.items():
        assert o.heatmaps.shape == H.shape and o.joints.shape == pts.shape
        assert o.confidence.shape == o.usable.shape == pts.shape[:-1]
        am = o.heatmaps.flatten(-2).argmax(-1)
        peak = torch.stack([am % SIZE[0], am // SIZE[0]], -1).double()
        err_peak = (peak - pts).norm(dim=-1)[ok]
        err = (o.joints - pts).norm(dim=-1)[ok]
        # the fused maximum is at the true projection up to the nearest-neighbour quantisation of the line-max
        assert float(err_peak.detach().max()) < 2.5, m
        assert float(err.detach().mean()) < 0.6, m
        assert bool(o.usable[ok].all()), m
        assert (o.weights is None) == (m == "nofuse")


@pytest.mark.parametrize("method", ["heuristicfuse", "scorefuse"])
def test_wrong_view_moves_toward_truth(method):
    _, cams_hm, _ = circle_rig(1, 5, SIZE, seed=12)
    H, pts = pose_heatmaps(cams_hm, 4, seed=12)
    ok = inside(pts, margin=8)
    bad_view = 0
    H = H.clone()
    wrong = pts.clone()
    wrong[0, bad_view] = pts[0, bad_view] + torch.tensor([7.0, -6.0], dtype=torch.float64)
    # an occluded-looking view: a weaker peak at a wrong place
    H[0, bad_view] = 0.6 * gaussian_heatmaps(wrong[0, bad_view], SIZE, 2.0, dtype=torch.float64)
    before = (fuse("nofuse", H, cams_hm).joints - pts).norm(dim=-1)[0, bad_view]
    after = (fuse(method, H, cams_hm).joints - pts).norm(dim=-1)[0, bad_view]
    sel = ok[0, bad_view] & inside(wrong, margin=3)[0, bad_view]
    assert int(sel.sum()) >= 2
    assert bool((after[sel] < 0.5 * before[sel]).all()), (before[sel], after[sel])


def test_view_permutation_permutes_outputs():
    torch.manual_seed(1)
    _, cams_hm, _ = circle_rig(1, 4, (32, 32), seed=13)
    H, _ = pose_heatmaps(cams_hm, 3, seed=13)
    perm = torch.tensor([1, 3, 0, 2])
    net = WeightNet().double()
    a = fuse_methods(list(METHODS), H, cams_hm, weight_net=net)
    b = fuse_methods(list(METHODS), H[:, perm], cams_hm[:, perm], weight_net=net)
    for m in METHODS:
        assert torch.allclose(b[m].heatmaps, a[m].heatmaps[:, perm], atol=1e-10), m
        assert torch.allclose(b[m].joints, a[m].joints[:, perm], atol=1e-8), m


def test_two_views_and_one_view():
    _, cams_hm, _ = circle_rig(2, 2, (32, 24), seed=14)
    H, pts = pose_heatmaps(cams_hm, 3, seed=14)
    for m in ("heuristicfuse", "scorefuse"):
        o = fuse(m, H, cams_hm)
        assert o.joints.shape == (2, 2, 3, 2)
    one = fuse("heuristicfuse", H[:, :1], cams_hm[:, :1])
    assert torch.allclose(one.heatmaps, H[:, :1])  # no partner view: the heatmap is kept


def test_fast_and_exact_fusion_agree_on_joints():
    _, cams_hm, _ = circle_rig(1, 4, (40, 40), seed=15)
    H, pts = pose_heatmaps(cams_hm, 4, seed=15)
    ok = inside(pts, (40, 40))
    for m in ("heuristicfuse", "scorefuse"):
        fast = fuse(m, H, cams_hm).joints
        exact = fuse(m, H, cams_hm, FusionConfig(exact=True)).joints
        assert float((fast - exact).norm(dim=-1)[ok].mean()) < 0.1, m


@pytest.mark.parametrize("method", ["heuristicfuse", "scorefuse"])
def test_gradcheck_through_fusion(method):
    _, cams_hm, _ = circle_rig(1, 3, (7, 6), seed=16)
    H = (torch.rand(1, 3, 1, 6, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) + 0.05)
    H.requires_grad_(True)
    cfg = FusionConfig(n_lines=64, cell_min_value=0.0, max_cells=10**6, temperature=0.5, sigma=1.0)

    def f(h):
        o = fuse(method, h, cams_hm, cfg)
        return o.heatmaps, o.joints

    assert torch.autograd.gradcheck(f, (H,), eps=1e-6, atol=1e-5, fast_mode=True)


def test_adafuse_trains_the_weight_net_end_to_end():
    torch.manual_seed(5)
    _, cams_hm, _ = circle_rig(1, 4, (32, 32), seed=17)
    H, pts = pose_heatmaps(cams_hm, 3, seed=17, dtype=torch.float32)
    net = WeightNet()
    o = fuse("adafuse", H, cams_hm, weight_net=net)
    loss = (o.joints - pts.float()).abs().sum()
    loss.backward()
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0
    assert o.weights is not None and o.weights.shape == (1, 4, 3)


def test_errors():
    _, cams_hm, _ = circle_rig(1, 2, (16, 16), seed=18)
    H = torch.rand(1, 2, 1, 16, 16)
    with pytest.raises(ConfigError, match="method"):
        fuse("bestfuse", H, cams_hm)
    with pytest.raises(ConfigError, match="weight_net"):
        fuse("adafuse", H, cams_hm)
    with pytest.raises(ShapeError, match="cams_hm"):
        fuse("scorefuse", H, cams_hm[:, :1])
    with pytest.raises(ShapeError, match="heatmaps"):
        fuse("scorefuse", H[0], cams_hm)


def test_config_defaults_are_official():
    cfg = FusionConfig()
    assert (cfg.lam, cfg.threshold, cfg.temperature, cfg.window_sigmas) == (0.5, 0.01, 0.05, 2.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.lam = 0.3  # type: ignore[misc]


def test_heatmaps_of_another_size_than_their_cameras_are_refused():
    """Heatmaps whose size disagrees with the heatmap cameras moved ScoreFuse's joints 409 px, silently."""
    _, cams_hm, _ = circle_rig(1, 3, (16, 16), seed=18)
    H = torch.rand(1, 3, 2, 24, 32)  # 32 x 24 heatmaps, 16 x 16 cameras
    with pytest.raises(ShapeError, match="heatmaps are 32x24 but heatmap camera .* is 16x16"):
        fuse("scorefuse", H, cams_hm)
    full = cams_hm.transform_image(torch.diag(torch.tensor([2.0, 1.5, 1.0], dtype=torch.float64)), (32, 24))
    assert fuse("scorefuse", H, full).heatmaps.shape == H.shape  # the cameras of those heatmaps are fine
