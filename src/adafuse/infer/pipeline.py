"""3D poses from your own calibrated cameras: keypoints, videos or images in; joints, exports and plots out.

``run_inference(config)`` is the whole job (``adafuse infer`` is a thin CLI over it):

1. cameras from the calibration file (``adafuse.io.calibration.load_calibration``), matched to the inputs by the
   camera numbers in their names (``cam01_json`` <-> ``cam_01``), else by order;
2. per frame and view one person box and heatmaps:
   - keypoints mode (OpenPose JSON folders or NumPy arrays): one detection per view is chosen
     (``adafuse.infer.association``), mapped to our 15 joints (``adafuse.io.keypoints``), and rendered as
     Gaussian heatmaps (peak = confidence) in a crop around the person's keypoints;
   - video / image mode: the pretrained backbone (``adafuse.models``) on a box from the given keypoints, from the
     previous frame's 3D pose projected into the view, or from the person detector;
3. fusion (``adafuse.fusion.fuse``: AdaFuse, ScoreFuse, HeuristicFuse, NoFuse), soft-argmax joints back to image
   pixels, weighted DLT or RANSAC triangulation (``adafuse.geometry.triangulation``);
4. optional gap interpolation and zero-lag Butterworth filter (``adafuse.infer.filter``);
5. outputs in ``out``: ``joints3d.json``, ``joints3d.npz``, ``joints3d.trc`` (OpenSim, Y-up), ``joints3d.c3d``,
   ``summary.json`` (per-camera reprojection errors, cameras used per joint), ``overlays/`` (JPEG frames and, on
   request, one MP4 per camera) and ``plot3d.png``.

A camera or frame that cannot be used (no person, no file, a reading error) is reported once in a message and the
run goes on with the rest.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from adafuse.config.infer import METHODS, PERSON_SELECTIONS, InferConfig
from adafuse.data.joints import OCCLUSION_PERSON, OCCLUSION_PERSON_BONES
from adafuse.errors import AdafuseError
from adafuse.geometry.camera import Cameras
from adafuse.io import keypoints as kpio

JOINTS = OCCLUSION_PERSON


@dataclass
class InferenceInputs:
    """What to reconstruct.

    Attributes:
        calib: calibration file (any format ``adafuse.io.calibration.load_calibration`` reads).
        out: output folder.
        keypoints: OpenPose JSON folders (one per camera, or one folder holding one sub-folder per camera) or
            NumPy files (one (T, V, K, 3) array or one (T, K, 3) per camera).
        videos: one video per camera (images for the backbone, or backgrounds of the overlays in keypoints mode).
        images: a folder with one sub-folder of images per camera (frames matched by sorted order).
    """

    calib: str | Path
    out: str | Path
    keypoints: Sequence[str | Path] = ()
    videos: Sequence[str | Path] = ()
    images: str | Path | None = None


@dataclass
class InferenceResult:
    """Everything one run produced (arrays as NumPy; T frames, V cameras, J = 15 joints).

    Attributes:
        joints: (T, J, 3) final world joints in metres (filtered when a filter was asked for), NaN = missing.
        joints_raw: (T, J, 3) triangulated joints before any filter.
        valid: (T, J) bool, triangulated in this frame.
        n_views: (T, J) cameras used per joint.
        used: (T, V, J) bool, camera used for the joint.
        joints_2d: (T, V, J, 2) fused 2D joints in image pixels (what was triangulated).
        confidence: (T, V, J) fused heatmap confidence.
        reprojection_error: (T, V, J) pixels between the 3D joint's projection and the fused 2D joints.
        detections: (T, V, J, 3) the input 2D detections in our joints (keypoints mode), else None.
        reprojection_error_input: (T, V, J) pixels to the input detections (keypoints mode), else None.
        frames: T frame numbers; indices: their positions in the input sequence (video frame index);
        camera_names: V names; joint_names: J names.
        fps: frame rate; method: the method that ran.
        summary: the summary dict written to summary.json.
        outputs: output name -> path.
        messages: what could not be used, one line each.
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


# ---- camera matching --------------------------------------------------------------------------------------------

def _number(name: str) -> int | None:
    nums = re.findall(r"\d+", Path(str(name)).name)
    return int(nums[-1]) if nums else None


def match_cameras(calib_names: Sequence[str], input_names: Sequence[str]) -> tuple[list[int], str]:
    """Index of the calibrated camera for each input (folder, video), and how they were matched.

    By equal names, else by the last number in the names (``cam01_json`` <-> ``cam_01``), else by order when the
    counts agree. Raises ``AdafuseError`` naming both lists when none of these works.
    """
    calib_names = list(calib_names)
    stems = [Path(str(n)).stem.replace("_json", "") for n in input_names]
    if all(s in calib_names for s in stems) and len(set(stems)) == len(stems):
        return [calib_names.index(s) for s in stems], "by name"
    cn = [_number(n) for n in calib_names]
    inn = [_number(n) for n in input_names]
    if None not in cn and None not in inn and len(set(cn)) == len(cn) and len(set(inn)) == len(inn):
        if set(inn) <= set(cn):
            return [cn.index(i) for i in inn], "by camera number"
    if len(calib_names) == len(input_names):
        return list(range(len(input_names))), "by order"
    raise AdafuseError(
        f"cannot match {len(input_names)} inputs {list(input_names)} to the {len(calib_names)} calibrated cameras "
        f"{calib_names}: give one input per camera, named with the camera numbers"
    )


