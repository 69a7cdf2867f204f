"""What a run writes and prints: the summary (per-camera reprojection errors), overlays, the 3D plot, exports."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from adafuse.config.infer import InferConfig
from adafuse.data.joints import skeleton_bones
from adafuse.errors import AdafuseError
from adafuse.geometry.camera import Cameras
from adafuse.infer.sources import FrameReader
from adafuse.io import export, markers
from adafuse.io.atomic import atomic_open
from adafuse.io.keypoints import SKELETONS


@dataclass
class InferenceResult:
    """Everything one run produced (arrays as NumPy; T frames, V cameras, J joints of the run's skeleton).

    Attributes:
        joints: (T, J, 3) final world joints in metres (filtered when a filter was asked for), NaN = missing.
        joints_raw: (T, J, 3) triangulated joints before any filter.
        valid: (T, J) bool, triangulated in this frame.
        n_views: (T, J) cameras used per joint.
        used: (T, V, J) bool, camera used for the joint.
        joints_2d: (T, V, J, 2) fused 2D joints in image pixels (what was triangulated).
        confidence: (T, V, J) fused heatmap confidence.
        reprojection_error: (T, V, J) pixels between the 3D joint's projection and the fused 2D joints.
        detections: (T, V, J, 3) the input 2D detections (keypoints mode), else None.
        reprojection_error_input: (T, V, J) pixels to the input detections (keypoints mode), else None.
        frames: T frame numbers; indices: their positions in the input sequence (video frame index);
        camera_names: V names; joint_names: J names.
        fps: frame rate; method: the method that ran.
        summary: the summary dict written to summary.json.
        outputs: output name -> path.
        messages: what could not be used, one line each.
        skeleton: the input keypoints' skeleton (keypoints mode), else None.
        candidates: (keypoints mode) for each frame and view the (P, K, 3) detections of every person in the
            input (the overlays draw them all), else None.
        person_ids: the track IDs of ``people`` (empty when one person was reconstructed the single-person way).
        people: one ``InferenceResult`` per kept person (this one's arrays are the first person's).
    """

    joints: np.ndarray
    joints_raw: np.ndarray
    valid: np.ndarray
    n_views: np.ndarray
    used: np.ndarray
    joints_2d: np.ndarray
    confidence: np.ndarray
    reprojection_error: np.ndarray
    detections: np.ndarray | None
    reprojection_error_input: np.ndarray | None
    frames: list[int]
    indices: list[int]
    camera_names: list[str]
    joint_names: list[str]
    fps: float
    method: str
    summary: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)
    skeleton: str | None = None
    candidates: list[list[np.ndarray]] | None = None
    person_ids: list[int] = field(default_factory=list)
    people: list["InferenceResult"] = field(default_factory=list)


def _nanstat(x: np.ndarray, fn: Callable) -> float | None:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(fn(x)) if x.size else None


def summarize(result: InferenceResult, min_confidence: float = 0.0) -> dict[str, Any]:
    """Per-camera reprojection errors and usage, cameras used per joint, totals (the content of summary.json).

    With 2D detections as input (keypoints mode) the headline is the error against them: ``*_px_to_detections``
    counts every detection of the chosen person with confidence >= ``min_confidence`` whether its camera was
    used or not (what a reader compares with Pose2Sim's own figure); ``*_px_to_input`` only the used ones;
    ``*_px`` is against the fused 2D joints that were triangulated (small by construction).
    """
    err = np.where(result.used, result.reprojection_error, np.nan)
    det_err = None
    if result.reprojection_error_input is not None and result.detections is not None:
        seen = result.detections[..., 2] >= max(min_confidence, 1e-12)
        det_err = np.where(seen & result.valid[:, None, :], result.reprojection_error_input, np.nan)  # (T, V, J)
    cams = {}
    for v, name in enumerate(result.camera_names):
        rec: dict[str, Any] = {}
        if det_err is not None:
            rec["mean_px_to_detections"] = _nanstat(det_err[:, v], np.mean)
            rec["median_px_to_detections"] = _nanstat(det_err[:, v], np.median)
        rec.update({
            "mean_px": _nanstat(err[:, v], np.mean), "median_px": _nanstat(err[:, v], np.median),
            "joints_used": int(result.used[:, v].sum()), "frames_used": int(result.used[:, v].any(-1).sum()),
        })
        if result.reprojection_error_input is not None:
            ei = np.where(result.used[:, v], result.reprojection_error_input[:, v], np.nan)
            rec["mean_px_to_input"] = _nanstat(ei, np.mean)
            rec["median_px_to_input"] = _nanstat(ei, np.median)
        cams[name] = rec
    joints = {}
    for j, name in enumerate(result.joint_names):
        nv = np.where(result.valid[:, j], result.n_views[:, j], np.nan)
        joints[name] = {
            "mean_cameras": _nanstat(nv, np.mean),
            "frames_valid": int(result.valid[:, j].sum()),
            "mean_px": _nanstat(err[:, :, j], np.mean),
        }
    hist = {str(k): int((result.n_views[result.valid] == k).sum()) for k in range(2, len(result.camera_names) + 1)}
    out: dict[str, Any] = {"method": result.method, "frames": len(result.frames), "fps": result.fps}
    if det_err is not None:
        out["mean_px_to_detections"] = _nanstat(det_err, np.mean)
        out["median_px_to_detections"] = _nanstat(det_err, np.median)
    out.update({
        "cameras": cams, "joints": joints, "cameras_per_joint_histogram": hist,
        "joints_valid_fraction": float(result.valid.mean()) if result.valid.size else 0.0,
        "mean_px": _nanstat(err, np.mean), "median_px": _nanstat(err, np.median),
        "messages": result.messages,
    })
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """A short human-readable table of ``summarize``'s output, led by the error against the 2D detections."""
    def f(x: float | None) -> str:
        return "   -  " if x is None else f"{x:6.2f}"

    has_det = "median_px_to_detections" in summary
    head = (f"method {summary['method']}, {summary['frames']} frames, "
            f"{100 * summary['joints_valid_fraction']:.1f}% of joints triangulated; ")
    if has_det:
        head += (f"reprojection error to the 2D detections: mean {f(summary['mean_px_to_detections']).strip()} px, "
                 f"median {f(summary['median_px_to_detections']).strip()} px")
    else:
        head += (f"reprojection error to the triangulated 2D joints: mean {f(summary['mean_px']).strip()} px, "
                 f"median {f(summary['median_px']).strip()} px")
    lines = [head, "camera      " + ("to detections: mean / median px   " if has_det else "")
             + "to fused 2D joints: mean / median px   joints used"]
    for name, c in summary["cameras"].items():
        det = (f"     {f(c.get('mean_px_to_detections'))} / {f(c.get('median_px_to_detections'))}         "
               if has_det else "")
        lines.append(f"{name:<12}{det}       {f(c['mean_px'])} / {f(c['median_px'])}            {c['joints_used']:>8}")
    ppl = summary.get("people")
    if ppl:
        lines.append(f"people: {ppl['seen']} seen, kept {ppl['kept']} ({ppl['reason']})")
    lines.append("cameras used per joint: " + ", ".join(
        f"{n} {'-' if j['mean_cameras'] is None else format(j['mean_cameras'], '.2f')}"
        for n, j in summary["joints"].items()))
    return "\n".join(lines)


# ---- outputs -----------------------------------------------------------------------------------------------------


def _colors(n: int) -> list[tuple[int, int, int]]:
    import colorsys

    return [tuple(int(255 * c) for c in colorsys.hsv_to_rgb(i / max(n, 1), 0.8, 1.0)) for i in range(n)]


def draw_overlay(image: np.ndarray, projected: np.ndarray, detected: np.ndarray | None, label: str,
                 bones: Sequence[tuple[int, int]], others: Sequence[np.ndarray] = (),
                 color: tuple[int, int, int] | None = None, label_row: int = 0) -> np.ndarray:
    """Draw the reprojected skeleton (lines), the detections used (white circles) and every other detection of
    the frame (small grey dots) on an RGB image.

    Args:
        image: (H, W, 3) uint8 RGB.
        projected: (J, 2) reprojected 3D joints (NaN = missing).
        detected: (J, 2) 2D joints of the person used (NaN = missing) or None.
        label: text written in the corner.
        bones: (a, b) joint index pairs to draw (``adafuse.data.joints.skeleton_bones``).
        others: (K, 2) keypoints of each other person detected in the frame (not used).
        color: one RGB colour for the whole skeleton (a person's ID colour); None: one colour per bone.
        label_row: text line of the label (several people on one image).
    """
    import cv2

    img = np.ascontiguousarray(image.copy())
    scale = max(1, int(round(max(img.shape[:2]) / 800)))
    for person in others:
        for p in person:
            if np.isfinite(p).all():
                cv2.circle(img, tuple(int(round(x)) for x in p), 3 * scale, (150, 150, 150), -1, cv2.LINE_AA)
    colors = _colors(len(bones)) if color is None else [color] * len(bones)
    for (a, b), col in zip(bones, colors):
        pa, pb = projected[a], projected[b]
        if np.isfinite(pa).all() and np.isfinite(pb).all():
            cv2.line(img, tuple(int(round(x)) for x in pa), tuple(int(round(x)) for x in pb), col, 2 * scale,
                     cv2.LINE_AA)
    if detected is not None:
        for p in detected:
            if np.isfinite(p).all():
                cv2.circle(img, tuple(int(round(x)) for x in p), 4 * scale, (255, 255, 255), scale, cv2.LINE_AA)
    cv2.putText(img, label, (10 * scale, (30 + 30 * label_row) * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale,
                color or (255, 255, 0), 2 * scale, cv2.LINE_AA)
    return img


def plot_3d(path: Path, joints: np.ndarray, centers: np.ndarray | None, names: Sequence[str], title: str,
            bones: Sequence[tuple[int, int]], n_poses: int = 5) -> Path:
    """Save a 3D plot with matplotlib's Agg backend: a few poses of the sequence close up, and the whole rig.

    Args:
        joints: (T, J, 3) world joints (NaN = missing).
        centers: (V, 3) camera centres, or None.
        names: V camera names.
        bones: (a, b) joint index pairs to draw.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt


    fig = plt.figure(figsize=(14, 7))
    good = np.flatnonzero(np.isfinite(joints).all(-1).sum(-1) >= joints.shape[1] // 2)
    pick = good[np.linspace(0, len(good) - 1, min(n_poses, len(good))).round().astype(int)] if len(good) else []
    cmap = plt.get_cmap("viridis")
    pts = joints[np.isfinite(joints).all(-1)]
    for panel, with_cams in ((1, False), (2, True)):
        ax = fig.add_subplot(1, 2, panel, projection="3d")
        for k, t in enumerate(pick):
            col = cmap(k / max(len(pick) - 1, 1))
            for a, b in bones:
                seg = joints[t, [a, b]]
                if np.isfinite(seg).all():
                    ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=col, lw=2)
            ax.scatter(*joints[t].T, color=col, s=8, label=f"frame {t}")
        shown = pts
        if with_cams and centers is not None:
            ax.scatter(*centers.T, marker="^", color="red", s=40, label="cameras")
            for i, c in enumerate(centers):
                ax.text(*c, names[i] if i < len(names) else str(i), fontsize=8)
            shown = np.concatenate([pts, centers]) if pts.size else centers
        if shown.size:
            lo, hi = shown.min(0), shown.max(0)
            ctr, rad = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.3)
            ax.set_xlim(ctr[0] - rad, ctr[0] + rad)
            ax.set_ylim(ctr[1] - rad, ctr[1] + rad)
            ax.set_zlim(ctr[2] - rad, ctr[2] + rad)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title("rig and cameras" if with_cams else title)
        ax.legend(loc="upper left", fontsize=7)
    fig.subplots_adjust(left=0.02, right=0.98, top=0.92, bottom=0.04, wspace=0.05)
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=90)
    plt.close(fig)
    return path


# ---- the run -----------------------------------------------------------------------------------------------------


def person_colors(n: int) -> list[tuple[int, int, int]]:
    """An RGB colour per person (by position in the kept IDs), far apart in hue."""
    return [tuple(int(255 * c) for c in __import__("colorsys").hsv_to_rgb((0.61803 * i) % 1.0, 0.85, 1.0))
            for i in range(n)]


def write_people_outputs(result: InferenceResult, out: Path, cams: Cameras, cfg: InferConfig,
                         reader: FrameReader | None) -> dict[str, str]:
    """Several people: JSON and NPZ with a person axis, one TRC and C3D per person, overlays coloured by ID and
    one 3D plot of everyone; returns name -> path."""
    people, ids = result.people, result.person_ids
    paths: dict[str, str] = {}
    first = result.frames[0] if result.frames else 0
    stack = lambda key: np.stack([getattr(r, key) for r in people], 1)  # noqa: E731  (T, P, ...)
    joints = stack("joints")
    err = np.stack([np.where(r.used, r.reprojection_error, np.nan) for r in people], 1)
    frames = []
    for t, n in enumerate(result.frames):
        frames.append({"frame": int(n), "joints": joints[t], "n_views": stack("n_views")[t], "valid": stack("valid")[t],
                       "reprojection_error_px": err[t]})
    doc = {"joint_names": list(result.joint_names), "units": "m", "fps": float(result.fps),
           "person_ids": [int(i) for i in ids], "camera_names": result.camera_names, "method": result.method,
           "world_up": cfg.world_up, "filtered": cfg.filter.type != "none",
           "axes": "frames[t].joints: (people, joints, 3)", "frames": frames}
    paths["json"] = str(export.write_json(out / "joints3d.json", doc, indent=None))
    arrays = dict(
        joints=joints, joints_raw=stack("joints_raw"), valid=stack("valid"), n_views=stack("n_views"),
        used=stack("used"), joints_2d=stack("joints_2d"), confidence=stack("confidence"),
        reprojection_error=stack("reprojection_error"), person_ids=np.asarray(ids), frames=np.asarray(result.frames),
        camera_names=np.asarray(result.camera_names), joint_names=np.asarray(result.joint_names),
        fps=np.asarray(result.fps),
    )
    if result.detections is not None:
        arrays["detections"] = stack("detections")
        arrays["reprojection_error_input"] = stack("reprojection_error_input")
    paths["npz"] = str(export.write_npz(out / "joints3d.npz", **arrays))
    up = "y" if cfg.world_up == "z" else "z"
    for i, r in zip(ids, people):  # markers and axes as the one-person TRC / C3D (opensim_markers, Y up)
        xyz, names = opensim_markers(r)
        paths[f"trc_person{i}"] = str(export.write_trc(out / f"joints3d_person{i}.trc", xyz, names, r.fps, first,
                                                       up=up))
        paths[f"c3d_person{i}"] = str(export.write_c3d(out / f"joints3d_person{i}.c3d", xyz, names, r.fps,
                                                       max(first, 0) + 1, up=up))
    J = len(result.joint_names)
    bones = skeleton_bones(result.joint_names)
    if cfg.plot:
        everyone = joints.reshape(len(result.frames), -1, 3)
        all_bones = [(a + k * J, b + k * J) for k in range(len(ids)) for a, b in bones]
        paths["plot3d"] = str(plot_3d(out / "plot3d.png", everyone, cams.centers().double().numpy(),
                                      result.camera_names, f"adafuse {result.method}: {len(ids)} people, "
                                      f"{len(result.frames)} frames", all_bones))
    if cfg.overlays > 0 or cfg.overlay_video:
        paths.update(_write_overlays(result, out / "overlays", cams, cfg, reader, people, ids))
    return paths


def opensim_markers(result: InferenceResult) -> tuple[np.ndarray, list[str]]:
    """The markers of the TRC / C3D.

    For Pose2Sim's skeletons (BODY_25B, BODY_25, HALPE_26, COCO_17 input, ``joints = "input"``): first Pose2Sim's
    markers, in its TRC order and under its names (``adafuse.io.markers``: what its OpenSim models scale and
    track; BODY_25's MidHip is Pose2Sim's CHip, COCO_17's Neck the mean of the shoulders), then every other input
    keypoint under its own name (BODY_25B's eyes and ears), so no keypoint is lost. Else every joint under its own
    (or, for the paper's 15, a Pose2Sim-style) name.

    Returns:
        ((T, M, 3) marker positions in world metres, M names).
    """
    sk = result.skeleton
    if sk is not None and sk in markers.TRC_MARKERS and list(result.joint_names) == list(SKELETONS[sk]):
        pts, names = markers.marker_points(result.joints, sk)
        taken = {s[0] for _, s in markers.TRC_MARKERS[sk] if len(s) == 1}
        rest = [j for j in range(len(result.joint_names)) if j not in taken]
        return (np.concatenate([pts, result.joints[:, rest]], 1),
                names + [result.joint_names[j] for j in rest])
    return result.joints, [export.MARKER_NAMES.get(n, n) for n in result.joint_names]


def opensim_note(result: InferenceResult) -> str | None:
    """A line saying which markers Pose2Sim's OpenSim model for the input skeleton lacks, or None."""
    sk = result.skeleton
    if sk is None or sk not in markers.OPENSIM_MARKERS:
        return None
    _, names = opensim_markers(result)
    missing = markers.missing_for_opensim(names, sk)
    if not missing:
        return None
    return (f"the TRC/C3D lack {len(missing)} marker(s) of Pose2Sim's OpenSim model for {sk} ({', '.join(missing[:6])}"
            f"{', ...' if len(missing) > 6 else ''}): run with --joints input to write them")


def write_outputs(result: InferenceResult, out: Path, cams: Cameras, cfg: InferConfig,
                  reader: FrameReader | None) -> dict[str, str]:
    """Write JSON, NPZ, TRC, C3D, overlays and the 3D plot; returns name -> path (``write_people_outputs`` when
    several people were reconstructed)."""
    if result.people:
        return write_people_outputs(result, out, cams, cfg, reader)
    paths: dict[str, str] = {}
    marker_xyz, names = opensim_markers(result)
    first = result.frames[0] if result.frames else 0
    extra = {"n_views": result.n_views, "valid": result.valid,
             "reprojection_error_px": np.where(result.used, result.reprojection_error, np.nan)}
    paths["json"] = str(export.write_joints_json(
        out / "joints3d.json", result.joints, result.joint_names, result.frames, result.fps, extra,
        {"camera_names": result.camera_names, "method": result.method, "world_up": cfg.world_up,
         "filtered": cfg.filter.type != "none"}))
    arrays = dict(
        joints=result.joints, joints_raw=result.joints_raw, valid=result.valid, n_views=result.n_views,
        used=result.used, joints_2d=result.joints_2d, confidence=result.confidence,
        reprojection_error=result.reprojection_error, frames=np.asarray(result.frames),
        camera_names=np.asarray(result.camera_names), joint_names=np.asarray(result.joint_names),
        fps=np.asarray(result.fps),
    )
    if result.detections is not None:
        arrays["detections"] = result.detections
        arrays["reprojection_error_input"] = result.reprojection_error_input
    paths["npz"] = str(export.write_npz(out / "joints3d.npz", **arrays))
    if cfg.world_up not in ("z", "y"):
        raise AdafuseError(f"world_up must be 'z' or 'y', got {cfg.world_up!r}")
    # TRC and C3D in one convention, Pose2Sim's (Y up): rotate a Z-up world, keep a Y-up one; the C3D declares it
    up = "y" if cfg.world_up == "z" else "z"
    paths["trc"] = str(export.write_trc(out / "joints3d.trc", marker_xyz, names, result.fps, first, up=up))
    paths["c3d"] = str(export.write_c3d(out / "joints3d.c3d", marker_xyz, names, result.fps, max(first, 0) + 1,
                                        up=up))
    if cfg.plot:
        centers = cams.centers().double().numpy()
        paths["plot3d"] = str(plot_3d(out / "plot3d.png", result.joints, centers, result.camera_names,
                                      f"adafuse {result.method}: {len(result.frames)} frames",
                                      skeleton_bones(result.joint_names)))
    if cfg.overlays > 0 or cfg.overlay_video:
        paths.update(_write_overlays(result, out / "overlays", cams, cfg, reader))
    return paths


def _other_people(result: InferenceResult, t: int, v: int) -> list[np.ndarray]:
    """(K, 2) keypoints of the people detected in view v at frame t other than the one used."""
    if result.candidates is None or result.detections is None:
        return []
    cand = result.candidates[t][v]
    if not len(cand) or result.skeleton is None or len(result.joint_names) != cand.shape[1]:
        return [c[:, :2] for c in cand] if len(cand) > 1 else []
    used = result.detections[t, v, :, :2]
    same = [bool(np.nanmax(np.abs(c[:, :2] - used), initial=0.0) < 1e-6) if np.isfinite(used).any() else False
            for c in cand]
    return [c[:, :2] for c, s in zip(cand, same) if not s]


def _write_overlays(result: InferenceResult, folder: Path, cams: Cameras, cfg: InferConfig,
                    reader: FrameReader | None, people: Sequence[InferenceResult] = (),
                    ids: Sequence[int] = ()) -> dict[str, str]:
    """Overlay images (and videos): the reprojected skeleton of ``result``, or of each of ``people`` in its ID's
    colour."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    T, V = len(result.frames), len(result.camera_names)
    group = list(people) or [result]
    colors: list[tuple[int, int, int] | None] = list(person_colors(len(group))) if people else [None]
    cams64 = cams.to(dtype=torch.float64)
    projs = [cams64.project(torch.from_numpy(r.joints).unsqueeze(1).expand(T, V, -1, 3)).numpy() for r in group]
    showns = [r.detections[..., :2] if r.detections is not None else r.joints_2d for r in group]
    sizes = cams.size.long().tolist()
    picks = set(np.linspace(0, T - 1, min(cfg.overlays, T)).round().astype(int).tolist()) if cfg.overlays > 0 else set()
    todo = range(T) if cfg.overlay_video else sorted(picks)
    writers: dict[int, Any] = {}
    paths: dict[str, str] = {}
    # the label's error is that of what is drawn: the drawn skeleton against the drawn detections (keypoints mode)
    errs = []
    for r, proj in zip(group, projs):
        if r.detections is not None:
            ok = r.detections[..., 2] > 0
            errs.append(np.where(ok, np.linalg.norm(proj - r.detections[..., :2], axis=-1), np.nan))
        else:
            errs.append(np.where(r.used, np.linalg.norm(proj - r.joints_2d, axis=-1), np.nan))
    what = "to detections" if result.detections is not None else "to 2D joints"
    bones = skeleton_bones(result.joint_names)
    for t in todo:
        imgs = reader.read(result.indices[t]) if reader is not None else [None] * V
        for v in range(V):
            img = imgs[v]
            if img is None:
                w, h = sizes[v]
                img = np.full((h, w, 3), 40, np.uint8)
            drawn = img
            for k, r in enumerate(group):
                e = errs[k][t, v]
                e = float(np.nanmean(e)) if np.isfinite(e).any() else float("nan")
                who = f"person {ids[k]} " if people else ""
                label = f"{result.camera_names[v]} frame {result.frames[t]} {who}err {what} {e:.1f}px"
                others = [] if people else _other_people(result, t, v)
                if others:
                    label += f", +{len(others)} other (grey)"
                drawn = draw_overlay(drawn, projs[k][t, v], showns[k][t, v], label, bones, others, colors[k], k)
            bgr = cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR)
            if t in picks:
                p = folder / f"{result.camera_names[v]}_{result.frames[t]:06d}.jpg"
                ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 90])
                if ok:
                    with atomic_open(p, "wb") as f:
                        f.write(buf.tobytes())
                    paths.setdefault("overlays", str(folder))
            if cfg.overlay_video:
                if v not in writers:
                    vp = folder / f"{result.camera_names[v]}.mp4"
                    tmp = folder / f".{vp.name}.tmp.mp4"  # renamed when complete
                    writers[v] = (cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), result.fps,
                                                  (bgr.shape[1], bgr.shape[0])), tmp, vp)
                    paths[f"overlay_video_{result.camera_names[v]}"] = str(vp)
                writers[v][0].write(bgr)
    for w, tmp, vp in writers.values():
        w.release()
        os.replace(tmp, vp)
    return paths
