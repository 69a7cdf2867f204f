from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras
from adafuse.geometry.conversions import rodrigues_to_matrix
from adafuse.geometry.triangulation import Triangulation, triangulate, triangulate_ransac
from geom_rigs import random_points, random_rig

GOLDEN = np.load(Path(__file__).parents[1] / "golden" / "geometry_opencv.npz")


def noisy(x: torch.Tensor, sigma: float, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return x + sigma * torch.randn(x.shape, generator=g, dtype=x.dtype)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(2, 7))
def test_dlt_exact_on_noise_free_data(seed, V):
    cams = random_rig(seed, V=V)
    X = random_points(seed, 40)
    x = cams.project(X.expand(V, -1, 3))
    r = triangulate(cams, x)
    assert isinstance(r, Triangulation)
    assert r.points.shape == (40, 3) and r.reprojection_error.shape == (V, 40)
    assert r.valid.all() and (r.n_views == V).all() and r.inliers.all()
    assert (r.points - X).norm(dim=-1).max() < 1e-7
    assert r.reprojection_error.max() < 1e-5


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(3, 6), data=st.data())
def test_dlt_unchanged_by_permuting_views(seed, V, data):
    cams = random_rig(seed, V=V)
    x = noisy(cams.project(random_points(seed, 25).expand(V, -1, 3)), 2.0, seed)
    w = torch.rand(V, 25, generator=torch.Generator().manual_seed(seed), dtype=x.dtype) + 0.1
    perm = torch.tensor(data.draw(st.permutations(list(range(V)))))
    a = triangulate(cams, x, w)
    b = triangulate(cams[perm], x[perm], w[perm])
    torch.testing.assert_close(a.points, b.points, atol=1e-9, rtol=0)
    torch.testing.assert_close(a.reprojection_error[perm], b.reprojection_error)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(3, 6), drop=st.integers(0, 5))
def test_weight_zero_and_nan_equal_removing_the_view(seed, V, drop):
    drop = drop % V
    cams = random_rig(seed, V=V)
    x = noisy(cams.project(random_points(seed, 30).expand(V, -1, 3)), 1.5, seed)
    w = torch.rand(V, 30, generator=torch.Generator().manual_seed(seed), dtype=x.dtype) + 0.2
    keep = torch.tensor([v for v in range(V) if v != drop])
    ref = triangulate(cams[keep], x[keep], w[keep])
    w0 = w.clone()
    w0[drop] = 0
    a = triangulate(cams, x, w0)
    xn = x.clone()
    xn[drop] = float("nan")
    b = triangulate(cams, xn, w)
    for r in (a, b):
        torch.testing.assert_close(r.points, ref.points, atol=1e-9, rtol=0)
        assert (r.n_views == V - 1).all() and not r.inliers[drop].any()
    assert torch.isnan(b.reprojection_error[drop]).all() and torch.isfinite(a.reprojection_error[drop]).all()


def test_fewer_than_two_views_gives_nan_and_flag():
    cams = random_rig(1, V=3)
    x = cams.project(random_points(1, 4).expand(3, -1, 3))
    x[1:, 0] = float("nan")  # point 0: one view
    x[:, 1] = float("nan")  # point 1: no view
    w = torch.ones(3, 4, dtype=x.dtype)
    w[0, 2] = 0
    w[1, 2] = 0  # point 2: one view by weight
    for fn in (triangulate, triangulate_ransac):
        r = fn(cams, x, w)
        assert r.valid.tolist() == [False, False, False, True]
        assert r.n_views.tolist()[:3] == [1, 0, 1]
        assert torch.isnan(r.points[:3]).all() and torch.isfinite(r.points[3]).all()


def test_batched_frames_and_joints_in_one_call():
    V, B, J = 4, 3, 15
    cams = random_rig(2, V=V)
    X = random_points(2, B * J).view(B, J, 3)
    x = cams.project(X.unsqueeze(1).expand(B, V, J, 3))
    r = triangulate(cams, x)  # cams (V,) broadcast to (B, V)
    assert r.points.shape == (B, J, 3) and r.reprojection_error.shape == (B, V, J) and r.valid.shape == (B, J)
    assert (r.points - X).norm(dim=-1).max() < 1e-7
    r2 = triangulate(cams.expand(B, V), x, torch.ones(B, V, J, dtype=x.dtype))
    torch.testing.assert_close(r.points, r2.points)


