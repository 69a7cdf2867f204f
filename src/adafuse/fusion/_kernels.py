"""Compiled (numba) kernels of the fast line-max's no-gradient path (``adafuse.fusion.linemax``).

The torch path of ``linemax_fast`` runs ~40 tensor operations per call, each a pass over memory; here the cell
selection, each selected cell's run of bins and the bin maxima are one loop nest, with the same float32 arithmetic
as the torch path (``_cell_arcs``, ``_query_bins``, ``_selected_cells``), so both give the same bins up to float32
rounding (tested in tests/fusion/test_linemax.py). Angles use a polynomial ``atan2`` (max error ~1e-7 rad, float32
rounding level; a bin is ~6e-3 rad wide): libm's scalar ``atan2`` would cost more than everything else here.

Used only without gradients, on CPU tensors (training takes the torch path, whose gradient goes to the selected
maxima). numba is a dependency of the package; if it cannot be imported the torch path is used everywhere.
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a core dependency; the torch path covers its absence
    numba = None

AVAILABLE = numba is not None

# atan(a) ~ a * sum_k C[k] a^(2k) on [0, 1]: least-squares fit reweighted towards minimax (max error 6e-9 in
# float64, 1.0e-7 evaluated in float32)
_C = np.array([0.9999998863807077, -0.33332597021336874, 0.19985906725311134, -0.14161229249587726,
               0.10498947225259221, -0.07234861219314334, 0.03978128179872516, -0.014401400079042727,
               0.0024567364513117694], dtype=np.float32)


def _jit(fn):
    # error_model "numpy": no zero-division checks (branches that keep LLVM from vectorising the loops)
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn) if AVAILABLE else fn


_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8 = (np.float32(c) for c in _C)
_PI = np.float32(math.pi)
_HALF_PI = np.float32(math.pi / 2)
_ONE = np.float32(1.0)


@_jit
def _atan2(y, x):
    """float32 atan2 in [-pi, pi] (polynomial; selects instead of branches, so it stays fast on mixed signs)."""
    ax, ay = abs(x), abs(y)
    mx = max(ax, ay)
    a = min(ax, ay) / (mx if mx > 0 else _ONE)
    s = a * a
    r = ((((((((_C8 * s + _C7) * s + _C6) * s + _C5) * s + _C4) * s + _C3) * s + _C2) * s + _C1) * s + _C0) * a
    r = _HALF_PI - r if ay > ax else r
    r = _PI - r if np.copysign(_ONE, x) < 0 else r  # -0.0 too, as libm
    return np.copysign(r, y)


@_jit
def _wrap(x):
    """float32 angle modulo pi in [0, pi), as the torch path's ``_wrapf``."""
    pi = np.float32(math.pi)
    return x + np.floor(x * np.float32(1.0 / math.pi)) * (-pi)


@_jit
def select_cells(heat, min_value, max_cells):
    """The cells of each view-joint heatmap that can be a line's maximum (as ``_selected_cells``).

    Args:
        heat: (N, hw) float32, one row per view-joint.

    Returns:
        start (N + 1,) int64 offsets into cells (int32 flat cell indices) and values (float32).
    """
    N, hw = heat.shape
    tiny = np.float32(1.4e-45)  # the smallest positive float32: outside samples read 0, so cells must be > 0
    mv = np.float32(min_value)
    thr = np.empty(N, np.float32)
    count = np.zeros(N, np.int64)
    for r in range(N):
        m = heat[r, 0]
        for i in range(1, hw):
            m = max(m, heat[r, i])
        t = max(m * mv, tiny)
        c = 0
        for i in range(hw):
            if heat[r, i] >= t:
                c += 1
        if c > max_cells:  # noisy heatmap: also among the max_cells strongest (ties at the cap kept)
            cand = np.empty(c, np.float32)
            c = 0
            for i in range(hw):
                if heat[r, i] >= t:
                    cand[c] = heat[r, i]
                    c += 1
            t = np.sort(cand)[c - max_cells]
            c = 0
            for i in range(hw):
                if heat[r, i] >= t:
                    c += 1
        thr[r] = t
        count[r] = c
    start = np.zeros(N + 1, np.int64)
    for r in range(N):
        start[r + 1] = start[r] + count[r]
    cells = np.empty(start[N], np.int32)
    values = np.empty(start[N], np.float32)
    for r in range(N):
        k = start[r]
        t = thr[r]
        for i in range(hw):
            if heat[r, i] >= t:
                cells[k] = i
                values[k] = heat[r, i]
                k += 1
    return start, cells, values


