import json

import numpy as np
import pytest

from adafuse.config.infer import FilterConfig, InferConfig
from adafuse.errors import AdafuseError


from adafuse.infer.pipeline import InferenceInputs, run_inference  # noqa: E402
from adafuse.infer.sources import match_cameras  # noqa: E402

from infer_rig import build_rig  # noqa: E402


def _map3d(world):
    """Our 15 joints in 3D: the keypoint mapping applied to the world points (derived joints = 3D means)."""
    from adafuse.io.keypoints import mapping_matrix

    return np.einsum("jk,tkc->tjc", mapping_matrix("BODY_25B"), world)


def small_config(**kw):
    base = dict(method="scorefuse", fps=30.0, overlays=1, plot=True, batch_size=4)
    base.update(kw)
    return InferConfig(**base)


@pytest.mark.parametrize("method,joints", [("nofuse", "input"), ("scorefuse", "input"), ("ransac", "input"),
                                          ("scorefuse", "occlusion_person")])
def test_keypoints_mode_recovers_the_pose(tmp_path, method, joints):
    rig = build_rig(tmp_path, frames=6)
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", [rig.pose_dir]),
                        small_config(method=method, joints=joints), progress=False, log=lambda m: None)
    # every BODY_25B keypoint by default, the paper's 15 joints on request
    gt = rig.world if joints == "input" else _map3d(rig.world)
    assert res.joint_names[0] == ("Nose" if joints == "input" else "root")
    err = np.linalg.norm(res.joints - gt, axis=-1)
    assert res.valid.all()
    assert np.median(err) < 0.01 and err.max() < 0.03, err.max()
    assert res.used[:, 0].all()  # the distractor in camera 1 was not chosen, so camera 1 is used
    assert res.n_views.min() >= 3
    assert res.camera_names == ["cam_01", "cam_02", "cam_03", "cam_04"]
    # small reprojection error against the input detections in every camera
    for cam in res.summary["cameras"].values():
        assert cam["median_px_to_input"] < 3.0


def test_outputs_and_summary(tmp_path):
    rig = build_rig(tmp_path, frames=8)
    out = tmp_path / "out"
    cfg = small_config(filter=FilterConfig(type="butterworth", cutoff_hz=5.0))
    res = run_inference(InferenceInputs(rig.calib, out, [rig.pose_dir]), cfg, progress=False, log=lambda m: None)
    for name in ("joints3d.json", "joints3d.npz", "joints3d.trc", "joints3d.c3d", "summary.json", "plot3d.png"):
        assert (out / name).stat().st_size > 0, name
    assert len(list((out / "overlays").glob("*.jpg"))) == 4  # one frame, four cameras
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["cameras"]) == {"cam_01", "cam_02", "cam_03", "cam_04"}
    assert summary["frames"] == 8 and summary["joints"]["RKnee"]["mean_cameras"] == 4
    for key in ("timing_s", "timing_cpu_s"):  # where the time went, wall and CPU, each stage measured
        assert set(summary[key]) == {"sources", "frames", "finish"} and all(v >= 0 for v in summary[key].values())
    assert summary["frames_per_s"] == pytest.approx(8 / summary["timing_s"]["frames"], rel=0.05, abs=0.2)
    assert summary["frames_per_cpu_s"] == pytest.approx(8 / summary["timing_cpu_s"]["frames"], rel=0.05, abs=0.2)
    with np.load(out / "joints3d.npz") as z:
        np.testing.assert_allclose(z["joints_raw"], res.joints_raw)
        assert z["joints"].shape == (8, 25, 3) and list(z["camera_names"]) == res.camera_names
    doc = json.loads((out / "joints3d.json").read_text())
    assert len(doc["frames"]) == 8 and doc["joint_names"][0] == "Nose" and "RHeel" in doc["joint_names"]
    # every BODY_25B keypoint reaches OpenSim's inputs: Pose2Sim's 21 markers first, in its order (what its
    # OpenSim model uses), then the eyes and ears under the skeleton's own names
    from adafuse.io.markers import marker_names

    trc = (out / "joints3d.trc").read_text().splitlines()
    labels_trc = [x for x in trc[3].split("\t")[2:] if x]
    assert labels_trc[:21] == marker_names("BODY_25B") and sorted(labels_trc) == sorted(res.joint_names)
    import c3d

    with open(out / "joints3d.c3d", "rb") as f:
        reader = c3d.Reader(f)
        labels = [x.strip() for x in reader.point_labels]
        n = sum(1 for _ in reader.read_frames())
    assert labels == labels_trc and len(labels) == 25 and n == 8


