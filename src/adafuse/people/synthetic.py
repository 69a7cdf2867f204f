"""Synthetic multi-person keypoint scenes: a ring of cameras, people standing or walking, their 2D detections.

No images: the people's 15 joints (``adafuse.data.joints.OCCLUSION_PERSON``) are projected into every camera
(with lens distortion) and turned into detector-like candidates: Gaussian pixel noise, confidences, missing
joints, people occluding people (a joint that falls inside the image box of a person nearer to the camera is
dropped or detected badly, with a low confidence), whole missing views and optional false detections. Everything
is drawn from the ``numpy.random.Generator`` passed in, so a seed gives the same scene.

Used by the tests of ``adafuse.people``, by ``adafuse bench multiperson`` and by the multi-person evaluation
(``adafuse.people.evaluate``). Conventions are ``adafuse.people``'s (candidates ``(P_v, K, 3)`` per view).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from adafuse.data.generate.rigs import look_at
from adafuse.errors import AdafuseError
from adafuse.geometry.camera import Cameras

# our 15 joints of a person standing at the origin facing +y, metres
REST = np.array([
    [0.00, 0.00, 0.95], [-0.10, 0.00, 0.92], [-0.11, 0.03, 0.50], [-0.12, 0.00, 0.08], [0.10, 0.00, 0.92],
    [0.11, 0.03, 0.50], [0.12, 0.00, 0.08], [0.00, 0.01, 1.20], [0.00, 0.02, 1.45], [0.18, 0.00, 1.42],
    [0.22, 0.02, 1.15], [0.24, 0.08, 0.90], [-0.18, 0.00, 1.42], [-0.22, 0.02, 1.15], [-0.24, 0.08, 0.90],
])
# limbs that swing when walking: (pivot, moving joints, phase sign): right leg, left leg, left arm, right arm
_LIMBS = ((1, (2, 3), 1.0), (4, (5, 6), -1.0), (9, (10, 11), 1.0), (12, (13, 14), -1.0))


def ring_cameras(V: int, radius: float = 4.0, size: tuple[int, int] = (1000, 800), f: float = 700.0,
                 seed: int = 0, distortion: bool = True) -> Cameras:
    """V cameras on a ring looking at (0, 0, 1), azimuths jittered by +-0.2 rad, heights 1.2-2.4 m.

    Args:
        V: number of cameras; radius: ring radius (m); size: (W, H) pixels; f: focal length (px).
        seed: jitter of azimuths, heights and distortion.
        distortion: mild radial distortion (k1 in [-0.05, 0], k2 = 0.01).

    Returns:
        Cameras (V,), float64.
    """
    if V < 1:
        raise AdafuseError(f"ring_cameras needs V >= 1, got {V}")
    rng = np.random.default_rng(seed)
    Ks, Rs, ts, ds = [], [], [], []
    for v in range(V):
        a = 2 * np.pi * v / V + rng.uniform(-0.2, 0.2)
        C = np.array([radius * np.cos(a), radius * np.sin(a), rng.uniform(1.2, 2.4)])
        R, t = look_at(C, np.array([0.0, 0.0, 1.0]))
        Ks.append([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1]])
        k1 = rng.uniform(-0.05, 0.0)
        Rs.append(R), ts.append(t), ds.append([k1, 0.01, 0, 0, 0] if distortion else [0.0] * 5)
    t64 = lambda a: torch.tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    return Cameras.create(t64(Ks), t64(Rs), t64(ts), t64(ds), t64([list(size)] * V),
                          tuple(f"cam{v + 1:02d}" for v in range(V)))


def posed(yaw: float, scale: float, position: np.ndarray, phase: float = 0.0, swing: float = 0.0) -> np.ndarray:
    """(15, 3) joints of a person: ``REST`` scaled, legs and arms turned about hips and shoulders by up to
    ``swing`` radians at gait ``phase`` (bone lengths unchanged), turned by ``yaw`` (facing +y at 0) and moved to the
    floor ``position`` (2,) or (3,)."""
    X = REST * scale
    for pivot, moving, sign in _LIMBS:
        a = sign * swing * np.sin(phase) * (0.8 if pivot >= 9 else 1.0)
        c, s = np.cos(a), np.sin(a)
        rel = X[list(moving)] - X[pivot]
        X[list(moving), 1] = X[pivot, 1] + c * rel[:, 1] - s * rel[:, 2]
        X[list(moving), 2] = X[pivot, 2] + s * rel[:, 1] + c * rel[:, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p = np.zeros(3)
    p[: len(position)] = position
    return X @ R.T + p


def place_people(P: int, rng: np.random.Generator, spread: float = 1.6, min_gap: float = 0.8) -> np.ndarray:
    """(P, 15, 3) people standing at random floor positions in [-spread, spread]^2 at least ``min_gap`` apart,
    random yaw and scale (0.85-1.15)."""
    out, where = [], []
    for _ in range(10_000):
        if len(out) == P:
            break
        xy = rng.uniform(-spread, spread, 2)
        if any(np.linalg.norm(xy - w) < min_gap for w in where):
            continue
        out.append(posed(rng.uniform(0, 2 * np.pi), rng.uniform(0.85, 1.15), xy))
        where.append(xy)
    if len(out) < P:
        raise AdafuseError(f"cannot place {P} people {min_gap} m apart in a {2 * spread} m square")
    return np.stack(out) if out else np.zeros((0, 15, 3))


def walking_people(T: int, P: int, rng: np.random.Generator, spread: float = 1.8, min_gap: float = 0.7,
                   speed: tuple[float, float] = (0.01, 0.04), length: tuple[float, float] = (0.8, 2.5),
                   still: int = 0) -> np.ndarray:
    """(T, P, 15, 3) people walking to and fro along their own straight lane at ``speed`` metres per frame (the
    last ``still`` of them standing still), with swinging limbs, turning round at the lane's ends.

    Lanes (``length`` metres long, inside [-spread, spread]^2) are drawn again until every two are at least
    ``min_gap`` apart (shorter after many failed draws), so paths never intersect, for any T; people still pass in
    front of each other as seen from the cameras.
    """
    for attempt in range(5_000):
        centre = rng.uniform(-spread, spread, (P, 2))
        ang = rng.uniform(0, 2 * np.pi, P)
        # long lanes do not always fit: after every 500 failed draws they are drawn 15 % shorter
        half = rng.uniform(*length, P) / 2 * 0.85 ** (attempt // 500)
        if still:
            half[P - still:] = 0.0
        d = np.stack([np.cos(ang), np.sin(ang)], -1)
        a, b = centre - half[:, None] * d, centre + half[:, None] * d
        if (np.abs(np.concatenate([a, b])) > spread).any():
            continue
        s = np.linspace(0, 1, 25)[:, None, None]
        pts = a[None] + s * (b - a)[None]  # (25, P, 2) points along each lane
        gap = np.linalg.norm(pts[:, None, :, None] - pts[None, :, None, :], axis=-1).min((0, 1)) + np.eye(P) * 1e9
        if P > 1 and gap.min() < min_gap:
            continue
        v = rng.uniform(*speed, P)
        scale = rng.uniform(0.85, 1.15, P)
        phase0, s0 = rng.uniform(0, 2 * np.pi, P), rng.uniform(0, 1, P)
        out = np.zeros((T, P, 15, 3))
        for p in range(P):
            L = 2 * half[p]
            if L == 0:
                yaw = rng.uniform(0, 2 * np.pi)
                out[:, p] = posed(yaw, scale[p], centre[p])[None]
                continue
            walked = s0[p] * 2 * L + v[p] * np.arange(T)  # a round trip is 2 L
            u = np.mod(walked, 2 * L)
            back = u > L
            pos = np.where(back, 2 * L - u, u)[:, None] * d[p] + a[p]
            for t in range(T):
                yaw = ang[p] - np.pi / 2 + (np.pi if back[t] else 0.0)
                out[t, p] = posed(yaw, scale[p], pos[t], phase0[p] + walked[t] / 0.35 * np.pi, 0.35)
        return out
    raise AdafuseError(f"cannot draw {P} lanes {min_gap} m apart in a {2 * spread} m square")


@dataclass(frozen=True)
class Detections:
    """The detections of one frame.

    Attributes:
        candidates: V arrays (P_v, J, 3) of (x, y, confidence), pixels with distortion (missing: 0, 0, 0).
        truth: (V, P) candidate index of each true person in each view (-1: not detected there).
        occluded: (V, P, J) bool, the joint is behind another person in that view.
    """

    candidates: list[np.ndarray]
    truth: np.ndarray
    occluded: np.ndarray


def detect(cams: Cameras, people: np.ndarray, rng: np.random.Generator, noise_px: float = 2.0,
           p_missing_view: float = 0.0, p_missing_joint: float = 0.05, n_false: int = 0, blob: bool = False,
           occlusion: bool = True, occluded_noise_px: float = 15.0, p_occluded_missing: float = 0.5,
           min_joints: int = 8, shuffle: bool = True) -> Detections:
    """Project people (P, J, 3) into every view as detector-like candidates (see the module docstring).

    Args:
        cams: cameras (V,).
        people: (P, J, 3) world joints, metres.
        rng: the random generator.
        noise_px: Gaussian pixel noise of a visible joint; confidences are U(0.5, 1).
        p_missing_view: chance that a person is not detected at all in a view.
        p_missing_joint: chance that a visible joint is missing.
        n_false: false detections per view: a ghost (a passer-by close to this camera, seen by no other) or, with
            ``blob``, keypoints scattered around a random centre.
        occlusion: people occlude people: a joint inside the box (shrunk by 10 %) of a person whose root is nearer
            to the camera is missing with chance ``p_occluded_missing``, else detected with ``occluded_noise_px``
            noise and confidence U(0.1, 0.5).
        min_joints: a person with fewer joints in the image and not occluded is not detected in that view.
        shuffle: shuffle the candidates of each view (detectors give no order).

    Returns:
        ``Detections``.
    """
    V, (P, J) = cams.shape[0], people.shape[:2]
    cams = cams.to(dtype=torch.float64)
    px = cams.project(torch.from_numpy(people.reshape(1, P * J, 3)).expand(V, -1, -1)).numpy().reshape(V, P, J, 2)
    depth = cams.world_to_camera(torch.from_numpy(people[:, 0]).expand(V, -1, -1)).numpy()[..., 2]  # (V, P)
    size = cams.size.numpy()
    inside = np.isfinite(px).all(-1) & (px > 0).all(-1) & (px < size[:, None, None]).all(-1)  # (V, P, J)
    occl = np.zeros((V, P, J), bool)
    if occlusion and P > 1:
        lo, hi = np.nanmin(np.where(inside[..., None], px, np.nan), 2), np.nanmax(np.where(inside[..., None], px,
                                                                                              np.nan), 2)
        pad = 0.1 * (hi - lo)
        lo, hi = lo + pad, hi - pad  # (V, P, 2)
        for a in range(P):
            for b in range(P):
                if a == b:
                    continue
                nearer = depth[:, b] < depth[:, a]  # (V,)
                inb = (px[:, a] > lo[:, b, None]).all(-1) & (px[:, a] < hi[:, b, None]).all(-1)  # (V, J)
                occl[:, a] |= nearer[:, None] & inb & inside[:, a]
    cands, truth = [], np.full((V, P), -1)
    for v in range(V):
        rows, who = [], []
        for p in range(P):
            vis = inside[v, p] & ~occl[v, p]
            if rng.uniform() < p_missing_view or vis.sum() < min_joints:
                continue
            keep = inside[v, p] & (rng.uniform(size=J) > p_missing_joint)
            keep &= ~(occl[v, p] & (rng.uniform(size=J) < p_occluded_missing))
            conf = np.where(occl[v, p], rng.uniform(0.1, 0.5, J), rng.uniform(0.5, 1.0, J)) * keep
            noise = np.where(occl[v, p][:, None], occluded_noise_px, noise_px)
            xy = px[v, p] + rng.normal(0, 1, (J, 2)) * noise
            rows.append(np.concatenate([np.where(conf[:, None] > 0, xy, 0.0), conf[:, None]], -1))
            who.append(p)
        for _ in range(n_false):
            rows.append(_false_detection(cams[v], J, rng, blob))
            who.append(-1)
        order = rng.permutation(len(rows)) if shuffle else np.arange(len(rows))
        cands.append(np.stack([rows[i] for i in order]) if rows else np.zeros((0, J, 3)))
        for k, i in enumerate(order):
            if who[i] >= 0:
                truth[v, who[i]] = k
    return Detections(cands, truth, occl)


def detections(cams: Cameras, people: np.ndarray, rng: np.random.Generator, noise_px: float = 2.0,
               p_missing_view: float = 0.0, p_missing_joint: float = 0.05, n_false: int = 0,
               blob: bool = False) -> tuple[list[np.ndarray], np.ndarray]:
    """``detect`` without people occluding people: (candidates, truth (V, P)) of standing people."""
    d = detect(cams, people, rng, noise_px, p_missing_view, p_missing_joint, n_false, blob, occlusion=False)
    return d.candidates, d.truth


def _false_detection(cam: Cameras, J: int, rng: np.random.Generator, blob: bool) -> np.ndarray:
    W, H = cam.size.tolist()
    if blob:
        xy = rng.uniform([100, 100], [W - 100, H - 100]) + rng.normal(0, 60, (J, 2))
    else:
        for _ in range(1_000):  # a passer-by close to this camera (1-2 m away), seen by no other
            X = place_people(1, rng, spread=0.01)[0]
            C = cam.centers().numpy()
            ahead = cam.R[2].numpy()
            side = np.cross(ahead, [0.0, 0.0, 1.0])
            side /= max(np.linalg.norm(side), 1e-9)
            # off the optical axis: cameras that look at one point would otherwise see ghosts that all lie on
            # rays through it, which triangulate as one (too large) person there
            off = side * rng.choice([-1, 1]) * rng.uniform(0.3, 0.8)
            X = X - X[0] + C + ahead * rng.uniform(1.0, 2.0) + off
            X[:, 2] += rng.uniform(0, 0.3) - X[:, 2].min()
            xy = cam.project(torch.from_numpy(X)).numpy()
            if np.isfinite(xy).all() and (xy > 0).all() and (xy[:, 0] < W).all() and (xy[:, 1] < H).all():
                break
    return np.concatenate([xy, rng.uniform(0.4, 1.0, (J, 1))], -1)


def write_scene(root: str | Path, cams: Cameras, frames: list[Detections]) -> tuple[Path, Path]:
    """Write a scene as a user has it: ``root/calib.toml`` (``adafuse.io.calibration``) and OpenPose JSON per camera
    folder ``root/pose/<camera>_json/<camera>.NNNN.json`` (every candidate of the frame, shuffled as detected).

    Returns:
        (calibration path, pose folder).
    """
    from adafuse.io.project import write_openpose_trial

    return write_openpose_trial(root, cams, [det.candidates for det in frames])
