"""The epipolar line-max: the inner term of the paper's Eq. 5 and Eq. 7.

``M[v, u](x) = max_{x' in I^u(x)} H^u(x')``: for every pixel ``x`` of view ``v``, the largest response of view
``u``'s heatmap on the epipolar line ``l = F[u, v] x`` of ``x`` in view ``u`` (``x_u^T F[u, v] x_v = 0``, see
``adafuse.geometry.epipolar``). Pixels are heatmap pixels, (0, 0) the centre of the top-left cell.

The line is sampled as in the official implementation: ``w + h`` nearest-neighbour samples along the whole line, one
per integer column ``x'`` (row ``round(y(x'))``) and one per integer row ``y'`` (column ``round(x(y'))``); a sample
that falls outside the heatmap reads 0. So a line that misses the heatmap gives 0, and any line with an outside
sample has 0 among its candidates (matters only for negative heatmap values).

Two implementations:

- ``linemax_reference``: that definition, pixel by pixel (one pair at a time to bound memory). For tests and the
  benchmark.
- ``linemax_fast``: the pencil of epipolar lines. All epipolar lines of a pair (v <- u) pass through the epipole
  ``e_u``, and the pixels of v on one epipolar line of v share one line in u. The pencil is parametrised
  projectively by an angle ``t`` on the 2-D space of lines through ``e_u`` (an orthonormal basis of ``F``'s
  column space, so finite and infinite epipoles need no special case); the arc of ``t`` whose lines meet u's
  heatmap is found from the rays to its four corners (the whole half-turn when the epipole is inside or near
  it) and cut into ``n_lines`` equal bins. Heatmaps are sparse: only the cells at or above ``min_value`` times
  their view-joint maximum are used. For each such cell, the arc of lines that sample it (the lines crossing the
  cell's per-column or per-row sampling segment, i.e. exactly the official nearest-neighbour rule) is computed
  in closed form, and the cell's value goes to every bin of the run of bins that arc meets. A run of ``c`` bins
  is written as two (overlapping) runs of length ``2^L <= c`` into level ``L`` of a (levels, pairs x joints,
  bins) buffer with one scatter-amax (two writes per cell and pair, whatever the run's length), and each level
  is then pushed into the two halves of the level below (a reversed sparse table: ``log2`` of the longest run
  dense max operations). Each pixel of v then reads the bin of its own line (one ``atan2`` per pixel and pair,
  shared by all joints) with one gather. Lines outside the arc read 0. With ``exact=True`` every pixel's own
  line is sampled densely instead (the reference's values at the reference's cost, for tests).

  Geometry cache: the pixel bins and every cell's runs depend only on ``F``, ``valid``, the heatmap size and the
  settings. A camera set seen a second time (compared by value) gets them computed for all cells and kept (LRU,
  ``set_geometry_cache``, default 4 sets, at most 256 MB each); later calls only select cells, gather their
  runs, scatter and gather (static rigs). A camera set seen once (new crops every frame) takes the cold path,
  which computes the runs of the selected cells only. Both give identical results (tested).

Two implementations of ``linemax_fast`` (``backend``): the torch path above (any device and dtype, differentiable)
and a compiled one (``adafuse.fusion._kernels``, numba) that runs the cell selection, each cell's run of bins
(written bin by bin: in a loop a run costs its length, so no sparse table), the bin maxima and the final gather
or weighted sums as loops, for CPU float32 heatmaps without gradients ("auto", the default, takes it there:
evaluation, inference, and the line-max of weight-net training with a frozen backbone). Same arithmetic in
float32, so the same bins up to rounding (a polynomial ``atan2`` within 1e-7 rad of libm's); its geometry (pencil
coefficients and each pixel's bin) is cached on first sight.

Tolerance of the fast path against the reference (tested in tests/fusion/test_linemax.py):

- lower bound: ``fast >= reference - max(min_value * max(H_u), c_u)`` everywhere, ``c_u`` the
  ``max_cells + 1``-th largest value of H_u (``fast >= reference`` exactly with ``min_value = 0`` and
  ``max_cells >= h * w``): a bin's value is the maximum over all the lines in the bin, so no maximum is missed;
- upper bound: ``fast <= reference`` of the 3x3-dilated heatmap, except for lines within a cell of the heatmap's
  border (a corner grazed, or a line just outside the border next to a peak cut off by the crop; under 0.5 % of
  pixels, where the difference can reach the border cell's value): a bin's lines lie within one cell of the
  pixel's own line;
- so values differ only where a pixel's line and a neighbouring line of its bin sample different cells; on
  Gaussian heatmaps (sigma 2) with 512 bins about 2 % of pixels differ by more than 0.01 (at most the
  heatmap's one-cell variation, ~0.3 for sigma 2), and fused soft-argmax joints move by ~0.02 px on average
  (docs/bench-fusion.md).

Gradients flow to the selected maxima (scatter-amax into the bins, maxima down the levels, then a gather), so
fusion trains end to end; ``epipolar_weighted_sum`` sums over the source views with one ``embedding_bag``.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict

import numpy as np
import torch
import torch.nn.functional as tnf
from torch import Tensor

from adafuse.errors import AdafuseError, ShapeError
from adafuse.fusion import _kernels

__all__ = [
    "linemax_reference", "linemax_fast", "linemax_backend", "epipolar_weighted_sum", "check_fusion_inputs",
    "set_geometry_cache", "clear_geometry_cache", "geometry_cache_info",
]


def check_fusion_inputs(heatmaps: Tensor, F: Tensor, valid: Tensor | None) -> Tensor:
    """Check ``heatmaps`` (B, V, J, h, w), ``F`` (B, V, V, 3, 3), ``valid`` (B, V, V); return ``valid`` (filled)."""
    if not isinstance(heatmaps, Tensor) or heatmaps.dim() != 5:
        raise ShapeError(f"heatmaps must have shape (B, V, J, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}")
    B, V = heatmaps.shape[:2]
    # one sum is much cheaper than isfinite on every value, and is finite unless some value is NaN or inf
    # (or the sum overflows: then the full check finds nothing)
    if not bool(torch.isfinite(heatmaps.detach().sum())):
        bad = ~torch.isfinite(heatmaps.detach()).flatten(3).all(-1)  # (B, V, J)
        if bool(bad.any()):
            b, v, j = (int(i) for i in torch.nonzero(bad)[0])
            raise AdafuseError(f"heatmaps contain NaN or inf (first at frame {b}, view {v}, joint {j}); "
                               "give a missing view zero heatmaps instead")
    if not isinstance(F, Tensor) or tuple(F.shape) != (B, V, V, 3, 3):
        raise ShapeError(f"F must have shape (B, V, V, 3, 3) = {(B, V, V, 3, 3)}, got {tuple(getattr(F, 'shape', ()))}")
    eye = torch.eye(V, dtype=torch.bool, device=heatmaps.device)
    if valid is None:
        valid = (F.flatten(-2).abs().amax(-1) > 0) & ~eye
    elif tuple(valid.shape) != (B, V, V):
        raise ShapeError(f"valid must have shape (B, V, V) = {(B, V, V)}, got {tuple(valid.shape)}")
    return valid.to(torch.bool) & ~eye


def _norm_matrix(w: int, h: int, dtype: torch.dtype, device) -> Tensor:
    """(3, 3) heatmap pixels -> normalised coordinates (centre at 0, half of the longer side = 1)."""
    s = max(w, h) / 2.0
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    return torch.tensor([[1 / s, 0, -cx / s], [0, 1 / s, -cy / s], [0, 0, 1]], dtype=dtype, device=device)


def _pixel_grid(w: int, h: int, dtype: torch.dtype, device) -> Tensor:
    """(h * w, 3) homogeneous pixel centres, row-major."""
    ys, xs = torch.meshgrid(
        torch.arange(h, dtype=dtype, device=device), torch.arange(w, dtype=dtype, device=device), indexing="ij"
    )
    return torch.stack([xs.flatten(), ys.flatten(), torch.ones(h * w, dtype=dtype, device=device)], -1)


# ---- reference ---------------------------------------------------------------------------------------------------
def _reference_pair(H: Tensor, F_uv: Tensor, w: int, h: int) -> Tensor:
    """(J, h*w) line-max of ``H`` (J, h, w) (view u) for every pixel of view v; ``F_uv`` (3, 3) float64."""
    J = H.shape[0]
    hw = h * w
    lines = _pixel_grid(w, h, torch.float64, H.device) @ F_uv.T  # (hw, 3) lines in u
    a, b, c = lines[:, 0:1], lines[:, 1:2], lines[:, 2:3]
    xs = torch.arange(w, dtype=torch.float64, device=H.device)
    ys = torch.arange(h, dtype=torch.float64, device=H.device)
    rows = torch.round(-(a * xs + c) / b)  # (hw, w): one sample per integer column (inf/nan: outside)
    cols = torch.round(-(b * ys + c) / a)  # (hw, h): one sample per integer row
    ok_r = torch.isfinite(rows) & (rows >= 0) & (rows <= h - 1)
    ok_c = torch.isfinite(cols) & (cols >= 0) & (cols <= w - 1)
    idx_r = torch.where(ok_r, rows * w + xs, torch.full_like(rows, hw))
    idx_c = torch.where(ok_c, ys * w + cols, torch.full_like(cols, hw))
    idx = torch.cat([idx_r, idx_c], 1).long()  # (hw, w + h)
    table = torch.cat([H.reshape(J, hw), H.new_zeros(J, 1)], 1)  # outside samples read 0
    return table[:, idx].amax(-1)


def linemax_reference(heatmaps: Tensor, F: Tensor, valid: Tensor | None = None) -> Tensor:
    """The line-max by its official definition, pixel by pixel (slow; for tests and the benchmark).

    Args:
        heatmaps: (B, V, J, h, w) heatmaps.
        F: (B, V, V, 3, 3) fundamental matrices of the heatmap cameras, ``x_i^T F[i, j] x_j = 0``.
        valid: (B, V, V) pairs with epipolar geometry (default: nonzero ``F``); others give 0.

    Returns:
        (B, V, V, J, h, w) ``M`` with ``M[:, v, u]`` the line-max of view ``u``'s heatmaps on the epipolar lines of
        view ``v``'s pixels; zero for ``u == v`` and invalid pairs.
    """
    valid = check_fusion_inputs(heatmaps, F, valid)
    B, V, J, h, w = heatmaps.shape
    out = heatmaps.new_zeros(B, V, V, J, h, w)
    F64 = F.to(torch.float64)
    for b in range(B):
        for v in range(V):
            for u in range(V):
                if bool(valid[b, u, v]):
                    out[b, v, u] = _reference_pair(heatmaps[b, u], F64[b, u, v], w, h).view(J, h, w)
    return out


# ---- fast --------------------------------------------------------------------------------------------------------
def _wrap(x: Tensor) -> Tensor:
    """Angles modulo pi, in [0, pi)."""
    return torch.remainder(x, math.pi)


def _pencil_frame(F_uv: Tensor, w: int, h: int) -> dict[str, Tensor]:
    """The pencil of epipolar lines of P pairs, in float64.

    Args:
        F_uv: (P, 3, 3) maps pixels of v to lines in u.

    Returns:
        dict with ``Fn`` (P, 3, 3) in normalised coordinates, ``N`` (3, 3) pixels -> normalised, ``p``, ``q`` (P, 3)
        an orthonormal basis of the lines through the epipole ``e`` (P, 3) of u (a line ``l`` has the pencil angle
        ``t = atan2(l.q, l.p) mod pi``), ``S`` (P, 3) singular values, and the arc ``lo``, ``length`` (P,) of the
        angles whose lines meet u's heatmap (the whole half-turn when the epipole is inside or near it).
    """
    dt, dev = torch.float64, F_uv.device
    P = F_uv.shape[0]
    N = _norm_matrix(w, h, dt, dev)
    Ninv = torch.linalg.inv(N)
    Fn = Ninv.T @ F_uv.to(dt) @ Ninv  # normalised coordinates on both sides
    U, S, _ = torch.linalg.svd(Fn)
    p, q, e = U[..., 0], U[..., 1], U[..., 2]  # basis of the lines through e; e = epipole in u (normalised)
    e = e * torch.where(e[:, 2:3] < 0, -1.0, 1.0)
    # the expanded rectangle that holds every sample position (cells [-0.5, w - 0.5] x [-0.5, h - 0.5])
    s = max(w, h) / 2.0
    X1, Y1 = (w / 2.0) / s, (h / 2.0) / s
    corners = torch.tensor([[-X1, -Y1, 1], [X1, -Y1, 1], [X1, Y1, 1], [-X1, Y1, 1]], dtype=dt, device=dev)
    margin = 0.02  # an epipole on or near the rectangle is treated as inside: the whole half-turn, always correct
    inside = (e[:, 2] > 0) & (e[:, 0].abs() < (X1 + margin) * e[:, 2]) & (e[:, 1].abs() < (Y1 + margin) * e[:, 2])
    # rays from a finite stand-in of the epipole to the corners: which two corners bound the wedge of lines
    exy = e[:, :2]
    far = e[:, 2] <= 1e-8 * exy.norm(dim=1)
    e_fin = torch.where(
        far[:, None], exy / exy.norm(dim=1, keepdim=True).clamp_min(1e-300) * 1e8, exy / e[:, 2:3].clamp_min(1e-300)
    )
    d_c = -e_fin  # (P, 2) towards the centre
    d_k = corners[None, :, :2] - e_fin[:, None]  # (P, 4, 2)
    rho = torch.atan2(d_c[:, None, 0] * d_k[..., 1] - d_c[:, None, 1] * d_k[..., 0], (d_c[:, None] * d_k).sum(-1))
    k_lo, k_hi = rho.argmin(1), rho.argmax(1)
    t_k = _point_angles(corners[None].expand(P, 4, 3), p, q, e)  # (P, 4)
    t_c = _point_angles(corners.new_tensor([[0.0, 0.0, 1.0]]).expand(P, 1, 3), p, q, e)[:, 0]
    t_lo = t_k.gather(1, k_lo[:, None])[:, 0]
    t_hi = t_k.gather(1, k_hi[:, None])[:, 0]
    L1 = _wrap(t_hi - t_lo)
    in1 = _wrap(t_c - t_lo) < L1
    lo = torch.where(in1, t_lo, t_hi)
    length = torch.where(in1, L1, math.pi - L1)
    lo = torch.where(inside, torch.zeros_like(lo), lo)
    length = torch.where(inside, torch.full_like(length, math.pi), length)
    return {"Fn": Fn, "N": N, "p": p, "q": q, "e": e, "S": S, "lo": lo, "length": length}


def _point_angles(X: Tensor, p: Tensor, q: Tensor, e: Tensor) -> Tensor:
    """(P, M) pencil angle of the line through the epipole and each point ``X`` (normalised, homogeneous).

    ``(e x X) . p = X . (p x e)``, so two dot products per point. ``X``: (P, M, 3), or (M, 3) shared by all pairs.
    """
    P1 = torch.linalg.cross(p, e)
    Q1 = torch.linalg.cross(q, e)
    if X.dim() == 2:
        return _wrap(torch.atan2(Q1 @ X.T, P1 @ X.T))
    return _wrap(torch.atan2((X * Q1[:, None]).sum(-1), (X * P1[:, None]).sum(-1)))


def _wrapf(x: Tensor) -> Tensor:
    """Angles modulo pi in [0, pi), by arithmetic only (fast on CPU)."""
    t = torch.mul(x, 1.0 / math.pi).floor_().mul_(-math.pi)
    return t.add_(x)


def _query_coefficients(fr: dict[str, Tensor], w: int, h: int, K: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """float32 ``AB`` (2P, 3) (rows ``Fn^T p`` then ``Fn^T q``), ``grid`` (hw, 3) normalised pixel centres, and
    ``lo``, ``K / length`` (P,): the pencil coordinates of pixel ``g``'s line are ``AB[:P] g`` and ``AB[P:] g``."""
    Fn, p, q, lo, length = fr["Fn"], fr["p"], fr["q"], fr["lo"], fr["length"]
    grid = (_pixel_grid(w, h, torch.float64, Fn.device) @ fr["N"].T).float()  # (hw, 3) normalised
    AB = torch.cat([torch.einsum("pij,pi->pj", Fn, p), torch.einsum("pij,pi->pj", Fn, q)], 0).float()  # (2P, 3)
    return AB, grid, lo.float(), (K / length).float()