def test_matches_opencv_triangulate_points():
    g = {k: torch.tensor(GOLDEN[k]) for k in ("K", "rvec", "t", "dist", "size")}
    cams = Cameras.create(g["K"], rodrigues_to_matrix(g["rvec"]), g["t"], g["dist"], g["size"])[[0, 1]]
    X = torch.tensor(GOLDEN["X"])
    exact = triangulate(cams, torch.tensor(GOLDEN["proj"])[[0, 1]])
    torch.testing.assert_close(exact.points, torch.tensor(GOLDEN["tri01_exact"]), atol=1e-8, rtol=0)
    r = triangulate(cams, torch.tensor(GOLDEN["noisy"])[[0, 1]])
    ref = torch.tensor(GOLDEN["tri01"])
    # OpenCV solves in pixels without normalisation; the estimates differ by far less than their error
    assert (r.points - ref).norm(dim=-1).max() < 2e-3
    assert (r.points - X).norm(dim=-1).mean() <= 1.05 * (ref - X).norm(dim=-1).mean()


def test_inverse_iteration_matches_eigh():
    cams = random_rig(3, V=5)
    x = noisy(cams.project(random_points(3, 200).expand(5, -1, 3)), 3.0)
    x[0, :50] += 150  # gross outliers make the smallest eigenvalue less separated
    a = triangulate(cams, x, method="inverse")
    b = triangulate(cams, x, method="eigh")
    assert (a.points - b.points).norm(dim=-1).max() < 1e-6


def test_float32_input():
    cams = random_rig(4, V=4).to(dtype=torch.float32)
    X = random_points(4, 100).float()
    x = cams.project(X.expand(4, -1, 3))
    r = triangulate(cams, x)
    assert r.points.dtype == torch.float32 and (r.points - X).norm(dim=-1).max() < 1e-4


