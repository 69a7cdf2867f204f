"""Camera rigs: the paper's ``occlusion-person`` rig and parametric ones (count, radius, heights, jitter,
intrinsics, distortion).

Cameras follow ``adafuse.geometry.camera``: ``x_cam = R X + t``, OpenCV axes (x right, y down, z forward),
pixels with (0, 0) at the centre of the top-left pixel. World: metres, z up.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from adafuse.config.base import load_config
from adafuse.config.data import RIGS, RigConfig
from adafuse.errors import ConfigError
from adafuse.geometry.camera import look_at as _look_at


@dataclass(frozen=True)
class RigCameras:
    """Numpy cameras of one rig: K (V, 3, 3), R (V, 3, 3), t (V, 3), dist (V, 5), size (V, 2) as (W, H)."""

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray
    size: np.ndarray
    names: tuple[str, ...]

    @property
    def centers(self) -> np.ndarray:
        """(V, 3) camera centres in the world."""
        return -np.einsum("vji,vj->vi", self.R, self.t)

    def to_cameras(self):
        """The same cameras as an ``adafuse.geometry.camera.Cameras`` of shape (V,)."""
        import torch

        from adafuse.geometry.camera import Cameras

        f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        return Cameras.create(f(self.K), f(self.R), f(self.t), f(self.dist), f(self.size), self.names)


def resolve_rig(name_or_path: str | RigConfig) -> RigConfig:
    """A named rig (``adafuse.config.data.RIGS``) or a TOML/YAML file of ``RigConfig`` fields."""
    if isinstance(name_or_path, RigConfig):
        return name_or_path
    if name_or_path in RIGS:
        return RIGS[name_or_path]
    path = Path(name_or_path)
    if path.suffix in (".toml", ".yaml", ".yml") and path.exists():
        return load_config(path, RigConfig)
    raise ConfigError(f"rig: unknown rig {name_or_path!r}; use one of {sorted(RIGS)} or a .toml/.yaml file")


def look_at(center: np.ndarray, target: np.ndarray, roll: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``adafuse.geometry.camera.look_at`` on NumPy arrays: R (3, 3), t (3,) of a camera at ``center``."""
    R, t = _look_at(torch.as_tensor(center, dtype=torch.float64), torch.as_tensor(target, dtype=torch.float64),
                    float(roll))
    return R.numpy(), t.numpy()


def make_rig(cfg: RigConfig, width: int, rng: np.random.Generator, center: np.ndarray | None = None) -> RigCameras:
    """Draw the cameras of ``cfg`` around ``center`` (3,) (the person's mean position on the floor).

    Args:
        cfg: the rig.
        width: image width in pixels (height = round(width * cfg.aspect)).
        rng: random generator (only used by the jitter fields and ``random_azimuth``).
        center: (3,) rig centre on the floor; default the origin.
    """
    if cfg.n_cameras < 1:
        raise ConfigError(f"rig.n_cameras must be >= 1, got {cfg.n_cameras}")
    if not cfg.heights:
        raise ConfigError("rig.heights must hold at least one height")
    center = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64)
    V = cfg.n_cameras
    W = int(width)
    H = int(round(width * cfg.aspect))
    u = lambda a: rng.uniform(-a, a, V) if a else np.zeros(V)  # noqa: E731
    az0 = rng.uniform(0, 2 * np.pi) if cfg.random_azimuth else np.deg2rad(cfg.azimuth_offset_deg)
    az = az0 + 2 * np.pi * np.arange(V) / V + np.deg2rad(u(cfg.azimuth_jitter_deg))
    radius = cfg.radius + u(cfg.radius_jitter)
    heights = np.array([cfg.heights[i % len(cfg.heights)] for i in range(V)]) + u(cfg.height_jitter)
    heights = np.maximum(heights, 0.2)
    roll = np.deg2rad(u(cfg.roll_jitter_deg))
    fov = np.deg2rad(np.clip(cfg.fov_deg + u(cfg.fov_jitter_deg), 20.0, 140.0))
    f = (W / 2) / np.tan(fov / 2)
    cx = (W - 1) / 2 + u(cfg.principal_jitter) * W
    cy = (H - 1) / 2 + u(cfg.principal_jitter) * H
    K = np.zeros((V, 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = f, f, cx, cy, 1.0
    scale = np.array([0.2, 0.05, 0.002, 0.002, 0.0]) * cfg.distortion_jitter
    dist = np.asarray(cfg.distortion, dtype=np.float64)[None] + rng.uniform(-1, 1, (V, 5)) * scale
    Rs, ts = [], []
    for v in range(V):
        c = center + np.array([radius[v] * np.cos(az[v]), radius[v] * np.sin(az[v]), heights[v]])
        target = center + np.array([0.0, 0.0, cfg.target_height])
        if cfg.look_jitter:
            target = target + rng.uniform(-cfg.look_jitter, cfg.look_jitter, 3)
        R, t = look_at(c, target, roll[v])
        Rs.append(R)
        ts.append(t)
    size = np.tile(np.array([W, H], dtype=np.float64), (V, 1))
    return RigCameras(K, np.stack(Rs), np.stack(ts), dist, size, tuple(f"cam{v}" for v in range(V)))


def project(cams: RigCameras, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points with distortion.

    Args:
        cams: V cameras.
        X: (N, 3) world points.

    Returns:
        pixels (V, N, 2) and camera-frame points (V, N, 3).
    """
    xc = np.einsum("vij,nj->vni", cams.R, X) + cams.t[:, None]
    z = xc[..., 2]
    zs = np.where(z > 1e-9, z, np.nan)
    x, y = xc[..., 0] / zs, xc[..., 1] / zs
    k1, k2, p1, p2, k3 = (cams.dist[:, i, None] for i in range(5))
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u = cams.K[:, 0, 0, None] * xd + cams.K[:, 0, 1, None] * yd + cams.K[:, 0, 2, None]
    v = cams.K[:, 1, 1, None] * yd + cams.K[:, 1, 2, None]
    return np.stack([u, v], -1), xc
