"""Consensus before and besides RANSAC, batched: Pose2Sim's camera-exclusion rule, left/right swaps undone.

Pose2Sim (``triangulation_from_best_cameras``) triangulates every joint with its confidence-weighted DLT from all
cameras; while the mean reprojection error of the cameras used is above a threshold, it tries every way of leaving
out one more camera and keeps the best subset of that level, down to a minimum number of cameras. The rule here is
the same, computed for every point and subset at once (no Python loop over points): the weighted normal matrix of a
subset is the sum of its views' matrices, so every subset is one matrix product and one closed-form 3x3 solve.

Difference from Pose2Sim's code: the levels count *usable* views left out (a view already missing for a point is
not a candidate), and a point that never gets below the threshold keeps the best subset of its last level (two
views by default), as Pose2Sim does.
"""

from __future__ import annotations

import math
from itertools import combinations

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras
from adafuse.geometry.triangulation import (
    Triangulation,
    _check,
    _coefficients,
    _empty,
    _finish,
    _normal_matrix,
    _normalised_projections,
    _prepare,
    _project_planar,
    _quadrics,
    _solve,
    triangulate_ransac,
)

__all__ = ["triangulate_exclusion", "undo_swaps"]

_BLOCK = 1 << 17  # subset x view x point elements per chunk


def _subsets(V: int, max_excluded: int, device) -> Tensor:
    """(S, V) bool masks of the views *kept*: every subset leaving out 0..max_excluded views (level order)."""
    masks = []
    for k in range(max_excluded + 1):
        for out in combinations(range(V), k):
            m = [True] * V
            for v in out:
                m[v] = False
            masks.append(m)
    return torch.tensor(masks, dtype=torch.bool, device=device)