# ---- sources ------------------------------------------------------------------------------------------------------

def _expand_keypoint_inputs(paths: Sequence[str | Path]) -> tuple[str, list[Path]]:
    """('json', folders) or ('numpy', files)."""
    paths = [Path(p) for p in paths]
    for p in paths:
        if not p.exists():
            raise AdafuseError(f"{p}: keypoints not found")
    if all(p.is_file() and p.suffix in (".npy", ".npz") for p in paths):
        return "numpy", paths
    if len(paths) == 1 and paths[0].is_dir() and not any(paths[0].glob("*.json")):
        subs = sorted(d for d in paths[0].iterdir() if d.is_dir() and any(d.glob("*.json")))
        if not subs:
            raise AdafuseError(f"{paths[0]}: no OpenPose .json files in it or in its sub-folders")
        return "json", subs
    if all(p.is_dir() for p in paths):
        return "json", paths
    raise AdafuseError(f"keypoints must be OpenPose JSON folders or .npy/.npz files, got {[str(p) for p in paths]}")


@dataclass
class KeypointSequence:
    """Detections of every camera: frames[t] and for each view a list over frames of (P, K, 3) candidates."""

    frames: list[int]
    per_view: list[list[np.ndarray]]
    names: list[str]
    skeleton: str


def load_keypoint_sequence(paths: Sequence[str | Path], skeleton: str = "auto",
                           messages: list[str] | None = None) -> KeypointSequence:
    """Read keypoints of all cameras and line the frames up (a frame a camera lacks has no detection there)."""
    messages = [] if messages is None else messages
    kind, items = _expand_keypoint_inputs(paths)
    if kind == "numpy":
        arr = kpio.load_numpy_keypoints(items)  # (T, V, K, 3)
        names = [p.stem for p in items] if len(items) > 1 else [f"cam{v + 1:02d}" for v in range(arr.shape[1])]
        frames = list(range(arr.shape[0]))
        per_view = [[arr[t, v][None] for t in range(arr.shape[0])] for v in range(arr.shape[1])]
        sample = arr
    else:
        seqs, kept = [], []
        for d in items:
            try:
                seqs.append(kpio.read_openpose_folder(d))
                kept.append(d)
            except AdafuseError as exc:  # one unreadable camera does not stop the run
                messages.append(f"keypoints {d.name}: {exc}; this camera is left out, the run goes on")
        if len(kept) < 2:
            raise AdafuseError(f"fewer than 2 readable keypoint folders among {[str(d) for d in items]}")
        items = kept
        names = [d.name for d in items]
        frames = sorted(set().union(*[set(n) for _, n in seqs]))
        Ks = {f.shape[1] for fr, _ in seqs for f in fr if f.shape[0]}
        if len(Ks) != 1:
            raise AdafuseError(f"keypoint folders disagree on keypoints per person ({sorted(Ks)}) or hold none")
        K = Ks.pop()
        per_view = []
        for (fr, nums), name in zip(seqs, names):
            by = dict(zip(nums, fr))
            missing = [n for n in frames if n not in by]
            if missing:
                messages.append(f"camera {name}: no keypoint file for {len(missing)} frame(s) (first {missing[0]}); "
                                "treated as no detection")
            per_view.append([by.get(n, np.zeros((0, K, 3))) for n in frames])
        sample = np.concatenate([f for v in per_view for f in v if f.shape[0]], 0)
    if skeleton == "auto":
        skeleton = kpio.guess_skeleton(sample)
    else:
        kpio.skeleton_names(skeleton)
        want = len(kpio.skeleton_names(skeleton))
        if sample.shape[-2] != want:
            raise AdafuseError(f"skeleton {skeleton} has {want} keypoints but the files hold {sample.shape[-2]}")
    return KeypointSequence(frames, per_view, names, skeleton)


def _open_videos(paths: Sequence[str | Path]):
    import cv2

    caps = []
    for p in paths:
        if not Path(p).is_file():
            raise AdafuseError(f"{p}: video not found")
        cap = cv2.VideoCapture(str(p))
        if not cap.isOpened():
            raise AdafuseError(f"{p}: cannot be opened as a video (OpenCV)")
        caps.append(cap)
    return caps


