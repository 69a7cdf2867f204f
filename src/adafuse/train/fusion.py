"""``adafuse train fusion --config FILE [--resume]``: the AdaFuse weight network, trained end to end through the
fusion with no supervision on the weights (paper Section 4; the official code's stage 2).

With the backbone frozen (the default, BN in eval mode) its heatmaps are fixed, so they are computed once per split
into a cache (``adafuse.models.cache``) and the weight net trains from it: an epoch costs fusion forward/backward only.
With ``finetune_backbone = true`` the backbone (a SimpleBaseline checkpoint) is trained jointly from the images
(its batch norms stay in eval mode, learning rate ``backbone_lr``), which is much slower; the fine-tuned backbone is
written to ``out/backbone.pt`` (usable as ``--backbone``).

Losses (``loss``), on joints visible in at least ``min_visible_views`` views, over every view in whose image the
joint lies (occluded views included):
- ``mse`` (paper): MSE between each fused heatmap divided by its maximum (the fusion is a weighted sum that is not
  normalised across views, so only its shape is compared) and a Gaussian (``target_sigma``) at the true projection;
- ``robust`` (official code): x = |dx| + |dy| of the fused soft-argmax in heatmap pixels,
  loss = 0.8 (1 - (1 + x^2 / 768)^-5) * 1000.

With ``min_views = k`` (k >= 2) each training batch keeps a random subset of k..V of the rig's views (seeded), so
the weights are learned for other camera counts than the training rig's (docs/fusion-training.md); 0 keeps every
view, as the paper.

``--resume`` continues from ``out/last.pt`` (a fresh start when there is none); without it an existing
``last.pt`` is an error rather than silently overwritten, and a run is never resumed with another backbone, data,
mode, loss, ``cache.flip_test`` or ``min_views``.

Run folder (``out``): ``last.pt`` (resumable: weight net, optimiser, epoch, RNG) and ``epoch_NNN.pt`` written
atomically each epoch, ``weight_net.pt`` (small: weights, config, seed, metrics) for shipping, ``log.csv`` (one row
per epoch), ``config.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from tqdm import tqdm

from adafuse.config import config_to_dict, load_config
from adafuse.config.train import EvalConfig, FusionTrainConfig, check_views
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError, ConfigError
from adafuse.models.cache import (
    GT_NOISY, PRETRAINED, CachedBatch, FrameCache, backbone_predictor, cache_folder, cached_split,
    collate_samples, predict_frames,
)
from adafuse.geometry.conversions import apply_affine
from adafuse.models.codec import encode
from adafuse.io.atomic import write_text_atomic
from adafuse.io.checkpoint import load, save_atomic
from adafuse.fusion import fuse
from adafuse.fusion.weightnet import CHECKPOINT_KIND, new_weight_net

LOSSES = ("mse", "robust")
MODES = ("full", "appearance", "geometry")


# ---- weight net construction / loading ----------------------------------------------------------------------------
MODE_FEATURES = {"full": "both", "appearance": "appearance", "geometry": "geometry"}


def fusion_config_for(cfg: FusionTrainConfig) -> Any:
    """The run's ``FusionConfig``: ``cfg.fusion`` with the weight net's inputs set by ``cfg.mode``."""
    if cfg.mode not in MODES:
        raise ConfigError(f"mode: {cfg.mode!r} is not one of {list(MODES)}")
    wn = replace(cfg.fusion.weightnet, features=MODE_FEATURES[cfg.mode])
    return replace(cfg.fusion, weightnet=wn)


# ---- losses -------------------------------------------------------------------------------------------------------
def loss_mask(batch: CachedBatch, min_visible_views: int = 3) -> Tensor:
    """(B, V, J) bool: joints visible in >= ``min_visible_views`` views, in every view whose image holds them and
    whose true projection falls inside the heatmap."""
    seen = batch.visible.sum(1, keepdim=True) >= min_visible_views  # (B, 1, J)
    p = target_points(batch)
    w, h = batch.size
    inside = (p[..., 0] >= 0) & (p[..., 0] <= w - 1) & (p[..., 1] >= 0) & (p[..., 1] <= h - 1)
    return seen & batch.in_image & inside


def target_points(batch: CachedBatch) -> Tensor:
    """(B, V, J, 2) true projections in heatmap pixels (the cached affine applied to the true image pixels)."""
    return apply_affine(batch.affine.unsqueeze(2), batch.joints_2d.unsqueeze(-2)).squeeze(-2)


def robust_loss(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """The official robust loss on 2D joints.

    Args:
        pred, target: (B, V, J, 2) heatmap pixels; mask: (B, V, J) bool.

    Returns:
        () mean over masked joints of 0.8 (1 - (1 + x^2/768)^-5) * 1000, x = |dx| + |dy|.
    """
    x = (pred - target).abs().sum(-1)
    per = 0.8 * (1 - (1 + x**2 / 768) ** -5) * 1000
    return _masked(per, mask)


def heatmap_mse_loss(fused: Tensor, target_px: Tensor, mask: Tensor, sigma: float = 2.0) -> Tensor:
    """MSE between max-normalised fused heatmaps and Gaussian targets.

    Args:
        fused: (B, V, J, h, w) fused heatmaps; target_px: (B, V, J, 2) heatmap pixels; mask: (B, V, J).

    Returns:
        () mean over masked (view, joint) of the per-pixel mean squared error.
    """
    h, w = fused.shape[-2:]
    target = encode(target_px, (w, h), sigma)[0]
    peak = fused.flatten(-2).amax(-1).clamp_min(1e-6)[..., None, None]
    per = ((fused / peak - target) ** 2).mean((-1, -2))
    return _masked(per, mask)


def _masked(per: Tensor, mask: Tensor) -> Tensor:
    m = mask.to(per.dtype)
    return (per * m).sum() / m.sum().clamp_min(1.0)


def fusion_loss(cfg: FusionTrainConfig, batch: CachedBatch, fusion_config: Any, net: torch.nn.Module) -> Tensor:
    """The configured loss of AdaFuse on one cached batch (differentiable in the weight net)."""
    out = fuse("adafuse", batch.heatmaps, batch.heatmap_cameras, fusion_config, net)
    mask = loss_mask(batch, cfg.min_visible_views)
    if cfg.train_joints:  # the other joints still pass through the net, but teach it nothing
        mask = mask & torch.tensor([n in cfg.train_joints for n in OCCLUSION_PERSON], device=mask.device)
    tgt = target_points(batch)
    if cfg.loss == "robust":
        return robust_loss(out.joints, tgt, mask)
    return heatmap_mse_loss(out.heatmaps, tgt, mask, cfg.target_sigma)


# ---- training -----------------------------------------------------------------------------------------------------
def _validate(cfg: FusionTrainConfig) -> None:
    if cfg.loss not in LOSSES:
        raise ConfigError(f"loss: {cfg.loss!r} is not one of {list(LOSSES)}")
    if cfg.mode not in MODES:
        raise ConfigError(f"mode: {cfg.mode!r} is not one of {list(MODES)}")
    if cfg.epochs < 1 or cfg.batch_size < 1:
        raise ConfigError("epochs and batch_size must be >= 1")
    if cfg.min_views < 0 or cfg.min_views == 1:
        raise ConfigError(f"min_views must be 0 (all views) or >= 2, got {cfg.min_views}")


def validation_mpjpe(cache: FrameCache, fusion_config: Any, net: torch.nn.Module, frames: int, batch_size: int) -> dict:
    """AdaFuse and NoFuse MPJPE (mm) and AdaFuse occluded PCKh on the first ``frames`` validation frames."""
    from adafuse.eval.evaluate import evaluate_methods

    was = net.training
    net.eval()
    accs = evaluate_methods(cache, fusion_config, net, EvalConfig(batch_size=batch_size, max_frames=frames),
                            methods=["nofuse", "adafuse"], progress=False)
    net.train(was)
    a, n = accs["adafuse"].summary(), accs["nofuse"].summary()
    return {"val_adafuse_mpjpe_mm": a["mpjpe_mm"], "val_nofuse_mpjpe_mm": n["mpjpe_mm"],
            "val_adafuse_pckh_occluded": a["pckh_occluded"]}


class CacheSource:
    """Training frames from a heatmap cache (frozen backbone)."""

    def __init__(self, cache: FrameCache, val_cache: FrameCache | None) -> None:
        self.cache, self.val = cache, val_cache
        self.modules: dict[str, torch.nn.Module] = {}

    def __len__(self) -> int:
        return len(self.cache)

    @property
    def num_views(self) -> int:
        return self.cache.num_views

    def batch(self, idx: Tensor) -> CachedBatch:
        return self.cache.batch(idx)

    def validation_cache(self, frames: int) -> FrameCache | None:
        return self.val


class FinetuneSource:
    """Training frames run through a SimpleBaseline that trains jointly (batch norms in eval mode, as frozen
    statistics); its heatmaps are recomputed from the images at every step (with the test-time flip when
    ``cache.flip_test``, as the heatmaps of a frozen backbone's cache)."""

    def __init__(self, cfg: FusionTrainConfig) -> None:
        from adafuse.data.dataset import MultiViewDataset
        from adafuse.models.simplebaseline import SimpleBaseline

        if cfg.backbone == GT_NOISY or cfg.backbone.startswith(PRETRAINED):
            raise ConfigError(f"finetune_backbone needs a SimpleBaseline checkpoint, not backbone={cfg.backbone!r}")
        self.backbone = SimpleBaseline.from_checkpoint(cfg.backbone, flip_test=cfg.cache.flip_test)
        self.backbone_config = load(cfg.backbone)["config"]
        self.net = self.backbone.net
        self.net.eval()  # BN in eval mode; gradients still flow to every weight
        self.modules = {"backbone": self.net}
        self.train_set = MultiViewDataset(cfg.data, cfg.train_split, load_images=True)
        self.val_set = MultiViewDataset(cfg.data, cfg.val_split, load_images=True) if cfg.val_split else None
        self.batch_size = cfg.cache.batch_size

    def __len__(self) -> int:
        return len(self.train_set)

    @property
    def num_views(self) -> int:
        return int(self.train_set[0]["cameras"].shape[-1])

    def batch(self, idx: Tensor) -> CachedBatch:
        from adafuse.models.crops import crop_boxes, input_to_heatmap
        from adafuse.models.simplebaseline import flip_test_heatmaps

        keys = [int(i) for i in idx]
        d = collate_samples([self.train_set[k] for k in keys], keys, need_images=True)
        bb = self.backbone
        self.net.eval()
        crops, A = crop_boxes(d["images"], d["box"].float(), bb.input_size, bb.padding)
        flat = crops.flatten(0, 1)
        hm = flip_test_heatmaps(self.net, flat, bb.flip_index) if bb.flip_test else self.net(flat)
        hm = hm.unflatten(0, crops.shape[:2]).contiguous()
        affine = input_to_heatmap(bb.input_size, bb.heatmap_size, A.dtype) @ A
        return CachedBatch(hm, affine.float(), d["cameras"], d["joints_world"].float(), d["joints_2d"].float(),
                           d["in_image"].bool(), d["occluded"].bool(), d["box"].float(), torch.as_tensor(keys))

    def validation_cache(self, frames: int) -> FrameCache | None:
        if self.val_set is None:
            return None
        n = len(self.val_set) if frames <= 0 else min(frames, len(self.val_set))
        with torch.no_grad():
            data = predict_frames(self.val_set, backbone_predictor(self.backbone), range(n), self.batch_size)
        self.net.eval()
        return FrameCache(data, {"backbone": "fine-tuned"})


def train_from_caches(
    cfg: FusionTrainConfig,
    train_cache: FrameCache,
    val_cache: FrameCache | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Train the weight net on cached heatmaps (frozen backbone); checkpoints, log and the shipped
    ``weight_net.pt`` into ``cfg.out``.

    Returns:
        The final metrics (last epoch's loss and validation figures) and the paths written.
    """
    return train_loop(cfg, CacheSource(train_cache, val_cache), resume, progress)


def view_subset(batch: CachedBatch, min_views: int, gen: torch.Generator) -> CachedBatch:
    """The batch on a random subset of ``min_views``..V of its views (all of them when ``min_views`` is 0 or >= V;
    then ``gen`` is not drawn from, so runs without subsets are unchanged)."""
    V = batch.heatmaps.shape[1]
    if min_views <= 0 or min_views >= V:
        return batch
    k = int(torch.randint(min_views, V + 1, (1,), generator=gen))
    return batch.views(torch.randperm(V, generator=gen)[:k].sort().values)


def train_loop(cfg: FusionTrainConfig, source: Any, resume: bool = False, progress: bool = True) -> dict:
    """The training loop over a frame source (``CacheSource`` or ``FinetuneSource``)."""
    _validate(cfg)
    check_views(cfg, source.num_views)  # min_visible_views = 99 trained on loss 0.0 and wrote a useless net
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    fusion_config = fusion_config_for(cfg)
    run = Path(cfg.out)
    run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    net = new_weight_net(fusion_config)
    groups = [{"params": list(net.parameters()), "lr": cfg.lr}]
    groups += [{"params": list(m.parameters()), "lr": cfg.backbone_lr} for m in source.modules.values()]
    opt = torch.optim.Adam(groups, lr=cfg.lr, weight_decay=cfg.weight_decay)
    params = [p for g in groups for p in g["params"]]
    gen = torch.Generator().manual_seed(cfg.seed)
    start_epoch, step, metrics = 0, 0, {}
    last = run / "last.pt"
    resumed = resume and last.exists()
    if resumed:
        ck = load(last)
        if ck.get("kind") != CHECKPOINT_KIND:
            raise AdafuseError(f"{last}: not a weight-net checkpoint")
        old = ck.get("train_config", {})
        for key in ("backbone", "data", "mode", "loss"):
            if old.get(key) != getattr(cfg, key):
                raise AdafuseError(f"--resume: {last} was trained with {key}={old.get(key)!r}, the config says "
                                   f"{getattr(cfg, key)!r}; choose another out folder")
        # settings added later: a checkpoint without them was trained with their defaults
        old_flip = bool(old.get("cache", {}).get("flip_test", False))
        for key, was, now in (("cache.flip_test", old_flip, cfg.cache.flip_test),
                              ("min_views", int(old.get("min_views", 0)), cfg.min_views)):
            if was != now:
                raise AdafuseError(f"--resume: {last} was trained with {key}={was}, the config says {now}; "
                                   "choose another out folder")
        net.load_state_dict(ck["weight_net"])
        for name, m in source.modules.items():
            m.load_state_dict(ck["modules"][name])
        opt.load_state_dict(ck["optimizer"])
        gen.set_state(ck["generator"])
        torch.set_rng_state(ck["torch_rng"])
        start_epoch, step, metrics = ck["epoch"] + 1, ck["step"], ck.get("metrics", {})
    elif last.exists():
        raise AdafuseError(f"{last} exists: pass --resume to continue that run, or choose another out folder")
    write_text_atomic(run / "config.json", json.dumps(config_to_dict(cfg), indent=1))
    log = run / "log.csv"
    fields = ["epoch", "step", "loss", "val_adafuse_mpjpe_mm", "val_nofuse_mpjpe_mm", "val_adafuse_pckh_occluded",
              "seconds"]
    if not resumed or not log.exists():
        with open(log, "w", newline="") as f:
            csv.writer(f).writerow(fields)

    n = len(source)
    steps = math.ceil(n / cfg.batch_size)
    if cfg.max_steps_per_epoch > 0:
        steps = min(steps, cfg.max_steps_per_epoch)
    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.time()
        net.train()
        perm = torch.randperm(n, generator=gen)
        total, count = 0.0, 0
        bar = tqdm(range(steps), desc=f"fusion epoch {epoch + 1}/{cfg.epochs}", disable=not progress, leave=False)
        for s in bar:
            idx = perm[s * cfg.batch_size : (s + 1) * cfg.batch_size]
            loss = fusion_loss(cfg, view_subset(source.batch(idx), cfg.min_views, gen), fusion_config, net)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()
            step += 1
            total += float(loss.detach())
            count += 1
            bar.set_postfix(loss=f"{total / count:.4g}")
        bar.close()
        metrics = {"epoch": epoch, "step": step, "loss": total / max(count, 1)}
        val = source.validation_cache(cfg.val_frames)
        if val is not None and len(val):
            metrics.update(validation_mpjpe(val, fusion_config, net, cfg.val_frames, cfg.batch_size))
        metrics["seconds"] = time.time() - t0
        state = {
            "kind": CHECKPOINT_KIND, "mode": cfg.mode, "weight_net": net.state_dict(),
            "fusion_config": config_to_dict(fusion_config), "train_config": config_to_dict(cfg), "seed": cfg.seed,
            "epoch": epoch, "step": step, "metrics": metrics,
        }
        save_atomic(state, run / f"epoch_{epoch:03d}.pt")
        save_atomic(dict(state, optimizer=opt.state_dict(), generator=gen.get_state(), torch_rng=torch.get_rng_state(),
                         modules={k: m.state_dict() for k, m in source.modules.items()}), last)
        save_atomic(state, run / "weight_net.pt")
        if isinstance(source, FinetuneSource):  # loadable by SimpleBaseline.from_checkpoint / --backbone
            save_atomic({"config": source.backbone_config, "model": source.net.state_dict(), "epoch": epoch,
                         "metrics": metrics}, run / "backbone.pt")
        with open(log, "a", newline="") as f:
            csv.writer(f).writerow([metrics.get(k, "") for k in fields])
    write_text_atomic(run / "metrics.json", json.dumps(metrics, indent=1))
    out = {"metrics": metrics, "weight_net": str(run / "weight_net.pt"), "run": str(run)}
    if isinstance(source, FinetuneSource):
        out["backbone"] = str(run / "backbone.pt")
    return out


def train(cfg: FusionTrainConfig, resume: bool = False, progress: bool = True) -> dict:
    """Build (or reuse) the heatmap caches of the train and validation splits, then ``train_from_caches``; with
    ``finetune_backbone``, train backbone and weight net jointly from the images instead."""
    _validate(cfg)
    if cfg.finetune_backbone:
        return train_loop(cfg, FinetuneSource(cfg), resume=resume, progress=progress)
    caches = {}
    for split in (cfg.train_split, cfg.val_split):
        if not split:
            continue
        # The whole validation split is cached (``evaluate`` reuses the folder when given the same cache dir);
        # only its first ``val_frames`` frames are evaluated each epoch.
        folder = cache_folder(cfg.cache.dir, cfg.out, cfg.data, split, cfg.backbone, cfg.cache.flip_test)
        caches[split] = cached_split(cfg.data, split, cfg.backbone, folder, cfg.cache, cfg.pseudo, progress=progress)
    return train_from_caches(cfg, caches[cfg.train_split], caches.get(cfg.val_split), resume=resume,
                             progress=progress)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", help="override out (the run folder) of the config")
    parser.add_argument("--data", help="override data (the dataset folder) of the config")
    parser.add_argument("--backbone", help="override backbone (checkpoint, 'pretrained[:VARIANT]' or 'gt-noisy')")
    parser.add_argument("--mode", choices=MODES, help="override mode (weight net inputs, for the ablation)")
    parser.add_argument("--cache-dir", help="override cache.dir (shared heatmap caches)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def main(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, FusionTrainConfig)
    changes = {k: getattr(args, k) for k in ("out", "data", "backbone", "mode") if getattr(args, k)}
    cfg = replace(cfg, **changes)
    if args.cache_dir:
        cfg = replace(cfg, cache=replace(cfg.cache, dir=args.cache_dir))
    res = train(cfg, resume=args.resume, progress=not args.quiet)
    print(json.dumps(res["metrics"]))
    return 0
