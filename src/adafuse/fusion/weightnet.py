"""The adaptive fusion weight network (paper Section 4, Fig. 5-7): one weight per view and joint.

- Appearance embedding (Fig. 6): each joint heatmap alone (1 channel) -> max-pool -> two stride-2 3x3
  convolutions with ReLU -> global average pooling -> a fully connected layer.
- Geometry embedding (Fig. 7): the soft-argmax location and confidence (heatmap maximum) of the joint in every view;
  for every other view j the Sampson distance ``d_ij`` (paper Eq. 4, heatmap pixels, through the heatmap cameras'
  fundamental matrices) enters as ``[exp(-d_ij / scale), s_i, s_j]``; two fully connected layers shared over pairs;
  mean over the valid pairs.
- Weight learning: three fully connected layers on the concatenated embeddings -> sigmoid; weight 0 where the
  view's heatmap maximum is at or below the threshold (the official rule).

Shared over joints and views, so it takes any number of views (V = 1: the geometry embedding is zero). No batch
norm (batches of one frame are common; train and eval behave alike). ``features`` = "appearance" / "geometry"
gives the paper's ablations. About 8 k parameters with the defaults (the official network: 1.02 M).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import torch
from torch import Tensor, nn

from adafuse.config.base import merge_config
from adafuse.config.fusion import FusionConfig, WeightNetConfig
from adafuse.errors import AdafuseError, ConfigError, ShapeError
from adafuse.io.checkpoint import load
from adafuse.fusion.softargmax import soft_argmax
from adafuse.geometry.camera import Cameras
from adafuse.geometry.epipolar import fundamental_matrices, pairwise_sampson_distance

__all__ = ["BlockMax", "WeightNet", "CHECKPOINT_KIND", "new_weight_net", "load_weight_net", "shipped_weight_net"]

CHECKPOINT_KIND = "adafuse-weight-net"


class BlockMax(nn.Module):
    """``nn.MaxPool2d(k)`` (non-overlapping k x k blocks, the remainder rows/columns dropped) as the maximum of
    the k^2 strided slices: the same values, ~10x faster than torch's CPU max-pool on one-channel maps."""

    def __init__(self, k: int) -> None:
        super().__init__()
        self.k = int(k)

    def forward(self, x: Tensor) -> Tensor:
        """(N, C, h, w) -> (N, C, h // k, w // k)."""
        k = self.k
        h, w = x.shape[-2] // k * k, x.shape[-1] // k * k
        out = x[..., 0:h:k, 0:w:k]
        for i in range(k):
            for j in range(k):
                if i or j:
                    out = torch.maximum(out, x[..., i:h:k, j:w:k])
        return out


