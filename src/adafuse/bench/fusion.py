"""``adafuse bench fusion``: the fast epipolar line-max against the reference definition, and the full fusion
forward (every fusion method plus the weight network, no backbone).

Cases (batch 1): 8 views x 15 joints x 64x64 (Occlusion-Person) and 4 views x 17 joints x 96x96 (Human3.6M).
Inputs: a random circular rig with per-view crops and unit Gaussian heatmaps (sigma 2 at 64x64, 3 at 96x96) at the
projections of a random pose. Timings are medians of repeated calls on the current torch thread setting; the
reference runs once (it takes seconds). ``fast_ms`` / ``forward_ms``: the cold path (geometry cache off: new
cameras every call, as with per-frame crops); ``fast_cached_ms`` / ``forward_cached_ms``: a fixed rig, geometry
cached (``adafuse.fusion.linemax.set_geometry_cache``). Peak memory: the largest resident-set growth seen by a
1 ms sampler during the call (Linux ``/proc/self/statm``), so small allocations may be missed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time

import torch

from adafuse.config.fusion import FusionConfig
from adafuse.fusion import (
    METHODS,
    WeightNet,
    fuse_methods,
    linemax_fast,
    linemax_reference,
)
from adafuse.fusion.linemax import (
    clear_geometry_cache,
    geometry_cache_info,
    linemax_backend,
    set_geometry_cache,
)
from adafuse.fusion.softargmax import soft_argmax
from adafuse.fusion.synthetic import circle_rig, gaussian_heatmaps, random_pose
from adafuse.geometry.epipolar import fundamental_matrices

CASES = ((8, 15, 64, 2.0), (4, 17, 96, 3.0))
QUICK_CASES = ((4, 5, 32, 2.0), (3, 4, 24, 2.0))


def _rss() -> int:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return 0


def _peak_mb(fn) -> tuple[float, object]:
    """Run fn(); return (peak RSS growth in MB, result)."""
    base = _rss()
    peak = [base]
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], _rss())
            time.sleep(0.001)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    try:
        out = fn()
    finally:
        stop.set()
        th.join()
    peak[0] = max(peak[0], _rss())
    return (peak[0] - base) / 2**20, out


def _time_ms(fn, repeat: int) -> tuple[float, float]:
    """Median wall-clock and median process-CPU milliseconds of fn() (after one warm-up call)."""
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


def run_case(V: int, J: int, size: int, sigma: float, seed: int, repeat: int, cfg: FusionConfig) -> dict:
    w = h = size
    _, cams_hm, _ = circle_rig(1, V, (w, h), seed=seed)
    g = torch.Generator().manual_seed(seed)
    pts = cams_hm.project(random_pose(J, g)[None, None].expand(1, V, J, 3))
    H = gaussian_heatmaps(pts, (w, h), sigma)
    F, valid = fundamental_matrices(cams_hm)
    fz = FusionConfig(**{**cfg.__dict__, "sigma": sigma})
    net = WeightNet(fusion=fz)
    net.eval()

    def fast(backend: str = fz.backend):
        return linemax_fast(
            H, F, valid, n_lines=fz.n_lines, min_value=fz.cell_min_value, max_cells=fz.max_cells,
            pair_chunk=fz.pair_chunk, backend=backend,
        )

    def forward():
        return fuse_methods(list(METHODS), H, cams_hm, fz, weight_net=net)

    with torch.no_grad():
        # cold: the geometry cache off, so every call rebuilds the geometry (new cameras every frame)
        set_geometry_cache(0)
        fast_ms, fast_cpu = _time_ms(fast, repeat)
        fast_peak, M_fast = _peak_mb(fast)
        forward_ms, forward_cpu = _time_ms(forward, repeat)
        # the torch path of the same line-max (what "auto" takes with gradients), cold, same run
        torch_ms, torch_cpu = _time_ms(lambda: fast("torch"), repeat)
        torch_vs_fast = float((fast("torch") - M_fast).abs().max())
        # cached: a fixed rig (the geometry is built on the second call and reused)
        set_geometry_cache(4)
        fast()
        fast_cached_ms, fast_cached_cpu = _time_ms(fast, repeat)
        M_cached = fast()
        forward()
        forward_cached_ms, forward_cached_cpu = _time_ms(forward, repeat)
        cached_vs_cold = float((M_cached - M_fast).abs().max())
        clear_geometry_cache()
        t0, c0 = time.perf_counter(), time.process_time()
        ref_peak, M_ref = _peak_mb(lambda: linemax_reference(H, F, valid))
        reference_ms = (time.perf_counter() - t0) * 1e3
        reference_cpu = (time.process_time() - c0) * 1e3
        weightnet_ms, weightnet_cpu = _time_ms(lambda: net(H, cams_hm), repeat)
        d = (M_fast - M_ref).abs()
        # what the difference does to the decoded joints (HeuristicFuse, fast vs reference line-max)
        pair = valid.to(H.dtype)
        n_other = pair.sum(-1, keepdim=True).clamp_min(1)
        fused_ref = fz.lam * H + (1 - fz.lam) * M_ref.sum(2) / n_other[..., None, None]
        fused_fast = fz.lam * H + (1 - fz.lam) * M_fast.sum(2) / n_other[..., None, None]
        radius = fz.window_sigmas * sigma
        j_ref = soft_argmax(fused_ref, fz.temperature, radius, fz.threshold)[0]
        j_fast = soft_argmax(fused_fast, fz.temperature, radius, fz.threshold)[0]
    return {
        "views": V,
        "joints": J,
        "size": [w, h],
        "fast_ms": round(fast_ms, 2),
        "reference_ms": round(reference_ms, 1),
        "speedup": round(reference_ms / fast_ms, 1),
        "fast_cached_ms": round(fast_cached_ms, 2),
        "speedup_cached": round(reference_ms / fast_cached_ms, 1),
        "max_abs_diff_cached_vs_cold": cached_vs_cold,
        "max_abs_diff": round(float(d.max()), 4),
        "mean_abs_diff": round(float(d.mean()), 6),
        "frac_pixels_diff_gt_0.01": round(float((d > 0.01).double().mean()), 5),
        "fused_joint_diff_px_mean": round(float((j_fast - j_ref).norm(dim=-1).mean()), 4),
        "fused_joint_diff_px_max": round(float((j_fast - j_ref).norm(dim=-1).max()), 4),
        "backend": linemax_backend(H, fz.backend, fz.exact),
        "fast_torch_ms": round(torch_ms, 2),
        "torch_over_fast": round(torch_ms / fast_ms, 2),
        "max_abs_diff_torch_vs_fast": round(torch_vs_fast, 4),
        "fast_peak_mb": round(fast_peak, 1),
        "reference_peak_mb": round(ref_peak, 1),
        "weightnet_ms": round(weightnet_ms, 2),
        "weightnet_params": sum(p.numel() for p in net.parameters()),
        "forward_ms": round(forward_ms, 2),
        "forward_cached_ms": round(forward_cached_ms, 2),
        # process CPU time (all threads): on a shared, overloaded machine closer to what an idle one would show
        "fast_cpu_ms": round(fast_cpu, 2),
        "reference_cpu_ms": round(reference_cpu, 1),
        "speedup_cpu": round(reference_cpu / max(fast_cpu, 1e-9), 1),
        "fast_cached_cpu_ms": round(fast_cached_cpu, 2),
        "fast_torch_cpu_ms": round(torch_cpu, 2),
        "speedup_cached_cpu": round(reference_cpu / max(fast_cached_cpu, 1e-9), 1),
        "weightnet_cpu_ms": round(weightnet_cpu, 2),
        "forward_cpu_ms": round(forward_cpu, 2),
        "forward_cached_cpu_ms": round(forward_cached_cpu, 2),
    }


def run(args: argparse.Namespace) -> dict:
    cfg = FusionConfig()
    quick = bool(getattr(args, "quick", False))
    seed = int(getattr(args, "seed", 0))
    cases = QUICK_CASES if quick else CASES
    repeat = 3 if quick else 10
    load_before = os.getloadavg()
    size_before = geometry_cache_info()["size"]
    try:
        out = [run_case(V, J, s, sg, seed, repeat, cfg) for V, J, s, sg in cases]
    finally:
        set_geometry_cache(size_before)
    return {
        "cases": out,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "n_lines": cfg.n_lines,
        "cell_min_value": cfg.cell_min_value,
        "max_cells": cfg.max_cells,
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cpu_count": os.cpu_count(),
        "goals": {"fast_speedup_min": 100, "fast_ms_max_8views": 20, "forward_ms_max": 50},
        "note": "fast_ms / forward_ms: cold (new geometry every call); *_cached_ms: fixed rig, geometry cached; "
                "fast_torch_ms: the torch path of the line-max (used with gradients), cold",
    }
