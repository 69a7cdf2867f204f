import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from adafuse.errors import ShapeError
from adafuse.geometry.conversions import (
    apply_affine,
    cameras_from_h36m,
    crop_affine,
    extrinsics_to_h36m,
    h36m_to_extrinsics,
    invert_affine,
    matrix_to_rodrigues,
    resize_affine,
    rodrigues_to_matrix,
)
from geom_rigs import random_points, random_rig

GOLDEN = np.load(Path(__file__).parents[1] / "golden" / "geometry_opencv.npz")


def test_rodrigues_matches_opencv():
    R = rodrigues_to_matrix(torch.tensor(GOLDEN["rvec"]))
    torch.testing.assert_close(R, torch.tensor(GOLDEN["R"]), atol=1e-12, rtol=0)
    torch.testing.assert_close(
        matrix_to_rodrigues(torch.tensor(GOLDEN["R"])), torch.tensor(GOLDEN["rvec"]), atol=1e-9, rtol=0
    )


def test_rodrigues_of_zero_and_tiny_vectors_is_the_identity_to_first_order():
    r = torch.tensor([[0.0, 0.0, 0.0], [1e-9, -2e-9, 3e-9]], dtype=torch.float64)
    R = rodrigues_to_matrix(r)
    torch.testing.assert_close(R[0], torch.eye(3, dtype=R.dtype), atol=0, rtol=0)
    skew = torch.tensor([[0, -3e-9, -2e-9], [3e-9, 0, -1e-9], [2e-9, 1e-9, 0]], dtype=torch.float64)
    torch.testing.assert_close(R[1], torch.eye(3, dtype=R.dtype) + skew, atol=1e-17, rtol=0)


@settings(max_examples=50, deadline=None)
@given(v=st.lists(st.floats(-1, 1), min_size=3, max_size=3), angle=st.floats(1e-3, math.pi - 1e-3))
def test_rodrigues_round_trip(v, angle):
    axis = torch.tensor(v, dtype=torch.float64)
    if axis.norm() < 1e-3:
        axis = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    rvec = axis / axis.norm() * angle
    R = rodrigues_to_matrix(rvec)
    torch.testing.assert_close(R @ R.T, torch.eye(3, dtype=R.dtype), atol=1e-12, rtol=0)
    torch.testing.assert_close(matrix_to_rodrigues(R), rvec, atol=1e-6, rtol=0)


