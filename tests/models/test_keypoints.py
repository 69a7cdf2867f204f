import numpy as np
import pytest
import torch

from adafuse.errors import ShapeError
from adafuse.models.codec import soft_argmax
from adafuse.models.base import Frames
from adafuse.models.crops import box_affine
from adafuse.models.keypoints import KeypointHeatmaps, keypoints_to_heatmaps


def test_heatmaps_round_trip_through_affine():
    rng = np.random.default_rng(1)
    pts = torch.from_numpy(rng.uniform(300, 700, (2, 3, 15, 2)))
    conf = torch.from_numpy(rng.uniform(0.3, 1.0, (2, 3, 15)))
    conf[0, 1, 4] = 0.0
    lo, hi = pts.amin(-2), pts.amax(-2)
    boxes = torch.cat([lo, hi], -1)
    A = box_affine(boxes, (64, 48), padding=1.25)
    hm = keypoints_to_heatmaps(pts, conf, A, (64, 48), sigma=1.0)
    assert hm.shape == (2, 3, 15, 48, 64)
    assert float(hm[0, 1, 4].abs().max()) == 0.0
    peak = hm.flatten(-2).amax(-1)
    assert torch.all(peak <= conf + 1e-9) and torch.all(peak[conf > 0] > 0.75 * conf[conf > 0])
    coords, _ = soft_argmax(hm, temperature=None)  # the centre of mass of a whole Gaussian is its centre
    back = torch.linalg.solve(A[..., None, :, :], torch.cat([coords, torch.ones_like(coords[..., :1])], -1).unsqueeze(-1))
    err = (back.squeeze(-1)[..., :2] - pts).norm(dim=-1)[conf > 0]
    scale = float(A[..., 0, 0].min())
    assert float(err.max()) * scale < 0.01  # under 0.01 heatmap cells
    with pytest.raises(ShapeError):
        keypoints_to_heatmaps(pts, conf[..., :3], A, (64, 48))


def test_keypoint_backbone_renders_every_joint_of_any_skeleton():
    names = tuple(f"k{i}" for i in range(25))
    bb = KeypointHeatmaps(names, (64, 64), 2.0)
    rng = np.random.default_rng(0)
    kp = torch.from_numpy(rng.uniform(100, 400, (3, 4, 25, 3))).float()
    kp[..., 2] = 0.8
    kp[1, 2, 7] = float("nan")  # a missing keypoint: all-zero heatmap
    boxes = torch.cat([kp[..., :2].nan_to_num(250).amin(-2), kp[..., :2].nan_to_num(250).amax(-2)], -1)
    out = bb.from_frames(Frames(boxes, keypoints=kp))
    assert out.heatmaps.shape == (3, 4, 25, 64, 64) and out.affine.shape == (3, 4, 3, 3)
    peak = out.heatmaps.flatten(-2).amax(-1)
    assert float(peak[1, 2, 7]) == 0.0 and float(peak.max()) <= 0.8 + 1e-6 and float(peak[0].min()) > 0.6
    with pytest.raises(ShapeError):
        bb.from_frames(Frames(boxes, keypoints=kp[..., :20, :]))
    with pytest.raises(ShapeError):
        bb.from_frames(Frames(boxes))
