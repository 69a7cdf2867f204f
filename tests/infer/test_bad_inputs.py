"""``adafuse infer``'s bad-input table (issue 13): every case exits 2 with one line naming the problem, no
traceback, nothing written; the cases that used to give silent wrong numbers come first. The inputs are the small
synthetic rig of infer_rig.py (4 cameras, BODY_25B, OpenPose JSON, a Pose2Sim TOML)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from adafuse.cli import main as cli_main

from infer_rig import build_rig  # noqa: E402

FAST = ["--method", "nofuse", "--fps", "30", "--overlays", "0", "--no-plot", "--quiet"]


def refused(capsys, argv, match: str) -> str:
    rc = cli_main(["infer", *[str(a) for a in argv]])
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert rc == 2, (rc, err[-500:])
    assert "Traceback" not in err, err
    last = err.splitlines()[-1]
    assert last.startswith("adafuse infer: error: "), err
    assert match in last, last
    return last


def ran(capsys, argv) -> dict:
    rc = cli_main(["infer", *[str(a) for a in argv], "--json"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err[-800:]
    return json.loads(cap.out)


def nothing_written(out) -> None:
    assert not out.exists() or not any(out.glob("joints3d.*")), list(out.iterdir())


@pytest.fixture
def rig2(tmp_path):
    return build_rig(tmp_path, frames=4)


def base(rig, out):
    return ["--calib", rig.calib, "--keypoints", rig.pose_dir, "--out", out, *FAST]


# ---- frame numbers: a stray or duplicated file shifted a camera by one frame (3D 8-35 mm off, exit 0) -------------

@pytest.mark.parametrize("name", ["cam01_keypoints.json", "cam01.0003b.json", "cam01.3.json", "cam01.0002 (1).json"])
def test_unclear_frame_numbers(rig2, tmp_path, capsys, name):
    d = rig2.pose_dir / "cam01_json"
    shutil.copy(d / "cam01.0002.json", d / name)
    out = tmp_path / "out"
    msg = refused(capsys, base(rig2, out), name)
    assert "cam01_json" in msg
    nothing_written(out)


def test_empty_person_entry_keeps_the_camera(rig2, tmp_path, capsys):
    """Pose2Sim's multi-person demo: one empty entry dropped all 100 frames of cam01 with a wrong message."""
    for f in sorted((rig2.pose_dir / "cam02_json").glob("cam02.*.json"))[:2]:
        doc = json.loads(f.read_text())
        doc["people"].insert(0, {"pose_keypoints_2d": []})
        f.write_text(json.dumps(doc))
    s = ran(capsys, base(rig2, tmp_path / "out"))
    assert s["cameras"]["cam_02"]["frames_used"] == 4 and s["joints_valid_fraction"] == 1.0


# ---- camera matching: unnumbered folders were paired by sorted order (1.3 m off, joints_valid_fraction 1.0) -------

def _rename_views(rig, order=("view_d", "view_c", "view_b", "view_a")):
    for i, new in enumerate(order):
        (rig.pose_dir / f"cam{i + 1:02d}_json").rename(rig.pose_dir / new)
    return order


def test_unnumbered_camera_folders_are_refused(rig2, tmp_path, capsys):
    _rename_views(rig2)
    out = tmp_path / "out"
    refused(capsys, base(rig2, out), "--cameras")
    nothing_written(out)


def test_explicit_camera_mapping(rig2, tmp_path, capsys):
    order = _rename_views(rig2)
    mapping = ",".join(f"{v}=cam_{i + 1:02d}" for i, v in enumerate(order))
    ran(capsys, [*base(rig2, tmp_path / "out"), "--cameras", mapping])
    with np.load(tmp_path / "out" / "joints3d.npz") as z:
        err = np.linalg.norm(z["joints_raw"] - rig2.world, axis=-1)
    assert np.nanmax(err) < 0.03


@pytest.mark.parametrize("mapping, match", [
    ("view_a", "not INPUT=CAMERA"), ("view_a=cam_01", "gives no camera for input"),
    ("view_a=cam_01,view_b=cam_01,view_c=cam_03,view_d=cam_04", "two inputs to one calibrated camera"),
    ("view_a=cam_09,view_b=cam_02,view_c=cam_03,view_d=cam_04", "calibration lacks"),
])
def test_bad_camera_mapping(rig2, tmp_path, capsys, mapping, match):
    _rename_views(rig2)
    refused(capsys, [*base(rig2, tmp_path / "out"), "--cameras", mapping], match)


# ---- settings: range-checked, types too ----------------------------------------------------------------------------

