"""A cache of backbone heatmaps per dataset split, so fusion training and every evaluation variant are cheap.

With the backbone frozen its heatmaps never change, so they are computed once per (dataset split, backbone) and
stored beside the annotations the evaluation needs. Layout of a cache folder::

    meta.json          written last: what made the cache (backbone, dataset, split, sizes), shard list
    shard_00000.pt     frames [0, S), a dict of stacked tensors (heatmaps float16)
    shard_00001.pt     ...

Every file is written atomically (temp file + ``os.replace``); an interrupted build resumes at the first missing
shard; a cache made by another backbone or dataset is rebuilt, not reused.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import torch
from torch import Tensor
from tqdm import tqdm

from adafuse.config.base import config_to_dict
from adafuse.config.train import CacheConfig, PseudoBackboneConfig
from adafuse.errors import AdafuseError, ShapeError
from adafuse.models.pseudo import gt_noisy_heatmaps
from adafuse.geometry.camera import Cameras
from adafuse.io.atomic import write_text_atomic
from adafuse.io.checkpoint import save_atomic

CACHE_VERSION = 1
GT_NOISY = "gt-noisy"
_ANNOT = ("joints_world", "joints_2d", "in_image", "occluded", "box")
_CAM = ("K", "R", "t", "dist", "size")


# ---- batches ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CachedBatch:
    """A batch of cached frames: heatmaps, affines, cameras and the ground truth the metrics need.

    Attributes:
        heatmaps: (B, V, J, h, w) float32 backbone heatmaps.
        affine: (B, V, 3, 3) image px -> heatmap px.
        cameras: ``Cameras`` (B, V) of the full images.
        joints_world: (B, J, 3) metres.
        joints_2d: (B, V, J, 2) true image pixels.
        in_image, occluded: (B, V, J) bool.
        box: (B, V, 4) person boxes, image pixels.
        index: (B,) frame indices in the cache.
    """

    heatmaps: Tensor
    affine: Tensor
    cameras: Cameras
    joints_world: Tensor
    joints_2d: Tensor
    in_image: Tensor
    occluded: Tensor
    box: Tensor
    index: Tensor

    @property
    def size(self) -> tuple[int, int]:
        """Heatmap (width, height)."""
        return int(self.heatmaps.shape[-1]), int(self.heatmaps.shape[-2])

    @property
    def heatmap_cameras(self) -> Cameras:
        """``Cameras`` (B, V) of the heatmaps: ``K' = affine @ K``."""
        return self.cameras.transform_image(self.affine, self.size)

    @property
    def visible(self) -> Tensor:
        """(B, V, J) in the image and not occluded."""
        return self.in_image & ~self.occluded

    def views(self, idx: Sequence[int] | Tensor) -> "CachedBatch":
        """The same frames seen by a subset of views (for the camera-count sweep)."""
        i = torch.as_tensor(list(idx) if not isinstance(idx, Tensor) else idx, dtype=torch.long)
        return replace(
            self,
            heatmaps=self.heatmaps[:, i], affine=self.affine[:, i], cameras=self.cameras[:, i],
            joints_2d=self.joints_2d[:, i], in_image=self.in_image[:, i], occluded=self.occluded[:, i],
            box=self.box[:, i],
        )

    def to(self, device: torch.device | str) -> "CachedBatch":
        return CachedBatch(
            self.heatmaps.to(device), self.affine.to(device), self.cameras.to(device), self.joints_world.to(device),
            self.joints_2d.to(device), self.in_image.to(device), self.occluded.to(device), self.box.to(device),
            self.index.to(device),
        )


