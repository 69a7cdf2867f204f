from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings, strategies as st

from adafuse.errors import CalibrationError, ShapeError
from adafuse.geometry.camera import Cameras, distort_normalized, undistort_normalized
from adafuse.geometry.conversions import rodrigues_to_matrix
from geom_rigs import random_points, random_rig

GOLDEN = np.load(Path(__file__).parents[1] / "golden" / "geometry_opencv.npz")


def golden_cams() -> Cameras:
    g = {k: torch.tensor(GOLDEN[k]) for k in ("K", "rvec", "t", "dist", "size")}
    return Cameras.create(g["K"], rodrigues_to_matrix(g["rvec"]), g["t"], g["dist"], g["size"])


def test_project_matches_opencv():
    cams = golden_cams()
    X = torch.tensor(GOLDEN["X"])
    proj = cams.project(X.expand(4, -1, 3))
    assert proj.shape == (4, X.shape[0], 2)
    torch.testing.assert_close(proj, torch.tensor(GOLDEN["proj"]), atol=1e-8, rtol=0)


def test_undistort_matches_opencv():
    cams = golden_cams()
    for src, ref in (("proj", "undist"), ("noisy", "noisy_undist")):
        u = cams.undistort_points(torch.tensor(GOLDEN[src]))
        torch.testing.assert_close(u, torch.tensor(GOLDEN[ref]), atol=1e-7, rtol=0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_project_undistort_round_trip(seed):
    cams = random_rig(seed, V=3)
    X = random_points(seed, 50)
    px = cams.project(X.expand(3, -1, 3))
    lin = cams.project(X.expand(3, -1, 3), distort=False)
    und = cams.undistort_points(px)
    assert (und - lin).abs().max() < 1e-3
    # and back: distorting the undistorted normalised points gives the pixels again
    xn = cams.undistort_points(px, normalized=True)
    back = cams.normalized_to_pixels(distort_normalized(xn, cams.dist.unsqueeze(-2)))
    assert (back - px).abs().max() < 1e-6


def test_undistort_float32_and_nan():
    cams = random_rig(1, V=2).to(dtype=torch.float32)
    X = random_points(1, 10).float()
    px = cams.project(X.expand(2, -1, 3))
    px[0, 3] = float("nan")
    und = cams.undistort_points(px)
    assert und.dtype == torch.float32
    assert torch.isnan(und[0, 3]).all() and torch.isfinite(und[0, :3]).all() and torch.isfinite(und[1]).all()


def test_undistort_gradient():
    dist = torch.tensor([-0.2, 0.05, 1e-3, -1e-3, 0.01], dtype=torch.float64)
    xd = torch.tensor([[0.3, -0.2], [-0.1, 0.4]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: undistort_normalized(x, dist), (xd,))


def test_centers_and_projection_matrices():
    cams = random_rig(3, V=4, distortion=False)
    C = cams.centers()
    P = cams.projection_matrices()
    Ch = torch.cat([C, torch.ones(4, 1, dtype=C.dtype)], -1)
    assert (P @ Ch.unsqueeze(-1)).abs().max() < 1e-9  # the centre projects to nothing
    X = random_points(3, 5)
    Xh = torch.cat([X, torch.ones(5, 1, dtype=X.dtype)], -1)
    x = Xh @ P.transpose(-1, -2)
    torch.testing.assert_close(x[..., :2] / x[..., 2:], cams.project(X.expand(4, -1, 3)))


def test_reprojection_error_and_behind_camera():
    cams = random_rig(4, V=2)
    X = random_points(4, 6)
    px = cams.project(X.expand(2, -1, 3))
    err = cams.reprojection_error(X.expand(2, -1, 3), px + torch.tensor([3.0, 4.0], dtype=px.dtype))
    torch.testing.assert_close(err, torch.full((2, 6), 5.0, dtype=err.dtype))
    behind = cams.centers()[0] - 2 * (torch.tensor([0, 0, 1.0], dtype=X.dtype) - cams.centers()[0])
    assert torch.isnan(cams[0].project(behind.view(1, 3))).all()


def test_transform_image_matches_affine_of_pixels():
    cams = random_rig(5, V=3)
    A = torch.tensor([[0.25, 0.0, -30.0], [0.0, 0.25, -12.0], [0, 0, 1]], dtype=torch.float64).expand(3, 3, 3)
    hm = cams.transform_image(A, (64, 48))
    X = random_points(5, 8)
    px = cams.project(X.expand(3, -1, 3))
    expect = px @ A[..., :2, :2].transpose(-1, -2) + A[..., None, :2, 2]
    torch.testing.assert_close(hm.project(X.expand(3, -1, 3)), expect)
    assert hm.size.shape == (3, 2) and hm.size[0].tolist() == [64, 48]


def test_indexing_expand_stack_names():
    cams = random_rig(6, V=4)
    cams = Cameras.create(cams.K, cams.R, cams.t, cams.dist, cams.size, names=["a", "b", "c", "d"])
    sub = cams[[0, 2]]
    assert sub.shape == (2,) and sub.names == ("a", "c")
    batched = cams.expand(3, 4)
    assert batched.shape == (3, 4) and batched.K.shape == (3, 4, 3, 3)
    st_ = Cameras.stack([cams, cams])
    assert st_.shape == (2, 4)
    assert cams.without_distortion().dist.abs().sum() == 0


def test_bad_inputs():
    cams = random_rig(7, V=2)
    with pytest.raises(ShapeError, match="K must have shape"):
        Cameras(torch.eye(2), cams.R[0], cams.t[0], cams.dist[0], cams.size[0])
    with pytest.raises(ShapeError, match="leading shape"):
        Cameras(cams.K, cams.R[:1], cams.t, cams.dist, cams.size)
    with pytest.raises(CalibrationError, match="R is not a rotation"):
        Cameras.create(cams.K, cams.R * 1.1, cams.t)
    with pytest.raises(CalibrationError, match="K is singular"):
        Cameras.create(torch.zeros(2, 3, 3, dtype=torch.float64), cams.R, cams.t)
    with pytest.raises(CalibrationError, match="NaN"):
        Cameras.create(cams.K, cams.R, cams.t * float("nan"))
    with pytest.raises(ShapeError, match="X must have shape"):
        cams.project(torch.zeros(2, 5, 2))
    with pytest.raises(ShapeError, match="pts must have shape"):
        cams.undistort_points(torch.zeros(2, 5, 3))


def test_undistort_planar_matches_opencv_golden():
    cams = golden_cams()
    pts = torch.tensor(GOLDEN["proj"])
    x, y = cams.undistort_planar(pts[..., 0], pts[..., 1])
    und = cams.normalized_to_pixels(torch.stack([x, y], -1))
    torch.testing.assert_close(und, torch.tensor(GOLDEN["undist"]), atol=1e-7, rtol=0)  # cv2.undistortPoints


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(1, 5), skew=st.floats(-5.0, 5.0), batch=st.booleans())
def test_undistort_planar_equals_undistort_points(seed, V, skew, batch):
    # the triangulators' planar fast path: the same values as the general, differentiable one (skewed K too,
    # batched rigs, points out in the corners)
    base = random_rig(seed, V=V)
    K = base.K.clone()
    K[:, 0, 1] = skew
    cams = Cameras(K, base.R, base.t, base.dist, base.size)
    pts = cams.project(random_points(seed, 40).expand(V, -1, 3))
    if batch:
        cams = cams.expand(3, V)
        pts = pts.expand(3, V, 40, 2) + torch.linspace(-40, 40, 3, dtype=pts.dtype).view(3, 1, 1, 1)
    x, y = cams.undistort_planar(pts[..., 0], pts[..., 1])
    ref = cams.undistort_points(pts, normalized=True)
    torch.testing.assert_close(torch.stack([x, y], -1), ref, atol=1e-12, rtol=0, equal_nan=True)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.integers(1, 4), max_size=4), min_size=1, max_size=4))
