"""Small synthetic multi-view frames shaped like ``MultiViewDataset`` samples (no images, no files).

For tests and smoke runs of fusion training and evaluation without a generated dataset: random joints in a person-sized box (not
human poses) seen by a ring of cameras, with random occlusion labels."""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from adafuse.geometry.camera import Cameras


def look_at_rig(V: int = 8, radius: float = 2.0, heights=(0.9, 2.3), f: float = 260.0, size: int = 256) -> Cameras:
    """``V`` cameras on a circle, alternating heights, looking at (0, 0, 1) (world z up)."""
    Ks, Rs, ts = [], [], []
    target = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    for v in range(V):
        a = 2 * math.pi * v / V
        c = torch.tensor([radius * math.cos(a), radius * math.sin(a), heights[v % len(heights)]], dtype=torch.float64)
        z = target - c
        z = z / z.norm()
        x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        x = x / x.norm()
        y = torch.linalg.cross(z, x)
        R = torch.stack([x, y, z])
        Rs.append(R)
        ts.append(-R @ c)
        Ks.append(torch.tensor([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], dtype=torch.float64))
    return Cameras.create(torch.stack(Ks).float(), torch.stack(Rs).float(), torch.stack(ts).float(),
                          size=torch.tensor([[size, size]] * V).float())


def make_samples(n: int = 6, V: int = 8, J: int = 15, occluded_rate: float = 0.2, seed: int = 0) -> list[dict]:
    """``n`` frames of random poses around (0, 0, 1) seen by ``look_at_rig(V)``, random occlusion labels."""
    g = torch.Generator().manual_seed(seed)
    cams = look_at_rig(V)
    out = []
    for i in range(n):
        # a person-sized box: +-0.3 m across, 0.3-1.7 m high, moved by up to 0.2 m on the floor
        X = torch.tensor([-0.3, -0.3, 0.3]) + torch.tensor([0.6, 0.6, 1.4]) * torch.rand(J, 3, generator=g)
        X = X + torch.tensor([0.2, 0.2, 0.0]) * (2 * torch.rand(1, 3, generator=g) - 1)
        j2d = cams.project(X.unsqueeze(0).expand(V, J, 3))  # (V, J, 2)
        size = cams.size.unsqueeze(1)
        in_image = ((j2d >= 0) & (j2d <= size - 1)).all(-1)
        occluded = (torch.rand(V, J, generator=g) < occluded_rate) & in_image
        lo, hi = j2d.amin(1), j2d.amax(1)
        box = torch.cat([lo - 10, hi + 10], -1)
        out.append({
            "cameras": cams, "joints_world": X, "joints_cam": cams.world_to_camera(X.unsqueeze(0).expand(V, J, 3)),
            "joints_2d": j2d, "in_image": in_image, "occluded": occluded, "visible": in_image & ~occluded,
            "box": box, "frame": i, "sequence": "synthetic",
        })
    return out


def write_annotations(samples: list[dict], folder: str | Path, split: str = "val", images: bool = False,
                      seed: int = 0) -> Path:
    """Write ``samples`` as an official-style per-view annotation file ``folder/<split>.json``, which
    ``MultiViewDataset(folder, split)`` reads back: for CLI tests. With ``images``, each view also gets a noise
    JPEG (for code paths that read images; nothing can be learned from them)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    records = []
    rng = torch.Generator().manual_seed(seed)
    for i, s in enumerate(samples):
        cams = s["cameras"]
        for v in range(cams.shape[0]):
            if images:
                import cv2

                w, h = (int(x) for x in cams.size[v])
                img = torch.randint(0, 256, (h, w, 3), generator=rng, dtype=torch.uint8).numpy()
                cv2.imwrite(str(folder / f"{split}_{i:06d}_{v}.jpg"), img)
            records.append({
                "image": f"{split}_{i:06d}_{v}.jpg", "image_id": i, "camera_id": v, "subject": 0, "action": 0,
                "subaction": 0, "video_id": 0,
                "camera": {"K": cams.K[v].tolist(), "R": cams.R[v].tolist(), "t": cams.t[v].tolist(),
                           "dist": cams.dist[v].tolist(), "size": cams.size[v].tolist(), "name": f"cam{v}"},
                "joints_2d": s["joints_2d"][v].tolist(), "joints_gt": s["joints_world"].tolist(),
                "in_image": s["in_image"][v].tolist(), "occluded": s["occluded"][v].tolist(),
                "box": s["box"][v].tolist(),
            })
    path = folder / f"{split}.json"
    path.write_text(json.dumps(records))
    return path
