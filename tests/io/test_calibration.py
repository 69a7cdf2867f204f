from pathlib import Path

import numpy as np
import pytest
import torch

from adafuse.errors import CalibrationError
from adafuse.geometry.camera import Cameras
from adafuse.io.calibration import (
    cameras_from_official,
    cameras_to_official,
    describe,
    detect_format,
    load_calibration,
    natural_key,
    save_calibration,
)

GOLDEN = Path(__file__).parents[1] / "golden"
QCA = GOLDEN / "pose2sim_Calib.qca.txt"  # from pose2sim 0.8.4 (same file in 0.4.15)
P2S_TOML = GOLDEN / "pose2sim_Calib_qualisys.toml"  # Pose2Sim 0.4.15's own conversion of that file


def rig(V=3) -> Cameras:
    g = torch.Generator().manual_seed(V)
    from adafuse.geometry.conversions import rodrigues_to_matrix

    rv = torch.rand(V, 3, generator=g, dtype=torch.float64) * 2 - 1
    K = torch.tensor([[1000.0, 0, 640], [0, 990, 360], [0, 0, 1]], dtype=torch.float64).repeat(V, 1, 1)
    K[:, 0, 0] += torch.arange(V) * 10
    t = torch.rand(V, 3, generator=g, dtype=torch.float64) * 4 - 2
    d = torch.rand(V, 5, generator=g, dtype=torch.float64) * 0.02 - 0.01
    size = torch.tensor([1280.0, 720.0], dtype=torch.float64).repeat(V, 1)
    return Cameras.create(K, rodrigues_to_matrix(rv), t, d, size, [f"c{i}" for i in range(V)])


def assert_same(a: Cameras, b: Cameras, atol=1e-9):
    assert a.names == b.names
    for f in ("K", "R", "t", "dist", "size"):
        torch.testing.assert_close(getattr(a, f), getattr(b, f), atol=atol, rtol=0, msg=f)


def test_qualisys_converted_exactly_as_pose2sim():
    cams = load_calibration(QCA)
    assert detect_format(QCA) == "qualisys"
    assert cams.names == ("cam_01", "cam_02", "cam_03", "cam_04") and cams.shape == (4,)
    assert_same(cams, load_calibration(P2S_TOML), atol=1e-12)
    # values for cam01 listed in the reference notes
    torch.testing.assert_close(
        cams.K[0],
        torch.tensor([[1681.24, 0, 532.97], [0, 1681.08, 948.14], [0, 0, 1]], dtype=torch.float64),
        atol=0.01,
        rtol=0,
    )
    torch.testing.assert_close(
        cams.dist[0, :4], torch.tensor([-0.00072, 0.00219, 9.5e-06, 1.08e-05], dtype=torch.float64), atol=1e-5, rtol=0
    )
    from adafuse.geometry.conversions import matrix_to_rodrigues

    torch.testing.assert_close(
        matrix_to_rodrigues(cams.R[0]), torch.tensor([1.688, 1.048, -0.420], dtype=torch.float64), atol=1e-3, rtol=0
    )
    torch.testing.assert_close(cams.t[0], torch.tensor([0.321, 0.956, 2.891], dtype=torch.float64), atol=1e-3, rtol=0)
    assert cams.size[0].tolist() == [1088.0, 1920.0]


@pytest.mark.parametrize("name", ["calib.toml", "calib.json", "easymocap_dir", "intri.yml"])
def test_round_trip(tmp_path, name):
    cams = rig(4)
    path = tmp_path / name
    save_calibration(cams, path)
    back = load_calibration(path)
    assert_same(cams, back, atol=1e-9)


def test_toml_cameras_in_numeric_order_and_pose2sim_layout(tmp_path):
    cams = rig(3)
    save_calibration(cams, tmp_path / "a.toml")
    text = (tmp_path / "a.toml").read_text()
    # rename sections so that string order would be wrong
    text = text.replace("[cam_01]", "[cam_10]").replace("[cam_02]", "[cam_2]").replace("[cam_03]", "[cam_1]")
    (tmp_path / "b.toml").write_text(text)
    back = load_calibration(tmp_path / "b.toml")
    assert back.names == ("c2", "c1", "c0")
    assert sorted(["cam_10", "cam_2", "cam_1"], key=natural_key) == ["cam_1", "cam_2", "cam_10"]
    # Pose2Sim writes 4 distortions and its camera name as the section key
    p2s = (
        '[cam_01]\nname = "cam_01"\nsize = [ 1088.0, 1920.0]\nmatrix = [ [ 1681.2, 0.0, 532.9], [ 0.0, 1681.0, 948.1], [ 0.0, 0.0, 1.0]]\n'
        "distortions = [ -0.0007, 0.002, 9.5e-06, 1.0e-05]\nrotation = [ 1.68, 1.04, -0.41]\ntranslation = [ 0.32, 0.95, 2.89]\nfisheye = false\n\n[metadata]\nadjusted = false\nerror = 0.0\n"
    )
    (tmp_path / "p2s.toml").write_text(p2s)
    c = load_calibration(tmp_path / "p2s.toml")
    assert c.dist[0, 4] == 0 and c.names == ("cam_01",)