def _query_bins(fr: dict[str, Tensor], w: int, h: int, K: int) -> Tensor:
    """(P, h*w) the bin of the line of each pixel of v; ``K`` where that line misses u's heatmap.

    A pixel ``x`` of v has the line ``Fn x`` in u, whose pencil coordinates are ``x . (Fn^T p)`` and
    ``x . (Fn^T q)``. (A pixel exactly at v's epipole has no line; it reads an arbitrary bin.)
    """
    AB, grid, lo, scale = _query_coefficients(fr, w, h, K)
    ab = AB @ grid.T
    P = lo.shape[0]
    t = torch.atan2(ab[P:], ab[:P]).sub_(lo[:, None])
    del ab
    rel = _wrapf(t)
    del t
    return rel.mul_(scale[:, None]).floor_().clamp_max_(K).long()  # >= K: outside the arc


def _exact_lines(F_uv: Tensor, w: int, h: int) -> tuple[Tensor, Tensor]:
    """Every pixel's own line (no binning): lines (P, h*w, 3) in pixels of u and query (P, h*w)."""
    dt, dev = torch.float64, F_uv.device
    P = F_uv.shape[0]
    lines = _pixel_grid(w, h, dt, dev) @ F_uv.to(dt).transpose(-1, -2)  # (P, hw, 3)
    mag = lines[..., :2].norm(dim=-1)
    K = lines.shape[1]
    query = torch.arange(K, device=dev).expand(P, K)
    query = torch.where(mag > 1e-12 * F_uv.flatten(1).norm(dim=1, keepdim=True), query, torch.full_like(query, K))
    return lines / mag.clamp_min(1e-300).unsqueeze(-1), query


