"""``adafuse evaluate --data DIR --backbone CKPT --fusion CKPT --out DIR [--json FILE] [--quick]``.

Runs NoFuse, HeuristicFuse, ScoreFuse, RANSAC and AdaFuse on the same validation frames and writes
``report.md``, ``results.json`` and PNG plots into ``--out``. Backbone heatmaps are cached once per split and
backbone under ``--out/cache`` (or ``--cache DIR``), so re-running, or running other variants, is cheap.

``--backbone gt-noisy`` uses the pseudo-backbone (heatmaps made from the ground truth with occlusion-like
failures, see ``adafuse.models.pseudo``): it tests the machinery without a trained network and is labelled as such.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

from adafuse.config import load_config
from adafuse.config.train import EvalConfig
from adafuse.errors import AdafuseError

QUICK_FRAMES = 24


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset folder (adafuse generate)")
    parser.add_argument("--backbone", required=True,
                        help="backbone checkpoint (adafuse train backbone), 'pretrained[:VARIANT]' (BlazePose), or "
                             "'gt-noisy' (pseudo-backbone from the ground truth, for testing the machinery)")
    parser.add_argument("--fusion", help="weight net checkpoint (adafuse train fusion); without it AdaFuse is skipped")
    parser.add_argument("--fusion-appearance", metavar="CKPT", help="weight net trained with appearance only (ablation)")
    parser.add_argument("--fusion-geometry", metavar="CKPT", help="weight net trained with geometry only (ablation)")
    parser.add_argument("--rig", action="append", default=[], metavar="NAME=DIR[,CKPT]",
                        help="another rig's dataset for the generalisation table, optionally with a weight net "
                             "trained on it; repeatable")
    parser.add_argument("--out", required=True, help="output folder: report.md, results.json, *.png")
    parser.add_argument("--json", metavar="FILE", help="also write the results JSON here")
    parser.add_argument("--config", metavar="FILE", help="evaluation config (TOML/YAML, keys of EvalConfig)")
    parser.add_argument("--split", help="dataset split to evaluate (default from the config: val)")
    parser.add_argument("--cache", metavar="DIR", help="heatmap cache folder (default: OUT/cache)")
    parser.add_argument("--max-frames", type=int, help="evaluate the first N frames only")
    parser.add_argument("--quick", action="store_true", help=f"a smoke run: the first {QUICK_FRAMES} frames")
    parser.add_argument("--no-sweep", action="store_true", help="skip the camera-count sweep")
    parser.add_argument("--methods", nargs="+", metavar="METHOD",
                        help="methods to evaluate (default: the config's; see adafuse.engine.METHODS): " + _method_help())
    parser.add_argument("--refine", action="store_true",
                        help="refine every method's 3D joints by minimising their reprojection error in pixels "
                             "(Huber loss, through the lens distortion) after its triangulation")
    parser.add_argument("--swaps", action="store_true",
                        help="undo left/right swaps per view before fusion (by NoFuse's 2D joints against the others)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _method_help() -> str:
    from adafuse.engine import METHODS

    return ", ".join(METHODS)


def _parse_rig(text: str) -> tuple[str, str, str | None]:
    if "=" not in text:
        raise AdafuseError(f"--rig {text!r}: expected NAME=DIR or NAME=DIR,CKPT")
    name, rest = text.split("=", 1)
    data, _, ckpt = rest.partition(",")
    return name, data, (ckpt or None)


def main(args: argparse.Namespace) -> int:
    from adafuse.config.base import merge_config
    from adafuse.config.train import PseudoBackboneConfig
    from adafuse.models.cache import GT_NOISY, cache_folder, cached_split
    from adafuse.eval.evaluate import run_evaluation
    from adafuse.eval.report import write_report
    from adafuse.fusion.weightnet import load_weight_net

    cfg = load_config(args.config, EvalConfig) if args.config else EvalConfig()
    if args.split:
        cfg = replace(cfg, split=args.split)
    if args.quick:
        cfg = replace(cfg, max_frames=QUICK_FRAMES if cfg.max_frames <= 0 else min(cfg.max_frames, QUICK_FRAMES))
    if args.max_frames:
        cfg = replace(cfg, max_frames=args.max_frames)
    if args.methods:
        from adafuse.engine import get_method

        for m in args.methods:
            get_method(m)  # unknown name: AdafuseError naming the choices
        cfg = replace(cfg, methods=tuple(args.methods))
    if args.refine:
        cfg = replace(cfg, refine=True)
    if args.swaps:
        cfg = replace(cfg, swaps=True)
    cfg = replace(cfg, cache=replace(cfg.cache, max_frames=cfg.max_frames))
    if cfg.threads > 0:
        import torch

        torch.set_num_threads(cfg.threads)
    progress = not args.quiet

    nets, fcfg, info = {}, None, {}
    if args.fusion:
        nets["full"], fcfg, info = load_weight_net(args.fusion)
    for mode, path in (("appearance", args.fusion_appearance), ("geometry", args.fusion_geometry)):
        if path:
            nets[mode] = load_weight_net(path)[0]
    fcfg = fcfg if fcfg is not None else cfg.fusion

    if args.backbone == GT_NOISY and info.get("train_config", {}).get("pseudo"):
        # the pseudo-backbone the weight net was trained with (its heatmap size and sigma match the fusion config)
        cfg = replace(cfg, pseudo=merge_config(PseudoBackboneConfig(), info["train_config"]["pseudo"]))
    cache_dir = args.cache or ""
    folder = cache_folder(cache_dir, args.out, args.data, cfg.split, args.backbone, cfg.cache.flip_test)
    cache = cached_split(args.data, cfg.split, args.backbone, folder, cfg.cache, cfg.pseudo, progress=progress)
    rigs = []
    for text in args.rig:
        name, data, ckpt = _parse_rig(text)
        folder = cache_folder(cache_dir, args.out, data, cfg.split, args.backbone, cfg.cache.flip_test)
        rc = cached_split(data, cfg.split, args.backbone, folder, cfg.cache, cfg.pseudo, progress=progress)
        rigs.append((name, rc, fcfg, load_weight_net(ckpt)[0] if ckpt else None))
    results = run_evaluation(cache, fcfg, nets, cfg, rigs, sweep=not args.no_sweep, progress=progress)
    results["settings"]["fusion"] = args.fusion
    results["settings"]["fusion_info"] = {k: info.get(k) for k in ("mode", "seed", "epoch", "metrics")} if info else None
    paths = write_report(results, args.out, args.json)
    summary = {m: {k: v.get(k) for k in ("mpjpe_mm", "pckh_all", "pckh_occluded")}
               for m, v in results["methods"].items()}
    print(json.dumps({"methods": summary, "report": str(paths["report"])}))
    return 0