@pytest.mark.parametrize("kind", ["butterworth", "kalman"])
def test_filter_never_mixes_independent_poses(tmp_path, kind):
    # frames that are not a sequence (each pose elsewhere): the filter must leave them alone and say so, not smooth
    # them into one another (which was ~0.5 m wrong)
    rig = build_rig(tmp_path, frames=24, distractor_view=None, independent=True)
    msgs = []
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", [rig.pose_dir]),
                        small_config(method="dlt", overlays=0, plot=False, filter=FilterConfig(type=kind)),
                        progress=False, log=msgs.append)
    assert np.linalg.norm(res.joints - rig.world, axis=-1).max() < 0.03
    np.testing.assert_allclose(res.joints, res.joints_raw, atol=1e-6)  # (nm: a 2-frame Kalman piece)
    line = [m for m in msgs if m.startswith(f"filter {kind}")]
    assert len(line) == 1 and "break(s)" in line[0] and "stay unfiltered" in line[0], msgs
    info = res.summary["filter"]
    assert info["type"] == kind and info["pieces"] == len(info["breaks"]) + 1 > 10
    assert {b["reason"] for b in info["breaks"]} == {"jump"} and info["unfiltered_frames"] > 12


def test_missing_camera_frames_are_reported_and_skipped(tmp_path):
    rig = build_rig(tmp_path, frames=6, dropout=(2, 1, 3))
    msgs = []
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", [rig.pose_dir]), small_config(overlays=0),
                        progress=False, log=msgs.append)
    assert any("cam_03" in m and "no person" in m for m in msgs)
    assert not res.used[1:4, 2].any() and res.used[0, 2].all()
    assert res.valid.all()  # three cameras are still enough
    gt = rig.world
    assert np.linalg.norm(res.joints - gt, axis=-1).max() < 0.03


def test_numpy_keypoints_and_frame_range(tmp_path):
    rig = build_rig(tmp_path, frames=6, distractor_view=None)
    np.save(tmp_path / "kp.npy", rig.keypoints)
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", [tmp_path / "kp.npy"]),
                        small_config(method="nofuse", frames=(2, 4), overlays=0, plot=False, skeleton="BODY_25B"),
                        progress=False, log=lambda m: None)
    assert res.frames == [2, 3, 4]
    assert np.linalg.norm(res.joints - rig.world[2:5], axis=-1).max() < 0.03


def test_match_cameras():
    assert match_cameras(["cam_01", "cam_02"], ["cam02_json", "cam01_json"]) == ([1, 0], "by camera number")
    assert match_cameras(["a", "b"], ["b", "a"]) == ([1, 0], "by name")
    # never by sorted order (view_a..view_d against cam_1..cam_4 were paired alphabetically, 1.3 m off)
    with pytest.raises(AdafuseError, match="--cameras x=left,y=right"):
        match_cameras(["left", "right"], ["x", "y"])
    assert match_cameras(["left", "right"], ["x", "y"], {"x": "right", "y": "left"}) == ([1, 0], "by mapping")
    with pytest.raises(AdafuseError, match="cannot tell"):
        match_cameras(["a", "b", "c"], ["x", "y"])


