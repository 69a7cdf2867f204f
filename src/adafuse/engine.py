"""The one reconstruction engine: heatmaps + affines + cameras in, 3D joints and everything the reports need out.

``reconstruct(method, heatmaps, affine, cams, ...)`` is the chain "fuse -> 2D joints back to the image -> view
weights -> triangulation" that every user of the numbers calls: ``adafuse evaluate``, the fusion trainer's
validation, ``adafuse infer`` (video, image and keypoint inputs), the demo and the Pose2Sim report. A figure in
docs/ is therefore what a user of ``adafuse infer`` gets with the same heatmaps and settings.

A method is a fusion (``adafuse.fusion.fuse``: nofuse, heuristicfuse, scorefuse, adafuse) followed by a
triangulator (``TRIANGULATORS``: the weighted DLT or RANSAC of ``adafuse.geometry.triangulation``, Pose2Sim's
camera exclusion of ``adafuse.geometry.robust``); ``METHODS`` lists them. Besides the paper's five:

- ``adafuse+ransac``, ``scorefuse+ransac``, ``adafuse+exclusion``: the robust stage after fusion: the fused 2D
  joints go into a consensus estimator, so a confidently wrong view is left out after fusion has done its part;
- ``dlt``: the plain confidence-weighted DLT of the 2D detections (the input keypoints when the engine is given
  them, as ``adafuse infer --keypoints`` does; NoFuse's 2D joints otherwise), what most pipelines do today;
- ``pose2sim``: the same detections and weights with Pose2Sim's camera-exclusion rule.

``EngineConfig.refine`` adds a non-linear refinement in pixels (``adafuse.geometry.refine``) after any of them.

The view-weight rule is an explicit setting (``EngineConfig.view_weights``):

- ``"usable"`` (the paper's rule): every view whose fused heatmap maximum is above the fusion threshold enters the
  DLT with weight 1, the others with 0;
- ``"confidence"``: the same views, each weighted by its fused heatmap maximum (as Pose2Sim weights by likelihood).

A method may fix its own rule (``nofuse_weighted`` is NoFuse's 2D joints with the confidence rule).

Shapes: ``B`` frames (or frames x people), ``V`` views, ``J`` joints of any skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import torch
from torch import Tensor

from adafuse.config.engine import REFINE_LOSSES, VIEW_WEIGHTS, EngineConfig
from adafuse.config.fusion import FusionConfig
from adafuse.data.joints import left_right_pairs
from adafuse.errors import AdafuseError, ShapeError
from adafuse.fusion import FusionOutput, fuse_methods, to_image
from adafuse.geometry.camera import Cameras
from adafuse.geometry.refine import refine_points
from adafuse.geometry.robust import triangulate_exclusion, undo_swaps
from adafuse.geometry.triangulation import Triangulation, triangulate, triangulate_ransac

__all__ = ["Method", "METHODS", "Reconstruction", "reconstruct", "reconstruct_methods", "method_names", "label"]

Triangulator = Callable[[Cameras, Tensor, Tensor, EngineConfig], Triangulation]


def _dlt(cams: Cameras, points: Tensor, weights: Tensor, cfg: EngineConfig) -> Triangulation:
    return triangulate(cams, points, weights)


def _ransac(cams: Cameras, points: Tensor, weights: Tensor, cfg: EngineConfig) -> Triangulation:
    return triangulate_ransac(cams, points, weights, threshold_px=cfg.ransac_threshold_px, seed=cfg.seed)


def _exclusion(cams: Cameras, points: Tensor, weights: Tensor, cfg: EngineConfig) -> Triangulation:
    return triangulate_exclusion(cams, points, weights, threshold_px=cfg.exclusion_threshold_px,
                                 min_views=cfg.exclusion_min_views)


TRIANGULATORS: dict[str, Triangulator] = {"dlt": _dlt, "ransac": _ransac, "exclusion": _exclusion}


@dataclass(frozen=True)
class Method:
    """A 3D method: a fusion, a triangulator, and (optionally) a view-weight rule of its own.

    Attributes:
        name: the name used in configs, on the command line and in reports.
        label: the name in tables.
        fusion: ``adafuse.fusion`` method whose 2D joints are triangulated.
        triangulator: key of ``TRIANGULATORS``.
        view_weights: a rule from ``VIEW_WEIGHTS`` this method always uses, or None (the call's rule).
        paper: the method is one of the paper's five.
        detections: triangulate the input 2D detections when the engine is given them (the fusion's 2D joints
            otherwise); the fusion still decides which views are usable and their confidence.
    """

    name: str
    label: str
    fusion: str
    triangulator: str = "dlt"
    view_weights: str | None = None
    paper: bool = True
    detections: bool = False


METHODS: dict[str, Method] = {m.name: m for m in (
    Method("nofuse", "NoFuse", "nofuse"),
    Method("heuristicfuse", "HeuristicFuse", "heuristicfuse"),
    Method("scorefuse", "ScoreFuse", "scorefuse"),
    Method("ransac", "RANSAC", "nofuse", "ransac"),
    Method("nofuse_weighted", "NoFuse + weighted DLT", "nofuse", view_weights="confidence", paper=False),
    Method("adafuse", "AdaFuse", "adafuse"),
    Method("dlt", "DLT (confidence-weighted)", "nofuse", view_weights="confidence", paper=False, detections=True),
    Method("pose2sim", "Pose2Sim camera exclusion", "nofuse", "exclusion", "confidence", paper=False,
           detections=True),
    Method("scorefuse+ransac", "ScoreFuse + RANSAC", "scorefuse", "ransac", paper=False),
    Method("adafuse+ransac", "AdaFuse + RANSAC", "adafuse", "ransac", paper=False),
    Method("adafuse+exclusion", "AdaFuse + camera exclusion", "adafuse", "exclusion", paper=False),
)}


def method_names() -> list[str]:
    """Every method name, in report order."""
    return list(METHODS)


def label(name: str) -> str:
    """The table label of a method."""
    return get_method(name).label


def get_method(name: str) -> Method:
    """The ``Method`` called ``name``; ``AdafuseError`` naming the choices otherwise."""
    if name not in METHODS:
        raise AdafuseError(f"unknown method {name!r}; choose from {list(METHODS)}")
    return METHODS[name]


@dataclass(frozen=True)
class Reconstruction:
    """What the engine returns for a batch (one method).

    Attributes:
        points: (B, J, 3) float64 world joints (metres), NaN where not ``valid``.
        valid: (B, J) bool, triangulated from at least two views.
        n_views: (B, J) int64 views used.
        used: (B, V, J) bool, the views used in the final fit (RANSAC: its inliers).
        joints_2d: (B, V, J, 2) float64 fused 2D joints in image pixels (what was triangulated).
        confidence: (B, V, J) fused heatmap confidence.
        weights: (B, V, J) fusion weights (ScoreFuse, AdaFuse, HeuristicFuse) or None (NoFuse).
        usable: (B, V, J) bool, views the low-confidence rule and the view mask let through.
        view_weights: (B, V, J) float64 the DLT weights that were used.
        view_rule: the view-weight rule that made ``view_weights``.
        reprojection_error: (B, V, J) pixels between the projected 3D joint and the fused 2D joints.
        reprojection_error_input: (B, V, J) pixels to the input detections (when given), else None.
        fused: the ``FusionOutput`` behind the 2D joints.
        swapped: (B, V, J) bool, joints whose left/right labels were exchanged before fusion (``EngineConfig.swaps``),
            else None.
    """

    points: Tensor
    valid: Tensor
    n_views: Tensor
    used: Tensor
    joints_2d: Tensor
    confidence: Tensor
    weights: Tensor | None
    usable: Tensor
    view_weights: Tensor
    view_rule: str
    reprojection_error: Tensor
    reprojection_error_input: Tensor | None
    fused: FusionOutput
    swapped: Tensor | None = None


def _check(heatmaps: Tensor, affine: Tensor, cams: Cameras, view_mask: Tensor | None,
           detections: Tensor | None) -> Cameras:
    if not isinstance(heatmaps, Tensor) or heatmaps.dim() != 5:
        raise ShapeError(f"heatmaps must have shape (B, V, J, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}")
    B, V, J = heatmaps.shape[:3]
    if not isinstance(affine, Tensor) or tuple(affine.shape) != (B, V, 3, 3):
        raise ShapeError(f"affine must have shape (B, V, 3, 3) = {(B, V, 3, 3)}, got "
                         f"{tuple(getattr(affine, 'shape', ()))}")
    if not isinstance(cams, Cameras) or tuple(cams.shape) not in ((V,), (B, V)):
        raise ShapeError(f"cameras must have shape (V,) = ({V},) or (B, V) = {(B, V)}, got "
                         f"{getattr(cams, 'shape', type(cams).__name__)}")
    if view_mask is not None and tuple(view_mask.shape) != (B, V):
        raise ShapeError(f"view_mask must have shape (B, V) = {(B, V)}, got {tuple(view_mask.shape)}")
    if detections is not None and tuple(detections.shape) != (B, V, J, 2):
        raise ShapeError(f"detections must have shape (B, V, J, 2) = {(B, V, J, 2)}, got {tuple(detections.shape)}")
    return cams if len(cams.shape) == 2 else cams.expand(B, V)


def fuse_all(fusions: Sequence[str], heatmaps: Tensor, affine: Tensor, cams: Cameras,
             fusion_config: FusionConfig | None = None, weight_net: Any = None) -> dict[str, FusionOutput]:
    """Several fusion methods on the same heatmaps (the line-max computed once); no gradients.

    Args:
        fusions: fusion names (``adafuse.fusion.METHODS``).
        heatmaps: (B, V, J, h, w); affine: (B, V, 3, 3) image px -> heatmap px; cams: image cameras (V,) or (B, V).
    """
    cams_b = _check(heatmaps, affine, cams, None, None)
    w, h = heatmaps.shape[-1], heatmaps.shape[-2]
    cams_hm = cams_b.to(dtype=heatmaps.dtype, device=heatmaps.device).transform_image(
        affine.to(heatmaps.dtype), (w, h))
    with torch.no_grad():
        return fuse_methods(sorted(set(fusions)), heatmaps, cams_hm, fusion_config or FusionConfig(), weight_net)


def reconstruct_methods(
    methods: Sequence[str],
    heatmaps: Tensor,
    affine: Tensor,
    cams: Cameras,
    fusion_config: FusionConfig | None = None,
    weight_net: Any = None,
    config: EngineConfig = EngineConfig(),
    view_mask: Tensor | None = None,
    detections: Tensor | None = None,
    fused: dict[str, FusionOutput] | None = None,
    joint_names: Sequence[str] | None = None,
) -> dict[str, Reconstruction]:
    """Several methods on the same heatmaps, sharing the epipolar line-max (see ``reconstruct``).

    Args:
        methods: names from ``METHODS``.
        fused: fusion name -> ``FusionOutput`` already computed for these heatmaps (the rest is computed; all of
            them again when ``config.swaps`` exchanged channels).
        joint_names: (J,) names of the joints (needed by ``config.swaps``).

    Returns:
        method name -> ``Reconstruction``.
    """
    specs = [get_method(m) for m in methods]
    if any(s.fusion == "adafuse" for s in specs) and weight_net is None:
        raise AdafuseError("method 'adafuse' needs a trained weight network (--fusion / --weights CKPT)")
    check_config(config)
    cams_b = _check(heatmaps, affine, cams, view_mask, detections)
    fused = dict(fused or {})
    # one rig for all frames stays (V,): the triangulators broadcast it (and validate V cameras, not B x V)
    cams64 = (cams if len(cams.shape) == 1 else cams_b).to(dtype=torch.float64, device=heatmaps.device)
    swapped = None
    if config.swaps:
        heatmaps, detections, swapped, fused = _undo_swaps(heatmaps, affine, cams64, fusion_config, view_mask,
                                                            detections, fused, joint_names, config)
    todo = sorted({s.fusion for s in specs} - set(fused))
    if todo:
        fused.update(fuse_all(todo, heatmaps, affine, cams_b, fusion_config, weight_net))
    return {s.name: _triangulate(s, fused[s.fusion], affine, cams64, config, view_mask, detections, swapped)
            for s in specs}


def _undo_swaps(heatmaps, affine, cams64, fusion_config, view_mask, detections, fused, joint_names, config):
    """Left/right swaps undone per view before fusion; returns heatmaps, detections, swapped (B, V, J), fused."""
    if joint_names is None or len(joint_names) != heatmaps.shape[2]:
        raise AdafuseError(f"swaps need the names of the {heatmaps.shape[2]} joints (to pair left and right), got "
                           f"{None if joint_names is None else len(joint_names)}")
    pairs = left_right_pairs(joint_names)
    B, V, J = heatmaps.shape[:3]
    if not pairs:
        return heatmaps, detections, torch.zeros(B, V, J, dtype=torch.bool, device=heatmaps.device), fused
    nof = fused.get("nofuse")
    if nof is None:
        nof = fuse_all(["nofuse"], heatmaps, affine, cams64, fusion_config)["nofuse"]
    if detections is not None:
        pts = detections.to(torch.float64)
    else:
        pts = to_image(nof.joints.detach(), affine.to(nof.joints.dtype)).to(torch.float64)
    usable = nof.usable.bool() & torch.isfinite(pts).all(-1)
    if view_mask is not None:
        usable = usable & view_mask.to(usable.device).bool().unsqueeze(-1)
    pt = torch.tensor(pairs, dtype=torch.long, device=heatmaps.device)
    with torch.no_grad():
        _, _, swapped = undo_swaps(cams64, pts, usable.to(torch.float64), pt, config.swap_ratio, config.swap_min_px)
    if not bool(swapped.any()):
        return heatmaps, detections, swapped, fused
    mate = torch.arange(J, device=heatmaps.device)
    mate[pt[:, 0]], mate[pt[:, 1]] = pt[:, 1], pt[:, 0]
    heatmaps = torch.where(swapped[..., None, None], heatmaps[:, :, mate], heatmaps)
    if detections is not None:
        detections = torch.where(swapped.unsqueeze(-1), detections[:, :, mate], detections)
    return heatmaps, detections, swapped, {}  # every fusion again, on the corrected heatmaps


def reconstruct(
    method: str,
    heatmaps: Tensor,
    affine: Tensor,
    cams: Cameras,
    fusion_config: FusionConfig | None = None,
    weight_net: Any = None,
    config: EngineConfig = EngineConfig(),
    view_mask: Tensor | None = None,
    detections: Tensor | None = None,
    fused: FusionOutput | None = None,
    joint_names: Sequence[str] | None = None,
) -> Reconstruction:
    """Fuse the heatmaps of a batch of frames and triangulate their joints.

    Args:
        method: a name from ``METHODS``.
        heatmaps: (B, V, J, h, w) backbone heatmaps (peak ~1 at a confident joint); zeros for a view without
            a person.
        affine: (B, V, 3, 3) image pixels -> heatmap pixels.
        cams: image cameras (V,) or (B, V).
        fusion_config: ``FusionConfig`` (the weight net's own when it has one).
        weight_net: the trained ``WeightNet`` (method adafuse).
        config: ``EngineConfig``: the view-weight rule, RANSAC threshold and seed.
        view_mask: (B, V) bool, False for a view without a person in that frame: its (zero) heatmaps still take
            part in the fusion of the others, but its own fused joints, which only the other views' epipolar lines
            would place, are not triangulated.
        detections: (B, V, J, 2) input 2D detections in image pixels (NaN = none), for the reprojection error
            against them.
        fused: this batch's ``FusionOutput`` of the method's fusion, if already computed.
        joint_names: (J,) joint names, for ``config.swaps`` (left/right pairs by name).

    Returns:
        ``Reconstruction``.
    """
    spec = get_method(method)
    return reconstruct_methods([method], heatmaps, affine, cams, fusion_config, weight_net, config, view_mask,
                               detections, None if fused is None else {spec.fusion: fused}, joint_names)[method]


def check_config(config: EngineConfig) -> None:
    """``AdafuseError`` naming the first ``EngineConfig`` field that cannot work."""
    if config.view_weights not in VIEW_WEIGHTS:
        raise AdafuseError(f"view_weights must be one of {list(VIEW_WEIGHTS)}, got {config.view_weights!r}")
    if config.refine_loss not in REFINE_LOSSES:
        raise AdafuseError(f"refine_loss must be one of {list(REFINE_LOSSES)}, got {config.refine_loss!r}")
    for key in ("refine_scale_px", "exclusion_threshold_px"):  # (RANSAC checks its own threshold)
        if not getattr(config, key) > 0:
            raise AdafuseError(f"{key} must be > 0, got {getattr(config, key)!r}")
    if not (0 < config.swap_ratio <= 1) or config.swap_min_px < 0:
        raise AdafuseError(f"swap_ratio must be in (0, 1] and swap_min_px >= 0, got {config.swap_ratio} and "
                           f"{config.swap_min_px}")
    if config.refine_iterations < 0 or config.exclusion_min_views < 2:
        raise AdafuseError(f"refine_iterations must be >= 0 and exclusion_min_views >= 2, got "
                           f"{config.refine_iterations} and {config.exclusion_min_views}")


def _view_weights(rule: str, usable: Tensor, confidence: Tensor) -> Tensor:
    if rule == "usable":
        return usable.to(torch.float64)
    return torch.where(usable, confidence.to(torch.float64).clamp_min(1e-6), torch.zeros((), dtype=torch.float64))


def _refine(cams64: Cameras, j2d: Tensor, wts: Tensor, tri: Triangulation, cfg: EngineConfig) -> Triangulation:
    """The triangulator's points refined in pixels over the views it used (their DLT weights)."""
    used = tri.inliers.bool() & tri.valid.unsqueeze(-2)
    ref = refine_points(cams64, j2d, wts * used.to(wts.dtype), tri.points.to(torch.float64), loss=cfg.refine_loss,
                        scale_px=cfg.refine_scale_px, iterations=cfg.refine_iterations)
    # a joint the triangulator could not place stays invalid (refine only starts from finite points)
    return ref


def _triangulate(spec: Method, out: FusionOutput, affine: Tensor, cams64: Cameras, cfg: EngineConfig,
                 view_mask: Tensor | None, detections: Tensor | None, swapped: Tensor | None = None
                 ) -> Reconstruction:
    with torch.no_grad():
        j2d = to_image(out.joints.detach(), affine.to(out.joints.dtype)).to(torch.float64)
        if spec.detections and detections is not None:
            j2d = detections.to(torch.float64)
        usable = out.usable.bool() & torch.isfinite(j2d).all(-1)
        if view_mask is not None:
            usable = usable & view_mask.to(usable.device).bool().unsqueeze(-1)
        rule = spec.view_weights or cfg.view_weights
        wts = _view_weights(rule, usable, out.confidence.detach())
        tri = TRIANGULATORS[spec.triangulator](cams64, j2d, wts, cfg)
        if cfg.refine:
            tri = _refine(cams64, j2d, wts, tri, cfg)
        err_in = None
        if detections is not None:
            proj = cams64.project(tri.points.to(torch.float64).unsqueeze(-3).expand(*j2d.shape[:-1], 3))
            err_in = (proj - detections.to(torch.float64)).norm(dim=-1)
    used = tri.inliers.bool() & tri.valid.bool().unsqueeze(-2)
    weights = None if out.weights is None else out.weights.detach()
    return Reconstruction(
        tri.points.to(torch.float64), tri.valid.bool(), tri.n_views, used, j2d, out.confidence.detach(), weights,
        usable, wts, rule, tri.reprojection_error.to(torch.float64), err_in, out, swapped,
    )
