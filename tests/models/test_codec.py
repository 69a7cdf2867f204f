import pytest
import torch

from adafuse.errors import ShapeError
from hypothesis import given, settings, strategies as st

from adafuse.models.codec import argmax, decode, encode, flat_argmax, soft_argmax


def _joints(n=200, lo=5.0, hi=27.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    return lo + torch.rand(n, 3, 2, generator=g, dtype=torch.float64) * (hi - lo)


def test_encode_shapes_peak_and_missing():
    j = torch.tensor([[[3.0, 4.0], [float("nan"), 1.0], [40.0, 2.0]]])
    hm, inside = encode(j, (32, 24), 2.0)
    assert hm.shape == (1, 3, 24, 32)
    assert hm[0, 0, 4, 3] == 1.0 and hm[0, 0].max() == 1.0
    assert hm[0, 1].abs().sum() == 0  # missing joint: empty target
    assert inside.tolist() == [[True, False, False]]
    # value one sigma away along x
    assert torch.isclose(hm[0, 0, 4, 5], torch.exp(torch.tensor(-0.5)))


def test_encode_inside_border():
    j = torch.tensor([[-0.5, 0.0], [-0.51, 0.0], [31.5, 23.5], [31.6, 0.0]])
    _, inside = encode(j, (32, 24), 1.0)
    assert inside.tolist() == [True, False, True, False]


@pytest.mark.parametrize("sigma", [1.0, 1.5, 2.0, 3.0])
def test_taylor_is_the_inverse_of_encode(sigma):
    j = _joints()
    hm, _ = encode(j, (32, 32), sigma)
    c, m = decode(hm, "taylor", sigma)
    assert (c - j).abs().max() < 1e-4
    assert (m <= 1).all() and (m > 0.6).all()


def test_argmax_and_quarter_errors_are_bounded():
    j = _joints()
    hm, _ = encode(j, (32, 32), 2.0)
    c, _ = argmax(hm)
    assert ((c - j).abs() <= 0.5 + 1e-9).all()
    assert torch.equal(c, c.round())
    cq, _ = decode(hm, "quarter")
    assert ((cq - j).abs() <= 0.25 + 1e-9).all()
    # integer joints: argmax exact
    ji = j.round()
    assert torch.equal(argmax(encode(ji, (32, 32), 2.0)[0])[0], ji)


def test_soft_argmax_variants():
    j = _joints(lo=8.0, hi=24.0)  # 4 sigma from the border
    hm, _ = encode(j, (32, 32), 2.0)
    full, _ = soft_argmax(hm, temperature=None)  # whole heatmap, raw weights: tiny truncation bias only
    assert (full - j).norm(dim=-1).max() < 0.01
    official, m = soft_argmax(hm, temperature=0.05, radius=2.5 * 2.0)
    assert (official - j).norm(dim=-1).max() < 0.1
    assert torch.allclose(m, hm.flatten(-2).amax(-1))


def test_soft_argmax_gradcheck():
    hm = torch.rand(1, 1, 4, 5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: soft_argmax(x, 0.3)[0], (hm,))
    assert torch.autograd.gradcheck(lambda x: soft_argmax(x, None, radius=2.0)[0], (hm,))


def test_noisy_heatmap_still_decodes_close():
    j = _joints()
    hm, _ = encode(j, (32, 32), 2.0)
    noisy = hm + 0.02 * torch.rand(hm.shape, generator=torch.Generator().manual_seed(1), dtype=hm.dtype)
    c, _ = decode(noisy, "taylor")
    assert (c - j).norm(dim=-1).max() < 0.25


def test_bad_inputs():
    with pytest.raises(ShapeError, match="joints"):
        encode(torch.zeros(3, 3), (8, 8), 1.0)
    with pytest.raises(ShapeError, match="sigma"):
        encode(torch.zeros(3, 2), (8, 8), 0.0)
    with pytest.raises(ShapeError, match="heatmaps"):
        decode(torch.zeros(8, 8))
    with pytest.raises(ShapeError, match="method"):
        decode(torch.zeros(1, 8, 8), "nope")


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 7), st.integers(1, 9), st.integers(1, 4), st.integers(0, 2**31 - 1))
def test_flat_argmax_is_the_first_maximum_in_row_major_order(h, w, levels, seed):
    # few distinct values: ties everywhere, the case where the row-maxima route could pick another cell
    g = torch.Generator().manual_seed(seed)
    hm = torch.randint(0, levels, (5, h, w), generator=g).float()
    ref_val, ref_idx = hm.flatten(-2).max(-1)
    first = torch.tensor([int(torch.nonzero(m.flatten() == m.max())[0]) for m in hm])
    val, idx = flat_argmax(hm)
    assert torch.equal(val, ref_val) and torch.equal(idx, first)


def test_encode_amplitude_scales_each_gaussian_and_zeroes_missing_joints():
    joints = torch.tensor([[[3.2, 4.7], [float("nan"), 1.0], [6.0, 2.0]]])
    amp = torch.tensor([[0.5, 0.9, 0.0]])
    plain, _ = encode(joints, (9, 8), 1.5)
    scaled, _ = encode(joints, (9, 8), 1.5, amp)
    assert torch.allclose(scaled, plain * amp[..., None, None])
    assert scaled[0, 1].abs().sum() == 0 and scaled[0, 2].abs().sum() == 0 and scaled[0, 0].max() > 0.4
