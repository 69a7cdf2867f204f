"""Golden values for the pixel-space triangulation and the refinement, computed once without adafuse.

A mixed-focal rig (6 cameras, focal lengths 800-1,900 px, portrait and landscape images, OpenCV distortion) and
40 points seen with 1.5 px noise, random per-view weights, one view of a quarter of the points displaced by
40-200 px. Stored references:

- ``dlt_pixel``: the weighted inhomogeneous pixel-space DLT (rows ``w (u P_3 - P_1)``, ``w (v P_3 - P_2)`` with
  ``P = K [R | t]``, ``X_4 = 1``) of the undistorted pixels (``cv2.undistortPoints`` with ``P = K``), solved with
  ``numpy.linalg.lstsq``;
- ``ls_squared``: the weighted pixel reprojection optimum (``scipy.optimize.least_squares``, residuals
  ``w_v (cv2.projectPoints(X) - x_v)``), started at the truth;
- ``ls_huber``, ``ls_cauchy``: the same with scipy's Huber / Cauchy loss (``f_scale`` = ``scale_px``) of each view's
  pixel distance, weights ``w_v^2`` multiplying the loss (a callable loss), started at ``dlt_pixel``.

Run: ``.venv/bin/python tests/golden/make_triangulation_golden.py`` (writes tests/golden/triangulation_pixels.npz).
The tests read the stored file; OpenCV and scipy are not needed to recompute it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import scipy
from scipy.optimize import least_squares

from make_geometry_golden import look_at  # the other golden generator's (both independent of adafuse)

OUT = Path(__file__).with_name("triangulation_pixels.npz")
SCALE_PX = 8.0


def project(X, rvec, t, K, dist):
    return cv2.projectPoints(X.reshape(-1, 3), rvec, t, K, dist)[0].reshape(-1, 2)


def robust_fit(X0, obs, w, cams, loss):
    """min_X sum_v w_v^2 rho(|pi_v(X) - x_v|^2) with scipy; residuals = per-view pixel distances."""
    used = w > 0

    def fun(X):
        return np.array(
            [np.linalg.norm(project(X, *c)[0] - o) for c, o, u in zip(cams, obs, used) if u]
        )

    w2 = (w[used] ** 2)[:, None]
    d2 = SCALE_PX**2

    def rho(z):
        if loss == "huber":
            r = np.sqrt(z)
            inside = z <= d2
            out = np.empty((3, z.size))
            out[0] = np.where(inside, z, 2 * SCALE_PX * r - d2)
            out[1] = np.where(inside, 1.0, SCALE_PX / r)
            out[2] = np.where(inside, 0.0, -0.5 * SCALE_PX / (r * z))
        else:
            q = 1 / (1 + z / d2)
            out = np.stack([d2 * np.log1p(z / d2), q, -q * q / d2])
        return out * w2.T

    return least_squares(fun, X0, loss=rho, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15).x


def main() -> None:
    rng = np.random.default_rng(151515)
    V, N = 6, 40
    K, rvec, t, dist, size = [], [], [], [], []
    focals = [800, 1900, 1000, 1600, 1250, 900]
    for v in range(V):
        ang = 2 * np.pi * v / V + rng.uniform(-0.3, 0.3)
        C = np.array([4.0 * np.cos(ang), 4.0 * np.sin(ang), rng.uniform(0.8, 2.4)])
        Rv = look_at(C, np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.1, 3))
        rv = cv2.Rodrigues(Rv)[0].ravel()
        Rv = cv2.Rodrigues(rv)[0]
        f = focals[v]
        w, h = (1920, 1080) if v % 2 == 0 else (1080, 1920)  # landscape and portrait
        K.append(np.array([[f, 0.0, w / 2 + rng.normal(0, 8)], [0, f * rng.uniform(0.98, 1.02), h / 2], [0, 0, 1]]))
        rvec.append(rv), t.append(-Rv @ C)
        dist.append(np.array([rng.uniform(-0.3, 0.0), rng.uniform(0.0, 0.1), rng.normal(0, 1e-3), rng.normal(0, 1e-3), 0.0]))
        size.append([w, h])
    K, rvec, t, dist, size = map(np.array, (K, rvec, t, dist, size))
    R = np.stack([cv2.Rodrigues(r)[0] for r in rvec])
    X = rng.uniform([-0.7, -0.7, 0.2], [0.7, 0.7, 1.8], (N, 3))
    proj = np.stack([project(X, rvec[v], t[v], K[v], dist[v]) for v in range(V)])
    noisy = proj + rng.normal(0, 1.5, proj.shape)
    bad = rng.uniform(size=N) < 0.25
    bad_view = rng.integers(0, V, N)
    ang = rng.uniform(0, 2 * np.pi, N)
    mag = rng.uniform(40, 200, N)
    noisy[bad_view[bad], np.nonzero(bad)[0]] += np.stack([mag * np.cos(ang), mag * np.sin(ang)], -1)[bad]
    outlier = np.zeros((V, N), dtype=bool)
    outlier[bad_view[bad], np.nonzero(bad)[0]] = True
    weights = rng.uniform(0.3, 1.0, (V, N))
    weights[rng.uniform(size=(V, N)) < 0.1] = 0.0  # some views unused
    weights[:2, weights.astype(bool).sum(0) < 2] = 1.0  # every point >= 2 views
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    und = np.stack(
        [cv2.undistortPoints(noisy[v].reshape(-1, 1, 2), K[v], dist[v], None, None, K[v], crit).reshape(N, 2) for v in range(V)]
    )
    P = np.stack([K[v] @ np.hstack([R[v], t[v][:, None]]) for v in range(V)])
    dlt = np.empty((N, 3))
    for n in range(N):
        rows = []
        for v in range(V):
            rows.append(weights[v, n] * (und[v, n, 0] * P[v, 2] - P[v, 0]))
            rows.append(weights[v, n] * (und[v, n, 1] * P[v, 2] - P[v, 1]))
        A = np.array(rows)
        dlt[n] = np.linalg.lstsq(A[:, :3], -A[:, 3], rcond=None)[0]
    cams = [(rvec[v], t[v], K[v], dist[v]) for v in range(V)]
    ls_sq = np.empty((N, 3))
    ls_hu = np.empty((N, 3))
    ls_ca = np.empty((N, 3))
    for n in range(N):
        w = weights[:, n]

        def fun(Xn):
            return np.concatenate([w[v] * (project(Xn, *cams[v])[0] - noisy[v, n]) for v in range(V)])

        ls_sq[n] = least_squares(fun, X[n], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
        ls_hu[n] = robust_fit(dlt[n], noisy[:, n], w, cams, "huber")
        ls_ca[n] = robust_fit(dlt[n], noisy[:, n], w, cams, "cauchy")
    np.savez(
        OUT,
        K=K,
        rvec=rvec,
        R=R,
        t=t,
        dist=dist,
        size=size,
        X=X,
        noisy=noisy,
        weights=weights,
        outlier=outlier,
        dlt_pixel=dlt,
        ls_squared=ls_sq,
        ls_huber=ls_hu,
        ls_cauchy=ls_ca,
        scale_px=np.array(SCALE_PX),
        versions=np.array(f"opencv {cv2.__version__}, scipy {scipy.__version__}, numpy {np.__version__}"),
    )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
