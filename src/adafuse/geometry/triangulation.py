"""Batched N-view triangulation: weighted linear DLT and RANSAC (the paper's baseline), residuals in pixels.

Both functions take image pixels *with* distortion, undistort them with the cameras' own coefficients, and solve
every frame, joint and point of the call at once (no Python loop over points).

Rows in pixels. The two DLT rows of a view are built from its undistorted *pixels*: with ``A = K[:2, :2]`` (focal
lengths, skew, any crop rotation) the rows are ``A (x_n P_3 - P_{1,2})`` for the normalised point ``x_n`` and
``P = [R | t]``, so a row's residual is (depth) x (pixel error in that camera's own image). A 1,900 px camera
therefore counts 1,900 / 800 times as much as an 800 px one for the same angular error, as a pixel-space DLT
(OpenCV's ``triangulatePoints``) does; rows in normalised coordinates would count them the same.

Conditioning (Hartley-style). The principal point is moved to the origin of every view (a translation of each
view's image does not change its residuals), all pixels of a batch item are divided by one common scale (the mean
focal length of its views: a uniform scale of every row leaves the solution unchanged), and the world is
normalised by a similarity that moves the centroid of the camera centres to the origin and scales their mean
distance to it to 1. Per-view image scalings, which would make the rows unitless per view, are *not* applied: they
would change which residual is minimised. The per-point normal matrix ``A^T W^2 A`` (4x4) is assembled with one
matrix product, float64, without building the (*, N, 2V, 4) system.

Solvers (``method``):
- ``"linear"`` (default): the inhomogeneous least-squares DLT (``X_4 = 1``, Hartley & Zisserman 12.2), solved in
  closed form. It is affine-invariant: the result does not depend on the world frame or unit, and a view with
  weight 0 is exactly a removed view. It equals the inhomogeneous pixel-space DLT built from ``K [R | t]``.
- ``"inverse"``: the homogeneous DLT (``min |W A X|, |X| = 1``), the smallest eigenvector found by inverse iteration
  started at the linear solution (3 steps, ~1e-7 relative).
- ``"eigh"``: the homogeneous DLT by LAPACK ``eigh`` (reference; slowest).
Everything is differentiable with respect to points, weights and cameras.

Weights multiply the two DLT rows of a view (as in Pose2Sim), so the linear cost is
``sum_v (w_v z_v e_v)^2 / f^2`` with ``e_v`` the view's pixel error, ``z_v`` its depth and ``f`` the common scale;
a weight of 0 or a non-finite point removes the view. For the reprojection error itself (no depth factor, a
robust loss) use ``adafuse.geometry.refine.refine_points`` on the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras, broadcast_shapes, check_shape, distort_planar

__all__ = ["Triangulation", "triangulate", "triangulate_ransac"]

_BLOCK = 65536  # elements per block for the elementwise passes (they stay in the CPU cache)


@dataclass(frozen=True)
class Triangulation:
    """Result of ``triangulate`` / ``triangulate_ransac``.

    Attributes:
        points: (*, N, 3) world points (metres); NaN where not ``valid``.
        reprojection_error: (*, V, N) pixel distance between the projection (with distortion) of ``points`` and the
            input pixels, for every view (also those not used); NaN where the input point is missing or not valid.
        n_views: (*, N) int64, the number of views used in the final fit.
        valid: (*, N) bool, at least two usable views and a finite solution in front of the used cameras.
        inliers: (*, V, N) bool, the views used in the final fit (RANSAC: the inlier set; DLT: the usable views).
    """

    points: Tensor
    reprojection_error: Tensor
    n_views: Tensor
    valid: Tensor
    inliers: Tensor


# ---- input handling -------------------------------------------------------------------------------------------------
def _check(cams: Cameras, points: Tensor, weights: Tensor | None) -> tuple[Cameras, Tensor, Tensor | None]:
    """Validate and broadcast the public inputs: cams (*, V), points (*, V, N, 2), weights (*, V, N) or None."""
    if not isinstance(cams, Cameras):
        raise ShapeError(f"cams must be adafuse.geometry.Cameras, got {type(cams).__name__}")
    check_shape("points", points, (None, None, 2))
    if not points.is_floating_point():
        raise ShapeError(f"points must be a floating tensor, got dtype {points.dtype}")
    if len(cams.shape) < 1:
        raise ShapeError(f"cams must have a views dim (*, V), got shape {tuple(cams.shape)}")
    cams.validate()  # NaN, singular K or non-rotation R: CalibrationError naming the camera
    V = points.shape[-3]
    if cams.shape[-1] != V:
        raise ShapeError(
            f"cams has {cams.shape[-1]} views (shape {tuple(cams.shape)}) but points has {V} (shape {tuple(points.shape)})"
        )
    try:
        lead = broadcast_shapes(cams.shape[:-1], points.shape[:-3])
    except ShapeError:
        raise ShapeError(
            f"cams shape {tuple(cams.shape)} does not broadcast with points shape {tuple(points.shape)} (*, V, N, 2)"
        ) from None
    if cams.shape[:-1] != lead:
        cams = cams.expand(*lead, V)
    N = points.shape[-2]
    points = points.expand(*lead, V, N, 2)
    if weights is not None:
        if not isinstance(weights, Tensor):
            raise ShapeError(f"weights must be a torch.Tensor, got {type(weights).__name__}")
        if weights.shape[-2:] != (V, N):
            raise ShapeError(f"weights must have shape (*, V, N) = (*, {V}, {N}), got {tuple(weights.shape)}")
        try:
            weights = weights.expand(*lead, V, N)
        except RuntimeError:
            raise ShapeError(f"weights shape {tuple(weights.shape)} does not broadcast to {(*lead, V, N)}") from None
        if not bool(torch.isfinite(weights).all()) or bool((weights < 0).any()):
            # an inf weight made the normal equations NaN: the point came back NaN, valid False, without a word
            bad = "NaN" if bool(torch.isnan(weights).any()) else "inf" if bool(torch.isinf(weights).any()) else "< 0"
            raise ShapeError(f"weights must be finite and >= 0 (use 0 to ignore a view), got {bad} values")
    return cams, points, weights


def _empty(points: Tensor) -> Triangulation:
    """Outputs for a call without points (N = 0 or an empty batch): points (*, V, 0 or N, 2) -> empty fields."""
    lead, V, N = points.shape[:-3], points.shape[-3], points.shape[-2]
    dev = points.device
    return Triangulation(
        torch.empty(*lead, N, 3, dtype=points.dtype, device=dev),
        torch.empty(*lead, V, N, dtype=points.dtype, device=dev),
        torch.zeros(*lead, N, dtype=torch.int64, device=dev),
        torch.zeros(*lead, N, dtype=torch.bool, device=dev),
        torch.zeros(*lead, V, N, dtype=torch.bool, device=dev),
    )


def _prepare(cams: Cameras, points: Tensor, weights: Tensor | None, checked: bool = False):
    """Check (unless ``checked``), undistort. Returns (cams64, points, (xu, xv), w, usable, lead).

    (xu, xv) (*, V, N) are the undistorted pixels relative to each principal point, divided by the common scale of
    ``_image_scale``."""
    if not checked:
        cams, points, weights = _check(cams, points, weights)
    lead = points.shape[:-3]
    finite = torch.isfinite(points[..., 0] + points[..., 1])  # one pass: a sum is finite iff both terms are
    if weights is None:
        w = finite.to(torch.float64)
    else:
        w = torch.where(finite, weights.to(torch.float64), torch.zeros((), dtype=torch.float64))
    cams64 = cams.to(dtype=torch.float64)
    p64 = points.to(torch.float64)
    all_finite = bool(finite.all())
    if not all_finite:
        p64 = torch.where(finite.unsqueeze(-1), p64, torch.zeros((), dtype=torch.float64))
    x0, x1 = cams64.undistort_planar(p64[..., 0], p64[..., 1])  # (*, V, N) normalised
    A = _image_scale(cams64).unsqueeze(-3)  # (*, V, 1, 2, 2): rows in (conditioned) pixels of each view
    if bool((cams64.K[..., 0, 1] == 0).all()) and bool((cams64.K[..., 1, 0] == 0).all()):  # no skew: 2 passes
        xu, xv = A[..., 0, 0] * x0, A[..., 1, 1] * x1
    else:
        xu = A[..., 0, 0] * x0 + A[..., 0, 1] * x1
        xv = A[..., 1, 0] * x0 + A[..., 1, 1] * x1
    ok = torch.isfinite(xu + xv)  # not converged undistortion: NaN
    if not all_finite:
        ok = ok & finite
    if not bool(ok.all()):
        zero = torch.zeros((), dtype=torch.float64)
        xu, xv = torch.where(ok, xu, zero), torch.where(ok, xv, zero)
        w = torch.where(ok, w, zero)
    usable = ok & (w > 0)
    return cams64, points, (xu, xv), w, usable, lead


def _image_scale(cams: Cameras) -> Tensor:
    """(*, V) cameras -> (*, V, 2, 2): ``K[:2, :2]`` divided by the batch item's mean focal length.

    Multiplying a view's normalised rows by it puts their residuals in that view's pixels; the common divisor only
    conditions the numbers (a uniform scale of all rows does not change the solution).
    """
    A = cams.K[..., :2, :2]
    f = torch.linalg.det(A).abs().sqrt().mean(-1)  # (*)
    return A / f.clamp_min(1e-300)[..., None, None, None]


def _normalised_projections(cams: Cameras) -> tuple[Tensor, Tensor, Tensor]:
    """World similarity X = c + s Y and the pixel-row projections ``diag(A, 1) [R | (R c + t) / s]`` acting on Y.

    ``A`` is ``_image_scale``: the rows ``x P_3 - P_{1,2}`` built from these ``P`` and the conditioned pixels of
    ``_prepare`` have residuals in each view's own pixels.

    Returns: P (*, V, 3, 4), c (*, 3), s (*).
    """
    C = cams.centers()  # (*, V, 3)
    c = C.mean(-2)
    s = (C - c.unsqueeze(-2)).norm(dim=-1).mean(-1)
    s = torch.where(s > 1e-9, s, torch.ones_like(s))
    tt = ((cams.R @ c.unsqueeze(-2).unsqueeze(-1)).squeeze(-1) + cams.t) / s[..., None, None]
    P = torch.cat([cams.R, tt.unsqueeze(-1)], -1)
    return torch.cat([_image_scale(cams) @ P[..., :2, :], P[..., 2:, :]], -2), c, s


def _view_blocks(P: Tensor, xn: Tensor) -> Tensor:
    """DLT rows ``x P3 - P1``, ``y P3 - P2``: P (*, V, 3, 4), x (*, V, N, 2) -> (*, V, N, 2, 4) (reference form)."""
    P = P.unsqueeze(-3)  # (*, V, 1, 3, 4)
    return xn.unsqueeze(-1) * P[..., 2:3, :] - P[..., :2, :]


def _quadrics(P: Tensor) -> Tensor:
    """Per-view constant parts of the normal matrix: P (*, V, 3, 4) -> Q (*, V, 16, 4).

    For rows ``r1 = x p3 - p1``, ``r2 = y p3 - p2``:
    ``r1 r1^T + r2 r2^T = (x^2 + y^2) p3 p3^T - x (p3 p1^T + p1 p3^T) - y (p3 p2^T + p2 p3^T) + p1 p1^T + p2 p2^T``,
    so the weighted normal matrix of a point is one matrix product of Q with its coefficients
    ``w^2 [x^2 + y^2, x, y, 1]`` (no (*, N, 2V, 4) system is ever built).
    """
    p1, p2, p3 = P[..., 0, :], P[..., 1, :], P[..., 2, :]
    outer = lambda a, b: a.unsqueeze(-1) * b.unsqueeze(-2)  # noqa: E731
    q33 = outer(p3, p3)
    q31 = outer(p3, p1)
    q32 = outer(p3, p2)
    q = torch.stack(
        [q33, -(q31 + q31.transpose(-1, -2)), -(q32 + q32.transpose(-1, -2)), outer(p1, p1) + outer(p2, p2)], -1
    )
    return q.flatten(-3, -2)  # (*, V, 16, 4)


def _coefficients(xu: Tensor, xv: Tensor) -> Tensor:
    """Planar conditioned pixels xu, xv (*, V, N) -> coefficients (*, V, 4, N) ``[x^2 + y^2, x, y, 1]``."""
    return torch.stack([xu * xu + xv * xv, xu, xv, torch.ones_like(xu)], -2)


def _normal_matrix(coef: Tensor, Q: Tensor, w2: Tensor) -> Tensor:
    """Planar normal matrices: coef (*, V, 4, N), Q (*, V, 16, 4), w2 (*, V, N) -> (*, 16, N) (row 4 i + j = M_ij)."""
    cw = (coef * w2.unsqueeze(-2)).flatten(-3, -2)  # (*, 4V, N)
    Qt = Q.transpose(-1, -2).flatten(-3, -2).transpose(-1, -2)  # (*, 16, 4V), matching cw's (V, 4) order
    return Qt @ cw


def _to_matrices(Mp: Tensor) -> Tensor:
    """(*, 16, N) planar -> (*, N, 4, 4)."""
    return Mp.transpose(-1, -2).unflatten(-1, (4, 4))


def _linear_solve(Mp: Tensor) -> tuple[Tensor, Tensor]:
    """Inhomogeneous least squares ``min |W A [Y; 1]|``: the 3x3 system ``M[:3, :3] Y = -M[:3, 3]`` by the closed-form
    adjugate of the symmetric block (elementwise on the planar (*, 16, N) matrices, no LAPACK call).

    Returns Y (*, N, 3) and a well-posed mask (*, N)."""
    a, b, c, d, e, f = Mp[..., 0, :], Mp[..., 1, :], Mp[..., 2, :], Mp[..., 5, :], Mp[..., 6, :], Mp[..., 10, :]
    r0, r1, r2 = -Mp[..., 3, :], -Mp[..., 7, :], -Mp[..., 11, :]
    A11, A12, A13 = d * f - e * e, c * e - b * f, b * e - c * d
    A22, A23, A33 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A11 + b * A12 + c * A13
    scale = (a + d + f).clamp_min(1e-300) ** 3
    ok = det.abs() > 1e-14 * scale  # rays (numerically) parallel or fewer than two views
    det = torch.where(ok, det, torch.ones_like(det))
    Y = torch.stack(
        [A11 * r0 + A12 * r1 + A13 * r2, A12 * r0 + A22 * r1 + A23 * r2, A13 * r0 + A23 * r1 + A33 * r2], -1
    )
    return Y / det.unsqueeze(-1), ok


def _smallest_eigvec(M: Tensor, method: str = "inverse", iters: int = 3) -> Tensor:
    """Unit eigenvector of the smallest eigenvalue of symmetric PSD ``M``: (*, 4, 4) -> (*, 4)."""
    if method == "eigh":
        return torch.linalg.eigh(M)[1][..., :, 0]
    # The inhomogeneous solution (X_4 = 1) is v0 = M^-1 e4; then inverse iteration v <- M^-1 v. The small shift keeps
    # exact (noise-free) systems regular without moving the eigenvector.
    tr = M.diagonal(dim1=-2, dim2=-1).sum(-1)
    eye = torch.eye(4, dtype=M.dtype, device=M.device)
    Minv = torch.linalg.inv_ex(M + (1e-13 * tr.clamp_min(1e-300))[..., None, None] * eye)[0]
    v = Minv[..., :, 3]
    for _ in range(iters):
        v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-300)
        v = (Minv @ v.unsqueeze(-1)).squeeze(-1)
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-300)


METHODS = ("linear", "inverse", "eigh")


def _solve(M: Tensor, c: Tensor, s: Tensor, method: str) -> tuple[Tensor, Tensor]:
    """Solve planar (*, 16, N) normal matrices; returns world points (*, N, 3) and a finite mask (*, N)."""
    if method == "linear":
        Y, ok = _linear_solve(M)
    elif method in ("inverse", "eigh"):
        v = _smallest_eigvec(_to_matrices(M), method)
        w4 = v[..., 3:4]
        ok = w4.abs().squeeze(-1) > 1e-12
        Y = v[..., :3] / torch.where(ok.unsqueeze(-1), w4, torch.ones_like(w4))
    else:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    X = c.unsqueeze(-2) + s[..., None, None] * Y
    ok = ok & torch.isfinite(X.sum(-1))
    return X, ok


def _project_planar(cams: Cameras, X: Tensor, hypotheses: bool = False) -> tuple[Tensor, Tensor, Tensor]:
    """Project X into every view, planar output (fast elementwise layout).

    Args:
        cams: (*, V) float64 cameras.
        X: (*, N, 3), or (*, H, N, 3) with ``hypotheses``.

    Returns:
        u, v, z: (*, V, N) (or (*, H, V, N)) distorted pixels and camera depth; u, v NaN where z <= 0.
    """
    R, t, K, d = cams.R, cams.t, cams.K, cams.dist
    if hypotheses:
        R, t, K, d = R.unsqueeze(-4), t.unsqueeze(-3), K.unsqueeze(-4), d.unsqueeze(-3)
    Xt = X.transpose(-1, -2).unsqueeze(-3)  # (..., 1, 3, N)
    xc = R @ Xt + t.unsqueeze(-1)  # (..., V, 3, N): rows contiguous
    z = xc[..., 2, :]
    zs = torch.where(z > 0, z, torch.full_like(z, float("nan")))
    xd, yd = distort_planar(xc[..., 0, :] / zs, xc[..., 1, :] / zs, tuple(d.unsqueeze(-1).unbind(-2)))
    u = K[..., 0, 0, None] * xd + K[..., 0, 1, None] * yd + K[..., 0, 2, None]
    v = K[..., 1, 0, None] * xd + K[..., 1, 1, None] * yd + K[..., 1, 2, None]
    return u, v, z


def _finish(cams64: Cameras, points: Tensor, X: Tensor, ok: Tensor, used: Tensor, out_dtype) -> Triangulation:
    n_views = used.sum(-2)
    obs = points.to(torch.float64)
    V, N = obs.shape[-3], obs.shape[-2]
    err = torch.empty(obs.shape[:-1], dtype=torch.float64, device=obs.device)
    behind = torch.empty(obs.shape[:-1], dtype=torch.bool, device=obs.device)
    step = max(1, _BLOCK // max(1, V * math.prod(obs.shape[:-3])))  # cache-sized column blocks
    for n0 in range(0, N, step):
        sl = slice(n0, n0 + step)
        u, v, z = _project_planar(cams64, X[..., sl, :])  # (*, V, n)
        err[..., sl] = torch.hypot(u - obs[..., sl, 0], v - obs[..., sl, 1])
        behind[..., sl] = z <= 0
    ok = ok & (n_views >= 2) & ~(behind & used).any(-2)  # in front of every used camera
    if not bool(ok.all()):
        nan = torch.full_like(X, float("nan"))
        X = torch.where(ok.unsqueeze(-1), X, nan)
        err = torch.where(ok.unsqueeze(-2), err, torch.full_like(err, float("nan")))
    return Triangulation(X.to(out_dtype), err.to(out_dtype), n_views, ok, used & ok.unsqueeze(-2))


# ---- public API -----------------------------------------------------------------------------------------------------
def triangulate(cams: Cameras, points: Tensor, weights: Tensor | None = None, method: str = "linear") -> Triangulation:
    """Weighted N-view linear triangulation (Hartley-normalised DLT), batched over everything.

    Args:
        cams: cameras of shape (*, V) (broadcast against the leading dims of ``points``).
        points: (*, V, N, 2) image pixels with distortion; NaN = view missing for that point.
        weights: (*, V, N) non-negative weights of each view's rows (e.g. 2D confidences); 0 = view ignored.
            None: 1 for every finite point.
        method: "linear" (default): inhomogeneous least squares with X_4 = 1 (affine-invariant: the result does not
            depend on the world frame, its unit or on cameras whose weight is 0); "inverse" / "eigh": the
            homogeneous DLT (unit-norm X, smallest eigenvector by inverse iteration / by LAPACK ``eigh``).

    Returns:
        ``Triangulation`` with points (*, N, 3), reprojection_error (*, V, N), n_views (*, N), valid (*, N) and
        inliers (*, V, N) = the views used. Fewer than two usable views gives NaN and ``valid`` False (no exception).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    cams, points, weights = _check(cams, points, weights)
    if points.numel() == 0:
        return _empty(points)
    V, N = points.shape[-3], points.shape[-2]
    step = max(1024, _BLOCK // max(1, V * math.prod(points.shape[:-3])))
    if N <= step:
        return _triangulate_block(cams, points, weights, method)
    # cache-sized blocks of points, end to end (the passes are memory-bound); results do not depend on it
    parts = [
        _triangulate_block(
            cams, points[..., n0 : n0 + step, :], None if weights is None else weights[..., n0 : n0 + step], method
        )
        for n0 in range(0, N, step)
    ]
    return Triangulation(
        torch.cat([p.points for p in parts], -2),
        torch.cat([p.reprojection_error for p in parts], -1),
        torch.cat([p.n_views for p in parts], -1),
        torch.cat([p.valid for p in parts], -1),
        torch.cat([p.inliers for p in parts], -1),
    )


def _triangulate_block(cams: Cameras, points: Tensor, weights: Tensor | None, method: str) -> Triangulation:
    cams64, points, (xu, xv), w, usable, lead = _prepare(cams, points, weights, checked=True)
    P, c, s = _normalised_projections(cams64)
    M = _normal_matrix(_coefficients(xu, xv), _quadrics(P), w * w)
    X, ok = _solve(M, c, s, method)
    return _finish(cams64, points, X, ok, usable, points.dtype)


def _pairs(V: int, device) -> tuple[Tensor, Tensor]:
    ij = torch.tensor(list(combinations(range(V), 2)), dtype=torch.long, device=device).reshape(-1, 2)
    return ij[:, 0], ij[:, 1]


def triangulate_ransac(
    cams: Cameras,
    points: Tensor,
    weights: Tensor | None = None,
    threshold_px: float = 20.0,
    seed: int = 0,
    max_pairs: int = 28,
    n_hypotheses: int = 20,
    min_inliers: int = 2,
    fallback: bool = True,
    chunk: int | None = None,
    method: str = "linear",
) -> Triangulation:
    """RANSAC triangulation: two-view hypotheses, inliers by reprojection error, weighted DLT refit on the inliers.

    Hypotheses are every pair of views when the rig has at most ``max_pairs`` pairs (8 views: 28), otherwise
    ``n_hypotheses`` random pairs per point drawn with ``seed`` (deterministic). A view is an inlier of a hypothesis
    when its reprojection error is below ``threshold_px``; the hypothesis with the most inliers wins (ties: lower
    truncated error, MSAC). The final point is ``triangulate`` on the inliers with the given weights.

    Args:
        cams: cameras of shape (*, V).
        points: (*, V, N, 2) image pixels with distortion; NaN = missing view.
        weights: (*, V, N) weights for the refit (0 = ignored); None: 1.
        threshold_px: inlier threshold in pixels of the input images.
        seed: seed of the hypothesis sampling (large rigs only).
        max_pairs: up to this many view pairs the search is exhaustive.
        n_hypotheses: sampled hypotheses per point for larger rigs.
        min_inliers: a consensus needs at least this many views (>= 2).
        fallback: when no hypothesis reaches ``min_inliers`` (all views disagree), keep the hypothesis pair with the
            lowest error (as the paper's baseline always answers); False: NaN and ``valid`` False.
        chunk: points per chunk (bounds memory and keeps the passes in cache; results do not depend on it).
            None: about 2^17 / (hypotheses x views x batch) points.
        method: linear solver, as ``triangulate`` (hypotheses and refit).

    Returns:
        ``Triangulation``; ``inliers`` (*, V, N) is the set used in the refit.
    """
    if threshold_px <= 0:
        raise ShapeError(f"threshold_px must be > 0, got {threshold_px}")
    if min_inliers < 2:
        raise ShapeError(f"min_inliers must be >= 2, got {min_inliers}")
    cams, points, weights = _check(cams, points, weights)
    if points.numel() == 0:
        return _empty(points)
    lead = points.shape[:-3]
    V, N = points.shape[-3], points.shape[-2]
    pi, pj = _pairs(V, points.device)
    n_pairs = pi.numel()
    if n_pairs == 0:
        raise ShapeError(f"points must have at least 2 views for RANSAC, got V = {V}")
    exhaustive = n_pairs <= max_pairs
    if exhaustive:
        H = n_pairs
        hyp = torch.arange(H, device=points.device).view(*([1] * len(lead)), H, 1).expand(*lead, H, N)
    else:
        H = n_hypotheses
        gen = torch.Generator(device="cpu").manual_seed(int(seed))
        hyp = torch.randint(0, n_pairs, (*lead, H, N), generator=gen).to(points.device)
    if chunk is not None and chunk < 1:
        raise ShapeError(f"chunk must be >= 1, got {chunk}")
    args = (threshold_px, min_inliers, fallback, chunk, method, pi, pj, exhaustive)
    L = math.prod(lead)
    per_item = H * V * N
    if L <= 1 or L * per_item <= 4 * _BLOCK:
        return _ransac(cams, points, weights, hyp, *args)
    # many small batch items: cache-sized groups of them (hypotheses were drawn for all, so results do not depend on it)
    group = max(1, (4 * _BLOCK) // per_item)
    flat = Cameras(
        cams.K.reshape(L, V, 3, 3),
        cams.R.reshape(L, V, 3, 3),
        cams.t.reshape(L, V, 3),
        cams.dist.reshape(L, V, 5),
        cams.size.reshape(L, V, 2),
        cams.names,
    )
    pts = points.reshape(L, V, N, 2)
    wts = None if weights is None else weights.reshape(L, V, N)
    hyp = hyp.reshape(L, H, N)
    parts = []
    for l0 in range(0, L, group):
        g = slice(l0, l0 + group)
        cg = Cameras(flat.K[g], flat.R[g], flat.t[g], flat.dist[g], flat.size[g], flat.names)
        parts.append(_ransac(cg, pts[g], None if wts is None else wts[g], hyp[g], *args))
    return Triangulation(
        torch.cat([q.points for q in parts]).reshape(*lead, N, 3),
        torch.cat([q.reprojection_error for q in parts]).reshape(*lead, V, N),
        torch.cat([q.n_views for q in parts]).reshape(*lead, N),
        torch.cat([q.valid for q in parts]).reshape(*lead, N),
        torch.cat([q.inliers for q in parts]).reshape(*lead, V, N),
    )


def _ransac(cams, points, weights, hyp, threshold_px, min_inliers, fallback, chunk, method, pi, pj, exhaustive):
    """RANSAC core on checked inputs; hyp (*, H, N) indexes the pairs (pi, pj)."""
    cams64, points, (xu, xv), w, usable, lead = _prepare(cams, points, weights, checked=True)
    V, N = points.shape[-3], points.shape[-2]
    H = hyp.shape[-2]
    P, c, s = _normalised_projections(cams64)
    coef = _coefficients(xu, xv)  # (*, V, 4, N)
    Q = _quadrics(P)  # (*, V, 16, 4)
    Mv = Q @ coef  # (*, V, 16, N) unweighted per-view normal matrices, planar
    if chunk is None:
        chunk = max(256, (2 * _BLOCK) // max(1, H * V * math.prod(lead)))
    usable_f = usable.to(torch.float64)
    best_inl = torch.zeros_like(usable)
    obs = points.to(torch.float64)
    ou, ov = obs[..., 0].unsqueeze(-3), obs[..., 1].unsqueeze(-3)  # (*, 1, V, N)
    for n0 in range(0, N, chunk):
        sl = slice(n0, min(N, n0 + chunk))
        h = hyp[..., sl]  # (*, H, n)
        hi, hj = pi[h], pj[h]
        Mc = Mv[..., sl]
        if exhaustive:
            Mh = Mc.index_select(-3, pi) + Mc.index_select(-3, pj)  # (*, H, 16, n)
        else:
            shape = (*hi.shape[:-1], 16, hi.shape[-1])
            Mh = torch.gather(Mc, -3, hi.unsqueeze(-2).expand(shape)) + torch.gather(
                Mc, -3, hj.unsqueeze(-2).expand(shape)
            )
        uc = usable_f[..., sl]
        pair_ok = (torch.gather(uc, -2, hi) * torch.gather(uc, -2, hj)) > 0  # (*, H, n)
        Xh, okh = _solve(Mh, c.unsqueeze(-2), s.unsqueeze(-1), method)  # (*, H, n, 3)
        okh = okh & pair_ok
        pu, pv, _ = _project_planar(cams64, Xh, hypotheses=True)  # (*, H, V, n)
        err = torch.hypot(pu - ou[..., sl], pv - ov[..., sl])
        inl = (err < threshold_px) & usable[..., sl].unsqueeze(-3) & okh.unsqueeze(-2)
        count = inl.sum(-2).to(torch.float64)  # (*, H, n)
        trunc = torch.where(inl, err / threshold_px, torch.ones_like(err)).sum(-2) / (V + 1)
        score = torch.where(okh, count - trunc, torch.full_like(count, -1e9))
        best = score.argmax(-2, keepdim=True)  # (*, 1, n)
        best_count = torch.gather(count, -2, best).squeeze(-2)
        chosen = torch.gather(inl, -3, best.unsqueeze(-2).expand(*best.shape[:-2], 1, V, best.shape[-1])).squeeze(-3)
        if fallback:
            # hypothesis pair with the lowest mean error over its own two views
            e_i = torch.gather(err, -2, hi.unsqueeze(-2)).squeeze(-2)
            e_j = torch.gather(err, -2, hj.unsqueeze(-2)).squeeze(-2)
            pe = torch.where(okh, torch.nan_to_num(e_i + e_j, nan=float("inf")), torch.full_like(e_i, float("inf")))
            fb = pe.argmin(-2, keepdim=True)
            fi = torch.gather(hi, -2, fb).squeeze(-2)
            fj = torch.gather(hj, -2, fb).squeeze(-2)
            views = torch.arange(V, device=points.device).view(*([1] * len(lead)), V, 1)
            pair_mask = ((views == fi.unsqueeze(-2)) | (views == fj.unsqueeze(-2))) & usable[..., sl]
            chosen = torch.where((best_count >= min_inliers).unsqueeze(-2), chosen, pair_mask)
        else:
            chosen = chosen & (best_count >= min_inliers).unsqueeze(-2)
        # no usable pair at all (fewer than two usable views): report the usable views, the result is invalid anyway
        chosen = torch.where(okh.any(-2).unsqueeze(-2), chosen, usable[..., sl])
        best_inl[..., sl] = chosen
    wr = w * best_inl.to(w.dtype)
    M = _normal_matrix(coef, Q, wr * wr)
    X, ok = _solve(M, c, s, method)
    return _finish(cams64, points, X, ok, best_inl & usable, points.dtype)
