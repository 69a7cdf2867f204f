from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras
from adafuse.geometry.conversions import rodrigues_to_matrix
from adafuse.geometry.epipolar import (
    epipolar_lines,
    epipoles,
    fundamental_matrices,
    pairwise_sampson_distance,
    sampson_distance,
)
from geom_rigs import random_points, random_rig

GOLDEN = np.load(Path(__file__).parents[1] / "golden" / "geometry_opencv.npz")


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(2, 6))
def test_epipolar_constraint_for_true_projections(seed, V):
    cams = random_rig(seed, V=V, distortion=False)
    X = random_points(seed, 20)
    x = cams.project(X.expand(V, -1, 3))
    F, valid = fundamental_matrices(cams)
    assert F.shape == (V, V, 3, 3) and valid.shape == (V, V)
    assert valid.sum() == V * (V - 1)
    xh = torch.cat([x, torch.ones_like(x[..., :1])], -1)
    # x_i^T F[i, j] x_j for all i, j: (V, V, N)
    r = torch.einsum("ink,ijkl,jnl->ijn", xh, F, xh)
    assert r.abs().max() < 1e-9
    d = pairwise_sampson_distance(F, x, valid)
    assert d.shape == (V, V, 20)
    off = ~torch.eye(V, dtype=torch.bool)
    assert d[off].max() < 1e-9
    assert torch.isinf(d[torch.eye(V, dtype=torch.bool)]).all()


def test_fundamental_matches_opencv_8_point():
    g = {k: torch.tensor(GOLDEN[k]) for k in ("K", "rvec", "t", "dist", "size")}
    cams = Cameras.create(g["K"], rodrigues_to_matrix(g["rvec"]), g["t"], g["dist"], g["size"])
    F, _ = fundamental_matrices(cams)
    F10 = torch.tensor(GOLDEN["F10"])
    F10 = F10 / F10.norm()
    f = F[1, 0] * torch.sign((F[1, 0] * F10).sum())
    torch.testing.assert_close(f, F10, atol=1e-7, rtol=0)


def test_sampson_equals_opencv():
    F10 = torch.tensor(GOLDEN["F10"])
    x = torch.tensor(GOLDEN["noisy_undist"])
    d = sampson_distance(F10, x[1], x[0])
    torch.testing.assert_close(d, torch.tensor(GOLDEN["sampson10"]), rtol=1e-9, atol=1e-12)
    torch.testing.assert_close(sampson_distance(F10, x[1], x[0], squared=False), d.sqrt())


def test_sampson_is_first_order_reprojection_error():
    cams = random_rig(11, V=2, distortion=False)
    X = random_points(11, 30)
    x = cams.project(X.expand(2, -1, 3))
    g = torch.Generator().manual_seed(0)
    noisy = x + 0.5 * torch.randn(x.shape, generator=g, dtype=x.dtype)
    F, _ = fundamental_matrices(cams)
    d2 = sampson_distance(F[0, 1], noisy[0], noisy[1])
    # the optimal 2-view correction moves the points by at most the observed noise
    assert (d2.sqrt() < 0.5 * 2 * 2 * 2).all() and d2.mean() > 1e-4


def test_gradcheck_sampson():
    # well-scaled inputs (normalised coordinates) so finite differences are meaningful
    g = torch.Generator().manual_seed(0)
    Fp = torch.randn(3, 3, generator=g, dtype=torch.float64).requires_grad_(True)
    xi = torch.randn(4, 2, generator=g, dtype=torch.float64).requires_grad_(True)
    xj = torch.randn(4, 2, generator=g, dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b, f: sampson_distance(f, a, b), (xi, xj, Fp))
    assert torch.autograd.gradcheck(lambda a, b: sampson_distance(Fp.detach(), a, b, squared=False), (xi, xj))


def test_gradient_through_cameras():
    cams = random_rig(13, V=3, distortion=False)
    K = cams.K.clone().requires_grad_(True)
    c2 = Cameras(K, cams.R, cams.t, cams.dist, cams.size)
    F, valid = fundamental_matrices(c2)
    x = c2.project(random_points(13, 5).expand(3, -1, 3)).detach() + 1.0
    pairwise_sampson_distance(F, x, valid, fill=0.0).sum().backward()
    assert torch.isfinite(K.grad).all() and K.grad.abs().sum() > 0


