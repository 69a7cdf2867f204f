import json
from pathlib import Path

from adafuse.cli import main
from adafuse.io.calibration import load_calibration

QCA = Path(__file__).parents[1] / "golden" / "pose2sim_Calib.qca.txt"


def test_calib_convert_and_show(tmp_path, capsys):
    out = tmp_path / "calib.toml"
    assert main(["calib", "convert", str(QCA), str(out)]) == 0
    assert "wrote 4 cameras" in capsys.readouterr().out
    assert load_calibration(out).names == ("cam_01", "cam_02", "cam_03", "cam_04")
    assert main(["calib", "convert", str(out), str(tmp_path / "em")]) == 0
    assert (tmp_path / "em" / "intri.yml").exists() and (tmp_path / "em" / "extri.yml").exists()
    capsys.readouterr()
    assert main(["calib", "show", str(tmp_path / "em"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["names"] == ["cam_01", "cam_02", "cam_03", "cam_04"] and len(data["K"]) == 4
    assert main(["calib", "show", str(QCA)]) == 0
    assert "4 cameras" in capsys.readouterr().out


def test_calib_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[cam_1]\nname = 'x'\n")
    assert main(["calib", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.toml" in err and "'matrix'" in err