def test_official_dicts():
    d = {
        "54138969": {
            "R": np.eye(3).tolist(),
            "T": [[0.0], [0.0], [-4000.0]],
            "fx": 1145.0,
            "fy": 1144.0,
            "cx": 512.5,
            "cy": 515.4,
            "k": [[-0.2], [0.24], [-0.002]],
            "p": [[-0.0007], [-0.0015]],
            "name": "54138969",
        },
    }
    cams = cameras_from_official(d)
    torch.testing.assert_close(cams.t[0], torch.tensor([0.0, 0.0, 4.0], dtype=torch.float64))  # t = -R T, mm -> m
    torch.testing.assert_close(cams.dist[0], torch.tensor([-0.2, 0.24, -0.0007, -0.0015, -0.002], dtype=torch.float64))
    back = cameras_to_official(cams)["54138969"]
    assert back["T"][2][0] == pytest.approx(-4000.0) and back["fx"] == 1145.0


def test_describe():
    text = describe(load_calibration(QCA))
    assert "4 cameras" in text and "cam_03" in text and "baselines" in text


@pytest.mark.parametrize(
    "content,match",
    [
        ("[cam_1]\nname = 'a'\n", r"\[cam_1\] has no key 'matrix'"),
        (
            "[cam_1]\nmatrix = [[1, 0], [0, 1]]\ndistortions = [0, 0, 0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 0]\n",
            r"\[cam_1\]\.matrix: expected a 3x3",
        ),
        (
            "[cam_1]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\ndistortions = [0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 0]\n",
            r"distortions: expected 4 or 5",
        ),
        (
            "[cam_1]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\ndistortions = [0, 0, 0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 0]\nfisheye = true\n",
            "fisheye model is not supported",
        ),
        (
            "[cam_1]\nmatrix = [[0, 0, 0], [0, 1, 0], [0, 0, 1]]\ndistortions = [0, 0, 0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 0]\n",
            r"focal length \(0, 1\) px must be > 0",
        ),
        (
            "[cam_1]\nmatrix = [[1, 1, 0], [0, 0, 0], [0, 0, 1]]\ndistortions = [0, 0, 0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 0]\n",
            "focal length",
        ),
        ("[cam_1\nname = 1", "not valid TOML"),
        ("[metadata]\nerror = 0\n", r"expected \[cam_N\] tables"),
    ],
)
def test_malformed_toml_names_file_and_key(tmp_path, content, match):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    with pytest.raises(CalibrationError, match=match) as info:
        load_calibration(path)
    assert str(path) in str(info.value)


def test_malformed_other_formats(tmp_path):
    bad = tmp_path / "x.qca.txt"
    bad.write_text(QCA.read_text().replace('focalLengthU="107599.671875"', ""))
    with pytest.raises(CalibrationError, match=r"camera 'cam_01': <intrinsic> attribute 'focalLengthU' missing"):
        load_calibration(bad)
    bad.write_text("<calibration><cameras>")
    with pytest.raises(CalibrationError, match="line"):
        load_calibration(bad)
    j = tmp_path / "c.json"
    j.write_text('{"a": {"R": [[1, 0, 0], [0, 1, 0]], "T": [0, 0, 0], "fx": 1, "fy": 1, "cx": 0, "cy": 0}}')
    with pytest.raises(CalibrationError, match=r"camera 'a'\.R: expected a 3x3 rotation"):
        load_calibration(j)
    j.write_text("{oops")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_calibration(j)
    save_calibration(rig(2), tmp_path / "em")
    text = (tmp_path / "em" / "extri.yml").read_text()
    (tmp_path / "em" / "extri.yml").write_text(text.replace("T_c1", "X_c1"))
    with pytest.raises(CalibrationError, match=r"extri.yml: key 'T_c1' missing"):
        load_calibration(tmp_path / "em")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(CalibrationError, match="unknown calibration format"):
        load_calibration(tmp_path / "notes.txt")
    with pytest.raises(CalibrationError, match="no such file"):
        load_calibration(tmp_path / "missing.toml")
    with pytest.raises(CalibrationError, match="not supported"):
        save_calibration(rig(2), tmp_path / "out.qca.txt")


