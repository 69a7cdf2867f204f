import zipfile

import pytest

from adafuse.errors import AdafuseError
from adafuse.models import demo_data
from adafuse.infer import sources


def fake_wheel(path, requirement):
    with zipfile.ZipFile(path, "w") as zf:
        if requirement == "pose2sim==0.8.4":
            for c in demo_data.CAMERAS:
                for f in range(3):
                    zf.writestr(f"Pose2Sim/S01_Demo_SingleTrial/pose/{c}_json/{c}.{f:04d}.json", '{"people": []}')
                zf.writestr(f"Pose2Sim/S01_Demo_SingleTrial/pose/{c}_json/del_000000_0.json", "")
            zf.writestr("Pose2Sim/S01_Demo_SingleTrial/calibration/Calib.qca.txt", "<calibration/>")
            zf.writestr("Pose2Sim/S01_Demo_SingleTrial/Config.toml", "not wanted")
            trial = "Pose2Sim/S00_Demo_BatchSession/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2"
            for c in demo_data.CAMERAS:
                zf.writestr(f"{trial}/pose/{c}_json/{c}.0000.json", '{"people": [{"pose_keypoints_2d": []}]}')
            zf.writestr("Pose2Sim/S00_Demo_BatchSession/S00_Calibration/Calib.qca.txt", "<multi/>")
        elif requirement == "pose2sim==0.10.49":
            for c in demo_data.CAMERAS:
                zf.writestr(f"Pose2Sim/Demo_SinglePerson/videos/{c}.mp4", b"video")
        else:
            zf.writestr("Pose2Sim/Demo/opensim/Balancing_for_IK.trc", "trc")
    return path


def test_fetch_layout_and_resume(tmp_path, monkeypatch):
    calls = []

    def download(requirement, dest):
        calls.append(requirement)
        dest.mkdir(parents=True)
        return fake_wheel(dest / "p.whl", requirement)

    monkeypatch.setattr(demo_data, "_download", download)
    root = demo_data.fetch_pose2sim_demo(tmp_path, log=lambda m: None)
    assert root == tmp_path / "pose2sim-demo"
    p = demo_data.demo_paths(root)
    assert p["calib"].read_text() == "<calibration/>"
    assert sorted(f.name for f in (p["pose"] / "cam03_json").iterdir()) == [f"cam03.{f:04d}.json" for f in range(3)]
    assert all(v.read_bytes() == b"video" for v in p["videos"])
    assert p["reference"].read_text() == "trc"
    assert not (root / "Config.toml").exists() and (root / "SOURCE.txt").is_file()
    assert p["multiperson_calib"].read_text() == "<multi/>"
    assert sorted(f.name for f in (p["multiperson_pose"] / "cam02_json").iterdir()) == ["cam02.0000.json"]
    assert len(calls) == 3 and len(set(calls)) == 3  # one download per wheel, though two parts share one
    demo_data.fetch_pose2sim_demo(tmp_path, log=lambda m: None)  # everything present: nothing downloaded
    assert len(calls) == 3
    assert [f for f in root.iterdir() if f.name.startswith(".fetch-")] == []


def test_unknown_part(tmp_path):
    with pytest.raises(AdafuseError, match="unknown demo part"):
        demo_data.fetch_pose2sim_demo(tmp_path, parts=["everything"])


def test_demo_inputs(tmp_path, monkeypatch):
    monkeypatch.setattr(demo_data, "_download", lambda req, dest: (dest.mkdir(parents=True), fake_wheel(dest / "p.whl", req))[1])
    with pytest.raises(AdafuseError, match="adafuse models fetch pose2sim-demo"):
        sources.demo_inputs(tmp_path / "out", root=tmp_path / "pose2sim-demo")
    root = demo_data.fetch_pose2sim_demo(tmp_path, log=lambda m: None)
    k = sources.demo_inputs(tmp_path / "out", "keypoints", root)
    assert list(k.keypoints) == [root / "pose"] and len(k.videos) == 4
    v = sources.demo_inputs(tmp_path / "out", "videos", root)
    assert not v.keypoints and len(v.videos) == 4