def _line_samples(lines: Tensor, w: int, h: int) -> tuple[Tensor, Tensor]:
    """Dominant-axis nearest-neighbour samples of lines (in pixels).

    Args:
        lines: (P, K, 3) float64 lines ``a x + b y + c = 0``.

    Returns:
        idx: (P, K, S) flat cell indices ``row * w + col``, ``h * w`` for samples outside (S = max(w, h)).
        zero: (P, K) bool, True where at least one of the official ``w + h`` samples falls outside (0 is a candidate).
    """
    a, b, c = lines[..., 0:1], lines[..., 1:2], lines[..., 2:3]
    S = max(w, h)
    s = torch.arange(S, dtype=lines.dtype, device=lines.device)
    shallow = a.abs() <= b.abs()  # |slope| <= 1: one sample per column
    num = torch.where(shallow, a, b)
    den = torch.where(shallow, b, a)
    sec = torch.round(-(num * s + c) / torch.where(den == 0, torch.ones_like(den), den))
    prim_lim = torch.where(shallow, float(w), float(h))
    sec_lim = torch.where(shallow, float(h), float(w))
    ok = (den != 0) & (s < prim_lim) & (sec >= 0) & (sec <= sec_lim - 1)
    col = torch.where(shallow, s, sec)
    row = torch.where(shallow, sec, s)
    idx = torch.where(ok, row * w + col, torch.full_like(sec, h * w)).long()

    def all_in(num_, den_, last_p, lim_s):
        # linear in the sample position: all samples are inside iff the two end samples are
        safe = torch.where(den_ == 0, torch.ones_like(den_), den_)
        y0 = torch.round(-c / safe)
        y1 = torch.round(-(num_ * last_p + c) / safe)
        return (den_ != 0) & (y0 >= 0) & (y0 <= lim_s) & (y1 >= 0) & (y1 <= lim_s)

    cols_in = all_in(a, b, w - 1, h - 1)  # per-column samples
    rows_in = all_in(b, a, h - 1, w - 1)  # per-row samples
    zero = ~(cols_in & rows_in)[..., 0]
    return idx, zero


