"""Defaults of the epipolar heatmap fusion (``adafuse.fusion``) and of the adaptive weight network."""

from __future__ import annotations

from dataclasses import dataclass, field

from adafuse.config.base import Checked, limit


@dataclass(frozen=True)
class WeightNetConfig(Checked):
    """Sizes of the adaptive weight network (paper Section 4), far smaller than the official 1.02 M-param one.

    Attributes:
        features: "both" (the paper's AdaFuse), "appearance" or "geometry" (the paper's ablations).
        appearance_channels: channels of the two stride-2 convolutions of the appearance branch.
        appearance_dim: size of the appearance embedding (fully connected layer after global average pooling).
        appearance_pool: max-pool factor applied to each joint heatmap before the convolutions (keeps peaks).
        geometry_dim: size of the per-pair geometry embedding (two fully connected layers, mean over pairs).
        geometry_scale_px: Sampson distances (heatmap pixels) enter as ``exp(-d / geometry_scale_px)``.
        hidden: widths of the first two of the three fully connected layers of the head.
    """

    features: str = limit("both", choices=('both', 'appearance', 'geometry'))
    appearance_channels: tuple[int, int] = limit((8, 16), ge=1)
    appearance_dim: int = limit(32, ge=1)
    appearance_pool: int = limit(2, ge=1)
    geometry_dim: int = limit(32, ge=1)
    geometry_scale_px: float = limit(2.0, gt=0)
    hidden: tuple[int, int] = limit((64, 32), ge=1)


@dataclass(frozen=True)
class FusionConfig(Checked):
    """Fusion defaults (official values where the official code has one).

    Attributes:
        lam: lambda of HeuristicFuse (paper Eq. 5; 0.5 "by cross-validation").
        threshold: heatmap maximum at or below which a view's joint is unusable (official 0.01): ScoreFuse/AdaFuse
            give it weight 0, and a decoded heatmap whose maximum is at or below it is flagged ``usable=False``.
        temperature: softmax temperature of the soft-argmax (official 0.05: ``softmax(H / 0.05)``).
        sigma: Gaussian sigma of the heatmaps in heatmap pixels (2 for 64x64 Occlusion-Person, 3 for 96x96 H36M).
        window_sigmas: the soft-argmax keeps a disk of radius ``window_sigmas * sigma`` around the arg-max
            (official 2.5).
        n_lines: lines per view pair in the fast line-max (the pencil of epipolar lines is binned into this many
            lines; more is closer to the reference and slower; see docs/bench-fusion.md for the tolerance).
        cell_min_value: the fast line-max only considers heatmap cells at or above this fraction of their
            view-joint maximum (a line meeting none reads 0 instead of a smaller value).
        max_cells: ... and at most this many (the strongest) cells per view-joint heatmap (bounds the cost on
            noisy heatmaps; with clean sigma-2 Gaussians ~116 cells pass the 1 % rule).
        pair_chunk: view pairs processed at once by the fast line-max (bounds memory with many views).
        exact: use the exact (reference-equal, slower) line-max instead of the binned one.
        backend: the binned line-max's implementation: "auto" (compiled numba kernels for CPU float32 heatmaps
            without gradients, else torch), "torch" or "numba" (same bins up to float32 rounding).
        weightnet: sizes of the adaptive weight network.
    """

    lam: float = limit(0.5, ge=0)
    threshold: float = limit(0.01, ge=0, lt=1)
    temperature: float = limit(0.05, gt=0)
    sigma: float = limit(2.0, gt=0)
    window_sigmas: float = limit(2.5, gt=0)
    n_lines: int = limit(512, ge=1)
    cell_min_value: float = limit(0.01, ge=0, le=1)
    max_cells: int = limit(256, ge=1)
    pair_chunk: int = limit(64, ge=1)
    exact: bool = False
    backend: str = limit("auto", choices=('auto', 'torch', 'numba'))
    weightnet: WeightNetConfig = field(default_factory=WeightNetConfig)
