"""Half-body boxes, colour jitter and pasted occluders: what they change and what they must leave alone."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.errors import ShapeError
from adafuse.models.augment import color_jitter, half_body_boxes, paste_occluders

UPPER, LOWER = (0, 1, 2, 3), (4, 5, 6, 7)


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), grow=st.floats(1.0, 2.0))
def test_half_body_box_encloses_the_chosen_half(seed, grow):
    g = torch.Generator().manual_seed(seed)
    joints = torch.rand(3, 8, 2, generator=g) * 200
    valid = torch.ones(3, 8, dtype=torch.bool)
    boxes = torch.tensor([0.0, 0.0, 200.0, 200.0]).expand(3, 4)
    out = half_body_boxes(joints, valid, boxes, 1.0, UPPER, LOWER, _gen(seed), grow=grow)
    for v in range(3):
        candidates = []
        for half in (list(UPPER), list(LOWER)):  # each view gets the box of one half, grown about its centre
            lo, hi = joints[v, half].min(0).values, joints[v, half].max(0).values
            c, size = (lo + hi) / 2, (hi - lo).clamp_min(4.0) * grow
            candidates.append(torch.cat([c - size / 2, c + size / 2]))
        assert any(torch.allclose(out[v], c, atol=1e-3) for c in candidates)
        inside = ((joints[v] >= out[v, :2] - 1e-3) & (joints[v] <= out[v, 2:] + 1e-3)).all(-1)
        assert inside[list(UPPER)].all() or inside[list(LOWER)].all()

def test_half_body_prob_zero_and_too_few_joints_keep_the_box():
    joints = torch.rand(2, 8, 2) * 100
    boxes = torch.tensor([1.0, 2.0, 90.0, 95.0]).expand(2, 4)
    g = _gen()
    state = g.get_state()
    assert torch.equal(half_body_boxes(joints, torch.ones(2, 8, dtype=torch.bool), boxes, 0.0, UPPER, LOWER, g), boxes)
    assert torch.equal(g.get_state(), state)  # nothing drawn
    few = torch.zeros(2, 8, dtype=torch.bool)
    few[:, [0, 4]] = True  # one joint per half < min_joints
    assert torch.equal(half_body_boxes(joints, few, boxes, 1.0, UPPER, LOWER, g), boxes)
    with pytest.raises(ShapeError):
        half_body_boxes(joints, few[:, :3], boxes, 1.0, UPPER, LOWER, g)


def test_color_jitter_range_identity_and_determinism():
    crops = torch.rand(5, 3, 16, 16)
    assert torch.equal(color_jitter(crops, 0.0, _gen()), crops)
    a, b = color_jitter(crops, 0.4, _gen(1)), color_jitter(crops, 0.4, _gen(1))
    assert torch.equal(a, b) and not torch.equal(a, crops)
    assert a.min() >= 0 and a.max() <= 1 and a.shape == crops.shape
    gray = torch.full((4, 3, 8, 8), 0.5)
    out = color_jitter(gray, 0.3, _gen(2))
    assert (out.std((2, 3)) < 1e-6).all()  # a uniform crop stays uniform: colour never moves anything
    with pytest.raises(ShapeError):
        color_jitter(torch.rand(2, 4, 8, 8), 0.3)


def test_paste_occluders_covers_one_region_of_the_expected_size():
    crops = torch.zeros(200, 3, 64, 64)
    assert torch.equal(paste_occluders(crops, 0.0, generator=_gen()), crops)
    out = paste_occluders(crops, 1.0, (0.2, 0.3), _gen(3))
    changed = (out != crops).any(1).float().mean((1, 2))  # covered fraction per crop (black patches can hide)
    # an ellipse / rectangle of half-axes 0.1-0.15 of the side: area 0.03-0.09 of the crop when fully inside
    assert changed.max() <= 0.3**2 + 1e-6
    assert 0.01 < changed.median() < 0.09
    some = paste_occluders(crops, 0.5, (0.2, 0.3), _gen(4))
    frac = ((some != crops).flatten(1).any(1)).float().mean()
    assert 0.3 < frac < 0.7
