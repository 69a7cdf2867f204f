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
import zipfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError, ShapeError
from adafuse.io.atomic import write_text_atomic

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

def _bad_json(path: Path, what: str) -> AdafuseError:
    return AdafuseError(f"{path}: not an OpenPose JSON file ({what})")


_NUMBER_TYPES = {int, float}


def _person_array(path: Path, i: int, person: object) -> np.ndarray | None:
    """(K, 3) keypoints of person ``i`` of a file, or None for an empty entry (``"pose_keypoints_2d": []``)."""
    if not isinstance(person, dict):
        raise _bad_json(path, f"people[{i}] is {type(person).__name__}, not an object")
    flat = person.get("pose_keypoints_2d", [])
    # json.loads gives exactly int or float for numbers (bool and None are other types): one C-level pass
    if not isinstance(flat, list) or not set(map(type, flat)) <= _NUMBER_TYPES:
        raise _bad_json(path, f"people[{i}].pose_keypoints_2d is not a flat list of numbers")
    if not flat:
        return None
    if len(flat) % 3:
        raise AdafuseError(f"{path}: person {i} has {len(flat)} values in pose_keypoints_2d, not a multiple of 3")
    return np.asarray(flat, dtype=np.float64).reshape(-1, 3)


def read_openpose_json(path: str | Path, n_keypoints: int | None = None) -> np.ndarray:
    """Read one OpenPose JSON file.

    Args:
        path: a ``*_keypoints.json`` file (OpenPose >= 1.0; ``people[*].pose_keypoints_2d`` flat x, y, c).
        n_keypoints: expected keypoints per person (checked), or None.

    Returns:
        (P, K, 3) float64 x, y, confidence of the P people detected (P may be 0). A person entry with an empty
        ``pose_keypoints_2d`` (Pose2Sim writes them) is skipped, so P counts the non-empty entries; messages
        name persons by their index in the file. OpenPose's missing (0, 0, 0) keypoints and non-finite values
        become NaN with confidence 0.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError) as exc:  # ValueError: JSON and UTF-8 decoding errors
        raise _bad_json(path, str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__) from None
    people = data.get("people", []) if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise AdafuseError(f"{path}: no 'people' list (not an OpenPose JSON file)")
    rows = [(i, a) for i, person in enumerate(people) if (a := _person_array(path, i, person)) is not None]
    K = n_keypoints if n_keypoints is not None else (rows[0][1].shape[0] if rows else 0)
    for i, r in rows:
        if r.shape[0] != K:
            first = f"expected {K}" if n_keypoints is not None else f"person {rows[0][0]} has {K}"
            raise AdafuseError(f"{path}: person {i} has {r.shape[0]} keypoints, {first}")
    arr = np.stack([r for _, r in rows]) if rows else np.zeros((0, K, 3))
    missing = ~np.isfinite(arr).all(-1) | ~(arr[..., 2] > 0)
    arr[missing] = (np.nan, np.nan, 0.0)
    return arr


# the frame number is the last run of digits of the name; every file of a camera shares the text around it
_FRAME_RE = re.compile(r"^(.*?)(\d+)(\D*)$")


def _split_name(path: str | Path) -> tuple[str, int, str] | None:
    m = _FRAME_RE.match(Path(path).name)
    return (m.group(1), int(m.group(2)), m.group(3)) if m else None


def frame_number(path: str | Path) -> int | None:
    """The frame number in an OpenPose file name: its last run of digits (None when it has none).

    Alone this cannot tell ``cam01_keypoints.json`` (no frame number) from a frame 1; ``frame_numbers`` checks a
    whole camera folder.
    """
    parts = _split_name(path)
    return parts[1] if parts else None


def _listing(names: Sequence[str], n: int = 3) -> str:
    shown = ", ".join(names[:n])
    return shown + (f" and {len(names) - n} more" if len(names) > n else "")


def frame_numbers(files: Sequence[Path], folder: str | Path = "") -> list[int]:
    """Frame numbers of one camera's files, parsed strictly; files are never renumbered by their order.

    Rule: every name is ``<prefix><digits><suffix>`` with the same prefix and suffix in the whole folder (the
    most common pair), the digits being the name's last run of digits. A name with no digits, another prefix or
    suffix (``cam01_keypoints.json`` beside ``cam01_000001_keypoints.json``, ``cam01.0003b.json`` beside
    ``cam01.0003.json``), or a frame number given twice raises ``AdafuseError`` naming the files.
    """
    parts = [_split_name(f) for f in files]
    no_digits = [f.name for f, p in zip(files, parts) if p is None]
    if no_digits:
        raise AdafuseError(f"{folder}: no frame number in file name(s) {_listing(no_digits)}; rename or remove them")
    pattern = Counter((p[0], p[2]) for p in parts).most_common(1)[0][0]  # type: ignore[index]
    odd = [f.name for f, p in zip(files, parts) if (p[0], p[2]) != pattern]  # type: ignore[index]
    if odd:
        raise AdafuseError(
            f"{folder}: file name(s) {_listing(odd)} do not follow the folder's pattern "
            f"'{pattern[0]}<frame>{pattern[1]}', so their frame numbers are unclear; rename or remove them"
        )
    numbers = [p[1] for p in parts]  # type: ignore[index]
    twice = sorted(n for n, c in Counter(numbers).items() if c > 1)
    if twice:
        dup = [f.name for f, n in zip(files, numbers) if n == twice[0]]
        raise AdafuseError(f"{folder}: frame {twice[0]} is given by several files ({_listing(dup)})"
                           + (f", and {len(twice) - 1} more frame(s)" if len(twice) > 1 else "")
                           + "; remove the extra ones")
    return numbers


def list_openpose_folder(folder: str | Path) -> list[Path]:
    """The OpenPose JSON files of one camera, in frame order; Pose2Sim's empty ``del_*.json`` files are skipped.

    Frame numbers follow ``frame_numbers`` (strict; an error names stray or duplicated files).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise AdafuseError(f"{folder}: keypoint folder not found")
    files = sorted(p for p in folder.glob("*.json") if not p.name.startswith("del_"))
    if not files:
        raise AdafuseError(f"{folder}: no OpenPose .json files")
    numbers = frame_numbers(files, folder)
    return [f for _, f in sorted(zip(numbers, files))]


