"""Accumulating per-batch method outputs over a dataset, and summarising them with the pure metrics.

The metric definitions live in ``adafuse.eval.metrics``; this module only stores per-frame arrays and calls them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.eval import metrics as M
from adafuse.models.cache import CachedBatch
from adafuse.engine import Reconstruction


def _f(x: Tensor | float) -> float | None:
    v = float(x)
    return None if math.isnan(v) else v


def _median(x: Tensor, mask: Tensor) -> Tensor:
    v = x[mask & ~torch.isnan(x)]
    return v.median() if v.numel() else torch.tensor(float("nan"))


@dataclass
class MethodAccumulator:
    """Per-frame results of one method, appended batch by batch.

    A 3D joint is evaluated when its ground truth is in the image of at least ``min_gt_views`` views and the
    method could triangulate it (``valid``); the fraction evaluated is reported as ``valid_fraction``.
    """

    pckh_t: float = 0.5
    head_fraction: float = 0.025
    min_gt_views: int = 2
    pckh_curve: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    _parts: dict[str, list[Tensor]] = field(default_factory=dict)

    def add(self, batch: CachedBatch, out: Reconstruction) -> None:
        err = M.joint_errors(out.points.double(), batch.joints_world.double())  # (B, J) m
        gt_ok = batch.in_image.sum(-2) >= self.min_gt_views
        valid = out.valid.bool() & gt_ok & torch.isfinite(err)
        hits = M.pckh_correct(out.joints_2d.double(), batch.joints_2d.double(), batch.box.double(), self.pckh_t,
                              self.head_fraction)
        dist_h = M.head_normalized_distance(out.joints_2d.double(), batch.joints_2d.double(), batch.box.double(),
                                            self.head_fraction)
        rec = {
            "err": err, "valid": valid, "gt_ok": gt_ok, "hits": hits, "dist_h": dist_h, "in_image": batch.in_image.bool(),
            "occluded": batch.occluded.bool(), "n_occ": M.occluded_view_counts(batch.occluded, batch.in_image),
            "index": batch.index,
        }
        if out.weights is not None:
            rec["weights"] = out.weights.detach().double()
        for k, v in rec.items():
            self._parts.setdefault(k, []).append(v.cpu())

    def __len__(self) -> int:
        return sum(int(x.shape[0]) for x in self._parts.get("index", []))

    def get(self, key: str) -> Tensor:
        """All frames' values of ``key`` concatenated (N, ...)."""
        if key not in self._parts:
            raise KeyError(f"nothing accumulated under {key!r}")
        return torch.cat(self._parts[key])

    def frame_mpjpe(self) -> Tensor:
        """(N,) per-frame MPJPE in metres over valid joints (NaN for a frame with none)."""
        return M.masked_mean(self.get("err"), self.get("valid"), dim=-1)

    def summary(self, joint_names: tuple[str, ...] = OCCLUSION_PERSON, max_occluded_views: int | None = None) -> dict:
        """The method's figures: MPJPE (mm, valid joints only, and the official masked-as-zero variant), per joint,
        PCKh (fractions) on all / occluded / visible in-image joints, and MPJPE by number of occluded views."""
        err, valid, gt_ok = self.get("err"), self.get("valid"), self.get("gt_ok")
        hits, in_image, occ = self.get("hits"), self.get("in_image"), self.get("occluded")
        dist_h = self.get("dist_h")
        per_joint = M.masked_mean(err, valid, dim=0) * 1000
        names = joint_names if len(joint_names) == err.shape[-1] else tuple(str(i) for i in range(err.shape[-1]))
        zero = torch.where(valid, err, torch.zeros_like(err)).sum() / gt_ok.sum().clamp_min(1)
        V = int(in_image.shape[1])
        by_mean, by_share = M.mpjpe_by_count(err, self.get("n_occ"), valid,
                                             max_count=V if max_occluded_views is None else max_occluded_views)
        out = {
            "frames": int(err.shape[0]),
            "mpjpe_mm": _f(M.masked_mean(err, valid) * 1000),
            "mpjpe_masked_as_zero_mm": _f(zero * 1000),
            "valid_fraction": _f(valid.sum() / gt_ok.sum().clamp_min(1)),
            "mpjpe_per_joint_mm": {n: _f(v) for n, v in zip(names, per_joint)},
            "pckh_all": _f(M.masked_mean(hits.double(), in_image)),
            "pckh_occluded": _f(M.masked_mean(hits.double(), in_image & occ)),
            "pckh_visible": _f(M.masked_mean(hits.double(), in_image & ~occ)),
            "pckh_curve": {
                "t": list(self.pckh_curve),
                "all": [_f(M.masked_mean((dist_h <= t).double(), in_image)) for t in self.pckh_curve],
                "occluded": [_f(M.masked_mean((dist_h <= t).double(), in_image & occ)) for t in self.pckh_curve],
            },
            "median_2d_error_head_lengths": {
                "all": _f(_median(dist_h, in_image)), "occluded": _f(_median(dist_h, in_image & occ)),
            },
            "by_occluded_views": {
                "views": list(range(len(by_mean))),
                "mpjpe_mm": [_f(v * 1000) for v in by_mean],
                "share": [_f(v) for v in by_share],
            },
        }
        if "weights" in self._parts:
            w = self.get("weights")
            out["weights"] = {
                "mean_visible": _f(M.masked_mean(w, in_image & ~occ)),
                "mean_occluded": _f(M.masked_mean(w, in_image & occ)),
            }
        return out
