"""The Pose2Sim demo report: every method on Pose2Sim's real 4-camera demo, compared with Pose2Sim's own output.

Run (after ``adafuse models fetch pose2sim-demo``)::

    python -m adafuse.infer.pose2sim_report --out runs/pose2sim [--videos scorefuse] [--json]

It runs ``adafuse infer`` in keypoints mode (the demo's OpenPose BODY_25B JSON and Qualisys calibration) with each
method, and compares the 3D joints with ``reference/Balancing_for_IK.trc`` (Pose2Sim 0.4.15's own triangulation of
the same detections, Y-up, 6 Hz Butterworth-filtered). Besides our methods it triangulates the detections directly:

- ``direct-dlt``: one confidence-weighted DLT of all cameras with a detection above 0.3 (no heatmaps, no fusion);
- ``pose2sim-rule``: the same with Pose2Sim's camera exclusion as its documentation describes it: when the mean
  reprojection error of a joint exceeds 15 px, the subsets with one camera fewer are tried, then two fewer, and the
  best subset under the threshold is kept; a joint with no subset under it (at least 2 cameras) is missing in that
  frame, and gaps up to 10 frames are then filled by a cubic spline (Pose2Sim 0.4.15's code and demo Config.toml).

Pose2Sim joints compared: the 12 limb joints and the neck are the same BODY_25B keypoints; our root is the mean of
Pose2Sim's RHip and LHip (the same mapping as from the detections). Belly has no counterpart.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from adafuse.data.joints import OCCLUSION_PERSON

P2S_NAMES = {
    "rhip": "RHip", "rknee": "RKnee", "rankle": "RAnkle", "lhip": "LHip", "lknee": "LKnee", "lankle": "LAnkle",
    "neck": "Neck", "lshoulder": "LShoulder", "lelbow": "LElbow", "lwrist": "LWrist", "rshoulder": "RShoulder",
    "relbow": "RElbow", "rwrist": "RWrist",
}
COMPARED = ("root",) + tuple(P2S_NAMES)
EXACT = tuple(P2S_NAMES)  # the 13 joints that are the same keypoint in both


def load_reference(path: str | Path) -> np.ndarray:
    """Pose2Sim's TRC as our joints (T, 15, 3) in the calibration's Z-up world (NaN where not compared)."""
    from adafuse.io.export import read_trc

    pts, names, _ = read_trc(path)
    zup = pts[..., [2, 0, 1]]  # Pose2Sim wrote (X, Y, Z) = (y, z, x) of the Z-up world
    out = np.full((zup.shape[0], len(OCCLUSION_PERSON), 3), np.nan)
    for ours, theirs in P2S_NAMES.items():
        out[:, OCCLUSION_PERSON.index(ours)] = zup[:, names.index(theirs)]
    out[:, 0] = 0.5 * (zup[:, names.index("RHip")] + zup[:, names.index("LHip")])
    return out


def triangulate_direct(cams, det: np.ndarray, min_conf: float = 0.3, rule_px: float | None = None,
                       min_views: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Weighted DLT of detections (T, V, J, 3); with ``rule_px``, Pose2Sim's camera exclusion (see module doc).

    Returns (T, J, 3) points and (T, V, J) bool cameras used.
    """
    from adafuse.geometry.triangulation import triangulate

    T, V, J, _ = det.shape
    pts = torch.from_numpy(det[..., :2])
    conf = torch.from_numpy(np.where(det[..., 2] >= min_conf, det[..., 2], 0.0))
    subsets = [s for k in range(V, min_views - 1, -1) for s in itertools.combinations(range(V), k)]
    mask = torch.zeros(len(subsets), V, dtype=torch.float64)
    for i, s in enumerate(subsets):
        mask[i, list(s)] = 1
    w = conf.unsqueeze(0) * mask[:, None, :, None]  # (S, T, V, J)
    tri = triangulate(cams.to(dtype=torch.float64), pts.unsqueeze(0).expand(len(subsets), -1, -1, -1, -1), w)
    used = (w > 0) & tri.valid.unsqueeze(-2)
    err = torch.where(used, tri.reprojection_error, torch.zeros((), dtype=torch.float64))
    mean_err = err.sum(-2) / used.sum(-2).clamp_min(1)  # (S, T, J)
    n_used = used.sum(-2)  # (S, T, J)
    if rule_px is None:
        pick = torch.zeros(T, J, dtype=torch.long)  # subset 0: all cameras
        keep = torch.ones(T, J, dtype=torch.bool)
    else:
        # the most cameras whose mean error is under the threshold, the lowest error among those; none: missing
        ok = tri.valid & (n_used >= min_views)
        under = ok & (mean_err <= rule_px)
        score = torch.where(under, n_used.double() * 1e6 - mean_err, torch.full_like(mean_err, -np.inf))
        pick = score.argmax(0)
        keep = under.any(0)
    sel = pick[None, :, :, None].expand(1, T, J, 3)
    P = tri.points.gather(0, sel)[0]
    U = used.gather(0, pick[None, :, None, :].expand(1, T, V, J))[0]
    valid = tri.valid.gather(0, pick[None]).squeeze(0) & keep
    P = torch.where(valid.unsqueeze(-1), P, torch.full_like(P, float("nan")))
    return P.numpy(), U.numpy()


