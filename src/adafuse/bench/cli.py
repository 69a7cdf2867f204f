"""``adafuse bench NAME [--json]``: each benchmark is a module ``adafuse.bench.NAME`` with ``run(args) -> dict``.

Timings on a shared machine are only meaningful as ratios measured in the same run, so every benchmark reports
its fast path, its reference path and their ratio together.
"""

from __future__ import annotations

import argparse
import importlib
import json

BENCHMARKS = {
    "triangulation": "DLT and RANSAC triangulation throughput and accuracy (vs aniposelib when importable)",
    "fusion": "fast epipolar line-max vs the reference definition; full fusion forward",
    "generate": "synthetic dataset generation speed and occluded fraction",
    "backbone": "SimpleBaseline, pretrained BlazePose and ONNX (SimpleBaseline, RTMPose) per-view inference time",
    "infer": "adafuse infer on a 6-camera, 300-frame keypoint recording (frames/s), start-up time, video-mode backbone share",
    "multiperson": "association ms/frame (4 people, 6 cameras, synthetic) and adafuse infer --people 4 frames/s",
}


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(BENCHMARKS), help="; ".join(f"{k}: {v}" for k, v in BENCHMARKS.items()))
    parser.add_argument("--json", action="store_true", help="print one JSON object of figures")
    parser.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0,
                        help="torch threads (e.g. 1: single-threaded figures on a shared CPU); 0: torch's default")


def main(args: argparse.Namespace) -> int:
    if args.threads < 0:
        from adafuse.errors import ConfigError

        raise ConfigError(f"--threads must be >= 0, got {args.threads}")
    if args.threads > 0:
        import torch

        torch.set_num_threads(args.threads)
    result = importlib.import_module(f"adafuse.bench.{args.name}").run(args)
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))
    return 0