def _arc_columns(fr: dict[str, Tensor], w: int, h: int, K: int) -> Tensor:
    """(P, 10) float32 per pair: alpha, beta of a cell from its pixel coordinates (``alpha = ax x + ay y + a0``,
    ``beta`` alike) and the pair's arc of bins: ax, ay, a0, bx, by, b0, lo, K / length, (pi + length) / 2, and
    the last bin a run may reach (K - 1, or 2K - 1 when the arc is the whole half-turn: runs wrap around)."""
    p, q, e, lo, length = fr["p"], fr["q"], fr["e"], fr["lo"], fr["length"]
    s = max(w, h) / 2.0
    P1 = torch.linalg.cross(p, e)
    Q1 = torch.linalg.cross(q, e)
    full_turn = length >= math.pi - 1e-6
    return torch.stack(
        [P1[:, 0] / s, P1[:, 1] / s, P1[:, 2] - (P1[:, 0] * (w - 1) + P1[:, 1] * (h - 1)) / (2 * s),
         Q1[:, 0] / s, Q1[:, 1] / s, Q1[:, 2] - (Q1[:, 0] * (w - 1) + Q1[:, 1] * (h - 1)) / (2 * s),
         lo, K / length, (math.pi + length) / 2, (K - 1) + K * full_turn.to(length.dtype)], 1,
    ).float()


def _cell_arcs(fr: dict[str, Tensor], cx: Tensor, cy: Tensor, w: int, h: int, K: int) -> tuple[Tensor, Tensor]:
    """The bins whose line samples cell (cx, cy) of u, by the official sampling, for every pair of a chunk.

    A line samples cell (x, y) iff it crosses the cell's vertical segment ``x, [y - 0.5, y + 0.5]`` (the per-column
    sample) or its horizontal segment ``[x - 0.5, x + 0.5], y`` (the per-row sample). Through the epipole, the
    lines crossing a segment form the arc swept by the line from the epipole as it runs along the segment, which
    holds the line through the cell centre; a cell's arc is the union of its two segments' arcs. In the pencil
    coordinates ``(alpha, beta)`` (linear in the point) a segment ``c +- d`` maps to a straight segment, so the
    signed sweeps from the centre's line to its end points are ``atan2(+-kappa, rho^2 +- mu)`` with
    ``kappa = alpha_c beta_d - beta_c alpha_d``, ``mu = alpha_c alpha_d + beta_c beta_d``,
    ``rho^2 = alpha_c^2 + beta_c^2`` (no wrapping needed). A bin is hit when any of its lines is (the arcs
    intersect), so a bin's maximum bounds those of all its lines from above.

    Args:
        fr: the pencil frames of P pairs (``_pencil_frame``).
        cx, cy: (P, n) float32 cell coordinates (heatmap pixels) in view u of each pair.

    Returns:
        first: (P, n) float32 first bin hit, in [0, K); count: (P, n) float32 number of consecutive bins hit
        (cyclic when the arc of the pair is the whole half-turn; 0: none).
    """
    cols = _arc_columns(fr, w, h, K)
    ax, ay, a0, bx, by, b0, lo_e, scale, wrap_at, last_max = (c[:, None] for c in cols.unbind(1))
    # comparisons to bool are slow on CPU: the indicators below are floor() arithmetic
    ac = (ax * cx).add_(ay * cy).add_(a0)
    bc = (bx * cx).add_(by * cy).add_(b0)
    rho2 = (ac * ac).add_(bc * bc)
    t_c = _wrapf(torch.atan2(bc, ac))
    a = b = None
    for da, db in ((0.5 * ax, 0.5 * bx), (0.5 * ay, 0.5 * by)):  # d = half a cell along x, then along y
        kappa = (ac * db).sub_(bc * da)
        mu = (ac * da).add_(bc * db)
        dp = torch.atan2(kappa, rho2 + mu)
        dm = torch.atan2(kappa.neg_(), rho2 - mu)
        lo_k = torch.minimum(dp, dm).neg_().clamp_min_(0)
        hi_k = torch.maximum(dp, dm, out=dp).clamp_min_(0)
        del kappa, mu, dm
        a = lo_k if a is None else torch.maximum(a, lo_k, out=a)
        b = hi_k if b is None else torch.maximum(b, hi_k, out=b)
        del lo_k, hi_k, dp
    # (temporaries are freed as soon as possible: a lower peak keeps the allocator from returning memory to the
    # system between calls, which costs page faults on the next call)
    del ac, bc, rho2
    total = b.add_(a)
    rel = _wrapf(t_c.sub_(a).sub_(lo_e))
    del a, t_c
    # the cell's arc starts before the bins (rel beyond the middle of the gap): rel - pi
    rel = rel.sub_(torch.sub(rel, wrap_at).mul_(1.0 / math.pi).floor_().add_(1.0).mul_(math.pi))
    first = torch.mul(rel, scale).floor_().clamp_min_(0)
    last = torch.minimum(rel.add_(total).mul_(scale).ceil_().sub_(1), last_max)
    del rel
    count = last.sub_(first).add_(1).clamp_(0, K)
    count = torch.maximum(count, total.mul_(1.0 / math.pi).floor_().clamp_max_(1).mul_(K), out=count)  # whole turn
    first = first.sub_(torch.mul(first, 1.0 / K).floor_().mul_(K))  # first K (rounding at the end of a half-turn): 0
    return first, count


def _blocks(first: Tensor, count: Tensor, row: Tensor, R: int, K: int) -> tuple[Tensor, Tensor]:
    """Cover each cyclic run of bins ``[first, first + count)`` by two runs of length ``2^L <= count`` (``L`` its
    level), as int64 positions ``1 + (L * R + row) * K + start`` in a flat buffer whose element 0 is a dump slot
    and the rest a (levels, R, K) array; 0 (the dump) where ``count == 0``. ``first``, ``count`` float32 with
    integer values, ``row`` int64, all of one shape."""
    n_max = (math.floor(math.log2(K)) + 1) * R * K
    dt = torch.float32 if n_max < 2**24 else torch.float64  # positions exact in float32 below 2^24
    c = count.clamp_min(1)
    L = torch.log2(c).floor_()
    span = torch.exp2(L)
    f2 = (first + c).sub_(span)
    f2 = f2.sub_(torch.mul(f2, 1.0 / K).floor_().mul_(K))  # cyclic
    live = count.clamp_max(1).to(dt)  # 0 or 1
    base = (L.to(dt) * R).add_(row.to(dt)).mul_(K).add_(1)
    a1 = (base + first).mul_(live).long()
    a2 = base.add_(f2).mul_(live).long()
    return a1, a2


