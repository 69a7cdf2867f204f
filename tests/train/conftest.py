"""A tiny in-memory multi-view dataset with the ``MultiViewDataset`` sample layout, for training tests.

Each joint is drawn as a small disk of its own colour, so a tiny network can learn it in a few steps.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

J = 15
COLORS = (np.stack(np.meshgrid([60, 150, 250], [40, 140, 240], [90, 200], indexing="ij"), -1).reshape(-1, 3)[:J])


class ToyDataset(torch.utils.data.Dataset):
    def __init__(self, n: int = 16, views: int = 2, size: int = 64, seed: int = 0) -> None:
        self.n, self.views, self.size, self.seed = n, views, size, seed

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        rng = np.random.default_rng(self.seed * 100_003 + i)
        V, S = self.views, self.size
        j2d = rng.uniform(0.25 * S, 0.75 * S, size=(V, J, 2)).astype(np.float32)
        images = (rng.integers(0, 40, size=(V, S, S, 3))).astype(np.uint8)
        yy, xx = np.mgrid[0:S, 0:S]
        for v in range(V):
            for j in range(J):
                m = (xx - j2d[v, j, 0]) ** 2 + (yy - j2d[v, j, 1]) ** 2 <= 4.0
                images[v][m] = COLORS[j]
        box = np.concatenate([j2d.min(1) - 4, j2d.max(1) + 4], -1).astype(np.float32)
        occluded = rng.random((V, J)) < 0.2
        return {
            "images": torch.from_numpy(images),
            "joints_2d": torch.from_numpy(j2d),
            "in_image": torch.ones(V, J, dtype=torch.bool),
            "occluded": torch.from_numpy(occluded),
            "box": torch.from_numpy(box),
            "frame": i,
            "sequence": "toy",
        }


@pytest.fixture
def toy_data():
    return ToyDataset(16, seed=0), ToyDataset(4, seed=1)
