"""Pose2Sim / OpenSim interop on Pose2Sim's real demos (issue 13), measured end to end through ``adafuse infer``.

For the single trial (``adafuse models fetch pose2sim-demo``) it runs ``adafuse infer --project`` with each method
and compares the written ``joints3d.trc`` marker by marker with Pose2Sim's own TRC of the same detections
(``reference/Balancing_for_IK.trc``, Pose2Sim 0.4.15): both files are read with one reader in their own axes (Y up),
so the distance also checks that adafuse's TRC has Pose2Sim's marker names, order and axes. It also reads the C3D
of the same run and reports its largest difference from the TRC, and runs the multi-participant trial (whose cam01
holds an empty person entry). Prints one JSON object.

    python scripts/pose2sim_interop.py --out /tmp/p2s [--methods nofuse scorefuse ransac auto]
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from adafuse.cli import main as cli_main
from adafuse.io.export import read_trc
from adafuse.models.demo_data import demo_paths


def read_c3d(path: Path) -> tuple[np.ndarray, list[str], tuple[str, str]]:
    import c3d

    with open(path, "rb") as f, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = c3d.Reader(f)
        axes = tuple(r.get(f"POINT:{k}").string_value.strip() for k in ("X_SCREEN", "Y_SCREEN"))
        pts = np.stack([p[:, :3] for _, p, _ in r.read_frames()]) / 1000.0
        return pts, [s.strip() for s in r.point_labels], axes


def trial(folder: Path, out: Path, method: str) -> dict:
    argv = ["infer", "--project", str(folder), "--out", str(out), "--fps", "60", "--filter", "butterworth",
            "--method", method, "--overlays", "2", "--quiet", "--json"]
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli_main(argv)
    if rc != 0:
        raise SystemExit(f"adafuse {' '.join(argv)} exited {rc}")
    return json.loads(buf.getvalue())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--methods", nargs="+", default=["nofuse", "scorefuse", "ransac", "auto"])
    args = ap.parse_args()
    root = Path(demo_paths()["root"])
    ref, ref_names, _ = read_trc(root / "reference" / "Balancing_for_IK.trc")
    report: dict = {"single_trial": {}, "multi_participant": {}}
    single = root  # holds pose/ and calibration/: a Pose2Sim trial
    for method in args.methods:
        out = Path(args.out) / f"single-{method}"
        s = trial(single, out, method)
        trc_all, names_all, rate = read_trc(out / "joints3d.trc")
        c3d_pts, c3d_names, axes = read_c3d(out / "joints3d.c3d")
        names = names_all[: len(ref_names)]  # Pose2Sim's markers first, then the other keypoints
        trc = trc_all[:, : len(ref_names)]
        d = np.linalg.norm(trc - ref, axis=-1) * 1000  # mm, (T, M)
        per_marker = {n: round(float(np.nanmedian(d[:, i])), 1) for i, n in enumerate(names)}
        ok = np.isfinite(trc_all).all(-1)
        report["single_trial"][method] = {
            "method": s["method"],
            "median_px_to_detections": s["median_px_to_detections"],
            "per_camera_median_px_to_detections": {c: v["median_px_to_detections"] for c, v in s["cameras"].items()},
            "per_camera_mean_px_to_detections": {c: v["mean_px_to_detections"] for c, v in s["cameras"].items()},
            "frames_used_per_camera": {c: v["frames_used"] for c, v in s["cameras"].items()},
            "trc_markers": len(names_all), "pose2sim_markers_first_in_its_order": names == ref_names,
            "to_pose2sim_trc_mm": {"median": round(float(np.nanmedian(d)), 1), "mean": round(float(np.nanmean(d)), 1),
                                   "p90": round(float(np.nanpercentile(d, 90)), 1)},
            "to_pose2sim_trc_median_mm_per_marker": per_marker,
            "c3d_axes": axes, "c3d_labels_equal_trc": c3d_names == names_all,
            "c3d_minus_trc_max_m": float(np.abs(c3d_pts[ok] - trc_all[ok]).max()),
        }
    mp = root / "multiperson"
    if (mp / "pose").is_dir():
        s = trial(mp, Path(args.out) / "multi", "scorefuse")
        report["multi_participant"] = {
            "frames_used_per_camera": {c: v["frames_used"] for c, v in s["cameras"].items()},
            "per_camera_median_px_to_detections": {c: v["median_px_to_detections"] for c, v in s["cameras"].items()},
            "joints_valid_fraction": s["joints_valid_fraction"], "frames": s["frames"],
        }
    print(json.dumps(report))


if __name__ == "__main__":
    main()
