"""The bad-input table of the command line (issue 13): each case exits 2 with one line naming the problem, no
traceback, and writes nothing wrong. ``adafuse infer``'s cases are in tests/infer/test_bad_inputs.py."""

from __future__ import annotations

import json

import pytest
import torch

from adafuse.cli import main as cli_main
from adafuse.geometry.camera import Cameras
from adafuse.geometry.conversions import rodrigues_to_matrix
from adafuse.io.calibration import cameras_to_official, save_calibration


def refused(capsys, argv: list[str], match: str) -> str:
    """Run ``adafuse argv``: exit 2 and one stderr line ``adafuse CMD: error: ...`` holding ``match``."""
    rc = cli_main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert "Traceback" not in err and "\n" not in err, err
    assert err.startswith(f"adafuse {argv[0]}: error: "), err
    assert match in err, err
    return err


def _rig(V: int = 3) -> Cameras:
    g = torch.Generator().manual_seed(V)
    K = torch.tensor([[1000.0, 0, 640], [0, 1000, 360], [0, 0, 1]], dtype=torch.float64).repeat(V, 1, 1)
    R = rodrigues_to_matrix(torch.rand(V, 3, generator=g, dtype=torch.float64) - 0.5)
    t = torch.rand(V, 3, generator=g, dtype=torch.float64) * 4 - 2
    return Cameras.create(K, R, t, torch.zeros(V, 5, dtype=torch.float64),
                          torch.tensor([[1280.0, 720.0]] * V, dtype=torch.float64), [f"cam_{i + 1}" for i in range(V)])


def _official(tmp_path, edit) -> str:
    d = cameras_to_official(_rig())
    edit(d)
    p = tmp_path / "calib.json"
    p.write_text(json.dumps(d))
    return str(p)


# ---- adafuse generate --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ("[rig]\nradius = 0\n", "RigConfig.radius must be > 0"),  # a dataset of NaN cameras marked complete
    ("sequence_length = -4\n", "sequence_length must be >= 1"),  # exit 0 with "0/3 frames"
    ('[rig]\nradius = "2.0"\n', "rig.radius: expected a number"),  # recorded in index.json, then refused
    ("frames = 0\n", "frames must be >= 1"),
    ("[rig]\nn_cameras = 1\n", "n_cameras must be >= 2"),
    ("size = 4\n", "size must be >= 16"),
    ("jpeg_quality = 101\n", "jpeg_quality must be <= 100"),
    ("val_fraction = 1.5\n", "val_fraction must be <= 1"),
    ("[rig]\nfov_deg = nan\n", "fov_deg must be finite"),
])
def test_generate_bad_config(tmp_path, capsys, text, match):
    conf = tmp_path / "g.toml"
    conf.write_text(text)
    refused(capsys, ["generate", "--config", conf, "--out", tmp_path / "ds", "--no-progress"], match)
    assert not (tmp_path / "ds").exists()


def test_generate_bad_flag(tmp_path, capsys):
    refused(capsys, ["generate", "--frames", "-3", "--out", tmp_path / "ds", "--no-progress"], "frames must be >= 1")
    assert not (tmp_path / "ds").exists()


# ---- adafuse calib show ------------------------------------------------------------------------------------------

def _coincident(d):
    a, b = list(d)[:2]
    d[b]["R"], d[b]["T"] = d[a]["R"], d[a]["T"]


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["cam_1"].update(fx=-1000.0), "focal length (-1000, 1000) px must be > 0"),
    (lambda d: d["cam_1"].update(size=[0, 0]), "image size 0x0 must be > 0"),
    (lambda d: d["cam_2"].update(size=[-1280, 720]), "image size -1280x720 must be > 0"),
    (lambda d: d["cam_2"].update(name="cam_1"), "camera name 'cam_1' is used by several cameras"),
    (_coincident, "are at one place"),  # "min baseline 2.07 m" was printed for two cameras at one place
    (lambda d: d["cam_1"].update(fx="1000"), "camera 'cam_1'.fx: expected a number"),  # a traceback before
    (lambda d: d["cam_1"].update(R=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "cam_1"),
    (lambda d: d["cam_3"].update(T=[1, 2]), "camera 'cam_3'.T: expected the camera centre"),
    (lambda d: d.clear(), "no cameras"),
])
def test_calib_show_bad_calibration(tmp_path, capsys, edit, match):
    refused(capsys, ["calib", "show", _official(tmp_path, edit)], match)
    assert capsys.readouterr().out == ""


def test_calib_show_binary_toml(tmp_path, capsys):
    p = tmp_path / "calib.toml"
    p.write_bytes(bytes(range(256)) * 8)
    refused(capsys, ["calib", "show", p], "not a text file")


def test_calib_convert_writes_nothing_from_a_bad_file(tmp_path, capsys):
    src = _official(tmp_path, lambda d: d["cam_1"].update(fx=0.0))
    refused(capsys, ["calib", "convert", src, tmp_path / "out.toml"], "focal length (0, 1000) px must be > 0")
    assert not (tmp_path / "out.toml").exists()


def test_calib_show_good_file_still_works(tmp_path, capsys):
    p = tmp_path / "ok.toml"
    save_calibration(_rig(), p)
    assert cli_main(["calib", "show", str(p)]) == 0
    assert "cam_3" in capsys.readouterr().out


# ---- adafuse train fusion ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("extra, match", [
    ("min_visible_views = 99\n", "min_visible_views = 99 but the dataset has 4 views"),  # loss 0.0, a net written
    ("batch_size = 0\n", "batch_size must be >= 1"),
    ('lr = "1e-3"\n', "lr: expected a number"),
])
def test_train_fusion_bad_config(tmp_path, capsys, extra, match):
    from adafuse.eval.synthetic import make_samples, write_annotations

    samples = make_samples(4, V=4, seed=2)
    write_annotations(samples[:3], tmp_path / "ds", "train")
    write_annotations(samples[3:], tmp_path / "ds", "val")
    conf = tmp_path / "f.toml"
    conf.write_text(f'data = "{tmp_path / "ds"}"\nbackbone = "gt-noisy"\nout = "{tmp_path / "run"}"\nepochs = 1\n'
                    f'val_frames = 1\n{extra}[pseudo]\nheatmap_size = [32, 32]\n')
    refused(capsys, ["train", "fusion", "--config", conf, "--quiet"], match)
    assert not (tmp_path / "run" / "weight_net.pt").exists() and not (tmp_path / "run" / "last.pt").exists()
