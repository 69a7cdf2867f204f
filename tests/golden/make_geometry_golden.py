"""Compute the geometry golden values once with OpenCV (independent of adafuse) and store them as .npz.

Run: ``.venv/bin/python tests/golden/make_geometry_golden.py`` (writes tests/golden/geometry_opencv.npz).
The tests read the stored file and never need OpenCV to recompute it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

OUT = Path(__file__).with_name("geometry_opencv.npz")


def look_at(C: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = target - C
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def main() -> None:
    rng = np.random.default_rng(20201214)
    V, N = 4, 64
    K, R, rvec, t, dist, size = [], [], [], [], [], []
    for v in range(V):
        ang = 2 * np.pi * v / V + rng.uniform(-0.3, 0.3)
        C = np.array([3.5 * np.cos(ang), 3.5 * np.sin(ang), rng.uniform(0.8, 2.4)])
        Rv = look_at(C, np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.1, 3))
        rv = cv2.Rodrigues(Rv)[0].ravel()
        Rv = cv2.Rodrigues(rv)[0]  # exactly the rotation of rv
        f = rng.uniform(900, 1300)
        w, h = (1920, 1080) if v % 2 == 0 else (1280, 720)
        K.append(
            np.array(
                [
                    [f, 0.0, w / 2 + rng.normal(0, 8)],
                    [0, f * rng.uniform(0.98, 1.02), h / 2 + rng.normal(0, 8)],
                    [0, 0, 1],
                ]
            )
        )
        R.append(Rv), rvec.append(rv), t.append(-Rv @ C)
        dist.append(
            np.array(
                [
                    rng.uniform(-0.3, 0.05),
                    rng.uniform(-0.05, 0.12),
                    rng.normal(0, 1e-3),
                    rng.normal(0, 1e-3),
                    rng.uniform(-0.02, 0.02),
                ]
            )
        )
        size.append([w, h])
    K, R, rvec, t, dist, size = map(np.array, (K, R, rvec, t, dist, size))
    X = rng.uniform([-0.8, -0.8, 0.1], [0.8, 0.8, 1.9], (N, 3))
    proj = np.stack([cv2.projectPoints(X, rvec[v], t[v], K[v], dist[v])[0].reshape(N, 2) for v in range(V)])
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    undist = np.stack(
        [
            cv2.undistortPoints(proj[v].reshape(-1, 1, 2), K[v], dist[v], None, None, K[v], crit).reshape(N, 2)
            for v in range(V)
        ]
    )
    noisy = proj + rng.normal(0, 1.5, proj.shape)
    noisy_undist = np.stack(
        [
            cv2.undistortPoints(noisy[v].reshape(-1, 1, 2), K[v], dist[v], None, None, K[v], crit).reshape(N, 2)
            for v in range(V)
        ]
    )
    P = np.stack([K[v] @ np.hstack([R[v], t[v][:, None]]) for v in range(V)])
    tri01 = cv2.triangulatePoints(P[0], P[1], noisy_undist[0].T, noisy_undist[1].T)
    tri01 = (tri01[:3] / tri01[3]).T
    tri01_exact = cv2.triangulatePoints(P[0], P[1], undist[0].T, undist[1].T)
    tri01_exact = (tri01_exact[:3] / tri01_exact[3]).T
    # F from noise-free correspondences with OpenCV's 8-point algorithm: x1^T F10 x0 = 0 (x0 in view 0, x1 in view 1)
    F10, _ = cv2.findFundamentalMat(undist[0], undist[1], cv2.FM_8POINT)
    sampson10 = np.array(
        [cv2.sampsonDistance(np.r_[noisy_undist[0, n], 1.0], np.r_[noisy_undist[1, n], 1.0], F10) for n in range(N)]
    )
    np.savez(
        OUT,
        K=K,
        R=R,
        rvec=rvec,
        t=t,
        dist=dist,
        size=size,
        X=X,
        proj=proj,
        undist=undist,
        noisy=noisy,
        noisy_undist=noisy_undist,
        tri01=tri01,
        tri01_exact=tri01_exact,
        F10=F10,
        sampson10=sampson10,
        opencv_version=np.array(cv2.__version__),
    )
    print(f"wrote {OUT} (OpenCV {cv2.__version__})")


if __name__ == "__main__":
    main()