def read_openpose_folder(folder: str | Path) -> tuple[list[np.ndarray], list[int]]:
    """All frames of one camera: a list of (P_t, K, 3) arrays and their frame numbers (strict, see
    ``frame_numbers``)."""
    files = list_openpose_folder(folder)
    frames = [read_openpose_json(f) for f in files]
    Ks = {f.shape[1] for f in frames if f.shape[0]}
    if len(Ks) > 1:
        raise AdafuseError(f"{folder}: files disagree on the number of keypoints per person ({sorted(Ks)})")
    K = Ks.pop() if Ks else 0
    frames = [f if f.shape[0] else np.zeros((0, K, 3)) for f in frames]
    return frames, frame_numbers(files, folder)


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

NUMPY_LAYOUT = (
    "NumPy keypoints: one .npy/.npz of shape (T, V, K, 3) (frames, cameras in the calibration's order, keypoints, "
    "x/y/confidence in image pixels), or one (T, K, 3) file per camera (matched to the calibration by name or "
    "number like folders); NaN or confidence 0 = missing; an .npz holds 'keypoints' and may hold 'joint_names' (K)"
)
# more cameras than this in axis 1 of a 4-D array is taken as a (V, T, K, 3) array (no rig has that many)
_MAX_CAMERAS = 64


@dataclass(frozen=True)
class NumpyKeypoints:
    """Keypoints read from NumPy files: ``keypoints`` (T, V, K, 3) float64, ``joint_names`` (K) or None."""

    keypoints: np.ndarray
    joint_names: tuple[str, ...] | None


def _read_array(p: Path) -> tuple[np.ndarray, tuple[str, ...] | None]:
    if not p.is_file():
        raise AdafuseError(f"{p}: keypoint file not found")
    try:
        data = np.load(p, allow_pickle=False)
        names = None
        if isinstance(data, np.lib.npyio.NpzFile):
            with data:
                keys = [k for k in data.keys() if k != "joint_names"]
                key = "keypoints" if "keypoints" in keys else (keys[0] if len(keys) == 1 else None)
                if key is None:
                    raise AdafuseError(f"{p}: .npz holds {keys[:8]}; name the array 'keypoints'")
                if "joint_names" in data.keys():
                    names = data["joint_names"]
                data = data[key]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise AdafuseError(f"{p}: not a readable NumPy .npy/.npz file ({str(exc)[:120]})") from None
    if not isinstance(data, np.ndarray) or data.dtype.kind not in "biuf":
        raise AdafuseError(f"{p}: keypoints must be numbers, got dtype {getattr(data, 'dtype', type(data))}")
    if names is not None:
        if names.ndim != 1 or names.dtype.kind not in "US":
            raise AdafuseError(f"{p}: joint_names must be a 1-D array of strings, got {names.dtype} {names.shape}")
        names = tuple(str(n) for n in names)
    return np.asarray(data, dtype=np.float64), names