def test_broadcast_shapes_follows_torch(shapes):
    from adafuse.geometry.camera import broadcast_shapes

    try:
        expected = torch.broadcast_tensors(*(torch.empty(s) for s in shapes))[0].shape
    except RuntimeError:
        with pytest.raises(ShapeError):
            broadcast_shapes(*shapes)
    else:
        assert broadcast_shapes(*shapes) == expected


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=6, max_size=6), st.floats(-3.0, 3.0))
def test_look_at_puts_the_target_on_the_optical_axis_with_the_world_up_pointing_up(v, roll):
    from adafuse.geometry.camera import look_at

    C, T = torch.tensor(v[:3], dtype=torch.float64), torch.tensor(v[3:], dtype=torch.float64)
    assume(float((T - C).norm()) > 0.1)
    R, t = look_at(C, T, roll)
    torch.testing.assert_close(R @ R.T, torch.eye(3, dtype=R.dtype), atol=1e-12, rtol=0)
    assert abs(float(torch.linalg.det(R)) - 1) < 1e-12
    xc = R @ T + t  # the target in camera coordinates: straight ahead
    torch.testing.assert_close(xc[:2], torch.zeros(2, dtype=R.dtype), atol=1e-9, rtol=0)
    assert float(xc[2]) > 0
    torch.testing.assert_close(R @ C + t, torch.zeros(3, dtype=R.dtype), atol=1e-9, rtol=0)
    level = R if roll == 0 else look_at(C, T)[0]
    horizontal = abs(float((T - C)[:2].norm())) > 1e-3
    if horizontal:  # no roll: the camera x axis is level and the world's up is up in the image (y down)
        assert abs(float(level[0, 2])) < 1e-9 and float(level[1, 2]) <= 1e-12
    # roll turns the image about the optical axis only
    torch.testing.assert_close(R[2], level[2], atol=1e-12, rtol=0)