def _push_down(buf: Tensor, n_levels: int, R: int, K: int, inplace: bool) -> Tensor:
    """(R, K) bin maxima from a (levels, R, K) buffer where ``buf[L, r, i]`` holds a value for the cyclic run
    ``[i, i + 2^L)`` of row ``r`` (``buf[0]``: the dump slot of ``_blocks``): each level is pushed into the two
    halves of the level below."""
    t = buf[1 : 1 + n_levels * R * K].view(n_levels, R, K)
    if inplace:
        for L in range(n_levels - 1, 0, -1):
            s = 1 << (L - 1)
            src, dst = t[L], t[L - 1]
            torch.maximum(dst, src, out=dst)
            d1, d2 = dst[:, s:], dst[:, :s]
            torch.maximum(d1, src[:, : K - s], out=d1)
            torch.maximum(d2, src[:, K - s :], out=d2)
        return t[0]
    cur = t[n_levels - 1]
    for L in range(n_levels - 1, 0, -1):
        s = 1 << (L - 1)
        cur = torch.maximum(t[L - 1], torch.maximum(cur, cur.roll(s, 1)))
    return cur


def _selected_cells(heatmaps: Tensor, min_value: float, max_cells: int) -> tuple[Tensor, Tensor]:
    """The cells that can be a line's maximum, per view, padded: those > 0 (outside samples read 0), at least
    ``min_value`` times their view-joint maximum, and among its ``max_cells`` strongest (ties at the cap kept).

    Returns:
        value (B*V, n) (differentiable, 0 in the padding) and jc (B*V, n) int64 ``joint * h * w + cell``, -1 in the
        padding.
    """
    B, V, J, h, w = heatmaps.shape
    hw = h * w
    flat = heatmaps.reshape(B * V, J, hw)
    fd = flat.detach()
    # one comparison: > 0 and >= min_value * max  <=>  >= max(min_value * max, the smallest positive value)
    pos_min = torch.nextafter(fd.new_zeros(()), fd.new_ones(()))
    thr = torch.maximum(fd.amax(-1, keepdim=True).mul_(min_value), pos_min)
    sel = torch.nonzero((fd >= thr).view(B * V, J * hw))  # (m, 2): view, joint * hw + cell (sorted by view)
    if max_cells < hw:
        cnt = torch.bincount(sel[:, 0] * J + torch.div(sel[:, 1], hw, rounding_mode="floor"), minlength=B * V * J)
        if bool((cnt > max_cells).any()):  # noisy heatmaps: also among the max_cells strongest (ties kept)
            kth = fd.topk(max(1, max_cells), dim=-1).values[..., -1:]
            sel = torch.nonzero(((fd >= thr) & (fd >= kth)).view(B * V, J * hw))
    cnt_v = torch.bincount(sel[:, 0], minlength=B * V)
    n = max(int(cnt_v.max()) if cnt_v.numel() else 0, 1)
    slot = torch.arange(sel.shape[0], device=sel.device) - (torch.cumsum(cnt_v, 0) - cnt_v)[sel[:, 0]]
    pos = sel[:, 0] * n + slot
    jc = torch.full((B * V * n,), -1, dtype=torch.long, device=heatmaps.device).index_copy_(0, pos, sel[:, 1])
    vals = flat.reshape(-1).index_select(0, sel[:, 0] * (J * hw) + sel[:, 1])  # differentiable
    value = heatmaps.new_zeros(B * V * n).index_copy(0, pos, vals)
    return value.view(B * V, n), jc.view(B * V, n)


# ---- scratch buffers ------------------------------------------------------------------------------------------------
# Large temporaries reused between calls (no-grad paths only): a fresh multi-MB tensor per call costs page faults that
# take longer than the arithmetic on it. One set per thread.
_WS = threading.local()


def _workspace(name: str, n: int, dtype: torch.dtype, device) -> Tensor:
    """A flat scratch tensor of ``n`` elements (contents undefined), reused between calls of this thread."""
    store = getattr(_WS, "bufs", None)
    if store is None:
        store = _WS.bufs = {}
    key = (name, dtype, str(device))
    buf = store.get(key)
    if buf is None or buf.numel() < n:
        buf = store[key] = torch.empty(n, dtype=dtype, device=device)
    return buf[:n]


# ---- geometry cache ------------------------------------------------------------------------------------------------
# The binned geometry of a set of cameras (each pixel's bin, each cell's runs of bins) depends only on F, the heatmap
# size and the settings, not on the heatmaps. A fixed rig (the common case at inference and when training on one rig)
# computes it once: a key seen a second time is built for every cell and kept (LRU); a key seen once (new geometry
# every frame, e.g. tracked crops) takes the cold path, which computes the geometry of the selected cells only.
_CACHE_SIZE = 4
_CACHE_MAX_BYTES = 256 * 2**20  # a camera set whose geometry would take more is never cached (always cold)
_CACHE: OrderedDict = OrderedDict()
_SEEN: OrderedDict = OrderedDict()


def set_geometry_cache(size: int) -> None:
    """Keep the binned geometry of up to ``size`` camera sets (default 4; 0 disables the cache and clears it)."""
    global _CACHE_SIZE
    if not isinstance(size, int) or size < 0:
        raise ValueError(f"size must be an int >= 0, got {size!r}")
    _CACHE_SIZE = size
    clear_geometry_cache()


def clear_geometry_cache() -> None:
    """Forget every cached geometry (the next calls take the cold path)."""
    _CACHE.clear()
    _SEEN.clear()


def geometry_cache_info() -> dict[str, int]:
    """``{"size": max entries, "cached": entries held, "seen": keys seen once}``."""
    return {"size": _CACHE_SIZE, "cached": len(_CACHE), "seen": len(_SEEN)}


def _geometry_key(F: Tensor, valid: Tensor, w: int, h: int, K: int, chunk: int) -> tuple:
    Fb = F.detach().to("cpu", torch.float64).contiguous().numpy().tobytes()
    vb = valid.detach().to("cpu").contiguous().numpy().tobytes()
    return (str(F.device), tuple(F.shape), w, h, K, chunk, Fb, vb)


def _chunk_geometry(F: Tensor, b: Tensor, v: Tensor, u: Tensor, J: int, w: int, h: int, K: int, full: bool) -> dict:
    """Pencil frame and pixel bins of one chunk of pairs; with ``full`` also every cell's runs (a1, a2 (P, h*w),
    positions for joint 0)."""
    P = b.numel()
    hw = h * w
    fr = _pencil_frame(F[b, u, v].to(torch.float64), w, h)
    g = {"b": b, "v": v, "u": u, "fr": fr, "query": _query_bins(fr, w, h, K)}
    if full:
        dev = F.device
        cx = torch.arange(w, device=dev, dtype=torch.float32).repeat(h).expand(P, hw)
        cy = torch.arange(h, device=dev, dtype=torch.float32).repeat_interleave(w).expand(P, hw)
        first, count = _cell_arcs(fr, cx, cy, w, h, K)
        row = (torch.arange(P, device=dev) * J)[:, None].expand(P, hw)
        g["a1"], g["a2"] = _blocks(first, count, row, P * J, K)  # (P, hw) each
    return g


