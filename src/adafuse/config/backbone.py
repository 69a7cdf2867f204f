"""Defaults of the 2D backbone (SimpleBaseline) and its training (``adafuse train backbone``).

The defaults are the paper's Occlusion-Person setting (ResNet-50, 256 x 256 crops, 64 x 64 heatmaps, sigma 2,
occluded joints unsupervised, Adam 1e-3 with a step schedule); ``configs/backbone-cpu.toml`` is the small CPU one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adafuse.config.base import Checked, limit
from adafuse.errors import ConfigError


@dataclass(frozen=True)
class ModelConfig(Checked):
    """The network. ``arch = "simplebaseline"``: ResNet ``depth`` with base ``width``, ``num_deconv`` 4x4 stride-2
    deconvolutions of ``deconv_channels``, a 1x1 head to ``num_joints`` heatmaps. ``arch = "fpn"``
    (``adafuse.models.fpn.PoseFPN``): a ``trunk`` (``resnet`` of ``depth`` / ``width``, or ``mobilenet`` of
    ``width``) with a top-down decoder of ``decoder_channels`` to stride 4 (``num_deconv`` is ignored)."""

    arch: str = limit("simplebaseline", choices=("simplebaseline", "fpn"))
    trunk: str = limit("resnet", choices=("resnet", "mobilenet"))
    decoder_channels: int = limit(64, ge=1)
    depth: int = limit(50, choices=(18, 34, 50, 101, 152))
    width: int = limit(64, ge=1)
    deconv_channels: int = limit(256, ge=1)
    num_deconv: int = limit(3, ge=0, le=5)
    num_joints: int = limit(15, ge=1)


@dataclass(frozen=True)
class AugmentConfig(Checked):
    """Crop augmentation: one affine per view (``adafuse.models.crops.random_augmentation``), and the pixel-level
    and box ones of ``adafuse.models.augment`` (0 = off, and then no random draw, so older configs train as before)."""

    scale: float = limit(0.15, ge=0, lt=1)  # scale 1 + N(0,1)*scale, clipped to [1-scale, 1+scale]
    rotation: float = limit(20.0, ge=0)  # degrees: N(0,1)*rotation clipped to +-2*rotation
    rotation_prob: float = limit(0.6, ge=0, le=1)
    shift: float = limit(0.05, ge=0)  # centre shift, uniform, as a fraction of the crop region
    half_body_prob: float = limit(0.0, ge=0, le=1)  # per view: crop around the upper or lower body's joints instead
    color: float = limit(0.0, ge=0, lt=1)  # brightness / contrast / saturation factors in 1 +- color (color_jitter)
    occluder_prob: float = limit(0.0, ge=0, le=1)  # per crop: paste one synthetic occluder (paste_occluders)
    occluder_size: tuple[float, float] = limit((0.15, 0.4), gt=0, le=1)  # its width / height, fractions of the side


@dataclass(frozen=True)
class OptimConfig(Checked):
    """Adam with a step schedule: lr is multiplied by ``lr_factor`` at each epoch in ``lr_steps``."""

    lr: float = limit(1e-3, gt=0)
    lr_steps: tuple[int, ...] = limit((7, 9), ge=0)
    lr_factor: float = limit(0.1, gt=0)
    weight_decay: float = limit(0.0, ge=0)


@dataclass(frozen=True)
class DataConfig(Checked):
    """Where the data is (``adafuse.data.dataset.MultiViewDataset(root, split)``) and how much of it to use."""

    root: str = "runs/data/op-default"
    train_split: str = "train"
    val_split: str = "val"
    max_train_frames: int = limit(0, ge=0)  # 0: all
    max_val_frames: int = limit(200, ge=0)  # 0: all; validation each epoch on the first N frames
    num_workers: int = limit(0, ge=0)  # DataLoader worker processes


@dataclass(frozen=True)
class BackboneConfig(Checked):
    """Everything ``adafuse train backbone`` needs; ``batch`` counts frames (each gives V crops)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    input_size: tuple[int, int] = limit((256, 256), ge=1)  # (width, height) of the crops
    heatmap_size: tuple[int, int] = (64, 64)  # must be input_size / stride (2**(5 - num_deconv); fpn: 4)
    sigma: float = limit(2.0, gt=0)  # target Gaussian sigma in heatmap pixels
    box_padding: float = limit(1.25, gt=0)
    supervise_occluded: bool = False  # the official code gives occluded joints weight 0 on Occlusion-Person
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    epochs: int = limit(10, ge=1)
    batch: int = limit(4, ge=1)
    max_steps_per_epoch: int = limit(0, ge=0)  # 0: a full pass over the training frames
    seed: int = limit(0, ge=0)
    threads: int = limit(0, ge=0)  # torch threads per process; 0: leave torch's default
    decode: str = "taylor"  # heatmap decoding for validation: argmax, quarter, taylor, local
    data: DataConfig = field(default_factory=DataConfig)
    run_dir: str = "runs/backbone"
    init: str = ""  # a checkpoint whose weights of the same names and shapes start a new run (e.g. a trained trunk)

    def __post_init__(self) -> None:
        super().__post_init__()
        stride = 4 if self.model.arch == "fpn" else 2 ** (5 - self.model.num_deconv)
        want = (self.input_size[0] // stride, self.input_size[1] // stride)
        if tuple(self.heatmap_size) != want or self.input_size[0] % stride or self.input_size[1] % stride:
            raise ConfigError(
                f"heatmap_size {tuple(self.heatmap_size)} does not match input_size {tuple(self.input_size)} with "
                f"model {self.model.arch!r} (stride {stride}): expected {want}"
            )
        if self.decode not in ("argmax", "quarter", "taylor", "local"):
            raise ConfigError(f"decode must be argmax, quarter, taylor or local, got {self.decode!r}")
        if self.batch < 1 or self.epochs < 1:
            raise ConfigError(f"batch and epochs must be >= 1, got batch={self.batch}, epochs={self.epochs}")
