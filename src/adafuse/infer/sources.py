"""Where the frames come from: the inputs of a run, camera matching, 2D keypoint files, videos and images.

- ``InferenceInputs``: calibration, output folder, and keypoints / videos / images;
- ``match_cameras``: which calibrated camera each input belongs to;
- ``load_keypoint_sequence``: OpenPose JSON folders or NumPy arrays of every camera, frames lined up;
- ``FrameReader``: synchronised RGB frames of V videos or image folders.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from adafuse.errors import AdafuseError
from adafuse.io import keypoints as kpio
from adafuse.models.demo_data import _present, demo_paths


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


def demo_inputs(out: str | Path, mode: str = "keypoints", root: str | Path | None = None):
    """``InferenceInputs`` for the fetched demo: ``mode`` ``"keypoints"`` (OpenPose JSON, videos as overlay
    background) or ``"videos"`` (the pretrained backbone on the videos). Use with ``InferConfig(fps=60.0, ...)``.

    Raises ``AdafuseError`` naming the fetch command when the demo is not there.
    """
    p = demo_paths(root)
    need = ["keypoints"] if mode == "keypoints" else ["videos"] if mode == "videos" else None
    if need is None:
        raise AdafuseError(f"mode must be 'keypoints' or 'videos', got {mode!r}")
    if not (_present(Path(p["root"]), need[0]) and Path(p["calib"]).is_file()):
        raise AdafuseError(f"the Pose2Sim demo is not in {p['root']}: run `adafuse models fetch pose2sim-demo`")
    videos = [v for v in p["videos"] if Path(v).is_file()]
    if mode == "keypoints":
        return InferenceInputs(p["calib"], out, keypoints=[p["pose"]], videos=videos if len(videos) == 4 else ())
    return InferenceInputs(p["calib"], out, videos=videos)
