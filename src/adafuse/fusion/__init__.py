"""Epipolar heatmap fusion (paper Sections 3 and 4).

- ``fuse(method, heatmaps, cams_hm, config, weight_net=None) -> FusionOutput``: NoFuse, HeuristicFuse (Eq. 5),
  ScoreFuse and AdaFuse (Eq. 7); ``fuse_methods`` runs several at once sharing the line-max.
- ``linemax_fast`` / ``linemax_reference``: the epipolar line-max ``M[v, u](x)`` (the inner max of Eq. 5 and 7).
- ``soft_argmax``, ``heatmap_softmax``: the softmax step and the windowed soft-argmax decoding.
- ``WeightNet``: the adaptive weight network (Section 4).
- ``to_image(joints, affine)``: heatmap pixels back to image pixels.

Pixels are heatmap pixels of each view's crop, (0, 0) the centre of the top-left cell; the heatmap cameras are
``cams.transform_image(affine, (w, h))``.
"""

from adafuse.fusion.linemax import epipolar_weighted_sum, linemax_fast, linemax_reference
from adafuse.fusion.methods import METHODS, FusionOutput, fuse, fuse_methods
from adafuse.fusion.softargmax import heatmap_softmax, soft_argmax, to_image
from adafuse.fusion.weightnet import WeightNet

__all__ = [
    "METHODS", "FusionOutput", "fuse", "fuse_methods", "linemax_fast", "linemax_reference",
    "epipolar_weighted_sum", "soft_argmax", "heatmap_softmax", "to_image", "WeightNet",
]
