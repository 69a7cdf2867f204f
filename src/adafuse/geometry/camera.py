"""Batched pinhole cameras with OpenCV distortion.

See the ``adafuse.geometry`` docstring for the coordinate systems.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from adafuse.errors import CalibrationError, ShapeError


def broadcast_shapes(*shapes: Sequence[int]) -> torch.Size:
    """The broadcast of ``shapes`` (``ShapeError`` if they do not broadcast). NumPy's rule, not
    ``torch.broadcast_shapes``: torch's first call imports sympy (~1.5 s of every CLI start)."""
    try:
        return torch.Size(np.broadcast_shapes(*(tuple(s) for s in shapes)))
    except ValueError:
        raise ShapeError(f"shapes {[tuple(s) for s in shapes]} do not broadcast") from None


def check_shape(name: str, x: Tensor, trailing: Sequence[int | None]) -> None:
    """Raise ``ShapeError`` unless ``x`` is a tensor whose trailing dims match ``trailing`` (None = any)."""
    if not isinstance(x, Tensor):
        raise ShapeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    n = len(trailing)
    if x.dim() < n or any(t is not None and s != t for s, t in zip(x.shape[x.dim() - n :], trailing)):
        want = "(*, " + ", ".join("?" if t is None else str(t) for t in trailing) + ")"
        raise ShapeError(f"{name} must have shape {want}, got {tuple(x.shape)}")



def look_at(centers: Tensor, targets: Tensor, roll: Tensor | float = 0.0) -> tuple[Tensor, Tensor]:
    """World-to-camera ``R`` (*, 3, 3) and ``t`` (*, 3) of cameras at ``centers`` (*, 3) looking at ``targets``
    (*, 3): world z up, camera x right, y down, z forward (OpenCV); ``roll`` (*,) radians about the optical axis.
    A camera looking straight down or up takes the world x axis as its x."""
    z = targets - centers
    z = z / z.norm(dim=-1, keepdim=True)
    up = torch.zeros_like(z)
    up[..., 2] = 1.0
    x = torch.linalg.cross(z, up)
    n = x.norm(dim=-1, keepdim=True)
    x = torch.where(n < 1e-6, torch.tensor([1.0, 0.0, 0.0], dtype=z.dtype, device=z.device), x / n.clamp_min(1e-12))
    y = torch.linalg.cross(z, x)
    R = torch.stack([x, y, z], -2)  # rows: the camera axes in the world
    roll = torch.as_tensor(roll, dtype=z.dtype, device=z.device)
    if bool((roll != 0).any()):
        c, s = roll.cos(), roll.sin()
        zero, one = torch.zeros_like(c), torch.ones_like(c)
        Rz = torch.stack([c, -s, zero, s, c, zero, zero, zero, one], -1).reshape(*c.shape, 3, 3)
        R = Rz @ R
    return R, -(R @ centers.unsqueeze(-1)).squeeze(-1)

def distort_normalized(xn: Tensor, dist: Tensor) -> Tensor:
    """Apply OpenCV distortion to normalised camera coordinates.

    Args:
        xn: (*, N, 2) undistorted normalised coordinates (x/z, y/z).
        dist: (*, N, 5) coefficients k1, k2, p1, p2, k3 (broadcast against xn).

    Returns:
        (*, N, 2) distorted normalised coordinates.
    """
    return torch.stack(distort_planar(xn[..., 0], xn[..., 1], dist.unbind(-1)), dim=-1)


def distort_planar(x: Tensor, y: Tensor, coef: Sequence[Tensor]) -> tuple[Tensor, Tensor]:
    """OpenCV distortion on planar coordinates: x, y (*) and coefficients k1, k2, p1, p2, k3 broadcast to (*)."""
    k1, k2, p1, p2, k3 = coef
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * xy + p2 * (r2 + 2 * xx)
    yd = y * radial + p1 * (r2 + 2 * yy) + 2 * p2 * xy
    return xd, yd


_BLOCK = 65536  # elements per block: the Newton iterations stay in the CPU cache