def test_gradcheck_dlt():
    cams = random_rig(5, V=3)
    x = noisy(cams.project(random_points(5, 3).expand(3, -1, 3)), 1.0)
    x = x.clone().requires_grad_(True)
    w = torch.tensor([[1.0, 0.5, 0.8], [0.7, 1.0, 0.3], [0.9, 0.2, 1.0]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p, ww: triangulate(cams, p, ww).points, (x, w), atol=1e-6)
    t = cams.t.clone().requires_grad_(True)
    f = lambda tt: triangulate(Cameras(cams.K, cams.R, tt, cams.dist, cams.size), x.detach()).points  # noqa: E731
    assert torch.autograd.gradcheck(f, (t,), atol=1e-6)


def test_ransac_removes_a_grossly_wrong_view():
    V, N = 6, 300
    cams = random_rig(6, V=V)
    X = random_points(6, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 1.0)
    g = torch.Generator().manual_seed(1)
    bad = torch.randint(0, V, (N,), generator=g)
    offset = 80 + 200 * torch.rand(N, 2, generator=g, dtype=x.dtype)
    x[bad, torch.arange(N)] += offset
    r = triangulate_ransac(cams, x, threshold_px=10.0)
    d = triangulate(cams, x)
    assert not r.inliers[bad, torch.arange(N)].any()
    assert r.inliers.sum(0).min() >= V - 2
    err_r = (r.points - X).norm(dim=-1)
    err_d = (d.points - X).norm(dim=-1)
    assert err_r.mean() < 0.01 and err_d.mean() > 3 * err_r.mean()
    # refit on the inliers is exactly the weighted DLT with the inlier mask
    ref = triangulate(cams, x, r.inliers.to(x.dtype))
    torch.testing.assert_close(r.points, ref.points, atol=1e-9, rtol=0)


def test_ransac_sampled_for_large_rigs_is_deterministic():
    V, N = 10, 200  # 45 pairs > max_pairs: sampled hypotheses
    cams = random_rig(7, V=V, radius=4.0)
    X = random_points(7, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 1.0)
    x[:3] += 300  # three views wrong for every point
    a = triangulate_ransac(cams, x, threshold_px=8.0, seed=3, n_hypotheses=40)
    b = triangulate_ransac(cams, x, threshold_px=8.0, seed=3, n_hypotheses=40)
    assert torch.equal(a.inliers, b.inliers) and torch.equal(a.points, b.points)
    c = triangulate_ransac(cams, x, threshold_px=8.0, seed=3, n_hypotheses=40, chunk=37)
    assert torch.equal(a.inliers, c.inliers)
    assert not a.inliers[:3].any() and (a.points - X).norm(dim=-1).mean() < 0.01


def test_ransac_no_consensus_fallback():
    cams = random_rig(8, V=3)
    X = random_points(8, 5)
    x = cams.project(X.expand(3, -1, 3))
    x[1] += 200
    x[2] -= 200  # every pair disagrees at 5 px
    r = triangulate_ransac(cams, x, threshold_px=5.0)
    assert r.valid.all() and (r.n_views == 2).all()
    r = triangulate_ransac(cams, x, threshold_px=5.0, fallback=False)
    assert not r.valid.any() and torch.isnan(r.points).all()


def test_bad_inputs():
    cams = random_rig(9, V=3)
    x = cams.project(random_points(9, 4).expand(3, -1, 3))
    with pytest.raises(ShapeError, match="cams has 3 views"):
        triangulate(cams, x[:2])
    with pytest.raises(ShapeError, match="points must have shape"):
        triangulate(cams, x[..., :1])
    with pytest.raises(ShapeError, match="weights must have shape"):
        triangulate(cams, x, torch.ones(3, 5))
    with pytest.raises(ShapeError, match="weights must be finite and >= 0"):
        triangulate(cams, x, -torch.ones(3, 4))
    with pytest.raises(ShapeError, match="does not broadcast"):
        triangulate(cams.expand(2, 3), x.expand(3, 3, 4, 2))
    with pytest.raises(ShapeError, match="cams must be"):
        triangulate(cams.K, x)
    with pytest.raises(ShapeError, match="threshold_px"):
        triangulate_ransac(cams, x, threshold_px=0)


def test_normal_matrix_equals_explicit_dlt_system():
    import adafuse.geometry.triangulation as T

    cams = random_rig(10, V=4)
    x = noisy(cams.project(random_points(10, 6).expand(4, -1, 3)), 2.0)
    w = torch.rand(4, 6, generator=torch.Generator().manual_seed(2), dtype=x.dtype)
    cams64, _, (xu, xv), ww, _, _ = T._prepare(cams, x, w)
    P, _, _ = T._normalised_projections(cams64)
    A = T._view_blocks(P, torch.stack([xu, xv], -1)) * ww[..., None, None]  # (V, N, 2, 4)
    ref = torch.einsum("vnki,vnkj->nij", A, A)
    got = T._to_matrices(T._normal_matrix(T._coefficients(xu, xv), T._quadrics(P), ww * ww))
    torch.testing.assert_close(got, ref, atol=1e-12, rtol=1e-10)


def test_bad_cameras_rejected_at_entry():
    from adafuse.errors import CalibrationError

    cams = random_rig(11, V=3)
    x = cams.project(random_points(11, 4).expand(3, -1, 3))
    bad = Cameras(cams.K, cams.R * 2, cams.t, cams.dist, cams.size)
    with pytest.raises(CalibrationError, match="R is not a rotation"):
        triangulate(bad, x)
    nan = Cameras(cams.K, cams.R, cams.t * float("nan"), cams.dist, cams.size)
    with pytest.raises(CalibrationError, match="t has NaN"):
        triangulate_ransac(nan, x)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(4, 8))
