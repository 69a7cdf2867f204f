"""2D accuracy of any ``Backbone`` on a multi-view dataset: PCKh@0.5 (the paper's head length, 2.5% of the person
box width) on visible and on occluded joints, per joint, and pixel errors.

``adafuse models evaluate --backbone NAME_OR_CHECKPOINT --data ROOT`` runs it from the command line.
The metric functions are pure (``pckh_hits``); ``PCKhAccumulator`` sums them over a dataset.
"""

from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import Tensor

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import ShapeError
from adafuse.models.base import Backbone
from adafuse.models.codec import decode
from adafuse.geometry.conversions import apply_affine


def pckh_hits(pred: Tensor, gt: Tensor, box_width: Tensor, t: float = 0.5, head_fraction: float = 0.025) -> Tensor:
    """PCKh hits as in the paper: error at most ``t`` times a head length of ``head_fraction`` of the box width.

    Args:
        pred, gt: (*, J, 2) image pixels.
        box_width: (*,) person box width in pixels.

    Returns:
        (*, J) bool.
    """
    if pred.shape != gt.shape or tuple(box_width.shape) != tuple(pred.shape[:-2]):
        raise ShapeError(f"pred {tuple(pred.shape)}, gt {tuple(gt.shape)} and box_width {tuple(box_width.shape)} disagree")
    return (pred - gt).norm(dim=-1) <= t * head_fraction * box_width.unsqueeze(-1)


class PCKhAccumulator:
    """Sums PCKh hits of visible and occluded joints per joint, and keeps the pixel errors of visible joints."""

    #: extra thresholds reported under ``pckh_at`` (the headline figures are t = 0.5)
    THRESHOLDS = (0.5, 1.0, 2.0, 4.0)

    def __init__(self, num_joints: int) -> None:
        self.counts = torch.zeros(4, num_joints, dtype=torch.float64)  # hits vis, n vis, hits occ, n occ (t=0.5)
        self.at = torch.zeros(len(self.THRESHOLDS), 2, dtype=torch.float64)  # hits vis, hits occ per threshold
        self.errors: list[Tensor] = []
        self.errors_occluded: list[Tensor] = []

    def add(self, pred: Tensor, gt: Tensor, box: Tensor, in_image: Tensor, occluded: Tensor) -> None:
        """pred, gt: (B, V, J, 2) image pixels; box: (B, V, 4); in_image, occluded: (B, V, J) bool."""
        hits = pckh_hits(pred.float(), gt.float(), (box[..., 2] - box[..., 0]).float())
        vis = in_image.bool() & ~occluded.bool()
        occ = in_image.bool() & occluded.bool()
        dims = tuple(range(hits.dim() - 1))
        self.counts += torch.stack([(hits & vis).sum(dims), vis.sum(dims), (hits & occ).sum(dims), occ.sum(dims)]).double()
        err = (pred.float() - gt.float()).norm(dim=-1)
        width = (box[..., 2] - box[..., 0]).float().unsqueeze(-1)
        for i, t in enumerate(self.THRESHOLDS):
            ok = err <= t * 0.025 * width
            self.at[i] += torch.stack([(ok & vis).sum(), (ok & occ).sum()]).double()
        self.errors.append(err[vis])
        self.errors_occluded.append(err[occ])

    def result(self, names: Sequence[str] | None = None, counts: Tensor | None = None,
               errors: Tensor | None = None, errors_occluded: Tensor | None = None, at: Tensor | None = None) -> dict[str, Any]:
        """Metrics dict; ``counts``/``errors``/``at`` override the local ones (after a reduction over processes)."""
        hv, nv, ho, no = self.counts if counts is None else counts
        at = self.at if at is None else at
        cat = lambda xs: torch.cat(xs) if xs else torch.zeros(0)  # noqa: E731
        err = cat(self.errors) if errors is None else errors
        err_o = cat(self.errors_occluded) if errors_occluded is None else errors_occluded
        J = hv.shape[0]
        names = tuple(names) if names else (OCCLUSION_PERSON if J == len(OCCLUSION_PERSON) else tuple(f"joint{i}" for i in range(J)))
        ratio = lambda h, n: float(h.sum() / n.sum()) if n.sum() > 0 else float("nan")  # noqa: E731
        med = lambda e: float(e.median()) if e.numel() else float("nan")  # noqa: E731
        return {
            "pckh_visible": ratio(hv, nv),
            "pckh_occluded": ratio(ho, no),
            "pckh_all": ratio(hv + ho, nv + no),
            "median_px_visible": med(err),
            "median_px_occluded": med(err_o),
            "n_visible": int(nv.sum()),
            "n_occluded": int(no.sum()),
            "pckh_at": {str(t): {"visible": float(at[i, 0] / nv.sum()) if nv.sum() else float("nan"),
                                 "occluded": float(at[i, 1] / no.sum()) if no.sum() else float("nan")}
                        for i, t in enumerate(self.THRESHOLDS)},
            "per_joint": {
                n: {"pckh_visible": ratio(hv[j], nv[j]), "pckh_occluded": ratio(ho[j], no[j]),
                    "n_visible": int(nv[j]), "n_occluded": int(no[j])}
                for j, n in enumerate(names)
            },
        }