def undistort_normalized(xd: Tensor, dist: Tensor, max_iter: int = 50, tol: float = 1e-12) -> Tensor:
    """Invert OpenCV distortion by Newton's method, iterated until converged.

    Args:
        xd: (*, N, 2) distorted normalised coordinates.
        dist: (*, N, 5) or (*, 1, 5) coefficients (broadcast against xd).
        max_iter: upper bound on Newton steps; points that have not converged by then are NaN.
        tol: error left at convergence, in normalised units (1e-12: ~1e-9 px at f = 1000). Newton converges
            quadratically, so after a step of size ``s`` the error left is ~``s^2``: iteration stops once every step
            is below ``sqrt(tol)``.

    Returns:
        (*, N, 2) undistorted normalised coordinates (NaN where the inversion did not converge; NaN in, NaN out).
        Differentiable (implicit-function gradient through one final Newton step at the solution).

    The iterations run in cache-sized blocks, first in float32 (to ~1e-6) and then in float64 until converged, so
    the result has float64 accuracy at a fraction of the cost.
    """
    work = torch.float64
    target = xd.to(work)
    d = dist.to(work)
    finite = torch.isfinite(target).all(-1)
    all_finite = bool(finite.all())
    target_f = target if all_finite else torch.where(finite.unsqueeze(-1), target, torch.zeros((), dtype=work))
    if target.dim() < 2:
        raise ShapeError(f"xd must have shape (*, N, 2), got {tuple(xd.shape)}")
    lead = broadcast_shapes(target.shape[:-1], d.shape[:-1])
    N = lead[-1]
    with torch.no_grad():
        tu = target_f[..., 0].detach().expand(lead).reshape(-1, N)
        tv = target_f[..., 1].detach().expand(lead).reshape(-1, N)
        L = tu.shape[0]
        dd = d.detach()
        if dd.dim() >= 2 and dd.shape[-2] == N and N != 1:
            coef = dd.expand(*lead, 5).reshape(L, N, 5)  # per point
        else:
            dd = dd if dd.dim() >= 2 else dd.unsqueeze(0)
            coef = dd.expand(*lead[:-1], 1, 5).reshape(L, 1, 5)  # per camera
        fin = finite.expand(lead).reshape(L, N)
        u = torch.empty_like(tu)
        v = torch.empty_like(tv)
        ok = torch.empty_like(fin)
        cols = min(N, _BLOCK)
        rows = max(1, _BLOCK // cols)
        for r0 in range(0, L, rows):
            for c0 in range(0, N, cols):
                rs, cs = slice(r0, r0 + rows), slice(c0, c0 + cols)
                cb = coef[rs] if coef.shape[1] == 1 else coef[rs, cs]
                bu, bv, bok = _undistort_block(tu[rs, cs].contiguous(), tv[rs, cs].contiguous(), cb, max_iter, tol)
                u[rs, cs], v[rs, cs], ok[rs, cs] = bu, bv, bok & fin[rs, cs]
        x = torch.stack([u, v], -1).reshape(*lead, 2)
        ok = ok.reshape(lead)
    if target.requires_grad or d.requires_grad:
        # one Newton step from the converged point: exact value, implicit-function gradient
        x = x - _newton_step(x, target_f, d)
    if not bool(ok.all()):
        x = torch.where(ok.unsqueeze(-1), x, torch.full_like(x, float("nan")))
    return x.to(xd.dtype)


def _undistort_block(tu: Tensor, tv: Tensor, coef: Tensor, max_iter: int, tol: float) -> tuple[Tensor, Tensor, Tensor]:
    """Newton on one block: (r, c) targets, coef (r, 1 or c, 5) -> u, v, converged."""
    c64 = tuple(coef.unbind(-1))
    # float32 phase: cheap steps down to ~1e-6
    c32 = tuple(c.float() for c in c64)
    tu32, tv32 = tu.float(), tv.float()
    u, v = _initial_guess_planar(tu32, tv32, c32)
    for _ in range(min(max_iter, 12)):
        su, sv = _newton_step_planar(u, v, tu32, tv32, c32)
        u, v = u - su, v - sv
        if bool((torch.maximum(su.abs(), sv.abs()) < 1e-5).all()):
            break
    # float64 phase: until the step is below sqrt(tol) (error left ~ step^2)
    u, v = u.double(), v.double()
    step_tol = math.sqrt(tol)
    converged = torch.zeros_like(tu, dtype=torch.bool)
    for _ in range(max_iter):
        su, sv = _newton_step_planar(u, v, tu, tv, c64)
        u, v = u - su, v - sv
        converged = converged | (torch.maximum(su.abs(), sv.abs()) < step_tol)
        if bool(converged.all()):
            break
    return u, v, converged


def _initial_guess_planar(tu: Tensor, tv: Tensor, coef) -> tuple[Tensor, Tensor]:
    """Start for Newton: the distorted point divided by its radial factor."""
    k1, k2, _, _, k3 = coef
    r2 = tu * tu + tv * tv
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    radial = torch.where(radial > 0.2, radial, torch.ones_like(radial))
    return tu / radial, tv / radial


def _newton_step_planar(u: Tensor, v: Tensor, tu: Tensor, tv: Tensor, coef) -> tuple[Tensor, Tensor]:
    """One Newton step for ``distort(u, v) = (tu, tv)`` on planar tensors (non-finite steps become 0)."""
    k1, k2, p1, p2, k3 = coef
    uu, vv, uv = u * u, v * v, u * v
    r2 = uu + vv
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    ru = u * radial + 2 * p1 * uv + p2 * (r2 + 2 * uu) - tu
    rv = v * radial + p1 * (r2 + 2 * vv) + 2 * p2 * uv - tv
    a = radial + 2 * uu * dradial + 2 * p1 * v + 6 * p2 * u
    b = 2 * uv * dradial + 2 * p1 * u + 2 * p2 * v
    e = radial + 2 * vv * dradial + 6 * p1 * v + 2 * p2 * u
    det = a * e - b * b
    su = torch.nan_to_num((e * ru - b * rv) / det, nan=0.0, posinf=0.0, neginf=0.0)
    sv = torch.nan_to_num((a * rv - b * ru) / det, nan=0.0, posinf=0.0, neginf=0.0)
    return su, sv


def _newton_step(x: Tensor, target: Tensor, dist: Tensor) -> Tensor:
    """One Newton step for ``distort(x) = target`` (interleaved layout, differentiable)."""
    su, sv = _newton_step_planar(x[..., 0], x[..., 1], target[..., 0], target[..., 1], dist.unbind(-1))
    return torch.stack([su, sv], -1)



def _det3(M: Tensor) -> Tensor:
    """Determinants of (*, 3, 3) matrices by the cofactor formula (elementwise: no LAPACK call per validation)."""
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    d, e, f = M[..., 1, 0], M[..., 1, 1], M[..., 1, 2]
    g, h, i = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)

