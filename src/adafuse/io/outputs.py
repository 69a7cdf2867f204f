"""The output folder of a run, checked before any work.

Rules (``prepare_output_dir``):

1. ``--out`` must not be an input folder, lie inside one (the next run would read our ``joints3d.json`` as an
   OpenPose frame), or hold an input;
2. it is created if missing and must be writable (checked by writing a probe file, so a read-only folder fails
   at once, not after all the work);
3. an existing folder may hold only what an adafuse run writes (``INFER_OUTPUTS`` patterns): those entries are
   removed, so no overlay or plot of an earlier run is left beside the new files; any other entry makes the run
   refuse (choose a new or empty folder), so nothing of the user's is ever deleted.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
import tempfile
from pathlib import Path
from typing import Sequence

from adafuse.errors import AdafuseError

__all__ = ["INFER_OUTPUTS", "prepare_output_dir"]

# What ``adafuse infer`` writes into --out (names or glob patterns; folders end in "/"); per-person files of
# several people are ``person<N>_...``. Hidden ``.<name>.*`` temp files of atomic writes count as ours too.
INFER_OUTPUTS: tuple[str, ...] = (
    "joints3d.*", "summary.json", "overlays/", "plot3d.png", "person*_joints3d.*", "person*/",
)


def _listing(names: Sequence[str], n: int = 3) -> str:
    names = list(names)
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


def _ours(entry: Path, outputs: Sequence[str]) -> bool:
    name = entry.name
    if name.startswith(".") and len(name) > 1:  # temp file of an interrupted atomic write: .joints3d.json.x1y2.json
        name = name[1:]
        return any(fnmatch.fnmatch(name, p.rstrip("/") + "*") for p in outputs)
    for p in outputs:
        if p.endswith("/"):
            if entry.is_dir() and not entry.is_symlink() and fnmatch.fnmatch(name, p[:-1]):
                return True
        elif (entry.is_file() or entry.is_symlink()) and fnmatch.fnmatch(name, p):
            return True
    return False


def _inside(a: Path, b: Path) -> bool:
    """a is b or below it."""
    return a == b or b in a.parents


def prepare_output_dir(out: str | Path, inputs: Sequence[str | Path], outputs: Sequence[str] = INFER_OUTPUTS
                       ) -> Path:
    """Check and clean the output folder before any work (rules in the module docstring).

    Args:
        out: the output folder (created when missing).
        inputs: every input path of the run (keypoint folders or files, videos, image folders, calibration).
        outputs: names / glob patterns of what the run writes (folders end in ``/``); entries matching them are
            removed from ``out``, any other entry is an error.

    Returns:
        ``out`` resolved, existing, writable and holding nothing of an earlier run.
    """
    out = Path(out).expanduser()
    target = out.resolve()
    for p in inputs:
        src = Path(p).expanduser().resolve()
        if src.is_dir() and _inside(target, src):
            raise AdafuseError(f"--out {out} is inside the input folder {p}; write the outputs elsewhere")
        if _inside(src, target):
            raise AdafuseError(f"--out {out} holds the input {p}; write the outputs to a new folder")
    if target.exists() and not target.is_dir():
        raise AdafuseError(f"--out {out} is a file, not a folder")
    try:
        target.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=target, prefix=".adafuse-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise AdafuseError(f"--out {out} is not writable ({exc.strerror or exc})") from None
    entries = sorted(target.iterdir())
    foreign = [e.name + ("/" if e.is_dir() else "") for e in entries if not _ours(e, outputs)]
    if foreign:
        raise AdafuseError(f"--out {out} already holds files adafuse did not write ({_listing(foreign)}); "
                           "choose a new or empty folder")
    for e in entries:  # outputs of an earlier run: removed so that none is left beside the new ones
        try:
            shutil.rmtree(e) if e.is_dir() and not e.is_symlink() else e.unlink()
        except OSError as exc:
            raise AdafuseError(f"--out {out}: cannot remove {e.name} of an earlier run ({exc.strerror})") from None
    return target