@pytest.mark.parametrize("flags, match", [
    (["--batch-size", "-1"], "batch_size must be >= 1"),  # wrote all-NaN outputs, exit 0
    (["--batch-size", "0"], "batch_size must be >= 1"),  # crashed
    (["--fps", "-30"], "fps must be > 0"),  # wrote DataRate -30
    (["--fps", "0"], "fps must be > 0"),
    (["--filter", "butterworth", "--cutoff", "40"], "cutoff_hz must be > 0 and below half the frame rate"),
    (["--filter", "butterworth", "--cutoff", "0"], "cutoff_hz must be > 0"),
    (["--interp-gap", "-1"], "interp_max_gap must be >= 0"),
    (["--min-confidence", "2"], "min_confidence must be <= 1"),
    (["--min-confidence", "-0.5"], "min_confidence must be >= 0"),
    (["--heatmap-size", "0"], "heatmap_size must be >= 8"),
    (["--overlays", "-1"], "overlays must be >= 0"),
    (["--ransac-threshold", "0"], "ransac_threshold_px must be > 0"),
    (["--ransac-threshold", "nan"], "ransac_threshold_px must be finite"),
    (["--frames", "5", "2"], "first <= last"),
    (["--frames", "50", "60"], "holds none of the input's frames 0..3"),
    (["--seed", "-1"], "seed must be >= 0"),
    (["--detector-every", "-2"], "detector_every must be >= 0"),
    (["--skeleton", "BODY_99"], "BODY_99"),
    (["--device", "gpu"], "not a torch device"),
])
def test_bad_settings(rig2, tmp_path, capsys, flags, match):
    out = tmp_path / "out"
    refused(capsys, [*base(rig2, out), *flags], match)
    nothing_written(out)


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_cuda_without_cuda(rig2, tmp_path, capsys):
    refused(capsys, [*base(rig2, tmp_path / "out"), "--device", "cuda"], "CUDA is not available")
    nothing_written(tmp_path / "out")


@pytest.mark.parametrize("text, match", [
    ('min_confidence = "0.3"\n', "min_confidence: expected a number"),
    ("[filter]\norder = 3\ntype = \"butterworth\"\n", "order must be even"),
    ("batch_size = 2.5\n", "batch_size: expected int"),
    ("fps = inf\n", "fps must be finite"),
])
def test_bad_config_file(rig2, tmp_path, capsys, text, match):
    conf = tmp_path / "infer.toml"
    conf.write_text(text)
    refused(capsys, ["--calib", rig2.calib, "--keypoints", rig2.pose_dir, "--out", tmp_path / "out",
                     "--config", conf, "--quiet", "--overlays", "0"], match)


@pytest.mark.parametrize("content, match", [
    (b"not a checkpoint at all", "not a readable torch checkpoint"),
    (None, "not a weight-net checkpoint"),
])
def test_bad_weights(rig2, tmp_path, capsys, content, match):
    p = tmp_path / "w.pt"
    if content is None:
        torch.save({"kind": "something else", "x": torch.zeros(2)}, p)
    else:
        p.write_bytes(content)
    out = tmp_path / "out"
    refused(capsys, ["--calib", rig2.calib, "--keypoints", rig2.pose_dir, "--out", out, "--method", "adafuse",
                     "--weights", p, "--quiet", "--overlays", "0", "--no-plot"], match)
    nothing_written(out)


def test_missing_weights(rig2, tmp_path, capsys):
    refused(capsys, [*base(rig2, tmp_path / "out"), "--weights", tmp_path / "none.pt"], "not found")


# ---- --out ---------------------------------------------------------------------------------------------------------

def test_out_inside_an_input_folder(rig2, capsys):
    """The next run read joints3d.json as an OpenPose frame."""
    out = rig2.pose_dir / "cam01_json" / "out"
    refused(capsys, base(rig2, out), "inside the input folder")
    assert not out.exists()


def test_out_is_a_file_or_unwritable(rig2, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    refused(capsys, base(rig2, f), "is a file")
    refused(capsys, base(rig2, f / "out"), "not writable")


def test_out_with_foreign_files_is_refused(rig2, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    refused(capsys, base(rig2, out), "notes.txt")
    assert (out / "notes.txt").read_text() == "mine" and not any(out.glob("joints3d.*"))


def test_second_run_leaves_no_stale_outputs(rig2, tmp_path, capsys):
    """A second run into one --out left the first run's overlays and plot beside the new files."""
    out = tmp_path / "out"
    ran(capsys, ["--calib", rig2.calib, "--keypoints", rig2.pose_dir, "--out", out, "--method", "nofuse",
                 "--overlays", "3", "--quiet"])
    assert (out / "plot3d.png").exists() and len(list((out / "overlays").glob("*.jpg"))) == 12
    ran(capsys, ["--calib", rig2.calib, "--keypoints", rig2.pose_dir, "--out", out, "--method", "nofuse",
                 "--overlays", "1", "--no-plot", "--quiet"])
    assert not (out / "plot3d.png").exists() and len(list((out / "overlays").glob("*.jpg"))) == 4


# ---- calibration ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("old, new, match", [
    ("matrix = [ [ 900.0", "matrix = [ [ -900.0", "focal length (-900, 900) px must be > 0"),
    ("size = [ 1000.0, 1000.0]", "size = [ 0.0, 0.0]", "image size 0x0 must be > 0"),
    ('name = "cam_02"', 'name = "cam_01"', "camera name 'cam_01' is used by several cameras"),
])
def test_bad_calibration(rig2, tmp_path, capsys, old, new, match):
    text = rig2.calib.read_text()
    assert old in text
    rig2.calib.write_text(text.replace(old, new, 1))
    out = tmp_path / "out"
    refused(capsys, base(rig2, out), match)
    nothing_written(out)


