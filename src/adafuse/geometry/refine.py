"""Non-linear refinement of triangulated points: batched Levenberg-Marquardt on the pixel reprojection error.

The cost of one point is ``sum_v w_v^2 rho(|pi_v(X) - x_v|^2)`` where ``pi_v`` is the full projection of view ``v``
(``Cameras.project``: OpenCV distortion included, so no undistortion of the observations is needed), ``x_v`` the
observed pixels (with distortion), ``w_v`` the view's weight (as the DLT's row weights: for the squared loss the cost
is the DLT's with pixel errors in place of depth x pixel errors) and ``rho`` a loss of the squared pixel distance:

- ``"squared"``: ``rho(s) = s`` (the maximum-likelihood point under Gaussian pixel noise);
- ``"huber"``: ``rho(s) = s`` for ``s <= d^2``, ``2 d sqrt(s) - d^2`` beyond (``d = scale_px``);
- ``"cauchy"``: ``rho(s) = d^2 log(1 + s / d^2)``.

These are scipy.optimize.least_squares's losses (``f_scale = d``) applied to each view's pixel distance. Every point
is solved at once with its own damping (a 3x3 system per point, closed form), for a fixed number of iterations:
robust losses are handled by iteratively reweighted Gauss-Newton steps, a step is kept only where it lowers the
point's cost. Written here because no library runs many small independent LM problems vectorised in torch.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras, check_shape
from adafuse.geometry.triangulation import Triangulation, _check, _empty, _finish

__all__ = ["LOSSES", "refine_points"]

LOSSES = ("squared", "huber", "cauchy")
_BLOCK = 32768  # view x point elements per block: the ~60 planar passes of one iteration stay in the CPU cache


def _rho(s: Tensor, loss: str, d: float) -> tuple[Tensor, Tensor, Tensor]:
    """Loss of squared pixel distances s (any shape) -> (rho(s), rho'(s), rho''(s))."""
    if loss == "squared":
        return s, torch.ones_like(s), torch.zeros_like(s)
    d2 = d * d
    if loss == "huber":
        r = s.clamp_min(1e-300).sqrt()
        inside = s <= d2
        one = torch.ones_like(s)
        return (
            torch.where(inside, s, 2 * d * r - d2),
            torch.where(inside, one, d / r),
            torch.where(inside, 0 * one, -0.5 * d / (r * s.clamp_min(1e-300))),
        )
    q = 1 / (1 + s / d2)  # cauchy
    return d2 * torch.log1p(s / d2), q, -q * q / d2


def _project_jac(cams: Cameras, X: Tensor):
    """Pixels and their Jacobian for every view: cams (*, V) float64, X (*, N, 3) ->
    u, v (*, V, N), J (*, V, N, 2, 3) as three pairs of planar (*, V, N) tensors (du/dX_i, dv/dX_i) and the mask
    ``front`` (*, V, N) of points in front of the camera (behind it u, v, J are finite but meaningless)."""
    R, t, K, dist = cams.R, cams.t, cams.K, cams.dist
    Xt = X.transpose(-1, -2).unsqueeze(-3)  # (*, 1, 3, N)
    xc = R @ Xt + t.unsqueeze(-1)  # (*, V, 3, N)
    z = xc[..., 2, :]
    front = z > 0
    iz = torch.where(front, 1 / z, torch.zeros_like(z))  # 0, not NaN, behind the camera: no NaN passes later
    a, b = xc[..., 0, :] * iz, xc[..., 1, :] * iz
    k1, k2, p1, p2, k3 = (c.unsqueeze(-1) for c in dist.unbind(-1))
    aa, bb, ab = a * a, b * b, a * b
    r2 = aa + bb
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    xd = a * rad + 2 * p1 * ab + p2 * (r2 + 2 * aa)
    yd = b * rad + p1 * (r2 + 2 * bb) + 2 * p2 * ab
    # d(distorted)/d(a, b)
    xa = rad + 2 * aa * drad + 2 * p1 * b + 6 * p2 * a
    xb = 2 * ab * drad + 2 * p1 * a + 2 * p2 * b
    ya = xb
    yb = rad + 2 * bb * drad + 6 * p1 * b + 2 * p2 * a
    k00, k01, k02 = K[..., 0, 0, None], K[..., 0, 1, None], K[..., 0, 2, None]
    k10, k11, k12 = K[..., 1, 0, None], K[..., 1, 1, None], K[..., 1, 2, None]
    u = k00 * xd + k01 * yd + k02
    v = k10 * xd + k11 * yd + k12
    # M = K[:2, :2] @ d(distorted)/d(a, b); d(a, b)/dX = (R_{0,1} - (a, b) R_2) / z
    m00, m01 = k00 * xa + k01 * ya, k00 * xb + k01 * yb
    m10, m11 = k10 * xa + k11 * ya, k10 * xb + k11 * yb
    Jrows = []
    for i in range(3):
        r0, r1, r2_ = R[..., 0, i, None], R[..., 1, i, None], R[..., 2, i, None]
        da = (r0 - a * r2_) * iz
        db = (r1 - b * r2_) * iz
        Jrows.append((m00 * da + m01 * db, m10 * da + m11 * db))
    return u, v, Jrows, front


def _cost_and_system(cams, X, ou, ov, w2, loss, d, alpha: float = 0.0, with_system: bool = True,
                     with_inside: bool = False):
    """Cost (*, N) and, with ``with_system``, the damped-system parts H (6 planar (*, N)) and g (3 planar); with
    ``with_inside`` also (*, N) bool: every used view inside the Huber loss's quadratic part (there the reweighted and
    the full-curvature systems are the same).

    H is the Gauss-Newton matrix with the robust loss's second-order term along each view's residual (Triggs et
    al., "Bundle adjustment: a modern synthesis", 4.3): per view ``J^T (rho' I + 2 rho'' r r^T) J`` with the
    curvature along ``r``, ``rho' + 2 s rho''``, clamped below at ``alpha rho'`` so H stays positive definite.
    ``alpha = 1`` is plain reweighting (``rho' J^T J``, IRLS): robust far from the optimum but only linearly
    convergent once a view is in the loss's outer region; ``alpha = 0`` is the full Newton curvature (fast near it).
    """
    u, v, J, front = _project_jac(cams, X)
    ru, rv = u - ou, v - ov
    s = ru * ru + rv * rv
    used = w2 > 0
    s0 = torch.where(used, s, torch.zeros_like(s))  # unused views: no cost (w2 = 0 there too)
    rho, d1, d2 = _rho(s0, loss, d)
    cost = (w2 * rho).sum(-2)
    cost = torch.where((used & ~front).any(-2), torch.full_like(cost, float("inf")), cost)  # behind a used camera
    if not with_system:
        return cost, None, None
    om = w2 * d1
    Ju = [j[0] for j in J]
    Jv = [j[1] for j in J]
    Jr = [Ju[i] * ru + Jv[i] * rv for i in range(3)]  # J^T r per view
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    H = [(Ju[i] * Ju[k] + Jv[i] * Jv[k]) * om for i, k in pairs]
    if loss != "squared":
        # (clamped radial curvature - rho') / s, times w^2: the rank-one correction along r
        radial = torch.maximum(d1 + 2 * s0 * d2, alpha * d1)  # alpha: a number or (N,) per point
        c = torch.where(s0 > 0, w2 * (radial - d1) / s0.clamp_min(1e-300), torch.zeros_like(s))
        H = [h + c * Jr[i] * Jr[k] for h, (i, k) in zip(H, pairs)]
    H = [h.sum(-2) for h in H]
    g = [(om * Jr[i]).sum(-2) for i in range(3)]
    if with_inside:
        return cost, H, g, (s0 <= d * d).all(-2) if loss == "huber" else torch.zeros_like(cost, dtype=torch.bool)
    return cost, H, g


def _solve3(H: list[Tensor], g: list[Tensor], lam: Tensor) -> Tensor:
    """Step ``-(H + lam diag(H))^-1 g`` for symmetric 3x3 H (planar a, b, c, d, e, f = H00, 01, 02, 11, 12, 22)."""
    a, b, c, d, e, f = H
    a, d, f = a * (1 + lam), d * (1 + lam), f * (1 + lam)
    A11, A12, A13 = d * f - e * e, c * e - b * f, b * e - c * d
    A22, A23, A33 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A11 + b * A12 + c * A13
    det = torch.where(det.abs() > 1e-300, det, torch.ones_like(det))
    r0, r1, r2 = g
    step = torch.stack(
        [A11 * r0 + A12 * r1 + A13 * r2, A12 * r0 + A22 * r1 + A23 * r2, A13 * r0 + A23 * r1 + A33 * r2], -1
    )
    return -torch.nan_to_num(step / det.unsqueeze(-1))


def _refine_block(cams64, ou, ov, w2, X, loss, d, iterations, xtol):
    """LM on one block: cams (*, V), ou, ov, w2 (*, V, n), X (*, n, 3) float64 -> X (*, n, 3).

    Robust losses: the first half of the iterations reweight (IRLS, safe from a start that an outlier view pulled
    away), the rest use the full curvature (fast final convergence). The block stops early once every kept step is
    below ``xtol`` (an IRLS phase that has converged hands over to the full curvature at once)."""
    irls = iterations // 2 + 1 if loss != "squared" else 0
    cost, H, g = _cost_and_system(cams64, X, ou, ov, w2, loss, d, alpha=1.0 if irls else 0.0)
    lam = torch.full_like(cost, 1e-3)
    for i in range(iterations):
        step = _solve3(H, g, lam)
        Xn = X + step
        alpha = 1.0 if i + 1 < irls else 0.0
        cost_n, Hn, gn = _cost_and_system(cams64, Xn, ou, ov, w2, loss, d, alpha=alpha)
        better = cost_n <= cost  # inf (behind a used camera) is never better, NaN neither
        X = torch.where(better.unsqueeze(-1), Xn, X)
        cost = torch.where(better, cost_n, cost)
        if i + 1 == iterations:
            break
        converged = bool((step.abs().amax(-1) <= xtol).all())  # rejected steps too: lam grows until they are tiny
        if converged and i + 1 >= irls:
            break
        if converged or i + 1 == irls:  # switching curvature: the kept system must be rebuilt at the kept points
            irls = min(irls, i + 1)
            cost, H, g = _cost_and_system(cams64, X, ou, ov, w2, loss, d, alpha=0.0)
            lam = torch.full_like(cost, 1e-3)  # fresh damping for the new curvature
            continue
        H = [torch.where(better, hn, h) for hn, h in zip(Hn, H)]
        g = [torch.where(better, gn_, g_) for gn_, g_ in zip(gn, g)]
        lam = torch.where(better, lam * 0.2, lam * 10).clamp(1e-9, 1e9)
    return X


def _refine_active(cams64, ou, ov, w2, X, loss, d, iterations, xtol):
    """LM as ``_refine_block`` for one rig (V,) with every point on its own schedule: ou, ov, w2 (V, n), X (n, 3).

    Each point leaves the computation once its step is below ``xtol`` in its last phase (IRLS, then full
    curvature, for robust losses), so later iterations only cost the points still moving (a block of thousands of
    points otherwise runs every iteration for its slowest point). A Huber point whose views are all inside the
    quadratic part has the same system in both phases: it changes phase without a rebuild, and leaves at once when
    its IRLS step was already below ``xtol``. Otherwise the same steps and decisions per point as ``_refine_block``.
    The state of the moving points is kept compacted (``*a`` tensors, ``idx`` their places in ``X``)."""
    n = X.shape[0]
    irls_n = iterations // 2 + 1 if loss != "squared" else 0
    X = X.clone()
    idx = torch.arange(n, device=X.device)  # the points still moving
    Xa = X
    irl = torch.full((n,), irls_n > 0, dtype=torch.bool, device=X.device)  # in the IRLS phase
    left = torch.full((n,), irls_n, dtype=torch.long, device=X.device)  # IRLS iterations a point may still take
    oa, va, wa = ou, ov, w2  # the observations of the points still moving

    cost, H, g, inside = _cost_and_system(cams64, Xa, oa, va, wa, loss, d, alpha=irl.to(torch.float64),
                                          with_inside=True)
    lam = torch.full_like(cost, 1e-3)
    for i in range(iterations):
        step = _solve3(H, g, lam)
        Xn = Xa + step
        left = left - irl.long()
        # the candidate's system with the curvature of the next iteration: IRLS while the point has IRLS left
        switch_now = irl & (left <= 0)
        nxt = irl & ~switch_now
        cost_n, Hn, gn, inside_n = _cost_and_system(cams64, Xn, oa, va, wa, loss, d, alpha=nxt.to(torch.float64),
                                                    with_inside=True)
        better = cost_n <= cost
        Xa = torch.where(better.unsqueeze(-1), Xn, Xa)
        cost = torch.where(better, cost_n, cost)
        if i + 1 == iterations:
            break
        small = step.abs().amax(-1) <= xtol
        inside = torch.where(better, inside_n, inside)
        switch = irl & (small | switch_now)  # IRLS over: full curvature from here
        done = small & (~irl | inside)  # converged in its last phase (or in a phase equal to it): leaves
        rebuild = switch & ~inside & ~done  # the kept point's system again, with the full curvature
        H = [torch.where(better, hn, h) for hn, h in zip(Hn, H)]
        g = [torch.where(better, gn_, g_) for gn_, g_ in zip(gn, g)]
        lam = torch.where(better, lam * 0.2, lam * 10).clamp(1e-9, 1e9)
        irl = irl & ~switch
        if bool(rebuild.any()):
            c2, H2, g2 = _cost_and_system(cams64, Xa[rebuild], oa[:, rebuild], va[:, rebuild], wa[:, rebuild], loss,
                                          d, alpha=0.0)
            cost = cost.masked_scatter(rebuild, c2)
            H = [h.masked_scatter(rebuild, h2) for h, h2 in zip(H, H2)]
            g = [g_.masked_scatter(rebuild, g2_) for g_, g2_ in zip(g, g2)]
            lam = torch.where(rebuild, torch.full_like(lam, 1e-3), lam)
        if bool(done.any()):
            X[idx[done]] = Xa[done]
            keep = ~done
            idx, Xa, cost, lam, inside, irl, left = (a[keep] for a in (idx, Xa, cost, lam, inside, irl, left))
            oa, va, wa = oa[:, keep], va[:, keep], wa[:, keep]
            H = [h[keep] for h in H]
            g = [g_[keep] for g_ in g]
            if idx.numel() == 0:
                return X
    X[idx] = Xa
    return X


def _solve_blocks(cams64, ou, ov, w2, X, loss, d, iterations, xtol, shared):
    """Cache-sized blocks of points: ou, ov, w2 (*, V, N), X (*, N, 3) -> X (*, N, 3).

    With ``shared`` cameras (one rig for the whole batch) the batch dims are folded into the points first, so a block
    is a few thousand points whatever the batch shape."""
    lead, V, N = ou.shape[:-2], ou.shape[-2], ou.shape[-1]
    if shared and len(lead) > 0:
        L = math.prod(lead)
        fold = lambda a: a.reshape(L, V, N).transpose(0, 1).reshape(V, L * N)  # noqa: E731
        cams1 = _first_rig(cams64, V)
        Xf = _solve_blocks(cams1, fold(ou), fold(ov), fold(w2), X.reshape(L * N, 3), loss, d, iterations, xtol, False)
        return Xf.reshape(*lead, N, 3)
    step = max(256, _BLOCK // max(1, V * math.prod(lead)))
    block = _refine_active if len(lead) == 0 and len(cams64.shape) == 1 else _refine_block
    parts = [
        block(cams64, ou[..., sl], ov[..., sl], w2[..., sl], X[..., sl, :], loss, d, iterations, xtol)
        for sl in (slice(n0, n0 + step) for n0 in range(0, N, step))
    ]
    return torch.cat(parts, -2) if len(parts) > 1 else parts[0]


def _first_rig(cams: Cameras, V: int) -> Cameras:
    """The (V,) cameras of a batch of identical rigs (*, V)."""
    f = lambda a, k: a.reshape(-1, V, *a.shape[-k:])[0]  # noqa: E731
    return Cameras(f(cams.K, 2), f(cams.R, 2), f(cams.t, 1), f(cams.dist, 1), f(cams.size, 1), cams.names)


def refine_points(
    cams: Cameras,
    points: Tensor,
    weights: Tensor | None,
    X0: Tensor,
    loss: str = "squared",
    scale_px: float = 10.0,
    iterations: int = 10,
    xtol: float = 1e-9,
) -> Triangulation:
    """Refine 3D points by minimising their (robust, weighted) pixel reprojection error, all points at once.

    Args:
        cams: cameras (*, V).
        points: (*, V, N, 2) observed image pixels with distortion; NaN = missing view.
        weights: (*, V, N) non-negative view weights (0 = ignored), as ``triangulate``'s; None: 1.
        X0: (*, N, 3) start points, metres (e.g. ``triangulate(...).points``); NaN starts stay NaN (not valid).
        loss: ``"squared"``, ``"huber"`` or ``"cauchy"`` of each view's pixel distance (see the module docstring).
        scale_px: the robust loss's scale ``d`` in pixels (unused by ``"squared"``).
        iterations: at most this many Levenberg-Marquardt iterations (each one projection with Jacobian of every
            view); a block of points stops earlier once all its steps are below ``xtol``.
        xtol: step size (world units, metres) below which a point counts as converged.

    Returns:
        ``Triangulation`` of the refined points: points (*, N, 3), reprojection_error (*, V, N) px, n_views (*, N),
        valid (*, N) (a finite start, >= 2 used views, in front of them), inliers (*, V, N) = the used views.
    """
    if loss not in LOSSES:
        raise ShapeError(f"loss must be one of {LOSSES}, got {loss!r}")
    if not (isinstance(scale_px, (int, float)) and math.isfinite(scale_px) and scale_px > 0):
        raise ShapeError(f"scale_px must be a finite number > 0, got {scale_px!r}")
    if not isinstance(iterations, int) or iterations < 0:
        raise ShapeError(f"iterations must be an int >= 0, got {iterations!r}")
    if not (isinstance(xtol, (int, float)) and xtol >= 0):
        raise ShapeError(f"xtol must be a number >= 0, got {xtol!r}")
    shared = isinstance(cams, Cameras) and math.prod(cams.shape[:-1]) == 1  # one rig for every batch item
    cams, points, weights = _check(cams, points, weights)
    check_shape("X0", X0, (None, 3))
    lead, N = points.shape[:-3], points.shape[-2]
    try:
        X0 = X0.expand(*lead, N, 3)
    except RuntimeError:
        raise ShapeError(f"X0 must have shape (*, N, 3) = {(*lead, N, 3)}, got {tuple(X0.shape)}") from None
    if points.numel() == 0:
        return _empty(points)
    cams64 = cams.to(dtype=torch.float64)
    obs = points.to(torch.float64)
    finite = torch.isfinite(obs).all(-1)
    w = finite.to(torch.float64) if weights is None else torch.where(finite, weights.to(torch.float64), 0.0)
    w2 = w * w
    ou, ov = torch.nan_to_num(obs[..., 0]), torch.nan_to_num(obs[..., 1])
    X = X0.to(torch.float64)
    start_ok = torch.isfinite(X).all(-1)
    X = torch.where(start_ok.unsqueeze(-1), X, 0.0)
    X = _solve_blocks(cams64, ou, ov, w2, X, loss, float(scale_px), iterations, float(xtol), shared)
    ok = start_ok & torch.isfinite(X).all(-1)
    return _finish(cams64, points, X, ok, finite & (w > 0), points.dtype)