def _numba_geometry(F: Tensor, valid: Tensor, w: int, h: int, K: int) -> dict:
    """All valid pairs at once for the compiled path: ``b``, ``v``, ``u`` (P,), ``query`` (P, h*w) int32 (each
    pixel's bin, computed by ``_kernels.query_bins``), ``arc`` (P, 10) float32 numpy (``_arc_columns``) and ``src``
    (P,) int64 numpy, the source heatmap ``b * V + u`` of each pair."""
    V = F.shape[1]
    bb, vv, uu = torch.nonzero(valid.transpose(1, 2), as_tuple=True)  # pair (v <- u) uses F[b, u, v]
    fr = _pencil_frame(F[bb, uu, vv].to(torch.float64), w, h)
    AB, grid, lo, scale = _query_coefficients(fr, w, h, K)
    P = bb.numel()
    qcoef = torch.cat([AB[:P], AB[P:], lo[:, None], scale[:, None]], 1).contiguous().numpy()
    gx, gy = grid[:, 0].contiguous().numpy(), grid[:, 1].contiguous().numpy()
    query = torch.from_numpy(_kernels.query_bins(qcoef, gx, gy, K))
    arc = _arc_columns(fr, w, h, K).contiguous().numpy()
    return {"b": bb, "v": vv, "u": uu, "query": query, "arc": arc, "src": (bb * V + uu).numpy()}


def _cache_put(key: tuple, entry: tuple) -> None:
    """Keep ``entry`` under ``key``, dropping the least recently used beyond ``_CACHE_SIZE``."""
    _CACHE[key] = entry
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)


def _geometry(
    F: Tensor, valid: Tensor, J: int, w: int, h: int, K: int, chunk: int, compiled: bool = False,
) -> tuple[list[dict], dict]:
    """The chunks of valid pairs with their geometry (cached or cold) and the cache entry's scratch dict.

    ``compiled``: the geometry of the compiled path (one chunk, ``_numba_geometry``), cached on first sight (it
    costs no more to keep than to build)."""
    key = None
    if _CACHE_SIZE > 0:
        key = _geometry_key(F, valid, w, h, K, 0 if compiled else chunk) + (J, compiled)
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    if compiled:
        out = ([_numba_geometry(F, valid, w, h, K)] if bool(valid.any()) else [], {})
        if key is not None and 4 * w * h * int(valid.sum()) <= _CACHE_MAX_BYTES:
            _cache_put(key, out)
        return out
    full = key is not None and key in _SEEN
    if full:  # bound the memory: per pair three (h*w) int64 tables, plus the output index of each function
        B, V = F.shape[:2]
        est = 8 * w * h * (3 * int(valid.sum()) + B * V * V + B * V * max(V - 1, 1))
        full = est <= _CACHE_MAX_BYTES
    bb, vv, uu = torch.nonzero(valid.transpose(1, 2), as_tuple=True)  # pair (v <- u) uses F[b, u, v]
    chunks = [
        _chunk_geometry(F, bb[s : s + chunk], vv[s : s + chunk], uu[s : s + chunk], J, w, h, K, full)
        for s in range(0, bb.numel(), chunk)
    ]
    out = (chunks, {})
    if key is not None:
        if full:
            _SEEN.pop(key, None)
            _cache_put(key, out)
        else:
            _SEEN[key] = True
            while len(_SEEN) > 4 * _CACHE_SIZE:
                _SEEN.popitem(last=False)
    return out


def _compiled_bins(heatmaps: Tensor, geometry: list[dict], min_value: float, max_cells: int, K: int):
    """The compiled path's bin maxima of all pairs: ``(g, best)`` with ``g`` the single chunk of
    ``_numba_geometry`` and ``best`` (P, J, K + 1) float32 numpy (bin K: 0), or None without valid pairs."""
    if not geometry:
        return None
    B, V, J, h, w = heatmaps.shape
    heat = heatmaps.detach().reshape(B * V * J, h * w).contiguous().numpy()
    start, cells, vals = _kernels.select_cells(heat, float(min_value), max(1, int(max_cells)))
    g = geometry[0]
    return g, _kernels.bin_maxima(g["src"], g["arc"], start, cells, vals, J, w, K)


