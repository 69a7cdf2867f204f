"""Helpers of the inference tests: a small synthetic rig: 4 cameras, a BODY_25B person moving a little, OpenPose JSON
files and a Pose2Sim-style calibration TOML, all written under tmp_path (no network, no fetched data)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from adafuse.bench.infer import BODY_25B_REST  # noqa: F401 - the rest pose the infer tests share
from adafuse.data.generate.rigs import look_at
from adafuse.geometry.camera import Cameras
from adafuse.io.keypoints import write_openpose_json as write_openpose

# BODY_25B keypoints of a standing person facing +y (z up, metres); the person's left is -x.


def make_cameras(n: int = 4, radius: float = 3.5, size: int = 1000, f: float = 900.0) -> Cameras:
    Ks, Rs, ts, ds = [], [], [], []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        C = np.array([radius * np.cos(a), radius * np.sin(a), 1.2 + 0.2 * (i % 2)])
        R, t = look_at(C, np.array([0.0, 0.0, 0.9]))
        Ks.append([[f, 0, size / 2 + 3 * i], [0, f, size / 2 - 2 * i], [0, 0, 1]])
        Rs.append(R)
        ts.append(t)
        ds.append([-0.04 * (i == 1), 0.01 * (i == 1), 0.0, 0.0, 0.0])
    t = lambda x: torch.tensor(np.asarray(x, dtype=np.float64))  # noqa: E731
    return Cameras.create(t(Ks), t(Rs), t(ts), t(ds), t([[size, size]] * n), [f"cam_{i + 1:02d}" for i in range(n)])


def write_pose2sim_toml(path: Path, cams: Cameras) -> Path:
    import cv2

    lines = []
    for v, name in enumerate(cams.names):
        rvec = cv2.Rodrigues(cams.R[v].numpy())[0].ravel()
        K = cams.K[v].numpy()
        lines += [
            f"[{name}]", f'name = "{name}"', f"size = [ {cams.size[v, 0]:.1f}, {cams.size[v, 1]:.1f}]",
            "matrix = [ " + ", ".join("[ " + ", ".join(repr(float(x)) for x in row) + "]" for row in K) + "]",
            "distortions = [ " + ", ".join(repr(float(x)) for x in cams.dist[v, :4].numpy()) + "]",
            "rotation = [ " + ", ".join(repr(float(x)) for x in rvec) + "]",
            "translation = [ " + ", ".join(repr(float(x)) for x in cams.t[v].numpy()) + "]",
            "fisheye = false", "",
        ]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    path.write_text("\n".join(lines))
    return path


@dataclass
class Rig:
    cams: Cameras
    calib: Path
    pose_dir: Path
    world: np.ndarray  # (T, 25, 3) BODY_25B keypoints
    keypoints: np.ndarray  # (T, V, 25, 3) projected, with confidence
    frames: int


def build_rig(tmp_path: Path, frames: int = 10, distractor_view: int | None = 0, dropout: tuple | None = None,
              independent: bool = False) -> Rig:
    """Project a moving BODY_25B person into 4 cameras and write OpenPose JSON + a Pose2Sim TOML.

    distractor_view: in that view a larger second person (off to the side, 1 m closer) is added to every frame.
    dropout: (view, first, last) frames where that view has no detection file content.
    independent: every frame a person at an independent random place within 0.6 m (not a sequence).
    """
    cams = make_cameras()
    T = frames
    t = np.arange(T)
    shift = np.stack([0.1 * np.sin(t / 3), 0.05 * t / T, np.zeros(T)], -1)
    if independent:
        shift = np.random.default_rng(1).uniform(-0.6, 0.6, (T, 3)) * np.array([1.0, 1.0, 0.0])
    world = BODY_25B_REST[None] + shift[:, None]
    V = len(cams)
    uv = cams.project(torch.from_numpy(world).unsqueeze(1).expand(T, V, 25, 3)).numpy()
    rng = np.random.default_rng(0)
    conf = rng.uniform(0.6, 0.95, size=uv.shape[:-1])
    kp = np.concatenate([uv, conf[..., None]], -1)
    pose = tmp_path / "pose"
    for v in range(V):
        d = pose / f"cam{v + 1:02d}_json"
        d.mkdir(parents=True)
        (d / "del_000000_0.json").write_text("")  # Pose2Sim leaves such empty files
        for f in range(T):
            people = [kp[f, v]]
            if dropout is not None and dropout[0] == v and dropout[1] <= f <= dropout[2]:
                people = []
            if distractor_view == v:
                other = world[f] + np.array([0.97, 0.93, 0.0])  # 1.2 m towards camera 1, 0.6 m aside
                o = cams[v].project(torch.from_numpy(other)).numpy()
                o_kp = np.concatenate([o, np.full((25, 1), 0.9)], -1)
                people = [o_kp] + people  # the distractor comes first and is larger
            write_openpose(d / f"cam{v + 1:02d}.{f:04d}.json", people)
    calib = write_pose2sim_toml(tmp_path / "Calib.toml", cams)
    return Rig(cams, calib, pose, world, kp, T)


def write_frame_images(root, cams, frames):
    """One image folder per camera; pixel (0, 0) tells the stand-ins the frame (blue) and the view (green)."""
    for v, name in enumerate(cams.names):
        d = root / name.replace("_", "")
        d.mkdir(parents=True)
        for t in range(frames):
            img = np.full((1000, 1000, 3), 90, np.uint8)
            img[0, 0] = (t, v, 0)  # BGR on disk: frame in blue, view in green
            cv2.imwrite(str(d / f"{t:03d}.png"), img)