def test_bad_inputs(tmp_path):
    rig = build_rig(tmp_path, frames=2)
    with pytest.raises(AdafuseError, match="method"):
        run_inference(InferenceInputs(rig.calib, tmp_path / "o", [rig.pose_dir]), small_config(method="magic"),
                      progress=False, log=lambda m: None)
    with pytest.raises(AdafuseError, match="not found"):
        run_inference(InferenceInputs(rig.calib, tmp_path / "o", [tmp_path / "nope"]), small_config(),
                      progress=False, log=lambda m: None)


def test_largest_person_rule_is_fooled_by_the_distractor(tmp_path):
    rig = build_rig(tmp_path, frames=3)
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", [rig.pose_dir]),
                        small_config(method="nofuse", person="largest", overlays=0, plot=False),
                        progress=False, log=lambda m: None)
    # camera 1's larger detection is the other person: far from where the triangulated joints project
    assert np.nanmedian(res.reprojection_error_input[:, 0]) > 50
    assert np.nanmedian(res.reprojection_error_input[:, 1:]) < np.nanmedian(res.reprojection_error_input[:, 0])


def test_config_file(tmp_path):
    from adafuse.config.base import load_config
    from adafuse.errors import ConfigError

    p = tmp_path / "infer.toml"
    p.write_text('method = "ransac"\nheatmap_size = [48, 48]\nframes = [0, 3]\n[filter]\ntype = "butterworth"\n'
                 "cutoff_hz = 4.0\n")
    cfg = load_config(p, InferConfig)
    assert cfg.method == "ransac" and cfg.heatmap_size == (48, 48) and cfg.frames == (0, 3)
    assert cfg.filter.type == "butterworth" and cfg.filter.cutoff_hz == 4.0 and cfg.filter.order == 4
    p.write_text("metod = 'ransac'\n")
    with pytest.raises(ConfigError, match="metod"):
        load_config(p, InferConfig)


def test_an_unreadable_camera_is_left_out(tmp_path):
    rig = build_rig(tmp_path, frames=3)
    folders = sorted(rig.pose_dir.iterdir())
    for f in folders[3].glob("cam*.json"):
        f.unlink()  # camera 4 has only Pose2Sim's empty del_ file left
    msgs = []
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", folders), small_config(overlays=0, plot=False),
                        progress=False, log=msgs.append)
    assert res.camera_names == ["cam_01", "cam_02", "cam_03"]
    assert any("cam04_json" in m and "left out" in m for m in msgs)
    assert any("cam_04" in m and "no input" in m for m in msgs)
    assert np.linalg.norm(res.joints - rig.world[:3], axis=-1).max() < 0.03


def test_adafuse_with_a_weight_net_checkpoint(tmp_path):
    """The adafuse path end to end with an untrained (seeded) weight net saved as `adafuse train fusion` does."""
    import torch

    from adafuse.config.base import config_to_dict
    from adafuse.config.fusion import FusionConfig
    from adafuse.fusion import WeightNet
    from adafuse.io.checkpoint import save_atomic

    torch.manual_seed(0)
    fcfg = FusionConfig()
    net = WeightNet(fcfg.weightnet)
    ckpt = save_atomic({"kind": "adafuse-weight-net", "mode": "full", "weight_net": net.state_dict(),
                        "fusion_config": config_to_dict(fcfg), "seed": 0}, tmp_path / "weight_net.pt")
    rig = build_rig(tmp_path, frames=2)
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", [rig.pose_dir]),
                        small_config(method="adafuse", weights=str(ckpt), overlays=0, plot=False),
                        progress=False, log=lambda m: None)
    assert res.method == "adafuse" and res.valid.all()
    # with exact, consistent detections every weighting gives nearly the same 3D joints
    assert np.linalg.norm(res.joints - rig.world[:2], axis=-1).max() < 0.03
    with pytest.raises(AdafuseError, match="not found"):
        run_inference(InferenceInputs(rig.calib, tmp_path / "out", [rig.pose_dir]),
                      small_config(method="adafuse", weights=str(tmp_path / "none.pt")),
                      progress=False, log=lambda m: None)


