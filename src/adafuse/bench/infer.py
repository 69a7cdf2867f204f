"""``adafuse bench infer``: throughput of ``adafuse infer`` on a long recording, and where its time goes.

Recording (made here, under a temporary folder): 6 cameras of mixed image sizes and focal lengths (landscape and
portrait, 720p to 2.7K, f 800-1,900 px, lens distortion), a BODY_25B person (25 keypoints) walking a circle with
swinging limbs, 300 frames; OpenPose JSON files per camera folder and a Pose2Sim calibration TOML, as a Pose2Sim
user has them. 2D detections: the true projections + 1.5 px noise, confidence 0.5-0.95, 5 % missing.

Figures (one JSON object):
- ``keypoints_frames_per_s``: keypoints mode, method adafuse (the shipped weight net), inside the run (the frame
  loop: person selection, heatmaps, engine; from ``summary.json``'s ``timing_s``), and ``*_frames_per_cpu_s`` the
  same per CPU-second of the process (``timing_cpu_s``: with one thread, what an idle core would give); ``keypoints_ransac_frames_per_s``
  the same with method ransac; ``*_run_s``: the whole ``run_inference`` call (reading, frames, outputs);
- ``startup_s``: a fresh ``adafuse infer`` process on this input with ``--frames 0 0``, from process start to its
  exit (one frame processed and its outputs written: an upper bound of the time to the first frame);
- ``video_backbone_fraction``: video mode (the Pose2Sim demo's 4 videos, BlazePose, 40 frames): the share of the
  frame loop's wall time spent inside the backbone (null with the reason when the model or the demo is not fetched:
  ``adafuse models fetch``, ``adafuse models fetch pose2sim-demo``);
- ``before``: the figures of the code path before the engine (milestone 1), from issue 12's measurements on this
  machine, since that code no longer exists to be run.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from adafuse.config.infer import InferConfig
from adafuse.geometry.camera import Cameras, look_at
from adafuse.io.project import write_openpose_trial

# BODY_25B keypoints of a standing person facing +y (z up, metres); the person's left is -x.
BODY_25B_REST = np.array([
    [0.00, 0.10, 1.62], [-0.03, 0.08, 1.66], [0.03, 0.08, 1.66], [-0.07, 0.02, 1.64], [0.07, 0.02, 1.64],
    [-0.18, 0.00, 1.42], [0.18, 0.00, 1.42], [-0.22, 0.02, 1.15], [0.22, 0.02, 1.15], [-0.24, 0.08, 0.90],
    [0.24, 0.08, 0.90], [-0.10, 0.00, 0.92], [0.10, 0.00, 0.92], [-0.11, 0.03, 0.50], [0.11, 0.03, 0.50],
    [-0.12, 0.00, 0.08], [0.12, 0.00, 0.08], [0.00, 0.00, 1.45], [0.00, 0.02, 1.75], [-0.13, 0.15, 0.02],
    [-0.17, 0.12, 0.02], [-0.12, -0.05, 0.03], [0.13, 0.15, 0.02], [0.17, 0.12, 0.02], [0.12, -0.05, 0.03],
])
# milestone 1 (eval/methods.py + the old infer loop), issue 12's "Why": 7-10 frames/s inside the run, ~6 s start
BEFORE = {"keypoints_frames_per_s": [7.0, 10.0], "startup_s": 6.0, "source": "issue 12 (measured on this machine)"}
SIZES = ((1920, 1080), (1080, 1920), (1280, 720), (2704, 1520), (720, 1280), (1920, 1080))
FOCALS = (1100.0, 1900.0, 800.0, 1500.0, 900.0, 1300.0)


def rig_cameras(views: int = 6) -> Cameras:
    """(V,) cameras on a 4 m circle around the origin, mixed sizes, focal lengths and distortion."""
    ang = torch.arange(views, dtype=torch.float64) * 2 * math.pi / views
    C = torch.stack([4 * ang.cos(), 4 * ang.sin(), 1.0 + 0.3 * (torch.arange(views) % 3)], -1)
    R, t = look_at(C, torch.tensor([0.0, 0.0, 0.9], dtype=torch.float64).expand(views, 3))
    size = torch.tensor([SIZES[v % len(SIZES)] for v in range(views)], dtype=torch.float64)
    f = torch.tensor([FOCALS[v % len(FOCALS)] for v in range(views)], dtype=torch.float64)
    K = torch.zeros(views, 3, 3, dtype=torch.float64)
    K[:, 0, 0] = K[:, 1, 1] = f
    K[:, :2, 2] = size / 2
    K[:, 2, 2] = 1
    dist = torch.zeros(views, 5, dtype=torch.float64)
    dist[:, 0] = -0.05 * (torch.arange(views) % 2)
    return Cameras.create(K, R, t, dist, size, [f"cam{v + 1:02d}" for v in range(views)])


def walking(frames: int, fps: float = 30.0) -> np.ndarray:
    """(T, 25, 3) BODY_25B keypoints walking a 1.2 m circle, arms and legs swinging (a 1 Hz gait)."""
    t = np.arange(frames) / fps
    heading = 2 * math.pi * t / 10.0
    root = np.stack([1.2 * np.cos(heading), 1.2 * np.sin(heading), np.zeros_like(t)], -1)
    out = np.repeat(BODY_25B_REST[None], frames, 0).copy()
    swing = 0.25 * np.sin(2 * math.pi * t)[:, None]
    limbs = {7: 1, 9: 1.5, 8: -1, 10: -1.5, 13: -1, 15: -1.5, 19: -1.5, 20: -1.5, 21: -1.5,
             14: 1, 16: 1.5, 22: 1.5, 23: 1.5, 24: 1.5}
    for j, s in limbs.items():
        out[:, j, 1] += s * swing[:, 0]
    c, s = np.cos(heading + math.pi / 2), np.sin(heading + math.pi / 2)
    rot = np.stack([np.stack([c, -s, 0 * c], -1), np.stack([s, c, 0 * c], -1), np.stack([0 * c, 0 * c, 1 + 0 * c], -1)],
                   -2)
    return np.einsum("tij,tkj->tki", rot, out) + root[:, None]


def make_recording(root: Path, frames: int = 300, views: int = 6, seed: int = 0) -> tuple[Path, Path, np.ndarray]:
    """Write the recording: ``root/calib.toml`` and ``root/pose/camXX_json/camXX.NNNN.json``.

    Returns:
        calibration path, pose folder, (T, 25, 3) true keypoints.
    """
    cams = rig_cameras(views)
    world = walking(frames)
    uv = cams.project(torch.from_numpy(world).unsqueeze(1).expand(frames, views, 25, 3)).numpy()
    rng = np.random.default_rng(seed)
    uv = uv + rng.normal(0, 1.5, uv.shape)
    conf = rng.uniform(0.5, 0.95, uv.shape[:-1])
    conf[rng.random(conf.shape) < 0.05] = 0.0
    kp = np.concatenate([uv, conf[..., None]], -1)
    kp[conf == 0] = 0.0
    calib, pose = write_openpose_trial(root, cams, kp[:, :, None])  # one person per camera and frame
    return calib, pose, world


def _keypoints_run(calib: Path, pose: Path, out: Path, method: str) -> dict:
    from adafuse.infer.pipeline import InferenceInputs, run_inference

    cfg = InferConfig(method=method, overlays=0, plot=False, fps=30.0)
    res = run_inference(InferenceInputs(calib, out, [pose]), cfg, progress=False, log=lambda m: None)
    return res.summary


def _startup(calib: Path, pose: Path, out: Path) -> float:
    cmd = [sys.executable, "-m", "adafuse", "infer", "--calib", str(calib), "--keypoints", str(pose),
           "--out", str(out), "--frames", "0", "0", "--overlays", "0", "--no-plot", "--quiet"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"adafuse infer failed: {proc.stderr.strip()[-500:]}")
    return time.perf_counter() - t0


def _video_fraction(out: Path, frames: int) -> dict:
    """Share of the video-mode frame loop spent in the backbone (BlazePose on the Pose2Sim demo's 4 videos)."""
    from adafuse.errors import AdafuseError
    from adafuse.infer import pipeline
    from adafuse.infer.sources import demo_inputs

    try:
        inputs = demo_inputs(out / "video", mode="videos")
        pipeline._load_backbone(InferConfig())
    except AdafuseError as exc:
        return {"video_backbone_fraction": None, "video_note": str(exc)}
    from adafuse.models.pretrained import BlazePose

    spent = [0.0]
    original = BlazePose.from_frames

    def timed(self, batch):
        t0 = time.perf_counter()
        try:
            return original(self, batch)
        finally:
            spent[0] += time.perf_counter() - t0

    BlazePose.from_frames = timed  # counts the crops, the network and the heatmap mapping
    try:
        res = pipeline.run_inference(inputs, InferConfig(method="adafuse", overlays=0, plot=False, fps=60.0,
                                                         frames=(0, frames - 1)), progress=False, log=lambda m: None)
    finally:
        BlazePose.from_frames = original
    loop = res.summary["timing_s"]["frames"]
    return {"video_backbone_fraction": round(spent[0] / loop, 3), "video_backbone_s": round(spent[0], 2),
            "video_frame_loop_s": loop, "video_frames": len(res.frames), "video_frames_per_s": res.summary["frames_per_s"]}


def run(args: argparse.Namespace) -> dict:
    frames = 60 if args.quick else 300
    torch.set_num_threads(int(os.environ.get("ADAFUSE_BENCH_THREADS", "2")))
    with tempfile.TemporaryDirectory(prefix="adafuse-bench-infer-") as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        calib, pose, _ = make_recording(root / "rec", frames, seed=args.seed)
        made = time.perf_counter() - t0
        result: dict = {"frames": frames, "cameras": 6, "keypoints": 25, "threads": torch.get_num_threads(),
                        "recording_written_s": round(made, 2)}
        for method, key in (("adafuse", "keypoints_frames_per_s"), ("ransac", "keypoints_ransac_frames_per_s")):
            t0 = time.perf_counter()
            summary = _keypoints_run(calib, pose, root / f"out-{method}", method)
            result[key] = summary["frames_per_s"]
            result[key.replace("_per_s", "_per_cpu_s")] = summary["frames_per_cpu_s"]
            result[f"{key.removesuffix('_frames_per_s')}_run_s"] = round(time.perf_counter() - t0, 2)
            result[f"{key.removesuffix('_frames_per_s')}_timing_s"] = summary["timing_s"]
            result[f"{key.removesuffix('_frames_per_s')}_timing_cpu_s"] = summary["timing_cpu_s"]
        result["startup_s"] = round(_startup(calib, pose, root / "out-startup"), 2)
        result.update(_video_fraction(root, 10 if args.quick else 40))
    result["before"] = BEFORE
    result["speedup_keypoints_vs_before"] = round(result["keypoints_frames_per_s"] / max(BEFORE["keypoints_frames_per_s"]), 1)
    result["goals"] = {"keypoints_frames_per_s": 100, "keypoints_ransac_frames_per_s": 300, "startup_s": 2.0,
                       "video_backbone_fraction": 0.8}
    return result
