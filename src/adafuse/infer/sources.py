"""Where the frames come from: the inputs of a run, camera matching, 2D keypoint files, videos and images.

- ``InferenceInputs``: calibration, output folder, and keypoints / videos / images;
- ``match_cameras`` (``adafuse.io.matching``): which calibrated camera each input belongs to: an explicit
  ``--cameras`` mapping, equal names or equal camera numbers, never the sorted order;
- ``load_keypoint_sequence``: OpenPose JSON folders (frame numbers parsed strictly, ``adafuse.io.keypoints``) or
  NumPy arrays (``NUMPY_LAYOUT``, checked against the number of calibrated cameras) of every camera, frames lined
  up;
- ``project_inputs``: the inputs of every trial of a Pose2Sim trial or session folder (``adafuse.io.project``);
- ``FrameReader``: synchronised RGB frames of V videos or image folders.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from adafuse.errors import AdafuseError
from adafuse.io import keypoints as kpio
from adafuse.io.matching import match_cameras
from adafuse.io.project import camera_folders, find_trials, is_trial
from adafuse.models.demo_data import _present, demo_paths

__all__ = ["InferenceInputs", "match_cameras", "load_keypoint_sequence", "KeypointSequence", "FrameReader",
           "project_inputs", "demo_inputs"]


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
        cameras: ``{input name: calibrated camera name}`` for every input (``--cameras``), or None: matched by
            name or camera number (``adafuse.io.matching``).
    """

    calib: str | Path
    out: str | Path
    keypoints: Sequence[str | Path] = ()
    videos: Sequence[str | Path] = ()
    images: str | Path | None = None
    cameras: dict[str, str] | None = None


# ---- sources ------------------------------------------------------------------------------------------------------

def _expand_keypoint_inputs(paths: Sequence[str | Path]) -> tuple[str, list[Path]]:
    """('json', folders) or ('numpy', files)."""
    paths = [Path(p) for p in paths]
    for p in paths:
        if not p.exists():
            raise AdafuseError(f"{p}: keypoints not found")
    if all(p.is_file() and p.suffix in (".npy", ".npz") for p in paths):
        return "numpy", paths
    if len(paths) == 1 and is_trial(paths[0]):  # a Pose2Sim trial: its pose/ (or pose-2d/) camera folders
        return "json", camera_folders(paths[0])
    if len(paths) == 1 and paths[0].is_dir() and not any(paths[0].glob("*.json")):
        subs = sorted(d for d in paths[0].iterdir() if d.is_dir() and any(d.glob("*.json")))
        if not subs:
            raise AdafuseError(f"{paths[0]}: no OpenPose .json files in it or in its sub-folders (a Pose2Sim "
                               "trial holds them in pose/<camera>_json; a session: use --project)")
        return "json", subs
    if all(p.is_dir() for p in paths):
        return "json", paths
    raise AdafuseError(f"keypoints must be OpenPose JSON folders or .npy/.npz files, got {[str(p) for p in paths]}")


@dataclass
class KeypointSequence:
    """Detections of every camera: frames[t] and for each view a list over frames of (P, K, 3) candidates.

    ``names`` are the inputs' names (matched to the calibration), or None for one (T, V, K, 3) NumPy array, whose
    cameras are the calibration's in order; ``joint_names`` come from an .npz's ``joint_names`` (else None: the
    skeleton's names).
    """

    frames: list[int]
    per_view: list[list[np.ndarray]]
    names: list[str] | None
    skeleton: str
    joint_names: tuple[str, ...] | None = None


def _has_frames(folder: Path) -> bool:
    return any(not f.name.startswith("del_") for f in folder.glob("*.json"))


def _numpy_skeleton(names: tuple[str, ...] | None, sample: np.ndarray, skeleton: str) -> str:
    """The skeleton of NumPy keypoints: the one whose names ``names`` are, else given / guessed from K."""
    if names is not None:
        known = [k for k, v in kpio.SKELETONS.items() if tuple(v) == tuple(names)]
        if known and skeleton in ("auto", known[0]):
            return known[0]
    return kpio.guess_skeleton(sample) if skeleton == "auto" else skeleton


