"""The paper's evaluation on cached heatmaps: every method on the same frames, and the analyses.

- ``evaluate_methods``: NoFuse, HeuristicFuse, ScoreFuse, RANSAC and AdaFuse through the reconstruction engine
  (``adafuse.engine.reconstruct_methods``, the code ``adafuse infer`` runs; view-weight rule
  ``EvalConfig.view_weights``, the paper's 0/1 rule by default), accumulated per frame (``adafuse.eval.accumulate``);
- ``error_groups``: MPJPE of every method in six groups of NoFuse's per-frame error (paper Fig. 12);
- ``camera_sweep``: MPJPE against the number of cameras, nested subsets of views (paper's Panoptic figure);
- ``ablation``: weight networks trained with appearance only / geometry only (paper Table 4);
- ``generalisation``: the weight net of the main rig applied unchanged to other rigs, against nets trained
  on each (paper Table 7);
- ``weight_examples``: learned weights of a few frames, with occlusion labels (paper Fig. 9).

All figures come back as plain JSON-ready dicts (mm and fractions); ``adafuse.eval.report`` renders them.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Iterable, Sequence

import torch
from tqdm import tqdm

from adafuse.config.engine import EngineConfig
from adafuse.config.train import EvalConfig
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError
from adafuse.eval import metrics as M
from adafuse.eval.accumulate import MethodAccumulator
from adafuse.models.cache import FrameCache
from adafuse.engine import METHODS, fuse_all, reconstruct_methods
from adafuse.geometry.camera import Cameras


def engine_config(cfg: EvalConfig) -> EngineConfig:
    """The engine settings of an evaluation (view-weight rule, RANSAC threshold and seed)."""
    return EngineConfig(view_weights=cfg.view_weights, ransac_threshold_px=cfg.ransac_threshold_px, seed=cfg.seed,
                        refine=cfg.refine, swaps=cfg.swaps)


def _uses_ransac(names: Sequence[str]) -> bool:
    return any(METHODS[m].triangulator == "ransac" for m in names if m in METHODS)


def _nan_to_none(x: float) -> float | None:
    return None if x is None or math.isnan(x) else float(x)


def evaluate_methods(
    cache: FrameCache,
    fusion_config: Any,
    weight_net: Any,
    cfg: EvalConfig = EvalConfig(),
    methods: Sequence[str] | None = None,
    views: Sequence[int] | None = None,
    progress: bool = True,
    desc: str = "evaluate",
) -> dict[str, MethodAccumulator]:
    """Run each method on the same frames (the first ``cfg.max_frames`` of the cache, all if 0).

    Args:
        cache: cached heatmaps and ground truth of N frames, V views.
        fusion_config: ``adafuse.fusion.FusionConfig``.
        weight_net: trained weight net for AdaFuse (None: AdaFuse skipped).
        cfg: batch size, RANSAC threshold (0: picked by ``select_ransac_threshold``), PCKh settings.
        methods: subset of ``METHODS`` (default: ``cfg.methods``).
        views: evaluate on these views only (camera-count sweep).

    Returns:
        method name -> accumulator of per-frame results.
    """
    unknown = [m for m in (methods or cfg.methods) if m not in METHODS]
    if unknown:
        raise AdafuseError(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    names = [m for m in (methods or cfg.methods) if not (METHODS[m].fusion == "adafuse" and weight_net is None)]
    if _uses_ransac(names) and cfg.ransac_threshold_px <= 0:
        cfg = replace(cfg, ransac_threshold_px=select_ransac_threshold(cache, fusion_config, cfg, progress)["threshold_px"])
    ecfg = engine_config(cfg)
    accs = {m: MethodAccumulator(cfg.pckh_t, cfg.pckh_head_fraction) for m in names}
    n = len(cache) if cfg.max_frames <= 0 else min(cfg.max_frames, len(cache))
    bar = tqdm(total=n, desc=desc, unit="frame", disable=not progress, leave=False)
    for batch in cache.iter_batches(cfg.batch_size, n):
        if views is not None:
            batch = batch.views(views)
        # every method of this batch in one engine call (the epipolar line-max is shared)
        outs = reconstruct_methods(names, batch.heatmaps, batch.affine, batch.cameras, fusion_config, weight_net,
                                   ecfg, joint_names=OCCLUSION_PERSON)
        for m in names:
            accs[m].add(batch, outs[m])
        bar.update(int(batch.index.numel()))
    bar.close()
    return accs


def summarise(accs: dict[str, MethodAccumulator], joint_names: tuple[str, ...] = OCCLUSION_PERSON) -> dict[str, dict]:
    """Per-method summaries, plus ``mpjpe_common_mm``: MPJPE over the joints every method could triangulate."""
    out = {m: a.summary(joint_names) for m, a in accs.items()}
    if accs:
        common = torch.stack([a.get("valid") for a in accs.values()]).all(0)
        for m, a in accs.items():
            out[m]["mpjpe_common_mm"] = _nan_to_none(float(M.masked_mean(a.get("err"), common) * 1000))
    return out


def error_groups(accs: dict[str, MethodAccumulator], n_groups: int = 6, reference: str = "nofuse") -> dict:
    """MPJPE of every method in ``n_groups`` equally filled groups of the reference's per-frame MPJPE (Fig. 12)."""
    if reference not in accs:
        raise AdafuseError(f"error groups need the reference method {reference!r} to be evaluated")
    ref = accs[reference].frame_mpjpe()
    edges = M.error_group_edges(ref, n_groups)
    names = list(accs)
    vals = torch.stack([accs[m].frame_mpjpe() for m in names])
    mean, count = M.group_by_reference(ref, vals, edges.to(ref.dtype))
    return {
        "reference": reference,
        "edges_mm": [_nan_to_none(float(e) * 1000) for e in edges],
        "frames": [int(c) for c in count],
        "mpjpe_mm": {m: [_nan_to_none(float(v) * 1000) for v in mean[i]] for i, m in enumerate(names)},
    }


