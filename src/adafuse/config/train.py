"""Config defaults for training the fusion weight network and for the evaluation (frozen dataclasses).

Load a file with ``adafuse.config.load_config(path, FusionTrainConfig)`` (unknown keys are an error naming them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adafuse.config.fusion import FusionConfig


@dataclass(frozen=True)
class PseudoBackboneConfig:
    """The ``gt-noisy`` pseudo-backbone (NOT a trained network; see ``adafuse.models.pseudo``).

    Amplitudes are heatmap peak values; shifts and jitter are heatmap cells.
    """

    heatmap_size: tuple[int, int] = (64, 64)  # width, height
    sigma: float = 2.0
    padding: float = 1.25
    visible_amp: tuple[float, float] = (0.7, 1.0)
    jitter: float = 0.6
    occluded_shift: tuple[float, float] = (4.0, 14.0)
    occluded_amp: tuple[float, float] = (0.25, 0.95)
    occluded_true_amp: tuple[float, float] = (0.0, 0.3)
    seed: int = 0


@dataclass(frozen=True)
class CacheConfig:
    """Where and how backbone heatmaps are cached (computed once per dataset split and backbone)."""

    dir: str = ""  # empty: <run dir>/cache
    shard_size: int = 64  # frames per shard file
    batch_size: int = 4  # frames per backbone call
    max_frames: int = 0  # 0 = all frames of the split
    flip_test: bool = False  # SimpleBaseline checkpoints: average with the mirrored crops' heatmaps (a 2nd pass;
    # on the synthetic validation set AdaFuse is unchanged and NoFuse worse with it: docs/backbones.md)


@dataclass(frozen=True)
class FusionTrainConfig:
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
    mode: str = "full"  # weight net inputs: "full", "appearance" or "geometry" (sets fusion.weightnet.features)
    loss: str = "mse"  # "mse" (paper) or "robust" (official code)
    target_sigma: float = 2.0  # Gaussian target sigma, heatmap cells (mse loss)
    min_visible_views: int = 3
    # 0: every training batch has all the rig's views; k >= 2: each batch a random subset of k..V of them (seeded),
    # so that the weights are learned for other camera counts too
    min_views: int = 0
    epochs: int = 2  # official stage 2: 2 epochs
    batch_size: int = 8
    lr: float = 1e-4
    weight_decay: float = 0.0
    grad_clip: float = 10.0
    finetune_backbone: bool = False  # joint fine-tuning (backbone BN stays in eval); needs images, no cache
    backbone_lr: float = 1e-5
    max_steps_per_epoch: int = 0  # 0 = one pass over the training cache
    val_frames: int = 100  # frames of the validation cache used for the per-epoch MPJPE (0 = all)
    seed: int = 0
    threads: int = 0  # torch threads (0 = leave torch's default)
    fusion: FusionConfig = field(default_factory=FusionConfig)  # saved with the weight net; evaluate reuses it
    cache: CacheConfig = field(default_factory=CacheConfig)
    pseudo: PseudoBackboneConfig = field(default_factory=PseudoBackboneConfig)


@dataclass(frozen=True)
class EvalConfig:
    """``adafuse evaluate``: every method on the same frames, and the paper's analyses."""

    split: str = "val"
    methods: tuple[str, ...] = ("nofuse", "heuristicfuse", "scorefuse", "ransac", "nofuse_weighted", "adafuse",
                                "pose2sim", "scorefuse+ransac", "adafuse+ransac", "adafuse+exclusion")
    refine: bool = False  # adafuse.engine: refine every method's joints in pixels (EngineConfig.refine)
    swaps: bool = False  # adafuse.engine: undo left/right swaps per view before fusion (EngineConfig.swaps)
    batch_size: int = 8
    max_frames: int = 0  # 0 = all
    ransac_threshold_px: float = 0.0  # image pixels; 0 = pick from ransac_grid_px (official code: 20 px at ~1000 px)
    ransac_grid_px: tuple[float, ...] = (2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 20.0)
    ransac_select_frames: int = 64  # frames used to pick the threshold (lowest RANSAC MPJPE; favours RANSAC)
    view_weights: str = "usable"  # adafuse.engine's view-weight rule: the paper's 0/1 rule (or "confidence")
    pckh_t: float = 0.5
    pckh_head_fraction: float = 0.025  # paper: head length = 2.5% of the box width
    error_groups: int = 6  # paper Fig. 12
    camera_counts: tuple[int, ...] = (3, 4, 5, 6, 7, 8)
    weights_figure_frames: int = 4  # paper Fig. 9
    seed: int = 0
    threads: int = 0
    fusion: FusionConfig = field(default_factory=FusionConfig)  # used only without --fusion (else the net's own)
    cache: CacheConfig = field(default_factory=CacheConfig)
    pseudo: PseudoBackboneConfig = field(default_factory=PseudoBackboneConfig)
