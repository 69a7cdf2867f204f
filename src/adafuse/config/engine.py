"""Defaults of the reconstruction engine (``adafuse.engine``): how views are weighted and triangulated."""

from __future__ import annotations

from dataclasses import dataclass

from adafuse.config.base import Checked, limit

VIEW_WEIGHTS = ("usable", "confidence")
REFINE_LOSSES = ("squared", "huber", "cauchy")


@dataclass(frozen=True)
class EngineConfig(Checked):
    """Settings of ``adafuse.engine.reconstruct``.

    Attributes:
        view_weights: the rule that turns fused 2D joints into DLT weights: ``"usable"`` (the paper's rule: 1 for
            a view whose fused heatmap maximum is above the fusion threshold, else 0) or ``"confidence"`` (those
            views weighted by their fused heatmap maximum, as Pose2Sim weights by likelihood).
        ransac_threshold_px: inlier threshold of the RANSAC triangulator, image pixels.
        seed: RANSAC sampling seed.
        refine: after any triangulator, refine each joint by minimising its reprojection error in pixels through
            the distortion model (``adafuse.geometry.refine``), over the views the triangulator used, with their
            DLT weights; off by default (docs/hard-rig.md has where it helps).
        refine_loss: ``"squared"``, ``"huber"`` or ``"cauchy"`` of each view's pixel distance.
        refine_scale_px: the robust loss's scale, image pixels.
        refine_iterations: at most this many Levenberg-Marquardt iterations.
        exclusion_threshold_px: Pose2Sim's ``error_threshold_triangulation`` for the camera-exclusion triangulator
            (mean reprojection error of the views kept, image pixels).
        exclusion_min_views: Pose2Sim's ``min_cameras_for_triangulation``.
        swaps: before fusion, undo left/right swaps per view (``adafuse.geometry.robust.undo_swaps`` on the input
            detections, or NoFuse's 2D joints): the heatmap channels of a view's swapped pair are exchanged. Needs
            the joint names (pairs by name: left_*/right_*, l*/r*, L*/R*).
        swap_ratio: a view's pair is swapped when the exchanged labels fit the other views this much better.
        swap_min_px: ... and the kept labels are off by more than this many pixels.
    """

    view_weights: str = limit("usable", choices=VIEW_WEIGHTS)
    ransac_threshold_px: float = limit(20.0, ge=0)  # 0: evaluate picks one (triangulate_ransac needs > 0)
    seed: int = limit(0, ge=0)
    refine: bool = False
    refine_loss: str = limit("huber", choices=REFINE_LOSSES)
    refine_scale_px: float = limit(10.0, gt=0)
    refine_iterations: int = limit(10, ge=1)
    exclusion_threshold_px: float = limit(15.0, gt=0)
    exclusion_min_views: int = limit(2, ge=2)
    swaps: bool = False
    swap_ratio: float = limit(0.5, gt=0, le=1)
    swap_min_px: float = limit(10.0, ge=0)