def test_degenerate_pair_detected_and_finite():
    cams = random_rig(14, V=3, distortion=False)
    # camera 2 shares camera 0's centre (pure rotation)
    C0 = cams.centers()[0]
    R = cams.R.clone()
    R[2] = rodrigues_to_matrix(torch.tensor([0.05, -0.1, 0.02], dtype=R.dtype)) @ R[0]
    t = cams.t.clone()
    t[2] = -R[2] @ C0
    cams = Cameras.create(cams.K, R, t, cams.dist, cams.size)
    F, valid = fundamental_matrices(cams)
    assert not valid[0, 2] and not valid[2, 0] and valid[0, 1] and valid[1, 2]
    assert torch.isfinite(F).all() and (F[0, 2] == 0).all()
    e, ev = epipoles(cams)
    assert torch.equal(ev, valid) and torch.isfinite(e).all()
    x = cams.project(random_points(14, 5).expand(3, -1, 3)).requires_grad_(True)
    d = pairwise_sampson_distance(F, x, valid, fill=0.0)
    assert torch.isfinite(d).all()
    d.sum().backward()
    assert torch.isfinite(x.grad).all()


def test_epipoles_and_lines():
    V = 4
    cams = random_rig(15, V=V, distortion=False)
    F, valid = fundamental_matrices(cams)
    e, _ = epipoles(cams)
    off = ~torch.eye(V, dtype=torch.bool)
    # e[i, j] lies on every epipolar line in view i: e_i^T F[i, j] = 0
    assert torch.einsum("ijk,ijkl->ijl", e, F)[off].abs().max() < 1e-9
    X = random_points(15, 10)
    x = cams.project(X.expand(V, -1, 3))
    lines = epipolar_lines(F[0, 1], x[1])
    assert lines.shape == (10, 3)
    torch.testing.assert_close(lines[:, :2].norm(dim=-1), torch.ones(10, dtype=lines.dtype))
    dist = (torch.cat([x[0], torch.ones(10, 1, dtype=x.dtype)], -1) * lines).sum(-1)
    assert dist.abs().max() < 1e-8
    # a point moved 3 px along the line normal is 3 px away
    moved = x[0] + 3 * lines[:, :2]
    dist = (torch.cat([moved, torch.ones(10, 1, dtype=x.dtype)], -1) * lines).sum(-1)
    torch.testing.assert_close(dist, torch.full((10,), 3.0, dtype=x.dtype))


def test_batched_heatmap_cameras():
    cams = random_rig(16, V=3, distortion=False).expand(2, 3)
    A = torch.tensor([[0.2, 0.0, -50.0], [0.0, 0.2, -40.0], [0, 0, 1]], dtype=torch.float64).expand(2, 3, 3, 3)
    hm = cams.transform_image(A, (64, 64))
    F, valid = fundamental_matrices(hm)
    assert F.shape == (2, 3, 3, 3, 3) and valid.all(-1).sum() == 0  # diagonal false
    x = hm.project(random_points(16, 7).expand(2, 3, -1, 3))
    assert pairwise_sampson_distance(F, x, valid)[valid.unsqueeze(-1).expand(2, 3, 3, 7)].max() < 1e-9


def test_bad_inputs():
    F = torch.zeros(3, 3)
    with pytest.raises(ShapeError, match="x_i"):
        sampson_distance(F, torch.zeros(4, 3), torch.zeros(4, 2))
    with pytest.raises(ShapeError, match="same number of points"):
        sampson_distance(F, torch.zeros(4, 2), torch.zeros(5, 2))
    with pytest.raises(ShapeError, match="F must have shape"):
        sampson_distance(torch.zeros(3, 4), torch.zeros(4, 2), torch.zeros(4, 2))
    with pytest.raises(ShapeError, match="disagree on V"):
        pairwise_sampson_distance(torch.zeros(3, 3, 3, 3), torch.zeros(2, 5, 2))


def test_bad_cameras_rejected():
    from adafuse.errors import CalibrationError

    cams = random_rig(17, V=2, distortion=False)
    K = cams.K.clone()
    K[1] = 0
    with pytest.raises(CalibrationError, match="K is singular"):
        fundamental_matrices(Cameras(K, cams.R, cams.t, cams.dist, cams.size))
