"""Pose2Sim project folders: a trial (one recording) or a session / batch of trials, as Pose2Sim lays them out.

A **trial** folder holds ``pose/`` (or ``pose-2d/``) with one OpenPose JSON folder per camera (``cam01_json``, ...),
optionally ``videos/``; its calibration is the first folder whose name contains ``calib`` (``calibration/``,
``S00_Calibration/``) in the trial or up to two levels above it (participant, session), holding one calibration
file (``*.toml`` preferred, else ``*.qca.txt``, EasyMocap ``intri.yml``/``extri.yml`` or ``*.json``)::

    S01_Demo_SingleTrial/                    S00_Demo_BatchSession/
        calibration/Calib.qca.txt                S00_Calibration/Calib.qca.txt
        pose/cam01_json/cam01.0000.json ...      S00_P00_SingleParticipant/
        videos/cam01.mp4 ...                         S00_P00_T00_StaticTrial/pose/cam01_json/...
                                                     S00_P00_T01_BalancingTrial/pose/...

A **session** (batch) folder holds several trials below it (up to three levels); ``find_trials`` lists them all.
``pose-associated/`` (Pose2Sim's chosen person per camera) is not used: adafuse associates people itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from adafuse.errors import AdafuseError
from adafuse.io.calibration import natural_key

__all__ = ["Project", "find_project", "find_trials", "is_trial", "camera_folders"]

POSE_DIRS = ("pose", "pose-2d")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
_CALIB_PATTERNS = ("*.toml", "*.qca.txt", "intri.yml", "*.json")  # in order of preference
_MAX_DEPTH = 3


@dataclass(frozen=True)
class Project:
    """One Pose2Sim trial: its calibration file, camera keypoint folders (natural order), videos and name."""

    calibration: Path
    keypoints: list[Path]
    videos: list[Path]
    trial_name: str
    trial: Path


def camera_folders(trial: str | Path) -> list[Path]:
    """The camera folders of JSON files in a trial's ``pose/`` (or ``pose-2d/``), natural order; [] if none."""
    trial = Path(trial)
    for name in POSE_DIRS:
        pose = trial / name
        if pose.is_dir():
            cams = [d for d in pose.iterdir() if d.is_dir() and any(
                not f.name.startswith("del_") for f in d.glob("*.json"))]
            if cams:
                return sorted(cams, key=lambda d: natural_key(d.name))
    return []


def is_trial(path: str | Path) -> bool:
    """True when ``path`` holds ``pose/`` or ``pose-2d/`` with at least one camera folder of JSON files."""
    return Path(path).is_dir() and bool(camera_folders(Path(path)))


def _calibration_file(folder: Path) -> Path | None:
    for pattern in _CALIB_PATTERNS:
        found = sorted(p for p in folder.glob(pattern) if p.is_file() and not p.name.startswith("."))
        if len(found) > 1:
            raise AdafuseError(f"{folder}: several calibration files ({', '.join(p.name for p in found[:4])}); "
                               "keep one or give --calib")
        if found:
            return folder if found[0].name == "intri.yml" else found[0]
    return None


def _find_calibration(trial: Path) -> Path:
    """The calibration of a trial: a ``*calib*`` folder in the trial or up to two levels above it."""
    for level, folder in enumerate([trial, *trial.parents][:3]):
        calib_dirs = sorted(d for d in folder.iterdir() if d.is_dir() and "calib" in d.name.lower())
        for d in calib_dirs:
            found = _calibration_file(d)
            if found is not None:
                return found
    raise AdafuseError(f"{trial}: no calibration found (a folder named *calib* holding a .toml, .qca.txt, "
                       "intri.yml or .json file, in the trial or up to two levels above); give --calib")


def _project(trial: Path) -> Project:
    videos_dir = trial / "videos"
    videos = sorted((p for p in videos_dir.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES),
                    key=lambda p: natural_key(p.name)) if videos_dir.is_dir() else []
    return Project(_find_calibration(trial), camera_folders(trial), videos, trial.name, trial)


def find_trials(path: str | Path) -> list[Project]:
    """Every trial in ``path``: itself when it is a trial, else those up to three levels below (natural order).

    Raises ``AdafuseError`` when there is none, or when a trial has no calibration.
    """
    root = Path(path)
    if not root.is_dir():
        raise AdafuseError(f"{root}: project folder not found")
    if is_trial(root):
        return [_project(root)]
    trials: list[Path] = []
    level = [root]
    for _ in range(_MAX_DEPTH):
        nxt = []
        for d in level:
            for sub in sorted((s for s in d.iterdir() if s.is_dir() and not s.name.startswith(".")),
                              key=lambda s: natural_key(s.name)):
                if sub.name in POSE_DIRS or "calib" in sub.name.lower():
                    continue
                (trials if is_trial(sub) else nxt).append(sub)
        level = nxt
    if not trials:
        raise AdafuseError(f"{root}: not a Pose2Sim trial or session (no pose/ or pose-2d/ folder of camera JSON "
                           "folders in it or up to three levels below)")
    return [_project(t) for t in trials]


def find_project(path: str | Path) -> Project:
    """The Pose2Sim trial at ``path``; a session holding several trials is an error that lists them."""
    trials = find_trials(path)
    if len(trials) > 1:
        names = ", ".join(t.trial_name for t in trials[:6]) + (f" and {len(trials) - 6} more" if len(trials) > 6
                                                                else "")
        raise AdafuseError(f"{path} is a session of {len(trials)} trials ({names}); give one trial folder")
    return trials[0]


def write_openpose_trial(root: str | Path, cams, people) -> tuple[Path, Path]:
    """Write a trial as a Pose2Sim user has it: ``root/calib.toml`` and ``root/pose/<camera>_json/<camera>.NNNN.json``.

    Args:
        root: the trial folder (created).
        cams: ``Cameras`` (V,) with names.
        people: ``people[t][v]``: the (K, 3) detections (x, y, confidence) of frame t in camera v.

    Returns:
        (calibration path, pose folder).
    """
    from adafuse.io.calibration import save_calibration
    from adafuse.io.keypoints import write_openpose_json

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    calib = root / "calib.toml"
    save_calibration(cams, calib)
    for v, name in enumerate(cams.names):
        d = root / "pose" / f"{name}_json"
        d.mkdir(parents=True, exist_ok=True)
        for t, frame in enumerate(people):
            write_openpose_json(d / f"{name}.{t:04d}.json", list(frame[v]))
    return calib, root / "pose"
