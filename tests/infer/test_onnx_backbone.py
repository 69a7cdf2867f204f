"""``adafuse infer --videos ... --backbone FILE.onnx`` through the CLI, end to end, with a tiny ONNX model exported
here: its 17 (COCO-17) heatmap channels are the red channel of the crop (even channels) and the green channel (odd
channels), so two coloured blobs painted at the projections of two 3D points in four synthetic videos must come back
as those two 3D points, through the video reader, a person box, the crop, the model's heatmap convention, our affine
and the triangulation. The person detector is a tiny ONNX model with YOLOX's signature that boxes the coloured pixels
(``--detector FILE.onnx``; BlazePose's needs a fetched model and a real person)."""

import json

import cv2
import numpy as np
import torch
import torch.nn.functional as F

import onnx  # noqa: F401  (adafuse[onnx] is in the test extra: these tests run, never skipped)
import onnxruntime  # noqa: F401

from adafuse.cli import main as cli_main
from adafuse.models.onnx import IMAGENET_MEAN_255, IMAGENET_STD_255, SKELETONS, export_onnx

from infer_rig import make_cameras, write_pose2sim_toml

T = 4


class RedGreenHeatmaps(torch.nn.Module):
    """(N, 3, H, W) ImageNet-normalised RGB crops -> (N, 17, H / 4, W / 4): channel k is the red (k even) or green
    (k odd) channel, 0..1, at input pixel 4 i (the MSRA cell convention)."""

    def forward(self, x):
        mean = torch.tensor(IMAGENET_MEAN_255[:2]).view(1, 2, 1, 1)
        std = torch.tensor(IMAGENET_STD_255[:2]).view(1, 2, 1, 1)
        rg = (x[:, :2] * std + mean) / 255.0
        hm = F.avg_pool2d(rg, 1, stride=4)  # every 4th pixel
        return torch.cat([hm[:, k % 2: k % 2 + 1] for k in range(17)], 1)


def points3d():
    t = np.arange(T, dtype=np.float64)[:, None]
    a = np.array([0.10, 0.00, 1.25]) + np.concatenate([0.02 * t, 0.01 * t, 0 * t], 1)
    b = np.array([-0.15, 0.05, 0.60]) + np.concatenate([0 * t, -0.02 * t, 0.01 * t], 1)
    return np.stack([a, b], 1)  # (T, 2, 3)


def write_videos(root, cams, uv, sigma=6.0):
    """One MJPG video per camera: a red blob at uv[:, v, 0], a green one at uv[:, v, 1]."""
    W, H = (int(s) for s in cams.size[0])
    xs, ys = np.arange(W)[None], np.arange(H)[:, None]
    paths = []
    for v in range(len(cams)):
        path = root / f"cam{v + 1:02d}.avi"
        w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (W, H))
        assert w.isOpened(), "OpenCV cannot write MJPG videos here"
        for t in range(T):
            img = np.zeros((H, W, 3), np.uint8)
            for c, (px, py) in ((2, uv[t, v, 0]), (1, uv[t, v, 1])):  # BGR on disk: red = 2, green = 1
                g = np.exp(-0.5 * (((xs - px) / sigma) ** 2 + ((ys - py) / sigma) ** 2))
                img[..., c] = np.maximum(img[..., c], (255 * g).round().astype(np.uint8))
            w.write(img)
        w.release()
        paths.append(path)
    return paths


class ColourBoxes(torch.nn.Module):
    """A person detector with YOLOX's ONNX signature (mmdeploy end2end: raw BGR pixels in; dets (1, N, 5), labels
    (1, N) out): one box, 40 px around the pixels whose green or red is above 150, label 0."""

    def forward(self, x):
        m = x[:, 1:3].amax(1)[0] > 150
        h, w = m.shape
        ys = torch.arange(h, dtype=x.dtype)[:, None].expand(h, w)
        xs = torch.arange(w, dtype=x.dtype)[None, :].expand(h, w)
        big = torch.full((), 1e6, dtype=x.dtype)
        box = torch.stack([torch.where(m, xs, big).amin() - 40, torch.where(m, ys, big).amin() - 40,
                           torch.where(m, xs, -big).amax() + 40, torch.where(m, ys, -big).amax() + 40])
        return torch.cat([box, torch.full((1,), 0.9)])[None, None], torch.zeros(1, 1, dtype=torch.long)


def test_infer_videos_with_onnx_backbone_and_detector_through_the_cli(tmp_path, capsys):
    cams = make_cameras(size=640, f=560.0)
    P = points3d()
    uv = cams.project(torch.from_numpy(P).unsqueeze(1).expand(T, len(cams), 2, 3)).numpy()  # (T, V, 2, 2)
    videos = write_videos(tmp_path, cams, uv)
    calib = write_pose2sim_toml(tmp_path / "calib.toml", cams)
    model = export_onnx(RedGreenHeatmaps(), tmp_path / "models" / "tiny_coco-256x192.onnx", (192, 256),
                        ["heatmaps"])
    detector = export_onnx(ColourBoxes(), tmp_path / "models" / "yolox_tiny_640x640.onnx", (640, 640),
                           ["dets", "labels"], dynamic_batch=False)
    out = tmp_path / "out"
    rc = cli_main(["infer", "--calib", str(calib), "--videos", *map(str, videos), "--out", str(out),
                   "--backbone", str(model), "--detector", str(detector), "--method", "nofuse", "--overlays", "1", "--no-plot", "--quiet",
                   "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("json", "npz", "trc", "c3d"):
        assert (out / f"joints3d.{key}").is_file()
    assert len(list((out / "overlays").glob("*.jpg"))) == len(cams)
    res = np.load(out / "joints3d.npz")
    names = [str(n) for n in res["joint_names"]]
    assert names == list(SKELETONS["COCO_17"])  # the model's own skeleton (--joints input)
    assert (summary["config"]["backbone"], summary["config"]["detector"]) == (str(model), str(detector))
    assert res["joints"].shape == (T, 17, 3) and bool(res["valid"].all())
    truth = P[:, np.arange(17) % 2]  # (T, 17, 3): even joints at the red point, odd at the green one
    # NoFuse: each view's own heatmap maximum, so the 2D joints are the blobs seen through the ONNX model (within
    # the engine's sub-cell decoding: ~1 px here), and the 3D joints the two points (1 px ~ 6 mm at 3.5 m)
    err2d = np.linalg.norm(res["joints_2d"] - uv[:, :, np.arange(17) % 2], axis=-1)  # (T, V, 17)
    assert float(np.median(err2d)) < 1.0 and float(err2d.max()) < 2.5, err2d.max()
    err = np.linalg.norm(res["joints"] - truth, axis=-1)
    assert float(np.median(err)) < 0.008 and float(err.max()) < 0.02, err.max()
    header = (out / "joints3d.trc").read_text().splitlines()[3]
    assert [n for n in header.split("\t")[2:] if n] == list(SKELETONS["COCO_17"])
