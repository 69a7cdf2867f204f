"""2D keypoints from other tools (OpenPose JSON, NumPy arrays): reading, skeletons, and mapping to our joints.

Skeletons (keypoint orders exactly as OpenPose and Pose2Sim's ``skeletons.py`` number them):

- ``BODY_25``  (OpenPose default): 0 Nose, 1 Neck, 2 RShoulder, 3 RElbow, 4 RWrist, 5 LShoulder, 6 LElbow,
  7 LWrist, 8 MidHip, 9 RHip, 10 RKnee, 11 RAnkle, 12 LHip, 13 LKnee, 14 LAnkle, 15 REye, 16 LEye, 17 REar,
  18 LEar, 19 LBigToe, 20 LSmallToe, 21 LHeel, 22 RBigToe, 23 RSmallToe, 24 RHeel.
- ``BODY_25B`` (OpenPose experimental, Pose2Sim's demo): the 17 COCO keypoints, then 17 Neck, 18 Head (top),
  19 LBigToe, 20 LSmallToe, 21 LHeel, 22 RBigToe, 23 RSmallToe, 24 RHeel.
- ``HALPE_26`` (AlphaPose / RTMPose, Pose2Sim's default): the 17 COCO keypoints, then 17 Head, 18 Neck, 19 Hip
  (mid-hip), 20 LBigToe, 21 RBigToe, 22 LSmallToe, 23 RSmallToe, 24 LHeel, 25 RHeel.
- ``COCO_17``: 0 Nose, 1 LEye, 2 REye, 3 LEar, 4 REar, 5 LShoulder, 6 RShoulder, 7 LElbow, 8 RElbow, 9 LWrist,
  10 RWrist, 11 LHip, 12 RHip, 13 LKnee, 14 RKnee, 15 LAnkle, 16 RAnkle.
- ``BLAZEPOSE``: MediaPipe's 33 landmarks (11/12 shoulders, 13/14 elbows, 15/16 wrists, 23/24 hips, 25/26 knees,
  27/28 ankles, left first).
- ``OCCLUSION_PERSON``: arrays already in our 15 joints (no mapping).

Mapping to the 15 joints of ``adafuse.data.joints.OCCLUSION_PERSON`` (``JOINT_SOURCES``):

- exact (one keypoint): rhip, rknee, rankle, lhip, lknee, lankle, lshoulder, lelbow, lwrist, rshoulder, relbow,
  rwrist in every skeleton; neck in BODY_25, BODY_25B and HALPE_26 (the "thorax" of Human3.6M sits where
  OpenPose puts its neck, between the shoulders); root in BODY_25 (MidHip) and HALPE_26 (Hip).
- derived (mean of keypoints): root = mean(LHip, RHip) in BODY_25B, COCO_17 and BLAZEPOSE; neck = mean(LShoulder,
  RShoulder) in COCO_17 and BLAZEPOSE; belly = mean(root, neck) in every skeleton (Human3.6M's spine joint lies about halfway
  between pelvis and thorax; no 2D detector has it). A derived joint's confidence is the smallest confidence
  of its sources, so it is missing whenever one source is.

Missing keypoints (OpenPose writes 0, 0, 0) have confidence 0 and coordinates NaN.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError, ShapeError

COCO_17_NAMES: tuple[str, ...] = (
    "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist",
    "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle",
)
SKELETONS: dict[str, tuple[str, ...]] = {
    "BODY_25": (
        "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip", "RHip",
        "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar", "LBigToe", "LSmallToe",
        "LHeel", "RBigToe", "RSmallToe", "RHeel",
    ),
    "BODY_25B": COCO_17_NAMES + ("Neck", "Head", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel"),
    "HALPE_26": COCO_17_NAMES + (
        "Head", "Neck", "Hip", "LBigToe", "RBigToe", "LSmallToe", "RSmallToe", "LHeel", "RHeel",
    ),
    "COCO_17": COCO_17_NAMES,
    # MediaPipe BlazePose's 33 landmarks (Pose2Sim's BLAZEPOSE)
    "BLAZEPOSE": (
        "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
        "left_ear", "right_ear", "mouth_left", "mouth_right", "LShoulder", "RShoulder", "LElbow", "RElbow",
        "LWrist", "RWrist", "left_pinky", "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb",
        "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "left_heel", "right_heel", "left_foot_index",
        "right_foot_index",
    ),
    # our own 15 joints (arrays already in adafuse's joint order: no mapping)
    "OCCLUSION_PERSON": OCCLUSION_PERSON,
}

# Our joint name -> source keypoint names (one name: exact; several: their mean). "belly" is derived after.
_COMMON = {
    "rhip": ("RHip",), "rknee": ("RKnee",), "rankle": ("RAnkle",), "lhip": ("LHip",), "lknee": ("LKnee",),
    "lankle": ("LAnkle",), "lshoulder": ("LShoulder",), "lelbow": ("LElbow",), "lwrist": ("LWrist",),
    "rshoulder": ("RShoulder",), "relbow": ("RElbow",), "rwrist": ("RWrist",),
}
JOINT_SOURCES: dict[str, dict[str, tuple[str, ...]]] = {
    "BODY_25": {**_COMMON, "root": ("MidHip",), "neck": ("Neck",)},
    "BODY_25B": {**_COMMON, "root": ("LHip", "RHip"), "neck": ("Neck",)},
    "HALPE_26": {**_COMMON, "root": ("Hip",), "neck": ("Neck",)},
    "COCO_17": {**_COMMON, "root": ("LHip", "RHip"), "neck": ("LShoulder", "RShoulder")},
    "BLAZEPOSE": {**_COMMON, "root": ("LHip", "RHip"), "neck": ("LShoulder", "RShoulder")},
}


def skeleton_names(skeleton: str) -> tuple[str, ...]:
    """Keypoint names of a skeleton; the error names the skeletons known."""
    key = skeleton.upper().replace("-", "_")
    if key == "COCO":
        key = "COCO_17"
    if key not in SKELETONS:
        raise AdafuseError(f"skeleton {skeleton!r} is not known; use one of {sorted(SKELETONS)}")
    return SKELETONS[key]


def _canonical(skeleton: str) -> str:
    skeleton_names(skeleton)
    key = skeleton.upper().replace("-", "_")
    return "COCO_17" if key == "COCO" else key


def mapping_matrix(skeleton: str) -> np.ndarray:
    """(15, K) averaging weights from a skeleton's K keypoints to our 15 joints (rows sum to 1).

    ``belly`` is the mean of the root and neck rows.
    """
    key = _canonical(skeleton)
    names = SKELETONS[key]
    if key == "OCCLUSION_PERSON":
        return np.eye(len(OCCLUSION_PERSON))
    index = {n: i for i, n in enumerate(names)}
    W = np.zeros((len(OCCLUSION_PERSON), len(names)))
    for j, joint in enumerate(OCCLUSION_PERSON):
        if joint == "belly":
            continue
        src = JOINT_SOURCES[key][joint]
        for s in src:
            W[j, index[s]] += 1.0 / len(src)
    belly = OCCLUSION_PERSON.index("belly")
    W[belly] = 0.5 * (W[OCCLUSION_PERSON.index("root")] + W[OCCLUSION_PERSON.index("neck")])
    return W


def map_to_joints(keypoints: np.ndarray, skeleton: str) -> np.ndarray:
    """Map keypoints of a skeleton to our 15 joints.

    Args:
        keypoints: (..., K, 3) x, y, confidence in image pixels; confidence 0 (or NaN coordinates) = missing.
        skeleton: one of ``SKELETONS``.

    Returns:
        (..., 15, 3) x, y, confidence; a derived joint takes the smallest confidence of its sources and is NaN
        (confidence 0) when one of them is missing.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    W = mapping_matrix(skeleton)
    if kp.ndim < 2 or kp.shape[-1] != 3 or kp.shape[-2] != W.shape[1]:
        raise ShapeError(f"keypoints must have shape (..., {W.shape[1]}, 3) for {skeleton}, got {kp.shape}")
    conf = np.where(np.isfinite(kp[..., :2]).all(-1), np.nan_to_num(kp[..., 2]), 0.0)
    missing = conf <= 0
    xy = np.where(missing[..., None], np.nan, kp[..., :2])
    out_xy = np.einsum("jk,...kc->...jc", W, np.nan_to_num(xy))
    used = W > 0  # (15, K)
    # smallest source confidence (missing sources have 0, so a derived joint with a missing source is missing)
    src_conf = np.where(used, conf[..., None, :], np.inf)
    out_conf = src_conf.min(-1)
    out_conf = np.where(np.isfinite(out_conf), out_conf, 0.0)
    out_xy = np.where((out_conf > 0)[..., None], out_xy, np.nan)
    return np.concatenate([out_xy, out_conf[..., None]], -1)


