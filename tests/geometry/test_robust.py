from itertools import combinations

import pytest
import torch
from hypothesis import given, settings, strategies as st

from adafuse.errors import ShapeError
from adafuse.geometry.robust import triangulate_exclusion
from adafuse.geometry.triangulation import triangulate
from geom_rigs import random_points, random_rig


def noisy(x: torch.Tensor, sigma: float, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return x + sigma * torch.randn(x.shape, generator=g, dtype=x.dtype)


def pose2sim_reference(cams, x, w, threshold, min_views):
    """Pose2Sim's while loop, one point at a time with the plain DLT (a slow, independent spelling of the rule)."""
    V, N = x.shape[0], x.shape[1]
    out = torch.full((N, 3), float("nan"), dtype=x.dtype)
    kept = torch.zeros(V, N, dtype=torch.bool)
    for n in range(N):
        avail = [v for v in range(V) if w[v, n] > 0 and torch.isfinite(x[v, n]).all()]
        if len(avail) < min_views:
            continue
        off, best = 0, None
        while True:
            level = []
            for sub in combinations(avail, len(avail) - off):
                idx = torch.tensor(sub)
                r = triangulate(cams[idx], x[idx, n : n + 1], w[idx, n : n + 1])
                if r.valid.all():
                    level.append((float(r.reprojection_error[:, 0].mean()), sub, r.points[0]))
            if level:
                best = min(level, key=lambda t: t[0])
            if (best is not None and best[0] <= threshold) or len(avail) - off - 1 < min_views:
                break
            off += 1
        out[n] = best[2]
        kept[list(best[1]), n] = True
    return out, kept


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(3, 6), threshold=st.floats(3.0, 30.0))
def test_matches_a_per_point_spelling_of_pose2sims_rule(seed, V, threshold):
    N = 12
    cams = random_rig(seed, V=V)
    X = random_points(seed, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 2.0, seed)
    g = torch.Generator().manual_seed(seed)
    w = 0.2 + torch.rand(V, N, generator=g, dtype=x.dtype)
    wrong = torch.rand(V, N, generator=g) < 0.25
    x = torch.where(wrong.unsqueeze(-1), x + 40 + 100 * torch.rand(V, N, 2, generator=g, dtype=x.dtype), x)
    w[torch.rand(V, N, generator=g) < 0.1] = 0
    ref, kept = pose2sim_reference(cams, x, w, threshold, 2)
    r = triangulate_exclusion(cams, x, w, threshold_px=threshold)
    ok = torch.isfinite(ref).all(-1)
    assert torch.equal(r.valid, ok)
    torch.testing.assert_close(r.points[ok], ref[ok], atol=1e-9, rtol=0)
    assert torch.equal(r.inliers[:, ok], kept[:, ok])


def test_clean_views_are_all_kept_and_a_wrong_view_is_left_out():
    V, N = 5, 100
    cams = random_rig(31, V=V)
    X = random_points(31, N)
    x = noisy(cams.project(X.expand(V, -1, 3)), 1.0, 31)
    r = triangulate_exclusion(cams, x)
    assert r.inliers.all()
    torch.testing.assert_close(r.points, triangulate(cams, x).points, atol=1e-12, rtol=0)
    x[2, ::2] += torch.tensor([150.0, -80.0], dtype=x.dtype)
    r = triangulate_exclusion(cams, x, threshold_px=10.0)
    assert not r.inliers[2, ::2].any() and r.inliers[:, 1::2].all()
    assert (r.points - X).norm(dim=-1).max() < 0.01


def test_batched_and_bad_inputs():
    V, B, J = 4, 3, 5
    cams = random_rig(32, V=V)
    X = random_points(32, B * J).view(B, J, 3)
    x = noisy(cams.project(X.unsqueeze(1).expand(B, V, J, 3)), 1.0, 32)
    x[1, 0] += 200
    r = triangulate_exclusion(cams, x)
    assert r.points.shape == (B, J, 3) and r.inliers.shape == (B, V, J)
    assert not r.inliers[1, 0].any() and r.inliers[0].all()
    with pytest.raises(ShapeError, match="min_views"):
        triangulate_exclusion(cams, x, min_views=1)
    with pytest.raises(ShapeError, match="threshold_px"):
        triangulate_exclusion(cams, x, threshold_px=0)
    big = random_rig(33, V=14)
    with pytest.raises(ShapeError, match="subsets"):
        triangulate_exclusion(big, torch.zeros(14, 2, 2, dtype=torch.float64))


# ---- left/right swaps -----------------------------------------------------------------------------------------------
from adafuse.geometry.robust import undo_swaps  # noqa: E402