@_jit
def query_bins(coef, gx, gy, K):
    """(P, hw) int32 bin of each pixel's line (``K``: outside the arc), as ``_query_bins``.

    Args:
        coef: (P, 8) float32 per pair: A (3), B (3) (pencil coordinates of a pixel's line are ``A . g``, ``B . g``),
            ``lo`` and ``K / length``.
        gx, gy: (hw,) float32 normalised pixel coordinates.
    """
    P = coef.shape[0]
    hw = gx.shape[0]
    out = np.empty((P, hw), np.int32)
    for p in range(P):
        a0, a1, a2, b0, b1, b2, lo, scale = (coef[p, 0], coef[p, 1], coef[p, 2], coef[p, 3], coef[p, 4],
                                             coef[p, 5], coef[p, 6], coef[p, 7])
        for i in range(hw):
            al = a0 * gx[i] + a1 * gy[i] + a2
            be = b0 * gx[i] + b1 * gy[i] + b2
            rel = _wrap(_atan2(be, al) - lo)
            k = np.int64(np.floor(rel * scale))
            out[p, i] = min(k, K)
    return out


@_jit
def _runs(arc, cx, cy, K, first, count):
    """Each cell's run of bins for one pair, as ``_cell_arcs`` (a loop without branches: vectorised).

    Args:
        arc: (10,) float32, the pair's row of ``_arc_columns``.
        cx, cy: (n,) float32 cell coordinates in the source view.
        first, count: (n,) int64 outputs, the first bin in [0, K) and the run's length (0: none).
    """
    ax, ay, a0, bx, by, b0 = arc[0], arc[1], arc[2], arc[3], arc[4], arc[5]
    lo, scale, wrap_at, last_max = arc[6], arc[7], arc[8], arc[9]
    Kf = np.float32(K)
    inv_pi = np.float32(1.0 / math.pi)
    inv_K = np.float32(1.0) / Kf
    half = np.float32(0.5)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    xa, xb, ya, yb = half * ax, half * bx, half * ay, half * by
    for k in range(cx.shape[0]):
        ac = ax * cx[k] + ay * cy[k] + a0
        bc = bx * cx[k] + by * cy[k] + b0
        rho2 = ac * ac + bc * bc
        t_c = _wrap(_atan2(bc, ac))
        kappa = ac * xb - bc * xa  # half a cell along x
        mu = ac * xa + bc * xb
        dp = _atan2(kappa, rho2 + mu)
        dm = _atan2(-kappa, rho2 - mu)
        lo_s = max(-min(dp, dm), zero)
        hi_s = max(max(dp, dm), zero)
        kappa = ac * yb - bc * ya  # half a cell along y
        mu = ac * ya + bc * yb
        dp = _atan2(kappa, rho2 + mu)
        dm = _atan2(-kappa, rho2 - mu)
        lo_s = max(lo_s, -min(dp, dm))
        hi_s = max(hi_s, max(dp, dm))
        total = hi_s + lo_s
        rel = _wrap(t_c - lo_s - lo)
        rel = rel - (np.floor((rel - wrap_at) * inv_pi) + one) * _PI
        f = max(np.floor(rel * scale), zero)
        last = min(np.ceil((rel + total) * scale) - one, last_max)
        n = min(max(last - f + one, zero), Kf)
        n = Kf if total * inv_pi >= one else n  # the arc is a whole turn
        first[k] = np.int64(f - np.floor(f * inv_K) * Kf)
        count[k] = np.int64(n)


