"""``adafuse train backbone --config FILE [--resume]``: train the SimpleBaseline on a multi-view dataset.

Each frame gives V crops (one per view), each cropped by its person box with a random scale/rotation/shift
augmentation applied as one affine (``adafuse.models.crops``); the targets are Gaussian heatmaps of the 2D ground
truth mapped through the same affine; the loss is the joints MSE with per-joint weights (joint in the image and on
the heatmap, and not occluded unless ``supervise_occluded``). Adam with a step schedule.

The run folder (``run_dir``) holds:

- ``last.pt``: full state (model, optimiser, schedule, history), written atomically after every epoch; ``--resume``
  continues from it, and the resumed run equals an uninterrupted one (per-epoch seeded data order and augmentation);
- ``model.pt``: the weights, config and validation metrics only (what ``SimpleBaseline.from_checkpoint`` loads);
- ``log.csv``: one row per epoch (loss, learning rate, validation PCKh@0.5 on visible / occluded joints, pixel error);
- ``config.toml``: the config the run used; ``metrics.json``: the last validation, per joint.

Several processes (``torchrun --nproc_per_node N -m adafuse.cli train backbone ...``, one or many nodes) train
with DistributedDataParallel (gloo on the CPU, NCCL on GPUs); rank 0 writes the files. ``batch`` is per process.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import torch
import torch.distributed as dist
from torch import Tensor, nn

from adafuse.config.backbone import BackboneConfig
from adafuse.config.base import config_to_dict, load_config
from adafuse.data.dataset import MultiViewDataset
from adafuse.errors import AdafuseError, ShapeError
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.models.augment import color_jitter, half_body_boxes, paste_occluders
from adafuse.models.codec import encode
from adafuse.geometry.conversions import apply_affine
from adafuse.models.crops import crop_boxes, input_to_heatmap, random_augmentation
from adafuse.models.evaluate import PCKhAccumulator, heatmaps_to_image, pckh_hits  # noqa: F401 (re-exported)
from adafuse.models.simplebaseline import build_network
from adafuse.io.atomic import write_text_atomic
from adafuse.io.checkpoint import load, save_atomic

BATCH_KEYS = ("images", "joints_2d", "in_image", "occluded", "box")
# half-body augmentation's halves (joint indices of OCCLUSION_PERSON)
UPPER_BODY = tuple(OCCLUSION_PERSON.index(n) for n in ("belly", "neck", "lshoulder", "lelbow", "lwrist", "rshoulder",
                                                       "relbow", "rwrist"))
LOWER_BODY = tuple(OCCLUSION_PERSON.index(n) for n in ("root", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle"))
LOG_FIELDS = ("epoch", "lr", "train_loss", "steps", "val_pckh_visible", "val_pckh_occluded", "val_pckh_all",
              "val_median_px_visible", "seconds")


# ---- pure functions ----------------------------------------------------------------------------------------------
def joints_mse(pred: Tensor, target: Tensor, weight: Tensor) -> Tensor:
    """Weighted heatmap MSE (SimpleBaseline's JointsMSELoss): ``0.5 * mean((w * (pred - target))^2)``.

    Args:
        pred, target: (N, J, h, w) heatmaps.
        weight: (N, J) per-joint weights (0 = unsupervised).
    """
    if pred.shape != target.shape or tuple(weight.shape) != tuple(pred.shape[:2]):
        raise ShapeError(f"pred {tuple(pred.shape)}, target {tuple(target.shape)} and weight {tuple(weight.shape)} disagree")
    w = weight.to(pred.dtype)[..., None, None]
    return 0.5 * ((pred - target) * w).pow(2).mean()


def batch_targets(cfg: BackboneConfig, batch: dict[str, Tensor], generator: torch.Generator | None, augment: bool):
    """Crops, heatmap targets and weights of one batch.

    Returns:
        crops (N, 3, H, W), target (N, J, h, w), weight (N, J), affine (B, V, 3, 3) image -> heatmap pixels.
    """
    images, boxes, j2d = batch["images"], batch["box"].float(), batch["joints_2d"].float()
    B, V = images.shape[:2]
    if augment:
        a = cfg.augment
        scale, rot, shift = random_augmentation((B, V), a.scale, a.rotation, a.rotation_prob, a.shift, generator)
    else:
        scale = rot = shift = None
    if augment and cfg.augment.half_body_prob > 0:
        valid = batch["in_image"].bool() & ~batch["occluded"].bool()
        boxes = half_body_boxes(j2d, valid, boxes, cfg.augment.half_body_prob, UPPER_BODY, LOWER_BODY, generator)
    crops, A = crop_boxes(images, boxes, cfg.input_size, cfg.box_padding, scale, rot, shift)
    if augment:
        flat = color_jitter(crops.flatten(0, 1), cfg.augment.color, generator)
        flat = paste_occluders(flat, cfg.augment.occluder_prob, tuple(cfg.augment.occluder_size), generator)
        crops = flat.unflatten(0, (B, V))
    A_hm = input_to_heatmap(cfg.input_size, cfg.heatmap_size, A.dtype) @ A
    target, inside = encode(apply_affine(A_hm, j2d), cfg.heatmap_size, cfg.sigma)
    weight = inside & batch["in_image"].bool()
    if not cfg.supervise_occluded:
        weight = weight & ~batch["occluded"].bool()
    return crops.flatten(0, 1), target.flatten(0, 1), weight.flatten(0, 1).float(), A_hm


def init_matching(model: nn.Module, weights: dict[str, Tensor]) -> int:
    """Copy into ``model`` every tensor of ``weights`` whose name and shape match, reading a SimpleBaseline's
    ``backbone.`` prefix as ``trunk.`` (so a trained ``PoseResNet`` starts a ``PoseFPN`` of the same ResNet).

    Returns:
        the number of tensors copied (0 is an error: the checkpoint does not fit the network).
    """
    own = model.state_dict()
    renamed = {("trunk." + k[len("backbone."):] if k.startswith("backbone.") and "trunk." + k[len("backbone."):] in own
                else k): v for k, v in weights.items()}
    fit = {k: v for k, v in renamed.items() if k in own and tuple(own[k].shape) == tuple(v.shape)}
    if not fit:
        raise AdafuseError("init: no weight of the checkpoint matches the network (names and shapes)")
    model.load_state_dict(fit, strict=False)
    return len(fit)


def collate(samples: Sequence[dict[str, Any]]) -> dict[str, Tensor]:
    """Stack the keys training needs from dataset samples (cameras are not needed: crops change 2D only)."""
    return {k: torch.stack([torch.as_tensor(s[k]) for s in samples]) for k in BATCH_KEYS}


# ---- distributed helpers -----------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0


def _setup_distributed() -> _Dist:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available()
    device = torch.device(f"cuda:{local}" if cuda else "cpu")
    if cuda:
        torch.cuda.set_device(device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    rank = dist.get_rank() if world > 1 else 0
    return _Dist(rank, world, local, device)


def _all_sum(x: Tensor, d: _Dist) -> Tensor:
    if d.world > 1:
        x = x.clone()
        dist.all_reduce(x)
    return x


# ---- data ------------------------------------------------------------------------------------------------------
def _open_datasets(cfg: BackboneConfig):
    root = Path(cfg.data.root)
    if not root.exists():
        raise AdafuseError(f"data.root {root} does not exist; generate a dataset first (adafuse generate --help)")
    return MultiViewDataset(str(root), cfg.data.train_split), MultiViewDataset(str(root), cfg.data.val_split)


def _subset(ds, n: int):
    if n <= 0 or n >= len(ds):
        return ds
    idx = torch.linspace(0, len(ds) - 1, n).round().long().unique().tolist()  # spread over all sequences
    return torch.utils.data.Subset(ds, idx)


# ---- validation ------------------------------------------------------------------------------------------------
@torch.no_grad()
def validate(model: nn.Module, loader, cfg: BackboneConfig, d: _Dist, progress: bool = False) -> dict[str, Any]:
    """PCKh@0.5 (head = 2.5% of the box width) of visible and occluded joints, per joint, and pixel errors,
    reduced over all processes."""
    model.eval()
    acc = PCKhAccumulator(cfg.model.num_joints)
    for batch in _bar(loader, "validate", progress and d.main):
        crops, _, _, A_hm = batch_targets(cfg, batch, None, augment=False)
        B, V = A_hm.shape[:2]
        hm = model(crops.to(d.device)).float().cpu()
        pred, _ = heatmaps_to_image(hm.unflatten(0, (B, V)), A_hm, cfg.decode, cfg.sigma)
        acc.add(pred, batch["joints_2d"], batch["box"], batch["in_image"], batch["occluded"])
    if d.world == 1:
        return acc.result()
    counts = _all_sum(acc.counts.to(d.device), d).cpu()
    at = _all_sum(acc.at.to(d.device), d).cpu()
    cat = lambda xs: torch.cat(xs) if xs else torch.zeros(0)  # noqa: E731 (a rank may have no frames)
    return acc.result(counts=counts, errors=_gather(cat(acc.errors), d), errors_occluded=_gather(cat(acc.errors_occluded), d), at=at)


def _gather(x: Tensor, d: _Dist) -> Tensor:
    """Concatenate 1-D tensors of different lengths from all processes."""
    sizes = [torch.zeros(1, dtype=torch.long, device=d.device) for _ in range(d.world)]
    dist.all_gather(sizes, torch.tensor([x.numel()], device=d.device))
    n = int(max(s.item() for s in sizes))
    buf = torch.full((n,), float("nan"), device=d.device)
    buf[: x.numel()] = x.to(d.device)
    out = [torch.empty_like(buf) for _ in range(d.world)]
    dist.all_gather(out, buf)
    y = torch.cat(out).cpu()
    return y[~torch.isnan(y)]


def _bar(it, desc: str, show: bool):
    if not show:
        return it
    from tqdm import tqdm

    return tqdm(it, desc=desc, leave=False, dynamic_ncols=True)


# ---- files -----------------------------------------------------------------------------------------------------
def _write_log(run_dir: Path, history: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_FIELDS, extrasaction="ignore")
    w.writeheader()
    for row in history:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    write_text_atomic(run_dir / "log.csv", buf.getvalue())


def _write_config(run_dir: Path, cfg: BackboneConfig) -> None:
    import tomli_w

    write_text_atomic(run_dir / "config.toml", tomli_w.dumps(config_to_dict(cfg)))


# ---- the loop --------------------------------------------------------------------------------------------------
def train(cfg: BackboneConfig, resume: bool = False, datasets: tuple[Any, Any] | None = None,
          progress: bool = True) -> dict[str, Any]:
    """Train (or resume) a backbone; returns the last epoch's validation metrics.

    Args:
        cfg: the config.
        resume: continue from ``run_dir/last.pt`` (a fresh start when there is none).
        datasets: (train, validation) datasets of ``MultiViewDataset`` samples; default: opened from ``cfg.data``.
        progress: show tqdm bars (rank 0 only).
    """
    d = _setup_distributed()
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    run_dir = Path(cfg.run_dir)
    last = run_dir / "last.pt"
    if last.exists() and not resume:  # every rank checks, so that none is left waiting (run_dir must be shared)
        raise AdafuseError(f"{last} exists: pass --resume to continue that run, or choose another run_dir")
    train_set, val_set = datasets if datasets is not None else _open_datasets(cfg)
    train_set = _subset(train_set, cfg.data.max_train_frames)
    val_set = _subset(val_set, cfg.data.max_val_frames)
    if len(train_set) == 0 or len(val_set) == 0:
        raise AdafuseError(f"empty dataset: {len(train_set)} training and {len(val_set)} validation frames")

    torch.manual_seed(cfg.seed)  # same initial weights on every rank
    model = build_network(cfg).to(d.device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    schedule = torch.optim.lr_scheduler.MultiStepLR(optimizer, list(cfg.optim.lr_steps), cfg.optim.lr_factor)
    history: list[dict[str, Any]] = []
    start = 0
    if resume and last.exists():
        state = load(last)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        schedule.load_state_dict(state["schedule"])
        # the config's schedule wins over the saved one (a run may be shortened or stretched on resume)
        schedule.milestones = Counter(cfg.optim.lr_steps)
        schedule.gamma = cfg.optim.lr_factor
        schedule.base_lrs = [cfg.optim.lr for _ in optimizer.param_groups]
        done = sum(1 for m in cfg.optim.lr_steps if m <= schedule.last_epoch)
        for g in optimizer.param_groups:
            g["lr"] = cfg.optim.lr * cfg.optim.lr_factor**done
        history = list(state["history"])
        start = int(state["epoch"]) + 1
        if d.main:
            print(f"resuming {run_dir}: {start} of {cfg.epochs} epochs done", flush=True)
    elif resume and d.main:
        print(f"no checkpoint in {run_dir}; starting a new run", flush=True)
    if start == 0 and cfg.init:
        n = init_matching(model, load(cfg.init)["model"])
        if d.main:
            print(f"initialised {n} of {len(model.state_dict())} tensors from {cfg.init}", flush=True)
    net = nn.parallel.DistributedDataParallel(model, device_ids=[d.device] if d.device.type == "cuda" else None) if d.world > 1 else model

    val_idx = list(range(d.rank, len(val_set), d.world))
    val_loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(val_set, val_idx), batch_size=cfg.batch, shuffle=False, collate_fn=collate,
        num_workers=cfg.data.num_workers,
    )
    if d.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        _write_config(run_dir, cfg)
    metrics: dict[str, Any] = history[-1]["val"] if history else {}
    for epoch in range(start, cfg.epochs):
        t0 = time.time()
        if d.world > 1:
            sampler = torch.utils.data.DistributedSampler(train_set, d.world, d.rank, shuffle=True, seed=cfg.seed, drop_last=True)
            sampler.set_epoch(epoch)
        else:
            sampler = torch.utils.data.RandomSampler(train_set, generator=torch.Generator().manual_seed(cfg.seed * 1000 + epoch))
        loader = torch.utils.data.DataLoader(train_set, batch_size=cfg.batch, sampler=sampler, collate_fn=collate,
                                             num_workers=cfg.data.num_workers, drop_last=True)
        aug = torch.Generator().manual_seed(cfg.seed * 1_000_003 + epoch * 101 + d.rank)
        steps = len(loader) if cfg.max_steps_per_epoch <= 0 else min(len(loader), cfg.max_steps_per_epoch)
        net.train()
        total, count = torch.zeros((), dtype=torch.float64), 0
        bar = _bar(range(steps), f"epoch {epoch + 1}/{cfg.epochs}", progress and d.main)
        it = iter(loader)
        for _ in bar:
            crops, target, weight, _ = batch_targets(cfg, next(it), aug, augment=True)
            pred = net(crops.to(d.device))
            loss = joints_mse(pred, target.to(d.device), weight.to(d.device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += loss.detach().double().cpu()
            count += 1
            if hasattr(bar, "set_postfix"):
                bar.set_postfix(loss=f"{total.item() / count * 1e3:.4f}e-3")
            elif d.main and count % 50 == 0:  # no bar (logs): a line every 50 steps
                print(f"epoch {epoch + 1} step {count}/{steps} loss {total.item() / count:.4e} "
                      f"({count / (time.time() - t0):.2f} steps/s)", flush=True)
        del it
        lr = optimizer.param_groups[0]["lr"]
        schedule.step()
        train_loss = float(_all_sum(torch.stack([total, torch.tensor(float(count), dtype=torch.float64)]).to(d.device), d).cpu()[0]) / max(count * d.world, 1)
        metrics = validate(model, val_loader, cfg, d, progress)
        row = {"epoch": epoch + 1, "lr": lr, "train_loss": train_loss, "steps": steps,
               "val_pckh_visible": metrics["pckh_visible"], "val_pckh_occluded": metrics["pckh_occluded"],
               "val_pckh_all": metrics["pckh_all"], "val_median_px_visible": metrics["median_px_visible"],
               "seconds": time.time() - t0, "val": metrics}
        history.append(row)
        if d.main:
            weights = {k: v.detach().cpu() for k, v in model.state_dict().items()}
            common = {"config": config_to_dict(cfg), "seed": cfg.seed, "epoch": epoch, "metrics": metrics}
            save_atomic({**common, "model": weights}, run_dir / "model.pt")
            save_atomic({**common, "model": weights, "optimizer": optimizer.state_dict(),
                         "schedule": schedule.state_dict(), "history": history}, last)
            _write_log(run_dir, history)
            write_text_atomic(run_dir / "metrics.json", json.dumps({"epoch": epoch + 1, "seed": cfg.seed, **metrics}, indent=1))
            print(f"epoch {epoch + 1}/{cfg.epochs}: loss {train_loss:.3e}  PCKh@0.5 visible {metrics['pckh_visible']:.3f}"
                  f"  occluded {metrics['pckh_occluded']:.3f}  median {metrics['median_px_visible']:.2f} px"
                  f"  ({row['seconds']:.0f} s)", flush=True)
        if d.world > 1:
            dist.barrier()
    return metrics


# ---- command line ----------------------------------------------------------------------------------------------
def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", help="override run_dir of the config")
    parser.add_argument("--data-root", help="override data.root of the config")
    parser.add_argument("--epochs", type=int, help="override epochs of the config")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")


def main(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, BackboneConfig)
    if getattr(args, "run_dir", None):
        cfg = dataclasses.replace(cfg, run_dir=args.run_dir)
    if getattr(args, "data_root", None):
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, root=args.data_root))
    if getattr(args, "epochs", None):
        cfg = dataclasses.replace(cfg, epochs=args.epochs)
    try:
        train(cfg, resume=args.resume, progress=not getattr(args, "no_progress", False))
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    return 0