def _pairs_scene(seed: int, V: int, B: int = 8):
    """Joints (B, 6, 3): three left/right pairs 0.3 m apart; clean detections (B, V, 6, 2)."""
    cams = random_rig(seed, V=V)
    g = torch.Generator().manual_seed(seed)
    centre = random_points(seed, B * 3).view(B, 3, 1, 3)
    side = torch.tensor([[0.15, 0.0, 0.0], [-0.15, 0.0, 0.0]], dtype=torch.float64)
    rot = torch.rand(B, 3, 1, 1, generator=g, dtype=torch.float64) * 2 * torch.pi
    off = torch.cat([side[..., :1] * torch.cos(rot), side[..., :1] * torch.sin(rot), side[..., 2:].expand(B, 3, 2, 1)], -1)
    X = (centre + off).view(B, 6, 3)
    x = noisy(cams.project(X.unsqueeze(1).expand(B, V, 6, 3)), 1.0, seed)
    return cams, X, x


PAIRS = torch.tensor([[0, 1], [2, 3], [4, 5]])


def _swap(x, b, v, pair):
    i, j = PAIRS[pair].tolist()
    x[b, v, [i, j]] = x[b, v, [j, i]].clone()


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), V=st.integers(4, 7), data=st.data())
def test_undo_swaps_finds_the_swapped_views(seed, V, data):
    cams, X, x = _pairs_scene(seed, V)
    truth = torch.zeros(x.shape[:-1], dtype=torch.bool)
    wrong = x.clone()
    for b in range(x.shape[0]):
        pair = data.draw(st.integers(0, 2))
        for v in data.draw(st.lists(st.integers(0, V - 1), max_size=2 if V >= 6 else 1, unique=True)):
            _swap(wrong, b, v, pair)
            truth[b, v, PAIRS[pair]] = True
    # a swap matters only where the two joints project apart: near-coincident pairs may be left as they are
    proj = cams.project(X.unsqueeze(1).expand(*x.shape[:-1], 3))
    apart = (proj[..., PAIRS[:, 0], :] - proj[..., PAIRS[:, 1], :]).norm(dim=-1) > 40  # (B, V, 3)
    apart = apart.repeat_interleave(2, -1)
    fixed, _, swapped = undo_swaps(cams, wrong, None, PAIRS)
    assert torch.equal(swapped & apart, truth & apart)
    assert not (swapped & ~truth).any()  # never swaps a right pair
    torch.testing.assert_close(fixed[apart | ~truth], x[apart | ~truth])


def test_undo_swaps_clean_views_and_weights_follow():
    cams, X, x = _pairs_scene(3, 5)
    w = torch.rand(x.shape[:-1], generator=torch.Generator().manual_seed(1), dtype=x.dtype) + 0.5
    same, w_same, swapped = undo_swaps(cams, x, w, PAIRS)
    assert not swapped.any() and torch.equal(same, x) and torch.equal(w_same, w)
    wrong, ww = x.clone(), w.clone()
    _swap(wrong, 0, 2, 1)
    ww[0, 2, [2, 3]] = ww[0, 2, [3, 2]].clone()
    fixed, wf, swapped = undo_swaps(cams, wrong, ww, PAIRS)
    assert swapped[0, 2, [2, 3]].all() and swapped.sum() == 2
    torch.testing.assert_close(fixed, x)
    torch.testing.assert_close(wf, w)
    with pytest.raises(ShapeError, match="pairs"):
        undo_swaps(cams, x, None, torch.tensor([0, 1]))
    with pytest.raises(ShapeError, match="pairs index joints"):
        undo_swaps(cams, x, None, torch.tensor([[0, 9]]))


def test_undo_swaps_leaves_the_seed_257_scene_alone():
    """Reported by the property test (seed 257, V 4, nothing swapped): no swap on a clean scene."""
    cams, X, x = _pairs_scene(257, 4)
    fixed, _, swapped = undo_swaps(cams, x, None, PAIRS)
    assert not swapped.any() and torch.equal(fixed, x)


def test_undo_swaps_a_clean_view_is_not_swapped_for_a_swapped_one():
    """Four views, view 2's pair swapped: clean view 0's leave-one-out point (from views 1, 2, 3) is pulled by view 2
    far enough that view 0's labels look swapped (the leave-one-out rule alone swapped view 0 and left view 2); the
    whole rig's consensus picks view 2. Found by a sweep over seeds."""
    cams, X, x = _pairs_scene(0, 4)
    wrong = x.clone()
    _swap(wrong, 7, 2, 1)
    fixed, _, swapped = undo_swaps(cams, wrong, None, PAIRS)
    truth = torch.zeros_like(swapped)
    truth[7, 2, [2, 3]] = True
    assert torch.equal(swapped, truth)
    torch.testing.assert_close(fixed, x)
