"""Camera matching: by mapping, name or number, never by sorted order (issue 13: reversed order was 1.3 m off)."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.errors import AdafuseError
from adafuse.io.matching import input_stem, match_cameras, parse_camera_mapping


def _one_line(e) -> str:
    assert "\n" not in str(e.value) and len(str(e.value)) < 400, str(e.value)
    return str(e.value)


def test_by_name_in_any_order():
    assert match_cameras(["cam01", "cam02", "cam03"], ["cam03_json", "cam01_json", "cam02_json"]) == (
        [2, 0, 1], "by name")


def test_by_camera_number():
    idx, how = match_cameras(["cam_1", "cam_2", "cam_3", "cam_4"], ["pose/cam04_json", "cam02_json", "cam01_json"])
    assert idx == [3, 1, 0] and how == "by camera number"


def test_unnumbered_folders_are_refused_not_sorted():
    """view_a..view_d against cam_1..cam_4: the old code paired them alphabetically without a word."""
    with pytest.raises(AdafuseError, match="--cameras view_a=cam_1") as e:
        match_cameras(["cam_1", "cam_2", "cam_3", "cam_4"], ["view_a", "view_b", "view_c", "view_d"])
    _one_line(e)


def test_explicit_mapping():
    calib = ["cam_1", "cam_2", "cam_3"]
    m = parse_camera_mapping("view_c=cam_1, view_a=cam_3,view_b=cam_2")
    assert match_cameras(calib, ["view_a", "view_b", "view_c"], m) == ([2, 1, 0], "by mapping")


@pytest.mark.parametrize("text, match", [
    ("view_a", "not INPUT=CAMERA"), ("view_a=", "not INPUT=CAMERA"), ("=cam1", "not INPUT=CAMERA"),
    ("a=cam1,a=cam2", "mapped twice"), ("", "not INPUT=CAMERA"),
])
def test_malformed_mapping(text, match):
    with pytest.raises(AdafuseError, match=match) as e:
        parse_camera_mapping(text)
    _one_line(e)


@pytest.mark.parametrize("mapping, match", [
    ("view_a=cam_1", "gives no camera for input"),
    ("view_a=cam_1,view_b=cam_9", "calibration lacks"),
    ("view_a=cam_1,view_b=cam_1", "two inputs to one calibrated camera"),
    ("view_a=cam_1,view_b=cam_2,view_z=cam_3", "not among the inputs"),
])
def test_incomplete_or_wrong_mapping(mapping, match):
    with pytest.raises(AdafuseError, match=match) as e:
        match_cameras(["cam_1", "cam_2", "cam_3"], ["view_a", "view_b"], parse_camera_mapping(mapping))
    _one_line(e)


def test_ambiguous_numbers_are_refused():
    with pytest.raises(AdafuseError, match="cannot tell"):
        match_cameras(["a1", "b1", "c2"], ["x1", "x2"])  # two calibrated cameras number 1
    with pytest.raises(AdafuseError, match="cannot tell"):
        match_cameras(["cam_1", "cam_2"], ["cam_1_json", "cam_3_json"])  # no camera 3


def test_too_many_or_duplicate_inputs():
    with pytest.raises(AdafuseError, match="only 2 cameras"):
        match_cameras(["c1", "c2"], ["c1", "c2", "c3"])
    with pytest.raises(AdafuseError, match="same name"):
        match_cameras(["c1", "c2"], ["a/c1_json", "b/c1_json"])


def test_many_inputs_message_stays_short():
    with pytest.raises(AdafuseError) as e:
        match_cameras([f"cam{i}" for i in range(400)], [f"view_{chr(97 + i % 26)}{i // 26}x" for i in range(300)])
    assert len(_one_line(e)) < 400


def test_input_stem():
    assert input_stem("pose/cam01_json") == "cam01"
    assert input_stem("k/cam_2.npy") == "cam_2" and input_stem("v/cam3.MP4") == "cam3"


@settings(max_examples=60, deadline=None)
@given(perm=st.permutations(list(range(5))), pad=st.integers(1, 3))
def test_any_order_of_numbered_folders_is_undone(perm, pad):
    calib = [f"cam_{i + 1}" for i in range(5)]
    inputs = [f"cam{str(i + 1).zfill(pad)}_json" for i in perm]
    idx, _ = match_cameras(calib, inputs)
    assert idx == list(perm)
