"""Synthetic rigs and heatmaps used by the fusion tests and benchmark."""

from __future__ import annotations

import torch

from adafuse.fusion.synthetic import circle_rig, gaussian_heatmaps, look_at


def test_look_at_points_the_optical_axis_at_the_target():
    C = torch.tensor([[3.0, 1.0, 1.5], [-2.0, 2.0, 0.5]], dtype=torch.float64)
    T = torch.tensor([[0.0, 0.0, 1.0], [0.5, -0.5, 1.0]], dtype=torch.float64)
    R, t = look_at(C, T)
    xc = (R @ T.unsqueeze(-1)).squeeze(-1) + t
    assert torch.allclose(xc[:, :2], torch.zeros(2, 2, dtype=torch.float64), atol=1e-12)
    assert bool((xc[:, 2] > 0).all())
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(2, 3, 3), atol=1e-12)


def test_circle_rig_crops_see_the_person():
    cams, cams_hm, A = circle_rig(3, 5, (48, 32), seed=0)
    assert tuple(cams.shape) == tuple(cams_hm.shape) == (3, 5) and A.shape == (3, 5, 3, 3)
    centre = cams_hm.project(torch.zeros(3, 5, 1, 3, dtype=torch.float64))[..., 0, :]
    assert bool(((centre[..., 0] > 0) & (centre[..., 0] < 48) & (centre[..., 1] > 0) & (centre[..., 1] < 32)).all())
    assert not torch.allclose(A[0], A[1])  # new crops every frame


def test_gaussian_heatmaps_peak_where_asked():
    pts = torch.tensor([[[10.0, 7.0], [float("nan"), 1.0]]])
    H = gaussian_heatmaps(pts, (20, 16), sigma=2.0)
    assert H.shape == (1, 2, 16, 20)
    assert float(H[0, 0, 7, 10]) == 1.0 and int(H[0, 0].argmax()) == 7 * 20 + 10
    assert float(H[0, 1].abs().sum()) == 0.0
