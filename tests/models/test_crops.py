import math

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras
from adafuse.geometry.conversions import apply_affine
from adafuse.models.crops import (
    box_center_size, crop_affine, crop_boxes, crop_views, input_to_heatmap, random_augmentation, warp,
)


def _cams(V=2):
    K = torch.tensor([[500.0, 0, 320], [0, 510.0, 240], [0, 0, 1]], dtype=torch.float64).expand(V, 3, 3)
    ang = torch.linspace(0, 0.6, V, dtype=torch.float64)
    R = torch.zeros(V, 3, 3, dtype=torch.float64)
    R[:, 0, 0], R[:, 0, 2], R[:, 1, 1], R[:, 2, 0], R[:, 2, 2] = ang.cos(), ang.sin(), 1, -ang.sin(), ang.cos()
    t = torch.tensor([0.1, -0.2, 4.0], dtype=torch.float64).expand(V, 3)
    dist = torch.tensor([-0.2, 0.05, 0.001, -0.002, 0.0], dtype=torch.float64).expand(V, 5)
    return Cameras.create(K, R, t, dist, torch.tensor([640.0, 480.0], dtype=torch.float64).expand(V, 2))


def test_box_center_size_aspect_and_padding():
    c, s = box_center_size(torch.tensor([[10.0, 20.0, 50.0, 120.0]]), aspect=1.0, padding=1.25)
    assert torch.allclose(c, torch.tensor([[30.0, 70.0]]))
    assert torch.allclose(s, torch.tensor([[125.0, 125.0]]))
    _, s2 = box_center_size(torch.tensor([[0.0, 0.0, 100.0, 10.0]]), aspect=0.5, padding=1.0)
    assert torch.allclose(s2, torch.tensor([[100.0, 200.0]]))


def test_crop_affine_maps_region_onto_crop():
    A = crop_affine(torch.tensor([100.0, 50.0]), torch.tensor([40.0, 80.0]), (64, 128))
    pts = torch.tensor([[100.0, 50.0], [80.0, 10.0], [120.0, 90.0]])
    out = apply_affine(A, pts)
    # region corners (pixel edges) map to crop edges: -0.5 .. w-0.5 under the centre convention
    assert torch.allclose(out[0], torch.tensor([31.5, 63.5]))
    assert torch.allclose(out[1], torch.tensor([-0.5, -0.5]))
    assert torch.allclose(out[2], torch.tensor([63.5, 127.5]))


def test_rotation_turns_content_counter_clockwise_and_scale_zooms_out():
    c, s = torch.tensor([0.0, 0.0]), torch.tensor([10.0, 10.0])
    A = crop_affine(c, s, (11, 11), rotation=torch.tensor(90.0))
    up = apply_affine(A, torch.tensor([[0.0, -1.0]]))  # a point above the centre ends up left of it
    assert torch.allclose(up, torch.tensor([[5.0 - 1.1, 5.0]]), atol=1e-5)
    A2 = crop_affine(c, s, (11, 11), scale=torch.tensor(2.0))
    assert torch.allclose(apply_affine(A2, torch.tensor([[2.0, 0.0]])), torch.tensor([[5.0 + 1.1, 5.0]]), atol=1e-5)
    A3 = crop_affine(c, s, (11, 11), shift=torch.tensor([0.1, 0.0]))
    assert torch.allclose(apply_affine(A3, torch.tensor([[1.0, 0.0]])), torch.tensor([[5.0, 5.0]]), atol=1e-5)


def test_input_to_heatmap_aligns_cell_centres():
    A = input_to_heatmap((128, 96), (32, 24))
    # heatmap cell i covers input pixels 4i..4i+3, centre 4i+1.5
    out = apply_affine(A, torch.tensor([[1.5, 1.5], [4 * 7 + 1.5, 4 * 5 + 1.5], [-0.5, -0.5]]))
    assert torch.allclose(out, torch.tensor([[0.0, 0.0], [7.0, 5.0], [-0.5, -0.5]]))


