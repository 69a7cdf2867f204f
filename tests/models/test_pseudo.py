import pytest
import torch

from adafuse.config.train import PseudoBackboneConfig
from adafuse.errors import ShapeError
from adafuse.geometry.conversions import apply_affine
from adafuse.models.crops import box_affine
from adafuse.models.pseudo import gt_noisy_heatmaps

from adafuse.eval.synthetic import make_samples


def _batch(n=3, **kw):
    s = make_samples(n, **kw)
    st = lambda k: torch.stack([x[k] for x in s])  # noqa: E731
    return st("joints_2d"), st("box"), st("in_image"), st("occluded")


def _argmax_uv(hm):
    w = hm.shape[-1]
    i = hm.flatten(-2).argmax(-1)
    return torch.stack([i % w, i // w], -1).float()


def test_affine_maps_box_into_heatmap():
    box = torch.tensor([[10.0, 20.0, 110.0, 220.0]])
    A = box_affine(box, (64, 48), padding=1.0)
    c = apply_affine(A, torch.tensor([[[60.0, 120.0]]]))
    assert c[0, 0].tolist() == pytest.approx([31.5, 23.5])
    # the longer side (200 px) spans the heatmap height exactly with padding 1
    top = apply_affine(A, torch.tensor([[[60.0, 20.0 - 0.0]]]))
    assert top[0, 0, 1].item() == pytest.approx(23.5 - 100 * 48 / 200, abs=1e-5)  # float32


def test_visible_peaks_at_truth_occluded_displaced_outside_empty():
    cfg = PseudoBackboneConfig()
    j2d, box, inim, occ = _batch(4, occluded_rate=0.3)
    inim[0, 0, 0] = False
    hm, A = gt_noisy_heatmaps(j2d, box, inim, occ, cfg)
    assert hm.shape == (4, 8, 15, 64, 64) and A.shape == (4, 8, 3, 3)
    truth = apply_affine(A, j2d)
    peak = _argmax_uv(hm)
    d = (peak - truth).norm(dim=-1)
    vis = inim & ~occ
    inside = ((truth > 3) & (truth < 60)).all(-1)
    assert d[vis & inside].median() < 1.5
    occ_in = occ & inim & inside
    assert occ_in.sum() > 10
    assert d[occ_in].median() > 3.0
    assert hm[0, 0, 0].abs().max() == 0  # out of image: no peak
    assert hm.max() <= 1.0 + 1e-6


def test_deterministic_per_frame_key_and_seed():
    cfg = PseudoBackboneConfig(seed=3)
    j2d, box, inim, occ = _batch(3)
    a, _ = gt_noisy_heatmaps(j2d, box, inim, occ, cfg, frame_keys=torch.tensor([5, 6, 7]))
    b, _ = gt_noisy_heatmaps(j2d[1:], box[1:], inim[1:], occ[1:], cfg, frame_keys=torch.tensor([6, 7]))
    assert torch.equal(a[1:], b)
    c, _ = gt_noisy_heatmaps(j2d, box, inim, occ, PseudoBackboneConfig(seed=4), frame_keys=torch.tensor([5, 6, 7]))
    assert not torch.equal(a, c)


def test_bad_shapes():
    j2d, box, inim, occ = _batch(2)
    with pytest.raises(ShapeError, match="occluded"):
        gt_noisy_heatmaps(j2d, box, inim, occ[:, :2])
    with pytest.raises(ShapeError, match="joints_2d"):
        gt_noisy_heatmaps(j2d[..., 0], box, inim, occ)
