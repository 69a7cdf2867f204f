"""``adafuse bench generate``: synthetic dataset generation speed and occluded fraction.

Generates a small dataset (8 views, 256x256, the occlusion-person rig) with the mesh body (the path the default
dataset uses) and with the capsule body (the fast test path), one worker each, into temp folders, and reports
frames per second end to end (motion, skinning, scene, rendering, labels, JPEG + JSON writing), the rendering
time alone, and the occluded fraction of the generated joints. Short sequences (5 frames) so the frames come
from many scenes and motions.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time

import numpy as np


def _run_one(body: str, frames: int, seed: int, size: int) -> dict:
    from adafuse.config.data import GenerateConfig
    from adafuse.data.generate import generator
    from adafuse.data.generate.mesh import Mesh
    from adafuse.data.generate.render import Renderer

    cfg = GenerateConfig(seed=seed, frames=frames, sequence_length=5, size=size, body=body)
    with tempfile.TemporaryDirectory(prefix="adafuse-bench-") as tmp:
        # warm-up outside the timing: GL context, shader compile, motion clips, body assets
        generator.generate(dataclasses.replace(cfg, frames=1, seed=seed + 1000), os.path.join(tmp, "warm"),
                           progress=False)
        t0, c0 = time.perf_counter(), time.process_time()
        generator.generate(cfg, os.path.join(tmp, "ds"), progress=False)
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        stats = generator.dataset_stats(os.path.join(tmp, "ds"))
        # rendering alone: the first sequence's frames, 8 views each
        seq = generator.plan(cfg)[0]
        st = generator.setup_sequence(cfg, seq)
        r = Renderer(size, size)
        times = []
        for k in range(seq.n_frames):
            m = Mesh.concat([st.scene.mesh, st.body_frames.mesh(k)])
            t1 = time.perf_counter()
            r.upload(m)
            r.render(st.cams, st.scene.light_dir, st.scene.ambient)
            times.append(time.perf_counter() - t1)
        r.release()
        n_tris = int(len(st.body_frames.mesh(0).faces))
    return {
        "frames_per_s": frames / elapsed,
        "seconds": elapsed,
        # CPU seconds of this process (llvmpipe's threads included): the figure that contention does not change
        "frames_per_cpu_s": frames / cpu,
        "render_ms_per_frame": 1000 * float(np.median(times)),
        "body_triangles": n_tris,
        "occluded_fraction": stats["occluded_fraction"],
        "occluded_views_histogram_percent": stats["occluded_views_histogram_percent"],
    }


def run(args: argparse.Namespace) -> dict:
    frames = 10 if getattr(args, "quick", False) else 60
    seed = int(getattr(args, "seed", 0))
    mesh = _run_one("mesh", frames, seed, 256)
    capsule = _run_one("capsule", frames, seed, 256)
    return {
        "frames": frames,
        "views": 8,
        "size": 256,
        "workers": 1,
        "frames_per_s": mesh["frames_per_s"],
        "occluded_fraction": mesh["occluded_fraction"],
        "mesh": mesh,
        "capsule": capsule,
        "mesh_vs_capsule_time_ratio": capsule["frames_per_s"] / mesh["frames_per_s"],
        "lp_num_threads": os.environ.get("LP_NUM_THREADS", "default"),
        "load_average_1min": os.getloadavg()[0],
        "cpu_count": os.cpu_count(),
    }