class FrameReader:
    """Synchronised RGB frames of V videos or V image folders (frame t = t-th frame / sorted file of each)."""

    IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")

    def __init__(self, videos: Sequence[str | Path] = (), images: str | Path | None = None) -> None:
        import cv2

        self._cv2 = cv2
        self.names: list[str]
        self.fps: float | None = None
        if videos:
            self.kind = "video"
            self.caps = _open_videos(videos)
            self.names = [Path(p).stem for p in videos]
            counts = [int(c.get(cv2.CAP_PROP_FRAME_COUNT)) for c in self.caps]
            self.length = min(counts) if all(n > 0 for n in counts) else None
            rates = [c.get(cv2.CAP_PROP_FPS) for c in self.caps]
            self.fps = float(rates[0]) if rates and rates[0] > 0 else None
            self._next = 0
        elif images is not None:
            self.kind = "images"
            root = Path(images)
            if not root.is_dir():
                raise AdafuseError(f"{root}: image folder not found")
            subs = sorted(d for d in root.iterdir() if d.is_dir())
            if not subs:
                raise AdafuseError(f"{root}: expected one sub-folder of images per camera")
            self.files = [sorted(f for f in d.iterdir() if f.suffix.lower() in self.IMAGE_EXT) for d in subs]
            self.names = [d.name for d in subs]
            empty = [n for n, f in zip(self.names, self.files) if not f]
            if empty:
                raise AdafuseError(f"{root}: no images in {empty}")
            self.length = min(len(f) for f in self.files)
        else:
            raise AdafuseError("give videos or an image folder")

    def read(self, t: int) -> list[np.ndarray | None]:
        """RGB frames (H, W, 3) uint8 of every camera at index t (None where a camera has no readable frame)."""
        cv2 = self._cv2
        out: list[np.ndarray | None] = []
        if self.kind == "video":
            for cap in self.caps:
                if t != self._next:
                    cap.set(cv2.CAP_PROP_POS_FRAMES, t)
                ok, img = cap.read()
                out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if ok else None)
            self._next = t + 1
            return out
        for files in self.files:
            img = cv2.imread(str(files[t])) if t < len(files) else None
            out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img is not None else None)
        return out

    def close(self) -> None:
        if self.kind == "video":
            for c in self.caps:
                c.release()


# ---- core: heatmaps -> fusion -> triangulation ------------------------------------------------------------------

def _fusion():
    try:
        from adafuse.fusion import fuse, to_image
    except ImportError as exc:
        raise AdafuseError(f"adafuse.fusion is not available in this build ({exc})") from exc
    return fuse, to_image


def _fusion_config():
    try:
        from adafuse.config.fusion import FusionConfig
    except ImportError:
        return None
    return FusionConfig()


def shipped_weight_net() -> Path | None:
    """The weight-net checkpoint shipped in the package (``adafuse/assets/**/weight_net*.pt``), or None."""
    from importlib import resources

    try:
        root = Path(str(resources.files("adafuse") / "assets"))
    except (ModuleNotFoundError, TypeError):
        return None
    found = sorted(root.rglob("weight_net*.pt")) if root.is_dir() else []
    return found[0] if found else None


def load_weight_net(path: str | Path | None, device: str = "cpu") -> tuple[Any, Any] | None:
    """The AdaFuse weight network and its fusion config, from ``path`` or the shipped checkpoint; None if neither.

    Checkpoints are those of ``adafuse train fusion`` (``adafuse.train.fusion.load_weight_net``).
    """
    path = Path(path) if path else shipped_weight_net()
    if path is None:
        return None
    if not path.is_file():
        raise AdafuseError(f"{path}: weight-net checkpoint not found")
    try:
        from adafuse.train.fusion import load_weight_net as load
    except ImportError as exc:
        raise AdafuseError(f"cannot load AdaFuse weights in this build ({exc})") from exc
    net, fusion_config, _ = load(path)
    return net.to(device).eval(), fusion_config


