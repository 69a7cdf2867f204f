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
  in closed form, and the cell's value is max-scattered into every bin that arc meets. Each pixel of v then
  reads the bin of its own line (one ``atan2`` per pixel and pair, shared by all joints). Lines outside the arc
  read 0. With ``exact=True`` every pixel's own line is sampled densely instead (the reference's values at the
  reference's cost, for tests).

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

Gradients flow to the selected maxima (scatter-amax into the bins, then a gather), so fusion trains end to end.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from adafuse.errors import ShapeError

__all__ = ["linemax_reference", "linemax_fast", "epipolar_weighted_sum", "check_fusion_inputs"]


def check_fusion_inputs(heatmaps: Tensor, F: Tensor, valid: Tensor | None) -> Tensor:
    """Check ``heatmaps`` (B, V, J, h, w), ``F`` (B, V, V, 3, 3), ``valid`` (B, V, V); return ``valid`` (filled)."""
    if not isinstance(heatmaps, Tensor) or heatmaps.dim() != 5:
        raise ShapeError(f"heatmaps must have shape (B, V, J, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}")
    B, V = heatmaps.shape[:2]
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
    return x - math.pi * torch.floor(x * (1.0 / math.pi))


def _query_bins(fr: dict[str, Tensor], w: int, h: int, K: int) -> Tensor:
    """(P, h*w) the bin of the line of each pixel of v; ``K`` where that line misses u's heatmap.

    A pixel ``x`` of v has the line ``Fn x`` in u, whose pencil coordinates are ``x . (Fn^T p)`` and
    ``x . (Fn^T q)``. (A pixel exactly at v's epipole has no line; it reads an arbitrary bin.)
    """
    Fn, p, q, lo, length = fr["Fn"], fr["p"], fr["q"], fr["lo"], fr["length"]
    grid = (_pixel_grid(w, h, torch.float64, Fn.device) @ fr["N"].T).float()  # (hw, 3) normalised
    AB = torch.cat([torch.einsum("pij,pi->pj", Fn, p), torch.einsum("pij,pi->pj", Fn, q)], 0).float()  # (2P, 3)
    ab = AB @ grid.T
    P = Fn.shape[0]
    rel = _wrapf(torch.atan2(ab[P:], ab[:P]) - lo.float()[:, None])
    query = torch.floor(rel * (K / length).float()[:, None]).clamp_max(K)  # >= K: outside the arc
    return query.long()