def camera_order(cams: Cameras) -> list[int]:
    """A nested order of views that spreads cameras out: start at view 0, then repeatedly add the camera whose
    centre is farthest from those already chosen (so each prefix is a spread-out sub-rig).

    Args:
        cams: cameras of shape (V,).
    """
    C = cams.centers().double()
    V = C.shape[0]
    order = [0]
    dmin = (C - C[0]).norm(dim=-1)
    for _ in range(V - 1):
        dmin[order] = -1
        nxt = int(dmin.argmax())
        order.append(nxt)
        dmin = torch.minimum(dmin, (C - C[nxt]).norm(dim=-1))
    return order


def camera_sweep(
    cache: FrameCache, fusion_config: Any, weight_net: Any, cfg: EvalConfig = EvalConfig(),
    methods: Sequence[str] | None = None, progress: bool = True, all_views: dict[str, dict] | None = None,
) -> dict:
    """MPJPE of each method against the number of cameras (nested subsets from ``camera_order``); ``all_views``
    (method summaries with every view, on the same frames) is reused for the full count."""
    first = cache.batch([0]).cameras[0]
    order = camera_order(first)
    counts = [k for k in cfg.camera_counts if 2 <= k <= cache.num_views]
    res: dict[str, Any] = {"views": counts, "order": order, "mpjpe_mm": {}, "pckh_occluded": {}}
    for k in counts:
        if all_views is not None and k == cache.num_views:
            for m, v in all_views.items():
                res["mpjpe_mm"].setdefault(m, []).append(v["mpjpe_mm"])
                res["pckh_occluded"].setdefault(m, []).append(v["pckh_occluded"])
            continue
        accs = evaluate_methods(cache, fusion_config, weight_net, cfg, methods, views=order[:k], progress=progress,
                                desc=f"{k} cameras")
        for m, a in accs.items():
            s = a.summary()
            res["mpjpe_mm"].setdefault(m, []).append(s["mpjpe_mm"])
            res["pckh_occluded"].setdefault(m, []).append(s["pckh_occluded"])
    return res