def _stats(d: np.ndarray) -> dict[str, float | None]:
    d = d[np.isfinite(d)]
    if not d.size:
        return {"median_mm": None, "mean_mm": None, "p90_mm": None}
    return {"median_mm": float(np.median(d) * 1000), "mean_mm": float(d.mean() * 1000),
            "p90_mm": float(np.percentile(d, 90) * 1000)}


def compare(joints: np.ndarray, ref: np.ndarray) -> dict[str, Any]:
    """Distances (mm) to Pose2Sim's joints: over the 13 exact joints (``all``) and per joint (root included)."""
    idx = [OCCLUSION_PERSON.index(j) for j in COMPARED]
    d = np.linalg.norm(joints[:, idx] - ref[:, idx], axis=-1)
    return {"all": _stats(d[:, 1:]), "per_joint": {j: _stats(d[:, k]) for k, j in enumerate(COMPARED)}}


def reprojection(cams, joints: np.ndarray, det: np.ndarray, used: np.ndarray | None = None) -> dict[str, Any]:
    """Per-camera mean / median reprojection error (px) of ``joints`` against the detections (conf >= 0.3)."""
    T, V, J, _ = det.shape
    uv = cams.to(dtype=torch.float64).project(torch.from_numpy(joints).unsqueeze(1).expand(T, V, J, 3)).numpy()
    e = np.linalg.norm(uv - det[..., :2], axis=-1)
    m = det[..., 2] >= 0.3
    if used is not None:
        m = m & used
    out = {}
    for v, name in enumerate(cams.names):
        x = e[:, v][m[:, v] & np.isfinite(e[:, v])]
        out[name] = {"mean_px": float(x.mean()) if x.size else None, "median_px": float(np.median(x)) if x.size else None}
    return out


def _result_entry(cams, res, det: np.ndarray, ref: np.ndarray) -> dict[str, Any]:
    """The report's figures for one ``adafuse infer`` result (keypoints or video mode)."""
    return {
        "reprojection_to_detections": reprojection(cams, res.joints_raw, det, res.used),
        "reprojection_to_all_detections": reprojection(cams, res.joints_raw, det),
        "reprojection_to_fused_2d": {n: {"mean_px": c["mean_px"], "median_px": c["median_px"]}
                                     for n, c in res.summary["cameras"].items()},
        "cameras_per_joint": {j: v["mean_cameras"] for j, v in res.summary["joints"].items()},
        "triangulated_fraction": res.summary["joints_valid_fraction"],
        "vs_pose2sim_filtered": compare(res.joints, ref),
        "vs_pose2sim_unfiltered": compare(res.joints_raw, ref),
    }


def run(out: str | Path, demo: str | Path | None = None, methods=("nofuse", "heuristicfuse", "scorefuse", "ransac",
        "adafuse"), weights: str | None = None, videos: tuple[str, ...] = (), log=None) -> dict[str, Any]:
    """Run the report; returns the dict that ``--json`` prints and that is saved as ``report.json``."""
    from adafuse.config.infer import FilterConfig, InferConfig
    from adafuse.errors import AdafuseError
    from adafuse.infer.filter import butterworth, interpolate_gaps
    from adafuse.infer.pipeline import InferenceInputs, load_weight_net, run_inference
    from adafuse.io.export import write_json
    from adafuse.models.demo_data import demo_paths

    say = log or (lambda m: print(m, file=sys.stderr))
    paths = demo_paths(demo)
    for key in ("calib", "pose", "reference"):
        if not Path(paths[key]).exists():
            raise AdafuseError(f"{paths[key]} missing: run `adafuse models fetch pose2sim-demo` first")
    ref = load_reference(paths["reference"])
    out = Path(out)
    report: dict[str, Any] = {"demo": str(paths["root"]), "methods": {}}
    det = cams = None
    for method in methods:
        if method == "adafuse" and weights is None and load_weight_net(None) is None:  # no shipped weights
            say("adafuse: no weight network available; skipped")
            report["methods"]["adafuse"] = {"skipped": "no weight network available"}
            continue
        cfg = InferConfig(method=method, fps=60.0, filter=FilterConfig(type="butterworth"), overlays=2,
                          weights=weights if method == "adafuse" else None)
        res = run_inference(InferenceInputs(paths["calib"], out / method, [paths["pose"]],
                                            videos=[p for p in paths["videos"] if Path(p).is_file()]),
                            cfg, progress=False, log=lambda m: None)
        if det is None:
            from adafuse.io.calibration import load_calibration

            det = res.detections
            cams = load_calibration(paths["calib"])
        report["methods"][method] = dict(
            _result_entry(cams, res, det, ref),
            cameras_histogram=res.summary["cameras_per_joint_histogram"], seconds=res.summary["seconds"],
        )
        say(f"{method}: vs Pose2Sim median {report['methods'][method]['vs_pose2sim_filtered']['all']['median_mm']:.1f} mm")
    assert det is not None and cams is not None
    for name, rule in (("direct-dlt", None), ("pose2sim-rule", 15.0)):
        P, U = triangulate_direct(cams, det, rule_px=rule)
        filt = butterworth(interpolate_gaps(P, 10, "cubic"), 60.0, 6.0, 4)
        nv = U.sum(1)
        valid = np.isfinite(P).all(-1)
        report["methods"][name] = {
            "reprojection_to_detections": reprojection(cams, P, det, U),
            "reprojection_to_all_detections": reprojection(cams, P, det),
            "cameras_per_joint": {j: float(nv[:, k][valid[:, k]].mean()) for k, j in enumerate(OCCLUSION_PERSON)},
            "triangulated_fraction": float(valid.mean()),
            "vs_pose2sim_filtered": compare(filt, ref),
            "vs_pose2sim_unfiltered": compare(P, ref),
        }
        say(f"{name}: vs Pose2Sim median {report['methods'][name]['vs_pose2sim_filtered']['all']['median_mm']:.1f} mm")
    for method in videos:  # video mode: BlazePose on the demo's videos (other 2D detections than OpenPose's)
        cfg = InferConfig(method=method, fps=60.0, filter=FilterConfig(type="butterworth"), overlays=2)
        res = run_inference(InferenceInputs(paths["calib"], out / f"videos-{method}", videos=paths["videos"]),
                            cfg, progress=False, log=lambda m: None)
        report["methods"][f"videos-{method}"] = dict(
            _result_entry(cams, res, det, ref), seconds=res.summary["seconds"], messages=res.messages,
        )
        say(f"videos-{method}: vs Pose2Sim median "
            f"{report['methods'][f'videos-{method}']['vs_pose2sim_filtered']['all']['median_mm']:.1f} mm")
    report["pose2sim_reprojection_to_detections"] = reprojection(cams, ref, det)
    write_json(out / "report.json", report)
    return report


