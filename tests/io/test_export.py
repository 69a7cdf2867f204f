import json

import numpy as np
import pytest

from adafuse.errors import ShapeError
from adafuse.io import export

NAMES = [f"M{i}" for i in range(5)]


def trajectory(T=6, J=5, seed=0):
    x = np.random.default_rng(seed).uniform(-1, 2, (T, J, 3))
    x[2, 1] = np.nan
    return x


def test_trc_round_trip_y_up(tmp_path):
    x = trajectory()
    p = export.write_trc(tmp_path / "a.trc", x, NAMES, fps=60.0, first_frame=5)
    lines = p.read_text().splitlines()
    assert lines[0].startswith("PathFileType\t4\t(X/Y/Z)\ta.trc")
    assert lines[2].split("\t") == ["60", "60", "6", "5", "m", "60", "5", "6"]
    back, names, rate = export.read_trc(p)
    assert names == NAMES and rate == 60.0
    np.testing.assert_allclose(back, x[..., [1, 2, 0]], equal_nan=True)  # Pose2Sim's Z-up -> Y-up
    assert np.isnan(back[2, 1]).all()
    # frame numbers 1..T and time t / fps
    assert lines[5].split("\t")[:2] == ["1", "0.0"] and float(lines[6].split("\t")[1]) == pytest.approx(1 / 60)


def test_trc_z_up_mm(tmp_path):
    x = trajectory()
    back, _, _ = export.read_trc(export.write_trc(tmp_path / "b.trc", x, NAMES, 30.0, up="z", units="mm"))
    np.testing.assert_allclose(back, 1000 * x, equal_nan=True)


@pytest.mark.filterwarnings("ignore:No analog data")
def test_c3d_read_back_by_the_c3d_package(tmp_path):
    c3d = pytest.importorskip("c3d")
    x = trajectory()
    p = export.write_c3d(tmp_path / "a.c3d", x, NAMES, fps=50.0, first_frame=3)
    with open(p, "rb") as f:
        r = c3d.Reader(f)
        assert [s.strip() for s in r.point_labels] == NAMES
        assert r.point_rate == 50.0 and r.first_frame == 3 and r.last_frame == 8
        assert r.get("POINT:UNITS").string_value.strip() == "mm"
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            frames = np.stack([pts for _, pts, _ in r.read_frames()])
    assert frames.shape == (6, 5, 5)
    ok = np.isfinite(x).all(-1)
    np.testing.assert_allclose(frames[..., :3][ok], 1000 * x[..., [1, 2, 0]][ok], rtol=1e-6, atol=1e-3)  # Y up
    assert frames[2, 1, 3] == -1  # missing point: residual -1
    assert (frames[..., 3][ok] >= 0).all()


def _c3d_points_and_axes(path):
    c3d = pytest.importorskip("c3d")
    import warnings

    with open(path, "rb") as f, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = c3d.Reader(f)
        axes = tuple(r.get(f"POINT:{k}").string_value.strip() for k in ("X_SCREEN", "Y_SCREEN"))
        pts = np.stack([p[:, :3] for _, p, _ in r.read_frames()])
    return pts, axes


@pytest.mark.parametrize("up, axes", [("y", ("+Z", "+Y")), ("z", ("+X", "+Z"))])
def test_c3d_declares_its_axes_and_matches_the_trc(tmp_path, up, axes):
    """One run's TRC and C3D hold the same coordinates (bad input: the C3D was Z-up beside a Y-up TRC and
    declared no axes); Y up is Pose2Sim's own POINT:X_SCREEN = +Z, Y_SCREEN = +Y."""
    x = trajectory()
    trc, _, _ = export.read_trc(export.write_trc(tmp_path / "a.trc", x, NAMES, 30.0, up=up, units="mm"))
    pts, got = _c3d_points_and_axes(export.write_c3d(tmp_path / "a.c3d", x, NAMES, 30.0, up=up))
    assert got == axes
    ok = np.isfinite(x).all(-1)
    np.testing.assert_allclose(pts[ok], trc[ok], rtol=1e-6, atol=1e-3)


def test_c3d_default_is_the_trc_default(tmp_path):
    x = trajectory()
    trc, _, _ = export.read_trc(export.write_trc(tmp_path / "a.trc", x, NAMES, 30.0, units="mm"))
    pts, axes = _c3d_points_and_axes(export.write_c3d(tmp_path / "a.c3d", x, NAMES, 30.0))
    ok = np.isfinite(x).all(-1)
    np.testing.assert_allclose(pts[ok], trc[ok], rtol=1e-6, atol=1e-3)
    assert axes == ("+Z", "+Y")


def test_json_and_npz(tmp_path):
    x = trajectory()
    p = export.write_joints_json(tmp_path / "j.json", x, NAMES, list(range(10, 16)), 60.0,
                                 extra={"n_views": np.full((6, 5), 3)}, meta={"method": "scorefuse"})
    doc = json.loads(p.read_text())
    assert doc["joint_names"] == NAMES and doc["method"] == "scorefuse" and doc["units"] == "m"
    assert doc["frames"][2]["frame"] == 12 and doc["frames"][2]["joints"][1] is None
    np.testing.assert_allclose(doc["frames"][0]["joints"][0], x[0, 0])
    assert doc["frames"][0]["n_views"] == [3] * 5
    q = export.write_npz(tmp_path / "a.npz", joints=x, names=np.asarray(NAMES))
    with np.load(q) as z:
        np.testing.assert_array_equal(z["joints"], x)
        assert list(z["names"]) == NAMES


def test_bad_shapes(tmp_path):
    with pytest.raises(ShapeError, match="joints"):
        export.write_trc(tmp_path / "a.trc", np.zeros((3, 5, 2)), NAMES, 60)
    with pytest.raises(ShapeError, match="names"):
        export.write_c3d(tmp_path / "a.c3d", np.zeros((3, 4, 3)), NAMES, 60)


def test_write_json_turns_every_non_finite_number_into_null(tmp_path):
    from adafuse.io.export import write_json

    data = {"a": np.array([[1.0, np.nan], [np.inf, 2.0]], np.float32), "b": np.float64(np.nan), "c": [1.5, -np.inf],
            "d": np.arange(3), "e": (np.array([True]), {"f": float("nan")})}
    doc = json.loads((write_json(tmp_path / "x.json", data)).read_text())
    assert doc == {"a": [[1.0, None], [None, 2.0]], "b": None, "c": [1.5, None], "d": [0, 1, 2],
                   "e": [[True], {"f": None}]}