def reconstruct(
    method: str,
    cams: Cameras,
    heatmaps: Tensor,
    affine: Tensor,
    fusion_config: Any = None,
    weight_net: Any = None,
    triangulation_weights: str = "confidence",
    ransac_threshold_px: float = 20.0,
    seed: int = 0,
    view_ok: Tensor | None = None,
) -> dict[str, Tensor]:
    """Fuse heatmaps and triangulate, for a batch of frames.

    Args:
        method: ``adafuse``, ``scorefuse``, ``heuristicfuse``, ``nofuse`` or ``ransac``.
        cams: image cameras (V,) or (B, V).
        heatmaps: (B, V, J, h, w).
        affine: (B, V, 3, 3) image pixels -> heatmap pixels.
        triangulation_weights: ``confidence`` (fused peak where usable) or ``usable`` (0/1).
        view_ok: (B, V) bool, False for a view without a person box in that frame: its heatmaps (zeros) still
            take part in the fusion of the others, but its own fused joints, which other views' epipolar lines
            alone would place, are not triangulated.

    Returns:
        dict with ``points`` (B, J, 3), ``valid`` (B, J), ``n_views`` (B, J), ``used`` (B, V, J),
        ``joints_2d`` (B, V, J, 2) image pixels, ``confidence`` (B, V, J), ``reprojection_error`` (B, V, J).
    """
    from adafuse.geometry.triangulation import triangulate, triangulate_ransac

    fuse, to_image = _fusion()
    B, V, J, h, w = heatmaps.shape
    cams_b = cams if len(cams.shape) == 2 else cams.expand(B, V)
    cams_b = cams_b.to(dtype=heatmaps.dtype, device=heatmaps.device)
    cams_hm = cams_b.transform_image(affine.to(heatmaps.dtype), (w, h))
    fmethod = "nofuse" if method == "ransac" else method
    cfg = fusion_config if fusion_config is not None else _fusion_config()
    with torch.no_grad():
        out = fuse(fmethod, heatmaps, cams_hm, cfg, weight_net if fmethod == "adafuse" else None)
        j2d = to_image(out.joints, affine.to(out.joints.dtype))
        usable = out.usable.bool() & torch.isfinite(j2d).all(-1)
        if view_ok is not None:
            usable = usable & view_ok.to(usable.device).unsqueeze(-1)
        conf = out.confidence
        if triangulation_weights == "usable":
            wts = usable.to(torch.float64)
        else:
            wts = torch.where(usable, conf.to(torch.float64).clamp_min(1e-6), torch.zeros((), dtype=torch.float64))
        pts = j2d.to(torch.float64)
        cams64 = cams_b.to(dtype=torch.float64)
        if method == "ransac":
            tri = triangulate_ransac(cams64, pts, wts, threshold_px=ransac_threshold_px, seed=seed)
        else:
            tri = triangulate(cams64, pts, wts)
    used = tri.inliers.bool() & tri.valid.unsqueeze(-2)
    return {
        "points": tri.points, "valid": tri.valid.bool(), "n_views": tri.n_views, "used": used,
        "joints_2d": pts, "confidence": conf, "reprojection_error": tri.reprojection_error,
    }


# ---- person boxes ------------------------------------------------------------------------------------------------

def boxes_from_projection(cams: Cameras, joints: Tensor, head_margin: float = 0.25, motion_margin: float = 0.3
                          ) -> Tensor:
    """Person boxes from a 3D pose projected into each view (head, feet and motion margins added).

    Args:
        cams: (V,) image cameras.
        joints: (J, 3) world joints (NaN = missing).
        head_margin: the box grows upwards by this fraction of its height (our joints stop at the neck).
        motion_margin: every side grows by this fraction of the box's longer side, for the motion until the next
            frame: a box as tight as the last pose cuts off limbs that move out of it, and the next pose, seen
            through that box, shrinks further (measured on the demo's rendered get-up clip, nofuse: MPJPE 455 mm
            with no margin, 122 mm with 0.15, 93 mm with 0.3, 87 mm with the detector on every frame).

    Returns:
        (V, 4) boxes x0, y0, x1, y1; NaN where fewer than 4 joints project in front of the camera.
    """
    uv = cams.project(joints.to(cams.dtype).unsqueeze(0).expand(len(cams), -1, -1))  # (V, J, 2)
    ok = torch.isfinite(uv).all(-1)
    big = torch.full_like(uv[..., 0], float("inf"))
    x0 = torch.where(ok, uv[..., 0], big).amin(-1)
    y0 = torch.where(ok, uv[..., 1], big).amin(-1)
    x1 = torch.where(ok, uv[..., 0], -big).amax(-1)
    y1 = torch.where(ok, uv[..., 1], -big).amax(-1)
    hgt = (y1 - y0).clamp_min(1.0)
    pad = motion_margin * torch.maximum(hgt, (x1 - x0).clamp_min(1.0))
    box = torch.stack([x0 - pad, y0 - head_margin * hgt - pad, x1 + pad, y1 + 0.05 * hgt + pad], -1)
    enough = ok.sum(-1) >= 4
    return torch.where(enough.unsqueeze(-1), box, torch.full_like(box, float("nan")))


# ---- summary -----------------------------------------------------------------------------------------------------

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