def load_keypoint_sequence(paths: Sequence[str | Path], skeleton: str = "auto",
                           messages: list[str] | None = None, n_cameras: int | None = None) -> KeypointSequence:
    """Read keypoints of all cameras and line the frames up (a frame a camera lacks has no detection there).

    A camera folder without any frame file is left out with a message; a folder whose frame numbers are unclear
    (a stray or duplicated file) or a malformed file is an error naming it: never renumbered, never dropped.

    Args:
        paths: OpenPose JSON folders, a folder of them, a Pose2Sim trial folder, or NumPy files
            (``kpio.NUMPY_LAYOUT``).
        skeleton: ``auto`` or a skeleton name.
        messages: where notes go.
        n_cameras: number of calibrated cameras (checks the camera axis of a NumPy array).
    """
    messages = [] if messages is None else messages
    kind, items = _expand_keypoint_inputs(paths)
    joint_names = None
    if kind == "numpy":
        loaded = kpio.load_numpy_input(items, n_cameras)
        arr, joint_names = loaded.keypoints, loaded.joint_names  # (T, V, K, 3)
        if len(items) == 1 and n_cameras is not None and arr.shape[1] != n_cameras:
            raise AdafuseError(f"{items[0]}: shape {arr.shape} has {arr.shape[1]} cameras but the calibration has "
                               f"{n_cameras}; one array holds every calibrated camera in order (else give one "
                               "(T, K, 3) file per camera, named after it)")
        names = [p.name for p in items] if len(items) > 1 else None
        frames = list(range(arr.shape[0]))
        per_view = [[arr[t, v][None] for t in range(arr.shape[0])] for v in range(arr.shape[1])]
        sample = arr
        skeleton = _numpy_skeleton(joint_names, sample, skeleton)
        if joint_names is not None and tuple(joint_names) == tuple(kpio.SKELETONS.get(skeleton, ())):
            joint_names = None  # the skeleton's own names
    else:
        empty = [d for d in items if not _has_frames(d)]
        for d in empty:
            messages.append(f"keypoints {d.name}: no OpenPose .json frame files; this camera is left out, the run "
                            "goes on")
        items = [d for d in items if _has_frames(d)]
        if len(items) < 2:
            raise AdafuseError(f"fewer than 2 keypoint folders with frame files among {[str(d) for d in paths]}")
        seqs = [kpio.read_openpose_folder(d) for d in items]  # strict: an error names the folder and files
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
    want = len(kpio.skeleton_names(skeleton))
    if sample.shape[-2] != want:
        raise AdafuseError(f"skeleton {skeleton} has {want} keypoints but the files hold {sample.shape[-2]}")
    return KeypointSequence(frames, per_view, names, skeleton, joint_names)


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


def project_inputs(project: str | Path, out: str | Path, calib: str | Path | None = None,
                   videos: bool = True) -> list[tuple[str, InferenceInputs]]:
    """The inputs of every trial of a Pose2Sim trial or session folder (``adafuse.io.project``).

    Args:
        project: a trial folder (holding ``pose/``) or a session / participant folder of trials.
        out: output folder; a session writes each trial into ``out/<trial name>``.
        calib: calibration file for every trial, or None: each trial's own (found as Pose2Sim does).
        videos: use the trial's ``videos/`` as overlay backgrounds when there is one per camera folder.

    Returns:
        [(trial name, ``InferenceInputs``)] in natural order.
    """
    trials = find_trials(project)
    many = len(trials) > 1
    runs = []
    for t in trials:
        vids = t.videos if videos and len(t.videos) == len(t.keypoints) else []
        runs.append((t.trial_name, InferenceInputs(calib or t.calibration, Path(out) / t.trial_name if many else out,
                                                   keypoints=t.keypoints, videos=vids)))
    return runs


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