@dataclass(frozen=True)
class FrameCache:
    """All cached frames of one split, stacked (N frames).

    Attributes:
        data: name -> (N, ...) tensor: heatmaps (float16), affine, joints_world, joints_2d, in_image, occluded,
            box, K, R, t, dist, size, frame.
        meta: what made the cache (see ``meta.json``).
    """

    data: dict[str, Tensor]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.data["heatmaps"].shape[0])

    @property
    def num_views(self) -> int:
        return int(self.data["heatmaps"].shape[1])

    @property
    def num_joints(self) -> int:
        return int(self.data["heatmaps"].shape[2])

    def batch(self, index: Tensor | Sequence[int]) -> CachedBatch:
        """The frames ``index`` as a ``CachedBatch`` (heatmaps converted to float32)."""
        i = torch.as_tensor(index, dtype=torch.long)
        d = {k: v[i] for k, v in self.data.items()}
        cams = Cameras(*(d[k].float() for k in _CAM))
        return CachedBatch(
            heatmaps=d["heatmaps"].float(), affine=d["affine"].float(), cameras=cams,
            joints_world=d["joints_world"].float(), joints_2d=d["joints_2d"].float(),
            in_image=d["in_image"].bool(), occluded=d["occluded"].bool(), box=d["box"].float(), index=i,
        )

    def iter_batches(self, batch_size: int, limit: int = 0) -> Iterator[CachedBatch]:
        """Consecutive batches over the first ``limit`` frames (0 = all)."""
        n = len(self) if limit <= 0 else min(limit, len(self))
        for s in range(0, n, batch_size):
            yield self.batch(torch.arange(s, min(s + batch_size, n)))

    def subset(self, n: int) -> "FrameCache":
        """The first ``n`` frames."""
        return FrameCache({k: v[:n] for k, v in self.data.items()}, dict(self.meta, frames=min(n, len(self))))


# ---- predictors ---------------------------------------------------------------------------------------------------
Predictor = Callable[[dict[str, Any]], tuple[Tensor, Tensor]]
"""Maps a collated batch (keys of the dataset sample, stacked, plus ``keys`` (B,) frame indices) to
``(heatmaps (B, V, J, h, w), affine (B, V, 3, 3))``."""


def pseudo_predictor(cfg: PseudoBackboneConfig) -> Predictor:
    """The ``gt-noisy`` pseudo-backbone as a predictor (reads only annotations, never the images)."""

    def predict(batch: dict[str, Any]) -> tuple[Tensor, Tensor]:
        return gt_noisy_heatmaps(
            batch["joints_2d"], batch["box"], batch["in_image"], batch["occluded"], cfg, frame_keys=batch["keys"]
        )

    return predict


def backbone_predictor(backbone: Any) -> Predictor:
    """A ``adafuse.models.base.Backbone`` as a predictor (frozen: no gradients)."""

    def predict(batch: dict[str, Any]) -> tuple[Tensor, Tensor]:
        with torch.no_grad():
            out = backbone(batch["images"], batch["box"].float())
        return out.heatmaps.float(), out.affine.float()

    return predict


PRETRAINED = "pretrained"


def load_backbone(spec: str, flip_test: bool = False) -> Any:
    """A backbone from a spec: ``pretrained[:VARIANT]`` for MediaPipe BlazePose (``adafuse.models.pretrained``,
    variant lite/full/heavy; no flip), else a file through ``adafuse.models.registry.load_backbone``: a SimpleBaseline
    checkpoint (``adafuse train backbone``; ``flip_test``: its test-time flip), an imported released checkpoint
    (``adafuse models import``) or an ONNX model, its skeleton mapped onto our joints."""
    if spec == PRETRAINED or spec.startswith(PRETRAINED + ":"):
        from adafuse.models.pretrained import BlazePose

        variant = spec.split(":", 1)[1] if ":" in spec else "full"
        return BlazePose(variant)
    from adafuse.models.registry import load_backbone as load_any  # onnxruntime is an optional dependency

    return load_any(spec, num_threads=max(torch.get_num_threads(), 1), **({"flip_test": True} if flip_test else {}))


def make_predictor(backbone: str, pseudo: PseudoBackboneConfig, flip_test: bool = False
                   ) -> tuple[Predictor, dict[str, Any]]:
    """A predictor for ``backbone`` ("gt-noisy", "pretrained[:VARIANT]", a checkpoint path or an ONNX file;
    ``flip_test`` for a SimpleBaseline checkpoint) and the metadata that identifies it (so a cache made by another backbone or setting is never
    reused)."""
    if backbone == GT_NOISY:
        return pseudo_predictor(pseudo), {"backbone": GT_NOISY, "pseudo": config_to_dict(pseudo)}
    if backbone == PRETRAINED or backbone.startswith(PRETRAINED + ":"):
        return backbone_predictor(load_backbone(backbone)), {"backbone": backbone}
    p = Path(backbone)
    if not p.exists():
        raise FileNotFoundError(f"backbone checkpoint {backbone!r} not found (or use 'gt-noisy' / 'pretrained')")
    st = p.stat()
    return backbone_predictor(load_backbone(backbone, flip_test)), {
        "backbone": str(p.resolve()), "backbone_size": st.st_size, "backbone_mtime": int(st.st_mtime),
        **({"flip_test": True} if flip_test else {}),  # caches made before the option stay valid
    }


