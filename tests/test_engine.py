import math

import pytest
import torch

from adafuse.config.engine import EngineConfig
from adafuse.config.infer import METHODS as INFER_METHODS
from adafuse.engine import METHODS, TRIANGULATORS, get_method, reconstruct, reconstruct_methods
from adafuse.errors import AdafuseError, ShapeError
from adafuse.fusion.synthetic import circle_rig, gaussian_heatmaps, random_pose
from adafuse.geometry.camera import Cameras
from adafuse.geometry.refine import refine_points
from adafuse.geometry.triangulation import triangulate
from adafuse.models.crops import box_affine
from adafuse.models.keypoints import keypoints_to_heatmaps


def _scene(B=3, V=4, J=6, seed=0):
    cams, cams_hm, A = circle_rig(B, V, size=(64, 64), seed=seed)
    # joints well inside every crop (a Gaussian cut by the heatmap edge pulls the soft-argmax inwards)
    world = 0.5 * torch.stack([random_pose(J, torch.Generator().manual_seed(seed + b)) for b in range(B)])
    uv = cams_hm.project(world.unsqueeze(1).expand(B, V, J, 3))
    hm = gaussian_heatmaps(uv, (64, 64), sigma=2.0)
    return cams, A.float(), hm, world


def test_every_method_recovers_clean_joints():
    cams, A, hm, world = _scene()
    out = reconstruct_methods([m for m in METHODS if get_method(m).fusion != "adafuse"], hm, A, cams)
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


# ---- the robust stage, refinement and swaps on a mixed-focal rig with a confidently wrong view --------------------

def _mixed_rig(V: int = 5) -> Cameras:
    Ks, Rs, ts = [], [], []
    for v in range(V):
        a = 2 * math.pi * v / V
        C = torch.tensor([3.5 * math.cos(a), 3.5 * math.sin(a), 1.3], dtype=torch.float64)
        z = torch.tensor([0.0, 0.0, 0.9], dtype=torch.float64) - C
        z = z / z.norm()
        x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        x = x / x.norm()
        R = torch.stack([x, torch.linalg.cross(z, x), z])
        f = 800.0 + 250 * v  # mixed focal lengths
        Ks.append(torch.tensor([[f, 0, 500.0], [0, f, 500.0], [0, 0, 1]], dtype=torch.float64))
        Rs.append(R)
        ts.append(-R @ C)
    dist = torch.tensor([[-0.05, 0.01, 0.0, 0.0, 0.0]] * V, dtype=torch.float64)
    return Cameras.create(torch.stack(Ks), torch.stack(Rs), torch.stack(ts), dist,
                          torch.tensor([[1000.0, 1000.0]] * V, dtype=torch.float64))


def _hard_scene(B: int = 4, J: int = 12, seed: int = 0):
    """Cameras, true joints (B, J, 3), detections (B, V, J, 2) with view 0 confidently wrong on joints 0-3, their
    heatmaps and affines (as ``KeypointHeatmaps`` renders them)."""
    g = torch.Generator().manual_seed(seed)
    cams = _mixed_rig()
    V = cams.shape[0]
    X = torch.tensor([-0.3, -0.3, 0.2], dtype=torch.float64) + torch.rand(B, J, 3, generator=g, dtype=torch.float64) * \
        torch.tensor([0.6, 0.6, 1.4], dtype=torch.float64)
    det = cams.project(X.unsqueeze(1).expand(B, V, J, 3)) + 0.5 * torch.randn(B, V, J, 2, generator=g,
                                                                               dtype=torch.float64)
    det[:, 0, :4] += torch.tensor([60.0, -45.0], dtype=torch.float64)
    conf = torch.full((B, V, J), 0.9, dtype=torch.float64)
    lo, hi = det.amin(-2), det.amax(-2)
    boxes = torch.cat([lo - 20, hi + 20], -1)
    A = box_affine(boxes, (64, 64), 1.25)
    hm = keypoints_to_heatmaps(det.float(), conf.float(), A.float(), (64, 64), 2.0)
    return cams, X, det, hm, A.float()


def test_method_registry_and_infer_choices_agree():
    assert set(INFER_METHODS) == {"auto", *METHODS}
    for name, m in METHODS.items():
        assert m.triangulator in TRIANGULATORS, name
    assert METHODS["adafuse+ransac"].fusion == "adafuse" and METHODS["adafuse+ransac"].triangulator == "ransac"
    assert METHODS["pose2sim"].triangulator == "exclusion" and METHODS["dlt"].view_weights == "confidence"


