"""One contract for every 3D method: NoFuse, HeuristicFuse, ScoreFuse, RANSAC and AdaFuse.

``run_method(name, batch, ...)`` answers every method with the same ``MethodOutput``, so the evaluation never
special-cases a method:

- nofuse / heuristicfuse / scorefuse / adafuse: ``adafuse.fusion.fuse`` on the heatmaps, soft-argmax joints back
  to image pixels (``adafuse.fusion.to_image``), then DLT triangulation of the views the fusion calls usable
  (weight 1) — the low-confidence rule is applied the same way to every method;
- ransac: NoFuse's 2D joints, triangulated by ``triangulate_ransac`` (its 2D joints are NoFuse's);
- nofuse_weighted (not in the paper): NoFuse's 2D joints, each usable view's DLT rows weighted by its heatmap
  maximum (as Pose2Sim's likelihood-weighted triangulation or the algebraic triangulation of Iskakov et al.): a
  stronger fusion-free baseline, so that the gain of fusing heatmaps is not confused with that of weighting views.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from adafuse.errors import AdafuseError
from adafuse.eval.cache import CachedBatch
from adafuse.fusion import fuse, to_image
from adafuse.geometry.triangulation import triangulate, triangulate_ransac

METHODS: tuple[str, ...] = ("nofuse", "heuristicfuse", "scorefuse", "ransac", "nofuse_weighted", "adafuse")
LABELS = {"nofuse": "NoFuse", "heuristicfuse": "HeuristicFuse", "scorefuse": "ScoreFuse", "ransac": "RANSAC",
          "nofuse_weighted": "NoFuse + weighted DLT", "adafuse": "AdaFuse"}
# Methods that only triangulate another method's 2D joints differently: name -> the fusion whose joints they use.
FUSION_OF = {"ransac": "nofuse", "nofuse_weighted": "nofuse"}


def fusion_of(name: str) -> str:
    """The fusion method whose heatmaps and 2D joints ``name`` uses (itself for the fusion methods)."""
    return FUSION_OF.get(name, name)


@dataclass(frozen=True)
class MethodOutput:
    """What every method returns for a batch.

    Attributes:
        joints_2d: (B, V, J, 2) 2D estimates in image pixels.
        joints_3d: (B, J, 3) world metres.
        valid: (B, J) bool, the 3D joint could be triangulated.
        weights: (B, V, J) fusion weights (AdaFuse, ScoreFuse) or None.
        usable: (B, V, J) bool, the views used for triangulation.
        fused: the ``FusionOutput`` behind the 2D joints (NoFuse's for RANSAC).
    """

    joints_2d: Tensor
    joints_3d: Tensor
    valid: Tensor
    weights: Tensor | None
    usable: Tensor
    fused: Any = None


def fuse_batch(method: str, batch: CachedBatch, fusion_config: Any, weight_net: Any = None) -> Any:
    """``adafuse.fusion.fuse`` on a cached batch (heatmap cameras built from the cached affines)."""
    return fuse(method, batch.heatmaps, batch.heatmap_cameras, fusion_config, weight_net)


def run_method(
    name: str,
    batch: CachedBatch,
    fusion_config: Any,
    weight_net: Any = None,
    ransac_threshold_px: float = 20.0,
    seed: int = 0,
    fused: Any = None,
) -> MethodOutput:
    """Run one method on a batch of cached frames.

    Args:
        name: one of ``METHODS``.
        batch: heatmaps (B, V, J, h, w), affines and cameras (B, V).
        fusion_config: ``adafuse.fusion.FusionConfig``.
        weight_net: the trained ``WeightNet`` (required for adafuse).
        ransac_threshold_px: RANSAC inlier threshold, image pixels.
        seed: RANSAC seed.
        fused: this batch's ``FusionOutput`` of the method's fusion (``fusion_of(name)``) if already computed.

    Returns:
        ``MethodOutput``.
    """
    if name not in METHODS:
        raise AdafuseError(f"unknown method {name!r}; choose from {list(METHODS)}")
    if name == "adafuse" and weight_net is None:
        raise AdafuseError("method 'adafuse' needs a trained weight network (--fusion CKPT)")
    fmethod = fusion_of(name)
    with torch.no_grad():
        out = fused if fused is not None else fuse_batch(fmethod, batch, fusion_config,
                                                          weight_net if name == "adafuse" else None)
        j2d = to_image(out.joints, batch.affine)  # (B, V, J, 2) image px
        usable = out.usable.bool()
        w = usable.to(j2d.dtype)
        if name == "nofuse_weighted":  # NoFuse's confidence is its heatmap maximum, found by the soft-argmax
            w = w * out.confidence.to(j2d.dtype).clamp_min(0)
        if name == "ransac":
            tri = triangulate_ransac(batch.cameras, j2d, w, threshold_px=ransac_threshold_px, seed=seed)
        else:
            tri = triangulate(batch.cameras, j2d, w)
    return MethodOutput(j2d, tri.points, tri.valid.bool(), out.weights, usable, out)