def triangulate_exclusion(
    cams: Cameras,
    points: Tensor,
    weights: Tensor | None = None,
    threshold_px: float = 15.0,
    min_views: int = 2,
    max_excluded: int | None = None,
) -> Triangulation:
    """Pose2Sim's camera exclusion: leave out ever more views until the mean reprojection error is below a threshold.

    Args:
        cams: cameras (*, V).
        points: (*, V, N, 2) image pixels with distortion; NaN = missing view.
        weights: (*, V, N) DLT row weights (Pose2Sim: the 2D likelihoods), 0 = ignored; None: 1.
        threshold_px: Pose2Sim's ``error_threshold_triangulation`` (mean pixel error of the views used).
        min_views: Pose2Sim's ``min_cameras_for_triangulation`` (>= 2).
        max_excluded: leave out at most this many views (None: down to ``min_views``). The subsets of a level are
            ``C(V, k)``; a rig of more than 8 views needs a bound (the number of subsets is checked).

    Returns:
        ``Triangulation``; ``inliers`` (*, V, N) are the views of the chosen subset.
    """
    if not (isinstance(threshold_px, (int, float)) and threshold_px > 0):
        raise ShapeError(f"threshold_px must be > 0, got {threshold_px!r}")
    if not isinstance(min_views, int) or min_views < 2:
        raise ShapeError(f"min_views must be an int >= 2, got {min_views!r}")
    cams, points, weights = _check(cams, points, weights)
    if points.numel() == 0:
        return _empty(points)
    V, N = points.shape[-3], points.shape[-2]
    kmax = max(0, V - min_views) if max_excluded is None else min(int(max_excluded), max(0, V - min_views))
    n_sub = sum(math.comb(V, k) for k in range(kmax + 1))
    if n_sub > 4096:
        raise ShapeError(f"{V} views with up to {kmax} left out is {n_sub} subsets; pass max_excluded (<= 4096 subsets)")
    keep = _subsets(V, kmax, points.device)  # (S, V)
    cams64, points, (xu, xv), w, usable, lead = _prepare(cams, points, weights, checked=True)
    P, c, s = _normalised_projections(cams64)
    Q = _quadrics(P)
    coef = _coefficients(xu, xv)
    Mv = Q @ (coef * (w * w).unsqueeze(-2))  # (*, V, 16, N) weighted per-view normal matrices
    obs = points.to(torch.float64)
    ou, ov = obs[..., 0].unsqueeze(-3), obs[..., 1].unsqueeze(-3)  # (*, 1, V, N)
    S = keep.shape[0]
    keep_f = keep.to(torch.float64)
    chunk = max(64, _BLOCK // max(1, S * V * math.prod(lead)))
    chosen = torch.empty_like(usable)
    for n0 in range(0, N, chunk):
        sl = slice(n0, n0 + chunk)
        u = usable[..., sl]  # (*, V, n)
        Mc = Mv[..., sl]
        n = Mc.shape[-1]
        Ms = (keep_f @ Mc.flatten(-2)).unflatten(-1, (16, n))  # (*, S, 16, n)
        X, ok = _solve(Ms, c.unsqueeze(-2), s.unsqueeze(-1), "linear")  # (*, S, n, 3)
        pu, pv, _ = _project_planar(cams64, X, hypotheses=True)  # (*, S, V, n)
        err = torch.hypot(pu - ou[..., sl], pv - ov[..., sl])
        used = keep.view(S, V, 1) & u.unsqueeze(-3)  # (*, S, V, n)
        n_used = used.sum(-2)  # (*, S, n)
        mean_err = torch.where(used, torch.nan_to_num(err, nan=float("inf")), 0.0).sum(-2) / n_used.clamp_min(1)
        level = (~keep.view(S, V, 1) & u.unsqueeze(-3)).sum(-2)  # usable views left out: (*, S, n)
        cand = ok & (n_used >= min_views)  # subsets that differ only in views missing anyway tie: argmin takes one
        inf = torch.full_like(mean_err, float("inf"))
        e = torch.where(cand, mean_err, inf)
        big = S * V + 1
        # first level with an error below the threshold; else the last level a point can reach
        below = cand & (e <= threshold_px)
        first = torch.where(below, level, torch.full_like(level, big)).amin(-2, keepdim=True)
        last = torch.where(cand, level, torch.full_like(level, -1)).amax(-2, keepdim=True)
        target = torch.where(first < big, first, last)
        score = torch.where(cand & (level == target), e, inf)
        best = score.argmin(-2, keepdim=True)  # (*, 1, n)
        pick = torch.gather(used, -3, best.unsqueeze(-2).expand(*best.shape[:-2], 1, V, n)).squeeze(-3)
        none = ~cand.any(-2)  # fewer than min_views usable views: report them, the result is invalid
        chosen[..., sl] = torch.where(none.unsqueeze(-2), u, pick)
    wr = w * chosen.to(w.dtype)
    M = _normal_matrix(coef, Q, wr * wr)
    X, ok = _solve(M, c, s, "linear")
    n_ok = chosen.sum(-2) >= min_views
    return _finish(cams64, points, X, ok & n_ok, chosen, points.dtype)


# ---- left/right swaps -----------------------------------------------------------------------------------------------
def _consensus(cams: Cameras, pts: Tensor, w: Tensor, threshold_px: float) -> tuple[Tensor, Tensor]:
    """RANSAC over every view: (*, N) inlier views (0 where none) and the robust cost (px, errors capped)."""
    t = triangulate_ransac(cams, pts, w, threshold_px=threshold_px, fallback=False)
    n = torch.where(t.valid, t.n_views, torch.zeros_like(t.n_views))
    err = torch.nan_to_num(t.reprojection_error.to(torch.float64), nan=threshold_px).clamp_max(threshold_px)
    return n, torch.where(w > 0, err, torch.zeros_like(err)).sum(-2)


def undo_swaps(
    cams: Cameras,
    points: Tensor,
    weights: Tensor | None,
    pairs: Tensor,
    ratio: float = 0.5,
    min_px: float = 10.0,
    passes: int = 2,
    threshold_px: float = 20.0,
) -> tuple[Tensor, Tensor | None, Tensor]:
    """Undo left/right swaps per view: keep, for every paired joint of every view, the labelling the others agree on.

    For a pair (a, b) (left and right knee, ...) and a view v, both joints are triangulated from the *other* views
    by RANSAC (``triangulate_ransac`` with v's weights 0, so a second swapped or wrong view among them is left out,
    where a plain DLT would be pulled by it) and projected into v. With ``e_keep`` the summed pixel distance of v's
    a and b detections to those projections and ``e_swap`` the same with a and b exchanged, v's pair is a candidate
    when ``e_swap < ratio * e_keep`` and ``e_keep > min_px``. A candidate is swapped only when the whole rig agrees:
    RANSAC over every view (v included) of a and b with v's pair exchanged must find at least as many inlier views
    in all as with the labels as given, and a robust cost (every usable view's pixel error, capped at
    ``threshold_px``) lower by more than ``min_px``. On a clean scene the given labels make every view an inlier
    at the noise level, so nothing is swapped however poorly the views left over determine a leave-one-out point
    (a swapped view among only three others can pull that point onto the wrong side). Each pass swaps at most one view per pair
    and point (the one with the most inliers gained, then the lowest cost); a pair needs both joints in v and a
    consensus of at least two other views.

    Args:
        cams: cameras (*, V).
        points: (*, V, J, 2) 2D joints in image pixels with distortion, NaN = missing.
        weights: (*, V, J) DLT weights (0 = ignored; swapped with their joints) or None.
        pairs: (P, 2) int64 joint indices (``adafuse.data.joints.left_right_pairs``).
        ratio: the swapped labelling must be this much closer to the other views' leave-one-out points.
        min_px: the kept labelling must be off by more than this (left and right seen nearly on top of each other
            are never swapped: it would not matter), and the swap must lower the whole rig's robust cost by more.
        passes: at most this many swaps per pair and point.
        threshold_px: inlier threshold of the leave-one-out and the whole-rig RANSAC, image pixels.

    Returns:
        points (*, V, J, 2) and weights (*, V, J) with the swaps undone, and ``swapped`` (*, V, J) bool (True on
        both joints of a swapped pair).
    """
    if not isinstance(pairs, Tensor) or pairs.dim() != 2 or pairs.shape[-1] != 2:
        raise ShapeError(f"pairs must be a (P, 2) tensor of joint indices, got {getattr(pairs, 'shape', pairs)}")
    if not (0 < ratio <= 1) or min_px < 0 or passes < 0 or threshold_px <= 0:
        raise ShapeError(f"need 0 < ratio <= 1, min_px >= 0, passes >= 0 and threshold_px > 0, got {ratio}, {min_px}, "
                         f"{passes}, {threshold_px}")
    cams, points, weights = _check(cams, points, weights)
    V, J = points.shape[-3], points.shape[-2]
    swapped = torch.zeros(points.shape[:-1], dtype=torch.bool, device=points.device)
    if points.numel() == 0 or pairs.numel() == 0 or V < 3:
        return points, weights, swapped
    pairs = pairs.to(device=points.device, dtype=torch.long)
    if int(pairs.min()) < 0 or int(pairs.max()) >= J:
        raise ShapeError(f"pairs index joints 0..{J - 1}, got {pairs.min().item()}..{pairs.max().item()}")
    a, b = pairs[:, 0], pairs[:, 1]
    P = a.numel()
    ab = torch.cat([a, b])  # (2P,) the paired joints: only they are triangulated
    views = torch.arange(V, device=points.device)
    other = torch.cat([torch.arange(P, 2 * P), torch.arange(P)]).to(points.device)  # a <-> b within ab
    for _ in range(passes):
        pts = points[..., ab, :]  # (*, V, 2P, 2)
        finite = torch.isfinite(pts).all(-1)
        base = finite.to(torch.float64) if weights is None else torch.where(
            finite, weights[..., ab].to(torch.float64), torch.zeros((), dtype=torch.float64))
        X, ok = [], []
        for v in range(V):  # leave view v out: its weights 0
            wv = base.clone()
            wv[..., v, :] = 0.0
            tri = triangulate_ransac(cams, pts, wv, threshold_px=threshold_px, fallback=False)
            X.append(tri.points)
            ok.append(tri.valid & (tri.n_views >= 2))
        X = torch.stack(X, -3)  # (*, V, 2P, 3): view v's leave-one-out joints
        ok = torch.stack(ok, -2)  # (*, V, 2P)
        # the whole rig's consensus with v's labels as given and with v's pair exchanged (per joint: inlier views,
        # and the robust cost: every usable view's pixel error capped at the threshold)
        n_keep, c_keep = _consensus(cams, pts, base, threshold_px)  # (*, 2P)
        n_swap, c_swap = [], []
        for v in range(V):
            sw_pts, sw_w = pts.clone(), base.clone()
            sw_pts[..., v, :, :] = pts[..., v, other, :]
            sw_w[..., v, :] = base[..., v, other]
            n, c = _consensus(cams, sw_pts, sw_w, threshold_px)
            n_swap.append(n)
            c_swap.append(c)
        n_swap, c_swap = torch.stack(n_swap, -2), torch.stack(c_swap, -2)  # (*, V, 2P)
        proj = cams.to(dtype=torch.float64).project(torch.nan_to_num(X.to(torch.float64)))
        obs = pts.to(torch.float64)
        d = lambda i, k: (proj[..., i, :] - obs[..., k, :]).norm(dim=-1)  # noqa: E731
        A, Bm = slice(0, P), slice(P, 2 * P)
        e_keep = d(A, A) + d(Bm, Bm)  # (*, V, P)
        e_swap = d(A, Bm) + d(Bm, A)
        have = (base > 0)
        valid = have[..., A] & have[..., Bm] & ok[..., A] & ok[..., Bm]
        e_keep, e_swap = torch.nan_to_num(e_keep, nan=0.0), torch.nan_to_num(e_swap, nan=float("inf"))
        more = (n_swap[..., A] + n_swap[..., Bm]) - (n_keep[..., A] + n_keep[..., Bm]).unsqueeze(-2)  # (*, V, P)
        cost = c_swap[..., A] + c_swap[..., Bm]
        drop = (c_keep[..., A] + c_keep[..., Bm]).unsqueeze(-2) - cost
        fire = valid & (e_swap < ratio * e_keep) & (e_keep > min_px) & (more >= 0) & (drop > min_px)
        # the view whose exchange the whole rig agrees with most (more inlier views, then the lower robust cost)
        big = 4 * V * threshold_px + 1
        gain = torch.where(fire, more * big - cost, torch.full_like(cost, -float("inf")))
        best = gain.argmax(-2, keepdim=True)  # (*, 1, P): one view per pair and pass
        one = (views.view(V, 1) == best) & fire  # (*, V, P)
        if not bool(one.any()):
            break
        flip = torch.zeros_like(swapped)
        flip[..., a] |= one
        flip[..., b] |= one
        mate = torch.arange(J, device=points.device)
        mate[a], mate[b] = b, a
        points = torch.where(flip.unsqueeze(-1), points[..., mate, :], points)
        if weights is not None:
            weights = torch.where(flip, weights[..., mate], weights)
        swapped = swapped ^ flip
    return points, weights, swapped