def test_robust_stage_after_fusion_leaves_a_confident_wrong_view_out():
    cams, X, det, hm, A = _hard_scene()
    cfg = EngineConfig(ransac_threshold_px=15.0)
    out = reconstruct_methods(["scorefuse", "scorefuse+ransac", "pose2sim", "dlt"], hm, A, cams, config=cfg,
                              detections=det)
    err = {k: float((r.points - X).norm(dim=-1)[:, :4].mean()) for k, r in out.items()}
    # ScoreFuse pulls the wrong view's joints toward the others' epipolar lines (~16 px off, not 75) but the DLT
    # still trusts them; the consensus stage after it leaves some out and weighs the rest against the others
    assert out["scorefuse"].used[:, 0, :4].all() and not out["scorefuse+ransac"].used[:, 0, :4].all()
    assert not out["pose2sim"].used[:, 0, :4].any()
    assert out["dlt"].used[:, 0, :4].all()  # the plain DLT keeps it
    assert err["scorefuse+ransac"] < 0.5 * err["scorefuse"] and err["pose2sim"] < 0.5 * err["dlt"]
    # dlt triangulates the detections themselves with the confidence weights
    ref = triangulate(cams, det, out["dlt"].view_weights)
    torch.testing.assert_close(out["dlt"].points, ref.points.to(torch.float64), atol=1e-9, rtol=0)


def test_refine_option_refines_in_pixels_over_the_views_used():
    cams, X, det, hm, A = _hard_scene(seed=1)
    base = reconstruct("ransac", hm, A, cams, config=EngineConfig(ransac_threshold_px=15.0))
    ref_cfg = EngineConfig(ransac_threshold_px=15.0, refine=True, refine_loss="squared")
    refined = reconstruct("ransac", hm, A, cams, config=ref_cfg)
    w = base.view_weights * base.used.to(torch.float64)
    expect = refine_points(cams, base.joints_2d, w, base.points, loss="squared", iterations=ref_cfg.refine_iterations)
    torch.testing.assert_close(refined.points, expect.points, atol=1e-9, rtol=0)
    assert torch.equal(refined.used, base.used)


def test_bad_engine_settings_are_refused():
    cams, X, det, hm, A = _hard_scene(B=1, J=3)
    with pytest.raises(AdafuseError, match="refine_loss"):
        reconstruct("nofuse", hm, A, cams, config=EngineConfig(refine=True, refine_loss="l1"))
    with pytest.raises(AdafuseError, match="exclusion_threshold_px"):
        reconstruct("pose2sim", hm, A, cams, config=EngineConfig(exclusion_threshold_px=0.0))
    with pytest.raises(AdafuseError, match="weight network"):
        reconstruct("adafuse+ransac", hm, A, cams)


def test_swaps_undone_before_fusion_and_reported():
    cams, X, det, hm, A = _hard_scene(seed=2, J=6)
    names = ("lknee", "rknee", "left_hip", "right_hip", "LWrist", "RWrist")
    # joints 0/1 are 0.3 m apart in x: make them so, then swap view 2's pair in every frame
    X[:, 1] = X[:, 0] + torch.tensor([0.3, 0.1, 0.0], dtype=X.dtype)
    det = cams.project(X.unsqueeze(1).expand(*det.shape[:-1], 3))
    wrong = det.clone()
    wrong[:, 2, [0, 1]] = det[:, 2, [1, 0]]
    conf = torch.full(det.shape[:-1], 0.9)
    hm = keypoints_to_heatmaps(wrong.float(), conf, A, (64, 64), 2.0)
    plain = reconstruct("scorefuse", hm, A, cams, detections=wrong)
    cfg = EngineConfig(swaps=True)
    fixed = reconstruct("scorefuse", hm, A, cams, config=cfg, detections=wrong, joint_names=names)
    assert plain.swapped is None and fixed.swapped[:, 2, :2].all() and fixed.swapped.sum() == 2 * len(X)
    e_plain = (plain.points[:, :2] - X[:, :2]).norm(dim=-1).mean()
    e_fixed = (fixed.points[:, :2] - X[:, :2]).norm(dim=-1).mean()
    assert e_fixed < 0.5 * e_plain
    with pytest.raises(AdafuseError, match="swaps need the names"):
        reconstruct("scorefuse", hm, A, cams, config=cfg)