def heatmaps_to_image(heatmaps: Tensor, affine: Tensor, method: str = "taylor", sigma: float = 2.0) -> tuple[Tensor, Tensor]:
    """Decode heatmaps (B, V, J, h, w) and map the joints back to image pixels through ``affine`` (B, V, 3, 3).

    Returns:
        joints (B, V, J, 2) image pixels and maxvals (B, V, J).
    """
    coords, maxvals = decode(heatmaps.float(), method, sigma)
    return apply_affine(torch.linalg.inv(affine.double()).float(), coords), maxvals


@torch.no_grad()
def evaluate(backbone: Backbone, dataset, frames: int = 0, batch: int = 4, method: str = "taylor",
             progress: bool = True) -> dict[str, Any]:
    """PCKh@0.5 of ``backbone`` on ``dataset`` (``MultiViewDataset`` samples), on ``frames`` evenly spread frames
    (0: all), mapped onto ``OCCLUSION_PERSON``."""
    from adafuse.data.dataset import collate

    n = len(dataset)
    idx = list(range(n)) if frames <= 0 or frames >= n else torch.linspace(0, n - 1, frames).round().long().unique().tolist()
    acc = PCKhAccumulator(len(backbone.joint_names) or len(OCCLUSION_PERSON))
    it = range(0, len(idx), batch)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="evaluate", dynamic_ncols=True)
    for s in it:
        b = collate([dataset[i] for i in idx[s : s + batch]])
        out = backbone(b["images"], b["box"].float())
        pred, _ = heatmaps_to_image(out.heatmaps, out.affine, method)
        acc.add(pred, b["joints_2d"], b["box"], b["in_image"], b["occluded"])
    res = acc.result(backbone.joint_names or None)
    res["frames"] = len(idx)
    return res


def markdown_report(results: dict[str, dict[str, Any]]) -> str:
    """Markdown tables of ``evaluate`` results, one column pair (visible / occluded) per backbone.

    Args:
        results: backbone label -> ``evaluate`` result.
    """
    names = list(results)
    fmt = lambda x: "-" if x != x else f"{100 * x:.1f}"  # noqa: E731 (NaN -> "-")
    lines = ["| | " + " | ".join(f"{n} visible | {n} occluded" for n in names) + " |",
             "|---|" + "---|---|" * len(names)]
    rows = [("PCKh@0.5 (%)", lambda r: (r["pckh_visible"], r["pckh_occluded"]))]
    for t in ("2.0", "4.0"):
        rows.append((f"PCKh@{t[0]} (%)", lambda r, t=t: (r["pckh_at"][t]["visible"], r["pckh_at"][t]["occluded"])))
    for label, get in rows:
        lines.append(f"| {label} | " + " | ".join(" | ".join(fmt(v) for v in get(results[n])) for n in names) + " |")
    lines.append("| median error (px) | " + " | ".join(
        f"{results[n]['median_px_visible']:.2f} | {results[n]['median_px_occluded']:.2f}" for n in names) + " |")
    lines.append("| joints | " + " | ".join(f"{results[n]['n_visible']} | {results[n]['n_occluded']}" for n in names) + " |")
    lines += ["", "Per joint, PCKh@0.5 (%):", "",
              "| joint | " + " | ".join(f"{n} visible | {n} occluded" for n in names) + " |",
              "|---|" + "---|---|" * len(names)]
    joints = list(results[names[0]]["per_joint"])
    for j in joints:
        cells = []
        for n in names:
            pj = results[n]["per_joint"].get(j, {"pckh_visible": float("nan"), "pckh_occluded": float("nan")})
            cells.append(f"{fmt(pj['pckh_visible'])} | {fmt(pj['pckh_occluded'])}")
        lines.append(f"| {j} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