def _entry_bins(
    fr: dict[str, Tensor], pe: Tensor, cx: Tensor, cy: Tensor, w: int, h: int, K: int
) -> tuple[Tensor, Tensor]:
    """The bins whose line samples cell (cx, cy) of u for pair ``pe``, by the official sampling.

    A line samples cell (x, y) iff it crosses the cell's vertical segment ``x, [y - 0.5, y + 0.5]`` (the per-column
    sample) or its horizontal segment ``[x - 0.5, x + 0.5], y`` (the per-row sample). Through the epipole, the
    lines crossing a segment form the arc between the lines through its end points that holds the line through
    its middle (the cell centre); a cell's arc is the union of its two segments' arcs. A bin is hit when any of
    its lines is (the arcs intersect), so a bin's maximum bounds those of all its lines from above.

    Args:
        pe: (E,) pair of each entry; cx, cy: (E,) float cell coordinates (heatmap pixels).

    Returns:
        first: (E,) first bin hit (add offsets modulo K); count: (E,) number of consecutive bins hit.
    """
    p, q, e, lo, length = fr["p"], fr["q"], fr["e"], fr["lo"], fr["length"]
    s = max(w, h) / 2.0
    P1 = torch.linalg.cross(p, e).float()[pe]  # (E, 3): alpha(X) = X . P1, beta(X) = X . Q1 (normalised X)
    Q1 = torch.linalg.cross(q, e).float()[pe]
    xn = (cx - (w - 1) / 2.0) / s
    yn = (cy - (h - 1) / 2.0) / s
    ac = P1[:, 0] * xn + P1[:, 1] * yn + P1[:, 2]
    bc = Q1[:, 0] * xn + Q1[:, 1] * yn + Q1[:, 2]
    half = 0.5 / s
    t_c = _wrapf(torch.atan2(bc, ac))

    def arc(k: int) -> tuple[Tensor, Tensor]:  # segment along axis k: extents of its arc before / after t_c
        da, db = half * P1[:, k], half * Q1[:, k]
        tA = _wrapf(torch.atan2(bc - db, ac - da))
        tB = _wrapf(torch.atan2(bc + db, ac + da))
        L = _wrapf(tB - tA)
        inA = (_wrapf(t_c - tA) < L).float()
        start = tB + inA * (tA - tB)
        ln = (math.pi - L) + inA * (2 * L - math.pi)
        a = _wrapf(t_c - start)
        # a segment on a line through the epipole (rows of a rectified pair) is crossed by that line only
        keep = ((L > 1e-5) & (L < math.pi - 1e-5)).float()
        return a * keep, (ln - a) * keep

    a1, b1 = arc(1)  # vertical segment (y +- 0.5)
    a2, b2 = arc(0)  # horizontal segment (x +- 0.5)
    a, b = torch.maximum(a1, a2), torch.maximum(b1, b2)
    total = a + b
    L_arc = length.float()[pe]
    lo_e = lo.float()[pe]
    scale = K / L_arc
    rel = _wrapf(t_c - a - lo_e)
    rel = rel - math.pi * (rel > (math.pi + L_arc) / 2).float()  # the cell's arc starts before the bins
    first = torch.floor(rel * scale).clamp_min(0)
    partial = (L_arc < math.pi - 1e-6).float()
    last = torch.minimum(torch.ceil((rel + total) * scale) - 1, (K - 1) + K * (1 - partial))
    count = (last - first + 1).clamp(0, K)
    count = torch.maximum(count, K * (total >= math.pi).float())
    return first.long(), count.long()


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


_SPAN = 8  # bins written per block by one entry of the fast line-max


def _ragged_rank(counts: Tensor, dev) -> Tensor:
    """For counts (n,): 0..counts[i]-1 for each i, concatenated."""
    rep = torch.repeat_interleave(torch.arange(counts.numel(), device=dev), counts)
    return torch.arange(rep.numel(), device=dev) - (torch.cumsum(counts, 0) - counts)[rep]


