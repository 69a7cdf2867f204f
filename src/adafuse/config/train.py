"""Config defaults for training the fusion weight network and for the evaluation (frozen dataclasses).

Load a file with ``adafuse.config.load_config(path, FusionTrainConfig)`` (unknown keys are an error naming them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adafuse.config.base import Checked, check_order, limit
from adafuse.config.engine import VIEW_WEIGHTS
from adafuse.config.fusion import FusionConfig
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import ConfigError


@dataclass(frozen=True)
class PseudoBackboneConfig(Checked):
    """The ``gt-noisy`` pseudo-backbone (NOT a trained network; see ``adafuse.models.pseudo``).

    Amplitudes are heatmap peak values; shifts and jitter are heatmap cells.
    """

    heatmap_size: tuple[int, int] = limit((64, 64), ge=1)  # width, height
    sigma: float = limit(2.0, gt=0)
    padding: float = limit(1.25, gt=0)
    visible_amp: tuple[float, float] = limit((0.7, 1.0), ge=0)
    jitter: float = limit(0.6, ge=0)
    occluded_shift: tuple[float, float] = limit((4.0, 14.0), ge=0)
    occluded_amp: tuple[float, float] = limit((0.25, 0.95), ge=0)
    occluded_true_amp: tuple[float, float] = limit((0.0, 0.3), ge=0)
    seed: int = limit(0, ge=0)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_order(self, "visible_amp", "occluded_shift", "occluded_amp", "occluded_true_amp")


@dataclass(frozen=True)
class CacheConfig(Checked):
    """Where and how backbone heatmaps are cached (computed once per dataset split and backbone)."""

    dir: str = ""  # empty: <run dir>/cache
    shard_size: int = limit(64, ge=1)  # frames per shard file
    batch_size: int = limit(4, ge=1)  # frames per backbone call
    max_frames: int = limit(0, ge=0)  # 0 = all frames of the split
    flip_test: bool = False  # SimpleBaseline checkpoints: average with the mirrored crops' heatmaps (a 2nd pass;
    # on the synthetic validation set AdaFuse is unchanged and NoFuse worse with it: docs/backbones.md)


@dataclass(frozen=True)
class FusionTrainConfig(Checked):
    """``adafuse train fusion``: the weight network trained end to end through the AdaFuse fusion.

    No supervision on the weights: the loss is on the fused heatmaps (``loss = "mse"``, the paper: MSE between
    each fused heatmap divided by its maximum and a Gaussian at the true projection) or on their soft-argmax
    (``loss = "robust"``, the official code: x = |dx| + |dy| heatmap px, 0.8 (1 - (1 + x^2/768)^-5) * 1000).
    A joint counts when it is visible in at least ``min_visible_views`` views; then every view where it is in
    the image contributes (occluded views too: that is where fusion must help).
    """

    data: str = "data/synthetic"
    train_split: str = "train"
    val_split: str = "val"
    backbone: str = "gt-noisy"  # a backbone checkpoint, or "gt-noisy" (pseudo-backbone, for tests/smoke runs)
    out: str = "runs/fusion"
    # weight net inputs: "full", "appearance" or "geometry" (sets fusion.weightnet.features)
    mode: str = limit("full", choices=("full", "appearance", "geometry"))
    loss: str = limit("mse", choices=('mse', 'robust'))  # "mse" (paper) or "robust" (official code)
    target_sigma: float = limit(2.0, gt=0)  # Gaussian target sigma, heatmap cells (mse loss)
    min_visible_views: int = limit(3, ge=1)
    # joints whose loss trains the net (empty: all). The net is shared over joints, so one trained on some joints
    # applies to the others: docs/any-skeleton.md measures it on joints it never saw
    train_joints: tuple[str, ...] = limit((), choices=OCCLUSION_PERSON)
    # 0: every training batch has all the rig's views; k >= 2: each batch a random subset of k..V of them (seeded),
    # so that the weights are learned for other camera counts too
    min_views: int = limit(0, ge=0)
    epochs: int = limit(2, ge=1)  # official stage 2: 2 epochs
    batch_size: int = limit(8, ge=1)
    lr: float = limit(1e-4, gt=0)
    weight_decay: float = limit(0.0, ge=0)
    grad_clip: float = limit(10.0, ge=0)
    finetune_backbone: bool = False  # joint fine-tuning (backbone BN stays in eval); needs images, no cache
    backbone_lr: float = limit(1e-5, gt=0)
    max_steps_per_epoch: int = limit(0, ge=0)  # 0 = one pass over the training cache
    val_frames: int = limit(100, ge=0)  # frames of the validation cache used for the per-epoch MPJPE (0 = all)
    seed: int = limit(0, ge=0)
    threads: int = limit(0, ge=0)  # torch threads (0 = leave torch's default)
    fusion: FusionConfig = field(default_factory=FusionConfig)  # saved with the weight net; evaluate reuses it
    cache: CacheConfig = field(default_factory=CacheConfig)
    pseudo: PseudoBackboneConfig = field(default_factory=PseudoBackboneConfig)


@dataclass(frozen=True)
class EvalConfig(Checked):
    """``adafuse evaluate``: every method on the same frames, and the paper's analyses."""

    split: str = "val"
    methods: tuple[str, ...] = ("nofuse", "heuristicfuse", "scorefuse", "ransac", "nofuse_weighted", "adafuse",
                                "pose2sim", "scorefuse+ransac", "adafuse+ransac", "adafuse+exclusion")
    refine: bool = False  # adafuse.engine: refine every method's joints in pixels (EngineConfig.refine)
    swaps: bool = False  # adafuse.engine: undo left/right swaps per view before fusion (EngineConfig.swaps)
    batch_size: int = limit(8, ge=1)
    max_frames: int = limit(0, ge=0)  # 0 = all
    # image pixels; 0 = pick from ransac_grid_px (official code: 20 px at ~1000 px)
    ransac_threshold_px: float = limit(0.0, ge=0)
    ransac_grid_px: tuple[float, ...] = limit((2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 20.0), gt=0)
    # frames used to pick the threshold (lowest RANSAC MPJPE; favours RANSAC)
    ransac_select_frames: int = limit(64, ge=1)
    # adafuse.engine's view-weight rule: the paper's 0/1 rule (or "confidence")
    view_weights: str = limit("usable", choices=VIEW_WEIGHTS)
    pckh_t: float = limit(0.5, gt=0)
    pckh_head_fraction: float = limit(0.025, gt=0)  # paper: head length = 2.5% of the box width
    error_groups: int = limit(6, ge=1)  # paper Fig. 12
    camera_counts: tuple[int, ...] = limit((3, 4, 5, 6, 7, 8), ge=2)
    weights_figure_frames: int = limit(4, ge=0)  # paper Fig. 9
    seed: int = limit(0, ge=0)
    threads: int = limit(0, ge=0)
    fusion: FusionConfig = field(default_factory=FusionConfig)  # used only without --fusion (else the net's own)
    cache: CacheConfig = field(default_factory=CacheConfig)
    pseudo: PseudoBackboneConfig = field(default_factory=PseudoBackboneConfig)


def check_views(cfg: FusionTrainConfig, n_views: int) -> None:
    """Rules of ``FusionTrainConfig`` that need the dataset's number of views (call before building the cache).

    ``min_visible_views`` above the views available leaves no joint to learn from (the loss is 0.0 and a useless
    weight net is written); ``min_views`` (0 or 2..V) likewise.
    """
    if cfg.min_visible_views > n_views:
        raise ConfigError(f"min_visible_views = {cfg.min_visible_views} but the dataset has {n_views} views; "
                          f"use 1..{n_views}")
    if cfg.min_views == 1 or cfg.min_views > n_views:
        raise ConfigError(f"min_views must be 0 (all views) or 2..{n_views}, got {cfg.min_views}")
