"""Helpers of the multi-person tests: a ring of cameras around a floor area and people standing or walking on it,
projected to candidate keypoints with noise, missing views and false detections (all seeded)."""

from __future__ import annotations

import numpy as np
import torch

from adafuse.geometry.camera import Cameras

# our 15 joints (adafuse.data.joints.OCCLUSION_PERSON) of a person standing at the origin facing +y, metres
REST = np.array([
    [0.00, 0.00, 0.95], [-0.10, 0.00, 0.92], [-0.11, 0.03, 0.50], [-0.12, 0.00, 0.08], [0.10, 0.00, 0.92],
    [0.11, 0.03, 0.50], [0.12, 0.00, 0.08], [0.00, 0.01, 1.20], [0.00, 0.02, 1.45], [0.18, 0.00, 1.42],
    [0.22, 0.02, 1.15], [0.24, 0.08, 0.90], [-0.18, 0.00, 1.42], [-0.22, 0.02, 1.15], [-0.24, 0.08, 0.90],
])


def ring_cameras(V: int, radius: float = 4.0, size: tuple[int, int] = (1000, 800), f: float = 700.0,
                 seed: int = 0) -> Cameras:
    """V cameras on a ring looking at (0, 0, 1), heights 1.2-2.4 m, mild distortion."""
    rng = np.random.default_rng(seed)
    Ks, Rs, ts, ds = [], [], [], []
    for v in range(V):
        a = 2 * np.pi * v / V + rng.uniform(-0.2, 0.2)
        C = np.array([radius * np.cos(a), radius * np.sin(a), rng.uniform(1.2, 2.4)])
        z = np.array([0.0, 0.0, 1.0]) - C
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        Ks.append([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1]])
        Rs.append(R), ts.append(-R @ C), ds.append([rng.uniform(-0.05, 0.0), 0.01, 0, 0, 0])
    t = lambda a: torch.tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    return Cameras.create(t(Ks), t(Rs), t(ts), t(ds), t([list(size)] * V))


def place_people(P: int, rng: np.random.Generator, spread: float = 1.6, min_gap: float = 0.8) -> np.ndarray:
    """(P, 15, 3) people at random floor positions at least ``min_gap`` apart, random yaw and scale."""
    out, where = [], []
    while len(out) < P:
        xy = rng.uniform(-spread, spread, 2)
        if any(np.linalg.norm(xy - w) < min_gap for w in where):
            continue
        yaw, s = rng.uniform(0, 2 * np.pi), rng.uniform(0.85, 1.15)
        c, si = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -si, 0], [si, c, 0], [0, 0, 1]])
        out.append((REST * s) @ R.T + [xy[0], xy[1], 0.0])
        where.append(xy)
    return np.stack(out)


def detections(cams: Cameras, people: np.ndarray, rng: np.random.Generator, noise_px: float = 2.0,
               p_missing_view: float = 0.0, p_missing_joint: float = 0.05, n_false: int = 0,
               blob: bool = False):
    """Project people (P, J, 3) into every view as candidates, shuffled per view.

    ``n_false`` false detections per view: a ghost (a passer-by close to this camera, seen by no other) or,
    with ``blob``, keypoints scattered at random around a random centre.

    Returns:
        candidates: V arrays (P_v, J, 3); truth: (V, P) candidate index of each person in each view (-1: absent).
    """
    V, (P, J) = cams.shape[0], people.shape[:2]
    px = cams.project(torch.from_numpy(people.reshape(1, P * J, 3)).expand(V, -1, -1)).numpy().reshape(V, P, J, 2)
    W, H = cams.size[0].tolist()
    cands, truth = [], np.full((V, P), -1)
    for v in range(V):
        rows, who = [], []
        for p in range(P):
            inside = np.isfinite(px[v, p]).all(-1) & (px[v, p, :, 0] > 0) & (px[v, p, :, 0] < W) \
                & (px[v, p, :, 1] > 0) & (px[v, p, :, 1] < H)
            if rng.uniform() < p_missing_view or inside.sum() < 8:
                continue
            conf = rng.uniform(0.5, 1.0, J) * inside * (rng.uniform(size=J) > p_missing_joint)
            xy = px[v, p] + rng.normal(0, noise_px, (J, 2))
            rows.append(np.concatenate([np.where(conf[:, None] > 0, xy, 0.0), conf[:, None]], -1))
            who.append(p)
        for _ in range(n_false):
            rows.append(_false_detection(cams[v], J, rng, blob))
            who.append(-1)
        order = rng.permutation(len(rows))
        cands.append(np.stack([rows[i] for i in order]) if rows else np.zeros((0, J, 3)))
        for k, i in enumerate(order):
            if who[i] >= 0:
                truth[v, who[i]] = k
    return cands, truth


def _false_detection(cam: Cameras, J: int, rng: np.random.Generator, blob: bool) -> np.ndarray:
    W, H = cam.size.tolist()
    if blob:
        xy = rng.uniform([100, 100], [W - 100, H - 100]) + rng.normal(0, 60, (J, 2))
    else:
        while True:  # a passer-by close to this camera (1-2 m away), seen by no other
            X = place_people(1, rng, spread=0.01)[0]
            C = cam.centers().numpy()
            ahead = cam.R[2].numpy()
            X = X - X[0] + C + ahead * rng.uniform(1.0, 2.0) + rng.normal(0, 0.3, 3) * [1, 1, 0]
            X[:, 2] += rng.uniform(0, 0.3) - X[:, 2].min()
            xy = cam.project(torch.from_numpy(X)).numpy()
            if np.isfinite(xy).all() and (xy > 0).all() and (xy[:, 0] < W).all() and (xy[:, 1] < H).all():
                break
    return np.concatenate([xy, rng.uniform(0.4, 1.0, (J, 1))], -1)