def guess_skeleton(keypoints: np.ndarray) -> str:
    """Guess the skeleton of (..., K, 3) keypoints from K (and, for K = 25, from where keypoints lie).

    BODY_25 has its Neck (1) at the middle of the shoulders (2, 5) and its MidHip (8) at the middle of the hips
    (9, 12); in BODY_25B these indices are eyes, an elbow and hips, which never line up like that.
    """
    kp = np.asarray(keypoints, dtype=np.float64).reshape(-1, np.shape(keypoints)[-2], 3)
    K = kp.shape[1]
    if K == 17:
        return "COCO_17"
    if K == 26:
        return "HALPE_26"
    if K == 33:
        return "BLAZEPOSE"
    if K == len(OCCLUSION_PERSON):
        return "OCCLUSION_PERSON"
    if K != 25:
        raise AdafuseError(f"cannot guess the skeleton of {K} keypoints; pass one of {sorted(SKELETONS)}")

    def mid_error(a: int, b: int, c: int) -> float:
        ok = (kp[:, [a, b, c], 2] > 0).all(-1)
        if not ok.any():
            return math.nan
        mid = 0.5 * (kp[ok, b, :2] + kp[ok, c, :2])
        span = np.linalg.norm(kp[ok, b, :2] - kp[ok, c, :2], axis=-1) + 1e-6
        return float(np.median(np.linalg.norm(kp[ok, a, :2] - mid, axis=-1) / span))

    scores = [s for s in (mid_error(1, 2, 5), mid_error(8, 9, 12)) if not math.isnan(s)]
    if not scores:
        raise AdafuseError("cannot guess BODY_25 vs BODY_25B from these keypoints; pass --skeleton")
    return "BODY_25" if float(np.mean(scores)) < 0.2 else "BODY_25B"


