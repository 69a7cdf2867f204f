"""``adafuse bench multiperson``: association speed and several-people throughput of ``adafuse infer``.

Scene (``adafuse.people.synthetic``, made here from ``--seed``): 6 cameras on a 4 m ring (1000 x 800 px, f 700 px,
mild lens distortion), 4 people walking their own non-intersecting lanes, people occluding people, 2 px noise, 5 %
missing joints, the candidates of each view shuffled; our 15 joints.

Figures (one JSON object):
- ``association_ms_per_frame``: ``adafuse.people.association.Associator`` on one frame's candidates (all 6 views,
  4 people), mean wall time over the frames after one warm-up frame (``association_cpu_ms_per_frame``: the
  process's CPU time, less sensitive to a loaded machine); ``association_people_found`` the fraction of
  (frame, person) pairs found as one person whose views hold only that person's detections;
- ``frames_per_s``: ``adafuse infer --people 4 --method adafuse`` (the shipped weight net) on the same scene
  written as OpenPose JSON + a calibration TOML, inside the run (the frame loop: association, tracking, selection,
  heatmaps, engine; ``summary.json``'s ``frames_per_s``); ``run_s`` the whole call; ``run_association_ms_per_frame``
  association inside that run;
- ``goals``: the issue's (association <= 5 ms per frame); ``load_average``: ``os.getloadavg()`` at the end.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from adafuse.people.association import Associator
from adafuse.people.synthetic import detect, ring_cameras, walking_people, write_scene


def scene(frames: int, views: int, people: int, seed: int):
    """Cameras, (T, P, 15, 3) world joints and the per-frame ``Detections``."""
    rng = np.random.default_rng(seed)
    cams = ring_cameras(views, seed=seed)
    world = walking_people(frames, people, rng)
    return cams, world, [detect(cams, world[t], rng) for t in range(frames)]


def found_fraction(found, truth: np.ndarray) -> float:
    """Share of true people (truth: (V, P) candidate index per view, -1 unseen) seen by >= 2 views that one
    found person holds with only their own candidates (and at least two views of them)."""
    ok = n = 0
    for p in range(truth.shape[1]):
        if (truth[:, p] >= 0).sum() < 2:
            continue
        n += 1
        for q in found:
            mine = (q.indices >= 0) & (q.indices == truth[:, p])
            other = (q.indices >= 0) & (q.indices != truth[:, p])
            if mine.sum() >= 2 and not other.any():
                ok += 1
                break
    return ok / max(n, 1)


def run(args: argparse.Namespace) -> dict:
    frames = 30 if args.quick else 150
    views, people = 6, 4
    torch.set_num_threads(int(os.environ.get("ADAFUSE_BENCH_THREADS", "2")))
    cams, world, dets = scene(frames, views, people, args.seed)
    assoc = Associator(cams)
    assoc(dets[0].candidates)  # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    out = [assoc(d.candidates) for d in dets[1:]]
    ms = 1000 * (time.perf_counter() - t0) / max(frames - 1, 1)
    cpu_ms = 1000 * (time.process_time() - c0) / max(frames - 1, 1)
    found = float(np.mean([found_fraction(f, d.truth) for f, d in zip(out, dets[1:])]))
    result: dict = {"frames": frames, "cameras": views, "people": people, "joints": 15,
                    "threads": torch.get_num_threads(), "association_ms_per_frame": round(ms, 2),
                    "association_cpu_ms_per_frame": round(cpu_ms, 2),
                    "association_people_found": round(found, 4)}
    from adafuse.config.infer import InferConfig, PeopleConfig
    from adafuse.infer.pipeline import InferenceInputs, run_inference

    with tempfile.TemporaryDirectory(prefix="adafuse-bench-multiperson-") as tmp:
        calib, pose = write_scene(Path(tmp), cams, dets)
        cfg = InferConfig(method="adafuse", overlays=0, plot=False, fps=30.0, skeleton="OCCLUSION_PERSON",
                          people=PeopleConfig(count=str(people)))
        t0 = time.perf_counter()
        res = run_inference(InferenceInputs(calib, Path(tmp) / "out", [pose]), cfg, progress=False,
                            log=lambda m: None)
        result["run_s"] = round(time.perf_counter() - t0, 2)
    result["frames_per_s"] = res.summary["frames_per_s"]
    result["timing_s"] = res.summary["timing_s"]
    result["run_method"] = res.method
    result["run_people_kept"] = len(res.person_ids)
    result["run_association_ms_per_frame"] = res.summary["people"]["association_ms_per_frame"]
    result["goals"] = {"association_ms_per_frame": 5.0}
    result["load_average"] = [round(x, 2) for x in os.getloadavg()]
    return result