def test_easymocap_files_as_opencv4_writes_them(tmp_path):
    (tmp_path / "intri.yml").write_text(
        '%YAML:1.0\n---\nnames:\n   - "01"\n   - "02"\nK_01: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n'
        "   data: [ 1000., 0., 640., 0., 1000., 360., 0., 0., 1. ]\ndist_01: !!opencv-matrix\n   rows: 1\n   cols: 5\n"
        "   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0. ]\nK_02: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 900., 0., 600., 0., 900., 400., 0., 0., 1. ]\ndist_02: !!opencv-matrix\n   rows: 1\n   cols: 5\n"
        "   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n"
    )
    (tmp_path / "extri.yml").write_text(
        '%YAML:1.0\n---\nnames:\n   - "01"\n   - "02"\nR_01: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n'
        "   data: [ 0., 0., 0. ]\nT_01: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 0., 3. ]\n"
        "R_02: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 1.5707963267948966, 0. ]\n"
        "T_02: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 1., 0., 3. ]\n"
    )
    cams = load_calibration(tmp_path / "intri.yml")
    assert cams.names == ("01", "02")
    assert cams.size[0].tolist() == [1280.0, 720.0]  # no H_/W_: twice the principal point, as Pose2Sim
    torch.testing.assert_close(
        cams.R[1], torch.tensor([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=torch.float64), atol=1e-12, rtol=0
    )
    assert cams.dist[0].tolist() == [-0.1, 0.01, 0.0, 0.0, 0.0]
    save_calibration(cams, tmp_path / "out")
    assert (tmp_path / "out" / "intri.yml").read_text().startswith("%YAML:1.0")


def test_aniposelib_interop():
    """aniposelib 0.8.0 read our TOML of the Qualisys rig, projected two points and dumped its own TOML."""
    import json

    ref = json.loads((GOLDEN / "aniposelib_projections.json").read_text())
    ours = load_calibration(QCA)
    theirs = load_calibration(GOLDEN / "aniposelib_dump.toml")
    assert_same(ours, theirs, atol=1e-12)
    X = torch.tensor(ref["X"], dtype=torch.float64)
    proj = ours.project(X.expand(4, -1, 3))
    expected = torch.tensor(ref["projections"], dtype=torch.float64).reshape(proj.shape)
    torch.testing.assert_close(proj, expected, atol=1e-8, rtol=0)


# ---- calibration sanity (issue 13: each loaded without a word, or gave a traceback) ---------------------------------

def _one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg and len(msg) < 400, msg
    return msg


def _toml_with(tmp_path, cam: int, key: str, value) -> Path:
    """A Pose2Sim TOML of ``rig(3)`` with ``key`` of the cam-th camera set to ``value`` (any JSON value)."""
    import json
    import tomllib

    p = tmp_path / "calib.toml"
    save_calibration(rig(3), p)
    data = tomllib.loads(p.read_text())
    tables = [k for k, v in data.items() if isinstance(v, dict) and k != "metadata"]
    data[tables[cam]][key] = value
    lines = []
    for table, body in data.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in body.items()]  # JSON arrays and strings are TOML
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("key, value, match", [
    ("matrix", [[-1000.0, 0.0, 640.0], [0.0, 990.0, 360.0], [0.0, 0.0, 1.0]], "focal length .* must be > 0"),
    ("matrix", [[1000.0, 0.0, 640.0], [0.0, -990.0, 360.0], [0.0, 0.0, 1.0]], "focal length .* must be > 0"),
    ("size", [0.0, 0.0], "image size 0x0 must be > 0"),
    ("size", [-1280.0, 720.0], "image size -1280x720 must be > 0"),
    ("matrix", [["1000", 0.0, 640.0], [0.0, 990.0, 360.0], [0.0, 0.0, 1.0]], "matrix"),
    ("size", [1280.0, True], "size"),
    ("rotation", [0.1, "x", 0.3], "rotation"),
    ("translation", [0.1, 0.2], "translation"),
])
def test_degenerate_camera_is_named(tmp_path, key, value, match):
    p = _toml_with(tmp_path, 1, key, value)
    with pytest.raises(CalibrationError, match=match) as e:
        load_calibration(p)
    assert "c1" in _one_line(e) or key in _one_line(e)


