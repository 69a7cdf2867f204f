"""A hard rig for triangulation: every method of the engine, with and without refinement and swap undoing.

    PYTHONPATH=src python scripts/hard_rig.py --out /tmp/hard-rig [--poses 300] [--seed 0] [--report docs/hard-rig.md]

The rig (generated here; nothing is read but the motion clips of ``adafuse generate`` and the shipped weight net):
6 cameras on a 3-4 m ring (``adafuse.data.generate.rigs.make_rig`` with jitter), focal lengths 800-1,900 px,
three portrait (1080 x 1920) and three landscape (1920 x 1080) images, OpenCV distortion (k1 -0.25..0). 300
independent poses (random clip, time, heading and position; not a sequence) of the 15 ``OCCLUSION_PERSON`` joints.

2D detections: the projections with 1.5 px Gaussian noise and confidences U(0.6, 1); then ~25 % of the joints
confidently wrong (confidence U(0.6, 1)): 40 % of those are left/right swaps (the pair exchanged in that view),
the rest displaced by 30-150 px in a random direction; ~5 % missing. Keypoints mode as ``adafuse infer --keypoints``
runs it: detections rendered as heatmaps (``KeypointHeatmaps``: 64 x 64, sigma 2, boxes from the detections), then
the engine (``adafuse.engine.reconstruct_methods``) with the shipped weight net and the confidence rule.

Reported: MPJPE (mm, over the joints each method triangulates) and the share of joints triangulated, for every
engine method plain, with ``--refine`` (Huber), with ``--swaps`` and with both; the oracle DLT (the clean
detections of the joints that were not corrupted, confidence weights: what a perfect outlier rejection gets) and the
pixel-space optimum on those clean views (the oracle refined with a squared loss); RANSAC on the detections
themselves; the error by the number of uncorrupted views of a joint; the 2D error of the fused joints on uncorrupted
and on wrong views; the engine's refinement on clean detections against scipy.optimize.least_squares' optimum; the
issue's goals, measured. Writes ``results.json`` under ``--out``, the markdown report to ``--report`` and the same
JSON beside it (``docs/hard-rig.json``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from adafuse.config.data import RigConfig
from adafuse.config.engine import EngineConfig
from adafuse.data.generate import motion
from adafuse.data.generate.rigs import RigCameras, make_rig
from adafuse.data.joints import OCCLUSION_PERSON, left_right_pairs
from adafuse.engine import METHODS, reconstruct_methods
from adafuse.fusion.weightnet import load_weight_net, shipped_weight_net
from adafuse.geometry.camera import Cameras
from adafuse.geometry.refine import refine_points
from adafuse.geometry.robust import undo_swaps
from adafuse.geometry.triangulation import triangulate, triangulate_ransac
from adafuse.io.atomic import write_text_atomic
from adafuse.infer.persons import detection_boxes
from adafuse.models.base import Frames
from adafuse.models.keypoints import KeypointHeatmaps

FOCALS = (800.0, 1900.0, 1050.0, 1600.0, 1300.0, 900.0)


def make_cameras(seed: int) -> Cameras:
    rng = np.random.default_rng(seed)
    cfg = RigConfig(name="hard", n_cameras=6, radius=3.5, radius_jitter=0.5, heights=(1.0, 2.2, 1.5),
                    height_jitter=0.3, azimuth_jitter_deg=15.0, target_height=0.9, look_jitter=0.15,
                    distortion=(-0.12, 0.04, 0.0, 0.0, 0.0), distortion_jitter=0.6)
    rig = make_rig(cfg, 1920, rng)
    K, R, t, size = rig.K.copy(), rig.R.copy(), rig.t.copy(), np.zeros((6, 2))
    for v in range(6):
        portrait = v % 2 == 1
        W, H = (1080.0, 1920.0) if portrait else (1920.0, 1080.0)
        if portrait:  # the camera turned by 90 degrees about its axis
            Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
            R[v], t[v] = Rz @ R[v], Rz @ t[v]
        K[v] = [[FOCALS[v], 0.0, (W - 1) / 2 + rng.uniform(-15, 15)], [0.0, FOCALS[v], (H - 1) / 2 + rng.uniform(-15, 15)],
                [0.0, 0.0, 1.0]]
        size[v] = (W, H)
    cams = RigCameras(K, R, t, rig.dist, size, tuple(f"cam{v}" for v in range(6)))
    f = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    return Cameras.create(f(cams.K), f(cams.R), f(cams.t), f(cams.dist), f(cams.size), cams.names)


def make_poses(n: int, seed: int) -> np.ndarray:
    """(n, 15, 3) independent poses: random clip, time, heading and position within 0.8 m of the centre."""
    rng = np.random.default_rng(seed + 1)
    out = []
    for _ in range(n):
        name = motion.CLIP_NAMES[rng.integers(len(motion.CLIP_NAMES))]
        clip = motion.load_clip(name)
        frames = motion.sample_frames(clip, np.array([rng.uniform(0, clip.duration)]))
        pose = motion.forward_kinematics(frames)
        X = pose.joints15()[0]
        X = X - np.array([X[0, 0], X[0, 1], 0.0])  # root over the origin
        X[:, 2] += -motion.clip_floor_offset(name)
        a = rng.uniform(0, 2 * np.pi)
        Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        out.append(X @ Rz.T + np.array([*rng.uniform(-0.8, 0.8, 2), 0.0]))
    return np.stack(out)


def corrupt(cams: Cameras, X: torch.Tensor, seed: int):
    """Detections (B, V, J, 3) x, y, confidence; the clean ones; masks of wrong (B, V, J) and swapped joints."""
    g = torch.Generator().manual_seed(seed + 2)
    B, J = X.shape[:2]
    V = cams.shape[0]
    clean = cams.project(X.unsqueeze(1).expand(B, V, J, 3)) + 1.5 * torch.randn(B, V, J, 2, generator=g,
                                                                                  dtype=torch.float64)
    conf = 0.6 + 0.4 * torch.rand(B, V, J, generator=g, dtype=torch.float64)
    det = clean.clone()
    pairs = left_right_pairs(OCCLUSION_PERSON)
    mate = torch.arange(J)
    for a, b in pairs:
        mate[a], mate[b] = b, a
    # a swap is a pair-level mistake (both joints take each other's place): 12 of the 15 joints have a mate, so a
    # pair swapped with probability 0.125 makes 10 % of all joints swapped = 40 % of the 25 % wrong ones
    first = torch.zeros(J, dtype=torch.bool)
    first[[a for a, _ in pairs]] = True
    swapped = first & (torch.rand(B, V, J, generator=g) < 0.125)
    swapped = swapped | swapped[..., mate]
    det = torch.where(swapped.unsqueeze(-1), clean[..., mate, :], det)
    moved = ~swapped & (torch.rand(B, V, J, generator=g) < 0.15 / 0.9)  # the other 15 % of all joints
    ang = 2 * torch.pi * torch.rand(B, V, J, generator=g, dtype=torch.float64)
    mag = 30 + 120 * torch.rand(B, V, J, generator=g, dtype=torch.float64)
    det = torch.where(moved.unsqueeze(-1), det + torch.stack([mag * ang.cos(), mag * ang.sin()], -1), det)
    missing = torch.rand(B, V, J, generator=g) < 0.05
    det = torch.where(missing.unsqueeze(-1), torch.full_like(det, float("nan")), det)
    conf = torch.where(missing, torch.zeros_like(conf), conf)
    return torch.cat([det, conf.unsqueeze(-1)], -1), clean, (swapped | moved) & ~missing, swapped & ~missing, missing


def refine_on_clean(cams: Cameras, clean: torch.Tensor, X: torch.Tensor, cfg: EngineConfig, n: int = 300) -> dict:
    """Refinement on clean detections (every view, 1.5 px noise): the engine's ``--refine`` (its loss, scale and
    iterations) from the DLT, its squared pixel cost over scipy.optimize.least_squares' optimum on ``n`` joints."""
    from scipy.optimize import least_squares

    V = cams.shape[0]
    obs = clean.permute(1, 0, 2, 3).reshape(V, -1, 2)  # (V, B * J, 2)
    truth = X.reshape(-1, 3)
    dlt = triangulate(cams, obs)
    ref = refine_points(cams, obs, None, dlt.points, loss=cfg.refine_loss, scale_px=cfg.refine_scale_px,
                        iterations=cfg.refine_iterations)
    ratios, ratios_dlt = [], []
    for i in range(min(n, obs.shape[1])):
        def fun(x, o=obs[:, i]):
            return (cams.project(torch.as_tensor(x).view(1, 1, 3).expand(V, 1, 3))[:, 0] - o).flatten().numpy()

        opt = least_squares(fun, dlt.points[i].numpy(), method="lm", xtol=1e-14, ftol=1e-14)
        best = max(float((opt.fun ** 2).sum()), 1e-300)
        ratios.append(float((fun(ref.points[i].numpy()) ** 2).sum()) / best)
        ratios_dlt.append(float((fun(dlt.points[i].numpy()) ** 2).sum()) / best)
    return {"joints": len(ratios), "loss": cfg.refine_loss, "scale_px": cfg.refine_scale_px,
            "iterations": cfg.refine_iterations, "refined_cost_over_optimum_mean": float(np.mean(ratios)),
            "refined_cost_over_optimum_max": float(np.max(ratios)), "dlt_cost_over_optimum_mean": float(np.mean(ratios_dlt)),
            "dlt_mm": mpjpe(dlt.points, truth)[0], "refined_mm": mpjpe(ref.points, truth)[0]}


