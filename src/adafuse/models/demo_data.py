"""Pose2Sim's real 4-camera demo, fetched from PyPI (Pose2Sim is BSD-3-Clause, by David Pagnon).

``fetch_pose2sim_demo(cache_dir)`` downloads three pinned wheels with ``pip download --no-deps`` and keeps only what
the demo needs, in ``<cache_dir>/pose2sim-demo`` (``adafuse models fetch pose2sim-demo`` calls it)::

    calibration/Calib.qca.txt          Qualisys calibration (pose2sim 0.8.4, S01_Demo_SingleTrial)
    pose/cam0{1-4}_json/*.json         100 frames of OpenPose BODY_25B detections per camera (0.8.4); Pose2Sim's
                                       empty del_*.json files are not kept
    videos/cam0{1-4}.mp4               the same trial filmed at 60 fps, 1088 x 1920 portrait (0.10.49,
                                       Demo_SinglePerson; its Calib.qca.txt has the same cameras)
    reference/Balancing_for_IK.trc     Pose2Sim's own triangulation of the same detections (0.4.15, Demo/opensim;
                                       Y-up, 21 markers, 100 frames; NOT marker ground truth)
    multiperson/calibration/Calib.qca.txt, multiperson/pose/cam0{1-4}_json/*.json
                                       the multi-participant trial (0.8.4, S00_Demo_BatchSession,
                                       S00_P01_T02_Participants1-2: two people, 100 frames of OpenPose BODY_25B)
    SOURCE.txt                         where each file came from

Each part is installed atomically (extracted into a temporary folder, then moved into place) and skipped when
already present, so an interrupted fetch resumes.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Sequence

from adafuse.errors import AdafuseError
from adafuse.io.paths import cache_dir

NAME = "pose2sim-demo"
# part -> (pinned requirement, {member prefix inside the wheel: destination folder})
PARTS: dict[str, tuple[str, dict[str, str]]] = {
    "keypoints": ("pose2sim==0.8.4", {
        "Pose2Sim/S01_Demo_SingleTrial/pose/": "pose",
        "Pose2Sim/S01_Demo_SingleTrial/calibration/Calib.qca.txt": "calibration/Calib.qca.txt",
    }),
    "videos": ("pose2sim==0.10.49", {"Pose2Sim/Demo_SinglePerson/videos/": "videos"}),
    "reference": ("pose2sim==0.4.15", {"Pose2Sim/Demo/opensim/Balancing_for_IK.trc": "reference/Balancing_for_IK.trc"}),
    "multiperson": ("pose2sim==0.8.4", {
        "Pose2Sim/S00_Demo_BatchSession/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2/pose/": "multiperson/pose",
        "Pose2Sim/S00_Demo_BatchSession/S00_Calibration/Calib.qca.txt": "multiperson/calibration/Calib.qca.txt",
    }),
}
CAMERAS = ("cam01", "cam02", "cam03", "cam04")


def default_dir() -> Path:
    """``<model cache>/pose2sim-demo`` (``$ADAFUSE_CACHE`` or ``~/.cache/adafuse/models``)."""
    return cache_dir() / NAME


def demo_paths(root: str | Path | None = None) -> dict[str, Path | list[Path]]:
    """The demo's files: ``calib``, ``pose`` (folder of the 4 JSON folders), ``videos`` (4 paths), ``reference``."""
    root = Path(root) if root is not None else default_dir()
    return {
        "root": root,
        "calib": root / "calibration" / "Calib.qca.txt",
        "pose": root / "pose",
        "videos": [root / "videos" / f"{c}.mp4" for c in CAMERAS],
        "reference": root / "reference" / "Balancing_for_IK.trc",
        "multiperson_calib": root / "multiperson" / "calibration" / "Calib.qca.txt",
        "multiperson_pose": root / "multiperson" / "pose",
    }