@_jit
def bin_maxima(pairs, arc, start, cells, values, J, w, K):
    """(P, J, K + 1) float32 line-max of each bin of each pair (bin K: 0), as the torch path's ``best``
    (transposed).

    Args:
        pairs: (P,) int64 source heatmap index ``b * V + u`` of each pair.
        arc: (P, 10) float32, ``_arc_columns`` of each pair.
        start, cells, values: ``select_cells`` of the (B * V * J) view-joint heatmaps.
    """
    P = pairs.shape[0]
    best = np.zeros((P, J, K + 1), np.float32)
    n_all = cells.shape[0]
    cxs = np.empty(n_all, np.float32)
    cys = np.empty(n_all, np.float32)
    for k in range(n_all):
        cys[k] = np.float32(cells[k] // w)
        cxs[k] = np.float32(cells[k] - (cells[k] // w) * w)
    n_max = 0
    for r in range(0, start.shape[0] - 1, J):  # the most cells of one view
        n_max = max(n_max, start[r + J] - start[r])
    first = np.empty(n_max, np.int64)
    count = np.empty(n_max, np.int64)
    for p in range(P):
        r0 = pairs[p] * J
        s0, s1 = start[r0], start[r0 + J]
        n = s1 - s0
        _runs(arc[p], cxs[s0:s1], cys[s0:s1], K, first[:n], count[:n])
        for j in range(J):
            row = best[p, j]
            for k in range(start[r0 + j] - s0, start[r0 + j + 1] - s0):
                f, c, val = first[k], count[k], values[s0 + k]
                e1 = min(f + c, K)
                for b in range(f, e1):  # the run, then its part wrapped around the end of the bins
                    row[b] = max(row[b], val)
                for b in range(f + c - e1):
                    row[b] = max(row[b], val)
    return best


@_jit
def assemble(best, query, target, n_rows):
    """(n_rows, J, hw) float32 ``M``: row ``target[p]`` reads ``best[p, j, query[p, x]]``; other rows are 0.

    Args:
        best: (P, J, K + 1) ``bin_maxima``; query: (P, hw) int32 bins; target: (P,) int64 output rows.
    """
    P, J = best.shape[0], best.shape[1]
    hw = query.shape[1]
    out = np.empty((n_rows, J, hw), np.float32)
    used = np.zeros(n_rows, np.bool_)
    for p in range(P):
        used[target[p]] = True
        q = query[p]
        for j in range(J):
            row = best[p, j]
            dst = out[target[p], j]
            for x in range(hw):
                dst[x] = row[q[x]]
    for r in range(n_rows):
        if not used[r]:
            out[r] = 0.0
    return out


@_jit
def weighted_sums(best, query, target, weights, heat, self_weights):
    """(nm, n_rows, J, hw) float32 ``self_weights[m, t, j] * heat[t, j] + sum_p weights[p, m, j] * best[p, j,
    query[p, x]]`` over the pairs ``p`` whose target row is ``target[p] = t`` (the sums of Eq. 5 and Eq. 7 for
    ``nm`` weightings at once, the view's own term included).

    Args:
        best: (P, J, K + 1); query: (P, hw) int32; target: (P,) int64 rows ``b * V + v``; weights: (P, nm, J);
        heat: (n_rows, J, hw) the heatmaps; self_weights: (nm, n_rows, J).
    """
    P, J = best.shape[0], best.shape[1]
    nm, n_rows = self_weights.shape[0], self_weights.shape[1]
    hw = query.shape[1]
    out = np.empty((nm, n_rows, J, hw), np.float32)
    for m in range(nm):
        for t in range(n_rows):
            for j in range(J):
                sw = self_weights[m, t, j]
                src, dst = heat[t, j], out[m, t, j]
                for x in range(hw):
                    dst[x] = sw * src[x]
    vals = np.empty(hw, np.float32)
    for p in range(P):
        q = query[p]
        t = target[p]
        for j in range(J):
            row = best[p, j]
            for x in range(hw):  # gather once, then one contiguous multiply-add per weighting
                vals[x] = row[q[x]]
            for m in range(nm):
                wt = weights[p, m, j]
                if wt != 0:
                    dst = out[m, t, j]
                    for x in range(hw):
                        dst[x] += wt * vals[x]
    return out
