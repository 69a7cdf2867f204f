"""``adafuse generate``: render an Occlusion-Person-style synthetic multi-view dataset.

Example::

    adafuse generate --out runs/data/op-default --frames 2000 --seed 0 --size 256 --stats

A killed run continues where it stopped when started again with the same arguments.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from adafuse.config.base import load_config
from adafuse.config.data import GenerateConfig


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="dataset folder (created; an existing one is continued)")
    parser.add_argument("--frames", type=int, default=None, help="number of multi-view frames (default 2000)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    parser.add_argument("--rig", default=None,
                        help="camera rig: occlusion-person (default), ring4, ring6, random, or a .toml/.yaml file of "
                             "RigConfig fields")
    parser.add_argument("--size", type=int, default=None, help="image width in pixels (default 256)")
    parser.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    parser.add_argument("--body", choices=("capsule", "mesh"), default=None, help="body model (default mesh)")
    parser.add_argument("--depth", action="store_true", help="also write depth maps (16-bit PNG, mm)")
    parser.add_argument("--mirror-prob", type=float, default=None,
                        help="per sequence, the probability of playing its clip mirrored (default 0)")
    parser.add_argument("--stats", action="store_true", help="print and write stats.json when done")
    parser.add_argument("--config", default=None, help="TOML/YAML file of GenerateConfig fields (flags override)")
    parser.add_argument("--overwrite", action="store_true", help="allow a different config in an existing folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args: argparse.Namespace) -> GenerateConfig:
    cfg = load_config(args.config, GenerateConfig) if args.config else GenerateConfig()
    changes = {}
    for name in ("frames", "seed", "size", "body", "mirror_prob"):
        if getattr(args, name, None) is not None:
            changes[name] = getattr(args, name)
    if getattr(args, "depth", False):
        changes["depth"] = True
    if getattr(args, "rig", None):
        from .rigs import resolve_rig

        changes["rig"] = resolve_rig(args.rig)
    cfg = dataclasses.replace(cfg, **changes)
    if cfg.frames < 1:
        from adafuse.errors import ConfigError

        raise ConfigError(f"--frames must be >= 1, got {cfg.frames}")
    return cfg


def main(args: argparse.Namespace) -> int:
    from .generator import dataset_stats, generate, write_json_atomic

    cfg = config_from_args(args)
    result = generate(cfg, args.out, workers=args.workers, overwrite=args.overwrite, progress=not args.no_progress)
    print(f"adafuse generate: {result['frames']}/{cfg.frames} frames in {args.out} ({result['written']} written now)")
    if args.stats:
        stats = dataset_stats(args.out)
        write_json_atomic(Path(args.out) / "stats.json", stats)
        print(json.dumps(stats, indent=2))
    return 0
