"""Defaults of the reconstruction engine (``adafuse.engine``): how views are weighted and triangulated."""

from __future__ import annotations

from dataclasses import dataclass

VIEW_WEIGHTS = ("usable", "confidence")


@dataclass(frozen=True)
class EngineConfig:
    """Settings of ``adafuse.engine.reconstruct``.

    Attributes:
        view_weights: the rule that turns fused 2D joints into DLT weights: ``"usable"`` (the paper's rule: 1 for
            a view whose fused heatmap maximum is above the fusion threshold, else 0) or ``"confidence"`` (those
            views weighted by their fused heatmap maximum, as Pose2Sim weights by likelihood).
        ransac_threshold_px: inlier threshold of the RANSAC triangulator, image pixels.
        seed: RANSAC sampling seed.
    """

    view_weights: str = "usable"
    ransac_threshold_px: float = 20.0
    seed: int = 0
