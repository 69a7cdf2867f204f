"""Softmax step and windowed soft-argmax decoding; back to image pixels."""

from __future__ import annotations

import pytest
import torch

from adafuse.errors import ShapeError
from adafuse.fusion.softargmax import heatmap_softmax, soft_argmax, to_image
from adafuse.fusion.synthetic import gaussian_heatmaps


def test_softmax_normalises():
    H = torch.rand(2, 3, 8, 9)
    p = heatmap_softmax(H, 0.05)
    assert p.shape == H.shape
    assert torch.allclose(p.flatten(-2).sum(-1), torch.ones(2, 3))
    with pytest.raises(ValueError, match="temperature"):
        heatmap_softmax(H, 0.0)


def test_soft_argmax_recovers_subpixel_gaussian_peaks():
    g = torch.Generator().manual_seed(0)
    pts = 8 + 40 * torch.rand(4, 6, 2, generator=g, dtype=torch.float64)
    H = gaussian_heatmaps(pts, (56, 48), sigma=2.0, dtype=torch.float64)
    joints, maxval, usable = soft_argmax(H, temperature=0.05, radius=5.0)
    assert joints.shape == (4, 6, 2) and maxval.shape == (4, 6) and bool(usable.all())
    assert float((joints - pts).abs().max()) < 0.05


def test_window_ignores_a_far_second_mode():
    H = gaussian_heatmaps(torch.tensor([[10.0, 10.0], [40.0, 30.0]]), (50, 40), 2.0).amax(0, keepdim=True)
    H = H * torch.tensor(1.0)
    H[0] = torch.maximum(H[0], 0.9 * gaussian_heatmaps(torch.tensor([40.0, 30.0]), (50, 40), 2.0))
    H[0] = torch.maximum(H[0], gaussian_heatmaps(torch.tensor([10.0, 10.0]), (50, 40), 2.0))
    windowed, _, _ = soft_argmax(H, radius=5.0)
    unwindowed, _, _ = soft_argmax(H, radius=None)
    assert float((windowed[0] - torch.tensor([10.0, 10.0])).abs().max()) < 0.05
    assert float((unwindowed[0] - torch.tensor([10.0, 10.0])).abs().max()) > 1.0


def test_low_confidence_rule():
    H = torch.zeros(1, 2, 10, 10)
    H[0, 0, 3, 4] = 0.5
    H[0, 1, 3, 4] = 0.01  # at the threshold: unusable (official: max <= 0.01)
    _, maxval, usable = soft_argmax(H, threshold=0.01)
    assert usable.tolist() == [[True, False]]


def test_soft_argmax_gradcheck():
    H = torch.rand(1, 2, 6, 7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda h: soft_argmax(h, 0.5, 3.0)[0], (H,), fast_mode=True)


def test_to_image_inverts_the_affine():
    A = torch.tensor([[0.25, 0.0, -10.0], [0.0, 0.2, -4.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    A = A.expand(2, 3, 3, 3)
    img = torch.rand(2, 3, 5, 2, dtype=torch.float64) * 400 + 50
    hm = (torch.cat([img, torch.ones_like(img[..., :1])], -1) @ A.transpose(-1, -2))[..., :2]
    assert torch.allclose(to_image(hm, A), img)
    with pytest.raises(ShapeError, match="affine"):
        to_image(hm, A[:, :2])
    with pytest.raises(ShapeError, match="joints"):
        to_image(hm[..., :1], A)
