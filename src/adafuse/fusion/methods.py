"""The four fusion methods behind one call (``fuse``) and one output (``FusionOutput``).

- ``nofuse``: the heatmaps as they are.
- ``heuristicfuse`` (paper Eq. 5): ``F_v = lam H_v + (1 - lam) / N_v sum_{u != v} M[v, u](H_u)`` with
  ``N_v`` the number of other views with epipolar geometry (official: the mean over the other views, lam = 0.5),
  on the raw heatmaps.
- ``scorefuse`` (paper Eq. 7, official behaviour): ``Hn = H / maxv`` per view and joint (0 where
  ``maxv <= threshold``), ``F_v = w_v Hn_v + sum_{u != v} w_u M[v, u](Hn_u)`` with ``w = maxv`` (0 below the
  threshold); the weights are not normalised across views.
- ``adafuse`` (paper Eq. 7): the same with ``w`` from the weight network (``WeightNet``).

``M[v, u]`` is the epipolar line-max (``adafuse.fusion.linemax``). Because the line-max is positively homogeneous
(``M(c H) = c M(H)`` for ``c > 0``), every method is one weighted sum of the line-maxes of the raw heatmaps, so
``fuse_methods`` computes the line-max once for several methods. After fusion: the softmax step and the windowed
soft-argmax (``adafuse.fusion.softargmax``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from adafuse.config.fusion import FusionConfig
from adafuse.errors import ConfigError, ShapeError
from adafuse.fusion.linemax import check_fusion_inputs, epipolar_weighted_sum
from adafuse.fusion.softargmax import soft_argmax
from adafuse.geometry.camera import Cameras
from adafuse.geometry.epipolar import fundamental_matrices

__all__ = ["METHODS", "FusionOutput", "fuse", "fuse_methods"]

METHODS: tuple[str, ...] = ("nofuse", "heuristicfuse", "scorefuse", "adafuse")


@dataclass(frozen=True)
class FusionOutput:
    """What every fusion method returns.

    Attributes:
        heatmaps: (B, V, J, h, w) fused heatmaps (before the softmax step).
        joints: (B, V, J, 2) soft-argmax of the fused heatmaps, heatmap pixels (``to_image`` maps to image pixels).
        confidence: (B, V, J) the fused heatmap's maximum; for scorefuse/adafuse divided by the sum of the weights
            that entered it (``w_v + sum_u w_u``), so that it lies in [0, 1] like a heatmap maximum.
        weights: (B, V, J) the fusion weights ``w`` (scorefuse, adafuse), the constant ``(1 - lam) / N_v``
            (heuristicfuse), or None (nofuse).
        usable: (B, V, J) bool: the fused heatmap's maximum is above ``config.threshold`` (the official low-confidence
            rule; the official code returns (0, 0) there, here ``joints`` is still computed).
    """

    heatmaps: Tensor
    joints: Tensor
    confidence: Tensor
    weights: Tensor | None
    usable: Tensor


def _check(method: str) -> str:
    m = method.lower()
    if m not in METHODS:
        raise ConfigError(f"fusion method must be one of {list(METHODS)}, got {method!r}")
    return m


def fuse_methods(
    methods: list[str] | tuple[str, ...],
    heatmaps: Tensor,
    cams_hm: Cameras,
    config: FusionConfig | None = None,
    weight_net=None,
) -> dict[str, FusionOutput]:
    """Run several fusion methods on the same heatmaps, computing the epipolar line-max once.

    Args:
        methods: names from ``METHODS``.
        heatmaps: (B, V, J, h, w) heatmaps (peak ~1 at a confident joint).
        cams_hm: (B, V) heatmap cameras (``cams.transform_image(affine, (w, h))``); distortion is ignored.
        config: fusion defaults (``FusionConfig()``).
        weight_net: a ``WeightNet`` (required for "adafuse").

    Returns:
        method name -> ``FusionOutput``.
    """
    cfg = config or FusionConfig()
    names = [_check(m) for m in methods]
    if not isinstance(heatmaps, Tensor) or heatmaps.dim() != 5:
        raise ShapeError(f"heatmaps must have shape (B, V, J, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}")
    B, V, J, h, w = heatmaps.shape
    if not isinstance(cams_hm, Cameras) or tuple(cams_hm.shape) != (B, V):
        raise ShapeError(f"cams_hm must be Cameras of shape (B, V) = {(B, V)}, got {getattr(cams_hm, 'shape', None)}")
    # heatmap cameras of another size (e.g. the full-image cameras) move every epipolar line: refuse, do not guess
    size = torch.tensor([w, h], dtype=cams_hm.size.dtype, device=cams_hm.size.device)
    off = (cams_hm.size - size).abs().amax(-1) > 0.5  # (B, V)
    if bool(off.any()):
        b, v = (int(i) for i in torch.nonzero(off)[0])
        cw, ch = (float(x) for x in cams_hm.size[b, v])
        raise ShapeError(f"heatmaps are {w}x{h} but heatmap camera (frame {b}, view {v}) is {cw:g}x{ch:g}: pass "
                         "cams.transform_image(affine, (w, h))")
    if "adafuse" in names and weight_net is None:
        raise ConfigError("fusion method 'adafuse' needs weight_net (an adafuse.fusion.WeightNet)")
    F, valid = fundamental_matrices(cams_hm)
    valid = check_fusion_inputs(heatmaps, F, valid)
    dt = heatmaps.dtype
    maxv = heatmaps.flatten(-2).amax(-1)  # (B, V, J)
    ok = (maxv > cfg.threshold).to(dt)
    pair = valid.to(dt)  # (B, V, V): [b, v, u] (symmetric)
    n_other = pair.sum(-1)  # (B, V)

    selfs, pair_w, view_w, norms = {}, {}, {}, {}
    for m in names:
        if m == "nofuse":
            continue
        if m == "heuristicfuse":
            has = (n_other > 0).to(dt)[..., None]  # a view with no partner keeps its heatmap
            lam = cfg.lam * has + (1 - has)
            c = (1 - cfg.lam) / n_other.clamp_min(1)  # (B, V)
            selfs[m] = lam.expand(B, V, J)  # weight of the view's own heatmap
            pair_w[m] = (pair * c[..., None])[..., None].expand(B, V, V, J)
            view_w[m] = (c[..., None] * has).expand(B, V, J)
            continue
        if m == "scorefuse":
            wv = maxv * ok
        else:
            wv = weight_net(heatmaps, F=F, valid=valid).to(dt) * ok
        inv = ok / maxv.clamp_min(cfg.threshold)  # Hn = H / maxv (0 below the threshold)
        selfs[m] = wv * inv
        pair_w[m] = pair[..., None] * (wv * inv).unsqueeze(1)  # [b, v, u, j] = w_u / maxv_u
        view_w[m] = wv
        norms[m] = wv + (pair[..., None] * wv.unsqueeze(1)).sum(2)
    fused_names = [m for m in names if m != "nofuse"]
    sums = []
    if fused_names:
        sums = epipolar_weighted_sum(
            heatmaps, F, [pair_w[m] for m in fused_names], valid, n_lines=cfg.n_lines,
            min_value=cfg.cell_min_value, max_cells=cfg.max_cells, exact=cfg.exact, pair_chunk=cfg.pair_chunk,
            self_weights=[selfs[m] for m in fused_names], backend=cfg.backend,
        )
    fused = dict(zip(fused_names, sums))
    out = {}
    for m in names:
        Hf = heatmaps if m == "nofuse" else fused[m]
        joints, mx, usable = soft_argmax(Hf, cfg.temperature, cfg.window_sigmas * cfg.sigma, cfg.threshold)
        conf = mx / norms[m].clamp_min(torch.finfo(dt).tiny) if m in norms else mx
        out[m] = FusionOutput(Hf, joints, conf, view_w.get(m), usable)
    return out


def fuse(
    method: str,
    heatmaps: Tensor,
    cams_hm: Cameras,
    config: FusionConfig | None = None,
    weight_net=None,
) -> FusionOutput:
    """Fuse multi-view heatmaps with one method (paper Eq. 5 for heuristicfuse, Eq. 7 for scorefuse/adafuse).

    Args:
        method: "nofuse", "heuristicfuse", "scorefuse" or "adafuse" (see the module docstring).
        heatmaps: (B, V, J, h, w) heatmaps of every view (any V >= 1; a view pair without epipolar geometry,
            e.g. coincident centres, is skipped).
        cams_hm: (B, V) heatmap cameras, ``cams.transform_image(affine, (w, h))`` (per frame and view).
        config: ``FusionConfig`` (lam, threshold, temperature, sigma, window, line-max settings).
        weight_net: ``WeightNet`` for "adafuse" (its weights get gradients from any loss on the outputs).

    Returns:
        ``FusionOutput`` with fused heatmaps (B, V, J, h, w), joints (B, V, J, 2) in heatmap pixels, confidence,
        weights and usable (B, V, J).
    """
    return fuse_methods([method], heatmaps, cams_hm, config, weight_net)[_check(method)]