# ---- OpenPose JSON ------------------------------------------------------------------------------------------------

def read_openpose_json(path: str | Path, n_keypoints: int | None = None) -> np.ndarray:
    """Read one OpenPose JSON file.

    Args:
        path: a ``*_keypoints.json`` file (OpenPose >= 1.0; ``people[*].pose_keypoints_2d`` flat x, y, c).
        n_keypoints: expected keypoints per person (checked), or None.

    Returns:
        (P, K, 3) float64 x, y, confidence of the P people detected (P may be 0); OpenPose's missing (0, 0, 0)
        keypoints become NaN with confidence 0.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise AdafuseError(f"{path}: not a readable OpenPose JSON file ({exc})") from exc
    people = data.get("people", []) if isinstance(data, dict) else None
    if people is None:
        raise AdafuseError(f"{path}: no 'people' list (not an OpenPose JSON file)")
    rows = []
    for i, person in enumerate(people):
        flat = person.get("pose_keypoints_2d", [])
        if len(flat) % 3:
            raise AdafuseError(f"{path}: person {i} has {len(flat)} values in pose_keypoints_2d, not a multiple of 3")
        rows.append(np.asarray(flat, dtype=np.float64).reshape(-1, 3))
    K = n_keypoints if n_keypoints is not None else (rows[0].shape[0] if rows else 0)
    for i, r in enumerate(rows):
        if r.shape[0] != K:
            raise AdafuseError(f"{path}: person {i} has {r.shape[0]} keypoints, expected {K}")
    arr = np.stack(rows) if rows else np.zeros((0, K, 3))
    missing = arr[..., 2] <= 0
    arr[missing] = (np.nan, np.nan, 0.0)
    return arr


_FRAME_RE = re.compile(r"(\d+)(?!.*\d)")


def frame_number(path: str | Path) -> int | None:
    """The frame number in an OpenPose file name (the last run of digits before any ``_keypoints``)."""
    stem = Path(path).name.replace("_keypoints", "").rsplit(".json", 1)[0]
    m = _FRAME_RE.search(stem)
    return int(m.group(1)) if m else None


def list_openpose_folder(folder: str | Path) -> list[Path]:
    """The OpenPose JSON files of one camera, in frame order; Pose2Sim's empty ``del_*.json`` files are skipped."""
    folder = Path(folder)
    if not folder.is_dir():
        raise AdafuseError(f"{folder}: keypoint folder not found")
    files = [p for p in folder.glob("*.json") if not p.name.startswith("del_")]
    if not files:
        raise AdafuseError(f"{folder}: no OpenPose .json files")
    return sorted(files, key=lambda p: (frame_number(p) if frame_number(p) is not None else -1, p.name))


def read_openpose_folder(folder: str | Path) -> tuple[list[np.ndarray], list[int]]:
    """All frames of one camera: a list of (P_t, K, 3) arrays and their frame numbers (file order when unnamed)."""
    files = list_openpose_folder(folder)
    frames = [read_openpose_json(f) for f in files]
    Ks = {f.shape[1] for f in frames if f.shape[0]}
    if len(Ks) > 1:
        raise AdafuseError(f"{folder}: files disagree on the number of keypoints per person ({sorted(Ks)})")
    K = Ks.pop() if Ks else 0
    frames = [f if f.shape[0] else np.zeros((0, K, 3)) for f in frames]
    numbers = [frame_number(f) for f in files]
    if any(n is None for n in numbers) or len(set(numbers)) != len(numbers):
        numbers = list(range(len(files)))
    return frames, [int(n) for n in numbers]


# ---- person selection ---------------------------------------------------------------------------------------------

