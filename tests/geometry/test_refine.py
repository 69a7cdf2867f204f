from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from scipy.optimize import least_squares

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras
from adafuse.geometry.refine import LOSSES, refine_points
from adafuse.geometry.triangulation import triangulate
from geom_rigs import random_points, random_rig

PIX = np.load(Path(__file__).parents[1] / "golden" / "triangulation_pixels.npz")


def noisy(x: torch.Tensor, sigma: float, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return x + sigma * torch.randn(x.shape, generator=g, dtype=x.dtype)


def golden_rig():
    g = {k: torch.tensor(PIX[k]) for k in ("K", "R", "t", "dist", "size", "noisy", "weights")}
    return Cameras.create(g["K"], g["R"], g["t"], g["dist"], g["size"]), g["noisy"], g["weights"]


@pytest.mark.parametrize("loss", LOSSES)
def test_matches_scipy_golden_on_mixed_focal_rig(loss):
    # golden: scipy.optimize.least_squares on cv2.projectPoints residuals (6 views, 800-1,900 px, distortion,
    # a quarter of the points with one view 40-200 px off), per-view weights
    cams, x, w = golden_rig()
    start = triangulate(cams, x, w).points
    r = refine_points(cams, x, w, start, loss=loss, scale_px=float(PIX["scale_px"]))
    assert r.valid.all()
    torch.testing.assert_close(r.points, torch.tensor(PIX[f"ls_{loss}"]), atol=1e-6, rtol=0)


def _scipy_problem(cams: Cameras, obs: np.ndarray, w: np.ndarray, loss: str, d: float):
    """One point's residuals (per-view pixel distances, projection by torch-free numpy) and scipy loss callable."""
    K, R, t, k = (a.numpy() for a in (cams.K, cams.R, cams.t, cams.dist))
    used = w > 0

    def project(X):
        xc = np.einsum("vij,j->vi", R, X) + t
        a, b = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
        r2 = a * a + b * b
        rad = 1 + k[:, 0] * r2 + k[:, 1] * r2**2 + k[:, 4] * r2**3
        xd = a * rad + 2 * k[:, 2] * a * b + k[:, 3] * (r2 + 2 * a * a)
        yd = b * rad + k[:, 2] * (r2 + 2 * b * b) + 2 * k[:, 3] * a * b
        return np.stack([K[:, 0, 0] * xd + K[:, 0, 1] * yd + K[:, 0, 2], K[:, 1, 1] * yd + K[:, 1, 2]], -1)

    def fun(X):
        return np.linalg.norm(project(X) - obs, axis=-1)[used]

    w2 = w[used] ** 2

    def rho(z):
        if loss == "squared":
            out = np.stack([z, np.ones_like(z), np.zeros_like(z)])
        elif loss == "huber":
            r = np.sqrt(z)
            inside = z <= d * d
            out = np.stack(
                [np.where(inside, z, 2 * d * r - d * d), np.where(inside, 1.0, d / r), np.where(inside, 0.0, -0.5 * d / (r * z))]
            )
        else:
            q = 1 / (1 + z / (d * d))
            out = np.stack([d * d * np.log1p(z / (d * d)), q, -q * q / (d * d)])
        return out * w2

    cost = lambda X: float(rho(fun(X) ** 2)[0].sum())  # noqa: E731
    return fun, rho, cost


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    V=st.integers(3, 6),
    loss=st.sampled_from(LOSSES),
    scale=st.floats(2.0, 20.0),
    outlier=st.booleans(),
)
def test_matches_scipy_least_squares_on_random_rigs(seed, V, loss, scale, outlier):
    N = 3
    cams = random_rig(seed, V=V)
    X = random_points(seed, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 1.5, seed)
    g = torch.Generator().manual_seed(seed)
    w = 0.2 + torch.rand(V, N, generator=g, dtype=x.dtype)
    if outlier:
        x[0] += 60 + 60 * torch.rand(N, 2, generator=g, dtype=x.dtype)
    start = triangulate(cams, x, w).points
    r = refine_points(cams, x, w, start, loss=loss, scale_px=scale, iterations=30)
    for n in range(N):
        fun, rho, cost = _scipy_problem(cams, x[:, n].numpy(), w[:, n].numpy(), loss, scale)
        opt = least_squares(fun, start[n].numpy(), loss=rho, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        ref, ours = opt.x, r.points[n].numpy()
        # never worse than scipy's optimum; the same point where the cost is convex near it (always for squared) and
        # scipy converged (status 0: its evaluation limit, hit on flat Huber costs with most views in the outer part)
        assert cost(ours) <= cost(ref) * (1 + 1e-9) + 1e-9
        if loss != "cauchy" and opt.status > 0:
            np.testing.assert_allclose(ours, ref, atol=1e-6, rtol=0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(2, 6), loss=st.sampled_from(LOSSES))
def test_noise_free_converges_to_the_truth_from_a_perturbed_start(seed, V, loss):
    cams = random_rig(seed, V=V)
    X = random_points(seed, 20)
    x = cams.project(X.expand(V, -1, 3))
    start = X + 0.05 * torch.randn(X.shape, generator=torch.Generator().manual_seed(seed), dtype=X.dtype)
    r = refine_points(cams, x, None, start, loss=loss, scale_px=5.0)
    assert r.valid.all() and (r.points - X).norm(dim=-1).max() < 1e-8
    assert r.reprojection_error.max() < 1e-5


def test_weight_zero_and_nan_equal_removing_the_view():
    V, N = 5, 30
    cams = random_rig(21, V=V)
    x = noisy(cams.project(random_points(21, N).expand(V, -1, 3)), 2.0, 21)
    w = 0.3 + torch.rand(V, N, generator=torch.Generator().manual_seed(3), dtype=x.dtype)
    start = triangulate(cams, x, w).points
    keep = torch.tensor([0, 1, 3, 4])
    ref = refine_points(cams[keep], x[keep], w[keep], start, loss="huber")
    w0 = w.clone()
    w0[2] = 0
    xn = x.clone()
    xn[2] = float("nan")
    for r in (refine_points(cams, x, w0, start, loss="huber"), refine_points(cams, xn, w, start, loss="huber")):
        torch.testing.assert_close(r.points, ref.points, atol=1e-10, rtol=0)
        assert not r.inliers[2].any() and (r.n_views == V - 1).all()


def test_batched_shared_rig_equals_per_item_rigs():
    # one rig for the batch is solved with the batch folded into the points; per-item rigs are solved as given
    V, B, J = 4, 7, 15
    cams = random_rig(22, V=V)
    X = random_points(22, B * J).view(B, J, 3)
    x = noisy(cams.project(X.unsqueeze(1).expand(B, V, J, 3)), 2.0, 22)
    x[:, 1, ::4] += 90
    start = triangulate(cams, x).points
    a = refine_points(cams, x, None, start, loss="cauchy")
    b = refine_points(cams.expand(B, V), x, None, start, loss="cauchy")
    c = torch.stack([refine_points(cams, x[i], None, start[i], loss="cauchy").points for i in range(B)])
    assert a.points.shape == (B, J, 3) and a.reprojection_error.shape == (B, V, J)
    torch.testing.assert_close(a.points, b.points, atol=1e-9, rtol=0)
    torch.testing.assert_close(a.points, c, atol=1e-9, rtol=0)


def test_robust_loss_discounts_a_wrong_view_and_missing_starts_stay_invalid():
    V, N = 5, 200
    cams = random_rig(23, V=V)
    X = random_points(23, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 1.0, 23)
    x[3] += 120
    start = triangulate(cams, x).points
    start[0] = float("nan")
    sq = refine_points(cams, x, None, start, loss="squared")
    ca = refine_points(cams, x, None, start, loss="cauchy", scale_px=5.0)
    assert not sq.valid[0] and not ca.valid[0] and torch.isnan(ca.points[0]).all()
    e_sq = (sq.points[1:] - X[1:]).norm(dim=-1).mean()
    e_ca = (ca.points[1:] - X[1:]).norm(dim=-1).mean()
    assert e_ca < 0.005 and e_sq > 5 * e_ca


def test_bad_inputs():
    cams = random_rig(24, V=3)
    x = cams.project(random_points(24, 4).expand(3, -1, 3))
    X0 = torch.zeros(4, 3, dtype=x.dtype)
    with pytest.raises(ShapeError, match="loss must be one of"):
        refine_points(cams, x, None, X0, loss="l1")
    with pytest.raises(ShapeError, match="scale_px"):
        refine_points(cams, x, None, X0, loss="huber", scale_px=0.0)
    with pytest.raises(ShapeError, match="iterations"):
        refine_points(cams, x, None, X0, iterations=-1)
    with pytest.raises(ShapeError, match="X0 must have shape"):
        refine_points(cams, x, None, torch.zeros(5, 3, dtype=x.dtype))
    with pytest.raises(ShapeError, match="weights must be finite"):
        refine_points(cams, x, -torch.ones(3, 4, dtype=x.dtype), X0)
    empty = refine_points(cams, x[:, :0], None, X0[:0])
    assert empty.points.shape == (0, 3) and empty.valid.shape == (0,)