def goals(r: dict) -> dict:
    """The issue's goals on this rig, measured."""
    ada = [m for m in r["mpjpe_mm"]["plain"] if m.startswith("adafuse")]
    best = min(((r["mpjpe_mm"][v][m], v, m) for v in r["mpjpe_mm"] for m in ada))
    ransac = r["mpjpe_mm"]["plain"]["ransac"]
    return {"best_adafuse_based": {"mm": best[0], "variant": best[1], "method": best[2]},
            "ransac_plain_mm": ransac, "ransac_best_mm": min(r["mpjpe_mm"][v]["ransac"] for v in r["mpjpe_mm"]),
            "best_adafuse_over_ransac_plain": best[0] / ransac,
            "best_adafuse_over_ransac_same_variant": best[0] / r["mpjpe_mm"][best[1]]["ransac"],
            "best_adafuse_over_oracle": best[0] / r["oracle_dlt_mm"],
            "met_adafuse_le_0.6_ransac": best[0] <= 0.6 * ransac,
            "met_adafuse_le_2_oracle": best[0] <= 2 * r["oracle_dlt_mm"],
            "met_refine_within_1_percent": r["refine_on_clean"]["refined_cost_over_optimum_max"] <= 1.01}


def mpjpe(points: torch.Tensor, X: torch.Tensor) -> tuple[float, float]:
    e = (points - X).norm(dim=-1)
    ok = torch.isfinite(e)
    return float(e[ok].mean() * 1000), float(ok.float().mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--poses", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--report", help="markdown report path (e.g. docs/hard-rig.md)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cams = make_cameras(args.seed)
    X = torch.as_tensor(make_poses(args.poses, args.seed))
    kp, clean, wrong, swapped, missing = corrupt(cams, X, args.seed)
    path = shipped_weight_net()
    net, fcfg, _ = load_weight_net(path)
    backbone = KeypointHeatmaps(OCCLUSION_PERSON, (64, 64), 2.0, 1.25)
    names = [m for m in METHODS]
    variants = {"plain": {}, "refine": {"refine": True}, "swaps": {"swaps": True},
                "swaps+refine": {"swaps": True, "refine": True}}
    base_cfg = EngineConfig(view_weights="confidence", ransac_threshold_px=20.0)
    pts = {v: {m: [] for m in names} for v in variants}
    fired = {v: 0 for v in variants}
    right = {v: 0 for v in variants}  # of the joints swapped back, those that were swapped in the detections
    j2d = {"nofuse": [], "adafuse": []}  # 2D joints (swaps undone) of the fusions, for the 2D error table
    for s in range(0, args.poses, args.batch):
        sl = slice(s, s + args.batch)
        k = kp[sl].float()
        box, have = detection_boxes(k.numpy(), cams.size.float())
        hout = backbone.from_frames(Frames(box, keypoints=k))
        for vname, change in variants.items():
            res = reconstruct_methods(names, hout.heatmaps, hout.affine, cams, fcfg, net, replace(base_cfg, **change),
                                      have, kp[sl, ..., :2], joint_names=OCCLUSION_PERSON)
            for m in names:
                pts[vname][m].append(res[m].points)
            if vname == "swaps":
                for m in j2d:
                    j2d[m].append(res[m].joints_2d)
            sw = res[names[0]].swapped
            fired[vname] += 0 if sw is None else int(sw.sum())
            right[vname] += 0 if sw is None else int((sw & swapped[sl]).sum())
    table = {v: {m: mpjpe(torch.cat(pts[v][m]), X) for m in names} for v in variants}
    det, conf = kp[..., :2], kp[..., 2]
    # the detections themselves (no heatmaps): what RANSAC gets without the 64 x 64 rendering
    det_ransac = triangulate_ransac(cams, det, conf, threshold_px=base_cfg.ransac_threshold_px)
    pairs = torch.tensor(left_right_pairs(OCCLUSION_PERSON))
    det_u, conf_u, sw_det = undo_swaps(cams, det, conf, pairs, base_cfg.swap_ratio, base_cfg.swap_min_px)
    det_ransac_u = triangulate_ransac(cams, det_u, conf_u, threshold_px=base_cfg.ransac_threshold_px)
    extra = {"RANSAC on the detections (no heatmaps)": mpjpe(det_ransac.points, X)[0],
             "RANSAC on the detections, swaps undone": mpjpe(det_ransac_u.points, X)[0]}
    # by the number of uncorrupted views a joint has (the rest wrong, swapped or missing)
    n_good = (~wrong & ~missing).sum(1)  # (B, J)
    by_good = {}
    for label_, P in (("RANSAC (swaps)", torch.cat(pts["swaps"]["ransac"])),
                      ("AdaFuse (swaps)", torch.cat(pts["swaps"]["adafuse"])),
                      ("AdaFuse + RANSAC (swaps)", torch.cat(pts["swaps"]["adafuse+ransac"])),
                      ("RANSAC on the detections, swaps undone", det_ransac_u.points)):
        e = (P - X).norm(dim=-1) * 1000
        by_good[label_] = [float(e[(n_good == k) & torch.isfinite(e)].mean()) if bool((n_good == k).any()) else None
                           for k in range(7)]
    share_good = [float((n_good == k).float().mean()) for k in range(7)]
    # 2D error of the fused joints against the true projections, on uncorrupted and on wrong views
    proj = cams.project(X.unsqueeze(1).expand(*det.shape[:-1], 3))
    good2d = ~wrong & ~missing
    err2d = {}
    for m in j2d:
        e = (torch.cat(j2d[m]) - proj).norm(dim=-1)
        err2d[m] = {"uncorrupted_median_px": float(e[good2d].median()), "uncorrupted_p99_px": float(e[good2d].quantile(0.99)),
                    "wrong_median_px": float(e[wrong].median())}
    clean_check = refine_on_clean(cams, clean, X, base_cfg)
    # oracle: the clean detections of the joints that were not corrupted (confidence weights)
    good = ~wrong & ~missing
    w = torch.where(good, kp[..., 2], torch.zeros_like(kp[..., 2]))
    oracle = triangulate(cams, clean, w)
    optimum = refine_points(cams, clean, w, oracle.points, loss="squared", iterations=20)
    result = {
        "poses": args.poses, "views": 6, "focal_px": list(FOCALS), "seed": args.seed,
        "wrong_fraction": float(wrong.float().mean()), "swapped_fraction": float(swapped.float().mean()),
        "missing_fraction": float(missing.float().mean()),
        "swaps_undone": {v: fired[v] for v in variants}, "swapped_joints": int(swapped.sum()),
        "swaps_undone_right": {v: right[v] for v in variants},
        "swaps_undone_on_detections": {"all": int(sw_det.sum()), "right": int((sw_det & swapped).sum())},
        "mpjpe_mm": {v: {m: table[v][m][0] for m in names} for v in variants},
        "triangulated": {v: {m: table[v][m][1] for m in names} for v in variants},
        "oracle_dlt_mm": mpjpe(oracle.points, X)[0], "oracle_pixel_optimum_mm": mpjpe(optimum.points, X)[0],
        "extra_mm": extra, "mpjpe_by_uncorrupted_views_mm": by_good, "share_by_uncorrupted_views": share_good,
        "fused_2d_error": err2d, "refine_on_clean": clean_check,
        "seconds": round(time.perf_counter() - t0, 1), "torch": torch.__version__, "python": platform.python_version(),
    }
    result["goals"] = goals(result)
    write_text_atomic(out / "results.json", json.dumps(result, indent=1))
    if args.report:
        write_text_atomic(Path(args.report), report(result, names))
        write_text_atomic(Path(args.report).with_suffix(".json"), json.dumps(result, indent=1))
    print(json.dumps({k: result[k] for k in ("oracle_dlt_mm", "oracle_pixel_optimum_mm", "seconds")}))


def report(r: dict, names: list[str]) -> str:
    from adafuse.engine import label

    v = list(r["mpjpe_mm"])
    g = r["goals"]
    L = ["# Hard rig: every method, with and without refinement and swap undoing", "",
         "Made by `scripts/hard_rig.py` (the generator; no data is committed), on one CPU thread:", "",
         f"    PYTHONPATH=src python scripts/hard_rig.py --out /tmp/hard-rig --poses {r['poses']} --seed {r['seed']} "
         "--report docs/hard-rig.md", "",
         f"6 cameras, focal lengths {', '.join(str(int(f)) for f in r['focal_px'])} px, three portrait (1080 x 1920) "
         "and three landscape (1920 x 1080) images, OpenCV distortion; "
         f"{r['poses']} independent poses of the 15 Occlusion-Person joints. Detections: 1.5 px noise, confidences "
         f"U(0.6, 1); {r['wrong_fraction']:.1%} of the joints confidently wrong ({r['swapped_fraction']:.1%} left/right "
         f"swaps, the rest 30-150 px off, same confidences), {r['missing_fraction']:.1%} missing. Keypoints mode as "
         "`adafuse infer --keypoints` runs it (detections rendered as 64 x 64 heatmaps), shipped AdaFuse weight net, "
         "confidence view weights, RANSAC threshold 20 px, refinement Huber 10 px.", "",
         f"Oracle DLT (the clean detections of the uncorrupted joints only): **{r['oracle_dlt_mm']:.1f} mm**; the pixel "
         f"optimum on them (oracle refined, squared loss): {r['oracle_pixel_optimum_mm']:.1f} mm.", "",
         "## Goals", "",
         f"- Best AdaFuse-based method <= 0.6 x RANSAC: **{'met' if g['met_adafuse_le_0.6_ransac'] else 'not met'}**. "
         f"Best is `{g['best_adafuse_based']['method']}` with {g['best_adafuse_based']['variant']}: "
         f"{g['best_adafuse_based']['mm']:.1f} mm = {g['best_adafuse_over_ransac_plain']:.2f} x plain RANSAC "
         f"({g['ransac_plain_mm']:.1f} mm), {g['best_adafuse_over_ransac_same_variant']:.2f} x RANSAC with the same "
         "options.",
         f"- ... and <= 2 x the oracle: **{'met' if g['met_adafuse_le_2_oracle'] else 'not met'}** "
         f"({g['best_adafuse_over_oracle']:.1f} x).",
         f"- Refinement within 1 % of the pixel optimum on clean detections: "
         f"**{'met' if g['met_refine_within_1_percent'] else 'not met'}** (see below).", "",
         "## Every method", "",
         f"Left/right swaps undone (`--swaps`): {r['swaps_undone'].get('swaps', 0)} joints, "
         f"{r['swaps_undone_right'].get('swaps', 0)} of them swapped in the detections (of {r['swapped_joints']}), "
         f"{r['swaps_undone'].get('swaps', 0) - r['swaps_undone_right'].get('swaps', 0)} false; on the detections "
         f"themselves {r['swaps_undone_on_detections']['all']} joints, {r['swaps_undone_on_detections']['right']} "
         "right.", "",
         "MPJPE in mm over the joints each method triangulates (share triangulated in brackets when below 100 %):", "",
         "| method | " + " | ".join(v) + " |", "| --- |" + " --- |" * len(v)]
    for m in names:
        cells = []
        for x in v:
            e, share = r["mpjpe_mm"][x][m], r["triangulated"][x][m]
            cells.append(f"{e:.1f}" + (f" ({share:.0%})" if share < 0.995 else ""))
        L.append(f"| {label(m)} (`{m}`) | " + " | ".join(cells) + " |")
    L += ["", "Without the heatmap step (triangulation of the detections themselves, same threshold): "
          + "; ".join(f"{k} {e:.1f} mm" for k, e in r["extra_mm"].items()) + ".", "",
          "## Where the error is", "",
          "Mean error (mm) by how many of the 6 views have the joint uncorrupted (neither wrong, swapped nor missing); "
          "the oracle never sees the others:", "",
          "| uncorrupted views | " + " | ".join(str(k) for k in range(7)) + " |", "| --- |" + " --- |" * 7,
          "| share of joints | " + " | ".join(f"{s:.1%}" for s in r["share_by_uncorrupted_views"]) + " |"]
    for k, row in r["mpjpe_by_uncorrupted_views_mm"].items():
        L.append(f"| {k} | " + " | ".join("-" if e is None else f"{e:.0f}" for e in row) + " |")
    e2 = r["fused_2d_error"]
    L += ["", "2D error of the joints the triangulators get (swaps undone) against the true projections, px:", "",
          "| fusion | uncorrupted views, median | uncorrupted views, 99th percentile | wrong views, median |",
          "| --- | --- | --- | --- |"]
    for m, d in e2.items():
        L.append(f"| {m} | {d['uncorrupted_median_px']:.1f} | {d['uncorrupted_p99_px']:.1f} | {d['wrong_median_px']:.1f} |")
    share = r["share_by_uncorrupted_views"]
    few = sum(share[:3])
    rs = r["mpjpe_by_uncorrupted_views_mm"]["RANSAC (swaps)"]
    mm = r["mpjpe_mm"]
    L += ["", "## Reading", "",
          f"- The error is in the joints with few uncorrupted views: {few:.1%} of the joints have at most 2 of 6. When "
          "the other views are wrong at random, or two swapped views agree with each other, no consensus can tell "
          "which two views are right; on joints with 4, 5 or 6, RANSAC is close to the oracle "
          f"({rs[4]:.1f}, {rs[5]:.1f}, {rs[6]:.1f} mm against {r['oracle_dlt_mm']:.1f}). The oracle never sees a wrong view, so reaching 2 x the "
          "oracle would take a prior beyond multi-view consistency (bone lengths, temporal continuity), which "
          "independent poses do not give.",
          f"- Fusion moves a wrong view's joint to {e2['adafuse']['wrong_median_px']:.1f} px (median) from the truth "
          f"(without fusion: {e2['nofuse']['wrong_median_px']:.1f} px), but it also pulls uncorrupted views (99th "
          f"percentile {e2['adafuse']['uncorrupted_p99_px']:.0f} px against {e2['nofuse']['uncorrupted_p99_px']:.1f} "
          "without fusion). The fused joints of a frame are no longer independent views, so a consensus on them "
          f"(`adafuse+ransac`, {mm['swaps']['adafuse+ransac']:.1f} mm with swaps undone) is worse than a consensus "
          f"on the detections (`ransac`, {mm['swaps']['ransac']:.1f} mm). With confidently wrong detections drawn as "
          "clean heatmaps, a heatmap holds nothing for the weight net to judge; the robust stage after fusion "
          f"still gains over fusion alone (`adafuse` {mm['swaps']['adafuse']:.1f} mm).",
          f"- Undoing swaps helps every method (RANSAC {mm['plain']['ransac']:.1f} -> {mm['swaps']['ransac']:.1f} mm, "
          f"AdaFuse {mm['plain']['adafuse']:.1f} -> {mm['swaps']['adafuse']:.1f}); refinement helps the plain DLTs "
          f"most (NoFuse {mm['swaps']['nofuse']:.1f} -> {mm['swaps+refine']['nofuse']:.1f} mm with swaps undone: "
          "its Huber loss discounts the wrong views the DLT kept).",
          f"- The heatmap step costs RANSAC nothing here: on NoFuse's heatmap joints {mm['swaps']['ransac']:.1f} mm, "
          f"on the detections themselves {r['extra_mm']['RANSAC on the detections, swaps undone']:.1f} mm (swaps "
          "undone)."]
    c = r["refine_on_clean"]
    L += ["", "## Refinement on clean detections", "",
          f"Every view, 1.5 px noise, the engine's `--refine` ({c['loss']}, {c['scale_px']:g} px, {c['iterations']} "
          f"iterations) from the pixel DLT; squared pixel cost over scipy.optimize.least_squares' optimum on "
          f"{c['joints']} joints: mean {c['refined_cost_over_optimum_mean']:.6f}, max "
          f"{c['refined_cost_over_optimum_max']:.6f} (the DLT itself: mean {c['dlt_cost_over_optimum_mean']:.4f}). "
          f"MPJPE {c['dlt_mm']:.2f} mm (DLT) -> {c['refined_mm']:.2f} mm (refined).", "",
          f"Run time {r['seconds']} s on one CPU thread (torch {r['torch']}).", ""]
    return "\n".join(L)


if __name__ == "__main__":
    main()