def test_warp_matches_opencv():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, size=(60, 80, 3), dtype=np.uint8)
    A = crop_affine(torch.tensor([40.0, 30.0]), torch.tensor([30.0, 30.0]), (48, 48), torch.tensor(1.1), torch.tensor(25.0))
    ours = warp(torch.from_numpy(img)[None], A[None].float(), (48, 48), backend="torch")[0].permute(1, 2, 0).numpy() * 255
    ref = cv2.warpAffine(img.astype(np.float32), A[:2].numpy().astype(np.float64), (48, 48), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    inner = (slice(2, -2), slice(2, -2))
    assert np.abs(ours[inner] - ref[inner]).max() < 0.5  # cv2 interpolates in fixed point


def test_warp_backends_agree():
    g = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (2, 3, 60, 80, 3), generator=g, dtype=torch.uint8)
    boxes = torch.tensor([10.0, 5.0, 60.0, 55.0]).expand(2, 3, 4)
    a, A = crop_boxes(images, boxes, (40, 32))
    rot = torch.full((2, 3), 15.0)
    t_ = warp(images, crop_affine(*box_center_size(boxes, 40 / 32), (40, 32), rotation=rot), (40, 32), backend="torch")
    c_ = warp(images, crop_affine(*box_center_size(boxes, 40 / 32), (40, 32), rotation=rot), (40, 32), backend="cv2")
    assert t_.shape == c_.shape == (2, 3, 3, 32, 40)
    assert (t_ - c_).abs()[..., 1:-1, 1:-1].max() < 1.5 / 255
    assert torch.equal(a, warp(images, A, (40, 32), backend="cv2"))  # auto = cv2 for uint8 on the CPU
    with pytest.raises(ShapeError, match="backend"):
        warp(images, A, (40, 32), backend="pil")


def test_warp_puts_a_dot_where_apply_affine_says():
    img = torch.zeros(1, 100, 120, 3, dtype=torch.uint8)
    img[0, 40, 70] = 255
    A = crop_affine(torch.tensor([[60.0, 50.0]]), torch.tensor([[50.0, 50.0]]), (50, 50), torch.tensor([0.8]), torch.tensor([30.0]))
    crop = warp(img, A, (50, 50))[0, 0]
    peak = torch.nonzero(crop == crop.max())[0]
    expect = apply_affine(A, torch.tensor([[[70.0, 40.0]]]))[0, 0]
    assert (peak.flip(0).float() - expect).abs().max() <= 1.0


@settings(max_examples=25, deadline=None)
@given(
    scale=st.floats(0.7, 1.4), rot=st.floats(-80, 80), sx=st.floats(-0.2, 0.2), sy=st.floats(-0.2, 0.2),
    w=st.integers(32, 256), h=st.integers(32, 256),
)
def test_crop_cameras_project_into_the_crop(scale, rot, sx, sy, w, h):
    cams = _cams(2).expand(1, 2)
    X = torch.tensor([[[0.0, 0.0, 0.0], [0.3, -0.5, 0.2], [-0.4, 0.6, -0.1]]], dtype=torch.float64)
    pix = cams.project(X.unsqueeze(1))  # (1, 2, 3, 2)
    boxes = torch.cat([pix.amin(-2) - 10, pix.amax(-2) + 10], -1)
    images = torch.zeros(1, 2, 480, 640, 3, dtype=torch.uint8)
    B = (1, 2)
    _, A, crop_cams = crop_views(images, boxes, cams, (w, h), 1.25, torch.full(B, scale), torch.full(B, rot),
                                 torch.tensor([sx, sy]).expand(1, 2, 2))
    assert crop_cams.size[0, 0].tolist() == [w, h]
    direct = crop_cams.project(X.unsqueeze(1))
    via_affine = apply_affine(A.double(), pix)
    assert torch.allclose(direct, via_affine, atol=1e-6)


def test_crop_boxes_shapes_and_errors():
    images = torch.zeros(2, 3, 40, 50, 3, dtype=torch.uint8)
    boxes = torch.tensor([5.0, 5.0, 30.0, 35.0]).expand(2, 3, 4)
    crops, A = crop_boxes(images, boxes, (32, 64))
    assert crops.shape == (2, 3, 3, 64, 32) and A.shape == (2, 3, 3, 3)
    with pytest.raises(ShapeError, match="boxes"):
        crop_boxes(images, boxes[..., :3], (32, 32))
    with pytest.raises(ShapeError, match="A must"):
        warp(images, A[:1], (32, 32))
    with pytest.raises(ShapeError, match="out_size"):
        crop_boxes(images, boxes, (0, 32))
    with pytest.raises(ShapeError, match="cams"):
        crop_views(images, boxes, _cams(2), (32, 32))


def test_random_augmentation_bounds_and_seed():
    g = torch.Generator().manual_seed(3)
    s, r, sh = random_augmentation((1000,), 0.25, 30.0, 0.6, 0.1, g)
    assert s.min() >= 0.75 and s.max() <= 1.25 and r.abs().max() <= 60 and sh.abs().max() <= 0.1
    assert 0.3 < (r == 0).float().mean() < 0.5  # rotation applied with probability 0.6
    s2, r2, sh2 = random_augmentation((1000,), 0.25, 30.0, 0.6, 0.1, torch.Generator().manual_seed(3))
    assert torch.equal(s, s2) and torch.equal(r, r2) and torch.equal(sh, sh2)
    assert not math.isclose(float(s.std()), 0.0)
