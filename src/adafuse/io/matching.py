"""Which calibrated camera each input (keypoint folder, video, NumPy file) belongs to.

Rules, in this order (never by sorted order: a wrong guess moves the 3D by metres without a word):

1. an explicit mapping ``{input: calibrated camera}`` (``--cameras view_a=cam1,view_b=cam2``), complete;
2. equal names (an input's stem, less a trailing ``_json``, equals a calibrated camera's name);
3. equal camera numbers (the last number in each name: ``cam01_json`` <-> ``cam_1``), unique on both sides.

Anything else raises ``AdafuseError`` in one line that says how to give the mapping.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

from adafuse.errors import AdafuseError

__all__ = ["match_cameras", "parse_camera_mapping", "input_stem"]


def _short(names: Sequence[str], n: int = 6) -> str:
    """A name list cut to ``n`` entries (error messages stay one short line whatever the number of inputs)."""
    names = [str(x) for x in names]
    head = ", ".join(names[:n])
    return f"[{head}{f', ... ({len(names)} in all)' if len(names) > n else ''}]"


def input_stem(name: str | Path) -> str:
    """The camera name an input stands for: its file stem less a trailing ``_json`` (``cam01_json`` -> cam01)."""
    stem = Path(str(name)).name
    for suffix in (".npy", ".npz", ".mp4", ".avi", ".mov", ".mkv"):
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
    return stem[:-5] if stem.endswith("_json") else stem


def _number(name: str) -> int | None:
    nums = re.findall(r"\d+", input_stem(name))
    return int(nums[-1]) if nums else None


def parse_camera_mapping(text: str) -> dict[str, str]:
    """``"view_a=cam1,view_b=cam2"`` -> ``{"view_a": "cam1", "view_b": "cam2"}``; malformed text is an error."""
    out: dict[str, str] = {}
    for item in (t.strip() for t in text.split(",")):
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise AdafuseError(f"--cameras: {item!r} is not INPUT=CAMERA (e.g. --cameras view_a=cam1,view_b=cam2)")
        if key.strip() in out:
            raise AdafuseError(f"--cameras: input {key.strip()!r} is mapped twice")
        out[key.strip()] = value.strip()
    return out


def _explicit(calib: list[str], stems: list[str], explicit: dict[str, str]) -> list[int]:
    unknown_in = sorted(set(explicit) - set(stems))
    if unknown_in:
        raise AdafuseError(f"--cameras names input(s) {_short(unknown_in)} that are not among the inputs "
                           f"{_short(stems)}")
    missing = [s for s in stems if s not in explicit]
    if missing:
        raise AdafuseError(f"--cameras gives no camera for input(s) {_short(missing)}; map every input")
    unknown_cam = sorted({c for c in explicit.values() if c not in calib})
    if unknown_cam:
        raise AdafuseError(f"--cameras names camera(s) {_short(unknown_cam)} that the calibration lacks "
                           f"(its cameras: {_short(calib)})")
    targets = [explicit[s] for s in stems]
    if len(set(targets)) != len(targets):
        raise AdafuseError("--cameras maps two inputs to one calibrated camera")
    return [calib.index(c) for c in targets]


def match_cameras(calib_names: Sequence[str], input_names: Sequence[str],
                  explicit: dict[str, str] | None = None) -> tuple[list[int], str]:
    """Index of the calibrated camera for each input, and how they were matched (see the module docstring).

    Args:
        calib_names: V_c names of the calibrated cameras, in the calibration's order.
        input_names: V inputs (folder or file names; their stems, less ``_json``, are compared).
        explicit: ``{input stem: calibrated camera name}`` for every input, or None.

    Returns:
        (V indices into ``calib_names``, ``"by mapping"`` | ``"by name"`` | ``"by camera number"``).
    """
    calib = [str(n) for n in calib_names]
    stems = [input_stem(n) for n in input_names]
    if len(set(stems)) != len(stems):
        raise AdafuseError(f"two inputs have the same name among {_short(stems)}; give each camera its own name")
    if len(stems) > len(calib):
        raise AdafuseError(f"{len(stems)} inputs but the calibration has only {len(calib)} cameras {_short(calib)}")
    if explicit:
        return _explicit(calib, stems, explicit), "by mapping"
    if all(s in calib for s in stems):
        return [calib.index(s) for s in stems], "by name"
    cn = [_number(n) for n in calib]
    inn = [_number(n) for n in stems]
    if None not in cn and None not in inn and len(set(cn)) == len(cn) and len(set(inn)) == len(inn) \
            and set(inn) <= set(cn):
        return [cn.index(i) for i in inn], "by camera number"
    example = ",".join(f"{s}={c}" for s, c in zip(stems[:2], calib[:2]))
    raise AdafuseError(
        f"cannot tell which calibrated camera {_short(calib)} each input {_short(stems)} is: names and camera "
        f"numbers do not match; name inputs after the cameras or give --cameras {example},..."
    )
