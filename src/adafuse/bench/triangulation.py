"""``adafuse bench triangulation``: DLT and RANSAC throughput and accuracy, side by side with references.

Scene: a ring of 4 cameras (1920x1080, f ~ 1100 px, OpenCV distortion k1 ~ -0.1) around a person-sized volume,
100,000 points (10,000 with ``--quick``), Gaussian pixel noise of 1 px, and for 20 % of the points one view
displaced by 60-300 px (a gross outlier view, as an occluded joint detected elsewhere). All methods get the same
distorted pixels and undistort them themselves.

Reported (one JSON object): our weighted DLT (``triangulate``, default linear solver) and RANSAC
(``triangulate_ransac``) in points per second (median of repeated warm runs) and their mean 3D error; the
reference paths of the same run: our homogeneous DLT by LAPACK ``eigh`` and, when it can be run, aniposelib's
``triangulate`` and ``triangulate_ransac``, with the ratios. aniposelib is found either importable in this
interpreter or through ``ADAFUSE_ANIPOSE_PYTHON=/path/to/python`` (a side environment: aniposelib pins
opencv-contrib, numba and jax, so it is never a dependency). Its RANSAC is slow (hundreds of points per second), so
it runs on a subset (``anipose_ransac_points``) and our RANSAC error is reported on the same subset too.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from adafuse.geometry.camera import Cameras
from adafuse.geometry.conversions import matrix_to_rodrigues
from adafuse.geometry.refine import refine_points
from adafuse.geometry.triangulation import triangulate, triangulate_ransac

THRESHOLD_PX = 10.0
REFINE_SCALE_PX = 5.0
REFINE_OPTIMUM_POINTS = 200  # points re-solved by scipy.optimize.least_squares for the optimum check
OUTLIER_FRACTION = 0.2
NOISE_PX = 1.0


def make_scene(n_points: int, seed: int, views: int = 4):
    """Cameras (V,), true points (N, 3), noisy pixels with outlier views (V, N, 2) and the outlier mask (V, N)."""
    g = torch.Generator().manual_seed(seed)
    u = lambda *s: torch.rand(*s, generator=g, dtype=torch.float64)  # noqa: E731
    Ks, Rs, ts, ds = [], [], [], []
    for v in range(views):
        ang = 2 * math.pi * v / views + 0.3 * (float(u(())) - 0.5)
        C = torch.tensor([3.5 * math.cos(ang), 3.5 * math.sin(ang), 1.2 + 0.8 * float(u(()))], dtype=torch.float64)
        z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64) - C
        z = z / z.norm()
        x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        x = x / x.norm()
        R = torch.stack([x, torch.linalg.cross(z, x), z])
        f = 1050 + 100 * float(u(()))
        Ks.append(
            torch.tensor(
                [[f, 0, 960 + 10 * float(u(()))], [0, f, 540 + 10 * float(u(()))], [0, 0, 1]], dtype=torch.float64
            )
        )
        Rs.append(R), ts.append(-R @ C)
        ds.append(torch.tensor([-0.1 - 0.05 * float(u(())), 0.03, 5e-4, -3e-4, 0.0], dtype=torch.float64))
    cams = Cameras.create(
        torch.stack(Ks),
        torch.stack(Rs),
        torch.stack(ts),
        torch.stack(ds),
        torch.tensor([[1920.0, 1080.0]] * views, dtype=torch.float64),
        [f"cam{v}" for v in range(views)],
    )
    X = torch.tensor([-0.6, -0.6, 0.05], dtype=torch.float64) + u(n_points, 3) * torch.tensor(
        [1.2, 1.2, 1.9], dtype=torch.float64
    )
    clean = cams.project(X.expand(views, -1, 3))
    pts = clean + NOISE_PX * torch.randn(clean.shape, generator=g, dtype=torch.float64)
    outlier = torch.zeros(views, n_points, dtype=torch.bool)
    idx = torch.nonzero(u(n_points) < OUTLIER_FRACTION).squeeze(-1)
    view = torch.randint(0, views, (idx.numel(),), generator=g)
    outlier[view, idx] = True
    ang = 2 * math.pi * u(idx.numel())
    mag = 60 + 240 * u(idx.numel())
    pts[view, idx] += torch.stack([mag * torch.cos(ang), mag * torch.sin(ang)], -1)
    return cams, X, pts, outlier


def _time(fn, repeats: int) -> tuple[float, float, object]:
    """Median wall-clock and process CPU seconds of warm runs (after one warm-up run)."""
    out = fn()
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), out


def _err_mm(P: torch.Tensor | np.ndarray, X: torch.Tensor) -> float:
    P = torch.as_tensor(np.asarray(P), dtype=torch.float64)
    e = (P - X).norm(dim=-1)
    return float(e[torch.isfinite(e)].mean() * 1000)


_ANIPOSE_SCRIPT = r"""
import json, sys, time, numpy as np
from aniposelib.cameras import Camera, CameraGroup
d = np.load(sys.argv[1])
cams = [Camera(matrix=d["K"][i], dist=d["dist"][i], size=d["size"][i], rvec=d["rvec"][i], tvec=d["t"][i], name=str(i))
        for i in range(len(d["K"]))]