def markdown(report: dict[str, Any]) -> str:
    """The report's tables in Markdown."""
    def f(x, d=1):
        return "-" if x is None else f"{x:.{d}f}"

    done = {m: r for m, r in report["methods"].items() if "skipped" not in r}
    names = list(next(iter(done.values()))["reprojection_to_detections"])
    out = []
    for key, title in (("reprojection_to_detections", "Reprojection error (px, mean / median) against the detections "
                        "of the cameras each method used"),
                       ("reprojection_to_all_detections", "Reprojection error (px, mean / median) against every "
                        "detection with confidence >= 0.3, used or not")):
        out += [f"**{title}**", "", "| method | " + " | ".join(names) + " | cameras per joint |",
                "|---" * (len(names) + 2) + "|"]
        for m, r in done.items():
            cpj = [v for v in r["cameras_per_joint"].values() if v is not None]
            out.append(f"| {m} | " + " | ".join(
                f"{f(r[key][n]['mean_px'])} / {f(r[key][n]['median_px'])}" for n in names) + f" | {np.mean(cpj):.2f} |")
        if key == "reprojection_to_all_detections":
            p = report["pose2sim_reprojection_to_detections"]
            out.append("| Pose2Sim's TRC | " + " | ".join(f"{f(p[n]['mean_px'])} / {f(p[n]['median_px'])}"
                                                        for n in names) + " | - |")
        out.append("")
    out += ["**Distance to Pose2Sim's own 3D joints (mm), 13 joints that are the same keypoint in both**", "",
            "| method | median | mean | 90th pct | median, unfiltered | root median |", "|---" * 6 + "|"]
    for m, r in done.items():
        a, u = r["vs_pose2sim_filtered"]["all"], r["vs_pose2sim_unfiltered"]["all"]
        root = r["vs_pose2sim_filtered"]["per_joint"]["root"]["median_mm"]
        out.append(f"| {m} | {f(a['median_mm'])} | {f(a['mean_mm'])} | {f(a['p90_mm'])} | {f(u['median_mm'])} | "
                   f"{f(root)} |")
    out += ["", "**Cameras used per joint (mean over frames)**", "",
            "| joint | " + " | ".join(done) + " |", "|---" * (len(done) + 1) + "|"]
    for j in OCCLUSION_PERSON:
        out.append(f"| {j} | " + " | ".join(f(r["cameras_per_joint"].get(j), 2) for r in done.values()) + " |")
    skipped = {m: r["skipped"] for m, r in report["methods"].items() if "skipped" in r}
    if skipped:
        out += ["", "Skipped: " + "; ".join(f"{m} ({why})" for m, why in skipped.items())]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m adafuse.infer.pose2sim_report", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/pose2sim", help="output folder")
    ap.add_argument("--demo", help="demo folder (default: the fetched one)")
    ap.add_argument("--weights", help="AdaFuse weight-net checkpoint (default: the shipped one, if any)")
    ap.add_argument("--videos", nargs="*", default=[], metavar="METHOD",
                    help="also run video mode (BlazePose on the demo videos) with these methods, e.g. scorefuse")
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    args = ap.parse_args(argv)
    report = run(args.out, args.demo, weights=args.weights, videos=tuple(args.videos))
    print(json.dumps(report, default=str) if args.json else markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