@dataclass(frozen=True)
class Cameras:
    """A batch of pinhole cameras with OpenCV distortion; every field has the same leading shape ``(*)``.

    Attributes:
        K: (*, 3, 3) intrinsics (pixels). After ``transform_image`` it may be any invertible affine 3x3.
        R: (*, 3, 3) world-to-camera rotation.
        t: (*, 3) world-to-camera translation (metres): ``x_cam = R @ X + t``.
        dist: (*, 5) OpenCV distortion k1, k2, p1, p2, k3 (zeros: none).
        size: (*, 2) image width and height in pixels.
        names: one name per camera of the last leading dim (views), or empty.
    """

    K: Tensor
    R: Tensor
    t: Tensor
    dist: Tensor
    size: Tensor
    names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        check_shape("K", self.K, (3, 3))
        check_shape("R", self.R, (3, 3))
        check_shape("t", self.t, (3,))
        check_shape("dist", self.dist, (5,))
        check_shape("size", self.size, (2,))
        lead = self.K.shape[:-2]
        for name, x, nd in (("R", self.R, 2), ("t", self.t, 1), ("dist", self.dist, 1), ("size", self.size, 1)):
            if x.shape[: x.dim() - nd] != lead:
                raise ShapeError(
                    f"Cameras.{name} has leading shape {tuple(x.shape[: x.dim() - nd])}, K has {tuple(lead)}"
                )

    # ---- construction -------------------------------------------------------------------------------------------
    @staticmethod
    def create(
        K: Tensor,
        R: Tensor,
        t: Tensor,
        dist: Tensor | None = None,
        size: Tensor | None = None,
        names: Sequence[str] = (),
        validate: bool = True,
    ) -> "Cameras":
        """Build cameras, filling zero distortion and a size of twice the principal point when not given.

        With ``validate``, a non-rotation ``R``, a singular ``K`` or a NaN raises ``CalibrationError``.
        """
        K, R, t = (torch.as_tensor(a) for a in (K, R, t))
        dtype = K.dtype if K.is_floating_point() else torch.get_default_dtype()
        K, R, t = K.to(dtype), R.to(dtype), t.to(dtype)
        lead = K.shape[:-2]
        dist = torch.zeros(*lead, 5, dtype=dtype) if dist is None else torch.as_tensor(dist, dtype=dtype)
        if dist.shape[-1] == 4:  # k1, k2, p1, p2 without k3
            dist = torch.cat([dist, torch.zeros_like(dist[..., :1])], -1)
        if size is None:
            size = 2 * K[..., :2, 2]
        size = torch.as_tensor(size, dtype=dtype)
        cams = Cameras(K, R, t, dist, size, tuple(names))
        if validate:
            cams.validate()
        return cams

    def validate(self, atol: float = 1e-4) -> None:
        """Raise ``CalibrationError`` naming the first camera with NaN values, a singular K or a non-rotation R.

        (Called by every triangulation: the common all-good case is one reduction, the naming only on failure.)
        """
        parts = (("K", self.K), ("R", self.R), ("t", self.t), ("dist", self.dist), ("size", self.size))
        if not bool(torch.isfinite(torch.cat([x.reshape(-1).double() for _, x in parts])).all()):
            for name, x in parts:
                bad = ~torch.isfinite(x).flatten(self.K.dim() - 2).all(-1)
                if bad.any():
                    raise CalibrationError(f"camera {self._label(bad)}: {name} has NaN or infinite values")
        K = self.K.double()
        det_k = _det3(K)
        bad_k = det_k.abs() <= 1e-12 * K.abs().amax((-1, -2)) ** 3
        R = self.R.double()
        orth = (R @ R.transpose(-1, -2) - torch.eye(3, dtype=R.dtype)).abs().amax((-1, -2))
        bad_r = (orth > atol) | ((_det3(R) - 1).abs() > atol)
        if not bool((bad_k | bad_r).any()):
            return
        if bad_k.any():
            raise CalibrationError(f"camera {self._label(bad_k)}: K is singular (det {det_k[bad_k].flatten()[0]:.3g})")
        raise CalibrationError(f"camera {self._label(bad_r)}: R is not a rotation (R R^T != I or det != 1)")

    def _label(self, bad: Tensor) -> str:
        idx = tuple(int(i) for i in torch.nonzero(bad)[0])
        if self.names and len(idx) >= 1 and idx[-1] < len(self.names):
            return f"{self.names[idx[-1]]!r} (index {idx})"
        return str(idx)

    # ---- shape handling -----------------------------------------------------------------------------------------
    @property
    def shape(self) -> torch.Size:
        """The leading shape ``(*)`` of the batch of cameras."""
        return self.K.shape[:-2]

    @property
    def dtype(self) -> torch.dtype:
        return self.K.dtype

    @property
    def device(self) -> torch.device:
        return self.K.device

    def __len__(self) -> int:
        return self.shape[0] if len(self.shape) else 1

    def __getitem__(self, index) -> "Cameras":
        """Index the leading dims like a tensor (``cams[:, [0, 2]]`` picks views 0 and 2)."""
        names = self.names

        def pick(x: Tensor, nd: int) -> Tensor:
            return x[index] if nd else x[index]

        new = Cameras(self.K[index], self.R[index], self.t[index], self.dist[index], self.size[index], ())
        if names and len(self.shape) == 1:
            sel = torch.arange(len(names))[index]
            names = tuple(names[int(i)] for i in sel.flatten()) if sel.dim() else (names[int(sel)],)
        elif names and isinstance(index, tuple) and len(index) == len(self.shape):
            sel = torch.arange(len(names))[index[-1]]
            names = tuple(names[int(i)] for i in sel.flatten()) if sel.dim() else (names[int(sel)],)
        return replace(new, names=names if new.shape and names and len(names) == new.shape[-1] else ())

    def expand(self, *shape: int) -> "Cameras":
        """Broadcast to leading shape ``shape`` (e.g. add a batch dim: ``cams.expand(B, V)``)."""
        return Cameras(
            self.K.expand(*shape, 3, 3),
            self.R.expand(*shape, 3, 3),
            self.t.expand(*shape, 3),
            self.dist.expand(*shape, 5),
            self.size.expand(*shape, 2),
            self.names,
        )

    def to(self, device=None, dtype=None) -> "Cameras":
        conv = lambda x: x.to(device=device, dtype=dtype)  # noqa: E731
        return Cameras(conv(self.K), conv(self.R), conv(self.t), conv(self.dist), conv(self.size), self.names)

    @staticmethod
    def stack(cams: Sequence["Cameras"], dim: int = 0) -> "Cameras":
        """Stack cameras of equal leading shape along a new dim."""
        names = cams[0].names if dim == 0 and all(c.names == cams[0].names for c in cams) else ()
        return Cameras(
            *(torch.stack([getattr(c, f) for c in cams], dim) for f in ("K", "R", "t", "dist", "size")), names
        )

    # ---- geometry -----------------------------------------------------------------------------------------------
    def centers(self) -> Tensor:
        """(*, 3) camera centres in world coordinates, ``C = -R^T t``."""
        return -(self.R.transpose(-1, -2) @ self.t.unsqueeze(-1)).squeeze(-1)

    def projection_matrices(self) -> Tensor:
        """(*, 3, 4) linear projection matrices ``K [R | t]`` (distortion not included)."""
        return self.K @ torch.cat([self.R, self.t.unsqueeze(-1)], -1)

    def world_to_camera(self, X: Tensor) -> Tensor:
        """Map world points ``X``: (*, N, 3) to camera coordinates (*, N, 3)."""
        check_shape("X", X, (None, 3))
        return X @ self.R.transpose(-1, -2) + self.t.unsqueeze(-2)

    def project(self, X: Tensor, distort: bool = True) -> Tensor:
        """Project world points to image pixels.

        Args:
            X: (*, N, 3) world points; leading dims broadcast with the cameras' ``(*)``.
            distort: apply the lens distortion (True) or the linear model only.

        Returns:
            (*, N, 2) pixels. Points at or behind the camera plane (z <= 0) give NaN.
        """
        xc = self.world_to_camera(X)
        z = xc[..., 2:3]
        xn = xc[..., :2] / torch.where(z > 0, z, torch.full_like(z, float("nan")))
        if distort:
            xn = distort_normalized(xn, self.dist.unsqueeze(-2).expand(*xn.shape[:-1], 5))
        return self.normalized_to_pixels(xn)

    def normalized_to_pixels(self, xn: Tensor) -> Tensor:
        """(*, N, 2) normalised (distorted) coordinates to pixels through ``K``."""
        K = self.K
        return xn @ K[..., :2, :2].transpose(-1, -2) + K[..., None, :2, 2]

    def pixels_to_normalized(self, pts: Tensor) -> Tensor:
        """(*, N, 2) pixels to normalised (still distorted) coordinates through ``K^-1``."""
        K = self.K.unsqueeze(-3)
        a, b, c, d = K[..., 0, 0], K[..., 0, 1], K[..., 1, 0], K[..., 1, 1]
        u = pts[..., 0] - K[..., 0, 2]
        v = pts[..., 1] - K[..., 1, 2]
        det = a * d - b * c  # K is validated non-singular
        return torch.stack([(d * u - b * v) / det, (a * v - c * u) / det], -1)

    def undistort_points(self, pts: Tensor, normalized: bool = False) -> Tensor:
        """Remove lens distortion from pixel coordinates (iterative, converged; see ``undistort_normalized``).

        Args:
            pts: (*, N, 2) distorted pixels.
            normalized: return normalised coordinates instead of undistorted pixels.

        Returns:
            (*, N, 2) undistorted pixels (through the same ``K``), or normalised coordinates. NaN in, NaN out.
        """
        check_shape("pts", pts, (None, 2))
        xd = self.pixels_to_normalized(pts)
        if bool((self.dist != 0).any()):
            xd = undistort_normalized(xd, self.dist.unsqueeze(-2))
        return xd if normalized else self.normalized_to_pixels(xd)

    def undistort_planar(self, u: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """Planar, gradient-free form of ``undistort_points(normalized=True)`` for the triangulators' hot path.

        Args:
            u, v: (*, N) finite distorted pixel coordinates (the cameras' leading shape broadcast against ``*``).

        Returns:
            x, y: (*, N) undistorted normalised coordinates, the same values as ``undistort_points`` (NaN where the
            inversion did not converge), without its interleaved (*, N, 2) copies. Where a gradient is needed (any
            input requiring one) it is ``undistort_points`` itself.
        """
        if torch.is_grad_enabled() and any(a.requires_grad for a in (u, v, self.K, self.dist)):
            xn = self.undistort_points(torch.stack([u, v], -1), normalized=True)
            return xn[..., 0], xn[..., 1]
        K = self.K
        du, dv = u - K[..., 0, 2, None], v - K[..., 1, 2, None]
        a, b, c, d = K[..., 0, 0, None], K[..., 0, 1, None], K[..., 1, 0, None], K[..., 1, 1, None]
        if bool((K[..., 0, 1] == 0).all()) and bool((K[..., 1, 0] == 0).all()):
            x, y = du / a, dv / d
        else:
            det = a * d - b * c  # K is validated non-singular
            x, y = (d * du - b * dv) / det, (a * dv - c * du) / det
        if not bool((self.dist != 0).any()):
            return x, y
        lead = broadcast_shapes(x.shape[:-1], self.dist.shape[:-1])
        N = x.shape[-1]
        with torch.no_grad():
            tu = x.expand(*lead, N).reshape(-1, N)
            tv = y.expand(*lead, N).reshape(-1, N)
            L = tu.shape[0]
            coef = self.dist.to(tu.dtype).expand(*lead, 5).reshape(L, 1, 5)
            xs, ys = torch.empty_like(tu), torch.empty_like(tv)
            ok = torch.empty(tu.shape, dtype=torch.bool, device=tu.device)
            cols = min(N, _BLOCK)
            rows = max(1, _BLOCK // max(1, cols))
            for r0 in range(0, L, rows):
                for c0 in range(0, N, cols):
                    rs, cs = slice(r0, r0 + rows), slice(c0, c0 + cols)
                    bu, bv, bok = _undistort_block(tu[rs, cs].contiguous(), tv[rs, cs].contiguous(), coef[rs], 50, 1e-12)
                    xs[rs, cs], ys[rs, cs], ok[rs, cs] = bu, bv, bok
            if not bool(ok.all()):
                nan = torch.full((), float("nan"), dtype=xs.dtype)
                xs, ys = torch.where(ok, xs, nan), torch.where(ok, ys, nan)
        return xs.reshape(*lead, N), ys.reshape(*lead, N)

    def reprojection_error(self, X: Tensor, pts: Tensor) -> Tensor:
        """(*, N) pixel distance between the projections of ``X``: (*, N, 3) and observed ``pts``: (*, N, 2)."""
        return (self.project(X) - pts).norm(dim=-1)

    def without_distortion(self) -> "Cameras":
        """The same cameras with zero distortion (for points that were undistorted already)."""
        return replace(self, dist=torch.zeros_like(self.dist))

    def transform_image(self, A: Tensor, size: Tensor | Sequence[float]) -> "Cameras":
        """The cameras seen through an image affine (crop, rotation, resize): ``K' = A @ K``.

        Args:
            A: (*, 3, 3) affine from this camera's pixels to the new image's pixels (last row 0, 0, 1).
            size: (*, 2) or (2,) new image width and height.
        """
        check_shape("A", A, (3, 3))
        size_t = torch.as_tensor(size, dtype=self.dtype, device=self.device).expand(*self.shape, 2)
        return replace(self, K=A.to(self.dtype) @ self.K, size=size_t)