def ablation(cache: FrameCache, fusion_config: Any, nets: dict[str, Any], cfg: EvalConfig = EvalConfig(),
             progress: bool = True, known: dict[str, dict] | None = None) -> dict:
    """AdaFuse MPJPE with weight nets of each input mode ("full", "appearance", "geometry"); missing nets are
    reported as not run; ``known`` holds summaries already computed on the same frames (e.g. "full")."""
    res: dict[str, Any] = {}
    for mode in ("full", "appearance", "geometry"):
        net = nets.get(mode)
        if net is None:
            res[mode] = None
            continue
        if known and mode in known:
            res[mode] = {"mpjpe_mm": known[mode]["mpjpe_mm"], "pckh_occluded": known[mode]["pckh_occluded"]}
            continue
        s = evaluate_methods(cache, fusion_config, net, cfg, ["adafuse"], progress=progress,
                             desc=f"ablation {mode}")["adafuse"].summary()
        res[mode] = {"mpjpe_mm": s["mpjpe_mm"], "pckh_occluded": s["pckh_occluded"]}
    return res


def generalisation(
    rigs: Iterable[tuple[str, FrameCache, Any, Any]], main_net: Any, cfg: EvalConfig = EvalConfig(),
    progress: bool = True,
) -> dict:
    """The main rig's weight net applied unchanged to other rigs, against a net trained on each rig (Table 7).

    Args:
        rigs: (name, cache, fusion_config, net trained on that rig or None) per other rig.
        main_net: the weight net trained on the main (``occlusion-person``) rig.
    """
    res: dict[str, Any] = {}
    for name, cache, fcfg, own in rigs:
        base = evaluate_methods(cache, fcfg, main_net, cfg, ["nofuse", "scorefuse", "adafuse"], progress=progress,
                                desc=f"{name} transferred")
        transfer = base["adafuse"].summary()
        entry = {
            "views": cache.num_views, "frames": transfer["frames"],
            "nofuse_mm": base["nofuse"].summary()["mpjpe_mm"],
            "scorefuse_mm": base["scorefuse"].summary()["mpjpe_mm"],
            "adafuse_transferred_mm": transfer["mpjpe_mm"],
            "adafuse_trained_here_mm": None,
        }
        if own is not None:
            entry["adafuse_trained_here_mm"] = evaluate_methods(
                cache, fcfg, own, cfg, ["adafuse"], progress=progress, desc=f"{name} trained here"
            )["adafuse"].summary()["mpjpe_mm"]
        res[name] = entry
    return res


def weight_examples(cache: FrameCache, fusion_config: Any, weight_net: Any, n_frames: int = 4,
                    joint_names: tuple[str, ...] = OCCLUSION_PERSON) -> list[dict]:
    """Learned weights of a few frames for the figure (paper Fig. 9): for each chosen frame, the joint occluded
    in the most views (ties: the first), its weight and occlusion flag in every view.

    Frames are taken where some joint is occluded in at least one view, in cache order.
    """
    occ_any = (cache.data["occluded"] & cache.data["in_image"]).any(1).any(1)
    idx = torch.nonzero(occ_any).flatten()[:n_frames]
    if idx.numel() == 0:
        idx = torch.arange(min(n_frames, len(cache)))
    batch = cache.batch(idx)
    out = fuse_all(["adafuse"], batch.heatmaps, batch.affine, batch.cameras, fusion_config, weight_net)["adafuse"]
    w = out.weights  # (B, V, J)
    occ = batch.occluded & batch.in_image
    res = []
    for b in range(len(idx)):
        j = int(occ[b].sum(0).argmax())
        res.append({
            "frame": int(cache.data["frame"][idx[b]]),
            "joint": joint_names[j] if j < len(joint_names) else str(j),
            "weights": [float(x) for x in w[b, :, j]],
            "occluded": [bool(x) for x in occ[b, :, j]],
            "in_image": [bool(x) for x in batch.in_image[b, :, j]],
        })
    return res