# ---- building and loading -----------------------------------------------------------------------------------------
def collate_samples(samples: list[dict[str, Any]], keys: list[int], need_images: bool) -> dict[str, Any]:
    """Stack dataset samples: annotations (B, ...), ``cameras`` (B, V), ``keys`` (B,) dataset indices, ``frame``,
    and ``images`` (B, V, H, W, 3) when ``need_images``."""
    out: dict[str, Any] = {k: torch.stack([torch.as_tensor(s[k]) for s in samples]) for k in _ANNOT}
    out["cameras"] = Cameras.stack([s["cameras"] for s in samples])
    out["keys"] = torch.tensor(keys, dtype=torch.long)
    out["frame"] = torch.tensor([int(s.get("frame", k)) for s, k in zip(samples, keys)], dtype=torch.long)
    if need_images:
        out["images"] = torch.stack([torch.as_tensor(s["images"]) for s in samples])
    return out


def predict_frames(
    samples: Sequence[dict[str, Any]], predict: Predictor, keys: Sequence[int], batch_size: int = 4,
    need_images: bool = True, on_batch: Callable[[int], Any] | None = None,
) -> dict[str, Tensor]:
    """Heatmaps and annotations of the frames ``keys``, stacked (the content of one shard, or an in-memory cache:
    ``FrameCache(predict_frames(...))``).

    Returns:
        name -> (N, ...) tensors: heatmaps (float16), affine, joints_world, joints_2d, in_image, occluded, box,
        frame, K, R, t, dist, size.
    """
    keys = list(keys)
    parts: dict[str, list[Tensor]] = {}
    for b0 in range(0, len(keys), batch_size):
        kb = keys[b0 : b0 + batch_size]
        batch = collate_samples([samples[k] for k in kb], kb, need_images)
        hm, A = predict(batch)
        if hm.dim() != 5 or tuple(A.shape) != (*hm.shape[:2], 3, 3):
            raise ShapeError(f"predictor returned heatmaps {tuple(hm.shape)} and affine {tuple(A.shape)}")
        cams: Cameras = batch["cameras"]
        item = {
            "heatmaps": hm.detach().to(torch.float16).contiguous(), "affine": A.detach().float(),
            "joints_world": batch["joints_world"].float(), "joints_2d": batch["joints_2d"].float(),
            "in_image": batch["in_image"].bool(), "occluded": batch["occluded"].bool(),
            "box": batch["box"].float(), "frame": batch["frame"],
            **{k: getattr(cams, k).float() for k in _CAM},
        }
        for k, v in item.items():
            parts.setdefault(k, []).append(v)
        if on_batch is not None:
            on_batch(len(kb))
    return {k: torch.cat(v) for k, v in parts.items()}


