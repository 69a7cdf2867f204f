"""Writers for 3D joint trajectories: JSON, NPZ, TRC (OpenSim) and C3D; every file is written atomically.

All writers take ``joints``: (T, J, 3) float world coordinates in metres, NaN where a joint is missing in a frame,
and ``names``: J marker names. TRC and C3D may change the up axis (``up="y"`` for OpenSim, see ``to_y_up``).
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from adafuse.errors import ShapeError
from adafuse.io.atomic import atomic_open

# Marker names for OpenSim/Pose2Sim users (Pose2Sim's own names where the joint is the same keypoint).
MARKER_NAMES: dict[str, str] = {
    "root": "CHip", "rhip": "RHip", "rknee": "RKnee", "rankle": "RAnkle", "lhip": "LHip", "lknee": "LKnee",
    "lankle": "LAnkle", "belly": "Spine", "neck": "Neck", "lshoulder": "LShoulder", "lelbow": "LElbow",
    "lwrist": "LWrist", "rshoulder": "RShoulder", "relbow": "RElbow", "rwrist": "RWrist",
}


def _check(joints: np.ndarray, names: Sequence[str]) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3:
        raise ShapeError(f"joints must have shape (T, J, 3), got {joints.shape}")
    if len(names) != joints.shape[1]:
        raise ShapeError(f"names has {len(names)} entries but joints has {joints.shape[1]} joints")
    return joints


def to_y_up(joints: np.ndarray) -> np.ndarray:
    """Z-up world (x, y, z) to OpenSim's Y-up axes, as Pose2Sim writes TRC files: (X, Y, Z) = (y, z, x)."""
    return np.asarray(joints)[..., [1, 2, 0]]


def write_json(path: str | Path, data: dict[str, Any], indent: int | None = 1) -> Path:
    """Write a JSON document atomically (NaN written as null)."""
    def clean(v: Any) -> Any:
        if type(v) is float:  # the bulk of a joints file first: one type check per number
            return v if math.isfinite(v) else None
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.ndarray):
            if v.dtype.kind == "f":  # NaN -> None in one array pass, no per-number walk
                obj = v.astype(object)
                obj[~np.isfinite(v)] = None
                return obj.tolist()
            return v.tolist() if v.dtype.kind in "biu" else clean(v.tolist())
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (float, np.floating)):
            return None if not np.isfinite(v) else float(v)
        if isinstance(v, np.integer):
            return int(v)
        if isinstance(v, np.bool_):
            return bool(v)
        return v

    with atomic_open(path, "w") as f:
        json.dump(clean(data), f, indent=indent)
    return Path(path)


def write_joints_json(
    path: str | Path, joints: np.ndarray, names: Sequence[str], frames: Sequence[int], fps: float,
    extra: dict[str, np.ndarray] | None = None, meta: dict[str, Any] | None = None,
) -> Path:
    """3D joints per frame as JSON: ``{"joint_names", "units": "m", "fps", "frames": [{"frame", "joints", ...}]}``.

    Args:
        joints: (T, J, 3) metres, NaN = missing (written as null).
        frames: T frame numbers.
        extra: per-frame arrays (T, ...) added to each frame's record under their key (e.g. ``n_views``).
        meta: more top-level keys.
    """
    joints = _check(joints, names)
    if len(frames) != joints.shape[0]:
        raise ShapeError(f"frames has {len(frames)} entries, joints has {joints.shape[0]} frames")
    rows = joints.tolist()  # (T, J, 3) lists; a joint with any missing coordinate is null
    for t, j in zip(*np.nonzero(~np.isfinite(joints).all(-1))):
        rows[t][j] = None
    records = []
    for t, n in enumerate(frames):
        rec: dict[str, Any] = {"frame": int(n), "joints": rows[t]}
        for k, v in (extra or {}).items():
            rec[k] = np.asarray(v)[t]
        records.append(rec)
    doc = {"joint_names": list(names), "units": "m", "fps": float(fps), **(meta or {}), "frames": records}
    return write_json(path, doc, indent=None)


def write_npz(path: str | Path, **arrays: Any) -> Path:
    """Write arrays to an ``.npz`` atomically."""
    with atomic_open(path, "wb") as f:
        np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
    return Path(path)