def test_ransac_removes_wrong_view_on_random_rigs(seed, V):
    # V >= 4: the good views are a majority of >= 3. With 3 views a wrong view displaced along an epipolar line of a
    # good one forms a second consistent pair, and no method can tell which pair is right (found by this test).
    N = 40
    cams = random_rig(seed, V=V)
    X = random_points(seed, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 0.5, seed)
    g = torch.Generator().manual_seed(seed)
    bad = torch.randint(0, V, (N,), generator=g)
    ang = 2 * torch.pi * torch.rand(N, generator=g, dtype=x.dtype)
    x[bad, torch.arange(N)] += 150 * torch.stack([torch.cos(ang), torch.sin(ang)], -1)
    r = triangulate_ransac(cams, x, threshold_px=8.0, seed=seed)
    assert not r.inliers[bad, torch.arange(N)].any()
    assert (r.points - X).norm(dim=-1).max() < 0.02


@pytest.mark.parametrize("V,B,J", [(4, 150, 100), (10, 200, 15)])  # exhaustive pairs, sampled hypotheses
def test_ransac_batch_grouping_does_not_change_results(V, B, J, monkeypatch):
    import adafuse.geometry.triangulation as T

    # B * hypotheses * V * J exceeds 4 * _BLOCK: processed in groups of batch items
    cams = random_rig(12, V=V).expand(B, V)
    X = random_points(12, B * J).view(B, J, 3)
    x = noisy(cams.project(X.unsqueeze(1).expand(B, V, J, 3)), 1.0)
    x[:, 0, ::3] += 120
    grouped = triangulate_ransac(cams, x, threshold_px=8.0, seed=5)
    monkeypatch.setattr(T, "_BLOCK", 1 << 40)  # one group, one chunk
    whole = triangulate_ransac(cams, x, threshold_px=8.0, seed=5)
    assert torch.equal(grouped.inliers, whole.inliers)
    torch.testing.assert_close(grouped.points, whole.points, atol=1e-12, rtol=0)
    assert grouped.points.shape == (B, J, 3) and grouped.inliers.shape == (B, V, J)


# ---- pixel-space rows (mixed focal lengths) -------------------------------------------------------------------------
PIX = np.load(Path(__file__).parents[1] / "golden" / "triangulation_pixels.npz")


def golden_pixel_rig() -> tuple[Cameras, torch.Tensor, torch.Tensor]:
    g = {k: torch.tensor(PIX[k]) for k in ("K", "R", "t", "dist", "size", "noisy", "weights")}
    return Cameras.create(g["K"], g["R"], g["t"], g["dist"], g["size"]), g["noisy"], g["weights"]


def test_pixel_dlt_matches_numpy_reference_on_mixed_focal_rig():
    # golden: numpy lstsq of the weighted pixel-space DLT on cv2.undistortPoints pixels, focal lengths 800-1,900 px
    cams, x, w = golden_pixel_rig()
    r = triangulate(cams, x, w)
    assert r.valid.all()
    torch.testing.assert_close(r.points, torch.tensor(PIX["dlt_pixel"]), atol=1e-9, rtol=0)


def _numpy_pixel_dlt(cams: Cameras, x: torch.Tensor, w: torch.Tensor) -> np.ndarray:
    """Independent reference (no distortion): rows w (u P3 - P1), w (v P3 - P2) of P = K [R | t], numpy lstsq."""
    P = (cams.K @ torch.cat([cams.R, cams.t.unsqueeze(-1)], -1)).numpy()
    x, w = x.numpy(), w.numpy()
    out = []
    for n in range(x.shape[1]):
        A = np.concatenate([w[v, n] * (x[v, n, :, None] * P[v, 2:3] - P[v, :2]) for v in range(len(P))])
        out.append(np.linalg.lstsq(A[:, :3], -A[:, 3], rcond=None)[0])
    return np.array(out)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(2, 6), data=st.data())
def test_pixel_dlt_matches_numpy_reference_on_random_mixed_focal_rigs(seed, V, data):
    focal = torch.tensor(data.draw(st.lists(st.floats(300, 3000), min_size=V, max_size=V)), dtype=torch.float64)
    base = random_rig(seed, V=V, distortion=False)
    K = base.K.clone()
    K[:, 0, 0], K[:, 1, 1] = focal, focal * (K[:, 1, 1] / K[:, 0, 0])
    cams = Cameras(K, base.R, base.t, base.dist, base.size)
    x = noisy(cams.project(random_points(seed, 12).expand(V, -1, 3)), 3.0, seed)
    w = torch.rand(V, 12, generator=torch.Generator().manual_seed(seed), dtype=x.dtype) + 0.05
    r = triangulate(cams, x, w)
    np.testing.assert_allclose(r.points.numpy(), _numpy_pixel_dlt(cams, x, w), atol=1e-8, rtol=0)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(2, 6), data=st.data())