def _pair_linemax(
    heatmaps: Tensor, F: Tensor, valid: Tensor, n_lines: int, min_value: float, exact: bool, pair_chunk: int,
    max_cells: int = 256, geometry: list[dict] | None = None,
):
    """Yield (b, v, u, best, query) per chunk of P valid pairs: ``best`` (P, K + 1, J) the line-max of each bin
    (bin K: 0) and ``query`` (P, h*w) the bin of each pixel of v, so ``M[p, x] = best[p, query[p, x]]``."""
    B, V, J, h, w = heatmaps.shape
    hw = h * w
    dev = heatmaps.device
    chunk = max(1, pair_chunk)
    if exact:
        bb, vv, uu = torch.nonzero(valid.transpose(1, 2), as_tuple=True)
        table = torch.cat([heatmaps.permute(0, 1, 3, 4, 2).reshape(B * V * hw, J), heatmaps.new_zeros(1, J)], 0)
        zero_row = B * V * hw
        for start in range(0, bb.numel(), chunk):
            b, v, u = bb[start : start + chunk], vv[start : start + chunk], uu[start : start + chunk]
            P = b.numel()
            lines, query = _exact_lines(F[b, u, v].to(torch.float64), w, h)
            idx, zero = _line_samples(lines, w, h)
            Kx, S = idx.shape[1], idx.shape[2]
            base = ((b * V + u) * hw).view(P, 1, 1)
            gidx = torch.where(idx == hw, torch.full_like(idx, zero_row), idx + base)
            best = table.index_select(0, gidx.flatten()).view(P, Kx, S, J).amax(2)  # (P, K, J)
            best = torch.where(zero[..., None], best.clamp_min(0), best)
            yield b, v, u, torch.cat([best, best.new_zeros(P, 1, J)], 1), query  # (P, K + 1, J), (P, hw)
        return
    K = n_lines
    if geometry and "arc" in geometry[0]:  # the compiled path's bins, for a weighting that needs gradients
        g, best = _compiled_bins(heatmaps, geometry, min_value, max_cells, K)
        yield g["b"], g["v"], g["u"], torch.from_numpy(best).transpose(1, 2), g["query"]  # (P, K + 1, J), (P, hw)
        return
    value, jc = _selected_cells(heatmaps, min_value, max_cells)
    sel_ok = jc.clamp_min(-1).add_(1).clamp_max_(1)  # (B*V, n) 1, 0 in the padding
    jc = jc.clamp_min(0)
    sel_joint = torch.div(jc, hw, rounding_mode="floor")
    sel_cell = jc - sel_joint * hw
    sel_cy = torch.div(sel_cell, w, rounding_mode="floor")
    sel_cx = (sel_cell - sel_cy * w).float()
    sel_cy = sel_cy.float()
    sel_okf = sel_ok.float()
    need_grad = torch.is_grad_enabled() and value.requires_grad
    for g in geometry:
        b, v, u, query = g["b"], g["v"], g["u"], g["query"]
        P = b.numel()
        R = P * J
        bu = b * V + u
        # (P, n): the selected cells of view u, for every pair (v <- u) of the chunk; padding and cells that no
        # line samples go to the dump slot 0
        e_val = value.index_select(0, bu)
        joint = sel_joint.index_select(0, bu)
        if "a1" in g:  # cached: every cell's runs of bins for joint 0 (0: none)
            cell = sel_cell.index_select(0, bu)
            a1 = g["a1"].gather(1, cell)
            live = a1.clamp_max(1).mul_(sel_ok.index_select(0, bu))
            jK = joint.mul_(K)
            a1 = a1.add_(jK).mul_(live)
            a2 = g["a2"].gather(1, cell).add_(jK).mul_(live)
        else:
            first, count = _cell_arcs(g["fr"], sel_cx.index_select(0, bu), sel_cy.index_select(0, bu), w, h, K)
            count = count.mul_(sel_okf.index_select(0, bu))
            row = joint.add_((torch.arange(P, device=dev) * J)[:, None])
            a1, a2 = _blocks(first, count, row, R, K)
            del first, count, row
        top = int(a1.max())
        n_levels = max(top - 1, 0) // (R * K) + 1
        dump = n_levels * R * K  # buffer size - 1
        tgt = torch.cat([a1.flatten(), a2.flatten()])
        del a1, a2, joint
        if need_grad:
            buf = heatmaps.new_zeros(dump + 1)  # 0: lines with a sample outside the heatmap (and bin K)
        else:
            buf = _workspace("levels", dump + 1, heatmaps.dtype, dev).zero_()
        e_val = e_val.flatten()
        buf.scatter_reduce_(0, tgt, torch.cat([e_val, e_val]), "amax", include_self=True)
        best = _push_down(buf, n_levels, R, K, inplace=not need_grad).view(P, J, K)
        best = torch.cat([best, best.new_zeros(P, J, 1)], 2).transpose(1, 2)
        yield b, v, u, best, query  # (P, K + 1, J), (P, hw)


BACKENDS = ("auto", "torch", "numba")


def _use_compiled(backend: str, heatmaps: Tensor, exact: bool) -> bool:
    """Whether a call takes the compiled (numba) path: ``backend`` "numba", or "auto" on CPU float32 heatmaps
    without gradients when numba is importable; never with ``exact`` (the torch path is exact there)."""
    if backend not in BACKENDS:
        raise AdafuseError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    needs_grad = torch.is_grad_enabled() and heatmaps.requires_grad
    if backend == "torch" or exact:
        return False
    ok = heatmaps.device.type == "cpu" and heatmaps.dtype == torch.float32
    if backend == "numba":
        if not _kernels.AVAILABLE:
            raise AdafuseError("the numba backend needs numba: pip install numba")
        if needs_grad or not ok:
            raise AdafuseError("the numba backend takes CPU float32 heatmaps without gradients; use backend='auto'")
        return True
    return _kernels.AVAILABLE and ok and not needs_grad


def linemax_backend(heatmaps: Tensor, backend: str = "auto", exact: bool = False) -> str:
    """"numba" or "torch": the implementation ``linemax_fast`` / ``epipolar_weighted_sum`` take for these
    heatmaps (and the current autograd mode)."""
    return "numba" if _use_compiled(backend, heatmaps, exact) else "torch"


def linemax_fast(
    heatmaps: Tensor,
    F: Tensor,
    valid: Tensor | None = None,
    n_lines: int = 512,
    min_value: float = 0.01,
    max_cells: int = 256,
    exact: bool = False,
    pair_chunk: int = 64,
    backend: str = "auto",
) -> Tensor:
    """The line-max by the pencil-of-lines algorithm (see the module docstring).

    Args:
        heatmaps: (B, V, J, h, w) heatmaps (float32 or float64).
        F: (B, V, V, 3, 3) fundamental matrices of the heatmap cameras, ``x_i^T F[i, j] x_j = 0``.
        valid: (B, V, V) pairs with epipolar geometry (default: nonzero ``F``); others give 0.
        n_lines: bins of the pencil per pair (ignored with ``exact``).
        min_value: only cells at or above ``min_value`` times their view-joint maximum (and above 0) are scattered
            into the bins (ignored with ``exact``): a line that meets none reads 0 instead of a value below that
            bound. Cost grows with the number of such cells (heatmaps are sparse).
        max_cells: at most this many (the strongest) cells per view-joint heatmap: bounds the cost on noisy
            heatmaps; a line meeting none reads 0 instead of a value below the ``max_cells``-th largest.
        exact: one line per pixel sampled densely (no binning, no cell selection): the reference's values, at the
            reference's cost in gathers (for tests).
        pair_chunk: pairs processed at once by the torch path (bounds memory with many views).
        backend: "auto" (the compiled numba path for CPU float32 heatmaps without gradients, else torch),
            "torch" or "numba"; both give the same bins up to float32 rounding (same tolerance).

    Returns:
        (B, V, V, J, h, w) ``M`` with ``M[:, v, u]`` as in ``linemax_reference``; differentiable w.r.t.
        ``heatmaps`` (the gradient goes to the selected maxima).
    """
    valid = check_fusion_inputs(heatmaps, F, valid)
    B, V, J, h, w = heatmaps.shape
    hw = h * w
    compiled = _use_compiled(backend, heatmaps, exact)
    geometry, scratch = (None, {}) if exact else _geometry(F, valid, J, w, h, n_lines, max(1, pair_chunk), compiled)
    if compiled:  # one compiled gather straight into a contiguous (B, V, V, J, h, w)
        found = _compiled_bins(heatmaps, geometry, min_value, max_cells, n_lines)
        if found is None:
            return heatmaps.new_zeros(B, V, V, J, h, w)
        g, best = found
        target = ((g["b"] * V + g["v"]) * V + g["u"]).numpy()
        out = _kernels.assemble(best, g["query"].numpy(), target, B * V * V)
        return torch.from_numpy(out).view(B, V, V, J, h, w)
    rows = scratch.get("rows")
    tables, offset = [], 0
    build = rows is None
    if build:  # every pixel of every ordered pair -> row of the bin tables; the zero row after all tables
        n_pairs = int(valid.sum())
        zero_row = n_pairs * ((hw if exact else n_lines) + 1)
        rows = torch.full((B * V * V, hw), zero_row, dtype=torch.long, device=heatmaps.device)
    for b, v, u, best, query in _pair_linemax(
        heatmaps, F, valid, n_lines, min_value, exact, pair_chunk, max_cells, geometry
    ):
        P, K1 = best.shape[:2]
        tables.append(best.reshape(P * K1, J))
        if build:
            qrows = query + offset + (torch.arange(P, device=query.device) * K1)[:, None]
            rows.index_copy_(0, (b * V + v) * V + u, qrows)
        offset += P * K1
    tables.append(heatmaps.new_zeros(1, J))  # the diagonal and invalid pairs read this zero row
    if build:
        assert offset == zero_row
        rows = rows.view(-1)
        if not exact:
            scratch["rows"] = rows
    out = torch.cat(tables).index_select(0, rows)  # one gather straight into the output layout
    return out.view(B, V, V, h, w, J).permute(0, 1, 2, 5, 3, 4)