def build_cache(
    samples: Sequence[dict[str, Any]],
    predict: Predictor,
    out_dir: str | Path,
    meta: dict[str, Any],
    cfg: CacheConfig = CacheConfig(),
    need_images: bool = True,
    progress: bool = True,
) -> Path:
    """Run ``predict`` over ``samples`` once and store heatmaps + annotations as shards (resumable, atomic).

    Args:
        samples: indexable frames (a ``MultiViewDataset`` or a list of sample dicts with the dataset's keys).
        predict: heatmaps of a collated batch (``pseudo_predictor`` or ``backbone_predictor``).
        out_dir: the cache folder.
        meta: identifies the source (backbone, dataset, split); a folder made from other ``meta`` is rebuilt.
        cfg: shard size, backbone batch size, frame limit.
        need_images: whether ``predict`` reads ``images`` (False for the pseudo-backbone: images not loaded).

    Returns:
        The cache folder.
    """
    out = Path(out_dir)
    n = len(samples) if cfg.max_frames <= 0 else min(cfg.max_frames, len(samples))
    if n == 0:
        raise AdafuseError(f"no frames to cache for {out}")
    ident = dict(meta, version=CACHE_VERSION, shard_size=cfg.shard_size, dataset_frames=len(samples))
    stamp = out / "source.json"
    if stamp.exists() and json.loads(stamp.read_text()) != ident:
        for f in out.glob("shard_*.pt"):
            f.unlink()
        (out / "meta.json").unlink(missing_ok=True)
    meta_file = out / "meta.json"
    if meta_file.exists() and json.loads(meta_file.read_text())["frames"] >= n:
        return out  # a cache of at least the frames asked for: ``load_cache(folder, n)`` takes the first n
    write_text_atomic(stamp, json.dumps(ident, indent=1, sort_keys=True))
    # Shards are named by their frame range, so a cache grown to more frames keeps its full shards.
    shards = [(s, min(s + cfg.shard_size, n)) for s in range(0, n, cfg.shard_size)]
    names = [f"shard_{s0:06d}_{s1:06d}.pt" for s0, s1 in shards]
    for f in out.glob("shard_*.pt"):
        if f.name not in names:
            f.unlink()
    bar = tqdm(total=n, desc=f"cache {out.name}", unit="frame", disable=not progress)
    for name, (s0, s1) in zip(names, shards):
        if (out / name).exists():
            bar.update(s1 - s0)
            continue
        data = predict_frames(samples, predict, range(s0, s1), cfg.batch_size, need_images, bar.update)
        save_atomic(data, out / name)
    bar.close()
    write_text_atomic(meta_file, json.dumps(dict(ident, frames=n, shards=names), indent=1, sort_keys=True))
    return out


def load_cache(path: str | Path, frames: int = 0) -> FrameCache:
    """Load a complete cache folder, its first ``frames`` frames (0 = all); raises if ``meta.json`` is missing
    (the build did not finish)."""
    path = Path(path)
    meta_file = path / "meta.json"
    if not meta_file.exists():
        raise AdafuseError(f"{path}: not a finished heatmap cache (no meta.json); build it first")
    meta = json.loads(meta_file.read_text())
    names = meta["shards"]
    if frames > 0:
        names = [s for s in names if int(s.split("_")[1]) < frames]
    parts = [torch.load(path / s, map_location="cpu", weights_only=True) for s in names]
    data = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
    cache = FrameCache(data, meta)
    return cache.subset(frames) if 0 < frames < len(cache) else cache


def open_split(data: str, split: str, need_images: bool) -> Sequence[dict[str, Any]]:
    """The dataset split as an indexable sequence of samples (``adafuse.data.dataset.MultiViewDataset``)."""
    from adafuse.data.dataset import MultiViewDataset

    return MultiViewDataset(data, split, load_images=need_images)


def cache_folder(root: str, out: str, data: str, split: str, backbone: str, flip_test: bool = False) -> Path:
    """The heatmap cache folder of one dataset split and backbone:
    ``<root or out/cache>/<dataset folder name>/<split>-<backbone tag>[-flip]`` (a checkpoint's tag carries a hash
    of its path, so two ``model.pt`` of different runs never share a folder; ``-flip``: a checkpoint's caches made
    with its test-time flip)."""
    base = Path(root) if root else Path(out) / "cache"
    if backbone == GT_NOISY or backbone.startswith("pretrained"):
        tag = backbone.replace(":", "-")
    else:
        p = Path(backbone).resolve()
        tag = f"{p.stem}-{hashlib.sha1(str(p).encode()).hexdigest()[:8]}" + ("-flip" if flip_test else "")
    return base / Path(data).resolve().name / f"{split}-{tag}"


def cached_split(
    data: str, split: str, backbone: str, cache_dir: str | Path, cache: CacheConfig, pseudo: PseudoBackboneConfig,
    progress: bool = True,
) -> FrameCache:
    """Build (if needed) and load the heatmap cache of one dataset split for one backbone."""
    predict, meta = make_predictor(backbone, pseudo, cache.flip_test)
    need_images = backbone != GT_NOISY
    samples = open_split(data, split, need_images)
    meta = dict(meta, data=str(Path(data).resolve()), split=split)
    folder = build_cache(samples, predict, Path(cache_dir), meta, cache, need_images=need_images, progress=progress)
    return load_cache(folder, cache.max_frames)