def select_ransac_threshold(cache: FrameCache, fusion_config: Any, cfg: EvalConfig, progress: bool = True) -> dict:
    """The RANSAC inlier threshold with the lowest RANSAC MPJPE on the first ``cfg.ransac_select_frames`` frames.

    The paper sets it "by cross validation"; picking it on evaluated frames favours the RANSAC baseline, never
    AdaFuse. Returns {"threshold_px", "grid_px", "mpjpe_mm"} (the grid's MPJPE values).
    """
    if cfg.ransac_threshold_px > 0:
        return {"threshold_px": cfg.ransac_threshold_px, "grid_px": None, "mpjpe_mm": None}
    n = cfg.ransac_select_frames if cfg.max_frames <= 0 else min(cfg.ransac_select_frames, cfg.max_frames)
    accs = [MethodAccumulator(cfg.pckh_t, cfg.pckh_head_fraction) for _ in cfg.ransac_grid_px]
    for batch in cache.iter_batches(cfg.batch_size, n):
        fused = fuse_all(["nofuse"], batch.heatmaps, batch.affine, batch.cameras, fusion_config)
        for acc, thr in zip(accs, cfg.ransac_grid_px):  # NoFuse once, RANSAC at every threshold
            ecfg = replace(engine_config(cfg), ransac_threshold_px=thr)
            acc.add(batch, reconstruct_methods(["ransac"], batch.heatmaps, batch.affine, batch.cameras, fusion_config,
                                               None, ecfg, fused=fused, joint_names=OCCLUSION_PERSON)["ransac"])
    scores = [a.summary()["mpjpe_mm"] for a in accs]
    finite = [(s, t) for s, t in zip(scores, cfg.ransac_grid_px) if s is not None]
    best = min(finite)[1] if finite else cfg.ransac_grid_px[0]
    return {"threshold_px": best, "grid_px": list(cfg.ransac_grid_px), "mpjpe_mm": scores}


def run_evaluation(
    cache: FrameCache,
    fusion_config: Any,
    nets: dict[str, Any],
    cfg: EvalConfig = EvalConfig(),
    rigs: Sequence[tuple[str, FrameCache, Any, Any]] = (),
    sweep: bool = True,
    progress: bool = True,
) -> dict:
    """Everything the report shows, as one JSON-ready dict.

    Args:
        cache: the main validation cache.
        fusion_config: ``FusionConfig`` shared by every method.
        nets: weight nets by input mode: "full" (AdaFuse), optionally "appearance" and "geometry" (ablation).
        cfg: evaluation settings.
        rigs: other rigs for the generalisation table (see ``generalisation``).
        sweep: run the camera-count sweep.

    Returns:
        {"methods": {name: summary}, "error_groups", "camera_sweep", "ablation", "generalisation",
        "weight_examples", "settings"}.
    """
    main = nets.get("full")
    ransac = select_ransac_threshold(cache, fusion_config, cfg, progress) if _uses_ransac(cfg.methods) else None
    if ransac is not None:
        cfg = replace(cfg, ransac_threshold_px=ransac["threshold_px"])
    accs = evaluate_methods(cache, fusion_config, main, cfg, progress=progress)
    res: dict[str, Any] = {"methods": summarise(accs)}
    res["error_groups"] = error_groups(accs, cfg.error_groups) if "nofuse" in accs else None
    res["camera_sweep"] = (camera_sweep(cache, fusion_config, main, cfg, progress=progress, all_views=res["methods"])
                           if sweep else None)
    res["ablation"] = (ablation(cache, fusion_config, nets, cfg, progress, known={"full": res["methods"]["adafuse"]})
                       if main is not None else None)
    res["generalisation"] = generalisation(rigs, main, cfg, progress) if (rigs and main is not None) else None
    res["weight_examples"] = (
        weight_examples(cache, fusion_config, main, cfg.weights_figure_frames) if main is not None else []
    )
    res["settings"] = {
        "frames": len(next(iter(accs.values()))) if accs else 0,
        "views": cache.num_views, "joints": cache.num_joints,
        "backbone": cache.meta.get("backbone"), "data": cache.meta.get("data"), "split": cache.meta.get("split"),
        "ransac_threshold_px": cfg.ransac_threshold_px, "ransac_selection": ransac, "pckh_t": cfg.pckh_t,
        "pckh_head_fraction": cfg.pckh_head_fraction, "seed": cfg.seed, "view_weights": cfg.view_weights,
        "mpjpe": "protocol 1 (no alignment), mean over valid joints (in >= 2 images and triangulated); "
                 "mpjpe_masked_as_zero_mm is the official code's figure (invalid joints count as 0)",
    }
    return res