def person_boxes(people: np.ndarray, min_confidence: float = 0.0) -> np.ndarray:
    """(..., P, 4) x0, y0, x1, y1 boxes around the keypoints above ``min_confidence`` of (..., P, K, 3) people.

    A person without any such keypoint gets a NaN box.
    """
    people = np.asarray(people, dtype=np.float64)
    ok = (people[..., 2] > min_confidence) & np.isfinite(people[..., :2]).all(-1)
    xs = np.where(ok, people[..., 0], np.nan)
    ys = np.where(ok, people[..., 1], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows give NaN boxes on purpose
        return np.stack([np.nanmin(xs, -1), np.nanmin(ys, -1), np.nanmax(xs, -1), np.nanmax(ys, -1)], -1)


def select_person(
    people: np.ndarray,
    strategy: str = "largest",
    previous: np.ndarray | None = None,
    min_confidence: float = 0.1,
) -> int | None:
    """Pick one of several detections in one image.

    Args:
        people: (P, K, 3) detections of one image.
        strategy: ``"largest"`` (box area of confident keypoints), ``"confident"`` (mean confidence) or
            ``"previous"`` (smallest mean distance to ``previous``, falling back to largest without it).
        previous: (K, 3) the person chosen in the previous frame (or a projection of the previous 3D pose).
        min_confidence: keypoints below it do not count.

    Returns:
        The index of the chosen person, or None when there is none with a confident keypoint.
    """
    people = np.asarray(people, dtype=np.float64)
    if people.ndim != 3 or people.shape[-1] != 3:
        raise ShapeError(f"people must have shape (P, K, 3), got {people.shape}")
    ok = (people[..., 2] > min_confidence) & np.isfinite(people[..., :2]).all(-1)
    alive = ok.any(-1)
    if not alive.any():
        return None
    if strategy == "previous" and previous is not None:
        prev = np.asarray(previous, dtype=np.float64)
        both = ok & (prev[None, :, 2] > min_confidence) & np.isfinite(prev[None, :, :2]).all(-1)
        d = np.linalg.norm(np.nan_to_num(people[..., :2] - prev[None, :, :2]), axis=-1)
        counts = both.sum(-1)
        mean = np.where(counts > 0, (d * both).sum(-1) / np.maximum(counts, 1), np.inf)
        if np.isfinite(mean).any():
            return int(np.argmin(mean))
        strategy = "largest"
    if strategy in ("largest", "previous"):
        box = person_boxes(people, min_confidence)
        area = np.nan_to_num((box[:, 2] - box[:, 0]) * (box[:, 3] - box[:, 1]), nan=-1.0)
        return int(np.argmax(np.where(alive, area, -1.0)))
    if strategy == "confident":
        mean_conf = np.where(ok, people[..., 2], 0).sum(-1) / people.shape[1]
        return int(np.argmax(np.where(alive, mean_conf, -1.0)))
    raise AdafuseError(f"person selection {strategy!r} is not known; use largest, confident or previous")


# ---- NumPy input --------------------------------------------------------------------------------------------------

def load_numpy_keypoints(paths: Sequence[str | Path]) -> np.ndarray:
    """Keypoints from NumPy files.

    Args:
        paths: one ``.npy``/``.npz`` of shape (T, V, K, 3), or one file per camera of shape (T, K, 3) (x, y,
            confidence in image pixels; NaN or confidence 0 = missing). A ``.npz`` must hold one array, or one
            named ``keypoints``.

    Returns:
        (T, V, K, 3) float64.
    """
    arrays = []
    for p in paths:
        p = Path(p)
        if not p.is_file():
            raise AdafuseError(f"{p}: keypoint file not found")
        data = np.load(p, allow_pickle=False)
        if isinstance(data, np.lib.npyio.NpzFile):
            keys = list(data.keys())
            key = "keypoints" if "keypoints" in keys else (keys[0] if len(keys) == 1 else None)
            if key is None:
                raise AdafuseError(f"{p}: .npz holds {keys}; name the array 'keypoints'")
            data = data[key]
        arrays.append(np.asarray(data, dtype=np.float64))
    if len(arrays) == 1 and arrays[0].ndim == 4:
        out = arrays[0]
    elif all(a.ndim == 3 for a in arrays):
        T = {a.shape[0] for a in arrays}
        if len(T) != 1 or len({a.shape[1:] for a in arrays}) != 1:
            raise ShapeError(f"per-camera keypoint files disagree in shape: {[a.shape for a in arrays]}")
        out = np.stack(arrays, 1)
    else:
        raise ShapeError(f"keypoints must be one (T, V, K, 3) array or per-camera (T, K, 3) arrays, got "
                         f"{[a.shape for a in arrays]}")
    if out.shape[-1] != 3:
        raise ShapeError(f"keypoints must end in (x, y, confidence), got shape {out.shape}")
    return out