class WeightNet(nn.Module):
    """Predicts the fusion weight ``omega`` (paper Eq. 7) of every view and joint from the heatmaps.

    Call ``net(heatmaps, cams_hm)`` with heatmaps (B, V, J, h, w) and heatmap cameras (B, V); returns (B, V, J)
    weights in [0, 1). ``F`` and ``valid`` from ``fundamental_matrices(cams_hm)`` may be passed to skip recomputing
    them. Differentiable w.r.t. its parameters and the heatmaps (end-to-end training).
    """

    def __init__(self, config: WeightNetConfig | None = None, fusion: FusionConfig | None = None) -> None:
        super().__init__()
        cfg = config or (fusion.weightnet if fusion is not None else WeightNetConfig())
        if cfg.features not in ("both", "appearance", "geometry"):
            raise ConfigError(f"weightnet.features must be 'both', 'appearance' or 'geometry', got {cfg.features!r}")
        self.config = cfg
        self.fusion = fusion or FusionConfig()
        c1, c2 = cfg.appearance_channels
        self.use_app = cfg.features in ("both", "appearance")
        self.use_geo = cfg.features in ("both", "geometry")
        self.appearance = nn.Sequential(
            BlockMax(cfg.appearance_pool) if cfg.appearance_pool > 1 else nn.Identity(),
            nn.Conv2d(1, c1, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
            nn.Linear(c2, cfg.appearance_dim),
            nn.ReLU(),
        )
        self.geometry = nn.Sequential(
            nn.Linear(3, cfg.geometry_dim), nn.ReLU(), nn.Linear(cfg.geometry_dim, cfg.geometry_dim), nn.ReLU()
        )
        n_in = (cfg.appearance_dim if self.use_app else 0) + (cfg.geometry_dim if self.use_geo else 0)
        h1, h2 = cfg.hidden
        self.head = nn.Sequential(nn.Linear(n_in, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(), nn.Linear(h2, 1))

    def forward(
        self, heatmaps: Tensor, cams_hm: Cameras | None = None, F: Tensor | None = None, valid: Tensor | None = None
    ) -> Tensor:
        """Weights (B, V, J) for heatmaps (B, V, J, h, w) seen by heatmap cameras ``cams_hm`` (B, V).

        ``F`` (B, V, V, 3, 3) and ``valid`` (B, V, V) may replace ``cams_hm``.
        """
        if not isinstance(heatmaps, Tensor) or heatmaps.dim() != 5:
            raise ShapeError(f"heatmaps must have shape (B, V, J, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}")
        B, V, J, h, w = heatmaps.shape
        fz = self.fusion
        dtype = next(self.parameters()).dtype
        x = heatmaps.to(dtype)
        feats = []
        if self.use_app:
            feats.append(self.appearance(x.reshape(B * V * J, 1, h, w)).view(B, V, J, -1))
        joints, maxval, _ = soft_argmax(x, fz.temperature, fz.window_sigmas * fz.sigma, fz.threshold)
        if self.use_geo:
            if F is None:
                if cams_hm is None:
                    raise ShapeError("WeightNet needs cams_hm (B, V) or F (B, V, V, 3, 3) for the geometry embedding")
                if tuple(cams_hm.shape) != (B, V):
                    raise ShapeError(f"cams_hm must have shape (B, V) = {(B, V)}, got {tuple(cams_hm.shape)}")
                F, valid = fundamental_matrices(cams_hm)
            if valid is None:
                valid = (F.flatten(-2).abs().amax(-1) > 0) & ~torch.eye(V, dtype=torch.bool, device=F.device)
            # (B, V, V, J) Sampson distance of joint n between views i and j (heatmap pixels)
            d = pairwise_sampson_distance(F.to(dtype), joints, valid, squared=False, fill=0.0)
            s = maxval
            pair = torch.stack(
                [
                    torch.exp(-d / self.config.geometry_scale_px),
                    s.unsqueeze(2).expand(B, V, V, J),  # own confidence s_i
                    s.unsqueeze(1).expand(B, V, V, J),  # other view's s_j
                ],
                -1,
            )
            emb = self.geometry(pair)  # (B, V, V, J, D)
            m = valid.to(dtype)[..., None, None]
            feats.append((emb * m).sum(2) / m.sum(2).clamp_min(1.0))
        logits = self.head(torch.cat(feats, -1)).squeeze(-1)
        return torch.sigmoid(logits) * (maxval > fz.threshold).to(dtype)


# ---- checkpoints --------------------------------------------------------------------------------------------------
def new_weight_net(fusion_config: FusionConfig) -> WeightNet:
    """A fresh ``WeightNet`` sized by ``fusion_config.weightnet`` (its ``features`` say which inputs it uses:
    "both", "appearance" or "geometry")."""
    return WeightNet(fusion_config.weightnet, fusion_config)


def load_weight_net(path: str | Path) -> tuple[WeightNet, FusionConfig, dict]:
    """Load a weight net written by ``adafuse train fusion`` (``weight_net.pt``, ``last.pt`` or ``epoch_*.pt``).

    Returns:
        (net in eval mode, its ``FusionConfig``, the checkpoint's info: mode, seed, metrics, train config).
    """
    path = Path(path)
    if not path.is_file():
        raise AdafuseError(f"{path}: weight-net checkpoint not found")
    ckpt = load(path)
    if not isinstance(ckpt, dict) or ckpt.get("kind") != CHECKPOINT_KIND:
        raise AdafuseError(f"{path}: not a weight-net checkpoint of `adafuse train fusion`")
    fcfg = merge_config(FusionConfig(), ckpt.get("fusion_config", {}), where=f"{path}:fusion_config")
    net = new_weight_net(fcfg)
    try:
        net.load_state_dict(ckpt["weight_net"])
    except (KeyError, RuntimeError, TypeError) as exc:  # missing or mismatched tensors: one line, not a traceback
        first = str(exc).strip().splitlines()[0][:120]
        raise AdafuseError(f"{path}: weight-net checkpoint does not fit its fusion config ({first})") from None
    net.eval()
    info = {k: ckpt.get(k) for k in ("mode", "seed", "metrics", "train_config", "epoch")}
    return net, fcfg, info


def shipped_weight_net() -> Path | None:
    """The weight-net checkpoint shipped in the package (``adafuse/assets/**/weight_net*.pt``), or None."""
    root = Path(str(resources.files("adafuse") / "assets"))
    found = sorted(root.rglob("weight_net*.pt")) if root.is_dir() else []
    return found[0] if found else None