def write_trc(
    path: str | Path, joints: np.ndarray, names: Sequence[str], fps: float, first_frame: int = 0,
    up: str = "y", units: str = "m",
) -> Path:
    """Write an OpenSim TRC marker file (the layout Pose2Sim writes).

    Args:
        joints: (T, J, 3) metres in a Z-up world; NaN = missing (written as empty fields, which OpenSim reads as
            missing markers).
        names: J marker names.
        fps: frame rate.
        first_frame: the original number of the first frame (``OrigDataStartFrame``).
        up: ``"y"`` rotates the Z-up world to OpenSim's Y-up axes (``to_y_up``); ``"z"`` keeps the world axes.
        units: ``"m"`` or ``"mm"``.
    """
    joints = _check(joints, names)
    if up not in ("y", "z"):
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    if units not in ("m", "mm"):
        raise ValueError(f"units must be 'm' or 'mm', got {units!r}")
    pts = to_y_up(joints) if up == "y" else joints
    pts = pts * (1000.0 if units == "mm" else 1.0)
    T, J = pts.shape[:2]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{fps:g}\t{fps:g}\t{T}\t{J}\t{units}\t{fps:g}\t{first_frame}\t{T}",
        "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(J)),
    ]
    for t in range(T):
        vals = ["" if not np.isfinite(v) else repr(float(v)) for v in pts[t].reshape(-1)]
        lines.append("\t".join([str(t + 1), repr(t / fps)] + vals))
    with atomic_open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return Path(path)


def read_trc(path: str | Path) -> tuple[np.ndarray, list[str], float]:
    """Read a TRC file (ours or Pose2Sim's): (T, J, 3) in the file's own axes and units, marker names, rate."""
    text = Path(path).read_text().splitlines()
    rate = float(text[2].split("\t")[0])
    names = [n for n in text[3].split("\t")[2:] if n.strip()]
    rows = []
    for line in text[5:]:
        if not line.strip():
            continue
        parts = line.split("\t")[2:]
        vals = [float(p) if p.strip() else np.nan for p in parts[: 3 * len(names)]]
        vals += [np.nan] * (3 * len(names) - len(vals))
        rows.append(vals)
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), len(names), 3), names, rate


# ---- C3D ------------------------------------------------------------------------------------------------------------
# A minimal writer of the C3D format (Intel byte order, float point data, no analog channels), after the format
# description at c3d.org: a 512-byte header block, a parameter section of 512-byte blocks (groups POINT and
# ANALOG), then for every frame and point four float32 (x, y, z, residual); residual -1 marks a missing point.

_INTEL = 84
# POINT:X_SCREEN, Y_SCREEN per up axis of the written points (Y up: Pose2Sim's own declaration)
C3D_SCREEN_AXES = {"y": ("+Z", "+Y"), "z": ("+X", "+Z")}


def _param(name: str, group_id: int, dtype: int, dims: Sequence[int], data: bytes, desc: str = "") -> bytes:
    nm = name.upper().encode("ascii")
    ds = desc.encode("ascii")
    body = struct.pack("<bB", dtype, len(dims)) + bytes(dims) + data + struct.pack("<B", len(ds)) + ds
    # offset counts from the start of the offset field itself to the next item
    return struct.pack("<bb", len(nm), group_id) + nm + struct.pack("<h", 2 + len(body)) + body


def _group(name: str, group_id: int, desc: str = "") -> bytes:
    nm = name.upper().encode("ascii")
    ds = desc.encode("ascii")
    body = struct.pack("<B", len(ds)) + ds
    return struct.pack("<bb", len(nm), -group_id) + nm + struct.pack("<h", 2 + len(body)) + body


def _char_param(name: str, gid: int, strings: Sequence[str], desc: str = "") -> bytes:
    width = max([1] + [len(s) for s in strings])
    data = b"".join(s.encode("ascii").ljust(width) for s in strings)
    return _param(name, gid, -1, (width, len(strings)) if len(strings) != 1 else (width,), data, desc)


