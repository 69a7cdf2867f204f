"""DeepMimic motion clips (shipped in ``pybullet_data``) and forward kinematics to our 15 joints.

A DeepMimic frame has 44 values: ``[dt, root_pos(3), root_quat(4, wxyz), chest(4), neck(4), r_hip(4), r_knee(1),
r_ankle(4), r_shoulder(4), r_elbow(1), l_hip(4), l_knee(1), l_ankle(4), l_shoulder(4), l_elbow(1)]``, in the
y-up frame of ``pybullet_data/humanoid/humanoid.urdf`` loaded with ``globalScaling=0.25`` (metres).
Every joint origin of that URDF has zero rpy, so the kinematics is: ``p_child = p_parent + R_parent @ offset``,
``R_child = R_parent @ R_joint``. We compute it ourselves, vectorised over frames (a test checks it against
pybullet's own kinematics), and convert to our z-up world: ``(x, y, z)_ours = (x, -z, y)_deepmimic``.

Coordinate frames: world metres, z up, floor at z = 0.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from adafuse.errors import MissingDependencyError

SCALE = 0.25
CLIP_NAMES: tuple[str, ...] = (
    "walk", "run", "jump", "kick", "punch", "spinkick", "spin", "backflip", "cartwheel", "crawl", "roll",
    "dance_a", "dance_b", "getup_facedown", "getup_faceup",
)

# DeepMimic links in FK order: (name, parent index, offset in parent frame (URDF units), dof kind)
LINKS: tuple[tuple[str, int, tuple[float, float, float], str], ...] = (
    ("root", -1, (0.0, 0.0, 0.0), "free"),
    ("chest", 0, (0.0, 0.944604, 0.0), "sphere"),
    ("neck", 1, (0.0, 0.895576, 0.0), "sphere"),
    ("right_hip", 0, (0.0, 0.0, 0.339548), "sphere"),
    ("right_knee", 3, (0.0, -1.686184, 0.0), "revolute"),
    ("right_ankle", 4, (0.0, -1.639480, 0.0), "sphere"),
    ("right_shoulder", 1, (-0.096200, 0.974000, 0.732440), "sphere"),
    ("right_elbow", 6, (0.0, -1.099152, 0.0), "revolute"),
    ("right_wrist", 7, (0.0, -1.035788, 0.0), "fixed"),
    ("left_hip", 0, (0.0, 0.0, -0.339548), "sphere"),
    ("left_knee", 9, (0.0, -1.686184, 0.0), "revolute"),
    ("left_ankle", 10, (0.0, -1.639480, 0.0), "sphere"),
    ("left_shoulder", 1, (-0.096200, 0.974000, -0.732440), "sphere"),
    ("left_elbow", 12, (0.0, -1.099152, 0.0), "revolute"),
    ("left_wrist", 13, (0.0, -1.035788, 0.0), "fixed"),
)
LINK_INDEX = {name: i for i, (name, *_rest) in enumerate(LINKS)}
# Order of the joint values in a DeepMimic frame after dt, root pos and root quat.
FRAME_ORDER = ("chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
               "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow")

# Our 15 joints (adafuse.data.joints.OCCLUSION_PERSON order) as DeepMimic link origins.
OP_FROM_LINKS: tuple[str, ...] = (
    "root", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle", "chest",
    "neck", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist",
)

# y-up (DeepMimic) -> z-up (ours): a rotation of +90 degrees about x.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def data_path() -> Path:
    """The ``pybullet_data`` folder; a one-line error with the install command when pybullet is missing."""
    try:
        import pybullet_data
    except ModuleNotFoundError as exc:  # pragma: no cover - depends on the environment
        raise MissingDependencyError("motion clips need pybullet: pip install 'adafuse[render]'") from exc
    return Path(pybullet_data.getDataPath())


@dataclass(frozen=True)
class Clip:
    """One DeepMimic clip: ``frames`` (T, 44) raw values, ``times`` (T,) seconds from the first frame."""

    name: str
    frames: np.ndarray
    times: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])


@lru_cache(maxsize=None)
def load_clip(name: str) -> Clip:
    """Load ``humanoid3d_<name>.txt`` from pybullet_data."""
    if name not in CLIP_NAMES:
        raise ValueError(f"clip must be one of {CLIP_NAMES}, got {name!r}")
    path = data_path() / "data" / "motions" / f"humanoid3d_{name}.txt"
    frames = np.asarray(json.loads(path.read_text())["Frames"], dtype=np.float64)
    if frames.ndim != 2 or frames.shape[1] != 44:
        raise ValueError(f"{path}: expected frames of 44 values, got shape {frames.shape}")
    times = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
    return Clip(name, frames, times)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(*, 4) quaternions w, x, y, z (normalised here) -> (*, 3, 3) rotation matrices."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    o, i = np.zeros_like(angle), np.ones_like(angle)
    return np.stack([np.stack([c, -s, o], -1), np.stack([s, c, o], -1), np.stack([o, o, i], -1)], -2)


def _slerp(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(*, 4) spherical interpolation with weights a (*, 1), shortest arc."""
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    dot = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot).clip(-1.0, 1.0)
    theta = np.arccos(dot)
    s = np.sin(theta)
    small = s < 1e-6
    w0 = np.where(small, 1 - a, np.sin((1 - a) * theta) / np.where(small, 1, s))
    w1 = np.where(small, a, np.sin(a * theta) / np.where(small, 1, s))
    return w0 * q0 + w1 * q1


