"""The epipolar line-max: exact mode == reference; the fast (binned) mode within its stated tolerance."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as tnf

from adafuse.errors import AdafuseError, ShapeError
from adafuse.fusion import _kernels
from adafuse.fusion.linemax import (
    clear_geometry_cache,
    epipolar_weighted_sum,
    geometry_cache_info,
    linemax_fast,
    linemax_reference,
    set_geometry_cache,
)
from adafuse.geometry.epipolar import fundamental_matrices

from .rigs import circle_rig, hard_rigs, pose_heatmaps, random_heatmaps


def dilate(H: torch.Tensor) -> torch.Tensor:
    B, V, J, h, w = H.shape
    return tnf.max_pool2d(H.reshape(-1, 1, h, w), 3, 1, 1).view(H.shape)


def check_tolerance(H, F, valid, n_lines=512, backend="auto"):
    """The stated tolerance of the binned fast path (cell_min_value = 0):
    (1) fast >= reference everywhere (a bin's value bounds all its lines from above);
    (2) fast <= reference on the 3x3-dilated heatmap except at lines within a cell of the border (< 0.5% of
    pixels)."""
    ref = linemax_reference(H, F, valid)
    fast = linemax_fast(H, F, valid, n_lines=n_lines, min_value=0.0, max_cells=10**9, backend=backend)
    assert bool((fast >= ref - 1e-9).all()), float((ref - fast).max())
    viol = (fast > linemax_reference(dilate(H), F, valid) + 1e-9).double().mean()
    assert float(viol) < 5e-3
    return ref, fast


RIG_CASES = [((24, 20), 3, 1), ((20, 28), 4, 2), ((32, 32), 2, 3)]


@pytest.mark.parametrize("size,V,seed", RIG_CASES)
def test_exact_mode_equals_reference_on_random_rigs(size, V, seed):
    _, cams_hm, _ = circle_rig(2, V, size, seed=seed)  # new geometry per frame and view
    F, valid = fundamental_matrices(cams_hm)
    H = random_heatmaps(2, V, 2, size, seed) - 0.05  # negative values too: the "0 outside" rule matters
    ref = linemax_reference(H, F, valid)
    exact = linemax_fast(H, F, valid, exact=True)
    assert ref.shape == (2, V, V, 2, size[1], size[0])
    assert torch.equal(exact, ref)
    assert bool((ref[:, torch.arange(V), torch.arange(V)] == 0).all())  # diagonal is zero


@pytest.mark.parametrize("size,V,seed", RIG_CASES)
def test_fast_within_tolerance_on_random_rigs(size, V, seed):
    _, cams_hm, _ = circle_rig(2, V, size, seed=seed)
    F, valid = fundamental_matrices(cams_hm)
    check_tolerance(random_heatmaps(2, V, 2, size, seed + 10), F, valid)


@pytest.mark.parametrize("name", ["epipole_inside", "parallel_horizontal", "parallel_vertical", "lines_miss"])
def test_hard_cases(name):
    size = (26, 18)
    cams_hm = hard_rigs(size)[name]
    F, valid = fundamental_matrices(cams_hm)
    assert bool(valid.sum() > 0)
    B, V = cams_hm.shape
    H = random_heatmaps(B, V, 2, size, 7)
    ref, fast = check_tolerance(H, F, valid)
    assert torch.equal(linemax_fast(H, F, valid, exact=True), ref)
    if name == "lines_miss":  # some lines really miss the heatmap: both give exact zeros there
        assert bool(((ref == 0) & (fast == 0)).any())


def test_fast_converges_to_reference_with_more_lines():
    size = (24, 24)
    _, cams_hm, _ = circle_rig(1, 3, size, seed=5)
    F, valid = fundamental_matrices(cams_hm)
    H = random_heatmaps(1, 3, 1, size, 5)
    ref = linemax_reference(H, F, valid)
    fr = [float((linemax_fast(H, F, valid, n_lines=k, min_value=0.0, max_cells=10**9) != ref).double().mean()) for k in (64, 512, 8192)]
    assert fr[0] > fr[1] > fr[2]
    assert fr[2] < 0.01


def test_gaussian_heatmaps_tolerance_and_min_value():
    """Gaussian heatmaps (sigma 2): with the default cell_min_value 0.01 the fast path is never below the reference
    by more than 0.01 x the peak; few pixels differ at all."""
    size = (40, 32)
    _, cams_hm, _ = circle_rig(1, 4, size, seed=2)
    F, valid = fundamental_matrices(cams_hm)
    H, _ = pose_heatmaps(cams_hm, 3, seed=2)
    ref = linemax_reference(H, F, valid)
    fast = linemax_fast(H, F, valid)  # defaults: 512 lines, min_value 0.01
    d = fast - ref
    assert float(d.min()) >= -0.01 - 1e-9
    assert float((d.abs() > 0.01).double().mean()) < 0.03
    assert float(d.abs().mean()) < 0.005


def test_view_permutation_equivariance():
    size = (20, 16)
    _, cams_hm, _ = circle_rig(1, 4, size, seed=9)
    H = random_heatmaps(1, 4, 2, size, 9)
    perm = torch.tensor([2, 0, 3, 1])
    F, valid = fundamental_matrices(cams_hm)
    M = linemax_fast(H, F, valid, n_lines=256)
    Fp, validp = fundamental_matrices(cams_hm[:, perm])
    Mp = linemax_fast(H[:, perm], Fp, validp, n_lines=256)
    assert torch.allclose(Mp, M[:, perm][:, :, perm], atol=1e-12)


def test_two_views_and_weighted_sum():
    size = (22, 18)
    _, cams_hm, _ = circle_rig(3, 2, size, seed=4)
    F, valid = fundamental_matrices(cams_hm)
    H = random_heatmaps(3, 2, 3, size, 4)
    M = linemax_fast(H, F, valid, n_lines=256)
    w = torch.rand(3, 2, 2, 3, dtype=torch.float64)
    s1, s2 = epipolar_weighted_sum(H, F, [w, 2 * w], valid, n_lines=256)
    expect = (M * w[..., None, None]).sum(2)
    assert torch.allclose(s1, expect, atol=1e-12)
    assert torch.allclose(s2, 2 * expect, atol=1e-12)


def test_gradients_go_to_selected_maxima():
    size = (12, 10)
    _, cams_hm, _ = circle_rig(1, 2, size, seed=1)
    F, valid = fundamental_matrices(cams_hm)
    H = random_heatmaps(1, 2, 1, size, 1).requires_grad_(True)
    M = linemax_fast(H, F, valid, n_lines=128, min_value=0.0, max_cells=10**9)
    v, u, y, x = 0, 1, 4, 5
    assert float(M[0, v, u, 0, y, x].detach()) > 0
    (g,) = torch.autograd.grad(M[0, v, u, 0, y, x], H)
    assert float(g.sum()) == pytest.approx(1.0)
    assert int((g != 0).sum()) == 1  # one-hot at the cell holding the maximum
    assert float(H.detach()[g != 0]) == pytest.approx(float(M[0, v, u, 0, y, x].detach()))
    assert float(g[0, v].abs().sum()) == 0.0  # nothing flows to the target view's own heatmap


@pytest.mark.parametrize("exact", [False, True])
def test_gradcheck(exact):
    size = (7, 6)
    _, cams_hm, _ = circle_rig(1, 3, size, seed=3)
    F, valid = fundamental_matrices(cams_hm)
    H = (random_heatmaps(1, 3, 1, size, 3, power=1.0) + 0.1).requires_grad_(True)
    f = lambda h: linemax_fast(h, F, valid, n_lines=64, min_value=0.0, max_cells=10**9, exact=exact)  # noqa: E731
    assert torch.autograd.gradcheck(f, (H,), eps=1e-6, atol=1e-6, fast_mode=True)


def test_bad_inputs_name_the_argument():
    H = torch.zeros(1, 2, 1, 8, 8)
    F = torch.zeros(1, 2, 2, 3, 3)
    with pytest.raises(ShapeError, match="heatmaps"):
        linemax_fast(H[0], F)
    with pytest.raises(ShapeError, match="F must"):
        linemax_fast(H, F[:, :1])
    with pytest.raises(ShapeError, match="valid"):
        linemax_reference(H, F, torch.ones(1, 3, 3, dtype=torch.bool))
    with pytest.raises(ShapeError, match="weights"):
        epipolar_weighted_sum(H, F, torch.zeros(1, 2, 2, 5))
    Hn = H.clone()
    Hn[0, 1, 0, 2, 3] = float("nan")
    for backend in ("auto", "torch"):
        with pytest.raises(AdafuseError, match="NaN or inf .*view 1, joint 0"):
            linemax_fast(Hn, F, backend=backend)


def test_invalid_pairs_contribute_nothing():
    size = (10, 8)
    _, cams_hm, _ = circle_rig(1, 3, size, seed=6)
    F, valid = fundamental_matrices(cams_hm)
    valid = valid.clone()
    valid[0, 0, 1] = valid[0, 1, 0] = False
    H = random_heatmaps(1, 3, 1, size, 6)
    for M in (linemax_fast(H, F, valid, n_lines=64), linemax_reference(H, F, valid)):
        assert float(M[0, 0, 1].abs().sum()) == 0.0 and float(M[0, 1, 0].abs().sum()) == 0.0
        assert float(M[0, 0, 2].abs().sum()) > 0.0


def test_max_cells_bounds_the_cost_and_the_error_on_noisy_heatmaps():
    """With a cap on the cells per view-joint, fast >= reference - the (cap + 1)-th largest value."""
    size = (24, 20)
    _, cams_hm, _ = circle_rig(1, 3, size, seed=8)
    F, valid = fundamental_matrices(cams_hm)
    H, _ = pose_heatmaps(cams_hm, 2, seed=8)
    H = H + 0.02 * random_heatmaps(1, 3, 2, size, 8, power=1.0)  # background noise everywhere
    cap = 40
    ref = linemax_reference(H, F, valid)
    fast = linemax_fast(H, F, valid, min_value=0.0, max_cells=cap)
    c = H.flatten(-2).sort(-1, descending=True).values[..., cap]  # (B, V, J): largest value left out
    bound = c[:, None, :, :, None, None]  # source view u along dim 2 of M
    assert bool((fast >= ref - bound - 1e-9).all())
    assert bool((fast < ref - 1e-9).any())  # the cap does drop some background maxima


# ---- the geometry cache (static rigs) ----------------------------------------------------------------------------
def _cache_cases():
    size = (26, 18)
    cases = [(name, cams, size) for name, cams in hard_rigs(size).items()]
    for size_, V, seed in RIG_CASES:
        cases.append((f"circle{seed}", circle_rig(2, V, size_, seed=seed)[1], size_))
    return cases


@pytest.mark.parametrize("case", _cache_cases(), ids=lambda c: c[0])
def test_cached_call_equals_uncached(case):
    """A fixed rig: the first call is cold, the second builds the cache, later ones hit it; all agree exactly."""
    _, cams_hm, size = case
    F, valid = fundamental_matrices(cams_hm)
    B, V = cams_hm.shape
    H = random_heatmaps(B, V, 2, size, 11)
    H[0, 0, 0] = 0.0  # an empty heatmap too
    clear_geometry_cache()
    cold = linemax_fast(H, F, valid)
    assert geometry_cache_info()["cached"] == 0
    built = linemax_fast(H, F, valid)
    assert geometry_cache_info()["cached"] == 1
    H2 = random_heatmaps(B, V, 2, size, 12)  # same cameras, new heatmaps: a cache hit
    hit = linemax_fast(H2, F, valid)
    set_geometry_cache(0)  # cache off: always cold
    try:
        off = linemax_fast(H2, F, valid)
        assert geometry_cache_info()["cached"] == 0
    finally:
        set_geometry_cache(4)
    assert torch.equal(cold, built)
    assert torch.equal(hit, off)
    w = torch.rand(B, V, V, 2, dtype=torch.float64)
    clear_geometry_cache()
    s_cold = epipolar_weighted_sum(H2, F, w, valid)
    epipolar_weighted_sum(H2, F, w, valid)
    s_hit = epipolar_weighted_sum(H2, F, w, valid)
    assert geometry_cache_info()["cached"] >= 1
    assert torch.allclose(s_cold, s_hit, rtol=0, atol=1e-12)
    assert torch.allclose(s_hit, (off * w[..., None, None]).sum(2), rtol=0, atol=1e-12)


def test_cache_is_invalidated_by_new_cameras():
    size = (24, 20)
    _, cams_a, _ = circle_rig(1, 3, size, seed=21)
    _, cams_b, _ = circle_rig(1, 3, size, seed=22)
    Fa, va = fundamental_matrices(cams_a)
    Fb, vb = fundamental_matrices(cams_b)
    vb2 = vb.clone()
    vb2[0, 0, 1] = vb2[0, 1, 0] = False
    H = random_heatmaps(1, 3, 2, size, 21)
    set_geometry_cache(0)  # references: cache off
    try:
        Mb_ref = linemax_fast(H, Fb, vb)
        Mb2_ref = linemax_fast(H, Fb, vb2)
    finally:
        set_geometry_cache(4)
    for _ in range(3):
        Ma = linemax_fast(H, Fa, va)
    assert geometry_cache_info()["cached"] == 1
    Mb = linemax_fast(H, Fb, vb)  # new cameras: cold, not the cached geometry of rig a
    assert torch.equal(Mb, Mb_ref) and not torch.equal(Ma, Mb)
    assert torch.equal(linemax_fast(H, Fb, vb), Mb_ref)  # b seen twice: built
    assert torch.equal(linemax_fast(H, Fb, vb), Mb_ref)  # and hit
    assert geometry_cache_info()["cached"] == 2
    for _ in range(3):  # a change of the valid pairs alone is a new key
        assert torch.equal(linemax_fast(H, Fb, vb2), Mb2_ref)
    assert geometry_cache_info()["cached"] == 3
    Fb3 = Fb.clone()
    Fb3[0, 0, 1] *= 1.0 + 1e-12  # any change of F is a new key
    linemax_fast(H, Fb3, vb)
    assert geometry_cache_info()["cached"] == 3 and geometry_cache_info()["seen"] >= 1


def test_cached_gradients_go_to_selected_maxima():
    size = (12, 10)
    _, cams_hm, _ = circle_rig(1, 2, size, seed=1)
    F, valid = fundamental_matrices(cams_hm)
    H = random_heatmaps(1, 2, 1, size, 1).requires_grad_(True)
    clear_geometry_cache()
    grads = []
    for _ in range(3):  # cold, build, hit
        M = linemax_fast(H, F, valid, n_lines=128, min_value=0.0, max_cells=10**9)
        (g,) = torch.autograd.grad(M[0, 0, 1, 0, 4, 5], H)
        grads.append(g)
    assert geometry_cache_info()["cached"] == 1
    assert torch.equal(grads[0], grads[2]) and int((grads[2] != 0).sum()) == 1


# ---- the compiled (numba) path: CPU float32 heatmaps without gradients ----------------------------------------------
needs_numba = pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not importable")


@needs_numba
@pytest.mark.parametrize("size,V,seed", RIG_CASES)
def test_compiled_within_tolerance_on_random_rigs(size, V, seed):
    _, cams_hm, _ = circle_rig(2, V, size, seed=seed)
    F, valid = fundamental_matrices(cams_hm)
    check_tolerance(random_heatmaps(2, V, 2, size, seed + 10).float(), F, valid, backend="numba")


@needs_numba
@pytest.mark.parametrize("name", ["epipole_inside", "parallel_horizontal", "parallel_vertical", "lines_miss"])
def test_compiled_hard_cases(name):
    size = (26, 18)
    cams_hm = hard_rigs(size)[name]
    F, valid = fundamental_matrices(cams_hm)
    B, V = cams_hm.shape
    ref, fast = check_tolerance(random_heatmaps(B, V, 2, size, 7).float(), F, valid, backend="numba")
    if name == "lines_miss":
        assert bool(((ref == 0) & (fast == 0)).any())


@needs_numba
@pytest.mark.parametrize("seed", [2, 3])
def test_compiled_agrees_with_torch_path(seed):
    """Same bins up to float32 rounding: (almost) every entry equal, the rest within the stated tolerance."""
    size = (40, 32)
    _, cams_hm, _ = circle_rig(2, 5, size, seed=seed)
    F, valid = fundamental_matrices(cams_hm)
    H, _ = pose_heatmaps(cams_hm, 3, seed=seed, dtype=torch.float32)
    clear_geometry_cache()
    Mt = linemax_fast(H, F, valid, backend="torch")
    Mn = linemax_fast(H, F, valid, backend="numba")
    assert Mn.dtype == torch.float32 and Mn.shape == Mt.shape and Mn.is_contiguous()
    assert float((Mn != Mt).double().mean()) < 1e-4
    ref = linemax_reference(H, F, valid)
    assert float((Mn - ref).min()) >= -0.01 - 1e-6  # cells >= 1 % of the peak: never more than that below
    assert torch.equal(linemax_fast(H, F, valid), Mn)  # "auto" takes the compiled path here


def _float_rig(B: int, V: int, J: int, size: tuple[int, int], seed: int):
    """F, valid of a random circular rig and float32 random heatmaps on it (the compiled path's input)."""
    _, cams_hm, _ = circle_rig(B, V, size, seed=seed)
    F, valid = fundamental_matrices(cams_hm)
    return F, valid, random_heatmaps(B, V, J, size, seed).float()


@needs_numba
def test_compiled_weighted_sums_and_self_weights():
    size = (22, 18)
    F, valid, H = _float_rig(2, 3, 3, size, 4)
    g = torch.Generator().manual_seed(4)
    w = [torch.rand(2, 3, 3, 3, generator=g) for _ in range(2)]
    sw = [torch.rand(2, 3, 3, generator=g) for _ in range(2)]
    M = linemax_fast(H, F, valid, n_lines=256, backend="numba")
    for s, wt, selfw in zip(epipolar_weighted_sum(H, F, w, valid, n_lines=256, backend="numba", self_weights=sw),
                            w, sw):
        expect = (M * wt[..., None, None]).sum(2) + selfw[..., None, None] * H
        assert torch.allclose(s, expect, rtol=1e-5, atol=1e-6)
    # the torch path takes the same self_weights
    st = epipolar_weighted_sum(H.double(), F, w[0].double(), valid, n_lines=256, self_weights=sw[0].double())
    expect = (linemax_fast(H.double(), F, valid, n_lines=256) * w[0].double()[..., None, None]).sum(2)
    assert torch.allclose(st, expect + sw[0].double()[..., None, None] * H.double(), atol=1e-12)
    with pytest.raises(ShapeError, match="self_weights"):
        epipolar_weighted_sum(H, F, w, valid, self_weights=sw[:1])


@needs_numba
def test_compiled_permutation_cache_and_max_cells():
    size = (24, 20)
    _, cams_hm, _ = circle_rig(1, 4, size, seed=9)
    F, valid = fundamental_matrices(cams_hm)
    H, _ = pose_heatmaps(cams_hm, 2, seed=9, dtype=torch.float32)
    H = H + 0.02 * random_heatmaps(1, 4, 2, size, 9, power=1.0).float()  # noisy: the cap matters
    clear_geometry_cache()
    cold = linemax_fast(H, F, valid, backend="numba", min_value=0.0, max_cells=40)
    hit = linemax_fast(H, F, valid, backend="numba", min_value=0.0, max_cells=40)
    assert geometry_cache_info()["cached"] >= 1 and torch.equal(cold, hit)
    set_geometry_cache(0)
    try:
        assert torch.equal(linemax_fast(H, F, valid, backend="numba", min_value=0.0, max_cells=40), cold)
    finally:
        set_geometry_cache(4)
    ref = linemax_reference(H, F, valid)
    c = H.flatten(-2).sort(-1, descending=True).values[..., 40]
    assert bool((cold >= ref - c[:, None, :, :, None, None] - 1e-6).all())
    assert bool((cold < ref - 1e-6).any())
    perm = torch.tensor([2, 0, 3, 1])
    Fp, validp = fundamental_matrices(cams_hm[:, perm])
    Mp = linemax_fast(H[:, perm], Fp, validp, backend="numba", min_value=0.0, max_cells=40)
    assert float((Mp != cold[:, perm][:, :, perm]).double().mean()) < 1e-4


def test_backend_choice_and_errors():
    size = (12, 10)
    _, cams_hm, _ = circle_rig(1, 2, size, seed=1)
    F, valid = fundamental_matrices(cams_hm)
    H = random_heatmaps(1, 2, 1, size, 1).float().requires_grad_(True)
    with pytest.raises(AdafuseError, match="backend must be one of"):
        linemax_fast(H, F, valid, backend="cuda-kernels")
    with pytest.raises(AdafuseError, match="numba backend"):
        linemax_fast(H, F, valid, backend="numba")  # gradients asked for
    with pytest.raises(AdafuseError, match="numba backend"):
        linemax_fast(H.detach().double(), F, valid, backend="numba")
    # "auto" with gradients takes the torch path: the gradient is one-hot at the selected maximum
    M = linemax_fast(H, F, valid, n_lines=128, min_value=0.0, max_cells=10**9)
    (g,) = torch.autograd.grad(M[0, 0, 1, 0, 4, 5], H)
    assert int((g != 0).sum()) == 1


@needs_numba
def test_compiled_linemax_with_trainable_weights():
    """Weight-net training with a frozen backbone: compiled line-max, differentiable weighted sum."""
    F, valid, H = _float_rig(1, 3, 2, (16, 12), 5)
    w = torch.rand(1, 3, 3, 2, generator=torch.Generator().manual_seed(5)).requires_grad_(True)
    sw = torch.rand(1, 3, 2, generator=torch.Generator().manual_seed(6)).requires_grad_(True)
    s = epipolar_weighted_sum(H, F, w, valid, n_lines=128, self_weights=sw)
    M = linemax_fast(H, F, valid, n_lines=128)  # compiled
    assert torch.allclose(s, (M * w[..., None, None]).sum(2) + sw[..., None, None] * H, atol=1e-6)
    gw, gs = torch.autograd.grad(s.sum(), (w, sw))
    assert torch.allclose(gw, M.sum((-2, -1)), rtol=1e-5, atol=1e-5)
    assert torch.allclose(gs, H.sum((-2, -1)), rtol=1e-5, atol=1e-5)