def epipolar_weighted_sum(
    heatmaps: Tensor,
    F: Tensor,
    weights: Tensor | list[Tensor],
    valid: Tensor | None = None,
    n_lines: int = 512,
    min_value: float = 0.01,
    max_cells: int = 256,
    exact: bool = False,
    pair_chunk: int = 64,
    backend: str = "auto",
    self_weights: Tensor | list[Tensor] | None = None,
) -> Tensor | list[Tensor]:
    """``sum_{u != v} weights[b, v, u, j] * M[b, v, u, j](x)`` without storing ``M`` (the sums of Eq. 5 and Eq. 7).

    Args:
        heatmaps: (B, V, J, h, w).
        F: (B, V, V, 3, 3) as ``linemax_fast``.
        weights: (B, V, V, J) weight of source view u for target view v (``weights[:, v, u]``), or a list of such
            tensors: the line-max is computed once and each weighting summed (several fusion methods at once).
        valid: (B, V, V) pairs to use; the others contribute nothing.
        n_lines, min_value, max_cells, exact, pair_chunk, backend: as ``linemax_fast``.
        self_weights: (B, V, J) per weighting (same nesting as ``weights``): adds ``self_weights[b, v, j] *
            heatmaps[b, v, j]`` to each sum (the view's own term of Eq. 5 and Eq. 7), in the same pass.

    Returns:
        (B, V, J, h, w) per weighting (a list if ``weights`` is a list).
    """
    valid = check_fusion_inputs(heatmaps, F, valid)
    many = isinstance(weights, (list, tuple))
    wl = list(weights) if many else [weights]
    B, V, J, h, w = heatmaps.shape
    for i, wt in enumerate(wl):
        if not isinstance(wt, Tensor) or tuple(wt.shape) != (B, V, V, J):
            raise ShapeError(f"weights[{i}] must have shape (B, V, V, J) = {(B, V, V, J)}, got {tuple(getattr(wt, 'shape', ()))}")
    nm, hw = len(wl), h * w
    sl = None
    if self_weights is not None:
        sl = list(self_weights) if many else [self_weights]
        for i, sw in enumerate(sl):
            if len(sl) != nm or not isinstance(sw, Tensor) or tuple(sw.shape) != (B, V, J):
                raise ShapeError(f"self_weights[{i}] must have shape (B, V, J) = {(B, V, J)}, one per weighting")
    nmJ, S = nm * J, max(V - 1, 1)
    chunk = max(1, pair_chunk)
    compiled = _use_compiled(backend, heatmaps, exact)
    geometry, scratch = (None, {}) if exact else _geometry(F, valid, J, w, h, n_lines, chunk, compiled)
    grads = torch.is_grad_enabled() and any(t.requires_grad for t in wl + (sl or []))
    if compiled and not grads:
        sw = torch.stack(sl) if sl else heatmaps.new_zeros(nm, B, V, J)
        sw = sw.to(torch.float32).reshape(nm, B * V, J).contiguous().numpy()
        heat = heatmaps.detach().reshape(B * V, J, hw).contiguous().numpy()
        found = _compiled_bins(heatmaps, geometry, min_value, max_cells, n_lines)
        if found is None:  # no valid pair: the views' own terms only
            none = torch.zeros(0, dtype=torch.long)
            g = {"b": none, "v": none, "u": none, "query": torch.zeros(0, hw, dtype=torch.int32)}
            best = np.zeros((0, J, n_lines + 1), np.float32)
        else:
            g, best = found
        b, v, u = g["b"], g["v"], g["u"]
        wts = torch.stack([wt[b, v, u].to(torch.float32) for wt in wl], 1).contiguous().numpy()  # (P, nm, J)
        sums = torch.from_numpy(_kernels.weighted_sums(
            best, g["query"].numpy(), (b * V + v).numpy(), wts, heat, sw))
        outs = [sums[i].view(B, V, J, h, w) for i in range(nm)]
        return outs if many else outs[0]
    bags = scratch.get("bags")
    build = bags is None
    if build:  # (target b * V + v, source slot, pixel) -> row of the bin tables; no pair: the zero row
        zero_row = int(valid.sum()) * ((hw if exact else n_lines) + 1)
        bags = torch.full((B * V * S, hw), zero_row, dtype=torch.long, device=heatmaps.device)
    tables, offset = [], 0
    for b, v, u, best, query in _pair_linemax(
        heatmaps, F, valid, n_lines, min_value, exact, chunk, max_cells, geometry
    ):
        P, K1 = best.shape[:2]
        # weight the (small) bin tables, all weightings side by side
        wts = torch.cat([wt[b, v, u].to(best.dtype) for wt in wl], -1)  # (P, nm * J)
        tables.append((best[:, :, None, :] * wts.view(P, 1, nm, J)).reshape(P * K1, nmJ))
        if build:
            slot = u - (u > v).long()
            rows = query + offset + (torch.arange(P, device=query.device) * K1)[:, None]
            bags.index_copy_(0, (b * V + v) * S + slot, rows)
        offset += P * K1
    tables.append(heatmaps.new_zeros(1, nmJ))
    if build:
        assert offset == zero_row
        bags = bags.view(B * V, S, hw).transpose(1, 2).reshape(B * V * hw, S)
        if not exact:
            scratch["bags"] = bags
    # every pixel of every target view: the sum over its source views in one fused gather-and-sum
    sums = tnf.embedding_bag(bags, torch.cat(tables), mode="sum")  # (B * V * hw, nm * J)
    # one transpose to contiguous (B, V, J, h, w) per weighting: later elementwise ops on them run at full speed
    sums = sums.view(B, V, hw, nm, J).permute(3, 0, 1, 4, 2).contiguous()
    outs = [sums[i].view(B, V, J, h, w) for i in range(nm)]
    if sl:
        outs = [o + s[..., None, None] * heatmaps for o, s in zip(outs, sl)]
    return outs if many else outs[0]
