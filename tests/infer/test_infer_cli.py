import json

import pytest

from adafuse.cli import main


from infer_rig import build_rig  # noqa: E402


def test_infer_cli_json(tmp_path, capsys):
    rig = build_rig(tmp_path, frames=4)
    out = tmp_path / "out"
    rc = main(["infer", "--calib", str(rig.calib), "--keypoints", str(rig.pose_dir), "--out", str(out),
               "--method", "scorefuse", "--fps", "60", "--overlays", "0", "--no-plot", "--json",
               "--filter", "butterworth"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 4 and summary["method"] == "scorefuse"
    assert summary["config"]["filter"]["type"] == "butterworth"
    assert (out / "joints3d.trc").is_file() and not (out / "plot3d.png").exists()


def test_infer_cli_errors_are_one_line(tmp_path, capsys):
    rig = build_rig(tmp_path, frames=2)
    rc = main(["infer", "--calib", str(rig.calib), "--keypoints", str(tmp_path / "missing"), "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]


def test_infer_help(capsys):
    with pytest.raises(SystemExit):
        main(["infer", "--help"])
    assert "--keypoints" in capsys.readouterr().out


def test_infer_cli_new_methods_and_refine(tmp_path, capsys):
    rig = build_rig(tmp_path, frames=3)
    for method in ("pose2sim", "dlt", "scorefuse+ransac"):
        out = tmp_path / method
        rc = main(["infer", "--calib", str(rig.calib), "--keypoints", str(rig.pose_dir), "--out", str(out),
                   "--method", method, "--refine", "--swaps", "--fps", "60", "--overlays", "0", "--no-plot", "--json"])
        assert rc == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["method"] == method and summary["config"]["refine"] is True
        assert summary["left_right_swaps"]["joints_tested"] > 0
        assert (out / "joints3d.trc").is_file()


def test_infer_help_lists_the_new_methods(capsys):
    with pytest.raises(SystemExit):
        main(["infer", "--help"])
    text = capsys.readouterr().out
    assert "--refine" in text and "--swaps" in text and "adafuse+ransac" in text and "pose2sim" in text