def test_boxes_from_projection_contain_the_pose_with_room_to_move():
    import torch

    from adafuse.fusion.synthetic import circle_rig
    from adafuse.infer.persons import boxes_from_projection

    cams = circle_rig(1, 4, seed=3)[0][0]
    X = torch.randn(15, 3, generator=torch.Generator().manual_seed(0), dtype=cams.dtype) * 0.3
    box = boxes_from_projection(cams, X)
    uv = cams.project(X.expand(4, -1, -1))
    w = uv[..., 0].amax(-1) - uv[..., 0].amin(-1)
    h = uv[..., 1].amax(-1) - uv[..., 1].amin(-1)
    margin = 0.3 * torch.maximum(w, h)
    assert torch.all(box[:, 0] <= uv[..., 0].amin(-1) - margin + 1e-6)
    assert torch.all(box[:, 2] >= uv[..., 0].amax(-1) + margin - 1e-6)
    assert torch.all(box[:, 1] < uv[..., 1].amin(-1) - margin)  # the head margin on top of it
    nan = boxes_from_projection(cams, torch.full_like(X, float("nan")))
    assert torch.isnan(nan).all()


@pytest.mark.parametrize("method,rule", [("scorefuse", "usable"), ("heuristicfuse", "confidence"), ("ransac", "usable")])
def test_infer_and_evaluate_give_identical_joints(tmp_path, method, rule):
    """The figures `adafuse evaluate` reports come from the code `adafuse infer` runs: on the same heatmaps and
    settings the two give the same 3D joints (checked through evaluate's own error: its ground truth is infer's
    output, so every error is zero)."""
    import torch

    from adafuse.config.train import EvalConfig
    from adafuse.eval.evaluate import evaluate_methods
    from adafuse.infer.persons import detection_boxes
    from adafuse.models.base import Frames
    from adafuse.models.cache import FrameCache
    from adafuse.models.keypoints import KeypointHeatmaps

    rig = build_rig(tmp_path, frames=5, distractor_view=None)
    np.save(tmp_path / "kp.npy", rig.keypoints)
    cfg = small_config(method=method, triangulation_weights=rule, overlays=0, plot=False, skeleton="BODY_25B",
                       ransac_threshold_px=15.0, batch_size=2)
    res = run_inference(InferenceInputs(rig.calib, tmp_path / "out", [tmp_path / "kp.npy"]), cfg, progress=False,
                        log=lambda m: None)
    # the heatmaps infer made: the chosen detections rendered by the keypoint backbone
    cams = rig.cams
    box, _ = detection_boxes(res.detections, cams.size.float())
    kp = torch.from_numpy(res.detections).float()
    hm = KeypointHeatmaps(tuple(res.joint_names), cfg.heatmap_size, cfg.sigma, cfg.box_padding).from_frames(
        Frames(box, keypoints=kp))
    T, V, J = kp.shape[:3]
    rep = lambda x: x.unsqueeze(0).expand(T, *x.shape)  # noqa: E731
    data = {"heatmaps": hm.heatmaps, "affine": hm.affine, "joints_world": torch.from_numpy(res.joints_raw),
            "joints_2d": kp[..., :2], "in_image": torch.ones(T, V, J, dtype=torch.bool),
            "occluded": torch.zeros(T, V, J, dtype=torch.bool), "box": box, "K": rep(cams.K), "R": rep(cams.R),
            "t": rep(cams.t), "dist": rep(cams.dist), "size": rep(cams.size), "frame": torch.arange(T)}
    ecfg = EvalConfig(view_weights=rule, ransac_threshold_px=15.0, batch_size=3, methods=(method,))
    acc = evaluate_methods(FrameCache(data), None, None, ecfg, progress=False)[method]
    assert torch.equal(acc.get("valid"), torch.from_numpy(res.valid))
    err = acc.get("err")[acc.get("valid")]
    assert err.numel() == T * J and float(err.max()) < 1e-6, float(err.max())