def load_numpy_input(paths: Sequence[str | Path], n_cameras: int | None = None) -> NumpyKeypoints:
    """Keypoints (and joint names) from NumPy files, their layout checked (``NUMPY_LAYOUT``).

    Args:
        paths: one ``.npy``/``.npz`` of shape (T, V, K, 3), or one file per camera of shape (T, K, 3).
        n_cameras: number of calibrated cameras, or None. A 4-D array with more cameras than this, or one
            whose first axis equals it while its second does not (a (V, T, K, 3) array), is refused.

    Returns:
        ``NumpyKeypoints`` with keypoints (T, V, K, 3) float64 and the npz's ``joint_names`` (K) or None.
    """
    if not paths:
        raise AdafuseError("no NumPy keypoint files given")
    read = [_read_array(Path(p)) for p in paths]
    arrays = [a for a, _ in read]
    names = {n for _, n in read if n is not None}
    if len(names) > 1:
        raise AdafuseError("the NumPy files disagree on joint_names")
    shapes = [a.shape for a in arrays]
    if len(arrays) == 1 and arrays[0].ndim == 4:
        out = arrays[0]
        _check_camera_axis(out.shape, n_cameras, Path(paths[0]))
    elif all(a.ndim == 3 for a in arrays):
        if len(set(shapes)) != 1:
            raise ShapeError(f"per-camera keypoint files disagree in shape: {_listing([str(s) for s in shapes], 6)}")
        out = np.stack(arrays, 1)
    else:
        raise ShapeError(f"{NUMPY_LAYOUT}; got shape(s) {_listing([str(s) for s in shapes], 6)}")
    if out.shape[-1] != 3:
        raise ShapeError(f"keypoints must end in (x, y, confidence), got shape {out.shape}")
    if 0 in out.shape[:3]:
        raise ShapeError(f"keypoints hold no data, shape {out.shape}")
    joint_names = names.pop() if names else None
    if joint_names is not None and len(joint_names) != out.shape[2]:
        raise ShapeError(f"joint_names has {len(joint_names)} names but the keypoints have {out.shape[2]}")
    return NumpyKeypoints(out, joint_names)


def _check_camera_axis(shape: tuple[int, ...], n_cameras: int | None, path: Path) -> None:
    """Refuse a 4-D array whose camera axis (axis 1) cannot be the cameras (most likely a (V, T, K, 3) array)."""
    A, V = shape[0], shape[1]
    hint = "it looks like (V, T, K, 3): save np.swapaxes(a, 0, 1) instead"
    if n_cameras is not None and V > n_cameras:
        extra = f"; {hint}" if A <= n_cameras else ""
        raise ShapeError(f"{path}: shape {shape} read as (T, V, K, 3) has {V} cameras but the calibration has "
                         f"{n_cameras}{extra}")
    if n_cameras is not None and A == n_cameras and V < n_cameras:
        raise ShapeError(f"{path}: shape {shape} read as (T, V, K, 3) has {V} of the {n_cameras} cameras; {hint}")
    if V > _MAX_CAMERAS:
        raise ShapeError(f"{path}: shape {shape} read as (T, V, K, 3) has {V} cameras; {hint}")


def load_numpy_keypoints(paths: Sequence[str | Path], n_cameras: int | None = None) -> np.ndarray:
    """(T, V, K, 3) float64 keypoints from NumPy files (``load_numpy_input`` without the joint names)."""
    return load_numpy_input(paths, n_cameras).keypoints



def write_openpose_json(path: str | Path, people: Sequence[np.ndarray]) -> Path:
    """Write one OpenPose ``*_keypoints.json`` frame (atomically).

    Args:
        path: the file to write.
        people: each a (K, 3) array of x, y, confidence (NaN written as 0, OpenPose's "not detected").

    Returns:
        ``path``.
    """
    recs = [{"person_id": [-1], "pose_keypoints_2d": np.nan_to_num(np.asarray(p, np.float64), nan=0.0).ravel().tolist(),
             "face_keypoints_2d": [], "hand_left_keypoints_2d": [], "hand_right_keypoints_2d": []} for p in people]
    write_text_atomic(Path(path), json.dumps({"version": 1.3, "people": recs}))
    return Path(path)
