"""``--out`` rules: not in an input, writable before any work, no stale outputs of an earlier run."""

import os

import pytest

from adafuse.errors import AdafuseError
from adafuse.io.outputs import prepare_output_dir


def _one_line(e) -> str:
    assert "\n" not in str(e.value) and len(str(e.value)) < 400, str(e.value)
    return str(e.value)


def _inputs(tmp_path):
    pose = tmp_path / "pose"
    (pose / "cam01_json").mkdir(parents=True)
    (pose / "cam01_json" / "cam01.0001.json").write_text('{"people": []}')
    calib = tmp_path / "calib.toml"
    calib.write_text("")
    return [pose / "cam01_json", calib]


def test_new_folder_is_created(tmp_path):
    out = prepare_output_dir(tmp_path / "a" / "out", _inputs(tmp_path))
    assert out.is_dir() and list(out.iterdir()) == []


def test_stale_outputs_of_an_earlier_run_are_removed(tmp_path):
    """A second run into one --out left the first run's overlays and plots beside the new files."""
    out = tmp_path / "out"
    (out / "overlays").mkdir(parents=True)
    (out / "overlays" / "cam01_000001.jpg").write_bytes(b"x")
    for name in ("joints3d.json", "joints3d.trc", "joints3d.c3d", "summary.json", "plot3d.png", "person1_joints3d.trc",
                 ".joints3d.json.tmp123"):
        (out / name).write_text("old")
    (out / "person2").mkdir()
    prepare_output_dir(out, _inputs(tmp_path))
    assert list(out.iterdir()) == []


def test_foreign_files_refuse_the_run_and_nothing_is_deleted(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "joints3d.json").write_text("old")
    (out / "thesis.docx").write_text("mine")
    with pytest.raises(AdafuseError, match="thesis.docx") as e:
        prepare_output_dir(out, _inputs(tmp_path))
    _one_line(e)
    assert (out / "thesis.docx").exists() and (out / "joints3d.json").exists()


def test_out_inside_an_input_folder(tmp_path):
    """--out inside a camera folder made the next run read joints3d.json as an OpenPose frame."""
    inputs = _inputs(tmp_path)
    with pytest.raises(AdafuseError, match="inside the input folder") as e:
        prepare_output_dir(inputs[0] / "out", inputs)
    _one_line(e)
    with pytest.raises(AdafuseError, match="inside the input folder"):
        prepare_output_dir(inputs[0], inputs)
    assert not (inputs[0] / "out").exists()


def test_out_holding_an_input(tmp_path):
    inputs = _inputs(tmp_path)
    with pytest.raises(AdafuseError, match="holds the input"):
        prepare_output_dir(tmp_path, inputs)


def test_out_is_a_file(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(AdafuseError, match="is a file"):
        prepare_output_dir(tmp_path / "f", _inputs(tmp_path))


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into a read-only folder")
def test_read_only_out_fails_at_once(tmp_path):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o500)
    try:
        with pytest.raises(AdafuseError, match="not writable") as e:
            prepare_output_dir(out, _inputs(tmp_path))
        _one_line(e)
    finally:
        out.chmod(0o700)


def test_unwritable_out_fails_at_once(tmp_path):
    """A read-only --out failed only after all the work; a path under a file cannot be created (even as root)."""
    (tmp_path / "f").write_text("x")
    with pytest.raises(AdafuseError, match="not writable") as e:
        prepare_output_dir(tmp_path / "f" / "out", _inputs(tmp_path))
    _one_line(e)


def test_symlinked_out_into_an_input(tmp_path):
    inputs = _inputs(tmp_path)
    link = tmp_path / "link"
    link.symlink_to(inputs[0], target_is_directory=True)
    with pytest.raises(AdafuseError, match="inside the input folder"):
        prepare_output_dir(link, inputs)
