"""The ``gt-noisy`` pseudo-backbone: heatmaps made from the ground truth, with occlusion-like failures.

THIS IS NOT A TRAINED NETWORK. It exists so that fusion training and the whole evaluation can run (and be tested)
without a trained backbone. Every result made with it is labelled ``backbone: gt-noisy`` in the reports.

Per view and joint it draws one Gaussian (sigma in heatmap cells) at the true projection (heatmap pixels):
- visible joints: a peak of amplitude U(visible_amp) at the truth plus N(0, jitter) cells;
- occluded joints: the peak displaced by U(occluded_shift) cells in a random direction, of amplitude
  U(occluded_amp) (so some wrong peaks are confident, which a score-only weight cannot see), plus a weak
  peak of amplitude U(occluded_true_amp) at the truth;
- joints outside the image: nothing (an all-zero heatmap).
It is deterministic in (seed, frame id).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from adafuse.config.train import PseudoBackboneConfig
from adafuse.errors import ShapeError
from adafuse.geometry.conversions import apply_affine
from adafuse.models.codec import encode
from adafuse.models.crops import box_affine


def _frame_generator(seed: int, frame_key: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed((seed * 1_000_003 + frame_key * 7_919 + 12_345) % (2**63 - 1))
    return g


def gt_noisy_heatmaps(
    joints_2d: Tensor,
    box: Tensor,
    in_image: Tensor,
    occluded: Tensor,
    cfg: PseudoBackboneConfig = PseudoBackboneConfig(),
    frame_keys: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Pseudo-backbone heatmaps of a batch of frames (see the module docstring).

    Args:
        joints_2d: (B, V, J, 2) true image pixels.
        box: (B, V, 4) person boxes.
        in_image: (B, V, J) bool; occluded: (B, V, J) bool.
        cfg: pseudo-backbone settings (heatmap size, sigma, noise ranges, seed).
        frame_keys: (B,) integers making the noise of each frame reproducible (default 0..B-1).

    Returns:
        heatmaps: (B, V, J, h, w) float32; affine: (B, V, 3, 3) image px -> heatmap px.
    """
    if joints_2d.dim() != 4 or joints_2d.shape[-1] != 2:
        raise ShapeError(f"joints_2d must have shape (B, V, J, 2), got {tuple(joints_2d.shape)}")
    B, V, J, _ = joints_2d.shape
    for name, x in (("in_image", in_image), ("occluded", occluded)):
        if tuple(x.shape) != (B, V, J):
            raise ShapeError(f"{name} must have shape {(B, V, J)}, got {tuple(x.shape)}")
    if tuple(box.shape) != (B, V, 4):
        raise ShapeError(f"box must have shape {(B, V, 4)}, got {tuple(box.shape)}")
    size = (int(cfg.heatmap_size[0]), int(cfg.heatmap_size[1]))
    keys = torch.arange(B) if frame_keys is None else frame_keys
    # One generator per frame, so a frame's noise does not depend on the batch it came in.
    draws = []
    for k in keys.tolist():
        g = _frame_generator(cfg.seed, int(k))
        draws.append(torch.rand(V, J, 6, generator=g, dtype=torch.float64))
    r = torch.stack(draws).to(torch.float32)  # (B, V, J, 6)
    gauss = torch.stack(
        [torch.randn(V, J, 2, generator=_frame_generator(cfg.seed + 1, int(k))) for k in keys.tolist()]
    )  # (B, V, J, 2)

    A = box_affine(box.float(), size, cfg.padding)
    p = apply_affine(A, joints_2d.float())  # (B, V, J, 2)
    occ = occluded.bool() & in_image.bool()
    vis = in_image.bool() & ~occ

    lo, hi = cfg.visible_amp
    amp_vis = lo + (hi - lo) * r[..., 0]
    p_vis = p + cfg.jitter * gauss

    lo, hi = cfg.occluded_shift
    shift = lo + (hi - lo) * r[..., 1]
    ang = 2 * math.pi * r[..., 2]
    p_occ = p + torch.stack([shift * torch.cos(ang), shift * torch.sin(ang)], -1)
    lo, hi = cfg.occluded_amp
    amp_occ = lo + (hi - lo) * r[..., 3]
    lo, hi = cfg.occluded_true_amp
    amp_true = lo + (hi - lo) * r[..., 4]

    main_center = torch.where(occ.unsqueeze(-1), p_occ, p_vis)
    main_amp = torch.where(occ, amp_occ, torch.where(vis, amp_vis, torch.zeros_like(amp_vis)))
    hm = encode(main_center, size, cfg.sigma)[0] * main_amp[..., None, None]
    weak = encode(p, size, cfg.sigma)[0] * torch.where(occ, amp_true, torch.zeros_like(amp_true))[..., None, None]
    return torch.maximum(hm, weak), A