def _selected_cells(
    heatmaps: Tensor, min_value: float, max_cells: int
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The cells that can be a line's maximum, per view, padded: among the ``max_cells`` strongest cells of each
    view-joint heatmap, those > 0 (outside samples read 0) and at least ``min_value`` times the maximum.

    Returns:
        value (B*V, n) (differentiable, 0 in the padding), joint (B*V, n) float, cx, cy (B*V, n) float cell
        coordinates, ok (B*V, n) float 1/0 (0: padding).
    """
    B, V, J, h, w = heatmaps.shape
    hw = h * w
    N = max(1, min(max_cells, hw))
    flat = heatmaps.reshape(B * V, J, hw)
    top, cell_of = flat.detach().topk(N, dim=-1)  # (B*V, J, N)
    keep = (top > 0) & (top >= min_value * top[..., :1])
    sel = torch.nonzero(keep.reshape(B * V, J * N))  # (m, 2): view, joint * N + rank
    cnt = torch.bincount(sel[:, 0], minlength=B * V)
    n = max(int(cnt.max()) if cnt.numel() else 0, 1)
    slot = torch.arange(sel.shape[0], device=sel.device) - (torch.cumsum(cnt, 0) - cnt)[sel[:, 0]]
    pos = sel[:, 0] * n + slot
    joint = torch.div(sel[:, 1], N, rounding_mode="floor")
    cell = cell_of.reshape(B * V, J * N)[sel[:, 0], sel[:, 1]]
    cy = torch.div(cell, w, rounding_mode="floor")
    cx = cell - cy * w
    z = torch.zeros(B * V * n, device=heatmaps.device)
    out = [z.index_put((pos,), t.float()).view(B * V, n) for t in (joint, cx, cy, torch.ones_like(cx))]
    vals = flat[sel[:, 0], joint, cell]  # differentiable
    value = heatmaps.new_zeros(B * V * n).index_put((pos,), vals)
    return (value.view(B * V, n), *out)


def _pair_linemax(
    heatmaps: Tensor, F: Tensor, valid: Tensor, n_lines: int, min_value: float, exact: bool, pair_chunk: int,
    max_cells: int = 256,
):
    """Yield (b, v, u, best, query) per chunk of P valid pairs: ``best`` (P, K + 1, J) the line-max of each bin
    (bin K: 0) and ``query`` (P, h*w) the bin of each pixel of v, so ``M[p, x] = best[p, query[p, x]]``."""
    B, V, J, h, w = heatmaps.shape
    hw = h * w
    dev = heatmaps.device
    bb, vv, uu = torch.nonzero(valid.transpose(1, 2), as_tuple=True)  # pair (v <- u) uses F[b, u, v]
    chunk = max(1, pair_chunk)
    if exact:
        table = torch.cat([heatmaps.permute(0, 1, 3, 4, 2).reshape(B * V * hw, J), heatmaps.new_zeros(1, J)], 0)
        zero_row = B * V * hw
    else:
        value, joint, cx, cy, ok = _selected_cells(heatmaps, min_value, max_cells)
        K = n_lines
    for start in range(0, bb.numel(), chunk):
        b, v, u = bb[start : start + chunk], vv[start : start + chunk], uu[start : start + chunk]
        P = b.numel()
        F_uv = F[b, u, v].to(torch.float64)
        if exact:
            lines, query = _exact_lines(F_uv, w, h)
            idx, zero = _line_samples(lines, w, h)
            Kx, S = idx.shape[1], idx.shape[2]
            base = ((b * V + u) * hw).view(P, 1, 1)
            gidx = torch.where(idx == hw, torch.full_like(idx, zero_row), idx + base)
            best = table.index_select(0, gidx.flatten()).view(P, Kx, S, J).amax(2)  # (P, K, J)
            best = torch.where(zero[..., None], best.clamp_min(0), best)
            yield b, v, u, torch.cat([best, best.new_zeros(P, 1, J)], 1), query  # (P, K + 1, J), (P, hw)
            continue
        fr = _pencil_frame(F_uv, w, h)
        query = _query_bins(fr, w, h, K)  # (P, hw)
        # entries: every selected cell of view u, once per pair (v <- u) of the chunk, padded to n per pair
        bu = b * V + u
        n = value.shape[1]
        pe = torch.arange(P, device=dev).repeat_interleave(n)
        e_val = value.index_select(0, bu).flatten()
        e_joint, e_cx, e_cy, e_ok = (t.index_select(0, bu).flatten() for t in (joint, cx, cy, ok))
        first, count = _entry_bins(fr, pe, e_cx, e_cy, w, h, K)
        count = count.float() * e_ok
        first = first.float()
        first = first - K * (first >= K).float()
        row = (pe.float() * J + e_joint) * (K + 1)  # (pair * J + joint) * (K + 1)
        # every entry writes its value into the bins of its arc, SPAN bins per block (index math in float32,
        # exact below 2^24); entries with longer arcs get extra blocks
        extra = (torch.ceil(count / _SPAN) - 1).clamp_min(0).long()
        offs = torch.arange(_SPAN, device=dev, dtype=torch.float32)[None]
        if bool((extra > 0).any()):
            xid = torch.repeat_interleave(torch.arange(count.numel(), device=dev), extra)
            xoff = (_ragged_rank(extra, dev).float() + 1) * _SPAN
            first = torch.cat([first, first[xid]])
            row = torch.cat([row, row[xid]])
            e_val = torch.cat([e_val, e_val[xid]])
            offs = offs + torch.cat([torch.zeros_like(count), xoff])[:, None]
            count = torch.cat([count, count[xid]])
        live = (offs < count[:, None]).float()  # (blocks, SPAN)
        k = first[:, None] + offs * live
        k = k - K * (k >= K).float()
        tgt = (row[:, None] + k).long().flatten()
        src = (e_val[:, None] * live.to(e_val.dtype)).flatten()  # 0 where dead: harmless (values > 0)
        buf = heatmaps.new_zeros(P * J * (K + 1))  # 0: lines with a sample outside the heatmap (and bin K)
        buf = torch.scatter_reduce(buf, 0, tgt, src, "amax", include_self=True)
        yield b, v, u, buf.view(P, J, K + 1).transpose(1, 2), query  # (P, K + 1, J), (P, hw)


def linemax_fast(
    heatmaps: Tensor,
    F: Tensor,
    valid: Tensor | None = None,
    n_lines: int = 512,
    min_value: float = 0.01,
    max_cells: int = 256,
    exact: bool = False,
    pair_chunk: int = 64,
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
        pair_chunk: pairs processed at once (bounds memory with many views).

    Returns:
        (B, V, V, J, h, w) ``M`` with ``M[:, v, u]`` as in ``linemax_reference``; differentiable w.r.t.
        ``heatmaps`` (the gradient goes to the selected maxima).
    """
    valid = check_fusion_inputs(heatmaps, F, valid)
    B, V, J, h, w = heatmaps.shape
    hw = h * w
    tables, rows = [], torch.full((B * V * V, hw), -1, dtype=torch.long, device=heatmaps.device)
    offset = 0
    for b, v, u, best, query in _pair_linemax(heatmaps, F, valid, n_lines, min_value, exact, pair_chunk, max_cells):
        P, K1 = best.shape[:2]
        tables.append(best.reshape(P * K1, J))
        rows[(b * V + v) * V + u] = query + offset + (torch.arange(P, device=query.device) * K1)[:, None]
        offset += P * K1
    tables.append(heatmaps.new_zeros(1, J))  # the diagonal and invalid pairs read this zero row
    rows = torch.where(rows < 0, torch.full_like(rows, offset), rows)
    out = torch.cat(tables).index_select(0, rows.flatten())  # one gather straight into the output layout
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
) -> Tensor | list[Tensor]:
    """``sum_{u != v} weights[b, v, u, j] * M[b, v, u, j](x)`` without storing ``M`` (the sums of Eq. 5 and Eq. 7).

    Args:
        heatmaps: (B, V, J, h, w).
        F: (B, V, V, 3, 3) as ``linemax_fast``.
        weights: (B, V, V, J) weight of source view u for target view v (``weights[:, v, u]``), or a list of such
            tensors: the line-max is computed once and each weighting summed (several fusion methods at once).
        valid: (B, V, V) pairs to use; the others contribute nothing.
        n_lines, min_value, max_cells, exact, pair_chunk: as ``linemax_fast``.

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
    full = V > 1 and bool(valid.sum() == B * V * (V - 1))
    if full:  # every target has V - 1 sources, contiguous in the pair order: chunks of whole targets
        pair_chunk = max(1, pair_chunk // (V - 1)) * (V - 1)
    parts, sums = [], heatmaps.new_zeros(B * V, hw, nm * J)
    for b, v, u, best, query in _pair_linemax(heatmaps, F, valid, n_lines, min_value, exact, pair_chunk, max_cells):
        P, K1 = best.shape[:2]
        # weight the (small) bin tables, all weightings side by side, then one gather per pixel
        wts = torch.cat([wt[b, v, u].to(best.dtype) for wt in wl], -1)  # (P, nm * J)
        table = (best.repeat(1, 1, nm) * wts[:, None, :]).reshape(P * K1, nm * J)
        qidx = query + (torch.arange(P, device=query.device) * K1)[:, None]
        M = table.index_select(0, qidx.flatten()).view(P, hw, nm * J)
        if full:
            parts.append(M.view(P // (V - 1), V - 1, hw, nm * J).sum(1))
        else:
            sums = sums.index_add(0, b * V + v, M)
    if full and parts:
        sums = torch.cat(parts)
    sums = sums.view(B, V, h, w, nm, J)
    outs = [sums[..., i, :].permute(0, 1, 4, 2, 3) for i in range(nm)]
    return outs if many else outs[0]