def write_c3d(
    path: str | Path, joints: np.ndarray, names: Sequence[str], fps: float, first_frame: int = 1,
    up: str = "y", units: str = "mm",
) -> Path:
    """Write a C3D file with one 3D point per joint (float format, no analog data), its axes declared.

    With the default ``up="y"`` the points are in the same axes as ``write_trc``'s (Pose2Sim's convention, Y up)
    and POINT:X_SCREEN / Y_SCREEN say ``+Z`` / ``+Y``, exactly as Pose2Sim's own C3D export (``convert_to_c3d``
    in Pose2Sim 0.8.4 ``common.py``) declares them; ``up="z"`` keeps the Z-up world and declares ``+X`` / ``+Z``.

    Args:
        joints: (T, J, 3) metres; NaN = missing (residual -1, coordinates 0).
        names: J point labels (at most 32 characters each).
        fps: point rate.
        first_frame: number of the first frame (1-based in C3D).
        up: ``"y"`` writes ``to_y_up`` of a Z-up world (as the TRC); ``"z"`` keeps the world axes.
        units: ``"mm"`` (the C3D habit) or ``"m"``; recorded in POINT:UNITS.
    """
    joints = _check(joints, names)
    if up not in ("y", "z") or units not in ("m", "mm"):
        raise ValueError(f"up must be 'y' or 'z' and units 'm' or 'mm', got {up!r}, {units!r}")
    T, J = joints.shape[:2]
    if T > 65535 or J > 65535 or first_frame + T - 1 > 65535:
        raise ShapeError(f"C3D holds at most 65535 frames and points, got {T} frames of {J}")
    pts = (to_y_up(joints) if up == "y" else joints) * (1000.0 if units == "mm" else 1.0)
    scale = -1.0  # negative: float data
    x_screen, y_screen = C3D_SCREEN_AXES[up]

    def build(data_start: int) -> bytes:
        items = [
            _group("POINT", 1, "3D points"),
            _param("USED", 1, 2, (), struct.pack("<h", J), "number of points"),
            _param("SCALE", 1, 4, (), struct.pack("<f", scale), "negative: float data"),
            _param("RATE", 1, 4, (), struct.pack("<f", fps), "frames per second"),
            _param("DATA_START", 1, 2, (), struct.pack("<h", data_start), "first block of point data"),
            _param("FRAMES", 1, 2, (), struct.pack("<H", T), "number of frames"),
            _char_param("UNITS", 1, [units], "units of the point coordinates"),
            _char_param("X_SCREEN", 1, [x_screen], "axis pointing right on screen"),
            _char_param("Y_SCREEN", 1, [y_screen], "axis pointing up on screen"),
            _char_param("LABELS", 1, [n[:32] for n in names], "point labels"),
            _char_param("DESCRIPTIONS", 1, ["adafuse joint"] * J, "point descriptions"),
            _group("ANALOG", 2, "analog channels"),
            _param("USED", 2, 2, (), struct.pack("<h", 0), "number of analog channels"),
            _param("RATE", 2, 4, (), struct.pack("<f", 0.0), "analog rate (no analog data)"),
            _param("GEN_SCALE", 2, 4, (), struct.pack("<f", 1.0), "general scale"),
        ]
        # the last item's offset is 0 (end of the parameter section)
        last = bytearray(items[-1])
        nlen = abs(struct.unpack("<b", last[:1])[0])
        last[2 + nlen : 4 + nlen] = struct.pack("<h", 0)
        items[-1] = bytes(last)
        blob = b"".join(items)
        n_blocks = (4 + len(blob) + 511) // 512
        head = struct.pack("<BBBB", 1, 0x50, n_blocks, _INTEL)
        return (head + blob).ljust(512 * n_blocks, b"\0")

    params = build(0)
    data_start = 2 + len(params) // 512
    params = build(data_start)
    header = bytearray(512)
    struct.pack_into("<BB", header, 0, 2, 0x50)
    struct.pack_into("<HHHHH", header, 2, J, 0, first_frame, first_frame + T - 1, 0)
    struct.pack_into("<f", header, 12, scale)
    struct.pack_into("<HH", header, 16, data_start, 0)
    struct.pack_into("<f", header, 20, fps)
    ok = np.isfinite(pts).all(-1)
    rec = np.zeros((T, J, 4), dtype="<f4")
    rec[..., :3] = np.where(ok[..., None], pts, 0.0)
    rec[..., 3] = np.where(ok, 0.0, -1.0)
    data = rec.tobytes()
    data = data.ljust(((len(data) + 511) // 512) * 512, b"\0")
    with atomic_open(path, "wb") as f:
        f.write(bytes(header) + params + data)
    return Path(path)
