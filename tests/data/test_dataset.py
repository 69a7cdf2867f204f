"""MultiViewDataset / collate on a tiny generated folder and on official-style records made from it."""

import json
import pickle
import shutil

import numpy as np
import pytest
import torch

pytest.importorskip("moderngl")

from adafuse.config.data import GenerateConfig  # noqa: E402
from adafuse.data.dataset import MultiViewDataset, collate  # noqa: E402
from adafuse.data.generate import generator  # noqa: E402
from adafuse.errors import AdafuseError  # noqa: E402
from adafuse.geometry.camera import Cameras  # noqa: E402

CFG = GenerateConfig(seed=1, frames=6, sequence_length=3, size=80, body="capsule", val_fraction=0.5)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = tmp_path_factory.mktemp("ds")
    generator.generate(CFG, r, progress=False)
    return r


def test_splits_and_shapes(root):
    tr, va, al = (MultiViewDataset(root, s) for s in ("train", "val", "all"))
    assert len(tr) == 3 and len(va) == 3 and len(al) == 6
    s = tr[0]
    V, J = 8, 15
    assert s["images"].shape == (V, 80, 80, 3) and s["images"].dtype == torch.uint8
    assert isinstance(s["cameras"], Cameras) and s["cameras"].shape == (V,)
    assert s["joints_world"].shape == (J, 3) and s["joints_world"].dtype == torch.float32
    assert s["joints_cam"].shape == (V, J, 3) and s["joints_2d"].shape == (V, J, 2)
    for k in ("in_image", "occluded", "visible"):
        assert s[k].shape == (V, J) and s[k].dtype == torch.bool
    assert torch.equal(s["visible"], s["in_image"] & ~s["occluded"])
    assert s["box"].shape == (V, 4) and s["center"].shape == (V, 2) and s["scale"].shape == (V, 2)
    assert isinstance(s["frame"], int) and isinstance(s["sequence"], str)


def test_round_trip_against_annotation(root):
    ds = MultiViewDataset(root, "all")
    for i in range(len(ds)):
        s, a = ds[i], ds.annotation(i)
        assert s["frame"] == a["frame"] and s["sequence"] == a["sequence"]
        np.testing.assert_allclose(s["joints_world"], a["joints_world"], atol=1e-6)
        np.testing.assert_array_equal(s["occluded"], [v["occluded"] for v in a["views"]])
        cams = s["cameras"]
        # the cameras reproduce the stored 2D joints and camera-frame joints
        proj = cams.project(s["joints_world"].expand(8, 15, 3))
        ok = s["in_image"]
        assert (proj[ok] - s["joints_2d"][ok]).abs().max() < 0.01
        xc = cams.world_to_camera(s["joints_world"].expand(8, 15, 3))
        assert (xc - s["joints_cam"]).abs().max() < 1e-4
        # the box holds every joint that is in the image
        j, b = s["joints_2d"], s["box"]
        inside = (j[..., 0] >= b[:, None, 0] - 1) & (j[..., 0] <= b[:, None, 2] + 1) & \
                 (j[..., 1] >= b[:, None, 1] - 1) & (j[..., 1] <= b[:, None, 3] + 1)
        assert inside[ok].all()


def test_collate(root):
    ds = MultiViewDataset(root, "train")
    b = collate([ds[0], ds[1]])
    assert b["images"].shape == (2, 8, 80, 80, 3)
    assert b["cameras"].shape == (2, 8)
    assert b["joints_2d"].shape == (2, 8, 15, 2) and b["frame"].tolist() == [ds[0]["frame"], ds[1]["frame"]]
    assert b["sequence"] == [ds[0]["sequence"], ds[1]["sequence"]]
    loader = torch.utils.data.DataLoader(ds, batch_size=3, collate_fn=collate)
    assert next(iter(loader))["visible"].shape == (3, 8, 15)


def test_view_subset_and_labels_only(root):
    ds = MultiViewDataset(root, "train", views=[0, 2, 4, 6], load_images=False)
    s = ds[0]
    assert "images" not in s and s["cameras"].shape == (4,) and s["joints_2d"].shape == (4, 15, 2)
    full = MultiViewDataset(root, "train", load_images=False)[0]
    assert torch.equal(s["joints_2d"], full["joints_2d"][[0, 2, 4, 6]])


def test_official_records_in_millimetres(root, tmp_path):
    """Per-view records with only the official fields (mm, R and T = centre) load to the same sample."""
    ours = MultiViewDataset(root, "val")
    records = []
    for i in range(len(ours)):
        a = ours.annotation(i)
        for v in a["views"]:
            c = v["camera"]
            records.append({
                "image": v["image"], "joints_2d": np.asarray(v["joints_2d"]),
                "joints_3d": np.asarray(v["joints_3d"]) * 1000, "joints_gt": np.asarray(a["joints_gt"]) * 1000,
                "joints_vis": np.asarray(v["joints_vis"], float)[:, None].repeat(3, 1),
                "joints_vis_2d": np.asarray(v["joints_vis_2d"], float),
                "center": np.asarray(v["center"]), "scale": np.asarray(v["scale"]),
                "video_id": 0, "image_id": a["frame"], "subject": 1, "action": 2, "subaction": 1,
                "camera_id": v["camera_id"], "source": "unrealcv",
                "camera": {"R": np.asarray(c["R"]), "T": np.asarray(c["T"])[:, None] * 1000, "fx": c["fx"],
                           "fy": c["fy"], "cx": c["cx"], "cy": c["cy"], "k": np.asarray(c["k"])[:, None],
                           "p": np.asarray(c["p"])[:, None]},
            })
    off = tmp_path / "official"
    shutil.copytree(root / "frames", off / "frames")
    with open(off / "unrealcv_val.pkl", "wb") as fh:
        pickle.dump(records[::-1], fh)  # any order
    theirs = MultiViewDataset(off, "val")
    assert len(theirs) == len(ours) and theirs.unit == 0.001
    for i in range(len(ours)):
        a, b = ours[i], theirs[i]
        assert a["frame"] == b["frame"]
        for k, tol in (("joints_world", 2e-4), ("joints_cam", 2e-4), ("joints_2d", 2e-4), ("center", 0.01)):
            np.testing.assert_allclose(a[k], b[k], atol=tol, err_msg=k)  # center/scale are stored rounded
        np.testing.assert_array_equal(a["visible"], b["visible"])
        np.testing.assert_array_equal(a["images"], b["images"])
        for f in ("K", "R", "t", "dist"):
            np.testing.assert_allclose(getattr(a["cameras"], f), getattr(b["cameras"], f), atol=1e-5, err_msg=f)


def test_errors(root, tmp_path):
    with pytest.raises(AdafuseError, match="split"):
        MultiViewDataset(root, "test")
    with pytest.raises(AdafuseError, match="annotation"):
        MultiViewDataset(tmp_path, "train")


def test_partial_folder_lists_complete_frames_only(root, tmp_path):
    part = tmp_path / "part"
    shutil.copytree(root, part)
    (part / "frames/000001/ann.json").unlink()
    idx = json.loads((part / "index.json").read_text())
    assert idx["complete"]
    assert len(MultiViewDataset(part, "train")) == 2