# ---- NumPy ---------------------------------------------------------------------------------------------------------

def test_numpy_v_t_k_3_is_refused(rig2, tmp_path, capsys):
    """A (V, T, K, 3) array was read as V frames of T cameras (a misleading skeleton message or a 3.7 KB line)."""
    np.save(tmp_path / "vt.npy", np.swapaxes(rig2.keypoints, 0, 1))  # (4 cameras, 4 frames): ambiguous by shape
    big = np.repeat(rig2.keypoints, 75, axis=0)  # 300 frames
    np.save(tmp_path / "vt300.npy", np.swapaxes(big, 0, 1))
    msg = refused(capsys, ["--calib", rig2.calib, "--keypoints", tmp_path / "vt300.npy", "--out", tmp_path / "o",
                           *FAST], "swapaxes")
    assert len(msg) < 300


def test_numpy_camera_count_must_match(rig2, tmp_path, capsys):
    np.save(tmp_path / "three.npy", np.repeat(rig2.keypoints[:, :3], 2, axis=0))  # 8 frames of 3 cameras
    refused(capsys, ["--calib", rig2.calib, "--keypoints", tmp_path / "three.npy", "--out", tmp_path / "o", *FAST],
            "has 3 cameras but the calibration has 4")


def test_numpy_joint_names_are_used(rig2, tmp_path, capsys):
    from adafuse.io.keypoints import SKELETONS

    names = np.array([f"kp{i}" for i in range(25)])
    np.savez(tmp_path / "k.npz", keypoints=rig2.keypoints, joint_names=names)
    ran(capsys, ["--calib", rig2.calib, "--keypoints", tmp_path / "k.npz", "--out", tmp_path / "o", "--skeleton",
                 "BODY_25B", *FAST])
    doc = json.loads((tmp_path / "o" / "joints3d.json").read_text())
    assert doc["joint_names"] == list(names)
    np.savez(tmp_path / "k2.npz", keypoints=rig2.keypoints, joint_names=np.array(SKELETONS["BODY_25B"]))
    ran(capsys, ["--calib", rig2.calib, "--keypoints", tmp_path / "k2.npz", "--out", tmp_path / "o2", *FAST])
    doc = json.loads((tmp_path / "o2" / "joints3d.json").read_text())
    assert doc["joint_names"] == list(SKELETONS["BODY_25B"])


def test_numpy_layout_is_in_the_help(capsys):
    with pytest.raises(SystemExit):
        cli_main(["infer", "--help"])
    out = capsys.readouterr().out
    assert "(T, V, K, 3)" in out and "joint_names" in out and "--cameras" in out and "--project" in out


# ---- Pose2Sim trial folders --------------------------------------------------------------------------------------

def _as_trial(rig, root):
    trial = root / "S01_Trial"
    (trial / "calibration").mkdir(parents=True)
    shutil.move(str(rig.pose_dir), trial / "pose")
    shutil.move(str(rig.calib), trial / "calibration" / "Calib.toml")
    return trial


def test_pose2sim_trial_folder_is_recognised(rig2, tmp_path, capsys):
    """A trial folder (pose/, calibration/) was "no OpenPose .json files"."""
    trial = _as_trial(rig2, tmp_path / "session")
    s = ran(capsys, ["--keypoints", trial, "--out", tmp_path / "o1", *FAST])
    assert s["frames"] == 4 and set(s["cameras"]) == {"cam_01", "cam_02", "cam_03", "cam_04"}
    s = ran(capsys, ["--project", trial, "--out", tmp_path / "o2", *FAST])
    assert s["joints_valid_fraction"] == 1.0 and "median_px_to_detections" in s


def test_project_without_calibration(rig2, tmp_path, capsys):
    trial = _as_trial(rig2, tmp_path / "a" / "b" / "c")
    shutil.rmtree(trial / "calibration")
    refused(capsys, ["--project", trial, "--out", tmp_path / "o", *FAST], "no calibration found")


def test_calib_needed_for_plain_folders(rig2, tmp_path, capsys):
    refused(capsys, ["--keypoints", rig2.pose_dir / "cam01_json", rig2.pose_dir / "cam02_json", "--out",
                     tmp_path / "o", *FAST], "--calib is needed")