cg = CameraGroup(cams)
pts = d["points"]; nr = int(d["n_ransac"])
cg.triangulate(pts[:, :200], undistort=True, progress=False)  # JIT warm-up
c0 = time.process_time(); t0 = time.perf_counter(); p3 = cg.triangulate(pts, undistort=True, progress=False)
t_dlt = time.perf_counter() - t0; c_dlt = time.process_time() - c0
cg.triangulate_ransac(pts[:, :20], undistort=True, min_cams=2, progress=False)
c0 = time.process_time(); t0 = time.perf_counter(); pr = cg.triangulate_ransac(pts[:, :nr], undistort=True, min_cams=2, progress=False)[0]
t_r = time.perf_counter() - t0; c_r = time.process_time() - c0
import aniposelib
np.savez(sys.argv[2], dlt=p3, ransac=pr)
print(json.dumps({"t_dlt": t_dlt, "c_dlt": c_dlt, "t_ransac": t_r, "c_ransac": c_r, "version": getattr(aniposelib, "__version__", "?")}))
"""


def _run_aniposelib(cams: Cameras, pts: torch.Tensor, n_ransac: int) -> dict | None:
    python = os.environ.get("ADAFUSE_ANIPOSE_PYTHON")
    if python is None:
        try:
            import aniposelib  # noqa: F401
        except ImportError:
            return {"available": False, "reason": "aniposelib not importable and ADAFUSE_ANIPOSE_PYTHON not set"}
        python = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        inp, out = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(
            inp,
            K=cams.K.numpy(),
            dist=cams.dist.numpy(),
            size=cams.size.numpy(),
            rvec=matrix_to_rodrigues(cams.R).numpy(),
            t=cams.t.numpy(),
            points=pts.numpy(),
            n_ransac=np.array(n_ransac),
        )
        proc = subprocess.run([python, "-c", _ANIPOSE_SCRIPT, str(inp), str(out)], capture_output=True, text=True)
        if proc.returncode != 0:
            return {"available": False, "reason": f"aniposelib run failed: {proc.stderr.strip().splitlines()[-1:]}"}
        info = json.loads(proc.stdout.strip().splitlines()[-1])
        res = np.load(out)
        return {"available": True, **info, "dlt": res["dlt"], "ransac": res["ransac"]}


def _refine_vs_optimum(cams: Cameras, pts: torch.Tensor, rr, n: int) -> dict:
    """Squared pixel cost of ``refine_points`` (RANSAC inliers, from RANSAC's point) over scipy's optimum, n points."""
    from scipy.optimize import least_squares

    inl = rr.inliers[:, :n]
    obs = pts[:, :n]
    ours = refine_points(cams, obs, inl.to(obs.dtype), rr.points[:n])
    ratios, gaps = [], []
    for i in range(n):
        views = torch.nonzero(inl[:, i]).squeeze(-1)
        c, o = cams[views], obs[views, i]

        def fun(x, c=c, o=o):
            return (c.project(torch.as_tensor(x).view(1, 1, 3).expand(len(views), 1, 3))[:, 0] - o).flatten().numpy()

        opt = least_squares(fun, rr.points[i].numpy(), method="lm", xtol=1e-14, ftol=1e-14)
        cost_opt = float((opt.fun**2).sum())
        cost_ours = float((fun(ours.points[i].numpy()) ** 2).sum())
        ratios.append(cost_ours / max(cost_opt, 1e-300))
        gaps.append(float(np.linalg.norm(opt.x - ours.points[i].numpy())) * 1000)
    return {
        "refine_optimum_points": n,
        "refine_cost_over_optimum_mean": statistics.fmean(ratios),
        "refine_cost_over_optimum_max": max(ratios),
        "refine_distance_to_optimum_max_mm": max(gaps),
    }


def run(args: argparse.Namespace) -> dict:
    quick = bool(getattr(args, "quick", False))
    seed = int(getattr(args, "seed", 0))
    N = 10_000 if quick else 100_000
    repeats = 3 if quick else 5
    cams, X, pts, outlier = make_scene(N, seed)
    has_out = outlier.any(0)
    threads = torch.get_num_threads()
    result: dict = {
        "views": 4,
        "points": N,
        "noise_px": NOISE_PX,
        "outlier_view_fraction_of_points": float(has_out.float().mean()),
        "threshold_px": THRESHOLD_PX,
        "torch_threads": threads,
        "load_average_1min_at_start": os.getloadavg()[0],
    }
    dlt_fn = lambda: triangulate(cams, pts)  # noqa: E731
    ransac_fn = lambda: triangulate_ransac(cams, pts, threshold_px=THRESHOLD_PX, seed=seed)  # noqa: E731
    dlt0 = dlt_fn()
    # robust refinement from the plain DLT (outlier views included): the hard case, every iteration used
    refine_fn = lambda: refine_points(cams, pts, None, dlt0.points, loss="huber", scale_px=REFINE_SCALE_PX)  # noqa: E731
    try:
        # single thread: robust to a shared machine (CPU seconds = what one dedicated core does)
        torch.set_num_threads(1)
        w1, c1, dlt = _time(dlt_fn, repeats)
        wr1, cr1, rr = _time(ransac_fn, max(1, repeats // 2))
        wf1, cf1, rf = _time(refine_fn, max(1, repeats // 2))
        wfr, cfr, rfr = _time(lambda: refine_points(cams, pts, rr.inliers.to(pts.dtype), rr.points), max(1, repeats // 2))
        w32, _, _ = _time(lambda: triangulate(cams.to(dtype=torch.float32), pts.float()), repeats)
        nodist = cams.without_distortion()
        pts_nd = nodist.project(X.expand(4, -1, 3)) + (pts - cams.project(X.expand(4, -1, 3)))
        wnd, _, _ = _time(lambda: triangulate(nodist, pts_nd), repeats)
        weigh, _, ref = _time(lambda: triangulate(cams, pts, method="eigh"), max(1, repeats // 2))
        result.update(
            {
                "dlt_points_per_s_1_thread": N / w1,
                "refine_points_per_s_1_thread": N / wf1,
                "refine_points_per_cpu_s": N / cf1,
                "refine_after_ransac_points_per_s_1_thread": N / wfr,
                "refine_after_ransac_points_per_cpu_s": N / cfr,
                "dlt_points_per_cpu_s": N / c1,
                "ransac_points_per_s_1_thread": N / wr1,
                "ransac_points_per_cpu_s": N / cr1,
                "dlt_float32_input_points_per_s_1_thread": N / w32,
                "dlt_no_distortion_points_per_s_1_thread": N / wnd,
                "reference_eigh_dlt_points_per_s_1_thread": N / weigh,
                "dlt_speedup_vs_eigh": weigh / w1,
            }
        )
        if threads > 1:
            torch.set_num_threads(threads)
            wd, _, _ = _time(dlt_fn, repeats)
            wrd, _, _ = _time(ransac_fn, max(1, repeats // 2))
        else:
            wd, wrd = w1, wr1
    finally:
        torch.set_num_threads(threads)
    clean_pts = torch.where(outlier.unsqueeze(-1), torch.full_like(pts, float("nan")), pts)
    oracle = triangulate(cams, clean_pts)  # DLT told which views are outliers: the best RANSAC can do
    rejected = (~rr.inliers & outlier).sum() / outlier.sum().clamp_min(1)
    false_rej = (~rr.inliers & ~outlier).sum() / (~outlier).sum()
    result.update(
        {
            "dlt_points_per_s": N / w1,
            "refine_points_per_s": N / wf1,
            "ransac_points_per_s": N / wr1,
            "dlt_points_per_s_all_threads": N / wd,
            "ransac_points_per_s_all_threads": N / wrd,
            "refine_huber_from_dlt_mean_error_mm": _err_mm(rf.points, X),
            "refine_squared_after_ransac_mean_error_mm": _err_mm(rfr.points, X),
            "dlt_mean_error_mm": _err_mm(dlt.points, X),
            "dlt_mean_error_mm_points_without_outlier": _err_mm(dlt.points[~has_out], X[~has_out]),
            "ransac_mean_error_mm": _err_mm(rr.points, X),
            "oracle_inlier_dlt_mean_error_mm": _err_mm(oracle.points, X),
            "ransac_outlier_views_rejected": float(rejected),
            "ransac_good_views_rejected": float(false_rej),
            "reference_eigh_dlt_mean_error_mm": _err_mm(ref.points, X),
            "dlt_vs_eigh_max_diff_mm_points_without_outlier": float(
                (dlt.points - ref.points)[~has_out].norm(dim=-1).max() * 1000
            ),
        }
    )
    result.update(_refine_vs_optimum(cams, pts, rr, REFINE_OPTIMUM_POINTS if not quick else 50))
    n_r = 300 if quick else 2000
    ani = _run_aniposelib(cams, pts, n_r)
    if ani is not None and ani.get("available"):
        result.update(
            {
                "aniposelib_version": ani["version"],
                "aniposelib_triangulate_points_per_s": N / ani["t_dlt"],
                "aniposelib_triangulate_points_per_cpu_s": N / ani["c_dlt"],
                "aniposelib_triangulate_mean_error_mm": _err_mm(ani["dlt"], X),
                "aniposelib_ransac_points": n_r,
                "aniposelib_ransac_points_per_s": n_r / ani["t_ransac"],
                "aniposelib_ransac_points_per_cpu_s": n_r / ani["c_ransac"],
                "aniposelib_ransac_mean_error_mm": _err_mm(ani["ransac"], X[:n_r]),
                "ransac_mean_error_mm_same_subset": _err_mm(rr.points[:n_r], X[:n_r]),
                "dlt_speedup_vs_aniposelib_wall": ani["t_dlt"] / wd,
                "dlt_speedup_vs_aniposelib_cpu": ani["c_dlt"] / c1,
                "ransac_speedup_vs_aniposelib_wall": (N / wrd) / (n_r / ani["t_ransac"]),
                "ransac_speedup_vs_aniposelib_cpu": (N / cr1) / (n_r / ani["c_ransac"]),
            }
        )
    else:
        result["aniposelib"] = ani["reason"] if ani else "not run"
    result["goals_met"] = {
        "dlt_ge_1e6_points_per_s": result["dlt_points_per_s"] >= 1e6,
        "refine_ge_2e5_points_per_s": result["refine_points_per_s"] >= 2e5,
        "ransac_ge_1e5_points_per_s": result["ransac_points_per_s"] >= 1e5,
        "refine_within_1_percent_of_pixel_optimum": result["refine_cost_over_optimum_max"] <= 1.01,
    }
    return result
