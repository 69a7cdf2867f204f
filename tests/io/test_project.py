"""Pose2Sim trial and session folders (issue 13: a trial folder was "no OpenPose .json files")."""

import json

import pytest

from adafuse.errors import AdafuseError
from adafuse.io.project import find_project, find_trials, is_trial


def _trial(root, cams=("cam01_json", "cam02_json"), frames=3, pose="pose"):
    for c in cams:
        d = root / pose / c
        d.mkdir(parents=True)
        for f in range(frames):
            (d / f"{c[:5]}.{f:04d}.json").write_text(json.dumps({"people": []}))
        (d / "del_000000_0.json").write_text("")
        (d / f"{c[:5]}.0001.json.old").write_text("")
    return root


def test_single_trial_with_its_calibration(tmp_path):
    t = _trial(tmp_path / "S01_Demo_SingleTrial", cams=("cam02_json", "cam10_json", "cam01_json"))
    (t / "calibration").mkdir()
    (t / "calibration" / "Calib.qca.txt").write_text("x")
    (t / "videos").mkdir()
    for c in ("cam10.mp4", "cam1.mp4", "cam2.mp4", "notes.txt"):
        (t / "videos" / c).write_text("")
    p = find_project(t)
    assert p.calibration == t / "calibration" / "Calib.qca.txt"
    assert [k.name for k in p.keypoints] == ["cam01_json", "cam02_json", "cam10_json"]  # natural order
    assert [v.name for v in p.videos] == ["cam1.mp4", "cam2.mp4", "cam10.mp4"]
    assert p.trial_name == "S01_Demo_SingleTrial" and is_trial(t)


def test_batch_session_finds_every_trial_and_the_shared_calibration(tmp_path):
    s = tmp_path / "S00_Demo_BatchSession"
    (s / "S00_Calibration").mkdir(parents=True)
    (s / "S00_Calibration" / "Calib.qca.txt").write_text("x")
    (s / "S00_Calibration" / "Calib_qualisys_multi.test").write_text("x")
    for part, trials in (("S00_P00_SingleParticipant", ("S00_P00_T00_StaticTrial", "S00_P00_T01_BalancingTrial")),
                         ("S00_P01_MultiParticipants", ("S00_P01_T00_Static", "S00_P01_T02_Participants1-2"))):
        for t in trials:
            _trial(s / part / t)
        (s / part / f"{part[:7]}_OpenSim").mkdir()
    trials = find_trials(s)
    assert [t.trial_name for t in trials] == ["S00_P00_T00_StaticTrial", "S00_P00_T01_BalancingTrial",
                                              "S00_P01_T00_Static", "S00_P01_T02_Participants1-2"]
    assert {t.calibration for t in trials} == {s / "S00_Calibration" / "Calib.qca.txt"}
    with pytest.raises(AdafuseError, match="session of 4 trials"):
        find_project(s)


def test_toml_calibration_preferred_and_pose_2d(tmp_path):
    t = _trial(tmp_path / "T", pose="pose-2d")
    (t / "calibration").mkdir()
    (t / "calibration" / "Calib.qca.txt").write_text("x")
    (t / "calibration" / "Calib_qualisys.toml").write_text("x")
    assert find_project(t).calibration.name == "Calib_qualisys.toml"


def test_two_calibrations_of_one_kind_are_refused(tmp_path):
    t = _trial(tmp_path / "T")
    (t / "calibration").mkdir()
    for n in ("a.toml", "b.toml"):
        (t / "calibration" / n).write_text("x")
    with pytest.raises(AdafuseError, match="several calibration files"):
        find_project(t)


def test_no_calibration_and_no_trial(tmp_path):
    t = _trial(tmp_path / "session" / "participant" / "T")  # the search looks two levels up, not further
    with pytest.raises(AdafuseError, match="no calibration found.*give --calib"):
        find_project(t)
    (tmp_path / "empty" / "pose").mkdir(parents=True)
    with pytest.raises(AdafuseError, match="not a Pose2Sim trial or session"):
        find_trials(tmp_path / "empty")
    with pytest.raises(AdafuseError, match="not found"):
        find_trials(tmp_path / "missing")
