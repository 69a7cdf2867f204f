"""Several people on Pose2Sim's multi-participant demo trial (issue 14), measured end to end through ``adafuse infer``.

The trial (``adafuse models fetch pose2sim-demo``: ``S00_P01_T02_Participants1-2`` of ``pose2sim==0.8.4``, 4 cameras,
100 frames of OpenPose BODY_25B) holds the moving subject, Pose2Sim's second participant (standing still; 21 keypoints
of confidence 1.0 each) and, in cam01 and cam02 only, a real person standing in the background (low-confidence
detections; she is in the single-person trial's videos too). The script labels every input detection by a rule
that does not use adafuse's association or tracking (confidence 1.0 on every detected keypoint: the participant;
else a box at the image's side edge (x < 200 or x > 690 px) with its lowest keypoint above y 900 px: the background
person; else the subject, whose detection OpenPose sometimes splits in two), then runs
``adafuse infer --people auto`` and ``--people 1`` and reports, per reconstructed person:

- which labels its detections carry (one label over the whole trial = no identity switch),
- frames reconstructed / frames where >= 2 cameras see that label,
- the largest root jump between consecutive raw frames (root: mean of the joints triangulated in both frames),
- the cameras used / the cameras that see it; the TRC / C3D files written.

Prints one JSON object.

    python scripts/pose2sim_multiperson.py --out /tmp/p2s_mp
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from adafuse.config.infer import FilterConfig, InferConfig, PeopleConfig
from adafuse.infer.pipeline import InferenceInputs, run_inference
from adafuse.io.export import read_trc
from adafuse.io.keypoints import read_openpose_json
from adafuse.models.demo_data import CAMERAS, demo_paths

LABELS = ("subject", "participant", "background")


def label_detections(pose: Path) -> list[list[tuple[np.ndarray, list[str]]]]:
    """For each camera and frame: the (P, K, 3) detections and a label per detection (independent of adafuse)."""
    out = []
    for cam in CAMERAS:
        per = []
        for f in sorted((pose / f"{cam}_json").glob("*.json")):
            d = read_openpose_json(f)
            labels = []
            for q in d:
                ok = q[:, 2] > 0
                if ok.sum() and np.all(q[ok, 2] >= 0.999):
                    labels.append("participant")
                else:  # the background person stands far back at the image's side edge, her feet above y 900
                    x0, x1, y1 = np.nanmin(q[ok, 0]), np.nanmax(q[ok, 0]), np.nanmax(q[ok, 1])
                    labels.append("background" if y1 < 900 and (x1 < 200 or x0 > 690) else "subject")
            per.append((d, labels))
        out.append(per)
    return out


def which_label(det: np.ndarray, cands: tuple[np.ndarray, list[str]]) -> str | None:
    """The label of the input detection a reconstructed person used (exact match of its keypoints), or None."""
    ok = det[:, 2] > 0
    if not ok.any():
        return None
    for q, lab in zip(*cands):
        if np.allclose(q[ok, :2], det[ok, :2], atol=1e-6, equal_nan=True):
            return lab
    return "?"


def max_root_jump(raw: np.ndarray) -> float:
    """Largest jump (m) of the mean of the joints triangulated in both of two consecutive frames; raw: (T, J, 3)."""
    ok = np.isfinite(raw).all(-1)
    best = 0.0
    for t in range(len(raw) - 1):
        c = ok[t] & ok[t + 1]
        if c.any():
            best = max(best, float(np.linalg.norm(raw[t + 1, c].mean(0) - raw[t, c].mean(0))))
    return best


def person_report(r, labels, first_frame: int) -> dict:
    T, V = r.detections.shape[:2]
    seen = {}
    for t in range(T):
        for v in range(V):
            lab = which_label(r.detections[t, v], labels[v][r.indices[t]])
            if lab is not None:
                seen[lab] = seen.get(lab, 0) + 1
    main = max(seen, key=seen.get) if seen else None
    see = np.array([[main in labels[v][r.indices[t]][1] for v in range(V)] for t in range(T)])
    visible = see.sum(1) >= 2
    done = r.valid.any(-1)
    used = r.used.any(-1)  # (T, V)
    return {
        "labels_of_its_detections": seen, "label": main,
        "frames_reconstructed": int(done.sum()), "frames_seen_by_2_cameras": int(visible.sum()),
        "frames_seen_by_2_but_missing": int((visible & ~done).sum()),
        "max_root_jump_m": round(max_root_jump(r.joints_raw), 3),
        "cameras_used": [r.camera_names[v] for v in range(V) if used[:, v].any()],
        "cameras_seeing_it": [r.camera_names[v] for v in range(V) if see[:, v].any()],
        "camera_frames_used_of_seen": [int((used & see).sum()), int(see.sum())],
        "median_px_to_detections": r.summary.get("median_px_to_detections"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    args = ap.parse_args()
    p = demo_paths()
    labels = label_detections(Path(p["multiperson_pose"]))
    report: dict = {"trial": "pose2sim==0.8.4 S00_Demo_BatchSession/S00_P01_MultiParticipants/"
                             "S00_P01_T02_Participants1-2", "label_counts": {}}
    for lab in LABELS:
        report["label_counts"][lab] = int(sum(ls.count(lab) for cam in labels for _, ls in cam))
    base = dict(fps=60.0, overlays=2, filter=FilterConfig(type="butterworth"))
    for count in ("auto", "1"):
        said: list[str] = []
        out = args.out / f"people_{count}"
        res = run_inference(InferenceInputs(p["multiperson_calib"], out, [p["multiperson_pose"]]),
                            InferConfig(**base, people=PeopleConfig(count=count)), progress=False, log=said.append)
        people = res.people or [res]
        rep = {"command": f"adafuse infer --calib {p['multiperson_calib']} --keypoints {p['multiperson_pose']} "
                          f"--out {out} --fps 60 --filter butterworth --people {count}",
               "seen": res.summary["people"]["seen"], "kept_ids": res.person_ids,
               "reason": res.summary["people"]["reason"],
               "association_ms_per_frame": res.summary["people"]["association_ms_per_frame"],
               "persons": {}, "messages": [m for m in said if "people seen" in m or "kept" in m]}
        for i, r in zip(res.person_ids, people):
            pr = person_report(r, labels, res.frames[0])
            name = f"joints3d_person{i}.trc" if res.people else "joints3d.trc"
            pts, _, _ = read_trc(out / name)
            pr["trc"], pr["trc_frames"] = name, int(pts.shape[0])
            pr["c3d_bytes"] = (out / name.replace(".trc", ".c3d")).stat().st_size
            rep["persons"][str(i)] = pr
        report[f"people_{count}"] = rep
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