def _present(root: Path, part: str) -> bool:
    p = demo_paths(root)
    if part == "keypoints":
        return p["calib"].is_file() and all(any((p["pose"] / f"{c}_json").glob("*.json")) for c in CAMERAS)
    if part == "videos":
        return all(v.is_file() for v in p["videos"])
    if part == "multiperson":
        return p["multiperson_calib"].is_file() and all(
            any((p["multiperson_pose"] / f"{c}_json").glob("*.json")) for c in CAMERAS)
    return p["reference"].is_file()


def _download(requirement: str, dest: Path) -> Path:
    cmd = [sys.executable, "-m", "pip", "download", requirement, "--no-deps", "--only-binary=:all:", "-d", str(dest),
           "-q"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
        raise AdafuseError(f"pip download {requirement} failed (exit {proc.returncode}): {tail[0]}")
    wheels = sorted(dest.glob("*.whl"))
    if not wheels:
        raise AdafuseError(f"pip download {requirement} gave no wheel")
    return wheels[0]


def _extract(wheel: Path, members: dict[str, str], stage: Path) -> int:
    n = 0
    with zipfile.ZipFile(wheel) as zf:
        for info in zf.infolist():
            if info.is_dir():
                continue
            for prefix, target in members.items():
                if info.filename == prefix:
                    out = stage / target
                elif prefix.endswith("/") and info.filename.startswith(prefix):
                    out = stage / target / info.filename[len(prefix):]
                else:
                    continue
                name = out.name
                if name.startswith("del_") or name.startswith(".") or info.file_size == 0:
                    break  # Pose2Sim's empty placeholder files
                out.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(out, "wb") as dst:
                    shutil.copyfileobj(src, dst)
                n += 1
                break
    return n


def fetch_pose2sim_demo(cache_dir: str | Path | None = None, parts: Sequence[str] = tuple(PARTS),
                        force: bool = False, log=None) -> Path:
    """Fetch Pose2Sim's demo into ``<cache_dir>/pose2sim-demo`` (see the module docstring); returns that folder.

    Args:
        cache_dir: the model cache folder (default ``adafuse.models.store.cache_dir()``).
        parts: any of ``keypoints``, ``videos``, ``reference``.
        force: fetch again even when present.
        log: callable for progress lines (default: stderr).
    """
    root = (Path(cache_dir) / NAME) if cache_dir is not None else default_dir()
    say = log or (lambda m: print(f"adafuse: {m}", file=sys.stderr))
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise AdafuseError(f"unknown demo part(s) {unknown}; known: {list(PARTS)}")
    root.mkdir(parents=True, exist_ok=True)
    sources = []
    with tempfile.TemporaryDirectory(prefix=".fetch-", dir=root) as tmp:
        wheels: dict[str, Path] = {}  # one download per wheel (two parts come from pose2sim 0.8.4)
        for i, part in enumerate(parts):
            requirement, members = PARTS[part]
            sources.append(f"{part}: pip download {requirement} --no-deps; " + ", ".join(
                f"{k} -> {v}" for k, v in members.items()))
            if _present(root, part) and not force:
                continue
            if requirement not in wheels:
                say(f"fetching the Pose2Sim demo ({part}): pip download {requirement} --no-deps")
                wheels[requirement] = _download(requirement, Path(tmp) / f"wheel-{len(wheels)}")
            wheel = wheels[requirement]
            stage = Path(tmp) / f"stage-{i}"
            n = _extract(wheel, members, stage)
            if n == 0:
                raise AdafuseError(f"{wheel.name} holds none of {list(members)}; not installed")
            for top in stage.iterdir():
                dest = root / top.name
                if top.is_dir():
                    for f in sorted(p for p in top.rglob("*") if p.is_file()):
                        target = dest / f.relative_to(top)
                        target.parent.mkdir(parents=True, exist_ok=True)
                        os.replace(f, target)
                else:
                    os.replace(top, dest)
    (root / "SOURCE.txt").write_text(
        "Pose2Sim demo data (Pose2Sim is BSD-3-Clause, David Pagnon), fetched from PyPI by adafuse:\n"
        + "\n".join(sources) + "\n")
    return root
