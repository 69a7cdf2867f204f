"""Multi-view pose datasets: our generated folders (``adafuse generate``) and official Occlusion-Person-style
annotation files.

``MultiViewDataset(root, split)[i]`` is a dict (see docs/CONTRACTS.md):

- ``images``: uint8 (V, H, W, 3) RGB; ``cameras``: ``Cameras`` (V,) for the full images
- ``joints_world`` (J, 3) float32 metres; ``joints_cam`` (V, J, 3); ``joints_2d`` (V, J, 2) distorted pixels
- ``in_image``, ``occluded``, ``visible = in_image & ~occluded``: (V, J) bool
- ``box`` (V, 4) x0, y0, x1, y1; ``center`` (V, 2); ``scale`` (V, 2) = box size / 200 (official convention)
- ``frame``: int; ``sequence``: str

``collate(samples)`` stacks them to (B, V, ...) with ``Cameras`` (B, V).

Official Occlusion-Person annotations are lists of per-view records (keys ``image, joints_2d, joints_3d,
joints_gt, joints_vis, joints_vis_2d, center, scale, box, camera_id, camera{R, T, fx, fy, cx, cy, k, p}``, ...),
in millimetres with ``x_cam = R (X - T)``; they are grouped into frames by (subject, action, subaction, image_id)
and converted to metres and ``x_cam = R X + t`` at load time.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError
from adafuse.geometry.camera import Cameras

SPLITS = ("train", "val", "all")


def _f32(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float32))


def camera_from_record(cam: dict[str, Any], unit: float = 1.0, size=None) -> dict[str, np.ndarray]:
    """K (3, 3), R (3, 3), t (3,), dist (5,), size (2,) from a camera record of either kind.

    Ours: ``K, dist, R, t, size`` (metres). Official: ``R, T`` (T = camera centre) ``fx, fy, cx, cy, k (k1, k2, k3),
    p (p1, p2)``; ``unit`` converts its lengths to metres (0.001 for millimetres).
    """
    if "K" in cam and "t" in cam:
        K = np.asarray(cam["K"], np.float64).reshape(3, 3)
        R = np.asarray(cam["R"], np.float64).reshape(3, 3)
        t = np.asarray(cam["t"], np.float64).reshape(3) * unit
        dist = np.asarray(cam.get("dist", np.zeros(5)), np.float64).reshape(-1)
        sz = cam.get("size", size)
    else:
        R = np.asarray(cam["R"], np.float64).reshape(3, 3)
        T = np.asarray(cam["T"], np.float64).reshape(3) * unit
        t = -R @ T
        K = np.array([[float(np.ravel(cam["fx"])[0]), 0.0, float(np.ravel(cam["cx"])[0])],
                      [0.0, float(np.ravel(cam["fy"])[0]), float(np.ravel(cam["cy"])[0])], [0.0, 0.0, 1.0]])
        k = np.ravel(cam.get("k", np.zeros(3))).astype(np.float64)
        p = np.ravel(cam.get("p", np.zeros(2))).astype(np.float64)
        k = np.concatenate([k, np.zeros(3 - len(k))]) if len(k) < 3 else k
        dist = np.array([k[0], k[1], p[0], p[1], k[2]])
        sz = cam.get("size", size)
    if dist.shape[0] == 4:
        dist = np.concatenate([dist, [0.0]])
    if sz is None:
        sz = 2 * K[:2, 2] + 1
    return {"K": K, "R": R, "t": t, "dist": dist, "size": np.asarray(sz, np.float64).reshape(2)}


def _frame_from_views(views: list[dict], joints_world, unit: float, root: Path, frame: int, sequence: str,
                      load_images: bool, image_size=None) -> dict[str, Any]:
    """One sample from per-view records (ours or official)."""
    import cv2

    images, cams, j2d, jc, inimg, occ, boxes = [], [], [], [], [], [], []
    for rec in views:
        img = None
        size = image_size
        if load_images:
            path = root / rec["image"]
            if not path.exists() and (root / "images" / rec["image"]).exists():
                path = root / "images" / rec["image"]
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if img is None:
                raise AdafuseError(f"cannot read image {path}")
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            images.append(img)
            size = (img.shape[1], img.shape[0])
        cam = camera_from_record(rec["camera"], unit, size)
        cams.append(cam)
        p2 = np.asarray(rec["joints_2d"], np.float64).reshape(-1, 2)
        J = p2.shape[0]
        x3 = rec.get("joints_3d")
        if x3 is not None:
            x3 = np.asarray(x3, np.float64).reshape(-1, 3) * unit
        else:
            x3 = joints_world @ cam["R"].T + cam["t"]
        W, H = cam["size"]
        if "in_image" in rec:
            ii = np.asarray(rec["in_image"], bool).reshape(J)
        else:
            ii = (p2[:, 0] >= -0.5) & (p2[:, 0] < W - 0.5) & (p2[:, 1] >= -0.5) & (p2[:, 1] < H - 0.5) & (x3[:, 2] > 0)
        if "occluded" in rec:
            oc = np.asarray(rec["occluded"], bool).reshape(J)
        else:  # official: joints_vis_2d = in image and not occluded
            vis2d = np.asarray(rec.get("joints_vis_2d", rec.get("joints_vis", np.ones(J))), np.float64).reshape(J, -1)[:, 0] > 0
            oc = ii & ~vis2d
        if "box" in rec and rec["box"] is not None and np.size(rec["box"]) == 4:
            b = np.asarray(rec["box"], np.float64).reshape(4)
        else:
            c = np.asarray(rec["center"], np.float64).reshape(2)
            s = np.asarray(rec["scale"], np.float64).reshape(2) * 200
            b = np.array([c[0] - s[0] / 2, c[1] - s[1] / 2, c[0] + s[0] / 2, c[1] + s[1] / 2])
        j2d.append(p2)
        jc.append(x3)
        inimg.append(ii)
        occ.append(oc & ii)
        boxes.append(b)
    cameras = Cameras.create(*(_f32(np.stack([c[k] for c in cams])) for k in ("K", "R", "t", "dist", "size")),
                             names=tuple(str(r["camera"].get("name", f"cam{r.get('camera_id', i)}"))
                                         for i, r in enumerate(views)), validate=False)
    box = np.stack(boxes)
    in_image = torch.as_tensor(np.stack(inimg))
    occluded = torch.as_tensor(np.stack(occ))
    sample = {
        "cameras": cameras,
        "joints_world": _f32(joints_world),
        "joints_cam": _f32(np.stack(jc)),
        "joints_2d": _f32(np.stack(j2d)),
        "in_image": in_image,
        "occluded": occluded,
        "visible": in_image & ~occluded,
        "box": _f32(box),
        "center": _f32((box[:, :2] + box[:, 2:]) / 2),
        "scale": _f32((box[:, 2:] - box[:, :2]) / 200.0),
        "frame": int(frame),
        "sequence": str(sequence),
    }
    if load_images:
        sample["images"] = torch.from_numpy(np.stack(images))
    return sample


class MultiViewDataset(torch.utils.data.Dataset):
    """Frames of a generated dataset folder, or of an official Occlusion-Person-style annotation file.

    Args:
        root: a folder made by ``adafuse generate`` (has ``index.json``), or a ``.pkl``/``.json`` file of official
            per-view records (images relative to its folder or its ``images/`` subfolder), or a folder holding
            ``<split>.pkl`` / ``*<split>*.pkl``.
        split: ``train``, ``val`` or ``all``.
        views: optional subset/order of view indices (e.g. ``[0, 2, 4, 6]`` for a 4-camera experiment).
        load_images: False skips reading the JPEGs (labels and cameras only; no ``images`` key).
        unit: metres per stored length unit for official files; None guesses (mm when the joints are > 20 units
            from the origin on average).

    A generated folder still being written is fine: only complete frames (whose ``ann.json`` exists) are listed.
    """

    def __init__(self, root: str | Path, split: str = "train", views: Sequence[int] | None = None,
                 load_images: bool = True, unit: float | None = None):
        if split not in SPLITS:
            raise AdafuseError(f"split must be one of {SPLITS}, got {split!r}")
        self.root = Path(root)
        self.split = split
        self.views = None if views is None else [int(v) for v in views]
        self.load_images = load_images
        self.unit = unit
        self.joints = OCCLUSION_PERSON
        self._official: list[list[dict]] | None = None
        if self.root.is_dir() and (self.root / "index.json").exists():
            index = json.loads((self.root / "index.json").read_text())
            self.index = index
            self.joints = tuple(index.get("joints", OCCLUSION_PERSON))
            self._items: list[tuple[int, str]] = []
            for s in index["sequences"]:
                if split != "all" and s["split"] != split:
                    continue
                for k in range(s["n_frames"]):
                    f = s["first_frame"] + k
                    if (self.root / "frames" / f"{f:06d}" / "ann.json").exists():
                        self._items.append((f, s["name"]))
        else:
            self.index = None
            self._load_official()
        if len(self) == 0:
            raise AdafuseError(f"{self.root}: no {split} frames found")

    # ---- official-style annotations ---------------------------------------------------------------------------
    def _load_official(self) -> None:
        path = self.root
        if path.is_dir():
            cands = [path / f"{self.split}.pkl"] + sorted(path.glob(f"*{self.split}*.pkl")) + sorted(path.glob(f"*{self.split}*.json"))
            cands = [c for c in cands if c.exists()]
            if not cands:
                raise AdafuseError(f"{path}: neither index.json nor a {self.split} annotation file (.pkl/.json)")
            path = cands[0]
        self._ann_dir = path.parent
        if path.suffix == ".pkl":
            with open(path, "rb") as fh:
                records = pickle.load(fh)
        else:
            records = json.loads(path.read_text())
        if isinstance(records, dict) and "db" in records:
            records = records["db"]
        groups: dict[tuple, list[dict]] = {}
        for r in records:
            key = (r.get("subject", 0), r.get("action", 0), r.get("subaction", 0), r.get("video_id", 0), r["image_id"])
            groups.setdefault(key, []).append(r)
        self._official = [sorted(g, key=lambda r: int(r.get("camera_id", 0))) for _, g in sorted(groups.items(), key=lambda kv: str(kv[0]))]
        if self.unit is None:
            js = np.concatenate([np.asarray(g[0]["joints_gt"], np.float64).reshape(-1, 3) for g in self._official[:50]])
            self.unit = 0.001 if np.abs(js).mean() > 20 else 1.0

    # ---- dataset protocol ---------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._official) if self._official is not None else len(self._items)

    def annotation(self, i: int) -> dict:
        """The raw annotation of item ``i`` (ours: the frame's ann.json; official: {"views": records})."""
        if self._official is not None:
            return {"views": self._official[i]}
        f, _ = self._items[i]
        return json.loads((self.root / "frames" / f"{f:06d}" / "ann.json").read_text())

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not 0 <= i < len(self):
            raise IndexError(i)
        ann = self.annotation(i)
        views = ann["views"]
        if self.views is not None:
            views = [views[v] for v in self.views]
        if self._official is not None:
            unit = float(self.unit)
            jw = np.asarray(views[0]["joints_gt"], np.float64).reshape(-1, 3) * unit
            r0 = views[0]
            return _frame_from_views(views, jw, unit, self._ann_dir, int(r0["image_id"]),
                                     f"{r0.get('subject', '')}_{r0.get('action', '')}_{r0.get('subaction', '')}",
                                     self.load_images)
        jw = np.asarray(ann["joints_world"], np.float64)
        return _frame_from_views(views, jw, 1.0, self.root, ann["frame"], ann["sequence"], self.load_images)


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack samples into a batch: tensors (B, V, ...) / (B, J, 3), ``Cameras`` (B, V), ``frame`` (B,) long,
    ``sequence`` list of B strings. All samples must have the same number of views (and image size)."""
    if not samples:
        raise AdafuseError("collate: no samples")
    out: dict[str, Any] = {}
    for key, value in samples[0].items():
        if key == "cameras":
            out[key] = Cameras.stack([s[key] for s in samples])
        elif key == "frame":
            out[key] = torch.tensor([s[key] for s in samples], dtype=torch.long)
        elif key == "sequence":
            out[key] = [s[key] for s in samples]
        elif isinstance(value, torch.Tensor):
            shapes = {tuple(s[key].shape) for s in samples}
            if len(shapes) != 1:
                raise AdafuseError(f"collate: {key} has different shapes {sorted(shapes)}")
            out[key] = torch.stack([s[key] for s in samples])
        else:
            out[key] = [s[key] for s in samples]
    return out
