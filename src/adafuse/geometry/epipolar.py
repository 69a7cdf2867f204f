"""Epipolar geometry between all ordered view pairs of a rig.

Convention: ``F[..., i, j]`` maps a pixel of view j to its epipolar line in view i, so that
``x_i^T F[i, j] x_j = 0`` for pixels of the same world point (linear camera model: undistorted pixels).

The fundamental matrices are built in whatever pixel frame the cameras describe: for heatmap cameras
(``cams.transform_image(affine, (w, h))``) they act on undistorted heatmap pixels of each view's crop, which is the
frame fusion uses. A pair whose camera centres coincide has no epipolar geometry; it is reported in ``valid`` and
its matrix is zero, so downstream values stay finite (never a NaN that spreads).
"""

from __future__ import annotations

import torch
from torch import Tensor

from adafuse.errors import ShapeError
from adafuse.geometry.camera import Cameras, check_shape


def relative_poses(cams: Cameras) -> tuple[Tensor, Tensor]:
    """Relative pose of every ordered pair: ``x_cam_i = R_ij x_cam_j + t_ij``.

    Args:
        cams: cameras of shape (*, V).

    Returns:
        R: (*, V, V, 3, 3) with ``R[i, j] = R_i R_j^T``.
        t: (*, V, V, 3) with ``t[i, j] = t_i - R[i, j] t_j`` (metres; its norm is the baseline).
    """
    if len(cams.shape) < 1:
        raise ShapeError(f"cams must have a views dim (*, V), got shape {tuple(cams.shape)}")
    Ri, Rj = cams.R.unsqueeze(-3), cams.R.unsqueeze(-4)  # view i along dim -4, view j along dim -3
    ti, tj = cams.t.unsqueeze(-2), cams.t.unsqueeze(-3)
    R = Ri @ Rj.transpose(-1, -2)
    t = ti - (R @ tj.unsqueeze(-1)).squeeze(-1)
    return R, t


def degenerate_pairs(cams: Cameras, eps: float = 1e-6) -> Tensor:
    """(*, V, V) bool: True where two distinct views have (numerically) coincident camera centres.

    A baseline below ``eps`` times the rig's scale (mean centre distance to the centroid, at least 1) counts as zero.
    """
    C = cams.centers()
    V = C.shape[-2]
    baseline = (C.unsqueeze(-2) - C.unsqueeze(-3)).norm(dim=-1)
    scale = (C - C.mean(-2, keepdim=True)).norm(dim=-1).mean(-1).clamp_min(1.0)[..., None, None]
    eye = torch.eye(V, dtype=torch.bool, device=C.device)
    return (baseline <= eps * scale) & ~eye


def fundamental_matrices(cams: Cameras, eps: float = 1e-6) -> tuple[Tensor, Tensor]:
    """Fundamental matrices of every ordered pair of views, ``F_ij = K_i^-T [t_ij]x R_ij K_j^-1``.

    Args:
        cams: cameras of shape (*, V); distortion is ignored (undistort points first).
        eps: a pair whose baseline is below ``eps`` times the rig scale is degenerate (see ``degenerate_pairs``).

    Returns:
        F: (*, V, V, 3, 3) with ``x_i^T F[i, j] x_j = 0``, Frobenius norm 1; zero on the diagonal and for degenerate
            pairs.
        valid: (*, V, V) bool, False on the diagonal and where the camera centres coincide.
    """
    R, t = relative_poses(cams)
    cams.validate()  # NaN, singular K or non-rotation R: CalibrationError naming the camera
    Kinv = torch.linalg.inv(cams.K)
    E = _skew(t) @ R
    F = Kinv.unsqueeze(-3).transpose(-1, -2) @ E @ Kinv.unsqueeze(-4)
    V = cams.shape[-1]
    valid = ~degenerate_pairs(cams, eps) & ~torch.eye(V, dtype=torch.bool, device=F.device)
    F = F / F.flatten(-2).norm(dim=-1).clamp_min(1e-30)[..., None, None]
    return torch.where(valid[..., None, None], F, torch.zeros_like(F)), valid


def epipoles(cams: Cameras, eps: float = 1e-6) -> tuple[Tensor, Tensor]:
    """Epipoles of every ordered pair: ``e[i, j]`` is the image of camera j's centre in view i.

    Args:
        cams: cameras of shape (*, V).

    Returns:
        e: (*, V, V, 3) homogeneous pixels ``P_i C_j`` scaled to unit norm (third coordinate 0: epipole at infinity);
            zero on the diagonal and for degenerate pairs.
        valid: (*, V, V) bool, as ``fundamental_matrices``.
    """
    P = cams.projection_matrices()  # (*, V, 3, 4)
    C = cams.centers()
    Ch = torch.cat([C, torch.ones_like(C[..., :1])], -1)
    e = (P.unsqueeze(-3) @ Ch.unsqueeze(-3).unsqueeze(-1)).squeeze(-1)
    e = e / e.norm(dim=-1, keepdim=True).clamp_min(1e-30)
    V = cams.shape[-1]
    valid = ~degenerate_pairs(cams, eps) & ~torch.eye(V, dtype=torch.bool, device=e.device)
    return torch.where(valid[..., None], e, torch.zeros_like(e)), valid


