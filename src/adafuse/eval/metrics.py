"""Pure metric functions (no accumulation, no I/O): 3D MPJPE and 2D PCKh, and their groupings.

Conventions:
- 3D joints are world metres ``(*, J, 3)``; errors are returned in metres (the report converts to mm).
- 2D joints are image pixels ``(*, V, J, 2)``; boxes ``(*, V, 4)`` are x0, y0, x1, y1 in image pixels.
- A ``valid`` mask says which joints take part; every mean below is over valid entries only, except
  ``mpjpe_masked_as_zero`` which reproduces the official code's summary (masked joints counted as zero error).
- An empty selection gives NaN (never a silent 0), so a missing group is visible in the report.

Accumulating these over a dataset is done in ``adafuse.eval.accumulate``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from adafuse.errors import ShapeError


def _check(name: str, x: Tensor, last: int | None, ndim_min: int) -> None:
    if not isinstance(x, Tensor):
        raise ShapeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() < ndim_min or (last is not None and x.shape[-1] != last):
        want = f"(*, {last})" if last is not None else f"at least {ndim_min} dims"
        raise ShapeError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def _mask(valid: Tensor | None, shape: torch.Size, name: str = "valid") -> Tensor:
    if valid is None:
        return torch.ones(shape, dtype=torch.bool)
    if valid.shape != shape:
        raise ShapeError(f"{name} must have shape {tuple(shape)}, got {tuple(valid.shape)}")
    return valid.bool()


def joint_errors(pred: Tensor, gt: Tensor) -> Tensor:
    """Euclidean distance per joint (MPJPE protocol 1: no alignment, no Procrustes).

    Args:
        pred: (*, J, 3) estimated joints.
        gt: (*, J, 3) ground truth, same units.

    Returns:
        (*, J) distances; NaN where ``pred`` has NaN.
    """
    _check("pred", pred, 3, 2)
    _check("gt", gt, 3, 2)
    if pred.shape != gt.shape:
        raise ShapeError(f"pred {tuple(pred.shape)} and gt {tuple(gt.shape)} must have the same shape")
    return (pred - gt).norm(dim=-1)


def masked_mean(values: Tensor, valid: Tensor | None = None, dim: int | tuple[int, ...] | None = None) -> Tensor:
    """Mean of ``values`` over ``valid`` entries (NaN where nothing is valid).

    Args:
        values: (*) any tensor.
        valid: (*) bool, same shape; None = all.
        dim: dims to reduce (None = all).
    """
    m = _mask(valid, values.shape)
    v = torch.where(m, values, torch.zeros_like(values))
    if dim is None:
        n = m.sum()
        s = v.sum()
    else:
        n = m.sum(dim)
        s = v.sum(dim)
    return torch.where(n > 0, s / n.clamp_min(1), torch.full_like(s, float("nan")))


def mpjpe(pred: Tensor, gt: Tensor, valid: Tensor | None = None) -> Tensor:
    """Mean per-joint position error over valid joints only.

    Args:
        pred: (*, J, 3); gt: (*, J, 3); valid: (*, J) bool (None = all joints).

    Returns:
        () scalar, in the units of the inputs; NaN if no joint is valid.
    """
    return masked_mean(joint_errors(pred, gt), _mask(valid, pred.shape[:-1]))


def mpjpe_per_joint(pred: Tensor, gt: Tensor, valid: Tensor | None = None) -> Tensor:
    """MPJPE of each joint type, averaged over the leading dims where valid.

    Args:
        pred: (*, J, 3); gt: (*, J, 3); valid: (*, J) bool.

    Returns:
        (J,) errors; NaN for a joint that is never valid.
    """
    err = joint_errors(pred, gt)
    m = _mask(valid, err.shape)
    return masked_mean(err.reshape(-1, err.shape[-1]), m.reshape(-1, err.shape[-1]), dim=0)


def mpjpe_masked_as_zero(pred: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
    """The official code's summary figure: invalid joints count as zero error in the mean over ALL joints.

    This flatters methods or datasets with many masked joints; it is reported only labelled as such.

    Args:
        pred: (*, J, 3); gt: (*, J, 3); valid: (*, J) bool.

    Returns:
        () sum of valid errors / number of all joints.
    """
    err = joint_errors(pred, gt)
    m = _mask(valid, err.shape)
    if err.numel() == 0:
        return torch.tensor(float("nan"))
    return torch.where(m, err, torch.zeros_like(err)).sum() / err.numel()


def head_length(box: Tensor, fraction: float = 0.025) -> Tensor:
    """The paper's stand-in for the head length: ``fraction`` (2.5%) of the person box width.

    Args:
        box: (*, 4) x0, y0, x1, y1 pixels.

    Returns:
        (*) head lengths in pixels.
    """
    _check("box", box, 4, 1)
    return (box[..., 2] - box[..., 0]).abs() * fraction


def head_normalized_distance(pred: Tensor, gt: Tensor, box: Tensor, head_fraction: float = 0.025) -> Tensor:
    """2D error in head lengths (head = ``head_fraction`` of the box width): PCKh@t counts values <= t.

    Args:
        pred: (*, V, J, 2) estimated image pixels; gt: (*, V, J, 2) true image pixels; box: (*, V, 4).

    Returns:
        (*, V, J) distances / head length (NaN where ``pred`` is NaN).
    """
    _check("pred", pred, 2, 3)
    _check("gt", gt, 2, 3)
    if pred.shape != gt.shape:
        raise ShapeError(f"pred {tuple(pred.shape)} and gt {tuple(gt.shape)} must have the same shape")
    if box.shape != pred.shape[:-2] + (4,):
        raise ShapeError(f"box must have shape {tuple(pred.shape[:-2]) + (4,)}, got {tuple(box.shape)}")
    return (pred - gt).norm(dim=-1) / head_length(box, head_fraction).unsqueeze(-1)


def pckh_correct(
    pred: Tensor, gt: Tensor, box: Tensor, t: float = 0.5, head_fraction: float = 0.025
) -> Tensor:
    """Which 2D joints are within ``t`` head lengths of the truth (PCKh@t, head = 2.5% of the box width).

    Args:
        pred: (*, V, J, 2) estimated image pixels.
        gt: (*, V, J, 2) true image pixels.
        box: (*, V, 4) person boxes of each view.
        t: threshold in head lengths (paper: 1/2).
        head_fraction: head length as a fraction of the box width (paper: 0.025).

    Returns:
        (*, V, J) bool; False where ``pred`` is NaN.
    """
    return head_normalized_distance(pred, gt, box, head_fraction) <= t  # NaN compares False


def pckh(
    pred: Tensor, gt: Tensor, box: Tensor, mask: Tensor | None = None, t: float = 0.5, head_fraction: float = 0.025
) -> Tensor:
    """PCKh@t as a fraction in [0, 1] over the joints selected by ``mask``.

    Args:
        pred, gt: (*, V, J, 2) image pixels; box: (*, V, 4); mask: (*, V, J) bool, e.g. in-image joints (all
            joints) or in-image and occluded joints (occluded PCKh).

    Returns:
        () fraction; NaN if ``mask`` selects nothing.
    """
    hit = pckh_correct(pred, gt, box, t, head_fraction)
    return masked_mean(hit.float(), _mask(mask, hit.shape, "mask"))


def occluded_view_counts(occluded: Tensor, in_image: Tensor | None = None) -> Tensor:
    """Number of views in which each joint is occluded (paper Table 9's grouping).

    Args:
        occluded: (*, V, J) bool; in_image: (*, V, J) bool (an out-of-image joint is not counted as occluded).

    Returns:
        (*, J) int64 counts.
    """
    _check("occluded", occluded, None, 2)
    occ = occluded.bool()
    if in_image is not None:
        occ = occ & _mask(in_image, occ.shape, "in_image")
    return occ.sum(-2)


def mpjpe_by_count(errors: Tensor, counts: Tensor, valid: Tensor | None = None, max_count: int | None = None) -> tuple[Tensor, Tensor]:
    """Mean error and share of joints for each occluded-view count 0..max_count.

    Args:
        errors: (*, J) joint errors; counts: (*, J) integer group of each joint; valid: (*, J) bool.
        max_count: largest count reported (default: the largest present).

    Returns:
        mean: (max_count + 1,) mean error per count (NaN where empty); share: (max_count + 1,) fraction of the
        valid joints in each count.
    """
    if errors.shape != counts.shape:
        raise ShapeError(f"errors {tuple(errors.shape)} and counts {tuple(counts.shape)} must have the same shape")
    m = _mask(valid, errors.shape)
    c = counts.long().flatten()
    e = errors.flatten()
    m = m.flatten() & ~torch.isnan(e)
    n_groups = int(c.max()) + 1 if max_count is None and c.numel() else (max_count or 0) + 1
    c = c.clamp(0, n_groups - 1)
    onehot = torch.nn.functional.one_hot(c, n_groups).bool() & m.unsqueeze(-1)  # (N, G)
    n = onehot.sum(0)
    s = torch.where(onehot, e.unsqueeze(-1).nan_to_num(0.0), torch.zeros((), dtype=e.dtype)).sum(0)
    mean = torch.where(n > 0, s / n.clamp_min(1), torch.full_like(s, float("nan")))
    share = n.to(e.dtype) / max(int(m.sum()), 1)
    return mean, share


def error_group_edges(reference: Tensor, n_groups: int = 6) -> Tensor:
    """Quantile edges that split a reference error (NoFuse's per-frame MPJPE) into equally filled groups (Fig. 12).

    Args:
        reference: (N,) reference errors (NaN ignored).
        n_groups: number of groups (paper: 6).

    Returns:
        (n_groups + 1,) increasing edges, first = min, last = max.
    """
    _check("reference", reference, None, 1)
    r = reference[~torch.isnan(reference)].double()
    if r.numel() == 0:
        return torch.full((n_groups + 1,), float("nan"), dtype=torch.float64)
    q = torch.linspace(0, 1, n_groups + 1, dtype=torch.float64)
    return torch.quantile(r, q)


def group_by_reference(reference: Tensor, values: Tensor, edges: Tensor) -> tuple[Tensor, Tensor]:
    """Mean of ``values`` in each group of ``reference`` defined by ``edges`` (Fig. 12).

    Args:
        reference: (N,) grouping variable (NoFuse per-frame MPJPE); values: (N,) or (M, N) to average (each
            method's per-frame MPJPE); edges: (G + 1,) from ``error_group_edges``.

    Returns:
        mean: (G,) or (M, G) (NaN where empty); count: (G,) frames per group.
    """
    if values.shape[-1] != reference.shape[-1]:
        raise ShapeError(f"values {tuple(values.shape)} must end with reference's length {reference.shape[-1]}")
    G = edges.numel() - 1
    inner = edges[1:-1].to(reference.dtype)
    group = torch.bucketize(reference.contiguous(), inner.contiguous(), right=True)  # 0..G-1, max lands in G-1
    ok = ~torch.isnan(reference)
    onehot = torch.nn.functional.one_hot(group.clamp(0, G - 1), G).bool() & ok.unsqueeze(-1)  # (N, G)
    vals = values if values.dim() == 2 else values.unsqueeze(0)
    good = onehot.unsqueeze(0) & ~torch.isnan(vals).unsqueeze(-1)  # (M, N, G)
    s = torch.where(good, vals.nan_to_num(0.0).unsqueeze(-1), torch.zeros((), dtype=vals.dtype)).sum(1)
    n = good.sum(1)
    mean = torch.where(n > 0, s / n.clamp_min(1), torch.full_like(s, float("nan")))
    return (mean if values.dim() == 2 else mean[0]), onehot.sum(0)
