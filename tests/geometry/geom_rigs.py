"""Random camera rigs for the geometry tests (imported by the test modules of this folder)."""

from __future__ import annotations

import math

import torch

from adafuse.geometry.camera import Cameras, look_at


def random_rig(seed: int, V: int = 4, distortion: bool = True, dtype=torch.float64, radius: float = 3.0) -> Cameras:
    """V cameras on a ring around the origin looking at (0, 0, 1), random focal lengths, principal points and
    (mild) OpenCV distortion."""
    g = torch.Generator().manual_seed(seed)
    u = lambda *s: torch.rand(*s, generator=g, dtype=dtype)  # noqa: E731
    Ks, Rs, ts, ds, ss = [], [], [], [], []
    for v in range(V):
        ang = 2 * math.pi * v / V + 0.4 * (u(()) - 0.5)
        C = torch.stack([radius * torch.cos(ang), radius * torch.sin(ang), 0.8 + 1.6 * u(())])
        target = torch.tensor([0.0, 0.0, 1.0], dtype=dtype) + 0.2 * (u(3) - 0.5)
        R = look_at(C, target)[0]
        f = 800 + 600 * u(())
        w, h = 1280.0, 960.0
        K = torch.tensor([[0.0, 0, 0], [0, 0, 0], [0, 0, 1]], dtype=dtype)
        K[0, 0], K[1, 1] = f, f * (0.97 + 0.06 * u(()))
        K[0, 2], K[1, 2] = w / 2 + 40 * (u(()) - 0.5), h / 2 + 40 * (u(()) - 0.5)
        d = torch.zeros(5, dtype=dtype)
        if distortion:
            d = torch.stack(
                [-0.25 * u(()), 0.08 * u(()), 2e-3 * (u(()) - 0.5), 2e-3 * (u(()) - 0.5), 0.02 * (u(()) - 0.5)]
            )
        Ks.append(K), Rs.append(R), ts.append(-R @ C), ds.append(d), ss.append(torch.tensor([w, h], dtype=dtype))
    return Cameras.create(torch.stack(Ks), torch.stack(Rs), torch.stack(ts), torch.stack(ds), torch.stack(ss))


def random_points(seed: int, N: int, dtype=torch.float64) -> torch.Tensor:
    """(N, 3) points in a 1.4 x 1.4 x 1.8 m box around (0, 0, 1)."""
    g = torch.Generator().manual_seed(seed + 7919)
    lo = torch.tensor([-0.7, -0.7, 0.1], dtype=dtype)
    return lo + torch.rand(N, 3, generator=g, dtype=dtype) * torch.tensor([1.4, 1.4, 1.8], dtype=dtype)