def _homogeneous(x: Tensor) -> Tensor:
    return torch.cat([x, torch.ones_like(x[..., :1])], -1)


def epipolar_lines(F: Tensor, points: Tensor) -> Tensor:
    """Epipolar lines ``l = F x`` in the first view of ``F`` for pixels ``x`` of its second view.

    Args:
        F: (*, 3, 3) fundamental matrix with ``x_i^T F x_j = 0``.
        points: (*, N, 2) pixels ``x_j``.

    Returns:
        (*, N, 3) lines ``(a, b, c)`` scaled so that ``a^2 + b^2 = 1``: ``a u + b v + c`` is the signed distance in
        pixels of ``(u, v)`` to the line. A zero ``F`` (degenerate pair) gives a zero line.
    """
    check_shape("F", F, (3, 3))
    check_shape("points", points, (None, 2))
    lines = _homogeneous(points) @ F.transpose(-1, -2)
    return lines / lines[..., :2].norm(dim=-1, keepdim=True).clamp_min(1e-30)


def sampson_distance(F: Tensor, x_i: Tensor, x_j: Tensor, squared: bool = True, eps: float = 1e-30) -> Tensor:
    """Sampson distance (first-order reprojection error, paper Eq. 4; Hartley & Zisserman eq. 11.9).

    ``d^2 = (x_i^T F x_j)^2 / ((F x_j)_1^2 + (F x_j)_2^2 + (F^T x_i)_1^2 + (F^T x_i)_2^2)``. The paper prints the
    numerator unsquared; the squared form is the one in Hartley & Zisserman, OpenCV (``cv2.sampsonDistance``) and the
    official code. Differentiable; a zero ``F`` (degenerate pair) gives 0 with finite gradients, so mask with
    ``valid``.

    Args:
        F: (*, 3, 3) with ``x_i^T F x_j = 0``.
        x_i: (*, N, 2) pixels in view i (undistorted).
        x_j: (*, N, 2) pixels in view j (undistorted).
        squared: return ``d^2`` in pixels^2 (OpenCV's value) or ``d`` in pixels.

    Returns:
        (*, N) distances.
    """
    check_shape("F", F, (3, 3))
    check_shape("x_i", x_i, (None, 2))
    check_shape("x_j", x_j, (None, 2))
    if x_i.shape[-2] != x_j.shape[-2]:
        raise ShapeError(
            f"x_i and x_j must hold the same number of points, got {tuple(x_i.shape)} and {tuple(x_j.shape)}"
        )
    hi, hj = _homogeneous(x_i), _homogeneous(x_j)
    Fxj = hj @ F.transpose(-1, -2)  # (*, N, 3) lines in view i
    Ftxi = hi @ F  # (*, N, 3) lines in view j
    num = (hi * Fxj).sum(-1).square()
    den = Fxj[..., :2].square().sum(-1) + Ftxi[..., :2].square().sum(-1)
    d2 = num / den.clamp_min(eps)
    if squared:
        return d2
    # sqrt with a finite gradient at 0 (true correspondences)
    return torch.where(d2 > 0, d2.clamp_min(eps).sqrt(), torch.zeros_like(d2))


def pairwise_sampson_distance(
    F: Tensor, points: Tensor, valid: Tensor | None = None, squared: bool = True, fill: float = float("inf")
) -> Tensor:
    """Sampson distance between the points of every ordered pair of views (the weight net's geometry input).

    Args:
        F: (*, V, V, 3, 3) from ``fundamental_matrices``.
        points: (*, V, N, 2) undistorted pixels in each view's frame of ``F``.
        valid: (*, V, V) pairs to keep (``fundamental_matrices``' second output); others get ``fill``.
        squared: ``d^2`` (pixels^2) or ``d`` (pixels).
        fill: value for invalid pairs and the diagonal (default +inf: "no support", ``exp(-d) = 0``).

    Returns:
        (*, V, V, N) with ``out[..., i, j, n] = sampson(F[i, j], points[i, n], points[j, n])``.
    """
    check_shape("F", F, (None, None, 3, 3))
    check_shape("points", points, (None, None, 2))
    V = F.shape[-3]
    if F.shape[-4] != V or points.shape[-3] != V:
        raise ShapeError(
            f"F (*, V, V, 3, 3) and points (*, V, N, 2) disagree on V: {tuple(F.shape)}, {tuple(points.shape)}"
        )
    x_i = points.unsqueeze(-3)  # (*, V, 1, N, 2) -> broadcast over j
    x_j = points.unsqueeze(-4)  # (*, 1, V, N, 2)
    x_i, x_j = torch.broadcast_tensors(x_i, x_j)
    d = sampson_distance(F, x_i, x_j, squared=squared)
    if valid is None:
        valid = torch.ones(F.shape[:-2], dtype=torch.bool, device=F.device)
        valid = valid & ~torch.eye(V, dtype=torch.bool, device=F.device)
    return torch.where(valid.unsqueeze(-1), d, torch.full_like(d, fill))


def _skew(v: Tensor) -> Tensor:
    """(*, 3) -> (*, 3, 3) cross-product matrix."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v.unbind(-1)
    return torch.stack([torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)], -2)
