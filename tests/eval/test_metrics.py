import math

import pytest
import torch

from adafuse.errors import ShapeError
from adafuse.eval import metrics as M


def test_mpjpe_hand_computed():
    gt = torch.zeros(2, 3, 3)
    pred = gt.clone()
    pred[0, 0] = torch.tensor([3.0, 4.0, 0.0])  # 5
    pred[0, 1] = torch.tensor([0.0, 0.0, 1.0])  # 1
    pred[1, 2] = torch.tensor([0.0, 6.0, 8.0])  # 10
    valid = torch.tensor([[True, True, False], [False, True, True]])
    # valid errors: 5, 1, 0, 10 -> 16 / 4
    assert M.mpjpe(pred, gt, valid).item() == pytest.approx(4.0)
    assert M.mpjpe(pred, gt).item() == pytest.approx(16 / 6)
    # official variant: valid errors summed, divided by all 6 joints
    assert M.mpjpe_masked_as_zero(pred, gt, valid).item() == pytest.approx(16 / 6)
    per = M.mpjpe_per_joint(pred, gt, valid)
    assert per.tolist() == pytest.approx([5.0, 0.5, 10.0])


def test_mpjpe_excludes_invalid_even_if_huge_and_nan_when_empty():
    gt = torch.zeros(1, 2, 3)
    pred = torch.tensor([[[1.0, 0, 0], [1e6, 0, 0]]])
    assert M.mpjpe(pred, gt, torch.tensor([[True, False]])).item() == pytest.approx(1.0)
    assert math.isnan(M.mpjpe(pred, gt, torch.tensor([[False, False]])).item())


def test_masked_as_zero_differs_from_valid_mean():
    gt = torch.zeros(1, 4, 3)
    pred = torch.ones(1, 4, 3)
    valid = torch.tensor([[True, False, False, False]])
    assert M.mpjpe(pred, gt, valid).item() == pytest.approx(math.sqrt(3))
    assert M.mpjpe_masked_as_zero(pred, gt, valid).item() == pytest.approx(math.sqrt(3) / 4)


def test_shape_errors_name_the_argument():
    with pytest.raises(ShapeError, match="pred"):
        M.joint_errors(torch.zeros(3, 2), torch.zeros(3, 3))
    with pytest.raises(ShapeError, match="valid"):
        M.mpjpe(torch.zeros(2, 3, 3), torch.zeros(2, 3, 3), torch.ones(3, 2, dtype=torch.bool))
    with pytest.raises(ShapeError, match="box"):
        M.pckh_correct(torch.zeros(1, 2, 3, 2), torch.zeros(1, 2, 3, 2), torch.zeros(1, 2, 3))


def test_pckh_threshold_is_half_of_2_5_percent_of_box_width():
    box = torch.tensor([[[0.0, 0.0, 200.0, 400.0]]])  # width 200 -> head 5 px -> threshold 2.5 px
    gt = torch.zeros(1, 1, 4, 2)
    pred = torch.tensor([[[[2.4, 0.0], [0.0, 2.5], [2.6, 0.0], [float("nan"), 0.0]]]])
    hit = M.pckh_correct(pred, gt, box)
    assert hit.tolist() == [[[True, True, False, False]]]
    assert M.pckh(pred, gt, box).item() == pytest.approx(0.5)
    mask = torch.tensor([[[True, False, True, False]]])
    assert M.pckh(pred, gt, box, mask).item() == pytest.approx(0.5)
    assert M.pckh(pred, gt, box, t=1.1).item() == pytest.approx(0.75)
    assert math.isnan(M.pckh(pred, gt, box, torch.zeros(1, 1, 4, dtype=torch.bool)).item())
    d = M.head_normalized_distance(pred, gt, box)
    assert d[0, 0, :3].tolist() == pytest.approx([0.48, 0.5, 0.52])


def test_occluded_counts_and_grouping():
    occ = torch.tensor([[[1, 0, 1], [1, 0, 0], [0, 0, 1]]], dtype=torch.bool)  # (1, V=3, J=3)
    inim = torch.tensor([[[1, 1, 1], [1, 1, 1], [1, 1, 0]]], dtype=torch.bool)
    counts = M.occluded_view_counts(occ, inim)
    assert counts.tolist() == [[2, 0, 1]]
    err = torch.tensor([[4.0, 1.0, 2.0]])
    mean, share = M.mpjpe_by_count(err, counts, max_count=3)
    assert mean[:3].tolist() == pytest.approx([1.0, 2.0, 4.0])
    assert math.isnan(mean[3].item())
    assert share.tolist() == pytest.approx([1 / 3, 1 / 3, 1 / 3, 0.0])
    mean, share = M.mpjpe_by_count(err, counts, torch.tensor([[True, False, True]]), max_count=2)
    assert math.isnan(mean[0].item()) and mean[2].item() == pytest.approx(4.0)
    assert share.tolist() == pytest.approx([0.0, 0.5, 0.5])


def test_error_groups_equal_fill_and_means():
    ref = torch.arange(12, dtype=torch.float64)  # 0..11
    edges = M.error_group_edges(ref, 6)
    assert edges[0].item() == 0 and edges[-1].item() == 11
    vals = torch.stack([ref, 2 * ref])
    mean, count = M.group_by_reference(ref, vals, edges)
    assert count.tolist() == [2] * 6
    # groups {0,1},{2,3},...: means 0.5, 2.5, ...
    assert mean[0].tolist() == pytest.approx([0.5, 2.5, 4.5, 6.5, 8.5, 10.5])
    assert mean[1].tolist() == pytest.approx([1, 5, 9, 13, 17, 21])
    # a NaN reference frame is left out of every group
    ref2 = ref.clone()
    ref2[0] = float("nan")
    _, count2 = M.group_by_reference(ref2, ref2, M.error_group_edges(ref2, 6))
    assert int(count2.sum()) == 11
