import pytest
import torch

from adafuse.config.engine import EngineConfig
from adafuse.engine import METHODS, get_method, reconstruct, reconstruct_methods
from adafuse.errors import AdafuseError, ShapeError
from adafuse.fusion.synthetic import circle_rig, gaussian_heatmaps, random_pose
from adafuse.geometry.triangulation import triangulate


def _scene(B=3, V=4, J=6, seed=0):
    cams, cams_hm, A = circle_rig(B, V, size=(64, 64), seed=seed)
    # joints well inside every crop (a Gaussian cut by the heatmap edge pulls the soft-argmax inwards)
    world = 0.5 * torch.stack([random_pose(J, torch.Generator().manual_seed(seed + b)) for b in range(B)])
    uv = cams_hm.project(world.unsqueeze(1).expand(B, V, J, 3))
    hm = gaussian_heatmaps(uv, (64, 64), sigma=2.0)
    return cams, A.float(), hm, world


def test_every_method_recovers_clean_joints():
    cams, A, hm, world = _scene()
    out = reconstruct_methods([m for m in METHODS if m != "adafuse"], hm, A, cams)
    for name, r in out.items():
        assert r.points.dtype == torch.float64 and r.valid.all(), name
        assert float((r.points - world).norm(dim=-1).max()) < 0.02, name
        assert float(r.reprojection_error.max()) < 6.0, name  # ~1.5 heatmap cells
        assert r.used.shape == r.usable.shape == r.confidence.shape == hm.shape[:3]


def test_view_weight_rules():
    cams, A, hm, _ = _scene()
    hm[:, 1] *= 0.4  # a less confident view
    usable = reconstruct("nofuse", hm, A, cams, config=EngineConfig(view_weights="usable"))
    conf = reconstruct("nofuse", hm, A, cams, config=EngineConfig(view_weights="confidence"))
    assert usable.view_rule == "usable" and conf.view_rule == "confidence"
    assert set(usable.view_weights.unique().tolist()) <= {0.0, 1.0}
    assert torch.allclose(conf.view_weights, conf.confidence.double() * conf.usable)
    # the confidence rule is exactly a weighted DLT of the same 2D joints with those weights
    ref = triangulate(cams.to(dtype=torch.float64), conf.joints_2d, conf.view_weights)
    assert torch.allclose(conf.points, ref.points.double(), atol=1e-9)
    # a method that fixes its own rule ignores the call's rule
    assert reconstruct("nofuse_weighted", hm, A, cams, config=EngineConfig("usable")).view_rule == "confidence"


def test_a_masked_view_is_not_triangulated():
    cams, A, hm, world = _scene()
    mask = torch.ones(3, 4, dtype=torch.bool)
    mask[0, 2] = False
    r = reconstruct("scorefuse", hm, A, cams, view_mask=mask)
    assert not r.used[0, 2].any() and r.used[1:, 2].all()
    assert float((r.points - world).norm(dim=-1).max()) < 0.02


def test_reprojection_error_against_the_input():
    cams, A, hm, world = _scene()
    B, V, J = hm.shape[:3]
    det = cams.project(world.unsqueeze(1).expand(B, V, J, 3))
    det[0, 1, 2] += torch.tensor([30.0, 40.0], dtype=det.dtype)  # one detection 50 px off the truth
    r = reconstruct("nofuse", hm, A, cams, detections=det)
    assert float(r.reprojection_error_input[0, 1, 2]) == pytest.approx(50.0, abs=6.0)
    assert float(r.reprojection_error_input[1:].max()) < 6.0


def test_bad_inputs_are_named():
    cams, A, hm, _ = _scene()
    with pytest.raises(AdafuseError, match="unknown method"):
        reconstruct("magic", hm, A, cams)
    with pytest.raises(AdafuseError, match="weight network"):
        reconstruct("adafuse", hm, A, cams)
    with pytest.raises(AdafuseError, match="view_weights"):
        reconstruct("nofuse", hm, A, cams, config=EngineConfig(view_weights="loud"))
    with pytest.raises(ShapeError, match="affine"):
        reconstruct("nofuse", hm, A[:, :2], cams)
    with pytest.raises(ShapeError, match="heatmaps"):
        reconstruct("nofuse", hm[0], A, cams)
    with pytest.raises(ShapeError, match="view_mask"):
        reconstruct("nofuse", hm, A, cams, view_mask=torch.ones(3, 2, dtype=torch.bool))
    assert get_method("ransac").triangulator == "ransac"