def test_duplicate_camera_names(tmp_path):
    p = _toml_with(tmp_path, 2, "name", "c0")
    with pytest.raises(CalibrationError, match="name 'c0' is used by several cameras") as e:
        load_calibration(p)
    _one_line(e)


def test_coincident_cameras(tmp_path):
    """``calib show`` printed "min baseline 2.07 m" for two cameras at one place."""
    cams = rig(3)
    C = cams.centers()
    t1 = -(cams.R[1] @ C[0])  # camera 1 moved onto camera 0's centre, its rotation kept
    cams = Cameras.create(cams.K, cams.R, torch.stack([cams.t[0], t1, cams.t[2]]), cams.dist, cams.size, cams.names)
    p = tmp_path / "calib.toml"
    save_calibration(cams, p)
    with pytest.raises(CalibrationError, match="cameras 'c0' and 'c1' are at one place") as e:
        load_calibration(p)
    _one_line(e)


def test_rotation_not_orthonormal(tmp_path):
    cams = rig(2)
    official = cameras_to_official(cams)
    first = next(iter(official))
    official[first]["R"] = (np.asarray(official[first]["R"]) * 1.5).tolist()
    p = tmp_path / "calib.json"
    import json

    p.write_text(json.dumps(official))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert "rotation" in _one_line(e).lower() or "orthonormal" in _one_line(e).lower()


def test_binary_file_named_toml(tmp_path):
    p = tmp_path / "calib.toml"
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(CalibrationError, match="not a text file") as e:
        load_calibration(p)
    _one_line(e)


@pytest.mark.parametrize("field, value", [("fx", "1000"), ("fy", None), ("size", "1280"), ("cx", [1, 2]),
                                          ("fx", True), ("fx", [[1000.0, 2.0]])])
def test_json_calibration_with_a_string_focal_length(tmp_path, field, value):
    import json

    official = cameras_to_official(rig(2))
    first = next(iter(official))
    cam = official[first]
    if value is None:
        del cam[field]
    else:
        cam[field] = value
    p = tmp_path / "calib.json"
    p.write_text(json.dumps(official))
    with pytest.raises(CalibrationError, match=field) as e:
        load_calibration(p)
    _one_line(e)


# ---- fuzzing: every reader either parses or raises CalibrationError in one line ------------------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_TOKENS = st.sampled_from(['"x"', "", "-1", "0", "1e400", "nan", "true", "[]", "[1, 2]", "{", "]", '"', "-0.0",
                           "999999999999999999999", "\\u0000", "<", ">", "=", "/>", "&amp;", "&x;"])


def _mutate(text: str, data) -> str:
    """Replace, delete or insert a few tokens of a valid file at random places (or cut it short)."""
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        j = min(len(text), i + data.draw(st.integers(0, 12)))
        text = text[:i] + data.draw(_TOKENS) + text[j:]
    if data.draw(st.booleans()):
        text = text[: data.draw(st.integers(0, len(text)))]
    return text


def _parses_or_one_line_error(path: Path) -> None:
    try:
        cams = load_calibration(path)
    except CalibrationError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 600, str(exc)
        return
    assert isinstance(cams, Cameras) and torch.isfinite(cams.K).all()


def _valid_texts() -> dict[str, str]:
    import json

    cams = rig(3)
    official = json.dumps(cameras_to_official(cams))
    toml = P2S_TOML.read_text()
    return {"calib.toml": toml, "calib.json": official, "Calib.qca.txt": QCA.read_text()}


_VALID = _valid_texts()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(_VALID)), data=st.data())
def test_fuzz_text_calibrations(tmp_path, name, data):
    p = tmp_path / name
    p.write_text(_mutate(_VALID[name], data))
    _parses_or_one_line_error(p)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(["calib.toml", "calib.json", "Calib.qca.txt", "intri.yml"]), blob=st.binary(max_size=300))
def test_fuzz_binary_calibrations(tmp_path, name, blob):
    (tmp_path / "intri.yml").write_bytes(blob)
    (tmp_path / "extri.yml").write_bytes(blob[::-1])
    p = tmp_path / name
    p.write_bytes(blob)
    _parses_or_one_line_error(p)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_easymocap(tmp_path, data):
    cams = rig(2)
    d = tmp_path / "em"
    d.mkdir(exist_ok=True)
    save_calibration(cams, d, "easymocap")
    f = d / data.draw(st.sampled_from(["intri.yml", "extri.yml"]))
    f.write_text(_mutate(f.read_text(), data))
    _parses_or_one_line_error(d)
