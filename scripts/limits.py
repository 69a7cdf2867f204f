"""What limits AdaFuse on a heatmap cache of `adafuse evaluate`: oracle experiments that replace one part at a time.

    python scripts/limits.py CACHE_DIR WEIGHT_NET [--frames N] [--json FILE] [--md FILE]
    python scripts/limits.py runs/exp/cache/op-default/val-model-815a29ef runs/exp/fusion-full/weight_net.pt \
        --json docs/limits.json --md docs/limits.md

Rows (each the same frames, fusion settings of the weight net, DLT of the usable views unless said):
- nofuse / adafuse: as in the report;
- adafuse, oracle weights: Eq. 7 with weight 1 for a view where the joint is visible, 0 where it is occluded or
  outside the image (the best a weight net can say), instead of the learned weights;
- nofuse, visible views only: NoFuse's 2D joints triangulated from the views where the joint is truly visible
  (an oracle view selection: what is left is the backbone's error on visible joints);
- oracle left/right: before fusing, a view's left and right heatmaps of a limb pair are exchanged where the truth
  says their peaks are exchanged (the most that undoing the backbone's side confusions could give).
Also: 2D errors in heatmap cells and image pixels, against the PCKh@0.5 threshold in the same units.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import torch

from adafuse.data.joints import OCCLUSION_PERSON_FLIP
from adafuse.eval import metrics as M
from adafuse.eval.accumulate import MethodAccumulator
from adafuse.models.cache import CachedBatch, load_cache
from adafuse.engine import reconstruct
from adafuse.fusion import fuse_methods, to_image
from adafuse.fusion.weightnet import load_weight_net
from adafuse.geometry.triangulation import triangulate
from adafuse.train.fusion import target_points


def run_method(name, b, fcfg, net=None, fused=None):
    """One method on a cached batch through the engine (the paper's 0/1 view weights, as the evaluation)."""
    return reconstruct(name, b.heatmaps, b.affine, b.cameras, fcfg, net, fused=fused)

FLIP = torch.tensor(OCCLUSION_PERSON_FLIP)
LEFT = [j for j in range(len(FLIP)) if FLIP[j] > j]


def oracle_swaps(joints_2d: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """(B, V, J) bool: joints whose pair's two 2D estimates sit closer to the exchanged truths (both marked)."""
    keep = (joints_2d - truth).norm(dim=-1)
    swap = (joints_2d - truth[:, :, FLIP]).norm(dim=-1)
    pair = (swap[..., LEFT] + swap[..., FLIP[LEFT]]) < (keep[..., LEFT] + keep[..., FLIP[LEFT]])
    out = torch.zeros_like(keep, dtype=torch.bool)
    out[..., LEFT] = pair
    out[..., FLIP[LEFT]] = pair
    return out


def exchange(batch: CachedBatch, swapped: torch.Tensor) -> CachedBatch:
    """The batch with the heatmaps of ``swapped`` (B, V, J) joints replaced by their mirror joint's."""
    idx = torch.where(swapped, FLIP.expand_as(swapped), torch.arange(len(FLIP)).expand_as(swapped))
    hm = torch.gather(batch.heatmaps, 2, idx[..., None, None].expand_as(batch.heatmaps))
    return dataclasses.replace(batch, heatmaps=hm)


def cells_and_px(acc: dict, name: str, batch: CachedBatch, joints_hm: torch.Tensor) -> None:
    """Append (B, V, J) 2D errors in heatmap cells and image pixels, and the PCKh@0.5 threshold in both."""
    truth_hm = target_points(batch)
    cell_px = 1.0 / batch.affine[..., 0, 0]  # image px per heatmap cell (square crops, no rotation)
    err_cells = (joints_hm - truth_hm).norm(dim=-1)
    thr_px = 0.5 * M.head_length(batch.box)  # (B, V)
    rec = {"err_cells": err_cells, "err_px": err_cells * cell_px[..., None], "thr_cells": (thr_px / cell_px),
           "thr_px": thr_px, "visible": batch.visible, "occluded": batch.in_image & batch.occluded}
    for k, v in rec.items():
        acc.setdefault(name, {}).setdefault(k, []).append(v)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cache")
    ap.add_argument("weight_net")
    ap.add_argument("--frames", type=int, default=0)
    ap.add_argument("--json")
    ap.add_argument("--md")
    args = ap.parse_args(argv)
    cache = load_cache(args.cache, args.frames)
    net, fcfg, _ = load_weight_net(args.weight_net)
    rows = ("nofuse", "adafuse", "adafuse, oracle weights", "nofuse, visible views only",
            "nofuse, oracle left/right", "adafuse, oracle left/right")
    accs = {r: MethodAccumulator() for r in rows}
    errs: dict = {}
    n_swapped = n_pairs = 0
    for b in cache.iter_batches(8):
        vis = b.visible.float()
        oracle = lambda heatmaps, F=None, valid=None, w=vis: w  # noqa: E731 (the weight net's call signature)
        with torch.no_grad():
            out = fuse_methods(["nofuse", "adafuse"], b.heatmaps, b.heatmap_cameras, fcfg, net)
            out["oracle"] = fuse_methods(["adafuse"], b.heatmaps, b.heatmap_cameras, fcfg, oracle)["adafuse"]
            nofuse_2d = to_image(out["nofuse"].joints, b.affine)
            swapped = oracle_swaps(nofuse_2d, b.joints_2d)
            bs = exchange(b, swapped)
            out_s = fuse_methods(["nofuse", "adafuse"], bs.heatmaps, bs.heatmap_cameras, fcfg, net)
        n_swapped += int(swapped[..., LEFT].sum())
        n_pairs += swapped[..., LEFT].numel()
        accs["nofuse"].add(b, run_method("nofuse", b, fcfg, fused=out["nofuse"]))
        accs["adafuse"].add(b, run_method("adafuse", b, fcfg, net, fused=out["adafuse"]))
        accs["adafuse, oracle weights"].add(b, run_method("adafuse", b, fcfg, oracle, fused=out["oracle"]))
        use = out["nofuse"].usable.bool() & b.visible
        tri = triangulate(b.cameras.to(dtype=torch.float64), nofuse_2d.double(), use.double())
        accs["nofuse, visible views only"].add(b, SimpleNamespace(joints_2d=nofuse_2d, points=tri.points,
                                                                  valid=tri.valid.bool(), weights=None))
        accs["nofuse, oracle left/right"].add(bs, run_method("nofuse", bs, fcfg, fused=out_s["nofuse"]))
        accs["adafuse, oracle left/right"].add(bs, run_method("adafuse", bs, fcfg, net, fused=out_s["adafuse"]))
        for m in ("nofuse", "adafuse"):
            cells_and_px(errs, m, b, out[m].joints)
    res = {"cache": args.cache, "weight_net": args.weight_net, "frames": len(cache),
           "oracle_left_right_exchanged_fraction": round(n_swapped / max(n_pairs, 1), 4), "mpjpe_mm": {},
           "mpjpe_median_mm": {}, "pckh_occluded": {}, "errors_2d": {}}
    for r, a in accs.items():
        s = a.summary()
        e = a.get("err")[a.get("valid")] * 1000
        res["mpjpe_mm"][r] = round(s["mpjpe_mm"], 1)
        res["mpjpe_median_mm"][r] = round(float(e.median()), 1)
        res["pckh_occluded"][r] = round(s["pckh_occluded"], 4)
    for m, d in errs.items():
        cat = {k: torch.cat(v) for k, v in d.items()}
        row = {}
        for part in ("visible", "occluded"):
            mask = cat[part]
            row[part] = {"median_cells": round(float(cat["err_cells"][mask].median()), 3),
                         "median_px": round(float(cat["err_px"][mask].median()), 2)}
        row["pckh05_threshold"] = {"median_cells": round(float(cat["thr_cells"].median()), 3),
                                   "median_px": round(float(cat["thr_px"].median()), 2)}
        res["errors_2d"][m] = row
    text = json.dumps(res, indent=1)
    if args.json:
        Path(args.json).write_text(text + "\n")
    if args.md:
        command = " ".join(["python scripts/limits.py", *(sys.argv[1:] if argv is None else argv)])
        Path(args.md).write_text(markdown(res, command))
    print(json.dumps(res))
    return res


def markdown(res: dict, command: str) -> str:
    lines = ["# What limits AdaFuse here: oracle experiments", "",
             f"Made by `{command}` ({res['frames']} validation frames; one part replaced at a time by the truth).", "",
             "| row | MPJPE (mm) | median (mm) | occluded PCKh@0.5 |", "|---|---|---|---|"]
    for r in res["mpjpe_mm"]:
        lines.append(f"| {r} | {res['mpjpe_mm'][r]} | {res['mpjpe_median_mm'][r]} | "
                     f"{100 * res['pckh_occluded'][r]:.1f} % |")
    lines += ["", f"Oracle left/right exchanged {100 * res['oracle_left_right_exchanged_fraction']:.1f} % of the "
              "limb pairs (view by view, occluded ones included).", "",
              "2D error (median) against the PCKh@0.5 threshold, in heatmap cells and image pixels:", "",
              "| method | visible | occluded | PCKh@0.5 threshold |", "|---|---|---|---|"]
    for m, row in res["errors_2d"].items():
        f = lambda d: f"{d['median_cells']} cells ({d['median_px']} px)"  # noqa: E731
        lines.append(f"| {m} | {f(row['visible'])} | {f(row['occluded'])} | {f(row['pckh05_threshold'])} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
