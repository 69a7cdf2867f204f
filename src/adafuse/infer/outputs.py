"""What a run writes and prints: the summary (per-camera reprojection errors), overlays, the 3D plot, exports."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
import torch

from adafuse.config.infer import InferConfig
from adafuse.data.joints import skeleton_bones
from adafuse.errors import AdafuseError
from adafuse.geometry.camera import Cameras
from adafuse.infer.sources import FrameReader
from adafuse.io import export
from adafuse.io.atomic import atomic_open

if TYPE_CHECKING:
    from adafuse.infer.pipeline import InferenceResult


def _nanstat(x: np.ndarray, fn: Callable) -> float | None:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(fn(x)) if x.size else None


def summarize(result: InferenceResult) -> dict[str, Any]:
    """Per-camera reprojection errors and usage, cameras used per joint, totals (the content of summary.json)."""
    err = np.where(result.used, result.reprojection_error, np.nan)
    cams = {}
    for v, name in enumerate(result.camera_names):
        rec = {
            "mean_px": _nanstat(err[:, v], np.mean), "median_px": _nanstat(err[:, v], np.median),
            "joints_used": int(result.used[:, v].sum()), "frames_used": int(result.used[:, v].any(-1).sum()),
        }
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
    return {
        "method": result.method, "frames": len(result.frames), "fps": result.fps,
        "cameras": cams, "joints": joints, "cameras_per_joint_histogram": hist,
        "joints_valid_fraction": float(result.valid.mean()) if result.valid.size else 0.0,
        "mean_px": _nanstat(err, np.mean), "median_px": _nanstat(err, np.median),
        "messages": result.messages,
    }


def format_summary(summary: dict[str, Any]) -> str:
    """A short human-readable table of ``summarize``'s output."""
    def f(x: float | None) -> str:
        return "   -  " if x is None else f"{x:6.2f}"

    has_input = any("mean_px_to_input" in c for c in summary["cameras"].values())
    lines = [f"method {summary['method']}, {summary['frames']} frames, "
             f"{100 * summary['joints_valid_fraction']:.1f}% of joints triangulated; reprojection error to the "
             f"triangulated 2D joints: mean {f(summary['mean_px']).strip()} px, median {f(summary['median_px']).strip()} px",
             "camera      to 2D joints: mean / median px" + ("   to detections: mean / median px" if has_input else "")
             + "   joints used"]
    for name, c in summary["cameras"].items():
        extra = (f"              {f(c.get('mean_px_to_input'))} / {f(c.get('median_px_to_input'))}"
                 if has_input else "")
        lines.append(f"{name:<12}            {f(c['mean_px'])} / {f(c['median_px'])}{extra}      {c['joints_used']:>8}")
    lines.append("cameras used per joint: " + ", ".join(
        f"{n} {'-' if j['mean_cameras'] is None else format(j['mean_cameras'], '.2f')}" for n, j in summary["joints"].items()))
    return "\n".join(lines)


# ---- outputs -----------------------------------------------------------------------------------------------------


def _colors(n: int) -> list[tuple[int, int, int]]:
    import colorsys

    return [tuple(int(255 * c) for c in colorsys.hsv_to_rgb(i / max(n, 1), 0.8, 1.0)) for i in range(n)]


def draw_overlay(image: np.ndarray, projected: np.ndarray, detected: np.ndarray | None, label: str,
                 bones: Sequence[tuple[int, int]]) -> np.ndarray:
    """Draw the reprojected skeleton (lines) and the 2D joints that were triangulated (circles) on an RGB image.

    Args:
        image: (H, W, 3) uint8 RGB.
        projected: (J, 2) reprojected 3D joints (NaN = missing).
        detected: (J, 2) 2D joints (NaN = missing) or None.
        label: text written in the corner.
        bones: (a, b) joint index pairs to draw (``adafuse.data.joints.skeleton_bones``).
    """
    import cv2

    img = np.ascontiguousarray(image.copy())
    scale = max(1, int(round(max(img.shape[:2]) / 800)))
    colors = _colors(len(bones))
    for (a, b), col in zip(bones, colors):
        pa, pb = projected[a], projected[b]
        if np.isfinite(pa).all() and np.isfinite(pb).all():
            cv2.line(img, tuple(int(round(x)) for x in pa), tuple(int(round(x)) for x in pb), col, 2 * scale,
                     cv2.LINE_AA)
    if detected is not None:
        for p in detected:
            if np.isfinite(p).all():
                cv2.circle(img, tuple(int(round(x)) for x in p), 4 * scale, (255, 255, 255), scale, cv2.LINE_AA)
    cv2.putText(img, label, (10 * scale, 30 * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale, (255, 255, 0), 2 * scale,
                cv2.LINE_AA)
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


def write_outputs(result: InferenceResult, out: Path, cams: Cameras, cfg: InferConfig,
                  reader: FrameReader | None) -> dict[str, str]:
    """Write JSON, NPZ, TRC, C3D, overlays and the 3D plot; returns name -> path."""
    paths: dict[str, str] = {}
    names = [export.MARKER_NAMES.get(n, n) for n in result.joint_names]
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
    up = "y" if cfg.world_up == "z" else "z"  # TRC for OpenSim is Y-up: rotate a Z-up world, keep a Y-up one
    paths["trc"] = str(export.write_trc(out / "joints3d.trc", result.joints, names, result.fps, first, up=up))
    paths["c3d"] = str(export.write_c3d(out / "joints3d.c3d", result.joints, names, result.fps, max(first, 0) + 1,
                                        up="z"))
    if cfg.plot:
        centers = cams.centers().double().numpy()
        paths["plot3d"] = str(plot_3d(out / "plot3d.png", result.joints, centers, result.camera_names,
                                      f"adafuse {result.method}: {len(result.frames)} frames",
                                      skeleton_bones(result.joint_names)))
    if cfg.overlays > 0 or cfg.overlay_video:
        paths.update(_write_overlays(result, out / "overlays", cams, cfg, reader))
    return paths


def _write_overlays(result: InferenceResult, folder: Path, cams: Cameras, cfg: InferConfig,
                    reader: FrameReader | None) -> dict[str, str]:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    T, V = len(result.frames), len(result.camera_names)
    proj = cams.to(dtype=torch.float64).project(
        torch.from_numpy(result.joints).unsqueeze(1).expand(T, V, -1, 3)).numpy()  # (T, V, J, 2)
    shown = result.detections[..., :2] if result.detections is not None else result.joints_2d
    sizes = cams.size.long().tolist()
    picks = set(np.linspace(0, T - 1, min(cfg.overlays, T)).round().astype(int).tolist()) if cfg.overlays > 0 else set()
    todo = range(T) if cfg.overlay_video else sorted(picks)
    writers: dict[int, Any] = {}
    paths: dict[str, str] = {}
    err = np.where(result.used, result.reprojection_error, np.nan)
    bones = skeleton_bones(result.joint_names)
    for t in todo:
        imgs = reader.read(result.indices[t]) if reader is not None else [None] * V
        for v in range(V):
            img = imgs[v]
            if img is None:
                w, h = sizes[v]
                img = np.full((h, w, 3), 40, np.uint8)
            e = err[t, v]
            e = float(np.nanmean(e)) if np.isfinite(e).any() else float("nan")
            label = f"{result.camera_names[v]} frame {result.frames[t]} err {e:.1f}px"
            drawn = draw_overlay(img, proj[t, v], shown[t, v], label, bones)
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