def test_h36m_convention_round_trip_and_projection():
    cams = random_rig(1, V=2)
    R, T = extrinsics_to_h36m(cams.R, cams.t, scale=0.001)  # T: camera centres in mm
    torch.testing.assert_close(T * 0.001, cams.centers())
    R2, t2 = h36m_to_extrinsics(R, T.unsqueeze(-1), scale=0.001)
    torch.testing.assert_close(t2, cams.t)
    X = random_points(1, 5)
    # x_cam = R (X - T) in mm equals ours in m times 1000
    xc_h36m = (R.unsqueeze(1) @ (X * 1000 - T.unsqueeze(1)).unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(xc_h36m / 1000, cams.world_to_camera(X.expand(2, -1, 3)))
    c2 = cameras_from_h36m(
        R, T, cams.K[:, [0, 1], [0, 1]], cams.K[:, :2, 2], cams.dist[:, [0, 1, 4]], cams.dist[:, 2:4], cams.size
    )
    torch.testing.assert_close(c2.project(X.expand(2, -1, 3)), cams.project(X.expand(2, -1, 3)))


def test_crop_affine_maps_box_to_output():
    center = torch.tensor([[500.0, 300.0]])
    size = torch.tensor([[200.0, 100.0]])
    A = crop_affine(center, size, (64, 32))
    # the box edges (pixel-centre convention) go to [-0.5, w - 0.5]
    box = torch.tensor([[[400.0, 250.0], [600.0, 350.0], [500.0, 300.0]]])
    out = apply_affine(A, box)
    torch.testing.assert_close(out, torch.tensor([[[-0.5, -0.5], [63.5, 31.5], [31.5, 15.5]]]))
    # identity size: a pure shift
    B = crop_affine(center, torch.tensor([[64.0, 32.0]]), (64, 32))
    torch.testing.assert_close(B[0, :2, :2], torch.eye(2))


@settings(max_examples=30, deadline=None)
@given(rot=st.floats(-180, 180), cx=st.floats(100, 900), cy=st.floats(100, 700), s=st.floats(50, 400))
def test_crop_affine_rotation_properties(rot, cx, cy, s):
    c = torch.tensor([cx, cy], dtype=torch.float64)
    A = crop_affine(c, torch.tensor([s, s], dtype=torch.float64), (256, 256), torch.tensor(rot, dtype=torch.float64))
    # centre to centre, isotropic scale 256 / s, determinant positive (no mirror)
    torch.testing.assert_close(apply_affine(A, c.view(1, 2)), torch.tensor([[127.5, 127.5]], dtype=torch.float64))
    L = A[:2, :2] * (s / 256)
    torch.testing.assert_close(L @ L.T, torch.eye(2, dtype=torch.float64))
    assert torch.linalg.det(L) > 0
    # a box axis turned by +rot on screen (y down) becomes the crop's x axis
    th = math.radians(rot)
    e1 = torch.tensor([math.cos(th), -math.sin(th)], dtype=torch.float64)
    p = apply_affine(A, (c + 10 * e1).view(1, 2))[0] - 127.5
    torch.testing.assert_close(p, torch.tensor([10 * 256 / s, 0.0], dtype=torch.float64))
    torch.testing.assert_close(invert_affine(A) @ A, torch.eye(3, dtype=torch.float64))


def test_resize_affine_and_heatmap_camera():
    R = resize_affine((256, 192), (64, 48), dtype=torch.float64)
    out = apply_affine(R, torch.tensor([[-0.5, -0.5], [255.5, 191.5]], dtype=torch.float64))
    torch.testing.assert_close(out, torch.tensor([[-0.5, -0.5], [63.5, 47.5]], dtype=torch.float64))
    cams = random_rig(2, V=2)
    crop = crop_affine(
        torch.tensor([[640.0, 480.0], [600.0, 500.0]], dtype=torch.float64),
        torch.tensor([[400.0, 300.0], [380.0, 285.0]], dtype=torch.float64),
        (256, 192),
        torch.tensor([10.0, -20.0], dtype=torch.float64),
    )
    A = R @ crop
    hm = cams.transform_image(A, (64, 48))
    X = random_points(2, 6)
    torch.testing.assert_close(hm.project(X.expand(2, -1, 3)), apply_affine(A, cams.project(X.expand(2, -1, 3))))


def test_bad_inputs():
    with pytest.raises(ShapeError, match="rvec"):
        rodrigues_to_matrix(torch.zeros(4))
    with pytest.raises(ShapeError, match="out_size"):
        crop_affine(torch.zeros(2), torch.ones(2), (0, 10))
    with pytest.raises(ShapeError, match="size must be"):
        crop_affine(torch.zeros(2), torch.ones(3), (10, 10))
    with pytest.raises(ShapeError, match="singular"):
        invert_affine(torch.zeros(3, 3))


def test_image_to_heatmap_affine_composition():
    from adafuse.geometry.conversions import image_to_heatmap_affine, official_box_size

    c = torch.tensor([[700.0, 400.0]], dtype=torch.float64)
    size = official_box_size(torch.tensor([[1.5, 1.5]], dtype=torch.float64))
    assert size.tolist() == [[300.0, 300.0]]
    A = image_to_heatmap_affine(c, size, (256, 256), (64, 64), 15.0)
    ref = resize_affine((256, 256), (64, 64), dtype=torch.float64) @ crop_affine(c, size, (256, 256), 15.0)
    torch.testing.assert_close(A, ref)
    torch.testing.assert_close(apply_affine(A, c.view(1, 1, 2)), torch.tensor([[[31.5, 31.5]]], dtype=torch.float64))