def draw_overlay(image: np.ndarray, projected: np.ndarray, detected: np.ndarray | None, label: str) -> np.ndarray:
    """Draw the reprojected skeleton (lines) and the 2D joints that were triangulated (circles) on an RGB image.

    Args:
        image: (H, W, 3) uint8 RGB.
        projected: (J, 2) reprojected 3D joints (NaN = missing).
        detected: (J, 2) 2D joints (NaN = missing) or None.
        label: text written in the corner.
    """
    import cv2

    img = np.ascontiguousarray(image.copy())
    scale = max(1, int(round(max(img.shape[:2]) / 800)))
    colors = _colors(len(OCCLUSION_PERSON_BONES))
    for (a, b), col in zip(OCCLUSION_PERSON_BONES, colors):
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
            n_poses: int = 5) -> Path:
    """Save a 3D plot with matplotlib's Agg backend: a few poses of the sequence close up, and the whole rig.

    Args:
        joints: (T, J, 3) world joints (NaN = missing).
        centers: (V, 3) camera centres, or None.
        names: V camera names.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from adafuse.io.atomic import atomic_open

    fig = plt.figure(figsize=(14, 7))
    good = np.flatnonzero(np.isfinite(joints).all(-1).sum(-1) >= joints.shape[1] // 2)
    pick = good[np.linspace(0, len(good) - 1, min(n_poses, len(good))).round().astype(int)] if len(good) else []
    cmap = plt.get_cmap("viridis")
    pts = joints[np.isfinite(joints).all(-1)]
    for panel, with_cams in ((1, False), (2, True)):
        ax = fig.add_subplot(1, 2, panel, projection="3d")
        for k, t in enumerate(pick):
            col = cmap(k / max(len(pick) - 1, 1))
            for a, b in OCCLUSION_PERSON_BONES:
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

def _resolve_method(cfg: InferConfig, say: Callable[[str], None]) -> tuple[str, Any]:
    if cfg.method not in METHODS:
        raise AdafuseError(f"method {cfg.method!r} is not known; use one of {list(METHODS)}")
    if cfg.method in ("auto", "adafuse"):
        loaded = load_weight_net(cfg.weights, cfg.device)
        if loaded is not None:
            return "adafuse", loaded
        if cfg.method == "adafuse":
            raise AdafuseError("method adafuse needs the fusion weight network, which is not available here "
                               "(give --weights CKPT, or use --method scorefuse)")
        say("no AdaFuse weight network available: using ScoreFuse (no training needed)")
        return "scorefuse", None
    return cfg.method, None


def _load_calibration(path: str | Path) -> Cameras:
    try:
        from adafuse.io.calibration import load_calibration
    except ImportError as exc:
        raise AdafuseError(f"adafuse.io.calibration is not available in this build ({exc})") from exc
    return load_calibration(path)


def _in_range(frames: Sequence[int], rng: tuple[int, int] | None) -> list[int]:
    if rng is None:
        return list(range(len(frames)))
    lo, hi = rng
    return [i for i, f in enumerate(frames) if lo <= f <= hi]


def run_inference(
    inputs: InferenceInputs,
    config: InferConfig | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> InferenceResult:
    """Reconstruct the 3D pose in every frame and write the outputs (see the module docstring).

    Args:
        inputs: calibration, output folder and the keypoints / videos / images.
        config: ``InferConfig`` (defaults when None).
        progress: show a tqdm progress bar.
        log: where messages go (default: stderr, through tqdm).

    Returns:
        ``InferenceResult`` (arrays, summary, output paths, messages).
    """
    from tqdm import tqdm

    cfg = config or InferConfig()
    if cfg.person not in PERSON_SELECTIONS:
        raise AdafuseError(f"person selection {cfg.person!r} is not known; use one of {list(PERSON_SELECTIONS)}")
    if cfg.triangulation_weights not in ("confidence", "usable"):
        raise AdafuseError(f"triangulation_weights must be confidence or usable, got {cfg.triangulation_weights!r}")
    messages: list[str] = []

    def say(msg: str) -> None:
        messages.append(msg)
        (log or (lambda m: tqdm.write(f"adafuse infer: {m}", file=sys.stderr)))(msg)

    t_start = time.perf_counter()
    out_dir = Path(inputs.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    cams_all = _load_calibration(inputs.calib)
    calib_names = list(cams_all.names) or [f"cam{v + 1:02d}" for v in range(len(cams_all))]
    if not inputs.keypoints and not inputs.videos and inputs.images is None:
        raise AdafuseError("give --keypoints, --videos or --images")

    reader = FrameReader(inputs.videos, inputs.images) if (inputs.videos or inputs.images is not None) else None
    seq = None
    if inputs.keypoints:
        notes: list[str] = []
        seq = load_keypoint_sequence(inputs.keypoints, cfg.skeleton, notes)
        for m in notes:
            say(m)
        idx, how = match_cameras(calib_names, seq.names)
        say_names = ", ".join(f"{n} -> {calib_names[i]}" for n, i in zip(seq.names, idx))
        say(f"keypoints ({seq.skeleton}, {len(seq.frames)} frames) matched to cameras {how}: {say_names}")
        frames = seq.frames
    else:
        idx, how = match_cameras(calib_names, reader.names)
        say(f"{reader.kind} matched to cameras {how}: " + ", ".join(f"{n} -> {calib_names[i]}" for n, i in zip(reader.names, idx)))
        if reader.length is None:
            raise AdafuseError("cannot tell the number of frames of the videos")
        frames = list(range(reader.length))
    if reader is not None and seq is not None:
        ridx, _ = match_cameras(calib_names, reader.names)
        if ridx != idx:
            raise AdafuseError(f"videos {reader.names} and keypoints {seq.names} are not of the same cameras in order")
    method, weight_net = _resolve_method(cfg, say)
    cams = cams_all[torch.tensor(idx)]
    names = [calib_names[i] for i in idx]
    unused = [n for n in calib_names if n not in names]
    if unused:
        say(f"calibrated camera(s) {unused} have no input and are not used")
    V, J = len(idx), len(JOINTS)
    if V < 2:
        raise AdafuseError(f"need at least 2 cameras, got {V}")
    fps = float(cfg.fps or (reader.fps if reader is not None and reader.fps else 0) or 30.0)
    if not cfg.fps and not (reader is not None and reader.fps):
        say(f"frame rate not given: assuming {fps:g} fps (--fps)")
    sel = _in_range(frames, cfg.frames)
    frames = [frames[i] for i in sel]
    T = len(frames)
    if T == 0:
        raise AdafuseError(f"no frames to process (frame range {cfg.frames})")

    res = {
        "points": np.full((T, J, 3), np.nan), "valid": np.zeros((T, J), bool), "n_views": np.zeros((T, J), int),
        "used": np.zeros((T, V, J), bool), "joints_2d": np.full((T, V, J, 2), np.nan),
        "confidence": np.zeros((T, V, J)), "reprojection_error": np.full((T, V, J), np.nan),
    }
    dets = np.full((T, V, J, 3), np.nan) if seq is not None else None
    if dets is not None:
        dets[..., 2] = 0
    w_hm, h_hm = cfg.heatmap_size
    backbone = None
    if seq is None:
        backbone = _load_backbone(say)
    cams_f = cams.to(dtype=torch.float32)
    bar = tqdm(total=T, desc=f"adafuse infer ({method})", unit="frame", disable=not progress, file=sys.stderr)
    warned_views: set[tuple[int, str]] = set()

    def warn_view(v: int, what: str, t: int, left_out: bool = True) -> None:
        if (v, what) not in warned_views:
            warned_views.add((v, what))
            tail = "; it is left out there, the run goes on" if left_out else ""
            say(f"camera {names[v]}: {what} (first at frame {frames[t]}){tail}")

    if seq is not None:
        # 1. one detection per view and frame, in our joints
        boxes = np.full((T, V, 4), np.nan)
        for t, i in enumerate(sel):
            cand_raw = [seq.per_view[v][i] for v in range(V)]
            cand = [kpio.map_to_joints(c, seq.skeleton) if c.shape[0] else np.zeros((0, J, 3)) for c in cand_raw]
            for c in cand:
                low = ~(c[..., 2] >= cfg.min_confidence)
                c[..., 2] = np.where(low, 0.0, c[..., 2])
                c[..., :2] = np.where(low[..., None], np.nan, c[..., :2])
            if cfg.person == "multiview":
                picks, _ = _associate(cams, cand, cfg)
            else:
                prev = None
                picks = []
                for v in range(V):
                    if cfg.person == "previous" and t > 0:
                        prev = dets[t - 1, v] if np.isfinite(dets[t - 1, v, :, 0]).any() else None
                    picks.append(kpio.select_person(cand[v], cfg.person, prev, cfg.min_confidence)
                                 if cand[v].shape[0] else None)
            for v, p in enumerate(picks):
                if p is None:
                    if cand_raw[v].shape[0]:
                        warn_view(v, "its detections do not agree with the other cameras", t)
                    else:
                        warn_view(v, "no person detected", t)
                    continue
                dets[t, v] = cand[v][p]
                raw = cand_raw[v][p].copy()
                raw[..., 2] = np.where(raw[..., 2] >= cfg.min_confidence, raw[..., 2], 0.0)
                boxes[t, v] = kpio.person_boxes(raw[None], 0.0)[0]
        # 2. heatmaps, fusion, triangulation in batches of frames
        for s in range(0, T, cfg.batch_size):
            e = min(T, s + cfg.batch_size)
            box = torch.from_numpy(boxes[s:e]).float()
            have = torch.isfinite(box).all(-1)
            full = torch.cat([torch.zeros_like(cams_f.size), cams_f.size], -1).expand_as(box)
            box = torch.where(have.unsqueeze(-1), box, full)
            A = kpio.box_affine(box, (w_hm, h_hm), cfg.box_padding)
            d = torch.from_numpy(dets[s:e]).float()
            conf = torch.where(have.unsqueeze(-1), torch.nan_to_num(d[..., 2]), torch.zeros_like(d[..., 2]))
            hm = kpio.keypoints_to_heatmaps(d[..., :2], conf, A, (w_hm, h_hm), cfg.sigma)
            _store(res, s, e, _reconstruct(method, cams, hm, A, weight_net, cfg, have))
            bar.update(e - s)
    else:
        assert reader is not None and backbone is not None
        detector = None
        prev_pose: Tensor | None = None
        sizes = cams.size.round().long().tolist()
        for t, i in enumerate(sel):
            imgs = reader.read(i)
            ok_views = [im is not None for im in imgs]
            for v, im in enumerate(imgs):
                if im is None:
                    warn_view(v, "no readable image", t)
                elif [im.shape[1], im.shape[0]] != sizes[v]:
                    warn_view(v, f"images are {im.shape[1]}x{im.shape[0]} but the calibration says "
                                 f"{sizes[v][0]}x{sizes[v][1]}; the calibration is used as it is", t, left_out=False)
            if sum(ok_views) < 2:
                say(f"frame {frames[t]}: fewer than 2 readable images; skipped")
                bar.update(1)
                continue
            H = max(im.shape[0] for im in imgs if im is not None)
            W = max(im.shape[1] for im in imgs if im is not None)
            batch = np.zeros((1, V, H, W, 3), np.uint8)
            for v, im in enumerate(imgs):
                if im is not None:
                    batch[0, v, : im.shape[0], : im.shape[1]] = im
            box = None
            redetect = prev_pose is None or bool(cfg.detector_every and t % cfg.detector_every == 0)
            if not redetect:
                box = boxes_from_projection(cams, prev_pose)
                if int(torch.isfinite(box).all(-1).sum()) < 2:
                    redetect = True
            if redetect:
                if detector is None:
                    detector = _load_detector()
                box = detect_boxes(detector, cams, batch[0], ok_views, cfg)
            have = torch.isfinite(box).all(-1) & torch.tensor(ok_views)
            for v in range(V):
                if not bool(have[v]):
                    warn_view(v, "no person found", t)
            if int(have.sum()) < 2:
                say(f"frame {frames[t]}: a person is found in fewer than 2 cameras; skipped")
                prev_pose = None
                bar.update(1)
                continue
            full = torch.cat([torch.zeros_like(cams_f.size), cams_f.size], -1)
            box = torch.where(have.unsqueeze(-1), box.float(), full).unsqueeze(0)
            hout = backbone(torch.from_numpy(batch), box)
            hm = hout.heatmaps * have.view(1, V, 1, 1, 1).to(hout.heatmaps.dtype)
            r = _reconstruct(method, cams, hm, hout.affine.float(), weight_net, cfg, have.unsqueeze(0))
            _store(res, t, t + 1, r)
            pose = torch.from_numpy(res["points"][t])
            prev_pose = pose if int(np.isfinite(res["points"][t]).all(-1).sum()) >= J // 2 else None
            bar.update(1)
    bar.close()

    skipped = int((~res["valid"].any(-1)).sum())
    if skipped:
        say(f"{skipped} of {T} frames have no triangulated joint (fewer than 2 usable cameras)")
    raw3d = res["points"].copy()
    final = raw3d
    if cfg.filter.type == "butterworth":
        from adafuse.infer.filter import butterworth, interpolate_gaps

        final = interpolate_gaps(raw3d, cfg.filter.interp_max_gap, cfg.filter.interp_kind)
        final = butterworth(final, fps, cfg.filter.cutoff_hz, cfg.filter.order)
    elif cfg.filter.type != "none":
        raise AdafuseError(f"filter {cfg.filter.type!r} is not known; use none or butterworth")
    err_in = None
    if dets is not None:
        proj = cams.to(dtype=torch.float64).project(torch.from_numpy(raw3d).unsqueeze(1).expand(T, V, J, 3))
        err_in = np.linalg.norm(proj.numpy() - dets[..., :2], axis=-1)
    result = InferenceResult(
        joints=final, joints_raw=raw3d, valid=res["valid"], n_views=res["n_views"], used=res["used"],
        joints_2d=res["joints_2d"], confidence=res["confidence"], reprojection_error=res["reprojection_error"],
        detections=dets, reprojection_error_input=err_in, frames=frames, indices=sel, camera_names=names,
        joint_names=list(JOINTS), fps=fps, method=method, messages=messages,
    )
    result.summary = summarize(result)
    result.summary["seconds"] = round(time.perf_counter() - t_start, 3)
    result.summary["config"] = _config_dict(cfg)
    result.outputs = write_outputs(result, out_dir, cams, cfg, reader)
    result.summary["outputs"] = result.outputs
    from adafuse.io.export import write_json

    write_json(out_dir / "summary.json", result.summary)
    if reader is not None:
        reader.close()
    return result


def _config_dict(cfg: InferConfig) -> dict[str, Any]:
    from adafuse.config.base import config_to_dict

    return config_to_dict(cfg)


def _associate(cams: Cameras, cand: list[np.ndarray], cfg: InferConfig) -> tuple[list[int | None], np.ndarray]:
    from adafuse.infer.association import associate_multiview

    return associate_multiview(cams, cand, cfg.min_confidence, cfg.association_max_px)


def _reconstruct(method: str, cams: Cameras, hm: Tensor, A: Tensor, weight_net: Any, cfg: InferConfig,
                 view_ok: Tensor | None = None) -> dict:
    """``reconstruct`` on the configured device; ``weight_net`` is None or (net, its fusion config)."""
    dev = torch.device(cfg.device)
    net, fcfg = weight_net if weight_net is not None else (None, None)
    if fcfg is None:
        fcfg = _fusion_config()
    if fcfg is not None and abs(fcfg.sigma - cfg.sigma) > 1e-9 and weight_net is None:
        fcfg = dataclasses.replace(fcfg, sigma=cfg.sigma)  # the soft-argmax window follows the rendered sigma
    r = reconstruct(method, cams.to(device=dev), hm.to(dev), A.to(dev), fcfg, net,
                    cfg.triangulation_weights, cfg.ransac_threshold_px, cfg.seed, view_ok)
    return {k: v.detach().cpu() for k, v in r.items()}


def _store(res: dict[str, np.ndarray], s: int, e: int, r: dict[str, Tensor]) -> None:
    res["points"][s:e] = r["points"].double().numpy()
    res["valid"][s:e] = r["valid"].numpy()
    res["n_views"][s:e] = r["n_views"].numpy()
    res["used"][s:e] = r["used"].numpy()
    res["joints_2d"][s:e] = r["joints_2d"].double().numpy()
    res["confidence"][s:e] = r["confidence"].double().numpy()
    res["reprojection_error"][s:e] = r["reprojection_error"].double().numpy()


def _load_backbone(say: Callable[[str], None]):
    try:
        from adafuse.models.pretrained import BlazePose
    except ImportError as exc:
        raise AdafuseError(f"the pretrained backbone is not available in this build ({exc})") from exc
    return BlazePose()


def _load_detector():
    from adafuse.infer.detector import PersonDetector

    return PersonDetector()


def detect_boxes(detector: Any, cams: Cameras, images: np.ndarray, ok_views: Sequence[bool],
                 cfg: InferConfig) -> Tensor:
    """(V, 4) person boxes from the person detector; with several persons in a view, the one whose mid-hip and
    mid-shoulder agree with the other views (multi-view association); NaN where none is found."""
    from adafuse.infer.association import associate_multiview
    from adafuse.infer.detector import detections_to_candidates

    V = len(ok_views)
    dets = [detector.detect_image(images[v]) if ok_views[v] else None for v in range(V)]
    cand = [detections_to_candidates(d, len(JOINTS), JOINTS.index("root"), JOINTS.index("neck")) if d is not None
            else np.zeros((0, len(JOINTS), 3)) for d in dets]
    many = any(c.shape[0] > 1 for c in cand)
    picks: list[int | None]
    if many:
        # detector keypoints are rough: a looser threshold than for 2D joints
        picks, _ = associate_multiview(cams, cand, 0.0, 2 * cfg.association_max_px)
    else:
        picks = [0 if c.shape[0] else None for c in cand]
    out = torch.full((V, 4), float("nan"))
    for v, p in enumerate(picks):
        if p is not None and dets[v] is not None:
            out[v] = torch.from_numpy(dets[v].boxes[p]).float()
    return out


def write_outputs(result: InferenceResult, out: Path, cams: Cameras, cfg: InferConfig,
                  reader: FrameReader | None) -> dict[str, str]:
    """Write JSON, NPZ, TRC, C3D, overlays and the 3D plot; returns name -> path."""
    from adafuse.io import export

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
                                      f"adafuse {result.method}: {len(result.frames)} frames"))
    if cfg.overlays > 0 or cfg.overlay_video:
        paths.update(_write_overlays(result, out / "overlays", cams, cfg, reader))
    return paths


def _write_overlays(result: InferenceResult, folder: Path, cams: Cameras, cfg: InferConfig,
                    reader: FrameReader | None) -> dict[str, str]:
    import cv2

    from adafuse.io.atomic import atomic_open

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
            drawn = draw_overlay(img, proj[t, v], shown[t, v], label)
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


def config_from_args(args: Any) -> tuple[InferenceInputs, InferConfig]:
    """Build inputs and config from ``adafuse infer`` arguments (a config file first, then flags)."""
    from adafuse.config.base import load_config

    cfg = load_config(args.config, InferConfig) if getattr(args, "config", None) else InferConfig()
    changes: dict[str, Any] = {}
    for key in ("method", "skeleton", "person", "min_confidence", "batch_size", "fps", "triangulation_weights",
                "ransac_threshold_px", "world_up", "overlays", "weights", "device", "seed", "detector_every"):
        val = getattr(args, key, None)
        if val is not None:
            changes[key] = val
    if getattr(args, "overlay_video", False):
        changes["overlay_video"] = True
    if getattr(args, "no_plot", False):
        changes["plot"] = False
    if getattr(args, "frames", None):
        changes["frames"] = tuple(args.frames)
    if getattr(args, "heatmap_size", None):
        changes["heatmap_size"] = (args.heatmap_size, args.heatmap_size)
    fchanges: dict[str, Any] = {}
    if getattr(args, "filter", None):
        fchanges["type"] = args.filter
    if getattr(args, "cutoff", None) is not None:
        fchanges["cutoff_hz"] = args.cutoff
    if getattr(args, "interp_gap", None) is not None:
        fchanges["interp_max_gap"] = args.interp_gap
    if fchanges:
        changes["filter"] = dataclasses.replace(cfg.filter, **fchanges)
    cfg = dataclasses.replace(cfg, **changes)
    inputs = InferenceInputs(calib=args.calib, out=args.out, keypoints=args.keypoints or (),
                             videos=args.videos or (), images=args.images)
    return inputs, cfg