def test_zooming_a_view_equals_scaling_its_weight(seed, V, data):
    # rows are in each view's pixels: an image zoomed by s (K' = diag(s, s, 1) K) scales that view's residuals by s,
    # exactly as a weight s does; a shift of the image (a crop) changes nothing
    zoom = torch.tensor(data.draw(st.lists(st.floats(0.25, 4.0), min_size=V, max_size=V)), dtype=torch.float64)
    shift = torch.tensor(data.draw(st.lists(st.floats(-500, 500), min_size=2 * V, max_size=2 * V)), dtype=torch.float64)
    cams = random_rig(seed, V=V)
    x = noisy(cams.project(random_points(seed, 10).expand(V, -1, 3)), 2.0, seed)
    w = torch.rand(V, 10, generator=torch.Generator().manual_seed(seed), dtype=x.dtype) + 0.1
    A = torch.zeros(V, 3, 3, dtype=torch.float64)
    A[:, 0, 0], A[:, 1, 1], A[:, 2, 2] = zoom, zoom, 1.0
    A[:, :2, 2] = shift.view(V, 2)
    zoomed = cams.transform_image(A, cams.size * zoom[:, None])
    xz = x * zoom[:, None, None] + shift.view(V, 1, 2)
    a = triangulate(zoomed, xz, w)
    b = triangulate(cams, x, w * zoom[:, None])
    torch.testing.assert_close(a.points, b.points, atol=1e-9, rtol=0)


def test_pixel_rows_beat_normalised_rows_on_a_mixed_focal_rig():
    # equal pixel noise in an 800 px and a 1,900 px camera: the long lens sees the point more precisely; rows in
    # normalised coordinates (= pixel rows weighted by 1 / f) ignore that
    V, N = 4, 3000
    base = random_rig(13, V=V)
    K = base.K.clone()
    f = torch.tensor([800.0, 1900.0, 800.0, 1900.0], dtype=torch.float64)
    K[:, 0, 0], K[:, 1, 1] = f, f
    cams = Cameras(K, base.R, base.t, base.dist, base.size)
    X = random_points(13, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 2.0, 13)
    pix = (triangulate(cams, x).points - X).norm(dim=-1).mean()
    norm = (triangulate(cams, x, (1 / f)[:, None].expand(V, N).contiguous()).points - X).norm(dim=-1).mean()
    assert pix < 0.95 * norm
@pytest.mark.parametrize("bad, name", [(float("inf"), "inf"), (float("nan"), "NaN"), (-1.0, "< 0")])
def test_non_finite_or_negative_weights_are_refused(bad, name):
    """An inf weight returned NaN with valid False and no error."""
    cams = random_rig(0)
    pts = torch.rand(4, 3, 2, dtype=torch.float64) * 500
    w = torch.ones(4, 3, dtype=torch.float64)
    w[0, 0] = bad
    with pytest.raises(ShapeError, match=f"weights must be finite and >= 0.*got {name}"):
        triangulate(cams, pts, w)
    with pytest.raises(ShapeError, match="weights must be finite"):
        triangulate_ransac(cams, pts, w)


@pytest.mark.parametrize("lead", [(), (2,)])
def test_no_points(lead):
    """N = 0 crashed in a reshape; it is an empty result."""
    cams = random_rig(1)
    if lead:
        cams = cams.expand(*lead, 4)
    pts = torch.zeros(*lead, 4, 0, 2, dtype=torch.float64)
    for r in (triangulate(cams, pts), triangulate_ransac(cams, pts)):
        assert r.points.shape == (*lead, 0, 3) and r.reprojection_error.shape == (*lead, 4, 0)
        assert r.valid.shape == (*lead, 0) and r.inliers.shape == (*lead, 4, 0) and r.n_views.shape == (*lead, 0)