def sample_frames(clip: Clip, times: np.ndarray) -> np.ndarray:
    """(N,) times in seconds -> (N, 44) frames interpolated (linear positions/angles, slerp quaternions)."""
    t = np.clip(np.asarray(times, dtype=np.float64), 0.0, clip.duration)
    i1 = np.clip(np.searchsorted(clip.times, t, side="right"), 1, len(clip.times) - 1)
    i0 = i1 - 1
    span = np.maximum(clip.times[i1] - clip.times[i0], 1e-9)
    a = ((t - clip.times[i0]) / span).clip(0, 1)[:, None]
    f0, f1 = clip.frames[i0], clip.frames[i1]
    out = f0 * (1 - a) + f1 * a
    out[:, 4:8] = _slerp(f0[:, 4:8], f1[:, 4:8], a)
    col = 8
    for name in FRAME_ORDER:
        kind = LINKS[LINK_INDEX[name]][3]
        if kind == "sphere":
            out[:, col:col + 4] = _slerp(f0[:, col:col + 4], f1[:, col:col + 4], a)
            col += 4
        else:
            col += 1
    return out


@dataclass(frozen=True)
class Pose:
    """Forward kinematics of N frames, in our z-up world (metres).

    Attributes:
        positions: (N, L, 3) link origins of ``LINKS``.
        rotations: (N, L, 3, 3) link orientations (columns: the link's x, y, z axes in the world).
    """

    positions: np.ndarray
    rotations: np.ndarray

    def link(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        i = LINK_INDEX[name]
        return self.positions[:, i], self.rotations[:, i]

    def joints15(self) -> np.ndarray:
        """(N, 15, 3) our joints, ``adafuse.data.joints.OCCLUSION_PERSON`` order."""
        return self.positions[:, [LINK_INDEX[n] for n in OP_FROM_LINKS]]

    def transformed(self, R: np.ndarray, t: np.ndarray) -> "Pose":
        """The pose moved by ``X -> R X + t`` with R (3, 3), t (3,)."""
        return Pose(self.positions @ R.T + t, R @ self.rotations)


def mirror_frames(frames: np.ndarray) -> np.ndarray:
    """(N, 44) DeepMimic frames -> (N, 44) the mirror-image motion: the left limbs do what the right ones did.

    The humanoid is symmetric about its x-y plane (left offsets are the right ones with z negated), so the mirror
    ``M = diag(1, 1, -1)`` (in our world: y -> -y) maps a pose to a pose: positions ``M p``, rotations
    ``M R M`` (quaternion w, x, y, z -> w, -x, -y, z), revolute angles (about z) unchanged, and the left and right
    joints' values exchanged. ``forward_kinematics(mirror_frames(f))`` is the reflection of
    ``forward_kinematics(f)`` with left and right links exchanged (tested).
    """
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[1] != 44:
        raise ValueError(f"frames must have shape (N, 44), got {frames.shape}")
    cols: dict[str, slice] = {}
    col = 8
    for name in FRAME_ORDER:
        width = 4 if LINKS[LINK_INDEX[name]][3] == "sphere" else 1
        cols[name] = slice(col, col + width)
        col += width
    out = frames.copy()
    out[:, 3] = -frames[:, 3]  # root z (DeepMimic's lateral axis)
    for name, c in [("root", slice(4, 8))] + list(cols.items()):
        other = name.replace("right_", "left_") if name.startswith("right_") else name.replace("left_", "right_")
        src = frames[:, cols[other]] if other in cols else frames[:, c]
        if c.stop - c.start == 4:
            out[:, c] = src * np.array([1.0, -1.0, -1.0, 1.0])
        else:
            out[:, c] = src
    return out


def forward_kinematics(frames: np.ndarray) -> Pose:
    """(N, 44) DeepMimic frames -> ``Pose`` in our z-up world (metres)."""
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[1] != 44:
        raise ValueError(f"frames must have shape (N, 44), got {frames.shape}")
    n = frames.shape[0]
    local: dict[str, np.ndarray] = {}
    col = 8
    for name in FRAME_ORDER:
        kind = LINKS[LINK_INDEX[name]][3]
        if kind == "sphere":
            local[name] = quat_to_matrix(frames[:, col:col + 4])
            col += 4
        else:
            local[name] = _rot_z(frames[:, col])
            col += 1
    pos = np.zeros((n, len(LINKS), 3))
    rot = np.zeros((n, len(LINKS), 3, 3))
    pos[:, 0] = frames[:, 1:4]
    rot[:, 0] = quat_to_matrix(frames[:, 4:8])
    for i, (name, parent, offset, kind) in enumerate(LINKS[1:], start=1):
        off = np.asarray(offset) * SCALE
        pos[:, i] = pos[:, parent] + np.einsum("nij,j->ni", rot[:, parent], off)
        rot[:, i] = rot[:, parent] @ local[name] if kind != "fixed" else rot[:, parent]
    M = Y_UP_TO_Z_UP
    return Pose(pos @ M.T, M @ rot)


def foot_points(pose: Pose) -> np.ndarray:
    """(N, 4, 3) heel and toe points of both feet (the URDF's foot boxes), for floor contact."""
    pts = []
    for side in ("right_ankle", "left_ankle"):
        p, r = pose.link(side)
        for local in ((-0.17, -0.2, 0.0), (0.53, -0.2, 0.0)):
            pts.append(p + np.einsum("nij,j->ni", r, np.asarray(local) * SCALE))
    return np.stack(pts, 1)


@lru_cache(maxsize=None)
def clip_floor_offset(name: str) -> float:
    """Height in metres of the clip's floor in its own coordinates.

    The clips were made on a ground plane at 0; a few sink their soles into it on some frames (run: up to 6 cm),
    so the floor is lowered to the 5th percentile of the per-frame lowest sole when that is below 0.
    """
    clip = load_clip(name)
    pose = forward_kinematics(clip.frames)
    lowest = foot_points(pose)[..., 2].min(1)
    return min(0.0, float(np.percentile(lowest, 5)))
